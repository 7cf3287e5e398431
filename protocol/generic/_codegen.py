"""Compiling a protocol's fast path once, at load time.

A datagram of the testbed's state protocol has ~31 fields; a per-field Python loop with a call per
conversion costs several microseconds, while one ``struct.Struct.pack`` call fed by inline
expressions costs about one. So each binary direction without strings gets a function generated
from its chunk list (as ``dataclasses`` and ``namedtuple`` generate theirs). Only ``repr`` of
strings and names bound in a private namespace reach the source text, never raw file content.
The generated code is checked against the per-chunk reference path by the tests.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any


def compile_function(
    name: str, params: str, body: list[str], namespace: dict[str, Any]
) -> Callable[..., Any]:
    """Define ``def name(params): body`` in ``namespace`` and return the function."""
    source = f"def {name}({params}):\n" + "".join(f"    {line}\n" for line in body)
    code = compile(source, f"<protocol.generic {name}>", "exec")
    exec(code, namespace)  # noqa: S102 - source built only from repr() literals and private names
    fn: Callable[..., Any] = namespace[name]
    return fn
