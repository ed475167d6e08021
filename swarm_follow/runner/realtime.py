"""Real-time runs: the simulator as a process (the embedded one, or ArduPilot SITL), then **one process per
drone** (``python -m swarm_follow node master|follower``) over real TCP MAVLink and real UDP broadcast, a live
status view, and everything stopped on exit or Ctrl-C (followers brake, exit code 130)."""

from __future__ import annotations

import asyncio
import math
import os
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from swarm_follow import missions, runlog, transport
from swarm_follow.core import formations
from swarm_follow.core.geo import LocalFrame
from swarm_follow.nodes.configfile import write_config_file
from swarm_follow.runner.plan import follower_config, master_config, plan_swarm
from swarm_follow.runner.settings import GROUND_SPACING_M, RunSettings
from swarm_follow.runner.summary import common_frame, format_summary, summarize, write_extras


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
            "-P",  # the node runs the runner's own package, never a swarm_follow/ folder in the working directory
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
        """One process per drone: the master, then each follower, each given its config file."""
        self.nodes.append(await self._spawn("master", self.node_argv(0)))
        for k in range(self.settings.followers):
            self.nodes.append(await self._spawn(f"follower_{k + 2}", self.node_argv(k + 1)))

    def node_argv(self, index: int) -> list[str]:
        """The command line of vehicle ``index``'s node (0: the master); writes its config into the run
        folder (``node_master.json``, ``node_follower_<sysid>.json``: the run's own record of each node's
        configuration), which ``node master|follower --config`` reads back."""
        s = self.settings
        if index == 0:
            mission = missions.load_mission(missions.find_mission(s.mission))
            role, path = "master", self.folder.path("node_master.json")
            write_config_file(path, role, master_config(s, mission), mission=s.mission)
        else:
            role, path = "follower", self.folder.path(f"node_follower_{index + 1}.json")
            write_config_file(path, role, follower_config(s, self.plan, index))
        argv = ["node", role, "--connect", self._connection(index), "--config", str(path)]
        argv += [
            "--broadcast",
            s.broadcast,
            "--speedup",
            str(s.speedup),
            "--log-dir",
            str(self.folder.directory),
        ]
        return argv + self._key_args()

    def _key_args(self) -> list[str]:
        """The broadcast key as a file in the run folder (written once, owner-only), or ``--insecure``."""
        s = self.settings
        if s.key is not None:
            key_path = self.folder.path("broadcast.key")
            if not key_path.exists():
                key_path.write_text(s.key.hex())
                key_path.chmod(0o600)
            return ["--key-file", str(key_path)]
        return ["--insecure"] if s.insecure else []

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
