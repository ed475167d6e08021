"""ArduPilot's FOLLOW mode (Copter mode 23) in the embedded simulator: the pure AP_Follow model
(``swarm_follow.sim.follow``), the copter flying it, its MAVLink intake, and a whole virtual-time run.

Bounds were measured here (see each test); the SITL reference on the same flights is in sitl/README.md."""

from __future__ import annotations

import math
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from swarm_follow.mavlink.connection import memory_pipe
from swarm_follow.sim.copter import DEFAULT_PARAMS, CopterMode, ParamType, SimCopter, StatusText
from swarm_follow.sim.endpoint import MavlinkEndpoint
from swarm_follow.sim.endpoint.connection import _lead_position as _lead_position_of
from swarm_follow.sim.follow import (
    TIMEOUT_MS,
    JitterCorrection,
    LeadFollower,
    LeadPosition,
    calc_max_velocity_change,
    follow_yaw_rad,
    rotate_ne,
)

LAT0, LON0, ALT0 = 39.4825, -0.3465, 10.0
FOLLOW_PARAMS = {  # what nodes/ardupilot_follow.follow_params writes for a slot 50 m to the left
    "FOLL_ENABLE": 1,
    "FOLL_SYSID": 1,
    "FOLL_OFS_TYPE": 1,
    "FOLL_OFS_X": 0.0,
    "FOLL_OFS_Y": -50.0,
    "FOLL_OFS_Z": 0.0,
    "FOLL_YAW_BEHAVE": 2,
    "FOLL_ALT_TYPE": 1,
    "FOLL_DIST_MAX": 150.0,
    "FOLL_ACCEL_H": 0.0,
}


# ------------------------------------------------------------------------------------------ pure model
def _params(**overrides: float) -> dict[str, float]:
    params = {
        name: float(default) for name, (default, _t) in DEFAULT_PARAMS.items() if name.startswith("FOLL_")
    }
    params.update({k: float(v) for k, v in FOLLOW_PARAMS.items()})
    params.update({k: float(v) for k, v in overrides.items()})
    return params


def _flat_to_ned(lat_deg: float, lon_deg: float, alt_m: float, relative: bool) -> tuple[float, float, float]:
    """A test converter: 1e-7 deg = 1 cm north/east; altitude as is (down = −alt)."""
    return (lat_deg - 1.0) * 1e5, (lon_deg - 1.0) * 1e5, -alt_m


def _lead(
    t_ms: int,
    north_m: float = 0.0,
    east_m: float = 0.0,
    alt_m: float = 20.0,
    vel_n: float = 0.0,
    vel_e: float = 0.0,
    hdg_deg: float | None = 0.0,
) -> LeadPosition:
    return LeadPosition(
        t_ms,
        round((1.0 + north_m * 1e-5) * 1e7),
        round((1.0 + east_m * 1e-5) * 1e7),
        round(alt_m * 1000),
        round(alt_m * 1000),
        round(vel_n * 100),
        round(vel_e * 100),
        0,
        65535 if hdg_deg is None else round(hdg_deg * 100),
    )


def _take(f: LeadFollower, lead: LeadPosition, now_ms: int, sender: int = 1, own: int = 2) -> bool:
    return f.handle_message(sender, own, now_ms, lead, _flat_to_ned)


