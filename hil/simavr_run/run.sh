#!/bin/sh
# Runs out/bin/simavr_run, building it first when it is missing or older than
# its source (so `pio test -e uno_sim` also works without `make` before it).
set -e
root="$(cd "$(dirname "$0")/../.." && pwd)"
bin="$root/out/bin/simavr_run"
if [ ! -x "$bin" ] || [ "$root/hil/simavr_run/simavr_run.c" -nt "$bin" ]; then
    make -s -C "$root" simavr-run >&2
fi
exec "$bin" "$@"
