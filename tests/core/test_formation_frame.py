"""The formation frame (swarm_follow.core.formation_frame): the governed heading the slots are laid out about."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from swarm_follow.core.formation_frame import (
    MAX_EXTRAPOLATION_S,
    SPEED_SHARE,
    FormationFrame,
    FrameError,
    TurnLimits,
    derived_turn_limits,
)
from swarm_follow.core.geo import angle_diff_rad

R_M = 100.0
LIMITS = derived_turn_limits(R_M, 12.0, 5.0)
assert LIMITS is not None


def fly(frame: FormationFrame, heading_at, t_end_s: float, period_s: float = 0.1, vel=(0.0, 0.0)):
    """Feed one packet per period (heading from ``heading_at(t)``); the frame's state at every packet."""
    out = []
    n = round(t_end_s / period_s)
    for k in range(n + 1):
        t = k * period_s
        frame.update(t, heading_at(t), 0.0, *vel)
        out.append(frame.at(t))
    return out


def test_a_heading_step_turns_within_the_derived_rate_and_acceleration() -> None:
    frame = FormationFrame("master", LIMITS)
    states = fly(frame, lambda t: 0.0 if t < 1.0 else math.pi / 2, 40.0)
    rate = np.array([s.rate_rad_s for s in states])
    accel = np.array([s.accel_rad_s2 for s in states])
    assert np.max(np.abs(rate)) * R_M <= LIMITS.speed_budget_m_s + 1e-9
    assert np.max(np.abs(accel)) * R_M <= LIMITS.accel_budget_m_s2 + 1e-9
    assert abs(angle_diff_rad(states[-1].heading_rad, math.pi / 2)) < math.radians(0.1)
    # ... and reaches the new heading in about the time-optimal profile at those limits, not much later.
    done = next(s.time_s for s in states if abs(angle_diff_rad(s.heading_rad, math.pi / 2)) < math.radians(1))
    w, a = LIMITS.speed_budget_m_s / R_M, LIMITS.accel_budget_m_s2 / R_M
    optimal_s = (math.pi / 2) / w + w / a
    assert optimal_s - 1.5 < done - 1.0 < optimal_s + 2.0


def test_the_rate_limit_leaves_room_for_the_masters_own_speed() -> None:
    hover = LIMITS.max_rate_rad_s(0.0)
    assert LIMITS.max_rate_rad_s(4.0) == pytest.approx((LIMITS.speed_budget_m_s - 4.0) / R_M)
    # Beyond the speed budget a floor keeps the frame turning slowly, on a share of what the followers'
    # command cap leaves above the master: none once the master flies at the cap (any rotation would then
    # ask one side of the formation for more than the followers' cap).
    cap_m_s = LIMITS.speed_budget_m_s / SPEED_SHARE
    assert LIMITS.max_rate_rad_s(10.0) == pytest.approx(0.05 * (cap_m_s - 10.0) / R_M)
    assert LIMITS.max_rate_rad_s(10.0) < 0.05 * hover
    assert LIMITS.max_rate_rad_s(cap_m_s) == 0.0 and LIMITS.max_rate_rad_s(50.0) == 0.0
    frame = FormationFrame("master", LIMITS)
    states = fly(frame, lambda t: 0.0 if t < 1.0 else math.pi, 30.0, vel=(5.0, 0.0))
    assert max(abs(s.rate_rad_s) for s in states) * R_M + 5.0 <= LIMITS.speed_budget_m_s + 1e-9


def test_a_master_braking_at_the_limit_leaves_the_turn_little_acceleration() -> None:
    """The outer slot accelerates with the master and with the rotation: the follower has one acceleration
    for both. While the master brakes at the whole budget the frame turns at the floor share only, and it
    catches up once the master has stopped accelerating."""
    budget = LIMITS.accel_budget_m_s2
    assert LIMITS.max_accel_rad_s2(0.0, budget) * R_M == pytest.approx(0.1 * budget)
    assert LIMITS.max_accel_rad_s2(0.0, 0.5 * budget) * R_M == pytest.approx(0.5 * budget)
    assert LIMITS.max_accel_rad_s2(0.0, -3.0) == LIMITS.max_accel_rad_s2(0.0)  # a norm: never negative

    def turn(braking_s: float) -> list:
        frame = FormationFrame("master", LIMITS)
        out = []
        for k in range(401):
            t = 0.1 * k
            acc = budget if 1.0 <= t < 1.0 + braking_s else 0.0
            frame.update(t, 0.0 if t < 1.0 else math.pi / 2, 0.0, 0.0, 0.0, -acc, 0.0)
            out.append((acc, frame.at(t)))
        return out

    braking, free = turn(5.0), turn(0.0)
    for acc, state in braking:  # the slot's total tangential + master acceleration stays in the budget
        assert acc + abs(state.accel_rad_s2) * R_M <= budget * 1.1 + 1e-9
    heading_at_6s = next(abs(s.heading_rad) for a, s in braking if abs(s.time_s - 6.0) < 1e-9)
    free_at_6s = next(abs(s.heading_rad) for a, s in free if abs(s.time_s - 6.0) < 1e-9)
    assert heading_at_6s < 0.5 * free_at_6s
    assert abs(angle_diff_rad(braking[-1][1].heading_rad, math.pi / 2)) < math.radians(0.5)


