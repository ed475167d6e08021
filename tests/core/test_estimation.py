"""Master estimators and the clock-offset estimator."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm_follow.core.estimation import (
    ClockOffsetEstimator,
    MasterObservation,
    estimator_names,
    make_estimator,
    wrap_angle_rad,
)

CLOCK_DIFF_S = 1234.5  # follower clock = master clock + this
MIN_LATENCY_S = 0.05


def obs(
    master_time_s: float,
    pos: tuple[float, float, float] | np.ndarray = (0.0, 0.0, -20.0),
    vel: tuple[float, float, float] | np.ndarray = (0.0, 0.0, 0.0),
    latency_s: float = MIN_LATENCY_S,
    heading_rad: float = 0.0,
    heading_rate_rad_s: float = 0.0,
    acc: np.ndarray | None = None,
) -> MasterObservation:
    return MasterObservation(
        master_time_s=master_time_s,
        recv_time_s=master_time_s + CLOCK_DIFF_S + latency_s,
        pos_ned_m=np.asarray(pos, dtype=float),
        vel_ned_m_s=np.asarray(vel, dtype=float),
        acc_ned_m_s2=acc,
        heading_rad=heading_rad,
        heading_rate_rad_s=heading_rate_rad_s,
    )


# --- clock offset -------------------------------------------------------------------------------


def test_clock_offset_converges_to_clock_difference_plus_min_latency_under_jitter() -> None:
    rng = np.random.default_rng(1)
    clock = ClockOffsetEstimator(window_s=10.0)
    for k in range(300):
        master_s = 100.0 + 0.1 * k
        latency_s = MIN_LATENCY_S + rng.exponential(0.03)
        clock.update(master_s, master_s + CLOCK_DIFF_S + latency_s)
    assert clock.offset_s is not None
    # The minimum of 100 exponential samples (mean 30 ms) is within a few ms of the floor.
    assert CLOCK_DIFF_S + MIN_LATENCY_S <= clock.offset_s < CLOCK_DIFF_S + MIN_LATENCY_S + 0.005


def test_clock_offset_ignores_duplicates_and_late_packets_and_tracks_drift() -> None:
    clock = ClockOffsetEstimator(window_s=5.0)
    for k in range(100):
        master_s = 0.1 * k
        clock.update(master_s, master_s + CLOCK_DIFF_S + MIN_LATENCY_S)
        clock.update(master_s, master_s + CLOCK_DIFF_S + MIN_LATENCY_S + 0.2)  # duplicate, later
        if k > 5:
            old_s = master_s - 0.5  # out of order: an old packet arriving now
            clock.update(old_s, master_s + CLOCK_DIFF_S + MIN_LATENCY_S)
    assert clock.offset_s == pytest.approx(CLOCK_DIFF_S + MIN_LATENCY_S, abs=1e-9)
    # Drift: the follower's clock runs 100 ppm fast; the window follows it.
    for k in range(100, 400):
        master_s = 0.1 * k
        clock.update(master_s, master_s * 1.0001 + CLOCK_DIFF_S + MIN_LATENCY_S)
    assert clock.offset_s == pytest.approx(CLOCK_DIFF_S + MIN_LATENCY_S + 39.9 * 1e-4, abs=6e-4)


def test_clock_offset_recovers_from_a_master_reboot_but_not_from_one_late_packet() -> None:
    clock = ClockOffsetEstimator(window_s=10.0, step_threshold_s=1.0, step_confirm=3)
    for k in range(50):
        assert not clock.update(500.0 + 0.1 * k, 500.0 + 0.1 * k + CLOCK_DIFF_S + MIN_LATENCY_S)
    before = clock.offset_s
    # One packet 3 s late: candidate only, no step, offset unchanged.
    assert not clock.update(502.0, 505.0 + CLOCK_DIFF_S + MIN_LATENCY_S)
    assert not clock.update(505.0, 505.0 + CLOCK_DIFF_S + MIN_LATENCY_S)
    assert clock.offset_s == before
    # Reboot: the master's clock restarts at 0.2 s while the follower's goes on.
    recv0 = 506.0 + CLOCK_DIFF_S
    stepped = [clock.update(0.2 + 0.1 * k, recv0 + 0.1 * k + MIN_LATENCY_S) for k in range(3)]
    assert stepped == [False, False, True]
    assert clock.offset_s == pytest.approx(recv0 - 0.2 + MIN_LATENCY_S)


def test_clock_offset_latency_compensation_and_errors() -> None:
    clock = ClockOffsetEstimator(assumed_min_latency_s=MIN_LATENCY_S)
    with pytest.raises(RuntimeError):
        clock.to_follower_s(1.0)
    clock.update(10.0, 10.0 + CLOCK_DIFF_S + MIN_LATENCY_S)
    assert clock.to_follower_s(10.0) == pytest.approx(10.0 + CLOCK_DIFF_S)  # the true send time
    assert clock.to_master_s(clock.to_follower_s(12.0)) == pytest.approx(12.0)
    with pytest.raises(ValueError):
        clock.update(math.nan, 1.0)
    with pytest.raises(ValueError):
        ClockOffsetEstimator(window_s=0.0)


# --- estimators ---------------------------------------------------------------------------------


def test_registry() -> None:
    assert estimator_names() == ["none", "cv", "kalman"]
    with pytest.raises(ValueError, match="none, cv, kalman"):
        make_estimator("magic")
    with pytest.raises(ValueError, match="kalman"):
        make_estimator("kalman", not_a_param=1.0)
    with pytest.raises(ValueError):
        make_estimator("kalman", pos_std_m=-1.0)
    with pytest.raises(ValueError, match="numbers"):
        make_estimator("cv", window_s="ten")
    assert make_estimator("kalman", assumed_min_latency_s="0.05").name == "kalman"


def test_observation_validation() -> None:
    with pytest.raises(ValueError, match="pos_ned_m"):
        obs(0.0, pos=(0.0, math.nan, 0.0))
    with pytest.raises(ValueError, match="3 components"):
        MasterObservation(0.0, 0.0, np.zeros(2), np.zeros(3), None, 0.0, 0.0)


@pytest.mark.parametrize("name", ["none", "cv", "kalman"])
def test_none_before_first_update_and_after_reset(name: str) -> None:
    est = make_estimator(name)
    assert est.estimate(5.0) is None
    est.update(obs(1.0, vel=(1.0, 0.0, 0.0)))
    assert est.estimate(CLOCK_DIFF_S + 2.0) is not None
    est.reset()
    assert est.estimate(CLOCK_DIFF_S + 2.0) is None


def test_none_returns_the_last_packet_and_its_age() -> None:
    est = make_estimator("none")
    est.update(obs(10.0, pos=(1.0, 2.0, -3.0), vel=(4.0, 0.0, 0.0), heading_rad=0.5, heading_rate_rad_s=0.1))
    now_s = 10.0 + CLOCK_DIFF_S + 0.8
    e = est.estimate(now_s)
    assert e is not None
    np.testing.assert_allclose(e.pos_ned_m, [1.0, 2.0, -3.0])
    assert e.heading_rad == pytest.approx(0.5)
    assert e.age_s == pytest.approx(0.8 - MIN_LATENCY_S)  # the min latency is absorbed in the offset
    assert e.time_s == now_s
    assert e.source_master_time_s == 10.0  # identifies the packet (per-packet control laws use it)
    np.testing.assert_allclose(e.acc_ned_m_s2, np.zeros(3))


def test_cv_predicts_along_velocity_and_heading_rate_with_latency_compensation() -> None:
    est = make_estimator("cv", assumed_min_latency_s=MIN_LATENCY_S)
    est.update(
        obs(10.0, pos=(0.0, 0.0, -20.0), vel=(3.0, -4.0, 0.5), heading_rad=3.0, heading_rate_rad_s=0.5)
    )
    now_s = 10.0 + CLOCK_DIFF_S + 0.6  # 0.6 s after sending
    e = est.estimate(now_s)
    assert e is not None
    assert e.age_s == pytest.approx(0.6)
    np.testing.assert_allclose(e.pos_ned_m, [1.8, -2.4, -19.7])
    assert e.heading_rad == pytest.approx(wrap_angle_rad(3.3))
    assert e.heading_rad < 0  # wrapped across ±π


@pytest.mark.parametrize("name", ["none", "cv", "kalman"])
def test_out_of_order_and_duplicate_packets_are_ignored(name: str) -> None:
    est = make_estimator(name)
    for k in range(10):
        est.update(obs(0.1 * k, pos=(0.5 * k, 0.0, -20.0), vel=(5.0, 0.0, 0.0)))
    now_s = 1.0 + CLOCK_DIFF_S + MIN_LATENCY_S
    reference = est.estimate(now_s)
    est.update(obs(0.9, pos=(99.0, 99.0, 99.0), vel=(5.0, 0.0, 0.0)))  # duplicate time, garbage content
    est.update(obs(0.35, pos=(-99.0, 0.0, 0.0), vel=(0.0, 0.0, 0.0), latency_s=0.7))  # late, old
    after = est.estimate(now_s)
    assert reference is not None and after is not None
    np.testing.assert_allclose(after.pos_ned_m, reference.pos_ned_m)
    assert after.age_s == pytest.approx(reference.age_s)


@pytest.mark.parametrize("name", ["none", "cv", "kalman"])
def test_estimators_restart_after_master_reboot(name: str) -> None:
    est = make_estimator(name)
    for k in range(30):
        est.update(obs(300.0 + 0.1 * k, pos=(0.5 * k, 0.0, -20.0), vel=(5.0, 0.0, 0.0)))
    recv_base = 310.0 + CLOCK_DIFF_S
    for k in range(3):  # the master's clock restarted at 1 s; position continues elsewhere
        est.update(
            MasterObservation(
                1.0 + 0.1 * k, recv_base + 0.1 * k, np.array([50.0, 0, -20]), np.zeros(3), None, 0, 0
            )
        )
    e = est.estimate(recv_base + 0.2)
    assert e is not None
    np.testing.assert_allclose(e.pos_ned_m, [50.0, 0.0, -20.0], atol=1e-6)
    assert e.age_s == pytest.approx(0.0, abs=1e-9)


def test_kalman_is_exact_on_noiseless_constant_velocity_and_learns_acceleration() -> None:
    est = make_estimator("kalman")
    for k in range(100):
        t = 0.1 * k
        est.update(obs(t, pos=(2.0 * t, -1.0 * t, -20.0), vel=(2.0, -1.0, 0.0)))
    now_s = 9.9 + CLOCK_DIFF_S + MIN_LATENCY_S + 0.5
    e = est.estimate(now_s)
    assert e is not None
    np.testing.assert_allclose(e.pos_ned_m, [2.0 * 10.4, -10.4, -20.0], atol=1e-3)
    np.testing.assert_allclose(e.vel_ned_m_s, [2.0, -1.0, 0.0], atol=1e-4)
    # Constant acceleration 1.5 m/s² north, not sent: the filter infers it from the velocities (predicted
    # with a constant acceleration here, accel_decay_s = 0).
    est2 = make_estimator("kalman", accel_decay_s=0.0)
    for k in range(100):
        t = 0.1 * k
        est2.update(obs(t, pos=(0.75 * t * t, 0.0, -20.0), vel=(1.5 * t, 0.0, 0.0)))
    e2 = est2.estimate(9.9 + CLOCK_DIFF_S + MIN_LATENCY_S + 0.5)
    assert e2 is not None
    assert e2.acc_ned_m_s2[0] == pytest.approx(1.5, abs=0.05)
    assert e2.pos_ned_m[0] == pytest.approx(0.75 * 10.4**2, abs=0.05)
    # The same with the acceleration sent in the packets: fused, and right from the first few packets.
    est3 = make_estimator("kalman", accel_decay_s=0.0)
    for k in range(5):
        t = 0.1 * k
        est3.update(
            obs(t, pos=(0.75 * t * t, 0.0, -20.0), vel=(1.5 * t, 0.0, 0.0), acc=np.array([1.5, 0, 0]))
        )
    e3 = est3.estimate(0.4 + CLOCK_DIFF_S + MIN_LATENCY_S + 0.5)
    assert e3 is not None
    assert e3.acc_ned_m_s2[0] == pytest.approx(1.5, abs=0.01)
    assert e3.pos_ned_m[0] == pytest.approx(0.75 * 0.9**2, abs=0.01)


def test_kalman_heading_is_continuous_across_pi() -> None:
    est = make_estimator("kalman")
    rate = 0.2
    for k in range(60):
        t = 0.1 * k
        est.update(obs(t, heading_rad=wrap_angle_rad(2.8 + rate * t), heading_rate_rad_s=rate))
    e = est.estimate(5.9 + CLOCK_DIFF_S + MIN_LATENCY_S + 0.5)
    assert e is not None
    expected = wrap_angle_rad(2.8 + rate * 6.4)
    assert abs(wrap_angle_rad(e.heading_rad - expected)) < 1e-3
    assert e.heading_rate_rad_s == pytest.approx(rate, abs=1e-3)


def test_horizon_is_capped() -> None:
    est = make_estimator("cv", max_horizon_s=2.0)
    est.update(obs(0.0, vel=(10.0, 0.0, 0.0)))
    e = est.estimate(CLOCK_DIFF_S + MIN_LATENCY_S + 30.0)
    assert e is not None
    assert e.pos_ned_m[0] == pytest.approx(20.0)
    assert e.age_s == pytest.approx(30.0)


def _true_master(t_s: float) -> tuple[np.ndarray, np.ndarray]:
    """A smooth weaving track: 6 m/s north, ±4 m/s sinusoidal east weave, slow climb and sink."""
    pos = np.array([6.0 * t_s, 20.0 * math.sin(0.2 * t_s), -20.0 - 3.0 * math.sin(0.1 * t_s)])
    vel = np.array([6.0, 4.0 * math.cos(0.2 * t_s), -0.3 * math.cos(0.1 * t_s)])
    return pos, vel


def _rms_error(name: str, seed: int, period_s: float, loss: float) -> float:
    """Position RMS at 10 Hz ticks against the truth: noisy, delayed (50 ms + jitter), lossy packets."""
    rng = np.random.default_rng(seed)
    est = make_estimator(name)
    packets = []
    for k in range(int(60.0 / period_s)):
        t = k * period_s
        if rng.random() < loss:
            continue
        pos, vel = _true_master(t)
        latency = MIN_LATENCY_S + rng.exponential(0.05)
        packets.append(
            MasterObservation(
                master_time_s=t,
                recv_time_s=t + CLOCK_DIFF_S + latency,
                pos_ned_m=pos + rng.normal(0.0, 0.5, 3),
                vel_ned_m_s=vel + rng.normal(0.0, 0.3, 3),
                acc_ned_m_s2=None,
                heading_rad=0.0,
                heading_rate_rad_s=0.0,
            )
        )
    packets.sort(key=lambda p: p.recv_time_s)  # jitter reorders some
    errors = []
    i = 0
    for tick in range(1, 600):
        now_s = CLOCK_DIFF_S + 0.1 * tick + 0.03
        while i < len(packets) and packets[i].recv_time_s <= now_s:
            est.update(packets[i])
            i += 1
        e = est.estimate(now_s)
        if e is None or tick < 100:  # skip the first 10 s (filter convergence, clock window)
            continue
        true_pos, _ = _true_master(now_s - CLOCK_DIFF_S)
        errors.append(float(np.linalg.norm(e.pos_ned_m - true_pos)))
    return float(np.sqrt(np.mean(np.square(errors))))


@pytest.mark.parametrize(("period_s", "loss"), [(0.1, 0.2), (0.5, 0.1), (1.0, 0.0)])
def test_kalman_beats_cv_beats_none_on_noisy_delayed_lossy_packets(period_s: float, loss: float) -> None:
    for seed in (3, 4):
        rms = {name: _rms_error(name, seed, period_s, loss) for name in ("none", "cv", "kalman")}
        assert rms["kalman"] <= rms["cv"], rms
        assert rms["cv"] < rms["none"], rms


@pytest.mark.parametrize("dt_s", [0.05, 0.7, 2.0])
def test_hand_written_process_noise_equals_filterpys(dt_s: float) -> None:
    from filterpy.common import Q_continuous_white_noise
    from scipy.linalg import block_diag

    from swarm_follow.core.estimation.kalman import _ca_transition, _white_accel_q, _white_jerk_q

    expected = block_diag(
        *[Q_continuous_white_noise(dim=3, dt=dt_s, spectral_density=q) for q in (1.5, 1.5, 0.3)]
    )
    np.testing.assert_allclose(_white_jerk_q(dt_s, (1.5, 1.5, 0.3)), expected, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(
        _white_accel_q(dt_s, 0.4), Q_continuous_white_noise(dim=2, dt=dt_s, spectral_density=0.4), rtol=1e-12
    )
    f_axis = np.array([[1.0, dt_s, dt_s**2 / 2], [0.0, 1.0, dt_s], [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(_ca_transition(dt_s), np.kron(np.eye(3), f_axis))


def test_decaying_acceleration_prediction_matches_its_ode() -> None:
    """``ȧ = −a/τa``: integrate p, v, a numerically and compare with the closed-form transition."""
    from swarm_follow.core.estimation.kalman import _ca_transition, _prediction_transition

    tau_a, horizon_s = 1.0, 1.7
    x0 = np.array([1.0, 2.0, 3.0] * 3)
    p, v, a = 1.0, 2.0, 3.0
    n = 100000
    h = horizon_s / n
    for _ in range(n):
        p += v * h + 0.5 * a * h * h
        v += a * h
        a -= a / tau_a * h
    predicted = _prediction_transition(horizon_s, tau_a) @ x0
    np.testing.assert_allclose(predicted[:3], [p, v, a], rtol=1e-4)
    np.testing.assert_allclose(_prediction_transition(0.3, 0.0), _ca_transition(0.3))
    # A long decay time tends to constant acceleration.
    np.testing.assert_allclose(_prediction_transition(0.3, 1e4), _ca_transition(0.3), atol=1e-4)
    # The default estimator lets a learnt acceleration fade over the prediction horizon.
    est = make_estimator("kalman")
    for k in range(100):
        t = 0.1 * k
        est.update(obs(t, pos=(0.75 * t * t, 0.0, -20.0), vel=(1.5 * t, 0.0, 0.0)))
    e = est.estimate(9.9 + CLOCK_DIFF_S + MIN_LATENCY_S + 1.0)
    assert e is not None
    assert e.acc_ned_m_s2[0] == pytest.approx(1.5 * math.exp(-1.0), abs=0.05)


@pytest.mark.parametrize("with_acc", [False, True])
@pytest.mark.parametrize("accel_decay_s", [0.0, 1.0])
def test_scalar_kalman_equals_the_matrix_filter_on_random_packets(
    with_acc: bool, accel_decay_s: float
) -> None:
    """The per-axis float filter the nodes run gives the 9-state numpy filter's numbers (rounding only)."""
    from swarm_follow.core.estimation.kalman import KalmanEstimator, _MatrixKalmanEstimator

    rng = np.random.default_rng(17)
    scalar = KalmanEstimator(accel_decay_s=accel_decay_s)
    matrix = _MatrixKalmanEstimator(accel_decay_s=accel_decay_s)
    t_s = 0.0
    for _ in range(300):
        t_s += float(rng.choice([0.05, 0.1, 0.1, 0.2, 1.0]))
        packet = MasterObservation(
            master_time_s=t_s,
            recv_time_s=t_s + CLOCK_DIFF_S + float(rng.exponential(0.03)),
            pos_ned_m=rng.normal(0.0, 50.0, 3),
            vel_ned_m_s=rng.normal(0.0, 5.0, 3),
            acc_ned_m_s2=rng.normal(0.0, 2.0, 3) if with_acc else None,
            heading_rad=float(rng.uniform(-math.pi, math.pi)),
            heading_rate_rad_s=float(rng.normal(0.0, 0.3)),
        )
        scalar.update(packet)
        matrix.update(packet)
        now_s = t_s + CLOCK_DIFF_S + float(rng.uniform(0.0, 1.5))
        a, b = scalar.estimate(now_s), matrix.estimate(now_s)
        assert a is not None and b is not None
        for field in ("pos_ned_m", "vel_ned_m_s", "acc_ned_m_s2"):
            np.testing.assert_allclose(getattr(a, field), getattr(b, field), rtol=1e-12, atol=1e-11)
            assert type(getattr(a, field)) is np.ndarray and getattr(a, field).shape == (3,)
        assert a.heading_rad == pytest.approx(b.heading_rad, abs=1e-11)
        assert a.heading_rate_rad_s == pytest.approx(b.heading_rate_rad_s, abs=1e-11)
        assert (a.age_s, a.time_s, a.source_master_time_s) == (b.age_s, b.time_s, b.source_master_time_s)
    assert matrix._kf is not None
    for axis in range(3):
        block = matrix._kf.P[3 * axis : 3 * axis + 3, 3 * axis : 3 * axis + 3]
        upper = [block[0, 0], block[0, 1], block[0, 2], block[1, 1], block[1, 2], block[2, 2]]
        np.testing.assert_allclose(scalar._cov[axis], upper, rtol=1e-10, atol=1e-14)


