"""Atomic checkpoints: round trip, weights_only loading, and crashes mid-write (simulated and SIGKILL)."""

from __future__ import annotations

import json
import math
import os
import select
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
import torch

from agents.rl import checkpoints
from agents.rl.checkpoints import CheckpointError, config_path, load_checkpoint, restore, save_checkpoint
from agents.rl.networks import ActorCritic, NetworkConfig

CFG = NetworkConfig(obs_dim=4, act_dim=2, hidden=(8,))


def trained_pair() -> tuple[ActorCritic, torch.optim.Adam]:
    model = ActorCritic(CFG)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    _, _, value = model.evaluate(torch.randn(5, 4), torch.randn(5, 2))
    value.pow(2).mean().backward()
    opt.step()
    return model, opt


def test_round_trip_restores_model_optimiser_step_config(tmp_path: Path) -> None:
    model, opt = trained_pair()
    model.obs_norm.update(torch.randn(10, 4))
    extra = {"update": 7, "rng": torch.get_rng_state()}
    path = save_checkpoint(tmp_path / "run" / "checkpoint.pt", model=model, optimizer=opt, step=1234,
                           config={"lr": 1e-3, "hidden": [8]}, extra=extra)
    fresh = ActorCritic(CFG)
    fresh_opt = torch.optim.Adam(fresh.parameters(), lr=1e-3)
    ckpt = restore(path, fresh, fresh_opt)
    assert (ckpt.step, ckpt.config, ckpt.extra["update"]) == (1234, {"lr": 1e-3, "hidden": [8]}, 7)
    for (name, a), b in zip(model.state_dict().items(), fresh.state_dict().values(), strict=True):
        torch.testing.assert_close(a, b, msg=name)
    state, fresh_state = opt.state_dict()["state"], fresh_opt.state_dict()["state"]
    assert state.keys() == fresh_state.keys() and state
    key = next(iter(state))
    torch.testing.assert_close(state[key]["exp_avg"], fresh_state[key]["exp_avg"])
    beside = json.loads(config_path(path).read_text())
    assert beside["step"] == 1234 and beside["config"]["lr"] == 1e-3
    assert beside["checkpoint"] == "checkpoint.pt"


def test_a_checkpoint_is_what_the_tensors_held_when_it_was_saved_even_if_they_change_while_it_is_written(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # A3C's learner saves shared-memory tensors that its workers go on updating: simulate a worker's
    # update landing between the digest and the write. The file must load, and hold the values of
    # the moment of saving.
    model, opt = trained_pair()
    extra = {"policy_opt": {"exp_avg": torch.ones(3)}}
    saved = {k: v.clone() for k, v in model.state_dict().items()}
    real_write = checkpoints.atomic_write

    def write_after_an_update(path: Path, write: object) -> None:
        with torch.no_grad():
            for p in model.parameters():
                p.add_(1.0)
        extra["policy_opt"]["exp_avg"].add_(1.0)
        real_write(path, write)  # type: ignore[arg-type]

    monkeypatch.setattr(checkpoints, "atomic_write", write_after_an_update)
    path = save_checkpoint(tmp_path / "checkpoint.pt", model=model, optimizer=opt, step=5, config={},
                           extra=extra)
    ckpt = load_checkpoint(path)  # no "does not match its SHA-256 digest"
    for name, value in saved.items():
        torch.testing.assert_close(ckpt.model_state[name], value, msg=name)
    torch.testing.assert_close(ckpt.extra["policy_opt"]["exp_avg"], torch.ones(3))
    fresh = ActorCritic(CFG)
    fresh.load_state_dict(ckpt.model_state)  # the state dict is still a module's


def test_loading_refuses_pickled_code_and_junk(tmp_path: Path) -> None:
    evil = tmp_path / "evil.pt"
    torch.save({"format": checkpoints.FORMAT, "obj": Path("/etc/passwd")}, evil)  # an arbitrary class
    with pytest.raises(CheckpointError, match="evil.pt"):
        load_checkpoint(evil)
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"\x00not a zip")
    with pytest.raises(CheckpointError, match="junk.pt"):
        load_checkpoint(junk)
    other = tmp_path / "other.pt"
    torch.save({"weights": torch.zeros(1)}, other)
    with pytest.raises(CheckpointError, match="not a"):
        load_checkpoint(other)
    with pytest.raises(CheckpointError, match="no checkpoint"):
        load_checkpoint(tmp_path / "missing.pt")


def test_non_json_config_is_refused_before_anything_is_written(tmp_path: Path) -> None:
    model, opt = trained_pair()
    with pytest.raises(CheckpointError, match="JSON"):
        save_checkpoint(tmp_path / "c.pt", model=model, optimizer=opt, step=1, config={"f": object()})
    assert list(tmp_path.iterdir()) == []


