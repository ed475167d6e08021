"""The MAVLink face of one simulated copter on one client connection, answering like ArduCopter.

One :class:`MavlinkEndpoint` per client connection (as each SITL serial port is its own MAVLink channel): its
own pymavlink codec (MAVLink 2, ardupilotmega dialect, srcSystem = the vehicle's MAV_SYSID, srcComponent = 1),
its own stream rates and mission-transfer state; all endpoints of a vehicle share the :class:`SimCopter`.

Behaviour, after ArduPilot's ``GCS_MAVLINK`` / ``GCS_MAVLINK_Copter``:

* Messages addressed to another system (``target_system`` not 0 and not ours) or to another component are
  ignored, as ArduPilot's router does not deliver them locally. Malformed bytes are dropped by the codec;
  no input ever raises out of :meth:`MavlinkEndpoint.handle_bytes`.
* **Streams**: HEARTBEAT at 1 Hz from the start; STATUSTEXT as events happen; everything else only once
  asked, by REQUEST_DATA_STREAM (ArduPilot's stream groups: EXTENDED_STATUS = SYS_STATUS, MISSION_CURRENT,
  GPS_RAW_INT; POSITION = GLOBAL_POSITION_INT, LOCAL_POSITION_NED; EXTRA1 = ATTITUDE; EXTRA2 = VFR_HUD;
  EXTRA3 = SYSTEM_TIME, BATTERY_STATUS, EKF_STATUS_REPORT; ALL = all of them), by MAV_CMD_SET_MESSAGE_INTERVAL
  (per message, µs; −1 off, 0 default) or by MAV_CMD_REQUEST_MESSAGE (once). ``time_boot_ms`` is simulated.
* **Commands** (COMMAND_LONG and COMMAND_INT, answered with COMMAND_ACK): COMPONENT_ARM_DISARM (force with
  21196), DO_SET_MODE (custom mode; DENIED without the custom-mode flag), NAV_TAKEOFF, NAV_LAND,
  NAV_RETURN_TO_LAUNCH, DO_CHANGE_SPEED, CONDITION_YAW, DO_REPOSITION, MISSION_START, DO_SET_MISSION_CURRENT,
  REQUEST_MESSAGE, SET_MESSAGE_INTERVAL, GET_MESSAGE_INTERVAL, GET_HOME_POSITION,
  REQUEST_AUTOPILOT_CAPABILITIES; anything else → UNSUPPORTED. SET_MODE is answered with a COMMAND_ACK for
  DO_SET_MODE, as ArduPilot does.
* **Parameters** (as ``GCS_Param.cpp``): PARAM_REQUEST_LIST (banner STATUSTEXTs, then every parameter with
  its index), PARAM_REQUEST_READ (by index, or by name, answered with param_index −1/65535; an unknown name
  or index gets no answer), PARAM_SET (value rounded/clamped to the parameter's type; unknown name or a
  non-finite value → ignored, no answer; the new value is echoed as PARAM_VALUE, index −1, on every link).
* **Missions** (mission, fence and rally types): upload MISSION_COUNT → MISSION_REQUEST_INT … MISSION_ITEM_INT
  (or legacy MISSION_ITEM) → MISSION_ACK, as ``MissionItemProtocol.cpp``: an out-of-sequence item gets
  INVALID_SEQUENCE, an item or count from another client during an upload DENIED, downloads and clears
  during an upload DENIED/ERROR; the request is repeated after 1 s, the upload cancelled
  (OPERATION_CANCELLED) after 8 s of silence;
  download MISSION_REQUEST_LIST → MISSION_COUNT, MISSION_REQUEST(_INT) → MISSION_ITEM(_INT) (item 0 = home);
  MISSION_CLEAR_ALL, MISSION_SET_CURRENT; MISSION_CURRENT and MISSION_ITEM_REACHED as the mission runs; a
  MISSION_ITEM(_INT) with ``current = 2`` is a GUIDED "fly to here" (MAVProxy's ``guided`` command).
* SET_POSITION_TARGET_GLOBAL_INT / _LOCAL_NED go to :meth:`SimCopter.set_guided_target` (frames 0/3/5/6/10/11
  and 1/7/8/9; other frames and invalid lat/lon are ignored, as Copter). TIMESYNC is answered.
* **FOLLOW** (AP_Follow, :mod:`swarm_follow.sim.follow`): every received message, from any system, is shown
  to :meth:`SimCopter.handle_lead_message` (as ``GCS_MAVLINK::handle_message`` calls ``AP_Follow::handle_msg``
  before its own dispatch); a GLOBAL_POSITION_INT is the lead's position when its *sender* sysid is
  FOLL_SYSID and not our own. While FOLL_ENABLE is 0 the other FOLL_* parameters are left out of
  PARAM_REQUEST_LIST and the parameter count (ArduPilot's hidden disabled groups); they can still be read and
  set by name.

Not done (ArduPilot does): forwarding messages between links, MAVLink signing, MAVLink FTP (answered with
NAKs so clients fall back to the plain parameter protocol), PARAM_EXT, the MAVn_/SRn_ stream-rate parameters.
"""

