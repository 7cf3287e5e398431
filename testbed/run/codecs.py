"""The testbed's two wire formats as the processes of ``testbed up`` use them (loaded once, lazily)."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from functools import cache
from typing import Any


@cache
def state_decoder() -> Callable[[bytes], Mapping[str, Any]]:
    """``decode(datagram) -> values by property path`` for ``testbed-state.xml``."""
    from protocol import generic, xml_path

    direction = generic.load(xml_path("testbed-state")).output
    assert direction is not None
    return direction.decode


@cache
def controls_encoder() -> Callable[[Mapping[str, float]], bytes]:
    """``encode(values by property path) -> datagram`` for ``testbed-ctrls.xml``."""
    from protocol import generic, xml_path

    direction = generic.load(xml_path("testbed-ctrls")).input
    assert direction is not None
    return direction.encode


def parse_addr(text: str) -> tuple[str, int]:
    """``HOST:PORT`` -> (host, port); ValueError with the offending text otherwise."""
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise ValueError(f"{text!r} is not HOST:PORT")
    return host, int(port)