def test_matrix_kalman_equals_filterpys_kalman_filter() -> None:
    """The numpy reference (:class:`_Kalman`) is filterpy's ``KalmanFilter`` (Joseph-form update)."""
    from filterpy.kalman import KalmanFilter

    from swarm_follow.core.estimation.kalman import _ca_transition, _Kalman, _white_jerk_q

    rng = np.random.default_rng(5)
    h = np.eye(9)[[0, 1, 3, 4, 6, 7]]
    r = np.diag(np.tile([0.3, 0.2], 3) ** 2)
    ref = KalmanFilter(dim_x=9, dim_z=6)
    ref.x = rng.normal(0.0, 10.0, (9, 1))
    ref.P = np.diag(rng.uniform(0.1, 5.0, 9))
    ref.H, ref.R = h, r
    ours = _Kalman(ref.x.copy(), ref.P.copy(), h=h, r=r)
    for _ in range(100):
        dt_s = float(rng.choice([0.05, 0.1, 1.0]))
        f, q = _ca_transition(dt_s), _white_jerk_q(dt_s, (0.625, 0.625, 0.3))
        ref.F, ref.Q = f, q
        ref.predict()
        ours.predict(f, q)
        z = rng.normal(0.0, 10.0, (6, 1))
        ref.update(z)
        ours.update(z)
        np.testing.assert_allclose(ours.x, ref.x, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(ours.P, ref.P, rtol=1e-12, atol=1e-14)
