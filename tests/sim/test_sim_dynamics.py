"""The pure copter model: position-controller shaping, the SITL reference figures, GUIDED rules, modes."""

from __future__ import annotations

import dataclasses
import itertools
import math
from pathlib import Path

import numpy as np
import pytest

from swarm_follow import missions
from swarm_follow.core.geo import euler_yaw_rate_rad_s, thrust_vector_heading_rad
from swarm_follow.sim.airframe import attitude_from_thrust_vector
from swarm_follow.sim.copter import (
    CopterError,
    CopterMode,
    MissionItem,
    SimCopter,
    StatusText,
)
from swarm_follow.sitl.characterize import attitude_rows_from_tlog

DT = 0.02
V_YAW = 0x09C7  # velocity + yaw
V_ONLY = 0x0DC7
V_RATE = 0x05C7
POS_ONLY = 0x0DF8


def run(c: SimCopter, seconds: float) -> None:
    for _ in range(round(seconds / DT)):
        c.step(DT)


def flying(alt_m: float = 10.0, **kw: object) -> SimCopter:
    c = SimCopter(39.4825, -0.3465, 10.0, **kw)  # type: ignore[arg-type]
    c.step(DT)
    assert c.set_mode(CopterMode.GUIDED) and c.arm() and c.takeoff(alt_m)
    run(c, 12.0)
    assert abs(c.altitude_rel_m - alt_m) < 0.1 and not c.landed
    return c


def vel(c: SimCopter, vn: float, ve: float, vd: float = 0.0, yaw: float = 0.0, mask: int = V_YAW) -> bool:
    return c.set_guided_target(mask, None, (vn, ve, vd), (0.0, 0.0, 0.0), yaw, 0.0)


def test_sitl_reference_figures_velocity_run_and_stop() -> None:
    c = flying()
    n0 = c.pos[0]
    for _ in range(30):  # 4 m/s north re-sent at 5 Hz for 6 s
        vel(c, 4.0, 0.0)
        run(c, 0.2)
    assert c.pos[0] - n0 == pytest.approx(20.0, abs=1.0)  # SITL: 20.0 m (here 19.5 m)
    t_last = c.time_s - 0.2
    speeds = []
    while c.time_s < t_last + 10.0:
        c.step(DT)
        speeds.append((c.time_s - t_last, math.hypot(c.vel[0], c.vel[1])))
    # keeps flying for GUID_TIMEOUT, then brakes: below 0.5 m/s 4.8 s after the last command (SITL)
    assert all(s > 3.9 for t, s in speeds if t < 3.0)
    t_stop = next(t for t, s in speeds if t > 3.0 and s < 0.5)
    assert t_stop == pytest.approx(4.8, abs=0.2)  # 4.82 s with SITL's frame drag (4.62 s before it)
    assert speeds[-1][1] < 0.05  # then hovers


def test_step_response_respects_accel_and_jerk_limits() -> None:
    c = flying()
    accel = c.params["WPNAV_ACCEL"] / 100.0
    jerk = c.params["PSC_JERK_XY"]
    prev_a = prev_v = 0.0
    max_a = max_j = max_vehicle_a = 0.0
    for _ in range(300):
        vel(c, 8.0, 0.0)
        c.step(DT)
        a = c._traj_acc[0]
        max_a = max(max_a, abs(a))
        max_j = max(max_j, abs(a - prev_a) / DT)
        max_vehicle_a = max(max_vehicle_a, abs(c.vel[0] - prev_v) / DT)
        prev_a, prev_v = a, c.vel[0]
    assert max_a == pytest.approx(accel, rel=0.02)  # reaches but never exceeds WPNAV_ACCEL
    assert max_j <= jerk * 1.001
    # no WPNAV_SPEED cap in velocity control; the integrator that carries the drag overshoots a little,
    # as on SITL (peak 8.17 m/s on an 8 m/s command)
    assert c.vel[0] == pytest.approx(8.0, abs=0.3)
    # the vehicle's own acceleration (thrust minus drag) stays near the shaped one (attitude lag, tilt limit)
    assert max_vehicle_a < accel * 1.5
    # while the thrust carries the drag at 8 m/s: 0.241·8 + 0.0336·8² ≈ 4.1 m/s² (SITL's default frame)
    assert c.acc_thrust[0] == pytest.approx(4.08, abs=0.3)


