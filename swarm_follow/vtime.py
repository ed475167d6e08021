"""Virtual time for asyncio: run the project's real node and simulator code hundreds of times faster than
real time, deterministically.

:class:`VirtualTimeLoop` is an ordinary selector event loop whose clock is virtual. Whenever the loop has
nothing ready to run, instead of sleeping until the next timer it *jumps* its clock to that timer. Code that
uses ``loop.time()``, ``asyncio.sleep``, ``call_later`` and timeouts runs unchanged and sees consistent time;
it just never waits. Real file descriptors are still polled (with a zero timeout), so a test may mix in real
sockets, but everything that should be deterministic (the in-memory MAVLink pipes of
:mod:`swarm_follow.mavlink.connection`, the in-memory broadcast bus of :mod:`swarm_follow.transport`) uses no
file descriptors at all.

The virtual clock starts at 0.0 s. ``run_virtual(coro)`` is the ``asyncio.run`` counterpart.
"""

from __future__ import annotations

import asyncio
import functools
import selectors
from collections.abc import Callable, Coroutine
from typing import Any, ParamSpec, TypeVar

from swarm_follow.gcpolicy import fewer_collections

T = TypeVar("T")
P = ParamSpec("P")


_SELF_PIPE_POLL_EVERY = 64
"""With only the loop's own wake-up pipe registered, the pipe is polled on one pass of the loop in this many;
any other descriptor is polled on every pass. The pipe carries signals (``add_signal_handler``: Ctrl-C on a
virtual flight), which then arrive a few simulated milliseconds later, microseconds of wall time; a
``call_soon_threadsafe`` callback runs on the next pass either way (the pipe only wakes a blocked loop)."""


class _VirtualSelector(selectors.DefaultSelector):
    """Polls real descriptors without blocking and advances the virtual clock by the requested timeout."""

    def __init__(self) -> None:
        super().__init__()
        self.now_s = 0.0
        self._passes = 0

    def select(self, timeout: float | None = None) -> list[tuple[selectors.SelectorKey, int]]:
        self._passes += 1
        if timeout is None or len(self.get_map()) > 1 or self._passes % _SELF_PIPE_POLL_EVERY == 0:
            events = super().select(0)
            if events:
                return events
        if timeout is None:
            # Nothing scheduled and nothing ready: with only virtual I/O this is a deadlock; poll real fds.
            return super().select(0.05)
        if timeout > 0:
            self.now_s += timeout
        return []


class VirtualTimeLoop(asyncio.SelectorEventLoop):
    """A selector event loop whose ``time()`` is virtual (see module docstring)."""

    def __init__(self) -> None:
        self._vselector = _VirtualSelector()
        super().__init__(self._vselector)
        # The loop compares timer deadlines against time() + resolution; keep it tiny but non-zero.
        self._clock_resolution = 1e-9

    def time(self) -> float:
        return self._vselector.now_s


def run_virtual(coro: Coroutine[Any, Any, T]) -> T:
    """Run ``coro`` to completion on a fresh :class:`VirtualTimeLoop` (with
    :func:`~swarm_follow.gcpolicy.fewer_collections`) and close the loop."""
    loop = VirtualTimeLoop()
    try:
        asyncio.set_event_loop(loop)
        with fewer_collections():
            return loop.run_until_complete(coro)
    finally:
        try:
            pending = [t for t in asyncio.all_tasks(loop) if not t.done()]
            for task in pending:
                task.cancel()
            if pending:
                loop.run_until_complete(asyncio.gather(*pending, return_exceptions=True))
            loop.run_until_complete(loop.shutdown_asyncgens())
        finally:
            asyncio.set_event_loop(None)
            loop.close()


def on_virtual_loop(fn: Callable[P, Coroutine[Any, Any, T]], doc: str) -> Callable[P, T]:
    """The blocking twin of the coroutine function ``fn``, with ``fn``'s parameters: each call runs
    ``fn(...)`` with :func:`run_virtual`. ``doc`` is the twin's docstring."""

    @functools.wraps(fn)
    def blocking(*args: P.args, **kwargs: P.kwargs) -> T:
        return run_virtual(fn(*args, **kwargs))

    blocking.__doc__ = doc
    blocking.__name__ = blocking.__qualname__ = fn.__name__.removesuffix("_async")
    return blocking
