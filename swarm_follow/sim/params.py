"""The simulated copter's parameter table: ArduCopter names, defaults and MAV_PARAM_TYPEs, in PARAM_VALUE
index order (what each one means here: ``docs/design/simulator.md``, "Parameters")."""

from __future__ import annotations

from enum import IntEnum


class ParamType(IntEnum):
    """MAV_PARAM_TYPE values ArduPilot reports."""

    INT8 = 2
    INT16 = 4
    INT32 = 6
    REAL32 = 9


INT_RANGES = {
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
    # AP_Vehicle's FLTMODE_GCSBLOCK: modes a GCS may not select (bit order: modes.GCS_BLOCKABLE_MODES)
    "FLTMODE_GCSBLOCK": (0, ParamType.INT32),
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
    "WPNAV_ACCEL_C": (0, ParamType.REAL32),
    "WPNAV_ACCEL_Z": (100, ParamType.REAL32),
    "WPNAV_JERK": (1, ParamType.REAL32),
    "WPNAV_RADIUS": (200, ParamType.REAL32),
    "WPNAV_SPEED": (1000, ParamType.REAL32),
    "WPNAV_SPEED_DN": (150, ParamType.REAL32),
    "WPNAV_SPEED_UP": (250, ParamType.REAL32),
    "WP_YAW_BEHAVIOR": (2, ParamType.INT8),
}
PARAM_ALIASES = {"SYSID_THISMAV": "MAV_SYSID", "SYSID_MYGCS": "MAV_GCS_SYSID"}
IDEAL_ATTITUDE: dict[str, float] = {"SIM_BODY_RATES": 0.0}
"""Simulator parameters for an exact attitude readout: yawspeed is the rate of the heading held, not a body
rate made of per-step differences (the heading itself is then held exactly, as with the defaults): for
flights that test something else against bounds set without SITL's noise of rates."""
