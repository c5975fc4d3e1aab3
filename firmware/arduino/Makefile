# arduino-mk build of the sketch; use firmware/firmware.mk (it sets OBJDIR and SIMAVR).
TARGET = carmi_board
BOARD_TAG = mega
BOARD_SUB = atmega2560
ARDUINO_DIR = /usr/share/arduino
ARDMK_DIR = /usr/share/arduino
AVR_TOOLS_DIR = /usr
ARDUINO_LIBS =
MONITOR_PORT ?= /dev/carmi-board
CXXFLAGS += -DDECIMAL_DIG=__DECIMAL_DIG__ -Wall
ifeq ($(SIMAVR),1)
CPPFLAGS += -DCARMI_SIMAVR
endif
include /usr/share/arduino/Arduino.mk
