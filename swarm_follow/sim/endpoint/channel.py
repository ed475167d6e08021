"""One MAVLink channel of the simulated copter (as each SITL serial port is one): its codec, addressing,
sending and acknowledgements, and the replies that need no state of their own (TIMESYNC, MAVLink FTP's
refusal)."""

from __future__ import annotations

import logging
import math
import struct
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from swarm_follow.mavlink.codec import FastMAVLink
from swarm_follow.mavlink.connection import BufferedStreamFile, ByteStream
from swarm_follow.sim.copter import SimCopter
from swarm_follow.sim.state import STATUSTEXT_CHUNK_BYTES

log = logging.getLogger(__name__)

M = mavlink2
_FTP_TERMINATE_SESSION = 1
_FTP_RESET_SESSIONS = 2
_FTP_OPEN_OPCODES = frozenset({4, 6, 11})  # OpenFileRO, CreateFile, OpenFileWO
_FTP_ACK = 128
_FTP_NAK = 129
_FTP_ERR_UNKNOWN_COMMAND = 7
_FTP_ERR_FILE_NOT_FOUND = 10


class Channel:
    """The state of one client connection and what every part of the endpoint uses to answer on it."""

    def __init__(self, copter: SimCopter, stream: ByteStream) -> None:
        self.copter = copter
        self.stream = stream
        self._out = BufferedStreamFile(stream)
        self.mav = FastMAVLink(self._out, srcSystem=copter.sysid, srcComponent=1)
        self.mav.robust_parsing = True
        self._intervals_s: dict[str, float] = {}  # message name → interval (s); absent/0 = off
        self._next_due_s: dict[str, float] = {}
        # earliest due time over all streams, a cache that tick() refreshes; -inf forces a scan
        self._next_stream_due_s = -math.inf
        self._next_heartbeat_s = copter.time_s
        self.closed = False
        self._send_builders: dict[str, Callable[[], Any]] = {}

    def flush(self) -> None:
        """Write what was sent since the last flush to the client as one chunk (each physics step's tick and
        each batch of received bytes ends with one)."""
        if not self.stream.closed:
            self._out.flush()

    def send(self, msg: Any) -> None:
        """Encode ``msg`` for the client; it goes out at the next :meth:`flush`."""
        if self.closed or self.stream.closed:
            return
        self.mav.srcSystem = self.copter.sysid
        try:
            self.mav.send(msg)
        except Exception:
            log.exception("error sending %s", msg.get_type())

    def send_text(self, severity: int, text: str, text_id: int = 0) -> None:
        """A STATUSTEXT as ``GCS::send_textv`` sends it: one message, or (``text_id`` > 0, the text longer
        than 50 bytes) chunks of 50 with that id and chunk_seq 0, 1, ...; the last one shorter, empty if
        the text fills its chunks exactly, so a receiver knows it has the whole text."""
        data = text.encode()
        if not text_id:
            self.send(M.MAVLink_statustext_message(severity, data[:STATUSTEXT_CHUNK_BYTES], 0, 0))
            return
        for seq in range(len(data) // STATUSTEXT_CHUNK_BYTES + 1):
            chunk = data[seq * STATUSTEXT_CHUNK_BYTES : (seq + 1) * STATUSTEXT_CHUNK_BYTES]
            self.send(M.MAVLink_statustext_message(severity, chunk, text_id, seq))

    def _for_us(self, msg: Any, component: bool = True) -> bool:
        ts = getattr(msg, "target_system", 0)
        if ts not in (0, self.copter.sysid):
            return False
        if component:
            tc = getattr(msg, "target_component", 0)
            if tc not in (0, 1):
                return False
        return True

    def _ack(self, command: int, result: int, msg: Any) -> None:
        self.send(
            M.MAVLink_command_ack_message(
                command, result, 0, 0, getattr(msg, "get_srcSystem", lambda: 0)(), msg.get_srcComponent()
            )
        )

    def _on_timesync(self, msg: Any) -> None:
        if msg.tc1 == 0:
            now_ns = int(self.copter.time_s * 1e9)
            self.send(M.MAVLink_timesync_message(now_ns, msg.ts1))

    def _on_file_transfer_protocol(self, msg: Any) -> None:
        """MAVLink FTP is not implemented: answer like a server without the file (session resets are
        acknowledged, opens fail with FileNotFound, anything else is an UnknownCommand), so a client such as
        MAVProxy falls back to PARAM_REQUEST_LIST at once instead of timing out."""
        if msg.target_system not in (0, self.copter.sysid) or msg.target_component not in (0, 1):
            return
        payload = bytes(msg.payload)
        if len(payload) < 12:
            return
        seq, session, opcode = struct.unpack_from("<HBB", payload)
        if opcode in (_FTP_TERMINATE_SESSION, _FTP_RESET_SESSIONS):
            reply_opcode, data = _FTP_ACK, b""
        else:
            error = _FTP_ERR_FILE_NOT_FOUND if opcode in _FTP_OPEN_OPCODES else _FTP_ERR_UNKNOWN_COMMAND
            reply_opcode, data = _FTP_NAK, bytes([error])
        header = struct.pack(
            "<HBBBBBBI", (seq + 1) % 65536, session, reply_opcode, len(data), opcode, 0, 0, 0
        )
        body = (header + data).ljust(251, b"\0")
        self.send(
            M.MAVLink_file_transfer_protocol_message(
                0, msg.get_srcSystem(), msg.get_srcComponent(), list(body)
            )
        )
