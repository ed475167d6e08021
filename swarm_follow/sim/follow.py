"""ArduPilot's AP_Follow (the lead estimator behind Copter's FOLLOW mode, mode 23), as a pure model.

Modelled on ArduCopter V4.7.0-dev (commit 90700977): ``libraries/AP_Follow/AP_Follow.cpp`` and
``ArduCopter/mode_follow.cpp``; what it models and what not: ``docs/design/simulator.md``, "FOLLOW".
"""

from __future__ import annotations

import math
from collections.abc import Callable, MutableMapping
from dataclasses import dataclass

from swarm_follow.core.shaping import sqrt_controller, sqrt_controller_2d

TIMEOUT_MS = 3000
"""AP_FOLLOW_TIMEOUT_MS: a lead sample older than this invalidates the estimate (FOLLOW holds)."""
SYSID_TIMEOUT_MS = 10000
"""AP_FOLLOW_SYSID_TIMEOUT_MS: an automatically adopted FOLL_SYSID is forgotten after this silence."""
OFFSET_TYPE_NED = 0
OFFSET_TYPE_RELATIVE = 1
ALT_TYPE_RELATIVE = 1
YAW_NONE = 0
YAW_FACE_LEAD = 1
YAW_SAME_AS_LEAD = 2
YAW_DIR_OF_FLIGHT = 3

Vec3 = tuple[float, float, float]
LeadToNed = Callable[[float, float, float, bool], Vec3 | None]
"""``(lat_deg, lon_deg, alt_m, relative) -> NED about the EKF origin`` (None: no origin yet)."""


class JitterCorrection:
    """ArduPilot's ``JitterCorrection`` (``AP_RTC``): an offboard timestamp mapped into the local clock.

    ``link_offset`` = the smallest (local − offboard) seen (a message cannot come from the future), clamped
    so no message is older than ``max_lag_ms``; every ``convergence_loops`` samples it is reset to that
    window's minimum (to follow clock drift). Microseconds internally, as the original."""

    def __init__(self, max_lag_ms: int = 500, convergence_loops: int = 100) -> None:
        self.max_lag_ms = max_lag_ms
        self.convergence_loops = convergence_loops
        self.link_offset_us = 0
        self.initialised = False
        self.min_sample_us = 0
        self.min_sample_counter = 0

    def correct_us(self, offboard_us: int, local_us: int) -> int:
        diff_us = local_us - offboard_us
        if not self.initialised or diff_us < self.link_offset_us:
            self.link_offset_us = diff_us
            self.initialised = True
        estimate_us = offboard_us + self.link_offset_us
        if estimate_us + self.max_lag_ms * 1000 < local_us:
            estimate_us = local_us - self.max_lag_ms * 1000
            self.link_offset_us = estimate_us - offboard_us
        if self.min_sample_counter == 0:
            self.min_sample_us = diff_us
        self.min_sample_counter += 1
        if diff_us < self.min_sample_us:
            self.min_sample_us = diff_us
        if self.min_sample_counter == self.convergence_loops:
            self.link_offset_us = self.min_sample_us
            self.min_sample_counter = 0
        return estimate_us

    def correct_ms(self, offboard_ms: int, local_ms: int) -> int:
        """``correct_offboard_timestamp_msec``."""
        return self.correct_us(offboard_ms * 1000, local_ms * 1000) // 1000


@dataclass(frozen=True)
class LeadPosition:
    """The fields of a GLOBAL_POSITION_INT AP_Follow reads (MAVLink units)."""

    time_boot_ms: int
    lat_e7: int
    lon_e7: int
    alt_mm: int
    relative_alt_mm: int
    vx_cm_s: int
    vy_cm_s: int
    vz_cm_s: int
    hdg_cdeg: int


@dataclass(frozen=True)
class FollowTarget:
    """The estimate with the offset applied (``get_ofs_pos_vel_accel_NED_m``) plus what yaw needs."""

    pos_ned_m: Vec3
    vel_ned_m_s: Vec3
    acc_ned_m_s2: Vec3
    lead_pos_ned_m: Vec3
    heading_rad: float
    heading_rate_rad_s: float


