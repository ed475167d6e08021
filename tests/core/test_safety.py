"""Safety rules one by one: config validation, limits, floor, fence, the projection, the lost-master machine."""

from __future__ import annotations

import itertools
import math
import re
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize

from swarm_follow.core.controllers import Command
from swarm_follow.core.safety import (
    FenceBreach,
    LostMasterMonitor,
    MasterLinkState,
    Peer,
    SafetyConfig,
    SafetyError,
    apply_safety,
    apply_safety_command,
    blend_velocity,
    brake_speed,
    default_master_timeout_s,
    limit_command,
    separation_correction,
)

FENCED = SafetyConfig(fence_radius_m=200.0, fence_max_alt_m=80.0, fence_margin_m=10.0)
Z3 = np.zeros(3)


def at(north_m: float, east_m: float, alt_m: float) -> np.ndarray:
    return np.array([north_m, east_m, -alt_m])


# --- config ---------------------------------------------------------------------------------------


def test_defaults_are_valid_and_match_the_issue() -> None:
    cfg = SafetyConfig()
    assert cfg.min_separation_m == 5.0
    assert cfg.altitude_floor_m == 10.0
    assert cfg.fence_radius_m is None and cfg.fence_max_alt_m is None
    assert cfg.hold_distance_m == cfg.min_separation_m + cfg.separation_margin_m


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"min_separation_m": -1.0}, "min_separation_m must be > 0"),
        ({"min_separation_m": math.nan}, "min_separation_m must not be NaN"),
        ({"min_separation_m": math.inf}, "min_separation_m must be finite"),
        ({"max_speed_h_m_s": 0.0}, "max_speed_h_m_s must be > 0"),
        ({"max_speed_down_m_s": math.nan}, "max_speed_down_m_s must not be NaN"),
        ({"max_accel_m_s2": -5.0}, "max_accel_m_s2 must be > 0"),
        ({"peer_timeout_s": 0.0}, "peer_timeout_s must be > 0"),
        ({"separation_margin_m": -0.5}, "separation_margin_m must be >= 0"),
        ({"altitude_floor_m": -2.0}, "altitude_floor_m must be >= 0"),
        ({"altitude_floor_m": True}, "altitude_floor_m must be a number"),
        ({"fence_radius_m": -10.0}, "fence_radius_m must be > 0"),
        ({"fence_radius_m": math.nan}, "fence_radius_m must be a finite number or None"),
        ({"fence_radius_m": 4.0, "fence_margin_m": 5.0}, "must exceed fence_margin_m"),
        ({"fence_max_alt_m": 8.0}, "altitude_floor_m (10.0 m) must be below fence_max_alt_m"),
        ({"fence_max_alt_m": 14.0, "fence_margin_m": 5.0}, "no room between the altitude floor"),
    ],
)
def test_bad_config_values_raise_one_clear_error(kwargs: dict[str, Any], message: str) -> None:
    with pytest.raises(SafetyError, match=re.escape(message)):
        SafetyConfig(**kwargs)
    assert issubclass(SafetyError, ValueError)


def test_bad_inputs_raise_safety_error() -> None:
    cfg = SafetyConfig()
    with pytest.raises(SafetyError, match="cmd_vel must be finite"):
        limit_command(at(0, 0, 20), Z3, [math.nan, 0, 0], None, 0.1, cfg)
    with pytest.raises(SafetyError, match="own_pos must have 3 components"):
        limit_command([0, 0], Z3, Z3, None, 0.1, cfg)
    with pytest.raises(SafetyError, match="dt_s must be finite"):
        limit_command(at(0, 0, 20), Z3, Z3, None, math.inf, cfg)
    with pytest.raises(SafetyError, match="peer 3 pos_ned_m must be finite"):
        Peer(3, np.array([math.inf, 0, 0]), None, 0.0)
    with pytest.raises(SafetyError, match=r"Peer\.sysid must be an integer"):
        Peer("x", Z3, None, 0.0)  # type: ignore[arg-type]


def test_brake_speed_stops_within_the_gap() -> None:
    for gap, a, tau in [(10.0, 1.5, 0.4), (1.0, 0.5, 0.0), (50.0, 2.5, 1.0)]:
        c = brake_speed(gap, a, tau)
        assert c * tau + c * c / (2 * a) == pytest.approx(gap)
    assert brake_speed(0.0, 1.0, 0.3) == 0.0
    assert brake_speed(-3.0, 1.0, 0.3) == 0.0