def test_defaults_and_types_are_ap_follows_var_info() -> None:
    # An independent copy of sim/params.py's FOLL_* rows on purpose: it pins ArduPilot's documented
    # defaults and types (AP_Follow's var_info), so that a change to the simulator's table is a deliberate
    # change here too, not a test that agrees with whatever the table says.
    expected = {
        "FOLL_ENABLE": (0, ParamType.INT8),
        "FOLL_SYSID": (0, ParamType.INT16),
        "FOLL_DIST_MAX": (100, ParamType.REAL32),
        "FOLL_OFS_TYPE": (0, ParamType.INT8),
        "FOLL_OFS_X": (0, ParamType.REAL32),
        "FOLL_OFS_Y": (0, ParamType.REAL32),
        "FOLL_OFS_Z": (0, ParamType.REAL32),
        "FOLL_YAW_BEHAVE": (1, ParamType.INT8),
        "FOLL_POS_P": (0.1, ParamType.REAL32),
        "FOLL_ALT_TYPE": (1, ParamType.INT8),
        "FOLL_OPTIONS": (0, ParamType.INT16),
        "FOLL_ACCEL_NE": (2.5, ParamType.REAL32),
        "FOLL_JERK_NE": (5, ParamType.REAL32),
        "FOLL_ACCEL_D": (2.5, ParamType.REAL32),
        "FOLL_JERK_D": (5, ParamType.REAL32),
        "FOLL_ACCEL_H": (90, ParamType.REAL32),
        "FOLL_JERK_H": (360, ParamType.REAL32),
    }
    assert {k: v for k, v in DEFAULT_PARAMS.items() if k.startswith("FOLL_")} == expected
    copter = SimCopter(LAT0, LON0, ALT0, sysid=2)
    assert copter.set_param("FOLL_SYSID", 300.4) == 300.0  # INT16: rounded, not clipped to 255
    assert copter.set_param("FOLL_ENABLE", 1.6) == 2.0


def test_only_the_configured_sender_and_never_our_own_sysid() -> None:
    f = LeadFollower(_params(FOLL_SYSID=1))
    assert not _take(f, _lead(1000), 1000, sender=3)  # another vehicle
    assert not _take(f, _lead(1000), 1000, sender=2, own=2)  # ourselves
    assert _take(f, _lead(1000), 1000, sender=1)
    assert f.accepted == 1 and f.rejected == 2
    own = LeadFollower(_params(FOLL_SYSID=2))
    assert not _take(own, _lead(1000), 1000, sender=2, own=2)  # FOLL_SYSID = our own: still never taken
    disabled = LeadFollower(_params(FOLL_ENABLE=0))
    assert not _take(disabled, _lead(1000), 1000)


def test_sysid_zero_adopts_the_first_sender_and_forgets_it_after_10_s() -> None:
    params = _params(FOLL_SYSID=0)
    f = LeadFollower(params)
    assert _take(f, _lead(1000), 1000, sender=7)
    assert params["FOLL_SYSID"] == 7.0
    assert not _take(f, _lead(1100), 1100, sender=8)
    f.handle_message(8, 2, 1000 + 9_000, None, _flat_to_ned)  # any message: 9 s, still locked
    assert params["FOLL_SYSID"] == 7.0
    assert _take(f, _lead(12_000), 12_000, sender=8)  # 11 s of silence from 7: sysid cleared, 8 adopted
    assert params["FOLL_SYSID"] == 8.0


def test_bad_samples_rejected() -> None:
    f = LeadFollower(_params())
    zero = LeadPosition(1000, 0, 0, 20000, 20000, 0, 0, 0, 0)
    assert not _take(f, zero, 1000)  # lat = lon = 0: no fix
    assert not _take(f, _lead(1000, hdg_deg=None), 1000)  # unknown heading with FOLL_OFS_TYPE 1
    ned = LeadFollower(_params(FOLL_OFS_TYPE=0))
    assert _take(ned, _lead(1000, hdg_deg=None), 1000)  # unknown heading is fine with NED offsets


def test_offset_rotated_by_the_leads_heading() -> None:
    assert rotate_ne(1.0, 0.0, math.pi / 2) == pytest.approx((0.0, 1.0))  # forward, heading east → east
    f = LeadFollower(_params(FOLL_OFS_X=10.0, FOLL_OFS_Y=5.0, FOLL_OFS_Z=-2.0))
    assert _take(f, _lead(1000, north_m=100.0, east_m=200.0, alt_m=20.0, hdg_deg=90.0), 1000)
    f.update_estimates(1000, (100.0, 180.0, -20.0))
    target = f.offset_target()
    assert target is not None
    # heading east: 10 m forward = 10 m east, 5 m right = 5 m south, 2 m up
    assert target.pos_ned_m == pytest.approx((95.0, 210.0, -22.0), abs=0.02)
    ned = LeadFollower(_params(FOLL_OFS_TYPE=0, FOLL_OFS_X=10.0, FOLL_OFS_Y=5.0, FOLL_OFS_Z=0.0))
    _take(ned, _lead(1000, north_m=100.0, east_m=200.0, hdg_deg=90.0), 1000)
    ned.update_estimates(1000, (100.0, 180.0, -20.0))
    ned_target = ned.offset_target()
    assert ned_target is not None and ned_target.pos_ned_m == pytest.approx((110.0, 205.0, -20.0), abs=0.02)


