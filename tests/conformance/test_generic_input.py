"""Generic-protocol input: FlightGear sets exactly the values our ``decode`` predicts.

Our ``encode`` (and hand-made short, malformed and over-long datagrams) go to FlightGear's generic
input channels; its properties are read back after every step. Each step is predicted from the
state FlightGear had before it (so one mismatch does not cascade): factor/offset applied forward,
clipping, wrap, relative values and toggles, short lines, junk fields, rejected short records.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from protocol import generic
from protocol.errors import RemoteProtocolError
from tests.conformance.input_cases import InputCase, Step, input_cases
from tests.conformance.input_run import InputRun, Observed, run_inputs

pytestmark = pytest.mark.flightgear
CASES = {c.name: c for c in input_cases()}


def _direction(case: InputCase) -> generic.Direction:
    proto = generic.loads(case.xml(), name=case.name)
    assert proto.input is not None
    return proto.input


def _datagram(direction: generic.Direction, step: Step) -> bytes:
    if isinstance(step, bytes):
        return step
    if isinstance(step, tuple):
        return direction.encode(step[0]) + step[1]
    return direction.encode(step)


def _datagrams(case: InputCase) -> list[bytes | None]:
    """The case's datagrams; None where our codec fails (that case's test then reports the error)."""
    try:
        direction = _direction(case)
    except Exception:  # noqa: BLE001 - reported by the case's own test
        return [None] * len(case.steps)
    out: list[bytes | None] = []
    for step in case.steps:
        try:
            out.append(_datagram(direction, step))
        except Exception:  # noqa: BLE001 - reported by the case's own test
            out.append(None)
    return out


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory, fg_home: Path) -> InputRun:
    datagrams = {c.name: _datagrams(c) for c in CASES.values()}
    return run_inputs(tmp_path_factory.mktemp("fg-input"), fg_home, list(CASES.values()), datagrams)


def _typed(case: InputCase, state: Observed) -> dict[str, bool | int | float | str]:
    """FlightGear's observed values as our decoder types them (the ``current`` of relative chunks)."""
    out: dict[str, bool | int | float | str] = {}
    for c in case.chunks:
        v = state[c.node]
        if c.type == "string" or isinstance(v, str):
            out[c.node] = v
        elif c.type == "bool":
            out[c.node] = v != 0.0
        elif c.type in ("int", "byte", "word"):
            out[c.node] = int(v)
        else:
            out[c.node] = float(v)
    return out


def _same(a: bool | int | float | str, b: bool | int | float | str) -> bool:
    if isinstance(a, str) or isinstance(b, str):
        return str(a) == str(b)
    return float(a) == float(b)


@pytest.mark.parametrize("name", sorted(CASES))
def test_flightgear_sets_what_our_decode_predicts(run: InputRun, name: str) -> None:
    case = CASES[name]
    direction = _direction(case)
    states = run.states[name]
    assert len(states) >= len(case.steps) + 1
    # cases with fewer steps than the longest get no datagram later: FlightGear must not move
    assert all(s == states[len(case.steps)] for s in states[len(case.steps) :])
    problems = []
    for k, step in enumerate(case.steps):
        before = _typed(case, states[k])
        data = _datagram(direction, step)
        try:
            predicted = {**before, **direction.decode(data, current=before)}
        except RemoteProtocolError:
            predicted = before  # we reject it: FlightGear must have left everything unchanged
        after = _typed(case, states[k + 1])
        wrong = {n: (predicted[n], after[n]) for n in case.nodes if not _same(predicted[n], after[n])}
        if wrong:
            problems.append(f"step {k} {data!r}: (ours, FlightGear) {wrong}")
    assert not problems, "\n".join(problems)


@pytest.mark.parametrize("name", sorted(CASES))
def test_every_step_changed_something_or_was_meant_not_to(run: InputRun, name: str) -> None:
    """Guards the harness: a channel that never opened would make every prediction 'unchanged'."""
    states = run.states[name]
    assert any(states[k] != states[k + 1] for k in range(len(states) - 1)), (
        f"{name}: FlightGear never changed"
    )
