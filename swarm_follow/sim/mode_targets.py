"""What LAND, RTL and FOLLOW ask of the simulated copter's position controller (ArduCopter's
``ModeLand``, ``ModeRTL`` with AC_WPNav's S-curve home, ``ModeFollow`` over AP_Follow)."""

from __future__ import annotations

import math

from swarm_follow.core.shaping import sqrt_controller
from swarm_follow.sim import follow as ap_follow
from swarm_follow.sim.follow import wrap_pi
from swarm_follow.sim.guided import GuidedMode
from swarm_follow.sim.scurve import StraightSCurve
from swarm_follow.sim.state import SEVERITY_INFO, AutoYaw, ModeTargets, NavSpeeds


class NavigationModes(GuidedMode):
    """The position-controller inputs of the navigating modes other than GUIDED and AUTO."""

    def _follow_targets(
        self,
    ) -> ModeTargets:
        """``ModeFollow::run`` (see :mod:`swarm_follow.sim.follow`): the offset point's position and velocity
        into the shaper at WPNAV speeds, yaw per FOLL_YAW_BEHAVE; no valid estimate → velocity 0, yaw held."""
        params = self.params
        own = self.reported_ned()
        text = self.follow.init_offsets_if_required(own)
        if text is not None:
            self._text(SEVERITY_INFO, text)
        speeds = NavSpeeds(  # horizontal: wp_nav->get_default_speed_NE_cms(), not DO_CHANGE_SPEED
            params["WPNAV_SPEED"] / 100.0, params["WPNAV_SPEED_UP"] / 100.0, params["WPNAV_SPEED_DN"] / 100.0
        )
        target = self.follow.offset_target()
        if target is None:
            self._yaw = AutoYaw(mode="hold", target_rad=self._yaw_cmd_rad)
            return None, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), speeds._replace(h=math.inf)
        yaw_rad, _yaw_rate = ap_follow.follow_yaw_rad(
            int(params["FOLL_YAW_BEHAVE"]),
            target,
            (self._traj_pos[0], self._traj_pos[1], self._traj_pos[2]),
            self._yaw_cmd_rad,
        )
        self._yaw = AutoYaw(mode="fixed", target_rad=wrap_pi(yaw_rad))
        return target.pos_ned_m, target.vel_ned_m_s, target.acc_ned_m_s2, speeds

    def handle_lead_message(self, sender_sysid: int, lead: ap_follow.LeadPosition | None) -> bool:
        """AP_Follow's look at a received MAVLink message (``lead``: its GLOBAL_POSITION_INT fields, None
        for another type), from any system; True when taken as the lead's position."""
        return self.follow.handle_message(
            sender_sysid, self.sysid, self.time_boot_ms, lead, self._lead_to_ned
        )

    def _lead_to_ned(
        self, lat_deg: float, lon_deg: float, alt_m: float, relative: bool
    ) -> tuple[float, float, float] | None:
        if not self.ready:  # no EKF origin yet: Location::get_vector_from_origin_NEU fails
            return None
        if not (abs(lat_deg) <= 90.0 and abs(lon_deg) <= 180.0):
            return None  # ArduPilot would compute a meaningless far point (then DIST_MAX); refused here
        north, east, _ = self.frame.to_ned(lat_deg, lon_deg, self.origin_alt_m)
        down = self.home_ned_m[2] - alt_m if relative else self.origin_alt_m - alt_m
        return north, east, down

    def _land_descent_rate_m_s(self) -> float:
        """``Mode::land_run_vertical_control``: a sqrt_controller towards LAND_ALT_LOW (gain PSC_POSZ_P,
        WPNAV_ACCEL_Z), between LAND_SPEED and LAND_SPEED_HIGH (0: WPNAV_SPEED_DN), so the descent slows
        smoothly into the last LAND_ALT_LOW instead of stepping down there."""
        low_m = max(self._p("LAND_ALT_LOW"), 100.0) / 100.0
        high = self._p("LAND_SPEED_HIGH")
        fast_m_s = (high if high > 0 else self._p("WPNAV_SPEED_DN")) / 100.0
        slow_m_s = abs(self._p("LAND_SPEED")) / 100.0
        rate = sqrt_controller(
            self.altitude_rel_m - low_m,
            self._p("PSC_POSZ_P"),
            max(self._p("WPNAV_ACCEL_Z") / 100.0, 0.1),
            0.0,
        )
        return max(slow_m_s, min(max(fast_m_s, slow_m_s), rate))

    def _land_targets(self, speed_h: float, north_east: tuple[float, float] | None = None) -> ModeTargets:
        n, e = north_east if north_east is not None else (self._hold_pos[0], self._hold_pos[1])
        rate = self._land_descent_rate_m_s()
        # horizontal position hold; vertical velocity input (position input far below the vehicle)
        return (n, e, self.pos[2] + 1000.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), NavSpeeds(speed_h, 1.0, rate)

    def _rtl_targets(self, speeds: NavSpeeds) -> ModeTargets:
        zero = (0.0, 0.0, 0.0)
        rtl_speed = self._p("RTL_SPEED") / 100.0
        speed = rtl_speed if rtl_speed > 0 else speeds.h
        rtl_speeds = speeds._replace(h=speed)
        return_down = min(self.home_ned_m[2] - self._p("RTL_ALT") / 100.0, self._rtl_entry_down)
        hn, he, _ = self.home_ned_m
        if self._rtl_stage == "climb":
            target = (self._hold_pos[0], self._hold_pos[1], return_down)
            if self.pos[2] <= return_down + 0.3:
                self._rtl_stage = "return"
                self._reset_trajectory()
            return target, zero, zero, rtl_speeds
        if self._rtl_stage == "return":
            target, vel, acc = self._rtl_return_leg(hn, he, return_down, speed)
            if (
                math.hypot(self.pos[0] - hn, self.pos[1] - he) < 0.5
                and math.hypot(self.vel[0], self.vel[1]) < 0.3
            ):
                self._rtl_stage = "loiter"
                self._rtl_stage_time_s = self.time_s
            return target, vel, acc, rtl_speeds
        if self._rtl_stage == "loiter":
            if self.time_s - self._rtl_stage_time_s >= self._p("RTL_LOIT_TIME") / 1000.0:
                self._rtl_stage = "land"
            return (hn, he, return_down), zero, zero, rtl_speeds
        return self._land_targets(speed, (hn, he))

    def _rtl_return_leg(
        self, home_n: float, home_e: float, down: float, speed_m_s: float
    ) -> tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]:
        """RTL's way home as AC_WPNav flies it: one S-curve leg (WPNAV_JERK, WPNAV_ACCEL, the RTL speed)
        from where the return began, as position + velocity + acceleration targets (planned once)."""
        if self._rtl_leg is None:  # from the stopping point at RTL's start, as ModeRTL builds its path
            origin = (self._hold_pos[0], self._hold_pos[1])
            curve = StraightSCurve(
                math.hypot(home_n - origin[0], home_e - origin[1]),
                max(self._p("WPNAV_JERK"), 0.1),
                max(self._p("WPNAV_ACCEL") / 100.0, 0.1),
                max(speed_m_s, 0.1),
            )
            self._rtl_leg = (origin, self.time_s, curve)
        (origin_n, origin_e), start_s, curve = self._rtl_leg
        length_m = curve.length_m
        un, ue = ((home_n - origin_n) / length_m, (home_e - origin_e) / length_m) if length_m > 0 else (0, 0)
        dist_m, vel_m_s, acc_m_s2 = curve.at(self.time_s - start_s)
        return (
            (origin_n + un * dist_m, origin_e + ue * dist_m, down),
            (un * vel_m_s, ue * vel_m_s, 0.0),
            (un * acc_m_s2, ue * acc_m_s2, 0.0),
        )
