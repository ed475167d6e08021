"""A pymavlink codec with a fast path for the messages a swarm link carries most.

:class:`FastMAVLink` is pymavlink's ``MAVLink`` codec (``pymavlink.dialects.v20.ardupilotmega``) whose
``send`` and ``decode`` take a shorter path for *flat* messages (no array or string field: HEARTBEAT,
GLOBAL_POSITION_INT, ATTITUDE, SYS_STATUS, SET_POSITION_TARGET_GLOBAL_INT, COMMAND_LONG, ...) on unsigned
MAVLink 2. The bytes on the wire and the message objects are the same as pymavlink's: same header, same
trailing-zero truncation, same CRC (with the message's CRC extra), same attributes on the decoded message,
``_header``, ``_msgbuf``, ``_payload`` and ``_crc`` included (``tests/test_mavlink_codec.py`` compares both
paths on every flat message of the dialect). What the fast path saves is pymavlink's generic work per
message: the field loops, the throw-away header object of the constructor, the CRC object.

Everything else goes through pymavlink unchanged: MAVLink 1, signing (``signing.secret_key`` or
``sign_outgoing`` set), messages with arrays or strings, unknown ids, and any frame the fast path finds
wrong (bad length, bad CRC), whose error is then pymavlink's own. ``MAV_IGNORE_CRC`` in the environment
turns the fast path off, as pymavlink then accepts what the fast path would refuse.
"""

from __future__ import annotations

import operator
import struct
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

__all__ = ["FastMAVLink", "flat_message_ids"]

_HEADER_V2 = struct.Struct("<BBBBBBBHB")
_MAGIC_V2 = mavlink.PROTOCOL_MARKER_V2
_FAST_OK = (
    not mavlink.MAVLINK_IGNORE_CRC
    and mavlink.mcrf4xx is not None
    and float(mavlink.WIRE_PROTOCOL_VERSION) == 2.0
)
_crc16 = mavlink.mcrf4xx
_new = object.__new__
_Header = mavlink.MAVLink_header


class _Flat:
    """What the fast path needs to know about one flat message type."""

    __slots__ = (
        "cls",
        "crc_extra",
        "msg_id",
        "names",
        "size",
        "template",
        "to_fields",
        "unpacker",
        "wire_values",
    )

    def __init__(self, cls: Any) -> None:
        self.cls = cls
        self.msg_id: int = cls.id
        self.crc_extra = bytes([cls.crc_extra])
        self.unpacker: struct.Struct = cls.unpacker
        self.size: int = cls.unpacker.size
        wire = list(cls.ordered_fieldnames)
        # the field values in wire order, as the generated pack() passes them
        getter = operator.attrgetter(*wire)
        self.wire_values: Callable[[Any], tuple[Any, ...]] = (
            getter if len(wire) > 1 else (lambda msg, _g=getter: (_g(msg),))  # type: ignore[misc]
        )
        # the unpacked wire-order tuple in constructor (fieldnames) order, as pymavlink's decode reorders it
        orders = list(cls.orders)
        self.to_fields: Callable[[tuple[Any, ...]], tuple[Any, ...]] | None = (
            None
            if orders == list(range(len(orders)))
            else (operator.itemgetter(*orders) if len(orders) > 1 else (lambda t: (t[orders[0]],)))
        )
        self.names: tuple[str, ...] = tuple(cls.fieldnames)
        # the attributes the constructor sets besides the fields (type name, field names, instance info)
        sample = cls(*self.unpacker.unpack(bytes(self.size)))
        self.template = {k: v for k, v in vars(sample).items() if k not in self.names}


def _is_flat(cls: Any) -> bool:
    return (
        all(n == 1 for n in cls.lengths)
        and not any(cls.array_lengths)
        and not any(t.startswith("char") for t in cls.fieldtypes)
        and len(cls.fieldnames) == len(cls.ordered_fieldnames)
    )


_FLAT: dict[int, _Flat] = {}
_NOT_FLAT: set[int] = set()