# --- limits -------------------------------------------------------------------------------------


def test_speed_caps_keep_the_direction() -> None:
    cfg = SafetyConfig(max_accel_m_s2=1e9)
    v, why = limit_command(at(0, 0, 30), Z3, [30.0, 40.0, -5.0], None, 0.1, cfg)
    assert math.hypot(v[0], v[1]) == pytest.approx(cfg.max_speed_h_m_s)
    np.testing.assert_allclose(
        v / np.linalg.norm(v), np.array([30.0, 40.0, -5.0]) / np.linalg.norm([30, 40, -5])
    )
    assert [x.kind for x in why] == ["speed_cap"]
    v, _ = limit_command(at(0, 0, 30), Z3, [1.0, 0.0, 6.0], None, 0.1, cfg)
    assert v[2] == pytest.approx(cfg.max_speed_down_m_s)
    assert v[0] == pytest.approx(cfg.max_speed_down_m_s / 6.0)


def test_acceleration_cap_and_degenerate_ticks() -> None:
    cfg = SafetyConfig()
    prev = np.array([2.0, 0.0, 0.0])
    v, why = limit_command(at(0, 0, 30), Z3, [8.0, 0.0, 0.0], prev, 0.1, cfg)
    np.testing.assert_allclose(v, [2.5, 0.0, 0.0])  # 5 m/s² · 0.1 s
    assert why[0].kind == "accel_cap"
    for dt in (0.0, 1e-9, -0.3):  # a late tick firing twice, or a clock step backwards: no change
        v, _ = limit_command(at(0, 0, 30), Z3, [8.0, 0.0, 0.0], prev, dt, cfg)
        np.testing.assert_allclose(v, prev, atol=1e-8)
    v, _ = limit_command(at(0, 0, 30), Z3, [12.0, 0.0, 0.0], prev, 30.0, cfg)  # very late: bounded
    np.testing.assert_allclose(v, [2.0 + cfg.max_accel_m_s2 * cfg.max_dt_s, 0.0, 0.0])
    # first tick: the rate limit starts from the copter's own velocity
    v, _ = limit_command(at(0, 0, 30), np.array([0.0, 3.0, 0.0]), [0.0, -3.0, 0.0], None, 0.1, cfg)
    np.testing.assert_allclose(v, [0.0, 2.5, 0.0])


def test_altitude_floor_brakes_the_descent_and_climbs_back() -> None:
    cfg = SafetyConfig()
    v, why = limit_command(at(0, 0, 10.5), Z3, [0, 0, 1.5], [0, 0, 1.5], 0.1, cfg)
    assert v[2] == pytest.approx(brake_speed(0.5, cfg.floor_decel_m_s2))
    assert why[-1].kind == "altitude_floor"
    v, _ = limit_command(at(0, 0, 10.0), Z3, [3, 0, 1.0], [3, 0, 1.0], 0.1, cfg)
    assert v[2] == 0.0 and v[0] == 3.0  # horizontal following untouched
    v, why = limit_command(at(0, 0, 7.0), Z3, [0, 0, 1.0], [0, 0, 1.0], 0.1, cfg)
    assert v[2] == pytest.approx(-cfg.climb_back_speed_m_s)
    assert why[-1].kind == "climb_back" and why[-1].distance_m == pytest.approx(-3.0)
    v, why = limit_command(at(0, 0, 2.0), Z3, [0, 0, 1.0], [0, 0, 1.0], 0.1, cfg, landing=True)
    assert v[2] == 1.0 and why == []


