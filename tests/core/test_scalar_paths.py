"""The node core's float-arithmetic paths pinned against the numpy vector formulas they replaced."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm_follow.core.controllers import CommandLimits, OwnState, SlotTarget
from swarm_follow.core.controllers.laws import FfPidController
from swarm_follow.core.controllers.slot import _limit_velocity, slot_target
from swarm_follow.core.estimation import MasterEstimate

N_CASES = 500


def _numpy_slot(est: MasterEstimate, right_m: float, forward_m: float, down_m: float, rate_dot: float):
    psi, rate = est.heading_rad, est.heading_rate_rad_s
    c, s = math.cos(psi), math.sin(psi)
    north_m, east_m = -right_m * s + forward_m * c, right_m * c + forward_m * s
    r = np.array([north_m, east_m, down_m])
    omega_cross_r = np.array([-rate * east_m, rate * north_m, 0.0])
    tangential = np.array([-rate_dot * east_m, rate_dot * north_m, 0.0])
    centripetal = np.array([-(rate**2) * north_m, -(rate**2) * east_m, 0.0])
    return (
        est.pos_ned_m + r,
        est.vel_ned_m_s + omega_cross_r,
        est.acc_ned_m_s2 + tangential + centripetal,
    )


def test_slot_target_equals_the_vector_formula() -> None:
    rng = np.random.default_rng(0)
    for _ in range(N_CASES):
        est = MasterEstimate(
            pos_ned_m=rng.normal(0.0, 100.0, 3),
            vel_ned_m_s=rng.normal(0.0, 8.0, 3),
            acc_ned_m_s2=rng.normal(0.0, 2.0, 3),
            heading_rad=float(rng.uniform(-math.pi, math.pi)),
            heading_rate_rad_s=float(rng.normal(0.0, 0.3)),
            age_s=0.1,
            time_s=1.0,
        )
        right_m, forward_m, down_m = rng.normal(0.0, 50.0, 3).tolist()
        rate_dot = float(rng.normal(0.0, 0.1))
        got = slot_target(est, (right_m, forward_m), down_m, heading_accel_rad_s2=rate_dot)
        for ours, ref in zip(
            (got.pos_ned_m, got.vel_ned_m_s, got.acc_ned_m_s2),
            _numpy_slot(est, right_m, forward_m, down_m, rate_dot),
            strict=True,
        ):
            assert type(ours) is np.ndarray and ours.shape == (3,)
            np.testing.assert_array_equal(ours, ref)  # the same float operations: bit-identical


def _numpy_limit(v_in: np.ndarray, limits: CommandLimits, prev: np.ndarray | None, dt_s: float):
    v = np.array(v_in, dtype=float)
    sat = [False, False, False]
    speed_h = math.hypot(v[0], v[1])
    if speed_h > limits.max_speed_h_m_s:
        v[:2] *= limits.max_speed_h_m_s / speed_h
        sat[0] = True
    lo, hi = -limits.max_speed_up_m_s, limits.max_speed_down_m_s
    if not lo <= v[2] <= hi:
        v[2] = min(max(v[2], lo), hi)
        sat[1] = True
    if prev is not None and math.isfinite(limits.max_accel_m_s2):
        delta = v - prev
        max_step = limits.max_accel_m_s2 * max(dt_s, 0.0)
        norm = float(np.linalg.norm(delta))
        if norm > max_step:
            v = prev + delta * (max_step / norm)
            sat[2] = True
    return v, sat


def test_limit_velocity_equals_the_vector_formula() -> None:
    rng = np.random.default_rng(1)
    limits = CommandLimits()
    for _ in range(N_CASES):
        v = rng.normal(0.0, 8.0, 3)
        prev = None if rng.random() < 0.1 else v + rng.normal(0.0, 1.0, 3)
        dt_s = float(rng.choice([0.0, 0.05, 0.1, 0.3]))
        got, saturation = _limit_velocity(v, limits, prev, dt_s)
        ref, sat = _numpy_limit(v, limits, prev, dt_s)
        np.testing.assert_allclose(got, ref, rtol=1e-15, atol=1e-14)  # only |Δv|'s summation order differs
        assert [saturation.horizontal_speed, saturation.vertical_speed, saturation.rate] == sat


@pytest.mark.parametrize("accel_command", [0.0, 1.0])
def test_ffpid_equals_the_vector_formula(accel_command: float) -> None:
    rng = np.random.default_rng(2)
    law = FfPidController(accel_command=accel_command, ki_d=0.05)
    integral = np.zeros(3)
    prev_cmd: np.ndarray | None = None
    for tick in range(N_CASES):
        now_s = 0.1 * tick
        slot_pos = rng.normal(0.0, 1.5, 3)  # errors inside and outside the integral zone
        target = SlotTarget(slot_pos, rng.normal(0.0, 6.0, 3), rng.normal(0.0, 2.0, 3), 0.3, 0.01, now_s)
        own = OwnState(np.zeros(3), rng.normal(0.0, 6.0, 3), 0.2)
        cmd = law.update(now_s, own, target)
        # The vector formula of the class docstring, with numpy.
        error = target.pos_ned_m - own.pos_ned_m
        pending = None
        dt_s = now_s - 0.1 * (tick - 1)  # the law's dt: the difference of the tick times
        if tick > 0:
            step = np.where(np.abs(error) < law.i_zone_m, law.ki * error * dt_s, 0.0)
            pending = np.clip(integral + step, -law.i_limit_m_s, law.i_limit_m_s)
        used = integral if pending is None else pending
        raw = (
            target.vel_ned_m_s
            + law.accel_ff_s * target.acc_ned_m_s2
            + law.kp * error
            + used
            + law.kd * (target.vel_ned_m_s - own.vel_ned_m_s)
        )
        prev = own.vel_ned_m_s if prev_cmd is None else prev_cmd
        ref, sat = _numpy_limit(raw, law.limits, prev, dt_s if tick > 0 else 0.0)
        np.testing.assert_allclose(cmd.vel_ned_m_s, ref, rtol=1e-15, atol=1e-14)
        if pending is not None and not any(sat):
            integral = pending
        np.testing.assert_allclose(law._ff.integral_m_s, integral, rtol=1e-15, atol=1e-15)
        prev_cmd = cmd.vel_ned_m_s
        if accel_command:
            acc = target.acc_ned_m_s2.copy()
            if sat[0]:
                acc[:2] = 0.0
            if sat[1]:
                acc[2] = 0.0
            norm = float(np.linalg.norm(acc))
            if norm > law.limits.max_accel_m_s2:
                acc *= law.limits.max_accel_m_s2 / norm
            assert cmd.acc_ned_m_s2 is not None
            np.testing.assert_allclose(cmd.acc_ned_m_s2, acc, rtol=1e-15, atol=1e-14)
        else:
            assert cmd.acc_ned_m_s2 is None


def _angles(rng: np.random.Generator) -> list[float]:
    """Angles of every scale, with the wrap's edge cases (±π, ±2π, values a hair off zero)."""
    edges = [0.0, -0.0, math.pi, -math.pi, 2 * math.pi, -2 * math.pi, 1e-20, -1e-20, 5e-324, -1e300,
             math.nextafter(math.pi, 0.0), math.nextafter(-math.pi, 0.0)]  # fmt: skip
    scaled = (rng.uniform(-1e6, 1e6, 4 * N_CASES) * rng.random(4 * N_CASES) ** 8).tolist()
    return edges + rng.uniform(-10.0, 10.0, 4 * N_CASES).tolist() + scaled


