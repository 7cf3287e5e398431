"""The declarative wire-table helper behind net_fdm, net_ctrls and the multiplayer header/body."""

from __future__ import annotations

import struct
from dataclasses import dataclass

import pytest

from protocol import LocalProtocolError
from protocol._struct_table import Field, StructTable, check_dataclass_matches, pad

TABLE = StructTable(
    (
        Field("version", "I"),
        pad(4),
        Field("speed_mps", "d"),
        Field("gear_norm", "f", 3),
        Field("freq_mhz", "d", little_endian=True),
        Field("name_raw", "s", 4),
    )
)


@dataclass(frozen=True)
class Msg:
    speed_mps: float = 0.0
    gear_norm: tuple[float, ...] = (0.0, 0.0, 0.0)
    freq_mhz: float = 0.0
    name_raw: bytes = b""
    version = 7  # not a field (no annotation)


def test_struct_offsets_and_flat_indices_come_from_the_table() -> None:
    assert TABLE.size == 4 + 4 + 8 + 12 + 8 + 4
    assert TABLE.offsets == {"version": 0, "speed_mps": 8, "gear_norm": 16, "freq_mhz": 28, "name_raw": 36}
    assert (TABLE.flat_index("speed_mps"), TABLE.flat_index("gear_norm"), TABLE.flat_index("name_raw")) == (
        1,
        2,
        6,
    )


def test_pack_and_unpack_with_padding_and_a_little_endian_field() -> None:
    data = TABLE.pack(Msg(speed_mps=1.5, gear_norm=(1.0, 0.5, 0.0), freq_mhz=118.5, name_raw=b"ab"))
    assert data[4:8] == b"\0\0\0\0" and data[28:36] == struct.pack("<d", 118.5)
    assert data[:4] == struct.pack(">I", 7) and data[8:16] == struct.pack(">d", 1.5)
    values = TABLE.unpack(data)
    assert values == {"version": 7, "speed_mps": 1.5, "gear_norm": (1.0, 0.5, 0.0), "freq_mhz": 118.5,
                      "name_raw": b"ab\0\0"}  # fmt: skip
    built = TABLE.compile_builder(Msg, skip=("version",))(TABLE.unpack_flat(data))
    assert isinstance(built, Msg) and built == Msg(1.5, (1.0, 0.5, 0.0), 118.5, b"ab\0\0")


def test_finite_checks() -> None:
    flat = TABLE.unpack_flat(TABLE.pack(Msg(speed_mps=2.0)))
    assert TABLE.compile_finite_check(["speed_mps", "freq_mhz"])(flat)
    bad = flat[:1] + (float("nan"),) + flat[2:]
    assert not TABLE.compile_finite_check(["speed_mps"])(bad)
    assert not TABLE.compile_finite_attr_check(["speed_mps"])(Msg(speed_mps=float("-inf")))
    with pytest.raises(ValueError, match="not a scalar"):
        TABLE.compile_finite_attr_check(["gear_norm"])
    with pytest.raises(ValueError, match="not a scalar"):
        TABLE.compile_finite_check(["gear_norm"])


def test_array_lengths_are_checked() -> None:
    TABLE.check_array_lengths(Msg())
    with pytest.raises(LocalProtocolError, match="gear_norm must be a tuple of 3"):
        TABLE.check_array_lengths(Msg(gear_norm=(1.0,)))


def test_a_dataclass_that_drifts_from_its_table_fails_at_import_time() -> None:
    check_dataclass_matches(Msg, TABLE, constants=("version",))

    @dataclass(frozen=True)
    class Drifted:
        speed_mps: float = 0.0
        freq_mhz: float = 0.0

    with pytest.raises(TypeError, match=r"missing \['gear_norm', 'name_raw'\]"):
        check_dataclass_matches(Drifted, TABLE, constants=("version",))


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (("x", "q"), "bad field"),
        (("x", "f", 0), "bad field"),
        (("", "f"), "padding"),
        (("x", "x", 4), "padding"),
    ],
)
def test_bad_rows_are_refused(args: tuple[str, str], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        Field(*args)  # type: ignore[arg-type]


def test_a_single_field_table_still_groups_into_a_dict() -> None:
    one = StructTable((Field("only_m", "f"),))
    assert one.unpack(struct.pack(">f", 2.5)) == {"only_m": 2.5}


PLAIN = StructTable((Field("version", "I"), Field("speed_mps", "d"), Field("gear_norm", "f", 3)))


@dataclass(frozen=True, slots=True)
class Slotted:
    speed_mps: float = 0.0
    gear_norm: tuple[float, ...] = (0.0, 0.0, 0.0)


def test_a_slotted_class_is_built_through_its_layout_twin() -> None:
    data = struct.pack(">Id3f", 7, 2.5, 1.0, 0.5, -0.0)
    decode = PLAIN.compile_decoder(Slotted, "version == 7", lambda d: "fallback", skip=("version",))
    got = decode(data)
    assert type(got) is Slotted and got == Slotted(2.5, (1.0, 0.5, -0.0)) and not hasattr(got, "__dict__")
    assert str(got.gear_norm[2]) == "-0.0"
    with pytest.raises(AttributeError):  # still frozen: the twin's plain stores were only for building
        got.speed_mps = 1.0  # type: ignore[misc]
    assert decode(data[:-1]) == "fallback" and decode(b"\0\0\0\x08" + data[4:]) == "fallback"
    built = PLAIN.compile_builder(Slotted, skip=("version",))(PLAIN.unpack_flat(data))
    assert built == got and type(built) is Slotted


def test_slotted_classes_the_twin_cannot_stand_for_are_refused_at_build_time() -> None:
    @dataclass(frozen=True, slots=True, weakref_slot=True)
    class WithWeakref:
        speed_mps: float = 0.0
        gear_norm: tuple[float, ...] = ()

    @dataclass(frozen=True, slots=True)
    class Missing:
        speed_mps: float = 0.0

    with pytest.raises(TypeError, match="layout differs"):  # CPython refuses the class switch
        PLAIN.compile_builder(WithWeakref, skip=("version",))
    with pytest.raises(TypeError, match="not exactly the built fields"):
        PLAIN.compile_builder(Missing, skip=("version",))


def test_encoder_constants_are_written_as_literals() -> None:
    encode = PLAIN.compile_encoder("speed_mps == speed_mps", lambda m: b"fallback", constants={"version": 9})
    assert encode(Slotted(1.5, (1.0, 2.0, 3.0))) == struct.pack(">Id3f", 9, 1.5, 1.0, 2.0, 3.0)
    assert encode(Slotted(float("nan"))) == b"fallback"
    with pytest.raises(ValueError, match="not an int for a scalar field"):
        PLAIN.compile_encoder("True", lambda m: b"", constants={"gear_norm": 1})
    with pytest.raises(ValueError, match="unknown fields"):  # a constant is not read from the object
        PLAIN.compile_encoder("version == 9", lambda m: b"", constants={"version": 9})
