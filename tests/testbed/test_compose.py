"""docker-compose.yml: valid against the Compose specification's JSON schema, and the same swarm,
ports and commands as the built-in scenario (read here straight from default.toml)."""

from __future__ import annotations

import copy
import json
import tomllib
from pathlib import Path
from typing import Any

import jsonschema
import pytest
import yaml

from testbed.run import compose, scenario

ROOT = Path(__file__).resolve().parents[2]
SCHEMA = json.loads((ROOT / "testbed" / "schemas" / "compose-spec.json").read_text())


def load_compose() -> dict[str, Any]:
    doc = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    assert isinstance(doc, dict)
    return doc


def validate(doc: dict[str, Any]) -> None:
    # The file names draft 2019-09 as "http://json-schema.org/draft/2019-09/schema#", which jsonschema
    # does not recognise by that spelling: pick the draft explicitly.
    jsonschema.Draft201909Validator.check_schema(SCHEMA)
    jsonschema.Draft201909Validator(SCHEMA).validate(doc)


def test_schema_is_the_compose_specification() -> None:
    assert SCHEMA["title"] == "Compose Specification"
    assert "2019-09" in SCHEMA["$schema"]
    assert "profiles" in SCHEMA["definitions"]["service"]["properties"]


def test_compose_file_validates_against_the_schema() -> None:
    validate(load_compose())


@pytest.mark.parametrize("breakage", ["unknown_key", "bad_ports_type", "no_services_map"])
def test_schema_rejects_broken_files(breakage: str) -> None:
    doc = copy.deepcopy(load_compose())
    if breakage == "unknown_key":
        doc["services"]["fdm-tgt"]["comand"] = ["x"]
    elif breakage == "bad_ports_type":
        doc["services"]["fdm-tgt"]["ports"] = "5500"
    else:
        doc["services"] = ["fdm-tgt"]
    with pytest.raises(jsonschema.ValidationError):
        validate(doc)


def test_compose_file_is_up_to_date_with_its_generator() -> None:
    assert (ROOT / "docker-compose.yml").read_text() == compose.render(scenario.load())


def arg(command: list[str], flag: str) -> str:
    return command[command.index(flag) + 1]


def all_args(command: list[str], flag: str) -> list[str]:
    return [command[i + 1] for i, a in enumerate(command) if a == flag]