def test_guid_timeout_parameter_controls_when_braking_starts() -> None:
    c = flying()
    c.set_param("GUID_TIMEOUT", 1.0)
    for _ in range(20):
        vel(c, 3.0, 0.0)
        run(c, 0.2)
    run(c, 0.9)
    assert c.vel[0] > 2.9  # still flying the stale target before the timeout
    run(c, 3.0)
    assert math.hypot(c.vel[0], c.vel[1]) < 0.3  # braked after 1 s instead of 3 s


def test_position_target_capped_by_wpnav_speed_and_reached() -> None:
    c = flying()
    c.set_param("WPNAV_SPEED", 500)
    target = (100.0, 0.0, -15.0)
    assert c.set_guided_target(POS_ONLY, target, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0)
    top = 0.0
    for _ in range(round(40 / DT)):
        c.step(DT)
        top = max(top, math.hypot(c.vel[0], c.vel[1]))
    assert top == pytest.approx(5.0, abs=0.25)
    assert math.dist(c.pos, target) < 0.2  # position targets never time out


def test_yaw_angle_rate_and_default_when_both_ignored() -> None:
    c = flying()
    vel(c, 0.0, 0.0, yaw=math.radians(90))
    run(c, 0.5)
    # the target slews at ATC_SLEW_YAW (60 deg/s) and the vehicle lags it by about ATC_INPUT_TC (0.15 s)
    assert 15.0 < math.degrees(c.yaw_rad) <= 30.0
    run(c, 2.0)
    assert math.degrees(c.yaw_rad) == pytest.approx(90.0, abs=0.5)
    c.set_guided_target(V_RATE, None, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, math.radians(20))
    run(c, 1.0)
    assert math.degrees(c.yaw_rad) == pytest.approx(110.0 - 20.0 * 0.15, abs=1.0)  # rate × 1 s, minus the lag
    # both ignored: WP_YAW_BEHAVIOR (default 2) → face the direction of travel (here south-west)
    for _ in range(25):
        vel(c, -3.0, -3.0, mask=V_ONLY)
        run(c, 0.2)
    assert math.degrees(c.yaw_rad) == pytest.approx(-135.0, abs=2.0)
    c.set_param("WP_YAW_BEHAVIOR", 0)
    vel(c, 3.0, 0.0, mask=V_ONLY)
    run(c, 3.0)
    assert math.degrees(c.yaw_rad) == pytest.approx(-135.0, abs=2.0)  # 0: hold heading


def fly_zigzag_corner(c: SimCopter) -> list[tuple[float, float, float, float, float, float, float]]:
    """The zigzag mission's corner with a constant yaw command: 6 m/s on track 45°, a 1 s blend to 135°.
    Per step: (t_s, roll_rad, pitch_rad, yaw_rad, yaw_rate_rad_s, q_rad_s, r_rad_s) from 1 s before it."""
    rows = []
    speed = 6.0 / math.sqrt(2.0)
    for k in range(round(26.0 / DT)):
        t_s = k * DT
        blend = min(max(t_s - 15.0, 0.0), 1.0)
        if k % 5 == 0:  # 10 Hz, as the master's pilot sends it
            vel(c, speed * (1.0 - 2.0 * blend), speed, yaw=0.0)
        c.step(DT)
        if t_s >= 14.0:
            _p, q, r = c.attitude_rates_rad_s()
            rows.append((t_s, c.roll_rad, c.pitch_rad, c.yaw_rad, c.yaw_rate_rad_s, q, r))
    return rows


