"""Follower laws: slot geometry, closed-loop behaviour on a lagged plant, limits, robustness, registry."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from swarm_follow.core.controllers import (
    Command,
    CommandLimits,
    ControlError,
    Controller,
    OwnState,
    SlotTarget,
    controller_names,
    limit_velocity,
    make_controller,
    slot_target,
)
from swarm_follow.core.estimation import MasterEstimate, MasterObservation, make_estimator
from swarm_follow.design import default_gains

SLOT_BEHIND = (0.0, -50.0)  # (right_m, forward_m): the thesis' follower 50 m behind the master
SPEED_M_S = 5.0


def estimate_at(
    pos: np.ndarray,
    vel: np.ndarray,
    acc: np.ndarray | None = None,
    heading_rad: float = 0.0,
    rate_rad_s: float = 0.0,
    t_s: float = 0.0,
    source_s: float | None = None,
) -> MasterEstimate:
    return MasterEstimate(
        pos_ned_m=np.asarray(pos, dtype=float),
        vel_ned_m_s=np.asarray(vel, dtype=float),
        acc_ned_m_s2=np.zeros(3) if acc is None else np.asarray(acc, dtype=float),
        heading_rad=heading_rad,
        heading_rate_rad_s=rate_rad_s,
        age_s=0.0,
        time_s=t_s,
        source_master_time_s=source_s,
    )


# --- slot geometry ------------------------------------------------------------------------------


def test_slot_offset_rotation_follows_the_architecture_convention() -> None:
    master = estimate_at(np.array([100.0, 200.0, -20.0]), np.zeros(3))
    s = slot_target(master, (0.0, -50.0))
    np.testing.assert_allclose(s.pos_ned_m, [50.0, 200.0, -20.0])
    east_facing = estimate_at(np.zeros(3), np.zeros(3), heading_rad=math.pi / 2)
    # right of an east-facing master is south; forward is east
    np.testing.assert_allclose(slot_target(east_facing, (10.0, 0.0)).pos_ned_m, [-10.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(slot_target(east_facing, (0.0, 10.0)).pos_ned_m, [0.0, 10.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(slot_target(master, (0.0, 0.0), offset_down_m=3.0).pos_ned_m, [100, 200, -17])
    assert s.yaw_rad == 0.0


def test_slot_velocity_and_acceleration_include_the_rotation_terms() -> None:
    """Compare with finite differences of the slot position of a master that turns and accelerates."""
    rate = 0.3
    acc = np.array([0.5, -0.2, 0.1])
    vel0 = np.array([3.0, 1.0, 0.0])

    def slot_at(t: float) -> SlotTarget:
        pos = vel0 * t + 0.5 * acc * t * t
        return slot_target(estimate_at(pos, vel0 + acc * t, acc, 0.7 + rate * t, rate), (20.0, -35.0))

    h = 1e-4
    t0 = 2.0
    numeric_vel = (slot_at(t0 + h).pos_ned_m - slot_at(t0 - h).pos_ned_m) / (2 * h)
    numeric_acc = (slot_at(t0 + h).pos_ned_m - 2 * slot_at(t0).pos_ned_m + slot_at(t0 - h).pos_ned_m) / h**2
    np.testing.assert_allclose(slot_at(t0).vel_ned_m_s, numeric_vel, atol=1e-6)
    np.testing.assert_allclose(slot_at(t0).acc_ned_m_s2, numeric_acc, atol=1e-3)
    assert slot_at(t0).yaw_rate_rad_s == rate


# --- a closed-loop plant: first-order velocity lag with an acceleration limit, 100 Hz ---------------


class LaggedCopter:
    """``v̇ = (u(t − delay) − v)/τ`` with ``|v̇| ≤ accel_max``; the linear part is design.DEFAULT_MODEL_H."""

    def __init__(self, pos: np.ndarray, tau_s: float = 0.5, delay_s: float = 0.1, accel_max: float = 3.0):
        self.pos = np.array(pos, dtype=float)
        self.vel = np.zeros(3)
        self.tau_s, self.delay_s, self.accel_max = tau_s, delay_s, accel_max
        self._queue: list[tuple[float, np.ndarray]] = []
        self._cmd = np.zeros(3)

    def command(self, t_s: float, vel: np.ndarray) -> None:
        self._queue.append((t_s + self.delay_s, vel))

    def step(self, t_s: float, dt_s: float) -> None:
        while self._queue and self._queue[0][0] <= t_s + 1e-9:
            self._cmd = self._queue.pop(0)[1]
        acc = (self._cmd - self.vel) / self.tau_s + self.feed_forward(t_s)
        norm = float(np.linalg.norm(acc))
        if norm > self.accel_max:
            acc *= self.accel_max / norm
        self.vel = self.vel + acc * dt_s
        self.pos = self.pos + self.vel * dt_s

    def feed_forward(self, t_s: float) -> np.ndarray:
        """The acceleration added to the velocity loop's (none: the plant takes velocities only)."""
        return np.zeros(3)