from __future__ import annotations

import logging
import math
import struct
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from swarm_follow.mavlink.connection import ByteStream, ConnectionClosed
from swarm_follow.sim.copter import SimCopter
from swarm_follow.sim.follow import LeadPosition
from swarm_follow.sim.mission_items import GLOBAL_FRAMES, LOCAL_FRAMES, MissionItem
from swarm_follow.sim.state import (
    CopterEvent,
    CopterMode,
    HomeChanged,
    MissionCurrentChanged,
    MissionItemReached,
    StatusText,
    wrap_pi,
)

log = logging.getLogger(__name__)

M = mavlink2
FORCE_ARM_MAGIC = 21196
_UPLOAD_RETRY_S = 1.0
_UPLOAD_TIMEOUT_S = 8.0
_MAX_MISSION_ITEMS = 700

# ArduPilot stream groups (MAV_DATA_STREAM ids) → message names
STREAM_GROUPS: dict[int, tuple[str, ...]] = {
    M.MAV_DATA_STREAM_EXTENDED_STATUS: ("SYS_STATUS", "MISSION_CURRENT", "GPS_RAW_INT"),
    M.MAV_DATA_STREAM_POSITION: ("GLOBAL_POSITION_INT", "LOCAL_POSITION_NED"),
    M.MAV_DATA_STREAM_EXTRA1: ("ATTITUDE",),
    M.MAV_DATA_STREAM_EXTRA2: ("VFR_HUD",),
    M.MAV_DATA_STREAM_EXTRA3: ("SYSTEM_TIME", "BATTERY_STATUS", "EKF_STATUS_REPORT"),
}
_SENSORS = (
    M.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | M.MAV_SYS_STATUS_SENSOR_3D_MAG
    | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | M.MAV_SYS_STATUS_SENSOR_GPS
    | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | M.MAV_SYS_STATUS_AHRS
    | M.MAV_SYS_STATUS_SENSOR_BATTERY
    | M.MAV_SYS_STATUS_PREARM_CHECK
    | M.MAV_SYS_STATUS_GEOFENCE
)
EKF_FLAGS_READY = (
    M.EKF_ATTITUDE
    | M.EKF_VELOCITY_HORIZ
    | M.EKF_VELOCITY_VERT
    | M.EKF_POS_HORIZ_REL
    | M.EKF_POS_HORIZ_ABS
    | M.EKF_POS_VERT_ABS
    | M.EKF_PRED_POS_HORIZ_REL
    | M.EKF_PRED_POS_HORIZ_ABS
)
EKF_FLAGS_NOT_READY = M.EKF_ATTITUDE | M.EKF_VELOCITY_VERT | M.EKF_POS_VERT_ABS | M.EKF_CONST_POS_MODE
_CAPABILITIES = (
    M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
    | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
)
_NO_INDEX = 65535  # param_index -1 as a uint16
BANNER = ("ArduCopter V4.7.0-dev (swarm-follow sim)", "Frame: QUAD/X")
_FTP_TERMINATE_SESSION = 1
_FTP_RESET_SESSIONS = 2
_FTP_OPEN_OPCODES = frozenset({4, 6, 11})  # OpenFileRO, CreateFile, OpenFileWO
_FTP_ACK = 128
_FTP_NAK = 129
_FTP_ERR_UNKNOWN_COMMAND = 7
_FTP_ERR_FILE_NOT_FOUND = 10
FLIGHT_SW_VERSION = (4 << 24) | (7 << 16) | (0 << 8) | 0  # 4.7.0, FIRMWARE_VERSION_TYPE_DEV

_GUIDED_LIKE_BASE = {
    CopterMode.AUTO,
    CopterMode.GUIDED,
    CopterMode.LOITER,
    CopterMode.RTL,
    CopterMode.POSHOLD,
    CopterMode.BRAKE,
    CopterMode.FOLLOW,  # the position controller runs (GCS_MAVLINK_Copter::base_mode)
}


class _Writer:
    """File-like adapter so pymavlink's ``MAVLink.send`` writes into a ByteStream."""

    def __init__(self, stream: ByteStream) -> None:
        self.stream = stream

    def write(self, data: bytes) -> None:
        self.stream.write(bytes(data))


class _Upload:
    def __init__(self, mission_type: int, count: int, now_s: float) -> None:
        self.mission_type = mission_type
        self.count = count
        self.items: list[MissionItem] = []
        self.last_request_s = now_s
        self.last_progress_s = now_s
        self.use_int = True


