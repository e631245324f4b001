# hil/board/board.mk - the firmware images and the simulated board (included by the Makefile).
#
#   make firmware               out/firmware/rig.elf + rig.hex and hil.elf + hil.hex (avr-gcc),
#                               prints flash/RAM use of both
#   make flash PORT=/dev/ttyACM0   writes rig.hex to an Uno with avrdude (bootloader, 115200)
#   make flash-hil PORT=...     writes hil.hex instead
#   make simboard               out/bin/simboard (libsimavr harness: firmware ELF <-> pty)
#   make board-test             tests/board: the firmware on the simulated board with the virtual rig
#                               (part of `make test`; the host's e2e tests need the same two builds)
#
# FW_DEFS adds compile-time options, e.g. make firmware FW_DEFS=-DFW_HBRIDGE_L298N=1

FW_OUT    := out/firmware
FW_ELF    := $(FW_OUT)/rig.elf
FW_HEX    := $(FW_OUT)/rig.hex
HIL_ELF   := $(FW_OUT)/hil.elf
HIL_HEX   := $(FW_OUT)/hil.hex
# One source tree, two images: the rig's I/O modules stay out of the HIL image
# (rig I/O + sim_c do not fit the 32 KB part), hil.c out of the rig image.
FW_RIG_ONLY := firmware/control.c firmware/encoder.c firmware/force.c firmware/motor.c
FW_HIL_ONLY := firmware/hil.c
FW_SRCS   := $(filter-out $(FW_HIL_ONLY),$(wildcard firmware/*.c))
FW_HDRS   := $(wildcard firmware/*.h)
HIL_SRCS  := $(filter-out $(FW_RIG_ONLY),$(wildcard firmware/*.c)) $(wildcard sim_c/*.c)
HIL_HDRS  := $(FW_HDRS) $(wildcard sim_c/*.h)
# Code generation flags: [avr] build_flags of platformio.ini (one place).
FW_AVR_FLAGS := $(shell awk '/^\[/{s=($$0=="[avr]")} s&&/^build_flags *=/{sub(/^build_flags *= */,"");print;c=1;next} s&&c&&/^[ \t]+/{print;next} {c=0}' platformio.ini)
FW_BUILD_ID  := $(shell git rev-parse --short=8 HEAD 2>/dev/null || echo 0)
FW_CFLAGS := $(FW_AVR_FLAGS) -std=gnu99 -Wall -Wextra -Werror -ffunction-sections -fdata-sections \
             -DFW_BUILD_ID=0x$(FW_BUILD_ID)UL $(FW_DEFS)
FW_LDFLAGS := -Wl,--gc-sections
# The N-DOF string's largest N (sim_c arrays): what the 2 KB of RAM holds with
# a safe stack margin (measured, firmware/README.md).
HIL_MAX_DOF ?= 8
HIL_CFLAGS := $(FW_CFLAGS) -DFW_BUILD_HIL=1 -Isim_c -DSS_MAX_DOF=$(HIL_MAX_DOF)
PORT ?= /dev/ttyACM0