def test_fence_removes_the_outward_component_and_reports_a_breach() -> None:
    cfg = FENCED
    # in the margin zone (195 m of 200, margin 10): moving outward+tangential keeps only the tangential part
    pos = at(195.0, 0.0, 30.0)
    v, why = limit_command(pos, Z3, [3.0, 4.0, 0.0], [3.0, 4.0, 0.0], 0.1, cfg)
    np.testing.assert_allclose(v, [0.0, 4.0, 0.0], atol=1e-12)
    assert why[-1].kind == "fence" and why[-1].distance_m == pytest.approx(5.0)
    v, why = limit_command(pos, Z3, [-3.0, 4.0, 0.0], [-3.0, 4.0, 0.0], 0.1, cfg)
    np.testing.assert_allclose(v, [-3.0, 4.0, 0.0])  # inward is free
    assert why == []
    # far inside, outward speed limited by the braking curve to the margin
    v, _ = limit_command(at(150.0, 0.0, 30.0), Z3, [12.0, 0.0, 0.0], [12.0, 0.0, 0.0], 0.1, cfg)
    assert v[0] == pytest.approx(brake_speed(40.0, cfg.fence_decel_m_s2))
    # beyond: breach, brake
    result = apply_safety(at(0.0, 201.0, 30.0), Z3, [0.0, 5.0, 0.0], [0.0, 5.0, 0.0], [], 0.1, cfg)
    assert isinstance(result.fence_breach, FenceBreach)
    assert result.fence_breach.detail == "radius" and result.fence_breach.distance_m == pytest.approx(-1.0)
    np.testing.assert_array_equal(result.vel_ned_m_s, Z3)
    above = apply_safety(at(0.0, 0.0, 81.0), Z3, [0, 0, -1.0], None, [], 0.1, cfg)
    assert above.fence_breach is not None and above.fence_breach.detail == "ceiling"
    # near the ceiling no climb
    v, why = limit_command(at(0.0, 0.0, 71.0), Z3, [0, 0, -2.0], [0, 0, -2.0], 0.1, cfg)
    assert v[2] == 0.0 and why[-1].kind == "fence_ceiling"


def test_fence_about_a_home_away_from_the_frame_origin() -> None:
    home = np.array([1000.0, 0.0, -5.0])  # home 5 m above the frame's reference altitude
    v, _ = limit_command(at(1195.0, 0.0, 35.0), Z3, [3.0, 0, 0], [3.0, 0, 0], 0.1, FENCED, home_ned_m=home)
    assert v[0] == 0.0
    # 14 m above the frame's datum = 9 m above home: under the 10 m floor, climbs back
    v, _ = limit_command(at(1000.0, 0.0, 14.0), Z3, Z3, Z3, 0.1, FENCED, home_ned_m=home)
    assert v[2] < 0.0


# --- properties ---------------------------------------------------------------------------------

finite = st.floats(-300.0, 300.0, allow_nan=False)
speed = st.floats(-30.0, 30.0, allow_nan=False)
vec_pos = st.tuples(finite, finite, st.floats(-120.0, 5.0))
vec_vel = st.tuples(speed, speed, speed)
peer_st = st.builds(
    lambda sysid, rel, vel, known, age: (sysid, rel, vel if known else None, age),
    st.integers(2, 20),
    st.tuples(st.floats(-20, 20), st.floats(-20, 20), st.floats(-8, 8)),
    vec_vel,
    st.booleans(),
    st.floats(0.0, 3.0),
)


def make_peers(pos: np.ndarray, raw: list[tuple[Any, ...]]) -> list[Peer]:
    seen: dict[int, Peer] = {}
    for sysid, rel, vel, age in raw:
        if math.hypot(*rel) < 1e-3:  # co-located: the sysid tie-break is tested on its own
            continue
        seen[sysid] = Peer(sysid, pos + np.array(rel), None if vel is None else np.array(vel), age)
    return list(seen.values())