class MavlinkEndpoint:
    """ArduCopter's MAVLink behaviour for one client connection (see module docstring).

    ``tick()`` must be called after every physics step (the world does); ``run()`` reads and handles the
    client's bytes until the stream closes."""

    def __init__(
        self, copter: SimCopter, stream: ByteStream, on_close: Callable[[MavlinkEndpoint], None] | None = None
    ) -> None:
        self.copter = copter
        self.stream = stream
        self.mav = mavlink2.MAVLink(_Writer(stream), srcSystem=copter.sysid, srcComponent=1)
        self.mav.robust_parsing = True
        self._on_close = on_close
        self._intervals_s: dict[str, float] = {}  # message name → interval (s); absent/0 = off
        self._next_due_s: dict[str, float] = {}
        # earliest due time over all streams, a cache that tick() refreshes; -inf forces a scan
        self._next_stream_due_s = -math.inf
        self._next_heartbeat_s = copter.time_s
        self._upload: _Upload | None = None
        self._upload_client: tuple[int, int] = (0, 0)
        self.closed = False
        self.messages_received = 0
        self.bad_packets = 0
        self._send_builders: dict[str, Callable[[], Any]] = {
            "HEARTBEAT": self._heartbeat,
            "SYS_STATUS": self._sys_status,
            "GPS_RAW_INT": self._gps_raw_int,
            "GLOBAL_POSITION_INT": self._global_position_int,
            "LOCAL_POSITION_NED": self._local_position_ned,
            "ATTITUDE": self._attitude,
            "VFR_HUD": self._vfr_hud,
            "EKF_STATUS_REPORT": self._ekf_status_report,
            "HOME_POSITION": self._home_position,
            "BATTERY_STATUS": self._battery_status,
            "MISSION_CURRENT": self._mission_current,
            "SYSTEM_TIME": self._system_time,
            "AUTOPILOT_VERSION": self._autopilot_version,
            "EXTENDED_SYS_STATE": self._extended_sys_state,
        }
        self._handlers: dict[str, Callable[[Any], None]] = {
            "COMMAND_LONG": self._on_command_long,
            "COMMAND_INT": self._on_command_int,
            "SET_MODE": self._on_set_mode,
            "SET_POSITION_TARGET_GLOBAL_INT": self._on_set_position_target_global_int,
            "SET_POSITION_TARGET_LOCAL_NED": self._on_set_position_target_local_ned,
            "PARAM_REQUEST_LIST": self._on_param_request_list,
            "PARAM_REQUEST_READ": self._on_param_request_read,
            "PARAM_SET": self._on_param_set,
            "REQUEST_DATA_STREAM": self._on_request_data_stream,
            "MISSION_COUNT": self._on_mission_count,
            "MISSION_ITEM_INT": self._on_mission_item,
            "MISSION_ITEM": self._on_mission_item,
            "MISSION_REQUEST_LIST": self._on_mission_request_list,
            "MISSION_REQUEST_INT": self._on_mission_request,
            "MISSION_REQUEST": self._on_mission_request,
            "MISSION_CLEAR_ALL": self._on_mission_clear_all,
            "MISSION_SET_CURRENT": self._on_mission_set_current,
            "MISSION_ACK": lambda msg: None,
            "TIMESYNC": self._on_timesync,
            "FILE_TRANSFER_PROTOCOL": self._on_file_transfer_protocol,
        }
        copter.listeners.append(self._on_copter_event)

    # ------------------------------------------------------------------ I/O

    async def run(self) -> None:
        """Read and handle the client's bytes until the stream closes (or the task is cancelled)."""
        try:
            while not self.closed:
                data = await self.stream.read()
                self.handle_bytes(data)
        except ConnectionClosed:
            pass
        finally:
            self.close()

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        if self._on_copter_event in self.copter.listeners:
            self.copter.listeners.remove(self._on_copter_event)
        self.stream.close()
        if self._on_close is not None:
            self._on_close(self)

    def handle_bytes(self, data: bytes) -> None:
        """Decode and handle received bytes; never raises."""
        try:
            msgs = self.mav.parse_buffer(data) or []
        except Exception as exc:  # pymavlink raises MAVError (and worse) on some malformed input
            self.bad_packets += 1
            log.debug("dropped malformed MAVLink input: %s", exc)
            self.mav.buf = bytearray()
            self.mav.buf_index = 0
            return
        for msg in msgs:
            self.handle_message(msg)

    def handle_message(self, msg: Any) -> None:
        """Handle one decoded message; never raises."""
        name = msg.get_type()
        if name == "BAD_DATA":
            self.bad_packets += 1
            return
        self.messages_received += 1
        handler = self._handlers.get(name)
        try:
            self.copter.handle_lead_message(
                msg.get_srcSystem(), _lead_position(msg) if name == "GLOBAL_POSITION_INT" else None
            )
            if handler is None:
                return
            handler(msg)
        except Exception:  # a bug or an absurd value must never take the vehicle down
            log.exception("error handling %s", name)

    def send(self, msg: Any) -> None:
        if self.closed or self.stream.closed:
            return
        self.mav.srcSystem = self.copter.sysid
        try:
            self.mav.send(msg)
        except Exception:
            log.exception("error sending %s", msg.get_type())

    # ------------------------------------------------------------------ periodic

    def tick(self) -> None:
        """Send what is due at the copter's current simulated time."""
        if self.closed:
            return
        now = self.copter.time_s + 1e-6  # tolerate float accumulation of the physics steps
        if now >= self._next_heartbeat_s:
            self.send(self._heartbeat())
            self._next_heartbeat_s = max(self._next_heartbeat_s + 1.0, now + 0.5)
        if now >= self._next_stream_due_s:  # most physics steps have no stream due: skip the scan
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
        if self._upload is not None:
            self._upload_tick(now)

    def set_interval(self, name: str, interval_s: float) -> None:
        if interval_s <= 0.0:
            self._intervals_s.pop(name, None)
            self._next_due_s.pop(name, None)
            return
        self._intervals_s[name] = interval_s
        self._next_due_s[name] = self.copter.time_s
        self._next_stream_due_s = -math.inf

    def _on_copter_event(self, event: CopterEvent) -> None:
        if isinstance(event, StatusText):
            self.send(M.MAVLink_statustext_message(event.severity, event.text.encode()[:50], 0, 0))
        elif isinstance(event, MissionItemReached):
            self.send(M.MAVLink_mission_item_reached_message(event.seq))
        elif isinstance(event, MissionCurrentChanged):
            self.send(self._mission_current())
        elif isinstance(event, HomeChanged):
            if self.copter.ready:
                self.send(self._home_position())
        elif isinstance(event, _ParamChanged):
            self._send_param(event.name, event.index)

    # ------------------------------------------------------------------ addressing

    def _for_us(self, msg: Any, component: bool = True) -> bool:
        ts = getattr(msg, "target_system", 0)
        if ts not in (0, self.copter.sysid):
            return False
        if component:
            tc = getattr(msg, "target_component", 0)
            if tc not in (0, 1):
                return False
        return True

    # ------------------------------------------------------------------ commands

    def _ack(self, command: int, result: int, msg: Any) -> None:
        self.send(
            M.MAVLink_command_ack_message(
                command, result, 0, 0, getattr(msg, "get_srcSystem", lambda: 0)(), msg.get_srcComponent()
            )
        )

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
            self.send(self._home_position())
            return ok
        if command == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self.send(self._autopilot_version())
            return ok
        return M.MAV_RESULT_UNSUPPORTED

    def _set_mode_common(self, base_mode: float, custom_mode: float) -> int:
        if int(base_mode) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            if not math.isfinite(custom_mode):
                return M.MAV_RESULT_FAILED
            return M.MAV_RESULT_ACCEPTED if self.copter.set_mode(int(custom_mode)) else M.MAV_RESULT_FAILED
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

    def _on_set_mode(self, msg: Any) -> None:
        if msg.target_system not in (0, self.copter.sysid):
            return
        result = self._set_mode_common(msg.base_mode, msg.custom_mode)
        self.send(
            M.MAVLink_command_ack_message(
                M.MAV_CMD_DO_SET_MODE, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
            )
        )

    # ------------------------------------------------------------------ guided targets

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

    # ------------------------------------------------------------------ streams, time

    def _on_request_data_stream(self, msg: Any) -> None:
        if msg.target_system not in (0, self.copter.sysid):
            return
        rate_hz = msg.req_message_rate if msg.start_stop else 0
        ids = list(STREAM_GROUPS) if msg.req_stream_id == M.MAV_DATA_STREAM_ALL else [msg.req_stream_id]
        for sid in ids:
            for name in STREAM_GROUPS.get(sid, ()):
                self.set_interval(name, 1.0 / rate_hz if rate_hz > 0 else 0.0)

    def _on_timesync(self, msg: Any) -> None:
        if msg.tc1 == 0:
            now_ns = int(self.copter.time_s * 1e9)
            self.send(M.MAVLink_timesync_message(now_ns, msg.ts1))

    def _on_file_transfer_protocol(self, msg: Any) -> None:
        """MAVLink FTP is not implemented: answer like a server without the file (session resets are
        acknowledged, opens fail with FileNotFound, anything else is an UnknownCommand), so a client such as
        MAVProxy falls back to PARAM_REQUEST_LIST at once instead of timing out."""
        if msg.target_system not in (0, self.copter.sysid) or msg.target_component not in (0, 1):
            return
        payload = bytes(msg.payload)
        if len(payload) < 12:
            return
        seq, session, opcode = struct.unpack_from("<HBB", payload)
        if opcode in (_FTP_TERMINATE_SESSION, _FTP_RESET_SESSIONS):
            reply_opcode, data = _FTP_ACK, b""
        else:
            error = _FTP_ERR_FILE_NOT_FOUND if opcode in _FTP_OPEN_OPCODES else _FTP_ERR_UNKNOWN_COMMAND
            reply_opcode, data = _FTP_NAK, bytes([error])
        header = struct.pack(
            "<HBBBBBBI", (seq + 1) % 65536, session, reply_opcode, len(data), opcode, 0, 0, 0
        )
        body = (header + data).ljust(251, b"\0")
        self.send(
            M.MAVLink_file_transfer_protocol_message(
                0, msg.get_srcSystem(), msg.get_srcComponent(), list(body)
            )
        )

    # ------------------------------------------------------------------ parameters

    def _param_names(self) -> list[str]:
        if self.copter.params["FOLL_ENABLE"] == 0:  # AP_PARAM_FLAG_ENABLE: the disabled group is hidden
            return [n for n in self.copter.params if not n.startswith("FOLL_") or n == "FOLL_ENABLE"]
        return list(self.copter.params)

    def _send_param(self, name: str, index: int) -> None:
        c = self.copter
        self.send(
            M.MAVLink_param_value_message(
                name.encode(), c.params[name], int(c.param_type(name)), len(self._param_names()), index
            )
        )

    def _on_param_request_list(self, msg: Any) -> None:
        if not self._for_us(msg):
            return
        for text in BANNER:  # ArduPilot sends its banner first ("a convenient way to get extra information")
            self.send(M.MAVLink_statustext_message(M.MAV_SEVERITY_INFO, text.encode(), 0, 0))
        for i, name in enumerate(self._param_names()):
            self._send_param(name, i)

    def _on_param_request_read(self, msg: Any) -> None:
        if not self._for_us(msg):
            return
        names = self._param_names()
        if msg.param_index >= 0:
            if msg.param_index < len(names):
                self._send_param(names[msg.param_index], msg.param_index)
            return
        pid = _param_id(msg.param_id)
        canonical = self.copter.resolve_param(pid)
        if canonical is None:
            return  # ArduPilot answers nothing for an unknown name
        c = self.copter
        # ArduPilot answers a by-name read under the name asked for, with param_index -1 (65535 on the wire)
        self.send(
            M.MAVLink_param_value_message(
                pid.encode(), c.params[canonical], int(c.param_type(canonical)), len(names), _NO_INDEX
            )
        )

    def _on_param_set(self, msg: Any) -> None:
        if not self._for_us(msg):
            return
        pid = _param_id(msg.param_id)
        canonical = self.copter.resolve_param(pid)
        if canonical is None or self.copter.set_param(pid, msg.param_value) is None:
            return
        event = _ParamChanged(canonical, _NO_INDEX)  # echoed on every link with param_index -1, as ArduPilot
        for listener in list(self.copter.listeners):
            listener(event)  # type: ignore[arg-type]

    # ------------------------------------------------------------------ missions

    def _items(self, mission_type: int) -> list[MissionItem] | None:
        c = self.copter
        if mission_type == M.MAV_MISSION_TYPE_MISSION:
            return c.mission
        if mission_type in (M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY):
            return c.other_items.setdefault(mission_type, [])
        return None

    def _mission_ack(self, msg: Any, result: int, mission_type: int) -> None:
        self.send(
            M.MAVLink_mission_ack_message(msg.get_srcSystem(), msg.get_srcComponent(), result, mission_type)
        )

    def _on_mission_count(self, msg: Any) -> None:
        if not self._for_us(msg):
            return
        mtype = getattr(msg, "mission_type", 0)
        if self._items(mtype) is None:
            self._mission_ack(msg, M.MAV_MISSION_UNSUPPORTED, mtype)
            return
        if msg.count > _MAX_MISSION_ITEMS:
            self._mission_ack(msg, M.MAV_MISSION_NO_SPACE, mtype)
            return
        if msg.count == 0:
            self._store(mtype, [])
            self._mission_ack(msg, M.MAV_MISSION_ACCEPTED, mtype)
            return
        up = self._upload
        if up is not None and (msg.get_srcSystem(), msg.get_srcComponent()) != self._upload_client:
            self._mission_ack(msg, M.MAV_MISSION_DENIED, mtype)  # someone else is uploading
            return
        self._upload = _Upload(mtype, msg.count, self.copter.time_s)
        self._upload_client = (msg.get_srcSystem(), msg.get_srcComponent())
        self._request_item(0)

    def _request_item(self, seq: int) -> None:
        up = self._upload
        assert up is not None
        sysid, compid = self._upload_client
        up.last_request_s = self.copter.time_s
        if up.use_int:
            self.send(M.MAVLink_mission_request_int_message(sysid, compid, seq, up.mission_type))
        else:
            self.send(M.MAVLink_mission_request_message(sysid, compid, seq, up.mission_type))

    def _upload_tick(self, now_s: float) -> None:
        up = self._upload
        assert up is not None
        if now_s - up.last_progress_s > _UPLOAD_TIMEOUT_S:
            self._upload = None
            sysid, compid = self._upload_client
            self.send(
                M.MAVLink_mission_ack_message(
                    sysid, compid, M.MAV_MISSION_OPERATION_CANCELLED, up.mission_type
                )
            )
            return
        if now_s - up.last_request_s >= _UPLOAD_RETRY_S:
            self._request_item(len(up.items))

    def _on_mission_item(self, msg: Any) -> None:
        if not self._for_us(msg):
            return
        is_int = msg.get_type() == "MISSION_ITEM_INT"
        item = _to_item(msg, is_int)
        if item is None:
            return
        mtype = getattr(msg, "mission_type", 0)
        if msg.current == 2 and mtype == 0:
            self._guided_goto(item, msg)
            return
        up = self._upload
        if up is None or mtype != up.mission_type:
            return
        if not is_int:
            up.use_int = False
        if msg.seq != len(up.items):  # ArduPilot: INVALID_SEQUENCE, the upload goes on (re-requested in 1 s)
            self._mission_ack(msg, M.MAV_MISSION_INVALID_SEQUENCE, mtype)
            return
        if (msg.get_srcSystem(), msg.get_srcComponent()) != self._upload_client:
            self._mission_ack(msg, M.MAV_MISSION_DENIED, mtype)
            return
        up.items.append(item)
        up.last_progress_s = self.copter.time_s
        if len(up.items) < up.count:
            self._request_item(len(up.items))
            return
        self._upload = None
        self._store(mtype, up.items)
        self._mission_ack(msg, M.MAV_MISSION_ACCEPTED, mtype)

    def _store(self, mission_type: int, items: list[MissionItem]) -> None:
        c = self.copter
        if mission_type == M.MAV_MISSION_TYPE_MISSION:
            c.set_mission(items)
            if items:
                c._text(6, f"Flight plan received ({len(items)} items)")
        else:
            c.other_items[mission_type] = list(items)

    def _guided_goto(self, item: MissionItem, msg: Any) -> None:
        c = self.copter
        target = c.mission_item_ned(item)
        if c.mode != CopterMode.GUIDED or target is None:
            self._mission_ack(msg, M.MAV_MISSION_ERROR, 0)
            return
        c.set_guided_target(0x0DF8, target, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0)
        self._mission_ack(msg, M.MAV_MISSION_ACCEPTED, 0)

    def _on_mission_request_list(self, msg: Any) -> None:
        if not self._for_us(msg):
            return
        if self._upload is not None:
            self._mission_ack(msg, M.MAV_MISSION_DENIED, getattr(msg, "mission_type", 0))
            return
        mtype = getattr(msg, "mission_type", 0)
        items = self._items(mtype)
        if items is None:
            self._mission_ack(msg, M.MAV_MISSION_UNSUPPORTED, mtype)
            return
        count = max(len(items), 1) if mtype == 0 else len(items)
        self.send(M.MAVLink_mission_count_message(msg.get_srcSystem(), msg.get_srcComponent(), count, mtype))

    def _on_mission_request(self, msg: Any) -> None:
        if not self._for_us(msg):
            return
        if self._upload is not None:
            # our own requests are MISSION_REQUEST(_INT) too, but addressed to the client: this is a download
            self._mission_ack(msg, M.MAV_MISSION_DENIED, getattr(msg, "mission_type", 0))
            return
        mtype = getattr(msg, "mission_type", 0)
        items = self._items(mtype)
        if items is None:
            self._mission_ack(msg, M.MAV_MISSION_UNSUPPORTED, mtype)
            return
        c = self.copter
        if mtype == 0 and msg.seq == 0:
            lat, lon, alt = c.home_geodetic
            item = MissionItem(0, 0, 16, x=round(lat * 1e7), y=round(lon * 1e7), z=alt)
        elif 0 <= msg.seq < len(items):
            item = items[msg.seq]
        else:
            self._mission_ack(msg, M.MAV_MISSION_INVALID_SEQUENCE, mtype)
            return
        current = 1 if (mtype == 0 and msg.seq == c.mission_current) else 0
        dst = (msg.get_srcSystem(), msg.get_srcComponent())
        if msg.get_type() == "MISSION_REQUEST_INT":
            self.send(
                M.MAVLink_mission_item_int_message(
                    *dst,
                    msg.seq,
                    item.frame,
                    item.command,
                    current,
                    item.autocontinue,
                    item.param1,
                    item.param2,
                    item.param3,
                    item.param4,
                    item.x,
                    item.y,
                    item.z,
                    mtype,
                )
            )
        else:
            glob = item.frame in GLOBAL_FRAMES
            self.send(
                M.MAVLink_mission_item_message(
                    *dst,
                    msg.seq,
                    item.frame,
                    item.command,
                    current,
                    item.autocontinue,
                    item.param1,
                    item.param2,
                    item.param3,
                    item.param4,
                    item.x * 1e-7 if glob else float(item.x),
                    item.y * 1e-7 if glob else float(item.y),
                    item.z,
                    mtype,
                )
            )

    def _on_mission_clear_all(self, msg: Any) -> None:
        if not self._for_us(msg):
            return
        if self._upload is not None:
            self._mission_ack(msg, M.MAV_MISSION_ERROR, getattr(msg, "mission_type", 0))
            return
        mtype = getattr(msg, "mission_type", 0)
        if mtype == M.MAV_MISSION_TYPE_ALL:
            for t in (0, 1, 2):
                self._store(t, [])
        elif self._items(mtype) is None:
            self._mission_ack(msg, M.MAV_MISSION_UNSUPPORTED, mtype)
            return
        else:
            self._store(mtype, [])
        self._mission_ack(msg, M.MAV_MISSION_ACCEPTED, mtype)

    def _on_mission_set_current(self, msg: Any) -> None:
        if not self._for_us(msg):
            return
        if not self.copter.set_mission_current(msg.seq):
            self.copter._text(4, f"Mission set current failed: {msg.seq}")

    # ------------------------------------------------------------------ message builders

    @property
    def _time_boot_ms(self) -> int:
        return int(self.copter.time_s * 1000.0) & 0xFFFFFFFF

    def _heartbeat(self) -> Any:
        c = self.copter
        base = (
            M.MAV_MODE_FLAG_STABILIZE_ENABLED
            | M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
            | M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        )
        if c.mode in _GUIDED_LIKE_BASE:
            base |= M.MAV_MODE_FLAG_GUIDED_ENABLED
        if c.armed:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
        status = M.MAV_STATE_ACTIVE if c.armed else M.MAV_STATE_STANDBY
        return M.MAVLink_heartbeat_message(
            M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA, base, int(c.mode), status, 3
        )

    def _sys_status(self) -> Any:
        c = self.copter
        health = _SENSORS
        if not c.ready:
            health &= ~(
                M.MAV_SYS_STATUS_SENSOR_GPS
                | M.MAV_SYS_STATUS_PREARM_CHECK
                | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
            )
        if c._fence_breached:
            health &= ~M.MAV_SYS_STATUS_GEOFENCE
        enabled = _SENSORS if c.armed else _SENSORS & ~M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
        if c.params["FENCE_ENABLE"] < 1:
            enabled &= ~M.MAV_SYS_STATUS_GEOFENCE
        return M.MAVLink_sys_status_message(
            _SENSORS,
            enabled,
            health,
            150,
            int(c.battery_voltage_v * 1000),
            int(c.current_a * 100),
            int(c.battery_remaining_pct),
            0,
            0,
            0,
            0,
            0,
            0,
        )

    def _gps_raw_int(self) -> Any:
        c = self.copter
        lat, lon, alt = _reported_geodetic(c)
        vel = math.hypot(c.vel[0], c.vel[1])
        cog = (math.degrees(math.atan2(c.vel[1], c.vel[0])) % 360.0) if vel > 0.1 else 0.0
        fix = M.GPS_FIX_TYPE_3D_FIX if c.ready else M.GPS_FIX_TYPE_NO_FIX
        return M.MAVLink_gps_raw_int_message(
            int(c.time_s * 1e6),
            fix,
            round(lat * 1e7),
            round(lon * 1e7),
            round(alt * 1000),
            121,
            200,
            int(vel * 100),
            int(cog * 100) % 36000,
            10 if c.ready else 0,
        )

    def _global_position_int(self) -> Any:
        c = self.copter
        lat, lon, alt = _reported_geodetic(c)
        rel = alt - c.home_geodetic_alt_m
        hdg = round(math.degrees(c.yaw_rad) * 100) % 36000
        return M.MAVLink_global_position_int_message(
            self._time_boot_ms,
            round(lat * 1e7),
            round(lon * 1e7),
            round(alt * 1000),
            round(rel * 1000),
            _i16(c.vel[0] * 100),
            _i16(c.vel[1] * 100),
            _i16(c.vel[2] * 100),
            hdg,
        )

    def _local_position_ned(self) -> Any:
        c = self.copter
        n, e, d = c.reported_ned()
        return M.MAVLink_local_position_ned_message(self._time_boot_ms, n, e, d, c.vel[0], c.vel[1], c.vel[2])

    def _attitude(self) -> Any:
        c = self.copter
        return M.MAVLink_attitude_message(
            self._time_boot_ms, c.roll_rad, c.pitch_rad, c.yaw_rad, *c.attitude_rates_rad_s()
        )

    def _vfr_hud(self) -> Any:
        c = self.copter
        _, _, alt = _reported_geodetic(c)
        gs = math.hypot(c.vel[0], c.vel[1])
        heading = round(math.degrees(c.yaw_rad)) % 360
        throttle = 0 if not c.armed else (10 if c.landed else 45)
        return M.MAVLink_vfr_hud_message(gs, gs, heading, throttle, alt, -c.vel[2])

    def _ekf_status_report(self) -> Any:
        c = self.copter
        flags = EKF_FLAGS_READY if c.ready else EKF_FLAGS_NOT_READY
        return M.MAVLink_ekf_status_report_message(flags, 0.02, 0.03, 0.02, 0.01, 0.0, 0.0)

    def _home_position(self) -> Any:
        c = self.copter
        lat, lon, alt = c.home_geodetic
        n, e, d = c.home_ned_m
        return M.MAVLink_home_position_message(
            round(lat * 1e7),
            round(lon * 1e7),
            round(alt * 1000),
            n,
            e,
            d,
            [1.0, 0.0, 0.0, 0.0],
            0.0,
            0.0,
            0.0,
            int(c.time_s * 1e6),
        )

    def _battery_status(self) -> Any:
        c = self.copter
        cells = [int(c.battery_voltage_v * 1000)] + [65535] * 9
        consumed_mah = int((100.0 - c.battery_remaining_pct) / 100.0 * 3300)
        return M.MAVLink_battery_status_message(
            0,
            M.MAV_BATTERY_FUNCTION_UNKNOWN,
            M.MAV_BATTERY_TYPE_UNKNOWN,
            32767,
            cells,
            int(c.current_a * 100),
            consumed_mah,
            -1,
            int(c.battery_remaining_pct),
        )

    def _mission_current(self) -> Any:
        c = self.copter
        total = max(len(c.mission) - 1, 0)
        return M.MAVLink_mission_current_message(c.mission_current, total)

    def _system_time(self) -> Any:
        return M.MAVLink_system_time_message(0, self._time_boot_ms)

    def _extended_sys_state(self) -> Any:
        c = self.copter
        landed = M.MAV_LANDED_STATE_ON_GROUND if c.landed else M.MAV_LANDED_STATE_IN_AIR
        return M.MAVLink_extended_sys_state_message(M.MAV_VTOL_STATE_UNDEFINED, landed)

    def _autopilot_version(self) -> Any:
        c = self.copter
        return M.MAVLink_autopilot_version_message(
            _CAPABILITIES,
            FLIGHT_SW_VERSION,
            0,
            0,
            0,
            b"\0" * 8,
            b"\0" * 8,
            b"\0" * 8,
            0,
            0,
            0x53494D00 + c.sysid,
        )


