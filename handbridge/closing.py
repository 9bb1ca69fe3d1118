"""`Closeable`: the one context-manager protocol of handbridge's resources.

Renderers, sources, recorders and bridge sockets hold files, GL contexts or sockets. Each
defines an idempotent ``close()``; this mixin lets ``with obj:`` call it on exit.
"""

from __future__ import annotations

from types import TracebackType
from typing import Self


class Closeable:
    """Mixin: ``with resource:`` closes the resource when the block ends."""

    def close(self) -> None:
        """Release what the object holds; idempotent. Subclasses override it."""

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


__all__ = ["Closeable"]
