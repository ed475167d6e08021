"""The state packet's codec: :class:`StatePacket`, :func:`encode`, :func:`decode` (the byte layout is the
package docstring, :mod:`swarm_follow.core.wire`)."""

from __future__ import annotations

import hashlib
import hmac
import math
import struct
from dataclasses import dataclass, field
from enum import IntEnum, IntFlag
from typing import Any

MAGIC = b"SF"
VERSION = 3
"""Version 2 gave the last two bytes (reserved in version 1) to ``rx_rate_hz``/``rx_loss_pct``; version 3
(same layout) made ``utc_us`` the sender's freshness stamp, strictly increasing across restarts."""
TAG_SIZE = 16
MIN_KEY_SIZE = 16
SLOT_NONE = 255
RX_LOSS_UNKNOWN = 255
"""``rx_loss_pct`` of a packet whose sender has no loss figure (a master, or too few packets yet)."""

_HEADER_TAGGED = 0x01
_STRUCT = struct.Struct("<2sBBBBBBIIQii9fHBB")
PACKET_SIZE = _STRUCT.size
TAGGED_PACKET_SIZE = PACKET_SIZE + TAG_SIZE
assert PACKET_SIZE == 72

_UINT32_MAX = 2**32 - 1
_UINT64_MAX = 2**64 - 1
_LAT_E7_MAX = 900_000_000
_LON_E7_MAX = 1_800_000_000


class WireError(ValueError):
    """Raised by :func:`decode` for any bytes that are not a valid packet (the only exception it raises)."""


class KeyFileError(ValueError):
    """A key file that holds no usable key: too short (:func:`~swarm_follow.core.wire.keys.key_from_bytes`),
    or (raised by the shell that reads it) missing, unreadable, not a regular file or too large."""


class Role(IntEnum):
    """Who sent the packet."""

    MASTER = 1
    FOLLOWER = 2


class Flags(IntFlag):
    """Status bits of a packet (uint16 on the wire; bits 7..15 reserved)."""

    NONE = 0
    LAND_REQUESTED = 1 << 0
    """The master asks the swarm to land (sent repeatedly, like ArduSim's LAND message)."""
    ACCEL_VALID = 1 << 1
    """The acc_* fields carry a real acceleration estimate (otherwise they are zero)."""
    ARMED = 1 << 2
    IN_SLOT = 1 << 3
    """Follower: within its slot tolerance."""
    HOLDING = 1 << 4
    """Follower: lost the master and is holding position."""
    LANDING = 1 << 5
    MISSION_DONE = 1 << 6
    """Master: finished its flight."""


_FLAGS_ALL = int(
    Flags.LAND_REQUESTED
    | Flags.ACCEL_VALID
    | Flags.ARMED
    | Flags.IN_SLOT
    | Flags.HOLDING
    | Flags.LANDING
    | Flags.MISSION_DONE
)
_ACCEL_VALID_BIT = int(Flags.ACCEL_VALID)
_INT_RANGES = (
    ("sysid", 1, 255),
    ("seq", 0, _UINT32_MAX),
    ("time_boot_ms", 0, _UINT32_MAX),
    ("utc_us", 0, _UINT64_MAX),
    ("lat_e7", -_LAT_E7_MAX, _LAT_E7_MAX),
    ("lon_e7", -_LON_E7_MAX, _LON_E7_MAX),
    ("slot_index", 0, 255),
    ("rx_rate_hz", 0, 255),
)
"""(field, lowest, highest) of the integer fields, for :meth:`StatePacket._valid_fast`."""

FLOAT_LIMITS: dict[str, float] = {
    "alt_rel_m": 100_000.0,
    "vel_n_m_s": 500.0,
    "vel_e_m_s": 500.0,
    "vel_d_m_s": 500.0,
    "heading_rad": 64.0,
    "heading_rate_rad_s": 64.0,
    "acc_n_m_s2": 1000.0,
    "acc_e_m_s2": 1000.0,
    "acc_d_m_s2": 1000.0,
}
"""Largest allowed |value| of each float field (integers, exact in float32)."""

_FLOAT_FIELDS = tuple(FLOAT_LIMITS)
_ACC_FIELDS = ("acc_n_m_s2", "acc_e_m_s2", "acc_d_m_s2")
_FLOAT_LIMIT_ITEMS = tuple(FLOAT_LIMITS.items())


def _check_int(name: str, value: object, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"{name} must be an int, got {type(value).__name__}")
    if not low <= value <= high:
        raise ValueError(f"{name}={value} out of range [{low}, {high}]")
    return int(value)