def _same_float(ours: object, ref: object) -> bool:
    return type(ours) is float and ours == ref and math.copysign(1.0, ours) == math.copysign(1.0, float(ref))  # type: ignore[arg-type]


def test_the_angle_helpers_math_paths_equal_their_numpy_paths() -> None:
    from swarm_follow.core.geo import angle_diff_rad, track_rad, wrap_2pi

    angles = _angles(np.random.default_rng(1))
    for a, b in zip(angles, reversed(angles), strict=True):
        a64, b64 = np.float64(a), np.float64(b)  # not a Python float: the numpy path
        assert _same_float(angle_diff_rad(a, b), angle_diff_rad(a64, b64)), (a, b)
        # numpy's arctan2 is its own SIMD code on AVX-512 machines, within 1 ulp of the C library's atan2
        ours, ref = track_rad(a, b), float(track_rad(a64, b64))
        assert type(ours) is float and abs(ours - ref) <= math.ulp(ref), (a, b)
        assert _same_float(wrap_2pi(a), wrap_2pi(a64)), a


@pytest.mark.parametrize("args", [(math.nan, 0.0), (0.0, math.inf), (-math.inf, 1.0)])
def test_the_angle_helpers_math_paths_reject_what_their_numpy_paths_reject(args: tuple[float, float]) -> None:
    from swarm_follow.core.geo import GeoError, angle_diff_rad, track_rad, wrap_2pi

    bad = next(a for a in args if not math.isfinite(a))
    for f, fargs in ((angle_diff_rad, args), (track_rad, args), (wrap_2pi, (bad,))):
        for conv in (float, np.float64):
            with pytest.raises(GeoError, match="must be finite"):
                f(*map(conv, fargs))
