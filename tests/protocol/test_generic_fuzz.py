"""Decoding arbitrary bytes raises nothing but RemoteProtocolError, for every protocol we know."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol import RemoteProtocolError, generic, xml_path
from tests.protocol.test_generic_config import FG_FILES, TESTBED

VECTOR_FILES = sorted((Path(__file__).resolve().parents[1] / "vectors" / "generic").glob("*.xml"))
FILES = FG_FILES + [xml_path(n) for n in TESTBED] + VECTOR_FILES
EVERY_RULE = "".join(
    f"<chunk><node>/{t}/{rule}</node><type>{t}</type>{extra}</chunk>"
    for t in ("int", "bool", "float", "double", "string", "fixed", "byte", "word")
    for rule, extra in [
        ("plain", ""),
        ("scaled", "<factor>1e30</factor><offset>-1e300</offset>"),
        ("clip", "<min>-1</min><max>1</max>"),
        ("wrap", "<min>-1e308</min><max>1e308</max><wrap>true</wrap>"),
        ("narrow", "<min>0</min><max>1e-300</max><wrap>true</wrap><relative>true</relative>"),
        ("relative", "<relative>true</relative><factor>-3</factor>"),
    ]
)
SYNTHETIC = [
    generic.loads(
        f"<PropertyList><generic><input>{mode}{EVERY_RULE}</input></generic></PropertyList>", name=name
    )
    for name, mode in [
        ("every-rule-binary", "<binary_mode>true</binary_mode>"),
        ("every-rule-binary-host", "<binary_mode>true</binary_mode><byte_order>host</byte_order>"),
        ("every-rule-ascii", "<var_separator>,</var_separator>"),
    ]
]
DIRECTIONS = [
    (f"{path.name}:{d.name}", d)
    for path in FILES
    for d in (generic.load(path).output, generic.load(path).input)
    if d is not None
]
FUZZED = DIRECTIONS + [(p.name, p.input) for p in SYNTHETIC if p.input is not None]
VALUES = st.one_of(st.floats(), st.integers(-(2**40), 2**40), st.booleans(), st.text(max_size=8))


def test_the_fuzz_covers_every_file() -> None:
    assert len(FILES) >= 15 + 4 and len(DIRECTIONS) >= len(FILES)


def _decode(d: generic.Direction, data: bytes, current: dict[str, generic.Value] | None) -> None:
    try:
        got = d.decode(data, current)
    except RemoteProtocolError:
        return
    assert isinstance(got, dict) and set(got) <= d.keys


@pytest.mark.parametrize(("name", "d"), FUZZED, ids=[n for n, _ in FUZZED])
@settings(max_examples=60, deadline=None)
@given(data=st.binary(max_size=600), draw=st.data())
def test_arbitrary_bytes(name: str, d: generic.Direction, data: bytes, draw: st.DataObject) -> None:
    nodes = sorted({c.node for c in d.chunks})
    current = draw.draw(
        st.none() | st.dictionaries(st.sampled_from(nodes), VALUES, max_size=4), label="current"
    )
    _decode(d, data, current)
    if d.name == "input" and not d.binary:
        reader = d.reader(current)
        for piece in (data[:7], data[7:], b"\n"):
            for line in reader.feed(piece):
                assert set(line) <= d.keys


@pytest.mark.parametrize(("name", "d"), DIRECTIONS, ids=[n for n, _ in DIRECTIONS])
@settings(max_examples=40, deadline=None)
@given(
    cut=st.integers(0, 40), shift=st.integers(0, 5), tail=st.binary(max_size=8), flip=st.integers(0, 10**6)
)
def test_mangled_real_datagrams(
    name: str, d: generic.Direction, cut: int, shift: int, tail: bytes, flip: int
) -> None:
    values: dict[str, generic.Value] = {}
    for c in d.chunks:
        if c.key is not None:
            values[c.key] = "" if c.type is generic.ChunkType.STRING else 1
    data = d.encode(values)
    variants = [data[: max(0, len(data) - cut)], data[shift:], data + tail, b"\0" * shift + data]
    mutable = bytearray(data)
    mutable[flip % len(mutable)] ^= 0xFF
    variants.append(bytes(mutable))
    for v in variants:
        _decode(d, v, None)


@settings(max_examples=150, deadline=None)
@given(
    index=st.integers(0, len(FILES) - 1),
    cut=st.integers(0, 4000),
    junk=st.binary(max_size=40),
    raw=st.binary(max_size=200),
)
def test_bad_protocol_files_raise_only_local_errors(index: int, cut: int, junk: bytes, raw: bytes) -> None:
    text = FILES[index].read_bytes()
    cut %= len(text)
    for candidate in (text[:cut] + junk + text[cut:], text[:cut], raw, b"<PropertyList>" + raw):
        try:
            generic.loads(candidate, name="mangled.xml")
        except generic.LocalProtocolError as exc:
            assert "mangled.xml" in str(exc)
