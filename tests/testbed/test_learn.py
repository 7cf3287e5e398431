"""``testbed up --learn``: the learner-link codec, the learner process, and an end-to-end run.

Real processes and real TCP on loopback: the learner is ``python -m agents.rl.a3c.online.learner``;
its client is
the same ``LearnLink`` + ``LearningTracker`` a tracker agent runs, fed synthetic aircraft states.
"""

from __future__ import annotations

import dataclasses
import json
import math
import select
import signal
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from agents.envs.geometry import Slot
from agents.link.aircraft_state import AircraftState
from agents.rl.a3c.online import wire as wire
from tests.procfs import alive as _alive

# -- codec ------------------------------------------------------------------------------------------


def test_codec_round_trip_keeps_meta_and_tensors_exactly() -> None:
    rng = np.random.default_rng(3)
    tensors = {"policy/actor.0.weight": rng.standard_normal((64, 24)).astype(np.float32),
               "policy/obs_norm.mean": rng.standard_normal(24),  # float64 stays float64
               "policy/obs_norm.count": np.array(12.0), "obs_batch": np.zeros((0, 24), np.float32)}
    meta = {"callsign": "TRK1", "version": 7, "steps": 20, "stats": {"grad_norm": 1.5, "x": math.nan}}
    frame = wire.encode(wire.Kind.GRADS, meta, tensors)
    msg = wire.decode(frame)
    assert msg.kind == wire.Kind.GRADS
    assert msg.meta["version"] == 7 and msg.meta["stats"]["grad_norm"] == 1.5
    assert math.isnan(msg.meta["stats"]["x"])
    assert set(msg.tensors) == set(tensors)
    for name, arr in tensors.items():
        assert msg.tensors[name].dtype == arr.dtype and msg.tensors[name].shape == arr.shape
        assert np.array_equal(msg.tensors[name], arr)
    # A stream split anywhere reassembles: two frames fed one byte at a time.
    reader, got = wire.FrameReader(), []
    for b in frame + wire.hello("TRK2", 42):
        got += reader.feed(bytes([b]))
    assert [m.kind for m in got] == [wire.Kind.GRADS, wire.Kind.HELLO] and reader.buffered == 0
    assert got[1].meta["callsign"] == "TRK2"


def _frame(kind: int, payload: bytes, magic: bytes = wire.MAGIC, version: int = wire.VERSION) -> bytes:
    return wire.HEADER.pack(magic, version, kind, len(payload)) + payload


def _payload(meta: object, blob: bytes = b"") -> bytes:
    raw = json.dumps(meta).encode()
    return struct.pack("!I", len(raw)) + raw + blob


GOOD_HELLO = {"callsign": "A", "pid": 1, "tensors": []}


@pytest.mark.parametrize(("frame", "why"), [
    (_frame(1, _payload(GOOD_HELLO), magic=b"JUNK"), "bad magic"),
    (_frame(1, _payload(GOOD_HELLO), version=9), "version 9"),
    (_frame(99, _payload(GOOD_HELLO)), "unknown message kind 99"),
    (wire.HEADER.pack(wire.MAGIC, 1, 1, wire.MAX_PAYLOAD + 1), "exceeds"),
    (_frame(1, b"\x00\x00"), "no meta length"),
    (_frame(1, struct.pack("!I", 500) + b"{}"), "does not fit"),
    (_frame(1, struct.pack("!I", 3) + b"{x]"), "not UTF-8 JSON"),
    (_frame(1, _payload([1, 2])), "not a JSON object"),
    (_frame(1, _payload({"callsign": "A", "tensors": []})), "meta['pid']"),
    (_frame(1, _payload({"callsign": "A", "pid": True, "tensors": []})), "meta['pid']"),
    (_frame(1, _payload({"callsign": "A", "pid": 1})), "meta['tensors']"),
    (_frame(1, _payload({**GOOD_HELLO, "tensors": [["w", "<i8", [2]]]})), "bad tensor spec"),
    (_frame(1, _payload({**GOOD_HELLO, "tensors": [["w", "<f4", [-1]]]})), "bad tensor spec"),
    (_frame(1, _payload({**GOOD_HELLO, "tensors": [["w", "<f4", [2]], ["w", "<f4", [2]]]}, bytes(16))),
     "appears twice"),
    (_frame(1, _payload({**GOOD_HELLO, "tensors": [["w", "<f4", [3]]]}, bytes(8))), "need 12 bytes"),
])
def test_junk_is_rejected_with_a_reason(frame: bytes, why: str) -> None:
    with pytest.raises(wire.WireError, match=why.replace("[", r"\[").replace("(", r"\(")):
        wire.FrameReader().feed(frame)


def test_decode_wants_exactly_one_frame() -> None:
    frame = wire.hello("A", 1)
    with pytest.raises(wire.WireError, match="one whole frame"):
        wire.decode(frame[:-1])
    with pytest.raises(wire.WireError, match="stray bytes"):
        wire.decode(frame + b"\x00")


