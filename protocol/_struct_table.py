"""One declarative field table per fixed-size wire struct, and the fast codec built from it.

A wire format is described once, as a tuple of :class:`Field` rows (name with its unit suffix,
``struct`` code, element count). Everything else -- the ``struct.Struct``, the byte offsets, the
flat-tuple-to-attribute mapping and the packer -- is derived from that table, so a format string
can never drift away from its list of names (the failure mode of pymavlink's ``fgFDM.py``).

Speed: a fixed struct is decoded hundreds of times a second per aircraft, so the two hot paths
avoid Python-level loops over ~60 fields. :meth:`StructTable.unpack` groups with one
``operator.itemgetter`` whose keys are indices (scalars) and slices (arrays); the hot decoders and
encoders are compiled once from the table (the way ``dataclasses`` compiles ``__init__``): one
``unpack`` into locals and one store per field (:meth:`StructTable.compile_decoder`), one call
``pack(m.a, *m.b, ...)`` with no loop (:meth:`StructTable.compile_encoder`).
"""

from __future__ import annotations

import dataclasses
import struct
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from operator import itemgetter
from typing import Any, NoReturn

from protocol._optional_c import optional_c
from protocol.errors import LocalProtocolError, RemoteProtocolError

SlotPacker: Any = optional_c("protocol._slotpack", "SlotPacker")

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
        self._getter = _tuple_getter(self._keys)
        self._arrays = tuple((f.name, f.count) for f in self.fields if f.is_array)
        self._swaps: tuple[tuple[int, int], ...] = _swapped_spans(self.fields)
        self._pack: Callable[[Any], bytes] = _compile_packer(self.fields, self.struct.pack)
        #: ``obj -> bytes`` without the little-endian fix-up; equal to :meth:`pack` when the table
        #: has no little-endian fields (the fast path for hot encoders).
        self.raw_packer = self._pack
        self.has_little_endian = bool(self._swaps)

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
        return dict(zip(self.names, self._getter(flat), strict=True))

    def unpack(self, data: bytes) -> dict[str, Any]:
        """Decode exactly ``self.size`` bytes to ``{name: value}``."""
        return self.group(self.unpack_flat(data))

    def compile_builder(self, cls: type, skip: Sequence[str] = ()) -> Callable[[tuple[Any, ...]], Any]:
        """Build ``flat tuple -> cls instance`` that bypasses ``cls.__init__``.

        For decoders that have validated the values already; see :meth:`compile_decoder` for how
        the instance is made.
        """
        body = [f"{self._flat_locals()} = flat", *self._build_lines(cls, skip)]
        namespace = self._build_namespace(cls, skip)
        build: Callable[[tuple[Any, ...]], Any] = define_function("build", "flat", body, namespace)
        return build

    def compile_decoder(
        self, cls: type, guard: str, fallback: Callable[[bytes], Any], skip: Sequence[str] = ()
    ) -> Callable[[bytes], Any]:
        """Build ``bytes -> cls instance``: the whole fast decoder as one generated function.

        ``guard`` is a Python expression over the field names (array elements are ``name_0``,
        ``name_1``...) that is true for a datagram the fast path may accept; for any other (wrong
        size, guard false) the result is ``fallback(data)``, the readable path that raises the
        precise error. The function is generated from the table, as ``dataclasses`` generates
        ``__init__``: one ``unpack`` into locals, the guard on those locals, arrays as tuple
        displays, then the instance. For a slotted class (``dataclass(slots=True)``) that is an
        instance of a layout twin filled by one attribute store per field, which CPython 3.11
        specialises to a pointer write, and then given ``cls`` as its class: about 0.8 us less
        per FGNetFDM frame than the dict path. For a class with a ``__dict__``, an instance
        ``__dict__`` copied from a pre-sized template and filled by one store per field: about
        twice as fast as ``itemgetter`` + ``dict.update(zip(...))`` (nothing resized or re-hashed,
        no slice or pair tuples); a dict display of more than 15 items compiles to one
        ``MAP_ADD`` per item, slower still. The frozen ``__init__`` (and its ``__post_init__``
        checks) is bypassed: the guard stands for them.
        """
        if self._swaps:
            raise ValueError("compile_decoder needs a table without little-endian fields")
        namespace = self._build_namespace(cls, skip)
        namespace.update(_unpack=self.struct.unpack, _fallback=fallback, _errors=(struct.error, TypeError))
        body = [  # unpack raises struct.error for any other size: cheaper than len() every time
            "try:",
            f"    {self._flat_locals()} = _unpack(data)",
            "except _errors:",
            "    return _fallback(data)",
            f"if not ({_checked_expression(guard, self._local_names())}):",
            "    return _fallback(data)",
            *self._build_lines(cls, skip),
        ]
        decode: Callable[[bytes], Any] = define_function("decode", "data", body, namespace)
        return decode

    def compile_encoder(
        self,
        guard: str,
        fallback: Callable[[Any], bytes],
        constants: Mapping[str, int] | None = None,
        cls: type | None = None,
    ) -> Callable[[Any], bytes]:
        """Build ``obj -> bytes``: ``guard`` (an expression over scalar field names, read from
        ``obj``) true and the values packable, else ``fallback(obj)`` (which raises the precise
        error). One generated function: the guard's attributes are read once into locals, then one
        ``pack(m.a, *m.b, ...)`` call. ``constants`` names scalar fields whose value is fixed (a
        version number): those are written as literals instead of read from ``obj``.

        With ``cls`` (a slotted class) and the C module ``protocol._slotpack`` built, the pack call
        takes its arguments from the instance's slots in C (exactly ``cls`` instances; anything
        else goes to ``fallback``): for FGNetFDM the argument list costs as much as the packing."""
        if self._swaps:
            raise ValueError("compile_encoder needs a table without little-endian fields")
        fixed = dict(constants or {})
        scalars = {f.name for f in self.fields if f.name and not f.is_array}
        for name, value in fixed.items():
            if name not in scalars or type(value) is not int:
                raise ValueError(f"constant {name!r}={value!r} is not an int for a scalar field")
        used = sorted(_names_in(_checked_expression(guard, scalars - set(fixed))))
        args = []
        for f in self.fields:
            if f.name in fixed:
                args.append(repr(fixed[f.name]))
            elif f.name:
                ref = f.name if f.name in used else f"m.{f.name}"
                args.append(f"*{ref}" if f.is_array else ref)
        # struct raises OverflowError, not struct.error, for a finite double beyond float32.
        errors = (struct.error, OverflowError)
        namespace: dict[str, Any] = {"_pack": self.struct.pack, "_fallback": fallback, "_error": errors}
        call = f"_pack({', '.join(args)})"
        if cls is not None and SlotPacker is not None and _slot_names(cls) is not None:
            spec = tuple(
                (None, 0, fixed[f.name])
                if f.name in fixed
                else (f.name, f.n_values if f.is_array else 0, None)
                for f in self.fields
                if f.name
            )
            namespace["_slot_pack"] = SlotPacker(cls, spec, self.struct.pack, struct.error).pack
            call = "_slot_pack(m)"
        body = [f"{name} = m.{name}" for name in used] + [
            f"if not ({guard}):",
            "    return _fallback(m)",
            "try:",
            f"    return {call}",
            "except _error:",
            "    return _fallback(m)",
        ]
        encode: Callable[[Any], bytes] = define_function("encode", "m", body, namespace)
        return encode

    def _local_names(self) -> list[str]:
        """One local per flat value: a scalar's name, or ``name_i`` for array element i."""
        names: list[str] = []
        for f in self.fields:
            if f.code == "x":
                continue
            if not f.name.isidentifier():
                raise ValueError(f"field name {f.name!r} is not an identifier")
            names += [f"{f.name}_{i}" for i in range(f.count)] if f.is_array else [f.name]
        if len(names) != len(set(names)) or any(n.startswith("_") for n in names):
            raise ValueError("field names collide with array element names or private names")
        return names

    def _flat_locals(self) -> str:
        names = self._local_names()
        return ", ".join(names) + ("," if len(names) == 1 else "")

    def _build_namespace(self, cls: type, skip: Sequence[str]) -> dict[str, Any]:
        kept = [n for n in self.names if n not in skip]
        namespace: dict[str, Any] = {"_new": object.__new__, "_cls": cls}
        if _slot_names(cls) is not None:
            namespace["_twin"] = layout_twin(cls, kept)
            return namespace
        # The instance-dict descriptor's own setter: cheaper than object.__setattr__(obj, "__dict__", r),
        # which looks the descriptor up on every call (and bypasses a frozen __setattr__ just the same).
        owner = next((k for k in cls.__mro__ if "__dict__" in vars(k) and k is not object), None)
        if owner is None:
            raise TypeError(f"{cls.__name__} instances have neither a __dict__ nor slots to build")
        set_dict: Callable[[Any, dict[str, Any]], None] = vars(owner)["__dict__"].__set__
        template = dict.fromkeys(kept)
        namespace.update(_copy=template.copy, _set_dict=set_dict)
        return namespace

    def _build_lines(self, cls: type, skip: Sequence[str]) -> list[str]:
        values = []
        for f in self.fields:
            if not f.name or f.name in skip:
                continue
            if f.is_array:
                values.append((f.name, "(" + "".join(f"{f.name}_{i}, " for i in range(f.count)) + ")"))
            else:
                values.append((f.name, f.name))
        if _slot_names(cls) is not None:
            # A slotted class: fill an instance of its layout twin (plain attribute stores, which
            # CPython specialises to one pointer write per slot), then make it a ``cls``.
            return [
                "obj = _new(_twin)",
                *(f"obj.{name} = {value}" for name, value in values),
                "obj.__class__ = _cls",
                "return obj",
            ]
        # The template's bound copy: no method lookup per call.
        return [
            "r = _copy()",
            *(f"r[{name!r}] = {value}" for name, value in values),
            "obj = _new(_cls)",
            "_set_dict(obj, r)",
            "return obj",
        ]

    def compile_finite_check(self, names: Sequence[str]) -> Callable[[tuple[Any, ...]], bool]:
        """Compile ``flat tuple -> True if every named scalar is finite`` (``x - x`` is 0.0 only then)."""
        for n in names:
            if self.field(n).is_array:
                raise ValueError(f"{n!r} is not a scalar field")
        terms = " + ".join(f"(v[{i}] - v[{i}])" for i in (self.flat_index(n) for n in names))
        check: Callable[[tuple[Any, ...]], bool] = eval(f"lambda v: {terms} == 0.0", {"__builtins__": {}})
        return check

    def compile_finite_attr_check(self, names: Sequence[str]) -> Callable[[Any], bool]:
        """The same check on the attributes of an object (for encoders)."""
        for n in names:
            if self.field(n).is_array or not n.isidentifier():
                raise ValueError(f"{n!r} is not a scalar field")
        terms = " + ".join(f"(m.{n} - m.{n})" for n in names)
        check: Callable[[Any], bool] = eval(f"lambda m: {terms} == 0.0", {"__builtins__": {}})
        return check

    def pack(self, obj: Any) -> bytes:
        """Encode the named attributes of ``obj`` (raises ``struct.error`` on out-of-range values)."""
        data = self._pack(obj)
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


