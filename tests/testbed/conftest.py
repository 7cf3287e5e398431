"""Fixtures shared by the ``testbed up`` tests that start FlightGear."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from testbed.fg.headless import find_programs


@pytest.fixture(scope="session")
def nav_cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Where FlightGear's navigation cache is kept for this session: ``$TESTBED_FG_HOME``, else the
    conformance suite's session FG_HOME when it ran first (its cache is built), else a new folder.
    Fails (not skips) at once when FlightGear is missing, naming the packages."""
    find_programs()
    env = os.environ.get("TESTBED_FG_HOME")
    if env:
        return Path(env)
    warm = sorted(tmp_path_factory.getbasetemp().glob("fg-home*/navdata_*.cache"))
    return warm[0].parent if warm else tmp_path_factory.mktemp("fg-nav-cache")
