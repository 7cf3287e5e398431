#!/usr/bin/env bash
# What `make test` needs beyond the Python packages: FlightGear 2020.3 (Debian's `flightgear`), Xvfb,
# xauth and dbus for running it headless. Installs them with apt-get when run as root; otherwise
# prints the one command to run as root and fails. Then makes sure the project's dev extra is there.
set -euo pipefail

missing=()
command -v fgfs >/dev/null 2>&1 || [ -x /usr/games/fgfs ] || missing+=(flightgear)
command -v xvfb-run >/dev/null 2>&1 || missing+=(xvfb)
command -v xauth >/dev/null 2>&1 || missing+=(xauth)
command -v dbus-run-session >/dev/null 2>&1 || missing+=(dbus)

if [ ${#missing[@]} -gt 0 ]; then
    if [ "$(id -u)" -eq 0 ] && command -v apt-get >/dev/null 2>&1; then
        echo "test-deps: installing Debian packages: ${missing[*]} (about 2 minutes)"
        export DEBIAN_FRONTEND=noninteractive
        apt-get update -qq
        apt-get install -y -qq "${missing[@]}" >/dev/null
    else
        echo "test-deps: missing ${missing[*]}; run as root:" >&2
        echo "    apt-get update && apt-get install -y ${missing[*]}" >&2
        exit 1
    fi
fi

PY="${PY:-python3}"
if ! "$PY" -c "import pytest, hypothesis, mypy, ruff, jsonschema, yaml, pytest_timeout, stable_baselines3, supersuit, ray, flightgear_python" >/dev/null 2>&1; then
    echo "test-deps: installing the project's dev and ray extras"
    "$PY" -m pip install -q -e '.[dev,ray]'
fi