@dataclass(frozen=True)
class StatePacket:
    """One state report of a vehicle; validated on construction (ValueError), so it can always be encoded.

    ``role`` and ``flags`` may be given as plain ints; they are converted to :class:`Role`/:class:`Flags`.
    Floats may be any real number type; they are stored as Python floats.
    """

    sysid: int
    role: Role
    seq: int
    time_boot_ms: int
    utc_us: int
    lat_e7: int
    lon_e7: int
    alt_rel_m: float
    vel_n_m_s: float = 0.0
    vel_e_m_s: float = 0.0
    vel_d_m_s: float = 0.0
    heading_rad: float = 0.0
    heading_rate_rad_s: float = 0.0
    acc_n_m_s2: float = 0.0
    acc_e_m_s2: float = 0.0
    acc_d_m_s2: float = 0.0
    flags: Flags = field(default=Flags.NONE)
    slot_index: int = SLOT_NONE
    rx_rate_hz: int = 0
    """Followers: the master's packet rate they receive (Hz, rounded, ≤ 255); 0 for a master."""
    rx_loss_pct: int = RX_LOSS_UNKNOWN
    """Followers: the share of the master's packets they miss (%, 0..100); 255 = unknown."""

    def __post_init__(self) -> None:
        if not self._valid_fast():
            self._validate()

    def _valid_fast(self) -> bool:
        """The common case in a few comparisons: True (role/flags canonicalized) when every field is valid.

        Accepts only exact ``int``/``float`` values (and ``Role``/``Flags``) inside their ranges; anything
        else (other number types, bad values) returns False and :meth:`_validate` converts it or raises.
        """
        role, flags = self.role, self.flags
        role_type, flags_type = type(role), type(flags)
        if not (
            (role_type is Role or (role_type is int and role in Role._value2member_map_))
            and (flags_type is Flags or flags_type is int)
            and 0 <= flags <= 0xFFFF
            and not int(flags) & ~_FLAGS_ALL
        ):
            return False
        for name, low, high in _INT_RANGES:
            value = getattr(self, name)
            if type(value) is not int or not low <= value <= high:
                return False
        for name, limit in _FLOAT_LIMIT_ITEMS:
            value = getattr(self, name)
            if type(value) is not float or not -limit <= value <= limit:  # NaN fails both comparisons
                return False
        if not _ACCEL_VALID_BIT & int(flags) and (self.acc_n_m_s2 or self.acc_e_m_s2 or self.acc_d_m_s2):
            return False
        loss = self.rx_loss_pct
        if type(loss) is not int or not (0 <= loss <= 100 or loss == RX_LOSS_UNKNOWN):
            return False
        if role_type is int:
            object.__setattr__(self, "role", Role(role))
        if flags_type is int:
            object.__setattr__(self, "flags", Flags(flags))
        return True

    def _validate(self) -> None:
        """Full validation with a clear ValueError per bad field; converts numbers to the stored types."""
        _check_int("sysid", self.sysid, 1, 255)
        role = _check_int("role", self.role, 0, 255)
        try:
            object.__setattr__(self, "role", Role(role))
        except ValueError:
            raise ValueError(f"unknown role {role} (1 = master, 2 = follower)") from None
        _check_int("seq", self.seq, 0, _UINT32_MAX)
        _check_int("time_boot_ms", self.time_boot_ms, 0, _UINT32_MAX)
        _check_int("utc_us", self.utc_us, 0, _UINT64_MAX)
        _check_int("lat_e7", self.lat_e7, -_LAT_E7_MAX, _LAT_E7_MAX)
        _check_int("lon_e7", self.lon_e7, -_LON_E7_MAX, _LON_E7_MAX)
        _check_int("slot_index", self.slot_index, 0, 255)
        _check_int("rx_rate_hz", self.rx_rate_hz, 0, 255)
        loss = _check_int("rx_loss_pct", self.rx_loss_pct, 0, 255)
        if 100 < loss < RX_LOSS_UNKNOWN:
            raise ValueError(f"rx_loss_pct={loss} must be 0..100 or {RX_LOSS_UNKNOWN} (unknown)")
        flags = _check_int("flags", self.flags, 0, 0xFFFF)
        if flags & ~_FLAGS_ALL:
            raise ValueError(f"flags 0x{flags:04x} set reserved bits (allowed mask 0x{_FLAGS_ALL:04x})")
        object.__setattr__(self, "flags", Flags(flags))
        for name in _FLOAT_FIELDS:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"{name} must be a real number, got {type(value).__name__}")
            value = float(value)
            if not math.isfinite(value):
                raise ValueError(f"{name} must be finite, got {value}")
            limit = FLOAT_LIMITS[name]
            if abs(value) > limit:
                raise ValueError(f"{name}={value} outside ±{limit:g}")
            object.__setattr__(self, name, value)
        if not Flags.ACCEL_VALID & flags:
            for name in _ACC_FIELDS:
                if getattr(self, name) != 0.0:
                    raise ValueError(f"{name} must be 0 unless Flags.ACCEL_VALID is set")

    @property
    def lat_deg(self) -> float:
        """Latitude in degrees."""
        return self.lat_e7 * 1e-7

    @property
    def lon_deg(self) -> float:
        """Longitude in degrees."""
        return self.lon_e7 * 1e-7

    @property
    def has_accel(self) -> bool:
        """True when the acc_* fields are meaningful (Flags.ACCEL_VALID)."""
        return bool(self.flags & Flags.ACCEL_VALID)


