"""The telemetry the simulated copter sends, one builder per MAVLink message, from the copter's state as
ArduCopter fills it (``GCS_MAVLINK_Copter``): no endpoint state, so every link sends the same."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as M

from swarm_follow.sim.copter import SimCopter
from swarm_follow.sim.state import CopterMode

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


def time_boot_ms(c: SimCopter) -> int:
    return int(c.time_s * 1000.0) & 0xFFFFFFFF


def heartbeat(c: SimCopter) -> Any:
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


def sys_status(c: SimCopter) -> Any:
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


def gps_raw_int(c: SimCopter) -> Any:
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


def global_position_int(c: SimCopter) -> Any:
    lat, lon, alt = _reported_geodetic(c)
    rel = alt - c.home_geodetic_alt_m
    hdg = round(math.degrees(c.yaw_rad) * 100) % 36000
    return M.MAVLink_global_position_int_message(
        time_boot_ms(c),
        round(lat * 1e7),
        round(lon * 1e7),
        round(alt * 1000),
        round(rel * 1000),
        _i16(c.vel[0] * 100),
        _i16(c.vel[1] * 100),
        _i16(c.vel[2] * 100),
        hdg,
    )


def local_position_ned(c: SimCopter) -> Any:
    n, e, d = c.reported_ned()
    return M.MAVLink_local_position_ned_message(time_boot_ms(c), n, e, d, c.vel[0], c.vel[1], c.vel[2])


def attitude(c: SimCopter) -> Any:
    return M.MAVLink_attitude_message(
        time_boot_ms(c), c.roll_rad, c.pitch_rad, c.yaw_rad, *c.attitude_rates_rad_s()
    )


def vfr_hud(c: SimCopter) -> Any:
    _, _, alt = _reported_geodetic(c)
    gs = math.hypot(c.vel[0], c.vel[1])
    heading = round(math.degrees(c.yaw_rad)) % 360
    throttle = 0 if not c.armed else (10 if c.landed else 45)
    return M.MAVLink_vfr_hud_message(gs, gs, heading, throttle, alt, -c.vel[2])


def ekf_status_report(c: SimCopter) -> Any:
    flags = EKF_FLAGS_READY if c.ready else EKF_FLAGS_NOT_READY
    return M.MAVLink_ekf_status_report_message(flags, 0.02, 0.03, 0.02, 0.01, 0.0, 0.0)


def home_position(c: SimCopter) -> Any:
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


def battery_status(c: SimCopter) -> Any:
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


def mission_current(c: SimCopter) -> Any:
    total = max(len(c.mission) - 1, 0)
    return M.MAVLink_mission_current_message(c.mission_current, total)


def system_time(c: SimCopter) -> Any:
    return M.MAVLink_system_time_message(0, time_boot_ms(c))


def extended_sys_state(c: SimCopter) -> Any:
    # in ArduCopter's order (GCS_MAVLINK_Copter::landed_state): on the ground, landing, taking off, in air
    if c.landed:
        landed = M.MAV_LANDED_STATE_ON_GROUND
    elif c.is_landing:
        landed = M.MAV_LANDED_STATE_LANDING
    elif c.is_taking_off:
        landed = M.MAV_LANDED_STATE_TAKEOFF
    else:
        landed = M.MAV_LANDED_STATE_IN_AIR
    return M.MAVLink_extended_sys_state_message(M.MAV_VTOL_STATE_UNDEFINED, landed)


def autopilot_version(c: SimCopter) -> Any:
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


BUILDERS: dict[str, Callable[[SimCopter], Any]] = {
    "HEARTBEAT": heartbeat,
    "SYS_STATUS": sys_status,
    "GPS_RAW_INT": gps_raw_int,
    "GLOBAL_POSITION_INT": global_position_int,
    "LOCAL_POSITION_NED": local_position_ned,
    "ATTITUDE": attitude,
    "VFR_HUD": vfr_hud,
    "EKF_STATUS_REPORT": ekf_status_report,
    "HOME_POSITION": home_position,
    "BATTERY_STATUS": battery_status,
    "MISSION_CURRENT": mission_current,
    "SYSTEM_TIME": system_time,
    "EXTENDED_SYS_STATE": extended_sys_state,
    "AUTOPILOT_VERSION": autopilot_version,
}
"""Message name → its builder: what a stream, REQUEST_MESSAGE or SET_MESSAGE_INTERVAL can send."""
