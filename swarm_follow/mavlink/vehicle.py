"""The `Vehicle` API: one ArduCopter over a :class:`~swarm_follow.mavlink.link.MavlinkLink`, units in names.

Usage::

    async with Vehicle.connect("tcp:127.0.0.1:5760") as vehicle:      # or a ByteStream
        await vehicle.wait_ready(timeout_s=60)
        await vehicle.set_mode("GUIDED")
        await vehicle.arm()
        await vehicle.takeoff(20.0)
        await vehicle.wait_altitude(20.0, tolerance_m=1.0, timeout_s=30)
        vehicle.send_velocity_ned(5.0, 0.0, 0.0, yaw_rad=0.0)      # re-send faster than GUID_TIMEOUT (3 s)
        async for pos in vehicle.positions(): ...

Commands are COMMAND_LONG with ACK, retried on silence (:class:`CommandTimeout` when all attempts go
unanswered). A refused command raises one :class:`CommandRefused` naming the command and ArduPilot's
MAV_RESULT, with the STATUSTEXT the vehicle sent about it (ArduPilot explains PreArm failures that way,
sometimes just after the ACK, so a refusal waits a moment for it). Everything raises a :class:`VehicleError`.

Guided targets use SET_POSITION_TARGET_GLOBAL_INT in ``MAV_FRAME_GLOBAL_RELATIVE_ALT_INT`` (6). Its
``type_mask`` bits *ignore* fields: bits 0–2 position, 3–5 velocity, 6–8 acceleration, 10 yaw, 11 yaw rate.
Velocity + yaw is ``0x09C7`` (position, accel and yaw rate ignored); position + yaw is ``0x09F8`` (velocity,
accel and yaw rate ignored). Yaw is always sent: when both yaw fields are ignored ArduCopter falls back to
WP_YAW_BEHAVIOR and turns the nose by itself. Velocity is earth-frame NED (m/s), yaw a compass angle
(rad, 0 = north, clockwise). ArduCopter drops a velocity target after GUID_TIMEOUT (3 s): re-send at ≥ 1 Hz.

Readiness (:meth:`Vehicle.wait_ready`) follows ArduPilot's autotest: a HEARTBEAT, GPS 3D fix, the EKF
flags ATTITUDE, VEL_H, VEL_V, POS_H_REL, PRED_POS_H_REL, POS_H_ABS, POS_V_ABS, PRED_POS_H_ABS (and no
GPS-glitch/accel-error/constant-position flag), HOME_POSITION received, and the SYS_STATUS pre-arm check
bit healthy when the vehicle reports it.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
from collections.abc import AsyncGenerator, AsyncIterator, Sequence
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from swarm_follow.core.geo import GeoError, euler_yaw_rate_rad_s, wrap_pi_mod
from swarm_follow.mavlink.connection import ByteStream
from swarm_follow.mavlink.connstr import DEFAULT_BAUD, ConnectionSpec, open_connection
from swarm_follow.mavlink.link import (
    GCS_SYSTEM_ID,
    MAV_COMP_ID_MISSIONPLANNER,
    CommandRefused,
    CommandTimeout,
    LinkClosed,
    MavlinkLink,
    MissionError,
    MissionItem,
    NoVehicle,
    ParamError,
    VehicleError,
    VehicleTimeout,
    command_name,
    result_name,
)

__all__ = [
    "COPTER_MODES",
    "CommandRefused",
    "CommandTimeout",
    "Home",
    "LinkClosed",
    "MissionError",
    "MissionItem",
    "NoVehicle",
    "NotReady",
    "ParamError",
    "Position",
    "Readiness",
    "Vehicle",
    "VehicleError",
    "VehicleTimeout",
]

COPTER_MODES: dict[str, int] = {
    entry.name.removeprefix("COPTER_MODE_"): number
    for number, entry in mavlink.enums["COPTER_MODE"].items()
    if entry.name != "COPTER_MODE_ENUM_END"
}
"""ArduCopter flight modes: name → HEARTBEAT.custom_mode, from the dialect's COPTER_MODE enum."""
_MODE_NAMES = {number: name for name, number in COPTER_MODES.items()}

TYPE_MASK_VELOCITY_YAW = 0x09C7
TYPE_MASK_VELOCITY_ACCEL_YAW = 0x0807
"""SET_POSITION_TARGET type_mask: use velocity, acceleration and yaw (ignore position, yaw rate); ArduCopter
flies it as a velocity + acceleration target (GUIDED ``set_velaccel``), with the same GUID_TIMEOUT."""
"""SET_POSITION_TARGET type_mask: use velocity and yaw (ignore position, acceleration, yaw rate)."""
TYPE_MASK_POSITION_YAW = 0x09F8
"""SET_POSITION_TARGET type_mask: use position and yaw (ignore velocity, acceleration, yaw rate)."""

