"""The receiver's per-sender freshness filter (duplicates, replays, reordering, restarts, age, sysid
collisions), applied after decoding."""

from __future__ import annotations

import math
from dataclasses import dataclass

from swarm_follow.core.wire.codec import Role, StatePacket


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


_VERDICTS: dict[tuple[bool, str, bool], Verdict] = {}
"""Every verdict given so far, given again (a verdict is immutable; a receiver gives a handful, per packet)."""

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
        roles = self._roles.get(packet.sysid)
        if roles is None:
            roles = self._roles[packet.sysid] = set()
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
        verdict = _VERDICTS.get((accepted, reason, collision))
        if verdict is None:
            verdict = _VERDICTS[accepted, reason, collision] = Verdict(accepted, reason, collision)
        return verdict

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