@settings(max_examples=300, deadline=None)
@given(
    vec_pos,
    vec_vel,
    vec_vel,
    st.one_of(st.none(), vec_vel),
    st.floats(-1.0, 3.0),
    st.booleans(),
    st.lists(peer_st, max_size=5),
)
def test_output_respects_caps_floor_and_fence(
    pos_t: tuple[float, float, float],
    own_t: tuple[float, float, float],
    cmd_t: tuple[float, float, float],
    prev_t: tuple[float, float, float] | None,
    dt_s: float,
    landing: bool,
    raw_peers: list[tuple[Any, ...]],
) -> None:
    cfg = FENCED
    pos = np.array(pos_t)
    prev = None if prev_t is None else np.array(prev_t)
    peers = make_peers(pos, raw_peers)
    result = apply_safety(
        pos, np.array(own_t), np.array(cmd_t), prev, peers, dt_s, cfg, landing=landing, own_sysid=1
    )
    v = result.vel_ned_m_s
    assert np.all(np.isfinite(v))
    assert math.hypot(v[0], v[1]) <= cfg.max_speed_h_m_s + 1e-9
    assert -cfg.max_speed_up_m_s - 1e-9 <= v[2] <= cfg.max_speed_down_m_s + 1e-9
    alt_m = -pos[2]
    if alt_m <= cfg.altitude_floor_m and not landing:
        assert v[2] <= 1e-12, "descent command at or below the floor"
    rho = math.hypot(pos[0], pos[1])
    if result.fence_breach is not None:
        np.testing.assert_array_equal(v, Z3)
    elif rho > 1e-6:
        outward = (pos[0] * v[0] + pos[1] * v[1]) / rho
        allowed = brake_speed(cfg.fence_radius_m - cfg.fence_margin_m - rho, cfg.fence_decel_m_s2)  # type: ignore[operator]
        assert outward <= allowed + 1e-9
        if rho >= cfg.fence_radius_m - cfg.fence_margin_m:  # type: ignore[operator]
            assert outward <= 1e-9
    # deterministic, and independent of the order the peers come in
    again = apply_safety(
        pos, np.array(own_t), np.array(cmd_t), prev, peers[::-1], dt_s, cfg, landing=landing, own_sysid=1
    )
    np.testing.assert_array_equal(again.vel_ned_m_s, v)


@settings(max_examples=200, deadline=None)
@given(vec_vel, vec_vel, st.floats(0.0, 1.0))
def test_acceleration_cap_holds_when_no_hard_rule_acts(
    cmd_t: tuple[float, float, float], prev_t: tuple[float, float, float], dt_s: float
) -> None:
    cfg = SafetyConfig()
    prev = np.array(prev_t)
    v, why = limit_command(at(0, 0, 40), Z3, np.array(cmd_t), prev, dt_s, cfg)
    if not any(x.kind in ("altitude_floor", "climb_back", "fence", "fence_ceiling") for x in why):
        capped_prev = (
            prev  # the final cap scales toward zero, which can only shrink a change from a capped prev
        )
        if math.hypot(prev[0], prev[1]) <= cfg.max_speed_h_m_s and -2.5 <= prev[2] <= 1.5:
            assert np.linalg.norm(v - capped_prev) <= cfg.max_accel_m_s2 * min(dt_s, cfg.max_dt_s) + 1e-9


# --- separation ---------------------------------------------------------------------------------


@settings(max_examples=200, deadline=None)
@given(
    st.integers(1, 255),
    st.lists(st.floats(-1e4, 1e4), min_size=3, max_size=3),
    st.one_of(st.none(), st.lists(st.floats(-50.0, 50.0), min_size=3, max_size=3)),
    st.floats(0.0, 30.0),
)
def test_a_peer_of_checked_values_is_the_peer_the_constructor_builds(
    sysid: int, pos: list[float], vel: list[float] | None, age_s: float
) -> None:
    """A node builds its peers each tick without the constructor's checks (Peer.of_checked): from the
    values that pass them, the same peer, equal field by field, and the same separation."""
    pos_ned_m = np.array(pos)
    vel_ned_m_s = None if vel is None else np.array(vel)
    checked = Peer(sysid, pos_ned_m, vel_ned_m_s, age_s)
    fast = Peer.of_checked(sysid, pos_ned_m, vel_ned_m_s, age_s)
    assert (fast.sysid, fast.age_s) == (checked.sysid, checked.age_s)
    np.testing.assert_array_equal(fast.pos_ned_m, checked.pos_ned_m)
    if vel is None:
        assert fast.vel_ned_m_s is None and checked.vel_ned_m_s is None
    else:
        np.testing.assert_array_equal(fast.vel_ned_m_s, checked.vel_ned_m_s)
    cmd = np.array([5.0, -3.0, 1.0])
    v_checked, why_checked = separation_correction(at(0, 0, 20), Z3, cmd, [checked], SafetyConfig())
    v_fast, why_fast = separation_correction(at(0, 0, 20), Z3, cmd, [fast], SafetyConfig())
    np.testing.assert_array_equal(v_fast, v_checked)
    assert why_fast == why_checked