def test_services_ports_and_commands_match_default_toml() -> None:
    toml = tomllib.loads((ROOT / "testbed" / "scenarios" / "default.toml").read_text())
    doc = load_compose()
    services = doc["services"]
    p = toml["ports"]
    aircraft = toml["aircraft"]
    names = {f"{kind}-{a['callsign'].lower()}" for a in aircraft for kind in ("fdm", "agent")}
    assert set(services) == names | {"viewer", "ray-head", "ray-worker"}

    def port(i: int, key: str) -> int:
        return p["base"] + i * p["stride"] + p[key]

    target_ports = [port(i, "target") for i, a in enumerate(aircraft) if a["role"] == "tracker"]
    for i, a in enumerate(aircraft):
        cs, low = a["callsign"], a["callsign"].lower()
        fdm, agent = services[f"fdm-{low}"], services[f"agent-{low}"]
        for svc in (fdm, agent):
            assert svc["image"] == "swarm-testbed:latest" and svc["build"]["context"] == "."
            assert svc["networks"] == ["swarm"]
        cmd = fdm["command"]
        assert cmd[:3] == ["python", "-m", "fdm_server"]
        assert arg(cmd, "--aircraft") == a["model"] and arg(cmd, "--callsign") == cs
        assert arg(cmd, "--listen") == f"0.0.0.0:{port(i, 'ctrl')}"
        assert arg(cmd, "--mgmt") == f"0.0.0.0:{port(i, 'mgmt')}"
        assert arg(cmd, "--mode") == "realtime"
        assert float(arg(cmd, "--physics-hz")) == toml["rates"]["physics_hz"]
        assert float(arg(cmd, "--state-hz")) == toml["rates"]["state_hz"]
        for key, flag in (("lat_deg", "--lat-deg"), ("lon_deg", "--lon-deg"), ("alt_ft", "--alt-ft"),
                          ("heading_deg", "--heading-deg"), ("speed_kt", "--speed-kt")):
            assert float(arg(cmd, flag)) == pytest.approx(a["initial"][key], abs=1e-6)
        routes = all_args(cmd, "--state-to")
        assert f"agent-{low}:{port(i, 'agent')}" in routes
        if a["role"] == "target":
            trackers = [t["callsign"].lower() for t in aircraft if t["role"] == "tracker"]
            assert [r for r in routes if not r.startswith(f"agent-{low}:")] == [
                f"agent-{t}:{tp}" for t, tp in zip(trackers, target_ports, strict=True)]
        assert arg(cmd, "--mp-to") == "viewer:5000"
        published = [f"127.0.0.1:{q}:{q}/udp" for q in (port(i, "ctrl"), port(i, "mgmt"))]
        assert sorted(fdm["ports"]) == sorted(published)

        cmd = agent["command"]
        assert cmd[:3] == ["python", "-m", "testbed.run.agent_proc"]
        assert arg(cmd, "--role") == a["role"] and arg(cmd, "--callsign") == cs
        assert arg(cmd, "--ctrl") == f"fdm-{low}:{port(i, 'ctrl')}"
        assert arg(cmd, "--state-listen") == f"0.0.0.0:{port(i, 'agent')}"
        assert float(arg(cmd, "--agent-hz")) == toml["rates"]["agent_hz"]
        assert agent["depends_on"] == [f"fdm-{low}"]
        if a["role"] == "tracker":
            assert arg(cmd, "--target-listen") == f"0.0.0.0:{port(i, 'target')}"
            slot = a["slot"]
            assert [float(v) for v in arg(cmd, "--slot").split(",")] == [slot["aft_m"], slot["right_m"],
                                                                         slot.get("up_m", 0)]
        else:
            assert int(arg(cmd, "--course-seed")) == toml["course"]["seed"]


def test_viewer_is_optional_and_runs_flightgear_multiplayer() -> None:
    viewer = load_compose()["services"]["viewer"]
    assert viewer["profiles"] == ["viewer"]
    assert viewer["build"] == {"context": ".", "target": "viewer"}
    assert viewer["command"][0].endswith("fgfs")
    assert "--multiplay=in,10,0.0.0.0,5000" in viewer["command"]


def test_train_profile_is_a_ray_head_and_scalable_ray_workers() -> None:
    services = load_compose()["services"]
    head, worker = services["ray-head"], services["ray-worker"]
    for svc in (head, worker):
        assert svc["profiles"] == ["train"] and svc["build"] == {"context": ".", "target": "trainer"}
        assert svc["command"][:2] == ["ray", "start"] and "--block" in svc["command"]
        # scalable with --scale ray-worker=N: no fixed name, no host ports to collide on
        assert "container_name" not in svc and "ports" not in svc
    assert "--head" in head["command"] and "--num-cpus=0" in head["command"]
    assert f"--address=ray-head:{compose.RAY_PORT}" in worker["command"]
    assert worker["depends_on"] == ["ray-head"]
    untouched = [n for n, s in services.items() if n not in ("ray-head", "ray-worker", "viewer")]
    assert all("profiles" not in services[n] for n in untouched)  # `docker compose up` starts no trainer
    text = (ROOT / "Dockerfile").read_text()
    assert "FROM testbed AS trainer" in text and "ray==2.60.0" in text


def test_dockerfile_builds_both_targets_from_the_repository() -> None:
    text = (ROOT / "Dockerfile").read_text()
    assert "AS testbed" in text and "FROM testbed AS viewer" in text
    for package in ("protocol", "fdm_server", "agents", "testbed"):
        assert f"COPY {package} ./{package}" in text
