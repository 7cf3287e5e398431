"""``testbed doctor`` on this machine's real installation, and on real foreign packages made here.

A foreign ``agents`` package (a folder first on PYTHONPATH) and a foreign distribution that ships
``agents/`` (a real .dist-info on sys.path) are built in tmp_path; torch, JSBSim and FlightGear are
the installed ones.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from testbed.cli import main
from testbed.cli.doctor import (
    PACKAGES,
    Check,
    check_flightgear,
    check_jsbsim,
    check_packages,
    check_torch,
    project_root,
    report,
    torch_requirement,
)

ROOT = Path(__file__).resolve().parents[2]


def test_doctor_passes_on_this_installation() -> None:
    result = CliRunner().invoke(main, ["doctor"])
    assert result.exit_code == 0, result.output
    lines = result.output.splitlines()
    for name in PACKAGES:
        assert any(line.startswith("ok") and f"package {name}" in line for line in lines), result.output
    assert any(line.startswith("ok") and " torch " in line and "CPU build" in line for line in lines)
    assert any(line.startswith("ok") and "c172p loads" in line for line in lines)
    assert any(" flightgear " in line for line in lines)  # ok or note: optional either way
    assert "No problems found." in result.output


def test_packages_come_from_this_project() -> None:
    assert project_root() == ROOT
    rows = check_packages()
    assert [r.status for r in rows] == ["ok"] * len(PACKAGES)
    elsewhere = check_packages(root=ROOT / "not-here", packages=["agents"])
    assert elsewhere[0].status == "problem" and "not this project's" in elsewhere[0].detail
    assert "virtual environment" in elsewhere[0].fix
    missing = check_packages(packages=["no_such_package_xyz"])
    assert missing[0].status == "problem" and "not importable" in missing[0].detail


@pytest.mark.process
def test_a_foreign_agents_first_on_the_path_fails_the_doctor(tmp_path: Path) -> None:
    foreign = tmp_path / "site" / "agents"
    foreign.mkdir(parents=True)
    (foreign / "__init__.py").write_text('"""An agents SDK."""\n')
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path / "site"), str(ROOT)])}
    # from tmp_path, so the current directory (first on sys.path with -m) is not the checkout
    out = subprocess.run([sys.executable, "-m", "testbed.cli", "doctor"], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=180)
    assert out.returncode == 1, out.stdout + out.stderr
    agents_line = next(line for line in out.stdout.splitlines() if "package agents" in line)
    assert agents_line.startswith("problem") and str(foreign) in agents_line
    assert "fix: a foreign 'agents' package shadows ours" in out.stdout
    assert "1 problem(s) found." in out.stderr
    protocol_line = next(line for line in out.stdout.splitlines() if "package protocol" in line)
    assert protocol_line.startswith("ok")


def test_a_distribution_that_also_ships_agents_is_named(tmp_path: Path,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    info = tmp_path / "agents_sdk-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: agents-sdk\nVersion: 1.0\n")
    (info / "RECORD").write_text("agents/__init__.py,,\nagents/run.py,,\nagents_sdk-1.0.dist-info/RECORD,,\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    rows = {r.name: r for r in check_packages()}
    assert rows["package agents"].status == "problem"
    assert "also installed by agents-sdk" in rows["package agents"].detail
    assert "pip uninstall agents-sdk" in rows["package agents"].fix
    assert rows["package protocol"].status == "ok"


def test_torch_outside_the_range_is_a_problem_with_the_cpu_recipe() -> None:
    assert torch_requirement().startswith("torch") and "<" in torch_requirement()
    ok = check_torch()
    assert ok[0].status == "ok" and "CPU build" in ok[0].detail
    bad = check_torch("torch>=99")
    assert bad[0].status == "problem" and "outside the project's range" in bad[0].detail
    assert "download.pytorch.org/whl/cpu" in bad[0].fix


def test_jsbsim_and_flightgear_checks() -> None:
    assert check_jsbsim()[0].status == "ok"
    absent = check_jsbsim("no_such_aircraft")
    assert absent[0].status == "problem" and "no_such_aircraft" in absent[0].detail
    missing = check_flightgear(fgfs="/nonexistent/fgfs")
    assert missing[0].status == "note" and "apt-get install flightgear" in missing[0].fix
    text = report([Check("x", "problem", "broken", "do this"), Check("y", "ok", "fine", "unused")])
    assert text.splitlines()[1].strip() == "fix: do this" and "unused" not in text


def test_doctor_is_a_listed_command_with_help_and_an_example() -> None:
    runner = CliRunner()
    top = runner.invoke(main, ["--help"])
    assert top.exit_code == 0 and "  doctor " in top.output
    own = runner.invoke(main, ["doctor", "--help"], prog_name="testbed")
    assert own.exit_code == 0 and "Usage: testbed doctor" in own.output and "Example" in own.output
