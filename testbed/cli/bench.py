"""``testbed bench``: the benchmarks in bench/ as one table (or one JSON document)."""

from __future__ import annotations

import contextlib
import json
from typing import Any

import click

from testbed.cli.output import progress, stdout_to_stderr
from testbed.run.bench_runner import BENCHMARKS


@click.command("bench")
@click.argument("names", nargs=-1, type=click.Choice(BENCHMARKS))
@click.option("--json", "as_json", is_flag=True, help="Print one JSON document (a list of rows) on stdout.")
@click.option("--quick", is_flag=True, help="Much smaller workloads (a smoke test, not a measurement).")
def bench_cmd(names: tuple[str, ...], as_json: bool, quick: bool) -> None:
    """Run the benchmarks in bench/ (all by default, cheap first) and print one table.

    Each row: name, value, unit, the baseline measured in the same run (or the goal), and the ratio.
    The JSON rows are {name, value, unit, baseline, baseline_value, ratio, bench, ...}.

    \b
    Examples:
      testbed bench codec lockstep
      testbed bench --quick codec --json
      testbed bench --json > bench.json
    """
    from testbed.run.bench_runner import BenchError, run_benchmarks

    chosen = names or BENCHMARKS
    redirect = stdout_to_stderr() if as_json else contextlib.nullcontext()
    try:
        with redirect, progress("bench", len(chosen)) as update:
            rows = run_benchmarks(chosen, quick=quick,
                                  on_start=lambda name: update(0, description=f"bench {name}"),
                                  on_done=lambda name, _rows: update(1))
    except BenchError as exc:
        raise click.ClickException(str(exc)) from exc
    if as_json:
        click.echo(json.dumps(rows, indent=1))
        return
    click.echo(_bench_table(rows))


def _bench_table(rows: list[dict[str, Any]]) -> str:
    lines = [f"{'name':<52} {'value':>11} {'unit':<11} {'baseline':>11} {'ratio':>7}  baseline is"]
    for row in rows:
        lines.append(f"{row['name']:<52} {_cell(row['value'], '11.4g')} {row['unit']:<11} "
                     f"{_cell(row.get('baseline_value'), '11.4g')} {_cell(row.get('ratio'), '7.2f')}  "
                     f"{row.get('baseline') or '-'}")
    return "\n".join(lines)


def _cell(value: object, fmt: str) -> str:
    width = int(fmt.split(".")[0])
    if isinstance(value, int | float) and not isinstance(value, bool):
        return format(value, fmt)
    return f"{'-' if value is None else value!s:>{width}}"
