"""Tests of swarm_follow.core.wire: layout, round trip, strict decoding, HMAC tags, keys, PacketFilter."""

from __future__ import annotations

import dataclasses
import math
import random
import struct
from collections.abc import Sequence

import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from swarm_follow.core import wire
from swarm_follow.core.wire import (
    FLOAT_LIMITS,
    MAGIC,
    PACKET_SIZE,
    TAGGED_PACKET_SIZE,
    VERSION,
    Flags,
    KeyFileError,
    PacketFilter,
    Role,
    StatePacket,
    WireError,
    decode,
    encode,
    key_from_bytes,
)

KEY_A = bytes(range(32))
KEY_B = bytes(range(1, 33))


def f32(value: float) -> float:
    return struct.unpack("<f", struct.pack("<f", value))[0]


def make_packet(**overrides: object) -> StatePacket:
    base: dict[str, object] = dict(
        sysid=1,
        role=Role.MASTER,
        seq=42,
        time_boot_ms=123_456,
        utc_us=1_765_000_000_000_000,
        lat_e7=394_825_000,
        lon_e7=-3_465_000,
        alt_rel_m=20.5,
        vel_n_m_s=5.0,
        vel_e_m_s=-1.25,
        vel_d_m_s=0.5,
        heading_rad=1.5,
        heading_rate_rad_s=0.1,
        acc_n_m_s2=0.5,
        acc_e_m_s2=-0.25,
        acc_d_m_s2=0.0,
        flags=Flags.ACCEL_VALID | Flags.ARMED,
        slot_index=255,
    )
    base.update(overrides)
    return StatePacket(**base)  # type: ignore[arg-type]


def float_field(name: str) -> st.SearchStrategy[float]:
    limit = FLOAT_LIMITS[name]
    return st.floats(min_value=-limit, max_value=limit, allow_nan=False, allow_infinity=False)


@st.composite
def packets(draw: st.DrawFn) -> StatePacket:
    flags = Flags(draw(st.integers(0, 0x7F)))
    accel_valid = bool(flags & Flags.ACCEL_VALID)
    floats = {name: draw(float_field(name)) for name in FLOAT_LIMITS}
    if not accel_valid:
        for name in ("acc_n_m_s2", "acc_e_m_s2", "acc_d_m_s2"):
            floats[name] = 0.0
    return StatePacket(
        sysid=draw(st.integers(1, 255)),
        role=draw(st.sampled_from(Role)),
        seq=draw(st.integers(0, 2**32 - 1)),
        time_boot_ms=draw(st.integers(0, 2**32 - 1)),
        utc_us=draw(st.integers(0, 2**64 - 1)),
        lat_e7=draw(st.integers(-900_000_000, 900_000_000)),
        lon_e7=draw(st.integers(-1_800_000_000, 1_800_000_000)),
        flags=flags,
        slot_index=draw(st.integers(0, 255)),
        **floats,
    )


def as_float32(packet: StatePacket) -> StatePacket:
    cast: dict[str, object] = {name: f32(getattr(packet, name)) for name in FLOAT_LIMITS}
    return dataclasses.replace(packet, **cast)  # type: ignore[arg-type]


# ---------------------------------------------------------------------------------------------- layout


def test_sizes_are_constant_and_documented() -> None:
    assert PACKET_SIZE == 72
    assert TAGGED_PACKET_SIZE == 88
    assert "72" in (wire.__doc__ or "") and "88" in (wire.__doc__ or "")
    assert len(encode(make_packet())) == PACKET_SIZE
    assert len(encode(make_packet(), KEY_A)) == TAGGED_PACKET_SIZE
    small = make_packet(
        seq=0, time_boot_ms=0, utc_us=0, lat_e7=0, lon_e7=0, flags=0, acc_n_m_s2=0, acc_e_m_s2=0
    )
    assert len(encode(small)) == len(encode(make_packet(seq=2**32 - 1))) == PACKET_SIZE


