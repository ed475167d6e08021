"""Mission items as the simulated copter stores them (MISSION_ITEM_INT's fields), the MAV_CMD numbers
its AUTO mode flies and the MAV_FRAMEs it takes positions in."""

from __future__ import annotations

from dataclasses import dataclass

# MAV_CMD numbers used in missions
CMD_NAV_WAYPOINT = 16
CMD_NAV_LOITER_UNLIM = 17
CMD_NAV_LOITER_TIME = 19
CMD_NAV_RETURN_TO_LAUNCH = 20
CMD_NAV_LAND = 21
CMD_NAV_TAKEOFF = 22
CMD_DO_CHANGE_SPEED = 178
NAV_COMMANDS = frozenset(
    {
        CMD_NAV_WAYPOINT,
        CMD_NAV_LOITER_UNLIM,
        CMD_NAV_LOITER_TIME,
        CMD_NAV_RETURN_TO_LAUNCH,
        CMD_NAV_LAND,
        CMD_NAV_TAKEOFF,
    }
)
FRAMES_ABSOLUTE = frozenset({0, 5})  # MAV_FRAME_GLOBAL(_INT): altitude AMSL
_FRAMES_RELATIVE = frozenset({3, 6, 10, 11})  # relative to home; terrain frames over flat ground
GLOBAL_FRAMES = FRAMES_ABSOLUTE | _FRAMES_RELATIVE
LOCAL_FRAMES = frozenset({1, 7, 8, 9})  # LOCAL_NED, LOCAL_OFFSET_NED, BODY_NED, BODY_OFFSET_NED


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