def test_followers_agree_whatever_their_tick_times() -> None:
    """Two followers extrapolating at different instants between packets hold the same state at packets."""
    a, b = FormationFrame("master", LIMITS), FormationFrame("master", LIMITS)
    for k in range(300):
        t = 0.1 * k
        heading = math.radians(120.0) if t > 2.0 else 0.0
        a.update(t, heading, 0.0, 0.0, 0.0)
        b.update(t, heading, 0.0, 0.0, 0.0)
        a.at(t + 0.013)  # a's ticks
        b.at(t + 0.071)
        b.at(t + 0.093)  # b ticks twice
        assert a.at(t).heading_rad == b.at(t).heading_rad
        assert a.at(t).rate_rad_s == b.at(t).rate_rad_s


def test_a_lost_packet_moves_the_frame_by_a_fraction_of_a_degree() -> None:
    full, lossy = FormationFrame("master", LIMITS), FormationFrame("master", LIMITS)
    rng = np.random.default_rng(3)
    worst = 0.0
    for k in range(400):
        t = 0.1 * k
        heading = math.radians(90.0) if t > 2.0 else 0.0
        full.update(t, heading, 0.0, 0.0, 0.0)
        if k == 0 or rng.random() > 0.3:
            lossy.update(t, heading, 0.0, 0.0, 0.0)
        worst = max(worst, abs(angle_diff_rad(full.at(t + 0.05).heading_rad, lossy.at(t + 0.05).heading_rad)))
    assert worst < math.radians(0.5)


def test_a_corner_wobble_is_not_passed_on_to_the_slots() -> None:
    """A heading that wobbles 1.7° at up to 0.06 rad/s for about half a second (SITL's Euler yaw at a corner,
    a gust or a pilot's twitch): ungoverned, a 100 m slot swings at 6 m/s; the frame passes on a fraction."""
    wobble = math.radians(1.7)

    def heading(t: float) -> float:
        return wobble * math.sin(math.pi * (t - 1.0) / 0.5) if 1.0 < t < 1.5 else 0.0

    states = fly(FormationFrame("master", LIMITS), heading, 10.0, period_s=0.02)
    assert max(abs(s.rate_rad_s) for s in states) * R_M < 1.5  # ungoverned: 0.06 rad/s · 100 m = 6 m/s
    assert max(abs(s.heading_rad) for s in states) < 0.5 * wobble


def test_a_master_spinning_faster_than_the_formation_may_turn_is_followed_round() -> None:
    """No U-turn when the master's heading passes 180° ahead of the frame."""
    spin = math.radians(15.0)
    frame = FormationFrame("master", LIMITS)
    states = fly(frame, lambda t: math.remainder(spin * min(t, 48.0), 2 * math.pi), 200.0)
    assert min(s.rate_rad_s for s in states) > -1e-9
    turned = sum(angle_diff_rad(b.heading_rad, a.heading_rad) for a, b in itertools.pairwise(states))
    assert turned == pytest.approx(2 * math.pi, abs=1e-6)  # 720° asked: one lap behind at most is kept


def test_a_frame_lapped_by_a_spinning_master_turns_at_its_limit_through_every_lap() -> None:
    """A master spinning on (15°/s, faster than the 4.8°/s the 100 m slot allows) laps the frame every 35 s.
    Each lap dropped from the frame's lead once left it almost 0: the frame braked for a moment as the master's
    heading came round past it, then sped up again, a 1.5 m/s bump at the 100 m slot once per lap."""
    spin = math.radians(15.0)

    def heading(t: float) -> float:
        return math.remainder(spin * t, 2 * math.pi)

    states = fly(FormationFrame("master", LIMITS), heading, 200.0)
    max_rate = LIMITS.max_rate_rad_s(0.0)
    first = next(k for k, s in enumerate(states) if s.rate_rad_s >= max_rate - 1e-12)
    assert states[first].time_s < 10.0
    assert min(s.rate_rad_s for s in states[first:]) == pytest.approx(max_rate, abs=1e-12)
    # ... while the master's heading came round past the frame's (a lap dropped) every time it lapped it
    ahead = [angle_diff_rad(heading(s.time_s), s.heading_rad) for s in states]
    passes = sum(1 for a, b in itertools.pairwise(ahead) if a < 0.0 <= b and b - a < 1.0)
    assert passes >= 5