def test_byte_layout_matches_docstring_table() -> None:
    packet = make_packet(
        sysid=7,
        role=Role.FOLLOWER,
        slot_index=3,
        flags=Flags.IN_SLOT | Flags.ARMED,
        acc_n_m_s2=0.0,
        acc_e_m_s2=0.0,
    )
    data = encode(packet)
    assert data[0:2] == MAGIC == b"SF"
    assert data[2] == VERSION == 3
    assert data[3] == 0  # untagged
    assert data[4] == 2 and data[5] == 7 and data[6] == 3 and data[7] == 0
    assert struct.unpack_from("<I", data, 8)[0] == packet.seq
    assert struct.unpack_from("<I", data, 12)[0] == packet.time_boot_ms
    assert struct.unpack_from("<Q", data, 16)[0] == packet.utc_us
    assert struct.unpack_from("<ii", data, 24) == (packet.lat_e7, packet.lon_e7)
    assert struct.unpack_from("<f", data, 32)[0] == f32(packet.alt_rel_m)
    assert struct.unpack_from("<f", data, 48)[0] == f32(packet.heading_rad)
    assert struct.unpack_from("<H", data, 68)[0] == int(Flags.IN_SLOT | Flags.ARMED) == 0b1100
    assert encode(packet, KEY_A)[3] == 1
    assert encode(packet, KEY_A)[:3] == data[:3]


def test_flag_bit_values() -> None:
    assert [int(f) for f in (Flags.LAND_REQUESTED, Flags.ACCEL_VALID, Flags.ARMED, Flags.IN_SLOT)] == [
        1,
        2,
        4,
        8,
    ]
    assert [int(f) for f in (Flags.HOLDING, Flags.LANDING, Flags.MISSION_DONE)] == [16, 32, 64]


def test_degree_properties() -> None:
    packet = make_packet()
    assert packet.lat_deg == pytest.approx(39.4825)
    assert packet.lon_deg == pytest.approx(-0.3465)
    assert packet.has_accel


# ----------------------------------------------------------------------------------------- round trip


@settings(max_examples=500, deadline=None)
@given(packets())
def test_round_trip_untagged(packet: StatePacket) -> None:
    decoded = decode(encode(packet))
    assert decoded == as_float32(packet)
    assert isinstance(decoded.role, Role) and isinstance(decoded.flags, Flags)


@settings(max_examples=300, deadline=None)
@given(packets())
def test_round_trip_tagged(packet: StatePacket) -> None:
    assert decode(encode(packet, KEY_A), KEY_A) == as_float32(packet)


def test_round_trip_of_decoded_packet_is_exact() -> None:
    once = decode(encode(make_packet(heading_rad=math.pi)))
    assert encode(once) == encode(make_packet(heading_rad=math.pi))
    assert decode(encode(once)) == once


def test_round_trip_at_float_limits() -> None:
    packet = make_packet(**{name: -limit for name, limit in FLOAT_LIMITS.items()})
    assert decode(encode(packet)) == packet


# ------------------------------------------------------------------------------------ construction


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("sysid", 0),
        ("sysid", 256),
        ("role", 3),
        ("role", 0),
        ("seq", -1),
        ("seq", 2**32),
        ("time_boot_ms", 2**32),
        ("utc_us", -1),
        ("utc_us", 2**64),
        ("lat_e7", 900_000_001),
        ("lat_e7", -900_000_001),
        ("lon_e7", 1_800_000_001),
        ("slot_index", 256),
        ("flags", 1 << 7),
        ("flags", 1 << 16),
        ("alt_rel_m", math.nan),
        ("vel_n_m_s", math.inf),
        ("heading_rad", -math.inf),
        ("vel_e_m_s", 501.0),
        ("acc_d_m_s2", 1e6),
        ("seq", 1.0),
        ("sysid", True),
        ("alt_rel_m", "20"),
    ],
)
def test_invalid_packets_cannot_be_built(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=field if field != "role" else "role"):
        make_packet(**{field: value})


