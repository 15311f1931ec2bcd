# Arduino Nano (ATmega328P, 16 MHz) trigger unit firmware.
#
#   make                    build/firmware.elf and build/firmware.hex (Debian gcc-avr, avr-libc,
#                           arduino-core-avr; the same sources as the PlatformIO project)
#   make size               flash and static RAM (data + bss) use
#   make flash PORT=/dev/ttyUSB0 [BOOTLOADER=old]
#                           upload with avrdude (new bootloader 115200 baud, old one 57600);
#                           unplug the XBee first: it shares D0/D1 with the USB chip
#   make burn-bootloader [ISP=usbasp ISP_PORT=usb]
#                           replace an old bootloader by Optiboot with an ISP programmer (the old
#                           one leaves the board in a reset loop after a watchdog reset)
#   make test               firmware + budget check (flash <= 16 KB, data+bss <= 1 KB) + host tests + fuzz
#   make host-test          only the host tests (GoogleTest, no Arduino code)
#   make fuzz               libFuzzer on the signed-command check (FUZZ_SECONDS=10), part of make test
#   make bench-sha          cycles of one SHA-256 block and of one command's HMAC on simavr, a benchmark
#   make bench-trig         cycles of one trig_update() on the ATmega328P (simavr), a benchmark
#   make clean
#
# Everything is built into build/ (ignored by git).

SHELL := bash

ARDUINO_DIR ?= /usr/share/arduino/hardware/arduino/avr
CORE_DIR    := $(ARDUINO_DIR)/cores/arduino
VARIANT_DIR := $(ARDUINO_DIR)/variants/eightanaloginputs
WIRE_DIR    := $(ARDUINO_DIR)/libraries/Wire/src
EEPROM_DIR  := $(ARDUINO_DIR)/libraries/EEPROM/src
PROTO_DIR   := ../../protocol/c

BUILD := build
MCU   := atmega328p
F_CPU := 16000000L

# Budget of issue 12 (was 12 KB in issue 3): flash (text + data) and static RAM (data + bss + noinit), bytes.
FLASH_BUDGET := 16384
RAM_BUDGET   := 1024

PORT       ?= /dev/ttyUSB0
BOOTLOADER ?= new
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

.PHONY: all size flash burn-bootloader test host-test budget bench-trig bench-sha fuzz clean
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
	@test -e $(PORT) || { found=$$(ls /dev/ttyUSB* /dev/ttyACM* 2>/dev/null | tr '\n' ' '); \
	  echo "flash: no serial port $(PORT): plug the Nano in by USB (XBee off) and give PORT=... ($${found:-no /dev/ttyUSB* or /dev/ttyACM* found})" >&2; exit 1; }
	$(AVRDUDE) -p $(MCU) -c arduino -P $(PORT) -b $(UPLOAD_BAUD) -D -U flash:w:$(HEX):i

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
$(BUILD)/bench/sha_bench.elf: bench/sha_bench.c src/sha256.c src/sha256.h
	@mkdir -p $(@D)
	$(AVR_CC) -mmcu=$(MCU) -DF_CPU=$(F_CPU) -Isrc -Os -mcall-prologues -fno-inline-small-functions \
		-mrelax -std=gnu11 bench/sha_bench.c src/sha256.c -o $@
SHA_BENCH_DOC := ../../docs/benchmarks/signing.md
bench-sha: $(BUILD)/bench/sha_bench.elf
	@line=$$(timeout 60 $(SIMAVR) -m $(MCU) -f 16000000 $< 2>&1 | grep -a -m1 -o 'sha256 cycles[^.]*'); \
	  test -n "$$line" || { echo "bench-sha: no result from simavr" >&2; exit 1; }; echo "$$line"; \
	  { echo "# Signing on the ATmega328P (simavr, 16 MHz)"; echo; \
	    echo "Command: \`make -C firmware/arduino_nano bench-sha\` (avr-gcc -Os, the firmware's flags; simavr counts"; \
	    echo "cycles exactly, so these figures do not depend on the machine's load)."; echo; \
	    echo "    $$line"; echo; \
	    echo "At 16 MHz: divide by 16 000 for ms. A signed command costs one HMAC (4 blocks); see"; \
	    echo "docs/security.md for what this means for uplink signing."; } > $(SHA_BENCH_DOC); \
	  echo "written to docs/benchmarks/signing.md"
bench-trig: $(BUILD)/bench/trig_bench.elf
	@timeout 20 $(SIMAVR) -m $(MCU) -f 16000000 $< 2>&1 | grep -a -m1 -o 'trig_update cycles[^.]*' || true

# ---- host tests -----------------------------------------------------------------------------
HOST_CC  ?= gcc
HOST_CXX ?= g++
HOST_INC := -Isrc -I$(PROTO_DIR) -Itest/test_host
HOST_CFLAGS   := -std=c99 -O1 -g $(HOST_INC) -Wall -Wextra -Werror -MMD -MP
HOST_CXXFLAGS := -std=c++17 -O1 -g $(HOST_INC) -Wall -Wextra -MMD -MP -DNL_VECTORS_DIR='"$(CURDIR)/../../protocol/vectors"'
# The logic modules only: no Arduino code is compiled for the host.
HOST_SRC_C := src/lidar.c src/trig.c src/mode.c src/settings.c src/link.c src/app.c src/sha256.c src/sign.c src/nv.c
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

# ---- libFuzzer on the signed-command check (sign.c behind the protocol decoder) -------------
CLANG   ?= clang
CLANGXX ?= clang++
FUZZ_SECONDS ?= 10
FUZZ_SAN := -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all
FUZZ_C   := src/sign.c src/sha256.c src/nv.c $(PROTO_C)
$(BUILD)/fuzz/fuzz_sign: test/fuzz/fuzz_sign.cpp $(FUZZ_C) $(wildcard src/*.h) $(wildcard $(PROTO_DIR)/*.h)
	@mkdir -p $(@D)
	for c in $(FUZZ_C); do $(CLANG) -std=c99 -g -O1 -Wall -Wextra -Werror $(subst fuzzer,fuzzer-no-link,$(FUZZ_SAN)) \
		-Isrc -I$(PROTO_DIR) -c $$c -o $(BUILD)/fuzz/$$(basename $$c .c).o || exit 1; done
	$(CLANGXX) -std=c++17 -g -O1 -Wall -Wextra -Werror $(FUZZ_SAN) -Isrc -I$(PROTO_DIR) test/fuzz/fuzz_sign.cpp \
		$(patsubst %.c,$(BUILD)/fuzz/%.o,$(notdir $(FUZZ_C))) -o $@

fuzz: $(BUILD)/fuzz/fuzz_sign
	@mkdir -p $(BUILD)/fuzz-corpus
	$(BUILD)/fuzz/fuzz_sign -max_total_time=$(FUZZ_SECONDS) -seed=1 -print_final_stats=1 -artifact_prefix=$(BUILD)/fuzz/ \
		$(BUILD)/fuzz-corpus 2>&1 \
		| grep -E '^(#[0-9]+ +DONE|Done|stat::number_of_executed_units|==|SUMMARY|.*ERROR|.*oracle)' ; \
		test $${PIPESTATUS[0]} -eq 0

test: $(HEX)
	@$(MAKE) --no-print-directory budget
	@$(MAKE) --no-print-directory host-test
	@$(MAKE) --no-print-directory fuzz

clean:
	rm -rf $(BUILD)

-include $(wildcard $(BUILD)/*/*.d)
