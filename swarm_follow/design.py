"""Loop design for the follower with python-control: the model, the gains, the margins.

The model, the default law's closed-form gains and why the thesis' v3 lags: docs/design/loop-design.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import control as ct
import numpy as np
from scipy.optimize import least_squares

from swarm_follow.core.gains import DEFAULT_GAINS, THESIS_GAINS_D, THESIS_GAINS_NE, AxisGains, FfpidGains

__all__ = [
    "DEFAULT_CROSSOVER_HZ",
    "DEFAULT_INTEGRAL_RATIO",
    "DEFAULT_MODEL_H",
    "DEFAULT_MODEL_V",
    "DEFAULT_PHASE_MARGIN_DEG",
    "DEFAULT_SAMPLE_PERIOD_S",
    "DEFAULT_SHAPER_ACCEL_M_S2",
    "DEFAULT_SHAPER_JERK_M_S3",
    "THESIS_GAINS_D",
    "THESIS_GAINS_NE",
    "AxisGains",
    "FfpidGains",
    "LoopMargins",
    "ThesisPidReport",
    "VelocityModel",
    "default_gains",
    "design_default_gains",
    "design_ffpid",
    "fit_velocity_response",
    "loop_delay_s",
    "loop_margins",
    "plant_tf",
    "shaping_lead_s",
    "simulate_velocity_response",
    "thesis_pid_margins",
]


@dataclass(frozen=True)
class VelocityModel:
    """First-order velocity response ``K·e^{−θs}/(τs + 1)`` of the follower to a velocity command."""

    tau_s: float
    delay_s: float
    gain: float = 1.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.tau_s) and self.tau_s > 0.0):
            raise ValueError(f"tau_s must be > 0, got {self.tau_s}")
        if not (math.isfinite(self.delay_s) and self.delay_s >= 0.0):
            raise ValueError(f"delay_s must be ≥ 0, got {self.delay_s}")
        if not (math.isfinite(self.gain) and self.gain > 0.0):
            raise ValueError(f"gain must be > 0, got {self.gain}")


DEFAULT_MODEL_H = VelocityModel(tau_s=0.42, delay_s=0.27, gain=1.0)
"""Horizontal default: :func:`fit_velocity_response` on the embedded simulator's 1 m/s GUIDED velocity
step (τ = 0.42 s, θ = 0.24 s, gain 1.00), plus 0.03 s for the age of the follower's own-state telemetry.
ArduPilot SITL (V4.7.0-dev) measured on the same MAVLink footing (``swarm_follow.sitl.characterize``):
τ 0.43 s, θ 0.24 s, K 0.98, and the simulator 0.43 s / 0.23 s / 1.01, so one model serves both backends."""

DEFAULT_MODEL_V = VelocityModel(tau_s=0.33, delay_s=0.26, gain=1.0)
"""Vertical default: the same fit on a 1 m/s vertical step (τ = 0.33 s, θ = 0.23 s, gain 0.95) + 0.03 s."""

DEFAULT_SAMPLE_PERIOD_S = 0.1
"""The follower's control tick (10 Hz)."""

DEFAULT_CROSSOVER_HZ = 0.15
DEFAULT_PHASE_MARGIN_DEG = 60.0
DEFAULT_INTEGRAL_RATIO = 0.1


@dataclass(frozen=True)
class LoopMargins:
    """Frequency- and time-domain figures of a feedback loop ``L = C·P`` (Padé delay)."""

    gain_margin_db: float
    phase_margin_deg: float
    crossover_hz: float
    phase_crossover_hz: float
    bandwidth_hz: float
    overshoot_pct: float
    settling_time_s: float
    stable: bool


@dataclass(frozen=True)
class ThesisPidReport:
    """The thesis' v3 PD loop: margins and the steady lag per unit of slot speed (``1/(K·kp)``)."""

    margins: LoopMargins
    lag_per_speed_s: float

    def steady_lag_m(self, speed_m_s: float) -> float:
        """Steady slot error at constant slot speed (no feed-forward): ``v/(K·kp)``."""
        return speed_m_s * self.lag_per_speed_s