def test_accel_must_be_zero_without_accel_valid() -> None:
    with pytest.raises(ValueError, match="ACCEL_VALID"):
        make_packet(flags=Flags.ARMED, acc_n_m_s2=0.1)
    packet = make_packet(flags=Flags.ARMED, acc_n_m_s2=0.0, acc_e_m_s2=0.0, acc_d_m_s2=0.0)
    assert not packet.has_accel


def test_int_role_and_flags_are_converted() -> None:
    packet = make_packet(role=2, flags=int(Flags.HOLDING | Flags.ACCEL_VALID))
    assert packet.role is Role.FOLLOWER
    assert packet.flags == Flags.HOLDING | Flags.ACCEL_VALID and isinstance(packet.flags, Flags)


def test_encode_rejects_non_packets_and_short_keys() -> None:
    with pytest.raises(TypeError):
        encode(b"not a packet")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="16 bytes"):
        encode(make_packet(), b"short")


# ----------------------------------------------------------------------------------- strict decoding


def patched(data: bytes, offset: int, fmt: str, value: object) -> bytes:
    buffer = bytearray(data)
    struct.pack_into(fmt, buffer, offset, value)
    return bytes(buffer)


GOOD = encode(make_packet())


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (b"", "length"),
        (GOOD[:-1], "length"),
        (GOOD + b"\0", "length"),
        (GOOD + bytes(16), "tagged bit"),
        (b"XY" + GOOD[2:], "magic"),
        (patched(GOOD, 2, "<B", 1), "version"),
        (patched(GOOD, 3, "<B", 0x80), "reserved header"),
        (patched(GOOD, 4, "<B", 9), "role"),
        (patched(GOOD, 5, "<B", 0), "sysid"),
        (patched(GOOD, 7, "<B", 1), "reserved bytes"),
        (patched(GOOD, 71, "<B", 150), "rx_loss_pct"),
        (patched(GOOD, 68, "<H", 0x0100), "reserved bits"),
        (patched(GOOD, 24, "<i", 900_000_001), "lat_e7"),
        (patched(GOOD, 28, "<i", -1_800_000_001), "lon_e7"),
        (patched(GOOD, 32, "<f", math.nan), "alt_rel_m.*finite"),
        (patched(GOOD, 36, "<f", math.inf), "vel_n_m_s.*finite"),
        (patched(GOOD, 40, "<f", 1e9), "vel_e_m_s"),
        (patched(encode(make_packet(flags=Flags.ARMED, acc_n_m_s2=0, acc_e_m_s2=0)), 56, "<f", 1.0), "ACCEL"),
    ],
)
def test_decode_rejects_with_clear_message(data: bytes, message: str) -> None:
    with pytest.raises(WireError, match=message):
        decode(data)


def test_decode_rejects_non_bytes_with_wire_error() -> None:
    for bad in (None, "SF" * 36, 72, [0] * 72):
        with pytest.raises(WireError, match="bytes"):
            decode(bad)  # type: ignore[arg-type]


_CHECKED_FIELDS = (
    "role", "sysid", "slot_index", "reserved", "seq", "time_boot_ms", "utc_us", "lat_e7", "lon_e7",
    *FLOAT_LIMITS, "flags", "rx_rate_hz", "rx_loss_pct",
)  # fmt: skip


