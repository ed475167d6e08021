"""``swarm-follow run``: fly a whole swarm on a simulator, from take-off to landing, and summarise it.

Two ways, one plan and the same node code:

* :func:`run_realtime_swarm` starts the simulator as a process (the embedded one, or ArduPilot SITL), then
  **one process per drone** (``python -m swarm_follow node master|follower``) over real TCP MAVLink and
  real UDP broadcast, shows a live status view, and stops everything on exit or Ctrl-C (followers brake,
  exit code 130).
* :func:`fly_virtual` runs the simulator and every node in one process on the virtual-time loop, joined by
  in-memory MAVLink pipes and the in-memory broadcast bus (period, latency, jitter, loss): minutes of flight
  in seconds, deterministic for a seed. The benchmark is built on it.

The plan (:func:`plan_swarm`): vehicle 0 (sysid 1) is the master, at the home point; the followers stand on
the ground in a line to its right, 10 m apart (the simulator's ``line`` layout); the optimal assignment (:mod:`swarm_follow.core.assignment`) gives
each follower the air slot nearest its ground position (sum of squared distances).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Coroutine
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from swarm_follow import missions, runlog, transport
from swarm_follow.core import controllers, estimation, formation_frame, formations
from swarm_follow.core.geo import LocalFrame
from swarm_follow.core.safety import (
    MAX_MASTER_TIMEOUT_S,
    MAX_PERIOD_S,
    SafetyConfig,
    default_master_timeout_s,
)
from swarm_follow.missions import PilotTrack, WaypointMission
from swarm_follow.nodes.follower import FollowerConfig
from swarm_follow.nodes.master import MasterConfig

if TYPE_CHECKING:  # pandas (and scipy, for the slot assignment) load where used: a node process needs neither
    import pandas as pd

_log = logging.getLogger(__name__)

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
    switches, e.g. ``SIM_YAW_TILT 0`` and ``SIM_BODY_RATES 0`` for an ideal attitude)."""
    # virtual-time network model
    latency_s: float = 0.0
    jitter_s: float = 0.0
    loss: float = 0.0
    seed: int = 0

    def validate(self) -> None:
        """Raise ValueError with one clear line for any bad setting."""
        if self.formation not in formations.formation_names():
            raise ValueError(
                f"unknown formation {self.formation!r}; choose one of: {', '.join(formations.formation_names())}"
            )
        if self.controller not in [*controllers.controller_names(), "ardupilot-follow"]:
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
        if self.controller != "ardupilot-follow":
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


# ------------------------------------------------------------------------------------------ summaries
def common_frame(run: runlog.Run) -> runlog.Run:
    """Re-express every log's NED columns (and the truth record's) in one frame (about the master's first
    fix), from lat/lon.

    Each node keeps its own local frame; comparing positions across logs needs a shared one."""
    if run.master is None or run.master.empty:
        return run
    m = run.master
    frame = LocalFrame(float(m["lat_deg"].iloc[0]), float(m["lon_deg"].iloc[0]), 0.0)

    def refit(df: pd.DataFrame, slot: bool) -> pd.DataFrame:
        df = df.copy()
        north, east, _ = frame.to_ned(
            df["lat_deg"].to_numpy(float), df["lon_deg"].to_numpy(float), np.zeros(len(df))
        )
        shift_n = north - df["north_m"].to_numpy(float)
        shift_e = east - df["east_m"].to_numpy(float)
        df["north_m"], df["east_m"], df["down_m"] = north, east, -df["alt_rel_m"].to_numpy(float)
        if slot and "slot_north_m" in df:
            df["slot_north_m"] = df["slot_north_m"] + shift_n
            df["slot_east_m"] = df["slot_east_m"] + shift_e
        return df

    return runlog.Run(
        directory=run.directory,
        master=refit(m, False),
        followers={k: refit(v, True) for k, v in run.followers.items()},
        summary=run.summary,
        truth=None if run.truth is None or run.truth.empty else refit(run.truth, False),
    )


def summarize(run: runlog.Run) -> dict[str, dict[str, Any]]:
    return runlog.summarize_run(common_frame(run))


