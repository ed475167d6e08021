"""The simulated copter's state, declared once for all its parts (:mod:`swarm_follow.sim.copter` composes
them), with the mode numbers, the events it emits and the read-outs every part uses."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from enum import IntEnum
from typing import NamedTuple

import numpy as np

from swarm_follow.core.geo import LocalFrame
from swarm_follow.sim import follow as ap_follow
from swarm_follow.sim.mission_items import MissionItem
from swarm_follow.sim.scurve import StraightSCurve, WaypointLeg


class NavSpeeds(NamedTuple):
    """The position controller's speed limits, m/s: horizontal, climb and descent."""

    h: float
    up: float
    dn: float


ModeTargets = tuple[
    tuple[float, float, float] | None,
    tuple[float, float, float],
    tuple[float, float, float],
    NavSpeeds,
]
"""What a mode asks of the shaper: (position input or None, velocity input, accel input, speed limits)."""
POSITION_OK_DELAY_S = 1.0  # SITL V4.7.0-dev accepted GUIDED ~1 s after boot


class CopterMode(IntEnum):
    """ArduCopter custom mode numbers (HEARTBEAT.custom_mode)."""

    STABILIZE = 0
    ACRO = 1
    ALT_HOLD = 2
    AUTO = 3
    GUIDED = 4
    LOITER = 5
    RTL = 6
    CIRCLE = 7
    LAND = 9
    POSHOLD = 16
    BRAKE = 17
    SMART_RTL = 21
    FOLLOW = 23


STATUSTEXT_MAX_CHARS = 255
"""The longest text ArduPilot formats for a STATUSTEXT (``GCS::send_textv``'s 256-byte buffer)."""
STATUSTEXT_CHUNK_BYTES = 50
"""STATUSTEXT.text's size: a longer text goes out in chunks of it (MAVLink 2's id and chunk_seq)."""
SEVERITY_CRITICAL = 2
SEVERITY_WARNING = 4
SEVERITY_NOTICE = 5
SEVERITY_INFO = 6


class CopterError(ValueError):
    """Invalid configuration of a simulated copter."""


@dataclass
class StatusText:
    severity: int
    text: str
    id: int = 0
    """STATUSTEXT.id: 0 for a text that fits one message (50 characters), else the number its chunks share."""


@dataclass
class MissionItemReached:
    seq: int


@dataclass
class MissionCurrentChanged:
    seq: int


@dataclass
class HomeChanged:
    pass


CopterEvent = StatusText | MissionItemReached | MissionCurrentChanged | HomeChanged


@dataclass
class GuidedTarget:
    """The GUIDED sub-mode and target, as ArduCopter's ModeGuided keeps it."""

    submode: str = "pos"  # pos | posvel | velaccel | accel | takeoff
    pos_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    vel_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    acc_ned_m_s2: tuple[float, float, float] = (0.0, 0.0, 0.0)
    update_time_s: float = 0.0


@dataclass
class AutoYaw:
    """The auto-yaw state: hold | fixed (target) | rate | look_ahead (face direction of travel)."""

    mode: str = "hold"
    target_rad: float = 0.0
    rate_rad_s: float = 0.0


@dataclass
class Truth:
    """The true state of a simulated vehicle (for tests and metrics)."""

    time_s: float
    north_m: float
    east_m: float
    down_m: float
    lat_deg: float
    lon_deg: float
    alt_m: float
    vel_n_m_s: float
    vel_e_m_s: float
    vel_d_m_s: float
    yaw_rad: float
    armed: bool
    mode: int
    landed: bool