def _edges(name: str) -> Sequence[object]:
    """Values of one field at and just beyond its valid range (and what the struct can hold beyond that)."""
    if name in FLOAT_LIMITS:
        limit = FLOAT_LIMITS[name]
        return [0.0, limit, -limit, f32(limit * 1.0001), -f32(limit * 1.0001), math.nan, math.inf, -math.inf]
    return {
        "role": [0, 1, 2, 3, 255],
        "sysid": [0, 1, 255],
        "slot_index": [0, 255],
        "reserved": [1, 255],
        "seq": [0, 2**32 - 1],
        "time_boot_ms": [0, 2**32 - 1],
        "utc_us": [0, 2**64 - 1],
        "lat_e7": [900_000_000, -900_000_000, 900_000_001, -900_000_001, 2**31 - 1, -(2**31)],
        "lon_e7": [1_800_000_000, -1_800_000_000, 1_800_000_001, -1_800_000_001, 2**31 - 1, -(2**31)],
        "flags": [0, 0x02, 0x7F, 0x80, 0x82, 0xFFFF],
        "rx_rate_hz": [0, 255],
        "rx_loss_pct": [0, 100, 101, 254, 255],
    }[name]


@st.composite
def raw_fields(draw: st.DrawFn) -> dict[str, object]:
    """The fields of a valid packet with up to two of them moved to (or beyond) the edge of their range."""
    packet = as_float32(draw(packets()))
    fields: dict[str, object] = {
        name: getattr(packet, name) for name in _CHECKED_FIELDS if name != "reserved"
    }
    fields["role"], fields["flags"], fields["reserved"] = int(packet.role), int(packet.flags), 0
    fields["rx_rate_hz"] = draw(st.integers(0, 255))
    fields["rx_loss_pct"] = draw(st.one_of(st.integers(0, 100), st.just(255)))
    for name in draw(st.lists(st.sampled_from(_CHECKED_FIELDS), max_size=2)):
        fields[name] = draw(st.sampled_from(_edges(name)))
    return fields


@settings(max_examples=3_000, deadline=None, database=None, suppress_health_check=list(HealthCheck))
@given(raw_fields())
def test_decoding_a_packets_fields_agrees_with_the_packets_own_checks(fields: dict[str, object]) -> None:
    """decode builds a valid packet without the dataclass's per-field checks: for any bytes the struct can
    hold it must give exactly the packet the checked constructor gives (same values, same types), and reject
    exactly what that constructor rejects."""
    data = struct.pack("<2sBBBBBBIIQii9fHBB", MAGIC, VERSION, 0, *(fields[name] for name in _CHECKED_FIELDS))
    unpacked = dict(zip(_CHECKED_FIELDS, struct.unpack("<2sBBBBBBIIQii9fHBB", data)[3:], strict=True))
    reserved = unpacked.pop("reserved")
    try:
        if reserved or unpacked["role"] not in (1, 2):
            raise ValueError("reserved byte or unknown role")
        checked: StatePacket | None = StatePacket(**unpacked)
    except ValueError:
        checked = None
    if checked is None:
        with pytest.raises(WireError):
            decode(data)
        return
    decoded = decode(data)
    assert decoded == checked
    for name in unpacked:
        assert type(getattr(decoded, name)) is type(getattr(checked, name)), name
    assert decode(encode(decoded)) == decoded


def test_decode_accepts_bytearray_and_memoryview() -> None:
    assert decode(bytearray(GOOD)) == decode(memoryview(GOOD)) == decode(GOOD)


def with_valid_header(body: bytes) -> bytes:
    """Random bytes behind a plausible header (magic, version, tagged bit matching the length)."""
    tagged = 1 if len(body) > PACKET_SIZE else 0
    return MAGIC + bytes([VERSION, tagged]) + body[4:]


any_bytes = st.one_of(
    st.binary(max_size=120),
    st.binary(min_size=PACKET_SIZE, max_size=PACKET_SIZE).map(with_valid_header),
    st.binary(min_size=TAGGED_PACKET_SIZE, max_size=TAGGED_PACKET_SIZE).map(with_valid_header),
)


def _only_wire_error(data: bytes) -> None:
    for key, require in ((None, None), (KEY_A, None), (KEY_A, False), (None, True)):
        try:
            packet = decode(data, key, require_tag=require)
        except WireError:
            continue
        assert isinstance(packet, StatePacket)


