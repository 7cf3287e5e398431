"""The Ray backend on a two-node Ray cluster on this machine (``ray.cluster_utils.Cluster``, one CPU
per node): trackers' SwarmEnv workers land on both nodes, the learner applies gradients from both,
a worker whose process is killed mid-run is restarted by Ray and the run finishes, and a run
resumes from its checkpoint. Needs the extra: ``pip install -e '.[ray]'``."""

from __future__ import annotations

import functools
import json
import os
import re
import signal
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from agents.rl.a3c.args import Args
from agents.rl.a3c.envs import SwarmSpec, make_swarm_env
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


FAULT_WAIT_S = 600.0
"""How long the fault tests wait for each stage: only a broken learner takes it all. Long, because
workers restarted by Ray on a 2-core machine that is busy with other work come back slowly."""


def _args(run_dir: Path, total: int, resume: bool = False) -> Args:
    return Args(mode="a3c-icm-srcw", workers=2, t_max=10, hidden=(32,), total_env_steps=total,
                run_dir=str(run_dir), resume=resume, checkpoint_every_s=5.0, max_seconds=2 * FAULT_WAIT_S,
                lr_anneal=True)


def _children(pid: int) -> list[int]:
    """Direct child processes of ``pid`` (Linux /proc)."""
    found: list[int] = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        text = (task / "children").read_text().split()
        found += [int(c) for c in text]
    return found


@pytest.mark.timeout(3 * FAULT_WAIT_S)
def test_workers_on_both_nodes_survive_kills_and_the_run_resumes(cluster: list[str], tmp_path: Path) -> None:
    from agents.rl.a3c.ray_backend import RayLearner, RayOptions

    learner = RayLearner(_args(tmp_path, 10**6), SWARM, RayOptions(max_restarts=2))
    seen: dict[str, Any] = {}

    def faults() -> None:
        """Once both workers applied updates: SIGKILL worker 0's process and worker 1's fdm_servers;
        once both are back and applied updates again, stop the run."""
        t = learner.tallies
        deadline = time.monotonic() + FAULT_WAIT_S
        while time.monotonic() < deadline and not (t[0].updates >= 1 and t[1].updates >= 1):
            time.sleep(0.05)
        seen["pids"] = dict(learner.pids)
        seen["updates"] = {i: t[i].updates for i in (0, 1)}
        servers = _children(seen["pids"][1])
        seen["servers"] = servers
        os.kill(seen["pids"][0], signal.SIGKILL)
        for pid in servers:
            os.kill(pid, signal.SIGKILL)
        while time.monotonic() < deadline and not all(
                t[i].restarts >= 1 and learner.pids[i] != seen["pids"][i]
                and t[i].updates > seen["updates"][i] + 1 for i in (0, 1)):
            time.sleep(0.1)
        learner.g.stop.set()

    thread = threading.Thread(target=faults, daemon=True)
    thread.start()
    result = learner.run()
    thread.join(timeout=5.0)

    assert seen.get("servers"), "worker 1 had no fdm_server children to kill"
    assert not learner._failures
    doc = json.loads((tmp_path / "summary.json").read_text())
    assert doc["backend"] == "ray"
    workers = {w["id"]: w for w in doc["workers"]}
    assert {w["node_id"] for w in workers.values()} == set(cluster)  # one worker on each node
    for i in (0, 1):  # both came back in a new process and their gradients were applied after it
        assert workers[i]["restarts"] >= 1, workers[i]
        assert learner.pids[i] != seen["pids"][i]
        assert workers[i]["updates"] > seen["updates"][i] + 1
    assert doc["restarts"] >= 2
    assert doc["updates"] == result.updates == sum(w["updates"] for w in workers.values())
    assert doc["env_steps"] == result.env_steps == sum(w["env_steps"] for w in workers.values())
    assert load_checkpoint(tmp_path / "checkpoint.pt").step == result.env_steps
    from agents.rl.tensorboard import read_scalars

    scalars = read_scalars(tmp_path / "tb")
    assert "train/policy_loss" in scalars and "workers/0/restarts" in scalars  # the embedded tags, and more
    assert max(v for _, v in scalars["workers/0/restarts"]) >= 1
    from agents.rl.tensorboard import learning_rate_tag

    # lr_anneal on Ray: the learner applied the decaying rates its workers reported, restarts and all
    rates = [v for _, v in sorted(scalars[learning_rate_tag("critic")])]
    assert max(rates) < Args.learning_rate and rates[-1] < rates[0]

    resumed = RayLearner(_args(tmp_path, result.env_steps + 40, resume=True), SWARM).run()
    assert resumed.env_steps >= result.env_steps + 40
    assert resumed.updates > result.updates  # the optimiser's step count carried over and went on
    assert load_checkpoint(tmp_path / "checkpoint.pt").step == resumed.env_steps


@pytest.mark.timeout(2 * FAULT_WAIT_S)
def test_a_worker_that_keeps_failing_stops_the_run_with_its_report(cluster: list[str],
                                                                   tmp_path: Path) -> None:
    from agents.rl.a3c.messages import WorkerError
    from agents.rl.a3c.ray_backend import RayLearner, RayOptions
    from tests.agents.test_a3c import point_env

    # the run ends by the second failure; the time limit only stops a broken learner
    args = Args(mode="a3c", workers=2, t_max=5, hidden=(8,), total_env_steps=10**6, run_dir=str(tmp_path),
                tensorboard=False, max_seconds=1.5 * FAULT_WAIT_S)
    learner = RayLearner(args, functools.partial(point_env, crash_worker=1), RayOptions(max_restarts=1))
    with pytest.raises(WorkerError) as err:
        learner.run()
    assert [f.worker_id for f in err.value.failures] == [1]
    # the environment's own error at step 7 of the second incarnation: after the first failure the
    # learner sends nothing until a new incarnation answers, so no call reaches the old one again
    boom = re.search(r"RuntimeError: boom at step (\d+)", err.value.failures[0].traceback)
    assert boom is not None and int(boom.group(1)) == 7, err.value.failures[0].traceback
    doc = json.loads((tmp_path / "summary.json").read_text())
    workers = {w["id"]: w for w in doc["workers"]}
    # each incarnation: steps 1-5 are one update, step 7 raises; after one restart the run stops
    assert workers[1]["restarts"] == 1 and workers[1]["updates"] == 2
    assert workers[0]["updates"] >= 1 and workers[0]["restarts"] == 0
    assert load_checkpoint(tmp_path / "checkpoint.pt").step == doc["env_steps"]
