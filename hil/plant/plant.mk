# The virtual rig's plant (hil/plant) and its tests (tests/plant), built natively.
# Included from the top Makefile; `make test` runs plant-test.
#
#   make plant-test    tests/plant in float and in double ss_real
#   make plant-bench   ns per plant_step (double build, -O2)

PLANT_OUT    := $(OUT)/plant
PLANT_CC     ?= $(CC)
PLANT_CFLAGS := -std=c99 -O2 -Wall -Wextra -Wshadow -Isim_c -Ihil/plant -Itests/c/unity_lite
PLANT_SRCS   := $(wildcard sim_c/*.c) hil/plant/plant.c hil/plant/effects.c hil/plant/effects_file.c
PLANT_HDRS   := $(wildcard sim_c/*.h) $(wildcard hil/plant/*.h)
PLANT_TEST   := tests/plant/test_plant.c tests/c/unity_lite/unity.c

.PHONY: plant-test plant-bench

test: plant-test

$(PLANT_OUT)/test_plant_float: $(PLANT_SRCS) $(PLANT_HDRS) $(PLANT_TEST)
	@mkdir -p $(@D)
	$(PLANT_CC) $(PLANT_CFLAGS) -o $@ $(PLANT_SRCS) $(PLANT_TEST) -lm

$(PLANT_OUT)/test_plant_double: $(PLANT_SRCS) $(PLANT_HDRS) $(PLANT_TEST)
	@mkdir -p $(@D)
	$(PLANT_CC) $(PLANT_CFLAGS) -DSS_REAL_DOUBLE=1 -o $@ $(PLANT_SRCS) $(PLANT_TEST) -lm

$(PLANT_OUT)/bench_plant: $(PLANT_SRCS) $(PLANT_HDRS) tests/plant/bench_plant.c
	@mkdir -p $(@D)
	$(PLANT_CC) $(PLANT_CFLAGS) -DSS_REAL_DOUBLE=1 -o $@ $(PLANT_SRCS) tests/plant/bench_plant.c -lm

plant-test: $(PLANT_OUT)/test_plant_float $(PLANT_OUT)/test_plant_double
	$(PLANT_OUT)/test_plant_float
	$(PLANT_OUT)/test_plant_double

plant-bench: $(PLANT_OUT)/bench_plant
	$(PLANT_OUT)/bench_plant
