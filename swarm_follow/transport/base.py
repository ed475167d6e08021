"""What both transports share: the endpoint syntax (``ADDR:PORT``), the :class:`Publisher` and
:class:`Subscriber` API, the received :class:`Datagram`, and the bounded receive queue that drops the oldest
datagram when the consumer falls behind."""

from __future__ import annotations

import asyncio
import contextlib
import ipaddress
from collections import deque
from collections.abc import AsyncIterator
from typing import NamedTuple, Protocol

DEFAULT_SIM_BROADCAST = "127.255.255.255:14650"
"""Broadcast endpoint for simulator runs on one host (loopback only)."""
DEFAULT_MULTICAST_INTERFACE = "127.0.0.1"
DEFAULT_QUEUE_SIZE = 1024
"""Datagrams a subscriber holds for its reader: a node that reads once per 0.1 s tick hears 500 in that time
from a 50-follower swarm broadcasting at 10 Hz."""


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

    def poll(self) -> list[Datagram]: ...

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

    def take_all(self) -> list[Datagram]:
        """Every queued datagram, oldest first, leaving the queue empty."""
        items = list(self._items)
        self._items.clear()
        return items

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

    def poll(self) -> list[Datagram]:
        """Every datagram received since the last call, oldest first, without waiting: for a node that
        reads its packets once per control tick. Each keeps its arrival time (``recv_time_s``). From the
        first call on, a datagram's arrival no longer wakes the event loop (:class:`UdpSubscriber` reads its
        socket here, with the kernel's arrival stamps), so a subscriber is read either by :meth:`poll` or by
        :meth:`recv`, not both. Raises :class:`TransportClosed` once closed."""
        if self.closed:
            raise TransportClosed("subscriber is closed")
        self._before_poll()
        return self._queue.take_all()

    def _before_recv(self) -> None:
        pass

    def _before_poll(self) -> None:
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
