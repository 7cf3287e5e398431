"""``TESTBED_PURE_PYTHON=1`` runs the protocol tests with the C codec left unloaded.

Every test then runs on the generated Python path, except the tests of the C codec itself
(:data:`C_CODEC_TESTS`), which are reported as skipped with that reason: there is no C codec in
front of any section to test. Without the variable they run, and fail if the module was not built.
"""

from __future__ import annotations

import os

import pytest

from protocol._speedups.native import PURE_PYTHON_ENV

C_CODEC_TESTS = frozenset({"test_rawcodec.py", "test_rawcodec_input.py"})


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if not os.environ.get(PURE_PYTHON_ENV):
        return
    skip = pytest.mark.skip(reason=f"{PURE_PYTHON_ENV}=1: the C codec is not loaded")
    for item in items:
        if item.path.name in C_CODEC_TESTS:
            item.add_marker(skip)
