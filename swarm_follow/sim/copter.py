"""A pure model of one ArduCopter vehicle: modes, GUIDED targets, readiness, missions and the dynamics of
Copter's position controller. No I/O and no clocks: :meth:`SimCopter.step` advances it by ``dt_s``.

Frames and units
----------------
State is NED metres about the vehicle's **EKF origin** (its start point on the ground, like ArduPilot's
origin, which is where ``LOCAL_POSITION_NED`` is measured from); ``down_m = 0`` is the (flat) ground.
Headings are compass radians (0 = north, clockwise). Geodetic conversion goes through
:class:`swarm_follow.core.geo.LocalFrame` about the origin.

Dynamics (ArduCopter's ``AC_PosControl`` and ``AC_AttitudeControl``, simplified)
-------------------------------------------------------------------------------
Two layers, as in ArduCopter:

1. **Trajectory shaping** (the "desired" position/velocity/acceleration, ``_traj_*``). Every mode produces
   either a velocity input (GUIDED velocity/accel targets, braking) or a position input (GUIDED position
   targets, LOITER/BRAKE hold, waypoints, RTL, take-off). The shaper is ArduPilot's
   ``shape_pos_vel_accel`` / ``shape_vel_accel`` from ``AP_Math/control.cpp``, horizontal as a 2-D vector and
   vertical as a scalar::

       position input:  v_in += sqrt_controller(p_in − p_traj, k = ½ j/a, ½ a),  |v_in| ≤ v_max
       velocity input:  a_tgt = sqrt_controller(v_in − v_traj, k = j/a, j),     |a_tgt| ≤ a  (+ accel input)
                        a_traj += clamp(a_tgt − a_traj, |Δ| ≤ j·dt)              (jerk limit)
                        v_traj += a_traj·dt,  p_traj += v_traj·dt

   ``sqrt_controller(e, k, L)`` is linear (k·e) for |e| ≤ L/k² and ``sqrt(2L(|e| − L/2k²))`` beyond, so the
   approach to a target is a jerk- and acceleration-limited S-curve. With Copter's defaults (a = 2.5 m/s²,
   j = 5 m/s³) a 0 → 4 m/s velocity step takes ≈ 2.2 s and a 4 → 0 stop reaches 0.5 m/s after ≈ 1.8 s:
   this is what reproduces SITL's measured 20 m over a 6 s, 4 m/s command and the stop 4.8 s after the
   last command (3 s GUID_TIMEOUT + 1.8 s braking).
2. **The vehicle** follows the trajectory through Copter's position and velocity loops::

       v_cmd = v_traj + PSC_POSXY_P·(p_traj − p)                     (GUID_OPTIONS bit 4 drops this term)
       a_cmd = a_traj + PSC_VELXY_P·(v_cmd − v) + PSC_VELXY_I·∫(v_cmd − v)   (|∫| ≤ PSC_VELXY_IMAX)
       |a_cmd,horizontal| ≤ g·tan(ANGLE_MAX)
       a_thrust' = (a_cmd − a_thrust)/τ                               (first-order attitude/thrust lag)
       a = a_thrust + drag,   drag = −(c_q·|v − w| + c_m)·(v − w)     (air-relative, wind w)

   and the same along the vertical with PSC_POSZ_P / PSC_VELZ_P, a shorter thrust lag and the quadratic
   drag only. Roll and pitch in ATTITUDE are the tilts that produce the horizontal thrust acceleration.

   **Drag** is SITL's default multicopter frame (``libraries/SITL/SIM_Frame``: 3 kg, drag equal to the
   thrust at 45° tilt and 15.08 m/s, rotor momentum drag coefficient 0.2 on a 0.385 m² disc, 593 m AMSL),
   reduced to per-unit-mass coefficients at hover: ``c_m`` = :data:`DRAG_MOMENTUM_PER_S` (0.241 1/s, the
   rotors' momentum drag, linear in airspeed) and ``c_q`` = :data:`DRAG_QUADRATIC_PER_M` (0.0336 1/m, the
   body's). That is 0.27 m/s² at 1 m/s, 1.5 m/s² at 4 m/s and 5.8 m/s² at 10 m/s: the velocity loop's
   integrator carries it, which is what gives SITL its longer lag, its slow last few percent of a step and
   its softer stop after GUID_TIMEOUT; and with ANGLE_MAX 30° the copter tops out at 9.9 m/s (SITL: 10.0 m/s
   on a 12 m/s command). Measured on the same MAVLink client (``swarm_follow.sitl.characterize``, SITL
   V4.7.0-dev at speedup 1, the simulator in virtual time): 1 m/s step τ/θ 0.43/0.23 s (SITL 0.43/0.24 s),
   4 m/s 0.79/0.47 s (SITL 0.79/0.48 s), 8 m/s 1.53/0.65 s (SITL 1.48/0.72 s); stopped below 0.2 m/s
   4.0/5.3 s after the last 1/4 m/s command (SITL 3.95/5.4 s). Per-axis body-frame drag (SITL squares each
   body axis) is taken isotropic here.
3. **Yaw**: the yaw target is slewed at ≤ ATC_SLEW_YAW, the attitude target follows it with the lag
   ATC_INPUT_TC. The heading itself departs from the attitude target when the tilt changes (``SIM_YAW_TILT``),
   as SITL's does: keeping a constant heading while the pitch changes at θ̇ with the copter rolled by φ takes
   the body yaw rate ``r_tilt = −θ̇ sinφ`` (the kinematic relation below). The yaw axis delivers only the
   fraction :data:`YAW_TILT_DELIVERED` of it, with the lag :data:`YAW_AXIS_LAG_S`, and pulls the heading error
   δ back only very slowly (:data:`YAW_TILT_RESTORE_PER_S`). This is an effective model fitted to SITL's
   heading, not ArduCopter's yaw controller::

       r_cmd = YAW_TILT_DELIVERED·r_tilt − YAW_TILT_RESTORE_PER_S·δ,   r_yaw' = (r_cmd − r_yaw)/YAW_AXIS_LAG_S,
       δ' = (r_yaw − r_tilt)·cosφ/cosθ,    ψ = ψ_attitude target + δ

   At a zigzag corner on SITL V4.7.0-dev (``tests/fixtures/corner_sitl.tlog``: roll 10°, pitch −9° → +20°
   → +10°, constant yaw command) the heading rose 1.6° at up to 0.064 rad/s while the pitch swung, crept on
   to 2.5° while it kept rising, fell back to 1.7° with it, and was still 1.6° five seconds later. Fed that
   flight's roll and pitch, the model follows its heading within 0.04° RMS (``tests/sim/test_sim_dynamics.py``).
   So the heading at a constant yaw command is a function of the path the tilt has taken: a zigzag's next
   corner, whose pitch swings back, takes it back. ``SIM_YAW_TILT 0`` holds the heading exactly on its
   target (δ = 0).
4. **Attitude rates**: ATTITUDE's rollspeed, pitchspeed, yawspeed are the body-frame rates (p, q, r), as a
   real flight controller sends them, from the Euler angles and their rates (``swarm_follow.core.geo``'s
   :func:`~swarm_follow.core.geo.body_rates_rad_s`: ``p = φ̇ − ψ̇ sinθ``, ``q = θ̇ cosφ + ψ̇ sinφ cosθ``,
   ``r = −θ̇ sinφ + ψ̇ cosφ cosθ``); φ̇ and θ̇ are the per-step differences of the tilt. So ``yawspeed`` is not
   the heading rate whenever the copter is tilted and its tilt changes. ``SIM_BODY_RATES 0`` sends the old
   idealisation (0, 0, ψ̇).

Parameters (ArduCopter names, defaults as in Copter 4.x; units as ArduPilot stores them)
---------------------------------------------------------------------------------------
===================  ===========  =======================================================================
name                 default      meaning here (ArduCopter counterpart)
===================  ===========  =======================================================================
MAV_SYSID            1            system id (4.7 name; SYSID_THISMAV accepted as an alias)
GUID_TIMEOUT         3 s          GUIDED velocity/accel targets older than this → brake (vel/accel = 0)
GUID_OPTIONS         0            bit 4 (16): no position feedback in velocity control
WPNAV_SPEED          1000 cm/s    horizontal speed for position targets, waypoints, RTL return
WPNAV_ACCEL          250 cm/s²    horizontal acceleration limit of the shaper (GUIDED and AUTO)
WPNAV_SPEED_UP       250 cm/s     climb rate for position targets, take-off, RTL climb
WPNAV_SPEED_DN       150 cm/s     descent rate for position targets, LAND above LAND_ALT_LOW
WPNAV_ACCEL_Z        100 cm/s²    vertical acceleration limit of the shaper
WPNAV_JERK           1 m/s³       jerk of RTL's return leg (AC_WPNav's S-curve, :mod:`swarm_follow.sim.scurve`)
WPNAV_RADIUS         200 cm       waypoint acceptance radius in AUTO
PSC_JERK_XY          5 m/s³       horizontal jerk limit
PSC_JERK_Z           5 m/s³       vertical jerk limit
PSC_POSXY_P          1 1/s        horizontal position gain
PSC_VELXY_P / _I     2 1/s, 1     horizontal velocity PI gains
PSC_VELXY_IMAX       1000 cm/s²   horizontal velocity integrator limit
PSC_POSZ_P           1 1/s        vertical position gain
PSC_VELZ_P           5 1/s        vertical velocity gain
ANGLE_MAX            3000 cdeg    tilt limit → horizontal acceleration limit g·tan(ANGLE_MAX)
ATC_SLEW_YAW         6000 cdeg/s  yaw slew-rate limit
ATC_INPUT_TC         0.15 s       attitude (and yaw) first-order response time constant
LAND_SPEED           50 cm/s      final descent rate (below LAND_ALT_LOW)
LAND_ALT_LOW         1000 cm      altitude below which LAND descends at LAND_SPEED
RTL_ALT              1500 cm      RTL return altitude (climbs to max(RTL_ALT, current))
RTL_SPEED            0 cm/s       RTL return speed (0 → WPNAV_SPEED)
RTL_LOIT_TIME        5000 ms      RTL hover above home before descending
PILOT_TKOFF_ALT      0 cm         (stored only; take-off altitude comes with the command)
DISARM_DELAY         10 s         auto-disarm when landed and armed but idle (0 disables)
WP_YAW_BEHAVIOR      2            yaw when GUIDED ignores both yaw fields / in AUTO: 0 hold, ≥1 face travel
FENCE_ENABLE         0            1: cylinder fence (FENCE_RADIUS m about home, FENCE_ALT_MAX m)
FENCE_TYPE           7            bit 0 altitude, bit 1 circle
FENCE_ACTION         1            on breach: 1 RTL, 2 LAND (0 report only)
FENCE_ALT_MAX        100 m,       FENCE_RADIUS 300 m, FENCE_MARGIN 2 m
SIM_SPEEDUP          1            (reported only) speed-up of the simulator
SIM_BODY_RATES       1            simulator only: 1 ATTITUDE carries body rates p, q, r; 0 sends 0, 0, ψ̇
SIM_YAW_TILT         1            simulator only: 1 tilt changes turn the heading (as SITL's, "Yaw"); 0 off
FOLL_*               AP_Follow's  FOLLOW (mode 23): ENABLE, SYSID, OFS_*, YAW_BEHAVE, DIST_MAX...; see
                                  :mod:`swarm_follow.sim.follow` (hidden from the list while FOLL_ENABLE 0)
===================  ===========  =======================================================================

Readiness: until ``ready_delay_s`` of simulated time have passed the "EKF" is not using GPS: EKF_STATUS
position flags are clear, GPS has no fix, and arming is refused ("PreArm: Need Position Estimate"). Modes that
need a position (GUIDED, LOITER, RTL, AUTO, BRAKE, POSHOLD, FOLLOW) are refused only for the first second
(or until ready, if sooner), as measured on SITL. Real SITL (V4.7.0-dev, this machine) took about 40 s from
boot to EKF-using-GPS; the default here is shorter and configurable.

What is *not* modelled: RC input (STABILIZE/ALT_HOLD fly as with the sticks centred and, in STABILIZE, the
throttle at minimum), terrain (flat ground at the origin's altitude; terrain frames = relative frames),
battery sag beyond a linear drain, EKF innovations; the controller uses the true state, and GPS noise only
affects the reported position.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any

import numpy as np

from swarm_follow.core.geo import LocalFrame, body_rates_rad_s
from swarm_follow.core.shaping import sqrt_controller
from swarm_follow.core.shaping import sqrt_controller_2d as _sqrt_controller_2d
from swarm_follow.sim import follow as ap_follow
from swarm_follow.sim.scurve import StraightSCurve

GRAVITY_M_S2 = 9.80665
_ModeTargets = tuple[
    tuple[float, float, float] | None,
    tuple[float, float, float],
    tuple[float, float, float],
    float,
    float,
    float,
]
"""What a mode asks of the shaper: (position input or None, velocity input, accel input, horizontal speed,
climb and descent limits)."""
DRAG_MOMENTUM_PER_S = 0.241
"""Linear (rotor momentum) drag, m/s² per m/s of airspeed: SITL's default multicopter frame at hover."""
DRAG_QUADRATIC_PER_M = 0.0336
"""Quadratic (body) drag, m/s² per (m/s)²: SITL's default frame (see the module docstring, "Drag")."""
_THRUST_LAG_Z_S = 0.05
_LAND_DETECT_S = 2.4
"""Touchdown → landed (LAND disarms then): ArduCopter's land detector needs 1 s (LAND_DETECTOR_TRIGGER_SEC)
of throttle at its lower limit, which it reaches only after the vertical controller has wound down on the
ground. Fitted: in LAND from 20 m, SITL V4.7.0-dev's HEARTBEAT showed it disarmed 3.3 s after its altitude
read < 0.2 m, the simulator 2.9–3.9 s with this value (heartbeats come at 1 Hz; 1.0 s gave 2.0 s)."""
YAW_TILT_DELIVERED = 0.48
"""Fraction of the body yaw rate a tilt change asks for that the yaw axis delivers (``SIM_YAW_TILT``, module
docstring, "Yaw"). With :data:`YAW_AXIS_LAG_S` and :data:`YAW_TILT_RESTORE_PER_S`, least-squares fitted to
SITL V4.7.0-dev's heading over a zigzag corner (``tests/fixtures/corner_sitl.tlog``): 0.040° RMS. An earlier
guess from summary figures alone (all of it delivered, 0.5 s lag, pulled back at 1.5 1/s) made the heading
swing back within 2 s, where SITL's stays: 1.66° RMS off that recording."""
YAW_AXIS_LAG_S = 0.1
"""Time constant (s) with which the yaw axis delivers its share of the tilt's body yaw rate."""
YAW_TILT_RESTORE_PER_S = 0.01
"""Rate (1/s) at which the heading error of a tilt change is pulled back: next to none within a flight's
corner (SITL's stays for seconds), but it keeps the heading from drifting without bound over many loops."""
IDEAL_ATTITUDE: dict[str, float] = {"SIM_BODY_RATES": 0.0, "SIM_YAW_TILT": 0.0}
"""Simulator parameters that turn off the attitude effects SITL shows (body rates in ATTITUDE, the heading's
wobble when the tilt changes): for flights that test something else against bounds set without them."""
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
_MODES_NEEDING_POSITION = frozenset(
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
_ARMABLE_MODES = frozenset(
    {CopterMode.STABILIZE, CopterMode.ALT_HOLD, CopterMode.GUIDED, CopterMode.LOITER, CopterMode.POSHOLD}
)


class ParamType(IntEnum):
    """MAV_PARAM_TYPE values ArduPilot reports."""

    INT8 = 2
    INT16 = 4
    INT32 = 6
    REAL32 = 9


_INT_RANGES = {
    ParamType.INT8: (-128, 127),
    ParamType.INT16: (-32768, 32767),
    ParamType.INT32: (-(2**31), 2**31 - 1),
}

# name: (default, type). Order = PARAM_VALUE param_index order.
DEFAULT_PARAMS: dict[str, tuple[float, ParamType]] = {
    "MAV_SYSID": (1, ParamType.INT16),
    "MAV_GCS_SYSID": (255, ParamType.INT16),
    "ANGLE_MAX": (3000, ParamType.INT16),
    "ATC_INPUT_TC": (0.15, ParamType.REAL32),
    "ATC_SLEW_YAW": (6000, ParamType.REAL32),
    "DISARM_DELAY": (10, ParamType.INT8),
    "FENCE_ACTION": (1, ParamType.INT8),
    "FENCE_ALT_MAX": (100, ParamType.REAL32),
    "FENCE_ENABLE": (0, ParamType.INT8),
    "FENCE_MARGIN": (2, ParamType.REAL32),
    "FENCE_RADIUS": (300, ParamType.REAL32),
    "FENCE_TYPE": (7, ParamType.INT8),
    # AP_Follow's var_info (Copter build): FOLL_ENABLE hides the others from the list while 0
    "FOLL_ENABLE": (0, ParamType.INT8),
    "FOLL_SYSID": (0, ParamType.INT16),
    "FOLL_DIST_MAX": (100, ParamType.REAL32),
    "FOLL_OFS_TYPE": (0, ParamType.INT8),
    "FOLL_OFS_X": (0, ParamType.REAL32),
    "FOLL_OFS_Y": (0, ParamType.REAL32),
    "FOLL_OFS_Z": (0, ParamType.REAL32),
    "FOLL_YAW_BEHAVE": (1, ParamType.INT8),
    "FOLL_POS_P": (0.1, ParamType.REAL32),
    "FOLL_ALT_TYPE": (1, ParamType.INT8),
    "FOLL_OPTIONS": (0, ParamType.INT16),
    "FOLL_ACCEL_NE": (2.5, ParamType.REAL32),
    "FOLL_JERK_NE": (5, ParamType.REAL32),
    "FOLL_ACCEL_D": (2.5, ParamType.REAL32),
    "FOLL_JERK_D": (5, ParamType.REAL32),
    "FOLL_ACCEL_H": (90, ParamType.REAL32),
    "FOLL_JERK_H": (360, ParamType.REAL32),
    "GUID_OPTIONS": (0, ParamType.INT32),
    "GUID_TIMEOUT": (3, ParamType.REAL32),
    "LAND_ALT_LOW": (1000, ParamType.INT16),
    "LAND_SPEED": (50, ParamType.INT16),
    "LAND_SPEED_HIGH": (0, ParamType.INT16),
    "PILOT_TKOFF_ALT": (0, ParamType.REAL32),
    "PSC_JERK_XY": (5, ParamType.REAL32),
    "PSC_JERK_Z": (5, ParamType.REAL32),
    "PSC_POSXY_P": (1, ParamType.REAL32),
    "PSC_POSZ_P": (1, ParamType.REAL32),
    "PSC_VELXY_I": (1, ParamType.REAL32),
    "PSC_VELXY_IMAX": (1000, ParamType.REAL32),
    "PSC_VELXY_P": (2, ParamType.REAL32),
    "PSC_VELZ_P": (5, ParamType.REAL32),
    "RTL_ALT": (1500, ParamType.INT16),
    "RTL_LOIT_TIME": (5000, ParamType.INT32),
    "RTL_SPEED": (0, ParamType.INT16),
    "SIM_BODY_RATES": (1, ParamType.INT8),
    "SIM_SPEEDUP": (1, ParamType.REAL32),
    "SIM_YAW_TILT": (1, ParamType.INT8),
    "WPNAV_ACCEL": (250, ParamType.REAL32),
    "WPNAV_ACCEL_Z": (100, ParamType.REAL32),
    "WPNAV_JERK": (1, ParamType.REAL32),
    "WPNAV_RADIUS": (200, ParamType.REAL32),
    "WPNAV_SPEED": (1000, ParamType.REAL32),
    "WPNAV_SPEED_DN": (150, ParamType.REAL32),
    "WPNAV_SPEED_UP": (250, ParamType.REAL32),
    "WP_YAW_BEHAVIOR": (2, ParamType.INT8),
}
PARAM_ALIASES = {"SYSID_THISMAV": "MAV_SYSID", "SYSID_MYGCS": "MAV_GCS_SYSID"}

# type_mask bits (POSITION_TARGET_TYPEMASK)
MASK_POS_IGNORE = 0x007
MASK_VEL_IGNORE = 0x038
MASK_ACC_IGNORE = 0x1C0
MASK_YAW_IGNORE = 0x400
MASK_YAW_RATE_IGNORE = 0x800

# MAV_CMD numbers used in missions
CMD_NAV_WAYPOINT = 16
CMD_NAV_LOITER_UNLIM = 17
CMD_NAV_LOITER_TIME = 19
CMD_NAV_RETURN_TO_LAUNCH = 20
CMD_NAV_LAND = 21
CMD_NAV_TAKEOFF = 22
CMD_DO_CHANGE_SPEED = 178
_NAV_COMMANDS = frozenset(
    {
        CMD_NAV_WAYPOINT,
        CMD_NAV_LOITER_UNLIM,
        CMD_NAV_LOITER_TIME,
        CMD_NAV_RETURN_TO_LAUNCH,
        CMD_NAV_LAND,
        CMD_NAV_TAKEOFF,
    }
)
_FRAMES_ABSOLUTE = frozenset({0, 5})  # MAV_FRAME_GLOBAL(_INT): altitude AMSL
_FRAMES_RELATIVE = frozenset({3, 6, 10, 11})  # relative to home; terrain frames over flat ground
GLOBAL_FRAMES = _FRAMES_ABSOLUTE | _FRAMES_RELATIVE
LOCAL_FRAMES = frozenset({1, 7, 8, 9})  # LOCAL_NED, LOCAL_OFFSET_NED, BODY_NED, BODY_OFFSET_NED

SEVERITY_CRITICAL = 2
SEVERITY_WARNING = 4
SEVERITY_NOTICE = 5
SEVERITY_INFO = 6


class CopterError(ValueError):
    """Invalid configuration of a simulated copter."""


@dataclass
class MissionItem:
    """One stored mission item, as MISSION_ITEM_INT carries it (x, y: 1e-7 deg for global frames)."""

    seq: int
    frame: int
    command: int
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0
    autocontinue: int = 1


@dataclass
class StatusText:
    severity: int
    text: str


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


def wrap_pi(angle_rad: float) -> float:
    """Scalar wrap to (−π, π] (a fast scalar twin of ``geo.wrap_pi``)."""
    a = math.fmod(angle_rad + math.pi, 2.0 * math.pi)
    if a <= 0.0:
        a += 2.0 * math.pi
    return a - math.pi


def _limit_2d(n: float, e: float, limit: float) -> tuple[float, float]:
    length = math.hypot(n, e)
    if limit >= 0.0 and length > limit > 0.0:
        s = limit / length
        return n * s, e * s
    if limit == 0.0:
        return 0.0, 0.0
    return n, e


@dataclass
class _Guided:
    """The GUIDED sub-mode and target, as ArduCopter's ModeGuided keeps it."""

    submode: str = "pos"  # pos | posvel | velaccel | accel | takeoff
    pos_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    vel_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    acc_ned_m_s2: tuple[float, float, float] = (0.0, 0.0, 0.0)
    update_time_s: float = 0.0


@dataclass
class _Yaw:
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


class TiltYawDisturbance:
    """The heading's departure δ from the attitude target when the tilt changes (module docstring, "Yaw"):
    the yaw axis delivers :data:`YAW_TILT_DELIVERED` of the body yaw rate ``−θ̇ sinφ`` that would hold the
    heading, with the lag :data:`YAW_AXIS_LAG_S`, and pulls δ back at :data:`YAW_TILT_RESTORE_PER_S`."""

    def __init__(self) -> None:
        self.error_rad = 0.0
        """δ (rad, clockwise)."""
        self.yaw_axis_rate_rad_s = 0.0
        """The body yaw rate the yaw axis delivers for the tilt change."""

    def reset(self) -> None:
        self.error_rad = self.yaw_axis_rate_rad_s = 0.0

    def step(self, dt_s: float, roll_rad: float, pitch_rad: float, pitch_rate_rad_s: float) -> float:
        """Advance by ``dt_s`` at the tilt (φ, θ) changing at θ̇; returns δ̇ (rad/s)."""
        r_tilt = -pitch_rate_rad_s * math.sin(roll_rad)
        r_cmd = YAW_TILT_DELIVERED * r_tilt - YAW_TILT_RESTORE_PER_S * self.error_rad
        self.yaw_axis_rate_rad_s += (r_cmd - self.yaw_axis_rate_rad_s) * min(1.0, dt_s / YAW_AXIS_LAG_S)
        error_rate = (self.yaw_axis_rate_rad_s - r_tilt) * math.cos(roll_rad) / max(math.cos(pitch_rad), 0.1)
        self.error_rad += error_rate * dt_s
        return error_rate


@dataclass
class SimCopter:
    """One simulated ArduCopter (see module docstring). Construct with the geodetic origin (the start point)."""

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
        self.params: dict[str, float] = {k: float(v) for k, (v, _t) in DEFAULT_PARAMS.items()}
        self.params["MAV_SYSID"] = float(self.sysid)
        for name, value in self.param_overrides.items():
            if self.set_param(name, value) is None:
                raise CopterError(f"unknown parameter {name!r}")
        self.rng = np.random.default_rng(self.seed)
        self.time_s = 0.0
        # true state
        self.pos = [0.0, 0.0, 0.0]
        self.vel = [0.0, 0.0, 0.0]
        self.acc_thrust = [0.0, 0.0, 0.0]  # acceleration from thrust tilt (excl. gravity, drag)
        self.yaw_rad = math.radians(self.heading_deg)
        self.yaw_rate_rad_s = 0.0
        """The heading's rate ψ̇ (rad/s, clockwise)."""
        self.roll_rad = 0.0
        self.pitch_rad = 0.0
        self.body_rates_rad_s = (0.0, 0.0, 0.0)
        """Body-frame angular rates (p, q, r), as ATTITUDE's rollspeed, pitchspeed, yawspeed."""
        self._yaw_target_rad = self.yaw_rad  # the attitude target's heading (ATC_INPUT_TC lag)
        self._tilt_yaw = TiltYawDisturbance()  # the heading's departure from it after tilt changes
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
        self._guided = _Guided()
        self._yaw = _Yaw(target_rad=self.yaw_rad)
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
        self._gps_err = [0.0, 0.0, 0.0]
        self._gust = [0.0, 0.0, 0.0]
        self._fence_breached = False
        self._last_prearm_text_s = -1e9
        self.follow = ap_follow.LeadFollower(self.params)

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
        if ptype in _INT_RANGES:
            lo, hi = _INT_RANGES[ptype]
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

    def _p(self, name: str) -> float:
        return self.params[name]

    # ------------------------------------------------------------------ events

    def _emit(self, event: CopterEvent) -> None:
        for listener in list(self.listeners):
            listener(event)

    def _text(self, severity: int, text: str) -> None:
        self._emit(StatusText(severity, text[:50]))

    # ------------------------------------------------------------------ read-outs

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

    # ------------------------------------------------------------------ commands (return True on success)

    def set_mode(self, mode: int) -> bool:
        """Change mode like ``Copter::set_mode``; False (with a STATUSTEXT) when refused."""
        if mode not in SUPPORTED_MODES:
            self._text(SEVERITY_WARNING, f"Flight mode change failed: mode {mode} unknown")
            return False
        new = CopterMode(mode)
        if new == self.mode:
            return True
        if new in _MODES_NEEDING_POSITION and not self.position_ok:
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
            self._guided = _Guided(submode="pos", pos_ned_m=self._stopping_point(), update_time_s=self.time_s)
            self._yaw = _Yaw(mode="hold", target_rad=self.yaw_rad)
        elif m == CopterMode.RTL:
            self._rtl_stage = "climb"
            self._rtl_stage_time_s = self.time_s
            self._rtl_leg = None
            self._rtl_entry_down = self.pos[2]
        elif m == CopterMode.AUTO:
            self._auto_done = False
            self._auto_item_started = False
            self._auto_hold_until_s = None
            if self.mission_current < 1:
                self._set_mission_current(1)
        self._hold_pos = self._stopping_point()
        self._yaw = _Yaw(mode="hold", target_rad=self.yaw_rad) if m != CopterMode.GUIDED else self._yaw

    def arm(self, force: bool = False) -> bool:
        if self.armed:
            return True
        if self.mode not in _ARMABLE_MODES:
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
            self._guided = _Guided(submode="pos", pos_ned_m=tuple(self.pos), update_time_s=self.time_s)  # type: ignore[arg-type]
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
        self._guided = _Guided(submode="takeoff", pos_ned_m=target, update_time_s=self.time_s)
        self._yaw = _Yaw(mode="hold", target_rad=self.yaw_rad)
        return True

    def change_speed(self, speed_m_s: float) -> bool:
        """MAV_CMD_DO_CHANGE_SPEED: new horizontal navigation speed (m/s); -1 or 0 → back to WPNAV_SPEED."""
        if not math.isfinite(speed_m_s):
            return False
        self.speed_override_m_s = speed_m_s if speed_m_s > 0 else None
        return True

    def guided_stop(self) -> None:
        """Hold at the stopping point (``ModeGuided::init(true)``), e.g. after an invalid target."""
        self._guided = _Guided(submode="pos", pos_ned_m=self._stopping_point(), update_time_s=self.time_s)
        self._yaw = _Yaw(mode="hold", target_rad=self._yaw_cmd_rad)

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
            self._yaw = _Yaw(mode="fixed", target_rad=wrap_pi(yaw_rad))
        elif not yaw_rate_ignore:
            self._yaw = _Yaw(mode="rate", target_rad=self._yaw_cmd_rad, rate_rad_s=yaw_rate_rad_s)
        else:
            behaviour = int(self._p("WP_YAW_BEHAVIOR"))
            self._yaw = _Yaw(mode="look_ahead" if behaviour != 0 else "hold", target_rad=self._yaw_cmd_rad)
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
        self._guided = _Guided(
            submode=submode, pos_ned_m=pos, vel_ned_m_s=vel, acc_ned_m_s2=acc, update_time_s=now
        )

    # ------------------------------------------------------------------ missions

    def set_mission(self, items: list[MissionItem]) -> None:
        """Replace the stored mission (item 0 is home and is not flown)."""
        self.mission = list(items)
        if self.mission_current >= len(self.mission) or self.mission_current < 1:
            self.mission_current = 1 if len(self.mission) > 1 else 0
        self._auto_item_started = False
        self._auto_done = False

    def set_mission_current(self, seq: int) -> bool:
        if not 0 <= seq < max(1, len(self.mission)):
            return False
        self._set_mission_current(max(seq, 1) if len(self.mission) > 1 else 0)
        self._auto_item_started = False
        self._auto_done = False
        return True

    def _set_mission_current(self, seq: int) -> None:
        self.mission_current = seq
        self._emit(MissionCurrentChanged(seq))

    def _mission_starts_with_takeoff(self) -> bool:
        for item in self.mission[1:]:
            if item.command in _NAV_COMMANDS:
                return item.command == CMD_NAV_TAKEOFF
        return False

    def mission_item_ned(self, item: MissionItem) -> tuple[float, float, float] | None:
        """Target of a global mission item in this frame; lat=lon=0 → current horizontal position."""
        if item.frame not in GLOBAL_FRAMES:
            return None
        if item.x == 0 and item.y == 0:
            north, east = self.pos[0], self.pos[1]
        else:
            north, east, _ = self.frame.to_ned(item.x * 1e-7, item.y * 1e-7, self.origin_alt_m)
        down = self._alt_to_down(item.frame, item.z)
        if item.z == 0.0 and item.command != CMD_NAV_TAKEOFF:
            down = self.pos[2]
        return north, east, down

    def _alt_to_down(self, frame: int, alt_m: float) -> float:
        if frame in _FRAMES_ABSOLUTE:
            return self.origin_alt_m - alt_m
        return self.home_ned_m[2] - alt_m

    # ------------------------------------------------------------------ physics step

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
        pos_in, vel_in, acc_in, speed_h, speed_up, speed_dn = self._mode_targets(dt_s)
        self._shape(dt_s, pos_in, vel_in, acc_in, speed_h, speed_up, speed_dn)
        self._track(dt_s)
        self._update_yaw(dt_s)
        self._update_ground(dt_s)
        self._update_battery(dt_s, flying=True)

    def _step_disarmed(self, dt_s: float) -> None:
        if self.pos[2] < 0.0 or self.vel[2] != 0.0:  # falling after a disarm in the air
            self.vel[2] += GRAVITY_M_S2 * dt_s
            for i in range(3):
                self.pos[i] += self.vel[i] * dt_s
            if self.pos[2] >= 0.0:
                self.pos[2] = 0.0
                self.vel = [0.0, 0.0, 0.0]
                self.landed = True
        else:
            self.vel = [0.0, 0.0, 0.0]
            self.landed = True
        self.acc_thrust = [0.0, 0.0, 0.0]
        self.roll_rad = self.pitch_rad = 0.0
        self._last_tilt_rad = (0.0, 0.0)
        self.yaw_rate_rad_s = 0.0
        self.body_rates_rad_s = (0.0, 0.0, 0.0)
        self._yaw_target_rad = self.yaw_rad
        self._tilt_yaw.reset()
        self._update_battery(dt_s, flying=False)

    def _update_noise(self, dt_s: float) -> None:
        if self.gps_noise_m > 0.0:
            # first-order Gauss-Markov GPS error, correlation time 5 s, stationary std gps_noise_m
            tau_s = 5.0
            alpha = math.exp(-dt_s / tau_s)
            sigma = self.gps_noise_m * math.sqrt(1.0 - alpha * alpha)
            noise = self.rng.normal(0.0, sigma, 3)
            for i in range(3):
                self._gps_err[i] = alpha * self._gps_err[i] + float(noise[i]) * (0.5 if i == 2 else 1.0)
        if self.wind_gust_m_s > 0.0:
            tau_s = 3.0
            alpha = math.exp(-dt_s / tau_s)
            sigma = self.wind_gust_m_s * math.sqrt(1.0 - alpha * alpha)
            noise = self.rng.normal(0.0, sigma, 3)
            for i in range(3):
                self._gust[i] = alpha * self._gust[i] + float(noise[i]) * (0.3 if i == 2 else 1.0)

    def _stopping_point(self) -> tuple[float, float, float]:
        """Where the vehicle would stop braking at the shaper's limits (ArduPilot's ``get_stopping_point``)."""
        accel = max(self._p("WPNAV_ACCEL") / 100.0, 0.5)
        sp = math.hypot(self.vel[0], self.vel[1])
        if sp > 0.01:
            dist = sp * sp / (2.0 * accel) + sp * 0.5
            north = self.pos[0] + self.vel[0] / sp * dist
            east = self.pos[1] + self.vel[1] / sp * dist
        else:
            north, east = self.pos[0], self.pos[1]
        accel_z = max(self._p("WPNAV_ACCEL_Z") / 100.0, 0.5)
        vz = self.vel[2]
        down = self.pos[2] + math.copysign(vz * vz / (2.0 * accel_z), vz)
        return north, east, min(down, 0.0)

    def _reset_trajectory(self) -> None:
        self._traj_pos = list(self.pos)
        self._traj_vel = list(self.vel)
        self._traj_acc = list(self.acc_thrust)

    def _nav_speed_m_s(self) -> float:
        if self.speed_override_m_s is not None:
            return self.speed_override_m_s
        return self._p("WPNAV_SPEED") / 100.0

    def _mode_targets(self, dt_s: float) -> _ModeTargets:
        """(position input or None, velocity input, accel input, horizontal speed, climb, descent limits)."""
        zero = (0.0, 0.0, 0.0)
        params = self.params
        speed_h = self._nav_speed_m_s()
        speed_up = params["WPNAV_SPEED_UP"] / 100.0
        speed_dn = params["WPNAV_SPEED_DN"] / 100.0
        m = self.mode
        if self.landed and m not in (CopterMode.GUIDED, CopterMode.AUTO):
            return tuple(self.pos), zero, zero, speed_h, speed_up, speed_dn  # type: ignore[return-value]
        if m == CopterMode.GUIDED:
            g = self._guided
            if self.landed and g.submode != "takeoff":
                return tuple(self.pos), zero, zero, speed_h, speed_up, speed_dn  # type: ignore[return-value]
            # ModeGuided::get_timeout_ms(): MAX(GUID_TIMEOUT, 0.1) s, so a timeout ≤ 0 cannot ignore every command
            timed_out = (self.time_s - g.update_time_s) > max(params["GUID_TIMEOUT"], 0.1)
            if g.submode == "takeoff":
                if abs(self.pos[2] - g.pos_ned_m[2]) < 0.1 and abs(self.vel[2]) < 0.2:
                    self._guided = _Guided(submode="pos", pos_ned_m=g.pos_ned_m, update_time_s=self.time_s)
                return g.pos_ned_m, zero, zero, speed_h, speed_up, speed_dn
            if g.submode == "pos":
                return g.pos_ned_m, zero, zero, speed_h, speed_up, speed_dn
            if timed_out and self._yaw.mode == "rate":
                self._yaw = _Yaw(mode="hold", target_rad=self._yaw_cmd_rad)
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
                return g.pos_ned_m, vel, acc, speed_h, speed_up, speed_dn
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
            vel = (vel[0], vel[1], max(-speed_up, min(speed_dn, vel[2])))
            acc = (acc[0], acc[1], max(-accel_z, min(accel_z, acc[2])))
            return None, vel, acc, math.inf, math.inf, math.inf
        if m in (CopterMode.LOITER, CopterMode.BRAKE, CopterMode.POSHOLD):
            return self._hold_pos, zero, zero, speed_h, speed_up, speed_dn
        if m == CopterMode.FOLLOW:
            return self._follow_targets()
        if m == CopterMode.LAND:
            return self._land_targets(speed_h)
        if m == CopterMode.RTL:
            return self._rtl_targets(speed_h, speed_up, speed_dn)
        if m == CopterMode.AUTO:
            return self._auto_targets(speed_h, speed_up, speed_dn)
        if m == CopterMode.ALT_HOLD:
            return None, (0.0, 0.0, 0.0), zero, math.inf, speed_up, speed_dn
        # STABILIZE (no RC: throttle at minimum): level attitude, controlled descent
        return None, (self.vel[0], self.vel[1], 3.0), zero, math.inf, speed_up, 3.0

    def _follow_targets(
        self,
    ) -> _ModeTargets:
        """``ModeFollow::run`` (see :mod:`swarm_follow.sim.follow`): the offset point's position and velocity
        into the shaper at WPNAV speeds, yaw per FOLL_YAW_BEHAVE; no valid estimate → velocity 0, yaw held."""
        params = self.params
        own = self.reported_ned()
        text = self.follow.init_offsets_if_required(own)
        if text is not None:
            self._text(SEVERITY_INFO, text)
        speed_h = params["WPNAV_SPEED"] / 100.0  # wp_nav->get_default_speed_NE_cms(), not DO_CHANGE_SPEED
        speed_up = params["WPNAV_SPEED_UP"] / 100.0
        speed_dn = params["WPNAV_SPEED_DN"] / 100.0
        target = self.follow.offset_target()
        if target is None:
            self._yaw = _Yaw(mode="hold", target_rad=self._yaw_cmd_rad)
            return None, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), math.inf, speed_up, speed_dn
        yaw_rad, _yaw_rate = ap_follow.follow_yaw_rad(
            int(params["FOLL_YAW_BEHAVE"]),
            target,
            (self._traj_pos[0], self._traj_pos[1], self._traj_pos[2]),
            self._yaw_cmd_rad,
        )
        self._yaw = _Yaw(mode="fixed", target_rad=wrap_pi(yaw_rad))
        return target.pos_ned_m, target.vel_ned_m_s, target.acc_ned_m_s2, speed_h, speed_up, speed_dn

    def handle_lead_message(self, sender_sysid: int, lead: ap_follow.LeadPosition | None) -> bool:
        """AP_Follow's look at a received MAVLink message (``lead``: its GLOBAL_POSITION_INT fields, None
        for another type), from any system; True when taken as the lead's position."""
        return self.follow.handle_message(
            sender_sysid, self.sysid, self.time_boot_ms, lead, self._lead_to_ned
        )

    def _lead_to_ned(
        self, lat_deg: float, lon_deg: float, alt_m: float, relative: bool
    ) -> tuple[float, float, float] | None:
        if not self.ready:  # no EKF origin yet: Location::get_vector_from_origin_NEU fails
            return None
        if not (abs(lat_deg) <= 90.0 and abs(lon_deg) <= 180.0):
            return None  # ArduPilot would compute a meaningless far point (then DIST_MAX); refused here
        north, east, _ = self.frame.to_ned(lat_deg, lon_deg, self.origin_alt_m)
        down = self.home_ned_m[2] - alt_m if relative else self.origin_alt_m - alt_m
        return north, east, down

    @property
    def time_boot_ms(self) -> int:
        """The autopilot clock (``AP_HAL::millis()``): simulated milliseconds since boot."""
        return int(self.time_s * 1000.0)

    def _land_descent_rate_m_s(self) -> float:
        """``Mode::land_run_vertical_control``: a sqrt_controller towards LAND_ALT_LOW (gain PSC_POSZ_P,
        WPNAV_ACCEL_Z), between LAND_SPEED and LAND_SPEED_HIGH (0: WPNAV_SPEED_DN), so the descent slows
        smoothly into the last LAND_ALT_LOW instead of stepping down there."""
        low_m = max(self._p("LAND_ALT_LOW"), 100.0) / 100.0
        high = self._p("LAND_SPEED_HIGH")
        fast_m_s = (high if high > 0 else self._p("WPNAV_SPEED_DN")) / 100.0
        slow_m_s = abs(self._p("LAND_SPEED")) / 100.0
        rate = sqrt_controller(
            self.altitude_rel_m - low_m,
            self._p("PSC_POSZ_P"),
            max(self._p("WPNAV_ACCEL_Z") / 100.0, 0.1),
            0.0,
        )
        return max(slow_m_s, min(max(fast_m_s, slow_m_s), rate))

    def _land_targets(self, speed_h: float, north_east: tuple[float, float] | None = None) -> _ModeTargets:
        n, e = north_east if north_east is not None else (self._hold_pos[0], self._hold_pos[1])
        rate = self._land_descent_rate_m_s()
        # horizontal position hold; vertical velocity input (position input far below the vehicle)
        return (n, e, self.pos[2] + 1000.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), speed_h, 1.0, rate

    def _rtl_targets(self, speed_h: float, speed_up: float, speed_dn: float) -> _ModeTargets:
        zero = (0.0, 0.0, 0.0)
        rtl_speed = self._p("RTL_SPEED") / 100.0
        speed = rtl_speed if rtl_speed > 0 else speed_h
        return_down = min(self.home_ned_m[2] - self._p("RTL_ALT") / 100.0, self._rtl_entry_down)
        hn, he, _ = self.home_ned_m
        if self._rtl_stage == "climb":
            target = (self._hold_pos[0], self._hold_pos[1], return_down)
            if self.pos[2] <= return_down + 0.3:
                self._rtl_stage = "return"
                self._reset_trajectory()
            return target, zero, zero, speed, speed_up, speed_dn
        if self._rtl_stage == "return":
            target, vel, acc = self._rtl_return_leg(hn, he, return_down, speed)
            if (
                math.hypot(self.pos[0] - hn, self.pos[1] - he) < 0.5
                and math.hypot(self.vel[0], self.vel[1]) < 0.3
            ):
                self._rtl_stage = "loiter"
                self._rtl_stage_time_s = self.time_s
            return target, vel, acc, speed, speed_up, speed_dn
        if self._rtl_stage == "loiter":
            if self.time_s - self._rtl_stage_time_s >= self._p("RTL_LOIT_TIME") / 1000.0:
                self._rtl_stage = "land"
            return (hn, he, return_down), zero, zero, speed, speed_up, speed_dn
        return self._land_targets(speed, (hn, he))

    def _rtl_return_leg(
        self, home_n: float, home_e: float, down: float, speed_m_s: float
    ) -> tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]:
        """RTL's way home as AC_WPNav flies it: one S-curve leg (WPNAV_JERK, WPNAV_ACCEL, the RTL speed)
        from where the return began, as position + velocity + acceleration targets (planned once)."""
        if self._rtl_leg is None:  # from the stopping point at RTL's start, as ModeRTL builds its path
            origin = (self._hold_pos[0], self._hold_pos[1])
            curve = StraightSCurve(
                math.hypot(home_n - origin[0], home_e - origin[1]),
                max(self._p("WPNAV_JERK"), 0.1),
                max(self._p("WPNAV_ACCEL") / 100.0, 0.1),
                max(speed_m_s, 0.1),
            )
            self._rtl_leg = (origin, self.time_s, curve)
        (origin_n, origin_e), start_s, curve = self._rtl_leg
        length_m = curve.length_m
        un, ue = ((home_n - origin_n) / length_m, (home_e - origin_e) / length_m) if length_m > 0 else (0, 0)
        dist_m, vel_m_s, acc_m_s2 = curve.at(self.time_s - start_s)
        return (
            (origin_n + un * dist_m, origin_e + ue * dist_m, down),
            (un * vel_m_s, ue * vel_m_s, 0.0),
            (un * acc_m_s2, ue * acc_m_s2, 0.0),
        )

    def _auto_targets(self, speed_h: float, speed_up: float, speed_dn: float) -> _ModeTargets:
        zero = (0.0, 0.0, 0.0)
        hold = (tuple(self.pos), zero, zero, speed_h, speed_up, speed_dn)
        for _ in range(len(self.mission) + 1):  # skip DO and unsupported items within one step
            if self._auto_done or self.mission_current >= len(self.mission) or self.mission_current < 1:
                if not self._auto_done:
                    self._auto_done = True
                    self._text(SEVERITY_INFO, "Mission complete")
                    self._hold_pos = self._stopping_point()
                if self.landed:
                    return hold  # type: ignore[return-value]
                return self._hold_pos, zero, zero, speed_h, speed_up, speed_dn
            item = self.mission[self.mission_current]
            if item.command == CMD_DO_CHANGE_SPEED:
                self.change_speed(item.param2)
                self._advance_mission(reached=False)
                continue
            if item.command not in _NAV_COMMANDS:
                self._text(SEVERITY_WARNING, f"Skipping invalid cmd #{item.seq}")
                self._advance_mission(reached=False)
                continue
            return self._auto_nav(item, speed_h, speed_up, speed_dn)
        return hold  # type: ignore[return-value]

    def _advance_mission(self, reached: bool) -> None:
        if reached:
            self._emit(MissionItemReached(self.mission_current))
            self._text(SEVERITY_INFO, f"Reached command #{self.mission_current}")
        self._auto_item_started = False
        self._auto_hold_until_s = None
        nxt = self.mission_current + 1
        if nxt >= len(self.mission):
            self._auto_done = True
            self._text(SEVERITY_INFO, "Mission complete")
            self._hold_pos = (
                self._stopping_point() if not self.landed else (self.pos[0], self.pos[1], self.pos[2])
            )
            return
        self._set_mission_current(nxt)

    def _auto_nav(self, item: MissionItem, speed_h: float, speed_up: float, speed_dn: float) -> _ModeTargets:
        zero = (0.0, 0.0, 0.0)
        if not self._auto_item_started:
            self._auto_item_started = True
            self._auto_hold_until_s = None
            self._rtl_stage = "climb"
            self._rtl_stage_time_s = self.time_s
            self._rtl_leg = None
            self._rtl_entry_down = self.pos[2]
            self._hold_pos = (self.pos[0], self.pos[1], self.pos[2])
            if item.command == CMD_NAV_TAKEOFF:
                self._text(SEVERITY_INFO, f"Mission: {item.seq} Takeoff")
                if self.landed:
                    self.landed = False
                    self._touchdown_since_s = None
            else:
                self._text(
                    SEVERITY_INFO,
                    f"Mission: {item.seq} {'WP' if item.command == CMD_NAV_WAYPOINT else item.command}",
                )
            target = self.mission_item_ned(item)
            self._auto_target = target if target is not None else (self.pos[0], self.pos[1], self.pos[2])
        target = self._auto_target
        cmd = item.command
        if self.landed and cmd != CMD_NAV_TAKEOFF:
            return tuple(self.pos), zero, zero, speed_h, speed_up, speed_dn  # type: ignore[return-value]
        if cmd == CMD_NAV_TAKEOFF:
            down = self.home_ned_m[2] - max(item.z, 1.0)
            tgt = (self._hold_pos[0], self._hold_pos[1], down)
            if abs(self.pos[2] - down) < 0.3:
                self._advance_mission(reached=True)
            return tgt, zero, zero, speed_h, speed_up, speed_dn
        if cmd == CMD_NAV_RETURN_TO_LAUNCH:
            result = self._rtl_targets(speed_h, speed_up, speed_dn)
            return result
        if cmd == CMD_NAV_LAND:
            dist = math.hypot(self.pos[0] - target[0], self.pos[1] - target[1])
            if dist > 1.0 and self._rtl_stage == "climb":
                return (
                    (target[0], target[1], self.pos[2] if not self._auto_item_started else self._hold_pos[2]),
                    zero,
                    zero,
                    speed_h,
                    speed_up,
                    speed_dn,
                )
            self._rtl_stage = "land"
            return self._land_targets(speed_h, (target[0], target[1]))
        # waypoint / loiter
        radius_m = max(self._p("WPNAV_RADIUS") / 100.0, 0.05)
        dist3 = math.dist(self.pos, target)
        if self._auto_hold_until_s is None and dist3 <= radius_m:
            hold_s = item.param1 if cmd in (CMD_NAV_WAYPOINT, CMD_NAV_LOITER_TIME) else math.inf
            self._auto_hold_until_s = self.time_s + max(hold_s, 0.0)
        if self._auto_hold_until_s is not None and self.time_s >= self._auto_hold_until_s:
            self._advance_mission(reached=True)
        return target, zero, zero, speed_h, speed_up, speed_dn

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

    # ------------------------------------------------------------------ shaping and tracking

    def _shape(
        self,
        dt_s: float,
        pos_in: tuple[float, float, float] | None,
        vel_in: tuple[float, float, float],
        acc_in: tuple[float, float, float],
        speed_h: float,
        speed_up: float,
        speed_dn: float,
    ) -> None:
        p, v, a = self._traj_pos, self._traj_vel, self._traj_acc
        params = self.params
        accel_h = max(params["WPNAV_ACCEL"] / 100.0, 0.1)
        accel_z = max(params["WPNAV_ACCEL_Z"] / 100.0, 0.1)
        jerk_h = max(params["PSC_JERK_XY"], 0.1)
        jerk_z = max(params["PSC_JERK_Z"], 0.1)
        vn, ve, vd = vel_in
        if pos_in is not None:
            if math.isfinite(pos_in[0]):
                cn, ce = _sqrt_controller_2d(
                    pos_in[0] - p[0], pos_in[1] - p[1], 0.5 * jerk_h / accel_h, 0.5 * accel_h, dt_s
                )
                cn, ce = _limit_2d(cn, ce, speed_h)
                vn, ve = vn + cn, ve + ce
            cd = sqrt_controller(pos_in[2] - p[2], 0.5 * jerk_z / accel_z, 0.5 * accel_z, dt_s)
            cd = max(-speed_up, min(speed_dn, cd))
            vd += cd
        # horizontal: shape_vel_accel_xy
        tn, te = _sqrt_controller_2d(vn - v[0], ve - v[1], jerk_h / accel_h, jerk_h, dt_s)
        tn, te = _limit_2d(tn, te, accel_h)
        tn, te = tn + acc_in[0], te + acc_in[1]
        dn, de = _limit_2d(tn - a[0], te - a[1], jerk_h * dt_s)
        a[0] += dn
        a[1] += de
        # while the vehicle is tilt-limited, the trajectory must not run away from it (AP_Math/control.cpp
        # update_pos_vel_accel_xy): no position step that grows the position error along the limit, and no
        # velocity step component that grows the velocity error along it
        dp_n = v[0] * dt_s + 0.5 * a[0] * dt_s * dt_s
        dp_e = v[1] * dt_s + 0.5 * a[1] * dt_s * dt_s
        dv_n, dv_e = a[0] * dt_s, a[1] * dt_s
        ln, le = self._limit_h
        if ln or le:
            if dp_n * ln + dp_e * le > 0.0 and self._pos_err_h[0] * ln + self._pos_err_h[1] * le > 0.0:
                dp_n = dp_e = 0.0
            norm = math.hypot(ln, le)
            un, ue = ln / norm, le / norm
            dot_delta = dv_n * un + dv_e * ue
            if self._vel_err_h[0] * un + self._vel_err_h[1] * ue > 0.0 and dot_delta > 0.0:
                dv_n, dv_e = dv_n - un * dot_delta, dv_e - ue * dot_delta
        p[0] += dp_n
        v[0] += dv_n
        p[1] += dp_e
        v[1] += dv_e
        # vertical: shape_vel_accel
        td = sqrt_controller(vd - v[2], jerk_z / accel_z, jerk_z, dt_s)
        td = max(-accel_z, min(accel_z, td)) + acc_in[2]
        a[2] += max(-jerk_z * dt_s, min(jerk_z * dt_s, td - a[2]))
        p[2] += v[2] * dt_s + 0.5 * a[2] * dt_s * dt_s
        v[2] += a[2] * dt_s
        if p[2] > 0.0 and (self.mode in (CopterMode.LAND, CopterMode.RTL, CopterMode.AUTO) or v[2] > 0):
            # never plan below the ground: the land detector takes over there
            p[2] = 0.0
            v[2] = min(v[2], 0.5)
            a[2] = min(a[2], 0.0)

    def _track(self, dt_s: float) -> None:
        # unrolled scalar form of the per-axis loops (same operations in the same order: bit-identical)
        params = self.params
        p_t, v_t, a_t = self._traj_pos, self._traj_vel, self._traj_acc
        pos, vel, vel_i, acc_thrust = self.pos, self.vel, self._vel_i, self.acc_thrust
        kp_pos = params["PSC_POSXY_P"]
        velocity_control = self.mode == CopterMode.GUIDED and self._guided.submode in ("velaccel", "accel")
        if velocity_control and int(params["GUID_OPTIONS"]) & 16:
            kp_pos = 0.0
            p_t[0], p_t[1] = pos[0], pos[1]
        kv = params["PSC_VELXY_P"]
        ki = params["PSC_VELXY_I"]
        pos_err_n, pos_err_e = p_t[0] - pos[0], p_t[1] - pos[1]
        err_n = v_t[0] + kp_pos * pos_err_n - vel[0]
        err_e = v_t[1] + kp_pos * pos_err_e - vel[1]
        # AC_PID_2D::update_i: the integrator may not grow along the last limit vector; |I| ≤ IMAX
        i_len = math.hypot(vel_i[0], vel_i[1])
        di_n, di_e = ki * err_n * dt_s, ki * err_e * dt_s
        vel_i[0] += di_n
        vel_i[1] += di_e
        ln, le = self._limit_h
        if di_n * ln + di_e * le > 0.0:
            vel_i[0], vel_i[1] = _limit_2d(vel_i[0], vel_i[1], i_len)
        vel_i[0], vel_i[1] = _limit_2d(vel_i[0], vel_i[1], params["PSC_VELXY_IMAX"] / 100.0)
        a_cmd_n = a_t[0] + kv * err_n + vel_i[0]
        a_cmd_e = a_t[1] + kv * err_e + vel_i[1]
        vz_cmd = v_t[2] + params["PSC_POSZ_P"] * (p_t[2] - pos[2])
        a_cmd_d = a_t[2] + params["PSC_VELZ_P"] * (vz_cmd - vel[2])
        a_max_h = GRAVITY_M_S2 * math.tan(math.radians(max(min(params["ANGLE_MAX"], 8000.0), 1000.0) / 100.0))
        limited = a_cmd_n * a_cmd_n + a_cmd_e * a_cmd_e > a_max_h * a_max_h
        self._limit_h = (a_cmd_n, a_cmd_e) if limited else (0.0, 0.0)
        self._pos_err_h = (pos_err_n, pos_err_e)
        self._vel_err_h = (err_n, err_e)
        a_cmd_n, a_cmd_e = _limit_2d(a_cmd_n, a_cmd_e, a_max_h)
        a_cmd_d = max(-GRAVITY_M_S2, min(GRAVITY_M_S2 * 0.8, a_cmd_d))
        tau_h = max(params["ATC_INPUT_TC"], 0.01)
        alpha_h = min(1.0, dt_s / tau_h)
        alpha_z = min(1.0, dt_s / _THRUST_LAG_Z_S)
        acc_thrust[0] += (a_cmd_n - acc_thrust[0]) * alpha_h
        acc_thrust[1] += (a_cmd_e - acc_thrust[1]) * alpha_h
        acc_thrust[2] += (a_cmd_d - acc_thrust[2]) * alpha_z
        # air-relative quadratic drag; the thrust term above compensates through the loops
        wind, gust = self.wind_ned_m_s, self._gust
        rel_n = vel[0] - (wind[0] + gust[0])
        rel_e = vel[1] - (wind[1] + gust[1])
        rel_d = vel[2] - (wind[2] + gust[2])
        rel_speed = math.sqrt(rel_n**2 + rel_e**2 + rel_d**2)
        k_quad, k_lin = DRAG_QUADRATIC_PER_M, DRAG_MOMENTUM_PER_S
        acc = acc_thrust[0] - (k_quad * rel_speed + k_lin) * rel_n
        pos[0] += vel[0] * dt_s + 0.5 * acc * dt_s * dt_s
        vel[0] += acc * dt_s
        acc = acc_thrust[1] - (k_quad * rel_speed + k_lin) * rel_e
        pos[1] += vel[1] * dt_s + 0.5 * acc * dt_s * dt_s
        vel[1] += acc * dt_s
        acc = acc_thrust[2] - k_quad * rel_speed * rel_d
        pos[2] += vel[2] * dt_s + 0.5 * acc * dt_s * dt_s
        vel[2] += acc * dt_s
        # attitude that produces the horizontal thrust acceleration
        yaw_rad = self.yaw_rad
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        a_fwd = c * acc_thrust[0] + s * acc_thrust[1]
        a_right = -s * acc_thrust[0] + c * acc_thrust[1]
        g_eff = max(GRAVITY_M_S2 - acc_thrust[2], 1.0)
        pitch_rad = -math.atan2(a_fwd, g_eff)
        self.pitch_rad = pitch_rad
        self.roll_rad = math.atan2(a_right * math.cos(pitch_rad), g_eff)

    def _update_yaw(self, dt_s: float) -> None:
        y = self._yaw
        params = self.params
        slew = math.radians(max(params["ATC_SLEW_YAW"], 100.0) / 100.0)
        if y.mode == "rate":
            rate = max(-slew, min(slew, y.rate_rad_s))
            self._yaw_cmd_rad = wrap_pi(self._yaw_cmd_rad + rate * dt_s)
        else:
            if y.mode == "look_ahead":
                sp = math.hypot(self._traj_vel[0], self._traj_vel[1])
                if sp > 1.0:
                    y.target_rad = math.atan2(self._traj_vel[1], self._traj_vel[0])
            elif y.mode == "hold":
                y.target_rad = self._yaw_cmd_rad
            if self.mode == CopterMode.AUTO and int(params["WP_YAW_BEHAVIOR"]) != 0:
                sp = math.hypot(self._traj_vel[0], self._traj_vel[1])
                if sp > 1.0:
                    y.target_rad = math.atan2(self._traj_vel[1], self._traj_vel[0])
            err = wrap_pi(y.target_rad - self._yaw_cmd_rad)
            self._yaw_cmd_rad = wrap_pi(self._yaw_cmd_rad + max(-slew * dt_s, min(slew * dt_s, err)))
        tau = max(params["ATC_INPUT_TC"], 0.01)
        delta = wrap_pi(self._yaw_cmd_rad - self._yaw_target_rad) * min(1.0, dt_s / tau)
        self._yaw_target_rad = wrap_pi(self._yaw_target_rad + delta)
        # the tilt's rates, and the heading's departure from its target that they cause (module docstring)
        roll, pitch = self.roll_rad, self.pitch_rad
        roll_rate = (roll - self._last_tilt_rad[0]) / dt_s
        pitch_rate = (pitch - self._last_tilt_rad[1]) / dt_s
        self._last_tilt_rad = (roll, pitch)
        error_rate = 0.0
        if int(params["SIM_YAW_TILT"]):
            error_rate = self._tilt_yaw.step(dt_s, roll, pitch, pitch_rate)
        else:
            self._tilt_yaw.reset()
        self.yaw_rad = wrap_pi(self._yaw_target_rad + self._tilt_yaw.error_rad)
        self.yaw_rate_rad_s = delta / dt_s + error_rate
        self.body_rates_rad_s = body_rates_rad_s(roll, pitch, roll_rate, pitch_rate, self.yaw_rate_rad_s)

    def attitude_rates_rad_s(self) -> tuple[float, float, float]:
        """ATTITUDE's (rollspeed, pitchspeed, yawspeed): the body rates (p, q, r), or (0, 0, ψ̇) with
        ``SIM_BODY_RATES 0`` (the simulator's old idealisation, which a heading-rate reader cannot tell
        from ψ̇)."""
        if int(self.params["SIM_BODY_RATES"]):
            return self.body_rates_rad_s
        return (0.0, 0.0, self.yaw_rate_rad_s)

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

    def _update_battery(self, dt_s: float, flying: bool) -> None:
        self.current_a = 15.0 if (flying and not self.landed) else (2.0 if self.armed else 0.5)
        capacity_ah = 3.3
        self.battery_remaining_pct = max(
            0.0, self.battery_remaining_pct - self.current_a * dt_s / 3600.0 / capacity_ah * 100
        )

    @property
    def battery_voltage_v(self) -> float:
        return 12.6 - 2.0 * (1.0 - self.battery_remaining_pct / 100.0) - 0.02 * self.current_a


__all__: list[Any] = [
    "DEFAULT_PARAMS",
    "IDEAL_ATTITUDE",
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
    "TiltYawDisturbance",
    "Truth",
    "sqrt_controller",
    "wrap_pi",
]
