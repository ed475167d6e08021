"""The logs' columns, names and units defined once (:data:`MASTER_COLUMNS`, :data:`FOLLOWER_COLUMNS`,
:data:`TRUTH_COLUMNS`), the run folder's file names and the thesis' CSV header."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # pandas is imported where a log is read, not by a node that only writes one
    pass


MISSION_PHASE = "mission"
"""The master's phase while it flies the mission: the metrics' following phase."""

MASTER_LOG = "master.csv"
TRUTH_LOG = "truth.csv"
TRUTH_GAP_S = 1.0
"""A follower log ending this long before the mission phase does is continued from the truth record."""
SUMMARY_JSON = "summary.json"
THESIS_COLUMNS: tuple[str, ...] = (
    "Tiempo",
    "Distancia",
    "Error",
    "Master_track",
    "Master_heading",
    "Esclavo_track",
    "Esclavo_heading",
    "Master_lat",
    "Master_lon",
    "Esclavo_lat",
    "Esclavo_lon",
)
"""The thesis' CSV header (ArduSim FollowMe, UPV 2021)."""


def follower_log_name(follower: str | int) -> str:
    """``follower_<id>.csv``."""
    return f"follower_{follower}.csv"


# --------------------------------------------------------------------------------------------- columns


@dataclass(frozen=True)
class Column:
    """A log column: name (with its unit suffix), unit and a one-line description."""

    name: str
    unit: str
    description: str

    def __str__(self) -> str:
        return self.name


_C = Column

_OWN_STATE: tuple[Column, ...] = (
    _C("lat_deg", "deg", "latitude (WGS84) of the latest position fix"),
    _C("lon_deg", "deg", "longitude (WGS84) of the latest position fix"),
    _C("alt_rel_m", "m", "altitude above home"),
    _C("north_m", "m", "position north of the run's reference point"),
    _C("east_m", "m", "position east of the run's reference point"),
    _C("down_m", "m", "position below the run's reference point"),
    _C("vel_n_m_s", "m/s", "velocity north"),
    _C("vel_e_m_s", "m/s", "velocity east"),
    _C("vel_d_m_s", "m/s", "velocity down"),
)

MASTER_COLUMNS: tuple[Column, ...] = (
    _C("t_s", "s", "host event-loop time when the fix was received (shared by all processes of a host)"),
    _C("time_boot_ms", "ms", "the master vehicle's time since boot of the fix (GLOBAL_POSITION_INT)"),
    _C("phase", "", "master node phase: start, takeoff, formation, mission, hover, landing, landed, passive"),
    *_OWN_STATE,
    _C(
        "heading_rad",
        "rad",
        "heading the autopilot holds (0 = north, π/2 = east; its attitude is a tilt after this turn), [-π, π)",
    ),
    _C(
        "heading_rate_rad_s",
        "rad/s",
        "that heading's rate (clockwise seen from above; not ATTITUDE's body rate yawspeed)",
    ),
    _C(
        "euler_yaw_rad",
        "rad",
        "ATTITUDE's Euler yaw, off the heading by about roll·pitch/2 (empty without ATTITUDE)",
    ),
    _C("acc_n_m_s2", "m/s²", "acceleration north (differentiated velocity)"),
    _C("acc_e_m_s2", "m/s²", "acceleration east"),
    _C("acc_d_m_s2", "m/s²", "acceleration down"),
    _C("cmd_vel_n_m_s", "m/s", "scripted pilot's velocity command north (empty when passive)"),
    _C("cmd_vel_e_m_s", "m/s", "scripted pilot's velocity command east"),
    _C("cmd_vel_d_m_s", "m/s", "scripted pilot's velocity command down"),
    _C("cmd_yaw_rad", "rad", "scripted pilot's heading command"),
    _C("packets_sent", "", "state packets broadcast so far"),
)
"""The master's own truth log (``master.csv``)."""

