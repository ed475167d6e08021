"""Reception statistics of one broadcast sender: packet rate and loss over a sliding window.

Every swarm node broadcasts :class:`~swarm_follow.core.wire.StatePacket` s whose ``seq`` counts up by one per
packet. ``SeqStats`` keeps the (receive time, seq) pairs of one sender over a sliding window
``window_s``; with ``n`` distinct sequence numbers received in the window spanning ``seq_min..seq_max``,

    loss = 1 − n / (seq_max − seq_min + 1)          rate_hz = n / window_s

(``rate_hz`` uses the time since the first packet while the window is not yet full). A duplicate is not
counted twice; a sequence number far below the latest (more than :data:`REBOOT_GAP` back) means the sender
restarted, and the window starts afresh.
"""

from __future__ import annotations

import collections
import math
from typing import Generic, TypeVar

REBOOT_GAP = 1000
"""A sequence number this far below the latest one means the sender restarted."""

T = TypeVar("T")


class SlidingWindow(Generic[T]):
    """``(time_s, value)`` samples, oldest first, of which ``_prune(now_s)`` keeps the last ``window_s``."""

    def __init__(self, window_s: float) -> None:
        if not (math.isfinite(window_s) and window_s > 0):
            raise ValueError(f"window_s must be a positive number, got {window_s!r}")
        self.window_s = window_s
        self._samples: collections.deque[tuple[float, T]] = collections.deque()

    def _prune(self, now_s: float) -> None:
        while self._samples and self._samples[0][0] < now_s - self.window_s:
            _, value = self._samples.popleft()
            self._forget(value)

    def _forget(self, value: T) -> None:
        """A sample's ``value`` has left the window (for a subclass's running totals)."""


class SeqStats(SlidingWindow[int]):
    """Packet rate and loss of one broadcast sender over a sliding window (see the module docstring)."""

    def __init__(self, window_s: float = 5.0) -> None:
        super().__init__(window_s)
        self._seen: set[int] = set()
        self._first_s: float | None = None
        self.latest_seq: int | None = None
        """The highest sequence number of the current window (``None`` before any packet)."""
        self.restarts = 0
        """Times the sender's sequence restarted (a jump back of more than :data:`REBOOT_GAP`)."""
        self.duplicates = 0
        """Packets whose sequence number was already received in the window."""

    def add(self, seq: int, time_s: float) -> None:
        """Record a packet ``seq`` received at ``time_s``."""
        if self.latest_seq is not None and seq < self.latest_seq - REBOOT_GAP:
            self.restarts += 1
            self._samples.clear()
            self._seen.clear()
            self._first_s = None
            self.latest_seq = None
        if seq in self._seen:
            self.duplicates += 1
            return
        if self._first_s is None:
            self._first_s = time_s
        self._samples.append((time_s, seq))
        self._seen.add(seq)
        self.latest_seq = seq if self.latest_seq is None else max(self.latest_seq, seq)

    def _forget(self, value: int) -> None:
        self._seen.discard(value)

    def rate_hz(self, now_s: float) -> float:
        """Distinct packets per second over the window (0 when nothing was heard in it)."""
        self._prune(now_s)
        n = len(self._samples)
        if n == 0 or self._first_s is None:
            return 0.0
        elapsed_s = now_s - self._first_s
        if elapsed_s >= self.window_s:
            return n / self.window_s
        if n < 2:
            return 0.0
        span_s = self._samples[-1][0] - self._samples[0][0]
        return (n - 1) / span_s if span_s > 0 else 0.0

    def loss(self, now_s: float) -> float | None:
        """Fraction of packets missing from the window's sequence span (``None`` with < 2 packets)."""
        self._prune(now_s)
        if len(self._samples) < 2:
            return None
        seqs = self._seen
        expected = max(seqs) - min(seqs) + 1
        return 1.0 - len(seqs) / expected


__all__ = ["REBOOT_GAP", "SeqStats", "SlidingWindow"]
