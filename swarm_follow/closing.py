"""One context-manager protocol for everything that is closed: ``with thing:`` closes it on the way out."""

from __future__ import annotations

from typing import Self


class Closing:
    """Mixin: ``__enter__`` returns the object, ``__exit__`` calls its ``close()`` (exceptions propagate)."""

    def close(self) -> None:
        raise NotImplementedError

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
