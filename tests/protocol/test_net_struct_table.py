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
                      "name_raw": b"ab\0\0"}
    del values["version"]
    assert Msg(**values) == Msg(1.5, (1.0, 0.5, 0.0), 118.5, b"ab\0\0")
    assert TABLE.flatten(Msg(gear_norm=(1.0, 2.0, 3.0))) == [7, 0.0, 1.0, 2.0, 3.0, 0.0, b""]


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


def test_pack_refuses_arrays_of_the_wrong_length_and_values_out_of_range() -> None:
    with pytest.raises(struct.error):
        TABLE.pack(Msg(gear_norm=(1.0, 2.0)))
    with pytest.raises(struct.error):
        TABLE.pack(Msg(speed_mps="fast"))
