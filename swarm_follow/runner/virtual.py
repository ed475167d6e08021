"""Virtual-time runs: the simulator and every node in one process on the virtual-time loop, joined by
in-memory MAVLink pipes and the in-memory broadcast bus (period, latency, jitter, loss): minutes of flight in
seconds, deterministic for a seed. The benchmark and the tuner are built on :func:`fly_virtual`."""

from __future__ import annotations

import asyncio
import logging
import signal
import sys
import threading
import time
from collections.abc import Callable, Coroutine
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Self

from swarm_follow import missions, runlog, transport
from swarm_follow.runner.plan import make_node, plan_swarm
from swarm_follow.runner.settings import EXIT_INTERRUPTED, EXIT_TIME_LIMIT, GROUND_SPACING_M, RunSettings
from swarm_follow.runner.summary import common_frame, format_summary, memory_logs_frames, write_extras
from swarm_follow.vtime import on_virtual_loop

if TYPE_CHECKING:  # pandas loads where used
    import pandas as pd

_log = logging.getLogger("swarm_follow.runner")


@dataclass
class FlightResult:
    """What a flight of in-process nodes leaves: the logs as frames, the summary, the node statistics."""

    master: pd.DataFrame
    followers: dict[str, pd.DataFrame]
    summary: dict[str, dict[str, Any]]
    follower_stats: dict[str, Any]
    wall_time_s: float
    exit_codes: dict[str, int]
    """Per node; :data:`EXIT_TIME_LIMIT` for a node still flying when a virtual flight's time limit was
    reached."""

    @classmethod
    def from_logs(
        cls,
        logs: dict[str, Any],
        nodes: dict[str, Any],
        exit_codes: dict[str, int],
        wall_start_s: float,
        *,
        summarise: bool = True,
        **more: Any,
    ) -> Self:
        """The result of a flight whose ``nodes`` (``"master"`` and each follower's sysid) logged to ``logs``
        (:func:`memory_logs_frames`), begun at ``wall_start_s`` (``time.perf_counter()``). ``more``: the
        fields of a subclass; a ``truth`` among them also continues the summary's separation."""
        master, followers, summary = memory_logs_frames(logs, summarise=summarise, truth=more.get("truth"))
        return cls(
            master=master,
            followers=followers,
            summary=summary,
            follower_stats={name: node.stats for name, node in nodes.items() if name != "master"},
            wall_time_s=time.perf_counter() - wall_start_s,
            exit_codes=exit_codes,
            **more,
        )


@dataclass
class VirtualResult(FlightResult):
    """What a virtual-time flight leaves: a :class:`FlightResult`, its simulated time and the world's truth."""

    sim_time_s: float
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
            home=settings.home,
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
        async with Vehicle.connect(world.connect(index), stream_rate_hz=None) as vehicle:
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
    result = VirtualResult.from_logs(
        logs,
        nodes,
        codes,
        wall_start_s,
        summarise=keep_logs,
        sim_time_s=loop.time() - start_s,
        time_limit_s=hit_limit_s,
        interrupted=bool(interrupted),
        truth=truth,
        nodes_died=died,
    )
    for node_name, entry in died.items():
        if node_name.removeprefix("follower_") in result.summary:
            result.summary[node_name.removeprefix("follower_")]["node_died"] = entry
    return result


fly_virtual = on_virtual_loop(fly_virtual_async, ":func:`fly_virtual_async` on a fresh virtual-time loop.")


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