def write_extras(run: runlog.Run) -> None:
    """The thesis' CSV per follower (``thesis_<id>.csv``) and Parquet copies of the logs (with pyarrow)."""
    if run.master is not None and not run.master.empty:
        framed = common_frame(run)
        assert framed.master is not None
        for name, df in framed.followers.items():
            if not df.empty:
                runlog.write_thesis_csv(run.directory / f"thesis_{name}.csv", framed.master, df)
    runlog.write_parquet_copies(run.directory)


def format_summary(
    per_follower: dict[str, dict[str, Any]], turns: list[dict[str, float]] | None = None
) -> str:
    """The console table: slot error against the master's true heading, against the formation frame, and
    the closest approach (a follower whose node died is marked: ``node_died``, exit code and when, and
    whether the simulator's truth carried its copter's separation on to the end); then one line per
    formation turn (re-form time, separation)."""
    lines = [f"{'follower':>9} {'RMS m':>8} {'p95 m':>8} {'max m':>8} {'frame RMS m':>12} {'min sep m':>10}"]
    for name, s in per_follower.items():
        line = (
            f"{name:>9} {s.get('rms_error_m', math.nan):8.2f} {s.get('p95_error_m', math.nan):8.2f} "
            f"{s.get('max_error_m', math.nan):8.2f} {s.get('rms_error_frame_m', math.nan):12.2f} "
            f"{s.get('min_separation_m', math.nan):10.1f}"
        )
        died = s.get("node_died")
        if died:
            line += f"  NODE DIED (exit {died['exit_code']}) {died['after_s']:.0f} s into the run: "
            if s.get("separation_truth_from_t_s") is not None:
                line += ("its slot metrics stop there; min sep covers its copter (simulator truth) to the end "
                         "of the run")  # fmt: skip
            else:
                line += "its metrics stop there (no truth record), its copter flew on"
        lines.append(line)
    for turn in turns or []:
        lines.append(
            f"formation turn at {turn['start_s']:.0f} s into the mission: turned {turn['turn_s']:.1f} s, re-formed "
            f"{turn['reform_s']:.1f} s after it began, min separation {turn['min_separation_m']:.1f} m"
        )
    return "\n".join(lines)


# ------------------------------------------------------------------------------------------ node configs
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


def memory_logs_frames(
    logs: dict[str, Any], *, summarise: bool = True, truth: pd.DataFrame | None = None
) -> tuple[pd.DataFrame, dict[str, pd.DataFrame], dict[str, dict[str, Any]]]:
    """In-memory node logs (``"master"`` and each follower's sysid → ``MemoryLog``) as frames, with the run
    summary (empty when ``summarise`` is False or the logs cannot be summarised; its separation continued
    from ``truth``, the simulator's record, where a follower's log stopped)."""
    import pandas as pd

    master_df = pd.DataFrame(logs["master"].rows)
    follower_dfs = {name: pd.DataFrame(log.rows) for name, log in logs.items() if name != "master"}
    summary: dict[str, dict[str, Any]] = {}
    if summarise:
        run = runlog.Run(directory=Path("."), master=master_df, followers=follower_dfs, truth=truth)
        with contextlib.suppress(runlog.RunLogError, KeyError):
            summary = summarize(run)
    return master_df, follower_dfs, summary


# ------------------------------------------------------------------------------------------ virtual time
@dataclass
class VirtualResult:
    """What a virtual-time flight leaves: the logs as frames, the summary, the node statistics."""

    master: pd.DataFrame
    followers: dict[str, pd.DataFrame]
    summary: dict[str, dict[str, Any]]
    follower_stats: dict[str, Any]
    sim_time_s: float
    wall_time_s: float
    exit_codes: dict[str, int]
    """Per node; :data:`EXIT_TIME_LIMIT` for a node still flying when the time limit was reached."""
    time_limit_s: float | None = None
    """The simulated-time limit, when the flight hit it (else None)."""
    interrupted: bool = False
    """Stopped by Ctrl-C (``stop_on_sigint``)."""
    nodes_died: dict[str, dict[str, Any]] = field(default_factory=dict)
    """Followers whose node raised (``follower_<id>``: exit code 1, simulated seconds in, the error): the
    flight went on without them, as a real-time run's does without a dead node process."""
    truth: pd.DataFrame | None = None
    """The world's truth of every vehicle (:data:`runlog.TRUTH_COLUMNS`, 10 Hz simulated; None without logs)."""

    def turns(self) -> list[dict[str, float]]:
        """The formation's turns in this flight (:func:`runlog.summarize_turns`)."""
        run = runlog.Run(directory=Path("."), master=self.master, followers=self.followers, truth=self.truth)
        return runlog.summarize_turns(common_frame(run))


