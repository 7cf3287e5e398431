"""``testbed doctor``: is this installation the testbed's, and can it fly? Says what to do otherwise.

Checks, in order (each one ``ok``, ``note`` (optional part missing or worth knowing) or ``problem``):

* ``packages``  -- each top-level import name (``protocol``, ``fdm_server``, ``agents``,
  ``testbed``, ``bench``) resolves to this project's folder, and no other installed distribution
  ships a top-level package of the same name (``agents`` and ``protocol`` are common names: an
  agents SDK installs ``agents/`` too, and whichever was installed last overwrote the other's
  files); for a regular (non-editable) install, each package's ``__init__.py`` still has the hash
  our distribution's RECORD lists.
* ``torch``     -- importable, inside the range the project requires, CPU or CUDA build.
* ``jsbsim``    -- importable and loads the c172p the servers fly.
* ``flightgear`` -- optional (the viewer, the cockpit and the conformance tests): ``fgfs`` found,
  and the testbed's protocol files installed in FG_ROOT.

Exit status 1 when any check is a problem, else 0. Each check is a plain function returning
``Check`` rows, so tests can call them on their own.
"""

from __future__ import annotations

import base64
import hashlib
import importlib.metadata
import importlib.util
import os
import shutil
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import click

DIST_NAME = "swarm-testbed"
PACKAGES = ("protocol", "fdm_server", "agents", "testbed", "bench")
"""The project's top-level import names (pyproject.toml's packages.find)."""

Status = Literal["ok", "note", "problem"]


@dataclass(frozen=True, slots=True)
class Check:
    """One finding: what was checked, how it stands, what was seen, what to do (if anything)."""

    name: str
    status: Status
    detail: str
    fix: str = ""


def project_root() -> Path:
    """The folder holding this project's packages (this file is ``ROOT/testbed/cli/doctor.py``)."""
    return Path(__file__).resolve().parents[2]


def _distribution(name: str = DIST_NAME) -> importlib.metadata.Distribution | None:
    try:
        return importlib.metadata.distribution(name)
    except importlib.metadata.PackageNotFoundError:
        return None


def _top_level_owners(names: Iterable[str], ours: str = DIST_NAME) -> dict[str, list[str]]:
    """For each import name, the other installed distributions whose files include ``NAME/``."""
    wanted = set(names)
    owners: dict[str, list[str]] = {n: [] for n in wanted}
    for dist in importlib.metadata.distributions():
        dist_name = dist.metadata["Name"] or "?"
        if dist_name.lower().replace("_", "-") == ours:
            continue
        tops = {f.parts[0] for f in (dist.files or []) if len(f.parts) > 1}
        for name in wanted & tops:
            if dist_name not in owners[name]:
                owners[name].append(dist_name)
    return owners


def _record_hash_mismatch(dist: importlib.metadata.Distribution, package: str, location: Path) -> str:
    """``NAME/__init__.py`` if its bytes differ from the hash in ``dist``'s RECORD, else ''."""
    for f in dist.files or []:
        if f.parts == (package, "__init__.py") and f.hash is not None and f.hash.mode == "sha256":
            path = location / "__init__.py"
            if not path.is_file():
                return str(path)
            digest = base64.urlsafe_b64encode(hashlib.sha256(path.read_bytes()).digest()).rstrip(b"=")
            return "" if digest.decode() == f.hash.value else str(path)
    return ""


def check_packages(root: Path | None = None, packages: Iterable[str] = PACKAGES) -> list[Check]:
    """Each top-level package comes from ``root`` (default: this project) and nobody else ships it."""
    root = root or project_root()
    packages = list(packages)
    dist = _distribution()
    owners = _top_level_owners(packages)
    venv_fix = ("install the testbed in its own virtual environment: python -m venv .venv && "
                ". .venv/bin/activate && pip install -e .")
    out = []
    for name in packages:
        spec = importlib.util.find_spec(name)
        if spec is None or not spec.submodule_search_locations:
            out.append(Check(f"package {name}", "problem", "not importable as a package",
                             f"pip install -e {root} (or set PYTHONPATH={root})"))
            continue
        locations = [Path(p).resolve() for p in spec.submodule_search_locations]
        expected = (root / name).resolve()
        if spec.origin is None or locations != [expected]:
            where = ", ".join(map(str, locations))
            out.append(Check(f"package {name}", "problem",
                             f"imported from {where}, not this project's {expected}",
                             f"a foreign '{name}' package shadows ours: {venv_fix}"))
            continue
        others = owners.get(name, [])
        if others:
            out.append(Check(f"package {name}", "problem",
                             f"also installed by {', '.join(sorted(others))}: "
                             "one overwrote the other's files",
                             f"pip uninstall {' '.join(sorted(others))}, or {venv_fix}"))
            continue
        changed = _record_hash_mismatch(dist, name, expected) if dist is not None else ""
        if changed:
            out.append(Check(f"package {name}", "problem",
                             f"{changed} is not the file {DIST_NAME} installed (overwritten)",
                             f"pip install --force-reinstall --no-deps {DIST_NAME}, and {venv_fix}"))
            continue
        out.append(Check(f"package {name}", "ok", str(expected)))
    return out


def torch_requirement(root: Path | None = None) -> str:
    """The project's torch requirement (``torch>=...``): the checkout's pyproject.toml, else the
    installed distribution's metadata."""
    import tomllib

    pyproject = (root or project_root()) / "pyproject.toml"
    reqs: list[str] = []
    if pyproject.is_file():
        reqs = [str(r) for r in tomllib.loads(pyproject.read_text())["project"]["dependencies"]]
    elif (dist := _distribution()) is not None:
        reqs = [r.split(";")[0] for r in dist.requires or []]
    for req in reqs:
        name = req.strip().split(" ")[0]
        if name.startswith("torch") and not name.startswith(("torchvision", "torchaudio")):
            return req.strip()
    return "torch"