def test_dead_reckoned_from_the_samples_age_with_jitter_correction() -> None:
    f = LeadFollower(_params(FOLL_OFS_Y=0.0, FOLL_OFS_X=-10.0))
    # lead clock 5000 ms ahead of ours; first sample arrives 40 ms late, the next one 10 ms late
    assert _take(f, _lead(10_000, vel_n=5.0), 10_000 - 5000 + 40)
    assert _take(f, _lead(10_100, north_m=0.5, vel_n=5.0), 10_100 - 5000 + 10)
    # the fastest link delay seen (10 ms) counts as zero: the sample is at 5110 ms on our clock, so at
    # 5500 ms it is 0.39 s old (its true age, 0.4 s, less the 10 ms ArduPilot cannot know about)
    f.update_estimates(5500, (0.0, 0.0, -20.0))
    target = f.offset_target()
    assert target is not None
    assert target.lead_pos_ned_m[0] == pytest.approx(0.5 + 5.0 * 0.39, abs=1e-6)
    assert target.pos_ned_m[0] == pytest.approx(0.5 + 1.95 - 10.0, abs=1e-6)
    assert target.vel_ned_m_s == pytest.approx((5.0, 0.0, 0.0))


def test_jitter_correction_never_older_than_500_ms() -> None:
    j = JitterCorrection()
    assert j.correct_ms(1000, 1000) == 1000
    assert j.correct_ms(1100, 1150) == 1100  # 50 ms late: the fastest link offset (0) is kept
    assert j.correct_ms(1200, 1900) == 1400  # 700 ms late: clamped to 500 ms of lag
    assert j.correct_ms(1300, 1800) == 1500  # the clamp moved the offset to +200 ms: now 300 ms old


def test_lead_older_than_3_s_means_hold() -> None:
    f = LeadFollower(_params())
    _take(f, _lead(1000, vel_n=5.0), 1000)
    f.update_estimates(1000 + TIMEOUT_MS, (0.0, 50.0, -20.0))
    assert f.offset_target() is not None
    f.update_estimates(1000 + TIMEOUT_MS + 1, (0.0, 50.0, -20.0))
    assert f.offset_target() is None
    assert _take(f, _lead(5000, vel_n=5.0), 5000)  # heard again: following again
    f.update_estimates(5000, (0.0, 50.0, -20.0))
    assert f.offset_target() is not None


def test_dist_max_is_measured_to_the_lead_not_to_the_slot() -> None:
    f = LeadFollower(_params(FOLL_DIST_MAX=100.0))
    _take(f, _lead(1000, north_m=0.0), 1000)
    f.update_estimates(1000, (0.0, 99.0, -20.0))  # 99 m from the lead (the slot is 50 m left of it)
    assert f.offset_target() is not None
    f.update_estimates(1000, (0.0, 101.0, -20.0))
    assert f.offset_target() is None
    unlimited = LeadFollower(_params(FOLL_DIST_MAX=0.0))
    _take(unlimited, _lead(1000), 1000)
    unlimited.update_estimates(1000, (0.0, 5000.0, -20.0))
    assert unlimited.offset_target() is not None
    f.update_estimates(1000, None)  # no own position: no estimate
    assert f.offset_target() is None


def test_a_jump_beyond_the_kinematic_thresholds_invalidates_until_the_next_update() -> None:
    assert calc_max_velocity_change(2.5, 5.0, 3.0) == pytest.approx(6.25)
    f = LeadFollower(_params())
    _take(f, _lead(1000), 1000)
    f.update_estimates(1000, (0.0, 0.0, -20.0))
    assert _take(f, _lead(1100, north_m=5.0), 1100)  # 5 m off the estimate: under 2.5·1.5² = 5.6 m
    assert f.estimate_valid
    f.update_estimates(1100, (0.0, 0.0, -20.0))
    assert _take(f, _lead(1200, north_m=12.0), 1200)  # 7 m: too large
    assert not f.estimate_valid
    f.update_estimates(1200, (0.0, 0.0, -20.0))  # unshaped: re-initialised from the sample at once
    assert f.offset_target() is not None


