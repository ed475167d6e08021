"""The simulated copter's telemetry streams on one channel: REQUEST_DATA_STREAM's groups, per-message
intervals (SET_MESSAGE_INTERVAL), one-off REQUEST_MESSAGE, and the periodic sending of what is due."""

from __future__ import annotations

import math
from typing import Any

from swarm_follow.sim.endpoint.channel import Channel, M

# ArduPilot stream groups (MAV_DATA_STREAM ids) → message names
STREAM_GROUPS: dict[int, tuple[str, ...]] = {
    M.MAV_DATA_STREAM_EXTENDED_STATUS: ("SYS_STATUS", "MISSION_CURRENT", "GPS_RAW_INT"),
    M.MAV_DATA_STREAM_POSITION: ("GLOBAL_POSITION_INT", "LOCAL_POSITION_NED"),
    M.MAV_DATA_STREAM_EXTRA1: ("ATTITUDE",),
    M.MAV_DATA_STREAM_EXTRA2: ("VFR_HUD",),
    M.MAV_DATA_STREAM_EXTRA3: ("SYSTEM_TIME", "BATTERY_STATUS", "EKF_STATUS_REPORT"),
}


class Streams(Channel):
    """Stream rates and their schedule."""

    def _send_due_streams(self, now: float) -> None:
        """Send every stream message due at ``now`` and note when the next one is."""
        earliest_s = math.inf
        for name, interval in self._intervals_s.items():
            if interval <= 0.0:
                continue
            due = self._next_due_s.get(name, now)
            if now >= due:
                self.send(self._send_builders[name]())
                due += interval
                due = due if due > now else now + interval
                self._next_due_s[name] = due
            if due < earliest_s:
                earliest_s = due
        self._next_stream_due_s = earliest_s

    def set_interval(self, name: str, interval_s: float) -> None:
        if interval_s <= 0.0:
            self._intervals_s.pop(name, None)
            self._next_due_s.pop(name, None)
            return
        self._intervals_s[name] = interval_s
        self._next_due_s[name] = self.copter.time_s
        self._next_stream_due_s = -math.inf

    def _message_name(self, msg_id: int) -> str | None:
        cls = M.mavlink_map.get(msg_id)
        if cls is None:
            return None
        name = cls.msgname
        return name if name in self._send_builders else None

    def _request_message(self, msg_id: int, msg: Any) -> int:
        name = self._message_name(msg_id)
        if name is None:
            return M.MAV_RESULT_FAILED
        if name == "HOME_POSITION" and not self.copter.ready:
            return M.MAV_RESULT_FAILED
        self._ack(M.MAV_CMD_REQUEST_MESSAGE, M.MAV_RESULT_ACCEPTED, msg)
        self.send(self._send_builders[name]())
        return None  # type: ignore[return-value]  # already acknowledged (before the message, as ArduPilot)

    def _on_request_data_stream(self, msg: Any) -> None:
        if msg.target_system not in (0, self.copter.sysid):
            return
        rate_hz = msg.req_message_rate if msg.start_stop else 0
        ids = list(STREAM_GROUPS) if msg.req_stream_id == M.MAV_DATA_STREAM_ALL else [msg.req_stream_id]
        for sid in ids:
            for name in STREAM_GROUPS.get(sid, ()):
                self.set_interval(name, 1.0 / rate_hz if rate_hz > 0 else 0.0)
