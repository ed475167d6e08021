"""Byte streams that carry MAVLink: the one abstraction every MAVLink peer in the project speaks.

A :class:`ByteStream` is a bidirectional, ordered-or-datagram byte channel:

* ``write(data)`` queues bytes for the peer (never blocks, never raises on a closed peer: data is dropped);
* ``await read()`` returns the next chunk of received bytes (at least one byte), or raises
  :class:`ConnectionClosed` once the stream is closed and drained;
* ``close()`` closes it (idempotent).

Both ends of every MAVLink conversation use it: the vehicle link (client side, ``swarm_follow.mavlink``),
the embedded simulator's endpoints (server side, ``swarm_follow.sim``), and the in-memory pipe that joins
the two in virtual-time runs (:func:`memory_pipe`). Nothing here parses MAVLink; it only moves bytes.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import os
from typing import Any, Protocol, cast


class ConnectionClosed(ConnectionError):
    """The byte stream was closed (by us or by the peer)."""


class ByteStream(Protocol):
    """A bidirectional byte channel (see module docstring)."""

    def write(self, data: bytes) -> None: ...

    async def read(self) -> bytes: ...

    def close(self) -> None: ...

    @property
    def closed(self) -> bool: ...


class StreamFile:
    """The file-like object pymavlink's ``MAVLink.send`` writes encoded packets to: each packet goes to a
    :class:`ByteStream`."""

    def __init__(self, stream: ByteStream) -> None:
        self.stream = stream

    def write(self, data: bytes) -> None:
        self.stream.write(bytes(data))


class BufferedStreamFile(StreamFile):
    """A :class:`StreamFile` that keeps the packets written to it until :meth:`flush`, which writes them to
    the stream in chunks of whole packets of at most :attr:`max_chunk_bytes` (as an autopilot's serial
    buffer goes out between two flushes): what one step of the embedded simulator sends reaches its client
    in one read, and a UDP datagram stays under an Ethernet MTU."""

    max_chunk_bytes = 1400

    def __init__(self, stream: ByteStream) -> None:
        super().__init__(stream)
        self._pending: list[bytes] = []
        self._pending_bytes = 0

    def write(self, data: bytes) -> None:
        if self._pending_bytes + len(data) > self.max_chunk_bytes:
            self.flush()
        self._pending.append(bytes(data))
        self._pending_bytes += len(data)

    def flush(self) -> None:
        """Write what is pending, if anything."""
        pending = self._pending
        if pending:
            data = pending[0] if len(pending) == 1 else b"".join(pending)
            pending.clear()
            self._pending_bytes = 0
            self.stream.write(data)


class _QueuedStream:
    """The receiving half the in-memory, UDP and serial streams share: received chunks are queued until
    read, and one reader waits on a future woken by each arrival and by ``close``."""

    _closed_message = "stream closed"
    """The :class:`ConnectionClosed` text of a read after the close."""

    def __init__(self) -> None:
        self._chunks: collections.deque[bytes] = collections.deque()
        self._waiter: asyncio.Future[None] | None = None
        self._closed = False

    @property
    def closed(self) -> bool:
        return self._closed

    def _wake(self) -> None:
        if self._waiter is not None and not self._waiter.done():
            self._waiter.set_result(None)

    async def read(self) -> bytes:
        while not self._chunks:
            if self._closed:
                raise ConnectionClosed(self._closed_message)
            self._waiter = asyncio.get_running_loop().create_future()
            try:
                await self._waiter
            finally:
                self._waiter = None
        return self._chunks.popleft()


class MemoryStream(_QueuedStream):
    """One end of an in-memory pipe. Delivery is immediate and ordered; no event-loop I/O is involved, so it
    runs unchanged on the virtual-time loop (:mod:`swarm_follow.vtime`)."""

    _closed_message = "memory stream closed"

    def __init__(self) -> None:
        super().__init__()
        self.peer: MemoryStream | None = None

    def _deliver(self, data: bytes) -> None:
        if self._closed:
            return
        self._chunks.append(data)
        self._wake()

    def write(self, data: bytes) -> None:
        if self._closed or self.peer is None or not data:
            return
        self.peer._deliver(bytes(data))

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._chunks.clear()
        self._wake()
        peer = self.peer
        if peer is not None and not peer._closed:
            peer._closed = True
            peer._wake()


def memory_pipe() -> tuple[MemoryStream, MemoryStream]:
    """Two connected in-memory ends: bytes written to one are read from the other."""
    a, b = MemoryStream(), MemoryStream()
    a.peer, b.peer = b, a
    return a, b


class StreamPairStream:
    """A :class:`ByteStream` over an asyncio ``StreamReader``/``StreamWriter`` pair (TCP, serial, ...)."""

    def __init__(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self._reader = reader
        self._writer = writer
        self._closed = False

    @property
    def closed(self) -> bool:
        return self._closed

    def write(self, data: bytes) -> None:
        if self._closed or self._writer.is_closing():
            return
        self._writer.write(data)

    async def read(self) -> bytes:
        if self._closed:
            raise ConnectionClosed("stream closed")
        try:
            data = await self._reader.read(65536)
        except (ConnectionError, OSError) as exc:
            self.close()
            raise ConnectionClosed(str(exc)) from exc
        if not data:
            self.close()
            raise ConnectionClosed("peer closed the connection")
        return data

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        with contextlib.suppress(ConnectionError, OSError, RuntimeError):
            self._writer.close()


class DatagramStream(_QueuedStream):
    """A :class:`ByteStream` over a UDP socket: one datagram per ``write``, one per ``read``.

    Two addressing modes, as pymavlink's ``udpin`` and ``udpout``:

    * *listen* (``remote_addr=None``): bound to a local address; replies go to the sender of the most
      recent datagram, and writes before anything was received are dropped;
    * *send-to* (``remote_addr`` given): every write goes to that address; datagrams from any sender are
      accepted (the vehicle answers from whatever port it likes).

    UDP has no end of stream: ``read`` only raises :class:`ConnectionClosed` after :meth:`close` (or an
    OS-level socket failure). ICMP "port unreachable" errors (nobody listening yet) are ignored.
    """

    _closed_message = "datagram stream closed"

    def __init__(self, remote_addr: tuple[str, int] | None = None) -> None:
        super().__init__()
        self._transport: asyncio.DatagramTransport | None = None
        self._fixed_remote = remote_addr
        self.remote_addr: tuple[str, int] | None = remote_addr
        """Where writes go: the fixed remote, or the last sender in listen mode (``None`` until then)."""
        self.max_queued_datagrams = 4096
        """Received datagrams kept while nobody reads; older ones are dropped beyond this."""

    @classmethod
    async def open(
        cls,
        *,
        local_addr: tuple[str, int] | None = None,
        remote_addr: tuple[str, int] | None = None,
    ) -> DatagramStream:
        """Bind a UDP socket (``local_addr``; an ephemeral port when ``None``) and return the stream."""
        loop = asyncio.get_running_loop()
        stream = cls(remote_addr)
        await loop.create_datagram_endpoint(
            lambda: _DatagramProtocol(stream),
            local_addr=local_addr if local_addr is not None else ("0.0.0.0", 0),
            allow_broadcast=remote_addr is not None,
        )
        return stream

    @property
    def local_addr(self) -> tuple[str, int]:
        """The bound (host, port) of the socket."""
        if self._transport is None:
            raise ConnectionClosed("datagram stream not open")
        host, port = self._transport.get_extra_info("sockname")[:2]
        return str(host), int(port)

    def _received(self, data: bytes, addr: tuple[str, int]) -> None:
        if self._closed or not data:
            return
        if self._fixed_remote is None:
            self.remote_addr = (addr[0], addr[1])
        if len(self._chunks) >= self.max_queued_datagrams:
            self._chunks.popleft()
        self._chunks.append(data)
        self._wake()

    def write(self, data: bytes) -> None:
        transport = self._transport
        if self._closed or transport is None or transport.is_closing() or not data:
            return
        if self.remote_addr is None:
            return
        with contextlib.suppress(OSError):
            transport.sendto(bytes(data), self.remote_addr)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._chunks.clear()
        if self._transport is not None:
            self._transport.close()
        self._wake()


class _DatagramProtocol(asyncio.DatagramProtocol):
    def __init__(self, stream: DatagramStream) -> None:
        self._stream = stream

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self._stream._transport = cast(asyncio.DatagramTransport, transport)

    def datagram_received(self, data: bytes, addr: tuple[str | Any, int]) -> None:
        self._stream._received(data, (str(addr[0]), int(addr[1])))

    def error_received(self, exc: Exception) -> None:
        # ICMP port unreachable and friends: the peer is not there (yet); UDP carries on.
        pass

    def connection_lost(self, exc: Exception | None) -> None:
        self._stream.close()


class SerialStream(_QueuedStream):
    """A :class:`ByteStream` over a serial device (pyserial), without blocking the event loop.

    pyserial opens POSIX devices with ``O_NONBLOCK``; reads are driven by ``loop.add_reader`` on the file
    descriptor and writes go straight to the descriptor, with the remainder queued behind
    ``loop.add_writer`` when the driver's buffer is full. A device that disappears (USB unplugged, pty
    hung up) closes the stream.
    """

    _closed_message = "serial stream closed"

    def __init__(self, port: Any) -> None:
        super().__init__()
        self._port = port
        self._fd: int = port.fileno()
        self._loop = asyncio.get_running_loop()
        self._out = bytearray()
        self._writer_registered = False
        self._loop.add_reader(self._fd, self._on_readable)

    @classmethod
    async def open(cls, device: str, baud: int) -> SerialStream:
        """Open ``device`` at ``baud`` (raw 8N1, no flow control). Raises ``OSError`` if it cannot."""
        import serial  # pyserial; imported here so the rest of the module needs no serial support

        try:
            port = serial.Serial(device, baudrate=baud, timeout=0, write_timeout=0, exclusive=True)
        except serial.SerialException as exc:
            raise OSError(f"cannot open serial device {device!r} at {baud} baud: {exc}") from exc
        return cls(port)

    def _on_readable(self) -> None:
        try:
            data = os.read(self._fd, 65536)
        except BlockingIOError:
            return
        except OSError:
            self.close()
            return
        if not data:
            self.close()
            return
        self._chunks.append(data)
        self._wake()

    def _flush(self) -> None:
        while self._out and not self._closed:
            try:
                n = os.write(self._fd, self._out)
            except BlockingIOError:
                break
            except OSError:
                self.close()
                return
            del self._out[:n]
        want_writer = bool(self._out) and not self._closed
        if want_writer and not self._writer_registered:
            self._loop.add_writer(self._fd, self._flush)
            self._writer_registered = True
        elif not want_writer and self._writer_registered:
            self._loop.remove_writer(self._fd)
            self._writer_registered = False

    def write(self, data: bytes) -> None:
        if self._closed or not data:
            return
        self._out += data
        if not self._writer_registered:
            self._flush()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._loop.remove_reader(self._fd)
        if self._writer_registered:
            self._loop.remove_writer(self._fd)
            self._writer_registered = False
        with contextlib.suppress(OSError):
            self._port.close()
        self._wake()
