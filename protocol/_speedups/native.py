"""The one loader of the optional C modules (``setup.py`` builds them where a compiler is).

``optional_c(module, name)`` is the named object of a built C module, or None where the module was
not built or ``TESTBED_PURE_PYTHON=1`` asks to run without them (to measure and test the generated
Python paths alone). Callers keep their Python path for None.
"""

from __future__ import annotations

import importlib
import os
from typing import Any

PURE_PYTHON_ENV = "TESTBED_PURE_PYTHON"


def optional_c(module: str, name: str) -> Any:
    """``module.name`` from a built C module, or None (not built, or TESTBED_PURE_PYTHON set)."""
    if os.environ.get(PURE_PYTHON_ENV):
        return None
    try:
        return getattr(importlib.import_module(module), name)
    except ImportError:  # not compiled here
        return None