async def fly_virtual_async(
    settings: RunSettings,
    *,
    max_sim_time_s: float | None = None,
    bus: transport.MemoryBus | None = None,
    during: Callable[[Any, transport.MemoryBus, dict[str, Any]], Coroutine[Any, Any, None]] | None = None,
    keep_logs: bool = True,
    stop_on_sigint: bool = False,
) -> VirtualResult:
    """Fly the swarm in this event loop (run it on :class:`swarm_follow.vtime.VirtualTimeLoop`).

    ``bus`` replaces the broadcast medium built from the settings' network model; ``during(world, bus,
    nodes)`` runs beside the flight (fault injection: outages, a spoofer, killing a node) and is cancelled
    when the flight ends. ``nodes`` maps "master" and each follower's sysid to its node once it exists.
    ``keep_logs=False`` logs nothing (long soaks: the frames and the summary are then empty).
    A flight still going at ``max_sim_time_s`` is stopped: its nodes get :data:`EXIT_TIME_LIMIT` and
    ``time_limit_s`` is set. ``stop_on_sigint``: Ctrl-C stops the flight the same way (``interrupted``),
    keeping the logs flown so far.
    """
    import pandas as pd

    from swarm_follow.clock import Clock
    from swarm_follow.mavlink.vehicle import Vehicle
    from swarm_follow.nodes.common import MemoryLog, NodeIO
    from swarm_follow.sim.world import SimConfig, SimWorld

    wall_start_s = time.perf_counter()
    plan = plan_swarm(settings)
    mission = missions.load_mission(missions.find_mission(settings.mission))
    world = SimWorld(
        SimConfig(
            n_vehicles=plan.n_uavs,
            home_lat_deg=settings.home[0],
            home_lon_deg=settings.home[1],
            home_alt_m=settings.home[2],
            home_heading_deg=settings.home[3],
            layout="line",
            spacing_m=GROUND_SPACING_M,
            ready_delay_s=0.0,
            seed=settings.seed,
            params=dict(settings.sim_params),
        )
    )
    if bus is None:
        bus = transport.MemoryBus(
            latency_s=settings.latency_s, jitter_s=settings.jitter_s, loss=settings.loss, seed=settings.seed
        )
    clock = Clock()
    loop = asyncio.get_running_loop()
    start_s = loop.time()
    duration_s = getattr(mission, "duration_s", 600.0)
    limit_s = max_sim_time_s if max_sim_time_s is not None else duration_s + 400.0
    logs: dict[str, MemoryLog] = {"master": MemoryLog()}
    hit_limit_s: float | None = None
    nodes: dict[str, Any] = {}
    codes: dict[str, int] = {}
    died: dict[str, dict[str, Any]] = {}
    truth_rows: list[dict[str, Any]] = []
    if keep_logs:
        world.record_truth(lambda **row: truth_rows.append(row), loop.time)

    async def fly(name: str, index: int) -> None:
        async with Vehicle.connect(world.connect(index)) as vehicle:
            await vehicle.wait_heartbeat(timeout_s=10.0)
            io = NodeIO(
                vehicle=vehicle,
                publisher=bus.publisher(),
                subscriber=bus.subscriber(),
                clock=clock,
                log=logs[name] if keep_logs else None,
                key=settings.key,
            )
            node = nodes[name] = make_node(settings, plan, mission, io, index)
            if index == 0:
                codes[name] = await node.run()
                return
            try:
                codes[name] = await node.run()
            except Exception as exc:  # a dead follower node; its copter brakes and hovers on in the world
                while isinstance(exc, ExceptionGroup) and len(exc.exceptions) == 1:
                    exc = exc.exceptions[0]
                codes[name] = 1
                after_s = round(loop.time() - start_s, 1)
                error = f"{type(exc).__name__}: {exc}".splitlines()[0]
                died[f"follower_{name}"] = {"exit_code": 1, "after_s": after_s, "error": error}
                _log.error("follower %s died %.0f s into the run: %s", name, after_s, error)

    for k in range(settings.followers):
        logs[f"{k + 2}"] = MemoryLog()
    async with asyncio.TaskGroup() as tg:
        sim_task = tg.create_task(world.run())
        side = tg.create_task(during(world, bus, nodes)) if during is not None else None
        tasks = [tg.create_task(fly("master", 0))]
        tasks += [tg.create_task(fly(f"{k + 2}", k + 1)) for k in range(settings.followers)]
        interrupted: list[bool] = []

        def interrupt() -> None:
            interrupted.append(True)
            for task in tasks:
                task.cancel()

        # Signal handlers exist only in the main thread (a notebook or a pool may fly in another one).
        on_sigint = stop_on_sigint and threading.current_thread() is threading.main_thread()
        if on_sigint:
            loop.add_signal_handler(signal.SIGINT, interrupt)
        try:
            async with asyncio.timeout(limit_s):
                await asyncio.gather(*tasks)
        except TimeoutError:
            hit_limit_s = limit_s
            for task in tasks:
                task.cancel()
        except asyncio.CancelledError:
            if not interrupted:
                raise
        finally:
            if on_sigint:
                loop.remove_signal_handler(signal.SIGINT)
            sim_task.cancel()
            if side is not None:
                side.cancel()
    if hit_limit_s is not None or interrupted:
        code = EXIT_TIME_LIMIT if hit_limit_s is not None else EXIT_INTERRUPTED
        for name in ["master", *(f"{k + 2}" for k in range(settings.followers))]:
            codes.setdefault(name, code)
    truth = pd.DataFrame(truth_rows, columns=runlog.column_names(runlog.TRUTH_COLUMNS)) if keep_logs else None
    master_df, follower_dfs, summary = memory_logs_frames(logs, summarise=keep_logs, truth=truth)
    for node_name, entry in died.items():
        if node_name.removeprefix("follower_") in summary:
            summary[node_name.removeprefix("follower_")]["node_died"] = entry
    stats = {name: node.stats for name, node in nodes.items() if name != "master"}
    return VirtualResult(
        master=master_df,
        followers=follower_dfs,
        summary=summary,
        follower_stats=stats,
        sim_time_s=loop.time() - start_s,
        wall_time_s=time.perf_counter() - wall_start_s,
        exit_codes=codes,
        time_limit_s=hit_limit_s,
        interrupted=bool(interrupted),
        truth=truth,
        nodes_died=died,
    )


