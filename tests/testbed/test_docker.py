"""The Dockerfile and .dockerignore agree with what docker-compose.yml runs (no image is built here).

Read as text: the base image is one Debian release, the C codec's setup.py and every package the
project installs are copied, the build context keeps them, torch is the CPU build, and the shipped
policies the compose agents fly are where the image links them.
"""

from __future__ import annotations

import fnmatch
import re
import tomllib
from pathlib import Path

import yaml

from testbed.run import compose

ROOT = Path(__file__).resolve().parents[2]
DOCKERFILE = (ROOT / "Dockerfile").read_text()


def ignored(path: str) -> bool:
    """Whether .dockerignore leaves ``path`` out of the build context (its plain patterns, no '!')."""
    patterns = [line.strip() for line in (ROOT / ".dockerignore").read_text().splitlines()
                if line.strip() and not line.startswith("#")]
    parts = Path(path).parts
    prefixes = ["/".join(parts[: i + 1]) for i in range(len(parts))]
    for pattern in patterns:
        plain = pattern.removeprefix("**/")
        for prefix in prefixes:
            if fnmatch.fnmatch(prefix, pattern) or (pattern.startswith("**/") and
                                                    fnmatch.fnmatch(Path(prefix).name, plain)):
                return True
    return False


def test_base_image_is_pinned_to_the_flightgear_debian_release() -> None:
    bases = re.findall(r"^FROM (\S+)", DOCKERFILE, flags=re.M)
    assert bases[0] == "python:3.11-slim-bookworm"
    assert all(b in ("python:3.11-slim-bookworm", "testbed") for b in bases)


def test_everything_the_install_needs_is_copied_and_kept_in_the_context() -> None:
    copied = set(re.findall(r"^COPY (.+) \S+$", DOCKERFILE, flags=re.M))
    sources = {src for line in copied for src in line.split()}
    assert {"pyproject.toml", "setup.py", "README.md"} <= sources
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    packages = {p.rstrip("*") for p in pyproject["tool"]["setuptools"]["packages"]["find"]["include"]}
    assert packages <= sources
    for src in sources:
        assert not ignored(src), f".dockerignore drops {src}, which the Dockerfile copies"
    for kept in ("agents/policies/target_a2c.pt", "protocol/generic/_rawcodec.c",
                 "protocol/xml/testbed-state.xml"):
        assert not ignored(kept)
    for dropped in (".git/config", "runs/x/summary.json", "agents/__pycache__/x.pyc",
                    "protocol/_slotpack.cpython-311-x86_64-linux-gnu.so", "tests/testbed/test_docker.py"):
        assert ignored(dropped)


def test_torch_is_the_cpu_build_and_in_the_project_range() -> None:
    from packaging.requirements import Requirement
    from packaging.version import Version

    match = re.search(r'pip install "torch==([\d.]+)" --index-url https://download.pytorch.org/whl/cpu',
                      DOCKERFILE)
    assert match is not None
    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    torch_req = Requirement(next(d for d in deps if d.startswith("torch")))
    assert Version(match.group(1)) in torch_req.specifier
    assert DOCKERFILE.index("download.pytorch.org") < DOCKERFILE.index("pip install .")


def test_compose_agents_fly_the_shipped_policies_linked_in_the_image() -> None:
    assert "/opt/policies" in DOCKERFILE and compose.POLICY_DIR_IN_IMAGE == "/opt/policies"
    doc = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    agents = {name: svc["command"] for name, svc in doc["services"].items() if name.startswith("agent-")}
    assert agents
    for name, command in agents.items():
        policy = command[command.index("--policy") + 1]
        assert policy.startswith("/opt/policies/"), (name, policy)
        assert (ROOT / "agents" / "policies" / Path(policy).name).is_file()
    assert agents["agent-tgt"][agents["agent-tgt"].index("--policy") + 1].endswith("target_a2c.pt")
