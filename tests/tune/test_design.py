"""Loop design: the designed ffpid loop meets its margins, the thesis loop's lag, the response fitter."""

from __future__ import annotations

import math

import control as ct
import numpy as np
import pytest

from swarm_follow.design import (
    DEFAULT_MODEL_H,
    DEFAULT_MODEL_V,
    AxisGains,
    VelocityModel,
    default_gains,
    design_default_gains,
    design_ffpid,
    fit_velocity_response,
    loop_delay_s,
    loop_margins,
    plant_tf,
    shaping_lead_s,
    simulate_velocity_response,
    thesis_pid_margins,
)


@pytest.mark.parametrize(
    ("model", "crossover_hz", "pm_deg"),
    [
        (DEFAULT_MODEL_H, 0.15, 60.0),
        (DEFAULT_MODEL_H, 0.25, 55.0),
        (VelocityModel(tau_s=1.0, delay_s=0.2), 0.1, 60.0),
        (VelocityModel(tau_s=0.3, delay_s=0.05, gain=0.9), 0.3, 65.0),
    ],
)
def test_designed_loop_meets_its_margins(model: VelocityModel, crossover_hz: float, pm_deg: float) -> None:
    gains, margins = design_ffpid(model, crossover_hz=crossover_hz, phase_margin_deg=pm_deg)
    assert margins.stable
    # Closed form uses the exact delay, the check a 4th-order Padé: they agree to a fraction of a degree.
    assert margins.phase_margin_deg >= pm_deg - 0.5
    assert margins.crossover_hz == pytest.approx(crossover_hz, rel=0.02)
    assert margins.gain_margin_db >= 6.0
    assert gains.kp > 0 and gains.kd >= 0 and gains.ki >= 0
    assert margins.bandwidth_hz > crossover_hz  # T = L/(1+L) rolls off above crossover
    assert margins.overshoot_pct < 25.0
    assert math.isfinite(margins.settling_time_s) and margins.settling_time_s < 40.0


def test_default_gains_are_the_designs_output() -> None:
    designed = design_default_gains()
    cached = default_gains()
    for axis_designed, axis_cached in ((designed.ne, cached.ne), (designed.d, cached.d)):
        for name in ("kp", "ki", "kd"):
            assert getattr(axis_cached, name) == pytest.approx(getattr(axis_designed, name), rel=1e-5)
    assert cached.accel_ff_h_s == DEFAULT_MODEL_H.tau_s
    assert cached.accel_ff_v_s == DEFAULT_MODEL_V.tau_s
    assert cached.lead_s == pytest.approx(designed.lead_s)
    # θ plus half the jerk ramp of ArduCopter's default shaper (2.5 m/s², 5 m/s³)
    assert shaping_lead_s(DEFAULT_MODEL_H) == pytest.approx(DEFAULT_MODEL_H.delay_s + 0.25)


def test_default_loop_step_response_settles() -> None:
    margins = loop_margins(default_gains().ne, DEFAULT_MODEL_H)
    assert margins.stable and margins.phase_margin_deg >= 59.5 and margins.gain_margin_db >= 6.0
    assert margins.settling_time_s < 25.0


def test_feed_forward_tracks_a_ramp_with_zero_steady_error() -> None:
    """Linear loop with ffpid: E = (1 − P·FF)/(1 + P·C)·R, FF = s + τs²; ramp at 5 m/s, delayed plant."""
    model = DEFAULT_MODEL_H
    gains = default_gains().ne
    plant = plant_tf(model)
    s = ct.tf("s")
    ff = s + model.tau_s * s**2
    controller = ct.tf([gains.kd, gains.kp, gains.ki], [1.0, 0.0])
    error_tf = ct.minreal((1 - plant * ff) / (1 + plant * controller), verbose=False)
    t = np.linspace(0.0, 80.0, 8001)
    ramp = 5.0 * t
    resp = ct.forced_response(error_tf, T=t, U=ramp)
    assert abs(resp.outputs[-1]) < 0.01
    # The loop delay only costs a transient of about v·θ when the ramp starts (a velocity step).
    assert np.max(np.abs(resp.outputs)) < 1.1 * 5.0 * loop_delay_s(model)


def test_thesis_pid_loop_is_stable_but_lags_v_over_kp() -> None:
    report = thesis_pid_margins(DEFAULT_MODEL_H)
    assert report.margins.stable
    assert report.margins.gain_margin_db > 6.0
    assert report.steady_lag_m(5.0) == pytest.approx(25.0)
    # Independent check on the linear loop: the error of u = kp·e + kd·ė against a 5 m/s ramp.
    gains = AxisGains(kp=0.2, ki=0.0, kd=0.29)
    plant = plant_tf(DEFAULT_MODEL_H)
    controller = ct.tf([gains.kd, gains.kp], [1.0])
    error_tf = ct.minreal(1 / (1 + plant * controller), verbose=False)
    t = np.linspace(0.0, 120.0, 12001)
    resp = ct.forced_response(error_tf, T=t, U=5.0 * t)
    assert resp.outputs[-1] == pytest.approx(report.steady_lag_m(5.0), rel=0.01)
    # And it is much slower than the designed loop.
    designed = loop_margins(default_gains().ne, DEFAULT_MODEL_H)
    assert report.margins.crossover_hz < designed.crossover_hz / 3.0