MasterFn = Callable[[float], MasterEstimate]


def straight_then_turn(rotate: bool, turn_s: float = 20.0) -> MasterFn:
    """North at 5 m/s for 40 s, a 90° right turn at constant speed over ``turn_s``, then east.

    With ``rotate`` the heading follows the track (the formation rotates); otherwise it stays north,
    as in the thesis' flight.
    """
    t1, w = 40.0, (math.pi / 2) / turn_s
    radius = SPEED_M_S / w

    def master(t: float) -> MasterEstimate:
        if t < t1:
            return estimate_at(np.array([SPEED_M_S * t, 0, -20.0]), np.array([SPEED_M_S, 0, 0]), t_s=t)
        if t < t1 + turn_s:
            th = w * (t - t1)
            pos = np.array([SPEED_M_S * t1 + radius * math.sin(th), radius * (1 - math.cos(th)), -20.0])
            vel = SPEED_M_S * np.array([math.cos(th), math.sin(th), 0.0])
            acc = SPEED_M_S * w * np.array([-math.sin(th), math.cos(th), 0.0])
            return estimate_at(pos, vel, acc, th if rotate else 0.0, w if rotate else 0.0, t)
        pos = np.array([SPEED_M_S * t1 + radius, radius + SPEED_M_S * (t - t1 - turn_s), -20.0])
        return estimate_at(pos, np.array([0, SPEED_M_S, 0]), None, math.pi / 2 if rotate else 0.0, 0.0, t)

    return master


def fly(
    controller: Controller, master: MasterFn, duration_s: float = 90.0, tick_s: float = 0.1
) -> tuple[np.ndarray, np.ndarray, list[tuple[float, Command]]]:
    """Closed loop at 100 Hz, controller every ``tick_s``; returns (t, slot error norm, commands), the
    error sampled on the ticks."""
    slot0 = slot_target(master(0.0), SLOT_BEHIND)
    copter = LaggedCopter(slot0.pos_ned_m)
    dt_s = 0.01
    ticks_every = round(tick_s / dt_s)
    times, errors, commands = [], [], []
    for k in range(round(duration_s / dt_s)):
        t = k * dt_s
        if k % ticks_every == 0:
            slot = slot_target(master(t), SLOT_BEHIND)
            cmd = controller.update(t, OwnState(copter.pos, copter.vel, 0.0), slot)
            commands.append((t, cmd))
            copter.command(t, cmd.vel_ned_m_s)
            times.append(t)
            errors.append(float(np.linalg.norm(slot.pos_ned_m - copter.pos)))
        copter.step(t, dt_s)
    return np.array(times), np.array(errors), commands


def window(t: np.ndarray, err: np.ndarray, start_s: float, end_s: float) -> np.ndarray:
    return err[(t >= start_s) & (t < end_s)]


def test_ffpid_holds_the_slot_with_zero_steady_error_while_thesis_pid_lags_v_over_kp() -> None:
    t, err_ff, _ = fly(make_controller("ffpid"), straight_then_turn(rotate=False))
    t, err_pid, _ = fly(make_controller("pid"), straight_then_turn(rotate=False))
    # Constant 5 m/s (35–40 s): ffpid's steady error is the decaying tail of the start-up transient.
    assert window(t, err_ff, 35, 40).max() < 0.15
    # The thesis' PD: e_ss = v/kp = 5/0.2 = 25 m. Tolerance 1 m (4 %): at 35 s the slowest closed-loop
    # mode (time constant ≈ 1/kp = 5 s) has decayed to e^-7 of the start, and the 0.1 s ticks add
    # sub-decimetre ripple.
    assert window(t, err_pid, 35, 40).mean() == pytest.approx(SPEED_M_S / 0.2, abs=1.0)
    # The turn (track changes, heading fixed) and the east leg: ffpid stays within a few decimetres.
    assert window(t, err_ff, 40, 90).max() < 0.5
    assert window(t, err_ff, 80, 90).max() < 0.1
    assert np.sqrt(np.mean(window(t, err_ff, 20, 90) ** 2)) * 50 < np.sqrt(
        np.mean(window(t, err_pid, 20, 90) ** 2)
    )


