"""The one code-generation helper (``protocol.codegen``, implemented in ``protocol._speedups``)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import pytest

from protocol import codegen


def test_a_generated_function_runs_without_builtins_unless_they_are_bound() -> None:
    add = codegen.define_function("add", "a, b=1", ["return a + b + _k"], {"_k": 10})
    assert add(1) == 12 and add(1, 2) == 13 and add.__name__ == "add"
    size = codegen.define_function("size", "v", ["return len(v)"], {})
    with pytest.raises(NameError, match="len"):
        size([1, 2])
    assert codegen.define_function("size", "v", ["return len(v)"], {"len": len})([1, 2]) == 2


@dataclass(frozen=True, slots=True)
class Slotted:
    speed_mps: float = 0.0
    gear_norm: tuple[float, ...] = (0.0, 0.0, 0.0)


def _builder(cls: type) -> Any:
    names = [f.name for f in dataclasses.fields(cls)]
    body = ["obj = _new(_twin)", *(f"obj.{n} = {n}" for n in names), "obj.__class__ = _cls", "return obj"]
    namespace = {"_new": object.__new__, "_twin": codegen.layout_twin(cls, names), "_cls": cls}
    return codegen.define_function("build", ", ".join(names), body, namespace)


def test_a_slotted_class_is_built_through_its_layout_twin() -> None:
    got = _builder(Slotted)(2.5, (1.0, 0.5, -0.0))
    assert type(got) is Slotted and got == Slotted(2.5, (1.0, 0.5, -0.0)) and not hasattr(got, "__dict__")
    assert str(got.gear_norm[2]) == "-0.0" and hash(got) == hash(Slotted(2.5, (1.0, 0.5, -0.0)))
    with pytest.raises(dataclasses.FrozenInstanceError):  # still frozen: the plain stores were the twin's
        got.speed_mps = 1.0  # type: ignore[misc]


def test_slotted_classes_the_twin_cannot_stand_for_are_refused() -> None:
    @dataclass(frozen=True, slots=True, weakref_slot=True)
    class WithWeakref:
        speed_mps: float = 0.0
        gear_norm: tuple[float, ...] = ()

    @dataclass(frozen=True)
    class Plain:
        speed_mps: float = 0.0

    with pytest.raises(TypeError, match="layout differs"):  # CPython refuses the class switch
        codegen.layout_twin(WithWeakref, ["speed_mps", "gear_norm"])
    with pytest.raises(TypeError, match="not exactly the built fields"):
        codegen.layout_twin(Slotted, ["speed_mps"])
    with pytest.raises(TypeError, match="not exactly the built fields"):
        codegen.layout_twin(Plain, ["speed_mps"])
