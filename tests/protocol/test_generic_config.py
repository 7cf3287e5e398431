"""Reading protocol files as FlightGear 2020.3's read_config does; helpers for the other tests."""

from __future__ import annotations

from pathlib import Path

import pytest

from protocol import LocalProtocolError, generic, xml_path
from protocol.generic import ChunkType, FooterKind
from protocol.generic._config import separator, unescape

FG_PROTOCOL_DIR = Path("/usr/share/games/flightgear/Protocol")
FG_FILES = sorted(FG_PROTOCOL_DIR.glob("*.xml"))
TESTBED = ["testbed-ctrls", "testbed-ctrls-ascii", "testbed-state", "testbed-state-ascii"]
BINARY = "<binary_mode>true</binary_mode>"


def chunk(node: str, type_: str, **fields: object) -> str:
    """One <chunk> element; extra keyword fields become child elements."""
    extra = "".join(f"<{k}>{v}</{k}>" for k, v in fields.items())
    return (
        f"<chunk><name>{node.rsplit('/', 1)[-1]}</name><node>{node}</node><type>{type_}</type>{extra}</chunk>"
    )


def section_xml(direction: str, settings: str, chunks: list[str]) -> str:
    body = settings + "".join(chunks)
    return f"<PropertyList><generic><{direction}>{body}</{direction}></generic></PropertyList>"


def make(direction: str, settings: str, chunks: list[str]) -> generic.Direction:
    """Parse one section and return its Direction."""
    proto = generic.loads(section_xml(direction, settings, chunks), name="test.xml")
    d = proto.output if direction == "output" else proto.input
    assert d is not None
    return d


def test_flightgear_ships_enough_protocol_files() -> None:
    # Guards the parametrised test below against passing vacuously.
    assert len(FG_FILES) >= 15


@pytest.mark.parametrize("path", FG_FILES, ids=lambda p: p.name)
def test_every_shipped_flightgear_file_parses(path: Path) -> None:
    proto = generic.load(path)
    sections = [d for d in (proto.output, proto.input) if d is not None]
    assert sections, "every shipped file has an output or input section"
    for d in sections:
        assert d.chunks and d.rejected is None


@pytest.mark.parametrize("name", TESTBED)
def test_testbed_files_parse(name: str) -> None:
    proto = generic.load(xml_path(name))
    d = proto.input if "ctrls" in name else proto.output
    assert d is not None and d.binary == ("ascii" not in name)
    assert {"/testbed/lockstep/seq", "/testbed/lockstep/episode"} <= d.keys


def test_shipped_sizes_match_the_reference() -> None:
    # flightgear-protocols.md section 8: binary sizes exclude footers.
    sizes = {
        "aura-act": ("input", 76),
        "aura-gps": ("output", 40),
        "aura-imu": ("output", 52),
        "aura-pilot": ("output", 28),
        "bintest": ("output", 17),
    }
    for name, (direction, size) in sizes.items():
        proto = generic.load(FG_PROTOCOL_DIR / f"{name}.xml")
        d = proto.input if direction == "input" else proto.output
        assert d is not None and d.record_size == size, name
    bintest = generic.load(FG_PROTOCOL_DIR / "bintest.xml").output
    assert bintest is not None
    assert bintest.section.footer is FooterKind.MAGIC and bintest.section.footer_value == 0x12345678


def test_chunk_defaults() -> None:
    d = make("output", "", ["<chunk><name>x</name></chunk>"])
    (c,) = d.chunks
    assert (c.node, c.type, c.format, c.factor, c.offset, c.min, c.max) == (
        "/null",
        ChunkType.INT,
        b"%d",
        1,
        0,
        0,
        0,
    )
    assert not c.wrap and not c.relative and c.const is None


@pytest.mark.parametrize(
    ("type_text", "expected"),
    [
        ("boolean", ChunkType.BOOL),
        ("bool", ChunkType.BOOL),
        ("word", ChunkType.WORD),
        ("Float", ChunkType.INT),
        ("", ChunkType.INT),
        ("long", ChunkType.INT),
    ],
)
def test_type_names(type_text: str, expected: ChunkType) -> None:
    assert make("output", "", [chunk("/a", type_text)]).chunks[0].type is expected


@pytest.mark.parametrize(
    ("raw", "expected"),
    [
        (r"a\tb", b"a\tb"),
        (r"\\", b"\\"),
        (r"\x41\x4a", b"AJ"),
        (r"\x0041", b"A"),
        (r"\xC9", b"\xc9"),
        (r"\101", b"A"),
        (r"\1012", b"A2"),
        (r"\q", b"q"),
        ("end\\", b"end"),
        (r"\x", b""),
        (r"\xg", b"\0g"),
        (r"\n\r\v\f\a\b", b"\n\r\v\f\a\b"),
        ("é", "é".encode()),
    ],
)
def test_unescape_is_simgears(raw: str, expected: bytes) -> None:
    assert unescape(raw) == expected


