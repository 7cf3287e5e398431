"""Copy the testbed's protocol files into FlightGear's ``Protocol/`` directory, unchanged."""

from __future__ import annotations

import filecmp
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import protocol

DEFAULT_FG_ROOT = Path("/usr/share/games/flightgear")
PROTOCOL_NAMES = ("testbed-ctrls", "testbed-ctrls-ascii", "testbed-state", "testbed-state-ascii")


@dataclass(frozen=True)
class Copied:
    """One installed file: where from, where to, and whether it was new, replaced or already there."""

    source: Path
    target: Path
    status: str  # "copied" | "replaced" | "unchanged"


def default_fg_root() -> Path:
    """$FG_ROOT if set, else Debian's /usr/share/games/flightgear."""
    env = os.environ.get("FG_ROOT")
    return Path(env) if env else DEFAULT_FG_ROOT


def protocol_files() -> list[Path]:
    """The shipped testbed protocol files (protocol/xml/*.xml)."""
    return [protocol.xml_path(name) for name in PROTOCOL_NAMES]


def install_protocols(fg_root: Path | None = None) -> list[Copied]:
    """Copy every testbed protocol file to ``fg_root/Protocol`` and say what happened to each.

    ``fg_root`` must exist (FG_ROOT, or a directory later given to fgfs as ``--data=DIR``);
    ``Protocol/`` is created inside it if missing. Raises ``FileNotFoundError`` for a missing
    root and ``PermissionError`` (with a hint) when the directory is not writable.
    """
    root = fg_root or default_fg_root()
    if not root.is_dir():
        raise FileNotFoundError(f"FlightGear root {root} does not exist (give --fg-root DIR)")
    target_dir = root / "Protocol"
    try:
        target_dir.mkdir(exist_ok=True)
        return [_copy_one(src, target_dir / src.name) for src in protocol_files()]
    except PermissionError as exc:
        raise PermissionError(
            f"cannot write to {target_dir}: {exc.strerror}; run as root (sudo) or "
            "give --fg-root DIR and start fgfs with --data=DIR"
        ) from exc


def _copy_one(source: Path, target: Path) -> Copied:
    if target.exists():
        if filecmp.cmp(source, target, shallow=False):
            return Copied(source, target, "unchanged")
        shutil.copyfile(source, target)
        return Copied(source, target, "replaced")
    shutil.copyfile(source, target)
    return Copied(source, target, "copied")


def report(copied: list[Copied]) -> str:
    """Human-readable lines, one per file."""
    return "\n".join(f"{c.status:9s} {c.source.name} -> {c.target}" for c in copied)