def _check_key(key: bytes) -> bytes:
    if not isinstance(key, bytes | bytearray | memoryview):
        raise WireError(f"key must be bytes, got {type(key).__name__}")
    key = bytes(key)
    if len(key) < MIN_KEY_SIZE:
        raise WireError(f"key must be at least {MIN_KEY_SIZE} bytes, got {len(key)}")
    return key


def _tag(key: bytes, message: bytes) -> bytes:
    return hmac.new(key, message, hashlib.sha256).digest()[:TAG_SIZE]


def encode(packet: StatePacket, key: bytes | None = None) -> bytes:
    """Serialize ``packet`` (72 bytes; 88 with a key: tagged bit set and a 16-byte HMAC tag appended)."""
    if not isinstance(packet, StatePacket):
        raise TypeError(f"encode() needs a StatePacket, got {type(packet).__name__}")
    header_flags = _HEADER_TAGGED if key is not None else 0
    body = _STRUCT.pack(
        MAGIC,
        VERSION,
        header_flags,
        int(packet.role),
        packet.sysid,
        packet.slot_index,
        0,
        packet.seq,
        packet.time_boot_ms,
        packet.utc_us,
        packet.lat_e7,
        packet.lon_e7,
        *(getattr(packet, name) for name in _FLOAT_FIELDS),
        int(packet.flags),
        packet.rx_rate_hz,
        packet.rx_loss_pct,
    )
    if key is None:
        return body
    return body + _tag(_check_key(key), body)


_ROLES = Role._value2member_map_
_FLOAT_LIMIT_VALUES = tuple(FLOAT_LIMITS.values())
_FLAGS_BY_VALUE: dict[int, Flags] = {}
"""Each flags value met so far, as its :class:`Flags` member (a packet's flags take a handful of values)."""


def _valid_packet_or_none(fields: tuple[Any, ...]) -> StatePacket | None:
    """The packet of ``_STRUCT``'s unpacked ``fields`` when every field is valid, built without the
    dataclass's per-field checks; None for anything else, which :func:`decode` then builds the checked way
    (so that its error names the field). The checks are :meth:`StatePacket._valid_fast`'s, on the values
    the struct gives: its integers are already Python ints within their C type's range, its floats Python
    floats (a float32 widened)."""
    (_, _, _, role, sysid, slot_index, reserved8, seq, time_boot_ms, utc_us, lat_e7, lon_e7,
     alt, vel_n, vel_e, vel_d, heading, heading_rate, acc_n, acc_e, acc_d,
     flags, rx_rate_hz, rx_loss_pct) = fields  # fmt: skip
    if not (
        role in _ROLES
        and sysid  # 1..255
        and not reserved8
        and not flags & ~_FLAGS_ALL
        and -_LAT_E7_MAX <= lat_e7 <= _LAT_E7_MAX
        and -_LON_E7_MAX <= lon_e7 <= _LON_E7_MAX
        and (rx_loss_pct <= 100 or rx_loss_pct == RX_LOSS_UNKNOWN)
        and (flags & _ACCEL_VALID_BIT or not (acc_n or acc_e or acc_d))
    ):
        return None
    for value, limit in zip(fields[12:21], _FLOAT_LIMIT_VALUES, strict=True):
        if not -limit <= value <= limit:  # NaN fails both comparisons
            return None
    flags_member = _FLAGS_BY_VALUE.get(flags)
    if flags_member is None:
        flags_member = _FLAGS_BY_VALUE[flags] = Flags(flags)
    packet = object.__new__(StatePacket)
    packet.__dict__.update(
        sysid=sysid,
        role=_ROLES[role],
        seq=seq,
        time_boot_ms=time_boot_ms,
        utc_us=utc_us,
        lat_e7=lat_e7,
        lon_e7=lon_e7,
        alt_rel_m=alt,
        vel_n_m_s=vel_n,
        vel_e_m_s=vel_e,
        vel_d_m_s=vel_d,
        heading_rad=heading,
        heading_rate_rad_s=heading_rate,
        acc_n_m_s2=acc_n,
        acc_e_m_s2=acc_e,
        acc_d_m_s2=acc_d,
        flags=flags_member,
        slot_index=slot_index,
        rx_rate_hz=rx_rate_hz,
        rx_loss_pct=rx_loss_pct,
    )
    return packet


