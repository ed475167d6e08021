"""A jerk-limited straight leg from rest to rest: the shape of ArduCopter's AC_WPNav S-curves.

AC_WPNav plans each leg with ``SCurve`` (``AP_Math/SCurve.cpp``): the jerk ramps up to ``WPNAV_JERK``,
holds, ramps down, so the acceleration rises to at most ``WPNAV_ACCEL``, the speed to at most the leg's
speed, and the leg ends at rest exactly at its destination. ArduPilot's jerk segments are raised cosines
whose rise time is the attitude controller's ATC_INPUT_TC (0.15 s, short beside the seconds a leg's
acceleration takes at 1 m/s³); here they are constant-jerk segments (the classic double-S profile)::

    jerk:  +J (t_j)  0 (t_a)  −J (t_j)  0 (t_cruise)  −J (t_j)  0 (t_a)  +J (t_j)
    a_peak = min(A, √(v_peak·J)),  t_j = a_peak / J,  t_a = v_peak / a_peak − t_j

with ``v_peak`` the highest speed ≤ V whose acceleration and deceleration fit in the leg (bisection on
the accelerating distance ``v_peak·(2 t_j + t_a)/2``). Pure: :meth:`StraightSCurve.at` evaluates the
distance, speed and acceleration along the leg at a time since its start.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field


def _accel_phase(speed_m_s: float, jerk_m_s3: float, accel_m_s2: float) -> tuple[float, float, float]:
    """(t_j, t_a, distance) of a jerk-limited acceleration from rest to ``speed_m_s``."""
    a_peak = min(accel_m_s2, math.sqrt(speed_m_s * jerk_m_s3))
    t_j = a_peak / jerk_m_s3
    t_a = max(0.0, speed_m_s / a_peak - t_j) if a_peak > 0.0 else 0.0
    return t_j, t_a, speed_m_s * (2.0 * t_j + t_a) / 2.0


@dataclass(frozen=True)
class StraightSCurve:
    """Rest-to-rest motion over ``length_m`` with jerk ``jerk_m_s3``, acceleration ``accel_m_s2`` and speed
    ``speed_m_s`` limits (all > 0; a zero length is a leg that is over at once)."""

    length_m: float
    jerk_m_s3: float
    accel_m_s2: float
    speed_m_s: float
    _segments: tuple[tuple[float, float, float, float, float], ...] = field(init=False, repr=False)
    """(start time, jerk, distance, speed, acceleration at the start) of each constant-jerk segment."""

    def __post_init__(self) -> None:
        for name in ("jerk_m_s3", "accel_m_s2", "speed_m_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be > 0, got {value}")
        if not (math.isfinite(self.length_m) and self.length_m >= 0.0):
            raise ValueError(f"length_m must be >= 0, got {self.length_m}")
        lo, hi = 0.0, self.speed_m_s
        if 2.0 * _accel_phase(hi, self.jerk_m_s3, self.accel_m_s2)[2] > self.length_m:
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                if 2.0 * _accel_phase(mid, self.jerk_m_s3, self.accel_m_s2)[2] > self.length_m:
                    hi = mid
                else:
                    lo = mid
            peak = lo
        else:
            peak = hi
        t_j, t_a, d_accel = _accel_phase(peak, self.jerk_m_s3, self.accel_m_s2) if peak > 0 else (0, 0, 0)
        t_cruise = (self.length_m - 2.0 * d_accel) / peak if peak > 0.0 else 0.0
        j = self.jerk_m_s3
        plan = [(t_j, j), (t_a, 0.0), (t_j, -j), (max(t_cruise, 0.0), 0.0), (t_j, -j), (t_a, 0.0), (t_j, j)]
        segments = []
        t = s = v = a = 0.0
        for duration, jerk in plan:
            segments.append((t, jerk, s, v, a))
            s += v * duration + a * duration**2 / 2.0 + jerk * duration**3 / 6.0
            v += a * duration + jerk * duration**2 / 2.0
            a += jerk * duration
            t += duration
        segments.append((t, 0.0, self.length_m, 0.0, 0.0))
        object.__setattr__(self, "_segments", tuple(segments))

    @property
    def duration_s(self) -> float:
        return self._segments[-1][0]

    @property
    def peak_speed_m_s(self) -> float:
        return max(seg[3] for seg in self._segments)

    @property
    def accel_end_s(self) -> float:
        """When the acceleration phase ends (the cruise begins): SCurve's ``time_accel_end``."""
        return self._segments[3][0]

    @property
    def decel_start_s(self) -> float:
        """When the deceleration phase begins (the cruise ends): SCurve's ``time_decel_start``."""
        return self._segments[4][0]

    def at(self, t_s: float) -> tuple[float, float, float]:
        """(distance m, speed m/s, acceleration m/s²) along the leg ``t_s`` after its start."""
        if t_s >= self.duration_s:
            return self.length_m, 0.0, 0.0
        if t_s <= 0.0:
            return 0.0, 0.0, 0.0
        start, jerk, s, v, a = next(seg for seg in reversed(self._segments) if seg[0] <= t_s)
        d = t_s - start
        return (
            s + v * d + a * d * d / 2.0 + jerk * d**3 / 6.0,
            v + a * d + jerk * d * d / 2.0,
            a + jerk * d,
        )


