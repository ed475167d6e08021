"""Run one node as its own process: open the vehicle link and the broadcast transport, run the node, and
shut down cleanly on Ctrl-C or SIGTERM (the vehicle is left braking, the process exits 130/143).

This is what ``swarm-follow node master|follower`` calls, on a companion computer wired to a real flight
controller as much as under ``swarm-follow run``.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import signal
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from swarm_follow import tlog, transport
from swarm_follow.clock import Clock
from swarm_follow.freshness import FreshnessError, NodeFreshness, state_path
from swarm_follow.gcpolicy import fewer_collections
from swarm_follow.mavlink.errors import VehicleError
from swarm_follow.mavlink.vehicle import Vehicle
from swarm_follow.nodes.common import NodeIO, sysid_of
from swarm_follow.nodes.follower import FollowerConfig, FollowerNode
from swarm_follow.nodes.master import MasterConfig, MasterNode
from swarm_follow.runlog import FOLLOWER_COLUMNS, MASTER_COLUMNS, RunFolder

log = logging.getLogger("swarm_follow.process")

EXIT_FAILURE = 1
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 143


class NodeStartError(Exception):
    """The node cannot start (its flight controller unreachable, its state unreadable): one line, exit 2."""


@dataclass(frozen=True)
class ProcessOptions:
    """The I/O side of a node process."""

    connect: str
    """pymavlink-style connection string of the flight controller."""
    broadcast: str = transport.DEFAULT_SIM_BROADCAST
    """ADDR:PORT the state packets are sent to and received on."""
    speedup: float = 1.0
    log_dir: Path | None = None
    key: bytes | None = None
    state_dir: Path | None = None
    """Replay-protection state folder (``<role>-<sysid>.json``); None keeps it in memory."""
    name: str | None = None
    """Log file base name (default: master / follower_<sysid>)."""


async def _run_node(role: str, options: ProcessOptions, config: MasterConfig | FollowerConfig) -> int:
    clock = Clock(speedup=options.speedup)
    transport.parse_endpoint(options.broadcast)
    publisher = transport.UdpPublisher(options.broadcast)
    subscriber = transport.UdpSubscriber(options.broadcast)
    csv = None
    tlogs: list[tlog.TlogWriter] = []
    try:
        async with contextlib.AsyncExitStack() as stack:
            try:
                vehicle = await stack.enter_async_context(
                    Vehicle.connect(options.connect, stream_rate_hz=None)
                )
                await vehicle.wait_heartbeat(timeout_s=clock.to_loop_s(30.0))
            except (OSError, TimeoutError) as exc:  # ConnectionError is an OSError
                raise NodeStartError(f"--connect {options.connect}: {exc or 'no heartbeat'}") from None
            if options.log_dir is not None:
                folder = RunFolder(options.log_dir)
                name = options.name or ("master" if role == "master" else f"follower_{vehicle.system_id}")
                columns = MASTER_COLUMNS if role == "master" else FOLLOWER_COLUMNS
                csv = folder.csv(f"{name}.csv", list(columns))
                tlogs.append(tlog.attach(vehicle.link, folder.path(f"{name}.tlog")))
            if options.key is None:
                log.warning("state broadcasts are unauthenticated: give --key-file to sign and check them")
            freshness = None
            if options.state_dir is not None:
                path = state_path(options.state_dir, role, sysid_of(vehicle))
                try:
                    freshness = NodeFreshness(path, options.key, gps_time_us=_gps_time_us(vehicle))
                except FreshnessError as exc:
                    raise NodeStartError(str(exc)) from None
            io = NodeIO(
                vehicle=vehicle,
                publisher=publisher,
                subscriber=subscriber,
                clock=clock,
                log=csv,
                key=options.key,
                freshness=freshness,
            )
            if isinstance(config, MasterConfig):
                return await MasterNode(io, config).run()
            return await FollowerNode(io, config).run()
    finally:
        if csv is not None:
            csv.close()
        for writer in tlogs:
            writer.close()
        publisher.close()
        subscriber.close()


def _gps_time_us(vehicle: Vehicle) -> Callable[[], int | None]:
    """The vehicle's GPS time now (``SYSTEM_TIME.time_unix_usec`` aged to now), None without a GPS time."""

    def now_us() -> int | None:
        got = vehicle.link.last_received("SYSTEM_TIME")
        if got is None or not getattr(got.msg, "time_unix_usec", 0):
            return None
        age_s = max(0.0, asyncio.get_running_loop().time() - got.received_s)
        return int(got.msg.time_unix_usec + age_s * 1e6)

    return now_us


def _only_vehicle_error(exc: BaseException) -> VehicleError | None:
    """The vehicle's error a node ended on (the flight's task group wraps it), or None for any other failure."""
    if isinstance(exc, VehicleError):
        return exc
    if isinstance(exc, BaseExceptionGroup):
        errors = [_only_vehicle_error(inner) for inner in exc.exceptions]
        if errors and all(error is not None for error in errors):
            return errors[0]
    return None


def run_node_process(role: str, options: ProcessOptions, config: MasterConfig | FollowerConfig) -> int:
    """Run a node until it finishes; Ctrl-C (SIGINT) → 130, SIGTERM → 143, the vehicle braking."""
    logging.basicConfig(
        level=logging.INFO, stream=sys.stderr, format="%(asctime)s %(name)s %(levelname)s %(message)s"
    )
    loop = asyncio.new_event_loop()
    main = loop.create_task(_run_node(role, options, config))
    got: list[int] = []

    def _stop(signum: int) -> None:
        got.append(signum)
        main.cancel()

    for signum in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(signum, _stop, signum)
    try:
        with fewer_collections():
            return loop.run_until_complete(main)
    except NodeStartError as exc:
        print(f"swarm-follow: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except (VehicleError, ExceptionGroup) as exc:  # the vehicle was left braking (NodeRuntime.run_flight)
        error = _only_vehicle_error(exc)
        if error is None:
            raise
        print(f"swarm-follow: error: {role}: {error}", file=sys.stderr)
        return EXIT_FAILURE
    except asyncio.CancelledError:
        return EXIT_TERMINATED if got and got[0] == signal.SIGTERM else EXIT_INTERRUPTED
    finally:
        loop.run_until_complete(loop.shutdown_asyncgens())
        loop.close()