def decode(
    data: bytes | bytearray | memoryview, key: bytes | None = None, *, require_tag: bool | None = None
) -> StatePacket:
    """Parse and validate one packet; raise :class:`WireError` (only) for anything invalid.

    ``require_tag`` defaults to ``key is not None``: with a key, untagged packets are rejected unless
    ``require_tag=False``. A tagged packet is verified when a key is given and rejected when none is.
    """
    if not isinstance(data, bytes | bytearray | memoryview):
        raise WireError(f"packet must be bytes, got {type(data).__name__}")
    try:
        data = bytes(data)
    except (TypeError, ValueError, BufferError) as exc:  # e.g. a released or non-byte memoryview
        raise WireError(f"packet is not a readable byte buffer: {exc}") from None
    if require_tag is None:
        require_tag = key is not None
    if key is not None:
        key = _check_key(key)
    elif require_tag:
        raise WireError("a tag is required but no key was given to verify it")
    if len(data) not in (PACKET_SIZE, TAGGED_PACKET_SIZE):
        raise WireError(
            f"bad length {len(data)} (expected {PACKET_SIZE} untagged or {TAGGED_PACKET_SIZE} tagged)"
        )
    if data[0:2] != MAGIC:
        raise WireError(f"bad magic {data[0:2]!r} (expected {MAGIC!r})")
    if data[2] != VERSION:
        raise WireError(f"unsupported version {data[2]} (expected {VERSION})")
    header_flags = data[3]
    if header_flags & ~_HEADER_TAGGED:
        raise WireError(f"reserved header flag bits set: 0x{header_flags:02x}")
    tagged = bool(header_flags & _HEADER_TAGGED)
    expected_len = TAGGED_PACKET_SIZE if tagged else PACKET_SIZE
    if len(data) != expected_len:
        raise WireError(
            f"length {len(data)} does not match the tagged bit ({'tagged' if tagged else 'untagged'} "
            f"packets are {expected_len} bytes)"
        )
    if tagged:
        if key is None:
            raise WireError("packet is tagged (authenticated) but no key was given to verify it")
        body, tag = data[:PACKET_SIZE], data[PACKET_SIZE:]
        if not hmac.compare_digest(tag, _tag(key, body)):
            raise WireError("bad authentication tag (wrong key or corrupted/forged packet)")
    elif require_tag:
        raise WireError("packet is not tagged but a tag is required")
    fields = _STRUCT.unpack_from(data)
    packet = _valid_packet_or_none(fields)
    if packet is not None:
        return packet
    (_, _, _, role, sysid, slot_index, reserved8, seq, time_boot_ms, utc_us, lat_e7, lon_e7) = fields[:12]
    floats = fields[12:21]
    flags, rx_rate_hz, rx_loss_pct = fields[21:24]
    if reserved8:
        raise WireError("reserved bytes are not zero")
    if role not in Role._value2member_map_:
        raise WireError(f"unknown role {role} (1 = master, 2 = follower)")
    try:
        return StatePacket(
            sysid=sysid,
            role=Role(role),
            seq=seq,
            time_boot_ms=time_boot_ms,
            utc_us=utc_us,
            lat_e7=lat_e7,
            lon_e7=lon_e7,
            flags=flags,
            slot_index=slot_index,
            rx_rate_hz=rx_rate_hz,
            rx_loss_pct=rx_loss_pct,
            **dict(zip(_FLOAT_FIELDS, floats, strict=True)),
        )
    except ValueError as exc:
        raise WireError(f"invalid packet: {exc}") from None