EKF_REQUIRED_FLAGS = (
    mavlink.EKF_ATTITUDE
    | mavlink.EKF_VELOCITY_HORIZ
    | mavlink.EKF_VELOCITY_VERT
    | mavlink.EKF_POS_HORIZ_REL
    | mavlink.EKF_PRED_POS_HORIZ_REL
    | mavlink.EKF_POS_HORIZ_ABS
    | mavlink.EKF_POS_VERT_ABS
    | mavlink.EKF_PRED_POS_HORIZ_ABS
)
"""EKF_STATUS_REPORT flags ArduPilot's autotest waits for before arming."""
EKF_BAD_FLAGS = mavlink.EKF_CONST_POS_MODE | mavlink.EKF_GPS_GLITCHING | mavlink.EKF_UNINITIALIZED
"""EKF_STATUS_REPORT flags that mean the estimate must not be used to fly."""
_EKF_FLAG_NAMES = {
    mavlink.EKF_ATTITUDE: "ATTITUDE",
    mavlink.EKF_VELOCITY_HORIZ: "VEL_H",
    mavlink.EKF_VELOCITY_VERT: "VEL_V",
    mavlink.EKF_POS_HORIZ_REL: "POS_H_REL",
    mavlink.EKF_PRED_POS_HORIZ_REL: "PRED_POS_H_REL",
    mavlink.EKF_POS_HORIZ_ABS: "POS_H_ABS",
    mavlink.EKF_POS_VERT_ABS: "POS_V_ABS",
    mavlink.EKF_PRED_POS_HORIZ_ABS: "PRED_POS_H_ABS",
    mavlink.EKF_CONST_POS_MODE: "CONST_POS_MODE",
    mavlink.EKF_GPS_GLITCHING: "GPS_GLITCHING",
    mavlink.EKF_UNINITIALIZED: "UNINITIALIZED",
}

STREAM_MESSAGES = (
    "GLOBAL_POSITION_INT",
    "ATTITUDE",
    "SYS_STATUS",
    "GPS_RAW_INT",
    "EKF_STATUS_REPORT",
    "HOME_POSITION",
    "LOCAL_POSITION_NED",
    "VFR_HUD",
    "BATTERY_STATUS",
)
"""Messages :meth:`Vehicle.request_streams` asks for with MAV_CMD_SET_MESSAGE_INTERVAL."""

_ARM_FORCE_MAGIC = 21196
_EARTH_RADIUS_M = 6378137.0


class NotReady(VehicleTimeout):
    """:meth:`Vehicle.wait_ready` timed out; the message lists what was still missing."""

    def __init__(self, timeout_s: float, missing: Sequence[str]) -> None:
        super().__init__(f"vehicle not ready after {timeout_s:g} s: {'; '.join(missing)}")
        self.missing = list(missing)
        """The readiness checks that had not passed."""


def mode_number(mode: str | int) -> int:
    """The ArduCopter custom mode of a name (case-insensitive) or number. ``ValueError`` if unknown."""
    if isinstance(mode, bool):
        raise ValueError(f"unknown Copter mode {mode!r}")
    if isinstance(mode, int):
        if mode not in _MODE_NAMES:
            raise ValueError(f"unknown Copter mode number {mode}")
        return mode
    number = COPTER_MODES.get(mode.strip().upper())
    if number is None:
        raise ValueError(f"unknown Copter mode {mode!r} (known: {', '.join(COPTER_MODES)})")
    return number


def mode_name(number: int) -> str:
    """The ArduCopter mode name of a custom mode number (``MODE_<n>`` if unknown)."""
    return _MODE_NAMES.get(number, f"MODE_{number}")


def _check_finite(**values: float) -> None:
    bad = {k: v for k, v in values.items() if not math.isfinite(v)}
    if bad:
        raise ValueError(f"non-finite value(s) refused: {', '.join(f'{k}={v!r}' for k, v in bad.items())}")


def horizontal_distance_m(lat1_deg: float, lon1_deg: float, lat2_deg: float, lon2_deg: float) -> float:
    """Flat-earth (equirectangular) distance, ample for arrival checks within a few km."""
    lat_mid_rad = math.radians(0.5 * (lat1_deg + lat2_deg))
    north_m = math.radians(lat2_deg - lat1_deg) * _EARTH_RADIUS_M
    east_m = math.radians(lon2_deg - lon1_deg) * _EARTH_RADIUS_M * math.cos(lat_mid_rad)
    return math.hypot(north_m, east_m)


def _has_fix(msg: Any) -> bool:
    """A GLOBAL_POSITION_INT carries a position (ArduPilot's "none yet" is lat = lon = 0, as AP_Follow reads it)."""
    return not (msg.lat == 0 and msg.lon == 0)