def test_attitude_rates_are_body_rates_and_yawspeed_is_not_the_heading_rate() -> None:
    rows = fly_zigzag_corner(flying())
    assert max(math.degrees(r[1]) for r in rows) > 8.0  # rolled against the drag of the eastward 4.2 m/s
    assert max(math.degrees(r[2]) for r in rows) - min(math.degrees(r[2]) for r in rows) > 15.0
    # the heading's finite difference against what ATTITUDE says
    fd_err, r_err = [], []
    for a, b in itertools.pairwise(rows):
        fd = math.remainder(b[3] - a[3], 2 * math.pi) / DT
        fd_err.append(abs(euler_yaw_rate_rad_s(b[1], b[2], b[5], b[6]) - fd))
        r_err.append(abs(b[6] - fd))
    assert max(fd_err) < 1e-3  # the Euler rate from (φ, θ, q, r) is the heading's rate
    assert max(r_err) > 0.08  # yawspeed (r) is not: SITL's corner showed up to 0.11 rad/s
    c = flying(param_overrides={"SIM_BODY_RATES": 0})
    fly_zigzag_corner(c)
    assert c.attitude_rates_rad_s() == (0.0, 0.0, c.heading_rate_rad_s)


SITL_CORNER = Path(__file__).parents[1] / "fixtures" / "corner_sitl.tlog"


def _sitl_corner() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """SITL V4.7.0-dev's zigzag corner (``characterize --corner``): t_s from the first sample, roll, pitch,
    and the heading's change (rad)."""
    rows = attitude_rows_from_tlog(SITL_CORNER)
    t_s = rows[:, 0] - rows[0, 0]
    heading = np.unwrap(rows[:, 3])
    return t_s, rows[:, 1], rows[:, 2], heading - heading[0]


def test_attitude_from_thrust_vector_holds_the_heading_and_tilts_the_thrust_onto_the_acceleration() -> None:
    rng = np.random.default_rng(3)
    for _ in range(500):
        acc_n, acc_e = rng.uniform(-6.0, 6.0, size=2)
        g_eff = float(rng.uniform(6.0, 13.0))
        heading = float(rng.uniform(-math.pi, math.pi))
        roll, pitch, yaw = attitude_from_thrust_vector(float(acc_n), float(acc_e), g_eff, heading)
        assert thrust_vector_heading_rad(roll, pitch, yaw) == pytest.approx(heading, abs=1e-12)
        # the body's z axis (ZYX Euler: third column of R) points along (−acc_n, −acc_e, g_eff)
        b = np.array(
            [
                math.cos(yaw) * math.sin(pitch) * math.cos(roll) + math.sin(yaw) * math.sin(roll),
                math.sin(yaw) * math.sin(pitch) * math.cos(roll) - math.cos(yaw) * math.sin(roll),
                math.cos(pitch) * math.cos(roll),
            ]
        )
        want = np.array([-acc_n, -acc_e, g_eff])
        assert b == pytest.approx(want / np.linalg.norm(want), abs=1e-12)
    assert attitude_from_thrust_vector(0.0, 0.0, 9.8, 0.3) == pytest.approx((0.0, 0.0, 0.3))
    # rolled and pitched at once, the Euler yaw leaves the heading by about roll·pitch/2
    roll, pitch, yaw = attitude_from_thrust_vector(-1.7, 1.7, 9.8, 0.0)
    assert yaw == pytest.approx(roll * pitch / 2.0, rel=0.05)


def test_heading_wobbles_at_a_corner_as_on_sitl_unless_switched_off() -> None:
    """The whole simulated corner (its own tilt, from its own dynamics) against SITL's recording: the Euler
    yaw (ATTITUDE.yaw) swings as SITL's does while the heading held stays on its target, as SITL's does
    (within 0.15°, ``tests/test_heading_rate.py``)."""
    t_sitl, _roll, _pitch, heading_sitl = _sitl_corner()
    rows = fly_zigzag_corner(flying())
    t_s = np.array([r[0] for r in rows]) - 15.0 + 1.0  # SITL's recording starts 1 s before the blend
    held = [thrust_vector_heading_rad(r[1], r[2], r[3]) for r in rows]
    assert max(abs(h) for h in held) < 1e-9
    euler_yaw = np.unwrap([r[3] for r in rows])
    assert np.degrees(euler_yaw[0]) == pytest.approx(-0.8, abs=0.3)  # rolled +10°, pitched −10°: SITL −0.8°
    heading = euler_yaw - euler_yaw[0]  # its change, as SITL's
    rate = np.array([r[4] for r in rows])
    rate_sitl = np.gradient(heading_sitl, t_sitl)
    assert np.degrees(heading.max()) == pytest.approx(np.degrees(heading_sitl.max()), rel=0.2)  # 2.5°
    assert rate.max() == pytest.approx(rate_sitl.max(), rel=0.2)  # 0.064 rad/s
    after = (t_s > 5.0) & (t_s < 10.0)  # held on after the corner: 1.6–1.7° on SITL
    assert np.degrees(heading[after]).mean() == pytest.approx(
        np.degrees(np.interp(t_s[after], t_sitl, heading_sitl)).mean(), abs=0.4
    )
    ideal = fly_zigzag_corner(flying(param_overrides={"SIM_YAW_TILT": 0}))
    assert all(r[3] == 0.0 and r[4] == 0.0 for r in ideal)