def check_torch(requirement: str | None = None) -> list[Check]:
    """torch imports, lies in the required range; which build (CPU or CUDA) and whether it can run."""
    from packaging.requirements import Requirement
    from packaging.version import Version

    req = Requirement(requirement or torch_requirement())
    cpu_fix = (f"pip install '{req}' --index-url https://download.pytorch.org/whl/cpu "
               "(the CPU build; any build in the range works)")
    try:
        import torch
    except ImportError as exc:
        return [Check("torch", "problem", f"cannot import torch: {exc}", cpu_fix)]
    version = str(torch.__version__)
    if Version(version) not in req.specifier:
        return [Check("torch", "problem", f"torch {version} is outside the project's range {req.specifier}",
                      cpu_fix)]
    cuda = torch.version.cuda
    if cuda is None:
        return [Check("torch", "ok", f"torch {version}, CPU build (in {req.specifier})")]
    if torch.cuda.is_available():
        return [Check("torch", "ok", f"torch {version}, CUDA {cuda} build, GPU available "
                      f"(in {req.specifier})")]
    return [Check("torch", "note", f"torch {version}, CUDA {cuda} build but no GPU here: it runs on the CPU",
                  f"to save the CUDA libraries' disk space: {cpu_fix}")]


def check_jsbsim(aircraft: str = "c172p") -> list[Check]:
    """JSBSim imports and loads ``aircraft`` from its package's data (what fdm_server flies)."""
    try:
        import jsbsim
    except ImportError as exc:
        return [Check("jsbsim", "problem", f"cannot import jsbsim: {exc}", "pip install 'jsbsim>=1.2,<2'")]
    root = Path(jsbsim.get_default_root_dir())
    model = root / "aircraft" / aircraft / f"{aircraft}.xml"
    if not model.is_file():
        return [Check("jsbsim", "problem", f"jsbsim {jsbsim.__version__} has no {model}",
                      "pip install --force-reinstall 'jsbsim>=1.2,<2' (the wheel ships the aircraft)")]
    jsbsim.FGJSBBase().debug_lvl = 0  # type: ignore[no-untyped-call]  # no banner on stdout
    fdm = jsbsim.FGFDMExec(str(root), None)
    if not fdm.load_model(aircraft):
        return [Check("jsbsim", "problem", f"jsbsim {jsbsim.__version__} cannot load {model}",
                      "pip install --force-reinstall 'jsbsim>=1.2,<2'")]
    return [Check("jsbsim", "ok", f"jsbsim {jsbsim.__version__}, {aircraft} loads ({model})")]


def check_flightgear(fgfs: str | None = None, fg_root: Path | None = None) -> list[Check]:
    """FlightGear (optional): ``fgfs`` found, its data folder, the testbed's protocol files in it."""
    from testbed.fg.headless import DEFAULT_FGFS
    from testbed.fg.install import default_fg_root, protocol_files

    exe = fgfs or (DEFAULT_FGFS if os.access(DEFAULT_FGFS, os.X_OK) else shutil.which("fgfs"))
    if exe is None or not os.access(exe, os.X_OK):
        return [Check("flightgear", "note", "fgfs not found (optional: the viewer, the cockpit, the "
                      "conformance tests)", "apt-get install flightgear (Debian bookworm: 2020.3)")]
    root = fg_root or default_fg_root()
    if not root.is_dir():
        return [Check("flightgear", "note", f"{exe} found, but no FlightGear data at {root}",
                      "set FG_ROOT to FlightGear's data folder")]
    missing = [p.name for p in protocol_files() if not (root / "Protocol" / p.name).is_file()]
    if missing:
        return [Check("flightgear", "note", f"{exe}; {root}/Protocol lacks {', '.join(missing)}",
                      "sudo testbed fg install (FlightGear as a server needs them; the viewer does not)")]
    return [Check("flightgear", "ok", f"{exe}, protocol files in {root}/Protocol")]


CHECKS: tuple[Callable[[], list[Check]], ...] = (check_packages, check_torch, check_jsbsim, check_flightgear)
"""Every check, in the order ``testbed doctor`` runs them."""


def run_checks(checks: Iterable[Callable[[], list[Check]]] = CHECKS) -> list[Check]:
    """Every check's rows; the package check first, and nothing that imports our packages if it fails
    (a foreign ``protocol`` would make the FlightGear check's imports fail confusingly)."""
    rows: list[Check] = []
    for check in checks:
        if check is check_flightgear and any(r.status == "problem" and r.name.startswith("package")
                                             for r in rows):
            rows.append(Check("flightgear", "note", "not checked: fix the packages first"))
            continue
        rows += check()
    return rows


def report(rows: Iterable[Check]) -> str:
    """The text ``testbed doctor`` prints: one line per check, an indented 'fix:' line under each."""
    lines = []
    for r in rows:
        lines.append(f"{r.status:<8} {r.name:<20} {r.detail}")
        if r.fix and r.status != "ok":
            lines.append(f"{'':<8} {'':<20} fix: {r.fix}")
    return "\n".join(lines)


@click.command("doctor")
def doctor_cmd() -> None:
    """Check this installation: our packages (not foreign ones of the same name), torch, JSBSim, FlightGear.

    Prints one line per check (ok, note, problem) and what to do about each that is not ok.
    Exit status 1 if any is a problem.

    \b
    Example:
      testbed doctor
    """
    rows = run_checks()
    click.echo(report(rows))
    problems = [r for r in rows if r.status == "problem"]
    if problems:
        click.echo(f"{len(problems)} problem(s) found.", err=True)
        raise SystemExit(1)
    click.echo("No problems found.")