class _ParamChanged:
    """Internal event: a parameter changed (every link echoes PARAM_VALUE)."""

    def __init__(self, name: str, index: int) -> None:
        self.name = name
        self.index = index


def _lead_position(msg: Any) -> LeadPosition:
    return LeadPosition(
        msg.time_boot_ms, msg.lat, msg.lon, msg.alt, msg.relative_alt, msg.vx, msg.vy, msg.vz, msg.hdg
    )


def _param_id(raw: Any) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\0", 1)[0].strip()


def _i16(value: float) -> int:
    if not math.isfinite(value):
        return 0
    return max(-32768, min(32767, round(value)))


def _reported_geodetic(c: SimCopter) -> tuple[float, float, float]:
    """Geodetic reported position, cached per simulated instant (the conversion is not cheap)."""
    cache = c._geo_cache
    if cache is not None and cache[0] == c.time_s:
        return cache[1]
    value = c.frame.to_geodetic(*c.reported_ned())
    c._geo_cache = (c.time_s, value)
    return value


def _to_item(msg: Any, is_int: bool) -> MissionItem | None:
    vals = (msg.param1, msg.param2, msg.param3, msg.param4, msg.z)
    if not all(math.isfinite(v) for v in vals):
        return None
    if is_int:
        x, y = int(msg.x), int(msg.y)
    else:
        if not (math.isfinite(msg.x) and math.isfinite(msg.y)):
            return None
        if msg.frame in GLOBAL_FRAMES:
            x, y = round(msg.x * 1e7), round(msg.y * 1e7)
        else:
            x, y = round(msg.x), round(msg.y)
    return MissionItem(
        msg.seq,
        msg.frame,
        msg.command,
        msg.param1,
        msg.param2,
        msg.param3,
        msg.param4,
        x,
        y,
        msg.z,
        msg.autocontinue,
    )


__all__ = ["STREAM_GROUPS", "MavlinkEndpoint"]
