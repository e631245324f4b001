# Front door of the project. `make test` installs what it needs on first use.
#
#   make setup         Debian packages, .venv/, offline PlatformIO core (tools/setup.sh)
#   make test          C tests on host (float and double) and on simulated ATmega328P,
#                      then the host Python tests (tests/host) when present
#   make ctest-native  C tests on the host only (native, native_double)
#   make ctest-avr     C tests on the simulated ATmega328P only (uno_sim)
#   make simavr-run    build out/bin/simavr_run (the simavr runner)
#   make bench         benchmarks (sim_c, HIL): tables on stdout, out/bench.json
#   make demo          simulate the rig and the 2-DOF drill string, then run
#                      experiments/stickslip_55rpm.toml on the simulated board (firmware +
#                      virtual rig, real time, ~20 s), record and plot it; then a HIL run of
#                      the 2-DOF string (experiments/hil_ds2_stickslip.toml, real time, ~45 s)
#                      checked against the host: figures and reports in out/demo/
#   make clean         remove build outputs (keeps .venv/ and .pio-core/)
#   make distclean     also remove .venv/ and .pio-core/

SHELL := /bin/bash
.DEFAULT_GOAL := test

include tools/pio.mk

OUT        := out
SETUP_STAMP := $(VENV)/.setup.stamp
C_ENVS     := -e native -e native_double -e uno_sim

# Re-run setup when its inputs change, or when the venv / core is gone.
SETUP_INPUTS := tools/setup.sh tools/requirements.txt \
                $(wildcard host/pyproject.toml host/setup.py host/setup.cfg \
                           host/*/_build*.py sim_c/*.c sim_c/*.h \
                           firmware/protocol.h hil/plant/*.c hil/plant/*.h)
ifeq ($(wildcard $(PIO_CORE_DIR)/packages/tool-scons/.piopm),)
SETUP_FORCE := FORCE
endif

.PHONY: setup test ctest ctest-native ctest-avr pytest-host simavr-run bench demo \
        clean distclean FORCE

setup: $(SETUP_STAMP)

$(SETUP_STAMP): $(SETUP_INPUTS) $(SETUP_FORCE)
	bash tools/setup.sh
	@touch $@

# ---- simavr runner ----------------------------------------------------------
SIMAVR_CFLAGS := -std=gnu99 -O2 -Wall -Wextra $(shell pkg-config --cflags simavr 2>/dev/null || echo -I/usr/include/simavr)
SIMAVR_LIBS   := $(shell pkg-config --libs simavr 2>/dev/null || echo -lsimavr) -lelf

simavr-run: $(OUT)/bin/simavr_run

$(OUT)/bin/simavr_run: hil/simavr_run/simavr_run.c $(wildcard hil/common/*.h)
	@mkdir -p $(@D)
	$(CC) $(SIMAVR_CFLAGS) -o $@ $< $(SIMAVR_LIBS)

# ---- tests -------------------------------------------------------------------
test: ctest pytest-host

ctest: setup $(OUT)/bin/simavr_run
	$(PIO) test $(C_ENVS)

ctest-native: setup
	$(PIO) test -e native -e native_double

ctest-avr: setup $(OUT)/bin/simavr_run
	$(PIO) test -e uno_sim

# pytest's exit code 5 (no test collected) is a failure like any other.
pytest-host: setup
	$(VENV)/bin/pytest -q tests/host

# ---- benchmarks and demo -----------------------------------------------------
bench: setup $(OUT)/bin/simavr_run
	$(VENV)/bin/python tools/bench/run_bench.py
	$(VENV)/bin/python tools/bench/hil_bench.py
	$(VENV)/bin/python tools/bench/gap_bench.py
	$(VENV)/bin/python tools/bench/gap_blind_bench.py
	$(VENV)/bin/python tools/bench/sweep_bench.py
	$(VENV)/bin/python tools/bench/host_memory.py
	$(VENV)/bin/python tools/bench/lossy_link.py

DEMO_EXP := experiments/stickslip_55rpm.toml
DEMO_RUN := $(OUT)/demo/stickslip_55rpm
DEMO_HIL := $(OUT)/demo/hil_ds2
DEMO_SWEEP := $(OUT)/demo/sweep_rig_rpm_7p5N
DEMO_BOARD_SWEEP := $(OUT)/demo/sweep_rig_force_board

# demo also needs $(FW_HEX), out/firmware/hil.elf and $(OUT)/bin/simboard: added in
# hil/board/board.mk (included below, so its variables are not yet defined here)
demo: setup
	$(VENV)/bin/stickslip simulate rig --duration 20 --out $(OUT)/demo/rig
	$(VENV)/bin/stickslip simulate ds2 --duration 200 --out $(OUT)/demo/ds2
	rm -rf $(DEMO_RUN)
	$(VENV)/bin/stickslip run $(DEMO_EXP) --sim --out $(DEMO_RUN)
	$(VENV)/bin/stickslip plot $(DEMO_RUN) --out $(DEMO_RUN).png
	rm -rf $(DEMO_HIL)
	$(VENV)/bin/stickslip hil experiments/hil_ds2_stickslip.toml --sim --out $(DEMO_HIL)
	rm -rf $(DEMO_SWEEP) $(DEMO_BOARD_SWEEP)
	$(VENV)/bin/stickslip sweep experiments/sweep_rig_rpm_7p5N.toml --host --out $(DEMO_SWEEP)
	$(VENV)/bin/stickslip sweep-plot $(DEMO_SWEEP)
	$(VENV)/bin/stickslip sweep experiments/sweep_rig_force_board.toml --sim --out $(DEMO_BOARD_SWEEP)
	$(VENV)/bin/stickslip sweep-plot $(DEMO_BOARD_SWEEP)
	rm -rf $(OUT)/demo/diag_run* $(OUT)/demo/diagnosis
	for i in 1 2 3 4 5 6; do $(VENV)/bin/stickslip run experiments/diag_run$$i.toml --sim \
	    --sim-effects hil/plant/examples/slow_servo.ini --out $(OUT)/demo/diag_run$$i || exit 1; done
	$(VENV)/bin/stickslip diagnose $(addprefix $(OUT)/demo/diag_run,1 2 3 4 5 6) \
	    --out $(OUT)/demo/diagnosis
	@echo "demo figures: $(OUT)/demo/rig.png $(OUT)/demo/ds2.png $(DEMO_RUN).png (recording $(DEMO_RUN)/)"
	@echo "HIL report: $(DEMO_HIL)/report.md"
	@echo "sweeps (bifurcation diagram, severity curve): $(DEMO_SWEEP)/figures/ (host model), $(DEMO_BOARD_SWEEP)/figures/ (simulated board)"
	@echo "gap diagnosis of the recordings made with a slow brake servo: $(OUT)/demo/diagnosis/report.md"

# ---- cleaning -------------------------------------------------------------------
clean:
	rm -rf .pio $(OUT) build
	find . \( -path ./.venv -o -path ./.pio-core -o -path ./.git \) -prune -o -name __pycache__ -type d -prune -exec rm -rf {} +

distclean: clean
	rm -rf $(VENV) $(PIO_CORE_DIR)

FORCE:
include hil/plant/plant.mk
include hil/board/board.mk
include tests/fuzz/fuzz.mk
