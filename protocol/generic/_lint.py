"""Configurations where FlightGear 2020.3 misbehaves, found before a byte is sent."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from protocol.errors import LocalProtocolError
from protocol.generic._ascii import argument_kind, chunk_format
from protocol.generic._config import MAX_MSG_SIZE, Chunk, ChunkType, Section
from protocol.generic._protocol import Protocol

Severity = Literal["error", "warning", "info"]
_KNOWN_TYPES = {"", "int", "bool", "boolean", "float", "double", "string", "fixed", "byte", "word"}


@dataclass(frozen=True, slots=True)
class LintFinding:
    """One finding: ``error`` = FlightGear sends garbage, crashes or refuses the channel;
    ``warning`` = it works, but not as the file suggests; ``info`` = worth knowing."""

    severity: Severity
    code: str
    message: str
    direction: str | None = None
    chunk_index: int | None = None
    chunk_name: str | None = None
    node: str | None = None

    def __str__(self) -> str:
        where = self.direction or "protocol"
        if self.chunk_index is not None:
            where += f" chunk {self.chunk_index} ({self.chunk_name or self.node})"
        return f"{self.severity}: {where}: {self.message} [{self.code}]"


def _finding(
    severity: Severity, code: str, message: str, section: Section, chunk: Chunk | None = None
) -> LintFinding:
    if chunk is None:
        return LintFinding(severity, code, message, section.direction)
    return LintFinding(severity, code, message, section.direction, chunk.index, chunk.name, chunk.node)


def lint(protocol: Protocol, direction: str | None = None) -> list[LintFinding]:
    """Findings for ``protocol``; ``direction`` is the channel's ``in``, ``out`` or ``bi`` if known.

    ``bi`` is an error by itself: FlightGear 2020.3 loads neither section for it.
    """
    findings: list[LintFinding] = []
    if direction not in (None, "in", "out", "bi"):
        raise LocalProtocolError(f"lint: direction must be 'in', 'out' or 'bi', not {direction!r}")
    if direction == "bi":
        findings.append(
            LintFinding(
                "error",
                "direction-bi",
                "FlightGear 2020.3 loads neither <input> nor <output> for a 'bi' channel",
            )
        )
    wanted = {"in": ("input",), "out": ("output",)}.get(direction or "", ("output", "input"))
    for name in wanted:
        d = protocol.output if name == "output" else protocol.input
        if d is None:
            if direction in ("in", "out"):
                findings.append(LintFinding("error", "no-section", f"the file has no <{name}> section", name))
            continue
        findings += lint_section(d.section)
    return findings


def lint_section(section: Section) -> list[LintFinding]:
    """Findings for one section."""
    findings: list[LintFinding] = []
    if section.rejected:
        findings.append(
            _finding("error", "rejected", f"FlightGear refuses the channel: {section.rejected}", section)
        )
    findings += _settings(section)
    for chunk in section.chunks:
        findings += _chunk(section, chunk)
    return findings


def _settings(section: Section) -> list[LintFinding]:
    out: list[LintFinding] = []
    if section.binary_mode:
        if section.byte_order_text not in (None, "network", "host"):
            out.append(
                _finding(
                    "warning",
                    "byte-order",
                    f"byte_order {section.byte_order_text!r} is unknown: "
                    "FlightGear logs 'using HOST' but keeps network order",
                    section,
                )
            )
        footer = section.footer_text
        if footer is not None and footer not in ("none", "length") and footer[:5] != "magic":
            out.append(
                _finding(
                    "warning", "footer", f"binary_footer {footer!r} is unknown: no footer is sent", section
                )
            )
        if section.wrapper_text is not None and section.wrapper is None:
            out.append(
                _finding(
                    "warning", "wrapper", f"wrapper {section.wrapper_text!r} is unknown and ignored", section
                )
            )
        if section.direction == "input":
            out += _binary_input_settings(section)
        if section.chunk_bytes > MAX_MSG_SIZE:
            out.append(
                _finding(
                    "error", "too-long", f"{section.chunk_bytes} bytes overflow FlightGear's buffer", section
                )
            )
    elif section.var_sep_string == b"\r" and section.var_separator == b"" and len(section.chunks) > 1:
        effect = (
            "fields are sent with no separator"
            if section.direction == "output"
            else "only the first chunk is parsed"
        )
        out.append(
            _finding(
                "warning",
                "carriagereturn",
                f"var_separator 'carriagereturn' ends up empty (FlightGear bug): {effect}; use '\\r' instead",
                section,
            )
        )
    return out


def _binary_input_settings(section: Section) -> list[LintFinding]:
    out: list[LintFinding] = []
    if section.wrapper is not None:
        out.append(
            _finding(
                "info", "input-wrapper", "FlightGear never unwraps input; the wrapper is ignored", section
            )
        )
    if section.footer_text not in (None, "none"):
        out.append(
            _finding(
                "info", "input-footer", "FlightGear neither expects nor checks a footer on input", section
            )
        )
    if section.record_length_text is not None and section.record_length != int(
        section.record_length_text or 0
    ):
        out.append(
            _finding(
                "warning",
                "record-length",
                f"record_length {section.record_length_text!r} is "
                f"below the chunks' {section.chunk_bytes} bytes and is raised to them",
                section,
            )
        )
    return out


def _chunk(section: Section, chunk: Chunk) -> list[LintFinding]:
    out: list[LintFinding] = []
    if chunk.type_text not in _KNOWN_TYPES:
        out.append(
            _finding(
                "error",
                "unknown-type",
                f"type {chunk.type_text!r} is unknown: FlightGear uses int, so the bytes mean something else",
                section,
                chunk,
            )
        )
    if section.direction == "input":
        out += _limits(section, chunk)
    if section.binary_mode:
        out += _binary_chunk(section, chunk)
    elif section.direction == "output":
        out += _format(section, chunk)
    if chunk.type in (ChunkType.INT, ChunkType.FIXED, ChunkType.BYTE, ChunkType.WORD):
        if section.direction == "output":
            out.append(
                _finding(
                    "info",
                    "float32",
                    f"a {chunk.type.value} chunk reads its property as float32: "
                    "integers above 2^24 lose precision",
                    section,
                    chunk,
                )
            )
    if section.direction == "output" and (chunk.relative or chunk.max != chunk.min or chunk.wrap):
        out.append(
            _finding("info", "input-only", "min/max/wrap/relative apply to input only", section, chunk)
        )
    return out


def _limits(section: Section, chunk: Chunk) -> list[LintFinding]:
    """Input min/max: FlightGear clamps only when ``max > min``, so a NaN or inverted pair clamps nothing."""
    if not (math.isfinite(chunk.min) and math.isfinite(chunk.max)):
        problem = f"min {chunk.min!r} / max {chunk.max!r} must be finite: nothing is clamped"
        return [_finding("error", "limit-not-finite", problem, section, chunk)]
    if chunk.min > chunk.max:
        return [_finding("error", "min-above-max",
                         f"min {chunk.min:g} is above max {chunk.max:g}: nothing is clamped", section, chunk)]
    return []


def _binary_chunk(section: Section, chunk: Chunk) -> list[LintFinding]:
    out: list[LintFinding] = []
    if chunk.type is ChunkType.WORD and section.network_order:
        out.append(
            _finding(
                "warning",
                "word-network",
                "a word is written in host (little-endian) order but "
                "read big-endian and unsigned in network mode",
                section,
                chunk,
            )
        )
    if chunk.type is ChunkType.STRING:
        if section.direction == "input":
            out.append(
                _finding(
                    "warning",
                    "string-input",
                    "FlightGear ignores string chunks in binary input",
                    section,
                    chunk,
                )
            )
        elif section.network_order:
            out.append(
                _finding(
                    "error",
                    "string-network",
                    "a string in network byte order makes FlightGear "
                    "copy a byte-swapped length (buffer overrun); use byte_order host",
                    section,
                    chunk,
                )
            )
    return out


def _format(section: Section, chunk: Chunk) -> list[LintFinding]:
    if b"%n" in chunk.format:
        return [
            _finding(
                "warning", "format-percent-n", "a format containing %n is emptied by SimGear", section, chunk
            )
        ]
    fmt = chunk_format(chunk)
    if fmt.problem:
        return [_finding("error", "format", fmt.problem, section, chunk)]
    if fmt.spec is None:
        return []
    arg, conv = argument_kind(chunk), fmt.spec.kind
    if arg == conv:
        return []
    default = " (%d is also FlightGear's default format)" if chunk.format == b"%d" else ""
    names = {"int": "an int", "float": "a double", "str": "a char*"}
    severity: Severity = "error"
    return [
        _finding(
            severity,
            "format-type",
            f"format {fmt.spec.text.decode('latin-1')!r} expects "
            f"{names[conv]} but a {chunk.type.value} chunk passes {names[arg]}: undefined output"
            f"{default}",
            section,
            chunk,
        )
    ]