def test_zero_offsets_are_loaded_from_where_the_vehicle_is_and_cleared() -> None:
    params = _params(FOLL_OFS_X=0.0, FOLL_OFS_Y=0.0, FOLL_OFS_Z=0.0)
    f = LeadFollower(params)
    _take(f, _lead(1000, hdg_deg=90.0), 1000)
    f.update_estimates(1000, (10.0, 0.0, -20.0))
    assert f.init_offsets_if_required((10.0, 0.0, -20.0)) == "Relative follow offset loaded"
    # 10 m north of a lead facing east: 10 m to its left
    assert (params["FOLL_OFS_X"], params["FOLL_OFS_Y"]) == pytest.approx((0.0, -10.0))
    assert f.init_offsets_if_required((0.0, 0.0, 0.0)) is None  # set now: left alone
    f.clear_offsets_if_required()
    assert (params["FOLL_OFS_X"], params["FOLL_OFS_Y"], params["FOLL_OFS_Z"]) == (0.0, 0.0, 0.0)


def test_yaw_behaviours_as_this_build_computes_them() -> None:
    f = LeadFollower(_params(FOLL_OFS_Y=0.0, FOLL_OFS_X=-10.0))
    _take(f, _lead(1000, north_m=30.0, east_m=40.0, vel_n=0.0, vel_e=3.0, hdg_deg=120.0), 1000)
    f.update_estimates(1000, (0.0, 0.0, -20.0))
    t = f.offset_target()
    assert t is not None
    assert follow_yaw_rad(0, t, (0.0, 0.0, -20.0), 0.3) == (0.3, 0.0)
    assert follow_yaw_rad(2, t, (0.0, 0.0, -20.0), 0.3)[0] == pytest.approx(math.radians(120.0))
    assert follow_yaw_rad(3, t, (0.0, 0.0, -20.0), 0.3)[0] == pytest.approx(math.pi / 2)  # flying east
    # behaviour 1 from the EKF origin faces the lead; 1 m north of it, metres − centimetres point south
    assert follow_yaw_rad(1, t, (0.0, 0.0, -20.0), 0.3)[0] == pytest.approx(math.atan2(40.0, 30.0))
    assert follow_yaw_rad(1, t, (1.0, 0.0, -20.0), 0.3)[0] == pytest.approx(math.atan2(40.0, 30.0 - 100.0))


def _shaped_run(f: LeadFollower, seconds: float, lead_at: object, t0_ms: int = 1000) -> None:
    """Feed samples at 10 Hz and update at 50 Hz for ``seconds`` (``lead_at(t_s) -> LeadPosition``)."""
    for k in range(int(seconds * 50)):
        now_ms = t0_ms + k * 20
        if k % 5 == 0:
            _take(f, lead_at(now_ms / 1000.0), now_ms)  # type: ignore[operator]
        f.update_estimates(now_ms, (0.0, 0.0, -20.0))


def test_shaped_estimate_converges_on_a_steady_lead() -> None:
    """ArduPilot's default (all FOLL_ACCEL/JERK > 0): the estimate is shaped, not re-initialised, and
    settles on the dead-reckoned sample of a lead flying 4 m/s east."""
    f = LeadFollower(_params(FOLL_ACCEL_H=90.0, FOLL_OFS_Y=0.0, FOLL_OFS_X=-10.0))
    assert f.shaping
    _shaped_run(f, 15.0, lambda t: _lead(round(t * 1000), east_m=4.0 * t, vel_e=4.0, hdg_deg=90.0))
    now_s = (1000 + (15 * 50 - 1) * 20) / 1000.0
    assert f.estimate_valid
    assert f.estimate_pos_ned_m[1] == pytest.approx(4.0 * now_s, abs=0.02)
    assert f.estimate_vel_ned_m_s[1] == pytest.approx(4.0, abs=0.01)
    assert f.ofs_pos_ned_m[1] == pytest.approx(4.0 * now_s - 10.0, abs=0.02)  # heading east: 10 m behind


