"""The plausibility gate on master packets: what no copter can do is refused, key or not.

A packet that decodes, carries the master's sysid and a fresh sequence can still describe a flight no
copter flies: a forged master 5,000 km north, or 500 m/s (inside the wire's limits). The gate checks every
master packet *before* the freshness filter (so a refused forgery cannot take over the sequence either)
against :class:`PlausibilityLimits`:

* ``implausible_speed``: |velocity| above ``max_speed_m_s`` (30 m/s: above ArduCopter's WPNAV_SPEED
  ceiling of 20 m/s and a sport copter's dash) or |acceleration| (when the packet carries one) above
  ``max_accel_m_s2`` (20 m/s², ~2 g: ArduCopter's lean-angle limit ANGLE_MAX 45° gives g·tan 45° ≈ 9.8);
* ``implausible_jump``: the distance (3-D) from the last accepted master packet above
  ``max_speed_m_s · Δt + position_margin_m`` (15 m of GPS noise and glitches), Δt the *receiver's* time
  between the two (a sender cannot make a jump look slow); or a velocity change above
  ``max_accel_m_s2 · Δt + speed_margin_m_s`` (5 m/s);
* ``far_from_home``: more than ``max_home_distance_m`` (10 km) from the swarm's home (the follower's own
  home, or its position before it has one).

Each refusal is counted by reason. ``hold_after`` refusals (5) within ``hold_window_s`` (5 s) put the gate
in quarantine: every master packet is refused (``quarantine``) until ``quarantine_s`` (5 s) pass without an
implausible one, so the follower holds (its lost-master failsafe counts from the last accepted packet) and
lands if that lasts. A genuine master that really moved (a GPS reset) passes again once ``Δt`` makes the
jump possible. Pure code: times are given, nothing is read from a clock.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

from swarm_follow.core import wire

_EARTH_RADIUS_M = 6_371_008.8

REASONS = ("implausible_speed", "implausible_jump", "far_from_home", "quarantine")


@dataclass(frozen=True)
class PlausibilityLimits:
    """What a master copter can do (see the module docstring for each bound)."""

    max_speed_m_s: float = 30.0
    max_accel_m_s2: float = 20.0
    position_margin_m: float = 15.0
    speed_margin_m_s: float = 5.0
    max_home_distance_m: float = 10_000.0
    hold_after: int = 5
    hold_window_s: float = 5.0
    quarantine_s: float = 5.0

    def __post_init__(self) -> None:
        for name in ("max_speed_m_s", "max_accel_m_s2", "max_home_distance_m", "hold_window_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be > 0, got {value!r}")
        for name in ("position_margin_m", "speed_margin_m_s", "quarantine_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be ≥ 0, got {value!r}")
        if self.hold_after < 1:
            raise ValueError(f"hold_after must be ≥ 1, got {self.hold_after!r}")


@dataclass
class _Reference:
    time_s: float
    lat_deg: float
    lon_deg: float
    alt_m: float
    vel: tuple[float, float, float]


@dataclass
class PlausibilityGate:
    """Checks master packets against :class:`PlausibilityLimits` (module docstring)."""

    limits: PlausibilityLimits = field(default_factory=PlausibilityLimits)
    counters: dict[str, int] = field(default_factory=lambda: dict.fromkeys(REASONS, 0))
    quarantines: int = 0
    """How many times repeated refusals put the gate in quarantine."""
    _last: _Reference | None = None
    _refusals_s: deque[float] = field(default_factory=deque)
    _quarantine_until_s: float = -math.inf

    def check(self, packet: wire.StatePacket, now_s: float, home: tuple[float, float] | None) -> str | None:
        """None if ``packet`` is plausible, else the reason it is refused (counted). Does not accept it:
        call :meth:`accepted` once the freshness filter has accepted it too."""
        reason = self._reason(packet, now_s, home)
        if reason is None:
            if now_s < self._quarantine_until_s:
                reason = "quarantine"
        else:
            limits = self.limits
            refusals = self._refusals_s
            refusals.append(now_s)
            while refusals and refusals[0] < now_s - limits.hold_window_s:
                refusals.popleft()
            if now_s < self._quarantine_until_s or len(refusals) >= limits.hold_after:
                if now_s >= self._quarantine_until_s:
                    self.quarantines += 1
                self._quarantine_until_s = now_s + limits.quarantine_s
        if reason is not None:
            self.counters[reason] += 1
        return reason

    def in_quarantine(self, now_s: float) -> bool:
        return now_s < self._quarantine_until_s

    def accepted(self, packet: wire.StatePacket, now_s: float) -> None:
        """Make ``packet`` the reference of the next jump check."""
        self._last = _Reference(
            now_s, packet.lat_deg, packet.lon_deg, packet.alt_rel_m,
            (packet.vel_n_m_s, packet.vel_e_m_s, packet.vel_d_m_s),
        )  # fmt: skip

    def _reason(self, packet: wire.StatePacket, now_s: float, home: tuple[float, float] | None) -> str | None:
        limits = self.limits
        vel = (packet.vel_n_m_s, packet.vel_e_m_s, packet.vel_d_m_s)
        if math.hypot(*vel) > limits.max_speed_m_s:
            return "implausible_speed"
        if packet.has_accel and math.hypot(packet.acc_n_m_s2, packet.acc_e_m_s2, packet.acc_d_m_s2) > (
            limits.max_accel_m_s2
        ):
            return "implausible_speed"
        far_m = limits.max_home_distance_m
        if home is not None and _distance_m(home[0], home[1], packet.lat_deg, packet.lon_deg) > far_m:
            return "far_from_home"
        last = self._last
        if last is not None:
            dt_s = max(0.0, now_s - last.time_s)
            horizontal_m = _distance_m(last.lat_deg, last.lon_deg, packet.lat_deg, packet.lon_deg)
            jump_m = math.hypot(horizontal_m, packet.alt_rel_m - last.alt_m)
            if jump_m > limits.max_speed_m_s * dt_s + limits.position_margin_m:
                return "implausible_jump"
            dv = math.hypot(*(a - b for a, b in zip(vel, last.vel, strict=True)))
            if dv > limits.max_accel_m_s2 * dt_s + limits.speed_margin_m_s:
                return "implausible_jump"
        return None


def _distance_m(lat1_deg: float, lon1_deg: float, lat2_deg: float, lon2_deg: float) -> float:
    """Great-circle distance (haversine, mean Earth radius): scalar and fast, for every packet of a flood
    (within 0.5 % of the WGS84 distance, far below the gate's margins)."""
    phi1, phi2 = math.radians(lat1_deg), math.radians(lat2_deg)
    h = (
        math.sin((phi2 - phi1) / 2) ** 2
        + math.cos(phi1) * math.cos(phi2) * math.sin(math.radians(lon2_deg - lon1_deg) / 2) ** 2
    )
    return 2 * _EARTH_RADIUS_M * math.asin(min(1.0, math.sqrt(h)))
