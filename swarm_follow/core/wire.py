"""The state packet the master broadcasts (and followers broadcast too, with role FOLLOWER, for separation).

Pure code: no sockets, no clocks. :func:`encode` turns a validated :class:`StatePacket` into bytes,
:func:`decode` turns *any* bytes into a :class:`StatePacket` or raises :class:`WireError` (and nothing else).
:class:`PacketFilter` is the small stateful check a receiver applies after decoding, per ``(sysid, role)``
(duplicates, replays, freshness stamps, age, sysid collisions).

Byte layout (version 3, little-endian ``struct`` format ``<2sBBBBBB I I Q i i 9f H B B``)
---------------------------------------------------------------------------------------------

======  ====  =======  ======================  ===========================================================
offset  size  type     field                   unit / meaning
======  ====  =======  ======================  ===========================================================
0       2     bytes    magic                   ``b"SF"``
2       1     uint8    version                 ``3`` (:data:`VERSION`; any other is rejected)
3       1     uint8    header_flags            bit 0 = tagged (a 16-byte HMAC tag follows the body);
                                               bits 1..7 reserved, must be 0
4       1     uint8    role                    1 = master, 2 = follower (:class:`Role`)
5       1     uint8    sysid                   sender's MAVLink system id, 1..255
6       1     uint8    slot_index              follower's formation slot, 255 = none
7       1     uint8    reserved                must be 0
8       4     uint32   seq                     sender's packet counter (+1 per packet)
12      4     uint32   time_boot_ms            ms, the sender *vehicle's* boot clock
16      8     uint64   utc_us                  µs since the Unix epoch: the sender's freshness stamp,
                                               its UTC clock but strictly above every stamp it sent
                                               before, across restarts (:mod:`~swarm_follow.freshness`)
24      4     int32    lat_e7                  1e-7 deg, |lat_e7| ≤ 900000000
28      4     int32    lon_e7                  1e-7 deg, |lon_e7| ≤ 1800000000
32      4     float32  alt_rel_m               m above home (positive up)
36      4     float32  vel_n_m_s               m/s, NED north
40      4     float32  vel_e_m_s               m/s, NED east
44      4     float32  vel_d_m_s               m/s, NED down
48      4     float32  heading_rad             rad, compass heading (0 = north, +clockwise)
52      4     float32  heading_rate_rad_s      rad/s
56      4     float32  acc_n_m_s2              m/s², NED (0 unless ACCEL_VALID)
60      4     float32  acc_e_m_s2              m/s², NED (0 unless ACCEL_VALID)
64      4     float32  acc_d_m_s2              m/s², NED (0 unless ACCEL_VALID)
68      2     uint16   flags                   :class:`Flags`; bits 7..15 reserved, must be 0
70      1     uint8    rx_rate_hz              followers: master packets per second they receive (rounded,
                                               capped at 255); 0 for a master
71      1     uint8    rx_loss_pct             followers: % of the master's packets they miss (sequence gaps
                                               over the last 5 s), 0..100; 255 = unknown
72      16    bytes    tag (only if tagged)    HMAC-SHA256(key, bytes 0..71) truncated to 16 bytes
======  ====  =======  ======================  ===========================================================

So a packet is exactly :data:`PACKET_SIZE` = 72 bytes untagged or :data:`TAGGED_PACKET_SIZE` = 88 bytes
tagged; any other length is rejected. Flag bits (:class:`Flags`): 0 LAND_REQUESTED, 1 ACCEL_VALID, 2 ARMED,
3 IN_SLOT, 4 HOLDING (lost master, holding), 5 LANDING, 6 MISSION_DONE (the master finished its flight).

Floats travel as float32: a decoded value equals the sent value cast to float32 (about 7 significant
digits: 1 mm at 10 km, 1e-7 rad on a heading). Besides being finite, every float must lie within a generous
physical bound (:data:`FLOAT_LIMITS`, e.g. |velocity| ≤ 500 m/s): a packet outside them cannot be built
and is rejected on decoding. The bounds are integers, exact in float32, so a value inside them stays inside
after the float32 cast (rounding is monotone) and round trips always decode.

Authentication: with a key (≥ 16 bytes, e.g. from :func:`load_key`) :func:`encode` sets the tagged bit and
appends a 16-byte truncated HMAC-SHA256 over header + body. :func:`decode` with a key requires and verifies
the tag (constant-time compare); ``require_tag=False`` accepts untagged packets too (rollout), but a tagged
packet is always verified, and a tagged packet without a key is rejected. The tag proves origin and
integrity; freshness comes from the tagged ``utc_us`` stamp: a receiver accepts a tagged packet only if
its stamp is newer than the last accepted from that ``(sysid, role)``, across restarts of either side
(:class:`PacketFilter` in stamped mode, as MAVLink 2 signing does with its 48-bit timestamp).

Version history: 1 the first layout; 2 ``rx_rate_hz``/``rx_loss_pct`` in the last two bytes; 3 the same
layout, with ``utc_us`` a freshness stamp that never goes backwards for a key's lifetime (a version-2
sender's wall clock could, after a restart). Versions are not mixed: a receiver rejects any other.
"""