# -- the learner process ------------------------------------------------------------------------------


def _state(north_m: float, alt_m: float = 900.0, heading_deg: float = 0.0,
           speed_mps: float = 50.0) -> AircraftState:
    values = {f.name: 0.0 for f in dataclasses.fields(AircraftState)}
    h = math.radians(heading_deg)
    values.update(lat_deg=37.6 + north_m / 111_320.0, lon_deg=-122.4, alt_m=alt_m, agl_m=alt_m, heading_rad=h,
                  v_north_mps=speed_mps * math.cos(h), v_east_mps=speed_mps * math.sin(h), u_mps=speed_mps,
                  airspeed_mps=speed_mps, groundspeed_mps=speed_mps, engine_rpm=2300.0)
    return AircraftState(**values)  # type: ignore[arg-type]


def _start_learner(learn_dir: Path, *extra: str) -> tuple[subprocess.Popen[str], tuple[str, int], dict]:
    argv = [sys.executable, "-m", "agents.rl.a3c.online.learner", "--listen", "127.0.0.1:0",
            "--learn-dir", str(learn_dir),
            "--obs-dim", "24", "--t-max", "5", "--checkpoint-every", "1000", *extra]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    assert proc.stdout is not None
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if line.startswith("READY "):
            ready = json.loads(line[6:])
            host, port = ready["listen"].rsplit(":", 1)
            return proc, (host, int(port)), ready
        assert line, f"learner exited with {proc.wait()}"
    proc.kill()
    raise AssertionError("learner not ready in 60 s")


def _frames_until(sock: socket.socket, kind: wire.Kind, timeout_s: float = 60.0) -> list[wire.Message]:
    reader, got = wire.FrameReader(), []
    deadline = time.monotonic() + timeout_s
    while not any(m.kind == kind for m in got):
        assert time.monotonic() < deadline, f"no {kind.name} in {timeout_s} s; got {[m.kind for m in got]}"
        if select.select([sock], [], [], 0.2)[0]:
            data = sock.recv(1 << 20)
            assert data, "learner closed the connection"
            got += reader.feed(data)
    return got


def _stop(proc: subprocess.Popen[str]) -> str:
    proc.send_signal(signal.SIGTERM)
    out, _ = proc.communicate(timeout=20)
    assert proc.returncode == 0, out
    return out


def test_learner_applies_gradients_rejects_junk_and_checkpoints(tmp_path: Path) -> None:
    import torch

    from agents.rl.a3c import load_tracker_policy
    from agents.rl.a3c.online.tracker import LearningTracker, LearnLink

    learn_dir = tmp_path / "learn"
    proc, addr, ready = _start_learner(learn_dir, "--no-tensorboard")
    try:
        assert ready["updates"] == 0 and ready["start"].startswith("fresh weights")
        with socket.create_connection(addr, timeout=5) as junk:  # junk framing: that connection is closed
            junk.sendall(b"GET / HTTP/1.0\r\n\r\n")
            assert select.select([junk], [], [], 10)[0] and junk.recv(100) == b""
        with socket.create_connection(addr, timeout=5) as bad:  # a bad gradient: REJECT, connection kept
            bad.sendall(wire.hello("BAD", 1))
            _frames_until(bad, wire.Kind.PARAMS)
            meta = {"callsign": "BAD", "version": 0, "steps": 5, "stats": {}}
            bad.sendall(wire.encode(wire.Kind.GRADS, meta, {"policy/nonsense": np.zeros(3, np.float32)}))
            reject = next(m for m in _frames_until(bad, wire.Kind.REJECT) if m.kind == wire.Kind.REJECT)
            assert "do not match the network" in reject.meta["reason"]

        link = LearnLink(addr, "TRK1").start()
        pilot = LearningTracker(Slot(60.0, 40.0), link, agent_hz=10.0, callsign="TRK1")
        target = _state(0.0)
        step, deadline = 0, time.monotonic() + 120.0  # a deadline for a busy machine

        def fly() -> None:
            nonlocal step
            north = -200.0 + step * 0.5 + 5.0 * math.sin(step / 3.0)
            own = _state(north, heading_deg=2.0 * math.sin(step / 5.0))
            assert pilot.command(own, target, 0.1, [None]) is not None
            step += 1
            time.sleep(0.01)

        while pilot.net is None:  # scripted guidance until the first parameters
            assert time.monotonic() < deadline
            fly()
        before = {k: v.clone() for k, v in pilot.net.state_dict().items()}
        assert pilot.version == 0
        while pilot.version < 2:  # two rollouts of t_max = 5 sent, applied and answered
            assert time.monotonic() < deadline, pilot.summary()
            fly()
        after = pilot.net.state_dict()
        changed = [k for k in before if not torch.equal(before[k], after[k])]
        assert "actor.0.weight" in changed and "critic.0.weight" in changed and "log_std" in changed
        assert pilot.icm is not None and link.counters.rejected == 0 and link.counters.dropped == 0
        link.close()
    finally:
        out = _stop(proc)
    assert "rejected junk, closing: bad magic" in out and "rejected gradients from BAD" in out
    payload = torch.load(learn_dir / "checkpoint.pt", weights_only=True)
    assert payload["extra"]["updates"] >= 2 and payload["step"] >= 10
    assert json.loads((learn_dir / "checkpoint.json").read_text())["config"]["updates"] >= 2
    status = json.loads((learn_dir / "status.json").read_text())
    assert status["updates"] >= 2 and status["rejected"] == 2 and status["per_tracker"]["TRK1"] >= 2
    act = load_tracker_policy(learn_dir / "tracker_policy.pt")(np.zeros(24, np.float32))
    assert act.shape == (4,)

    # A restart (what the supervisor does when the learner dies) resumes from the checkpoint.
    proc, addr, ready = _start_learner(learn_dir, "--no-tensorboard")
    _stop(proc)
    assert ready["start"].startswith("restarted from its checkpoint")
    assert ready["updates"] == payload["extra"]["updates"]