def test_non_finite_target_stops_and_outside_guided_is_ignored() -> None:
    c = flying()
    for _ in range(15):
        vel(c, 4.0, 0.0)
        run(c, 0.2)
    assert vel(c, math.nan, 0.0)
    stop_n_m = c._stopping_point()[0]
    run(c, 6.0)  # the integrator that carried the drag unwinds: a 0.4 m overshoot, crept back
    assert math.hypot(c.vel[0], c.vel[1]) < 0.1
    assert c.pos[0] == pytest.approx(stop_n_m, abs=0.5)
    assert c.set_mode(CopterMode.LOITER)
    assert not vel(c, 4.0, 0.0)
    run(c, 2.0)
    assert math.hypot(c.vel[0], c.vel[1]) < 0.1


def test_readiness_refuses_arm_and_guided_until_ready() -> None:
    texts: list[str] = []
    c = SimCopter(39.4825, -0.3465, 10.0, ready_delay_s=5.0)
    c.listeners.append(lambda e: texts.append(e.text) if isinstance(e, StatusText) else None)
    run(c, 0.5)
    assert not c.set_mode(CopterMode.GUIDED)  # no position at all yet
    run(c, 1.0)
    assert c.set_mode(CopterMode.GUIDED)  # SITL accepts GUIDED after ~1 s ...
    assert not c.arm()  # ... but arming waits for the EKF to use GPS
    assert any(t.startswith("PreArm: ") for t in texts)
    run(c, 3.6)
    assert c.arm()


def test_land_descends_at_land_speed_and_disarms() -> None:
    c = flying(alt_m=15.0)
    assert c.set_mode(CopterMode.LAND)
    run(c, 3.0)
    assert c.vel[2] == pytest.approx(1.5, abs=0.1)  # WPNAV_SPEED_DN above LAND_ALT_LOW
    while c.altitude_rel_m > 5.0:
        c.step(DT)
    run(c, 2.0)
    assert c.vel[2] == pytest.approx(0.5, abs=0.05)  # LAND_SPEED below LAND_ALT_LOW
    run(c, 20.0)
    assert c.landed and not c.armed


def test_rtl_climbs_returns_and_lands() -> None:
    c = flying(alt_m=8.0)
    assert c.set_guided_target(POS_ONLY, (40.0, 30.0, -8.0), (0.0,) * 3, (0.0,) * 3, 0.0, 0.0)  # type: ignore[arg-type]
    run(c, 20.0)
    assert c.set_mode(CopterMode.RTL)
    max_alt = 0.0
    for _ in range(round(80 / DT)):
        c.step(DT)
        max_alt = max(max_alt, c.altitude_rel_m)
    assert max_alt == pytest.approx(15.0, abs=0.3)  # RTL_ALT 1500 cm
    assert math.hypot(c.pos[0], c.pos[1]) < 0.5
    assert c.landed and not c.armed


def test_auto_mission_waypoints_and_land() -> None:
    c = SimCopter(39.4825, -0.3465, 10.0)
    c.step(DT)
    lat, lon, _ = c.frame.to_geodetic(30.0, 0.0, 0.0)
    lat2, lon2, _ = c.frame.to_geodetic(30.0, 30.0, 0.0)
    e7 = 1e7
    c.set_mission(
        [
            MissionItem(0, 0, 16),
            MissionItem(1, 3, 22, z=10.0),
            MissionItem(2, 3, 16, x=round(lat * e7), y=round(lon * e7), z=10.0),
            MissionItem(3, 3, 16, x=round(lat2 * e7), y=round(lon2 * e7), z=12.0),
            MissionItem(4, 3, 21),
        ]
    )
    assert c.set_mode(CopterMode.GUIDED) and c.arm() and c.set_mode(CopterMode.AUTO)
    visited = []
    for _ in range(round(90 / DT)):
        c.step(DT)
        if c.mission_current == 3 and not visited:
            visited.append(tuple(c.pos))
    assert visited and math.dist(visited[0], (30.0, 0.0, -10.0)) < 2.5
    assert c.landed and not c.armed
    assert (
        math.hypot(c.pos[0] - 30.0, c.pos[1] - 30.0) < 3.0
    )  # lat=lon=0: lands where it is (within WPNAV_RADIUS)