from __future__ import annotations

import hashlib
import hmac
import math
import os
import secrets
import stat
import string
import struct
from dataclasses import dataclass, field
from enum import IntEnum, IntFlag

__all__ = [
    "FLOAT_LIMITS",
    "MAGIC",
    "PACKET_SIZE",
    "SLOT_NONE",
    "TAGGED_PACKET_SIZE",
    "TAG_SIZE",
    "VERSION",
    "Flags",
    "KeyFileError",
    "PacketFilter",
    "Role",
    "StatePacket",
    "Verdict",
    "WireError",
    "decode",
    "encode",
    "load_key",
    "new_key",
]

MAGIC = b"SF"
VERSION = 3
"""Version 2 gave the last two bytes (reserved in version 1) to ``rx_rate_hz``/``rx_loss_pct``; version 3
(same layout) made ``utc_us`` the sender's freshness stamp, strictly increasing across restarts."""
TAG_SIZE = 16
MIN_KEY_SIZE = 16
MAX_KEY_FILE_BYTES = 4096
"""A key file larger than this (4 KiB) is refused."""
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
    """Raised by :func:`load_key` for a missing, unreadable or too short key file."""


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


def new_key() -> bytes:
    """A fresh random 32-byte key (write it with ``path.write_text(key.hex())``)."""
    return secrets.token_bytes(32)


def load_key(path: str | os.PathLike[str]) -> bytes:
    """Read a shared key file: hex text (whitespace ignored) or, if not hex, the raw bytes; ≥ 16 bytes.

    Raises :class:`KeyFileError` for a missing/unreadable file, anything but a regular file (a FIFO would
    block, ``/dev/zero`` never end), a file over :data:`MAX_KEY_FILE_BYTES` or a key shorter than 16 bytes.
    """
    name = os.fspath(path)
    try:
        info = os.stat(path)
        if not stat.S_ISREG(info.st_mode):
            raise KeyFileError(f"key file {name!r} is not a regular file")
        if info.st_size > MAX_KEY_FILE_BYTES:
            raise KeyFileError(
                f"key file {name!r} is {info.st_size} bytes; at most {MAX_KEY_FILE_BYTES} allowed"
            )
        with open(path, "rb") as handle:
            raw = handle.read(MAX_KEY_FILE_BYTES + 1)
    except OSError as exc:
        raise KeyFileError(f"cannot read key file {name!r}: {exc.strerror or exc}") from None
    if len(raw) > MAX_KEY_FILE_BYTES:  # grew after the stat
        raise KeyFileError(f"key file {name!r} is over {MAX_KEY_FILE_BYTES} bytes")
    text = b"".join(raw.split())
    hexdigits = string.hexdigits.encode()
    if text and len(text) % 2 == 0 and all(c in hexdigits for c in text):
        key = bytes.fromhex(text.decode("ascii"))
        kind = "hex"
    else:
        key = raw
        kind = "raw"
    if len(key) < MIN_KEY_SIZE:
        raise KeyFileError(
            f"key file {os.fspath(path)!r} holds a {len(key)}-byte {kind} key; at least {MIN_KEY_SIZE} "
            f"bytes ({2 * MIN_KEY_SIZE} hex digits) are required"
        )
    return key


