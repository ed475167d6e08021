"""UDP broadcast and multicast: :class:`UdpPublisher` and :class:`UdpSubscriber` (the socket options of
each address kind are in ``docs/design/transport.md``)."""

from __future__ import annotations

import asyncio
import contextlib
import socket
import struct
import sys
import time

from swarm_follow.closing import Closing
from swarm_follow.transport.base import (
    DEFAULT_MULTICAST_INTERFACE,
    DEFAULT_QUEUE_SIZE,
    Datagram,
    TransportClosed,
    _looks_like_broadcast,
    _SubscriberBase,
    is_multicast,
    parse_endpoint,
)

_SO_TIMESTAMPNS = 35 if sys.platform.startswith("linux") else None
"""Linux's SO_TIMESTAMPNS (asm-generic/socket.h; the socket module does not export it): each datagram read
with ``recvmsg`` carries the kernel's arrival time as a ``struct timespec`` (CLOCK_REALTIME)."""
_TIMESPEC = struct.Struct("@ll")
_POLL_MAX_DATAGRAMS = 4096
"""A bound on the datagrams one :meth:`UdpSubscriber.poll` reads; the rest wait in the socket's buffer."""


class UdpPublisher(Closing):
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

    def __repr__(self) -> str:
        return f"UdpPublisher({self.address}:{self.port})"


class UdpSubscriber(_SubscriberBase, Closing):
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
            kernel_stamps = False
            if _SO_TIMESTAMPNS is not None:  # from the start: the kernel turns its stamping on with a delay
                with contextlib.suppress(OSError):
                    sock.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
                    kernel_stamps = True
            if self.multicast:
                interface = parse_endpoint(f"{multicast_interface}:1")[0]
                membership = struct.pack("4s4s", socket.inet_aton(self.address), socket.inet_aton(interface))
                sock.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, membership)
        except BaseException:
            sock.close()
            raise
        self._sock: socket.socket | None = sock
        self._loop: asyncio.AbstractEventLoop | None = None
        self._polled = False
        self._kernel_stamps = kernel_stamps
        self._last_poll_s = float("-inf")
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
        if self._polled:
            raise RuntimeError("this subscriber is read by poll(), not recv()")
        if self._sock is not None:
            self._attach(asyncio.get_running_loop())

    def _before_poll(self) -> None:
        sock = self._sock
        if sock is None:
            return
        if not self._polled:
            self._polled = True
            if self._loop is not None and not self._loop.is_closed():
                self._loop.remove_reader(sock.fileno())
        now_s = asyncio.get_running_loop().time()
        realtime_to_loop_s = now_s - time.time()
        earliest_s = self._last_poll_s
        self._last_poll_s = now_s
        ancillary_bytes = socket.CMSG_SPACE(_TIMESPEC.size) if self._kernel_stamps else 0
        for _ in range(_POLL_MAX_DATAGRAMS):
            try:
                data, ancillary, _flags, source = sock.recvmsg(65535, ancillary_bytes)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # e.g. ICMP errors reported on the socket; keep listening
                self.recv_errors += 1
                return
            recv_time_s = now_s
            for level, kind, payload in ancillary:
                if level == socket.SOL_SOCKET and kind == _SO_TIMESTAMPNS and len(payload) >= _TIMESPEC.size:
                    seconds, nanoseconds = _TIMESPEC.unpack_from(payload)
                    # Between the last poll and this one: a jump of the wall clock moves no stamp further.
                    recv_time_s = min(
                        now_s, max(earliest_s, seconds + nanoseconds * 1e-9 + realtime_to_loop_s)
                    )
            self._queue.put(Datagram(data, (str(source[0]), int(source[1])), recv_time_s))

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

    def __repr__(self) -> str:
        return f"UdpSubscriber({self.address}:{self.port}, bound {self.bind_address})"
