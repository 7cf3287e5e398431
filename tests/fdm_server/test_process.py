"""Whole servers over real loopback UDP, through agents.link.servers and agents.link.fdm_client."""

from __future__ import annotations

import json
import math
import socket
import struct
import time
from collections.abc import Iterator
from dataclasses import replace

import pytest

import protocol
import protocol.generic as generic
from agents.link.aircraft_state import Controls
from agents.link.fdm_client import (
    FdmError,
    FdmTimeout,
    LockstepClient,
    RealtimeClient,
    ResendTimer,
    subscribe_to,
)
from agents.link.servers import ServerProcess, start_server
from fdm_server.config import ServerConfig


@pytest.fixture(scope="module")
def server() -> Iterator[ServerProcess]:
    with start_server(["--seed", "7"]) as srv:
        yield srv


@pytest.fixture
def client(server: ServerProcess) -> Iterator[LockstepClient]:
    with LockstepClient(server.ctrl_addr, server.mgmt_addr) as c:  # the default resend budget (seconds)
        yield c


def raw_socket() -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(5.0)  # generous: an answer on a busy machine can take a while
    return sock


def assert_no_reply(sock: socket.socket, wait_s: float = 0.3) -> None:
    """Nothing arrives within ``wait_s`` (the server dropped the datagram)."""
    sock.settimeout(wait_s)
    try:
        with pytest.raises(TimeoutError):
            sock.recvfrom(4096)
    finally:
        sock.settimeout(5.0)


def ctrl_bytes(seq: int, episode: int, controls: Controls | None = None) -> bytes:
    direction = generic.load(protocol.xml_path("testbed-ctrls")).input
    assert direction is not None
    return direction.encode((controls or Controls()).to_wire(seq, episode))


def test_ready_line_and_ping(server: ServerProcess, client: LockstepClient) -> None:
    assert server.ready["mode"] == "lockstep" and server.ready["aircraft"] == "c172p"
    assert server.ready["pid"] == server.pid
    reply = client.mgmt("ping")
    assert reply["ok"] and reply["pid"] == server.pid


def test_start_from_a_server_config() -> None:
    from fdm_server.config import InitialConditions

    config = ServerConfig(ic=InitialConditions(alt_ft=4321.0, heading_deg=123.0, trim=False), seed=3,
                          frames_per_step=6, allow=("127.0.0.0/8",))
    with start_server(config) as srv, LockstepClient(srv.ctrl_addr, srv.mgmt_addr) as c:
        status = c.mgmt("counters")
        state = c.reset()
    assert status["ic"]["alt_ft"] == 4321.0 and status["ic"]["trim"] is False and status["seed"] == 3
    assert state.time_s == pytest.approx(6 / 120)
    assert c.last_reset["trimmed"] is False and c.last_reset["trim_error"] is None


def test_reset_flies_trimmed(client: LockstepClient) -> None:
    state = client.reset({"alt_ft": 4000.0, "heading_deg": 90.0, "speed_kt": 95.0, "trim": True})
    assert client.last_reset["trimmed"] is True
    assert client.trim_controls.throttle > 0.3 and state.engine_running and state.engine_rpm > 1500
    for _ in range(50):  # 5 s on the trimmed controls
        state = client.step(client.trim_controls)
    assert state.time_s == pytest.approx(5.1)
    assert state.alt_m == pytest.approx(4000 * 0.3048, abs=5.0)
    assert math.degrees(state.heading_rad) == pytest.approx(90.0, abs=2.0)
    assert state.airspeed_mps == pytest.approx(95 * 1852 / 3600, abs=1.0)


def test_lockstep_determinism_same_bytes() -> None:
    """Two servers with the same seed, fed the same controls, send byte-identical states."""
    sock = raw_socket()
    with start_server(["--seed", "7"]) as one, start_server(["--seed", "7"]) as other:
        streams = []
        for srv in (one, other):
            received = []
            for seq in range(1, 31):
                controls = Controls(aileron=0.3 * math.sin(seq / 5), elevator=-0.1, rudder=0.2)
                sock.sendto(ctrl_bytes(seq, 1000 + srv.pid, controls), srv.ctrl_addr)
                received.append(sock.recvfrom(4096)[0][:-12])  # strip echoed episode + footer
            streams.append(received)
    assert streams[0] == streams[1]
    assert len(set(streams[0])) == 30  # and the aircraft did move