ATTITUDE_MAX_AGE_S = 1.0
"""An ATTITUDE older than this no longer gives the heading rate (:attr:`Vehicle.heading_rate_rad_s`)."""


class HeadingRateFilter:
    """The heading's own rate where no attitude rates arrive: a finite difference of successive headings
    (unwrapped), low-pass filtered, on the vehicle's clock.

    ``ψ̇_k = ψ̇_{k−1} + α (Δψ/Δt − ψ̇_{k−1})`` with ``α = Δt / (τ + Δt)``. Samples closer than 10 ms (a
    repeated message) or older than the last are skipped; after a gap longer than ``max_gap_s`` the filter
    starts again (the first difference after it is taken as is)."""

    def __init__(self, time_constant_s: float = 0.2, max_gap_s: float = 1.0) -> None:
        self.time_constant_s = time_constant_s
        self.max_gap_s = max_gap_s
        self._last: tuple[float, float] | None = None
        self.rate_rad_s: float | None = None
        """The filtered heading rate (rad/s, clockwise positive); None before two samples."""

    def update(self, time_s: float, heading_rad: float) -> float | None:
        """Take a heading sample at ``time_s`` (vehicle clock, s); returns the filtered rate."""
        if not (math.isfinite(time_s) and math.isfinite(heading_rad)):
            return self.rate_rad_s
        if self._last is not None:
            dt_s = time_s - self._last[0]
            if dt_s < 0.01:
                return self.rate_rad_s
            if dt_s > self.max_gap_s:
                self.rate_rad_s = None
            else:
                delta = wrap_pi_mod(heading_rad - self._last[1])
                raw = delta / dt_s
                if self.rate_rad_s is None:
                    self.rate_rad_s = raw
                else:
                    alpha = dt_s / (self.time_constant_s + dt_s)
                    self.rate_rad_s += alpha * (raw - self.rate_rad_s)
        self._last = (time_s, heading_rad)
        return self.rate_rad_s


@dataclass(frozen=True)
class Position:
    """The vehicle's fused position and velocity (GLOBAL_POSITION_INT)."""

    lat_deg: float
    lon_deg: float
    alt_rel_m: float
    """Altitude above home (m)."""
    alt_amsl_m: float
    """Altitude above mean sea level (m)."""
    vel_n_m_s: float
    vel_e_m_s: float
    vel_d_m_s: float
    heading_rad: float
    """Compass heading (rad, 0 = north, clockwise, in [0, 2π)); NaN when the vehicle does not know it."""
    time_boot_ms: int
    """The vehicle's clock at the sample."""
    received_s: float
    """Loop-clock time the message arrived."""

    @classmethod
    def from_message(cls, msg: Any, received_s: float) -> Position:
        heading_rad = math.nan if msg.hdg == 65535 else math.radians(msg.hdg / 100.0)
        return cls(
            lat_deg=msg.lat * 1e-7,
            lon_deg=msg.lon * 1e-7,
            alt_rel_m=msg.relative_alt * 1e-3,
            alt_amsl_m=msg.alt * 1e-3,
            vel_n_m_s=msg.vx * 0.01,
            vel_e_m_s=msg.vy * 0.01,
            vel_d_m_s=msg.vz * 0.01,
            heading_rad=heading_rad,
            time_boot_ms=int(msg.time_boot_ms),
            received_s=received_s,
        )


@dataclass(frozen=True)
class Home:
    """The vehicle's home (HOME_POSITION)."""

    lat_deg: float
    lon_deg: float
    alt_amsl_m: float


@dataclass(frozen=True)
class Readiness:
    """The pre-arm readiness checks (see the module docstring) at one moment."""

    heartbeat: bool
    gps_fix_type: int
    ekf_flags: int | None
    home: bool
    prearm_ok: bool | None
    """SYS_STATUS pre-arm check bit: ``None`` when SYS_STATUS does not report it."""

    def missing(self, *, require_prearm: bool = True) -> list[str]:
        """What is not ready yet, as short readable phrases (empty when ready)."""
        out: list[str] = []
        if not self.heartbeat:
            out.append("no HEARTBEAT")
        if self.gps_fix_type < mavlink.GPS_FIX_TYPE_3D_FIX:
            out.append(f"no GPS 3D fix (fix type {self.gps_fix_type})")
        if self.ekf_flags is None:
            out.append("no EKF_STATUS_REPORT")
        else:
            lacking = [
                n
                for bit, n in _EKF_FLAG_NAMES.items()
                if bit & EKF_REQUIRED_FLAGS and not self.ekf_flags & bit
            ]
            bad = [n for bit, n in _EKF_FLAG_NAMES.items() if bit & EKF_BAD_FLAGS and self.ekf_flags & bit]
            if lacking:
                out.append(f"EKF flags missing {'|'.join(lacking)}")
            if bad:
                out.append(f"EKF flags set {'|'.join(bad)}")
        if not self.home:
            out.append("no HOME_POSITION")
        if require_prearm and self.prearm_ok is False:
            out.append("SYS_STATUS pre-arm checks failing")
        return out


