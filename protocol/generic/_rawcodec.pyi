from collections.abc import Callable, Mapping
from typing import Any

class RawCodec:
    """C encode/decode of a raw binary output section (see _rawcodec.c)."""

    size: int
    def __init__(
        self,
        nodes: tuple[str, ...],
        kinds: bytes,
        big_endian: bool,
        footer: bytes,
        fallback_encode: Callable[[Any], Any],
        fallback_decode: Callable[..., Any],
        *,
        clip: tuple[tuple[float, float] | None, ...] | None = None,
        min_size: int = -1,
    ) -> None: ...
    def encode(self, values: Mapping[str, Any]) -> Any: ...
    def encode_sources(self, sources: tuple[Any, ...], extras: tuple[Any, ...]) -> bytes: ...
    def decode(self, data: Any, current: Mapping[str, Any] | None = None) -> Any: ...
    def decode_tuple(self, data: Any) -> tuple[Any, ...] | None: ...
