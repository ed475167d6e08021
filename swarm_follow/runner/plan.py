"""The swarm plan of a run: where each vehicle stands on the ground, which slot each follower holds, and
the node configs (master and followers) built from the settings and the plan.

Vehicle 0 (sysid 1) is the master, at the home point; the followers stand on the ground in a line to its
right, :data:`GROUND_SPACING_M` apart (the simulator's ``line`` layout); the optimal assignment
(:mod:`swarm_follow.core.assignment`) gives each follower the air slot nearest its ground position (sum of
squared distances).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from swarm_follow.core import formations
from swarm_follow.core.geo import LocalFrame
from swarm_follow.missions import PilotTrack, WaypointMission
from swarm_follow.nodes.follower_config import FollowerConfig
from swarm_follow.nodes.master import MasterConfig
from swarm_follow.runner.settings import GROUND_SPACING_M, RunSettings


@dataclass(frozen=True)
class SwarmPlan:
    """Where each vehicle starts and which slot each follower holds."""

    n_uavs: int
    master_slot: int
    ground_ne_m: np.ndarray
    """(n_uavs, 2) ground positions about the home point; row 0 is the master."""
    follower_slots: list[int]
    """follower_slots[k] = slot of vehicle k + 1."""
    offsets_body_m: np.ndarray
    """(n_uavs, 2) slot offsets relative to the master slot (right_m, forward_m)."""
    homes: list[tuple[float, float, float, float]] = field(default_factory=list)
    """Per vehicle: lat_deg, lon_deg, alt_m, heading_deg."""


def plan_swarm(settings: RunSettings) -> SwarmPlan:
    """Ground layout and optimal slot assignment (see the module docstring)."""
    n_uavs = settings.followers + 1
    formation = formations.get_formation(settings.formation)
    master_slot = formation.master_slot(n_uavs)
    offsets = formation.body_offsets(n_uavs, settings.spacing_m)
    offsets = offsets - offsets[master_slot]
    home_heading_rad = math.radians(settings.home[3])
    air_ne = formations.slot_offsets_ned(formation, n_uavs, settings.spacing_m, home_heading_rad)
    air_ne = air_ne - air_ne[master_slot]
    free_slots = formations.follower_slots(formation, n_uavs)
    # The simulator's "line" layout: vehicle i stands i·GROUND_SPACING_M to the right of home.
    ground_body = [(i * GROUND_SPACING_M, 0.0) for i in range(n_uavs)]
    ground_ne = np.array(
        [formations.body_to_ned(r, f, home_heading_rad) for r, f in ground_body], dtype=float
    )
    from swarm_follow.core import assignment

    chosen = assignment.assign_slots(ground_ne[1:], air_ne[free_slots])
    follower_slots = [free_slots[int(j)] for j in chosen]
    frame = LocalFrame(settings.home[0], settings.home[1], settings.home[2])
    homes = []
    for north_m, east_m in ground_ne:
        lat_deg, lon_deg, _ = frame.to_geodetic(float(north_m), float(east_m), 0.0)
        homes.append((lat_deg, lon_deg, settings.home[2], settings.home[3]))
    return SwarmPlan(
        n_uavs=n_uavs,
        master_slot=master_slot,
        ground_ne_m=ground_ne,
        follower_slots=follower_slots,
        offsets_body_m=offsets,
        homes=homes,
    )


def master_config(settings: RunSettings, mission: PilotTrack | WaypointMission) -> MasterConfig:
    """The scripted master of a simulated run."""
    return MasterConfig(
        period_s=settings.period_s,
        mission=mission,
        takeoff_alt_m=settings.takeoff_alt_m,
        expected_followers=settings.followers,
        control_rate_hz=settings.control_rate_hz,
    )


def follower_config(settings: RunSettings, plan: SwarmPlan, index: int) -> FollowerConfig:
    """The follower on vehicle ``index`` (1..followers) of a run: its slot from the plan, the rest from
    the settings (what ``RealtimeRun`` passes on each follower's command line)."""
    return FollowerConfig(
        slot_index=plan.follower_slots[index - 1],
        n_uavs=plan.n_uavs,
        formation=settings.formation,
        spacing_m=settings.spacing_m,
        controller=settings.controller,
        estimator=settings.estimator,
        control_rate_hz=settings.control_rate_hz,
        publish_period_s=settings.period_s,
        takeoff_alt_m=settings.takeoff_alt_m,
        master_sysid=1,
        controller_params=dict(settings.controller_params),
        estimator_params=dict(settings.estimator_params),
        landing_spacing_m=settings.landing_spacing_m,
        formation_heading=settings.formation_heading,
        formation_turn_rate_deg_s=settings.formation_turn_rate_deg_s,
        master_timeout_s=settings.effective_master_timeout_s,
        lost_action=settings.lost_action,
        lost_action_after_s=settings.lost_action_after_s,
        safety=settings.safety,
    )


def make_node(
    settings: RunSettings, plan: SwarmPlan, mission: PilotTrack | WaypointMission, io: Any, index: int
) -> Any:
    """The node of vehicle ``index`` of a run flown in this process (0: the master, else a follower) on
    ``io`` (a :class:`swarm_follow.nodes.common.NodeIO`); shared by virtual-time and in-process flights."""
    from swarm_follow.nodes.follower import FollowerNode
    from swarm_follow.nodes.master import MasterNode

    if index == 0:
        return MasterNode(io, master_config(settings, mission))
    return FollowerNode(io, follower_config(settings, plan, index))
