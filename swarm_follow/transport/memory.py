"""The in-memory twin of UDP broadcast for virtual-time runs: :class:`MemoryBus` (loss, bursts, latency,
jitter, duplicates, reordering, silences; deterministic for a seed), its publishers and subscribers."""

from __future__ import annotations

import asyncio
import contextlib
import math
import random
from collections.abc import Callable
from dataclasses import dataclass

from swarm_follow.transport.base import DEFAULT_QUEUE_SIZE, Datagram, TransportClosed, _SubscriberBase


@dataclass(frozen=True)
class BurstLoss:
    """Gilbert–Elliott loss: a two-state Markov chain per subscriber, stepped once per packet.

    In the good state a packet is lost with probability ``loss_good``, in the bad state with ``loss_bad``;
    before each packet the chain moves good→bad with ``p_enter`` and bad→good with ``p_exit``. The mean
    burst length is ``1 / p_exit`` packets and the long-run loss rate is
    ``(p_exit·loss_good + p_enter·loss_bad) / (p_enter + p_exit)``.
    """

    p_enter: float
    p_exit: float
    loss_bad: float = 1.0
    loss_good: float = 0.0

    def __post_init__(self) -> None:
        for name in ("p_enter", "p_exit", "loss_bad", "loss_good"):
            _check_probability(name, getattr(self, name))
        if self.p_exit == 0.0:
            raise ValueError("p_exit must be > 0 (else a burst never ends)")

    @property
    def mean_loss(self) -> float:
        return (self.p_exit * self.loss_good + self.p_enter * self.loss_bad) / (self.p_enter + self.p_exit)


def _check_probability(name: str, value: float) -> None:
    if not (isinstance(value, int | float) and math.isfinite(value) and 0.0 <= value <= 1.0):
        raise ValueError(f"{name} must be a probability in [0, 1], got {value!r}")


DropPredicate = Callable[[bytes, int, float], bool]
"""``drop_predicate(data, subscriber_index, now_s) -> True to drop``."""


@dataclass
class BusStats:
    """Counts over all subscribers of a :class:`MemoryBus` (one packet to N subscribers counts N times)."""

    published: int = 0
    offered: int = 0
    """published × subscribers at the time."""
    dropped_silence: int = 0
    dropped_predicate: int = 0
    dropped_loss: int = 0
    duplicated: int = 0
    reordered: int = 0
    delivered: int = 0


class MemoryPublisher:
    """Publishes onto its :class:`MemoryBus` (same API as :class:`UdpPublisher`)."""

    def __init__(self, bus: MemoryBus, index: int) -> None:
        self._bus = bus
        self.index = index
        self.send_errors = 0
        self.sent = 0
        self._closed = False

    def publish(self, data: bytes) -> None:
        if self._closed:
            raise TransportClosed("publisher is closed")
        self.sent += 1
        self._bus._publish(bytes(data), ("memory", self.index))

    def close(self) -> None:
        self._closed = True


class MemorySubscriber(_SubscriberBase):
    """Receives from its :class:`MemoryBus` (same API as :class:`UdpSubscriber`)."""

    def __init__(self, bus: MemoryBus, index: int, queue_size: int) -> None:
        super().__init__(queue_size)
        self._bus = bus
        self.index = index
        self._burst_bad = False
        self._schedule: list[tuple[float, int, bytes, tuple[str, int]]] = []

    def _deliver_due(self) -> None:
        now_s = self._bus._loop_time()
        due: list[tuple[float, int, bytes, tuple[str, int]]] = []
        keep: list[tuple[float, int, bytes, tuple[str, int]]] = []
        for item in self._schedule:
            (due if item[0] <= now_s + 1e-9 else keep).append(item)
        self._schedule = keep
        for _, _, data, source in sorted(due):
            if not self.closed:
                self._bus.stats.delivered += 1
                self._queue.put(Datagram(data, source, now_s))

    def close(self) -> None:
        self._queue.close()
        self._schedule.clear()
        self._bus._remove(self)


