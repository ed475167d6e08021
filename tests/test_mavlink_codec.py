"""The fast codec (swarm_follow.mavlink.codec) against pymavlink's own, on every flat message of the dialect:
the same bytes out, the same message objects in, pymavlink's errors for bad frames."""

from __future__ import annotations

import random
import struct
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from swarm_follow.mavlink import codec
from swarm_follow.mavlink.codec import FastMAVLink, flat_message_ids

_RANGES = {
    "uint8_t": (0, 2**8 - 1),
    "int8_t": (-(2**7), 2**7 - 1),
    "uint16_t": (0, 2**16 - 1),
    "int16_t": (-(2**15), 2**15 - 1),
    "uint32_t": (0, 2**32 - 1),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint64_t": (0, 2**64 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
}


class _Sink:
    def __init__(self) -> None:
        self.frames: list[bytes] = []

    def write(self, data: bytes) -> None:
        self.frames.append(bytes(data))


def _value(kind: str, rng: random.Random, zero: bool) -> Any:
    if kind in ("float", "double"):
        return 0.0 if zero else rng.choice([rng.uniform(-1e6, 1e6), rng.uniform(-1.0, 1.0), float("nan")])
    low, high = _RANGES[kind]
    return 0 if zero else rng.randint(low, high)


def _messages(cls: Any, rng: random.Random) -> list[Any]:
    """An all-zero message (its payload truncated to one byte), one with only the last wire field set (no
    truncation), and random ones, some with zero fields at the end of the wire order."""
    types = dict(zip(cls.fieldnames, cls.fieldtypes, strict=True))
    out = [cls(**{n: _value(types[n], rng, True) for n in cls.fieldnames})]
    last = cls.ordered_fieldnames[-1]
    out.append(cls(**{n: _value(types[n], rng, n != last) for n in cls.fieldnames}))
    for k in range(6):
        zero_tail = set(cls.ordered_fieldnames[-k:]) if k else set()
        out.append(cls(**{n: _value(types[n], rng, n in zero_tail) for n in cls.fieldnames}))
    return out


def _state(msg: Any) -> dict[str, Any]:
    state = dict(vars(msg))
    state["_header"] = vars(state["_header"])
    return {k: ("nan" if isinstance(v, float) and v != v else v) for k, v in state.items()}


def test_the_flat_set_holds_what_a_swarm_link_carries_most() -> None:
    ids = set(flat_message_ids())
    for name in ("HEARTBEAT", "GLOBAL_POSITION_INT", "ATTITUDE", "SYS_STATUS", "GPS_RAW_INT", "EKF_STATUS_REPORT",
                 "SYSTEM_TIME", "SET_POSITION_TARGET_GLOBAL_INT", "COMMAND_LONG", "COMMAND_ACK", "TIMESYNC"):  # fmt: skip
        assert getattr(mavlink, f"MAVLINK_MSG_ID_{name}") in ids, name
    for name in ("STATUSTEXT", "HOME_POSITION", "BATTERY_STATUS", "PARAM_VALUE", "PARAM_SET"):
        assert getattr(mavlink, f"MAVLINK_MSG_ID_{name}") not in ids, (
            name
        )  # arrays or strings: pymavlink's path


@pytest.mark.parametrize("msg_id", flat_message_ids())
def test_same_bytes_and_messages_as_pymavlink(msg_id: int) -> None:
    cls = mavlink.mavlink_map[msg_id]
    rng = random.Random(msg_id)
    slow_sink, fast_sink = _Sink(), _Sink()
    slow = mavlink.MAVLink(slow_sink, srcSystem=7, srcComponent=1)
    fast = FastMAVLink(fast_sink, srcSystem=7, srcComponent=1)
    slow.seq = fast.seq = 250  # the sequence number wraps within the run
    for slow_msg, fast_msg in zip(_messages(cls, random.Random(msg_id)), _messages(cls, rng), strict=True):
        try:
            slow.send(slow_msg)
        except struct.error:
            with pytest.raises(struct.error):
                fast.send(fast_msg)
            continue
        fast.send(fast_msg)
        assert fast_sink.frames[-1] == slow_sink.frames[-1]
        assert _state(fast_msg) == _state(slow_msg)
        frame = slow_sink.frames[-1]
        assert _state(fast.decode(bytearray(frame))) == _state(slow.decode(bytearray(frame)))
    assert (fast.seq, fast.total_packets_sent, fast.total_bytes_sent) == (
        slow.seq,
        slow.total_packets_sent,
        slow.total_bytes_sent,
    )


