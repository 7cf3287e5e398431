"""The Ray backend's worker half without Ray: the same rollout gives the same update as the embedded
worker, ``summary.json`` has the shape both backends write, and the backend without Ray says how to
get it."""

from __future__ import annotations

import json
import pickle
from pathlib import Path

import pytest
import torch

from agents.rl.a3c.agents_view import AgentsView
from agents.rl.a3c.args import Args
from agents.rl.a3c.gradient_worker import GradientWorker, apply_packet, make_task, packer
from agents.rl.a3c.messages import UpdateReport, WorkerMessage
from agents.rl.a3c.run_summary import WorkerTally, local_node_id, summary, write_summary
from agents.rl.a3c.shared import build_shared
from agents.rl.a3c.worker import Worker
from agents.rl.srcw import Hyperparams
from tests.agents.test_a3c import TwoPoints


def two_points(worker_id: int, seed: int) -> TwoPoints:
    return TwoPoints()


class _Queue:
    def __init__(self) -> None:
        self.items: list[WorkerMessage] = []

    def put(self, msg: WorkerMessage) -> None:
        self.items.append(msg)


def _state(module: torch.nn.Module) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in module.state_dict().items()}


@pytest.mark.parametrize("mode", ["a3c", "a3c-icm"])
def test_both_backends_give_the_same_first_update_from_the_same_seed_and_rollout(mode: str) -> None:
    args = Args(mode=mode, workers=1, t_max=6, hidden=(16,), seed=5, tensorboard=False,  # type: ignore[arg-type]
                hyper=Hyperparams(icm_beta=0.3, entropy_coefficient=0.01, gradient_clipping_norm=0.5,
                                  rollout_length=6,
                                  icm_learning_rate=1e-3))
    torch.manual_seed(args.seed)
    embedded = build_shared(args, 2, 1, args.hyper)
    remote = build_shared(args, 2, 1, args.hyper)
    remote.policy.load_state_dict(embedded.policy.state_dict())
    if embedded.icm is not None and remote.icm is not None:
        remote.icm.load_state_dict(embedded.icm.state_dict())
    start = _state(embedded.policy)

    # The embedded backend: what worker_main and one turn of Worker.run do in a spawned process.
    seed = args.seed * 1000
    torch.manual_seed(seed)
    queue = _Queue()
    local = Worker(0, args, AgentsView(two_points(0, seed)), embedded, queue)
    local._sync()
    local._learn(local._collect(embedded.hyper.read().rollout_length), embedded.hyper.read())

    # The Ray backend's worker half, its packet pickled as a transport would, applied by the learner.
    gw = GradientWorker(0, args, two_points)
    packet = pickle.loads(pickle.dumps(gw.compute(make_task(remote))))
    messages = apply_packet(remote, packet, args.freeze_obs_norm)

    assert packet.env_steps == args.t_max and remote.env_steps.value == embedded.env_steps.value == 6
    assert remote.policy_opt.steps == embedded.policy_opt.steps == 1
    after = _state(embedded.policy)
    assert any(not torch.equal(start[k], after[k]) for k in start)  # the update moved something
    for k, v in _state(remote.policy).items():  # parameters and normaliser statistics alike
        assert torch.equal(v, after[k]), k
    if embedded.icm is not None and remote.icm is not None:
        assert remote.icm_opt.steps == embedded.icm_opt.steps == 1
        mine = _state(remote.icm)
        for k, v in _state(embedded.icm).items():
            assert torch.equal(mine[k], v), k
    local_report = next(m for m in queue.items if isinstance(m, UpdateReport))
    remote_report = next(m for m in messages if isinstance(m, UpdateReport))
    assert repr(remote_report) == repr(local_report)  # the same losses, update and step (nan == nan)
    assert packet.nbytes > 0
    assert packer(remote.policy).keys == list(remote.policy.state_dict())  # every tensor travels


def test_summary_lists_every_worker_with_totals(tmp_path: Path) -> None:
    tallies = [WorkerTally(1, "n2", 40, 2, 1), WorkerTally(0, local_node_id(), 60, 3, 0)]
    path = write_summary(tmp_path, summary("local", tallies, 100, 5, 2.0, 50.0))
    doc = json.loads(path.read_text())
    assert doc["backend"] == "local" and doc["env_steps"] == 100 and doc["updates"] == 5
    assert [w["id"] for w in doc["workers"]] == [0, 1]
    assert doc["workers"][1] == {"id": 1, "node_id": "n2", "env_steps": 40, "updates": 2, "restarts": 1}
    assert doc["restarts"] == 1 and doc["nodes"] == sorted({"n2", local_node_id()})
    assert doc["env_steps_per_s"] == 50.0
    assert summary("ray", [], 0, 0, float("nan"), float("nan"))["env_steps_per_s"] is None


def test_the_ray_backend_without_ray_says_how_to_get_it(monkeypatch: pytest.MonkeyPatch) -> None:
    import importlib
    import sys

    monkeypatch.setitem(sys.modules, "ray", None)  # what an install without the extra looks like
    monkeypatch.setitem(sys.modules, "ray.exceptions", None)
    monkeypatch.delitem(sys.modules, "agents.rl.a3c.ray_backend", raising=False)
    with pytest.raises(ImportError) as err:
        importlib.import_module("agents.rl.a3c.ray_backend")
    assert str(err.value) == "the Ray backend needs Ray: pip install -e '.[ray]'"
    assert err.value.__cause__ is None and err.value.__suppress_context__


def test_the_embedded_backend_writes_the_same_summary(tmp_path: Path) -> None:
    import functools

    from agents.rl.a3c.learner import Learner
    from tests.agents.test_a3c import meeting_env

    run = tmp_path / "run"
    args = Args(mode="a3c", workers=2, t_max=5, hidden=(8,), total_env_steps=100, run_dir=str(run),
                tensorboard=False)
    # each worker makes its first update (after 5 steps) before either flies on and spends the budget
    result = Learner(args, functools.partial(meeting_env, workers=2, root=str(tmp_path), at_step=6)).run()
    doc = json.loads((run / "summary.json").read_text())
    assert doc["backend"] == "local" and doc["nodes"] == [local_node_id()]
    assert [w["id"] for w in doc["workers"]] == [0, 1]
    assert all(w["updates"] > 0 and w["restarts"] == 0 for w in doc["workers"])
    assert doc["updates"] == result.updates == sum(w["updates"] for w in doc["workers"])
    assert doc["env_steps"] == result.env_steps == sum(w["env_steps"] for w in doc["workers"])


def test_the_trackers_recipe_picks_the_backend_and_refuses_bad_combinations() -> None:
    from agents.rl.recipes.trackers import TrackerOptions, command, parse

    opts = parse(["--backend", "ray", "--ray-address", "auto", "--workers", "6"])
    assert (opts.backend, opts.ray_address, opts.workers) == ("ray", "auto", 6)
    assert parse(command(opts).split()[3:]) == opts  # the card's command line runs the same thing
    assert TrackerOptions().backend == "local"
    with pytest.raises(ValueError, match="needs backend ray"):
        TrackerOptions(ray_address="auto")
    with pytest.raises(ValueError, match="local or ray"):
        TrackerOptions(backend="dask")
