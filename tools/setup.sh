#!/usr/bin/env bash
# tools/setup.sh - install everything the build and the tests need, offline-safe.
#
# Idempotent and fast when everything is already there. Steps:
#   1. Debian packages (apt-get update + install only when something is missing)
#   2. Python venv at .venv/ with the pinned packages of tools/requirements.txt
#   3. offline PlatformIO core at .pio-core/ with a local tool-scons package
#      (PlatformIO's own registry is never contacted: it hangs on these machines)
#   4. hook: editable install of the host Python package (host/), once it exists
#
# Environment: PYTHON=/path/to/python3 to choose the interpreter of the venv
# (default: Debian's /usr/bin/python3 when present).
set -euo pipefail

cd "$(dirname "$0")/.."
ROOT="$(pwd)"
VENV="$ROOT/.venv"
CORE="$ROOT/.pio-core"
REQ="$ROOT/tools/requirements.txt"

log() { printf '[setup] %s\n' "$*"; }

trap 'log "FAILED (line $LINENO): $BASH_COMMAND"' ERR

# sha256 over the given files that exist (name + content)
hash_files() {
    local f
    for f in "$@"; do
        if [ -f "$f" ]; then printf '%s\n' "$f"; cat "$f"; fi
    done | sha256sum | cut -d' ' -f1
}

# ---------------------------------------------------------------- 1. apt ----
APT_PKGS=(gcc-avr avr-libc binutils-avr avrdude simavr libsimavr-dev libelf-dev
          pkg-config build-essential python3 python3-venv python3-dev
          clang libclang-rt-14-dev)

missing=()
installed="$(dpkg-query -W -f='${Package} ${db:Status-Abbrev}\n' "${APT_PKGS[@]}" 2>/dev/null || true)"
for p in "${APT_PKGS[@]}"; do
    if ! grep -qE "^${p} ii" <<<"$installed"; then
        missing+=("$p")
    fi
done
if [ "${#missing[@]}" -gt 0 ]; then
    SUDO=""
    if [ "$(id -u)" -ne 0 ]; then
        if command -v sudo >/dev/null 2>&1; then SUDO="sudo"; else
            log "ERROR: missing Debian packages (${missing[*]}) and not root (no sudo)"; exit 1
        fi
    fi
    log "apt: missing ${missing[*]}"
    log "apt-get update"
    $SUDO apt-get update -q
    log "apt-get install ${missing[*]}"
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -q --no-install-recommends "${missing[@]}"
else
    log "apt: all ${#APT_PKGS[@]} packages present"
fi

# --------------------------------------------------------------- 2. venv ----
if [ -z "${PYTHON:-}" ]; then
    if [ -x /usr/bin/python3 ]; then PYTHON=/usr/bin/python3; else PYTHON="$(command -v python3)"; fi
fi
venv_ok() {
    [ -x "$VENV/bin/python" ] && "$VENV/bin/python" -c 'import sys' >/dev/null 2>&1 || return 1
    # scripts carry absolute shebangs: a venv moved with its checkout is broken
    if [ -f "$VENV/bin/pip" ] && [ "$(head -c 200 "$VENV/bin/pip" | head -n 1)" != "#!$VENV/bin/python3" ] \
        && [ "$(head -c 200 "$VENV/bin/pip" | head -n 1)" != "#!$VENV/bin/python" ]; then
        return 1
    fi
}
if ! venv_ok; then
    log "creating venv $VENV with $PYTHON ($("$PYTHON" --version 2>&1))"
    rm -rf "$VENV"
    "$PYTHON" -m venv "$VENV"
fi
req_hash="$(hash_files "$REQ")"
if [ "$(cat "$VENV/.requirements.sha256" 2>/dev/null || true)" != "$req_hash" ]; then
    log "pip install -r tools/requirements.txt"
    "$VENV/bin/pip" install -q --disable-pip-version-check -r "$REQ"
    echo "$req_hash" >"$VENV/.requirements.sha256"
else
    log "venv: requirements up to date"
fi

# ------------------------------------------------- 3. offline PlatformIO ----
# PlatformIO runs SCons from its core package `platformio/tool-scons`
# (~4.41101.0 for PlatformIO 6.2.0). We provide it locally: a package folder
# whose scons.py runs the SCons that pip installed into the venv. The .piopm
# metadata must name the owner "platformio", otherwise PlatformIO does not
# recognise the package and tries its registry (which hangs here).
SCONS_PKG="$CORE/packages/tool-scons"
SCONS_VERSION="4.41101.0"
write_if_changed() {  # path content
    if [ ! -f "$1" ] || [ "$(cat "$1")" != "$2" ]; then
        printf '%s\n' "$2" >"$1"
        log "wrote ${1#"$ROOT"/}"
    fi
}
mkdir -p "$SCONS_PKG" "$CORE/platforms"
write_if_changed "$SCONS_PKG/package.json" \
"{
  \"name\": \"tool-scons\",
  \"version\": \"$SCONS_VERSION\",
  \"description\": \"SCons from the project venv (local stand-in for the registry package)\",
  \"system\": \"*\"
}"
write_if_changed "$SCONS_PKG/scons.py" \
"import sys
import SCons.Script
sys.exit(SCons.Script.main())"
write_if_changed "$SCONS_PKG/.piopm" \
"{\"type\": \"tool\", \"name\": \"tool-scons\", \"version\": \"$SCONS_VERSION\", \"spec\": {\"owner\": \"platformio\", \"id\": null, \"name\": \"tool-scons\", \"requirements\": null, \"uri\": null}}"
# PlatformIO records symlink:// packages with the absolute project dir they
# were installed from: drop records of another checkout (moved/copied repo).
for link in "$CORE"/platforms/*.pio-link .pio/libdeps/*/*.pio-link; do
    if [ -f "$link" ] && ! grep -qF "\"cwd\": \"$ROOT\"" "$link"; then
        log "removing stale ${link#"$ROOT"/} (installed from another directory)"
        rm -f "$link"
    fi
done
log "pio core: $CORE (tool-scons $SCONS_VERSION local)"

# ----------------------------------------------- 4. host package (hook) ----
# >>> HOOK: host Python package. Editable install of host/ into the venv.
# Python sources are live (editable); re-run only when the packaging files or
# the C sources its cffi extensions are built from (sim_c/, firmware/protocol.h, hil/plant/,
# host build scripts) change.
if [ -f host/pyproject.toml ] || [ -f host/setup.py ]; then
    shopt -s nullglob
    host_hash="$(hash_files host/pyproject.toml host/setup.py host/setup.cfg \
                 host/*/_build*.py sim_c/*.c sim_c/*.h firmware/protocol.h \
                 hil/plant/*.c hil/plant/*.h)"
    shopt -u nullglob
    if [ "$(cat "$VENV/.host.sha256" 2>/dev/null || true)" != "$host_hash" ]; then
        log "pip install --no-build-isolation -e host"
        "$VENV/bin/pip" install -q --disable-pip-version-check --no-build-isolation -e host
        echo "$host_hash" >"$VENV/.host.sha256"
    else
        log "host package: installed (editable), packaging unchanged"
    fi
fi
# <<< HOOK

log "done"
