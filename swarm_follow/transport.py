"""Broadcast transport for state packets: UDP broadcast/multicast publisher and subscriber, and an in-memory
lossy, latent twin (:class:`MemoryBus`) for virtual-time runs.

The transport moves opaque ``bytes`` (encoded :mod:`swarm_follow.core.wire` packets); it knows nothing of their
content. Publishers and subscribers of both kinds share one API (:class:`Publisher`, :class:`Subscriber`):

* ``publish(data) -> None``: synchronous, never blocks and never raises on a transient network error
  (counted in ``send_errors``): a flying node must not die because Wi-Fi dropped for a second.
* ``await recv() -> Datagram`` and ``async for datagram in subscriber``; ``close()`` ends the iteration
  (a pending ``recv()`` then raises :class:`TransportClosed`).
* A bounded receive queue: when the consumer falls behind, the *oldest* datagram is dropped (counted in
  ``queue_drops``): for state packets the newest is the one that matters.

UDP
---
Endpoints are ``"ADDR:PORT"`` (:func:`parse_endpoint`). Address kinds:

* **broadcast** (e.g. :data:`DEFAULT_SIM_BROADCAST` ``127.255.255.255:14650`` on one host, or a LAN
  broadcast such as ``192.168.1.255``): the publisher enables ``SO_BROADCAST`` (it does so for every
  non-multicast address, since whether ``x.y.z.255`` is a broadcast address depends on the netmask, and the
  option is harmless for unicast). A subscriber given an address that looks like broadcast (last octet
  255) binds ``0.0.0.0:PORT``, so it receives both broadcast and unicast to the port.
* **multicast** (224.0.0.0/4, e.g. ``239.255.14.50:14650``): the publisher sets TTL 1 (never leaves the
  link), ``IP_MULTICAST_LOOP`` (other processes on the same host receive it) and the outgoing interface;
  the subscriber binds the group address and joins the group on the interface. The interface defaults to
  loopback (``127.0.0.1``): pass the address of the radio link's interface in the field.
* anything else: the subscriber binds that address (``0.0.0.0`` = all).

Every subscriber socket sets ``SO_REUSEADDR`` and ``SO_REUSEPORT``: then every socket bound to the port, in
any process of the same user on the host, receives its own copy of each broadcast/multicast datagram
(several followers on one machine). Unicast datagrams to a reuse-port group go to *one* of its sockets only:
use broadcast or multicast for the swarm.

In memory
---------
:class:`MemoryBus` delivers every published datagram to every subscriber (including the publisher's own
process, like broadcast with loopback) through ``loop.call_later``, so it runs on the virtual-time loop of
:mod:`swarm_follow.vtime` with exact timing. For each packet and each subscriber independently, with one
``random.Random(seed)`` (deterministic for a seed and a given program):

1. dropped if ``loop.time()`` falls in a :meth:`MemoryBus.silence` window or ``drop_predicate`` says so;
2. dropped by the burst-loss chain (:class:`BurstLoss`, a Gilbert–Elliott two-state Markov chain per
   subscriber) if configured, else with probability ``loss``;
3. one copy, or two with probability ``duplicate``; each copy is delayed by
   ``latency_s + U(0, jitter_s)``, plus ``reorder_delay_s`` with probability ``reorder`` (that copy then
   arrives behind the packets sent during the extra delay). Jitter larger than the publishing period
   reorders packets by itself. Copies due at the same time are delivered in publication order.
"""

from __future__ import annotations

import asyncio
import contextlib
import ipaddress
import math
import random
import socket
import struct
from collections import deque
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass
from typing import NamedTuple, Protocol

__all__ = [
    "DEFAULT_MULTICAST_INTERFACE",
    "DEFAULT_QUEUE_SIZE",
    "DEFAULT_SIM_BROADCAST",
    "BurstLoss",
    "Datagram",
    "MemoryBus",
    "MemoryPublisher",
    "MemorySubscriber",
    "Publisher",
    "Subscriber",
    "TransportClosed",
    "UdpPublisher",
    "UdpSubscriber",
    "is_multicast",
    "parse_endpoint",
]

DEFAULT_SIM_BROADCAST = "127.255.255.255:14650"
"""Broadcast endpoint for simulator runs on one host (loopback only)."""
DEFAULT_MULTICAST_INTERFACE = "127.0.0.1"
DEFAULT_QUEUE_SIZE = 256


class TransportClosed(RuntimeError):
    """``recv()`` on a closed subscriber (or one closed while waiting)."""


class Datagram(NamedTuple):
    """One received datagram."""

    data: bytes
    source: tuple[str, int]
    """Sender address; ``("memory", publisher_index)`` on a :class:`MemoryBus`."""
    recv_time_s: float
    """``loop.time()`` at reception (virtual on the virtual-time loop)."""


