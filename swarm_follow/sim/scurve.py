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


__all__ = ["StraightSCurve"]
