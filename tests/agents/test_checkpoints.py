"""Atomic checkpoints: round trip, weights_only loading, and crashes mid-write (simulated and SIGKILL)."""

from __future__ import annotations

import json
import os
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
""")


def test_sigkill_mid_write_never_leaves_a_torn_checkpoint(tmp_path: Path) -> None:
    path = tmp_path / "ckpt.pt"
    steps = []
    for delay_s in (0.3, 0.45, 0.6, 0.75, 0.9):
        proc = subprocess.Popen([sys.executable, "-c", WRITER, str(path)], stdout=subprocess.PIPE,
                                cwd=Path(__file__).resolve().parents[2])
        try:
            assert proc.stdout is not None and proc.stdout.readline().strip() == b"ready"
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
    assert steps[-1] > 1, "the writer never got past its first checkpoint"
    # A later save clears temp files a killed writer left behind.
    save_checkpoint(path, model=torch.nn.Linear(1, 1), optimizer=None, step=0, config={})
    assert not list(tmp_path.glob(".*.tmp"))
