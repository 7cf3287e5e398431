"""The recorder over real loopback sockets: flight logs, slot distances, rates, junk tolerance;
and the summary maths."""

from __future__ import annotations

import math
import socket
import time
from pathlib import Path

import pytest

from protocol import generic, xml_path
from testbed.run import runfolder, scenario, wiring
from testbed.run.codecs import state_decoder
from testbed.run.recorder import Recorder

STATE = generic.load(xml_path("testbed-state")).output
assert STATE is not None


def datagram(lat_deg: float, lon_deg: float, alt_ft: float, heading_deg: float, t_s: float) -> bytes:
    values = {c.node: 0.0 for c in STATE.chunks if c.node}
    values.update({"/position/latitude-deg": lat_deg, "/position/longitude-deg": lon_deg,
                   "/position/altitude-ft": alt_ft, "/orientation/heading-deg": heading_deg,
                   "/sim/time/elapsed-sec": t_s, "/velocities/airspeed-kt": 95.0,
                   "/engines/engine/running": 1})
    return STATE.encode(values)


def test_recorder_logs_every_aircraft_and_measures_slot_distance(tmp_path: Path) -> None:
    s = scenario.with_trackers(scenario.load(), 1)
    tgt, trk = s.target, s.trackers[0]
    plan = wiring.plan(s)
    folder = runfolder.create(tmp_path / "run")
    addrs = {cs: (plan.host, p.recorder) for cs, p in plan.ports}
    rec = Recorder(s.aircraft, addrs, folder, state_decoder(), time.monotonic())
    rec.start()
    out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        # The target heads north; the tracker sits exactly 60 m south of it and 40 m east: its slot
        # (60 m aft, 40 m right) -- then 100 m further south.
        lat, lon = 37.6, -122.4
        dlat = math.degrees(60.0 / 6378137.0)
        dlon = math.degrees(40.0 / (6378137.0 * math.cos(math.radians(lat))))
        for k in range(20):
            out.sendto(datagram(lat, lon, 3000, 0.0, k / 30), addrs[tgt.callsign])
            time.sleep(0.005)
            south = dlat * (1.0 + (100.0 / 60.0 if k >= 10 else 0.0))
            out.sendto(datagram(lat - south, lon + dlon, 3000, 0.0, k / 30), addrs[trk.callsign])
            time.sleep(0.02)
        out.sendto(b"junk", addrs[trk.callsign])
        deadline = time.monotonic() + 30  # a deadline for a busy machine, not a speed
        while time.monotonic() < deadline and (rec.snapshot()[trk.callsign].bad_packets == 0
                                               or rec.snapshot()[tgt.callsign].packets < 20):
            time.sleep(0.02)
        seen = rec.snapshot()  # (the rate's arithmetic has its own test, on synthetic arrivals)
        assert seen[tgt.callsign].packets == 20 and seen[trk.callsign].packets == 20
        assert seen[trk.callsign].bad_packets == 1
        d = rec.distances(trk.callsign)
        assert len(d) == 20
        assert max(d[:10]) < 2.0  # in the slot (ellipsoid vs sphere: well under 2 m)
        assert min(d[10:]) == pytest.approx(100.0, abs=2.0)
    finally:
        rec.close()
        out.close()
    rows = runfolder.read_flight_log(folder.flight_log(trk.callsign))
    assert len(rows) == 20 and list(rows[0]) == list(runfolder.FLIGHT_COLUMNS)
    assert float(rows[0]["alt_m"]) == pytest.approx(914.4, abs=0.01)
    assert float(rows[-1]["slot_distance_m"]) == pytest.approx(100.0, abs=2.0)
    target_rows = runfolder.read_flight_log(folder.flight_log(tgt.callsign))
    assert target_rows[0]["slot_distance_m"] == ""


def test_recorder_refuses_a_taken_port(tmp_path: Path) -> None:
    s = scenario.with_trackers(scenario.load(), 0)
    blocker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    blocker.bind(("127.0.0.1", 0))
    try:
        with pytest.raises(OSError):
            Recorder(s.aircraft, {s.target.callsign: blocker.getsockname()}, runfolder.create(tmp_path / "r"),
                     state_decoder(), time.monotonic())
    finally:
        blocker.close()


def test_tracker_stats_and_percentile() -> None:
    d = [float(x) for x in range(1, 101)]  # 1..100 m
    stats = runfolder.tracker_stats("K", d)
    assert stats["mean_slot_distance_m"] == pytest.approx(50.5)
    assert stats["p95_slot_distance_m"] == pytest.approx(95.05)  # numpy's linear interpolation
    assert stats["time_within_150m_frac"] == 1.0
    far = runfolder.tracker_stats("K", [100.0, 200.0, 300.0, 149.0])
    assert far["time_within_150m_frac"] == 0.5
    assert far["initial_slot_distance_m"] == 100.0 and far["final_slot_distance_m"] == 149.0
    assert runfolder.tracker_stats("K", [])["mean_slot_distance_m"] is None
    assert runfolder.percentile([3.0, 1.0, 2.0], 50) == 2.0