def test_shaped_heading_adds_this_builds_wrong_offset_velocity() -> None:
    """A lead turning at 10 °/s in place, slot 50 m to its left: the shaped heading rate ψ̇ ≈ 10 °/s and the
    offset velocity this build adds is (ofs × ẑ)·|ofs|·ψ̇ — minus |ofs| times the rigid-body ψ̇·(ẑ × ofs):
    about 436 m/s where the slot really moves at 8.7 m/s."""
    f = LeadFollower(_params(FOLL_ACCEL_H=90.0))
    _shaped_run(f, 20.0, lambda t: _lead(round(t * 1000), hdg_deg=(10.0 * t) % 360.0))
    rate = f.estimate_heading_rate_rad_s
    assert rate == pytest.approx(math.radians(10.0), rel=0.02)
    ofs_n, ofs_e = f.ofs_pos_ned_m[0] - f.estimate_pos_ned_m[0], f.ofs_pos_ned_m[1] - f.estimate_pos_ned_m[1]
    assert math.hypot(ofs_n, ofs_e) == pytest.approx(50.0)
    rigid = (-ofs_e * rate, ofs_n * rate)
    added = (
        f.ofs_vel_ned_m_s[0] - f.estimate_vel_ned_m_s[0],
        f.ofs_vel_ned_m_s[1] - f.estimate_vel_ned_m_s[1],
    )
    assert added == pytest.approx((-50.0 * rigid[0], -50.0 * rigid[1]), rel=1e-6)
    assert math.hypot(*added) == pytest.approx(50.0 * 50.0 * math.radians(10.0), rel=0.02)
    unshaped = LeadFollower(_params(FOLL_ACCEL_H=0.0))
    _shaped_run(unshaped, 20.0, lambda t: _lead(round(t * 1000), hdg_deg=(10.0 * t) % 360.0))
    assert unshaped.ofs_vel_ned_m_s == (0.0, 0.0, 0.0)  # FOLL_ACCEL_H 0: no heading-rate term at all


def test_shaped_vertical_estimate_is_only_integrated_until_the_jump_check_resets_it() -> None:
    """This build never shapes the estimate's vertical axis: a lead that starts climbing at 1 m/s leaves the
    estimate at its old height until it is 2.5·1.5² = 5.6 m off, then the estimate is re-initialised."""
    f = LeadFollower(_params(FOLL_ACCEL_H=90.0))
    _shaped_run(f, 2.0, lambda t: _lead(round(t * 1000), alt_m=20.0))

    def climbing(t: float) -> LeadPosition:
        alt = 20.0 + max(0.0, t - 3.0)
        return LeadPosition(
            round(t * 1000), 10**7, 10**7, round(alt * 1000), round(alt * 1000), 0, 0, -100, 0
        )

    _shaped_run(f, 3.0, climbing, t0_ms=3000)  # climbed 3 m by t = 6 s
    assert f.estimate_pos_ned_m[2] == pytest.approx(-20.0, abs=1e-9)
    _shaped_run(f, 3.0, climbing, t0_ms=6000)  # 5.6 m reached near t = 8.6 s: re-initialised once
    assert f.estimate_pos_ned_m[2] == pytest.approx(-(20.0 + 5.98), abs=0.15)


# ------------------------------------------------------------------------------------------ the copter
def _airborne(**params: float) -> SimCopter:
    copter = SimCopter(LAT0, LON0, ALT0, sysid=2, param_overrides={**FOLLOW_PARAMS, **params})
    assert copter.set_mode(CopterMode.GUIDED) and copter.arm() and copter.takeoff(20.0)
    for _ in range(int(20.0 / 0.02)):
        copter.step(0.02)
    assert copter.altitude_rel_m == pytest.approx(20.0, abs=0.3)
    return copter