def test_one_process_serves_several_aircraft_each_as_its_own_server() -> None:
    # --aircraft-count 3: three aircraft on their own ports; each resets, steps and counts alone,
    # and flies exactly as a server of its own with the same seed does.
    with start_server(["--seed", "7", "--aircraft-count", "3"]) as host, \
            start_server(["--seed", "8"]) as alone:
        assert len(host.hosted) == 3 and host.hosted[0] == (host.ctrl_addr, host.mgmt_addr)
        ports = [a[1] for pair in host.hosted for a in pair]
        assert len(set(ports)) == 6 and all(ports)
        clients = [LockstepClient(c, m) for c, m in host.hosted]
        solo = LockstepClient(alone.ctrl_addr, alone.mgmt_addr)
        try:
            headings = (0.0, 90.0, 180.0)
            for c, heading in zip(clients, headings, strict=True):
                c.reset({"heading_deg": heading, "alt_ft": 3000.0, "speed_kt": 95.0, "trim": True})
            solo.reset({"heading_deg": 90.0, "alt_ft": 3000.0, "speed_kt": 95.0, "trim": True})
            for _ in range(20):  # all three stepped together, as a swarm is
                for c in clients:
                    c.send(c.trim_controls)
                states = [c.receive() for c in clients]
                twin = solo.step(solo.trim_controls)
            for state, heading in zip(states, headings, strict=True):
                assert state.time_s == pytest.approx(2.1)
                assert math.degrees(state.heading_rad) % 360.0 == pytest.approx(heading, abs=3.0)
            assert states[1] == twin  # aircraft 1 (seed 7 + 1) flies as a lone server with seed 8
            clients[2].step(clients[2].trim_controls)  # one more step for one aircraft only
            counted = [c.mgmt("counters")["steps"] for c in clients]
            assert counted[0] == counted[1] and counted[2] == counted[0] + 1
        finally:
            for c in [*clients, solo]:
                c.close()


def test_retransmit_duplicate_and_old(server: ServerProcess, client: LockstepClient) -> None:
    client.reset()
    client.mgmt("claim", owner="next")  # the raw socket's new episode below takes the aircraft
    sock = raw_socket()
    episode = client.episode + 1
    first: list[bytes | None] = [None, None]
    for seq in (1, 2):
        sock.sendto(ctrl_bytes(seq, episode), server.ctrl_addr)
        first[seq - 1] = sock.recvfrom(4096)[0]
    before = client.mgmt("counters")
    sock.sendto(ctrl_bytes(2, episode, Controls(aileron=1.0)), server.ctrl_addr)  # lost reply: resend
    assert sock.recvfrom(4096)[0] == first[1]
    sock.sendto(ctrl_bytes(1, episode), server.ctrl_addr)  # a late duplicate: dropped
    assert_no_reply(sock)
    after = client.mgmt("counters")
    assert after["duplicates"] == before["duplicates"] + 1
    assert after["rejected"]["old"] == before["rejected"]["old"] + 1
    assert after["frames"] == before["frames"]


def test_client_resends_on_a_lost_datagram(server: ServerProcess) -> None:
    with LockstepClient(server.ctrl_addr, server.mgmt_addr, timeout_s=0.2) as c:
        c.reset()
        paused_before = c.mgmt("counters")["rejected"]["paused"]
        c.mgmt("pause")  # the server drops controls: the client's first try goes unanswered
        c.send(Controls())
        deadline = time.monotonic() + 60.0  # the two sockets race: wait until the drop is counted
        while c.mgmt("counters")["rejected"]["paused"] == paused_before and time.monotonic() < deadline:
            time.sleep(0.01)
        assert c.mgmt("counters")["rejected"]["paused"] > paused_before, "the paused server never saw the try"
        c.mgmt("resume")
        state = c.receive()
        assert state.seq == c.seq and state.episode == c.episode
        assert c.resends >= 1


