"""The nodes' clock: the event loop's monotonic time, optionally scaled by the simulator's speed-up.

Every process on a host shares ``time.monotonic()`` (asyncio's ``loop.time()``), so log rows written by
different node processes line up without any synchronisation. When a simulator runs ``speedup`` times faster
than real time, the nodes scale their schedules by the same factor, so a 10 Hz control loop stays 10 Hz *in
simulated time* (SITL runs GUID_TIMEOUT and message intervals in simulated time: at speedup 10, a 10 Hz wall-clock stream would be 1 Hz to the copter). In a
virtual-time run (:mod:`swarm_follow.vtime`) the loop's clock is already simulated and ``speedup`` is 1.
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass, field


@dataclass
class Clock:
    """Scaled loop time. ``now_s()`` is in simulated seconds; ``sleep()`` sleeps simulated seconds."""

    speedup: float = 1.0
    """How many simulated seconds pass per second of loop time (1 in the field and in virtual time)."""
    _loop: asyncio.AbstractEventLoop | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if not self.speedup > 0:
            raise ValueError(f"speedup must be > 0, got {self.speedup!r}")

    @property
    def loop(self) -> asyncio.AbstractEventLoop:
        if self._loop is None:
            self._loop = asyncio.get_running_loop()
        return self._loop

    def now_s(self) -> float:
        """Simulated seconds on the shared monotonic clock."""
        return self.loop.time() * self.speedup

    def from_loop_s(self, loop_time_s: float) -> float:
        """A time of the loop's clock (e.g. a datagram's arrival, ``Datagram.recv_time_s``) in simulated seconds."""
        return loop_time_s * self.speedup

    def to_loop_s(self, duration_s: float) -> float:
        """A simulated duration in loop seconds (for ``asyncio.timeout`` and the like)."""
        return duration_s / self.speedup

    async def sleep(self, duration_s: float) -> None:
        await asyncio.sleep(max(0.0, duration_s) / self.speedup)

    async def sleep_until(self, time_s: float) -> None:
        await self.sleep(time_s - self.now_s())


class Ticker:
    """A periodic schedule on an absolute grid (``next += period``, no drift).

    A tick that comes late is never followed immediately by a catch-up tick: missed grid points are dropped and consecutive ticks are always at least half a period apart,
    so consumers never see two ticks back to back
    (a back-to-back pair once produced a 77 m/s command spike from a derivative term, on a machine that pauses processes for up to 120 ms).
    ``lateness_s`` of the last tick is kept for scheduling statistics.
    """

    def __init__(self, clock: Clock, period_s: float) -> None:
        if not period_s > 0:
            raise ValueError(f"period must be > 0 s, got {period_s!r}")
        self.clock = clock
        self.period_s = period_s
        self._next_s: float | None = None
        self._last_fire_s: float | None = None
        self.lateness_s = 0.0
        self.ticks = 0
        self.skipped = 0

    async def wait(self) -> float:
        """Sleep until the next tick; return its scheduled time (simulated seconds)."""
        now_s = self.clock.now_s()
        if self._next_s is None:
            self._next_s = now_s
        else:
            self._next_s += self.period_s
            if now_s > self._next_s:
                # Late: drop the grid points already missed, then keep ticks at least half a period apart.
                missed = int((now_s - self._next_s) // self.period_s)
                self._next_s += missed * self.period_s
                self.skipped += missed
                if self._last_fire_s is not None and self._next_s - self._last_fire_s < 0.5 * self.period_s:
                    self._next_s += self.period_s
                    self.skipped += 1
        await self.clock.sleep_until(self._next_s)
        fired_s = self.clock.now_s()
        self.lateness_s = max(0.0, fired_s - self._next_s)
        self._last_fire_s = fired_s
        self.ticks += 1
        return self._next_s