class Publisher(Protocol):
    """What node code needs from a publisher (:class:`UdpPublisher`, :class:`MemoryPublisher`)."""

    @property
    def send_errors(self) -> int: ...

    def publish(self, data: bytes) -> None: ...

    def close(self) -> None: ...


class Subscriber(Protocol):
    """What node code needs from a subscriber (:class:`UdpSubscriber`, :class:`MemorySubscriber`)."""

    @property
    def queue_drops(self) -> int: ...

    async def recv(self) -> Datagram: ...

    def __aiter__(self) -> AsyncIterator[Datagram]: ...

    def close(self) -> None: ...


def parse_endpoint(spec: str) -> tuple[str, int]:
    """Parse ``"ADDR:PORT"`` (IPv4 literal, port 1..65535); ``ValueError`` with a clear message otherwise."""
    if not isinstance(spec, str):
        raise ValueError(f"endpoint must be a string 'ADDR:PORT', got {type(spec).__name__}")
    text = spec.strip()
    addr, sep, port_text = text.rpartition(":")
    if not sep or not addr or not port_text:
        raise ValueError(f"bad endpoint {spec!r}: expected 'ADDR:PORT', e.g. {DEFAULT_SIM_BROADCAST!r}")
    try:
        address = ipaddress.IPv4Address(addr)
    except ValueError:
        raise ValueError(f"bad endpoint {spec!r}: {addr!r} is not an IPv4 address") from None
    if not port_text.isdigit():
        raise ValueError(f"bad endpoint {spec!r}: port {port_text!r} is not a number")
    port = int(port_text)
    if not 1 <= port <= 65535:
        raise ValueError(f"bad endpoint {spec!r}: port {port} out of range 1..65535")
    return str(address), port


def is_multicast(address: str) -> bool:
    """True for 224.0.0.0/4."""
    return ipaddress.IPv4Address(address).is_multicast


def _looks_like_broadcast(address: str) -> bool:
    return address.endswith(".255")


class _ReceiveQueue:
    """Bounded FIFO of datagrams with a single-waiter wake-up; drops the oldest on overflow."""

    def __init__(self, maxsize: int) -> None:
        if maxsize < 1:
            raise ValueError(f"queue size must be ≥ 1, got {maxsize}")
        self._items: deque[Datagram] = deque()
        self._maxsize = maxsize
        self._waiters: deque[asyncio.Future[None]] = deque()
        self.closed = False
        self.queue_drops = 0
        self.received = 0

    def put(self, datagram: Datagram) -> None:
        if self.closed:
            return
        self.received += 1
        if len(self._items) >= self._maxsize:
            self._items.popleft()
            self.queue_drops += 1
        self._items.append(datagram)
        while self._waiters:
            waiter = self._waiters.popleft()
            if not waiter.done():
                waiter.set_result(None)
                break

    async def get(self) -> Datagram:
        while not self._items:
            if self.closed:
                raise TransportClosed("subscriber is closed")
            waiter: asyncio.Future[None] = asyncio.get_running_loop().create_future()
            self._waiters.append(waiter)
            try:
                await waiter
            except asyncio.CancelledError:
                with contextlib.suppress(ValueError):
                    self._waiters.remove(waiter)
                # Pass a wake-up we may have consumed on to the next waiter.
                if self._items and self._waiters:
                    self._wake_one()
                raise
        if self.closed:
            raise TransportClosed("subscriber is closed")
        return self._items.popleft()

    def _wake_one(self) -> None:
        while self._waiters:
            waiter = self._waiters.popleft()
            if not waiter.done():
                waiter.set_result(None)
                return

    def close(self) -> None:
        self.closed = True
        self._items.clear()
        while self._waiters:
            waiter = self._waiters.popleft()
            if not waiter.done():
                waiter.set_result(None)

    def __len__(self) -> int:
        return len(self._items)


class _SubscriberBase:
    def __init__(self, queue_size: int) -> None:
        self._queue = _ReceiveQueue(queue_size)

    @property
    def queue_drops(self) -> int:
        """Datagrams dropped because the queue was full (oldest first)."""
        return self._queue.queue_drops

    @property
    def received(self) -> int:
        """Datagrams that reached this subscriber (including those later dropped from the queue)."""
        return self._queue.received

    @property
    def pending(self) -> int:
        """Datagrams waiting in the queue."""
        return len(self._queue)

    @property
    def closed(self) -> bool:
        return self._queue.closed

    async def recv(self) -> Datagram:
        """The next datagram (oldest first); raises :class:`TransportClosed` once closed."""
        self._before_recv()
        return await self._queue.get()

    def _before_recv(self) -> None:
        pass

    def __aiter__(self) -> AsyncIterator[Datagram]:
        return self._iterate()

    async def _iterate(self) -> AsyncIterator[Datagram]:
        while True:
            try:
                datagram = await self.recv()
            except TransportClosed:
                return
            yield datagram


