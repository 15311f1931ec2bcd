# Arduino Nano (ATmega328P, 16 MHz) trigger unit firmware.
#
#   make                    build/firmware.elf and build/firmware.hex (Debian gcc-avr, avr-libc,
#                           arduino-core-avr; the same sources as the PlatformIO project)
#   make size               flash and static RAM (data + bss) use
#   make flash [PORT=/dev/ttyUSB0] [BOOTLOADER=new|old]
#                           upload with avrdude (new bootloader 115200 baud, old one 57600);
#                           unplug the XBee first: it shares D0/D1 with the USB chip. Without
#                           PORT, `groundstation ports --pick` names the one USB-serial adapter
#                           plugged in (or lists them and asks for PORT=...)
#   make burn-bootloader [ISP=usbasp ISP_PORT=usb]
#                           replace an old bootloader by Optiboot with an ISP programmer (the old
#                           one leaves the board in a reset loop after a watchdog reset)
#   make test               firmware + budget check (flash <= 12 KB, data+bss <= 1 KB) + host tests
#   make host-test          only the host tests (GoogleTest, no Arduino code)
#   make bench-trig         cycles of one trig_update() on the ATmega328P (simavr), a benchmark
#   make clean
#
# Everything is built into build/ (ignored by git).

ARDUINO_DIR ?= /usr/share/arduino/hardware/arduino/avr
CORE_DIR    := $(ARDUINO_DIR)/cores/arduino
VARIANT_DIR := $(ARDUINO_DIR)/variants/eightanaloginputs
WIRE_DIR    := $(ARDUINO_DIR)/libraries/Wire/src
EEPROM_DIR  := $(ARDUINO_DIR)/libraries/EEPROM/src
PROTO_DIR   := ../../protocol/c

BUILD := build
MCU   := atmega328p
F_CPU := 16000000L

# Budget of issue 3: flash (text + data) and static RAM (data + bss + noinit), bytes.
FLASH_BUDGET := 12288
RAM_BUDGET   := 1024

PORT       ?=
BOOTLOADER ?= new
# the ground station's port finder (the repository's venv when there is one, else the installed one)
GROUNDSTATION ?= $(firstword $(wildcard ../../.venv/bin/groundstation) groundstation)
ifeq ($(filter $(BOOTLOADER),new old),)
$(error BOOTLOADER=$(BOOTLOADER): expected new (Optiboot, 115200 baud) or old (the ATmegaBOOT of older Nanos, 57600 baud))
endif
ifeq ($(BOOTLOADER),old)
UPLOAD_BAUD ?= 57600
else
UPLOAD_BAUD ?= 115200
endif

AVR_CC  := avr-gcc
AVR_CXX := avr-g++
AVR_AR  := avr-gcc-ar
OBJCOPY := avr-objcopy
AVRSIZE := avr-size
AVRDUDE := avrdude

# Flags as in the core's platform.txt (1.8.7). WString.cpp needs DECIMAL_DIG, which Debian's
# avr-libc float.h does not define.
AVR_DEFS  := -mmcu=$(MCU) -DF_CPU=$(F_CPU) -DARDUINO=10807 -DARDUINO_AVR_NANO -DARDUINO_ARCH_AVR \
             -DDECIMAL_DIG=17
AVR_INC   := -Isrc -I$(PROTO_DIR) -I$(CORE_DIR) -I$(VARIANT_DIR) -I$(WIRE_DIR) -I$(WIRE_DIR)/utility \
             -I$(EEPROM_DIR)
# -mcall-prologues, -fno-inline-small-functions and -mrelax save about 1 KB of flash here.
AVR_OPT   := -Os -g -ffunction-sections -fdata-sections -flto -MMD -MP -mcall-prologues \
             -fno-inline-small-functions -mrelax
AVR_CFLAGS   := $(AVR_DEFS) $(AVR_INC) $(AVR_OPT) -std=gnu11
AVR_CXXFLAGS := $(AVR_DEFS) $(AVR_INC) $(AVR_OPT) -std=gnu++11 -fpermissive -fno-exceptions \
                -fno-threadsafe-statics -Wno-error=narrowing
AVR_ASFLAGS  := $(AVR_DEFS) $(AVR_INC) -g -x assembler-with-cpp -flto -MMD -MP
# Our own code: warnings are errors.
OWN_WARN := -Wall -Wextra -Werror
AVR_LDFLAGS  := -mmcu=$(MCU) -Os -g -flto -fuse-linker-plugin -Wl,--gc-sections -mcall-prologues \
                -fno-inline-small-functions -mrelax

