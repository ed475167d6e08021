"""The laws' shared vocabulary: the slot a follower flies (from the master estimate and the formation
offset), its own state, the command, the command limits and the velocity limiter every law ends in."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal, Protocol

import numpy as np

from swarm_follow.core.estimation import MasterEstimate

__all__ = [
    "Command",
    "CommandLimits",
    "ControlError",
    "Controller",
    "OwnState",
    "SlotTarget",
    "limit_velocity",
    "slot_target",
]


class ControlError(ValueError):
    """Invalid controller input (non-finite state or target) or configuration."""


def _vec3(value: Any, name: str) -> np.ndarray:
    if type(value) is np.ndarray and value.shape == (3,) and value.dtype == np.float64:
        n, e, d = value.tolist()  # the common case: scalar checks, no conversion
        if math.isfinite(n) and math.isfinite(e) and math.isfinite(d):
            return value
        raise ControlError(f"{name} must be finite, got {value.tolist()}")
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.shape != (3,):
        raise ControlError(f"{name} must have 3 components (N, E, D), got shape {np.shape(value)}")
    if not np.all(np.isfinite(arr)):
        raise ControlError(f"{name} must be finite, got {arr.tolist()}")
    return arr


def _finite(value: float, name: str) -> float:
    value = float(value)
    if not math.isfinite(value):
        raise ControlError(f"{name} must be finite, got {value}")
    return value


@dataclass(frozen=True)
class SlotTarget:
    """The follower's slot in local NED: position, velocity, acceleration, and the yaw to hold.

    ``source_master_time_s``: the master packet the slot derives from (its ``master_time_s``), so per-packet
    laws know when new information arrived; None when unknown (those laws then compute every tick).
    """

    pos_ned_m: np.ndarray
    vel_ned_m_s: np.ndarray
    acc_ned_m_s2: np.ndarray
    yaw_rad: float
    yaw_rate_rad_s: float
    source_master_time_s: float | None = None

    def __post_init__(self) -> None:
        for name in ("pos_ned_m", "vel_ned_m_s", "acc_ned_m_s2"):
            object.__setattr__(self, name, _vec3(getattr(self, name), name))
        object.__setattr__(self, "yaw_rad", _finite(self.yaw_rad, "yaw_rad"))
        object.__setattr__(self, "yaw_rate_rad_s", _finite(self.yaw_rate_rad_s, "yaw_rate_rad_s"))


@dataclass(frozen=True)
class OwnState:
    """The follower's own state in local NED."""

    pos_ned_m: np.ndarray
    vel_ned_m_s: np.ndarray
    yaw_rad: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "pos_ned_m", _vec3(self.pos_ned_m, "pos_ned_m"))
        object.__setattr__(self, "vel_ned_m_s", _vec3(self.vel_ned_m_s, "vel_ned_m_s"))
        object.__setattr__(self, "yaw_rad", _finite(self.yaw_rad, "yaw_rad"))


@dataclass(frozen=True)
class Command:
    """A follower command: ``velocity`` (``vel_ned_m_s`` + yaw) or ``position`` (``pos_ned_m`` + yaw).

    For a position command ``vel_ned_m_s`` is zeros and is not meant to be sent. ``acc_ned_m_s2``, when not
    None, is an acceleration feed-forward to send with the velocity (SET_POSITION_TARGET type_mask 0x0807,
    velocity + acceleration + yaw); None means velocity + yaw only (0x09C7).
    """

    kind: Literal["velocity", "position"]
    vel_ned_m_s: np.ndarray
    pos_ned_m: np.ndarray | None
    yaw_rad: float
    acc_ned_m_s2: np.ndarray | None = None


@dataclass(frozen=True)
class CommandLimits:
    """Limits on velocity commands (ArduPilot applies no WPNAV_SPEED cap to GUIDED velocity targets).

    Defaults sit inside ArduCopter's usual ranges: WPNAV_SPEED up to ~20 m/s (12 m/s is a brisk but common
    cruise), WPNAV_SPEED_UP 2.5 m/s, WPNAV_SPEED_DN 1.5 m/s, and 5 m/s² of command acceleration (LOIT_ACC_MAX
    default 5 m/s²; WPNAV_ACCEL 2.5 m/s²). ``inf`` disables a limit.
    """

    max_speed_h_m_s: float = 12.0
    max_speed_up_m_s: float = 2.5
    max_speed_down_m_s: float = 1.5
    max_accel_m_s2: float = 5.0

    def __post_init__(self) -> None:
        for name in ("max_speed_h_m_s", "max_speed_up_m_s", "max_speed_down_m_s", "max_accel_m_s2"):
            value = float(getattr(self, name))
            if not value > 0.0:  # also rejects NaN; inf allowed
                raise ControlError(f"CommandLimits.{name} must be > 0, got {value}")
            object.__setattr__(self, name, value)