class MemoryBus:
    """In-memory broadcast medium with per-packet, per-subscriber loss, duplication, latency and reordering.

    See the module docstring for the model. ``latency_s``/``jitter_s``/``reorder_delay_s`` are seconds of
    loop time; ``loss``/``duplicate``/``reorder`` probabilities per packet per subscriber; ``burst_loss``
    replaces ``loss`` when given. Must be used from inside a running event loop (publish schedules with
    ``loop.call_later``).
    """

    def __init__(
        self,
        *,
        latency_s: float = 0.0,
        jitter_s: float = 0.0,
        loss: float = 0.0,
        duplicate: float = 0.0,
        reorder: float = 0.0,
        reorder_delay_s: float = 0.2,
        burst_loss: BurstLoss | None = None,
        drop_predicate: DropPredicate | None = None,
        queue_size: int = DEFAULT_QUEUE_SIZE,
        seed: int = 0,
    ) -> None:
        for name, value in (
            ("latency_s", latency_s),
            ("jitter_s", jitter_s),
            ("reorder_delay_s", reorder_delay_s),
        ):
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be ≥ 0, got {value!r}")
        for name, value in (("loss", loss), ("duplicate", duplicate), ("reorder", reorder)):
            _check_probability(name, value)
        self.latency_s = latency_s
        self.jitter_s = jitter_s
        self.loss = loss
        self.duplicate = duplicate
        self.reorder = reorder
        self.reorder_delay_s = reorder_delay_s
        self.burst_loss = burst_loss
        self.drop_predicate = drop_predicate
        self.queue_size = queue_size
        self.stats = BusStats()
        self._rng = random.Random(seed)
        self._subscribers: list[MemorySubscriber] = []
        self._n_publishers = 0
        self._n_subscribers = 0
        self._silences: list[tuple[float, float]] = []
        self._order = 0

    def publisher(self) -> MemoryPublisher:
        """A new publisher (its datagrams carry source ``("memory", index)``)."""
        publisher = MemoryPublisher(self, self._n_publishers)
        self._n_publishers += 1
        return publisher

    def subscriber(self, *, queue_size: int | None = None) -> MemorySubscriber:
        """A new subscriber; it receives what is published from now on."""
        subscriber = MemorySubscriber(self, self._n_subscribers, queue_size or self.queue_size)
        self._n_subscribers += 1
        self._subscribers.append(subscriber)
        return subscriber

    def silence(self, start_s: float, duration_s: float) -> None:
        """Drop everything published with ``start_s ≤ loop.time() < start_s + duration_s`` (an outage)."""
        if not (math.isfinite(start_s) and math.isfinite(duration_s) and duration_s >= 0):
            raise ValueError(f"bad silence window start_s={start_s!r} duration_s={duration_s!r}")
        self._silences.append((start_s, start_s + duration_s))

    def is_silent(self, time_s: float) -> bool:
        return any(start <= time_s < end for start, end in self._silences)

    @property
    def subscribers(self) -> int:
        return len(self._subscribers)

    def _loop_time(self) -> float:
        return asyncio.get_running_loop().time()

    def _remove(self, subscriber: MemorySubscriber) -> None:
        with contextlib.suppress(ValueError):
            self._subscribers.remove(subscriber)

    def _publish(self, data: bytes, source: tuple[str, int]) -> None:
        loop = asyncio.get_running_loop()
        now_s = loop.time()
        stats = self.stats
        stats.published += 1
        silent = self.is_silent(now_s)
        rng = self._rng
        for subscriber in list(self._subscribers):
            stats.offered += 1
            if silent:
                stats.dropped_silence += 1
                continue
            if self.drop_predicate is not None and self.drop_predicate(data, subscriber.index, now_s):
                stats.dropped_predicate += 1
                continue
            if self._lost(subscriber):
                stats.dropped_loss += 1
                continue
            copies = 2 if self.duplicate and rng.random() < self.duplicate else 1
            if copies == 2:
                stats.duplicated += 1
            for _ in range(copies):
                delay_s = self.latency_s + (rng.uniform(0.0, self.jitter_s) if self.jitter_s else 0.0)
                if self.reorder and rng.random() < self.reorder:
                    delay_s += self.reorder_delay_s
                    stats.reordered += 1
                self._order += 1
                due_s = now_s + delay_s
                subscriber._schedule.append((due_s, self._order, data, source))
                if delay_s > 0.0:
                    loop.call_at(due_s, subscriber._deliver_due)
                else:
                    loop.call_soon(subscriber._deliver_due)

    def _lost(self, subscriber: MemorySubscriber) -> bool:
        rng = self._rng
        burst = self.burst_loss
        if burst is None:
            return bool(self.loss) and rng.random() < self.loss
        if subscriber._burst_bad:
            if rng.random() < burst.p_exit:
                subscriber._burst_bad = False
        elif rng.random() < burst.p_enter:
            subscriber._burst_bad = True
        p = burst.loss_bad if subscriber._burst_bad else burst.loss_good
        return rng.random() < p
