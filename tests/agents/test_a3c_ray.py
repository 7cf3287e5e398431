"""The Ray backend on a two-node Ray cluster on this machine (``ray.cluster_utils.Cluster``, one CPU
per node): trackers' SwarmEnv workers land on both nodes, the learner applies gradients from both,
a worker whose process is killed mid-run is restarted by Ray and the run finishes, and a run
resumes from its checkpoint. Needs the extra: ``pip install -e '.[ray]'``."""

from __future__ import annotations

import functools
import json
import os
import signal
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from agents.rl.a3c.envs import SwarmSpec, make_swarm_env
from agents.rl.a3c.learner import Args
from agents.rl.checkpoints import load_checkpoint

pytestmark = pytest.mark.process


def _ray() -> Any:
    try:
        import ray
    except ImportError:
        pytest.fail("these tests need Ray: pip install -e '.[ray]'", pytrace=False)
    return ray


@pytest.fixture(scope="module")
def cluster() -> Iterator[list[str]]:
    """Two 1-CPU Ray nodes on this machine; yields their node ids."""
    ray = _ray()
    from ray.cluster_utils import Cluster

    c = Cluster(initialize_head=True, head_node_args={"num_cpus": 1})
    c.add_node(num_cpus=1)
    ray.init(address=c.address, log_to_driver=False)
    c.wait_for_nodes()
    try:
        nodes = [n["NodeID"] for n in ray.nodes() if n["Alive"]]
        assert len(nodes) == 2
        yield nodes
    finally:
        ray.shutdown()
        c.shutdown()  # type: ignore[no-untyped-call]


SWARM = functools.partial(make_swarm_env, spec=SwarmSpec(n_trackers=1, episode_s=20.0))


def _args(run_dir: Path, total: int, resume: bool = False) -> Args:
    return Args(mode="a3c-icm-srcw", workers=2, t_max=10, hidden=(32,), total_env_steps=total,
                run_dir=str(run_dir), resume=resume, checkpoint_every_s=5.0, max_seconds=90.0)


def test_workers_on_both_nodes_survive_a_kill_and_the_run_resumes(cluster: list[str], tmp_path: Path) -> None:
    from agents.rl.a3c.ray_backend import RayLearner, RayOptions

    learner = RayLearner(_args(tmp_path, 600), SWARM, RayOptions(max_restarts=2))
    killed: dict[str, int] = {}

    def kill_worker_0_mid_run() -> None:  # once it has applied updates, SIGKILL its process
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline:
            if learner.tallies[0].updates >= 1 and 0 in learner.pids:
                killed["pid"], killed["updates"] = learner.pids[0], learner.tallies[0].updates
                os.kill(killed["pid"], signal.SIGKILL)
                return
            time.sleep(0.05)

    killer = threading.Thread(target=kill_worker_0_mid_run, daemon=True)
    killer.start()
    result = learner.run()
    killer.join(timeout=5.0)

    assert "pid" in killed, "worker 0 never applied an update"
    assert result.env_steps >= 600 and not learner._failures
    doc = json.loads((tmp_path / "summary.json").read_text())
    assert doc["backend"] == "ray"
    workers = {w["id"]: w for w in doc["workers"]}
    assert {w["node_id"] for w in workers.values()} == set(cluster)  # one worker on each node
    assert all(w["updates"] > 0 and w["env_steps"] > 0 for w in workers.values())  # gradients from both
    assert workers[0]["restarts"] >= 1 and doc["restarts"] >= 1
    assert learner.pids[0] != killed["pid"]  # a new process...
    assert workers[0]["updates"] > killed["updates"]  # ...whose gradients were applied after the kill
    assert doc["updates"] == result.updates == sum(w["updates"] for w in workers.values())
    assert doc["env_steps"] == result.env_steps == sum(w["env_steps"] for w in workers.values())
    assert load_checkpoint(tmp_path / "checkpoint.pt").step == result.env_steps
    assert (tmp_path / "tb").is_dir()

    resumed = RayLearner(_args(tmp_path, result.env_steps + 40, resume=True), SWARM).run()
    assert resumed.env_steps >= result.env_steps + 40
    assert resumed.updates > result.updates  # the optimiser's step count carried over and went on
    assert load_checkpoint(tmp_path / "checkpoint.pt").step == resumed.env_steps