def _lead_message(copter: SimCopter, t_s: float, ned: tuple[float, float, float], vel: tuple[float, float],
                  hdg_deg: float) -> LeadPosition:  # fmt: skip
    lat, lon, alt = copter.frame.to_geodetic(*ned)
    return LeadPosition(
        int(t_s * 1000), round(lat * 1e7), round(lon * 1e7), round(alt * 1000),
        round((alt - copter.home_geodetic_alt_m) * 1000), round(vel[0] * 100), round(vel[1] * 100), 0,
        round(hdg_deg * 100) % 36000,
    )  # fmt: skip


def test_follow_mode_needs_enable_and_position_and_cannot_arm() -> None:
    texts: list[str] = []
    copter = SimCopter(LAT0, LON0, ALT0, sysid=2, ready_delay_s=10.0)
    copter.listeners.append(lambda e: texts.append(e.text) if isinstance(e, StatusText) else None)
    assert not copter.set_mode(CopterMode.FOLLOW)
    assert "Mode change failed: FOLLOW requires position" in texts
    copter.step(1.5)
    assert not copter.set_mode(CopterMode.FOLLOW)
    assert "Set FOLL_ENABLE = 1" in texts
    copter.set_param("FOLL_ENABLE", 1)
    assert copter.set_mode(CopterMode.FOLLOW) and copter.mode == CopterMode.FOLLOW
    assert not copter.arm(force=True)  # ModeFollow::allows_arming is false


def test_follows_a_lead_holds_the_slot_then_holds_still_when_it_goes_silent() -> None:
    """A lead 20 m up flying 5 m/s north from 50 m east of the follower; relayed at 10 Hz, 100 ms late.

    Measured: FOLLOW's target lags the true slot by 0.50 m = 5 m/s × 0.1 s (a *constant* link delay is
    invisible to JitterCorrection, which takes the fastest packet as undelayed); the copter flies 0.20 m
    ahead of that target (at 50 Hz the simulator's shaper and tracker each integrate one step past it), so
    from 15 s on the slot error stays within 0.29–0.31 m (at 10–15 s: ≤ 0.30 m here, ≤ 0.50 m with the
    drag model of main's f7f0d19, which arrives later and overshoots); the yaw settles on the lead's heading;
    3 s after the last sample the copter brakes to a stop and stays there."""
    copter = _airborne(FOLL_OFS_Y=-50.0, FOLL_DIST_MAX=100.0)
    t0 = copter.time_s
    start = (copter.pos[0], copter.pos[1] + 50.0, copter.pos[2])

    def lead_at(t_s: float) -> tuple[float, float, float]:
        return start[0] + 5.0 * max(0.0, t_s - t0 - 1.0), start[1], start[2]

    assert copter.set_mode(CopterMode.FOLLOW)
    errors: list[tuple[float, float]] = []
    next_sample_s = t0
    while copter.time_s < t0 + 40.0:
        if copter.time_s >= next_sample_s:
            sent_s = copter.time_s - 0.1
            moving = sent_s > t0 + 1.0
            lead = _lead_message(copter, sent_s, lead_at(sent_s), (5.0 if moving else 0.0, 0.0), 30.0)
            assert copter.handle_lead_message(1, lead)
            next_sample_s += 0.1
        copter.step(0.02)
        lead_now = lead_at(copter.time_s)
        # heading 30°: 50 m to the left is at bearing −60°
        slot = (
            lead_now[0] + 50.0 * math.cos(math.radians(-60)),
            lead_now[1] + 50.0 * math.sin(math.radians(-60)),
        )
        if copter.time_s > t0 + 10.0:
            errors.append((copter.time_s - t0, math.hypot(copter.pos[0] - slot[0], copter.pos[1] - slot[1])))
            target = copter.follow.ofs_pos_ned_m
            assert math.hypot(target[0] - (slot[0] - 0.5), target[1] - slot[1]) < 0.02
    assert max(e for _t, e in errors) < 0.8
    assert max(e for t, e in errors if t > 15.0) < 0.35
    assert math.hypot(copter.vel[0], copter.vel[1]) == pytest.approx(5.0, abs=0.05)
    assert copter.yaw_rad == pytest.approx(math.radians(30.0), abs=0.01)
    # silence: keeps flying on the dead-reckoned lead for 3 s, then brakes to a hover and stays
    silent_s = copter.time_s
    while copter.time_s < silent_s + 2.9:
        copter.step(0.02)
    assert math.hypot(copter.vel[0], copter.vel[1]) == pytest.approx(5.0, abs=0.05)
    while copter.time_s < silent_s + 12.0:
        copter.step(0.02)
    stop = tuple(copter.pos)
    assert math.hypot(copter.vel[0], copter.vel[1]) < 0.05
    for _ in range(500):
        copter.step(0.02)
    assert math.dist(stop, copter.pos) < 0.2
    assert copter.mode == CopterMode.FOLLOW