# ------------------------------------------------------------------------------------------------- UDP


class UdpPublisher:
    """Send datagrams to a broadcast, multicast or unicast UDP endpoint.

    ``multicast_interface``: the local IPv4 address whose interface multicast leaves by (default loopback).
    """

    def __init__(self, spec: str, *, multicast_interface: str = DEFAULT_MULTICAST_INTERFACE) -> None:
        self.address, self.port = parse_endpoint(spec)
        self.multicast = is_multicast(self.address)
        self.send_errors = 0
        self.sent = 0
        self.last_error: OSError | None = None
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.setblocking(False)
            if self.multicast:
                sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 1)
                sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
                sock.setsockopt(
                    socket.IPPROTO_IP,
                    socket.IP_MULTICAST_IF,
                    socket.inet_aton(parse_endpoint(f"{multicast_interface}:1")[0]),
                )
            else:
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_BROADCAST, 1)
        except BaseException:
            sock.close()
            raise
        self._sock: socket.socket | None = sock

    def publish(self, data: bytes) -> None:
        """Send one datagram; a transient ``OSError`` is counted in ``send_errors``, not raised."""
        if self._sock is None:
            raise TransportClosed("publisher is closed")
        try:
            self._sock.sendto(data, (self.address, self.port))
        except OSError as exc:  # includes BlockingIOError (send buffer full), ENETUNREACH, EPERM...
            self.send_errors += 1
            self.last_error = exc
        else:
            self.sent += 1

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def __enter__(self) -> UdpPublisher:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"UdpPublisher({self.address}:{self.port})"


class UdpSubscriber(_SubscriberBase):
    """Receive datagrams sent to a UDP port (see the module docstring for what is bound and joined).

    The socket is bound in the constructor (so it buffers from then on); it is attached to the running
    event loop then, or at the first ``recv()`` if constructed outside a loop.
    ``bind_address`` overrides the address chosen from ``spec``.
    """

    def __init__(
        self,
        spec: str,
        *,
        queue_size: int = DEFAULT_QUEUE_SIZE,
        multicast_interface: str = DEFAULT_MULTICAST_INTERFACE,
        bind_address: str | None = None,
        recv_buffer_bytes: int | None = 1 << 20,
    ) -> None:
        super().__init__(queue_size)
        self.address, self.port = parse_endpoint(spec)
        self.multicast = is_multicast(self.address)
        if bind_address is None:
            if self.multicast:
                bind_address = self.address
            elif _looks_like_broadcast(self.address):
                bind_address = "0.0.0.0"
            else:
                bind_address = self.address
        self.bind_address = parse_endpoint(f"{bind_address}:1")[0]
        self.recv_errors = 0
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.setblocking(False)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            if hasattr(socket, "SO_REUSEPORT"):
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
            if recv_buffer_bytes:
                with contextlib.suppress(OSError):
                    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, recv_buffer_bytes)
            sock.bind((self.bind_address, self.port))
            if self.multicast:
                interface = parse_endpoint(f"{multicast_interface}:1")[0]
                membership = struct.pack("4s4s", socket.inet_aton(self.address), socket.inet_aton(interface))
                sock.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, membership)
        except BaseException:
            sock.close()
            raise
        self._sock: socket.socket | None = sock
        self._loop: asyncio.AbstractEventLoop | None = None
        with contextlib.suppress(RuntimeError):
            self._attach(asyncio.get_running_loop())

    @property
    def local_address(self) -> tuple[str, int]:
        """The bound (address, port)."""
        if self._sock is None:
            raise TransportClosed("subscriber is closed")
        host, port = self._sock.getsockname()
        return str(host), int(port)

    def _attach(self, loop: asyncio.AbstractEventLoop) -> None:
        if self._loop is None and self._sock is not None:
            self._loop = loop
            loop.add_reader(self._sock.fileno(), self._on_readable)

    def _before_recv(self) -> None:
        if self._sock is not None:
            self._attach(asyncio.get_running_loop())

    def _on_readable(self) -> None:
        sock, loop = self._sock, self._loop
        if sock is None or loop is None:
            return
        for _ in range(1024):  # bounded: yield to the loop even under a flood
            try:
                data, source = sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # e.g. ICMP errors reported on the socket; keep listening
                self.recv_errors += 1
                return
            self._queue.put(Datagram(data, (str(source[0]), int(source[1])), loop.time()))

    def close(self) -> None:
        """Stop receiving, release the socket and end any iteration (idempotent)."""
        if self._sock is not None:
            if self._loop is not None and not self._loop.is_closed():
                self._loop.remove_reader(self._sock.fileno())
            self._sock.close()
            self._sock = None
        self._queue.close()

    def __enter__(self) -> UdpSubscriber:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"UdpSubscriber({self.address}:{self.port}, bound {self.bind_address})"


# ---------------------------------------------------------------------------------------------- memory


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