def kinematic_limit(
    unit: tuple[float, float, float], limit_h: float, limit_up: float, limit_down: float
) -> float:
    """The largest magnitude along the unit NED direction ``unit`` that keeps its horizontal part within
    ``limit_h`` and its vertical part within ``limit_up`` (climbing) or ``limit_down`` (descending), as
    AP_Math's ``kinematic_limit`` bounds an S-curve leg's speed and acceleration."""
    horizontal = math.hypot(unit[0], unit[1])
    limit = limit_h / horizontal if horizontal > 1e-9 else math.inf
    if unit[2] < -1e-9:
        limit = min(limit, limit_up / -unit[2])
    elif unit[2] > 1e-9:
        limit = min(limit, limit_down / unit[2])
    return limit if math.isfinite(limit) else limit_h


@dataclass(frozen=True)
class WaypointLeg:
    """One straight S-curve leg of a mission, in NED, started at ``start_s`` (simulation time)."""

    origin: tuple[float, float, float]
    destination: tuple[float, float, float]
    start_s: float
    curve: StraightSCurve
    speed_limit_m_s: float
    """The leg's planned speed limit (SCurve's ``vel_max``, which the corner test compares against)."""

    @classmethod
    def plan(
        cls,
        origin: tuple[float, float, float],
        destination: tuple[float, float, float],
        start_s: float,
        *,
        jerk_m_s3: float,
        accel_h_m_s2: float,
        accel_z_m_s2: float,
        speed_h_m_s: float,
        speed_up_m_s: float,
        speed_down_m_s: float,
    ) -> WaypointLeg:
        length_m = math.dist(origin, destination)
        unit = cls._unit_of(origin, destination, length_m)
        speed = max(kinematic_limit(unit, speed_h_m_s, speed_up_m_s, speed_down_m_s), 0.1)
        accel = max(kinematic_limit(unit, accel_h_m_s2, accel_z_m_s2, accel_z_m_s2), 0.1)
        curve = StraightSCurve(length_m, max(jerk_m_s3, 0.1), accel, speed)
        return cls(origin, destination, start_s, curve, speed)

    @staticmethod
    def _unit_of(
        origin: tuple[float, float, float], destination: tuple[float, float, float], length_m: float
    ) -> tuple[float, float, float]:
        if length_m <= 0.0:
            return (0.0, 0.0, 0.0)
        return (
            (destination[0] - origin[0]) / length_m,
            (destination[1] - origin[1]) / length_m,
            (destination[2] - origin[2]) / length_m,
        )

    @property
    def unit(self) -> tuple[float, float, float]:
        return self._unit_of(self.origin, self.destination, self.curve.length_m)

    def elapsed_s(self, time_s: float) -> float:
        return time_s - self.start_s

    def remaining_s(self, time_s: float) -> float:
        return max(self.curve.duration_s - self.elapsed_s(time_s), 0.0)

    def finished(self, time_s: float) -> bool:
        return self.elapsed_s(time_s) >= self.curve.duration_s

    def along(self, elapsed_s: float) -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
        """(displacement from the origin, velocity, acceleration) ``elapsed_s`` into the leg."""
        dist, speed, accel = self.curve.at(elapsed_s)
        u = self.unit
        return tuple(c * dist for c in u), tuple(c * speed for c in u), tuple(c * accel for c in u)


def corner_begins(
    this: WaypointLeg,
    following: WaypointLeg,
    time_s: float,
    *,
    radius_m: float,
    accel_corner_m_s2: float,
    accel_z_m_s2: float,
) -> bool:
    """Whether the next leg starts now, blended into this one's end (SCurve's
    ``advance_target_along_track`` for a fast waypoint, ``AP_Math/SCurve.cpp``): this leg is decelerating,
    it ends before the next one's acceleration does, and at the blended turn's midpoint (half the remaining
    time from now) the position is within the waypoint radius, the speed below both legs' limits, the
    horizontal acceleration below the corner acceleration and the vertical below the vertical limit."""
    elapsed = this.elapsed_s(time_s)
    remaining = this.remaining_s(time_s)
    if elapsed < this.curve.decel_start_s or remaining > following.curve.accel_end_s:
        return False
    d1, v1, a1 = this.along(elapsed + 0.5 * remaining)
    d2, v2, a2 = following.along(0.5 * remaining)
    to_go = [this.destination[i] - this.origin[i] - d1[i] for i in range(3)]
    pos = [d2[i] - to_go[i] for i in range(3)]
    vel = [v1[i] + v2[i] for i in range(3)]
    acc = [a1[i] + a2[i] for i in range(3)]
    return (
        math.sqrt(sum(c * c for c in pos)) < radius_m
        and math.sqrt(sum(c * c for c in vel)) < min(this.speed_limit_m_s, following.speed_limit_m_s)
        and math.hypot(acc[0], acc[1]) < accel_corner_m_s2
        and abs(acc[2]) < accel_z_m_s2
    )


__all__ = ["StraightSCurve", "WaypointLeg", "corner_begins", "kinematic_limit"]