def test_unreachable_design_is_rejected() -> None:
    with pytest.raises(ValueError, match="lower the crossover"):
        design_ffpid(VelocityModel(tau_s=2.0, delay_s=0.5), crossover_hz=1.0, phase_margin_deg=60.0)
    with pytest.raises(ValueError):
        design_ffpid(DEFAULT_MODEL_H, crossover_hz=-1.0)


def _step_record(model: VelocityModel, rng: np.random.Generator, noise_m_s: float) -> tuple[np.ndarray, ...]:
    t = np.arange(0.0, 12.0, 0.02)
    cmd = np.where(t >= 1.0, 1.0, 0.0) + np.where(t >= 6.0, -1.5, 0.0)
    meas = simulate_velocity_response(model, t, cmd) + rng.normal(0.0, noise_m_s, t.size)
    return t, cmd, meas


@pytest.mark.parametrize(
    "true_model",
    [
        VelocityModel(tau_s=0.5, delay_s=0.1, gain=1.0),
        VelocityModel(tau_s=1.2, delay_s=0.25, gain=0.95),
        VelocityModel(tau_s=0.2, delay_s=0.0, gain=1.0),
    ],
)
def test_fitter_recovers_a_known_first_order_model(true_model: VelocityModel) -> None:
    rng = np.random.default_rng(7)
    t, cmd, meas = _step_record(true_model, rng, noise_m_s=0.03)
    fitted = fit_velocity_response(t, cmd, meas)
    assert fitted.tau_s == pytest.approx(true_model.tau_s, rel=0.05)
    assert fitted.delay_s == pytest.approx(true_model.delay_s, abs=0.03)
    assert fitted.gain == pytest.approx(true_model.gain, rel=0.03)


def test_fitter_rejects_bad_input() -> None:
    t = np.arange(0.0, 1.0, 0.05)
    with pytest.raises(ValueError, match="never changes"):
        fit_velocity_response(t, np.ones_like(t), np.ones_like(t))
    with pytest.raises(ValueError, match="equal length"):
        fit_velocity_response(t, np.ones(3), np.ones_like(t))
    with pytest.raises(ValueError, match="increasing"):
        fit_velocity_response(t[::-1], np.arange(t.size, dtype=float), np.ones_like(t))
    with pytest.raises(ValueError):
        VelocityModel(tau_s=0.0, delay_s=0.1)


def _sim_step(axis: int, step_m_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A GUIDED velocity step on the embedded simulator's copter (commands re-sent at 10 Hz)."""
    from swarm_follow.sim.copter import CopterMode, SimCopter

    dt_s = 0.02
    copter = SimCopter(39.4825, -0.3465, 10.0)
    copter.step(dt_s)
    assert copter.set_mode(CopterMode.GUIDED) and copter.arm() and copter.takeoff(10.0)
    for _ in range(round(12.0 / dt_s)):
        copter.step(dt_s)
    t, cmd, meas = [], [], []
    for k in range(round(12.0 / dt_s)):
        u = step_m_s if k * dt_s >= 1.0 else 0.0
        if k % 5 == 0:
            vel = [0.0, 0.0, 0.0]
            vel[axis] = u
            copter.set_guided_target(0x09C7, None, (vel[0], vel[1], vel[2]), (0.0, 0.0, 0.0), 0.0, 0.0)
        copter.step(dt_s)
        t.append((k + 1) * dt_s)
        cmd.append(u)
        meas.append(copter.vel[axis])
    return np.array(t), np.array(cmd), np.array(meas)


@pytest.mark.parametrize(("axis", "model"), [(0, DEFAULT_MODEL_H), (2, DEFAULT_MODEL_V)])
def test_default_models_match_the_embedded_simulator(axis: int, model: VelocityModel) -> None:
    """The defaults are the fit to the simulator's 1 m/s step (+0.03 s telemetry age): flags a stale model."""
    fitted = fit_velocity_response(*_sim_step(axis, 1.0))
    assert fitted.tau_s == pytest.approx(model.tau_s, rel=0.2)
    assert fitted.delay_s + 0.03 == pytest.approx(model.delay_s, abs=0.05)
    assert fitted.gain == pytest.approx(1.0, abs=0.06)
