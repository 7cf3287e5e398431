"""Suite-wide marks: which tests start OS processes (``make test-fast`` leaves them out), and which
start FlightGear (one ``xdist_group``, so ``make test``'s two workers never run two FlightGears).

A test "starts processes" when it launches an fdm_server, an agent, a learner, a spawned worker
or FlightGear. Those tests are marked ``process`` here, by module or by test, so that the list is
in one place; a test may also carry ``@pytest.mark.process`` itself. ``make test-fast`` runs
``-m "not process and not flightgear"``.
"""

from __future__ import annotations

import pytest

PROCESS_TESTS = (
    "tests/agents/test_a2c.py",
    "tests/agents/test_a3c",  # test_a3c.py and its siblings
    "tests/agents/test_envs.py",
    "tests/agents/test_checkpoints.py::test_sigkill_mid_write_never_leaves_a_torn_checkpoint",
    "tests/agents/test_shared_optim.py::test_step_count_and_moments_are_shared_across_processes",
    "tests/agents/test_srcw.py::test_shared_hyperparams_reach_a_live_worker",
    "tests/fdm_server/test_lifecycle.py",
    "tests/fdm_server/test_process.py",
    "tests/fdm_server/test_spin.py",
    "tests/testbed/test_agent_proc.py",
    "tests/testbed/test_cli_up.py",
    "tests/testbed/test_cli_tools.py::test_fdm_bad_aircraft_is_one_line_and_exit_2",
    "tests/testbed/test_cli_tools.py::test_bench_codec_quick_json_is_one_list_of_contract_rows",
    "tests/testbed/test_cli_tools.py::test_bench_swarm_throughput_",
    "tests/testbed/test_cli_tools.py::test_eval_",
    "tests/testbed/test_cli_tools.py::test_train_",
    "tests/testbed/test_learn.py",
    "tests/testbed/test_supervisor.py",
    "tests/testbed/test_up_",
    "tests/conformance/",
)

FLIGHTGEAR_TESTS = ("tests/conformance/", "tests/testbed/test_up_flightgear.py",
                    "tests/testbed/test_up_cockpit_fg.py")
"""Tests that start FlightGear. Under ``pytest -n 2 --dist loadgroup`` they form one group, run by one
worker in order: one FlightGear at a time, and one session FG_HOME whose navigation cache is built
once."""


@pytest.hookimpl(tryfirst=True)  # before pytest-xdist reads the groups
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if item.nodeid.startswith(PROCESS_TESTS):
            item.add_marker(pytest.mark.process)
        if item.nodeid.startswith(FLIGHTGEAR_TESTS) or item.get_closest_marker("flightgear"):
            item.add_marker(pytest.mark.xdist_group("flightgear"))
