"""Fewer garbage collections in a flight: what is alive when it starts (imported modules, the configuration)
is frozen out of the collector's scans, and the youngest generation is collected every
:data:`YOUNG_THRESHOLD` allocations instead of Python's default 700. A node allocates small short-lived
objects (messages, samples, log rows) at a high rate and makes few reference cycles, so the default spends
its time scanning survivors that are not garbage. Garbage made in the block is collected as before, only
less often; cyclic garbage already there when the block starts is frozen with the rest (no collection is
forced first, which would cost a full scan per short flight) and freed after the block.

Measured on this project's default virtual flight (1 follower, 188 s simulated): 3 % less CPU
(``docs/bench/profile.md``).
"""

from __future__ import annotations

import contextlib
import gc
import threading
from collections.abc import Iterator

__all__ = ["YOUNG_THRESHOLD", "fewer_collections"]

YOUNG_THRESHOLD = 10_000
"""Allocations between collections of the youngest generation."""

_lock = threading.Lock()
_depth = 0
_saved: tuple[int, ...] = ()


@contextlib.contextmanager
def fewer_collections() -> Iterator[None]:
    """Within this block, the policy of the module docstring; the process's own settings come back after
    it. Nested and concurrent blocks (flights in threads) share one policy: the last to leave restores."""
    global _depth, _saved
    with _lock:
        if _depth == 0:
            _saved = gc.get_threshold()
            gc.freeze()
            gc.set_threshold(max(YOUNG_THRESHOLD, _saved[0]), *_saved[1:])
        _depth += 1
    try:
        yield
    finally:
        with _lock:
            _depth -= 1
            if _depth == 0:
                gc.set_threshold(*_saved)
                gc.unfreeze()