def _frame(msg: Any, **mav_kwargs: Any) -> bytes:
    sink = _Sink()
    mavlink.MAVLink(sink, srcSystem=3, srcComponent=1, **mav_kwargs).send(msg)
    return sink.frames[-1]


def _attitude() -> Any:
    return mavlink.MAVLink_attitude_message(1000, 0.1, -0.2, 3.0, 0.01, 0.02, -0.03)


@pytest.mark.parametrize(
    "damage",
    [
        lambda f: f[:-1] + bytes([f[-1] ^ 0x01]),  # CRC
        lambda f: f[:12] + bytes([f[12] ^ 0x40]) + f[13:],  # payload (CRC then fails)
        lambda f: f[:1] + bytes([f[1] + 1]) + f[2:],  # length field
        lambda f: f[:-3] + f[-2:],  # a byte short
    ],
)
def test_bad_frames_raise_pymavlinks_error(damage: Any) -> None:
    frame = bytearray(damage(_frame(_attitude())))
    with pytest.raises(mavlink.MAVError) as slow_error:
        mavlink.MAVLink(None).decode(bytearray(frame))
    with pytest.raises(mavlink.MAVError) as fast_error:
        FastMAVLink(None).decode(bytearray(frame))
    assert str(fast_error.value) == str(slow_error.value)


def test_mavlink1_signed_and_array_messages_take_pymavlinks_path() -> None:
    statustext = mavlink.MAVLink_statustext_message(6, b"hello", 0, 0)
    v1 = bytearray(_frame(_attitude()))
    sink = _Sink()
    mavlink.MAVLink(sink, srcSystem=3, srcComponent=1).send(_attitude(), force_mavlink1=True)
    v1 = bytearray(sink.frames[-1])
    assert v1[0] == mavlink.PROTOCOL_MARKER_V1
    for frame in (v1, bytearray(_frame(statustext))):
        assert _state(FastMAVLink(None).decode(bytearray(frame))) == _state(
            mavlink.MAVLink(None).decode(frame)
        )
    # signing: the fast codec signs what it sends and checks what it receives, as pymavlink does
    key = bytes(range(32))
    slow_sink, fast_sink = _Sink(), _Sink()
    slow, fast = mavlink.MAVLink(slow_sink), FastMAVLink(fast_sink)
    for mav in (slow, fast):
        mav.signing.secret_key, mav.signing.sign_outgoing, mav.signing.timestamp = key, True, 1234
        mav.send(_attitude())
    assert fast_sink.frames[-1] == slow_sink.frames[-1]
    assert fast_sink.frames[-1][2] & mavlink.MAVLINK_IFLAG_SIGNED
    receiver = FastMAVLink(None)
    receiver.signing.secret_key = key
    assert receiver.decode(bytearray(fast_sink.frames[-1]))._signed
    with pytest.raises(mavlink.MAVError, match="signature"):
        receiver.decode(bytearray(_frame(_attitude())))  # unsigned, refused like pymavlink refuses it


def test_the_fast_path_is_taken(monkeypatch: pytest.MonkeyPatch) -> None:
    """Guards the point of the module: a flat message decoded by the fast codec never reaches pymavlink's
    generic decode (which would make this codec a slower copy of pymavlink); a string message does."""
    calls: list[str] = []
    original = mavlink.MAVLink.decode

    def counted(self: Any, buf: bytearray) -> Any:
        calls.append(self.__class__.__name__)
        return original(self, buf)

    monkeypatch.setattr(mavlink.MAVLink, "decode", counted)
    receiver = FastMAVLink(None)
    assert receiver.decode(bytearray(_frame(_attitude()))).get_type() == "ATTITUDE"
    assert calls == [] and codec._FAST_OK
    receiver.decode(bytearray(_frame(mavlink.MAVLink_statustext_message(6, b"x", 0, 0))))
    assert calls == ["FastMAVLink"]
