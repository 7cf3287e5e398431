# `make test` is the project's test command: lint, type-check, then the whole suite.
PY ?= python3

.PHONY: test lint typecheck install

install:
	$(PY) -m pip install -e '.[dev]'

lint:
	$(PY) -m ruff check protocol fdm_server agents testbed tests bench

typecheck:
	$(PY) -m mypy

test: lint typecheck
	$(PY) -m pytest -q
