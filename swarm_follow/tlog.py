"""MAVLink telemetry logs (``.tlog``): what MAVProxy, MAVExplorer, mavlogdump and UAV Log Viewer read.

Format
------
A ``.tlog`` is a plain concatenation of records, no header::

    record = timestamp (8 bytes, unsigned big-endian, µs since the UNIX epoch) + one raw MAVLink packet

The packet is the bytes exactly as they went over the wire (MAVLink 1 or 2, signature included), so a
reader re-parses it with its own codec. pymavlink's ``mavutil.mavlink_connection("x.tlog")`` reads the
timestamp into each message's ``_timestamp`` (seconds).

Timestamps
----------
:func:`attach` stamps packets on the event loop's clock mapped to UNIX time: at attach time it records the
wall clock ``W0`` and the loop clock ``L0``; a packet handled at loop time ``L`` gets ``W0 + (L − L0)``.
The stamps are therefore monotonic (the loop clock is), look like real dates to log viewers, and in a
virtual-time run (:mod:`swarm_follow.vtime`) they advance with simulated time, so the log's time axis is
the flight's.

Robustness
----------
A telemetry log must never take a flying node down: :class:`TlogWriter` catches every ``OSError`` (cannot
open, disk full, closed file), logs it once, counts the dropped packets and goes quiet; bad arguments to
:meth:`TlogWriter.write` (not bytes, a negative or huge timestamp) are dropped the same way. Output is
buffered and flushed at least every ``flush_interval_s`` of wall time and on :meth:`TlogWriter.close`.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import struct
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

from swarm_follow.closing import Closing
from swarm_follow.mavlink.link import MavlinkLink

log = logging.getLogger(__name__)

_STAMP = struct.Struct(">Q")
MAX_TIME_US = 2**64 - 1


class TlogWriter(Closing):
    """Append ``(time_us, packet)`` records to a ``.tlog`` file (see the module docstring).

    ``TlogWriter(path)`` creates or truncates ``path`` (its folder must exist). It never raises ``OSError``
    into the caller: on a disk error it logs once, closes and drops everything after (:attr:`failed`).
    """

    def __init__(self, path: str | Path, *, flush_interval_s: float = 1.0) -> None:
        self.path = Path(path)
        self.flush_interval_s = flush_interval_s
        self.packets_written = 0
        """Records written so far."""
        self.packets_dropped = 0
        """Records not written (bad arguments, disk errors, written after close)."""
        self.failed = False
        """True after a disk error (the writer has gone quiet)."""
        self._detach: list[Callable[[], None]] = []
        self._last_flush_s = time.monotonic()
        self._file: IO[bytes] | None = None
        try:
            self._file = open(self.path, "wb")  # noqa: SIM115 - closed by close()
        except OSError as exc:
            self._fail("cannot open", exc)

    def _fail(self, what: str, exc: BaseException) -> None:
        if not self.failed:
            log.error("tlog %s: %s: %s (telemetry logging stops)", self.path, what, exc)
        self.failed = True
        f, self._file = self._file, None
        if f is not None:
            with contextlib.suppress(OSError):
                f.close()

    @property
    def closed(self) -> bool:
        """True once closed or failed."""
        return self._file is None

    def write(self, raw_packet_bytes: bytes | bytearray | memoryview, time_us: int) -> None:
        """Append one record; bad arguments and disk errors drop the record (never raise)."""
        if self._file is None:
            self.packets_dropped += 1
            return
        try:
            stamp = _STAMP.pack(int(time_us))
            packet = bytes(raw_packet_bytes)
        except (struct.error, TypeError, ValueError, OverflowError):
            self.packets_dropped += 1
            return
        if not packet:
            self.packets_dropped += 1
            return
        try:
            self._file.write(stamp + packet)
            self.packets_written += 1
            now_s = time.monotonic()
            if now_s - self._last_flush_s >= self.flush_interval_s:
                self._file.flush()
                self._last_flush_s = now_s
        except (OSError, ValueError) as exc:  # ValueError: I/O on a closed file
            self.packets_dropped += 1
            self._fail("cannot write", exc)

    def flush(self) -> None:
        """Push buffered records to the file (never raises)."""
        if self._file is not None:
            try:
                self._file.flush()
            except (OSError, ValueError) as exc:
                self._fail("cannot flush", exc)

    def close(self) -> None:
        """Detach from any link, flush and close (idempotent, never raises)."""
        for detach in self._detach:
            detach()
        self._detach.clear()
        f, self._file = self._file, None
        if f is not None:
            try:
                f.close()
            except OSError as exc:
                self.failed = True
                log.error("tlog %s: cannot close: %s", self.path, exc)


def _unix_clock() -> Callable[[], int]:
    """µs UNIX time that advances with the running loop's clock (or the monotonic clock outside a loop)."""
    try:
        loop: asyncio.AbstractEventLoop | None = asyncio.get_running_loop()
    except RuntimeError:
        loop = None
    now: Callable[[], float] = loop.time if loop is not None else time.monotonic
    wall0_s, clock0_s = time.time(), now()

    def time_us() -> int:
        return round((wall0_s + (now() - clock0_s)) * 1e6)

    return time_us