def test_timeout_raises_fdm_timeout(server: ServerProcess) -> None:
    with LockstepClient(server.ctrl_addr, server.mgmt_addr) as c:
        c.reset()  # with the default budget: only the paused step below is to time out
        c.timer, c.retries = ResendTimer(0.05, 0.01, 0.05), 1
        c.mgmt("pause")
        try:
            with pytest.raises(FdmTimeout, match="seq"):
                c.step(Controls())
        finally:
            c.mgmt("resume")


def test_episode_reset_returns_to_ic(client: LockstepClient) -> None:
    first = client.reset({"alt_ft": 3500.0, "heading_deg": 0.0, "speed_kt": 100.0})
    for _ in range(20):
        client.step(Controls(aileron=0.5, throttle=1.0))
    again = client.reset()
    assert again.episode == first.episode + 1
    assert replace(again, episode=first.episode) == first  # same IC and seed: the same state


@pytest.mark.parametrize(
    ("reason", "payload"),
    [
        ("short", b"{not json"),
        ("short", b""),
        ("long", ctrl_bytes(999, 1) + b"\x00\x00"),
        ("nan", struct.pack(">f", math.nan) + ctrl_bytes(999, 1)[4:]),
    ],
    ids=["junk", "empty", "long", "nan"],
)
def test_bad_input_is_counted_and_harmless(server: ServerProcess, client: LockstepClient,
                                           reason: str, payload: bytes) -> None:
    client.reset()
    state = client.step(Controls())
    before = client.mgmt("counters")
    sock = raw_socket()
    sock.sendto(payload, server.ctrl_addr)  # a stranger's datagram is not even decoded
    assert_no_reply(sock)
    client.mgmt("claim", owner=f"127.0.0.1:{sock.getsockname()[1]}")  # the owner's bad input now
    sock.sendto(payload, server.ctrl_addr)
    assert_no_reply(sock)
    client.claim()
    after = client.mgmt("counters")
    assert after["rejected"][reason] == before["rejected"][reason] + 1
    assert after["rejected"]["not_owner"] == before["rejected"]["not_owner"] + 1
    assert after["frames"] == before["frames"]
    client.seq -= 1  # resend the last step: the aircraft has not moved
    assert client.step(Controls()) == state


def test_disallowed_sender_is_dropped() -> None:
    # --allow is for controls only; management has its own list (--mgmt-allow, loopback by default).
    with start_server(["--allow", "192.0.2.0/24", "--mgmt-allow", "198.51.100.0/24"]) as srv:
        sock = raw_socket()
        sock.sendto(ctrl_bytes(1, 1), srv.ctrl_addr)
        assert_no_reply(sock)
        sock.sendto(b'{"op": "ping"}', srv.mgmt_addr)
        assert_no_reply(sock)
    assert srv.poll() == 0  # it kept serving and stopped cleanly on SIGTERM
    with start_server(["--allow", "192.0.2.0/24"]) as srv:
        sock = raw_socket()
        sock.sendto(ctrl_bytes(1, 1), srv.ctrl_addr)
        assert_no_reply(sock)
        sock.sendto(b'{"op": "ping"}', srv.mgmt_addr)
        assert json.loads(sock.recvfrom(4096)[0])["ok"] is True


def test_management_errors_are_replies(client: LockstepClient) -> None:
    with pytest.raises(FdmError, match="unknown op"):
        client.mgmt("fly_to_the_moon")
    with pytest.raises(FdmError, match="lat_deg"):
        client.mgmt("set_ic", ic={"lat_deg": "north"})
    with pytest.raises(FdmError, match="seed"):
        client.mgmt("seed", seed=-1)
    assert client.mgmt("seed", seed=7)["seed"] == 7
    sock = raw_socket()
    sock.sendto(b"\xff\xfe", client.mgmt_addr)
    reply = json.loads(sock.recvfrom(4096)[0])
    assert reply["ok"] is False and "JSON" in reply["error"]


def test_fan_out_to_two_destinations() -> None:
    a, b = raw_socket(), raw_socket()
    args = []
    for sock in (a, b):
        args += ["--state-to", f"127.0.0.1:{sock.getsockname()[1]}"]
    with start_server(args) as srv, LockstepClient(srv.ctrl_addr, srv.mgmt_addr) as c:
        state = c.reset()
        got = [sock.recvfrom(4096)[0] for sock in (a, b)]
    assert got[0] == got[1]
    decoded = generic.load(protocol.xml_path("testbed-state")).output.decode(got[0])  # type: ignore[union-attr]
    assert decoded["/testbed/lockstep/seq"] == state.seq


