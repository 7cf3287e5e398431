"""The status view: the table's content, no spam when not a terminal, silence when quiet."""

from __future__ import annotations

import io

from rich.console import Console

from testbed.run.status import AircraftRow, StatusView, table

ROWS = [
    AircraftRow("TGT", "target", 37.61891, -122.37502, 914.0, 49.0, 280.0, None, 30.0, "scripted", "running",
                0),
    AircraftRow("TRK1", "tracker", 37.6194, -122.3724, 915.0, 50.0, 279.0, 123.4, 29.5, "stand-in", "running",
                2),
    AircraftRow("TRK2", "tracker", None, None, None, None, None, None, 0.0, "scripted", "backoff", 1),
]


def render(width: int) -> str:
    out = io.StringIO()
    Console(file=out, width=width, color_system=None).print(table(ROWS, 12.0, 20.0))
    return out.getvalue()


def test_table_shows_every_aircraft_in_80_columns() -> None:
    text = render(80)
    assert "t = 12 / 20 s" in text
    for expected in ("TRK1", "37.6194", "-122.3724", "123", "stand-in", "backoff", "target", "95"):
        assert expected in text, expected
    assert "…" not in text  # nothing truncated at 80 columns
    assert max(len(line) for line in text.splitlines()) <= 80


def test_plain_mode_prints_the_first_line_at_once_then_one_per_interval() -> None:
    out = io.StringIO()
    view = StatusView("plain", out=out, plain_every_s=0.0)
    with view:
        view.announce("TGT: the scripted pilot")
        view.update(ROWS, 1.0, None)
    assert out.getvalue().splitlines() == [
        "TGT: the scripted pilot", "[t=    1s] TGT 914m 30Hz; TRK1 915m 30Hz slot 123m; TRK2 -m 0Hz"]
    slow = io.StringIO()
    view = StatusView("plain", out=slow, plain_every_s=60.0)
    for k in range(100):
        view.update(ROWS, float(k), None)
    assert len(slow.getvalue().splitlines()) == 1  # the first at once, then nothing inside the interval
    assert "\x1b[" not in out.getvalue()


def test_quiet_mode_prints_only_the_final_line() -> None:
    out = io.StringIO()
    view = StatusView("quiet", out=out, plain_every_s=0.0)
    with view:
        view.announce("hello")
        view.update(ROWS, 1.0, 5.0)
        view.final('{"summary": "x"}')
    assert out.getvalue() == '{"summary": "x"}\n'


def test_auto_mode_picks_plain_for_a_pipe() -> None:
    assert StatusView("auto", out=io.StringIO()).mode == "plain"