def test_auto_refused_on_ground_without_takeoff_item() -> None:
    c = SimCopter(39.4825, -0.3465, 10.0)
    c.step(DT)
    c.set_mission([MissionItem(0, 0, 16), MissionItem(1, 3, 16, z=10.0)])
    assert c.set_mode(CopterMode.GUIDED) and c.arm()
    assert not c.set_mode(CopterMode.AUTO)  # "Auto: Missing Takeoff Cmd"


def test_bad_configuration_raises_one_clear_error() -> None:
    with pytest.raises(CopterError, match="origin"):
        SimCopter(95.0, 0.0, 0.0)
    with pytest.raises(CopterError, match="unknown parameter"):
        SimCopter(0.0, 0.0, 0.0, param_overrides={"NOPE": 1.0})


def test_wind_is_rejected_by_the_position_loop() -> None:
    c = flying(wind_ned_m_s=(0.0, 5.0, 0.0), wind_gust_m_s=1.0, seed=3)
    run(c, 30.0)
    assert math.hypot(c.pos[0], c.pos[1]) < 1.0  # holds against 5 m/s of wind
    assert abs(c.roll_rad) > math.radians(0.5)  # leaning into it


def test_gps_noise_is_seeded_correlated_and_only_in_reports() -> None:
    def reported(seed: int) -> list[tuple[float, float, float]]:
        c = SimCopter(39.4825, -0.3465, 10.0, gps_noise_m=1.0, seed=seed)
        out = []
        for _ in range(3000):  # 60 s
            c.step(DT)
            out.append(c.reported_ned())
            assert c.pos == [0.0, 0.0, 0.0]  # the truth does not move
        return out

    a, b, other = reported(7), reported(7), reported(8)
    assert a == b and a != other
    norths = [p[0] for p in a]
    rms = math.sqrt(sum(n * n for n in norths) / len(norths))
    assert 0.3 < rms < 2.0  # about gps_noise_m
    steps = [abs(y - x) for x, y in itertools.pairwise(norths)]
    assert sum(steps) / len(steps) < 0.1  # correlated (Gauss-Markov, 5 s), not white noise (~1.1 m steps)


def test_guid_options_bit4_drops_position_feedback_in_velocity_control() -> None:
    def drift_after_push(options: int) -> float:
        c = flying()
        c.set_param("GUID_OPTIONS", options)
        for _ in range(10):
            vel(c, 0.0, 0.0)
            run(c, 0.2)
        c.pos[1] += 2.0  # a gust shoves it 2 m east while the target velocity is zero
        for _ in range(25):
            vel(c, 0.0, 0.0)
            run(c, 0.2)
        return c.pos[1]

    assert abs(drift_after_push(0)) < 0.1  # position loop pulls it back to the integrated target
    assert drift_after_push(16) == pytest.approx(2.0, abs=0.1)  # velocity loop only: it stays where pushed


def test_velocity_targets_climb_and_descend_no_faster_than_wpnav_speed_up_and_dn() -> None:
    """Issue 16 row 7: vz = 1e6 accelerated without bound (a master hit the ground at 6.3 m/s)."""
    c = flying()
    fastest_up = 0.0
    for _ in range(20):  # 4 s of 1e6 m/s up
        vel(c, 0.0, 0.0, -1e6)
        for _ in range(10):
            c.step(DT)
            fastest_up = max(fastest_up, -c.vel[2])
    fastest_down = 0.0
    for _ in range(20):  # 4 s of 1e6 m/s down
        vel(c, 0.0, 0.0, 1e6)
        for _ in range(10):
            c.step(DT)
            fastest_down = max(fastest_down, c.vel[2])
    assert fastest_down == pytest.approx(1.5, abs=0.1)  # WPNAV_SPEED_DN 150 cm/s
    assert fastest_up == pytest.approx(2.5, abs=0.1)  # WPNAV_SPEED_UP 250 cm/s