def test_rate_is_arrivals_over_their_span_and_zero_once_the_stream_stops() -> None:
    from collections import deque

    from testbed.run.recorder import RATE_WINDOW_S, _rate_hz

    arrivals = deque(100.0 + k / 30.0 for k in range(31))  # 31 datagrams 1/30 s apart
    assert _rate_hz(arrivals, arrivals[-1]) == pytest.approx(30.0)
    assert _rate_hz(arrivals, arrivals[-1] + RATE_WINDOW_S + 0.1) == 0.0
    assert _rate_hz(deque([1.0]), 1.0) == 0.0


def test_port_plan_fixed_and_automatic() -> None:
    s = scenario.load()
    fixed = wiring.plan(s)
    assert fixed.of("TGT").ctrl == 5500 and fixed.of("TRK1").mgmt == 5511 and fixed.of("TRK2").target == 5523
    assert fixed.of("TGT").target is None
    # Automatic ports are never picked by binding and closing (another program may take them in
    # between): they stay 0 until bound by testbed up itself or reported by the server that bound them.
    auto = wiring.plan(scenario.loads(_with_base(0)))
    unbound = {p for _, ap in auto.ports for p in (ap.ctrl, ap.mgmt, ap.agent, ap.recorder, ap.target)}
    assert unbound <= {0, None}
    bound, listeners = wiring.bind_listeners(auto)
    try:
        ports = [p for _, ap in bound.ports for p in (ap.agent, ap.target) if p]
        assert len(ports) == 5 and len(set(ports)) == 5 and all(p > 1024 for p in ports)
        # Held for the whole run: binding them again fails.
        probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        with pytest.raises(OSError):
            probe.bind(("127.0.0.1", bound.of("TRK1").target or 0))
        probe.close()
        fds = listeners.fds("TRK1")
        assert set(fds) == {"agent", "target"} and all(fd > 2 for fd in fds.values())
    finally:
        listeners.close()
    ready = 'READY {"ctrl":"127.0.0.1:40001","mgmt":"127.0.0.1:40002","pid":1}'
    reported = wiring.with_server_ports(auto, "TRK2", ready)
    assert (reported.of("TRK2").ctrl, reported.of("TRK2").mgmt) == (40001, 40002)
    assert reported.of("TRK1") == auto.of("TRK1")
    with pytest.raises(wiring.PortError, match="TRK2: cannot read the server's ports"):
        wiring.with_server_ports(auto, "TRK2", "READY {}")


def test_a_taken_fixed_port_is_named() -> None:
    fixed = wiring.plan(scenario.loads(_with_base(47000)))
    blocker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    blocker.bind(("127.0.0.1", fixed.of("TRK1").mgmt))
    try:
        with pytest.raises(wiring.PortError, match=rf"UDP port {fixed.of('TRK1').mgmt} \(TRK1 mgmt\)"):
            wiring.check_free(fixed)
    finally:
        blocker.close()
    blocker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    blocker.bind(("127.0.0.1", fixed.of("TRK2").target or 0))
    try:
        with pytest.raises(wiring.PortError, match=rf"UDP port {fixed.of('TRK2').target} \(TRK2 target\)"):
            wiring.bind_listeners(fixed)
    finally:
        blocker.close()


def _with_base(base: int) -> str:
    return scenario.default_path().read_text().replace("base = 5500", f"base = {base}")


def test_learned_trackers_get_their_neighbours_routed() -> None:
    s = scenario.with_trackers(scenario.load(), 3)
    plan = wiring.plan(s, peer_routes=True)
    trk1 = s.trackers[0]
    argv = wiring.server_argv(plan, trk1, trk1.initial, 1)
    routes = [argv[i + 1] for i, a in enumerate(argv) if a == "--state-to"]
    assert routes == [f"127.0.0.1:{plan.of('TRK1').agent}", f"127.0.0.1:{plan.of('TRK1').recorder}",
                      f"127.0.0.1:{plan.of('TRK2').peers}", f"127.0.0.1:{plan.of('TRK3').peers}"]
    agent = wiring.agent_argv(plan, s.trackers[1], "/p.pt", 0.0)
    assert agent[agent.index("--peer-ports") + 1] == f"{plan.of('TRK1').ctrl},{plan.of('TRK3').ctrl}"
    assert agent[agent.index("--peers-listen") + 1] == f"127.0.0.1:{plan.of('TRK2').peers}"
    # Scripted trackers need no neighbours: no extra routes.
    plain = wiring.plan(s)
    assert "--peers-listen" not in wiring.agent_argv(plain, s.trackers[1], "scripted", 0.0)
    assert plain.of("TRK1").peers is None
