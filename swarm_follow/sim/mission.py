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
from swarm_follow.sim.state import (
    SEVERITY_INFO,
    SEVERITY_WARNING,
    MissionCurrentChanged,
    MissionItemReached,
    ModeTargets,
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

    def _auto_targets(self, speed_h: float, speed_up: float, speed_dn: float) -> ModeTargets:
        zero = (0.0, 0.0, 0.0)
        hold = (tuple(self.pos), zero, zero, speed_h, speed_up, speed_dn)
        for _ in range(len(self.mission) + 1):  # skip DO and unsupported items within one step
            if self._auto_done or self.mission_current >= len(self.mission) or self.mission_current < 1:
                if not self._auto_done:
                    self._auto_done = True
                    self._text(SEVERITY_INFO, "Mission complete")
                    self._hold_pos = self._stopping_point()
                if self.landed:
                    return hold  # type: ignore[return-value]
                return self._hold_pos, zero, zero, speed_h, speed_up, speed_dn
            item = self.mission[self.mission_current]
            if item.command == CMD_DO_CHANGE_SPEED:
                self.change_speed(item.param2)
                self._advance_mission(reached=False)
                continue
            if item.command not in NAV_COMMANDS:
                self._text(SEVERITY_WARNING, f"Skipping invalid cmd #{item.seq}")
                self._advance_mission(reached=False)
                continue
            return self._auto_nav(item, speed_h, speed_up, speed_dn)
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

    def _auto_nav(self, item: MissionItem, speed_h: float, speed_up: float, speed_dn: float) -> ModeTargets:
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
        target = self._auto_target
        cmd = item.command
        if self.landed and cmd != CMD_NAV_TAKEOFF:
            return tuple(self.pos), zero, zero, speed_h, speed_up, speed_dn  # type: ignore[return-value]
        if cmd == CMD_NAV_TAKEOFF:
            down = self.home_ned_m[2] - max(item.z, 1.0)
            tgt = (self._hold_pos[0], self._hold_pos[1], down)
            if abs(self.pos[2] - down) < 0.3:
                self._advance_mission(reached=True)
            return tgt, zero, zero, speed_h, speed_up, speed_dn
        if cmd == CMD_NAV_RETURN_TO_LAUNCH:
            result = self._rtl_targets(speed_h, speed_up, speed_dn)
            return result
        if cmd == CMD_NAV_LAND:
            dist = math.hypot(self.pos[0] - target[0], self.pos[1] - target[1])
            if dist > 1.0 and self._rtl_stage == "climb":
                return (
                    (target[0], target[1], self.pos[2] if not self._auto_item_started else self._hold_pos[2]),
                    zero,
                    zero,
                    speed_h,
                    speed_up,
                    speed_dn,
                )
            self._rtl_stage = "land"
            return self._land_targets(speed_h, (target[0], target[1]))
        # waypoint / loiter
        radius_m = max(self._p("WPNAV_RADIUS") / 100.0, 0.05)
        dist3 = math.dist(self.pos, target)
        if self._auto_hold_until_s is None and dist3 <= radius_m:
            hold_s = item.param1 if cmd in (CMD_NAV_WAYPOINT, CMD_NAV_LOITER_TIME) else math.inf
            self._auto_hold_until_s = self.time_s + max(hold_s, 0.0)
        if self._auto_hold_until_s is not None and self.time_s >= self._auto_hold_until_s:
            self._advance_mission(reached=True)
        return target, zero, zero, speed_h, speed_up, speed_dn
