"""docker-compose.yml from a scenario: the same servers, agents and routes as ``testbed up``.

``python -m testbed.run.compose [SCENARIO] > docker-compose.yml`` writes it (the committed file is the
built-in scenario's). Each aircraft's server is service ``fdm-<cs>``, its agent ``agent-<cs>``; the
routes are ``wiring``'s, with service names for hosts, on a private network whose subnet the
servers are told to accept senders from. Agents fly what ``testbed up`` would: ``policy = "auto"``
the shipped policy (``/opt/policies`` in the image, see the Dockerfile), ``"scripted"`` the
scripted pilot; a policy file of one's own is not in the image and is refused. There is no
recorder or stand-in pilot (those are ``testbed up``'s); ``restart: on-failure`` restarts what
dies. A FlightGear viewer (profile ``viewer``) receives every aircraft as multiplayer traffic on
the host's X display. Profile ``train`` is a Ray cluster for the A3C trackers: ``ray-head`` (no
CPUs of its own: it runs the learner) and ``ray-worker`` (one CPU, scalable: ``--scale
ray-worker=N``); each Ray worker actor starts its own fdm_servers inside its container on
loopback, so the trainers need no ports of the scenario's.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

from testbed.run import scenario as sc
from testbed.run import wiring
from testbed.run.scenario import AircraftSpec, Scenario

SUBNET = "10.55.0.0/24"
IMAGE = "swarm-testbed:latest"
VIEWER_IMAGE = "swarm-testbed:viewer"
VIEWER_MP_IN = 5000
VIEWER_MP_OUT = 5001
POLICY_DIR_IN_IMAGE = "/opt/policies"
"""Where the image links the installed ``agents/policies`` (the Dockerfile's ``ln -s``)."""
TRAIN_IMAGE = "swarm-testbed:trainer"
RAY_PORT = 6379
HEADER = """\
# Generated from testbed/scenarios/default.toml by `python -m testbed.run.compose` -- do not edit by hand;
# tests/testbed/test_compose.py checks it against the Compose specification and the scenario.
#   docker compose up --build                    # servers + agents of the built-in scenario
#   docker compose --profile viewer up --build   # ... and a FlightGear window (host X display)
#   docker compose --profile train up --build --scale ray-worker=4 ray-head ray-worker   # a Ray cluster;
#   docker compose exec ray-head testbed train trackers --backend ray --ray-address auto --workers 4
"""


def service_name(kind: str, callsign: str) -> str:
    """``fdm-tgt``, ``agent-trk1``: compose service (and host) names are lower case."""
    return f"{kind}-{callsign.lower()}"


def _host_of(kind: str, callsign: str) -> str | None:
    return {"bind": "0.0.0.0", "server": service_name("fdm", callsign),
            "agent": service_name("agent", callsign), "recorder": None}[kind]


def document(s: Scenario) -> dict[str, Any]:
    """The compose document for scenario ``s`` (its ``ports.base`` must be fixed, not 0)."""
    if s.ports.base == 0:
        raise ValueError(f"{s.source}: ports.base = 0 (automatic) cannot be written into a compose file")
    plan = wiring.Plan(s, s.ports.host, wiring.plan(s).ports, viewer=f"viewer:{VIEWER_MP_IN}")
    services: dict[str, Any] = {}
    for a in s.aircraft:
        ports = plan.of(a.callsign)
        server = list(wiring.server_argv(plan, a, a.initial, s.course.seed, "python", _host_of))
        services[service_name("fdm", a.callsign)] = _service(
            server + ["--allow", SUBNET, "--mgmt-allow", SUBNET],
            ports=[f"127.0.0.1:{p}:{p}/udp" for p in (ports.ctrl, ports.mgmt)])
        agent = list(wiring.agent_argv(plan, a, policy_in_image(a), None, "python", _host_of))
        services[service_name("agent", a.callsign)] = _service(
            agent, depends_on=[service_name("fdm", a.callsign)])
    services["viewer"] = _viewer()
    services.update(_ray_cluster())
    return {"services": services, "networks": {"swarm": {"ipam": {"config": [{"subnet": SUBNET}]}}}}


def policy_in_image(spec: AircraftSpec) -> str:
    """The agent's ``--policy`` inside the image: ``scripted``, or a shipped policy's path there."""
    import agents.policies as shipped
    from testbed.run.up import resolve_policy

    policy, _ = resolve_policy(spec)
    if policy == "scripted":
        return policy
    path = Path(policy)
    if path.parent != shipped.POLICY_DIR:
        raise ValueError(f"{spec.callsign}: policy file {path} is not in the image; a compose file flies "
                         'the shipped policies (policy = "auto") or the scripted pilot')
    return f"{POLICY_DIR_IN_IMAGE}/{path.name}"


def _service(command: list[str], **extra: Any) -> dict[str, Any]:
    return {"image": IMAGE, "build": {"context": ".", "target": "testbed"}, "command": command,
            "restart": "on-failure", "networks": ["swarm"], **extra}


def _viewer() -> dict[str, Any]:
    from testbed.fg.command import viewer_command

    return {
        "image": VIEWER_IMAGE, "build": {"context": ".", "target": "viewer"}, "profiles": ["viewer"],
        "command": viewer_command(VIEWER_MP_IN, VIEWER_MP_OUT, host="0.0.0.0"),
        "environment": {"DISPLAY": "${DISPLAY:-:0}"},
        "volumes": ["/tmp/.X11-unix:/tmp/.X11-unix"], "networks": ["swarm"],
    }


def _ray_cluster() -> dict[str, Any]:
    """Profile ``train``: a Ray head (runs the learner, no worker CPUs) and scalable Ray worker nodes."""
    def common() -> dict[str, Any]:  # fresh dicts per service: shared ones would become YAML anchors
        return {"image": TRAIN_IMAGE, "build": {"context": ".", "target": "trainer"}, "profiles": ["train"],
                "networks": ["swarm"], "shm_size": "1gb", "restart": "on-failure"}

    head = {**common(), "command": ["ray", "start", "--head", f"--port={RAY_PORT}", "--num-cpus=0",
                                    "--block"],
            "volumes": ["./runs:/home/swarm/runs"]}
    worker = {**common(), "command": ["ray", "start", f"--address=ray-head:{RAY_PORT}", "--num-cpus=1",
                                      "--block"],
              "depends_on": ["ray-head"]}
    return {"ray-head": head, "ray-worker": worker}


def render(s: Scenario) -> str:
    """The YAML text (header comment + document)."""
    import yaml  # type: ignore[import-untyped]

    body: str = yaml.safe_dump(document(s), sort_keys=False, width=108, default_flow_style=None)
    return HEADER + body


if __name__ == "__main__":
    sys.stdout.write(render(sc.load(sys.argv[1] if len(sys.argv) > 1 else None)))