def test_separator_keywords_apply_to_the_whole_value_only() -> None:
    assert separator("newline") == b"\n" and separator("tab") == b"\t" and separator("space") == b" "
    assert separator("formfeed") == b"\f" and separator("verticaltab") == b"\v"
    assert separator(" tab") == b" tab" and separator(r"\t") == b"\t"


def test_carriagereturn_var_separator_bug() -> None:
    d = make(
        "output",
        "<var_separator>carriagereturn</var_separator><line_separator>carriagereturn</line_separator>",
        [chunk("/a", "int"), chunk("/b", "int")],
    )
    assert d.section.var_separator == b"" and d.section.line_separator == b"\r"
    assert d.rejected is None  # FlightGear's emptiness check sees the raw "\r"


def test_empty_var_separator_with_several_chunks_is_rejected_as_fg_does() -> None:
    d = make("output", "", [chunk("/a", "int"), chunk("/b", "int")])
    assert d.rejected is not None
    with pytest.raises(LocalProtocolError, match="var_separator"):
        d.encode({"/a": 1, "/b": 2})


def test_input_line_separator_gets_a_newline() -> None:
    d = make(
        "input", "<var_separator>,</var_separator><line_separator>;</line_separator>", [chunk("/a", "int")]
    )
    assert d.section.line_separator == b";\n"


def test_text_is_verbatim() -> None:
    d = make("output", "<var_separator>, </var_separator>", [chunk("/a", "int"), chunk(" /b", "int")])
    assert d.section.var_separator == b", " and d.chunks[1].node == " /b"


@pytest.mark.parametrize(
    ("text", "network"), [("network", True), ("host", False), ("HOST", True), ("little", True)]
)
def test_byte_order_unknown_keeps_network(text: str, network: bool) -> None:
    d = make("output", BINARY + f"<byte_order>{text}</byte_order>", [chunk("/a", "int")])
    assert d.section.network_order is network


@pytest.mark.parametrize(
    ("text", "kind", "value"),
    [
        ("none", FooterKind.NONE, 0),
        ("length", FooterKind.LENGTH, 0),
        ("magic,0x10", FooterKind.MAGIC, 16),
        ("magic,010", FooterKind.MAGIC, 8),
        ("magic,42", FooterKind.MAGIC, 42),
        ("magic,0xFFFFFFFF", FooterKind.MAGIC, -1),
        ("magic,junk", FooterKind.MAGIC, 0),
        ("crc", FooterKind.NONE, 0),
    ],
)
def test_footer_rules(text: str, kind: FooterKind, value: int) -> None:
    d = make("output", BINARY + f"<binary_footer>{text}</binary_footer>", [chunk("/a", "int")])
    assert (d.section.footer, d.section.footer_value) == (kind, value)


def test_bare_magic_footer_is_a_local_error() -> None:
    with pytest.raises(LocalProtocolError, match="magic"):
        make("output", BINARY + "<binary_footer>magic</binary_footer>", [chunk("/a", "int")])


def test_record_length_is_raised_to_the_chunks() -> None:
    short = make("input", BINARY + "<record_length>2</record_length>", [chunk("/a", "int")])
    long = make("input", BINARY + "<record_length>12</record_length>", [chunk("/a", "int")])
    assert short.record_size == 4 and long.record_size == 12


def test_bool_settings_use_simgear_rules() -> None:
    assert make("output", "<binary_mode>1</binary_mode>", [chunk("/a", "int")]).binary
    assert not make("output", "<binary_mode>TRUE</binary_mode>", [chunk("/a", "int")]).binary


def test_sections_missing_are_none() -> None:
    proto = generic.loads("<PropertyList><generic><input><chunk/></input></generic></PropertyList>")
    assert proto.output is None and proto.input is not None


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("<PropertyList>", "well-formed"),
        ("<Other/>", "PropertyList"),
        ('<?xml version="1.0" encoding="bogus"?><PropertyList/>', "bogus"),
        ('<!DOCTYPE x [<!ENTITY a "aaaa">]><PropertyList>&a;</PropertyList>', "forbidden"),
    ],
)
def test_bad_xml_is_a_local_error_naming_the_file(text: str, match: str) -> None:
    with pytest.raises(LocalProtocolError, match=match) as info:
        generic.loads(text.encode(), name="bad.xml")
    assert "bad.xml" in str(info.value)


def test_missing_file_is_a_local_error(tmp_path: Path) -> None:
    with pytest.raises(LocalProtocolError, match="nothere.xml"):
        generic.load(tmp_path / "nothere.xml")
