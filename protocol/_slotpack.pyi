from collections.abc import Callable
from typing import Any

class SlotPacker:
    """struct.pack(*fields) of a slotted instance, the arguments read in C (see _slotpack.c)."""

    def __init__(
        self,
        cls: type,
        fields: tuple[tuple[str | None, int, Any], ...],
        pack: Callable[..., bytes],
        error: type[BaseException],
    ) -> None: ...
    def pack(self, obj: Any) -> bytes: ...