@settings(max_examples=1_000, deadline=None, database=None, suppress_health_check=list(HealthCheck))
@given(any_bytes)
def test_random_bytes_only_ever_raise_wire_error(data: bytes) -> None:
    _only_wire_error(data)


@pytest.mark.slow
@settings(max_examples=10_000, deadline=None, database=None, suppress_health_check=list(HealthCheck))
@given(any_bytes)
def test_ten_thousand_random_byte_strings_only_ever_raise_wire_error(data: bytes) -> None:
    _only_wire_error(data)


def test_mutated_valid_packets_only_raise_wire_error() -> None:
    """50,000 seeded mutations (1-4 random bytes) of valid packets: accepted or WireError, nothing else."""
    rng = random.Random(1234)
    originals = [GOOD, encode(make_packet(), KEY_A)]
    outcomes = {"ok": 0, "wire_error": 0}
    for i in range(50_000):
        buffer = bytearray(originals[i % 2])
        for _ in range(rng.randint(1, 4)):
            buffer[rng.randrange(len(buffer))] = rng.randrange(256)
        try:
            decode(bytes(buffer), KEY_A if i % 4 == 1 else None, require_tag=False if i % 4 == 1 else None)
            outcomes["ok"] += 1
        except WireError:
            outcomes["wire_error"] += 1
    assert outcomes["ok"] > 1_000 and outcomes["wire_error"] > 1_000  # both paths exercised


# ------------------------------------------------------------------------------------ authentication


AUTH = encode(make_packet(), KEY_A)