class CopterState:
    """The state of one simulated copter and the read-outs of it. The construction fields are
    :class:`~swarm_follow.sim.copter.SimCopter`'s (a dataclass); :meth:`_init_state` sets the rest."""

    origin_lat_deg: float
    origin_lon_deg: float
    origin_alt_m: float
    heading_deg: float
    sysid: int
    ready_delay_s: float
    wind_ned_m_s: tuple[float, float, float]
    wind_gust_m_s: float
    gps_noise_m: float
    seed: int | None
    frame: LocalFrame
    params: dict[str, float]

    def _init_state(self) -> None:
        """The vehicle's state at boot (after its parameters): every attribute the parts share."""
        self.rng = np.random.default_rng(self.seed)
        self.time_s = 0.0
        self._statustext_id = 0
        # true state
        self.pos = [0.0, 0.0, 0.0]
        self.vel = [0.0, 0.0, 0.0]
        self.acc_thrust = [0.0, 0.0, 0.0]  # acceleration from thrust tilt (excl. gravity, drag)
        self.yaw_rad = math.radians(self.heading_deg)
        self.yaw_rate_rad_s = 0.0
        """The Euler yaw's rate ψ̇ (rad/s, clockwise)."""
        self.heading_rate_rad_s = 0.0
        """The rate ḣ of the heading held (rad/s, clockwise)."""
        self.roll_rad = 0.0
        self.pitch_rad = 0.0
        self.body_rates_rad_s = (0.0, 0.0, 0.0)
        """Body-frame angular rates (p, q, r), as ATTITUDE's rollspeed, pitchspeed, yawspeed."""
        self._yaw_target_rad = self.yaw_rad  # the heading held (ATC_INPUT_TC lag); yaw_rad is its Euler yaw
        self._last_tilt_rad = (0.0, 0.0)
        self.armed = False
        self.landed = True
        self.mode = CopterMode.STABILIZE
        self.home_ned_m = (0.0, 0.0, 0.0)
        self.ready = self.ready_delay_s <= 0.0  # EKF origin/GPS ready (at once when no delay)
        self.battery_remaining_pct = 100.0
        self.current_a = 0.0
        self.speed_override_m_s: float | None = None
        self.mission: list[MissionItem] = []
        self.other_items: dict[int, list[MissionItem]] = {}  # fence (1) and rally (2) items, stored only
        self._geo_cache: tuple[float, tuple[float, float, float]] | None = None
        self._home_geo_cache: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None
        self.mission_current = 0
        self.listeners: list[Callable[[CopterEvent], None]] = []
        # trajectory (desired) state and controller integrators
        self._traj_pos = [0.0, 0.0, 0.0]
        self._traj_vel = [0.0, 0.0, 0.0]
        self._traj_acc = [0.0, 0.0, 0.0]
        self._vel_i = [0.0, 0.0]
        # AC_PosControl's horizontal "limit vector": the unbounded acceleration command while the tilt limit
        # cut it (else zero), with the position and velocity errors of that tick (anti-windup, see _shape)
        self._limit_h = (0.0, 0.0)
        self._pos_err_h = (0.0, 0.0)
        self._vel_err_h = (0.0, 0.0)
        self._yaw_cmd_rad = self.yaw_rad
        self._guided = GuidedTarget()
        self._yaw = AutoYaw(target_rad=self.yaw_rad)
        self._landed_since_s: float | None = 0.0
        self._touchdown_since_s: float | None = None
        self._rtl_stage = ""
        self._rtl_stage_time_s = 0.0
        self._rtl_leg: tuple[tuple[float, float], float, StraightSCurve] | None = None
        self._rtl_entry_down = 0.0
        self._hold_pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._auto_target: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._auto_item_started = False
        self._auto_hold_until_s: float | None = None
        self._auto_done = False
        self._wp_leg: WaypointLeg | None = None
        """The mission leg being flown (an S-curve from the last waypoint or the stopping point)."""
        self._wp_next_leg: WaypointLeg | None = None
        """The next leg, once it has begun blending into this one at a fast waypoint."""
        self._wp_clock_s = 0.0
        """The legs' own clock: simulation time scaled by the track time scale (AC_WPNav)."""
        self._wp_time_scale = 1.0
        self._gps_err = [0.0, 0.0, 0.0]
        self._gust = [0.0, 0.0, 0.0]
        self._fence_breached = False
        self._last_prearm_text_s = -1e9
        self.follow = ap_follow.LeadFollower(self.params)

    def _p(self, name: str) -> float:
        return self.params[name]

    def _emit(self, event: CopterEvent) -> None:
        for listener in list(self.listeners):
            listener(event)

    def _text(self, severity: int, text: str) -> None:
        text = text[:STATUSTEXT_MAX_CHARS]
        text_id = 0
        if len(text.encode()) > STATUSTEXT_CHUNK_BYTES:  # GCS::send_textv: a new id, 1..65535, per long text
            self._statustext_id = self._statustext_id % 65535 + 1
            text_id = self._statustext_id
        self._emit(StatusText(severity, text, text_id))

    @property
    def altitude_rel_m(self) -> float:
        """Height above home (m)."""
        return self.home_ned_m[2] - self.pos[2]

    @property
    def home_geodetic(self) -> tuple[float, float, float]:
        """Home (lat_deg, lon_deg, alt_m AMSL)."""
        cache = self._home_geo_cache
        if cache is None or cache[0] != self.home_ned_m:
            cache = (self.home_ned_m, self.frame.to_geodetic(*self.home_ned_m))
            self._home_geo_cache = cache
        return cache[1]

    @property
    def home_geodetic_alt_m(self) -> float:
        return self.home_geodetic[2]

    def geodetic(self) -> tuple[float, float, float]:
        """True (lat_deg, lon_deg, alt_m AMSL)."""
        return self.frame.to_geodetic(self.pos[0], self.pos[1], self.pos[2])

    def reported_ned(self) -> tuple[float, float, float]:
        """The position the autopilot reports (truth + GPS error when noise is on)."""
        return (
            self.pos[0] + self._gps_err[0],
            self.pos[1] + self._gps_err[1],
            self.pos[2] + self._gps_err[2],
        )

    def truth(self) -> Truth:
        lat, lon, alt = self.geodetic()
        return Truth(
            self.time_s,
            self.pos[0],
            self.pos[1],
            self.pos[2],
            lat,
            lon,
            alt,
            self.vel[0],
            self.vel[1],
            self.vel[2],
            self.yaw_rad,
            self.armed,
            int(self.mode),
            self.landed,
        )

    @property
    def position_ok(self) -> bool:
        """Whether modes that need a position are accepted: like SITL, about 1 s after boot (the EKF has a
        relative position) even though arming waits for ``ready`` (EKF using GPS)."""
        return self.ready or self.time_s >= min(self.ready_delay_s, POSITION_OK_DELAY_S)

    def prearm_failure(self) -> str | None:
        """Why arming would be refused now (the STATUSTEXT after "PreArm: "), or None."""
        if not self.ready:
            return "Need Position Estimate"
        if not 1000 <= self.params["ANGLE_MAX"] <= 8000:
            return "Check ANGLE_MAX"  # AP_Arming_Copter::parameter_checks
        return None

    @property
    def time_boot_ms(self) -> int:
        """The autopilot clock (``AP_HAL::millis()``): simulated milliseconds since boot."""
        return int(self.time_s * 1000.0)
