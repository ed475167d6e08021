"""GUIDED mode of the simulated copter (ArduCopter's ``ModeGuided``): the targets a ground station sets
with SET_POSITION_TARGET_*, and what they ask of the position controller."""

from __future__ import annotations

import math

from swarm_follow.sim.follow import wrap_pi
from swarm_follow.sim.poscontrol import PositionControl
from swarm_follow.sim.state import AutoYaw, CopterMode, GuidedTarget, ModeTargets, NavSpeeds

_UNLIMITED = NavSpeeds(math.inf, math.inf, math.inf)

# type_mask bits (POSITION_TARGET_TYPEMASK)
MASK_POS_IGNORE = 0x007
MASK_VEL_IGNORE = 0x038
MASK_ACC_IGNORE = 0x1C0
MASK_YAW_IGNORE = 0x400
MASK_YAW_RATE_IGNORE = 0x800


class GuidedMode(PositionControl):
    """GUIDED's targets and its run step."""

    def guided_stop(self) -> None:
        """Hold at the stopping point (``ModeGuided::init(true)``), e.g. after an invalid target."""
        self._guided = GuidedTarget(
            submode="pos", pos_ned_m=self._stopping_point(), update_time_s=self.time_s
        )
        self._yaw = AutoYaw(mode="hold", target_rad=self._yaw_cmd_rad)

    def set_guided_target(
        self,
        type_mask: int,
        pos_ned_m: tuple[float, float, float] | None,
        vel_ned_m_s: tuple[float, float, float],
        acc_ned_m_s2: tuple[float, float, float],
        yaw_rad: float,
        yaw_rate_rad_s: float,
    ) -> bool:
        """Apply a SET_POSITION_TARGET_* like ArduCopter's handler (positions already in this NED frame).

        Returns False when ignored (not GUIDED). Combinations, as ``GCS_MAVLINK_Copter``: position+velocity,
        velocity (+accel), accel only, position only; anything else, or a non-finite used value, stops."""
        if self.mode != CopterMode.GUIDED:
            return False
        pos_ignore = (type_mask & MASK_POS_IGNORE) == MASK_POS_IGNORE
        vel_ignore = (type_mask & MASK_VEL_IGNORE) == MASK_VEL_IGNORE
        acc_ignore = (type_mask & MASK_ACC_IGNORE) == MASK_ACC_IGNORE
        yaw_ignore = bool(type_mask & MASK_YAW_IGNORE)
        yaw_rate_ignore = bool(type_mask & MASK_YAW_RATE_IGNORE)
        used: list[float] = []
        if not pos_ignore:
            if pos_ned_m is None:
                self.guided_stop()
                return True
            used.extend(pos_ned_m)
        if not vel_ignore:
            used.extend(vel_ned_m_s)
        if not acc_ignore:
            used.extend(acc_ned_m_s2)
        if not yaw_ignore:
            used.append(yaw_rad)
        if not yaw_rate_ignore:
            used.append(yaw_rate_rad_s)
        if not all(math.isfinite(v) for v in used):
            self.guided_stop()
            return True
        zero = (0.0, 0.0, 0.0)
        acc = zero if acc_ignore else acc_ned_m_s2
        now = self.time_s
        if not pos_ignore and not vel_ignore:
            assert pos_ned_m is not None
            self._set_guided_submode("posvel", pos_ned_m, vel_ned_m_s, acc, now)
        elif pos_ignore and not vel_ignore:
            self._set_guided_submode("velaccel", self._guided.pos_ned_m, vel_ned_m_s, acc, now)
        elif pos_ignore and vel_ignore and not acc_ignore:
            self._set_guided_submode("accel", self._guided.pos_ned_m, zero, acc, now)
        elif not pos_ignore and vel_ignore and acc_ignore:
            assert pos_ned_m is not None
            self._set_guided_submode("pos", pos_ned_m, zero, zero, now)
        else:
            self.guided_stop()
            return True
        # yaw: Copter's set_yaw_state: angle wins over rate; neither → default auto-yaw (WP_YAW_BEHAVIOR)
        if not yaw_ignore:
            self._yaw = AutoYaw(mode="fixed", target_rad=wrap_pi(yaw_rad))
        elif not yaw_rate_ignore:
            self._yaw = AutoYaw(mode="rate", target_rad=self._yaw_cmd_rad, rate_rad_s=yaw_rate_rad_s)
        else:
            behaviour = int(self._p("WP_YAW_BEHAVIOR"))
            self._yaw = AutoYaw(mode="look_ahead" if behaviour != 0 else "hold", target_rad=self._yaw_cmd_rad)
        return True

    def _set_guided_submode(
        self,
        submode: str,
        pos: tuple[float, float, float],
        vel: tuple[float, float, float],
        acc: tuple[float, float, float],
        now: float,
    ) -> None:
        if self._guided.submode != submode and self._guided.submode == "takeoff":
            self._reset_trajectory()
        self._guided = GuidedTarget(
            submode=submode, pos_ned_m=pos, vel_ned_m_s=vel, acc_ned_m_s2=acc, update_time_s=now
        )

    def _guided_targets(self, dt_s: float, speeds: NavSpeeds) -> ModeTargets:
        """What GUIDED asks of the position controller (``ModeGuided::run``): its sub-mode's target; velocity
        and acceleration targets older than GUID_TIMEOUT are dropped (the vehicle brakes)."""
        zero = (0.0, 0.0, 0.0)
        params = self.params
        g = self._guided
        if self.landed and g.submode != "takeoff":
            return tuple(self.pos), zero, zero, speeds  # type: ignore[return-value]
        # ModeGuided::get_timeout_ms(): MAX(GUID_TIMEOUT, 0.1) s, so a timeout ≤ 0 cannot ignore every command
        timed_out = (self.time_s - g.update_time_s) > max(params["GUID_TIMEOUT"], 0.1)
        if g.submode == "takeoff":
            if abs(self.pos[2] - g.pos_ned_m[2]) < 0.1 and abs(self.vel[2]) < 0.2:
                self._guided = GuidedTarget(submode="pos", pos_ned_m=g.pos_ned_m, update_time_s=self.time_s)
            return g.pos_ned_m, zero, zero, speeds
        if g.submode == "pos":
            return g.pos_ned_m, zero, zero, speeds
        if timed_out and self._yaw.mode == "rate":
            self._yaw = AutoYaw(mode="hold", target_rad=self._yaw_cmd_rad)
        if g.submode == "posvel":
            vel = zero if timed_out else g.vel_ned_m_s
            acc = zero if timed_out else g.acc_ned_m_s2
            # the position target moves with the velocity target, as ModeGuided's posvel does
            if not timed_out:
                g.pos_ned_m = (
                    g.pos_ned_m[0] + vel[0] * dt_s,
                    g.pos_ned_m[1] + vel[1] * dt_s,
                    g.pos_ned_m[2] + vel[2] * dt_s,
                )
            return g.pos_ned_m, vel, acc, speeds
        vel = zero if timed_out else g.vel_ned_m_s
        acc = zero if timed_out else g.acc_ned_m_s2
        if g.submode == "accel" and not timed_out:
            vel = (
                self._traj_vel[0] + acc[0] * dt_s,
                self._traj_vel[1] + acc[1] * dt_s,
                self._traj_vel[2] + acc[2] * dt_s,
            )
        # the position controller's vertical limits hold for velocity targets too: climb at most
        # WPNAV_SPEED_UP, descend at most WPNAV_SPEED_DN, vertical acceleration at most WPNAV_ACCEL_Z
        accel_z = max(params["WPNAV_ACCEL_Z"] / 100.0, 0.1)
        vel = (vel[0], vel[1], max(-speeds.up, min(speeds.dn, vel[2])))
        acc = (acc[0], acc[1], max(-accel_z, min(accel_z, acc[2])))
        return None, vel, acc, _UNLIMITED
