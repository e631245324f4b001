# tests/fuzz/fuzz.mk - the rig firmware's frame parser and command handler, fuzzed natively
# (libFuzzer, ASan, UBSan) against a reference model (tests/fuzz/README.md). Included by the
# Makefile; `make test` runs fuzz-short.
#
#   make fuzz-short                 the seeds replayed, then a deterministic libFuzzer run of
#                                   FUZZ_SHORT_RUNS inputs, 15-25 s (fails on any finding;
#                                   part of `make test`)
#   make fuzz FUZZ_SECONDS=900      as long as asked on FUZZ_JOBS cores (2), corpus kept in
#                                   out/fuzz/corpus; prints executions, exec/s, cov/ft, findings
#   make fuzz-selftest              builds with a deliberate bug: the fuzzer must report each
#   make fuzz-replay FUZZ_INPUT=f   replays inputs (files or directories) with the gcc build,
#                                   no libFuzzer (findings are saved in out/fuzz/findings/)

FUZZ_DIR   := tests/fuzz
FUZZ_OUT   := $(OUT)/fuzz
FUZZ_BIN   := $(FUZZ_OUT)/fuzz_rig
FUZZ_REPLAY := $(FUZZ_OUT)/replay_rig
FUZZ_SEEDS := $(FUZZ_OUT)/seeds
FUZZ_SEEDS_STAMP := $(FUZZ_OUT)/seeds.stamp
FUZZ_FINDINGS := $(FUZZ_OUT)/findings

# the rig image's sources that handle frames, commands and steps (the real files);
# uart, timebase, motor, encoder and force come from the host layer (hal.c)
FUZZ_FW_SRCS := $(addprefix firmware/,protocol.c params.c safety.c control.c telemetry.c \
                  state.c cobs.c crc16.c)
