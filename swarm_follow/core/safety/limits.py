"""Limits on a velocity command: speed caps, acceleration cap, altitude floor, fence ceiling and cylinder."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from swarm_follow.core.safety.config import (
    _EPS,
    FenceBreach,
    Intervention,
    SafetyConfig,
    _delta,
    _finite,
    _home,
    _vec3,
    brake_speed,
)

__all__ = ["limit_command"]


def _floats3(v: np.ndarray) -> tuple[float, float, float]:
    n, e, d = v.tolist()
    return n, e, d


def _speed_scale(v_n: float, v_e: float, v_d: float, config: SafetyConfig) -> float:
    """The factor (≤ 1) that brings a velocity within the speed caps, its direction kept."""
    scale = 1.0
    speed_h = math.hypot(v_n, v_e)
    if speed_h > config.max_speed_h_m_s:
        scale = config.max_speed_h_m_s / speed_h
    if v_d > config.max_speed_down_m_s:
        scale = min(scale, config.max_speed_down_m_s / v_d)
    if -v_d > config.max_speed_up_m_s:
        scale = min(scale, config.max_speed_up_m_s / -v_d)
    return scale


def _cap_speed(v: np.ndarray, config: SafetyConfig) -> np.ndarray:
    scale = _speed_scale(*_floats3(v), config)
    return v * scale if scale < 1.0 else v


def _cap_speed_noted(v: np.ndarray, config: SafetyConfig, out: list[Intervention]) -> np.ndarray:
    """:func:`_cap_speed`, noting a ``speed_cap`` intervention when it changed ``v``."""
    capped = _cap_speed(v, config)
    if capped is not v and not np.array_equal(capped, v):
        out.append(Intervention("speed_cap", None, math.nan, _delta(capped, v)))
    return capped


def limit_command(
    own_pos: Any,
    own_vel: Any,
    cmd_vel: Any,
    prev_cmd_vel: Any,
    dt_s: float,
    config: SafetyConfig,
    landing: bool = False,
    *,
    home_ned_m: Any = None,
) -> tuple[np.ndarray, list[Intervention]]:
    """Speed caps, acceleration cap, floor, ceiling and fence applied to a velocity command (docs/design/safety.md).

    ``prev_cmd_vel`` is the velocity sent on the previous tick (None on the first: ``own_vel`` is the base of
    the rate limit then), ``dt_s`` the time since it. A :class:`FenceBreach` among the interventions means
    the copter is already outside: the returned command is zero (brake); the node should then RTL.
    """
    pos = _vec3(own_pos, "own_pos")
    vel_own = _vec3(own_vel, "own_vel")
    v = _vec3(cmd_vel, "cmd_vel")
    prev = vel_own if prev_cmd_vel is None else _vec3(prev_cmd_vel, "prev_cmd_vel")
    dt = _finite(dt_s, "dt_s")
    home = _home(home_ned_m)
    out: list[Intervention] = []
    alt_m = home[2] - pos[2]

    breach: list[Intervention] = []
    if config.fence_radius_m is not None:
        rho = math.hypot(pos[0] - home[0], pos[1] - home[1])
        if rho > config.fence_radius_m:
            breach.append(
                FenceBreach(
                    "fence_breach", None, config.fence_radius_m - rho, _delta(np.zeros(3), v), "radius"
                )
            )
    if config.fence_max_alt_m is not None and alt_m > config.fence_max_alt_m:
        breach.append(
            FenceBreach(
                "fence_breach", None, config.fence_max_alt_m - alt_m, _delta(np.zeros(3), v), "ceiling"
            )
        )
    if breach:
        return np.zeros(3), breach

    v = _cap_speed_noted(v, config, out)

    max_step = config.max_accel_m_s2 * min(max(dt, 0.0), config.max_dt_s)
    (v_n, v_e, v_d), (p_n, p_e, p_d) = v.tolist(), prev.tolist()
    c_n, c_e, c_d = v_n - p_n, v_e - p_e, v_d - p_d
    norm = math.sqrt(c_n * c_n + c_e * c_e + c_d * c_d)
    if norm > max_step:
        if norm > 0.0:
            k = max_step / norm
            limited = np.array((p_n + c_n * k, p_e + c_e * k, p_d + c_d * k))
        else:
            limited = prev.copy()
        out.append(Intervention("accel_cap", None, math.nan, _delta(limited, v), f"dt {dt:.3f} s"))
        v = limited

    if not landing:
        gap = alt_m - config.altitude_floor_m
        if gap < 0.0:
            climb = min(
                config.climb_back_speed_m_s, config.max_speed_up_m_s, config.floor_climb_gain_1_s * -gap
            )
            if v[2] > -climb:
                new = v.copy()
                new[2] = -climb
                out.append(
                    Intervention("climb_back", None, gap, _delta(new, v), f"{-gap:.2f} m below the floor")
                )
                v = new
        else:
            allowed = brake_speed(gap, config.floor_decel_m_s2)
            if v[2] > allowed:
                new = v.copy()
                new[2] = allowed
                out.append(Intervention("altitude_floor", None, gap, _delta(new, v)))
                v = new
    if config.fence_max_alt_m is not None:
        gap = config.fence_max_alt_m - config.fence_margin_m - alt_m
        allowed = brake_speed(gap, config.fence_decel_m_s2)
        if -v[2] > allowed:
            new = v.copy()
            new[2] = -allowed
            out.append(Intervention("fence_ceiling", None, config.fence_max_alt_m - alt_m, _delta(new, v)))
            v = new
    if config.fence_radius_m is not None:
        rel = pos[:2] - home[:2]
        rho = math.hypot(rel[0], rel[1])
        if rho > _EPS:
            u = rel / rho
            allowed = brake_speed(
                config.fence_radius_m - config.fence_margin_m - rho, config.fence_decel_m_s2
            )
            outward = float(u @ v[:2])
            if outward > allowed:
                new = v.copy()
                new[:2] -= (outward - allowed) * u
                out.append(Intervention("fence", None, config.fence_radius_m - rho, _delta(new, v)))
                v = new

    return _cap_speed_noted(v, config, out), out