SIMBOARD_SRCS := $(wildcard hil/board/*.c)
SIMBOARD_HDRS := $(wildcard hil/board/*.h hil/common/*.h)
# the virtual rig (hil/plant, sim_c in double), when present
SB_PLANT_SRCS := $(wildcard hil/plant/*.c) $(wildcard sim_c/*.c)
SB_PLANT_HDRS := $(wildcard hil/plant/*.h) $(wildcard sim_c/*.h)
ifneq ($(wildcard hil/plant/plant.h),)
SIMBOARD_PLANT := -DHAVE_PLANT=1 -DSS_REAL_DOUBLE=1 -Ihil/plant -Isim_c $(SB_PLANT_SRCS)
endif

.PHONY: firmware flash flash-hil simboard board-test

test: board-test
pytest-host: $(FW_HEX) $(FW_OUT)/rig_proto_test.elf $(FW_OUT)/rig_wdt_test.elf $(HIL_HEX) \
             $(FW_OUT)/hil_perturbed.elf $(OUT)/bin/simboard
demo: $(FW_HEX) $(HIL_HEX) $(OUT)/bin/simboard
bench: $(HIL_HEX) $(OUT)/bin/simboard

board-test: setup $(FW_HEX) $(FW_OUT)/rig_wdt_test.elf $(HIL_HEX) $(FW_OUT)/hil_perturbed.elf $(OUT)/bin/simboard
	$(VENV)/bin/pytest -q tests/board

# test build: hangs once at 3 s (in the middle of a run) so that the watchdog resets it
$(FW_OUT)/rig_wdt_test.elf: $(FW_SRCS) $(FW_HDRS) $(FW_FLAGS_STAMP) | setup
	@mkdir -p $(@D)
	avr-gcc $(FW_CFLAGS) -DFW_TEST_WDT_HANG=3000 -o $@ $(FW_SRCS) $(FW_LDFLAGS)

# test build: reports protocol version 99, so that the host's version check can be seen to fire
$(FW_OUT)/rig_proto_test.elf: $(FW_SRCS) $(FW_HDRS) $(FW_FLAGS_STAMP) | setup
	@mkdir -p $(@D)
	avr-gcc $(FW_CFLAGS) -DFW_TEST_PROTOCOL=99 -o $@ $(FW_SRCS) $(FW_LDFLAGS)

firmware: $(FW_HEX) $(HIL_HEX)
	@for e in $(FW_ELF) $(HIL_ELF); do echo "$$e:"; \
	  avr-size -C --mcu=atmega328p $$e 2>/dev/null || avr-size $$e; done

# rebuild when the flags (FW_DEFS, HIL_MAX_DOF, build id) change
FW_FLAGS_STAMP := $(FW_OUT)/cflags.txt
$(shell mkdir -p $(FW_OUT); echo '$(HIL_CFLAGS)' | cmp -s - $(FW_FLAGS_STAMP) || echo '$(HIL_CFLAGS)' > $(FW_FLAGS_STAMP))

$(FW_ELF): $(FW_SRCS) $(FW_HDRS) $(FW_FLAGS_STAMP) platformio.ini hil/board/board.mk | setup
	@mkdir -p $(@D)
	avr-gcc $(FW_CFLAGS) -o $@ $(FW_SRCS) $(FW_LDFLAGS)

$(HIL_ELF): $(HIL_SRCS) $(HIL_HDRS) $(FW_FLAGS_STAMP) platformio.ini hil/board/board.mk | setup
	@mkdir -p $(@D)
	avr-gcc $(HIL_CFLAGS) -o $@ $(HIL_SRCS) $(FW_LDFLAGS)

# test build: the main stiffness of each model x 1.01, which the host's comparison must catch
$(FW_OUT)/hil_perturbed.elf: $(HIL_SRCS) $(HIL_HDRS) $(FW_FLAGS_STAMP) hil/board/board.mk | setup
	@mkdir -p $(@D)
	avr-gcc $(HIL_CFLAGS) -DFW_HIL_PERTURB=1.01 -o $@ $(HIL_SRCS) $(FW_LDFLAGS)

$(FW_OUT)/%.hex: $(FW_OUT)/%.elf
	avr-objcopy -O ihex -R .eeprom $< $@

flash: $(FW_HEX)
	avrdude -p m328p -c arduino -b 115200 -P $(PORT) -D -U flash:w:$(FW_HEX):i

flash-hil: $(HIL_HEX)
	avrdude -p m328p -c arduino -b 115200 -P $(PORT) -D -U flash:w:$(HIL_HEX):i

simboard: $(OUT)/bin/simboard

$(OUT)/bin/simboard: $(SIMBOARD_SRCS) $(SIMBOARD_HDRS) $(SB_PLANT_SRCS) $(SB_PLANT_HDRS) firmware/pins.h hil/board/board.mk | setup
	@mkdir -p $(@D)
	$(CC) $(SIMAVR_CFLAGS) -Ifirmware $(SIMBOARD_PLANT) -o $@ $(SIMBOARD_SRCS) $(SIMAVR_LIBS) -lutil -lm
