"""The tests of the C codec itself are marked ``c_codec``.

``make test`` runs ``tests/protocol`` a second time with ``TESTBED_PURE_PYTHON=1`` (the C codec left
unloaded) and ``-m "not c_codec"``: every other test then runs on the generated Python path, and
there is no C codec to test. In every other run they run, and fail if the module was not built.
"""

from __future__ import annotations

import pytest

C_CODEC_TESTS = frozenset({"test_rawcodec.py", "test_rawcodec_input.py"})


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if item.path.name in C_CODEC_TESTS:
            item.add_marker(pytest.mark.c_codec)
