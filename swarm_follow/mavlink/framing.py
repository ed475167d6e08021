"""MAVLink framing: cutting whole frames out of a byte stream so that a bad frame costs only one byte."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from swarm_follow.mavlink.errors import MAVLinkMessage

__all__ = ["FrameDecoder"]


class FrameDecoder:
    """Received bytes in, decoded messages out, with the link's codec (``codec.decode``)."""

    def __init__(self, codec: Any) -> None:
        self._codec = codec
        self._rx = bytearray()
        self.bad_packets = 0
        """Malformed, CRC-bad or unknown-id chunks skipped."""

    def feed(self, data: bytes) -> Iterator[MAVLinkMessage]:
        """Add received bytes; yields every message now complete."""
        self._rx += data
        return self._decode_frames()

    def _decode_frames(self) -> Iterator[MAVLinkMessage]:
        """Cut complete frames out of the receive buffer and decode them with the codec.

        Framing (MAVLink 2: magic 0xFD, 10-byte header, payload, CRC, optional 13-byte signature;
        MAVLink 1: magic 0xFE, 6-byte header) is done here so that a bad frame costs only its first byte:
        after a CRC failure, an unknown id or impossible flags the scan resumes one byte after the bad
        magic. (pymavlink's own ``parse_buffer`` discards the bytes it has consumed, which loses the good
        packets that follow a truncated one.) Bytes that cannot start a frame are counted once per run.
        """
        buf = self._rx
        while buf:
            if buf[0] == 0xFD or buf[0] == 0xFE:  # the usual case: the buffer starts at a frame
                start = 0
            else:
                starts = [i for i in (buf.find(0xFD), buf.find(0xFE)) if i >= 0]
                start = min(starts) if starts else -1
            if start < 0:
                self.bad_packets += 1
                buf.clear()
                return
            if start > 0:
                self.bad_packets += 1
                del buf[:start]
            if buf[0] == 0xFD:
                if len(buf) < 3:
                    return
                incompat = buf[2]
                if incompat & ~mavlink.MAVLINK_IFLAG_SIGNED:
                    self.bad_packets += 1
                    del buf[:1]
                    continue
                total = 12 + buf[1] + (mavlink.MAVLINK_SIGNATURE_BLOCK_LEN if incompat else 0)
            else:
                if len(buf) < 2:
                    return
                total = 8 + buf[1]
            if len(buf) < total:
                return
            frame = bytearray(buf[:total])
            try:
                msg = self._codec.decode(frame)
            except Exception:  # CRC mismatch, unknown message id, bad payload: resynchronise
                self.bad_packets += 1
                del buf[:1]
                continue
            del buf[:total]
            yield msg