def loop_delay_s(model: VelocityModel, sample_period_s: float = DEFAULT_SAMPLE_PERIOD_S) -> float:
    """Total loop delay: the model's delay plus half a sample (zero-order hold)."""
    if not sample_period_s >= 0.0:
        raise ValueError(f"sample_period_s must be ≥ 0, got {sample_period_s}")
    return model.delay_s + 0.5 * sample_period_s


def plant_tf(
    model: VelocityModel, sample_period_s: float = DEFAULT_SAMPLE_PERIOD_S, pade_order: int = 4
) -> ct.TransferFunction:
    """``P(s) = K·e^{−θs}/(s(τs + 1))`` from velocity command to position, delay by Padé."""
    lag = ct.tf([model.gain], [model.tau_s, 1.0, 0.0])
    theta = loop_delay_s(model, sample_period_s)
    if theta <= 0.0:
        return lag
    num, den = ct.pade(theta, pade_order)
    return lag * ct.tf(num, den)


def _controller_tf(gains: AxisGains) -> ct.TransferFunction:
    """``C(s) = (kd s² + kp s + ki)/s`` (improper alone; ``C·P`` is proper)."""
    return ct.tf([gains.kd, gains.kp, gains.ki], [1.0, 0.0])


def loop_margins(
    gains: AxisGains,
    model: VelocityModel,
    sample_period_s: float = DEFAULT_SAMPLE_PERIOD_S,
    settle_horizon_s: float = 120.0,
) -> LoopMargins:
    """Margins, bandwidth and step figures of ``L = C·P`` and ``T = L/(1 + L)``."""
    loop = ct.minreal(_controller_tf(gains) * plant_tf(model, sample_period_s), verbose=False)
    gm, pm, _sm, wpc, wgc, _wms = ct.stability_margins(loop)
    closed = ct.feedback(loop, 1)
    poles = ct.poles(closed)
    stable = bool(np.all(np.real(poles) < 0.0))
    gm_db = 20.0 * math.log10(gm) if np.isfinite(gm) and gm > 0 else math.inf
    if stable:
        bandwidth = float(ct.bandwidth(closed)) / (2.0 * math.pi)
        t = np.linspace(0.0, settle_horizon_s, 6001)
        resp = ct.step_response(closed, T=t)
        info = ct.step_info(resp.outputs, T=resp.time, SettlingTimeThreshold=0.02)
        overshoot, settling = float(info["Overshoot"]), float(info["SettlingTime"])
    else:
        bandwidth, overshoot, settling = math.nan, math.inf, math.inf
    return LoopMargins(
        gain_margin_db=gm_db,
        phase_margin_deg=float(pm),
        crossover_hz=float(wgc) / (2.0 * math.pi),
        phase_crossover_hz=float(wpc) / (2.0 * math.pi) if np.isfinite(wpc) else math.nan,
        bandwidth_hz=bandwidth,
        overshoot_pct=overshoot,
        settling_time_s=settling,
        stable=stable,
    )


