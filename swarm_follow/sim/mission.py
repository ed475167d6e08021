"""AUTO mode of the simulated copter (ArduCopter's ``ModeAuto`` over ``AP_Mission``): the stored mission,
its current item, and what each item asks of the position controller."""

from __future__ import annotations

import math

from swarm_follow.sim.mission_items import (
    CMD_DO_CHANGE_SPEED,
    CMD_NAV_LAND,
    CMD_NAV_LOITER_TIME,
    CMD_NAV_RETURN_TO_LAUNCH,
    CMD_NAV_TAKEOFF,
    CMD_NAV_WAYPOINT,
    FRAMES_ABSOLUTE,
    GLOBAL_FRAMES,
    NAV_COMMANDS,
    MissionItem,
)
from swarm_follow.sim.mode_targets import NavigationModes
from swarm_follow.sim.scurve import WaypointLeg, corner_begins
from swarm_follow.sim.state import (
    SEVERITY_INFO,
    SEVERITY_WARNING,
    MissionCurrentChanged,
    MissionItemReached,
    ModeTargets,
    NavSpeeds,
)


class AutoMission(NavigationModes):
    """The mission and AUTO's run step."""

    def set_mission(self, items: list[MissionItem]) -> None:
        """Replace the stored mission (item 0 is home and is not flown)."""
        self.mission = list(items)
        if self.mission_current >= len(self.mission) or self.mission_current < 1:
            self.mission_current = 1 if len(self.mission) > 1 else 0
        self._auto_item_started = False
        self._auto_done = False

    def set_mission_current(self, seq: int) -> bool:
        if not 0 <= seq < max(1, len(self.mission)):
            return False
        self._set_mission_current(max(seq, 1) if len(self.mission) > 1 else 0)
        self._auto_item_started = False
        self._auto_done = False
        return True

    def _set_mission_current(self, seq: int) -> None:
        self.mission_current = seq
        self._emit(MissionCurrentChanged(seq))

    def _mission_starts_with_takeoff(self) -> bool:
        for item in self.mission[1:]:
            if item.command in NAV_COMMANDS:
                return item.command == CMD_NAV_TAKEOFF
        return False

    def mission_item_ned(self, item: MissionItem) -> tuple[float, float, float] | None:
        """Target of a global mission item in this frame; lat=lon=0 → current horizontal position."""
        if item.frame not in GLOBAL_FRAMES:
            return None
        if item.x == 0 and item.y == 0:
            north, east = self.pos[0], self.pos[1]
        else:
            north, east, _ = self.frame.to_ned(item.x * 1e-7, item.y * 1e-7, self.origin_alt_m)
        down = self._alt_to_down(item.frame, item.z)
        if item.z == 0.0 and item.command != CMD_NAV_TAKEOFF:
            down = self.pos[2]
        return north, east, down

    def _alt_to_down(self, frame: int, alt_m: float) -> float:
        if frame in FRAMES_ABSOLUTE:
            return self.origin_alt_m - alt_m
        return self.home_ned_m[2] - alt_m

    def _auto_targets(self, speeds: NavSpeeds, dt_s: float) -> ModeTargets:
        zero = (0.0, 0.0, 0.0)
        hold = (tuple(self.pos), zero, zero, speeds)
        for _ in range(len(self.mission) + 1):  # skip DO and unsupported items within one step
            if self._auto_done or self.mission_current >= len(self.mission) or self.mission_current < 1:
                if not self._auto_done:
                    self._auto_done = True
                    self._text(SEVERITY_INFO, "Mission complete")
                    self._hold_pos = self._stopping_point()
                if self.landed:
                    return hold  # type: ignore[return-value]
                return self._hold_pos, zero, zero, speeds
            item = self.mission[self.mission_current]
            if item.command == CMD_DO_CHANGE_SPEED:
                self.change_speed(item.param2)
                self._advance_mission(reached=False)
                continue
            if item.command not in NAV_COMMANDS:
                self._text(SEVERITY_WARNING, f"Skipping invalid cmd #{item.seq}")
                self._advance_mission(reached=False)
                continue
            return self._auto_nav(item, speeds, dt_s)
        return hold  # type: ignore[return-value]

    def _advance_mission(self, reached: bool) -> None:
        if reached:
            self._emit(MissionItemReached(self.mission_current))
            self._text(SEVERITY_INFO, f"Reached command #{self.mission_current}")
        self._auto_item_started = False
        self._auto_hold_until_s = None
        nxt = self.mission_current + 1
        if nxt >= len(self.mission):
            self._auto_done = True
            self._text(SEVERITY_INFO, "Mission complete")
            self._hold_pos = (
                self._stopping_point() if not self.landed else (self.pos[0], self.pos[1], self.pos[2])
            )
            return
        self._set_mission_current(nxt)

    def _auto_nav(self, item: MissionItem, speeds: NavSpeeds, dt_s: float) -> ModeTargets:
        zero = (0.0, 0.0, 0.0)
        if not self._auto_item_started:
            self._auto_item_started = True
            self._auto_hold_until_s = None
            self._rtl_stage = "climb"
            self._rtl_stage_time_s = self.time_s
            self._rtl_leg = None
            self._rtl_entry_down = self.pos[2]
            self._hold_pos = (self.pos[0], self.pos[1], self.pos[2])
            if item.command == CMD_NAV_TAKEOFF:
                self._text(SEVERITY_INFO, f"Mission: {item.seq} Takeoff")
                if self.landed:
                    self.landed = False
                    self._touchdown_since_s = None
            else:
                self._text(
                    SEVERITY_INFO,
                    f"Mission: {item.seq} {'WP' if item.command == CMD_NAV_WAYPOINT else item.command}",
                )
            target = self.mission_item_ned(item)
            self._auto_target = target if target is not None else (self.pos[0], self.pos[1], self.pos[2])
            carried = self._wp_next_leg
            if carried is None or carried.destination != self._auto_target:
                self._wp_leg = self._wp_next_leg = None  # a new leg from here, not a blended corner
        target = self._auto_target
        cmd = item.command
        if self.landed and cmd != CMD_NAV_TAKEOFF:
            return tuple(self.pos), zero, zero, speeds  # type: ignore[return-value]
        if cmd == CMD_NAV_TAKEOFF:
            down = self.home_ned_m[2] - max(item.z, 1.0)
            tgt = (self._hold_pos[0], self._hold_pos[1], down)
            if abs(self.pos[2] - down) < 0.3:
                self._advance_mission(reached=True)
            return tgt, zero, zero, speeds
        if cmd == CMD_NAV_RETURN_TO_LAUNCH:
            return self._rtl_targets(speeds)
        if cmd == CMD_NAV_LAND:
            dist = math.hypot(self.pos[0] - target[0], self.pos[1] - target[1])
            if dist > 1.0 and self._rtl_stage == "climb":
                return (
                    (target[0], target[1], self.pos[2] if not self._auto_item_started else self._hold_pos[2]),
                    zero,
                    zero,
                    speeds,
                )
            self._rtl_stage = "land"
            return self._land_targets(speeds.h, (target[0], target[1]))
        if cmd == CMD_NAV_WAYPOINT:
            return self._waypoint_targets(item, target, speeds, dt_s)
        # loiter
        radius_m = max(self._p("WPNAV_RADIUS") / 100.0, 0.05)
        dist3 = math.dist(self.pos, target)
        if self._auto_hold_until_s is None and dist3 <= radius_m:
            hold_s = item.param1 if cmd in (CMD_NAV_WAYPOINT, CMD_NAV_LOITER_TIME) else math.inf
            self._auto_hold_until_s = self.time_s + max(hold_s, 0.0)
        if self._auto_hold_until_s is not None and self.time_s >= self._auto_hold_until_s:
            self._advance_mission(reached=True)
        return target, zero, zero, speeds

    def _plan_leg(
        self, origin: tuple[float, float, float], destination: tuple[float, float, float], speeds: NavSpeeds
    ) -> WaypointLeg:
        return WaypointLeg.plan(
            origin,
            destination,
            self._wp_clock_s,
            jerk_m_s3=self._p("WPNAV_JERK"),
            accel_h_m_s2=self._p("WPNAV_ACCEL") / 100.0,
            accel_z_m_s2=self._p("WPNAV_ACCEL_Z") / 100.0,
            speed_h_m_s=speeds.h,
            speed_up_m_s=speeds.up,
            speed_down_m_s=speeds.dn,
        )

    def _advance_track_clock(self, dt_s: float) -> float:
        """Advance the legs' clock by ``dt_s`` times AC_WPNav's track time scale: 0.05 plus the copter's
        speed along its target velocity, less PSC_POSXY_P times the position error along it, over the target
        speed, within [0, 1], filtered with the time constant WPNAV_ACCEL / WPNAV_JERK (cm/s² × 0.01 / m/s³).
        A copter that cannot keep up with the leg (drag, tilt limit) slows the leg down instead of letting
        its target run away and the position loop ask for more than the leg's speed."""
        tvel = self._traj_vel
        target_speed = math.sqrt(tvel[0] ** 2 + tvel[1] ** 2 + tvel[2] ** 2)
        scale = 1.0
        if target_speed > 1e-6:
            unit = (tvel[0] / target_speed, tvel[1] / target_speed, tvel[2] / target_speed)
            error = sum((self._traj_pos[i] - self.pos[i]) * unit[i] for i in range(3))
            along = sum(self.vel[i] * unit[i] for i in range(3))
            scale = 0.05 + (along - self._p("PSC_POSXY_P") * error) / target_speed
            scale = min(max(scale, 0.0), 1.0)
        jerk = self._p("WPNAV_JERK")
        tc_s = 0.01 * self._p("WPNAV_ACCEL") / jerk if jerk > 0 else 1.0
        self._wp_time_scale += (scale - self._wp_time_scale) * min(dt_s / max(tc_s, 1e-3), 1.0)
        self._wp_clock_s += dt_s * self._wp_time_scale
        return self._wp_clock_s

    def _next_waypoint(self) -> tuple[float, float, float] | None:
        """The destination of the next item when it is a waypoint (a fast waypoint's next leg)."""
        nxt = self.mission_current + 1
        if nxt >= len(self.mission) or self.mission[nxt].command != CMD_NAV_WAYPOINT:
            return None
        return self.mission_item_ned(self.mission[nxt])

    def _waypoint_targets(
        self,
        item: MissionItem,
        target: tuple[float, float, float],
        speeds: NavSpeeds,
        dt_s: float,
    ) -> ModeTargets:
        """NAV_WAYPOINT as AC_WPNav flies it: an S-curve leg (WPNAV_JERK, WPNAV_ACCEL, the navigation speed)
        to the waypoint, from the previous waypoint or the stopping point. At a fast waypoint (no hold time,
        the next item a waypoint) the next leg begins while this one decelerates, where the blended turn
        stays within WPNAV_RADIUS and WPNAV_ACCEL_C (:func:`corner_begins`), and this leg is done halfway
        through the turn; otherwise the leg ends at rest on the waypoint, which is held for param1 s.

        The legs run on the track clock (:meth:`_advance_track_clock`), which slows where the copter falls
        behind its target, as AC_WPNav's ``track_dt_scalar`` does, and their targets are the position
        controller's trajectory as they are (``set_pos_vel_accel``), not shaped again."""
        leg = self._wp_leg
        if leg is None or leg.destination != target:
            carried = self._wp_next_leg
            if carried is not None and carried.destination == target:
                leg = carried
            else:
                self._wp_clock_s, self._wp_time_scale = 0.0, 1.0
                leg = self._plan_leg(self._hold_pos, target, speeds)
            self._wp_leg, self._wp_next_leg = leg, None
        now = self._advance_track_clock(dt_s)
        d1, v1, a1 = leg.along(leg.elapsed_s(now))
        pos = [leg.origin[i] + d1[i] for i in range(3)]
        vel, acc = list(v1), list(a1)
        following = self._wp_next_leg
        if following is None and item.param1 <= 0.0 and not leg.finished(now):
            destination = self._next_waypoint()
            if destination is not None:
                candidate = self._plan_leg(target, destination, speeds)
                accel_c = self._p("WPNAV_ACCEL_C") / 100.0
                if corner_begins(
                    leg,
                    candidate,
                    now,
                    radius_m=max(self._p("WPNAV_RADIUS") / 100.0, 0.05),
                    accel_corner_m_s2=accel_c if accel_c > 0 else 2.0 * self._p("WPNAV_ACCEL") / 100.0,
                    accel_z_m_s2=self._p("WPNAV_ACCEL_Z") / 100.0,
                ):
                    following = self._wp_next_leg = candidate
        if following is not None:
            d2, v2, a2 = following.along(following.elapsed_s(now))
            for i in range(3):
                pos[i] += d2[i]
                vel[i] += v2[i]
                acc[i] += a2[i]
            if following.elapsed_s(now) >= leg.remaining_s(now):  # halfway through the turn
                self._advance_mission(reached=True)
        elif leg.finished(now):
            if self._auto_hold_until_s is None:
                self._auto_hold_until_s = self.time_s + max(item.param1, 0.0)
            if self.time_s >= self._auto_hold_until_s:
                self._wp_leg = None
                self._advance_mission(reached=True)
        self._set_trajectory(pos, vel, acc)
        return tuple(pos), tuple(vel), tuple(acc), speeds  # type: ignore[return-value]
