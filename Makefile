# `make test` is the project's test command: what the tests need (FlightGear, Xvfb, dbus; the dev
# extra), lint, type-check, the whole suite, then the protocol tests once more without the C modules.
# `make test-fast` is the quick loop: lint and the tests that start no process and need no FlightGear.
# Both run the tests on JOBS pytest-xdist workers; the FlightGear tests stay together on one of them
# (tests/conftest.py), so one FlightGear runs at a time and the navigation cache is built once.
PY ?= python3
JOBS ?= 2
XDIST = -n $(JOBS) --dist loadgroup
export PATH := /usr/games:$(PATH)

.PHONY: test test-fast test-deps lint typecheck install

install:
	$(PY) -m pip install -e '.[dev]'

test-deps:
	PY=$(PY) bash scripts/install-test-deps.sh

lint:
	$(PY) -m ruff check protocol fdm_server agents testbed bench scripts tests setup.py

typecheck:
	$(PY) -m mypy

test: test-deps lint typecheck
	$(PY) -m pytest -q $(XDIST)
	TESTBED_PURE_PYTHON=1 $(PY) -m pytest -q $(XDIST) -p no:cacheprovider tests/protocol -m "not c_codec"

test-fast: lint
	$(PY) -m pytest -q $(XDIST) -m "not process and not flightgear"