def _flat(msg_id: int) -> _Flat | None:
    """The fast-path description of ``msg_id``, None when it has none (built on first use)."""
    flat = _FLAT.get(msg_id)
    if flat is not None or msg_id in _NOT_FLAT:
        return flat
    cls = mavlink.mavlink_map.get(msg_id)
    if cls is None or not _is_flat(cls):
        _NOT_FLAT.add(msg_id)
        return None
    flat = _FLAT[msg_id] = _Flat(cls)
    return flat


def flat_message_ids() -> list[int]:
    """Every message id of the dialect that takes the fast path."""
    return sorted(msg_id for msg_id in mavlink.mavlink_map if _flat(msg_id) is not None)


class FastMAVLink(mavlink.MAVLink):
    """pymavlink's codec with a fast path for flat messages on unsigned MAVLink 2 (module docstring)."""

    def send(self, mavmsg: Any, force_mavlink1: bool = False) -> None:
        flat = (
            _flat(getattr(mavmsg, "id", -1))
            if _FAST_OK and not force_mavlink1 and not self.signing.sign_outgoing
            else None
        )
        if flat is None or type(mavmsg) is not flat.cls:
            super().send(mavmsg, force_mavlink1=force_mavlink1)
            return
        payload = flat.unpacker.pack(*flat.wire_values(mavmsg))
        payload = payload.rstrip(b"\x00") or payload[:1]  # MAVLink 2 truncation, one byte kept
        msg_id = flat.msg_id
        mlen = len(payload)
        seq: int = self.seq  # type: ignore[has-type]  # pymavlink sets it untyped in __init__
        src, comp = self.srcSystem, self.srcComponent
        frame = (
            _HEADER_V2.pack(_MAGIC_V2, mlen, 0, 0, seq, src, comp, msg_id & 0xFFFF, msg_id >> 16) + payload
        )
        crc = _crc16(flat.crc_extra, _crc16(frame[1:], 0xFFFF))
        buf = frame + crc.to_bytes(2, "little")
        mavmsg._payload = payload
        mavmsg._header = _Header(msg_id, 0, 0, mlen, seq, src, comp)
        mavmsg._msgbuf = bytearray(buf)
        mavmsg._crc = crc
        self.file.write(buf)
        self.seq = (seq + 1) % 256
        self.total_packets_sent += 1
        self.total_bytes_sent += len(buf)
        if self.send_callback is not None and self.send_callback_args is not None and self.send_callback_kwargs is not None:  # fmt: skip
            self.send_callback(mavmsg, *self.send_callback_args, **self.send_callback_kwargs)

    def decode(self, msgbuf: bytearray) -> Any:
        if not _FAST_OK or len(msgbuf) < 12 or msgbuf[0] != _MAGIC_V2 or msgbuf[2] != 0:
            return super().decode(msgbuf)
        if self.signing.secret_key is not None:
            return super().decode(msgbuf)
        msg_id = msgbuf[7] | msgbuf[8] << 8 | msgbuf[9] << 16
        flat = _flat(msg_id)
        mlen = msgbuf[1]
        if flat is None or len(msgbuf) != mlen + 12:
            return super().decode(msgbuf)
        body = bytes(msgbuf[1:-2])
        crc = msgbuf[-2] | msgbuf[-1] << 8
        if _crc16(flat.crc_extra, _crc16(body, 0xFFFF)) != crc:
            return super().decode(msgbuf)  # pymavlink raises its own CRC error
        payload = body[9:]
        size = flat.size
        if mlen < size:
            payload += bytes(size - mlen)
        elif mlen > size:
            payload = payload[:size]
        values = flat.unpacker.unpack(payload)
        if flat.to_fields is not None:
            values = flat.to_fields(values)
        msg = _new(flat.cls)
        attrs = msg.__dict__
        attrs.update(flat.template)
        attrs.update(zip(flat.names, values, strict=True))
        attrs["_signed"] = False
        attrs["_msgbuf"] = msgbuf
        attrs["_payload"] = msgbuf[6:-2]  # sic: pymavlink's decode takes the payload from byte 6
        attrs["_crc"] = crc
        attrs["_header"] = _Header(msg_id, 0, msgbuf[3], mlen, msgbuf[4], msgbuf[5], msgbuf[6])
        return msg