def design_ffpid(
    model: VelocityModel,
    crossover_hz: float = DEFAULT_CROSSOVER_HZ,
    phase_margin_deg: float = DEFAULT_PHASE_MARGIN_DEG,
    integral_ratio: float = DEFAULT_INTEGRAL_RATIO,
    sample_period_s: float = DEFAULT_SAMPLE_PERIOD_S,
) -> tuple[AxisGains, LoopMargins]:
    """Feedback gains of one ``ffpid`` axis placing crossover at ``crossover_hz`` with ``phase_margin_deg``.

    ``integral_ratio`` puts the integral zero at ``ratio·ωc`` (0 for a PD). Closed form (docs/design/loop-design.md),
    then verified on the Padé model. Raises ValueError when the target is unreachable with a PD lead
    (the required controller phase would exceed ±80°).
    """
    if not (crossover_hz > 0.0 and 0.0 < phase_margin_deg < 90.0 and 0.0 <= integral_ratio < 1.0):
        raise ValueError(
            f"need crossover_hz > 0, 0 < phase_margin_deg < 90, 0 ≤ integral_ratio < 1; got "
            f"{crossover_hz}, {phase_margin_deg}, {integral_ratio}"
        )
    wc = 2.0 * math.pi * crossover_hz
    theta = loop_delay_s(model, sample_period_s)
    plant_phase_deg = -90.0 - math.degrees(math.atan(wc * model.tau_s)) - math.degrees(wc * theta)
    lead_deg = phase_margin_deg - (180.0 + plant_phase_deg)
    if abs(lead_deg) > 80.0:
        raise ValueError(
            f"crossover {crossover_hz} Hz with phase margin {phase_margin_deg}° needs {lead_deg:.0f}° of "
            "controller phase: lower the crossover or the margin"
        )
    lead = math.radians(lead_deg)
    wi = integral_ratio * wc
    kp = wc * math.sqrt(1.0 + (wc * model.tau_s) ** 2) * math.cos(lead) / model.gain
    kd = kp * (math.tan(lead) + wi / wc) / wc
    if kd < 0.0:
        raise ValueError(
            f"crossover {crossover_hz} Hz is so low that the design needs negative kd ({kd:.3f}): raise it"
        )
    gains = AxisGains(kp=kp, ki=kp * wi, kd=kd)
    return gains, loop_margins(gains, model, sample_period_s)


DEFAULT_SHAPER_ACCEL_M_S2 = 2.5
"""ArduCopter WPNAV_ACCEL default (250 cm/s²): the acceleration limit of its GUIDED velocity shaper."""
DEFAULT_SHAPER_JERK_M_S3 = 5.0
"""ArduCopter PSC_JERK_XY default."""


def shaping_lead_s(
    model: VelocityModel,
    accel_m_s2: float = DEFAULT_SHAPER_ACCEL_M_S2,
    jerk_m_s3: float = DEFAULT_SHAPER_JERK_M_S3,
) -> float:
    """How far ahead the velocity feed-forward should look beyond the lag inversion: ``θ + a/(2j)``.

    The linear model inverts ``τ`` (``τ·a_slot``) but not the delay ``θ``, and on a large velocity change
    ArduCopter's jerk-limited shaper adds a further ramp of ``a/j`` whose centroid lags by ``a/(2j)``
    (0.25 s with the defaults). Leading the feed-forward by both (``v_slot(t + lead) ≈ v_slot + lead·a``)
    lets the follower start its turn as early as the master did. Measured on the embedded simulator
    (upv_followme, 10 Hz packets, kalman): slot RMS 0.68 m without lead, 0.58 m with θ alone, 0.53 m with
    0.6 s, 0.47–0.49 m with 0.9–1.3 s (where acceleration noise would start to dominate on a real master).
    """
    return model.delay_s + accel_m_s2 / (2.0 * jerk_m_s3)


def design_default_gains(
    model_h: VelocityModel = DEFAULT_MODEL_H,
    model_v: VelocityModel = DEFAULT_MODEL_V,
    crossover_hz: float = DEFAULT_CROSSOVER_HZ,
    phase_margin_deg: float = DEFAULT_PHASE_MARGIN_DEG,
    integral_ratio: float = DEFAULT_INTEGRAL_RATIO,
    sample_period_s: float = DEFAULT_SAMPLE_PERIOD_S,
) -> FfpidGains:
    """Run :func:`design_ffpid` for both axes; the acceleration feed-forward inverts each axis' lag (τ)."""
    ne, _ = design_ffpid(model_h, crossover_hz, phase_margin_deg, integral_ratio, sample_period_s)
    d, _ = design_ffpid(model_v, crossover_hz, phase_margin_deg, integral_ratio, sample_period_s)
    return FfpidGains(
        ne=ne, d=d, accel_ff_h_s=model_h.tau_s, accel_ff_v_s=model_v.tau_s, lead_s=shaping_lead_s(model_h)
    )


