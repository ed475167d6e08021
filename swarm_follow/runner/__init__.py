"""``swarm-follow run``: fly a whole swarm on a simulator, from take-off to landing, and summarise it.

Two ways, one plan and the same node code: :func:`run_realtime_swarm` (:mod:`.realtime`, one process per
drone over real TCP MAVLink and UDP) and :func:`fly_virtual` (:mod:`.virtual`, everything in one process on
the virtual-time loop). :mod:`.settings` holds what a run takes and its checks, :mod:`.plan` the ground
layout, the slot assignment and the node configs, :mod:`.summary` what a run leaves besides the logs.
"""

from swarm_follow.runner.plan import SwarmPlan, follower_config, make_node, master_config, plan_swarm
from swarm_follow.runner.realtime import RealtimeRun, run_realtime_swarm
from swarm_follow.runner.settings import (
    EXIT_INTERRUPTED,
    EXIT_TIME_LIMIT,
    GROUND_SPACING_M,
    HOST_PAUSE_S,
    UPV_HOME,
    RunSettings,
    check_geometry,
    check_timing,
    master_timeout_default_s,
    max_master_timeout_s,
)
from swarm_follow.runner.summary import (
    common_frame,
    format_summary,
    memory_logs_frames,
    summarize,
    write_extras,
)
from swarm_follow.runner.virtual import (
    FlightResult,
    VirtualResult,
    fly_virtual,
    fly_virtual_async,
    run_virtual_swarm,
)

__all__ = [
    "EXIT_INTERRUPTED",
    "EXIT_TIME_LIMIT",
    "GROUND_SPACING_M",
    "HOST_PAUSE_S",
    "UPV_HOME",
    "FlightResult",
    "RealtimeRun",
    "RunSettings",
    "SwarmPlan",
    "VirtualResult",
    "check_geometry",
    "check_timing",
    "common_frame",
    "fly_virtual",
    "fly_virtual_async",
    "follower_config",
    "format_summary",
    "make_node",
    "master_config",
    "master_timeout_default_s",
    "max_master_timeout_s",
    "memory_logs_frames",
    "plan_swarm",
    "run_realtime_swarm",
    "run_virtual_swarm",
    "summarize",
    "write_extras",
]