def test_failure_mid_write_keeps_the_previous_checkpoint(tmp_path: Path,
                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    model, opt = trained_pair()
    path = save_checkpoint(tmp_path / "c.pt", model=model, optimizer=opt, step=10, config={})
    before = path.read_bytes()

    def torn_save(obj: object, f: object) -> None:
        f.write(before[: len(before) // 2])  # type: ignore[attr-defined]
        raise OSError("disk full (simulated)")

    monkeypatch.setattr(checkpoints.torch, "save", torn_save)
    with pytest.raises(OSError, match="simulated"):
        save_checkpoint(path, model=model, optimizer=opt, step=20, config={})
    assert path.read_bytes() == before
    assert load_checkpoint(path).step == 10
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.json", "c.pt"], "temp file left behind"


WRITER = textwrap.dedent("""
    import sys, torch
    from torch import nn
    from agents.rl.checkpoints import save_checkpoint
    model = nn.Linear(1024, 512)  # 2 MB of weights: a write takes long enough to be interrupted
    step = 0
    print("ready", flush=True)
    while True:
        step += 1
        with torch.no_grad():
            model.weight.fill_(step)
            model.bias.fill_(step)
        save_checkpoint(sys.argv[1], model=model, optimizer=None, step=step, config={"step": step})
        print("saved", step, flush=True)
""")


def _wait_for_line(proc: subprocess.Popen[bytes], line: bytes, deadline_s: float = 120.0,
                   prefix: bool = False) -> None:
    """Read ``proc``'s (unbuffered) stdout until ``line``, or a line starting with it with ``prefix``
    (a deadline for a busy machine, not a rate)."""
    assert proc.stdout is not None
    end = time.monotonic() + deadline_s
    while time.monotonic() < end and proc.poll() is None:
        ready, _, _ = select.select([proc.stdout], [], [], max(0.0, end - time.monotonic()))
        got = proc.stdout.readline().strip() if ready else b""
        if got == line or (prefix and got.startswith(line)):
            return
    raise AssertionError(f"no {line!r} from the writer in {deadline_s} s")


def test_sigkill_mid_write_never_leaves_a_torn_checkpoint(tmp_path: Path) -> None:
    path = tmp_path / "ckpt.pt"
    steps = []
    for delay_s in (0.0, 0.005, 0.01, 0.02, 0.04):  # after its second save: into its third
        proc = subprocess.Popen([sys.executable, "-c", WRITER, str(path)], stdout=subprocess.PIPE,
                                cwd=Path(__file__).resolve().parents[2], bufsize=0)  # select sees every line
        try:
            _wait_for_line(proc, b"saved 2")
            time.sleep(delay_s)
            os.kill(proc.pid, signal.SIGKILL)
        finally:
            proc.kill()
            proc.wait(timeout=10)
        ckpt = load_checkpoint(path)
        weight = ckpt.model_state["weight"]
        assert torch.all(weight == ckpt.step) and torch.all(ckpt.model_state["bias"] == ckpt.step)
        json.loads(config_path(path).read_text())  # the JSON beside is whole too
        steps.append(ckpt.step)
    assert min(steps) >= 2, "a kill after the second save must leave the second checkpoint or a later one"
    # A later save clears temp files a killed writer left behind.
    save_checkpoint(path, model=torch.nn.Linear(1, 1), optimizer=None, step=0, config={})
    assert not list(tmp_path.glob(".*.tmp"))


# -- damaged files, resuming nothing, stopping mid-training ---------------------------------------


def _saved(tmp_path: Path) -> tuple[Path, ActorCritic]:
    model, opt = trained_pair()
    path = save_checkpoint(tmp_path / "c.pt", model=model, optimizer=opt, step=42, config={"a": 1})
    return path, model


def _damaged(path: Path, kind: str) -> bytes:
    data = path.read_bytes()
    if kind == "empty":
        return b""
    if kind == "text":
        return b"this is not a checkpoint\n"
    if kind == "truncated":
        return data[: len(data) // 2]
    # bit-flipped: one bit of a weight's stored bytes (torch's archive checks no checksum there)
    weights = load_checkpoint(path).model_state
    raw = max(weights.values(), key=lambda t: t.numel()).contiguous().numpy().tobytes()
    at = data.find(raw)
    assert at > 0
    flipped = bytearray(data)
    flipped[at + len(raw) // 2] ^= 0x04
    return bytes(flipped)


@pytest.mark.parametrize("kind", ["empty", "text", "truncated", "bit-flipped"])
def test_a_damaged_checkpoint_is_one_line_naming_the_file(tmp_path: Path, kind: str) -> None:
    path, _ = _saved(tmp_path)
    bad = tmp_path / f"{kind}.pt"
    bad.write_bytes(_damaged(path, kind))
    with pytest.raises(CheckpointError) as info:
        load_checkpoint(bad)
    message = str(info.value)
    assert str(bad) in message and "\n" not in message and len(message) < 400


def test_every_single_bit_flip_is_refused_or_harmless(tmp_path: Path) -> None:
    path, model = _saved(tmp_path)
    data = path.read_bytes()
    bad = tmp_path / "flip.pt"
    for i in range(0, len(data), max(1, len(data) // 300)):
        flipped = bytearray(data)
        flipped[i] ^= 0x01
        bad.write_bytes(bytes(flipped))
        try:
            ck = load_checkpoint(bad)
        except CheckpointError:
            continue
        # Loaded: then it is exactly what was saved (the flip hit a byte the content does not depend on).
        assert ck.step == 42 and ck.config == {"a": 1}
        assert all(torch.equal(ck.model_state[k], v) for k, v in model.state_dict().items()), i


def test_files_without_a_digest_still_load(tmp_path: Path) -> None:
    model, _ = trained_pair()
    payload = {"format": checkpoints.FORMAT, "step": 1, "config": {}, "model": model.state_dict(),
               "optimizer": None, "extra": {}}
    torch.save(payload, tmp_path / "old.pt")
    assert load_checkpoint(tmp_path / "old.pt").step == 1


def test_resume_needs_a_checkpoint_and_says_so_before_any_env_starts(tmp_path: Path) -> None:
    from agents.rl.a2c import Args, train

    built: list[int] = []

    def factory() -> object:
        built.append(1)
        raise AssertionError("no environment may start")

    with pytest.raises(CheckpointError, match=r"--resume: no checkpoint at .*checkpoint\.pt"):
        train(Args(num_envs=1, run_dir=str(tmp_path), resume=True), [factory])  # type: ignore[list-item]
    assert built == []


def test_json_line_is_strict_json() -> None:
    from agents.rl.run_guard import json_line

    line = json_line({"a": math.inf, "b": [math.nan, -math.inf, 1.5], "c": "x"})
    assert "\n" not in line
    assert json.loads(line, parse_constant=lambda c: pytest.fail(f"non-standard constant {c}")) == \
        {"a": None, "b": [None, None, 1.5], "c": "x"}


TRAINER = textwrap.dedent("""
    import sys
    from dataclasses import replace
    sys.path.insert(0, {tests!r})
    from test_a2c import FAST, Reach
    from agents.rl.a2c import train
    from agents.rl.run_guard import guarded

    @guarded("trainer")
    def main(argv=None):
        resume = argv == ["--resume"]
        args = replace(FAST, run_dir={run_dir!r}, total_timesteps=10**9, resume=resume)
        train(args, [Reach] * 4, log=lambda line: print(line, flush=True))
        return 0

    sys.exit(main(sys.argv[1:]))
""")


@pytest.mark.process
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_stop_signal_writes_a_final_checkpoint_and_a_json_last_line(tmp_path: Path, sig: int) -> None:
    script = tmp_path / "trainer.py"
    script.write_text(TRAINER.format(tests=str(Path(__file__).parent), run_dir=str(tmp_path / "run")))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(Path(__file__).parents[2]), *sys.path])}
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            env=env, bufsize=0)
    ckpt = tmp_path / "run" / "checkpoint.pt"
    try:
        # The run checkpoints only at its end (checkpoint_every_s is huge): stop it once it has made
        # updates (its first log line, every log_every updates).
        _wait_for_line(proc, b"update", prefix=True)
        assert not ckpt.exists()
        proc.send_signal(sig)
        out_b, err_b = proc.communicate(timeout=60)
        out, err = out_b.decode(), err_b.decode()
    finally:
        proc.kill()
    assert proc.returncode == 128 + sig, err
    last = json.loads(out.strip().splitlines()[-1])
    assert last["stopped"] == signal.Signals(sig).name and last["checkpoint"] == str(ckpt)
    assert load_checkpoint(ckpt).step == last["step"] > 0
    assert "Traceback" not in err


@pytest.mark.process
@pytest.mark.parametrize("kind", ["missing", "empty", "text", "truncated", "bit-flipped"])
def test_resume_from_nothing_or_junk_is_one_line_and_exit_2(tmp_path: Path, kind: str) -> None:
    script = tmp_path / "trainer.py"
    script.write_text(TRAINER.format(tests=str(Path(__file__).parent), run_dir=str(tmp_path / "run")))
    ckpt = tmp_path / "run" / "checkpoint.pt"
    if kind != "missing":
        good, _ = _saved(tmp_path)
        ckpt.parent.mkdir()
        ckpt.write_bytes(_damaged(good, kind))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(Path(__file__).parents[2]), *sys.path])}
    done = subprocess.run([sys.executable, str(script), "--resume"], capture_output=True, text=True,
                          env=env, timeout=120)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("trainer: error: "), done.stderr
    if kind == "missing":
        assert lines[0] == (f"trainer: error: --resume: no checkpoint at {ckpt} "
                            "(start without --resume to train from step 0)")
    else:
        assert f"{ckpt} is not a readable checkpoint: " in lines[0]