def _checked_expression(expr: str, allowed: Sequence[str] | set[str]) -> str:
    """``expr`` if it is one Python expression naming only ``allowed`` names (ValueError if not)."""
    unknown = _names_in(expr) - set(allowed)
    if unknown:
        raise ValueError(f"guard {expr!r} names unknown fields {sorted(unknown)}")
    return expr


def _names_in(expr: str) -> set[str]:
    return set(compile(expr, "<guard>", "eval").co_names)


def define_function(name: str, params: str, body: list[str], namespace: dict[str, Any]) -> Callable[..., Any]:
    """``def name(params): body`` compiled in ``namespace`` with no builtins (bind the ones the body
    uses in ``namespace``). For the generated hot-path functions of the testbed (here, in
    ``agents.link.aircraft_state``, ``fdm_server.properties``): their source holds only identifiers and
    ``repr()`` literals the caller made, never file content."""
    source = f"def {name}({params}):\n" + "".join(f"    {line}\n" for line in body)
    namespace["__builtins__"] = {}
    exec(compile(source, f"<generated {name}>", "exec"), namespace)
    fn: Callable[..., Any] = namespace[name]
    return fn


def _slot_names(cls: type) -> tuple[str, ...] | None:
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
    that a generated builder can fill an instance with ordinary stores and then switch its
    ``__class__`` to ``cls`` (CPython allows that between classes with the same slot layout).

    Only for a class that derives from ``object`` alone and whose slots are exactly the kept fields:
    a slot left unfilled would read as AttributeError. The switch is tried once here; CPython
    refuses it for classes with a ``__weakref__`` slot (its layout check miscounts that slot).
    """
    slots = _slot_names(cls)
    if cls.__bases__ != (object,) or slots is None or sorted(slots) != sorted(kept):
        raise TypeError(f"{cls.__name__}: slots {slots} are not exactly the built fields {list(kept)}")
    body = {"__slots__": vars(cls)["__slots__"], "__module__": cls.__module__}
    twin = type(f"_{cls.__name__}Layout", (), body)
    probe: Any = object.__new__(twin)
    probe.__class__ = cls  # TypeError here if CPython finds the layouts incompatible
    return twin


def _tuple_getter(keys: Sequence[int | slice]) -> Callable[[tuple[Any, ...]], tuple[Any, ...]]:
    """``itemgetter`` that returns a tuple even for a single key."""
    if len(keys) == 1:
        key = keys[0]
        return lambda flat: (flat[key],)
    getter: Callable[[tuple[Any, ...]], tuple[Any, ...]] = itemgetter(*keys)
    return getter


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


def _compile_packer(fields: Sequence[Field], pack: Callable[..., bytes]) -> Callable[[Any], bytes]:
    """Build ``lambda m: pack(m.a, *m.b, ...)`` from the table.

    The generated source only ever contains identifiers taken from the table (checked below), so
    compiling it is as safe as the hand-written call it replaces.
    """
    args = []
    for f in fields:
        if not f.name:
            continue
        if not f.name.isidentifier():
            raise ValueError(f"field name {f.name!r} is not an identifier")
        args.append(f"*m.{f.name}" if f.is_array else f"m.{f.name}")
    source = f"lambda m: _pack({', '.join(args)})"
    packer: Callable[[Any], bytes] = eval(source, {"_pack": pack, "__builtins__": {}})
    return packer
