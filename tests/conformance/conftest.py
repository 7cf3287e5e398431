"""Shared fixtures of the FlightGear conformance suite.

* ``fg_home`` (session): one private FG_HOME for every FlightGear start of the run, so only the
  first start pays for the navigation-cache build (~25 s idle, up to ~2 min on a loaded machine);
  ``$TESTBED_FG_HOME=DIR`` reuses a warm one across runs.
* Each test module owns one FlightGear start in a module-scoped fixture: pytest finishes a module
  (and stops its FlightGear) before the next begins, so at most one FlightGear runs at a time.
* Nothing here skips: when fgfs, xvfb-run, xauth or dbus-run-session is missing, the fixtures fail
  with ``FlightGearNotFound`` naming the apt-get packages.
* ``fg_artefacts`` (session): where screenshots and logs go; ``$TESTBED_FG_ARTEFACTS`` or a
  pytest temp dir (printed in the summary).
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from testbed.fg.headless import find_programs
from tests.conformance.capture import START_TIMES

_SESSION_T0 = time.monotonic()
_ARTEFACTS: list[Path] = []


@pytest.fixture(scope="session")
def fg_home(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """A session FG_HOME; ``$TESTBED_FG_HOME`` keeps a warm one across runs (skips the nav-cache build)."""
    find_programs()  # fail (not skip) at once, naming the missing packages
    env = os.environ.get("TESTBED_FG_HOME")
    if env:
        Path(env).mkdir(parents=True, exist_ok=True)
        yield Path(env)
    else:
        yield tmp_path_factory.mktemp("fg-home")


@pytest.fixture(scope="session")
def fg_artefacts(tmp_path_factory: pytest.TempPathFactory) -> Path:
    env = os.environ.get("TESTBED_FG_ARTEFACTS")
    path = Path(env) if env else tmp_path_factory.mktemp("fg-artefacts")
    path.mkdir(parents=True, exist_ok=True)
    _ARTEFACTS.append(path)
    return path


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter) -> None:
    if not START_TIMES:
        return
    starts = ", ".join(f"{what} {seconds:.1f} s" for what, seconds in START_TIMES)
    terminalreporter.write_line(f"FlightGear starts (to ready): {starts}")
    terminalreporter.write_line(f"FlightGear conformance wall time: {time.monotonic() - _SESSION_T0:.1f} s")
    for path in _ARTEFACTS:
        terminalreporter.write_line(f"FlightGear artefacts: {path}")