def test_catching_up_is_limited_to_wpnav_speed() -> None:
    """A stationary lead 50 m north, slot 10 m behind it: the approach to the slot 40 m away flies at
    WPNAV_SPEED (here 4 m/s), the limit of the position correction (overshoot ≤ 0.1 m/s measured)."""
    copter = _airborne(FOLL_OFS_Y=0.0, FOLL_OFS_X=-10.0, WPNAV_SPEED=400.0)
    lead_ned = (copter.pos[0] + 50.0, copter.pos[1], copter.pos[2])
    assert copter.set_mode(CopterMode.FOLLOW)
    peak = 0.0
    t0 = copter.time_s
    while copter.time_s < t0 + 25.0:
        copter.handle_lead_message(1, _lead_message(copter, copter.time_s, lead_ned, (0.0, 0.0), 0.0))
        copter.step(0.02)
        peak = max(peak, math.hypot(copter.vel[0], copter.vel[1]))
    assert 3.8 < peak <= 4.2
    assert copter.pos[0] == pytest.approx(lead_ned[0] - 10.0, abs=0.1)


def test_foll_pos_p_is_unused_the_approach_is_the_shaped_position_law() -> None:
    """This build's FOLLOW feeds position + velocity to the position controller: FOLL_POS_P changes nothing,
    and a slot 50 m away is reached in about 9 s (the old law v = FOLL_POS_P·error would still be 2.5 m away
    after 30 s). Measured on SITL with a stationary lead 60 m north, slot 10 m south of it (NED offsets):
    peak 8.41 / 8.42 m/s and within 1 m after 9.2 / 9.15 s for FOLL_POS_P 0.1 / 1.0; embedded: peak 8.9 m/s,
    8.5 s."""
    tracks = []
    for pos_p in (0.1, 1.0):
        copter = _airborne(FOLL_OFS_TYPE=0, FOLL_OFS_X=-10.0, FOLL_OFS_Y=0.0, FOLL_POS_P=pos_p)
        lead_ned = (copter.pos[0] + 60.0, copter.pos[1], copter.pos[2])
        assert copter.set_mode(CopterMode.FOLLOW)
        track = []
        t0 = copter.time_s
        while copter.time_s < t0 + 20.0:
            copter.handle_lead_message(1, _lead_message(copter, copter.time_s, lead_ned, (0.0, 0.0), 0.0))
            copter.step(0.02)
            track.append((copter.time_s - t0, copter.pos[0] - (lead_ned[0] - 10.0), copter.vel[0]))
        tracks.append(track)
    assert tracks[0] == tracks[1]
    reached_s = next(t for t, err, _v in tracks[0] if abs(err) < 1.0)
    assert 7.0 < reached_s < 10.5
    assert 8.0 < max(v for _t, _e, v in tracks[0]) < 10.0


def test_beyond_dist_max_the_copter_does_not_move() -> None:
    copter = _airborne(FOLL_DIST_MAX=40.0)
    lead_ned = (copter.pos[0], copter.pos[1] + 50.0, copter.pos[2])  # 50 m away, slot right here
    assert copter.set_mode(CopterMode.FOLLOW)
    start = tuple(copter.pos)
    for _ in range(500):
        copter.handle_lead_message(1, _lead_message(copter, copter.time_s, lead_ned, (3.0, 0.0), 0.0))
        copter.step(0.02)
    assert copter.follow.accepted >= 500 and copter.follow.offset_target() is None
    assert math.dist(start, copter.pos) < 0.2


