"""Safety rules for a follower's command: separation, limits, geofence, lost master.

Pure: no I/O, no clocks (every time is passed in), no logging (every intervention is *returned* so the
node can log it). Local NED metres about the node's frame; altitudes are relative to home
(``alt = home_d − pos_d``); the fence is a cylinder about ``home_ned_m`` (default the frame origin).
Per control tick (:func:`apply_safety`; :func:`apply_safety_command` for a controller ``Command``)::

    controller velocity ─▶ separation_correction ─▶ limit_command ─▶ velocity sent to the copter
                           (peers, floor, fence)    (caps, accel, floor, ceiling, fence, breach)

By concern: ``config`` (limits, records, the braking curve), ``projection`` (the QP), ``separation``,
``limits``, ``pipeline`` (both for one tick), ``supervision`` (lost master). The design notes (the
braking curve, the barrier, the projection, keep-right, the limits' order, the lost-master states) are
in docs/design/safety.md.
"""

from swarm_follow.core.safety.config import (
    FenceBreach,
    Intervention,
    Peer,
    SafetyConfig,
    SafetyError,
    brake_speed,
)
from swarm_follow.core.safety.limits import limit_command
from swarm_follow.core.safety.pipeline import SafetyResult, apply_safety, apply_safety_command
from swarm_follow.core.safety.separation import separation_correction
from swarm_follow.core.safety.supervision import (
    LOST_ACTIONS,
    MAX_MASTER_TIMEOUT_S,
    MAX_PERIOD_S,
    LostMasterMonitor,
    MasterLinkState,
    Transition,
    blend_velocity,
    default_master_timeout_s,
)

__all__ = [
    "LOST_ACTIONS",
    "MAX_MASTER_TIMEOUT_S",
    "MAX_PERIOD_S",
    "FenceBreach",
    "Intervention",
    "LostMasterMonitor",
    "MasterLinkState",
    "Peer",
    "SafetyConfig",
    "SafetyError",
    "SafetyResult",
    "Transition",
    "apply_safety",
    "apply_safety_command",
    "blend_velocity",
    "brake_speed",
    "default_master_timeout_s",
    "limit_command",
    "separation_correction",
]
