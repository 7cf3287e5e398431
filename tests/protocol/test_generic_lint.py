"""lint() finds the configurations where FlightGear misbehaves; layout() describes packets."""

from __future__ import annotations

from pathlib import Path

import pytest

from protocol import LocalProtocolError, generic, xml_path
from tests.protocol.test_generic_config import BINARY, FG_FILES, chunk, section_xml

COMMA = "<var_separator>,</var_separator>"


def codes(xml: str, direction: str | None = None) -> set[str]:
    return {f.code for f in generic.lint(generic.loads(xml), direction=direction) if f.severity != "info"}


def test_playback_has_the_thirteen_default_format_floats() -> None:
    findings = generic.lint(generic.load(Path("/usr/share/games/flightgear/Protocol/playback.xml")))
    bad = [f for f in findings if f.code == "format-type"]
    assert len(bad) == 13 and all(f.severity == "error" and f.direction == "output" for f in bad)
    assert all(f.chunk_index is not None and f.node for f in bad)


@pytest.mark.parametrize("path", [p for p in FG_FILES if p.name != "playback.xml"], ids=lambda p: p.name)
def test_other_shipped_files_are_clean(path: Path) -> None:
    assert not [f for f in generic.lint(generic.load(path)) if f.severity == "error"]


@pytest.mark.parametrize(
    "name", ["testbed-ctrls", "testbed-ctrls-ascii", "testbed-state", "testbed-state-ascii"]
)
def test_testbed_files_have_no_errors_or_warnings(name: str) -> None:
    direction = "in" if "ctrls" in name else "out"
    assert not [f for f in generic.lint(generic.load(xml_path(name)), direction) if f.severity != "info"]


@pytest.mark.parametrize(
    ("settings", "chunks", "code"),
    [
        (COMMA, [chunk("/a", "float")], "format-type"),
        (COMMA, [chunk("/a", "int", format="%f")], "format-type"),
        (COMMA, [chunk("/a", "string", format="%d")], "format-type"),
        (COMMA, [chunk("/a", "int", format="%d,%d")], "format"),
        (COMMA, [chunk("/a", "int", format="%n")], "format-percent-n"),
        (
            "<var_separator>carriagereturn</var_separator>",
            [chunk("/a", "int"), chunk("/b", "int")],
            "carriagereturn",
        ),
        ("", [chunk("/a", "int"), chunk("/b", "int")], "rejected"),
        (BINARY, [chunk("/a", "word")], "word-network"),
        (BINARY, [chunk("/a", "string")], "string-network"),
        (BINARY, [chunk("/a", "int", type="long")], "unknown-type"),
        (BINARY + "<byte_order>big</byte_order>", [chunk("/a", "int")], "byte-order"),
        (BINARY + "<binary_footer>crc32</binary_footer>", [chunk("/a", "int")], "footer"),
        (BINARY + "<wrapper>slip</wrapper>", [chunk("/a", "int")], "wrapper"),
    ],
)
def test_output_findings(settings: str, chunks: list[str], code: str) -> None:
    xml = section_xml("output", settings, chunks).replace(
        "<type>int</type><type>long</type>", "<type>long</type>"
    )
    assert code in codes(xml)


def test_input_findings() -> None:
    xml = section_xml(
        "input", BINARY + "<record_length>1</record_length>", [chunk("/s", "string"), chunk("/a", "int")]
    )
    assert {"string-input", "record-length"} <= codes(xml)
    assert "word-network" not in codes(
        section_xml("input", BINARY + "<byte_order>host</byte_order>", [chunk("/w", "word")])
    )


def test_direction_bi_and_missing_sections() -> None:
    xml = section_xml("output", BINARY, [chunk("/a", "int")])
    assert "direction-bi" in codes(xml, "bi")
    assert "no-section" in codes(xml, "in") and "no-section" not in codes(xml, "out")
    with pytest.raises(LocalProtocolError):
        generic.lint(generic.loads(xml), direction="sideways")


def test_findings_print_their_place() -> None:
    (finding,) = [
        f
        for f in generic.lint(generic.loads(section_xml("output", BINARY, [chunk("/w", "word")])))
        if f.code == "word-network"
    ]
    assert str(finding).startswith("warning: output chunk 0 (w):") and finding.node == "/w"


def test_layout_of_the_reference_vector_protocol() -> None:
    d = generic.load(
        Path(__file__).resolve().parents[1] / "vectors/generic/run-binary-network-length.xml"
    ).output
    assert d is not None
    rows = d.layout()
    assert [(r.byte_offset, r.size, r.type) for r in rows] == [
        (0, 1, "byte"),
        (1, 2, "word"),
        (3, 4, "int"),
        (7, 4, "fixed"),
        (11, 4, "float"),
        (15, 8, "double"),
        (23, 1, "bool"),
        (24, 4, "int"),
    ]
    assert "little-endian" in rows[1].wire and rows[-1].name == "(footer)"
    assert "/test/double" in d.describe()


def test_layout_of_strings_ascii_and_padding() -> None:
    host = generic.loads(
        section_xml(
            "output",
            BINARY + "<byte_order>host</byte_order>",
            [chunk("/s", "string"), chunk("/a", "int", factor=2, offset=3)],
        )
    ).output
    assert host is not None
    (s, a) = host.layout()
    assert (s.byte_offset, s.size, a.byte_offset, a.factor, a.value_offset) == (0, None, None, 2.0, 3.0)
    ascii_ = generic.loads(section_xml("output", COMMA, [chunk("/a", "float", format="%.2f")])).output
    assert ascii_ is not None and ascii_.layout()[0].format == "%.2f"
    padded = generic.loads(
        section_xml("input", BINARY + "<record_length>10</record_length>", [chunk("/a", "int")])
    )
    assert padded.input is not None and padded.input.layout()[-1].size == 6
