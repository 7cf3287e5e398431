"""Generic-protocol input files and the datagrams sent to FlightGear's generic input channels.

Each case is a protocol file (input section) plus a list of steps. A step is either values our
``encode`` turns into a datagram, or raw bytes (short, malformed, over-long datagrams). After every
step the test compares FlightGear's properties with what our ``decode`` predicts. Nodes live under
``/testbed/in/<case>/``.
"""

from __future__ import annotations

from dataclasses import dataclass

Values = dict[str, bool | int | float | str]
Step = Values | bytes | tuple[Values, bytes]
"""Values to encode, raw bytes to send as they are, or (values, suffix): encode, then append bytes."""


@dataclass(frozen=True)
class InChunk:
    node: str
    type: str
    factor: str | None = None
    offset: str | None = None
    min: str | None = None
    max: str | None = None
    wrap: bool = False
    relative: bool = False


@dataclass(frozen=True)
class InputCase:
    name: str
    binary: bool
    settings: tuple[tuple[str, str], ...]
    chunks: tuple[InChunk, ...]
    steps: tuple[Step, ...]
    initial: tuple[tuple[str, str, str], ...] = ()
    """(prop type, node, value) set on the command line before the first step (for relative chunks)."""

    def xml(self) -> str:
        rows = [
            '<?xml version="1.0"?>',
            "<PropertyList>",
            " <generic>",
            "  <input>",
            f"   <binary_mode>{'true' if self.binary else 'false'}</binary_mode>",
        ]
        rows += [f"   <{k}>{v}</{k}>" for k, v in self.settings]
        for c in self.chunks:
            rows += ["   <chunk>", f"    <node>{c.node}</node>", f"    <type>{c.type}</type>"]
            for key in ("factor", "offset", "min", "max"):
                value = getattr(c, key)
                if value is not None:
                    rows.append(f"    <{key}>{value}</{key}>")
            if c.wrap:
                rows.append("    <wrap>true</wrap>")
            if c.relative:
                rows.append("    <relative>true</relative>")
            rows.append("   </chunk>")
        rows += ["  </input>", " </generic>", "</PropertyList>", ""]
        return "\n".join(rows)

    @property
    def nodes(self) -> list[str]:
        return [c.node for c in self.chunks]


def _n(case: str, leaf: str) -> str:
    return f"/testbed/in/{case}/{leaf}"


def _ascii_basic() -> InputCase:
    n = "ascii-basic"
    chunks = (
        InChunk(_n(n, "f"), "float", factor="2", offset="1"),
        InChunk(_n(n, "i"), "int"),
        InChunk(_n(n, "b"), "bool"),
        InChunk(_n(n, "d"), "double", min="-10", max="10"),
        InChunk(_n(n, "x"), "fixed"),
        InChunk(_n(n, "y"), "byte"),
        InChunk(_n(n, "w"), "word"),
        InChunk(_n(n, "s"), "string"),
    )
    full = {
        _n(n, "f"): 3.5,
        _n(n, "i"): 42,
        _n(n, "b"): True,
        _n(n, "d"): -2.25,
        _n(n, "x"): 1.5,
        _n(n, "y"): -7,
        _n(n, "w"): 1234,
        _n(n, "s"): "abc",
    }
    clip = {**full, _n(n, "d"): 15.0, _n(n, "f"): -0.125, _n(n, "b"): False, _n(n, "s"): "zz"}
    return InputCase(
        n,
        False,
        (("var_separator", ","), ("line_separator", "newline")),
        chunks,
        (
            full,
            clip,
            b"9.5,7.9,1\n",  # short line: the rest keep their values; atoi("7.9") = 7
            b"junk,x,0,abc,2.5,1,2,hi,extra,fields\n",  # junk parses as 0; extra fields are ignored
            b"1,2,1,3,4,5,6,a\n2,3,0,4,5,6,7,b\n",  # two lines in one datagram: both parsed, last wins
            {**full, _n(n, "d"): -99.0},
        ),
    )


def _ascii_relative() -> InputCase:
    n = "ascii-rel"
    chunks = (
        InChunk(_n(n, "hdg"), "float", min="0", max="360", wrap=True),
        InChunk(_n(n, "acc"), "double", relative=True),
        InChunk(_n(n, "tog"), "bool", relative=True),
        InChunk(_n(n, "k"), "int", factor="-1", offset="100"),
    )
    step = {_n(n, "hdg"): 370.0, _n(n, "acc"): 1.5, _n(n, "tog"): True, _n(n, "k"): 30}
    return InputCase(
        n,
        False,
        (("var_separator", "tab"), ("line_separator", "|END")),
        chunks,
        (
            step,
            {**step, _n(n, "hdg"): -30.0, _n(n, "tog"): False},
            {**step, _n(n, "hdg"): 725.5, _n(n, "acc"): -4.0},
            b"10\t0.25\t1\t7|END\n",
        ),
        initial=(("double", _n(n, "acc"), "100"), ("bool", _n(n, "tog"), "false")),
    )


def _binary(name: str, order: str, extra: tuple[tuple[str, str], ...]) -> InputCase:
    n = name
    chunks = (
        InChunk(_n(n, "f"), "float"),
        InChunk(_n(n, "d"), "double", factor="0.5", offset="-3"),
        InChunk(_n(n, "i"), "int", min="0", max="100"),
        InChunk(_n(n, "b"), "bool"),
        InChunk(_n(n, "y"), "byte"),
        InChunk(_n(n, "w"), "word"),
        InChunk(_n(n, "x"), "fixed"),
        InChunk(_n(n, "r"), "float", relative=True),
        InChunk(_n(n, "a"), "double", min="-180", max="180", wrap=True),
    )
    one = {
        _n(n, "f"): -2.75,
        _n(n, "d"): 10.0,
        _n(n, "i"): 77,
        _n(n, "b"): True,
        _n(n, "y"): -5,
        _n(n, "w"): 4660,
        _n(n, "x"): 1.5,
        _n(n, "r"): 0.25,
        _n(n, "a"): 190.0,
    }
    # our codec says a network-order word is read unsigned: 0xFFFE is 65534 there, -2 in host order
    two = {
        **one,
        _n(n, "i"): 150,
        _n(n, "b"): False,
        _n(n, "w"): -2 if order == "host" else 65534,
        _n(n, "a"): -540.0,
        _n(n, "f"): 1e-3,
    }
    return InputCase(
        n,
        True,
        (("byte_order", order), *extra),
        chunks,
        (
            one,
            two,
            b"\x01\x02\x03\x04\x05",  # shorter than the record: rejected, nothing changes
            ({**one, _n(n, "x"): -0.5}, b"\xde\xad\xbe\xef"),  # longer: truncated and accepted
        ),
        initial=(("double", _n(n, "r"), "10"),),
    )


def input_cases() -> list[InputCase]:
    return [
        _ascii_basic(),
        _ascii_relative(),
        _binary("bin-net", "network", ()),
        _binary("bin-host", "host", ()),
        _binary("bin-footer", "network", (("binary_footer", "magic,0x12345678"),)),
        _binary("bin-reclen", "network", (("record_length", "48"),)),
    ]