def test_far_or_stale_peers_change_nothing() -> None:
    cfg = SafetyConfig()
    cmd = np.array([5.0, 0.0, 0.0])
    far = Peer(2, at(100.0, 0.0, 20.0), Z3, 0.1)
    stale = Peer(3, at(7.0, 0.0, 20.0), Z3, cfg.peer_timeout_s + 0.1)
    v, why = separation_correction(at(0, 0, 20), Z3, cmd, [far, stale], cfg)
    np.testing.assert_array_equal(v, cmd)
    assert why == []


def test_approach_is_limited_to_the_braking_curve_and_reported() -> None:
    cfg = SafetyConfig(separation_pass_bias=0.0)
    peer = Peer(7, at(16.0, 0.0, 20.0), np.array([-1.0, 0.0, 0.0]), 0.0)
    v, why = separation_correction(at(0, 0, 20), Z3, [5.0, 2.0, 0.0], [peer], cfg)
    allowed = -1.0 + brake_speed(
        16.0 - cfg.hold_distance_m, cfg.separation_decel_m_s2, cfg.separation_reaction_s
    )
    np.testing.assert_allclose(v, [allowed, 2.0, 0.0])  # the approaching part removed, the rest kept
    (item,) = why
    assert item.kind == "separation" and item.sysid == 7 and item.distance_m == pytest.approx(16.0)
    np.testing.assert_allclose(item.delta_vel_ned_m_s, [allowed - 5.0, 0.0, 0.0])
    assert item.delta_speed_m_s == pytest.approx(5.0 - allowed)


def test_inside_the_hold_distance_it_pushes_out_bounded() -> None:
    cfg = SafetyConfig()
    peer = Peer(2, at(0.0, 3.0, 20.0), Z3, 0.0)  # 3 m east, we hover
    v, _ = separation_correction(at(0, 0, 20), Z3, Z3, [peer], cfg)
    push = min(cfg.separation_push_gain_1_s * (cfg.hold_distance_m - 3.0), cfg.separation_max_push_m_s)
    assert v[1] == pytest.approx(-push)
    assert abs(v[0]) < 1e-9 and abs(v[2]) < 1e-9
    # co-located: the two copters pick opposite directions from their sysids
    a, _ = separation_correction(at(0, 0, 20), Z3, Z3, [Peer(5, at(0, 0, 20), Z3, 0.0)], cfg, own_sysid=4)
    b, _ = separation_correction(at(0, 0, 20), Z3, Z3, [Peer(4, at(0, 0, 20), Z3, 0.0)], cfg, own_sysid=5)
    assert np.linalg.norm(a) > 1.0 and np.dot(a, b) < 0


def test_head_on_commands_turn_each_copter_to_its_right() -> None:
    cfg = SafetyConfig()
    a_pos, b_pos = at(0, 0, 20), at(15.0, 0, 20)
    a, _ = separation_correction(a_pos, Z3, [5, 0, 0], [Peer(2, b_pos, np.array([-5.0, 0, 0]), 0.0)], cfg)
    b, _ = separation_correction(b_pos, Z3, [-5, 0, 0], [Peer(1, a_pos, np.array([5.0, 0, 0]), 0.0)], cfg)
    assert a[1] > 0.5 and b[1] < -0.5  # north-bound turns east, south-bound turns west


def test_separation_never_pushes_below_the_floor_or_out_of_the_fence() -> None:
    cfg = FENCED
    # a peer descending onto us right above, at the floor: no descent; the conflict is reported
    above = Peer(2, at(0, 0, 13.0), np.array([0.0, 0.0, 1.0]), 0.0)
    v, why = separation_correction(at(0, 0, 10.0), Z3, Z3, [above], cfg)
    assert v[2] <= 1e-12
    assert "separation_relaxed" in [x.kind for x in why]
    # a peer pressing outward on us in the fence margin: pushed sideways, never outward
    inner = Peer(3, at(192.0, 0, 30.0), np.array([1.0, 0, 0]), 0.0)
    v, _ = separation_correction(at(195.0, 0, 30.0), Z3, [0.0, 1.0, 0.0], [inner], cfg)
    assert v[0] <= 1e-12


