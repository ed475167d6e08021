"""The simulated copter's mode machine (``Copter::set_mode``, arming, take-off): which modes exist, which
need a position, which can be armed in, and what entering one resets."""

from __future__ import annotations

import math

from swarm_follow.sim.mission import AutoMission
from swarm_follow.sim.state import (
    SEVERITY_CRITICAL,
    SEVERITY_INFO,
    SEVERITY_WARNING,
    AutoYaw,
    CopterMode,
    GuidedTarget,
    HomeChanged,
)

SUPPORTED_MODES = frozenset(
    {
        CopterMode.STABILIZE,
        CopterMode.ALT_HOLD,
        CopterMode.AUTO,
        CopterMode.GUIDED,
        CopterMode.LOITER,
        CopterMode.RTL,
        CopterMode.LAND,
        CopterMode.POSHOLD,
        CopterMode.BRAKE,
        CopterMode.FOLLOW,
    }
)
MODES_NEEDING_POSITION = frozenset(
    {
        CopterMode.AUTO,
        CopterMode.FOLLOW,
        CopterMode.GUIDED,
        CopterMode.LOITER,
        CopterMode.RTL,
        CopterMode.POSHOLD,
        CopterMode.BRAKE,
    }
)
GCS_BLOCKABLE_MODES = (0, 1, 2, 3, 4, 5, 7, 11, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27, 28)  # fmt: skip
"""FLTMODE_GCSBLOCK's bits, in order: the Copter mode number each bit blocks (``Copter::gcs_mode_enabled`` in
ArduCopter/mode.cpp: STABILIZE, ACRO, ALT_HOLD, AUTO, GUIDED, LOITER, CIRCLE, DRIFT, SPORT, FLIP, AUTOTUNE,
POSHOLD, BRAKE, ...); LAND and RTL have no bit."""
ARMABLE_MODES = frozenset(
    {CopterMode.STABILIZE, CopterMode.ALT_HOLD, CopterMode.GUIDED, CopterMode.LOITER, CopterMode.POSHOLD}
)


class ModeMachine(AutoMission):
    """Mode changes, arming and disarming, take-off."""

    def set_mode(self, mode: int) -> bool:
        """Change mode like ``Copter::set_mode``; False (with a STATUSTEXT) when refused."""
        if mode not in SUPPORTED_MODES:
            self._text(SEVERITY_WARNING, f"Flight mode change failed: mode {mode} unknown")
            return False
        new = CopterMode(mode)
        if new == self.mode:
            return True
        if new in MODES_NEEDING_POSITION and not self.position_ok:
            self._text(SEVERITY_WARNING, f"Mode change failed: {new.name} requires position")
            return False
        if new == CopterMode.FOLLOW and not self.follow.enabled:  # ModeFollow::init
            self._text(SEVERITY_WARNING, "Set FOLL_ENABLE = 1")
            self._text(SEVERITY_WARNING, "Mode change to FOLLOW failed: init failed")
            return False
        if new == CopterMode.AUTO and self.armed and self.landed and not self._mission_starts_with_takeoff():
            self._text(SEVERITY_WARNING, "Auto: Missing Takeoff Cmd")
            return False
        if self.mode == CopterMode.FOLLOW:  # ModeFollow::exit
            self.follow.clear_offsets_if_required()
        self.mode = new
        self._enter_mode()
        return True

    def _enter_mode(self) -> None:
        self._reset_trajectory()
        m = self.mode
        if m == CopterMode.GUIDED:
            self._guided = GuidedTarget(
                submode="pos", pos_ned_m=self._stopping_point(), update_time_s=self.time_s
            )
            self._yaw = AutoYaw(mode="hold", target_rad=self.yaw_rad)
        elif m == CopterMode.RTL:
            self._rtl_stage = "climb"
            self._rtl_stage_time_s = self.time_s
            self._rtl_leg = None
            self._rtl_entry_down = self.pos[2]
        elif m == CopterMode.AUTO:
            self._auto_done = False
            self._auto_item_started = False
            self._auto_hold_until_s = None
            self._wp_leg = self._wp_next_leg = None
            if self.mission_current < 1:
                self._set_mission_current(1)
        self._hold_pos = self._stopping_point()
        self._yaw = AutoYaw(mode="hold", target_rad=self.yaw_rad) if m != CopterMode.GUIDED else self._yaw

    def set_mode_from_gcs(self, mode: int) -> bool:
        """A mode change a GCS asked for (MAV_CMD_DO_SET_MODE, SET_MODE): :meth:`set_mode`, unless the mode's
        FLTMODE_GCSBLOCK bit is set (``Copter::set_mode`` with ``ModeReason::GCS_COMMAND``); the current mode
        is always accepted, as there."""
        blocked = int(self.params["FLTMODE_GCSBLOCK"])
        bit = GCS_BLOCKABLE_MODES.index(mode) if mode in GCS_BLOCKABLE_MODES else None
        if bit is not None and blocked >> bit & 1 and mode != self.mode and mode in SUPPORTED_MODES:
            name = CopterMode(mode).name
            self._text(
                SEVERITY_WARNING, f"Mode change to {name} failed: GCS entry disabled (FLTMODE_GCSBLOCK)"
            )
            return False
        return self.set_mode(mode)

    def arm(self, force: bool = False) -> bool:
        if self.armed:
            return True
        if self.mode not in ARMABLE_MODES:
            self._text(SEVERITY_CRITICAL, "Arm: Mode not armable")
            return False
        if not force:
            failure = self.prearm_failure()
            if failure is not None:
                self._text(SEVERITY_CRITICAL, f"PreArm: {failure}")
                return False
        self.armed = True
        self._landed_since_s = self.time_s if self.landed else None
        if self.landed:
            self.home_ned_m = (self.pos[0], self.pos[1], self.pos[2])
            self._emit(HomeChanged())
        self._reset_trajectory()
        if self.mode == CopterMode.GUIDED:
            self._guided = GuidedTarget(submode="pos", pos_ned_m=tuple(self.pos), update_time_s=self.time_s)  # type: ignore[arg-type]
        return True

    def disarm(self, force: bool = False) -> bool:
        if not self.armed:
            return True
        if not force and not self.landed and self.mode not in (CopterMode.STABILIZE, CopterMode.ACRO):
            self._text(SEVERITY_CRITICAL, "Disarm: vehicle is flying")
            return False
        self.armed = False
        self._text(SEVERITY_INFO, "Disarming motors")
        return True

    def takeoff(self, alt_rel_m: float) -> bool:
        """MAV_CMD_NAV_TAKEOFF in GUIDED (``Copter::do_user_takeoff``): armed, landed, finite altitude."""
        if self.mode != CopterMode.GUIDED or not self.armed or not self.landed:
            return False
        if not math.isfinite(alt_rel_m) or alt_rel_m <= 0.0:
            return False
        self.landed = False
        self._touchdown_since_s = None
        self._landed_since_s = None
        self._reset_trajectory()
        target = (self.pos[0], self.pos[1], self.home_ned_m[2] - alt_rel_m)
        self._guided = GuidedTarget(submode="takeoff", pos_ned_m=target, update_time_s=self.time_s)
        self._yaw = AutoYaw(mode="hold", target_rad=self.yaw_rad)
        return True