# ------------------------------------------------------------------------------------------ MAVLink intake
def test_endpoint_passes_positions_from_other_systems_and_hides_disabled_params() -> None:
    copter = SimCopter(LAT0, LON0, ALT0, sysid=2)
    client, server = memory_pipe()
    endpoint = MavlinkEndpoint(copter, server)
    names = endpoint._param_names()
    assert "FOLL_ENABLE" in names and "FOLL_SYSID" not in names  # hidden while FOLL_ENABLE = 0

    def encoded(sysid: int, msg: object) -> bytes:
        buf = bytearray()

        class W:
            def write(self, data: bytes) -> None:
                buf.extend(data)

        mavlink.MAVLink(W(), srcSystem=sysid, srcComponent=1).send(msg)  # type: ignore[arg-type]
        return bytes(buf)

    lat, lon, _ = copter.frame.to_geodetic(10.0, 0.0, -20.0)
    gpi = mavlink.MAVLink_global_position_int_message(
        500, round(lat * 1e7), round(lon * 1e7), 30000, 20000, 100, 0, 0, 9000
    )
    endpoint.handle_bytes(encoded(1, gpi))
    assert copter.follow.accepted == 0  # disabled
    for name, value in FOLLOW_PARAMS.items():
        assert copter.set_param(name, value) is not None
    assert "FOLL_SYSID" in endpoint._param_names()
    endpoint.handle_bytes(encoded(3, gpi) + encoded(2, gpi))  # another system, ourselves
    assert copter.follow.accepted == 0
    endpoint.handle_bytes(encoded(1, gpi))  # the lead (FOLL_SYSID 1)
    assert copter.follow.accepted == 1
    assert copter.follow.target_pos_ned_m == pytest.approx((10.0, 0.0, -20.0), abs=0.02)
    assert copter.follow.target_heading_deg == 90.0
    endpoint.handle_bytes(b"\xfd\x09garbage" + encoded(1, gpi)[:-3])  # junk never raises
    for lat, lon in ((2**31 - 1, 2**31 - 1), (-(2**31), 5), (900_000_000, 1_800_000_000)):
        wild = mavlink.MAVLink_global_position_int_message(
            2**32 - 1, lat, lon, -(2**31), 2**31 - 1, 32767, -32768, 0, 0
        )
        assert copter.handle_lead_message(1, _lead_position_of(wild)) is (lat == 900_000_000)
        copter.step(0.02)  # a far or refused lead never raises; FOLLOW would hold (DIST_MAX)
        assert copter.follow.offset_target() is None
    client.close()


# ------------------------------------------------------------------------------------------ a whole run
def test_virtual_run_with_ardupilot_follow_on_the_embedded_simulator(tmp_path: Path) -> None:
    """``run --virtual --controller ardupilot-follow``: the node configures FOLL_*, relays the master and
    switches to FOLLOW; the embedded copter flies it. 26 s test flight (5 m/s north), 1 follower 50 m to
    the left. Measured: RMS 0.43 m, p95 0.96 m, max 1.03 m; 0.59 / 1.25 / 1.42 m with main's drag model
    (f7f0d19); SITL: 0.53 / 1.13 / 1.27 m. Bounds ~1.5–2×."""
    from swarm_follow.runner import RunSettings, fly_virtual
    from tests.helpers import write_velocity_mission
    from tests.test_sitl_flight import SHORT_MISSION

    mission = write_velocity_mission(tmp_path / "short.csv", SHORT_MISSION)
    settings = RunSettings(
        followers=1, controller="ardupilot-follow", mission=str(mission), log_root=tmp_path / "runs"
    )
    started = time.perf_counter()
    result = fly_virtual(settings, max_sim_time_s=200.0)
    wall_s = time.perf_counter() - started
    assert result.exit_codes == {"master": 0, "2": 0}
    assert "following" in set(result.followers["2"]["phase"])
    summary = result.summary["2"]
    assert summary["rms_error_m"] < 1.0
    assert summary["max_error_m"] < 2.0
    assert wall_s < 60.0
