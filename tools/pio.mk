# tools/pio.mk - how this project runs PlatformIO offline (included by the Makefile).
#
# Per-repo core dir (git-ignored) holding the local tool-scons package written
# by tools/setup.sh; no telemetry, no update checks, no pruning. The local
# dev-platforms of tools/pio/ mean no package ever comes from the registry,
# which hangs here: keep `timeout` in front of every pio command.

PIO_CORE_DIR ?= $(CURDIR)/.pio-core
VENV         ?= $(CURDIR)/.venv
PIO_TIMEOUT  ?= 1200

export PLATFORMIO_CORE_DIR := $(PIO_CORE_DIR)
export PLATFORMIO_SETTING_ENABLE_TELEMETRY := No
export PLATFORMIO_SETTING_CHECK_PLATFORMIO_INTERVAL := 3650
export PLATFORMIO_SETTING_CHECK_PRUNE_SYSTEM_THRESHOLD := 0

PIO := timeout $(PIO_TIMEOUT) $(VENV)/bin/pio
