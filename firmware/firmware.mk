# Firmware build and test targets. From the repository root:
#   make -f firmware/firmware.mk build | host-test | harness | mpy-check | mpy-test | test
#   make -f firmware/firmware.mk flash-arduino PORT=/dev/carmi-board
#   make -f firmware/firmware.mk flash-micropython PORT=/dev/carmi-board
# Outputs go to build/ (git-ignored). Debian packages needed: firmware/apt.txt.
FW := $(abspath $(dir $(lastword $(MAKEFILE_LIST))))
ROOT := $(abspath $(FW)/..)
BUILD := $(ROOT)/build
PY ?= $(ROOT)/.venv/bin/python
MPY_CROSS ?= $(ROOT)/.venv/bin/mpy-cross
PORT ?= /dev/carmi-board
# s: a flash that has not finished by then has hung (a port that answers nothing); a Mega's
# 256 KiB at 115200 Bd takes well under a minute
FLASH_TIMEOUT_S ?= 120
include $(FW)/port-check.mk
ARDUINO_SRC := $(wildcard $(FW)/arduino/*.ino $(FW)/arduino/*.cpp $(FW)/arduino/*.h)
MPY_SRC := $(wildcard $(FW)/micropython/*.py)
MPY_TEST_SRC := $(wildcard $(FW)/micropython/test/*.py)
HOST_CXX := g++ -std=c++11 -Wall -Wextra -Werror -O1 -g -fsanitize=address,undefined
SIMAVR_LIBS := $(shell pkg-config --cflags --libs simavr simavrparts 2>/dev/null) -lelf

.PHONY: all build gen gen-check host-test harness mpy-check mpy-test test flash-arduino \
	flash-micropython clean

all: build host-test harness mpy-check

gen:
	$(PY) $(FW)/tools/gen_proto.py
	$(PY) $(FW)/tools/make_vectors.py

gen-check:
	$(PY) $(FW)/tools/gen_proto.py --check

# Two ELFs: the real board, and the emulated one with the simavr 1.6 work-arounds.
build: $(BUILD)/arduino/mega/carmi_board.hex $(BUILD)/arduino/simavr/carmi_board.elf

$(BUILD)/arduino/mega/carmi_board.hex: $(ARDUINO_SRC)
	mkdir -p $(BUILD)
	$(MAKE) -s -C $(FW)/arduino OBJDIR=$(BUILD)/arduino/mega SIMAVR=0 >$(BUILD)/arduino-mega.log 2>&1 \
		|| (cat $(BUILD)/arduino-mega.log; exit 1)

$(BUILD)/arduino/simavr/carmi_board.elf: $(ARDUINO_SRC)
	mkdir -p $(BUILD)
	$(MAKE) -s -C $(FW)/arduino OBJDIR=$(BUILD)/arduino/simavr SIMAVR=1 >$(BUILD)/arduino-simavr.log 2>&1 \
		|| (cat $(BUILD)/arduino-simavr.log; exit 1)

$(BUILD)/host/vectors_gen.h: $(ROOT)/schemas/serial_vectors.json $(FW)/tools/gen_proto.py
	$(PY) $(FW)/tools/gen_proto.py --host-vectors $@

$(BUILD)/host/test_vectors: $(FW)/host/test_vectors.cpp $(FW)/arduino/carmi_proto.cpp \
		$(FW)/arduino/carmi_proto.h $(FW)/arduino/carmi_proto_gen.h $(BUILD)/host/vectors_gen.h
	$(HOST_CXX) -I$(FW)/arduino -I$(BUILD)/host $(FW)/host/test_vectors.cpp \
		$(FW)/arduino/carmi_proto.cpp -o $@

$(BUILD)/host/test_board_logic: $(FW)/host/test_board_logic.cpp $(FW)/arduino/board_logic.cpp \
		$(FW)/arduino/board_logic.h
	mkdir -p $(BUILD)/host
	$(HOST_CXX) -I$(FW)/arduino $(FW)/host/test_board_logic.cpp $(FW)/arduino/board_logic.cpp -o $@

host-test: gen-check $(BUILD)/host/test_vectors $(BUILD)/host/test_board_logic
	$(BUILD)/host/test_vectors
	$(BUILD)/host/test_board_logic

harness: $(BUILD)/carmi_harness

$(BUILD)/carmi_harness: $(FW)/harness/carmi_harness.c
	mkdir -p $(BUILD)
	gcc -O2 -Wall -Wextra -Werror -o $@ $< $(SIMAVR_LIBS) -lpthread -lutil

mpy-check: $(MPY_SRC) $(MPY_TEST_SRC)
	mkdir -p $(BUILD)/mpy/test
	for f in $(MPY_SRC); do $(MPY_CROSS) -o $(BUILD)/mpy/$$(basename $$f .py).mpy $$f || exit 1; done
	for f in $(MPY_TEST_SRC); do $(MPY_CROSS) -o $(BUILD)/mpy/test/$$(basename $$f .py).mpy $$f || exit 1; done
	@echo "mpy-cross: $(words $(MPY_SRC) $(MPY_TEST_SRC)) files compiled"

$(FW)/micropython/test/node_modules: $(FW)/micropython/test/package.json
	cd $(FW)/micropython/test && npm install --no-audit --no-fund
	touch $@

mpy-test: $(FW)/micropython/test/node_modules
	node $(FW)/micropython/test/run_tests.mjs

test: host-test harness build mpy-check mpy-test
	$(ROOT)/.venv/bin/pytest -q $(ROOT)/tests/test_firmware_*.py $(ROOT)/tests/test_serial_*.py

# Real hardware (the tests run these only with make -n). `timeout` ends a flash that hangs
# (exit 124) with one line saying so.
HUNG = || { rc=$$?; [ $$rc -ne 124 ] || echo "$(1): no answer from $(PORT) in $(FLASH_TIMEOUT_S) s: is it the board? (FLASH_TIMEOUT_S=...)" >&2; exit $$rc; }

flash-arduino: $(BUILD)/arduino/mega/carmi_board.hex
	timeout $(FLASH_TIMEOUT_S) avrdude -p atmega2560 -c wiring -P $(PORT) -b 115200 -D -U flash:w:$<:i \
		$(call HUNG,avrdude)

flash-micropython: mpy-check
	timeout $(FLASH_TIMEOUT_S) $(ROOT)/.venv/bin/mpremote connect $(PORT) fs cp $(MPY_SRC) : + reset \
		$(call HUNG,mpremote)

clean:
	rm -rf $(BUILD)/arduino $(BUILD)/host $(BUILD)/mpy $(BUILD)/carmi_harness
