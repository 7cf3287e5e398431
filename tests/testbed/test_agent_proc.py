"""``python -m testbed.run.agent_proc`` as a real process over loopback: it flies on the state it is
sent and answers with control datagrams (scripted tracker, scripted target, a policy file)."""

from __future__ import annotations

import socket
import subprocess
import sys
import time
from pathlib import Path

from protocol import generic, xml_path

STATE = generic.load(xml_path("testbed-state")).output
CTRLS = generic.load(xml_path("testbed-ctrls")).input
assert STATE is not None and CTRLS is not None


def state(lat_deg: float, heading_deg: float, lon_deg: float = -122.4) -> bytes:
    values = {c.node: 0.0 for c in STATE.chunks if c.node}
    values.update({"/position/latitude-deg": lat_deg, "/position/longitude-deg": lon_deg,
                   "/position/altitude-ft": 3000.0, "/orientation/heading-deg": heading_deg,
                   "/velocities/airspeed-kt": 95.0,
                   "/velocities/groundspeed-kt": 95.0, "/velocities/speed-north-fps": 160.0,
                   "/engines/engine/running": 1})
    return STATE.encode(values)


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def fly(args: list[str], feed: dict[int, bytes], want: int = 0,
        seconds: float = 0.0) -> tuple[list[dict[str, float]], float]:
    """Run an agent with its --ctrl at a socket of ours, feed it state, collect what it sends: until
    ``want`` datagrams have come (a 60 s deadline for a busy machine), or for ``seconds`` when
    ``want`` is 0. Returns them and the seconds from the agent's READY to the last one read."""
    ctrl = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    ctrl.bind(("127.0.0.1", 0))
    ctrl.settimeout(0.05)
    argv = [sys.executable, "-m", "testbed.run.agent_proc", "--ctrl", f"127.0.0.1:{ctrl.getsockname()[1]}",
            "--mgmt", "127.0.0.1:9", *args]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    got: list[dict[str, float]] = []
    try:
        assert proc.stdout is not None
        assert proc.stdout.readline().startswith("READY ")
        ready = time.monotonic()
        out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        end = ready + (seconds if want == 0 else 60.0)
        while time.monotonic() < end and (want == 0 or len(got) < want):
            for port, data in feed.items():
                out.sendto(data, ("127.0.0.1", port))
            try:
                got.append(CTRLS.decode(ctrl.recv(4096)))
            except TimeoutError:
                pass
        took_s = time.monotonic() - ready
        out.close()
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=30)
        ctrl.close()
    assert proc.returncode == 0, err
    assert len(got) >= want, f"{len(got)} of {want} control datagrams in 60 s"
    return got, took_s


def paced(count: int, took_s: float, hz: float) -> bool:
    """Whether ``count`` datagrams in ``took_s`` seconds keep to ``hz`` (the agent's loop never sends
    faster, but may make up at most 1 s it fell behind): a bound a slow machine cannot break."""
    return count <= hz * (took_s + 1.0) + 1


def test_scripted_tracker_waits_for_the_target_then_steers_to_its_slot() -> None:
    own, tgt = free_port(), free_port()
    args = ["--role", "tracker", "--callsign", "K1", "--state-listen", f"127.0.0.1:{own}",
            "--target-listen", f"127.0.0.1:{tgt}", "--slot", "60,40,0", "--agent-hz", "10"]
    # Without the target's state a tracker sends nothing.
    got, _ = fly(args, {own: state(37.6, 0.0)}, seconds=1.5)
    assert got == []
    # The target 1.2 km to the north-east, heading north-east: the tracker heading north is told to
    # roll right (positive aileron) towards the slot, no faster than 10 Hz.
    target = state(37.609, 45.0, lon_deg=-122.39)
    got, took_s = fly(args, {own: state(37.6, 0.0), tgt: target}, want=12)
    assert paced(len(got), took_s, 10.0), (len(got), took_s)
    assert got[-1]["/controls/flight/aileron"] > 0.05
    assert 0.0 <= got[-1]["/controls/engines/engine/throttle"] <= 1.0


def test_scripted_target_flies_the_course() -> None:
    own = free_port()
    args = ["--role", "target", "--callsign", "T", "--state-listen", f"127.0.0.1:{own}", "--agent-hz", "20",
            "--start", "90,3000,95", "--course-seed", "3"]
    # The course starts at heading 90; the aircraft heads north: roll right (positive aileron).
    got, took_s = fly(args, {own: state(37.6, 0.0)}, want=26)
    assert paced(len(got), took_s, 20.0), (len(got), took_s)
    assert got[-1]["/controls/flight/aileron"] > 0.05


def test_policy_file_target(tmp_path: Path) -> None:
    import torch

    from agents.policies import save_policy
    from agents.rl.networks import ActorCritic, NetworkConfig

    torch.manual_seed(0)
    path = save_policy(tmp_path / "t.pt", ActorCritic(NetworkConfig(obs_dim=18, act_dim=4)),
                       card={"action_mode": "surface"})
    own = free_port()
    args = ["--role", "target", "--callsign", "T", "--state-listen", f"127.0.0.1:{own}",
            "--policy", str(path)]
    got, _ = fly(args, {own: state(37.6, 0.0)}, want=11)
    # Surface mode: the policy's own numbers, clipped to [-1, 1], reach the wire.
    assert all(-1.0 <= g["/controls/flight/aileron"] <= 1.0 for g in got)
    assert any(abs(g["/controls/flight/aileron"]) > 1e-4 for g in got)  # not a neutral stand-in


def test_bad_arguments_exit_2_with_one_line() -> None:
    proc = subprocess.run([sys.executable, "-m", "testbed.run.agent_proc", "--role", "tracker",
                           "--callsign", "K",
                           "--ctrl", "127.0.0.1:9", "--mgmt", "127.0.0.1:9", "--state-listen", "127.0.0.1:0"],
                          capture_output=True, text=True, timeout=30)
    assert proc.returncode == 2
    assert proc.stderr.strip() == "agent_proc: error: a tracker needs --slot and --target-listen"


def test_policy_file_tracker_sees_its_neighbours(tmp_path: Path) -> None:
    import torch

    from agents.envs.observations import tracker_observation_size
    from agents.rl.a3c import save_tracker_policy
    from agents.rl.networks import ActorCritic, NetworkConfig

    torch.manual_seed(0)
    net = ActorCritic(NetworkConfig(obs_dim=tracker_observation_size(3), act_dim=4))
    path = save_tracker_policy(tmp_path / "k.pt", net, {"action_mode": "surface"})
    own, tgt, peers = free_port(), free_port(), free_port()
    args = ["--role", "tracker", "--callsign", "K1", "--state-listen", f"127.0.0.1:{own}",
            "--target-listen", f"127.0.0.1:{tgt}", "--slot", "60,40,0", "--policy", str(path),
            "--peers-listen", f"127.0.0.1:{peers}", "--peer-ports", "1,2"]
    got, _ = fly(args, {own: state(37.6, 0.0), tgt: state(37.609, 45.0, lon_deg=-122.39)}, want=11)
    assert any(abs(g["/controls/flight/aileron"]) > 1e-4 for g in got)


def test_bad_policy_file_is_a_one_line_error(tmp_path: Path) -> None:
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a policy")
    proc = subprocess.run([sys.executable, "-m", "testbed.run.agent_proc", "--role", "target",
                           "--callsign", "T",
                           "--ctrl", "127.0.0.1:9", "--mgmt", "127.0.0.1:9", "--state-listen", "127.0.0.1:0",
                           "--policy", str(junk)], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("agent_proc: error: ") and "junk.pt" in lines[0]
