# Top-level Makefile: the two commands a newcomer needs are `make demo` and `make test`.
# Both install what is missing first (Debian packages with apt-get, a pinned .venv).
#
# Parts (each has its own Makefile or pytest folder):
#   protocol/              wire protocol: definition, generated C and Python codecs, vectors
#   firmware/arduino_nano/ the Nano firmware (runs on the ATmega328P)
#   groundstation/         the Python ground station (runs on the laptop)
#   hil_tests/             the hardware-in-the-loop rig (simulated Nano and drone; tests only)

PYTHON   ?= python3
VENV     := .venv
VPY      := $(VENV)/bin/python
PYTEST   := $(VENV)/bin/pytest

.PHONY: all setup apt venv test test-c test-py demo bench firmware clean help ground-station

all: test

help:
	@echo "make demo   run the main job (see README.md)"
	@echo "make test   run every test (installs what is missing first)"
	@echo "make bench  run the benchmarks and write their figures to docs/"
	@echo "make ground-station  a field laptop: only the ground station (no compilers, simulators, test tools)"

setup: apt venv

apt:
	@bash tools/ensure-apt.sh

venv: $(VENV)/.stamp

$(VENV)/.stamp: requirements.lock groundstation/pyproject.toml hil_tests/pyproject.toml
	@$(PYTHON) -c 'import sys; assert sys.version_info >= (3, 11), "Python 3.11 or newer is needed"'
	@test -x $(VPY) || $(PYTHON) -m venv $(VENV)
	$(VPY) -m pip install -q --disable-pip-version-check -r requirements.lock
	$(VPY) -m pip install -q --disable-pip-version-check --no-deps --no-build-isolation \
		-e groundstation -e hil_tests
	@touch $@

# A laptop that flies and does not develop: Python and the ground station with its pinned
# dependencies in .venv (no gcc-avr, clang/libFuzzer, GoogleTest, simavr, nor the test rig).
ground-station:
	@bash tools/ensure-apt.sh ground-station
	@$(PYTHON) -c 'import sys; assert sys.version_info >= (3, 11), "Python 3.11 or newer is needed"'
	@test -x $(VPY) || $(PYTHON) -m venv $(VENV)
	$(VPY) -m pip install -q --disable-pip-version-check -c requirements.lock ./groundstation
	@echo "ground station installed: $(VENV)/bin/groundstation --help (configuration: groundstation config-file --init)"

firmware: apt
	$(MAKE) -C firmware/arduino_nano

# C parts first (they are quick and the Python tests use their binaries), then every pytest folder.
test: setup
	$(MAKE) test-c
	$(MAKE) test-py

test-c:
	$(MAKE) -C protocol test
	$(MAKE) -C firmware/arduino_nano test
	$(MAKE) -C hil_tests build

# A hang anywhere cannot outlast CI: after 45 min pytest gets Ctrl-C (it prints what ran), then is killed.
# The 25 slowest tests are listed at the end (make test must stay under 20 min on 2 cores).
test-py:
	timeout --signal=INT --kill-after=60 2700 $(PYTEST) --durations=25

demo: setup
	$(MAKE) -C firmware/arduino_nano
	$(MAKE) -C hil_tests build
	$(VPY) -m hilrig.demo

bench: setup
	$(MAKE) -C firmware/arduino_nano
	$(MAKE) -C hil_tests build
	$(VPY) -m hilrig.bench all

clean:
	-$(MAKE) -C protocol clean
	-$(MAKE) -C firmware/arduino_nano clean
	-$(MAKE) -C hil_tests clean
	rm -rf $(VENV) .pytest_cache
