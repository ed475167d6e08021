"""What ``swarm-follow run`` takes: :class:`RunSettings`, its checks, and the run-wide constants (home point,
ground spacing, exit codes, the lost-master timeout a sped-up simulation needs)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from swarm_follow import missions, transport
from swarm_follow.core import controllers, estimation, formation_frame, formations
from swarm_follow.core.safety import (
    MAX_MASTER_TIMEOUT_S,
    MAX_PERIOD_S,
    SafetyConfig,
    default_master_timeout_s,
)
from swarm_follow.nodes.follower_config import ARDUPILOT_FOLLOW

UPV_HOME = (39.4825, -0.3465, 10.0, 0.0)
"""UPV Valencia, where the thesis flew: lat_deg, lon_deg, alt_m, heading_deg."""

GROUND_SPACING_M = 10.0
"""Ground spacing of the take-off line: above the followers' 6 m separation hold distance."""


EXIT_INTERRUPTED = 130
EXIT_TIME_LIMIT = 124
"""Exit code of a node still flying when a virtual run reached its time limit (as ``timeout(1)``)."""

HOST_PAUSE_S = 0.3
"""Host pauses (wall clock) a sped-up simulation tolerates before a follower calls the master lost."""


def master_timeout_default_s(period_s: float, speedup: float = 1.0) -> float:
    """Three broadcast periods, at least 0.5 s; under ``--speedup K`` at least ``0.3·K`` simulated seconds,
    since a host pause of 0.3 s (this machine pauses processes up to 120 ms, more under load) is
    K times longer in simulated time and is not a lost master."""
    return max(default_master_timeout_s(period_s), HOST_PAUSE_S * speedup if speedup > 1 else 0.0)


def max_master_timeout_s(speedup: float = 1.0) -> float:
    """The largest lost-master timeout accepted: :data:`MAX_MASTER_TIMEOUT_S`, or the host-pause allowance
    of a sped-up simulation when that is larger (it is the same 0.3 s of wall-clock time)."""
    return max(MAX_MASTER_TIMEOUT_S, HOST_PAUSE_S * speedup)


def check_geometry(safety: SafetyConfig, spacing_m: float, takeoff_alt_m: float, slots_m: Any) -> None:
    """ValueError (one line) for safety settings no formation can fly: a fence that leaves a slot outside,
    a separation no neighbours can keep, a floor or ceiling that forbids the take-off altitude.
    ``slots_m``: the followers' slots as (right, forward) offsets from the master."""
    reach_m = float(np.max(np.linalg.norm(np.asarray(slots_m, dtype=float).reshape(-1, 2), axis=1)))
    if safety.min_separation_m >= spacing_m:
        raise ValueError(f"--min-separation {safety.min_separation_m:g} m is not below the --spacing "
                         f"{spacing_m:g} m: neighbours could never hold their slots")  # fmt: skip
    if safety.fence_radius_m is not None and safety.fence_radius_m <= reach_m:
        raise ValueError(f"--fence-radius {safety.fence_radius_m:g} m does not hold the formation (a slot "
                         f"{reach_m:g} m from the master)")  # fmt: skip
    if safety.altitude_floor_m > takeoff_alt_m:
        raise ValueError(f"--altitude-floor {safety.altitude_floor_m:g} m is above the --takeoff-alt "
                         f"{takeoff_alt_m:g} m")  # fmt: skip
    if safety.fence_max_alt_m is not None and safety.fence_max_alt_m <= takeoff_alt_m:
        raise ValueError(f"--fence-max-alt {safety.fence_max_alt_m:g} m is not above the --takeoff-alt "
                         f"{takeoff_alt_m:g} m")  # fmt: skip


def check_timing(period_s: float, master_timeout_s: float | None, speedup: float = 1.0) -> None:
    """ValueError (one line) for a broadcast period or lost-master timeout that cannot work."""
    if not (math.isfinite(period_s) and 0.01 <= period_s <= MAX_PERIOD_S):
        raise ValueError(f"--period must be between 0.01 and {MAX_PERIOD_S:g} s, got {period_s:g}")
    if master_timeout_s is None:
        return
    cap_s = max_master_timeout_s(speedup)
    if not (math.isfinite(master_timeout_s) and 0 < master_timeout_s <= cap_s):
        raise ValueError(f"--master-timeout must be > 0 and at most {cap_s:g} s, got {master_timeout_s:g}")
    if master_timeout_s <= period_s:
        raise ValueError(
            f"--master-timeout {master_timeout_s:g} s is not longer than the --period {period_s:g} s: the "
            "master would be lost between two of its packets"
        )