def test_track_mode_follows_the_course_and_holds_it_when_slow() -> None:
    frame = FormationFrame("track", None)
    frame.update(0.0, 1.0, 0.0, 0.0, 0.0)  # hovering: the master's yaw until it first moves
    assert frame.at(0.0).heading_rad == pytest.approx(1.0)
    frame.update(0.1, 1.0, 0.0, 0.0, 5.0)  # flying east
    assert frame.at(0.1).heading_rad == pytest.approx(math.pi / 2)
    frame.update(0.2, 1.0, 0.0, 0.3, 0.0)  # slower than the threshold: keeps the last course
    assert frame.at(0.2).heading_rad == pytest.approx(math.pi / 2)


def test_fixed_mode_is_north_up_and_never_turns() -> None:
    frame = FormationFrame("fixed", LIMITS)
    states = fly(frame, lambda t: math.radians(70.0) * t, 10.0)
    assert all(s.heading_rad == 0.0 and s.rate_rad_s == 0.0 for s in states)


def test_ungoverned_frame_copies_the_heading_and_its_rate() -> None:
    frame = FormationFrame("master", None)
    frame.update(1.0, 0.5, 0.2, 0.0, 0.0)
    assert frame.at(1.0).heading_rad == 0.5
    assert frame.at(1.5).heading_rad == pytest.approx(0.6)
    assert frame.at(1.5).rate_rad_s == 0.2


def test_derived_limits_and_bad_values() -> None:
    assert derived_turn_limits(100.0, 12.0, 5.0, max_rate_rad_s=math.inf) is None
    assert derived_turn_limits(0.0, 12.0, 5.0) is None
    capped = derived_turn_limits(100.0, 12.0, 5.0, max_rate_rad_s=0.01)
    assert isinstance(capped, TurnLimits) and capped.max_rate_rad_s(0.0) == 0.01
    with pytest.raises(FrameError, match="turn rate"):
        derived_turn_limits(100.0, 12.0, 5.0, max_rate_rad_s=-1.0)
    with pytest.raises(FrameError, match="unknown formation heading"):
        FormationFrame("sideways")
    with pytest.raises(FrameError, match="no master packet"):
        FormationFrame().at(0.0)


def test_extrapolation_holds_beyond_its_horizon_so_a_long_silent_master_costs_nothing() -> None:
    """A ground station asks for the frame of a master silent for hours (or of packets stamped on another
    clock): the frame is the state at MAX_EXTRAPOLATION_S past the last packet, computed in at most that
    many steps, not an integration over the whole silence."""
    frame = FormationFrame("master", LIMITS)
    frame.update(0.0, 0.0, 0.0, 0.0, 0.0)
    frame.update(0.1, math.radians(90.0), 0.0, 0.0, 0.0)  # a quarter turn asked, then silence
    horizon = frame.at(0.1 + MAX_EXTRAPOLATION_S)
    assert 0.0 < horizon.heading_rad < math.radians(90.0)  # still turning at the horizon
    far = frame.at(
        0.1 + 67_000.0
    )  # a host's monotonic clock taken for master time: 3.35 million steps before
    assert far == horizon
    assert frame.at(0.1 + 0.5 * MAX_EXTRAPOLATION_S) != horizon  # within the horizon nothing changes


@pytest.mark.parametrize("sliver_s", [5e-12, 1e-9, 1e-6])
def test_a_frame_read_a_sliver_past_a_step_reports_the_acceleration_it_turns_with(sliver_s: float) -> None:
    """A master holding north (its yaw at the wrap, 0 or 2π to rounding) and a control tick a sliver of a
    step past the frame's last full step: the frame neither turns nor reports a turn. Its acceleration was
    (wanted − rate) / sliver, clamped: −0.02 rad/s² at 5 ps, 2.5 m/s² of feed-forward at a 50 m slot once
    it hit the limit (a follower's loop went unstable on it in virtual time)."""
    frame = FormationFrame("master", LIMITS)
    for k in range(200):
        frame.update(10.0 + 0.05 * k, 1e-10 if k % 2 else 2.0 * math.pi - 1e-10, 0.0, 0.0, 5.0)
    last_s = 10.0 + 0.05 * 199
    for steps in range(1, 5):
        state = frame.at(last_s + steps * frame.step_s + sliver_s)
        assert abs(state.rate_rad_s) < 1e-9 and abs(state.accel_rad_s2) < 1e-9, (steps, state)