def slot_target(
    estimate: MasterEstimate,
    offset_body_m: tuple[float, float],
    offset_down_m: float = 0.0,
    *,
    heading_rad: float | None = None,
    heading_rate_rad_s: float | None = None,
    heading_accel_rad_s2: float = 0.0,
) -> SlotTarget:
    """The slot of body offset ``(right_m, forward_m)`` (and ``offset_down_m``) around the master estimate.

    Position ``master + R(ψ)·r``; velocity adds ``ψ̇ × r``, acceleration ``ψ̈ × r + ψ̇ × (ψ̇ × r)``. The
    heading ψ, its rate and acceleration are the formation frame's when given
    (:mod:`swarm_follow.core.formation_frame`), else the master estimate's heading and rate (and ψ̈ = 0).
    """
    right_m, forward_m = float(offset_body_m[0]), float(offset_body_m[1])
    psi = float(estimate.heading_rad if heading_rad is None else heading_rad)
    rate = float(estimate.heading_rate_rad_s if heading_rate_rad_s is None else heading_rate_rad_s)
    rate_dot = float(heading_accel_rad_s2)
    c, s = math.cos(psi), math.sin(psi)
    north_m = -right_m * s + forward_m * c
    east_m = right_m * c + forward_m * s
    down_m = float(offset_down_m)
    # Per component, in float arithmetic: pos + r, vel + ψ̇ × r, (acc + ψ̈ × r) + ψ̇ × (ψ̇ × r).
    pn, pe, pd = np.asarray(estimate.pos_ned_m, dtype=float).tolist()
    vn, ve, vd = np.asarray(estimate.vel_ned_m_s, dtype=float).tolist()
    an, ae, ad = np.asarray(estimate.acc_ned_m_s2, dtype=float).tolist()
    rate2 = rate**2
    return SlotTarget(
        pos_ned_m=np.array((pn + north_m, pe + east_m, pd + down_m)),
        vel_ned_m_s=np.array((vn + -rate * east_m, ve + rate * north_m, vd + 0.0)),
        acc_ned_m_s2=np.array(
            (
                an + -rate_dot * east_m + -rate2 * north_m,
                ae + rate_dot * north_m + -rate2 * east_m,
                ad + 0.0 + 0.0,
            )
        ),
        yaw_rad=psi,
        yaw_rate_rad_s=rate,
        source_master_time_s=estimate.source_master_time_s,
    )


@dataclass(frozen=True)
class _Saturation:
    horizontal_speed: bool = False
    vertical_speed: bool = False
    rate: bool = False

    @property
    def any(self) -> bool:
        return self.horizontal_speed or self.vertical_speed or self.rate


def _limit_velocity(
    vel_ned_m_s: np.ndarray, limits: CommandLimits, prev_vel_ned_m_s: np.ndarray | None, dt_s: float
) -> tuple[np.ndarray, _Saturation]:
    vn, ve, vd = np.asarray(vel_ned_m_s, dtype=float).reshape(3).tolist()
    sat_h = sat_v = sat_rate = False
    speed_h = math.hypot(vn, ve)
    if speed_h > limits.max_speed_h_m_s:
        scale = limits.max_speed_h_m_s / speed_h
        vn, ve = vn * scale, ve * scale
        sat_h = True
    lo, hi = -limits.max_speed_up_m_s, limits.max_speed_down_m_s
    if not lo <= vd <= hi:
        vd = min(max(vd, lo), hi)
        sat_v = True
    if prev_vel_ned_m_s is not None and math.isfinite(limits.max_accel_m_s2):
        pn, pe, pd = np.asarray(prev_vel_ned_m_s, dtype=float).reshape(3).tolist()
        dn, de, dd = vn - pn, ve - pe, vd - pd
        max_step = limits.max_accel_m_s2 * max(dt_s, 0.0)
        norm = math.sqrt(dn * dn + de * de + dd * dd)
        if norm > max_step:
            k = max_step / norm
            vn, ve, vd = pn + dn * k, pe + de * k, pd + dd * k
            sat_rate = True
    v = np.array((vn, ve, vd))
    return v, _Saturation(sat_h, sat_v, sat_rate)


def limit_velocity(
    vel_ned_m_s: np.ndarray, limits: CommandLimits, prev_vel_ned_m_s: np.ndarray | None, dt_s: float
) -> tuple[np.ndarray, bool]:
    """Saturate a velocity command; returns ``(command, saturated)``.

    1. horizontal speed ``|v_NE| ≤ max_speed_h`` by scaling (direction kept);
    2. vertical ``−max_speed_up ≤ v_D ≤ max_speed_down`` (NED: up is negative), clamped on its own;
    3. ``|v − v_prev| ≤ max_accel·max(dt, 0)`` by scaling the change (its direction kept), then 1–2 hold
       because the set they define is convex and contains ``v_prev``.
    """
    v, saturation = _limit_velocity(vel_ned_m_s, limits, prev_vel_ned_m_s, dt_s)
    return v, saturation.any


class Controller(Protocol):
    """A follower law: one command per tick."""

    name: str

    def update(self, now_s: float, own: OwnState, target: SlotTarget) -> Command:
        """The command for this tick (``now_s`` on the follower's clock)."""
        ...

    def reset(self) -> None:
        """Forget the integral, derivative and previous-command state."""
        ...


@dataclass
class _TickState:
    last_time_s: float | None = None
    last_cmd_ned_m_s: np.ndarray | None = None
    last_source_s: float | None = None


def _check_time(now_s: float) -> float:
    return _finite(now_s, "now_s")
