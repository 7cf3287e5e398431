"""The C argument builder (``protocol._slotpack``) behind FGNetFDM's encoder.

The encoder with it and the one generated without it give the same bytes or the same error for
every frame, including frames whose slots were changed behind the frozen dataclass's back. CI
builds the module (setup.py); if the build failed this file fails rather than skip.
"""

from __future__ import annotations

import dataclasses
import struct
import sys
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol import LocalProtocolError, net_fdm
from protocol._slotpack import SlotPacker  # a failed build fails here, loudly
from protocol._struct_table import Field, StructTable

PURE_ENCODE = net_fdm.TABLE.compile_encoder(
    f"{net_fdm._COUNTS_OK} and {net_fdm._FINITE}",
    net_fdm._encode_checked,
    constants={"version": net_fdm.VERSION},
)
MSG = net_fdm.NetFDM(lon_rad=-2.1, lat_rad=0.65, alt_m=500.0, phi_rad=0.05, vcas_kt=95.0,
                     rpm=(2400.0, 0.0, 0.0, 0.0), num_engines=1, wow=(1, 1, 0))  # fmt: skip


def _outcome(fn: Any, msg: Any) -> Any:
    try:
        return fn(msg)
    except (LocalProtocolError, TypeError, AttributeError, struct.error) as exc:
        return type(exc), str(exc)


def test_the_module_is_built_and_net_fdm_encodes_through_it() -> None:
    assert "_slot_pack" in net_fdm.encode.__globals__
    assert "_slot_pack" not in PURE_ENCODE.__globals__
    assert net_fdm.encode(MSG) == PURE_ENCODE(MSG) == net_fdm._encode_checked(MSG)
    assert net_fdm.decode(net_fdm.encode(MSG)) == net_fdm.decode(PURE_ENCODE(MSG))


FLOAT = st.floats(allow_nan=True, allow_infinity=True, width=32) | st.sampled_from([-0.0, 1e300, -1e300])


@st.composite
def frames(draw: st.DrawFn) -> Any:
    changes: dict[str, Any] = {}
    for f in dataclasses.fields(net_fdm.NetFDM):
        if f.name.startswith("num_") or draw(st.booleans()):
            continue
        current = getattr(MSG, f.name)
        if isinstance(current, tuple):
            kind = int if isinstance(current[0], int) else float
            item = st.integers(-(2**31), 2**31 - 1) if kind is int else FLOAT
            changes[f.name] = tuple(draw(item) for _ in current)
        elif isinstance(current, int):
            changes[f.name] = draw(st.integers(-(2**31), 2**31 - 1))
        else:
            changes[f.name] = draw(FLOAT)
    for count, bound in (("num_engines", 4), ("num_tanks", 4), ("num_wheels", 3)):
        changes[count] = draw(st.integers(0, bound + 1))
    try:
        return dataclasses.replace(MSG, **changes)
    except (LocalProtocolError, ValueError):
        return None


@settings(max_examples=300, deadline=None)
@given(frames())
def test_random_frames_encode_like_the_generated_and_checked_paths(msg: Any) -> None:
    if msg is None:
        return  # construction refused it; nothing to encode
    got = _outcome(net_fdm.encode, msg)
    assert got == _outcome(PURE_ENCODE, msg) == _outcome(net_fdm._encode_checked, msg)
    assert not (isinstance(got, tuple) and got[0] is not LocalProtocolError)  # one error tree


def test_a_double_beyond_float32_is_our_misuse_not_a_bare_overflow() -> None:
    msg = dataclasses.replace(MSG, vcas_kt=1e300)  # a float32 field on the wire
    for encode in (net_fdm.encode, PURE_ENCODE, net_fdm._encode_checked):
        with pytest.raises(LocalProtocolError, match="out of range for its wire type"):
            encode(msg)


@pytest.mark.parametrize(
    "name, value",
    [("rpm", (1.0, 2.0, 3.0)), ("rpm", [1.0, 2.0, 3.0, 4.0]), ("alt_m", "500"),
     ("rpm", (1.0, 2.0, 3.0, 4.0, 5.0)), ("v_north_fps", None), ("wow", (1, 1, 2**40))],
)  # fmt: skip
def test_slots_changed_behind_the_frozen_class_give_the_same_outcome(name: str, value: Any) -> None:
    msg = dataclasses.replace(MSG)
    object.__setattr__(msg, name, value)
    assert _outcome(net_fdm.encode, msg) == _outcome(PURE_ENCODE, msg)


def test_an_unset_slot_and_a_subclass_go_to_the_checked_path() -> None:
    msg = dataclasses.replace(MSG)
    object.__delattr__(msg, "v_north_fps")
    assert _outcome(net_fdm.encode, msg) == _outcome(PURE_ENCODE, msg)

    @dataclasses.dataclass(frozen=True, slots=True)
    class Sub(net_fdm.NetFDM):
        pass

    sub = Sub(**{f.name: getattr(MSG, f.name) for f in dataclasses.fields(MSG)})
    assert net_fdm.encode(sub) == net_fdm.encode(MSG)


def test_no_stray_references() -> None:
    msg = dataclasses.replace(MSG, rpm=(1234.5, 0.0, 0.0, 0.0))
    before = sys.getrefcount(msg.rpm), sys.getrefcount(msg.rpm[0]), sys.getrefcount(msg)
    for _ in range(2000):
        net_fdm.encode(msg)
    assert (sys.getrefcount(msg.rpm), sys.getrefcount(msg.rpm[0]), sys.getrefcount(msg)) == before


@dataclasses.dataclass(slots=True)
class Small:
    a: float
    b: tuple[int, ...]


def test_a_small_table_and_the_constructor_refusals() -> None:
    table = StructTable([Field("k", "i"), Field("a", "d"), Field("b", "i", 2)])
    packer = SlotPacker(
        Small, ((None, 0, 7), ("a", 0, None), ("b", 2, None)), table.struct.pack, struct.error
    )
    assert packer.pack(Small(1.5, (3, 4))) == table.struct.pack(7, 1.5, 3, 4)
    with pytest.raises(struct.error, match="tuple of 2"):
        packer.pack(Small(1.5, (3,)))
    with pytest.raises(struct.error, match="takes"):
        packer.pack(object())
    with pytest.raises(TypeError, match="not a slot"):
        SlotPacker(Small, (("__init__", 0, None),), table.struct.pack, struct.error)
    with pytest.raises(AttributeError):
        SlotPacker(Small, (("nope", 0, None),), table.struct.pack, struct.error)
    with pytest.raises(ValueError, match=">= 0"):
        SlotPacker(Small, (("a", -1, None),), table.struct.pack, struct.error)
    with pytest.raises(ValueError, match="scalar"):
        SlotPacker(Small, ((None, 2, 1),), table.struct.pack, struct.error)
    with pytest.raises(TypeError, match="exception class"):
        SlotPacker(Small, (), table.struct.pack, ValueError("x"))  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="once"):
        packer.__init__(Small, (), table.struct.pack, struct.error)  # type: ignore[misc]