@pytest.mark.parametrize("bit", range(TAGGED_PACKET_SIZE * 8))
def test_every_single_bit_flip_of_a_tagged_packet_is_rejected(bit: int) -> None:
    buffer = bytearray(AUTH)
    buffer[bit // 8] ^= 1 << (bit % 8)
    with pytest.raises(WireError):
        decode(bytes(buffer), KEY_A)
    with pytest.raises(WireError):
        decode(bytes(buffer), KEY_A, require_tag=False)


@settings(max_examples=300, deadline=None)
@given(packets(), st.integers(0, TAGGED_PACKET_SIZE * 8 - 1))
def test_bit_flip_of_any_tagged_packet_is_rejected(packet: StatePacket, bit: int) -> None:
    buffer = bytearray(encode(packet, KEY_A))
    buffer[bit // 8] ^= 1 << (bit % 8)
    with pytest.raises(WireError):
        decode(bytes(buffer), KEY_A, require_tag=False)


@settings(max_examples=200, deadline=None)
@given(packets(), st.binary(min_size=16, max_size=64), st.binary(min_size=16, max_size=64))
def test_packet_tagged_with_one_key_is_rejected_with_another(packet: StatePacket, a: bytes, b: bytes) -> None:
    assume(a != b)
    with pytest.raises(WireError, match="tag"):
        decode(encode(packet, a), b)


def test_key_b_rejects_key_a() -> None:
    with pytest.raises(WireError, match="bad authentication tag"):
        decode(AUTH, KEY_B)
    assert decode(AUTH, KEY_A) == decode(GOOD)


def test_untagged_rejected_when_key_given() -> None:
    with pytest.raises(WireError, match="not tagged"):
        decode(GOOD, KEY_A)
    with pytest.raises(WireError, match="not tagged"):
        decode(GOOD, KEY_A, require_tag=True)
    assert decode(GOOD, KEY_A, require_tag=False) == decode(GOOD)


def test_tagged_rejected_without_key() -> None:
    with pytest.raises(WireError, match="no key"):
        decode(AUTH)
    with pytest.raises(WireError, match="no key"):
        decode(GOOD, require_tag=True)


def test_tag_cannot_be_stripped() -> None:
    stripped = bytes([*AUTH[:3], 0, *AUTH[4:PACKET_SIZE]])
    with pytest.raises(WireError):
        decode(stripped, KEY_A)
    with pytest.raises(WireError):
        decode(AUTH[:PACKET_SIZE], KEY_A, require_tag=False)  # tagged bit still set, tag missing


def test_short_key_in_decode_is_wire_error() -> None:
    with pytest.raises(WireError, match="16 bytes"):
        decode(AUTH, b"short")


# ----------------------------------------------------------------------------------------- key files


def test_a_key_files_bytes_hold_a_hex_or_raw_key() -> None:
    key = wire.new_key()
    assert len(key) == 32
    assert key_from_bytes((key.hex()[:32] + "\n  " + key.hex()[32:] + "\n").encode()) == key
    raw = b"\xff\x00 not hex at all \x01\x02"
    assert key_from_bytes(raw) == raw
    assert len(key_from_bytes(b"ab" * 2048)) == 2048


def test_a_short_key_is_refused_naming_its_source() -> None:
    with pytest.raises(KeyFileError, match="key file 'short' holds a 15-byte hex key; at least 16"):
        key_from_bytes(b"00" * 15, "key file 'short'")
    with pytest.raises(KeyFileError, match="0-byte raw key; at least 16"):
        key_from_bytes(b"")


# -------------------------------------------------------------------------------------- PacketFilter

T0_US = 1_765_000_000_000_000


def pkt(seq: int, time_boot_ms: int | None = None, sysid: int = 1, utc_us: int | None = None) -> StatePacket:
    return make_packet(
        seq=seq,
        sysid=sysid,
        time_boot_ms=100_000 + 100 * seq if time_boot_ms is None else time_boot_ms,
        utc_us=T0_US + 100_000 * seq if utc_us is None else utc_us,
    )


def test_filter_accepts_increasing_and_rejects_duplicates_and_late() -> None:
    flt = PacketFilter(reorder_window=10)
    assert flt.check(pkt(5)).reason == "new_sender"
    assert flt.accept(pkt(6))
    assert flt.accept(pkt(9))  # gap: lost packets are fine
    assert not flt.accept(pkt(9)) and flt.last_reason == "duplicate"
    assert not flt.accept(pkt(7)) and flt.last_reason == "out_of_order"
    assert flt.accept(pkt(10))
    assert flt.counters["accepted"] == 3 and flt.counters["new_sender"] == 1
    assert flt.counters["duplicate"] == 1 and flt.counters["out_of_order"] == 1
    assert flt.last_seq(1) == 10 and flt.last_seq(2) is None


def test_filter_detects_replay_beyond_window() -> None:
    flt = PacketFilter(reorder_window=10)
    for seq in range(100):
        assert flt.accept(pkt(seq))
    assert not flt.accept(pkt(50)) and flt.last_reason == "replay"
    assert not flt.accept(pkt(95)) and flt.last_reason == "out_of_order"
    assert flt.counters["replay"] == 1
    # Rejections do not change the state.
    assert flt.last_seq(1) == 99 and flt.accept(pkt(100))


def test_filter_tracks_senders_independently() -> None:
    flt = PacketFilter()
    assert flt.accept(pkt(10, sysid=1))
    assert flt.accept(pkt(3, sysid=2))
    assert flt.accept(pkt(4, sysid=2))
    assert not flt.accept(pkt(10, sysid=1))
    flt.forget(1)
    assert flt.check(pkt(1, sysid=1)).reason == "new_sender"


def test_filter_process_restart_with_newer_vehicle_clock() -> None:
    flt = PacketFilter()
    for seq in range(200, 210):
        assert flt.accept(pkt(seq, time_boot_ms=50_000 + seq))
    # Node process restarted: seq from 0 again, but vehicle time moved on.
    assert flt.check(pkt(0, time_boot_ms=60_000)).reason == "restart"
    assert flt.accept(pkt(1, time_boot_ms=60_100))
    # Packets of the earlier run replayed now: higher seq, but the vehicle clock goes backwards.
    assert not flt.accept(pkt(205, time_boot_ms=50_205)) and flt.last_reason == "time_backwards"
    assert not flt.accept(pkt(0, time_boot_ms=50_200)) and flt.last_reason == "out_of_order"
    assert flt.accept(pkt(2, time_boot_ms=60_200))
    # Small vehicle-clock jitter (≤ boot_jitter_ms) with increasing seq is tolerated.
    assert flt.accept(pkt(3, time_boot_ms=60_170))


def test_filter_vehicle_reboot_needs_silence() -> None:
    flt = PacketFilter(restart_boot_drop_ms=10_000, restart_silence_s=2.0, reorder_window=5)
    now = T0_US
    for seq in range(100, 200):
        now += 100_000
        assert flt.accept(pkt(seq, time_boot_ms=600_000 + 100 * seq), now)
    # A recorded early packet (old boot time, small seq) injected while the sender is active: rejected.
    assert not flt.accept(pkt(3, time_boot_ms=1_000), now + 100_000)
    assert flt.last_reason == "replay"
    # After 3 s of silence, a fresh boot (time_boot_ms small again) is accepted as a restart.
    assert flt.check(pkt(0, time_boot_ms=50_000), now + 3_000_000).reason == "restart"
    assert flt.accept(pkt(1, time_boot_ms=50_100), now + 3_100_000)
    # A reboot while the node process kept its counter: seq goes on, vehicle time restarts.
    assert not flt.accept(pkt(2, time_boot_ms=1_000), now + 3_200_000)  # no silence yet
    assert flt.check(pkt(2, time_boot_ms=1_000), now + 6_200_000).reason == "restart"
    # Without now_utc_us the silence cannot be measured: no reboot restart.
    flt2 = PacketFilter()
    assert flt2.accept(pkt(100, time_boot_ms=900_000))
    assert not flt2.accept(pkt(0, time_boot_ms=1_000))


def test_filter_age() -> None:
    flt = PacketFilter(max_age_s=0.5, max_future_s=0.2)
    now = T0_US + 10_000_000
    assert flt.accept(pkt(1, utc_us=now - 400_000), now)
    assert not flt.accept(pkt(2, utc_us=now - 600_000), now) and flt.last_reason == "too_old"
    assert not flt.accept(pkt(3, utc_us=now + 300_000), now) and flt.last_reason == "from_future"
    assert flt.accept(pkt(4, utc_us=now + 100_000), now)
    assert flt.counters["too_old"] == 1 and flt.counters["from_future"] == 1
    with pytest.raises(ValueError, match="now_utc_us"):
        flt.accept(pkt(5))


def test_filter_age_disabled_ignores_clock() -> None:
    flt = PacketFilter()
    assert flt.accept(pkt(1, utc_us=0), T0_US)
    assert flt.accept(pkt(2, utc_us=2**64 - 1), T0_US)


def test_filter_bad_config() -> None:
    for kwargs in (
        {"max_age_s": 0.0},
        {"max_age_s": math.nan},
        {"max_future_s": -1.0},
        {"reorder_window": -1},
    ):
        with pytest.raises(ValueError):
            PacketFilter(**kwargs)


def test_verdict_truthiness() -> None:
    flt = PacketFilter()
    assert flt.check(pkt(1))
    assert not flt.check(pkt(1))


def test_reception_fields_round_trip_and_are_checked() -> None:
    packet = make_packet(role=Role.FOLLOWER, rx_rate_hz=9, rx_loss_pct=12)
    back = decode(encode(packet))
    assert (back.rx_rate_hz, back.rx_loss_pct) == (9, 12)
    assert decode(encode(make_packet())).rx_loss_pct == 255  # unknown by default
    with pytest.raises(ValueError, match="rx_loss_pct"):
        make_packet(rx_loss_pct=101)
    with pytest.raises(ValueError, match="rx_rate_hz"):
        make_packet(rx_rate_hz=256)


def test_hundred_thousand_mutations_of_an_authenticated_packet_are_never_accepted() -> None:
    """The decoder never crashes on, and never accepts, a mutated tagged packet (1–4 random bytes)."""
    rng = random.Random(99)
    rejected = 0
    for _ in range(100_000):
        buffer = bytearray(AUTH)
        for _ in range(rng.randint(1, 4)):
            position = rng.randrange(len(buffer))
            buffer[position] = (buffer[position] + rng.randrange(1, 256)) % 256  # always a change
        with pytest.raises(WireError):
            decode(bytes(buffer), KEY_A)
        rejected += 1
    assert rejected == 100_000


# ------------------------------------------------------------------------------ PacketFilter, stamped mode


def spkt(stamp_us: int, seq: int = 1, sysid: int = 1, role: Role = Role.MASTER) -> StatePacket:
    return make_packet(seq=seq, sysid=sysid, role=role, time_boot_ms=1000 + seq, utc_us=stamp_us)


def test_stamped_filter_accepts_only_newer_stamps_whatever_seq_and_vehicle_clock() -> None:
    flt = PacketFilter(stamped=True)
    now = T0_US
    assert flt.check(spkt(now, seq=10), now).reason == "new_sender"
    assert flt.accept(spkt(now + 100_000, seq=11), now)
    # A restarted sender (seq from 1, vehicle rebooted) with a newer stamp: accepted, no exemption needed.
    assert flt.check(spkt(now + 200_000, seq=1), now).reason == "accepted"
    assert flt.check(spkt(now + 200_000, seq=2), now).reason == "duplicate"
    assert flt.check(spkt(now + 100_000, seq=500), now).reason == "out_of_order"  # late, within 0.5 s
    # The row-1 replay: the sender's own packets from 40 s earlier, after any silence: never accepted.
    later = now + 60_000_000
    assert flt.check(spkt(now - 40_000_000, seq=3), later).reason == "replay"
    assert flt.check(spkt(now - 40_000_000, seq=3, sysid=9), later).reason == "too_old"  # never heard
    assert flt.check(spkt(later + 11_000_000, seq=4), later).reason == "from_future"
    assert flt.stamps() == {(1, 1): now + 200_000}
    with pytest.raises(ValueError, match="now_utc_us"):
        flt.check(spkt(now))


def test_stamped_filter_remembered_floor_survives_a_receiver_restart() -> None:
    flt = PacketFilter(stamped=True, remembered={(1, 1): T0_US})
    # Within the 10 s window of the receiver's clock, but not newer than what it remembered: refused.
    assert flt.check(spkt(T0_US - 5_000_000), T0_US).reason == "replay"
    assert flt.check(spkt(T0_US + 1), T0_US).reason == "accepted"


def test_filter_keys_senders_by_sysid_and_role_and_reports_collisions() -> None:
    """Row 2: a follower-role sender with the master's sysid and a newer vehicle clock locks nobody out."""
    for stamped in (False, True):
        flt = PacketFilter(stamped=stamped)
        first = flt.check(spkt(T0_US, seq=1), T0_US)
        assert first.accepted and not first.collision
        other = make_packet(seq=900, sysid=1, role=Role.FOLLOWER, time_boot_ms=10_000_000, utc_us=T0_US + 5)
        verdict = flt.check(other, T0_US)
        assert verdict.accepted and verdict.collision and flt.collisions == {1}
        for k in range(2, 20):
            verdict = flt.check(spkt(T0_US + 100_000 * k, seq=k), T0_US)
            assert verdict.accepted and not verdict.collision  # reported once; the master flows on
        assert flt.last_seq(1) == 19 and flt.last_seq(1, Role.FOLLOWER) == 900


def test_a_version_2_packet_is_rejected() -> None:
    data = bytearray(encode(make_packet()))
    data[2] = 2
    with pytest.raises(WireError, match="version 2"):
        decode(bytes(data))