def attach(
    link: MavlinkLink,
    path: str | Path,
    *,
    include_sent: bool = True,
    clock_us: Callable[[], int] | None = None,
) -> TlogWriter:
    """Log every packet ``link`` receives (all systems, as :meth:`MavlinkLink.on_any` sees them) to ``path``.

    With ``include_sent`` the packets the link sends are logged too (as a ground station's tlog holds both
    directions), through the codec's send callback. ``clock_us`` overrides the stamp source (µs UNIX
    time); by default the running loop's clock mapped to UNIX time (module docstring). Call it from the
    loop that runs the link. :meth:`TlogWriter.close` detaches the writer again.
    """
    writer = TlogWriter(path)
    stamp = clock_us if clock_us is not None else _unix_clock()

    def on_message(msg: Any) -> None:
        buf = msg.get_msgbuf()
        if buf:
            writer.write(buf, stamp())

    writer._detach.append(link.on_any(on_message))
    if include_sent:
        codec = getattr(link, "_mav", None)  # pymavlink's MAVLink object: the one place packets are encoded
        if codec is not None and hasattr(codec, "set_send_callback"):
            codec.set_send_callback(on_message)

            def detach_sent() -> None:
                codec.send_callback = None

            writer._detach.append(detach_sent)
        else:
            log.warning("tlog %s: this link exposes no send hook; logging received packets only", path)
    return writer


def read_tlog(path: str | Path) -> list[tuple[int, bytes]]:
    """Split a ``.tlog`` into ``(time_us, packet bytes)`` records with this module's own framing.

    A reader independent of pymavlink (for tests and tools): packet length comes from the MAVLink header
    (v2: ``12 + len`` plus 13 signature bytes when flagged; v1: ``8 + len``). Raises ValueError naming
    the offset of the first record that does not start with a MAVLink magic byte or is cut short.
    """
    data = Path(path).read_bytes()
    records: list[tuple[int, bytes]] = []
    i = 0
    while i < len(data):
        if i + 9 > len(data):
            raise ValueError(f"{path}: truncated record at byte {i}")
        (time_us,) = _STAMP.unpack_from(data, i)
        magic = data[i + 8]
        if magic == 0xFD:
            if i + 11 > len(data):
                raise ValueError(f"{path}: truncated record at byte {i}")
            length = 12 + data[i + 9] + (13 if data[i + 10] & 0x01 else 0)
        elif magic == 0xFE:
            length = 8 + data[i + 9]
        else:
            raise ValueError(f"{path}: byte {i + 8} is not a MAVLink magic (0x{magic:02x})")
        end = i + 8 + length
        if end > len(data):
            raise ValueError(f"{path}: truncated record at byte {i}")
        records.append((time_us, data[i + 8 : end]))
        i = end
    return records
