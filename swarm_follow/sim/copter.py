"""A pure model of one ArduCopter vehicle: modes, GUIDED targets, readiness, missions and the dynamics of
Copter's position controller. No I/O and no clocks: :meth:`SimCopter.step` advances it by ``dt_s``.

:class:`SimCopter` is the vehicle that composes its parts, one module each, layered as ArduCopter's are:
:mod:`~swarm_follow.sim.state` (the state), :mod:`~swarm_follow.sim.airframe` (physics),
:mod:`~swarm_follow.sim.poscontrol` (AC_PosControl), :mod:`~swarm_follow.sim.guided`,
:mod:`~swarm_follow.sim.mode_targets` (LAND, RTL, FOLLOW), :mod:`~swarm_follow.sim.mission` (AUTO),
:mod:`~swarm_follow.sim.modes` (the mode machine); its parameters are :mod:`~swarm_follow.sim.params`.
Frames, units, the dynamics, the parameters and what is not modelled: ``docs/design/simulator.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from swarm_follow.core.geo import LocalFrame
from swarm_follow.core.shaping import sqrt_controller
from swarm_follow.sim.follow import wrap_pi
from swarm_follow.sim.mission_items import (
    CMD_NAV_LAND,
    CMD_NAV_RETURN_TO_LAUNCH,
    CMD_NAV_TAKEOFF,
    MissionItem,
)
from swarm_follow.sim.modes import ModeMachine
from swarm_follow.sim.params import DEFAULT_PARAMS, IDEAL_ATTITUDE, INT_RANGES, PARAM_ALIASES, ParamType
from swarm_follow.sim.state import (
    SEVERITY_CRITICAL,
    SEVERITY_INFO,
    CopterError,
    CopterEvent,
    CopterMode,
    HomeChanged,
    MissionCurrentChanged,
    MissionItemReached,
    ModeTargets,
    NavSpeeds,
    StatusText,
    Truth,
)

_LAND_DETECT_S = 2.4
"""Touchdown → landed (LAND disarms then): ArduCopter's land detector needs 1 s (LAND_DETECTOR_TRIGGER_SEC)
of throttle at its lower limit, which it reaches only after the vertical controller has wound down on the
ground. Fitted: in LAND from 20 m, SITL V4.7.0-dev's HEARTBEAT showed it disarmed 3.3 s after its altitude
read < 0.2 m, the simulator 2.9–3.9 s with this value (heartbeats come at 1 Hz; 1.0 s gave 2.0 s)."""


@dataclass
class SimCopter(ModeMachine):
    """One simulated ArduCopter (``docs/design/simulator.md``). Construct with the geodetic origin (the start point)."""

    origin_lat_deg: float
    origin_lon_deg: float
    origin_alt_m: float
    heading_deg: float = 0.0
    sysid: int = 1
    ready_delay_s: float = 0.0
    wind_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    wind_gust_m_s: float = 0.0
    gps_noise_m: float = 0.0
    seed: int | None = None
    param_overrides: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        try:
            self.frame = LocalFrame(self.origin_lat_deg, self.origin_lon_deg, self.origin_alt_m)
        except ValueError as exc:
            raise CopterError(f"bad origin: {exc}") from exc
        if not 1 <= self.sysid <= 255:
            raise CopterError(f"sysid must be 1..255, got {self.sysid}")
        if not math.isfinite(self.ready_delay_s) or self.ready_delay_s < 0:
            raise CopterError(f"ready_delay_s must be >= 0, got {self.ready_delay_s}")
        self.params = {k: float(v) for k, (v, _t) in DEFAULT_PARAMS.items()}
        self.params["MAV_SYSID"] = float(self.sysid)
        for name, value in self.param_overrides.items():
            if self.set_param(name, value) is None:
                raise CopterError(f"unknown parameter {name!r}")
        self._init_state()

    # ------------------------------------------------------------------ parameters

    def resolve_param(self, name: str) -> str | None:
        """The canonical name of a parameter (aliases resolved), or None when unknown."""
        name = PARAM_ALIASES.get(name, name)
        return name if name in self.params else None

    def set_param(self, name: str, value: float) -> float | None:
        """Set a parameter the way ArduPilot's ``set_float`` does (integers rounded and clamped to their
        type's range). Returns the stored value, or None if the name is unknown or the value not finite."""
        canonical = self.resolve_param(name)
        if canonical is None or not math.isfinite(value):
            return None
        ptype = DEFAULT_PARAMS[canonical][1]
        if ptype in INT_RANGES:
            lo, hi = INT_RANGES[ptype]
            value = float(max(lo, min(hi, round(value))))
        else:
            value = float(np.float32(value))
        if canonical == "MAV_SYSID" and not 1 <= value <= 255:
            # ArduPilot's MAV_SYSID has range 1..255: a value outside is not applied.
            return self.params[canonical]
        self.params[canonical] = value
        if canonical == "MAV_SYSID":
            self.sysid = int(value)
        return value

    def param_type(self, name: str) -> ParamType:
        return DEFAULT_PARAMS[name][1]

    # ------------------------------------------------------------------ the step

    def step(self, dt_s: float) -> None:
        """Advance the simulation by ``dt_s`` seconds (≤ 0.05 s for accuracy)."""
        if not dt_s > 0.0:
            return
        self.time_s += dt_s
        if not self.ready and self.time_s >= self.ready_delay_s:
            self.ready = True
            self._text(SEVERITY_INFO, "EKF3 IMU0 is using GPS")
            self._emit(HomeChanged())
        self._update_noise(dt_s)
        self.follow.update_estimates(self.time_boot_ms, self.reported_ned() if self.position_ok else None)
        if not self.armed:
            self._step_disarmed(dt_s)
            return
        self._check_fence()
        self._shape(dt_s, self._mode_targets(dt_s))
        self._track(dt_s)
        self._update_yaw(dt_s)
        self._update_ground(dt_s)
        self._update_battery(dt_s, flying=True)

    def _mode_targets(self, dt_s: float) -> ModeTargets:
        """(position input or None, velocity input, accel input, speed limits): what the mode asks."""
        zero = (0.0, 0.0, 0.0)
        params = self.params
        speeds = NavSpeeds(
            self._nav_speed_m_s(), params["WPNAV_SPEED_UP"] / 100.0, params["WPNAV_SPEED_DN"] / 100.0
        )
        m = self.mode
        if self.landed and m not in (CopterMode.GUIDED, CopterMode.AUTO):
            return tuple(self.pos), zero, zero, speeds  # type: ignore[return-value]
        if m == CopterMode.GUIDED:
            return self._guided_targets(dt_s, speeds)
        if m in (CopterMode.LOITER, CopterMode.BRAKE, CopterMode.POSHOLD):
            return self._hold_pos, zero, zero, speeds
        if m == CopterMode.FOLLOW:
            return self._follow_targets()
        if m == CopterMode.LAND:
            return self._land_targets(speeds.h)
        if m == CopterMode.RTL:
            return self._rtl_targets(speeds)
        if m == CopterMode.AUTO:
            return self._auto_targets(speeds, dt_s)
        if m == CopterMode.ALT_HOLD:
            return None, (0.0, 0.0, 0.0), zero, speeds._replace(h=math.inf)
        # STABILIZE (no RC: throttle at minimum): level attitude, controlled descent
        return None, (self.vel[0], self.vel[1], 3.0), zero, NavSpeeds(math.inf, speeds.up, 3.0)

    def _check_fence(self) -> None:
        if self.params["FENCE_ENABLE"] < 1 or self.landed:
            return
        ftype = int(self._p("FENCE_TYPE"))
        breach = ""
        if ftype & 1 and self.altitude_rel_m > self._p("FENCE_ALT_MAX"):
            breach = "altitude"
        dist = math.hypot(self.pos[0] - self.home_ned_m[0], self.pos[1] - self.home_ned_m[1])
        if ftype & 2 and dist > self._p("FENCE_RADIUS"):
            breach = "circle"
        if breach and not self._fence_breached:
            self._fence_breached = True
            self._text(SEVERITY_CRITICAL, f"Fence Breached: {breach}")
            action = int(self._p("FENCE_ACTION"))
            if action == 1:
                self.set_mode(CopterMode.RTL)
            elif action == 2:
                self.set_mode(CopterMode.LAND)
        elif not breach:
            self._fence_breached = False

    # ------------------------------------------------------------------ the land detector

    def _update_ground(self, dt_s: float) -> None:
        if self.pos[2] >= 0.0:
            self.pos[2] = 0.0
        if self.pos[2] >= -0.05 and self._traj_pos[2] >= -0.05:
            if self.vel[2] > 0.0:
                self.vel[2] = 0.0
            descending = self._traj_vel[2] >= 0.0 or self.mode in (CopterMode.LAND, CopterMode.STABILIZE)
            if not self.landed and descending and not self._is_taking_off():
                if self._touchdown_since_s is None:
                    self._touchdown_since_s = self.time_s
                elif self.time_s - self._touchdown_since_s >= _LAND_DETECT_S:
                    self._set_landed()
        else:
            self._touchdown_since_s = None
        if self.landed:
            self.vel = [0.0, 0.0, 0.0]
            self.acc_thrust = [0.0, 0.0, 0.0]
            self.pos[2] = 0.0
            self._reset_trajectory()
            self._vel_i = [0.0, 0.0]
            self._limit_h = (0.0, 0.0)
            delay = self._p("DISARM_DELAY")
            if (
                self._landed_since_s is not None
                and delay > 0
                and self.time_s - self._landed_since_s >= delay
                and not self._is_taking_off()
            ):
                self._text(SEVERITY_INFO, "Auto disarm")
                self.disarm(force=True)

    @property
    def is_landing(self) -> bool:
        """Whether the flight mode is bringing the copter down to land, as ArduCopter's
        ``Mode::is_landing()``: LAND; RTL in its final LAND stage (not the climb, the return or the loiter
        above home); AUTO on a NAV_LAND item once over its point, or on a NAV_RETURN_TO_LAUNCH item in that
        LAND stage. The autopilot reports it as EXTENDED_SYS_STATE.landed_state = MAV_LANDED_STATE_LANDING."""
        if self.landed:
            return False
        if self.mode == CopterMode.LAND:
            return True
        if self.mode == CopterMode.RTL:
            return self._rtl_stage == "land"
        if (
            self.mode == CopterMode.AUTO
            and not self._auto_done
            and 0 < self.mission_current < len(self.mission)
        ):
            item = self.mission[self.mission_current]
            return item.command in (CMD_NAV_LAND, CMD_NAV_RETURN_TO_LAUNCH) and self._rtl_stage == "land"
        return False

    @property
    def is_taking_off(self) -> bool:
        """Whether the copter is climbing out of a take-off (GUIDED take-off, AUTO NAV_TAKEOFF)."""
        return not self.landed and self._is_taking_off()

    def _is_taking_off(self) -> bool:
        if self.mode == CopterMode.GUIDED and self._guided.submode == "takeoff":
            return self.time_s - self._guided.update_time_s < 1.0
        if self.mode == CopterMode.AUTO and 0 < self.mission_current < len(self.mission):
            return self.mission[self.mission_current].command == CMD_NAV_TAKEOFF
        return False

    def _set_landed(self) -> None:
        self.landed = True
        self._landed_since_s = self.time_s
        self._touchdown_since_s = None
        if self.mode in (CopterMode.LAND, CopterMode.RTL) or (
            self.mode == CopterMode.AUTO
            and 0 < self.mission_current < len(self.mission)
            and self.mission[self.mission_current].command in (CMD_NAV_LAND, CMD_NAV_RETURN_TO_LAUNCH)
        ):
            self._text(SEVERITY_INFO, "Land complete")
            if self.mode == CopterMode.AUTO:
                self._advance_mission(reached=True)
            self.disarm(force=True)


__all__: list[Any] = [
    "DEFAULT_PARAMS",
    "IDEAL_ATTITUDE",
    "PARAM_ALIASES",
    "CopterError",
    "CopterEvent",
    "CopterMode",
    "HomeChanged",
    "MissionCurrentChanged",
    "MissionItem",
    "MissionItemReached",
    "ParamType",
    "SimCopter",
    "StatusText",
    "Truth",
    "sqrt_controller",
    "wrap_pi",
]