# -- end to end ----------------------------------------------------------------------------------------


@pytest.mark.slow
def test_up_learn_writes_a_checkpoint_and_cleans_up(tmp_path: Path) -> None:
    import torch

    from agents.rl.tensorboard import read_scalars
    from testbed.run import scenario

    # Short rollouts (0.5 s at 10 Hz), a checkpoint (and status.json) every 5 updates; the run is
    # stopped (SIGTERM, as Ctrl-C would) once the learner's status shows both trackers' gradients,
    # not after a wall-clock duration a loaded machine might spend starting up.
    toml = tmp_path / "learn.toml"
    toml.write_text(scenario.default_path().read_text() + "\n[learn]\nt_max = 5\ncheckpoint_every = 5\n")
    run_dir = tmp_path / "run"
    argv = [sys.executable, "-m", "testbed.cli", "up", "--learn", "--quiet",
            "--base-port", "0", "--run-dir", str(run_dir), "--scenario", str(toml)]
    status_path = run_dir / "learn" / "status.json"

    def both_trackers_learned() -> bool:
        try:
            per_tracker = json.loads(status_path.read_text()).get("per_tracker", {})
        except (OSError, ValueError):  # not written yet
            return False
        return all(per_tracker.get(cs, 0) >= 1 for cs in ("TRK1", "TRK2"))

    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 240.0
        while not both_trackers_learned():
            assert proc.poll() is None, proc.communicate()[1]
            assert time.monotonic() < deadline, "the learner never had both trackers' gradients"
            time.sleep(0.2)
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=120)
    finally:
        proc.kill()
    assert proc.returncode == 0, err
    assert json.loads(out.splitlines()[-1]) == {"summary": str(run_dir / "summary.json"), "exit": 0}
    summary = json.loads((run_dir / "summary.json").read_text())
    learn = summary["learn"]
    assert learn["updates"] > 0 and learn["rejected"] == 0, learn
    assert summary["restarts"]["learner"] == 0
    assert {a["policy"] for a in summary["aircraft"] if a["role"] == "tracker"} == {"learn"}
    payload = torch.load(run_dir / "learn" / "checkpoint.pt", weights_only=True)
    assert payload["extra"]["updates"] == learn["updates"] > 0
    scalars = read_scalars(run_dir / "learn" / "tb")
    for tag in ("rollout/extrinsic_reward", "rollout/intrinsic_reward", "train/policy_loss",
                "train/value_loss", "train/entropy_loss", "train/learning_rate", "time/fps",
                "icm/forward_loss",
                "srcw/icm_beta", "srcw/gradient_clipping_norm", "srcw/curiosity_learning_rate",
                "tracking/slot_distance_m"):
        assert scalars.get(tag), tag
    # Both trackers reached the learner; together they made the updates.
    learner_log = (run_dir / "logs" / "learner.log").read_text()
    assert "agent TRK1@" in learner_log and "agent TRK2@" in learner_log
    sent = 0
    for cs in ("TRK1", "TRK2"):
        log = (run_dir / "logs" / f"agent-{cs}.log").read_text()
        assert "learned online:" in log, log[-500:]
        sent += int(log.split("learned online:")[1].split(" sent,")[0].rsplit(" ", 1)[1])
    assert sent >= learn["updates"]
    pids = [int(line.split()[4]) for line in (run_dir / "events.log").read_text().splitlines()
            if line.split()[2] == "started"]
    assert len(pids) == 7  # 3 servers, 3 agents, the learner
    deadline = time.monotonic() + 30.0  # a deadline for a busy machine
    while any(_alive(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert [p for p in pids if _alive(p)] == []