def default_gains() -> FfpidGains:
    """The gains the ``ffpid`` controller uses by default (the default models' design, written out in
    :data:`swarm_follow.core.gains.DEFAULT_GAINS`)."""
    return DEFAULT_GAINS


def thesis_pid_margins(
    model: VelocityModel = DEFAULT_MODEL_H,
    gains: AxisGains = THESIS_GAINS_NE,
    sample_period_s: float = DEFAULT_SAMPLE_PERIOD_S,
) -> ThesisPidReport:
    """The thesis' v3 loop on ``model``: margins and the steady lag ``v/(K·kp)`` without feed-forward."""
    margins = loop_margins(gains, model, sample_period_s)
    return ThesisPidReport(margins=margins, lag_per_speed_s=1.0 / (model.gain * gains.kp))


def simulate_velocity_response(
    model: VelocityModel, t_s: np.ndarray, vel_cmd: np.ndarray, v0: float = 0.0
) -> np.ndarray:
    """Exact discrete response of ``K·e^{−θs}/(τs+1)`` to ``vel_cmd`` sampled at ``t_s``.

    The delayed command ``u(t − θ)`` is interpolated linearly (held at its first value before the start)
    and held over each sample interval: ``v[k+1] = a·v[k] + (1 − a)·K·u(t_k − θ)``, ``a = e^{−Δt/τ}``.
    """
    t = np.asarray(t_s, dtype=float)
    u = np.asarray(vel_cmd, dtype=float)
    delayed = np.interp(t - model.delay_s, t, u, left=u[0])
    dt = np.diff(t)
    a = np.exp(-dt / model.tau_s)
    v = np.empty_like(t)
    v[0] = v0
    for k in range(len(dt)):
        v[k + 1] = a[k] * v[k] + (1.0 - a[k]) * model.gain * delayed[k]
    return v


def fit_velocity_response(
    t_s: np.ndarray, vel_cmd: np.ndarray, vel_meas: np.ndarray, max_delay_s: float = 2.0
) -> VelocityModel:
    """Least-squares fit of ``(τ, θ, K)`` to a command/response record (one axis, any command shape).

    Raises ValueError on mismatched, too short, non-finite or non-increasing inputs, or a command that
    never changes (nothing to identify). Multi-start over the delay to avoid its local minima.
    """
    t = np.asarray(t_s, dtype=float)
    u = np.asarray(vel_cmd, dtype=float)
    y = np.asarray(vel_meas, dtype=float)
    if not (t.ndim == u.ndim == y.ndim == 1 and t.shape == u.shape == y.shape):
        raise ValueError(
            f"t_s, vel_cmd, vel_meas must be 1-D of equal length, got {t.shape, u.shape, y.shape}"
        )
    if t.size < 10:
        raise ValueError(f"need at least 10 samples, got {t.size}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(u)) and np.all(np.isfinite(y))):
        raise ValueError("inputs must be finite")
    if not np.all(np.diff(t) > 0.0):
        raise ValueError("t_s must be strictly increasing")
    if np.ptp(u) <= 0.0:
        raise ValueError("vel_cmd never changes: nothing to identify")
    span_s = float(t[-1] - t[0])
    v0 = float(y[0])

    def residuals(params: np.ndarray) -> np.ndarray:
        tau, delay, gain = params
        model = VelocityModel(tau_s=tau, delay_s=delay, gain=gain)
        return simulate_velocity_response(model, t, u, v0) - y

    lower = [1e-3, 0.0, 0.05]
    upper = [max(10.0, span_s), max_delay_s, 5.0]
    best = None
    for delay0 in np.linspace(0.0, max_delay_s, 5)[:-1] + 0.01:
        sol = least_squares(residuals, x0=[0.5, delay0, 1.0], bounds=(lower, upper), x_scale=[0.5, 0.1, 1.0])
        if best is None or sol.cost < best.cost:
            best = sol
    assert best is not None
    tau, delay, gain = best.x
    return VelocityModel(tau_s=float(tau), delay_s=float(delay), gain=float(gain))
