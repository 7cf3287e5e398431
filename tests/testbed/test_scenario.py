"""Scenario files: the built-in default, every key's validation, one-line errors naming file and key."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from testbed.run import scenario as sc

GOOD = """
name = "two"
[course]
seed = 7
duration_s = 120
[rates]
physics_hz = 120
agent_hz = 10
state_hz = 30
[ports]
base = 0
[[aircraft]]
callsign = "T"
role = "target"
initial = { lat_deg = 37.6, lon_deg = -122.4, alt_ft = 3000, heading_deg = 90, speed_kt = 95 }
[[aircraft]]
callsign = "K1"
role = "tracker"
policy = "scripted"
slot = { aft_m = 60, right_m = 40 }
initial = { lat_deg = 37.6, lon_deg = -122.41, alt_ft = 3000, heading_deg = 90 }
"""


def test_default_scenario_has_one_target_two_trackers_in_the_air() -> None:
    s = sc.load()
    assert s.target.role == "target" and len(s.trackers) == 2
    assert {a.model for a in s.aircraft} == {"c172p"}
    assert all(a.initial.alt_ft >= 2000 for a in s.aircraft)
    assert all(a.slot is not None and a.slot.aft_m > 0 for a in s.trackers)
    assert len({a.callsign for a in s.aircraft}) == 3
    assert s.rates.frames_per_step == 12


def test_good_file_parses_with_defaults(tmp_path: Path) -> None:
    path = tmp_path / "two.toml"
    path.write_text(GOOD)
    s = sc.load(path)
    assert s.name == "two" and s.course.seed == 7 and s.course.duration_s == 120.0
    k1 = s.trackers[0]
    assert k1.slot == sc.SlotSpec(60.0, 40.0, 0.0)
    assert k1.initial.speed_kt == 90.0  # the default
    assert k1.policy == "scripted" and s.target.policy == "auto"
    assert s.ports.base == 0 and s.ports.stride == 10


@pytest.mark.parametrize(
    ("old", "new", "key", "problem"),
    [
        ('callsign = "K1"', 'callsign = "TOOLONG8"', "aircraft[1].callsign", "1-7 characters"),
        ('callsign = "K1"', 'callsign = "T"', "aircraft[1].callsign", "duplicate"),
        ('role = "tracker"', 'role = "wingman"', "aircraft[1].role", "not one of target, tracker"),
        ('role = "tracker"', 'role = "target"', "aircraft[1].slot", "only trackers"),
        ('role = "tracker"\npolicy = "scripted"\nslot = { aft_m = 60, right_m = 40 }\n', 'role = "target"\n',
         "aircraft", "exactly one"),
        ("alt_ft = 3000, heading_deg = 90 }", "alt_ft = 30, heading_deg = 90 }", "aircraft[1].initial.alt_ft",
         "outside"),
        ("lat_deg = 37.6, lon_deg = -122.41", "lon_deg = -122.41", "aircraft[1].initial.lat_deg", "missing"),
        ('slot = { aft_m = 60, right_m = 40 }', "", "aircraft[1].slot", "missing table"),
        ("slot = { aft_m = 60, right_m = 40 }", 'slot = { aft_m = "far", right_m = 40 }',
         "aircraft[1].slot.aft_m", "must be a number"),
        ("physics_hz = 120", "physics_hz = 5", "rates.physics_hz", "outside"),
        ("agent_hz = 10", "agent_hz = 150", "rates.agent_hz", "above physics_hz"),
        ("base = 0", "base = 80", "ports.base", "privileged"),
        ("base = 0", "bsae = 0", "ports.bsae", "unknown key"),
        ("seed = 7", "seed = 7.5", "course.seed", "whole number"),
        ('policy = "scripted"', 'server = "xplane"', "aircraft[1].server", "not one of fdm, flightgear"),
    ],
)
def test_bad_file_gives_one_line_error_naming_file_and_key(tmp_path: Path, old: str, new: str, key: str,
                                                           problem: str) -> None:
    assert old in GOOD
    path = tmp_path / "bad.toml"
    path.write_text(GOOD.replace(old, new, 1))
    with pytest.raises(sc.ScenarioError) as info:
        sc.load(path)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"{path}: {key}: "), message
    assert problem in message


def test_invalid_toml_and_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "broken.toml"
    path.write_text("name = \n")
    with pytest.raises(sc.ScenarioError, match=r"broken.toml: invalid TOML"):
        sc.load(path)
    with pytest.raises(sc.ScenarioError, match=r"nothere.toml: cannot read"):
        sc.load(tmp_path / "nothere.toml")


def test_with_trackers_builds_a_v_of_distinct_slots_behind_the_target() -> None:
    s = sc.with_trackers(sc.load(), 5)
    assert [a.callsign for a in s.trackers] == ["TRK1", "TRK2", "TRK3", "TRK4", "TRK5"]
    slots = [a.slot for a in s.trackers]
    assert len(set(slots)) == 5
    assert all(slot is not None and slot.aft_m > 0 for slot in slots)
    assert {math.copysign(1, s.right_m) for s in slots if s is not None} == {-1.0, 1.0}
    # Each tracker starts away from its slot: further aft than the slot says.
    t = s.target.initial
    for a in s.trackers:
        assert a.slot is not None
        north_m = (a.initial.lat_deg - t.lat_deg) * math.pi / 180 * sc.EARTH_RADIUS_M
        coslat = math.cos(math.radians(t.lat_deg))
        east_m = (a.initial.lon_deg - t.lon_deg) * math.pi / 180 * sc.EARTH_RADIUS_M * coslat
        hdg = math.radians(t.heading_deg)
        aft_m = -(north_m * math.cos(hdg) + east_m * math.sin(hdg))
        assert aft_m > a.slot.aft_m + 100
    assert sc.with_trackers(sc.load(), 0).trackers == ()


def test_default_file_trackers_match_the_generated_v() -> None:
    s = sc.load()
    v = sc.with_trackers(s, 2)
    for mine, gen in zip(s.trackers, v.trackers, strict=True):
        assert mine.slot == gen.slot
        assert mine.initial.lat_deg == pytest.approx(gen.initial.lat_deg, abs=1e-5)
        assert mine.initial.lon_deg == pytest.approx(gen.initial.lon_deg, abs=1e-5)


def test_learn_srcw_preset_reaches_the_online_learner_and_a_bad_one_is_named() -> None:
    from testbed.run import wiring

    s = sc.loads(GOOD + '[learn]\nsrcw = "warm-start"\n')
    assert s.learn.srcw == "warm-start"
    argv = wiring.learner_argv(wiring.plan(s, learner=True), "learn", None)
    assert argv[argv.index("--srcw") + 1] == "warm-start"
    assert sc.loads(GOOD).learn.srcw == "paper"
    with pytest.raises(sc.ScenarioError, match=r"learn\.srcw"):
        sc.loads(GOOD + '[learn]\nsrcw = "fast"\n')


def test_automatic_learner_port_is_bound_by_testbed_up_and_passed_to_the_learner() -> None:
    import socket

    from testbed.run import wiring

    s = sc.loads(GOOD)
    assert s.ports.base == 0
    plan = wiring.plan(s, learner=True)
    assert plan.learner == 0  # nothing picked and released
    plan, listeners = wiring.bind_listeners(plan)
    try:
        fd = listeners.fds(wiring.LEARNER_NAME)["listen"]
        assert plan.learner and plan.learner > 0
        with socket.create_connection((plan.host, plan.learner), timeout=2):
            pass  # it is listening: a client can connect before the learner has started
        argv = wiring.learner_argv(plan, "learn", None, listen_fd=fd)
        assert argv[argv.index("--listen") + 1] == f"fd:{fd}"
    finally:
        listeners.close()
