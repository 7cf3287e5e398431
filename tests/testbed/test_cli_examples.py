"""Every ``testbed ...`` example in a command's help, and in the README's command list, names only
options that command has: a renamed or dropped flag breaks the example, and this test with it."""

from __future__ import annotations

import re
import shlex
from collections.abc import Iterator
from pathlib import Path

import click
import pytest

from testbed.cli import main

ROOT = Path(__file__).resolve().parents[2]


Named = tuple[tuple[str, ...], click.Command]


def _commands(group: click.Group, path: tuple[str, ...] = ()) -> Iterator[Named]:
    for name, cmd in group.commands.items():
        yield (*path, name), cmd
        if isinstance(cmd, click.Group):
            yield from _commands(cmd, (*path, name))


def _examples(text: str) -> list[str]:
    """``testbed ...`` command lines in ``text``, continuation lines joined, comments dropped."""
    joined = re.sub(r"\\\s*\n\s*", " ", text)
    out = []
    for line in joined.splitlines():
        line = line.strip().lstrip("$ ").split("  #")[0].strip()
        placeholder = any(mark in line for mark in ("<", "[", "...", "|"))
        if line.startswith("testbed ") and not placeholder:
            out.append(line)
    return out


def _resolve(argv: list[str]) -> tuple[click.Command, list[str]]:
    cmd: click.Command = main
    while isinstance(cmd, click.Group) and argv and argv[0] in cmd.commands:
        cmd, argv = cmd.commands[argv[0]], argv[1:]
    return cmd, argv


def _all_examples() -> list[str]:
    found = [ex for _path, cmd in _commands(main) for ex in _examples(cmd.help or "")]
    readme = (ROOT / "README.md").read_text()
    found += _examples("\n".join(re.findall(r"```bash\n(.*?)```", readme, flags=re.S)))
    return sorted(set(found))


def test_the_help_texts_and_the_readme_hold_examples_to_check() -> None:
    examples = _all_examples()
    assert any(ex.startswith("testbed train trackers") for ex in examples)
    assert any(ex.startswith("testbed up") for ex in examples)


@pytest.mark.parametrize("example", _all_examples())
def test_every_example_parses_with_its_command(example: str, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(ROOT)  # examples name files relative to the checkout
    cmd, args = _resolve(shlex.split(example)[1:])
    try:
        cmd.make_context(example.split()[0], args, resilient_parsing=False)
    except (click.NoSuchOption, click.BadOptionUsage) as exc:
        pytest.fail(f"{example!r}: {exc.format_message()}")
    except click.BadParameter:
        pass  # a value the example leaves to the reader (a file not made yet, a port in use)
    except click.UsageError as exc:
        if "No such command" in exc.format_message():
            pytest.fail(f"{example!r}: {exc.format_message()}")