def rotate_ne(north: float, east: float, angle_rad: float) -> tuple[float, float]:
    """``Vector2f::rotate``: (x, y) = (north, east) turned by ``angle_rad`` (positive = clockwise on a
    compass), so a body (forward, right) vector turned by the heading gives (north, east)."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return north * c - east * s, north * s + east * c


def calc_max_velocity_change(accel_max: float, jerk_max: float, timeout_s: float) -> float:
    """The largest velocity change in ``timeout_s`` under jerk/acceleration limits (``AP_Follow``)."""
    if accel_max <= 0.0 or jerk_max <= 0.0:
        return 0.0
    t_jerk = accel_max / jerk_max
    if timeout_s >= 2.0 * t_jerk:
        return 2.0 * (0.5 * accel_max * t_jerk) + accel_max * (timeout_s - 2.0 * t_jerk)
    return 0.5 * jerk_max * (timeout_s * 0.5) ** 2


# ------------------------------------------------------- AP_Math/control.cpp (the parts AP_Follow uses)
_CORNER_ACCELERATION_RATIO = 1.0 / math.sqrt(2.0)


def _sqrt_controller_2d(err: tuple[float, float], p: float, lim: float, dt_s: float) -> tuple[float, float]:
    return sqrt_controller_2d(err[0], err[1], p, lim, dt_s)


def _limit_length(v: tuple[float, float], limit: float) -> tuple[float, float]:
    length = math.hypot(v[0], v[1])
    if limit > 0.0 and length > limit:
        return v[0] * limit / length, v[1] * limit / length
    return v


def shape_vel_accel(
    vel_input: float,
    accel_input: float,
    vel: float,
    accel: float,
    accel_min: float,
    accel_max: float,
    jerk_max: float,
    dt_s: float,
) -> float:
    """``shape_vel_accel`` (no total limit): the new jerk-limited acceleration towards ``vel_input``."""
    vel_error = vel_input - vel
    kpa = jerk_max / accel_max if vel_error > 0.0 else jerk_max / -accel_min
    target = max(accel_min, min(accel_max, sqrt_controller(vel_error, kpa, jerk_max, dt_s))) + accel_input
    return accel + max(-jerk_max * dt_s, min(jerk_max * dt_s, target - accel))


def shape_pos_vel_accel_xy(
    pos_input: tuple[float, float],
    vel_input: tuple[float, float],
    accel_input: tuple[float, float],
    pos: tuple[float, float],
    vel: tuple[float, float],
    accel: tuple[float, float],
    vel_max: float,
    accel_max: float,
    jerk_max: float,
    dt_s: float,
) -> tuple[float, float]:
    """``shape_pos_vel_accel_xy`` then ``shape_vel_accel_xy`` (no total limits): the new acceleration."""
    corr = _sqrt_controller_2d(
        (pos_input[0] - pos[0], pos_input[1] - pos[1]), 0.5 * jerk_max / accel_max, 0.5 * accel_max, dt_s
    )
    if vel_max > 0.0:
        corr = _limit_length(corr, vel_max)
    vin = (corr[0] + vel_input[0], corr[1] + vel_input[1])
    at = _sqrt_controller_2d((vin[0] - vel[0], vin[1] - vel[1]), jerk_max / accel_max, jerk_max, dt_s)
    vin_len = math.hypot(vin[0], vin[1])
    if vin_len == 0.0:
        at = _limit_length(at, accel_max)
    else:
        u = (vin[0] / vin_len, vin[1] / vin_len)
        a_dir = u[0] * at[0] + u[1] * at[1]
        cross = (at[0] - u[0] * a_dir, at[1] - u[1] * a_dir)
        if a_dir * a_dir <= cross[0] ** 2 + cross[1] ** 2:
            at = _limit_length(at, accel_max)
        else:
            cross = _limit_length(cross, _CORNER_ACCELERATION_RATIO * accel_max)
            a_max_dir = math.sqrt(max(0.0, accel_max**2 - cross[0] ** 2 - cross[1] ** 2))
            a_dir = max(-a_max_dir, min(a_max_dir, a_dir))
            at = (cross[0] + u[0] * a_dir, cross[1] + u[1] * a_dir)
    at = (at[0] + accel_input[0], at[1] + accel_input[1])
    delta = _limit_length((at[0] - accel[0], at[1] - accel[1]), jerk_max * dt_s)
    return accel[0] + delta[0], accel[1] + delta[1]


def shape_angle_vel_accel(
    angle_input: float,
    angle_vel_input: float,
    angle: float,
    angle_vel: float,
    angle_accel: float,
    accel_max: float,
    jerk_max: float,
    dt_s: float,
) -> float:
    """``shape_angle_vel_accel`` (no rate limit): the new angular acceleration towards ``angle_input``."""
    stopping_time_s = abs(angle_vel / accel_max)
    error = wrap_pi(angle_input - angle - angle_vel * stopping_time_s) + angle_vel * stopping_time_s
    vel_target = sqrt_controller(error, 0.5 * jerk_max / accel_max, 0.5 * accel_max, dt_s) + angle_vel_input
    return shape_vel_accel(vel_target, 0.0, angle_vel, angle_accel, -accel_max, accel_max, jerk_max, dt_s)


def wrap_pi(angle_rad: float) -> float:
    """AP_Math's ``wrap_PI``: an angle wrapped to (−π, π], ArduPilot's convention, which the simulated
    copter's own angles (and so its ATTITUDE.yaw) follow as ArduCopter's do. The project's own code wraps
    with :func:`swarm_follow.core.geo.wrap_pi`, to [−π, π); the two differ only at exactly ±π."""
    a = math.fmod(angle_rad + math.pi, 2.0 * math.pi)
    if a <= 0.0:
        a += 2.0 * math.pi
    return a - math.pi


class LeadFollower:
    """AP_Follow's state for one vehicle (``docs/design/simulator.md``, "FOLLOW"). ``params`` is the vehicle's parameter
    table (read live; FOLL_SYSID and FOLL_OFS_* are written back where AP_Follow sets them)."""

    def __init__(self, params: MutableMapping[str, float]) -> None:
        self.params = params
        self.jitter = JitterCorrection(500)
        self.last_location_update_ms = 0
        self.target_pos_ned_m: Vec3 = (0.0, 0.0, 0.0)
        self.target_vel_ned_m_s: Vec3 = (0.0, 0.0, 0.0)
        self.target_heading_deg = 0.0
        self.target_heading_rate_deg_s = 0.0
        self.estimate_valid = False
        self.estimate_pos_ned_m: Vec3 = (0.0, 0.0, 0.0)
        self.estimate_vel_ned_m_s: Vec3 = (0.0, 0.0, 0.0)
        self.estimate_heading_rad = 0.0
        self.estimate_heading_rate_rad_s = 0.0
        self.estimate_acc_ned_m_s2: Vec3 = (0.0, 0.0, 0.0)
        self.estimate_heading_acc_rad_s2 = 0.0
        self.last_estimation_update_ms = 0
        self.ofs_acc_ned_m_s2: Vec3 = (0.0, 0.0, 0.0)
        self.ofs_pos_ned_m: Vec3 = (0.0, 0.0, 0.0)
        self.ofs_vel_ned_m_s: Vec3 = (0.0, 0.0, 0.0)
        self.automatic_sysid = False
        self.sysid_used = 0
        self.offsets_were_zero = False
        self.accepted = 0
        self.rejected = 0

    # ------------------------------------------------------------------ parameters

    @property
    def enabled(self) -> bool:
        return int(self.params["FOLL_ENABLE"]) != 0

    @property
    def sysid(self) -> int:
        return int(self.params["FOLL_SYSID"])

    @property
    def offset_m(self) -> Vec3:
        p = self.params
        return p["FOLL_OFS_X"], p["FOLL_OFS_Y"], p["FOLL_OFS_Z"]

    @property
    def shaping(self) -> bool:
        """``valid_kinematic_params``: the estimate is shaped (all six FOLL_ACCEL/JERK limits > 0)."""
        p = self.params
        names = (
            "FOLL_ACCEL_NE",
            "FOLL_JERK_NE",
            "FOLL_ACCEL_D",
            "FOLL_JERK_D",
            "FOLL_ACCEL_H",
            "FOLL_JERK_H",
        )
        return all(p[n] > 0.0 for n in names)

    def have_target(self, now_ms: int) -> bool:
        """Enabled and a lead sample no older than 3 s."""
        if not self.enabled:
            return False
        return self.last_location_update_ms != 0 and now_ms - self.last_location_update_ms <= TIMEOUT_MS

    # ------------------------------------------------------------------ message intake

    def handle_message(
        self, sender_sysid: int, own_sysid: int, now_ms: int, lead: LeadPosition | None, to_ned: LeadToNed
    ) -> bool:
        """``AP_Follow::handle_msg`` for one received message (``lead`` = its GLOBAL_POSITION_INT fields,
        None for any other message type). Returns True when the sample was taken."""
        if self.last_location_update_ms == 0 or now_ms - self.last_location_update_ms > SYSID_TIMEOUT_MS:
            if self.automatic_sysid:
                self.params["FOLL_SYSID"] = 0.0
                self.sysid_used = 0
            self.estimate_valid = False
        if lead is None:
            return False
        if not self.enabled or sender_sysid == own_sysid or (self.sysid != 0 and sender_sysid != self.sysid):
            self.rejected += 1
            return False
        if not self._take_global_position_int(sender_sysid, now_ms, lead, to_ned):
            self.rejected += 1
            return False
        self.accepted += 1
        if self._estimate_error_too_large():
            self.estimate_valid = False
        return True

    def _take_global_position_int(
        self, sender_sysid: int, now_ms: int, lead: LeadPosition, to_ned: LeadToNed
    ) -> bool:
        if lead.lat_e7 == 0 and lead.lon_e7 == 0:
            return False
        relative = int(self.params["FOLL_ALT_TYPE"]) == ALT_TYPE_RELATIVE
        # Location keeps centimetres: relative_alt / 10, alt / 10 (integer division toward zero)
        alt_cm = int((lead.relative_alt_mm if relative else lead.alt_mm) / 10)
        pos = to_ned(lead.lat_e7 * 1e-7, lead.lon_e7 * 1e-7, alt_cm / 100.0, relative)
        if pos is None or not all(math.isfinite(v) for v in pos):
            return False
        self.target_pos_ned_m = pos
        self.target_vel_ned_m_s = (lead.vx_cm_s * 0.01, lead.vy_cm_s * 0.01, lead.vz_cm_s * 0.01)
        if 0 <= lead.hdg_cdeg <= 36000:
            self.target_heading_deg = lead.hdg_cdeg * 0.01
        elif int(self.params["FOLL_OFS_TYPE"]) == OFFSET_TYPE_RELATIVE:
            return False
        else:
            self.target_heading_rate_deg_s = 0.0
        self.last_location_update_ms = self.jitter.correct_ms(lead.time_boot_ms, now_ms)
        if self.sysid == 0:
            self.params["FOLL_SYSID"] = float(sender_sysid)
            self.sysid_used = 0
            self.estimate_valid = False
            self.automatic_sysid = True
        return True

    def _estimate_error_too_large(self) -> bool:
        p = self.params
        timeout_s = TIMEOUT_MS * 0.001
        pos_h = p["FOLL_ACCEL_NE"] * (timeout_s * 0.5) ** 2
        pos_v = p["FOLL_ACCEL_D"] * (timeout_s * 0.5) ** 2
        vel_h = calc_max_velocity_change(p["FOLL_ACCEL_NE"], p["FOLL_JERK_NE"], timeout_s)
        vel_v = calc_max_velocity_change(p["FOLL_ACCEL_D"], p["FOLL_JERK_D"], timeout_s)
        e, t = self.estimate_pos_ned_m, self.target_pos_ned_m
        ev, tv = self.estimate_vel_ned_m_s, self.target_vel_ned_m_s
        return (
            math.hypot(e[0] - t[0], e[1] - t[1]) > pos_h
            or math.hypot(ev[0] - tv[0], ev[1] - tv[1]) > vel_h
            or abs(e[2] - t[2]) > pos_v
            or abs(ev[2] - tv[2]) > vel_v
        )

    # ------------------------------------------------------------------ estimate

    def update_estimates(self, now_ms: int, own_pos_ned_m: Vec3 | None) -> None:
        """``AP_Follow::update_estimates`` (``docs/design/simulator.md``, "FOLLOW"), once per step."""
        if not self.have_target(now_ms):
            self.estimate_valid = False
            return
        if self.sysid != self.sysid_used:
            self.sysid_used = self.sysid
            self.estimate_valid = False
        p = self.params
        dt_s = (now_ms - self.last_location_update_ms) * 0.001
        tp, tv = self.target_pos_ned_m, self.target_vel_ned_m_s
        reckoned = (tp[0] + tv[0] * dt_s, tp[1] + tv[1] * dt_s, tp[2] + tv[2] * dt_s)  # + ½·a·dt², a = 0
        heading_rate_rad_s = math.radians(self.target_heading_rate_deg_s)
        reckoned_heading_rad = math.radians(self.target_heading_deg) + heading_rate_rad_s * dt_s
        e_dt_s = (now_ms - self.last_estimation_update_ms) * 0.001
        shaping = self.shaping
        if self.estimate_valid and shaping:
            self._shape_estimate(reckoned, reckoned_heading_rad, heading_rate_rad_s, e_dt_s)
        else:
            self.estimate_pos_ned_m = reckoned
            self.estimate_vel_ned_m_s = tv
            self.estimate_acc_ned_m_s2 = (0.0, 0.0, 0.0)
            self.estimate_heading_rad = reckoned_heading_rad
            self.estimate_heading_rate_rad_s = heading_rate_rad_s  # (the heading acceleration is kept)
            self.estimate_valid = True
        ox, oy, oz = self.offset_m
        ep, ev, ea = self.estimate_pos_ned_m, self.estimate_vel_ned_m_s, self.estimate_acc_ned_m_s2
        ofs_vel, ofs_acc = ev, ea
        if not (ox == 0.0 and oy == 0.0 and oz == 0.0) and int(p["FOLL_OFS_TYPE"]) != OFFSET_TYPE_NED:
            ox, oy = rotate_ne(ox, oy, self.estimate_heading_rad)
            if shaping:
                # this build: (ofs × ẑ)·|ofs|·ψ̇ = (e, −n)·|ofs|·ψ̇; the rigid-body term is ψ̇·(−e, n)
                scale = math.sqrt(ox * ox + oy * oy + oz * oz)
                rate, accel = self.estimate_heading_rate_rad_s, self.estimate_heading_acc_rad_s2
                ofs_vel = (ev[0] + oy * scale * rate, ev[1] - ox * scale * rate, ev[2])
                ofs_acc = (ea[0] + oy * scale * accel, ea[1] - ox * scale * accel, ea[2])
        self.ofs_pos_ned_m = (ep[0] + ox, ep[1] + oy, ep[2] + oz)
        self.ofs_vel_ned_m_s = ofs_vel
        self.ofs_acc_ned_m_s2 = ofs_acc
        self.last_estimation_update_ms = now_ms
        if own_pos_ned_m is None:
            self.estimate_valid = False
            return
        dist_max_m = p["FOLL_DIST_MAX"]
        if dist_max_m > 0.0 and math.dist(tp, own_pos_ned_m) > dist_max_m:
            self.estimate_valid = False

    def _shape_estimate(
        self, reckoned: Vec3, reckoned_heading_rad: float, heading_rate_rad_s: float, e_dt_s: float
    ) -> None:
        """The shaped branch: integrate the estimate over ``e_dt_s``, then shape it (horizontal only; the
        vertical estimate is only integrated, as in this build) towards the dead-reckoned sample."""
        p = self.params
        (pn, pe, pd), (vn, ve, vd), (an, ae, ad) = (
            self.estimate_pos_ned_m,
            self.estimate_vel_ned_m_s,
            self.estimate_acc_ned_m_s2,
        )
        half_dt2 = 0.5 * e_dt_s * e_dt_s
        pn, pe, pd = (
            pn + vn * e_dt_s + an * half_dt2,
            pe + ve * e_dt_s + ae * half_dt2,
            pd + vd * e_dt_s + ad * half_dt2,
        )
        vn, ve, vd = vn + an * e_dt_s, ve + ae * e_dt_s, vd + ad * e_dt_s
        tv = self.target_vel_ned_m_s
        an, ae = shape_pos_vel_accel_xy(
            (reckoned[0], reckoned[1]),
            (tv[0], tv[1]),
            (0.0, 0.0),
            (pn, pe),
            (vn, ve),
            (an, ae),
            0.0,
            p["FOLL_ACCEL_NE"],
            p["FOLL_JERK_NE"],
            e_dt_s,
        )
        self.estimate_pos_ned_m = (pn, pe, pd)
        self.estimate_vel_ned_m_s = (vn, ve, vd)
        self.estimate_acc_ned_m_s2 = (an, ae, ad)
        heading, rate = self.estimate_heading_rad, self.estimate_heading_rate_rad_s
        accel = shape_angle_vel_accel(
            reckoned_heading_rad,
            heading_rate_rad_s,
            heading,
            rate,
            self.estimate_heading_acc_rad_s2,
            math.radians(p["FOLL_ACCEL_H"]),
            math.radians(p["FOLL_JERK_H"]),
            e_dt_s,
        )
        heading += rate * e_dt_s + accel * half_dt2
        self.estimate_heading_rad = wrap_pi(heading)
        self.estimate_heading_rate_rad_s = rate + accel * e_dt_s
        self.estimate_heading_acc_rad_s2 = accel

    def offset_target(self) -> FollowTarget | None:
        """The offset point's position/velocity/acceleration and the lead's heading, or None (hold)."""
        if not self.estimate_valid:
            return None
        return FollowTarget(
            self.ofs_pos_ned_m,
            self.ofs_vel_ned_m_s,
            self.ofs_acc_ned_m_s2,
            self.estimate_pos_ned_m,
            self.estimate_heading_rad,
            self.estimate_heading_rate_rad_s,
        )

    # ------------------------------------------------------------------ offsets

    def init_offsets_if_required(self, own_pos_ned_m: Vec3 | None) -> str | None:
        """All-zero offsets → where the vehicle is relative to the lead. Returns the STATUSTEXT, if any."""
        if self.offset_m != (0.0, 0.0, 0.0):
            return None
        self.offsets_were_zero = True
        if not self.estimate_valid or own_pos_ned_m is None:
            return None
        tp = self.target_pos_ned_m
        dn, de, dd = (own_pos_ned_m[0] - tp[0], own_pos_ned_m[1] - tp[1], own_pos_ned_m[2] - tp[2])
        if int(self.params["FOLL_OFS_TYPE"]) == OFFSET_TYPE_RELATIVE:
            dn, de = rotate_ne(dn, de, -self.estimate_heading_rad)
            text = "Relative follow offset loaded"
        else:
            self.params["FOLL_OFS_TYPE"] = float(OFFSET_TYPE_NED)
            text = "N-E-D follow offset loaded"
        self.params["FOLL_OFS_X"], self.params["FOLL_OFS_Y"], self.params["FOLL_OFS_Z"] = dn, de, dd
        return text

    def clear_offsets_if_required(self) -> None:
        """Offsets that were initialised automatically go back to zero (leaving FOLLOW)."""
        if self.offsets_were_zero:
            self.params["FOLL_OFS_X"] = self.params["FOLL_OFS_Y"] = self.params["FOLL_OFS_Z"] = 0.0
            self.offsets_were_zero = False


def follow_yaw_rad(
    behaviour: int, target: FollowTarget, pos_target_ned_m: Vec3, current_yaw_rad: float
) -> tuple[float, float]:
    """``ModeFollow::run``'s heading (rad) and heading rate (rad/s) for FOLL_YAW_BEHAVE ``behaviour``.

    ``pos_target_ned_m`` is the position controller's target; ``current_yaw_rad`` the attitude target's yaw
    (kept for behaviour 0, and by 1/3 when their condition fails)."""
    if behaviour == YAW_FACE_LEAD:
        lead = target.lead_pos_ned_m
        if lead[0] ** 2 + lead[1] ** 2 > 1.0:
            # this build: metres minus centimetres (get_pos_target_NEU_cm), reproduced as is
            dn = lead[0] - pos_target_ned_m[0] * 100.0
            de = lead[1] - pos_target_ned_m[1] * 100.0
            return math.atan2(de, dn), 0.0
        return current_yaw_rad, 0.0
    if behaviour == YAW_SAME_AS_LEAD:
        return target.heading_rad, target.heading_rate_rad_s
    if behaviour == YAW_DIR_OF_FLIGHT:
        vn, ve = target.vel_ned_m_s[0], target.vel_ned_m_s[1]
        if vn * vn + ve * ve > 1.0:
            return math.atan2(ve, vn), 0.0
        return current_yaw_rad, 0.0
    return current_yaw_rad, 0.0


__all__ = [
    "TIMEOUT_MS",
    "FollowTarget",
    "JitterCorrection",
    "LeadFollower",
    "LeadPosition",
    "calc_max_velocity_change",
    "follow_yaw_rad",
    "rotate_ne",
]