def test_realtime_rate_and_subscribers() -> None:
    """30 Hz state and 1x real time, accounted drift-free: what a loaded machine makes the server
    skip is counted, so sent + skipped ticks and flown + skipped frames match the wall clock.

    Every reading is bracketed by the test's clock (``a`` before it, ``b`` after it), so a test process
    descheduled between a state and its timestamp widens the bracket instead of failing the check; the
    slack is the server's own: a backlog of up to ``max_lag_s`` it has not yet flown or counted."""
    lag_s, tick = ServerConfig().max_lag_s, 1.0 / 30.0
    with start_server(["--state-hz", "30"], mode="realtime") as srv:
        with RealtimeClient(srv.ctrl_addr, srv.mgmt_addr) as rt:
            rt.subscribe()
            watcher = subscribe_to(srv.mgmt_addr)
            rt.wait_state(5.0)
            sub = rt._own
            assert sub is not None
            before = rt.mgmt("counters")
            a0 = time.monotonic()
            start, count0 = rt.wait_state(5.0), sub.received
            b0 = time.monotonic()
            time.sleep(2.0)
            a1 = time.monotonic()
            end, count1 = rt.wait_state(5.0), sub.received
            b1 = time.monotonic()
            after = rt.mgmt("counters")
            rt.send(Controls(aileron=0.1))
            rt.send(Controls(aileron=0.2))
            echoed = rt.wait_state(5.0)
            while echoed.seq != rt.seq:
                echoed = rt.wait_state(5.0)
            watched = watcher.latest()
            watcher.close()
    shortest, longest = a1 - b0, b1 - a0  # the server's time between the two states lies between these
    received = count1 - count0
    ticks_skipped = after["state_ticks_skipped"] - before["state_ticks_skipped"]
    assert received <= longest / tick + 2  # never faster than 30 Hz
    assert received + ticks_skipped >= (shortest - lag_s) / tick - 2  # every tick sent or counted skipped
    flown_s = end.time_s - start.time_s
    skipped_s = (after["frames_skipped"] - before["frames_skipped"]) / 120.0
    assert flown_s <= longest + lag_s + 2 / 120.0  # never faster than real time
    assert flown_s + skipped_s >= shortest - lag_s - 2 / 120.0  # and what it did not fly, it counted
    assert watched is not None and watched.time_s >= end.time_s
    # Every frame of the window is flown (and timed) or, after a stall past max_lag_s, counted skipped.
    flown = after["lateness"]["frames"] - before["lateness"]["frames"]
    assert flown + (after["frames_skipped"] - before["frames_skipped"]) >= 120 * (longest - lag_s) - 4


def test_a_server_woken_late_answers_management_as_of_now() -> None:
    """Stopped for 1 s (as a starved machine can leave it) with a counters request waiting, the server
    counts the frames it could not fly in its first reply after waking."""
    import os
    import signal
    import threading

    with start_server([], mode="realtime") as srv:
        with RealtimeClient(srv.ctrl_addr, srv.mgmt_addr) as rt:
            rt.subscribe()
            rt.wait_state(5.0)
            before = rt.mgmt("counters")
            replies: list[dict[str, object]] = []
            os.kill(srv.pid, signal.SIGSTOP)
            try:
                asking = threading.Thread(target=lambda: replies.append(rt.mgmt("counters")))
                asking.start()  # the request waits in the stopped server's socket
                time.sleep(1.0)
            finally:
                os.kill(srv.pid, signal.SIGCONT)
            asking.join(timeout=30.0)
    assert replies, "no reply to the counters request"
    after = replies[0]
    skipped = int(after["frames_skipped"]) - int(before["frames_skipped"])  # type: ignore[call-overload]
    assert skipped >= 120 * (1.0 - ServerConfig().max_lag_s) - 4  # the 1 s stop, counted in this reply


