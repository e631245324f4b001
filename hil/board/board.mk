# hil/board/board.mk - the rig firmware and the simulated board (included by the Makefile).
#
#   make firmware               out/firmware/rig.elf + rig.hex (avr-gcc), prints flash/RAM use
#   make flash PORT=/dev/ttyACM0   writes rig.hex to an Uno with avrdude (bootloader, 115200)
#   make simboard               out/bin/simboard (libsimavr harness: firmware ELF <-> pty)
#   make board-test             tests/board: the firmware on the simulated board with the virtual rig
#                               (part of `make test`; the host's e2e tests need the same two builds)
#
# FW_DEFS adds compile-time options, e.g. make firmware FW_DEFS=-DFW_HBRIDGE_L298N=1

FW_OUT    := out/firmware
FW_ELF    := $(FW_OUT)/rig.elf
FW_HEX    := $(FW_OUT)/rig.hex
FW_SRCS   := $(wildcard firmware/*.c)
FW_HDRS   := $(wildcard firmware/*.h)
# Code generation flags: [avr] build_flags of platformio.ini (one place).
FW_AVR_FLAGS := $(shell awk '/^\[/{s=($$0=="[avr]")} s&&/^build_flags *=/{sub(/^build_flags *= */,"");print;c=1;next} s&&c&&/^[ \t]+/{print;next} {c=0}' platformio.ini)
FW_BUILD_ID  := $(shell git rev-parse --short=8 HEAD 2>/dev/null || echo 0)
FW_CFLAGS := $(FW_AVR_FLAGS) -std=gnu99 -Wall -Wextra -Werror -ffunction-sections -fdata-sections \
             -DFW_BUILD_ID=0x$(FW_BUILD_ID)UL $(FW_DEFS)
FW_LDFLAGS := -Wl,--gc-sections
PORT ?= /dev/ttyACM0

SIMBOARD_SRCS := $(wildcard hil/board/*.c)
SIMBOARD_HDRS := $(wildcard hil/board/*.h hil/common/*.h)
# the virtual rig (hil/plant, sim_c in double), when present
SB_PLANT_SRCS := $(wildcard hil/plant/*.c) $(wildcard sim_c/*.c)
SB_PLANT_HDRS := $(wildcard hil/plant/*.h) $(wildcard sim_c/*.h)
ifneq ($(wildcard hil/plant/plant.h),)
SIMBOARD_PLANT := -DHAVE_PLANT=1 -DSS_REAL_DOUBLE=1 -Ihil/plant -Isim_c $(SB_PLANT_SRCS)
endif

.PHONY: firmware flash simboard board-test

test: board-test
pytest-host: $(FW_HEX) $(OUT)/bin/simboard
demo: $(FW_HEX) $(OUT)/bin/simboard

board-test: setup $(FW_HEX) $(FW_OUT)/rig_wdt_test.elf $(OUT)/bin/simboard
	$(VENV)/bin/pytest -q tests/board

# test build: hangs once at 200 ms so that the watchdog resets it
$(FW_OUT)/rig_wdt_test.elf: $(FW_SRCS) $(FW_HDRS) $(FW_FLAGS_STAMP) | setup
	@mkdir -p $(@D)
	avr-gcc $(FW_CFLAGS) -DFW_TEST_WDT_HANG=1 -o $@ $(FW_SRCS) $(FW_LDFLAGS)

firmware: $(FW_HEX)
	@avr-size -C --mcu=atmega328p $(FW_ELF) 2>/dev/null || avr-size $(FW_ELF)

# rebuild when the flags (FW_DEFS, build id) change
FW_FLAGS_STAMP := $(FW_OUT)/cflags.txt
$(shell mkdir -p $(FW_OUT); echo '$(FW_CFLAGS)' | cmp -s - $(FW_FLAGS_STAMP) || echo '$(FW_CFLAGS)' > $(FW_FLAGS_STAMP))

$(FW_ELF): $(FW_SRCS) $(FW_HDRS) $(FW_FLAGS_STAMP) platformio.ini hil/board/board.mk | setup
	@mkdir -p $(@D)
	avr-gcc $(FW_CFLAGS) -o $@ $(FW_SRCS) $(FW_LDFLAGS)

$(FW_HEX): $(FW_ELF)
	avr-objcopy -O ihex -R .eeprom $< $@

flash: $(FW_HEX)
	avrdude -p m328p -c arduino -b 115200 -P $(PORT) -D -U flash:w:$(FW_HEX):i

simboard: $(OUT)/bin/simboard

$(OUT)/bin/simboard: $(SIMBOARD_SRCS) $(SIMBOARD_HDRS) $(SB_PLANT_SRCS) $(SB_PLANT_HDRS) firmware/pins.h hil/board/board.mk | setup
	@mkdir -p $(@D)
	$(CC) $(SIMAVR_CFLAGS) -Ifirmware $(SIMBOARD_PLANT) -o $@ $(SIMBOARD_SRCS) $(SIMAVR_LIBS) -lutil -lm