def test_ffpid_follows_a_rotating_formation() -> None:
    """The formation turns with the master (ψ̇ = 0.079 rad/s): the slot 50 m behind moves at v + ω × r."""
    t, err, _ = fly(make_controller("ffpid"), straight_then_turn(rotate=True))
    # At the turn's start the slot's velocity steps by ψ̇·50 m ≈ 3.9 m/s: a 3 m/s² copter needs ~1.3 s and
    # falls up to ≈ v²/(2a) ≈ 2.6 m behind (physics), then catches up.
    assert window(t, err, 40, 60).max() < 3.5
    assert window(t, err, 44, 58).max() < 0.4
    assert window(t, err, 75, 90).max() < 0.1


def test_thesis_velocity_law_v2_tracks_exact_fresh_information() -> None:
    t, err, _ = fly(make_controller("velocity", prediction_s=1.0), straight_then_turn(rotate=False))
    assert window(t, err, 35, 40).max() < 0.2  # v = v_slot + (slot − own)/T: feed-forward in disguise


@pytest.mark.parametrize("name", ["velocity", "pid", "ffpid"])
def test_limits_are_never_exceeded(name: str) -> None:
    """A master far faster than the limits, stepping its velocity, climbing and diving."""
    limits = CommandLimits(
        max_speed_h_m_s=8.0, max_speed_up_m_s=2.0, max_speed_down_m_s=1.0, max_accel_m_s2=3.0
    )

    def master(t: float) -> MasterEstimate:
        phase = int(t // 10) % 4
        vel = [np.array([20.0, 0, -4.0]), np.array([0, -15.0, 6.0]), np.array([-9, 9, 0.0]), np.zeros(3)][
            phase
        ]
        return estimate_at(
            vel * (t % 10) + 100.0 * phase, vel, heading_rad=0.3 * phase, rate_rad_s=0.2, t_s=t
        )

    controller = make_controller(name, limits=limits)
    _, _, commands = fly(controller, master, duration_s=40.0)
    prev_t, prev_v = None, None
    for t, cmd in commands:
        v = cmd.vel_ned_m_s
        assert cmd.kind == "velocity" and np.all(np.isfinite(v))
        assert math.hypot(v[0], v[1]) <= limits.max_speed_h_m_s + 1e-9
        assert -limits.max_speed_up_m_s - 1e-9 <= v[2] <= limits.max_speed_down_m_s + 1e-9
        if prev_v is not None and prev_t is not None:
            assert np.linalg.norm(v - prev_v) <= limits.max_accel_m_s2 * (t - prev_t) + 1e-9
        prev_t, prev_v = t, v


def test_limit_velocity_keeps_horizontal_direction() -> None:
    limits = CommandLimits(max_speed_h_m_s=10.0, max_accel_m_s2=math.inf)
    v, saturated = limit_velocity(np.array([30.0, 40.0, -5.0]), limits, None, 0.1)
    np.testing.assert_allclose(v, [6.0, 8.0, -2.5])
    assert saturated
    v, saturated = limit_velocity(np.array([3.0, 4.0, 1.0]), limits, None, 0.1)
    np.testing.assert_allclose(v, [3.0, 4.0, 1.0])
    assert not saturated


def _cruise(t: float) -> tuple[OwnState, SlotTarget]:
    """A master flying north at 5 m/s; the follower 1 m behind its slot at the same speed."""
    pos = np.array([SPEED_M_S * t, 0, 0])
    own = OwnState(pos, np.array([SPEED_M_S, 0, 0]), 0.0)
    slot = slot_target(estimate_at(pos + np.array([1.0, 0, 0]), np.array([SPEED_M_S, 0, 0])), (0.0, 0.0))
    return own, slot


def _steady_state(controller: Controller, ticks: int = 300) -> float:
    """Run a controller for ``ticks`` ticks of :func:`_cruise`; returns the last tick's time."""
    t = 0.0
    for k in range(ticks):
        t = 0.1 * k
        controller.update(t, *_cruise(t))
    return t


@pytest.mark.parametrize("name", ["velocity", "pid", "ffpid"])
@pytest.mark.parametrize("limited", [True, False])
def test_back_to_back_tick_does_not_spike_the_command(name: str, limited: bool) -> None:
    """A late scheduler fires twice 0.1 ms apart, and a fresh packet moved the slot 0.5 m in between."""
    limits = CommandLimits() if limited else CommandLimits(math.inf, math.inf, math.inf, math.inf)
    controller = make_controller(name, limits=limits)
    t = _steady_state(controller) + 0.1
    own, slot = _cruise(t)
    first = controller.update(t, own, slot).vel_ned_m_s
    jumped = SlotTarget(slot.pos_ned_m + np.array([0.5, 0, 0]), slot.vel_ned_m_s, slot.acc_ned_m_s2, 0.0, 0.0)
    second = controller.update(t + 1e-4, own, jumped).vel_ned_m_s
    change = float(np.linalg.norm(second - first))
    if limited:
        assert change <= CommandLimits().max_accel_m_s2 * 1e-4 + 1e-12
    else:
        # Only the proportional part may react (kp ≤ 1.1 per metre); a difference quotient over 0.1 ms
        # would give kd·0.5/1e-4 ≈ 1450 m/s for the thesis PID.
        assert change <= 1.1 * 0.5 + 1e-9
    third = controller.update(t + 0.1, *_cruise(t + 0.1)).vel_ned_m_s
    assert float(np.linalg.norm(third - second)) < 3.0


def test_ffpid_integral_does_not_wind_up_while_saturated() -> None:
    """The follower is stuck 0.9 m from its slot (inside the integral zone) and its command saturates at
    the 0.5 m/s limit: the integral must stay empty (conditional integration)."""
    limits = CommandLimits(max_speed_h_m_s=0.5)
    controller = make_controller("ffpid", limits=limits)
    slot = slot_target(estimate_at(np.array([0.9, 0, 0]), np.zeros(3)), (0.0, 0.0))
    own = OwnState(np.zeros(3), np.zeros(3), 0.0)
    for k in range(600):
        controller.update(0.1 * k, own, slot)
    # Released: the follower sits on the slot; without wind-up the command is ~0 at once.
    on_slot = OwnState(slot.pos_ned_m, np.zeros(3), 0.0)
    cmd = controller.update(60.1, on_slot, slot)
    assert float(np.linalg.norm(cmd.vel_ned_m_s)) < 0.6  # only the rate limit's ramp-down remains
    cmd = controller.update(60.5, on_slot, slot)
    assert float(np.linalg.norm(cmd.vel_ned_m_s)) < 1e-9


def test_ffpid_integral_removes_a_velocity_gain_bias() -> None:
    """A copter that flies only 90 % of the commanded velocity: the integral closes the gap."""

    class WeakCopter(LaggedCopter):
        def command(self, t_s: float, vel: np.ndarray) -> None:
            super().command(t_s, 0.9 * vel)

    controller = make_controller("ffpid")
    master = straight_then_turn(rotate=False)
    copter = WeakCopter(slot_target(master(0.0), SLOT_BEHIND).pos_ned_m)
    errs = []
    for k in range(4000):
        t = 0.01 * k
        if k % 10 == 0:
            slot = slot_target(master(t), SLOT_BEHIND)
            copter.command(t, controller.update(t, OwnState(copter.pos, copter.vel, 0.0), slot).vel_ned_m_s)
            errs.append(float(np.linalg.norm(slot.pos_ned_m - copter.pos)))
        copter.step(t, 0.01)
    proportional_only = 0.1 * SPEED_M_S / (0.9 * default_gains().ne.kp)  # ≈ 0.53 m without the integral
    assert np.mean(errs[-20:]) < 0.3 * proportional_only


def test_position_laws_and_yaw() -> None:
    slot = slot_target(
        estimate_at(np.array([10.0, 0, -20]), np.array([2.0, 1.0, 0]), heading_rad=0.4), (0, -5)
    )
    own = OwnState(np.zeros(3), np.zeros(3), 0.0)
    cmd = make_controller("followme").update(0.0, own, slot)
    assert cmd.kind == "position" and cmd.pos_ned_m is not None
    np.testing.assert_allclose(cmd.pos_ned_m, slot.pos_ned_m)
    cmd = make_controller("predict", prediction_s=2.0).update(0.0, own, slot)
    assert cmd.pos_ned_m is not None
    np.testing.assert_allclose(cmd.pos_ned_m, slot.pos_ned_m + 2.0 * slot.vel_ned_m_s)
    for name in controller_names():
        assert make_controller(name).update(0.0, own, slot).yaw_rad == pytest.approx(0.4)


def test_velocity_law_matches_the_thesis_formula() -> None:
    slot = slot_target(estimate_at(np.array([10.0, 4.0, -20]), np.array([2.0, 1.0, 0])), (0.0, 0.0))
    own = OwnState(np.array([0.0, 0.0, -18.0]), np.zeros(3), 0.0)
    unlimited = CommandLimits(math.inf, math.inf, math.inf, math.inf)
    cmd = make_controller("velocity", limits=unlimited, prediction_s=2.0).update(0.0, own, slot)
    # N: (10 + 2·2 − 0)/2 = 7; E: (4 + 1·2)/2 = 3; D: (−20 − (−18))/1 s = −2 (climb)
    np.testing.assert_allclose(cmd.vel_ned_m_s, [7.0, 3.0, -2.0])


def test_registry_and_bad_input() -> None:
    assert controller_names() == ["followme", "predict", "velocity", "pid", "ffpid"]
    with pytest.raises(ValueError, match="followme, predict, velocity, pid, ffpid"):
        make_controller("lqr")
    with pytest.raises(ControlError, match=r"accepted: .*kp_ne"):
        make_controller("pid", kp=0.3)
    with pytest.raises(ControlError, match="kp_ne"):
        make_controller("ffpid", kp_ne=-1.0)
    with pytest.raises(ControlError, match="number"):
        make_controller("pid", kd_ne="soft")
    with pytest.raises(ControlError):
        make_controller("velocity", prediction_s=0.0)
    with pytest.raises(ControlError):
        CommandLimits(max_speed_h_m_s=-1.0)
    pid = make_controller("pid", kp_ne="0.3", prediction_s=1)
    assert pid.name == "pid"
    controller = make_controller("ffpid")
    with pytest.raises(ControlError, match="pos_ned_m"):
        controller.update(
            0.0,
            OwnState(np.array([math.nan, 0, 0]), np.zeros(3), 0.0),
            slot_target(estimate_at(np.zeros(3), np.zeros(3)), (0.0, 0.0)),
        )
    with pytest.raises(ControlError, match="now_s"):
        controller.update(
            math.inf,
            OwnState(np.zeros(3), np.zeros(3), 0.0),
            slot_target(estimate_at(np.zeros(3), np.zeros(3)), (0.0, 0.0)),
        )


def test_reset_forgets_the_integral_and_the_previous_command() -> None:
    controller = make_controller("ffpid")
    _steady_state(controller)
    controller.reset()
    own = OwnState(np.zeros(3), np.zeros(3), 0.0)
    slot = slot_target(estimate_at(np.array([1.0, 0, 0]), np.zeros(3)), (0.0, 0.0))
    # The first command after a reset starts from the copter's own velocity (here 0).
    np.testing.assert_allclose(controller.update(100.0, own, slot).vel_ned_m_s, np.zeros(3))


def test_ffpid_with_the_kalman_estimator_on_delayed_lossy_packets() -> None:
    """End to end in one loop: packets every 0.1 s, 80–130 ms late, 20 % lost, noisy; kalman + ffpid."""
    rng = np.random.default_rng(11)
    truth = straight_then_turn(rotate=False)
    estimator = make_estimator("kalman", assumed_min_latency_s=0.08)
    controller = make_controller("ffpid")
    copter = LaggedCopter(slot_target(truth(0.0), SLOT_BEHIND).pos_ned_m)
    in_flight: list[MasterObservation] = []
    errs = []
    for k in range(9000):
        t = 0.01 * k
        if k % 10 == 5 and rng.random() > 0.2:
            m = truth(t)
            in_flight.append(
                MasterObservation(
                    master_time_s=t - 500.0,  # the master's own clock
                    recv_time_s=t + 0.08 + rng.uniform(0.0, 0.05),
                    pos_ned_m=m.pos_ned_m + rng.normal(0, 0.1, 3),
                    vel_ned_m_s=m.vel_ned_m_s + rng.normal(0, 0.05, 3),
                    acc_ned_m_s2=None,
                    heading_rad=m.heading_rad,
                    heading_rate_rad_s=m.heading_rate_rad_s,
                )
            )
        for o in [o for o in in_flight if o.recv_time_s <= t]:
            estimator.update(o)
            in_flight.remove(o)
        if k % 10 == 0:
            est = estimator.estimate(t)
            if est is not None:
                slot = slot_target(est, SLOT_BEHIND)
                cmd = controller.update(t, OwnState(copter.pos, copter.vel, 0.0), slot)
                copter.command(t, cmd.vel_ned_m_s)
            errs.append(float(np.linalg.norm(slot_target(truth(t), SLOT_BEHIND).pos_ned_m - copter.pos)))
        copter.step(t, 0.01)
    following = np.array(errs[200:])
    assert np.sqrt(np.mean(following**2)) < 0.5
    assert following.max() < 2.0


def test_thesis_laws_run_once_per_packet_like_the_thesis_listener() -> None:
    """Packets once a second (estimator ``none``) and 10 Hz ticks: the thesis PID computes once per packet
    with dt = 1 s and holds its command in between."""
    unlimited = CommandLimits(math.inf, math.inf, math.inf, math.inf)
    pid = make_controller("pid", limits=unlimited)
    per_tick = make_controller("pid", limits=unlimited, sample_on_packet=0)
    own = OwnState(np.zeros(3), np.zeros(3), 0.0)
    seen = {}
    for k in range(50):
        t = 0.1 * k
        packet_s = float(k // 10)
        slot = slot_target(
            estimate_at(np.array([packet_s, 0, 0]), np.zeros(3), source_s=packet_s), (0.0, 0.0)
        )
        seen[k] = pid.update(t, own, slot).vel_ned_m_s[0]
        per_tick.update(t, own, slot)
    # e = 3 m at t = 3 s, previous e = 2 m one second before: 0.2·3 + 0.29·(3 − 2)/1 = 0.89 m/s, held.
    for k in range(30, 40):
        assert seen[k] == pytest.approx(0.89)
    # Recomputing every tick instead: the derivative sees the step over one 0.1 s tick, then nothing.
    slot = slot_target(estimate_at(np.array([5.0, 0, 0]), np.zeros(3), source_s=5.0), (0.0, 0.0))
    assert per_tick.update(5.0, own, slot).vel_ned_m_s[0] == pytest.approx(0.2 * 5 + 0.29 * 1 / 0.1)


@pytest.mark.parametrize("name", ["velocity", "pid"])
def test_per_packet_laws_converge_on_a_hovering_master(name: str) -> None:
    """Identical packets (the master hovers) are still new information: the command must not freeze."""
    master = estimate_at(np.array([0.0, 0.0, -20.0]), np.zeros(3))
    copter = LaggedCopter(np.array([0.0, 30.0, -20.0]))
    controller = make_controller(name)
    for k in range(6000):
        t = 0.01 * k
        if k % 10 == 0:
            packet = MasterEstimate(
                master.pos_ned_m, master.vel_ned_m_s, master.acc_ned_m_s2, 0.0, 0.0, 0.0, t, t
            )
            cmd = controller.update(t, OwnState(copter.pos, copter.vel, 0.0), slot_target(packet, (0.0, 0.0)))
            copter.command(t, cmd.vel_ned_m_s)
        copter.step(t, 0.01)
    assert float(np.linalg.norm(copter.pos - master.pos_ned_m)) < 0.5


class AccelFeedForwardCopter(LaggedCopter):
    """A plant that, like ArduCopter's GUIDED velocity + acceleration target, adds the acceleration
    feed-forward to its own: ``v̇ = (u − v)/τ + a_ff`` (same acceleration limit)."""

    def __init__(self, pos: np.ndarray):
        super().__init__(pos)
        self._acc_queue: list[tuple[float, np.ndarray]] = []
        self._acc = np.zeros(3)

    def command_accel(self, t_s: float, acc: np.ndarray) -> None:
        self._acc_queue.append((t_s + self.delay_s, acc))

    def feed_forward(self, t_s: float) -> np.ndarray:
        while self._acc_queue and self._acc_queue[0][0] <= t_s + 1e-9:
            self._acc = self._acc_queue.pop(0)[1]
        return self._acc


def test_ffpid_accel_command_sends_the_slot_acceleration_and_tracks_turns() -> None:
    controller = make_controller("ffpid", accel_command=1)
    assert make_controller("ffpid").update(0.0, *_cruise(0.0)).acc_ned_m_s2 is not None  # the default
    assert make_controller("ffpid", accel_command=0).update(0.0, *_cruise(0.0)).acc_ned_m_s2 is None
    master = straight_then_turn(rotate=False, turn_s=10.0)
    copter = AccelFeedForwardCopter(slot_target(master(0.0), SLOT_BEHIND).pos_ned_m)
    errs, sent = [], []
    for k in range(9000):
        t = 0.01 * k
        if k % 10 == 0:
            slot = slot_target(master(t), SLOT_BEHIND)
            cmd = controller.update(t, OwnState(copter.pos, copter.vel, 0.0), slot)
            assert cmd.acc_ned_m_s2 is not None
            sent.append((cmd.acc_ned_m_s2, slot.acc_ned_m_s2))
            copter.command(t, cmd.vel_ned_m_s)
            copter.command_accel(t, cmd.acc_ned_m_s2)
            errs.append(float(np.linalg.norm(slot.pos_ned_m - copter.pos)))
        copter.step(t, 0.01)
    for acc_cmd, acc_slot in sent:
        np.testing.assert_allclose(acc_cmd, acc_slot)  # 1.57 m/s² turn: below the cap, never saturated
    err = np.array(errs)
    assert err[400:].max() < 0.15  # from 40 s: through the turn (1.6 m/s²) and after


def test_ffpid_accel_command_is_capped_and_zeroed_when_the_speed_limit_saturates() -> None:
    limits = CommandLimits(max_speed_h_m_s=5.0, max_accel_m_s2=2.0)
    controller = make_controller("ffpid", limits=limits, accel_command=1)
    own = OwnState(np.zeros(3), np.zeros(3), 0.0)
    hard = slot_target(estimate_at(np.zeros(3), np.zeros(3), acc=np.array([3.0, 4.0, 0.0])), (0.0, 0.0))
    cmd = controller.update(0.0, own, hard)
    assert cmd.acc_ned_m_s2 is not None
    np.testing.assert_allclose(cmd.acc_ned_m_s2, [1.2, 1.6, 0.0])  # 5 m/s² scaled to the 2 m/s² cap
    fast = slot_target(
        estimate_at(np.zeros(3), np.array([9.0, 0, 0]), acc=np.array([1.0, 0, 0.5])), (0.0, 0.0)
    )
    for k in range(1, 40):  # until the horizontal speed limit (5 m/s) saturates the 9 m/s slot velocity
        cmd = controller.update(0.1 * k, own, fast)
    assert cmd.acc_ned_m_s2 is not None
    assert math.hypot(*cmd.vel_ned_m_s[:2]) == pytest.approx(5.0)
    np.testing.assert_allclose(cmd.acc_ned_m_s2, [0.0, 0.0, 0.5])  # horizontal zeroed, vertical kept
    with pytest.raises(ControlError):
        make_controller("ffpid", accel_command=2)


def test_the_registry_names_every_law_a_run_can_fly_including_the_autopilots_follow() -> None:
    from swarm_follow.core import controllers

    names = controllers.law_names()
    assert names[: len(controllers.controller_names())] == controllers.controller_names()
    assert (
        controllers.ARDUPILOT_FOLLOW in names and controllers.ARDUPILOT_FOLLOW not in controllers.CONTROLLERS
    )
    with pytest.raises(ValueError, match="unknown controller"):
        controllers.make_controller(controllers.ARDUPILOT_FOLLOW)  # flown by the autopilot, not computed here