def fly_virtual(
    settings: RunSettings,
    *,
    max_sim_time_s: float | None = None,
    bus: transport.MemoryBus | None = None,
    during: Callable[[Any, transport.MemoryBus, dict[str, Any]], Coroutine[Any, Any, None]] | None = None,
    keep_logs: bool = True,
    stop_on_sigint: bool = False,
) -> VirtualResult:
    """:func:`fly_virtual_async` on a fresh virtual-time loop."""
    from swarm_follow.vtime import run_virtual

    flight = fly_virtual_async(
        settings, max_sim_time_s=max_sim_time_s, bus=bus, during=during, keep_logs=keep_logs,
        stop_on_sigint=stop_on_sigint,
    )  # fmt: skip
    return run_virtual(flight)


def run_virtual_swarm(settings: RunSettings, *, max_sim_time_s: float | None = None) -> int:
    """``swarm-follow run --virtual``: fly in virtual time, write the run folder, print the summary.

    The run folder is created (so proven writable) before the flight. Exit code 0 when every node landed,
    1 when one failed, 1 with a line saying so when the time limit stopped the flight, 130 on Ctrl-C (the
    flight so far is written first)."""
    # What the flight loads lazily (pandas, scipy for the slot assignment) is loaded before the run folder
    # exists, so the flight (and its Ctrl-C handler) starts right after the folder appears.
    import pandas  # noqa: F401

    from swarm_follow.core import assignment  # noqa: F401

    folder = runlog.RunFolder(settings.log_root, name=f"{settings.formation}_virtual")
    result = fly_virtual(settings, max_sim_time_s=max_sim_time_s, stop_on_sigint=True)
    result.master.to_csv(folder.path(runlog.MASTER_LOG), index=False)
    for name, df in result.followers.items():
        df.to_csv(folder.path(runlog.follower_log_name(name)), index=False)
    if result.truth is not None:
        result.truth.to_csv(folder.path(runlog.TRUTH_LOG), index=False)
    turns: list[dict[str, float]] = []
    run: runlog.Run | None = None
    try:
        run = runlog.load_run(folder.directory)
        turns = runlog.summarize_turns(common_frame(run))
    except (runlog.RunLogError, ValueError, KeyError):
        if not (result.interrupted or result.time_limit_s is not None):
            raise
    folder.write_json(
        runlog.SUMMARY_JSON,
        {
            "settings": settings.describe(),
            "followers": result.summary,
            "turns": turns,
            "nodes_died": result.nodes_died,
            "truth_log": runlog.TRUTH_LOG if result.truth is not None else None,
            "sim_time_s": result.sim_time_s,
            "wall_time_s": result.wall_time_s,
        },
    )
    try:
        if run is not None:
            write_extras(run)
    except (runlog.RunLogError, ValueError, KeyError):
        if not (result.interrupted or result.time_limit_s is not None):
            raise
    for name, died in result.nodes_died.items():
        print(f"swarm-follow: node {name} died (exit {died['exit_code']}) {died['after_s']:.0f} s into the run: "
              f"{died['error']}", file=sys.stderr)  # fmt: skip
    if result.interrupted:
        print(f"swarm-follow: interrupted after {result.sim_time_s:.0f} s of simulated time; the flight so far is in "
              f"{folder.directory}", file=sys.stderr)  # fmt: skip
        return EXIT_INTERRUPTED
    print(format_summary(result.summary, turns))
    print(
        f"flew {result.sim_time_s:.0f} s of simulated time in {result.wall_time_s:.1f} s; run folder: "
        f"{folder.directory}"
    )
    if result.time_limit_s is not None:
        names = ["master", *(f"{k + 2}" for k in range(settings.followers))]
        flying = [name for name in names if result.exit_codes.get(name) == EXIT_TIME_LIMIT]
        print(f"swarm-follow: error: the flight hit its time limit of {result.time_limit_s:.0f} s simulated with "
              f"{', '.join(flying)} still flying (mission never ends?)", file=sys.stderr)  # fmt: skip
        return 1
    return 0 if all(code == 0 for code in result.exit_codes.values()) else 1