@dataclass(frozen=True)
class Verdict:
    """Result of :meth:`PacketFilter.check`; truthy when accepted. ``reason`` is a counter name.

    ``collision`` is True on the first packet that shows a sysid in a second role (two vehicles with one
    MAVLink system id, e.g. a second copter left on the default ``MAV_SYSID`` 1): report it.
    """

    accepted: bool
    reason: str
    collision: bool = False

    def __bool__(self) -> bool:
        return self.accepted


SenderKey = tuple[int, int]
"""A sender as :class:`PacketFilter` tracks it: ``(sysid, role)``."""


@dataclass
class _SenderState:
    seq: int
    time_boot_ms: int
    last_accept_us: int | None
    stamp_us: int
    """The last accepted packet's ``utc_us`` (the freshness stamp in stamped mode)."""


ACCEPT_REASONS = ("accepted", "new_sender", "restart")
REJECT_REASONS = ("duplicate", "out_of_order", "replay", "time_backwards", "too_old", "from_future")

STREAM_WINDOW_S = 10.0
"""Stamped mode: a sender neither heard nor remembered is accepted only if its stamp is within this many
seconds of the receiver's clock; every sender's stamp may lead the receiver's clock by at most this much."""


class PacketFilter:
    """Per-sender freshness filter: duplicates, replays, reordering, restarts and age.

    Senders are told apart by ``(sysid, role)``: a master and a follower that share a sysid (a sysid
    collision) each keep their own history, so neither locks the other out; the first packet that shows a
    sysid in a second role is flagged (``Verdict.collision``, :attr:`collisions`).

    **Stamped mode** (``stamped=True``, for authenticated traffic: the tag makes ``utc_us`` unforgeable).
    Every sender's ``utc_us`` is its freshness stamp, strictly increasing for the key's whole lifetime,
    across node restarts and vehicle reboots (see :mod:`swarm_follow.freshness`; MAVLink 2 signing's
    timestamp rule). A packet is accepted only if its stamp is newer than the last one accepted from that
    sender; there is no restart exemption. Per sender, with ``back_us`` = last accepted stamp − packet's:

    * ``back_us == 0`` is a ``duplicate``; ``0 < back_us ≤ reorder_window_s`` ``out_of_order`` (a late
      datagram, older than what the receiver has: dropped); beyond that a ``replay``;
    * a packet stamped more than ``stream_window_s`` ahead of the receiver's clock ``now_utc_us`` is
      ``from_future``;
    * a sender with no history (neither heard nor in ``remembered``) is accepted (``new_sender``) only if
      its stamp is within ``stream_window_s`` of ``now_utc_us``; older is ``too_old``. With the receiver's
      memory persisted across its own restarts (``remembered``), a recording is refused however long ago
      it was made; without it, replays are refused once they are ``stream_window_s`` old.

    The tolerance is therefore: none for a sender already heard (strictly newer only), ± ``stream_window_s``
    (default :data:`STREAM_WINDOW_S`, 10 s) of clock agreement for a sender never heard.

    **Legacy mode** (``stamped=False``, unauthenticated traffic, where anyone can forge any field anyway).
    An honest sender's ``seq`` rises by one per packet and its ``time_boot_ms`` (the vehicle clock) never
    goes backwards, except when the node process restarts (seq starts again, vehicle time moves on) or the
    vehicle reboots (vehicle time starts again, after seconds of silence). Rules, per sender,
    after the optional age check, with ``back_ms`` = last accepted ``time_boot_ms`` − packet's:

    * the first packet of a sender is accepted (``new_sender``);
    * ``seq == last`` is a ``duplicate``;
    * vehicle clock went back (``back_ms > boot_jitter_ms``):
      - a *vehicle reboot*, accepted and re-based (``restart``), if ``back_ms > restart_boot_drop_ms`` and
        no packet of the sender has been accepted for ``restart_silence_s`` (measured on ``now_utc_us``);
      - else, with ``seq < last``: ``out_of_order`` within ``reorder_window`` of the last seq (a late
        packet, older than what the receiver has), ``replay`` beyond it;
      - else (``seq > last`` with an older vehicle time) ``time_backwards``;
    * ``seq > last`` is accepted (``accepted``); gaps (lost packets) are fine;
    * ``seq < last`` with a *newer* vehicle time is a node process restart (``restart``); with the same
      vehicle time it is ``out_of_order`` or ``replay`` as above.

    Age (``max_age_s``, None = off): ``now_utc_us - packet.utc_us > max_age_s`` is ``too_old``; a packet
    stamped more than ``max_future_s`` ahead of ``now_utc_us`` is ``from_future``. In legacy mode a replay
    of a previous boot's traffic after a silence cannot be told from a reboot: authenticate (stamped mode).
    uint32 ``seq`` wrap-around (2.7 years at 50 Hz) is not handled.

    Rejected packets never change the state. ``counters`` counts every reason (accepted and rejected);
    :attr:`last_reason` holds the latest.
    """

    def __init__(
        self,
        *,
        stamped: bool = False,
        stream_window_s: float = STREAM_WINDOW_S,
        reorder_window_s: float = 0.5,
        remembered: dict[SenderKey, int] | None = None,
        max_age_s: float | None = None,
        max_future_s: float = 1.0,
        reorder_window: int = 64,
        boot_jitter_ms: int = 50,
        restart_boot_drop_ms: int = 10_000,
        restart_silence_s: float = 2.0,
    ) -> None:
        if max_age_s is not None and not (math.isfinite(max_age_s) and max_age_s > 0):
            raise ValueError(f"max_age_s must be > 0 or None, got {max_age_s}")
        if not (math.isfinite(max_future_s) and max_future_s >= 0):
            raise ValueError(f"max_future_s must be ≥ 0, got {max_future_s}")
        if not (math.isfinite(stream_window_s) and stream_window_s > 0):
            raise ValueError(f"stream_window_s must be > 0, got {stream_window_s}")
        if not (math.isfinite(reorder_window_s) and reorder_window_s >= 0):
            raise ValueError(f"reorder_window_s must be ≥ 0, got {reorder_window_s}")
        if reorder_window < 0:
            raise ValueError(f"reorder_window must be ≥ 0, got {reorder_window}")
        if not 0 <= boot_jitter_ms <= restart_boot_drop_ms:
            raise ValueError("need 0 ≤ boot_jitter_ms ≤ restart_boot_drop_ms")
        self.stamped = stamped
        self.stream_window_s = stream_window_s
        self.reorder_window_s = reorder_window_s
        self.max_age_s = max_age_s
        self.max_future_s = max_future_s
        self.reorder_window = reorder_window
        self.boot_jitter_ms = boot_jitter_ms
        self.restart_boot_drop_ms = restart_boot_drop_ms
        self.restart_silence_s = restart_silence_s
        self.counters: dict[str, int] = dict.fromkeys(ACCEPT_REASONS + REJECT_REASONS, 0)
        self.last_reason: str | None = None
        self.collisions: set[int] = set()
        """Sysids heard in both roles."""
        self._senders: dict[SenderKey, _SenderState] = {}
        self._roles: dict[int, set[int]] = {}
        for (sysid, role), stamp_us in (remembered or {}).items():
            self._senders[(int(sysid), int(role))] = _SenderState(-1, 0, None, int(stamp_us))

    def accept(self, packet: StatePacket, now_utc_us: int | None = None) -> bool:
        """True if ``packet`` is fresh; see :meth:`check` (the reason is in :attr:`last_reason`)."""
        return self.check(packet, now_utc_us).accepted

    def check(self, packet: StatePacket, now_utc_us: int | None = None) -> Verdict:
        """Classify ``packet`` against the sender's history and update it if accepted.

        ``now_utc_us`` is the receiver's wall clock (µs since the epoch); required in stamped mode and when
        ``max_age_s`` is set, and used (when given) for the legacy reboot silence rule.
        """
        if (self.stamped or self.max_age_s is not None) and now_utc_us is None:
            raise ValueError("now_utc_us is required in stamped mode and when max_age_s is set")
        if self.max_age_s is not None:
            assert now_utc_us is not None
            age_us = now_utc_us - packet.utc_us
            if age_us > self.max_age_s * 1e6:
                return self._verdict(False, "too_old")
            if -age_us > self.max_future_s * 1e6:
                return self._verdict(False, "from_future")
        key = (packet.sysid, int(packet.role))
        state = self._senders.get(key)
        if self.stamped:
            assert now_utc_us is not None
            reason = self._stamped_reason(packet, state, now_utc_us)
        elif state is None:
            reason = "new_sender"
        else:
            reason = self._legacy_reason(packet, state, now_utc_us)
        if reason not in ACCEPT_REASONS:
            return self._verdict(False, reason)
        if state is None:
            state = self._senders[key] = _SenderState(packet.seq, packet.time_boot_ms, now_utc_us, 0)
        state.seq = packet.seq
        state.time_boot_ms = packet.time_boot_ms
        state.last_accept_us = now_utc_us
        state.stamp_us = packet.utc_us
        roles = self._roles.setdefault(packet.sysid, set())
        collision = bool(roles) and key[1] not in roles and packet.sysid not in self.collisions
        roles.add(key[1])
        if collision:
            self.collisions.add(packet.sysid)
        return self._verdict(True, reason, collision)

    def _stamped_reason(self, packet: StatePacket, state: _SenderState | None, now_us: int) -> str:
        window_us = self.stream_window_s * 1e6
        if packet.utc_us - now_us > window_us:
            return "from_future"
        if state is None:
            return "too_old" if now_us - packet.utc_us > window_us else "new_sender"
        back_us = state.stamp_us - packet.utc_us
        if back_us < 0:
            return "accepted"
        if back_us == 0:
            return "duplicate"
        return "out_of_order" if back_us <= self.reorder_window_s * 1e6 else "replay"

    def _legacy_reason(self, packet: StatePacket, state: _SenderState, now_utc_us: int | None) -> str:
        if packet.seq == state.seq:
            return "duplicate"
        back_ms = state.time_boot_ms - packet.time_boot_ms
        if back_ms > self.boot_jitter_ms:
            if back_ms > self.restart_boot_drop_ms and self._silent(state, now_utc_us):
                return "restart"
            if packet.seq < state.seq:
                return self._late_kind(packet, state)
            return "time_backwards"
        if packet.seq > state.seq:
            return "accepted"
        if packet.time_boot_ms > state.time_boot_ms:
            return "restart"
        return self._late_kind(packet, state)

    def _late_kind(self, packet: StatePacket, state: _SenderState) -> str:
        return "out_of_order" if state.seq - packet.seq <= self.reorder_window else "replay"

    def _silent(self, state: _SenderState, now_utc_us: int | None) -> bool:
        if now_utc_us is None or state.last_accept_us is None:
            return False
        return now_utc_us - state.last_accept_us >= self.restart_silence_s * 1e6

    def _verdict(self, accepted: bool, reason: str, collision: bool = False) -> Verdict:
        self.counters[reason] += 1
        self.last_reason = reason
        return Verdict(accepted, reason, collision)

    def forget(self, sysid: int, role: Role | None = None) -> None:
        """Drop the history of one sender, or of both roles of ``sysid`` (next packet: ``new_sender``)."""
        for key in [k for k in self._senders if k[0] == sysid and (role is None or k[1] == role)]:
            del self._senders[key]

    def last_seq(self, sysid: int, role: Role = Role.MASTER) -> int | None:
        """The last accepted seq of ``(sysid, role)`` (None if never heard in this run)."""
        state = self._senders.get((sysid, int(role)))
        return None if state is None or state.seq < 0 else state.seq

    def stamps(self) -> dict[SenderKey, int]:
        """The last accepted stamp (``utc_us``) per ``(sysid, role)``: what a receiver persists."""
        return {key: state.stamp_us for key, state in self._senders.items()}