class Vehicle:
    """One ArduCopter (see the module docstring). Build with :meth:`connect`, or over a running link."""

    def __init__(self, link: MavlinkLink) -> None:
        self.link = link
        """The MAVLink link under this vehicle."""
        self._statustexts: list[tuple[float, int, str]] = []
        link.on("STATUSTEXT", self._on_statustext)
        self._heading_filter = HeadingRateFilter()
        link.on("GLOBAL_POSITION_INT", self._on_global_position)

    # ------------------------------------------------------------------------------------------ connect
    @classmethod
    @contextlib.asynccontextmanager
    async def connect(
        cls,
        conn: str | ConnectionSpec | ByteStream,
        *,
        baud: int = DEFAULT_BAUD,
        target_system: int | None = None,
        source_system: int = GCS_SYSTEM_ID,
        source_component: int = MAV_COMP_ID_MISSIONPLANNER,
        connect_timeout_s: float = 10.0,
        heartbeat_timeout_s: float | None = 10.0,
        stream_rate_hz: float | None = 10.0,
    ) -> AsyncIterator[Vehicle]:
        """Open ``conn`` (connection string, parsed spec or byte stream), run the link, yield the vehicle.

        Waits for the vehicle's first HEARTBEAT (unless ``heartbeat_timeout_s`` is ``None``) and asks for
        telemetry at ``stream_rate_hz`` (unless ``None``). On exit the link stops and the stream closes.
        """
        if isinstance(conn, str | ConnectionSpec):
            stream = await open_connection(conn, baud=baud, connect_timeout_s=connect_timeout_s)
        else:
            stream = conn
        link = MavlinkLink(
            stream,
            source_system=source_system,
            source_component=source_component,
            target_system=target_system,
        )
        runner = asyncio.create_task(link.run(), name="mavlink-link")
        try:
            vehicle = cls(link)
            if heartbeat_timeout_s is not None:
                await vehicle.wait_heartbeat(heartbeat_timeout_s)
                if stream_rate_hz is not None:
                    await vehicle.request_streams(stream_rate_hz)
            yield vehicle
        finally:
            link.close()
            runner.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await runner

    # ------------------------------------------------------------------------------------------- state
    def _now_s(self) -> float:
        return asyncio.get_running_loop().time()

    def _on_statustext(self, msg: Any) -> None:
        self._statustexts.append((self._now_s(), int(msg.severity), str(msg.text)))
        del self._statustexts[:-32]

    def _on_global_position(self, msg: Any) -> None:
        if msg.hdg != 65535:
            self._heading_filter.update(msg.time_boot_ms / 1000.0, math.radians(msg.hdg / 100.0))

    @property
    def system_id(self) -> int | None:
        """The vehicle's MAVLink system id (``None`` before its first HEARTBEAT)."""
        return self.link.target_system if self.link.target_component is not None else None

    @property
    def heartbeat_age_s(self) -> float:
        """Seconds since the vehicle's latest HEARTBEAT (``inf`` before the first)."""
        return self.link.heartbeat_age_s

    @property
    def armed(self) -> bool:
        """Whether the latest HEARTBEAT says armed (False before any)."""
        hb = self.link.last("HEARTBEAT")
        return hb is not None and bool(hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def mode_number(self) -> int | None:
        """The ArduCopter custom mode from the latest HEARTBEAT."""
        hb = self.link.last("HEARTBEAT")
        return int(hb.custom_mode) if hb is not None else None

    @property
    def mode_name(self) -> str | None:
        """The flight mode's name (``GUIDED``, ``LAND``, ...) from the latest HEARTBEAT."""
        number = self.mode_number
        return mode_name(number) if number is not None else None

    @property
    def position(self) -> Position | None:
        """The latest GLOBAL_POSITION_INT as a :class:`Position`; None before the first one, and while the
        vehicle has no position yet (ArduPilot sends lat = lon = 0 then: SITL does for its first seconds)."""
        got = self.link.last_received("GLOBAL_POSITION_INT")
        if got is None or not _has_fix(got.msg):
            return None
        return Position.from_message(got.msg, got.received_s)

    @property
    def heading_rate_rad_s(self) -> float:
        """The rate of the vehicle's heading (rad/s, clockwise seen from above).

        From the latest ATTITUDE (if younger than :data:`ATTITUDE_MAX_AGE_S`): the Euler rate
        ψ̇ = (q sinφ + r cosφ) / cosθ (:func:`swarm_follow.core.geo.euler_yaw_rate_rad_s`). Its ``yawspeed`` is the
        body-frame rate r, which differs from ψ̇ whenever the copter is tilted and its tilt changes (by up to
        0.11 rad/s at a zigzag corner on SITL). Without attitude rates, the filtered derivative of
        GLOBAL_POSITION_INT's heading (:class:`HeadingRateFilter`); 0 before either."""
        got = self.link.last_received("ATTITUDE")
        if got is not None and self._now_s() - got.received_s <= ATTITUDE_MAX_AGE_S:
            att = got.msg
            try:
                return euler_yaw_rate_rad_s(
                    float(att.roll), float(att.pitch), float(att.pitchspeed), float(att.yawspeed)
                )
            except GeoError:  # a non-finite sample: fall through to the heading's own derivative
                pass
        rate = self._heading_filter.rate_rad_s
        return 0.0 if rate is None else rate

    @property
    def home(self) -> Home | None:
        """The latest HOME_POSITION."""
        msg = self.link.last("HOME_POSITION")
        if msg is None:
            return None
        return Home(msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)

    @property
    def gps_fix_type(self) -> int:
        """GPS_RAW_INT fix type (0 before any; 3 = 3D fix)."""
        msg = self.link.last("GPS_RAW_INT")
        return int(msg.fix_type) if msg is not None else 0

    @property
    def satellites(self) -> int | None:
        """Satellites visible (GPS_RAW_INT; ``None`` when unknown)."""
        msg = self.link.last("GPS_RAW_INT")
        return None if msg is None or msg.satellites_visible == 255 else int(msg.satellites_visible)

    @property
    def battery_pct(self) -> float | None:
        """Remaining battery (%) from BATTERY_STATUS or SYS_STATUS; ``None`` when unknown."""
        for msg_type in ("BATTERY_STATUS", "SYS_STATUS"):
            msg = self.link.last(msg_type)
            if msg is not None and msg.battery_remaining >= 0:
                return float(msg.battery_remaining)
        return None

    @property
    def ekf_flags(self) -> int | None:
        """EKF_STATUS_REPORT flags (``None`` before any report)."""
        msg = self.link.last("EKF_STATUS_REPORT")
        return int(msg.flags) if msg is not None else None

    @property
    def ekf_ok(self) -> bool:
        """All required EKF flags set and no bad one."""
        flags = self.ekf_flags
        return (
            flags is not None
            and flags & EKF_REQUIRED_FLAGS == EKF_REQUIRED_FLAGS
            and not flags & EKF_BAD_FLAGS
        )

    @property
    def last_statustext(self) -> str | None:
        """The text of the latest STATUSTEXT."""
        return self._statustexts[-1][2] if self._statustexts else None

    def readiness(self) -> Readiness:
        """The readiness checks as of now."""
        sys_status = self.link.last("SYS_STATUS")
        prearm: bool | None = None
        bit = mavlink.MAV_SYS_STATUS_PREARM_CHECK
        if sys_status is not None and sys_status.onboard_control_sensors_present & bit:
            prearm = bool(sys_status.onboard_control_sensors_health & bit)
        return Readiness(
            heartbeat=self.link.last("HEARTBEAT") is not None,
            gps_fix_type=self.gps_fix_type,
            ekf_flags=self.ekf_flags,
            home=self.link.last("HOME_POSITION") is not None,
            prearm_ok=prearm,
        )

    # ------------------------------------------------------------------------------------- telemetry
    async def positions(self) -> AsyncGenerator[Position, None]:
        """Every further GLOBAL_POSITION_INT with a position as a :class:`Position` (raises
        :class:`LinkClosed` at the end)."""
        async for msg in self.link.messages("GLOBAL_POSITION_INT"):
            if _has_fix(msg):
                yield Position.from_message(msg, self._now_s())

    async def wait_heartbeat(self, timeout_s: float = 10.0) -> Any:
        """Wait for a vehicle HEARTBEAT (the first one fixes the target); returns the latest HEARTBEAT."""
        if self.link.target_component is None:
            await self.link.wait_target(timeout_s)
            hb = self.link.last("HEARTBEAT")
        else:
            hb = await self.link.wait_for("HEARTBEAT", timeout_s=timeout_s)
        return hb

    async def request_streams(self, rate_hz: float = 10.0) -> dict[str, str]:
        """Ask for telemetry: REQUEST_DATA_STREAM (all streams) and MAV_CMD_SET_MESSAGE_INTERVAL.

        HOME_POSITION is asked for at most 1 Hz. Returns each message's MAV_RESULT name (or
        ``"no answer"``); an unsupported message does not raise.
        """
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"rate_hz must be a positive number, got {rate_hz!r}")
        ts, tc = await self.link.wait_target(10.0)
        stream_rate_hz = min(max(1, round(rate_hz)), 0xFFFF)  # an integer field: 0 would stop the streams
        self.link.send(
            mavlink.MAVLink_request_data_stream_message(
                ts, tc, mavlink.MAV_DATA_STREAM_ALL, stream_rate_hz, 1
            )
        )
        results: dict[str, str] = {}
        for name in STREAM_MESSAGES:
            msg_rate_hz = min(rate_hz, 1.0) if name == "HOME_POSITION" else rate_hz
            msg_id = getattr(mavlink, f"MAVLINK_MSG_ID_{name}")
            try:
                result = await self.link.command_long(
                    mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / msg_rate_hz, retries=2, timeout_s=0.5
                )
                results[name] = result_name(result)
            except CommandTimeout:
                results[name] = "no answer"
        return results

    async def wait_ready(self, timeout_s: float = 60.0, *, require_prearm: bool = True) -> None:
        """Wait until the readiness checks pass; raises :class:`NotReady` listing what is missing.

        While HOME_POSITION is missing it is requested (MAV_CMD_REQUEST_MESSAGE) every 2 s.
        """
        loop = asyncio.get_running_loop()
        deadline_s = loop.time() + timeout_s
        next_home_request_s = loop.time()
        while True:
            missing = self.readiness().missing(require_prearm=require_prearm)
            if not missing:
                return
            now_s = loop.time()
            if now_s >= deadline_s:
                raise NotReady(timeout_s, missing)
            if self.link.last("HOME_POSITION") is None and now_s >= next_home_request_s and self.system_id:
                next_home_request_s = now_s + 2.0
                self.link.send_message(
                    "COMMAND_LONG",
                    command=mavlink.MAV_CMD_REQUEST_MESSAGE,
                    confirmation=0,
                    param1=mavlink.MAVLINK_MSG_ID_HOME_POSITION,
                    param2=0, param3=0, param4=0, param5=0, param6=0, param7=0,
                )  # fmt: skip
            await asyncio.sleep(min(0.25, max(deadline_s - now_s, 0.0)))

    # -------------------------------------------------------------------------------------- commands
    async def command(self, command: int, *params: float, retries: int = 3, timeout_s: float = 1.0) -> None:
        """Send a COMMAND_LONG; raise :class:`CommandRefused` unless ACCEPTED, :class:`CommandTimeout` on silence."""
        sent_s = self._now_s()
        result = await self.link.command_long(command, *params, retries=retries, timeout_s=timeout_s)
        if result != mavlink.MAV_RESULT_ACCEPTED:
            raise CommandRefused(command_name(command), result_name(result), await self._explanation(sent_s))

    async def _explanation(self, since_s: float, wait_s: float = 0.3) -> str | None:
        """The latest STATUSTEXT since ``since_s``; waits up to ``wait_s`` for one when there is none yet."""
        texts = [t for t in self._statustexts if t[0] >= since_s]
        if not texts:
            with contextlib.suppress(VehicleTimeout, LinkClosed):
                msg = await self.link.wait_for("STATUSTEXT", timeout_s=wait_s)
                return str(msg.text)
            return None
        warnings = [t for t in texts if t[1] <= mavlink.MAV_SEVERITY_WARNING]
        return (warnings or texts)[-1][2]

    async def _wait_heartbeat_where(self, what: str, predicate: Any, timeout_s: float) -> None:
        hb = self.link.last("HEARTBEAT")
        if hb is not None and predicate(hb):
            return
        try:
            await self.link.wait_for("HEARTBEAT", predicate, timeout_s=timeout_s)
        except VehicleTimeout:
            raise VehicleTimeout(f"{what} not confirmed by HEARTBEAT within {timeout_s:g} s") from None

    async def set_mode(self, mode: str | int, *, timeout_s: float = 3.0) -> None:
        """Change flight mode (name or number) and wait until HEARTBEAT shows it.

        MAV_CMD_DO_SET_MODE with ACK first; if the vehicle does not support that command (or stays
        silent), the SET_MODE message, re-sent each second until HEARTBEAT confirms.
        """
        number = mode_number(mode)
        name = mode_name(number)
        try:
            result: int | None = await self.link.command_long(
                mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, number, retries=2
            )
        except CommandTimeout:
            result = None
        if result == mavlink.MAV_RESULT_ACCEPTED:
            await self._wait_heartbeat_where(f"mode {name}", lambda hb: hb.custom_mode == number, timeout_s)
            return
        if result is not None and result != mavlink.MAV_RESULT_UNSUPPORTED:
            raise CommandRefused(
                f"{command_name(mavlink.MAV_CMD_DO_SET_MODE)}({name})",
                result_name(result),
                await self._explanation(self._now_s() - 1.0),
            )
        loop = asyncio.get_running_loop()
        deadline_s = loop.time() + timeout_s
        while True:
            self.link.send_message(
                "SET_MODE", base_mode=mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom_mode=number
            )
            remaining_s = deadline_s - loop.time()
            try:
                await self._wait_heartbeat_where(
                    f"mode {name}", lambda hb: hb.custom_mode == number, min(1.0, max(remaining_s, 0.0))
                )
                return
            except VehicleTimeout:
                if loop.time() >= deadline_s:
                    raise VehicleTimeout(
                        f"mode {name} (SET_MODE) not confirmed by HEARTBEAT within {timeout_s:g} s"
                    ) from None

    async def arm(self, *, force: bool = False, timeout_s: float = 3.0) -> None:
        """Arm (``force`` skips the pre-arm checks) and wait until HEARTBEAT shows it armed."""
        await self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, _ARM_FORCE_MAGIC if force else 0)
        await self._wait_heartbeat_where("arming", lambda hb: hb.base_mode & 128, timeout_s)

    async def disarm(self, *, force: bool = False, timeout_s: float = 3.0) -> None:
        """Disarm (``force``: even in flight, the motors stop) and wait until HEARTBEAT shows it."""
        await self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, _ARM_FORCE_MAGIC if force else 0)
        await self._wait_heartbeat_where("disarming", lambda hb: not hb.base_mode & 128, timeout_s)

    async def takeoff(self, alt_m: float) -> None:
        """MAV_CMD_NAV_TAKEOFF to ``alt_m`` above home (needs GUIDED and armed; does not wait)."""
        _check_finite(alt_m=alt_m)
        if alt_m <= 0:
            raise ValueError(f"take-off altitude must be positive, got {alt_m} m")
        await self.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, 0, 0, alt_m)

    async def wait_altitude(
        self, alt_m: float, tolerance_m: float = 0.5, timeout_s: float = 30.0
    ) -> Position:
        """Wait until the altitude above home is within ``tolerance_m`` of ``alt_m``; returns that sample."""
        pos = self.position
        if pos is not None and abs(pos.alt_rel_m - alt_m) <= tolerance_m:
            return pos
        try:
            async with asyncio.timeout(timeout_s), contextlib.aclosing(self.positions()) as positions:
                async for pos in positions:
                    if abs(pos.alt_rel_m - alt_m) <= tolerance_m:
                        return pos
        except TimeoutError:
            pass
        now = self.position
        at = f"{now.alt_rel_m:.1f} m" if now is not None else "unknown"
        raise VehicleTimeout(
            f"altitude {alt_m:g} ± {tolerance_m:g} m not reached within {timeout_s:g} s (at {at})"
        )

    async def start_mission(self) -> None:
        """MAV_CMD_MISSION_START (in AUTO, armed): fly the uploaded mission from its first item."""
        await self.command(mavlink.MAV_CMD_MISSION_START, 0, 0)

    async def upload_mission(self, items: Sequence[MissionItem]) -> None:
        """Upload a mission (for ArduPilot item 0 is home and is overwritten by it)."""
        await self.link.upload_mission(items)

    async def get_param(self, name: str) -> float:
        """Read a parameter's value."""
        return await self.link.get_param(name)

    async def set_param(self, name: str, value: float) -> float:
        """Write a parameter; returns the value the vehicle reports (raises :class:`ParamError` if not kept)."""
        return await self.link.set_param(name, value)

    async def land(self) -> None:
        """Switch to LAND: descend where it is, disarm on the ground."""
        await self.set_mode("LAND")

    async def rtl(self) -> None:
        """Switch to RTL: climb to RTL_ALT, return home, land."""
        await self.set_mode("RTL")

    async def brake(self) -> None:
        """Switch to BRAKE: stop as fast as possible and hold position."""
        await self.set_mode("BRAKE")

    # ----------------------------------------------------------------------------------- guided targets
    def send_velocity_ned(self, vel_n_m_s: float, vel_e_m_s: float, vel_d_m_s: float, yaw_rad: float) -> None:
        """Velocity (earth NED, m/s) + yaw (rad) target, type_mask 0x09C7. Non-finite input: ``ValueError``."""
        _check_finite(vel_n_m_s=vel_n_m_s, vel_e_m_s=vel_e_m_s, vel_d_m_s=vel_d_m_s, yaw_rad=yaw_rad)
        self.link.send_message(
            "SET_POSITION_TARGET_GLOBAL_INT",
            time_boot_ms=self.link.time_boot_ms,
            coordinate_frame=mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            type_mask=TYPE_MASK_VELOCITY_YAW,
            lat_int=0, lon_int=0, alt=0.0,
            vx=vel_n_m_s, vy=vel_e_m_s, vz=vel_d_m_s,
            afx=0.0, afy=0.0, afz=0.0,
            yaw=yaw_rad, yaw_rate=0.0,
        )  # fmt: skip

    def send_velocity_accel_ned(
        self,
        vel_n_m_s: float,
        vel_e_m_s: float,
        vel_d_m_s: float,
        acc_n_m_s2: float,
        acc_e_m_s2: float,
        acc_d_m_s2: float,
        yaw_rad: float,
    ) -> None:
        """Velocity (m/s) + acceleration (m/s², earth NED) + yaw (rad) target, type_mask 0x0807.

        The acceleration is the feed-forward of ArduCopter's position controller. Non-finite input:
        ``ValueError``."""
        _check_finite(
            vel_n_m_s=vel_n_m_s, vel_e_m_s=vel_e_m_s, vel_d_m_s=vel_d_m_s,
            acc_n_m_s2=acc_n_m_s2, acc_e_m_s2=acc_e_m_s2, acc_d_m_s2=acc_d_m_s2, yaw_rad=yaw_rad,
        )  # fmt: skip
        self.link.send_message(
            "SET_POSITION_TARGET_GLOBAL_INT",
            time_boot_ms=self.link.time_boot_ms,
            coordinate_frame=mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            type_mask=TYPE_MASK_VELOCITY_ACCEL_YAW,
            lat_int=0, lon_int=0, alt=0.0,
            vx=vel_n_m_s, vy=vel_e_m_s, vz=vel_d_m_s,
            afx=acc_n_m_s2, afy=acc_e_m_s2, afz=acc_d_m_s2,
            yaw=yaw_rad, yaw_rate=0.0,
        )  # fmt: skip

    def send_position(self, lat_deg: float, lon_deg: float, alt_rel_m: float, yaw_rad: float) -> None:
        """Position (altitude above home) + yaw target, type_mask 0x09F8. Bad input: ``ValueError``."""
        _check_finite(lat_deg=lat_deg, lon_deg=lon_deg, alt_rel_m=alt_rel_m, yaw_rad=yaw_rad)
        if not (-90.0 <= lat_deg <= 90.0 and -180.0 <= lon_deg <= 180.0):
            raise ValueError(f"latitude/longitude out of range: {lat_deg}, {lon_deg}")
        self.link.send_message(
            "SET_POSITION_TARGET_GLOBAL_INT",
            time_boot_ms=self.link.time_boot_ms,
            coordinate_frame=mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            type_mask=TYPE_MASK_POSITION_YAW,
            lat_int=round(lat_deg * 1e7), lon_int=round(lon_deg * 1e7), alt=alt_rel_m,
            vx=0.0, vy=0.0, vz=0.0,
            afx=0.0, afy=0.0, afz=0.0,
            yaw=yaw_rad, yaw_rate=0.0,
        )  # fmt: skip

    def _current_heading_rad(self) -> float:
        pos = self.position
        if pos is not None and math.isfinite(pos.heading_rad):
            return pos.heading_rad
        att = self.link.last("ATTITUDE")
        return float(att.yaw) % (2 * math.pi) if att is not None else 0.0

    async def goto(
        self,
        lat_deg: float,
        lon_deg: float,
        alt_rel_m: float,
        yaw_rad: float | None = None,
        *,
        acceptance_radius_m: float = 1.0,
        timeout_s: float = 120.0,
    ) -> Position:
        """Fly to a position (GUIDED) and wait until within ``acceptance_radius_m`` (3-D); returns the sample.

        ``yaw_rad`` ``None`` keeps the current heading. The target is re-sent every second.
        """
        yaw = self._current_heading_rad() if yaw_rad is None else yaw_rad
        self.send_position(lat_deg, lon_deg, alt_rel_m, yaw)
        loop = asyncio.get_running_loop()
        next_send_s = loop.time() + 1.0
        try:
            async with asyncio.timeout(timeout_s), contextlib.aclosing(self.positions()) as positions:
                async for pos in positions:
                    error_m = math.hypot(
                        horizontal_distance_m(pos.lat_deg, pos.lon_deg, lat_deg, lon_deg),
                        pos.alt_rel_m - alt_rel_m,
                    )
                    if error_m <= acceptance_radius_m:
                        return pos
                    if loop.time() >= next_send_s:
                        next_send_s = loop.time() + 1.0
                        self.send_position(lat_deg, lon_deg, alt_rel_m, yaw)
        except TimeoutError:
            pass
        raise VehicleTimeout(
            f"goto {lat_deg:.7f}, {lon_deg:.7f}, {alt_rel_m:g} m not reached within {timeout_s:g} s"
        )

    def hold(self) -> None:
        """Hold the current position and heading with a GUIDED position target (never times out)."""
        pos = self.position
        if pos is None:
            raise VehicleError("hold: no position known yet")
        self.send_position(pos.lat_deg, pos.lon_deg, pos.alt_rel_m, self._current_heading_rad())
