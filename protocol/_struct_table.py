"""One declarative field table per fixed-size wire struct, and the codec derived from it.

A wire format is described once, as a tuple of :class:`Field` rows (name with its unit suffix,
``struct`` code, element count). Everything else -- the ``struct.Struct``, the byte offsets, the
mapping between the flat value tuple and named attributes, the packer -- is derived from that
table, so a format string can never drift away from its list of names (the failure mode of
pymavlink's ``fgFDM.py``).
"""

from __future__ import annotations

import dataclasses
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, NoReturn

from protocol.errors import LocalProtocolError, RemoteProtocolError

__all__ = ["Field", "StructTable", "check_dataclass_matches", "pad", "raise_bad_frame"]

_CODES = frozenset("Iifdxs")


@dataclass(frozen=True)
class Field:
    """One row of a wire table.

    Attributes:
        name: attribute name with its unit suffix (``alt_m``); empty for padding.
        code: one ``struct`` code: ``I`` u32, ``i`` i32, ``f`` f32, ``d`` f64, ``x`` pad byte,
            ``s`` a fixed-size byte string.
        count: number of elements; 1 is a scalar, more is a fixed-length tuple (for ``x`` and ``s``:
            the number of bytes).
        little_endian: the element is stored little-endian although the struct is big-endian
            (FlightGear reads a few FGNetCtrls doubles without swapping them).
    """

    name: str
    code: str
    count: int = 1
    little_endian: bool = False

    def __post_init__(self) -> None:
        if self.code not in _CODES or self.count < 1:
            raise ValueError(f"bad field {self.name!r}: code {self.code!r}, count {self.count}")
        if (self.code == "x") != (self.name == ""):
            raise ValueError(f"padding must be unnamed and named fields must not be padding: {self!r}")

    @property
    def is_array(self) -> bool:
        """True when the field is a fixed-length tuple rather than a scalar."""
        return self.code not in "xs" and self.count > 1

    @property
    def n_values(self) -> int:
        """How many values the field contributes to the flat unpack tuple."""
        return 0 if self.code == "x" else 1 if self.code == "s" else self.count

    @property
    def size(self) -> int:
        """Bytes the field takes on the wire."""
        return struct.calcsize(f">{self.count}{self.code}")


def pad(nbytes: int) -> Field:
    """An explicit padding field of ``nbytes`` bytes (sent as zeros, ignored on decode)."""
    return Field("", "x", nbytes)


class StructTable:
    """The big-endian codec derived from a field table.

    ``unpack(data)`` returns ``{name: value}`` (tuples for arrays); ``pack(obj)`` reads the named
    attributes of ``obj`` and returns the bytes. Neither checks semantics (versions, counts): the
    format modules do that, because only they know whose fault a bad value is.
    """

    def __init__(self, fields: Sequence[Field]) -> None:
        self.fields: tuple[Field, ...] = tuple(fields)
        names = [f.name for f in self.fields if f.name]
        if len(names) != len(set(names)):
            raise ValueError("duplicate field names in wire table")
        self.names: tuple[str, ...] = tuple(names)
        self.struct = struct.Struct(">" + "".join(f"{f.count}{f.code}" for f in self.fields))
        self.size: int = self.struct.size
        self.offsets: dict[str, int] = _offsets(self.fields)
        self._keys = _flat_keys(self.fields)
        self._named = tuple((f.name, f.is_array) for f in self.fields if f.name)
        self._arrays = tuple((f.name, f.count) for f in self.fields if f.is_array)
        self._swaps: tuple[tuple[int, int], ...] = _swapped_spans(self.fields)

    def field(self, name: str) -> Field:
        """The row called ``name`` (KeyError if there is none)."""
        for f in self.fields:
            if f.name == name:
                return f
        raise KeyError(name)

    def flat_index(self, name: str) -> int:
        """Index of scalar field ``name`` (or of an array's first element) in the flat tuple."""
        for f, key in zip((f for f in self.fields if f.name), self._keys, strict=True):
            if f.name == name:
                return key.start if isinstance(key, slice) else key
        raise KeyError(name)

    def check_array_lengths(self, obj: Any) -> None:
        """Raise LocalProtocolError unless every array attribute of ``obj`` is a tuple of its length."""
        for name, count in self._arrays:
            value = getattr(obj, name)
            if not isinstance(value, tuple) or len(value) != count:
                raise LocalProtocolError(f"{name} must be a tuple of {count} values, got {value!r}")

    def unpack_flat(self, data: bytes) -> tuple[Any, ...]:
        """The struct's flat value tuple (``len(data)`` must equal ``self.size``)."""
        if self._swaps:
            data = _swap_spans(data, self._swaps)
        return self.struct.unpack(data)

    def group(self, flat: tuple[Any, ...]) -> dict[str, Any]:
        """Map a flat value tuple to ``{name: scalar or tuple}``."""
        return {name: flat[key] for name, key in zip(self.names, self._keys, strict=True)}

    def unpack(self, data: bytes) -> dict[str, Any]:
        """Decode exactly ``self.size`` bytes to ``{name: value}``."""
        return self.group(self.unpack_flat(data))

    def flatten(self, obj: Any) -> list[Any]:
        """The named attributes of ``obj`` as the struct's flat value list (arrays spread out)."""
        values: list[Any] = []
        for name, is_array in self._named:
            value = getattr(obj, name)
            if is_array:
                values.extend(value)
            else:
                values.append(value)
        return values

    def pack(self, obj: Any) -> bytes:
        """Encode the named attributes of ``obj`` (raises ``struct.error`` on out-of-range values)."""
        data = self.struct.pack(*self.flatten(obj))
        return _swap_spans(data, self._swaps) if self._swaps else data


