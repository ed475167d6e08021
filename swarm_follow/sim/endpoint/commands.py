"""The simulated copter's command handling on one channel (``GCS_MAVLINK_Copter``): COMMAND_LONG and
COMMAND_INT answered with COMMAND_ACK, SET_MODE, and the GUIDED targets of SET_POSITION_TARGET_*."""

from __future__ import annotations

import math
from typing import Any

from swarm_follow.sim.endpoint import telemetry
from swarm_follow.sim.endpoint.channel import M
from swarm_follow.sim.endpoint.streams import Streams
from swarm_follow.sim.follow import wrap_pi
from swarm_follow.sim.mission_items import GLOBAL_FRAMES, LOCAL_FRAMES
from swarm_follow.sim.state import CopterMode

FORCE_ARM_MAGIC = 21196


class Commands(Streams):
    """Commands, mode changes and guided targets."""

    def _on_command_long(self, msg: Any) -> None:
        if not self._for_us(msg):
            return
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        result = self._command_acked(msg.command, p, None, msg)
        if result is not None:
            self._ack(msg.command, result, msg)

    def _on_command_int(self, msg: Any) -> None:
        if not self._for_us(msg):
            return
        p = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
        result = self._command_acked(msg.command, p, msg.frame, msg)
        if result is not None:
            self._ack(msg.command, result, msg)

    def _command_acked(self, command: int, p: tuple[float, ...], frame: int | None, msg: Any) -> int | None:
        """:meth:`_command`, with a parameter no command can take (NaN or ±inf where an integer is meant,
        e.g. REQUEST_MESSAGE's message id) answered MAV_RESULT_FAILED instead of a traceback and no ACK."""
        try:
            return self._command(command, p, frame, msg)
        except (ValueError, OverflowError):
            return M.MAV_RESULT_FAILED

    def _command(self, command: int, p: tuple[float, ...], frame: int | None, msg: Any) -> int | None:
        c = self.copter
        ok, failed = M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_FAILED
        if command == M.MAV_CMD_COMPONENT_ARM_DISARM:
            force = abs(p[1] - FORCE_ARM_MAGIC) < 0.5
            if p[0] == 1.0:
                return ok if c.arm(force=force) else failed
            if p[0] == 0.0:
                return ok if c.disarm(force=force) else failed
            return M.MAV_RESULT_DENIED
        if command == M.MAV_CMD_DO_SET_MODE:
            return self._set_mode_common(p[0], p[1])
        if command == M.MAV_CMD_NAV_TAKEOFF:
            return ok if c.takeoff(p[6]) else failed
        if command == M.MAV_CMD_NAV_LAND:
            return ok if c.set_mode(CopterMode.LAND) else failed
        if command == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return ok if c.set_mode(CopterMode.RTL) else failed
        if command == M.MAV_CMD_DO_CHANGE_SPEED:
            if not (math.isfinite(p[1]) and p[1] > 0.0):
                return failed
            if int(p[0]) == 2:
                c.set_param("WPNAV_SPEED_UP", p[1] * 100.0)
            elif int(p[0]) == 3:
                c.set_param("WPNAV_SPEED_DN", p[1] * 100.0)
            else:
                c.change_speed(p[1])
            return ok
        if command == M.MAV_CMD_CONDITION_YAW:
            return self._condition_yaw(p)
        if command == M.MAV_CMD_DO_REPOSITION:
            return self._reposition(p, frame)
        if command == M.MAV_CMD_MISSION_START:
            if not c.set_mode(CopterMode.AUTO):
                return failed
            if p[0] >= 1:
                c.set_mission_current(int(p[0]))
            return ok
        if command == M.MAV_CMD_DO_SET_MISSION_CURRENT:
            return ok if c.set_mission_current(int(p[0])) else failed
        if command == M.MAV_CMD_REQUEST_MESSAGE:
            return self._request_message(int(p[0]), msg)
        if command == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            name = self._message_name(int(p[0]))
            if name is None or not math.isfinite(p[1]):
                return failed
            if p[1] < 0:
                self.set_interval(name, 0.0)
            elif p[1] == 0:
                self.set_interval(name, 1.0 if name == "HEARTBEAT" else 0.0)
            else:
                self.set_interval(name, p[1] * 1e-6)
            if name == "HEARTBEAT":  # the heartbeat has its own schedule
                self._intervals_s.pop(name, None)
            return ok
        if command == M.MAV_CMD_GET_MESSAGE_INTERVAL:
            name = self._message_name(int(p[0]))
            if name is None:
                return failed
            interval_s = 1.0 if name == "HEARTBEAT" else self._intervals_s.get(name, 0.0)
            self.send(
                M.MAVLink_message_interval_message(int(p[0]), int(interval_s * 1e6) if interval_s else -1)
            )
            return ok
        if command == M.MAV_CMD_GET_HOME_POSITION:
            if not c.ready:
                return failed
            self.send(telemetry.home_position(c))
            return ok
        if command == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self.send(telemetry.autopilot_version(c))
            return ok
        return M.MAV_RESULT_UNSUPPORTED

    def _set_mode_common(self, base_mode: float, custom_mode: float) -> int:
        if int(base_mode) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            if not math.isfinite(custom_mode):
                return M.MAV_RESULT_FAILED
            return (
                M.MAV_RESULT_ACCEPTED
                if self.copter.set_mode_from_gcs(int(custom_mode))
                else M.MAV_RESULT_FAILED
            )
        return M.MAV_RESULT_DENIED

    def _condition_yaw(self, p: tuple[float, ...]) -> int:
        c = self.copter
        angle_deg, rate_deg_s, direction, relative = p[0], p[1], p[2], p[3]
        if not (math.isfinite(angle_deg) and math.isfinite(rate_deg_s)) or c.mode != CopterMode.GUIDED:
            return M.MAV_RESULT_FAILED
        target = math.radians(angle_deg)
        if relative:
            target = c.yaw_rad + (target if direction >= 0 else -target)
        c._yaw.mode = "fixed"
        c._yaw.target_rad = wrap_pi(target)
        return M.MAV_RESULT_ACCEPTED

    def _reposition(self, p: tuple[float, ...], frame: int | None) -> int:
        c = self.copter
        if frame is None or frame not in GLOBAL_FRAMES:
            return M.MAV_RESULT_FAILED
        if c.mode != CopterMode.GUIDED:
            if int(p[1]) & M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE:
                if not c.set_mode(CopterMode.GUIDED):
                    return M.MAV_RESULT_FAILED
            else:
                return M.MAV_RESULT_FAILED
        lat, lon = p[4] * 1e-7, p[5] * 1e-7
        if not (abs(lat) <= 90 and abs(lon) <= 180 and math.isfinite(p[6])):
            return M.MAV_RESULT_DENIED
        n, e, _ = c.frame.to_ned(lat, lon, c.origin_alt_m)
        d = c._alt_to_down(frame, p[6])
        c.set_guided_target(0x0DF8, (n, e, d), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0)
        return M.MAV_RESULT_ACCEPTED

    def _on_set_mode(self, msg: Any) -> None:
        if msg.target_system not in (0, self.copter.sysid):
            return
        result = self._set_mode_common(msg.base_mode, msg.custom_mode)
        self.send(
            M.MAVLink_command_ack_message(
                M.MAV_CMD_DO_SET_MODE, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
            )
        )

    def _on_set_position_target_global_int(self, msg: Any) -> None:
        if not self._for_us(msg):
            return
        c = self.copter
        if msg.coordinate_frame not in GLOBAL_FRAMES:
            return
        mask = msg.type_mask
        pos = None
        if (mask & 0x7) != 0x7:
            lat, lon = msg.lat_int * 1e-7, msg.lon_int * 1e-7
            if not (abs(lat) <= 90.0 and abs(lon) <= 180.0):
                return  # Copter's check_latlng: ignored
            n, e, _ = c.frame.to_ned(lat, lon, c.origin_alt_m)
            d = c._alt_to_down(msg.coordinate_frame, msg.alt) if math.isfinite(msg.alt) else math.nan
            pos = (n, e, d)
        c.set_guided_target(
            mask, pos, (msg.vx, msg.vy, msg.vz), (msg.afx, msg.afy, msg.afz), msg.yaw, msg.yaw_rate
        )

    def _on_set_position_target_local_ned(self, msg: Any) -> None:
        if not self._for_us(msg):
            return
        c = self.copter
        frame = msg.coordinate_frame
        if frame not in LOCAL_FRAMES:
            return
        vel = (msg.vx, msg.vy, msg.vz)
        acc = (msg.afx, msg.afy, msg.afz)
        pos: tuple[float, float, float] | None = (msg.x, msg.y, msg.z)
        if frame in (M.MAV_FRAME_BODY_NED, M.MAV_FRAME_BODY_OFFSET_NED):
            cy, sy = math.cos(c.yaw_rad), math.sin(c.yaw_rad)

            def rot(v: tuple[float, float, float]) -> tuple[float, float, float]:
                return (cy * v[0] - sy * v[1], sy * v[0] + cy * v[1], v[2])

            vel, acc = rot(vel), rot(acc)
            assert pos is not None
            pos = rot(pos)
        if frame in (M.MAV_FRAME_LOCAL_OFFSET_NED, M.MAV_FRAME_BODY_OFFSET_NED, M.MAV_FRAME_BODY_NED):
            assert pos is not None
            pos = (pos[0] + c.pos[0], pos[1] + c.pos[1], pos[2] + c.pos[2])
        c.set_guided_target(msg.type_mask, pos, vel, acc, msg.yaw, msg.yaw_rate)