CORE_C   := $(wildcard $(CORE_DIR)/*.c)
CORE_CXX := $(wildcard $(CORE_DIR)/*.cpp)
CORE_S   := $(wildcard $(CORE_DIR)/*.S)
CORE_OBJ := $(patsubst $(CORE_DIR)/%,$(BUILD)/core/%.o,$(CORE_C) $(CORE_CXX) $(CORE_S)) \
            $(BUILD)/core/Wire.cpp.o $(BUILD)/core/twi.c.o

APP_C    := $(wildcard src/*.c)
APP_CXX  := $(wildcard src/*.cpp)
PROTO_C  := $(PROTO_DIR)/nanolink.c $(PROTO_DIR)/nl_messages.c
APP_OBJ  := $(patsubst src/%,$(BUILD)/avr/%.o,$(APP_C) $(APP_CXX)) \
            $(patsubst $(PROTO_DIR)/%,$(BUILD)/avr/proto_%.o,$(PROTO_C))

ELF := $(BUILD)/firmware.elf
HEX := $(BUILD)/firmware.hex

.PHONY: all size flash burn-bootloader test host-test budget bench-trig clean
all: $(HEX)

$(BUILD)/core/%.c.o: $(CORE_DIR)/%.c
	@mkdir -p $(@D)
	$(AVR_CC) -c $(AVR_CFLAGS) $< -o $@
$(BUILD)/core/%.cpp.o: $(CORE_DIR)/%.cpp
	@mkdir -p $(@D)
	$(AVR_CXX) -c $(AVR_CXXFLAGS) $< -o $@
$(BUILD)/core/%.S.o: $(CORE_DIR)/%.S
	@mkdir -p $(@D)
	$(AVR_CC) -c $(AVR_ASFLAGS) $< -o $@
$(BUILD)/core/Wire.cpp.o: $(WIRE_DIR)/Wire.cpp
	@mkdir -p $(@D)
	$(AVR_CXX) -c $(AVR_CXXFLAGS) $< -o $@
$(BUILD)/core/twi.c.o: $(WIRE_DIR)/utility/twi.c
	@mkdir -p $(@D)
	$(AVR_CC) -c $(AVR_CFLAGS) $< -o $@

# An archive, so that only the core objects something refers to (and their ISRs) are linked.
$(BUILD)/core.a: $(CORE_OBJ)
	rm -f $@
	$(AVR_AR) rcs $@ $^

$(BUILD)/avr/%.c.o: src/%.c
	@mkdir -p $(@D)
	$(AVR_CC) -c $(AVR_CFLAGS) $(OWN_WARN) $< -o $@
$(BUILD)/avr/%.cpp.o: src/%.cpp
	@mkdir -p $(@D)
	$(AVR_CXX) -c $(AVR_CXXFLAGS) $(OWN_WARN) $< -o $@
$(BUILD)/avr/proto_%.o: $(PROTO_DIR)/%
	@mkdir -p $(@D)
	$(AVR_CC) -c $(AVR_CFLAGS) $< -o $@

$(ELF): $(APP_OBJ) $(BUILD)/core.a
	$(AVR_CC) $(AVR_LDFLAGS) -o $@ $(APP_OBJ) $(BUILD)/core.a -lm

$(HEX): $(ELF)
	$(OBJCOPY) -O ihex -R .eeprom $< $@
	@$(MAKE) --no-print-directory size

# Flash = .text + .data (initial values are stored in flash); RAM = .data + .bss + .noinit.
size: $(ELF)
	@$(AVRSIZE) -A $(ELF) | awk -v fb=$(FLASH_BUDGET) -v rb=$(RAM_BUDGET) '\
	  $$1==".text"{t=$$2} $$1==".data"{d=$$2} $$1==".bss"{b=$$2} $$1==".noinit"{n=$$2} \
	  END{printf "firmware.elf: flash %d bytes (text %d + data %d) of budget %d; static RAM %d bytes (data %d + bss %d + noinit %d) of budget %d\n", t+d, t, d, fb, d+b+n, d, b, n, rb}'

budget: $(ELF)
	@$(AVRSIZE) -A $(ELF) | awk -v fb=$(FLASH_BUDGET) -v rb=$(RAM_BUDGET) '\
	  $$1==".text"{t=$$2} $$1==".data"{d=$$2} $$1==".bss"{b=$$2} $$1==".noinit"{n=$$2} \
	  END{f=t+d; r=d+b+n; ok=(f<=fb && r<=rb); \
	      printf "budget: flash %d / %d bytes, static RAM %d / %d bytes: %s\n", f, fb, r, rb, ok?"OK":"OVER BUDGET"; \
	      exit ok?0:1}'

flash: $(HEX)
	@port="$(PORT)"; \
	if [ -z "$$port" ]; then \
	  port=$$($(GROUNDSTATION) -q ports --pick) || { echo "flash: plug the Nano in by USB (XBee off), or give PORT=..." >&2; exit 1; }; \
	  echo "flash: the USB-serial adapter is $$port"; \
	fi; \
	test -e "$$port" || { echo "flash: no serial port $$port: plug the Nano in by USB (XBee off) and give PORT=... (groundstation ports lists them)" >&2; exit 1; }; \
	echo "$(AVRDUDE) -p $(MCU) -c arduino -P $$port -b $(UPLOAD_BAUD) -D -U flash:w:$(HEX):i"; \
	$(AVRDUDE) -p $(MCU) -c arduino -P "$$port" -b $(UPLOAD_BAUD) -D -U flash:w:$(HEX):i

# Optiboot (the "new bootloader") through an ISP programmer on the ICSP header. Needed on Nanos
# with the old bootloader for the watchdog to recover the board (docs/hardware.md); fuses and
# lock bits as arduino-core-avr's boards.txt gives them for the Nano with Optiboot.
ISP       ?= usbasp
ISP_PORT  ?= usb
OPTIBOOT  := $(ARDUINO_DIR)/bootloaders/optiboot/optiboot_atmega328.hex
burn-bootloader:
	$(AVRDUDE) -p $(MCU) -c $(ISP) -P $(ISP_PORT) -e -U lock:w:0x3F:m -U efuse:w:0xFD:m -U hfuse:w:0xDA:m -U lfuse:w:0xFF:m
	$(AVRDUDE) -p $(MCU) -c $(ISP) -P $(ISP_PORT) -U flash:w:$(OPTIBOOT):i -U lock:w:0x0F:m

# Benchmark (not a test): trig_update() cycles on simavr.
SIMAVR ?= simavr
$(BUILD)/bench/trig_bench.elf: bench/trig_bench.c src/trig.c src/trig.h src/config.h
	@mkdir -p $(@D)
	$(AVR_CC) -mmcu=$(MCU) -DF_CPU=$(F_CPU) -Isrc -Os -mcall-prologues -fno-inline-small-functions \
		-mrelax -std=gnu11 bench/trig_bench.c src/trig.c -o $@
bench-trig: $(BUILD)/bench/trig_bench.elf
	@timeout 20 $(SIMAVR) -m $(MCU) -f 16000000 $< 2>&1 | grep -a -m1 -o 'trig_update cycles[^.]*' || true

# ---- host tests -----------------------------------------------------------------------------
HOST_CC  ?= gcc
HOST_CXX ?= g++
HOST_INC := -Isrc -I$(PROTO_DIR) -Itest/test_host
HOST_CFLAGS   := -std=c99 -O1 -g $(HOST_INC) -Wall -Wextra -Werror -MMD -MP
HOST_CXXFLAGS := -std=c++17 -O1 -g $(HOST_INC) -Wall -Wextra -MMD -MP
# The logic modules only: no Arduino code is compiled for the host.
HOST_SRC_C := src/lidar.c src/trig.c src/mode.c src/settings.c src/link.c src/app.c
HOST_OBJ   := $(patsubst src/%.c,$(BUILD)/host/%.o,$(HOST_SRC_C)) \
              $(patsubst $(PROTO_DIR)/%.c,$(BUILD)/host/proto_%.o,$(PROTO_C)) \
              $(patsubst test/test_host/%.cpp,$(BUILD)/host/test_%.o,$(wildcard test/test_host/*.cpp))
HOST_BIN   := $(BUILD)/host/firmware_tests

$(BUILD)/host/%.o: src/%.c
	@mkdir -p $(@D)
	$(HOST_CC) -c $(HOST_CFLAGS) $< -o $@
$(BUILD)/host/proto_%.o: $(PROTO_DIR)/%.c
	@mkdir -p $(@D)
	$(HOST_CC) -c -std=c99 -O1 -g -I$(PROTO_DIR) $< -o $@
$(BUILD)/host/test_%.o: test/test_host/%.cpp
	@mkdir -p $(@D)
	$(HOST_CXX) -c $(HOST_CXXFLAGS) $< -o $@

$(HOST_BIN): $(HOST_OBJ)
	$(HOST_CXX) -o $@ $^ -lgtest -pthread

host-test: $(HOST_BIN)
	$(HOST_BIN) --gtest_brief=1

test: $(HEX)
	@$(MAKE) --no-print-directory budget
	@$(MAKE) --no-print-directory host-test

clean:
	rm -rf $(BUILD)

-include $(wildcard $(BUILD)/*/*.d)