def check_dataclass_matches(cls: type, table: StructTable, constants: Sequence[str] = ()) -> None:
    """Fail at import if the dataclass ``cls`` and the wire table name different fields.

    The dataclass declares the Python types; the table stays the only word on the layout. This check
    keeps the two from drifting (order included, so ``repr`` reads in wire order).
    """
    declared = tuple(f.name for f in dataclasses.fields(cls))
    expected = tuple(n for n in table.names if n not in constants)
    if declared != expected:
        missing = sorted(set(expected) - set(declared))
        extra = sorted(set(declared) - set(expected))
        raise TypeError(f"{cls.__name__} does not match its wire table: missing {missing}, extra {extra}")


def raise_bad_frame(data: bytes, name: str, version: int, size: int) -> NoReturn:
    """RemoteProtocolError for a datagram that is not a ``size``-byte frame of ``version`` (a
    leading big-endian u32): a wrong version is named first, as it says more than the length."""
    if len(data) >= 4:
        (got,) = struct.unpack_from(">I", data)
        if got != version:
            raise RemoteProtocolError(
                f"{name} version: expected {version}, got {got} ({len(data)}-byte datagram)"
            )
    kind = "short" if len(data) < size else "long"
    raise RemoteProtocolError(f"{name} datagram too {kind}: expected {size} bytes, got {len(data)}")


def _offsets(fields: Sequence[Field]) -> dict[str, int]:
    offsets: dict[str, int] = {}
    offset = 0
    for f in fields:
        if f.name:
            offsets[f.name] = offset
        offset += f.size
    return offsets


def _flat_keys(fields: Sequence[Field]) -> list[int | slice]:
    """For each named field, its index (scalar) or slice (array) in the flat unpack tuple."""
    keys: list[int | slice] = []
    index = 0
    for f in fields:
        if not f.name:
            continue  # pad bytes produce no values
        keys.append(slice(index, index + f.count) if f.is_array else index)
        index += f.n_values
    return keys


def _swapped_spans(fields: Sequence[Field]) -> tuple[tuple[int, int], ...]:
    """(offset, element size) of every element stored little-endian."""
    spans: list[tuple[int, int]] = []
    offset = 0
    for f in fields:
        if f.little_endian:
            elem = f.size // f.count
            spans.extend((offset + i * elem, elem) for i in range(f.count))
        offset += f.size
    return tuple(spans)


def _swap_spans(data: bytes, spans: tuple[tuple[int, int], ...]) -> bytes:
    buf = bytearray(data)
    for start, size in spans:
        buf[start : start + size] = buf[start : start + size][::-1]
    return bytes(buf)