def test_guid_timeout_at_or_below_zero_is_the_minimum_and_angle_max_out_of_range_refuses_arming() -> None:
    """Row 9: GUID_TIMEOUT ≤ 0 made every guided command ignored; ANGLE_MAX -1 was accepted."""
    c = flying()
    c.set_param("GUID_TIMEOUT", -5.0)
    vel(c, 3.0, 0.0)
    run(c, 0.05)  # within ArduPilot's 0.1 s minimum the command is flown
    assert c._guided.vel_ned_m_s[0] == 3.0 and c._mode_targets(DT)[1][0] == 3.0
    c = SimCopter(39.4825, -0.3465, 10.0)
    c.step(DT)
    c.set_param("ANGLE_MAX", -1)
    assert c.set_mode(CopterMode.GUIDED) and not c.arm()
    assert c.prearm_failure() == "Check ANGLE_MAX"
    c.set_param("ANGLE_MAX", 3000)
    assert c.arm()


def test_auto_flies_a_square_as_ac_wpnav_does_s_curve_legs_blended_at_the_corners() -> None:
    """upv_square (100 m square at 20 m, WPNAV_SPEED 10 m/s): the legs are AC_WPNav's S-curves, blended at
    each fast waypoint, so the copter never stops at a corner, brakes into it in about 3 s and cruises just
    below WPNAV_SPEED. ArduCopter SITL V4.7.0-dev flew this mission (2026-12-17) with legs at 9.80–9.85 m/s,
    corners at 2.9–3.4 m/s and 2.5–3 s from 9 m/s to the corner's slowest; the earlier model (a position
    target on each waypoint) slowed at 1.5 m/s² for 5 s into each corner, down to 2.3 m/s."""
    mission = missions.load_mission(missions.find_mission("upv_square"))
    assert isinstance(mission, missions.WaypointMission)
    home = mission.home
    c = SimCopter(home.lat_deg, home.lon_deg, home.alt_m)
    c.step(DT)
    fields = [f.name for f in dataclasses.fields(MissionItem)]
    c.set_mission([MissionItem(**{k: it[k] for k in fields}) for it in mission.mission_items_int()])
    assert c.set_mode(CopterMode.GUIDED) and c.arm() and c.set_mode(CopterMode.AUTO)
    times, speeds, items = [], [], []
    for _ in range(round(150 / DT)):
        c.step(DT)
        times.append(c.time_s)
        speeds.append(math.hypot(c.vel[0], c.vel[1]))
        items.append(c.mission_current)
    t, v, item = np.array(times), np.array(speeds), np.array(items)
    waypoints = [i.seq for i in mission.items if i.command == 16 and i.seq > 0]
    corners = waypoints[:-1]  # each of these is passed on the way to the next waypoint (a fast waypoint)
    assert len(corners) >= 3
    for wp in corners:
        # the corner: from the last time at 9 m/s on the way to this waypoint to the slowest of its turn
        leg = (item == wp) | (item == wp + 1)
        turn = np.nonzero(leg & (np.r_[False, item[1:] != item[:-1]]) & (item == wp + 1))[0]
        assert turn.size == 1, wp
        k = turn[0]
        window = slice(max(k - round(6 / DT), 0), k + round(4 / DT))
        slowest = window.start + int(np.argmin(v[window]))
        assert 2.5 <= v[slowest] <= 4.0, (wp, v[slowest])  # never stops at a fast waypoint
        fast = np.nonzero(v[: slowest + 1] >= 9.0)[0]
        assert fast.size and t[slowest] - t[fast[-1]] <= 3.5, (wp, t[slowest] - t[fast[-1]])
        cruise = v[window.start - round(4 / DT) : window.start] if window.start >= round(4 / DT) else v[:0]
        if cruise.size:
            assert 9.6 <= cruise.max() <= 10.0, (wp, cruise.max())
