"""Atomic checkpoints: model + optimiser + step + config, loaded with ``torch.load(weights_only=True)``.

A checkpoint is written to a temporary file in the target's own directory, flushed and fsync'ed, then
moved over the target with ``os.replace`` (atomic on POSIX) and the directory fsync'ed: a run killed
at any instant leaves either the previous checkpoint or the new one, never a torn file. The full
config is written the same way beside it as JSON (``checkpoint.pt`` -> ``checkpoint.json``), for
people and tools that should not need torch to see what a run was.

Only tensors and primitive containers are saved (state dicts, ints, floats, strings, lists, dicts),
which is what ``weights_only=True`` loading accepts: loading a checkpoint never runs pickled code.

Every file carries a SHA-256 ``digest`` of its content (tensor bytes, shapes, dtypes, every key and
primitive, in order): torch's archive format checks no checksum, so a flipped bit in a weight would
otherwise load silently. Loading checks it (files written before it existed have none and load as
they are), and every way a file can be bad (missing, empty, text, truncated, damaged, another
format) is one ``CheckpointError`` line naming the file. ``require_checkpoint`` is the ``--resume``
check: no checkpoint to resume from is an error, not a fresh start.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import tempfile
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import torch
from torch import nn

FORMAT = "swarm-testbed/checkpoint/v1"


class CheckpointError(Exception):
    """A checkpoint file is missing, unreadable or not one of ours (the message names the file)."""


@dataclass(frozen=True)
class Checkpoint:
    """What ``load_checkpoint`` returns."""

    path: Path
    step: int
    config: dict[str, Any]
    model_state: dict[str, Any]
    optimizer_state: dict[str, Any] | None
    extra: dict[str, Any]


def _snapshot(value: Any) -> Any:
    """``value`` with every tensor copied: what is hashed is then what is written, even when the live
    tensors are shared memory that A3C workers go on updating while the learner saves."""
    if isinstance(value, torch.Tensor):
        return value.detach().clone()
    if isinstance(value, dict):  # a state_dict's OrderedDict stays one, with its module versions
        out = type(value)((key, _snapshot(item)) for key, item in value.items())
        if hasattr(value, "_metadata"):
            out._metadata = value._metadata  # type: ignore[attr-defined]
        return out
    if isinstance(value, list | tuple):
        return type(value)(_snapshot(item) for item in value)
    return value


def _walk(value: Any, h: Any) -> None:
    """Feed a canonical rendering of ``value`` (tensors and primitive containers) to hash ``h``."""
    if isinstance(value, torch.Tensor):
        t = value.detach().cpu().contiguous().reshape(-1)
        h.update(f"T{t.dtype}{tuple(value.shape)}".encode())
        h.update(t.view(torch.uint8).numpy().tobytes())
    elif isinstance(value, Mapping):
        h.update(f"D{len(value)}".encode())
        for key, item in value.items():
            _walk(key, h)
            _walk(item, h)
    elif isinstance(value, list | tuple):
        h.update(f"L{len(value)}".encode())
        for item in value:
            _walk(item, h)
    else:
        h.update(f"P{type(value).__name__}:{value!r};".encode())


def digest(payload: Mapping[str, Any]) -> str:
    """SHA-256 (hex) of a checkpoint payload, its ``digest`` entry left out."""
    h = hashlib.sha256()
    _walk({k: v for k, v in payload.items() if k != "digest"}, h)
    return h.hexdigest()


def one_line(text: str, limit: int = 200) -> str:
    """The first non-blank line of ``text``, at most ``limit`` characters."""
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    first = lines[0] if lines else ""
    return first if len(first) <= limit else first[: limit - 3] + "..."


def require_checkpoint(path: Path | str, flag: str = "--resume") -> Path:
    """``path`` if a checkpoint file is there; else ``CheckpointError`` (a resume with nothing to resume)."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{flag}: no checkpoint at {path} (start without {flag} to train from step 0)")
    return path


def config_path(path: Path) -> Path:
    """The JSON file written beside a checkpoint."""
    return path.with_suffix(".json")


