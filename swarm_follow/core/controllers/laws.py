"""The follower laws: the thesis' v0–v3 (``followme``, ``predict``, ``velocity``, ``pid``) and the default
``ffpid`` (see the package docstring for their equations)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from swarm_follow.core.controllers.slot import (
    Command,
    CommandLimits,
    ControlError,
    OwnState,
    SlotTarget,
    _check_time,
    _limit_velocity,
    _Saturation,
    _TickState,
)
from swarm_follow.core.gains import DEFAULT_GAINS, THESIS_GAINS_D, THESIS_GAINS_NE

__all__ = [
    "FfPidController",
    "FollowMeController",
    "PredictController",
    "ThesisPidController",
    "VelocityController",
]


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
        r_n, r_e, r_d = raw.tolist()
        if not (math.isfinite(r_n) and math.isfinite(r_e) and math.isfinite(r_d)):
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
        # Per component in float arithmetic (the same operations as the vector formula in the docstring).
        error = self._error(own, target).tolist()
        kp, ki, kd = self.kp.tolist(), self.ki.tolist(), self.kd.tolist()
        # Candidate integral, committed in _after_limit only if the command is not saturated.
        self._pending = None
        integral = self._ff.integral_m_s.tolist()
        if dt_s is not None and (ki[0] > 0.0 or ki[1] > 0.0 or ki[2] > 0.0):
            zone, limit = self.i_zone_m, self.i_limit_m_s
            pending = []
            for i in range(3):
                step = ki[i] * error[i] * dt_s if abs(error[i]) < zone else 0.0
                pending.append(min(max(integral[i] + step, -limit), limit))
            self._pending = np.array(pending)
            integral = pending
        t_vel, t_acc = target.vel_ned_m_s.tolist(), target.acc_ned_m_s2.tolist()
        o_vel, ff_s = own.vel_ned_m_s.tolist(), self.accel_ff_s.tolist()
        return np.array(
            [
                t_vel[i] + ff_s[i] * t_acc[i] + kp[i] * error[i] + integral[i] + kd[i] * (t_vel[i] - o_vel[i])
                for i in range(3)
            ]
        )

    def _after_limit(self, saturated: bool, dt_s: float | None, own: OwnState, target: SlotTarget) -> None:
        if self._pending is not None and not saturated:
            self._ff.integral_m_s = self._pending
        self._pending = None

    def _accel(self, saturation: _Saturation, target: SlotTarget) -> np.ndarray | None:
        if not self.accel_command:
            return None
        a_n, a_e, a_d = target.acc_ned_m_s2.tolist()
        if saturation.horizontal_speed:
            a_n = a_e = 0.0
        if saturation.vertical_speed:
            a_d = 0.0
        norm = math.sqrt(a_n * a_n + a_e * a_e + a_d * a_d)
        if norm > self.limits.max_accel_m_s2:
            scale = self.limits.max_accel_m_s2 / norm
            a_n, a_e, a_d = a_n * scale, a_e * scale, a_d * scale
        return np.array((a_n, a_e, a_d))