@dataclass(frozen=True)
class RunSettings:
    """Everything ``swarm-follow run`` takes (validated by :meth:`validate`)."""

    formation: str = "linear"
    followers: int = 3
    spacing_m: float = 50.0
    mission: str = "upv_followme"
    period_s: float = 0.1
    controller: str = "ffpid"
    estimator: str = "kalman"
    backend: str = "embedded"
    speedup: float = 1.0
    log_root: Path = Path("runs")
    key: bytes | None = None
    insecure: bool = False
    """Unauthenticated broadcasts allowed off loopback (the nodes' ``--insecure``)."""
    broadcast: str = transport.DEFAULT_SIM_BROADCAST
    base_port: int = 5760
    takeoff_alt_m: float = 20.0
    sitl_binary: Path | None = None
    live: bool = True
    gcs: bool = False
    """Show the ground station (``swarm-follow gcs``) as the live view."""
    home: tuple[float, float, float, float] = UPV_HOME
    control_rate_hz: float = 10.0
    ready_delay_s: float = 2.0
    safety: SafetyConfig = field(default_factory=lambda: SafetyConfig())
    master_timeout_s: float | None = None
    """None: three broadcast periods, at least 0.5 s."""
    lost_action: str = "land"
    lost_action_after_s: float = 10.0
    controller_params: dict[str, Any] = field(default_factory=dict)
    """Extra parameters of the follower law (e.g. ``prediction_s``)."""
    estimator_params: dict[str, Any] = field(default_factory=dict)
    """Extra parameters of the estimator (e.g. ``assumed_min_latency_s``)."""
    landing_spacing_m: float = 8.0
    """Spacing of the landing formation (the followers' ``landing_spacing_m``)."""
    formation_heading: str = "master"
    """What the formation frame follows (master, track, fixed: the followers' ``formation_heading``)."""
    formation_turn_rate_deg_s: float | None = None
    """The formation frame's turn-rate limit (None, the default: derived, ``auto``; inf: no governor)."""
    sim_params: dict[str, float] = field(default_factory=dict)
    """Embedded simulator parameters NAME=VALUE for every vehicle (its ArduCopter ones and its ``SIM_*``
    switches, e.g. ``SIM_BODY_RATES 0`` for an exact attitude readout)."""
    # virtual-time network model
    latency_s: float = 0.0
    jitter_s: float = 0.0
    loss: float = 0.0
    seed: int = 0

    def validate(self) -> None:
        """Raise ValueError with one clear line for any bad setting."""
        formations.check_formation_name(self.formation)
        if self.controller not in controllers.law_names():
            raise ValueError(
                f"unknown controller {self.controller!r}; choose one of: "
                f"{', '.join(controllers.controller_names())}"
            )
        if self.estimator not in estimation.estimator_names():
            raise ValueError(
                f"unknown estimator {self.estimator!r}; choose one of: {', '.join(estimation.estimator_names())}"
            )
        missions.load_mission(missions.find_mission(self.mission))
        transport.parse_endpoint(self.broadcast)
        check_timing(self.period_s, self.master_timeout_s, self.speedup)
        formation = formations.get_formation(self.formation)
        offsets = formation.body_offsets(self.followers + 1, self.spacing_m)
        offsets = offsets - offsets[formation.master_slot(self.followers + 1)]
        check_geometry(self.safety, self.spacing_m, self.takeoff_alt_m, offsets)
        for name in ("landing_spacing_m", "lost_action_after_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0 if name == "lost_action_after_s" else value > 0):
                raise ValueError(f"{name.removesuffix('_m').removesuffix('_s').replace('_', '-')} must be "
                                 f"a positive number, got {value}")  # fmt: skip
        formation_frame.check_frame_options(self.formation_heading, self.formation_turn_rate_deg_s)
        if self.lost_action not in ("hold", "land", "rtl"):
            raise ValueError(f"lost action must be hold, land or rtl, got {self.lost_action!r}")
        if not 0.0 <= self.loss < 1.0:
            raise ValueError(f"loss must be in [0, 1), got {self.loss}")
        formations.get_formation(self.formation).body_offsets(self.followers + 1, self.spacing_m)
        if self.sim_params:
            from swarm_follow.sim.copter import DEFAULT_PARAMS, PARAM_ALIASES

            if self.backend != "embedded":
                raise ValueError("simulator parameters apply to the embedded backend only")
            unknown = [n for n in self.sim_params if n not in DEFAULT_PARAMS.keys() | PARAM_ALIASES.keys()]
            if unknown:
                raise ValueError(f"unknown simulator parameter {unknown[0]!r}")
        if self.controller != ARDUPILOT_FOLLOW:
            controllers.make_controller(self.controller, **self.controller_params)
        estimation.make_estimator(self.estimator, **self.estimator_params)

    @property
    def effective_master_timeout_s(self) -> float:
        if self.master_timeout_s is not None:
            return self.master_timeout_s
        return master_timeout_default_s(self.period_s, self.speedup)

    def describe(self) -> dict[str, Any]:
        d = asdict(self)
        d["log_root"] = str(self.log_root)
        d["sitl_binary"] = str(self.sitl_binary) if self.sitl_binary else None
        d["key"] = "set" if self.key else None
        d["safety"] = asdict(self.safety)
        return d
