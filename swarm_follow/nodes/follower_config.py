"""What a follower is told (:class:`FollowerConfig`: its slot, law, estimator, timing, lost-master
behaviour, safety) and what it counts (:class:`FollowerStats`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from swarm_follow.core import controllers, formation_frame, formations, safety
from swarm_follow.core.plausibility import PlausibilityLimits

LOST_ACTIONS = ("hold", "land", "rtl")
ARDUPILOT_FOLLOW = controllers.ARDUPILOT_FOLLOW
"""Controller name of the baseline that hands the slot to ArduPilot's FOLLOW mode (nodes/ardupilot_follow)."""


@dataclass(frozen=True)
class FollowerConfig:
    """Everything a follower needs to know to hold its slot."""

    slot_index: int
    """Slot of the formation this follower holds (0-based, never the master's slot)."""
    n_uavs: int
    """Size of the formation, master included."""
    formation: str = "linear"
    spacing_m: float = 50.0
    formation_options: dict[str, Any] = field(default_factory=dict)
    offset_down_m: float = 0.0
    """Vertical offset of the slot from the master (positive = below)."""
    controller: str = "ffpid"
    controller_params: dict[str, Any] = field(default_factory=dict)
    limits: controllers.CommandLimits = field(default_factory=controllers.CommandLimits)
    estimator: str = "kalman"
    estimator_params: dict[str, Any] = field(default_factory=dict)
    control_rate_hz: float = 10.0
    publish_period_s: float = 0.1
    takeoff_alt_m: float = 20.0
    takeoff: bool = True
    """Arm and take off (False: the vehicle is already flying in GUIDED)."""
    master_sysid: int | None = None
    """Only accept this master; None locks onto the first master heard."""
    master_timeout_s: float = 1.0
    """No valid master packet for this long → hold position."""
    lost_action: str = "land"
    lost_action_after_s: float = 10.0
    in_slot_threshold_m: float = 3.0
    """Slot error below which the follower reports IN_SLOT (on its own belief of the master)."""
    landing_spacing_m: float = 8.0
    """Spacing of the landing formation (ArduSim's LAND phase uses 2.5 m; kept above the 6 m separation
    hold distance here): on the master's LAND flag the follower flies to its slot of the same formation
    shrunk to this spacing around the master, then lands. At or above ``spacing_m`` it lands in place."""
    ready_timeout_s: float = 120.0
    formation_heading: str = "master"
    """What the formation frame follows: the master's yaw, its course (``track``) or north (``fixed``)."""
    formation_turn_rate_deg_s: float | None = None
    """Turn-rate limit of the formation frame: None (the default, ``auto``) derives the limit from the
    outermost slot and the caps; ``inf`` disables the governor (the slots rotate with the master's heading at
    once, as the thesis and ArduSim fly)."""
    safety: safety.SafetyConfig = field(default_factory=lambda: safety.SafetyConfig())
    """Separation, speed/acceleration caps, altitude floor and geofence."""
    plausibility: PlausibilityLimits = field(default_factory=PlausibilityLimits)
    """What a master packet may claim (speed, acceleration, jump, distance from home)."""

    def __post_init__(self) -> None:
        if self.n_uavs < 2:
            raise ValueError(f"a formation needs at least 2 UAVs, got n_uavs={self.n_uavs}")
        if not 0 <= self.slot_index < self.n_uavs:
            raise ValueError(f"slot {self.slot_index} is outside the formation's 0..{self.n_uavs - 1}")
        if self.lost_action not in LOST_ACTIONS:
            raise ValueError(
                f"lost action must be one of {', '.join(LOST_ACTIONS)}, got {self.lost_action!r}"
            )
        for name in (
            "spacing_m",
            "control_rate_hz",
            "publish_period_s",
            "master_timeout_s",
            "landing_spacing_m",
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        if self.takeoff_alt_m <= 0:
            raise ValueError(f"takeoff altitude must be > 0 m, got {self.takeoff_alt_m!r}")
        formation_frame.check_frame_options(self.formation_heading, self.formation_turn_rate_deg_s)

    def outer_radius_m(self) -> float:
        """Horizontal distance of the formation's outermost slot from the master (the same for every
        follower of the formation: the formation frame's turn limits derive from it)."""
        formation = formations.get_formation(self.formation, **self.formation_options)
        offsets = formation.body_offsets(self.n_uavs, self.spacing_m)
        rel = offsets - offsets[formation.master_slot(self.n_uavs)]
        return float(np.max(np.hypot(rel[:, 0], rel[:, 1])))

    def make_formation_frame(self) -> formation_frame.FormationFrame:
        """The formation frame this follower keeps (every follower of a swarm builds the same one)."""
        return formation_frame.frame_for(
            self.formation_heading,
            self.outer_radius_m(),
            min(self.limits.max_speed_h_m_s, self.safety.max_speed_h_m_s),
            min(self.limits.max_accel_m_s2, self.safety.max_accel_m_s2),
            self.formation_turn_rate_deg_s,
        )

    def offset_body_m(self) -> tuple[float, float]:
        """This follower's (right_m, forward_m) offset from the master."""
        formation = formations.get_formation(self.formation, **self.formation_options)
        master = formation.master_slot(self.n_uavs)
        if self.slot_index == master:
            raise ValueError(f"slot {self.slot_index} is the master's slot in formation {self.formation}")
        offsets = formation.body_offsets(self.n_uavs, self.spacing_m)
        right_m, forward_m = offsets[self.slot_index] - offsets[master]
        return float(right_m), float(forward_m)


@dataclass
class FollowerStats:
    """Counters a follower keeps (shown in status and the summary)."""

    packets_received: int = 0
    packets_accepted: int = 0
    packets_rejected: int = 0
    reject_reasons: dict[str, int] = field(default_factory=dict)
    commands_sent: int = 0
    ticks: int = 0
    ticks_skipped: int = 0
    max_tick_lateness_s: float = 0.0
    lateness_samples_s: list[float] = field(default_factory=list)
    master_packets_lost: int = 0
    """Master packets missing from its sequence (counted between the first and the latest accepted)."""
    interventions: dict[str, int] = field(default_factory=dict)
    """Safety interventions by kind (separation, altitude_floor, fence, ...; caps are not counted)."""
    packets_implausible: int = 0
    """Master packets the plausibility gate refused (including those refused in quarantine)."""
    sysid_collisions: list[int] = field(default_factory=list)
    """Sysids heard in two roles (a master and a follower, or a master with this follower's own sysid)."""

    def reject(self, reason: str) -> None:
        self.packets_rejected += 1
        self.reject_reasons[reason] = self.reject_reasons.get(reason, 0) + 1