@settings(max_examples=40, deadline=None)
@given(vec_vel, st.lists(peer_st, min_size=1, max_size=4))
def test_the_correction_is_the_exact_projection(cmd_t: tuple[float, float, float], raw: list[Any]) -> None:
    """Without the keep-right term the result is the nearest velocity satisfying every constraint (vs SLSQP)."""
    cfg = SafetyConfig(separation_pass_bias=0.0)
    pos = at(0, 0, 40)
    peers = make_peers(pos, raw)
    cmd = np.array(cmd_t)
    v, why = separation_correction(pos, Z3, cmd, peers, cfg)
    if any(x.kind == "separation_relaxed" for x in why):
        return
    cons = []
    for p in peers:
        if p.age_s > cfg.peer_timeout_s:
            continue
        vj = Z3 if p.vel_ned_m_s is None else p.vel_ned_m_s
        r = p.pos_ned_m + vj * p.age_s - pos
        d = float(np.linalg.norm(r))
        n = r / d
        if d >= cfg.hold_distance_m:
            s = brake_speed(d - cfg.hold_distance_m, cfg.separation_decel_m_s2, cfg.separation_reaction_s)
            s *= 0.5 if p.vel_ned_m_s is None else 1.0
        else:
            s = -min(cfg.separation_push_gain_1_s * (cfg.hold_distance_m - d), cfg.separation_max_push_m_s)
        cons.append((n, float(n @ vj) + s))
    for n, b in cons:
        assert float(n @ v) <= b + 1e-7
    if not cons or all(float(n @ cmd) <= b for n, b in cons):
        np.testing.assert_array_equal(v, cmd)
        return
    # the floor at 40 m is far (v_D bound large) and there is no fence: only the peers bind
    ref = minimize(
        lambda x: float(np.sum((x - cmd) ** 2)),
        v + 0.1,
        jac=lambda x: 2 * (x - cmd),
        constraints=[{"type": "ineq", "fun": lambda x, n=n, b=b: b - float(n @ x)} for n, b in cons]
        + [{"type": "ineq", "fun": lambda x: brake_speed(30.0, cfg.floor_decel_m_s2) - x[2]}],
        method="SLSQP",
        options={"ftol": 1e-12, "maxiter": 500},
    )
    assert np.sum((v - cmd) ** 2) <= ref.fun * (1 + 1e-9) + 1e-6  # relative: SLSQP stops at ~1e-10


# --- lost master --------------------------------------------------------------------------------


def run_monitor(
    monitor: LostMasterMonitor, packets_until_s: float, resume_s: float | None, end_s: float
) -> list:
    """10 Hz ticks, packets every 0.1 s until ``packets_until_s`` and again from ``resume_s``."""
    last: float | None = None
    states = []
    for k in range(round(end_s / 0.1) + 1):
        t = k * 0.1
        if t <= packets_until_s + 1e-9 or (resume_s is not None and t >= resume_s - 1e-9):
            last = t
        states.append((round(t, 3), monitor.update(t, last)))
    return states


def first_time(states: list, state: MasterLinkState, after_s: float = 0.0) -> float:
    return next(t for t, s in states if s is state and t >= after_s)


def test_lost_master_holds_then_acts_at_the_right_times() -> None:
    monitor = LostMasterMonitor(master_timeout_s=0.5, lost_action_after_s=10.0, lost_action="land")
    states = run_monitor(monitor, packets_until_s=5.0, resume_s=None, end_s=20.0)
    assert states[0][1] is MasterLinkState.FOLLOWING
    assert first_time(states, MasterLinkState.HOLDING, 1.0) == pytest.approx(5.6)  # silence 0.6 > 0.5
    assert first_time(states, MasterLinkState.ACTION) == pytest.approx(15.5)  # held for 10 s
    kinds = [(tr.from_state, tr.to_state) for tr in monitor.transitions]
    assert kinds == [
        (MasterLinkState.HOLDING, MasterLinkState.FOLLOWING),
        (MasterLinkState.FOLLOWING, MasterLinkState.HOLDING),
        (MasterLinkState.HOLDING, MasterLinkState.ACTION),
    ]
    assert monitor.transitions[-1].reason == "master lost: land"
    # land latches: packets coming back do not resume following
    assert monitor.update(21.0, 21.0) is MasterLinkState.ACTION
    assert monitor.last_transition is None