# ------------------------------------------------------------------------------------------ real time
def _die_with_parent() -> None:  # pragma: no cover - runs in the child before exec
    """Children get SIGTERM if the runner dies (Linux prctl PR_SET_PDEATHSIG), so nothing is orphaned."""
    os.setsid()
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)
    except (OSError, AttributeError):
        pass


@dataclass
class _Child:
    name: str
    process: asyncio.subprocess.Process
    log_path: Path


class RealtimeRun:
    """One real-time run: the simulator process, one process per drone, the live view, the cleanup."""

    def __init__(self, settings: RunSettings) -> None:
        self.settings = settings
        self.plan = plan_swarm(settings)
        self.folder = runlog.RunFolder(settings.log_root, name=settings.formation)
        self.logs_dir = self.folder.path("logs")
        self.logs_dir.mkdir(exist_ok=True)
        self.sim: _Child | None = None
        self.nodes: list[_Child] = []
        self.interrupted = False
        self.died: dict[str, dict[str, float]] = {}
        """Nodes that exited non-zero on their own: exit code and simulated seconds into the run."""
        self.status: dict[int, Any] = {}

    async def _spawn(self, name: str, argv: list[str], *, stdout_pipe: bool = False) -> _Child:
        log_path = self.logs_dir / f"{name}.log"
        log_file = log_path.open("wb")
        process = await asyncio.create_subprocess_exec(
            sys.executable,
            "-m",
            "swarm_follow",
            *argv,
            stdin=asyncio.subprocess.DEVNULL,
            stdout=asyncio.subprocess.PIPE if stdout_pipe else log_file,
            stderr=log_file,
            preexec_fn=_die_with_parent,
        )
        log_file.close()
        return _Child(name=name, process=process, log_path=log_path)

    def _connection(self, index: int) -> str:
        return f"tcp:127.0.0.1:{self.settings.base_port + 10 * index}"

    async def start_simulator(self) -> None:
        """Start the backend as one supervising process that prints a ``tcp:`` line per vehicle.

        ``embedded``: ``swarm-follow sim``; ``ardupilot``: ``swarm-follow sitl`` (ArduPilot SITL instances,
        which exit when their parent does, so that process stays alive as their supervisor).
        """
        s = self.settings
        home = ",".join(str(v) for v in s.home)
        common = [
            "--vehicles", str(self.plan.n_uavs),
            "--home", home,
            "--layout", "line",
            "--ground-spacing", str(GROUND_SPACING_M),
            "--base-port", str(s.base_port),
            "--speedup", str(s.speedup),
        ]  # fmt: skip
        if s.backend == "ardupilot":
            argv = ["sitl", *common, "--workdir", str(self.folder.path("sitl"))]
            if s.sitl_binary is not None:
                argv += ["--sitl-binary", str(s.sitl_binary)]
        else:
            argv = ["sim", *common, "--ready-delay", str(s.ready_delay_s), "--seed", str(s.seed),
                    "--truth-log", str(self.folder.path(runlog.TRUTH_LOG))]  # fmt: skip
            for name, value in s.sim_params.items():
                argv += ["--param", f"{name}={value!r}"]
        self.sim = await self._spawn("simulator", argv, stdout_pipe=True)
        assert self.sim.process.stdout is not None
        ready = 0
        async with asyncio.timeout(30 if s.backend == "embedded" else 180):
            while ready < self.plan.n_uavs:
                line = await self.sim.process.stdout.readline()
                if not line:
                    raise RuntimeError(f"the simulator exited early; see {self.sim.log_path}")
                if b"tcp:" in line:
                    ready += 1

    async def start_nodes(self) -> None:
        s = self.settings
        common = [
            "--broadcast",
            s.broadcast,
            "--speedup",
            str(s.speedup),
            "--log-dir",
            str(self.folder.directory),
        ]
        key_args: list[str] = []
        if s.key is not None:
            key_path = self.folder.path("broadcast.key")
            key_path.write_text(s.key.hex())
            key_path.chmod(0o600)
            key_args = ["--key-file", str(key_path)]
        elif s.insecure:
            key_args = ["--insecure"]
        master_argv = [
            "node",
            "master",
            "--connect",
            self._connection(0),
            "--period",
            str(s.period_s),
            "--mission",
            s.mission,
            "--followers",
            str(s.followers),
            "--takeoff-alt",
            str(s.takeoff_alt_m),
            *common,
            *key_args,
        ]
        self.nodes.append(await self._spawn("master", master_argv))
        for k in range(s.followers):
            argv = [
                "node",
                "follower",
                "--connect",
                self._connection(k + 1),
                "--slot",
                str(self.plan.follower_slots[k]),
                "--uavs",
                str(self.plan.n_uavs),
                "--formation",
                s.formation,
                "--spacing",
                str(s.spacing_m),
                "--controller",
                s.controller,
                "--estimator",
                s.estimator,
                "--control-rate",
                str(s.control_rate_hz),
                "--master-sysid",
                "1",
                "--takeoff-alt",
                str(s.takeoff_alt_m),
                *self._safety_args(),
                *common,
                *key_args,
            ]
            self.nodes.append(await self._spawn(f"follower_{k + 2}", argv))

    def _safety_args(self) -> list[str]:
        s = self.settings
        safety = s.safety
        args = [
            "--period", str(s.period_s),
            "--master-timeout", str(s.effective_master_timeout_s),
            "--lost-action", s.lost_action,
            "--lost-action-after", str(s.lost_action_after_s),
            "--min-separation", str(safety.min_separation_m),
            "--altitude-floor", str(safety.altitude_floor_m),
            "--max-speed", str(safety.max_speed_h_m_s),
            "--landing-spacing", str(s.landing_spacing_m),
            "--formation-heading", s.formation_heading,
        ]  # fmt: skip
        rate = s.formation_turn_rate_deg_s
        args += ["--formation-turn-rate", "auto" if rate is None else str(rate)]
        for name, value in s.controller_params.items():
            args += ["--controller-param", f"{name}={value}"]
        for name, value in s.estimator_params.items():
            args += ["--estimator-param", f"{name}={value}"]
        if safety.fence_radius_m is not None:
            args += ["--fence-radius", str(safety.fence_radius_m)]
        if safety.fence_max_alt_m is not None:
            args += ["--fence-max-alt", str(safety.fence_max_alt_m)]
        return args

    async def watch(self) -> None:
        """Live status from the broadcast itself: every node's state packets."""
        from swarm_follow.core import wire

        subscriber = transport.UdpSubscriber(self.settings.broadcast)
        try:
            while True:
                datagram = await subscriber.recv()
                try:
                    packet = wire.decode(datagram.data, self.settings.key)
                except wire.WireError:
                    continue
                self.status[packet.sysid] = (time.monotonic(), packet)
        finally:
            subscriber.close()

    def status_table(self) -> Any:
        from rich.table import Table

        from swarm_follow.core import wire

        table = Table(
            title=f"swarm-follow run: {self.settings.formation}, {self.settings.followers} followers"
        )
        for column in ("sysid", "role", "state", "alt m", "speed m/s", "slot error m", "age s"):
            table.add_column(column)
        master = self.status.get(1)
        frame = None
        if master is not None:
            frame = LocalFrame(master[1].lat_deg, master[1].lon_deg, 0.0)
        for sysid in sorted(self.status):
            received_s, p = self.status[sysid]
            flags = [f.name for f in wire.Flags if f in p.flags and f.name]
            error = ""
            if frame is not None and p.role == wire.Role.FOLLOWER and p.slot_index < self.plan.n_uavs:
                right_m, forward_m = self.plan.offsets_body_m[p.slot_index]
                slot_n, slot_e = formations.body_to_ned(right_m, forward_m, master[1].heading_rad)  # type: ignore[index]
                n, e, _ = frame.to_ned(p.lat_deg, p.lon_deg, 0.0)
                error = f"{math.hypot(n - slot_n, e - slot_e):.1f}"
            table.add_row(
                str(sysid),
                p.role.name.lower(),
                ",".join(flags).lower(),
                f"{p.alt_rel_m:.1f}",
                f"{math.hypot(p.vel_n_m_s, p.vel_e_m_s):.1f}",
                error,
                f"{time.monotonic() - received_s:.1f}",
            )
        return table

    async def wait_nodes(self) -> dict[str, int]:
        s = self.settings
        mission = missions.load_mission(missions.find_mission(s.mission))
        budget_s = (getattr(mission, "duration_s", 600.0) + 300.0) / s.speedup
        codes: dict[str, int] = {}
        start_s = time.monotonic()

        async def wait(child: _Child) -> None:
            codes[child.name] = code = await child.process.wait()
            if code != 0 and not self.interrupted:
                after_s = (time.monotonic() - start_s) * s.speedup
                self.died[child.name] = {"exit_code": code, "after_s": round(after_s, 1)}
                print(f"swarm-follow: node {child.name} died (exit {code}) {after_s:.0f} s into the run",
                      file=sys.stderr)  # fmt: skip

        try:
            async with asyncio.timeout(budget_s):
                await asyncio.gather(*(wait(c) for c in self.nodes))
        except TimeoutError:
            print("swarm-follow: the run took longer than its time budget; stopping it", file=sys.stderr)
        return codes

    async def stop_all(self) -> None:
        """Ctrl-C or the end: each node gets SIGINT (its copter brakes), then the simulator goes."""
        running = [c for c in self.nodes if c.process.returncode is None]
        for child in running:
            child.process.send_signal(signal.SIGINT)
        await self._reap(running, grace_s=5.0)
        if self.sim is not None and self.sim.process.returncode is None:
            self.sim.process.send_signal(signal.SIGTERM)
            await self._reap([self.sim], grace_s=5.0)

    @staticmethod
    async def _reap(children: list[_Child], grace_s: float) -> None:
        async def one(child: _Child) -> None:
            try:
                async with asyncio.timeout(grace_s):
                    await child.process.wait()
            except TimeoutError:
                child.process.kill()
                await child.process.wait()

        await asyncio.gather(*(one(c) for c in children))

    async def run(self) -> int:
        from rich.console import Console
        from rich.live import Live

        console = Console(stderr=True)
        codes: dict[str, int] = {}
        try:
            await self.start_simulator()
            await self.start_nodes()
            console.print(f"run folder: {self.folder.directory}")
            async with asyncio.TaskGroup() as tg:
                watcher = tg.create_task(self.watch())
                try:
                    if self.settings.gcs:
                        codes = await self._run_with_gcs()
                    elif self.settings.live and console.is_terminal:
                        with Live(self.status_table(), console=console, refresh_per_second=2) as live:
                            waiter = asyncio.ensure_future(self.wait_nodes())
                            while not waiter.done():
                                live.update(self.status_table())
                                await asyncio.wait([waiter], timeout=0.5)
                            codes = waiter.result()
                    else:
                        codes = await self.wait_nodes()
                finally:
                    watcher.cancel()
        except TimeoutError:
            console.print("swarm-follow: the simulator did not come up in time; stopping")
        finally:
            await self.stop_all()
        return self.finish(codes, console)

    async def _run_with_gcs(self) -> dict[str, int]:
        """The ground station as the live view (``run --gcs``); it closes itself when the nodes are done.

        It connects to each vehicle beside its node: the embedded simulator takes several clients per
        vehicle; on SITL it uses SERIAL1 (TCP 5762 + 10·i), since the node holds SERIAL0."""
        from swarm_follow.gcs.app import GcsSettings, build_app, log_records_to

        s = self.settings
        offset = 2 if s.backend == "ardupilot" else 0
        connections = [f"tcp:127.0.0.1:{s.base_port + 10 * i + offset}" for i in range(self.plan.n_uavs)]
        settings = GcsSettings(formation=s.formation, spacing_m=s.spacing_m, n_uavs=self.plan.n_uavs,
                               master_sysid=1, key=s.key, formation_heading=s.formation_heading,
                               formation_turn_rate_deg_s=s.formation_turn_rate_deg_s,
                               follower_max_speed_h_m_s=s.safety.max_speed_h_m_s)  # fmt: skip
        app = build_app(connections, None, [], s.broadcast, self.folder.directory, settings=settings)
        waiter = asyncio.ensure_future(self.wait_nodes())
        waiter.add_done_callback(lambda _: app.exit())
        with log_records_to(app):
            await app.run_async()
        return await waiter

    def finish(self, codes: dict[str, int], console: Any) -> int:
        run = runlog.load_run(self.folder.directory)
        try:
            per_follower = summarize(run)
        except runlog.RunLogError as exc:
            console.print(f"no summary: {exc}")
            per_follower = {}
        turns = runlog.summarize_turns(common_frame(run)) if per_follower else []
        summary = {
            "settings": self.settings.describe(),
            "plan": {"follower_slots": self.plan.follower_slots},
            "exit_codes": codes,
            "nodes_died": self.died,
            "truth_log": runlog.TRUTH_LOG if run.truth is not None else None,
            "followers": per_follower,
            "turns": turns,
        }
        for name, died in self.died.items():
            key = name.removeprefix("follower_")
            if key in per_follower:
                per_follower[key]["node_died"] = died
        self.folder.write_json(runlog.SUMMARY_JSON, summary)
        write_extras(run)
        print(format_summary(per_follower, turns))
        print(f"run folder: {self.folder.directory}")
        if self.interrupted:
            return 130
        return 0 if codes and all(c == 0 for c in codes.values()) and len(codes) == len(self.nodes) else 1


def run_realtime_swarm(settings: RunSettings) -> int:
    """``swarm-follow run``: see :class:`RealtimeRun`. Ctrl-C → every follower brakes, exit code 130."""
    loop = asyncio.new_event_loop()
    realtime = RealtimeRun(settings)
    main = loop.create_task(realtime.run())

    def _interrupt() -> None:
        realtime.interrupted = True
        main.cancel()

    for signum in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(signum, _interrupt)
    try:
        return loop.run_until_complete(main)
    except asyncio.CancelledError:
        # run() was cancelled mid-way: its finally already stopped the children; summarise what there is.
        return realtime.finish({}, _StderrConsole())
    finally:
        loop.close()


class _StderrConsole:
    def print(self, message: str) -> None:
        print(message, file=sys.stderr)
