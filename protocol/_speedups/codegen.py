"""Generated functions for the hot path: one place compiles source text, and nothing else does.

A generated function is what ``dataclasses`` does for ``__init__``: source text built from a fixed
description (a chunk list, a field table), compiled once at import or load time. Its source holds
only identifiers and ``repr()`` literals its caller made, never file content; it runs with no
builtins, so every name it uses is bound in its namespace by the caller.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

__all__ = ["define_function", "layout_twin", "slot_names"]


def define_function(name: str, params: str, body: list[str], namespace: dict[str, Any]) -> Callable[..., Any]:
    """``def name(params): body`` compiled in ``namespace`` with no builtins (bind the ones the body
    uses, ``len`` or ``float`` for instance, in ``namespace``), and returned."""
    source = f"def {name}({params}):\n" + "".join(f"    {line}\n" for line in body)
    namespace["__builtins__"] = {}
    exec(compile(source, f"<generated {name}>", "exec"), namespace)
    fn: Callable[..., Any] = namespace[name]
    return fn


def slot_names(cls: type) -> tuple[str, ...] | None:
    """The data slots of a class whose instances have no ``__dict__`` (None if they have one)."""
    if any("__dict__" in vars(k) for k in cls.__mro__ if k is not object):
        return None
    names: list[str] = []
    for k in cls.__mro__:
        slots = vars(k).get("__slots__", ())
        names += [slots] if isinstance(slots, str) else list(slots)
    return tuple(n for n in names if n != "__weakref__")


def layout_twin(cls: type, kept: Sequence[str]) -> type:
    """A plain class with the slots of ``cls`` and none of its methods (no frozen ``__setattr__``), so
    that a generated builder can fill an instance with ordinary stores -- which CPython 3.11
    specialises to one pointer write per slot, where a frozen ``__init__`` makes one
    ``object.__setattr__`` call per field -- and then switch its ``__class__`` to ``cls`` (CPython
    allows that between classes with the same slot layout). The frozen ``__init__`` and its
    ``__post_init__`` checks are bypassed: the builder must produce only values they would accept.

    Only for a class that derives from ``object`` alone and whose slots are exactly the ``kept``
    fields: a slot left unfilled would read as AttributeError. The switch is tried once here; CPython
    refuses it for classes with a ``__weakref__`` slot (its layout check miscounts that slot).
    """
    slots = slot_names(cls)
    if cls.__bases__ != (object,) or slots is None or sorted(slots) != sorted(kept):
        raise TypeError(f"{cls.__name__}: slots {slots} are not exactly the built fields {list(kept)}")
    body = {"__slots__": vars(cls)["__slots__"], "__module__": cls.__module__}
    twin = type(f"_{cls.__name__}Layout", (), body)
    probe: Any = object.__new__(twin)
    probe.__class__ = cls  # TypeError here if CPython finds the layouts incompatible
    return twin