def test_packets_back_before_the_action_resume_smoothly() -> None:
    monitor = LostMasterMonitor(master_timeout_s=0.5, lost_action_after_s=10.0, resume_blend_s=2.0)
    states = run_monitor(monitor, packets_until_s=5.0, resume_s=9.0, end_s=9.0)
    assert states[-1][1] is MasterLinkState.FOLLOWING
    assert (
        monitor.last_transition is not None and monitor.last_transition.from_state is MasterLinkState.HOLDING
    )
    assert monitor.resume_factor(9.0) == 0.0
    factors = [monitor.resume_factor(9.0 + 0.1 * k) for k in range(25)]
    assert all(b >= a for a, b in itertools.pairwise(factors))
    assert max(b - a for a, b in itertools.pairwise(factors)) < 0.1  # no jump
    assert factors[10] == pytest.approx(0.5) and factors[20] == 1.0
    follow = np.array([4.0, 0.0, 0.0])
    np.testing.assert_allclose(blend_velocity(monitor.resume_factor(9.5), follow), follow * 0.15625)


def test_hold_action_does_not_latch_and_never_heard_never_escalates() -> None:
    monitor = LostMasterMonitor(master_timeout_s=1.0, lost_action_after_s=2.0, lost_action="hold")
    assert monitor.update(0.0, 0.0) is MasterLinkState.FOLLOWING
    assert monitor.update(3.5, 0.0) is MasterLinkState.ACTION
    assert monitor.update(4.0, 4.0) is MasterLinkState.FOLLOWING
    silent = LostMasterMonitor(master_timeout_s=1.0, lost_action_after_s=2.0)
    assert all(silent.update(t, None) is MasterLinkState.HOLDING for t in (0.0, 100.0, 1000.0))
    assert silent.resume_factor(1000.0) == 0.0
    # a clock that steps back is held at its latest value
    assert monitor.update(1.0, 4.0) is MasterLinkState.FOLLOWING


def test_monitor_validation_and_default_timeout() -> None:
    with pytest.raises(SafetyError, match="lost action must be one of hold, land, rtl"):
        LostMasterMonitor(1.0, 10.0, "explode")
    with pytest.raises(SafetyError, match="master timeout must be > 0"):
        LostMasterMonitor(0.0, 10.0)
    with pytest.raises(SafetyError, match="lost_action_after_s must be a finite number"):
        LostMasterMonitor(1.0, math.nan)
    assert default_master_timeout_s(0.1) == 0.5
    assert default_master_timeout_s(1.0) == 3.0
    assert default_master_timeout_s(1e9) == 5.0  # issue 16 row 4: a huge period keeps the failsafe


# --- commands of either kind ---------------------------------------------------------------------


def test_apply_safety_command_velocity_and_position_kinds() -> None:
    cfg = FENCED
    pos = at(0.0, 0.0, 30.0)
    vel_cmd = Command("velocity", np.array([20.0, 0.0, 0.0]), None, 0.7)
    out, why = apply_safety_command(vel_cmd, pos, Z3, np.array([12.0, 0, 0]), [], 0.1, cfg)
    assert out.kind == "velocity" and out.yaw_rad == 0.7
    np.testing.assert_allclose(out.vel_ned_m_s, [12.0, 0.0, 0.0])
    assert [x.kind for x in why] == ["speed_cap"]
    # a position target below the floor and beyond the fence is moved inside; no peer near: stays a position
    far = Command("position", Z3, at(500.0, 0.0, 3.0), 0.2)
    out, why = apply_safety_command(far, pos, Z3, None, [], 0.1, cfg)
    assert out.kind == "position" and out.pos_ned_m is not None
    np.testing.assert_allclose(out.pos_ned_m, at(190.0, 0.0, 10.0))
    assert {x.kind for x in why} == {"altitude_floor", "fence"}
    # a peer in the way: this tick becomes the safe velocity command
    peer = Peer(2, at(8.0, 0.0, 30.0), Z3, 0.0)
    out, why = apply_safety_command(
        Command("position", Z3, at(40.0, 0, 30.0), 0.0), pos, Z3, None, [peer], 0.1, cfg
    )
    assert out.kind == "velocity" and out.vel_ned_m_s[0] <= brake_speed(2.0, 1.5, 0.4) + 1e-9
    assert "separation" in [x.kind for x in why]
    # outside the fence: brake
    out, why = apply_safety_command(
        Command("position", Z3, at(0, 0, 30.0), 0.0), at(0, 250.0, 30.0), Z3, None, [], 0.1, cfg
    )
    assert out.kind == "velocity" and not np.any(out.vel_ned_m_s)
    assert any(isinstance(x, FenceBreach) for x in why)