FOLLOWER_COLUMNS: tuple[Column, ...] = (
    _C("t_s", "s", "host event-loop time of the own position fix used by this tick"),
    _C("tick_s", "s", "scheduled time of the control tick (host event-loop clock)"),
    _C("tick_lateness_s", "s", "how late the tick ran after its scheduled time"),
    _C("time_boot_ms", "ms", "own vehicle's time since boot of the fix"),
    _C("phase", "", "follower phase: start, takeoff, waiting, following, holding, landing, landed"),
    *_OWN_STATE,
    _C("yaw_rad", "rad", "own heading, the one the autopilot holds (as the master's heading_rad)"),
    _C("slot_index", "", "formation slot assigned to this follower"),
    _C("offset_right_m", "m", "slot offset to the master's right (body frame)"),
    _C("offset_forward_m", "m", "slot offset ahead of the master (body frame)"),
    _C("offset_down_m", "m", "slot offset below the master"),
    _C("master_north_m", "m", "believed master position north (estimator, predicted to now)"),
    _C("master_east_m", "m", "believed master position east"),
    _C("master_down_m", "m", "believed master position down"),
    _C("master_vel_n_m_s", "m/s", "believed master velocity north"),
    _C("master_vel_e_m_s", "m/s", "believed master velocity east"),
    _C("master_vel_d_m_s", "m/s", "believed master velocity down"),
    _C("master_heading_rad", "rad", "believed master heading"),
    _C("master_heading_rate_rad_s", "rad/s", "believed master heading rate"),
    _C("frame_heading_rad", "rad", "formation frame heading at the fix's time (the slots' orientation)"),
    _C("frame_heading_rate_rad_s", "rad/s", "formation frame turn rate"),
    _C("slot_north_m", "m", "slot north from the believed master state"),
    _C("slot_east_m", "m", "slot east from the believed master state"),
    _C("slot_down_m", "m", "slot down from the believed master state"),
    _C("slot_vel_n_m_s", "m/s", "slot velocity north (feed-forward, includes ω × r)"),
    _C("slot_vel_e_m_s", "m/s", "slot velocity east"),
    _C("slot_vel_d_m_s", "m/s", "slot velocity down"),
    _C("belief_error_m", "m", "distance to the believed slot (the thesis' error)"),
    _C("cmd_vel_n_m_s", "m/s", "commanded velocity north (after limits; empty for position targets)"),
    _C("cmd_vel_e_m_s", "m/s", "commanded velocity east"),
    _C("cmd_vel_d_m_s", "m/s", "commanded velocity down"),
    _C("cmd_yaw_rad", "rad", "commanded heading"),
    _C("cmd_limited", "", "1 when a speed/accel/safety limit changed the command"),
    _C("safety_state", "", "safety layer state (ok, separation, geofence, lost_master, ...)"),
    _C("master_age_s", "s", "age of the latest accepted master packet at this tick"),
    _C("master_seq", "", "sequence number of the latest accepted master packet"),
    _C("packets_received", "", "master packets received so far"),
    _C("packets_rejected", "", "packets rejected so far (auth, stale, duplicate, malformed)"),
    _C("packets_lost", "", "packets missing from the sequence so far"),
    _C("packets_implausible", "", "master packets the plausibility gate refused so far (jumps, speeds, far)"),
    _C("sysid_collisions", "", "sysids heard in two roles so far (two vehicles sharing one MAV_SYSID)"),
    _C("commands_sent", "", "setpoints sent to the vehicle so far"),
    _C("nearest_vehicle_m", "m", "distance to the nearest other vehicle this follower knows of"),
)
"""A follower's log (``follower_<id>.csv``), one row per control tick."""


TRUTH_COLUMNS: tuple[Column, ...] = (
    _C("t_s", "s", "host event-loop time of the sample × the speed-up (the nodes' clock, as their t_s)"),
    _C("sim_time_s", "s", "simulated time of the sample"),
    _C("sysid", "", "the vehicle's MAVLink system id (a follower's log is follower_<sysid>.csv)"),
    _C("lat_deg", "deg", "true latitude (WGS84)"),
    _C("lon_deg", "deg", "true longitude (WGS84)"),
    _C("alt_rel_m", "m", "true altitude above home"),
    _C("north_m", "m", "true position north of the simulator's world home"),
    _C("east_m", "m", "true position east of the simulator's world home"),
    _C("down_m", "m", "true position below home"),
    _C("vel_n_m_s", "m/s", "true velocity north"),
    _C("vel_e_m_s", "m/s", "true velocity east"),
    _C("vel_d_m_s", "m/s", "true velocity down"),
    _C("armed", "", "1 when armed"),
    _C("landed", "", "1 when on the ground"),
)
"""The simulator's truth of every vehicle (``truth.csv``), a row per vehicle every 0.1 s simulated."""


def column_names(columns: Iterable[Column | str]) -> list[str]:
    """Names of a column list (columns may be :class:`Column` or plain strings)."""
    return [c.name if isinstance(c, Column) else str(c) for c in columns]


def columns_markdown(columns: Iterable[Column]) -> str:
    """A Markdown table ``| column | unit | meaning |`` of the given columns."""
    lines = ["| column | unit | meaning |", "|---|---|---|"]
    for c in columns:
        lines.append(f"| `{c.name}` | {c.unit or '–'} | {c.description} |")
    return "\n".join(lines) + "\n"
