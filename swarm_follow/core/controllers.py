"""Follower control laws: the thesis' v0–v3 (for reproduction) and the project's default ``ffpid``.

Everything is in the local NED frame, per control tick, with the time passed in (``now_s``, seconds on
the follower's clock). The input is the follower's **slot** (:class:`SlotTarget`, built by
:func:`slot_target` from the master estimate and the body-frame formation offset) and its own state
(:class:`OwnState`); the output a :class:`Command`: a velocity (SET_POSITION_TARGET velocity + yaw) or a
position target. Every law commands ``yaw = target.yaw_rad`` (the formation frame's heading): ArduPilot
resets the yaw to WP_YAW_BEHAVIOR when no yaw is sent.

Slot geometry (offset ``r = (right, forward)`` in the formation frame, heading ψ, rate ψ̇, acceleration ψ̈;
the frame is the governed master heading of :mod:`swarm_follow.core.formation_frame`):

    east = right·cosψ + forward·sinψ,      north = −right·sinψ + forward·cosψ
    v_slot = v_master + ω × r_world,       a_slot = a_master + ω̇ × r_world + ω × (ω × r_world)   (ω = ψ̇·ẑ_down)

so with ``r_world = (n, e)`` the rotation terms are ``ω × r = ψ̇·(−e, n)``, ``ω̇ × r = ψ̈·(−e, n)`` and
``ω × (ω × r) = −ψ̇²·(n, e)``.

Laws (``e = slot − own``; ``T`` the prediction time):

- ``followme`` (v0): position target = slot.
- ``predict`` (v1): position target = slot + v_slot·T (the master predicted T ahead along its track).
- ``velocity`` (v2): ``v_NE = (slot + v_slot·T − own)_NE / T``; ``v_D = (slot − own)_D / 1 s`` (the thesis
  reaches the master's altitude in one second, no vertical prediction).
- ``pid`` (v3): per axis ``v = kp·e + ki∫e + kd·de/dt``, ``e`` against the slot predicted ``T`` ahead
  (T = 0 by default); the derivative is a difference quotient *of the error*, as in the thesis.
- ``ffpid`` (default): ``v = v_slot + τ_ff·a_slot + kp·e + ki∫e + kd·(v_slot − v_own)`` with gains from
  :mod:`swarm_follow.design`; the derivative uses measured velocities (no difference quotient, so no spike
  on a back-to-back tick), the integral integrates only below ``i_zone_m`` of error and while the command
  is not saturated, and is clamped to ``i_limit_m_s`` (no wind-up).

Robustness: every velocity law's output passes :func:`limit_velocity` (horizontal speed scaled keeping its
direction; vertical clamped to the climb/descent limits on its own so a climb never slows the horizontal
following; then the change from the previous command limited to ``max_accel_m_s2·dt``). A tick closer
than ``min_dt_s`` to the previous one (a late scheduler firing twice) computes no new derivative and no
integral, and the acceleration limit keeps the command where it was. Non-finite inputs raise
:class:`ControlError` (a ValueError) instead of producing a command that would stop the copter.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any, Literal, Protocol

import numpy as np

from swarm_follow.core.estimation import MasterEstimate
from swarm_follow.core.gains import DEFAULT_GAINS, THESIS_GAINS_D, THESIS_GAINS_NE

__all__ = [
    "CONTROLLERS",
    "Command",
    "CommandLimits",
    "ControlError",
    "Controller",
    "FfPidController",
    "FollowMeController",
    "OwnState",
    "ParamRange",
    "PredictController",
    "SlotTarget",
    "ThesisPidController",
    "VelocityController",
    "controller_names",
    "limit_velocity",
    "make_controller",
    "param_ranges",
    "slot_target",
]


class ControlError(ValueError):
    """Invalid controller input (non-finite state or target) or configuration."""


def _vec3(value: Any, name: str) -> np.ndarray:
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
    r = np.array([north_m, east_m, float(offset_down_m)])
    omega_cross_r = np.array([-rate * east_m, rate * north_m, 0.0])
    tangential = np.array([-rate_dot * east_m, rate_dot * north_m, 0.0])
    centripetal = np.array([-(rate**2) * north_m, -(rate**2) * east_m, 0.0])
    return SlotTarget(
        pos_ned_m=np.asarray(estimate.pos_ned_m, dtype=float) + r,
        vel_ned_m_s=np.asarray(estimate.vel_ned_m_s, dtype=float) + omega_cross_r,
        acc_ned_m_s2=np.asarray(estimate.acc_ned_m_s2, dtype=float) + tangential + centripetal,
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
    v = np.array(vel_ned_m_s, dtype=float)
    sat_h = sat_v = sat_rate = False
    speed_h = math.hypot(v[0], v[1])
    if speed_h > limits.max_speed_h_m_s:
        v[:2] *= limits.max_speed_h_m_s / speed_h
        sat_h = True
    lo, hi = -limits.max_speed_up_m_s, limits.max_speed_down_m_s
    if not lo <= v[2] <= hi:
        v[2] = min(max(v[2], lo), hi)
        sat_v = True
    if prev_vel_ned_m_s is not None and math.isfinite(limits.max_accel_m_s2):
        delta = v - prev_vel_ned_m_s
        max_step = limits.max_accel_m_s2 * max(dt_s, 0.0)
        norm = float(np.linalg.norm(delta))
        if norm > max_step:
            v = prev_vel_ned_m_s + delta * (max_step / norm)
            sat_rate = True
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


class FollowMeController:
    """``followme`` (thesis v0): position target = slot, yaw = master heading."""

    name = "followme"

    def __init__(self, limits: CommandLimits | None = None) -> None:
        self.limits = limits or CommandLimits()

    def reset(self) -> None:
        pass

    def _target_pos(self, target: SlotTarget) -> np.ndarray:
        return target.pos_ned_m.copy()

    def update(self, now_s: float, own: OwnState, target: SlotTarget) -> Command:
        _check_time(now_s)
        return Command(
            kind="position",
            vel_ned_m_s=np.zeros(3),
            pos_ned_m=self._target_pos(target),
            yaw_rad=target.yaw_rad,
        )


class PredictController(FollowMeController):
    """``predict`` (thesis v1): position target = ``slot + v_slot·T`` (``prediction_s`` = T, default 1 s)."""

    name = "predict"

    def __init__(self, limits: CommandLimits | None = None, prediction_s: float = 1.0) -> None:
        super().__init__(limits)
        if not (math.isfinite(prediction_s) and prediction_s >= 0.0):
            raise ControlError(f"prediction_s must be ≥ 0, got {prediction_s}")
        self.prediction_s = float(prediction_s)

    def _target_pos(self, target: SlotTarget) -> np.ndarray:
        return target.pos_ned_m + target.vel_ned_m_s * self.prediction_s


class _VelocityLaw:
    """Shared tick bookkeeping and output limiting for velocity laws."""

    name = "velocity-law"

    def __init__(self, limits: CommandLimits | None, min_dt_s: float, sample_on_packet: float = 0.0) -> None:
        if not (math.isfinite(min_dt_s) and min_dt_s > 0.0):
            raise ControlError(f"min_dt_s must be > 0, got {min_dt_s}")
        if sample_on_packet not in (0, 1):
            raise ControlError(f"sample_on_packet must be 0 or 1, got {sample_on_packet}")
        self.limits = limits or CommandLimits()
        self.min_dt_s = float(min_dt_s)
        self.sample_on_packet = bool(sample_on_packet)
        self._tick = _TickState()

    def reset(self) -> None:
        self._tick = _TickState()
        self._reset_law()

    def _reset_law(self) -> None:
        pass

    def _raw(self, dt_s: float | None, own: OwnState, target: SlotTarget) -> np.ndarray:
        raise NotImplementedError

    def _after_limit(self, saturated: bool, dt_s: float | None, own: OwnState, target: SlotTarget) -> None:
        pass

    def _accel(self, saturation: _Saturation, target: SlotTarget) -> np.ndarray | None:
        return None

    def update(self, now_s: float, own: OwnState, target: SlotTarget) -> Command:
        now_s = _check_time(now_s)
        last = self._tick.last_time_s
        held = self._tick.last_cmd_ned_m_s
        source_s = target.source_master_time_s
        if (
            self.sample_on_packet
            and held is not None
            and source_s is not None
            and source_s == self._tick.last_source_s
        ):
            # Thesis behaviour: the law runs once per master packet and its command is held until the next.
            return Command(kind="velocity", vel_ned_m_s=held.copy(), pos_ned_m=None, yaw_rad=target.yaw_rad)
        # dt is None on the first tick and on a back-to-back tick (dt < min_dt_s): no new derivative or
        # integral sample then. A clock going backwards is treated the same way.
        raw_dt_s = None if last is None else now_s - last
        dt_s = raw_dt_s if raw_dt_s is not None and raw_dt_s >= self.min_dt_s else None
        raw = self._raw(dt_s, own, target)
        if not np.all(np.isfinite(raw)):
            raise ControlError(f"{self.name}: non-finite command {raw.tolist()}")
        prev = self._tick.last_cmd_ned_m_s
        if prev is None:
            prev = own.vel_ned_m_s  # the first command starts from the copter's current velocity
        cmd, saturation = _limit_velocity(raw, self.limits, prev, 0.0 if raw_dt_s is None else raw_dt_s)
        self._after_limit(saturation.any, dt_s, own, target)
        if dt_s is not None or last is None:
            self._tick.last_time_s = now_s
        self._tick.last_cmd_ned_m_s = cmd
        self._tick.last_source_s = source_s
        return Command(
            kind="velocity",
            vel_ned_m_s=cmd,
            pos_ned_m=None,
            yaw_rad=target.yaw_rad,
            acc_ned_m_s2=self._accel(saturation, target),
        )


class VelocityController(_VelocityLaw):
    """``velocity`` (thesis v2): ``v_NE = (slot + v_slot·T − own)_NE / T``, ``v_D = (slot − own)_D / 1 s``.

    ``prediction_s`` = T (default 1 s, the thesis' PredictedT). ``sample_on_packet`` (default 1, the
    thesis): compute once per new master packet (``target.source_master_time_s`` changed) and hold the
    command in between, as the thesis' listener thread did; 0 recomputes every tick.
    """

    name = "velocity"

    def __init__(
        self,
        limits: CommandLimits | None = None,
        prediction_s: float = 1.0,
        min_dt_s: float = 0.02,
        sample_on_packet: float = 1.0,
    ) -> None:
        super().__init__(limits, min_dt_s, sample_on_packet)
        if not (math.isfinite(prediction_s) and prediction_s > 0.0):
            raise ControlError(f"prediction_s must be > 0, got {prediction_s}")
        self.prediction_s = float(prediction_s)

    def _raw(self, dt_s: float | None, own: OwnState, target: SlotTarget) -> np.ndarray:
        t = self.prediction_s
        predicted = target.pos_ned_m + target.vel_ned_m_s * t
        v = (predicted - own.pos_ned_m) / t
        v[2] = (target.pos_ned_m[2] - own.pos_ned_m[2]) / 1.0
        return v


class ThesisPidController(_VelocityLaw):
    """``pid`` (thesis v3): per axis ``v = kp·e + ki·Σe·dt + kd·(e − e_prev)/dt``.

    ``e = slot + v_slot·T − own`` (``prediction_s`` = T, default 0: the thesis' best). Thesis gains by
    default: N/E kp 0.2, ki 0, kd 0.29; D kp 0.15, ki 0, kd 0.15. The derivative is on the error, as in the
    thesis, with the robustness guards of this module (dt floor; optional first-order derivative filter of
    time constant ``derivative_tau_s``, 0 = none, the thesis). ``sample_on_packet`` as for ``velocity``
    (default 1: once per new packet, so ``dt`` is the packet interval, the thesis' ``elapsedTime``).
    """

    name = "pid"

    def __init__(
        self,
        limits: CommandLimits | None = None,
        kp_ne: float = THESIS_GAINS_NE.kp,
        ki_ne: float = THESIS_GAINS_NE.ki,
        kd_ne: float = THESIS_GAINS_NE.kd,
        kp_d: float = THESIS_GAINS_D.kp,
        ki_d: float = THESIS_GAINS_D.ki,
        kd_d: float = THESIS_GAINS_D.kd,
        prediction_s: float = 0.0,
        derivative_tau_s: float = 0.0,
        min_dt_s: float = 0.02,
        sample_on_packet: float = 1.0,
    ) -> None:
        super().__init__(limits, min_dt_s, sample_on_packet)
        for key, value in {
            "kp_ne": kp_ne,
            "ki_ne": ki_ne,
            "kd_ne": kd_ne,
            "kp_d": kp_d,
            "ki_d": ki_d,
            "kd_d": kd_d,
            "prediction_s": prediction_s,
            "derivative_tau_s": derivative_tau_s,
        }.items():
            if not (math.isfinite(value) and value >= 0.0):
                raise ControlError(f"{self.name}: {key} must be a finite number ≥ 0, got {value}")
        self.kp = np.array([kp_ne, kp_ne, kp_d], dtype=float)
        self.ki = np.array([ki_ne, ki_ne, ki_d], dtype=float)
        self.kd = np.array([kd_ne, kd_ne, kd_d], dtype=float)
        self.prediction_s = float(prediction_s)
        self.derivative_tau_s = float(derivative_tau_s)
        self._reset_law()

    def _reset_law(self) -> None:
        self._last_error: np.ndarray | None = None
        self._rate = np.zeros(3)
        self._integral = np.zeros(3)

    def _raw(self, dt_s: float | None, own: OwnState, target: SlotTarget) -> np.ndarray:
        error = target.pos_ned_m + target.vel_ned_m_s * self.prediction_s - own.pos_ned_m
        if self._last_error is None:
            self._last_error = error
        elif dt_s is not None:
            rate = (error - self._last_error) / dt_s
            if self.derivative_tau_s > 0.0:
                alpha = dt_s / (self.derivative_tau_s + dt_s)
                rate = self._rate + alpha * (rate - self._rate)
            self._rate = rate
            self._integral = self._integral + error * dt_s
            self._last_error = error
        return self.kp * error + self.ki * self._integral + self.kd * self._rate


@dataclass
class _FfState:
    integral_m_s: np.ndarray = field(default_factory=lambda: np.zeros(3))


class FfPidController(_VelocityLaw):
    """``ffpid`` (default): feed-forward of the slot's velocity and acceleration plus PID on slot error.

        v = v_slot + (τ_ff + lead)·a_slot + kp·e + I + kd·(v_slot − v_own),   e = slot − own,
        I ← clamp(I + ki·e·dt, ±i_limit)  only while |e| < i_zone and the command is not saturated.

    ``τ_ff·a_slot`` inverts the copter's first-order velocity lag (``τ_ff`` = the model's τ), and
    ``lead_s`` advances the feed-forward velocity, ``v_slot(t + lead) ≈ v_slot + lead·a_slot``, by the
    loop delay and the autopilot's jerk-limit ramp (default :func:`swarm_follow.design.shaping_lead_s`,
    0.55 s); the error stays against the slot *now*, since leading it would leave a steady offset of
    ``v·lead`` ahead of the slot. Gains default to
    :data:`swarm_follow.core.gains.DEFAULT_GAINS` (derived for crossover 0.15 Hz, 60° phase margin).
    The integral zone (1 m by default) keeps transients (turn entries, joins) from charging the integral,
    which otherwise releases as a slow 0.5 m tail; it still removes biases up to ``kp·i_zone`` ≈ 1 m/s
    (a velocity-gain error, wind), and ``i_limit_m_s`` caps its authority at 2 m/s.

    ``accel_command=1`` (the default) sends the slot's acceleration to the autopilot instead (``Command.acc_ned_m_s2``,
    type_mask 0x0807): ArduCopter adds it to its shaper's acceleration target, which bypasses the shaper's
    velocity-error lag altogether, so the velocity feed-forward is then plain ``v_slot`` (``accel_ff_*`` and
    ``lead_s`` default to 0). The acceleration is capped at ``max_accel_m_s2`` and zeroed on an axis
    whose speed limit saturates the velocity (it would push the copter past the limit); the command's
    rate limit does not zero it (turns are exactly where it is needed). Measured on the embedded
    simulator (upv_followme, 1 follower, 10 Hz, kalman): slot RMS 0.26 m / max 1.06 m, against 0.53 / 2.6
    with the velocity lead: the better law, but only when the node sends the acceleration.
    """

    name = "ffpid"

    def __init__(
        self,
        limits: CommandLimits | None = None,
        kp_ne: float | None = None,
        ki_ne: float | None = None,
        kd_ne: float | None = None,
        kp_d: float | None = None,
        ki_d: float | None = None,
        kd_d: float | None = None,
        accel_ff_h_s: float | None = None,
        accel_ff_v_s: float | None = None,
        lead_s: float | None = None,
        i_limit_m_s: float = 2.0,
        i_zone_m: float = 1.0,
        min_dt_s: float = 0.02,
        accel_command: float = 1.0,
    ) -> None:
        super().__init__(limits, min_dt_s)
        if accel_command not in (0, 1):
            raise ControlError(f"{self.name}: accel_command must be 0 or 1, got {accel_command}")
        self.accel_command = bool(accel_command)
        g = DEFAULT_GAINS
        if self.accel_command:
            g = replace(g, accel_ff_h_s=0.0, accel_ff_v_s=0.0, lead_s=0.0)

        def pick(value: float | None, default: float) -> float:
            return default if value is None else float(value)

        values = {
            "kp_ne": pick(kp_ne, g.ne.kp),
            "ki_ne": pick(ki_ne, g.ne.ki),
            "kd_ne": pick(kd_ne, g.ne.kd),
            "kp_d": pick(kp_d, g.d.kp),
            "ki_d": pick(ki_d, g.d.ki),
            "kd_d": pick(kd_d, g.d.kd),
            "accel_ff_h_s": pick(accel_ff_h_s, g.accel_ff_h_s),
            "accel_ff_v_s": pick(accel_ff_v_s, g.accel_ff_v_s),
            "lead_s": pick(lead_s, g.lead_s),
            "i_limit_m_s": float(i_limit_m_s),
            "i_zone_m": float(i_zone_m),
        }
        for key, value in values.items():
            if not (math.isfinite(value) and value >= 0.0):
                raise ControlError(f"{self.name}: {key} must be a finite number ≥ 0, got {value}")
        self.kp = np.array([values["kp_ne"], values["kp_ne"], values["kp_d"]])
        self.ki = np.array([values["ki_ne"], values["ki_ne"], values["ki_d"]])
        self.kd = np.array([values["kd_ne"], values["kd_ne"], values["kd_d"]])
        self.accel_ff_s = (
            np.array([values["accel_ff_h_s"], values["accel_ff_h_s"], values["accel_ff_v_s"]])
            + values["lead_s"]
        )
        self.lead_s = values["lead_s"]
        self.i_limit_m_s = values["i_limit_m_s"]
        self.i_zone_m = values["i_zone_m"]
        self._ff = _FfState()
        self._pending: np.ndarray | None = None

    def _reset_law(self) -> None:
        self._ff = _FfState()
        self._pending = None

    def _error(self, own: OwnState, target: SlotTarget) -> np.ndarray:
        return target.pos_ned_m - own.pos_ned_m

    def _raw(self, dt_s: float | None, own: OwnState, target: SlotTarget) -> np.ndarray:
        error = self._error(own, target)
        # Candidate integral, committed in _after_limit only if the command is not saturated.
        self._pending = None
        if dt_s is not None and np.any(self.ki > 0.0):
            inside = np.abs(error) < self.i_zone_m
            step = np.where(inside, self.ki * error * dt_s, 0.0)
            self._pending = np.clip(self._ff.integral_m_s + step, -self.i_limit_m_s, self.i_limit_m_s)
        integral = self._ff.integral_m_s if self._pending is None else self._pending
        feed_forward = target.vel_ned_m_s + self.accel_ff_s * target.acc_ned_m_s2
        damping = self.kd * (target.vel_ned_m_s - own.vel_ned_m_s)
        return feed_forward + self.kp * error + integral + damping

    def _after_limit(self, saturated: bool, dt_s: float | None, own: OwnState, target: SlotTarget) -> None:
        if self._pending is not None and not saturated:
            self._ff.integral_m_s = self._pending
        self._pending = None

    def _accel(self, saturation: _Saturation, target: SlotTarget) -> np.ndarray | None:
        if not self.accel_command:
            return None
        acc = target.acc_ned_m_s2.copy()
        if saturation.horizontal_speed:
            acc[:2] = 0.0
        if saturation.vertical_speed:
            acc[2] = 0.0
        norm = float(np.linalg.norm(acc))
        if norm > self.limits.max_accel_m_s2:
            acc *= self.limits.max_accel_m_s2 / norm
        return acc


_CONTROLLER_CLASSES: dict[str, type] = {
    "followme": FollowMeController,
    "predict": PredictController,
    "velocity": VelocityController,
    "pid": ThesisPidController,
    "ffpid": FfPidController,
}

CONTROLLERS: dict[str, Callable[..., Controller]] = dict(_CONTROLLER_CLASSES)
"""Controller factories by name (``ffpid`` is the project's default)."""


@dataclass(frozen=True)
class ParamRange:
    """The search range of one law parameter (``swarm-follow tune``): ``low ≤ value ≤ high``, sampled on a
    log scale when ``log`` (then ``low > 0``)."""

    low: float
    high: float
    log: bool = False

    def __post_init__(self) -> None:
        if not (math.isfinite(self.low) and math.isfinite(self.high) and self.low < self.high):
            raise ValueError(f"a parameter range needs finite low < high, got {self.low}..{self.high}")
        if self.log and self.low <= 0.0:
            raise ValueError(f"a log-scale range needs low > 0, got {self.low}")


_PID_AXIS_RANGES: dict[str, ParamRange] = {
    "ki_ne": ParamRange(0.0, 0.5),
    "kd_ne": ParamRange(0.0, 1.0),
    "ki_d": ParamRange(0.0, 0.5),
    "kd_d": ParamRange(0.0, 1.0),
}

TUNING_RANGES: dict[str, dict[str, ParamRange]] = {
    "followme": {},
    "predict": {"prediction_s": ParamRange(0.0, 3.0)},
    "velocity": {"prediction_s": ParamRange(0.25, 3.0)},
    "pid": {
        "kp_ne": ParamRange(0.05, 2.0, log=True),
        "kp_d": ParamRange(0.05, 2.0, log=True),
        **_PID_AXIS_RANGES,
        "prediction_s": ParamRange(0.0, 3.0),
    },
    "ffpid": {
        "kp_ne": ParamRange(0.3, 3.0, log=True),
        "kp_d": ParamRange(0.3, 3.0, log=True),
        **_PID_AXIS_RANGES,
        "i_zone_m": ParamRange(0.2, 3.0),
    },
}
"""What ``swarm-follow tune`` searches for each law: parameter → range (every name is one of the law's
keyword parameters; a law with none here cannot be tuned). ``ffpid``'s ranges hold its designed defaults
(:data:`swarm_follow.core.gains.DEFAULT_GAINS`, i_zone 1 m) well inside; ``pid``'s hold the thesis' gains."""


def param_ranges(name: str) -> dict[str, ParamRange]:
    """The tuning ranges of a law (empty: nothing to tune). ValueError on an unknown law."""
    controller_params(name)
    return dict(TUNING_RANGES.get(name, {}))


DEFAULT_CONTROLLER = "ffpid"


def controller_names() -> list[str]:
    """The registered controller names."""
    return list(CONTROLLERS)


def controller_params(name: str) -> list[str]:
    """The keyword parameters a controller accepts (besides ``limits``)."""
    cls = _CONTROLLER_CLASSES.get(name)
    if cls is None:
        raise ValueError(f"unknown controller {name!r}; choose one of: {', '.join(CONTROLLERS)}")
    return [p for p in inspect.signature(cls).parameters if p != "limits"]


def make_controller(name: str, limits: CommandLimits | None = None, **params: Any) -> Controller:
    """Build a controller by name. ValueError (ControlError) on an unknown name, parameter or value.

    Parameter values may be numbers or numeric strings (``--controller pid:kp_ne=0.3`` style callers).
    """
    accepted = controller_params(name)
    unknown = sorted(set(params) - set(accepted))
    if unknown:
        raise ControlError(
            f"controller {name!r}: unknown parameter(s) {', '.join(unknown)}; accepted: "
            f"{', '.join(accepted) or '(none)'}"
        )
    converted: dict[str, float] = {}
    for key, value in params.items():
        try:
            converted[key] = float(value)
        except (TypeError, ValueError) as exc:
            raise ControlError(f"controller {name!r}: {key} must be a number, got {value!r}") from exc
    controller: Controller = CONTROLLERS[name](limits=limits, **converted)
    return controller
