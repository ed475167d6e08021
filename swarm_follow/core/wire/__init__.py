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

Authentication: with a key (≥ 16 bytes, e.g. from :func:`key_from_bytes`) :func:`encode` sets the tagged
bit and appends a 16-byte truncated HMAC-SHA256 over header + body. :func:`decode` with a key requires and
verifies the tag (constant-time compare); ``require_tag=False`` accepts untagged packets too (rollout), but a tagged
packet is always verified, and a tagged packet without a key is rejected. The tag proves origin and
integrity; freshness comes from the tagged ``utc_us`` stamp: a receiver accepts a tagged packet only if
its stamp is newer than the last accepted from that ``(sysid, role)``, across restarts of either side
(:class:`PacketFilter` in stamped mode, as MAVLink 2 signing does with its 48-bit timestamp).

Version history: 1 the first layout; 2 ``rx_rate_hz``/``rx_loss_pct`` in the last two bytes; 3 the same
layout, with ``utc_us`` a freshness stamp that never goes backwards for a key's lifetime (a version-2
sender's wall clock could, after a restart). Versions are not mixed: a receiver rejects any other.
"""

from __future__ import annotations

from swarm_follow.core.wire.codec import (
    FLOAT_LIMITS,
    MAGIC,
    MIN_KEY_SIZE,
    PACKET_SIZE,
    RX_LOSS_UNKNOWN,
    SLOT_NONE,
    TAG_SIZE,
    TAGGED_PACKET_SIZE,
    VERSION,
    Flags,
    KeyFileError,
    Role,
    StatePacket,
    WireError,
    decode,
    encode,
)
from swarm_follow.core.wire.filter import (
    ACCEPT_REASONS,
    REJECT_REASONS,
    STREAM_WINDOW_S,
    PacketFilter,
    SenderKey,
    Verdict,
)
from swarm_follow.core.wire.keys import key_from_bytes, new_key

__all__ = [
    "ACCEPT_REASONS",
    "FLOAT_LIMITS",
    "MAGIC",
    "MIN_KEY_SIZE",
    "PACKET_SIZE",
    "REJECT_REASONS",
    "RX_LOSS_UNKNOWN",
    "SLOT_NONE",
    "STREAM_WINDOW_S",
    "TAGGED_PACKET_SIZE",
    "TAG_SIZE",
    "VERSION",
    "Flags",
    "KeyFileError",
    "PacketFilter",
    "Role",
    "SenderKey",
    "StatePacket",
    "Verdict",
    "WireError",
    "decode",
    "encode",
    "key_from_bytes",
    "new_key",
]