FUZZ_SRCS  := $(addprefix $(FUZZ_DIR)/,harness.c hal.c checker.c wire.c)
FUZZ_HDRS  := $(wildcard $(FUZZ_DIR)/*.h $(FUZZ_DIR)/shim/avr/*.h firmware/*.h)
FUZZ_DEPS  := $(FUZZ_SRCS) $(FUZZ_FW_SRCS) $(FUZZ_HDRS) $(FUZZ_DIR)/fuzz.mk \
              $(FUZZ_DIR)/coverage_ignore.txt $(FUZZ_DIR)/mutator.c
FUZZ_CFLAGS := -std=gnu99 -g -O1 -Wall -Wextra -Werror -I$(FUZZ_DIR)/shim -Ifirmware -I$(FUZZ_DIR)
# clang: params.c's EEPROM addresses count from a null pointer (GNU C, as on the AVR)
FUZZ_CLANG := clang $(FUZZ_CFLAGS) -Wno-null-pointer-arithmetic \
              -fsanitize-coverage-ignorelist=$(FUZZ_DIR)/coverage_ignore.txt \
              -fsanitize=fuzzer,address,undefined,float-cast-overflow -fno-sanitize-recover=all
FUZZ_GCC   := gcc $(FUZZ_CFLAGS) -fsanitize=address,undefined,float-cast-overflow \
              -fno-sanitize-recover=all
FUZZ_ARGS  := -max_len=1024 -timeout=10 -rss_limit_mb=2048 -print_final_stats=1
FUZZ_SUMMARY := bash $(FUZZ_DIR)/summary.sh
FUZZ_SHORT_RUNS ?= 8000
# address randomisation off: libFuzzer's mutations depend on addresses (its tables of
# comparisons), so that a fixed -seed repeats a run only without it
FUZZ_NO_ASLR := setarch $(shell uname -m) -R
FUZZ_SECONDS ?= 900
FUZZ_JOBS ?= 2

.PHONY: fuzz fuzz-short fuzz-selftest fuzz-replay fuzz-build

test: fuzz-short

fuzz-build: $(FUZZ_BIN) $(FUZZ_REPLAY) $(FUZZ_SEEDS_STAMP)

$(FUZZ_BIN): $(FUZZ_DEPS) | setup
	@mkdir -p $(@D)
	$(FUZZ_CLANG) -o $@ $(FUZZ_SRCS) $(FUZZ_DIR)/mutator.c $(FUZZ_FW_SRCS) -lm

# deliberately broken builds (FUZZ_SELFTEST_BUG in hal.c): 1 a wrong SET_FORCE ACK,
# 2 CAL_TARE accepted while the motor runs
$(FUZZ_OUT)/fuzz_selftest%: $(FUZZ_DEPS) | setup
	@mkdir -p $(@D)
	$(FUZZ_CLANG) -DFUZZ_SELFTEST_BUG=$* -o $@ $(FUZZ_SRCS) $(FUZZ_DIR)/mutator.c $(FUZZ_FW_SRCS) -lm

$(FUZZ_REPLAY): $(FUZZ_DEPS) $(FUZZ_DIR)/replay.c | setup
	@mkdir -p $(@D)
	$(FUZZ_GCC) -o $@ $(FUZZ_SRCS) $(FUZZ_DIR)/replay.c $(FUZZ_FW_SRCS) -lm

# the seed corpus, generated from protocol.h's commands (gen_seeds.c); seeds_single/:
# the one-command inputs only (what fuzz-selftest starts from)
$(FUZZ_SEEDS_STAMP): $(FUZZ_DIR)/gen_seeds.c $(FUZZ_DIR)/records.h firmware/protocol.h $(FUZZ_DIR)/fuzz.mk
	@mkdir -p $(FUZZ_OUT)
	$(CC) -std=c99 -O1 -Wall -Wextra -Werror -Ifirmware -I$(FUZZ_DIR) -o $(FUZZ_OUT)/gen_seeds $<
	rm -rf $(FUZZ_SEEDS) $(FUZZ_OUT)/seeds_single
	mkdir -p $(FUZZ_SEEDS) $(FUZZ_OUT)/seeds_single
	$(FUZZ_OUT)/gen_seeds $(FUZZ_SEEDS)
	cp $(FUZZ_SEEDS)/single_* $(FUZZ_OUT)/seeds_single/
	@touch $@

# The seeds through the gcc build first (a crash there needs no libFuzzer to reproduce),
# then a fixed-seed, fixed-length libFuzzer run from a fresh corpus.
fuzz-short: $(FUZZ_BIN) $(FUZZ_REPLAY) $(FUZZ_SEEDS_STAMP)
	timeout 60 $(FUZZ_REPLAY) $(FUZZ_SEEDS) 2>$(FUZZ_OUT)/replay.log || { tail -40 $(FUZZ_OUT)/replay.log; exit 1; }
	rm -rf $(FUZZ_OUT)/short && mkdir -p $(FUZZ_OUT)/short $(FUZZ_FINDINGS)
	touch $(FUZZ_OUT)/short.start; t0=$$(date +%s); \
	timeout 120 $(FUZZ_NO_ASLR) $(FUZZ_BIN) -seed=1 -runs=$(FUZZ_SHORT_RUNS) $(FUZZ_ARGS) \
	    -artifact_prefix=$(FUZZ_FINDINGS)/ $(FUZZ_OUT)/short $(FUZZ_SEEDS) >$(FUZZ_OUT)/short.log 2>&1; \
	  status=$$?; t=$$(( $$(date +%s) - t0 )); \
	  timeout 120 $(FUZZ_BIN) -runs=0 $(FUZZ_OUT)/short >$(FUZZ_OUT)/short_cov.log 2>&1; \
	  $(FUZZ_SUMMARY) $(FUZZ_OUT)/short.log $$status $$t $(FUZZ_FINDINGS) \
	    $(FUZZ_OUT)/short.start $(FUZZ_REPLAY) $(FUZZ_OUT)/short_cov.log

# -ignore_crashes: the run goes on after a finding and collects them all
fuzz: $(FUZZ_BIN) $(FUZZ_REPLAY) $(FUZZ_SEEDS_STAMP)
	mkdir -p $(FUZZ_OUT)/corpus $(FUZZ_FINDINGS)
	touch $(FUZZ_OUT)/fuzz.start; t0=$$(date +%s); \
	timeout $$(( $(FUZZ_SECONDS) + 300 )) $(FUZZ_BIN) -fork=$(FUZZ_JOBS) -ignore_crashes=1 \
	    -max_total_time=$(FUZZ_SECONDS) $(FUZZ_ARGS) -artifact_prefix=$(FUZZ_FINDINGS)/ \
	    $(FUZZ_OUT)/corpus $(FUZZ_SEEDS) >$(FUZZ_OUT)/fuzz.log 2>&1; \
	  status=$$?; t=$$(( $$(date +%s) - t0 )); \
	  timeout 300 $(FUZZ_BIN) -runs=0 $(FUZZ_OUT)/corpus >$(FUZZ_OUT)/fuzz_cov.log 2>&1; \
	  $(FUZZ_SUMMARY) $(FUZZ_OUT)/fuzz.log $$status $$t $(FUZZ_FINDINGS) \
	    $(FUZZ_OUT)/fuzz.start $(FUZZ_REPLAY) $(FUZZ_OUT)/fuzz_cov.log

# Each broken build must be reported, with the checker's message, from the one-command seeds.
# Findings in the firmware itself may come too: -ignore_crashes goes on after them, and the
# run passes when one of its findings (replayed) carries the deliberate bug's message.
FUZZ_SELFTEST_RUNS ?= 5000
fuzz-selftest: $(FUZZ_OUT)/fuzz_selftest1 $(FUZZ_OUT)/fuzz_selftest2 $(FUZZ_SEEDS_STAMP)
	@for t in "1:SET_FORCE: ACK payload" "2:CAL_TARE: ACKed while the motor"; do \
	  bug=$${t%%:*}; msg=$${t#*:}; dir=$(FUZZ_OUT)/selftest$$bug; bin=$(FUZZ_OUT)/fuzz_selftest$$bug; \
	  rm -rf $$dir && mkdir -p $$dir/corpus $$dir/findings; \
	  timeout 300 $(FUZZ_NO_ASLR) $$bin -fork=1 -ignore_crashes=1 -seed=1 -runs=$(FUZZ_SELFTEST_RUNS) \
	      $(FUZZ_ARGS) \
	      -artifact_prefix=$$dir/findings/ $$dir/corpus $(FUZZ_OUT)/seeds_single >$$dir/log 2>&1; \
	  hits=0; for f in $$dir/findings/crash-*; do \
	    [ -f "$$f" ] && $$bin "$$f" 2>&1 | grep -q "fuzz checker: $$msg" && hits=$$((hits + 1)); done; \
	  if [ $$hits -eq 0 ]; then echo "fuzz-selftest: bug $$bug NOT found (see $$dir/log)"; exit 1; fi; \
	  echo "fuzz-selftest: bug $$bug found: $$hits of $$(ls $$dir/findings | wc -l) findings in" \
	       "$$(grep -o '^#[0-9]*' $$dir/log | tail -1 | tr -d '#') executions say \"$$msg\""; done

fuzz-replay: $(FUZZ_REPLAY)
	timeout 600 $(FUZZ_REPLAY) $(FUZZ_INPUT)
