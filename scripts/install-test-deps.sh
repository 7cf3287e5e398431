#!/usr/bin/env bash
# What `make test` needs: FlightGear 2020.3 (Debian's `flightgear`), Xvfb, xauth and dbus for running
# it headless, and the project with its dev and ray extras. The Debian packages are installed with
# apt-get when run as root (otherwise it prints the one command to run as root and fails), in the
# background while pip installs the project, so a fresh machine pays for the longer of the two only.
# Fails if pip pulled a CUDA build of torch (nvidia-* packages) instead of the CPU wheel.
set -euo pipefail

PY="${PY:-python3}"
missing=()
command -v fgfs >/dev/null 2>&1 || [ -x /usr/games/fgfs ] || missing+=(flightgear)
command -v xvfb-run >/dev/null 2>&1 || missing+=(xvfb)
command -v xauth >/dev/null 2>&1 || missing+=(xauth)
command -v dbus-run-session >/dev/null 2>&1 || missing+=(dbus)

apt_pid=""
if [ ${#missing[@]} -gt 0 ]; then
    if [ "$(id -u)" -eq 0 ] && command -v apt-get >/dev/null 2>&1; then
        echo "test-deps: installing Debian packages: ${missing[*]} (about 2 minutes, in the background)"
        export DEBIAN_FRONTEND=noninteractive
        log="${TMPDIR:-/tmp}/testbed-apt-$$.log"
        ( apt-get update -qq && apt-get install -y -qq "${missing[@]}" ) >"$log" 2>&1 &
        apt_pid=$!
    else
        echo "test-deps: missing ${missing[*]}; run as root:" >&2
        echo "    apt-get update && apt-get install -y ${missing[*]}" >&2
        exit 1
    fi
fi

# The installed project must be this checkout (a clean clone next to another checkout re-points the
# editable install here), with its C module built in it (a fresh clone at a path an earlier clone had
# looks installed but holds no build) and every test tool importable.
here="$(pwd -P)"
installed="$(cd / && "$PY" -c "import pathlib, testbed; print(pathlib.Path(testbed.__file__).resolve().parents[1])" 2>/dev/null || true)"
if [ "$installed" != "$here" ] || ! (cd / && "$PY" -c "import protocol.generic._rawcodec") >/dev/null 2>&1 \
        || ! "$PY" -c "import pytest, hypothesis, mypy, ruff, jsonschema, yaml, pytest_timeout, xdist, stable_baselines3, supersuit, ray, flightgear_python" >/dev/null 2>&1; then
    echo "test-deps: installing this checkout with its dev and ray extras (CPU torch wheel)"
    "$PY" -m pip install -q -e '.[dev,ray]' 2>&1 | grep -v -E '^(WARNING|DEPRECATION)' || true
    "$PY" -c "import testbed, xdist, ray" || { echo "test-deps: pip install -e '.[dev,ray]' failed" >&2; exit 1; }
fi
if "$PY" -m pip list 2>/dev/null | grep -q '^nvidia-'; then
    echo "test-deps: error: nvidia-* packages are installed: pip took a CUDA build of torch, not the CPU wheel" >&2
    exit 1
fi

if [ -n "$apt_pid" ]; then
    if ! wait "$apt_pid"; then
        echo "test-deps: apt-get install ${missing[*]} failed; its log: $log" >&2
        tail -5 "$log" >&2
        exit 1
    fi
    echo "test-deps: Debian packages installed"
fi