def _fsync_dir(directory: Path) -> None:
    # Makes the rename itself durable; some filesystems refuse O_RDONLY on a directory, hence suppress.
    with contextlib.suppress(OSError):
        fd = os.open(directory, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _remove_stale_temps(path: Path) -> None:
    """Temp files of this target left behind by a writer that was killed mid-write."""
    for stale in path.parent.glob(f".{path.name}.*.tmp"):
        with contextlib.suppress(OSError):
            stale.unlink()


@contextlib.contextmanager
def _atomic_file(path: Path) -> Iterator[IO[bytes]]:
    path.parent.mkdir(parents=True, exist_ok=True)
    _remove_stale_temps(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            yield f
            f.flush()
            os.fchmod(f.fileno(), 0o644)  # mkstemp's 0600 would make shipped policies owner-only
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    _fsync_dir(path.parent)


def atomic_write(path: Path | str, write: Callable[[IO[bytes]], object]) -> None:
    """Call ``write(file)`` on a temp file beside ``path``, then atomically replace ``path`` with it."""
    with _atomic_file(Path(path)) as f:
        write(f)


def atomic_write_json(path: Path | str, data: Mapping[str, Any]) -> None:
    """Write ``data`` as indented JSON, atomically."""
    text = json.dumps(data, indent=2, sort_keys=True) + "\n"
    atomic_write(path, lambda f: f.write(text.encode()))


def save_checkpoint(path: Path | str, *, model: nn.Module, optimizer: torch.optim.Optimizer | None,
                    step: int, config: Mapping[str, Any], extra: Mapping[str, Any] | None = None) -> Path:
    """Atomically write a checkpoint to ``path`` and its config to ``config_path(path)``.

    Args:
        model: its ``state_dict`` is saved.
        optimizer: its ``state_dict`` is saved (``None`` for none).
        step: the learner's global step count (environment steps); ``--resume`` continues from it.
        config: JSON-serialisable mapping of the run's full configuration.
        extra: more primitive data to carry (update counter, RNG state as a tensor, metrics).
    """
    path = Path(path)
    try:
        config_json = json.loads(json.dumps(dict(config)))
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"config for {path} is not JSON-serialisable: {exc}") from None
    payload = _snapshot({
        "format": FORMAT,
        "step": int(step),
        "config": config_json,
        "model": model.state_dict(),
        "optimizer": None if optimizer is None else optimizer.state_dict(),
        "extra": dict(extra or {}),
    })
    payload["digest"] = digest(payload)
    atomic_write(path, lambda f: torch.save(payload, f))
    atomic_write_json(config_path(path), {"format": FORMAT, "checkpoint": path.name, "step": int(step),
                                          "saved_unix_s": round(time.time(), 3), "config": config_json})
    return path


def load_tagged(path: Path, fmt: str, error: type[Exception], what: str) -> dict[str, Any]:
    """``torch.load(weights_only=True)`` of a dict tagged ``format = fmt``, else ``error`` naming ``what``."""
    if not path.is_file():
        raise error(f"no {what} at {path}")
    try:
        with open(path, "rb") as f:
            head = f.read(4)
    except OSError as exc:
        raise error(f"{path}: cannot read the {what}: {exc.strerror or exc}") from None
    if not head:
        raise error(f"{path} is not a readable {what}: the file is empty")
    if head != b"PK\x03\x04":  # torch.save's zip archive
        raise error(f"{path} is not a readable {what}: not a torch archive (it starts with {head!r})")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises several unrelated types for a damaged file
        raise error(f"{path} is not a readable {what}: truncated or damaged "
                    f"({type(exc).__name__}: {one_line(str(exc))})") from None
    if not isinstance(payload, dict) or payload.get("format") != fmt:
        raise error(f"{path} is not a {fmt} file")
    if "digest" in payload:
        try:
            intact = payload["digest"] == digest(payload)
        except Exception:  # noqa: BLE001 - a damaged entry of a type torch accepted but we never write
            intact = False
        if not intact:
            raise error(f"{path} is not a readable {what}: damaged (its content does not match its "
                        "SHA-256 digest)")
    return payload


def load_checkpoint(path: Path | str) -> Checkpoint:
    """Read a checkpoint with ``torch.load(weights_only=True)``; raises ``CheckpointError`` if it is bad."""
    path = Path(path)
    payload = load_tagged(path, FORMAT, CheckpointError, "checkpoint")
    try:
        return Checkpoint(path=path, step=int(payload["step"]), config=dict(payload["config"]),
                          model_state=payload["model"], optimizer_state=payload["optimizer"],
                          extra=dict(payload["extra"]))
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"{path} lacks a part of a checkpoint: {type(exc).__name__}: "
                              f"{one_line(str(exc))}") from None


def restore(path: Path | str, model: nn.Module, optimizer: torch.optim.Optimizer | None) -> Checkpoint:
    """Load ``path`` into ``model`` (strictly) and ``optimizer``, and return the checkpoint."""
    ckpt = load_checkpoint(path)
    try:
        model.load_state_dict(ckpt.model_state)
    except (RuntimeError, KeyError, TypeError) as exc:
        raise CheckpointError(f"{ckpt.path} does not fit this model: {one_line(str(exc))}") from None
    if optimizer is not None:
        if ckpt.optimizer_state is None:
            raise CheckpointError(f"{ckpt.path} holds no optimiser state to resume from")
        try:
            optimizer.load_state_dict(ckpt.optimizer_state)
        except (ValueError, KeyError, TypeError) as exc:
            raise CheckpointError(f"{ckpt.path}: its optimiser state does not fit: "
                                  f"{one_line(str(exc))}") from None
    return ckpt
