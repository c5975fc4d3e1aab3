# Included by the Makefile and firmware/firmware.mk: a flash goal refuses a missing or absent
# serial port before anything runs. Given no port avrdude reads "-P -b 115200" as port "-b"
# ("cannot open port -b"); given one that is gone it prints ioctl errors; both then wait
# until killed. $(error) is one line and exit 2.
FLASH_GOALS := $(filter flash-arduino flash-micropython,$(MAKECMDGOALS))
ifneq ($(FLASH_GOALS),)
ifeq ($(strip $(PORT)),)
$(error PORT is empty: name the board's serial port, e.g. make $(firstword $(FLASH_GOALS)) PORT=/dev/carmi-board)
endif
ifeq ($(wildcard $(PORT)),)
$(error no serial port $(PORT): plug the board in (deploy/udev/99-carmi-board.rules names it /dev/carmi-board) or give PORT=/dev/ttyACM0)
endif
endif
