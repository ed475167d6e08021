"""What an ArduCopter's telemetry says, as the Vehicle API reads it: flight modes by name, the EKF flags that
make it ready, :class:`Position`, :class:`Home`, :class:`Readiness`, the heading rate, and
:class:`VehicleTelemetry`, the vehicle's state from the latest messages on its link."""

from __future__ import annotations

import asyncio
import math
from collections.abc import AsyncGenerator
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from swarm_follow.core.geo import GeoError, thrust_vector_heading_rate_rad_s, wrap_pi
from swarm_follow.mavlink.link import MavlinkLink

COPTER_MODES: dict[str, int] = {
    entry.name.removeprefix("COPTER_MODE_"): number
    for number, entry in mavlink.enums["COPTER_MODE"].items()
    if entry.name != "COPTER_MODE_ENUM_END"
}
"""ArduCopter flight modes: name → HEARTBEAT.custom_mode, from the dialect's COPTER_MODE enum."""
_MODE_NAMES = {number: name for name, number in COPTER_MODES.items()}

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


def _has_fix(msg: Any) -> bool:
    """A GLOBAL_POSITION_INT carries a position (ArduPilot's "none yet" is lat = lon = 0, as AP_Follow reads it)."""
    return not (msg.lat == 0 and msg.lon == 0)


STATUSTEXT_CHUNK_BYTES = 50
"""STATUSTEXT.text's size: a chunk this long is followed by another of the same text."""
STATUSTEXT_MAX_CHUNKS = 6
"""At most this many chunks make one text (ArduPilot formats at most 255 characters)."""


def ends_a_text(msg: Any) -> bool:
    """A STATUSTEXT that is a whole text (id 0) or the last chunk of one (shorter than a full chunk)."""
    return not getattr(msg, "id", 0) or len(str(msg.text).encode()) < STATUSTEXT_CHUNK_BYTES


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
                delta = wrap_pi(heading_rad - self._last[1])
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


class VehicleTelemetry:
    """One ArduCopter's state from the latest messages on its link (the base of
    :class:`~swarm_follow.mavlink.vehicle.Vehicle`)."""

    def __init__(self, link: MavlinkLink) -> None:
        self.link = link
        """The MAVLink link under this vehicle."""
        self._statustexts: list[tuple[float, int, str]] = []
        self._statustext_chunks: dict[int, tuple[int, dict[int, str]]] = {}  # by id: severity, chunks so far
        link.on("STATUSTEXT", self._on_statustext)
        self._heading_filter = HeadingRateFilter()
        link.on("GLOBAL_POSITION_INT", self._on_global_position)
        self._position_of: Any = None
        """The GLOBAL_POSITION_INT (as received) :attr:`position` last read, and what it gave."""
        self._position: Position | None = None
        self._home_of: Any = None
        self._home: Home | None = None

    def _now_s(self) -> float:
        return asyncio.get_running_loop().time()

    def _on_statustext(self, msg: Any) -> None:
        """Keep the latest 32 texts, a long one put back together from its chunks (MAVLink 2's id and
        chunk_seq, as ArduPilot's ``GCS::send_textv`` sends a text over 50 bytes: the last chunk is shorter).
        A text whose last chunk was lost is kept as far as it came, with "…", once another text starts."""
        text, text_id, severity = str(msg.text), int(getattr(msg, "id", 0) or 0), int(msg.severity)
        for other in [k for k in self._statustext_chunks if k != text_id]:
            other_severity, chunks = self._statustext_chunks.pop(other)
            self._keep_statustext(other_severity, self._join_chunks(chunks) + "…")
        if text_id:
            _, chunks = self._statustext_chunks.setdefault(text_id, (severity, {}))
            chunks[int(getattr(msg, "chunk_seq", 0))] = text
            if not ends_a_text(msg) and len(chunks) < STATUSTEXT_MAX_CHUNKS:
                return  # more to come
            text = self._join_chunks(self._statustext_chunks.pop(text_id)[1])
        self._keep_statustext(severity, text)

    @staticmethod
    def _join_chunks(chunks: dict[int, str]) -> str:
        return "".join(chunks[seq] for seq in sorted(chunks))

    def _keep_statustext(self, severity: int, text: str) -> None:
        self._statustexts.append((self._now_s(), severity, text))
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
        if got is None:
            return None
        if got is not self._position_of:  # read once per message, however often asked
            self._position_of = got
            self._position = Position.from_message(got.msg, got.received_s) if _has_fix(got.msg) else None
        return self._position

    @property
    def heading_rate_rad_s(self) -> float:
        """The rate of the vehicle's heading (rad/s, clockwise seen from above).

        The heading is the one ArduCopter's attitude controller holds
        (:func:`swarm_follow.core.geo.thrust_vector_heading_rad`), and its rate comes from the latest ATTITUDE
        (if younger than :data:`ATTITUDE_MAX_AGE_S`): its angles and body rates
        (:func:`swarm_follow.core.geo.thrust_vector_heading_rate_rad_s`). ATTITUDE's ``yawspeed`` is the
        body-frame rate r, and the Euler rate ψ̇ = (q sinφ + r cosφ)/cosθ the rate of the Euler yaw, which
        swings at every corner while the held heading stays still (0.11 and 0.06 rad/s off it on SITL).
        Without attitude rates, the filtered derivative of GLOBAL_POSITION_INT's heading
        (:class:`HeadingRateFilter`); 0 before either."""
        got = self.link.last_received("ATTITUDE")
        if got is not None and self._now_s() - got.received_s <= ATTITUDE_MAX_AGE_S:
            att = got.msg
            try:
                return thrust_vector_heading_rate_rad_s(
                    float(att.roll), float(att.pitch), float(att.yaw),
                    float(att.rollspeed), float(att.pitchspeed), float(att.yawspeed),
                )  # fmt: skip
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
        if msg is not self._home_of:  # read once per message, however often asked
            self._home_of = msg
            self._home = Home(msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)
        return self._home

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