def test_startup_errors_exit_2_with_one_line() -> None:
    import subprocess
    import sys

    taken = raw_socket()
    port = taken.getsockname()[1]
    cases = {
        "unknown aircraft": ["--aircraft", "no_such_plane"],
        "protocol file": ["--state-protocol", "/nonexistent/state.xml"],
        "bind": ["--listen", f"127.0.0.1:{port}"],
        "hosted with a fixed port": ["--listen", "127.0.0.1:5999", "--aircraft-count", "2"],
        "hosted in realtime": ["--listen", "127.0.0.1:0", "--mode", "realtime", "--aircraft-count", "2"],
        "hosted count": ["--listen", "127.0.0.1:0", "--aircraft-count", "0"],
    }
    for what, args in cases.items():
        proc = subprocess.run([sys.executable, "-m", "fdm_server", "--mgmt", "127.0.0.1:0", *args],
                              capture_output=True, timeout=30)
        lines = proc.stderr.decode().strip().splitlines()
        assert proc.returncode == 2, what
        assert len(lines) == 1 and lines[0].startswith("fdm_server: error: "), (what, lines)
        assert proc.stdout == b"", what


def test_visual_outputs_decode_with_our_codecs() -> None:
    from protocol import multiplayer, net_fdm

    native, mp = raw_socket(), raw_socket()
    native.settimeout(30.0)  # a deadline for a busy machine, not a rate
    mp.settimeout(30.0)
    args = ["--native-fdm-to", f"127.0.0.1:{native.getsockname()[1]}",
            "--mp-to", f"127.0.0.1:{mp.getsockname()[1]}", "--callsign", "TRK1",
            "--alt-ft", "4500", "--heading-deg", "45"]
    with start_server(args, mode="realtime") as srv:
        watcher = subscribe_to(srv.mgmt_addr)
        state = watcher.wait_state(30.0)
        fdm = net_fdm.decode(native.recvfrom(4096)[0])
        msg = multiplayer.decode(mp.recvfrom(4096)[0])
        watcher.close()
    assert math.degrees(fdm.lat_rad) == pytest.approx(state.lat_deg, abs=1e-3)
    assert fdm.alt_m == pytest.approx(state.alt_m, abs=10.0)
    assert math.degrees(fdm.psi_rad) == pytest.approx(45.0, abs=2.0)
    assert fdm.num_engines == 1 and fdm.eng_state[0] == 2 and fdm.rpm[0] > 1500
    lat, lon, alt = msg.geodetic()
    assert msg.callsign == "TRK1" and msg.model_path == "Aircraft/c172p/Models/c172p.xml"
    assert (lat, lon) == pytest.approx((state.lat_deg, state.lon_deg), abs=1e-3)
    assert alt == pytest.approx(4500 * 0.3048, abs=10.0)
    assert msg.euler_deg()[2] == pytest.approx(45.0, abs=2.0)


def test_ascii_protocol_files_and_their_bad_input() -> None:
    ctrls = str(protocol.xml_path("testbed-ctrls-ascii"))
    state_path = str(protocol.xml_path("testbed-state-ascii"))
    with start_server(["--ctrls-protocol", ctrls, "--state-protocol", state_path]) as srv:
        with LockstepClient(srv.ctrl_addr, srv.mgmt_addr, ctrls_protocol=ctrls,
                            state_protocol=state_path) as c:
            state = c.reset()
            assert state.engine_running and state.seq == 1
            sock = raw_socket()
            c.mgmt("claim", owner=f"127.0.0.1:{sock.getsockname()[1]}")  # the owner's bad input
            junk_lines = (b"1,2,3\n", b"0,0,0,0,0,0,0,0.8,1,0,0,0,2,1,99\n",
                          b"0,0,0,0,0,0,0,0.8,1,0,0,0,zz,1\n", b"0,0,0,0,0,0,0,0.8,1,0,0,0,2,nan\n")
            for junk in junk_lines:
                sock.sendto(junk, srv.ctrl_addr)
                assert_no_reply(sock)
            c.claim()
            rejected = c.mgmt("counters")["rejected"]
            assert (rejected["short"], rejected["long"], rejected["malformed"]) == (1, 1, 2)
            assert c.step(Controls()).time_s == pytest.approx(0.2)
