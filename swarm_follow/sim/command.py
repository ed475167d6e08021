"""``swarm-follow sim``: run the embedded simulator with N vehicles on SITL's ports until Ctrl-C.

:func:`run_sim` is a plain function of a :class:`SimOptions` (the CLI is a thin wrapper that fills one in): it
validates its inputs (one error line and exit code 2 on bad input), prints where each vehicle listens, serves
until SIGINT/SIGTERM and returns 0. :class:`VehicleOptions`, the flags it shares with ``swarm-follow sitl``,
are also the start of :class:`swarm_follow.sitl.command.SitlOptions`.

``--out udpout:HOST:PORT`` (repeatable) adds a UDP link per vehicle: every vehicle sends to that same
address from its own socket (a GCS on 14550 sees all of them, told apart by system id) and answers what it
receives there.

``--truth-log PATH`` writes every vehicle's true state at 10 Hz simulated (``truth.csv``,
:data:`swarm_follow.runlog.TRUTH_COLUMNS`, stamped with the host's monotonic loop clock times the speed-up: the
nodes' :class:`swarm_follow.clock.Clock`, so truth and node rows line up): the run's record of where every copter was, whatever its node did.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import signal
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

from swarm_follow.mavlink.connstr import ConnectionStringError, open_connection, parse_connection
from swarm_follow.sim.world import SimConfig, SimConfigError, SimWorld

if TYPE_CHECKING:
    from swarm_follow.runlog import CsvLog


class SimArgumentError(ValueError):
    """A bad command-line value for ``swarm-follow sim``."""


def parse_home(text: str) -> tuple[float, float, float, float]:
    """``LAT,LON[,ALT[,HDG]]`` (deg, deg, m AMSL, deg) → a tuple; raises :class:`SimArgumentError`."""
    parts = [p.strip() for p in text.split(",")]
    if not 2 <= len(parts) <= 4:
        raise SimArgumentError(f"--home must be LAT,LON[,ALT[,HDG]], got {text!r}")
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise SimArgumentError(f"--home must be numbers LAT,LON[,ALT[,HDG]], got {text!r}") from None
    if not all(math.isfinite(v) for v in values):
        raise SimArgumentError(f"--home values must be finite, got {text!r}")
    lat, lon = values[0], values[1]
    if abs(lat) > 90 or abs(lon) > 180:
        raise SimArgumentError(f"--home latitude/longitude out of range: {text!r}")
    alt = values[2] if len(values) > 2 else 0.0
    hdg = values[3] if len(values) > 3 else 0.0
    return lat, lon, alt, hdg


def parse_wind(text: str) -> tuple[float, float, float]:
    """``SPEED,FROM_DEG`` (m/s, the direction the wind blows *from*, like SIM_WIND_DIR) → NED velocity."""
    if not text:
        return (0.0, 0.0, 0.0)
    parts = text.split(",")
    try:
        speed, from_deg = (float(p) for p in parts) if len(parts) == 2 else (float("nan"), 0.0)
    except ValueError:
        speed = float("nan")
    if not (math.isfinite(speed) and math.isfinite(from_deg)) or not 0 <= speed <= 50:
        raise SimArgumentError(f"--wind must be SPEED,FROM_DEG with 0 <= SPEED <= 50 m/s, got {text!r}")
    to_rad = math.radians(from_deg + 180.0)
    return (speed * math.cos(to_rad), speed * math.sin(to_rad), 0.0)


@dataclass
class VehicleOptions:
    """The flags of ``swarm-follow sim`` and ``swarm-follow sitl`` alike (``swarm-follow run`` passes these to
    either backend): how many vehicles, vehicle 0's home (``LAT,LON[,ALT[,HDG]]``), the ground layout and
    spacing, the speed-up and the TCP port of vehicle 0 (+10 per vehicle)."""

    vehicles: int = 1
    home: str = "39.4825,-0.3465,10,0"
    layout: str = "line"
    spacing_m: float = 5.0
    speedup: float = 1.0
    base_port: int = 5760


@dataclass
class SimOptions(VehicleOptions):
    """``swarm-follow sim``'s options: the shared ones, then the seed of gusts and GPS noise, extra
    ``udpout:HOST:PORT`` streams, the EKF/GPS ready delay, the listen address, the wind (``SPEED,FROM_DEG``),
    the GPS noise (1σ), ``SIM_*`` parameters and where to write the truth log (None: nowhere)."""

    seed: int = 0
    out: list[str] | None = None
    ready_delay_s: float = 3.0
    host: str = "127.0.0.1"
    wind: str = ""
    gps_noise_m: float = 0.0
    params: dict[str, float] = field(default_factory=dict)
    truth_log: str | Path | None = None


def run_sim(options: SimOptions, *, stdout: TextIO | None = None, stderr: TextIO | None = None) -> int:
    """Run the simulator until SIGINT/SIGTERM. Returns the exit code (0 clean, 2 bad input, 1 cannot listen)."""
    so = stdout if stdout is not None else sys.stdout
    se = stderr if stderr is not None else sys.stderr
    o = options
    try:
        home = parse_home(o.home)
        wind_ned = parse_wind(o.wind)
        specs = [parse_connection(text) for text in (o.out or [])]
        for spec in specs:
            if spec.kind != "udpout":
                raise SimArgumentError(f"--out must be udpout:HOST:PORT, got {spec.text or spec!s}")
        if not 1 <= o.base_port <= 65535 - 10 * max(o.vehicles - 1, 0):
            raise SimArgumentError(f"--base-port {o.base_port} leaves no room for {o.vehicles} vehicles")
        config = SimConfig(
            n_vehicles=o.vehicles,
            home=home,
            layout=o.layout,
            spacing_m=o.spacing_m,
            speedup=o.speedup,
            seed=o.seed,
            ready_delay_s=o.ready_delay_s,
            wind_ned_m_s=wind_ned,
            gps_noise_m=o.gps_noise_m,
            params=dict(o.params),
        )
        world = SimWorld(config)
    except (SimArgumentError, SimConfigError, ConnectionStringError) as exc:
        print(f"error: {exc}", file=se)
        return 2
    wall_start_s = time.monotonic()
    truth_csv = None
    if o.truth_log is not None:
        from swarm_follow.runlog import TRUTH_COLUMNS, CsvLog

        try:
            truth_csv = CsvLog(Path(o.truth_log), TRUTH_COLUMNS)
        except OSError as exc:
            print(f"error: cannot write --truth-log {o.truth_log}: {exc.strerror or exc}", file=se)
            return 2
    try:
        asyncio.run(_serve(world, o.host, o.base_port, [str(s) for s in specs], so, truth_csv))
    except OSError as exc:
        print(f"error: cannot listen: {exc}", file=se)
        return 1
    except KeyboardInterrupt:
        pass
    finally:
        if truth_csv is not None:
            truth_csv.close()
    wall_s = time.monotonic() - wall_start_s
    print(
        f"simulator stopped: {world.time_s:.1f} s simulated in {wall_s:.1f} s wall"
        f" (speedup {o.speedup:g}); {world.dropped_s:.2f} s dropped when the host fell behind",
        file=so,
    )
    return 0


async def _serve(
    world: SimWorld, host: str, base_port: int, outs: list[str], so: TextIO, truth_csv: CsvLog | None = None
) -> None:
    loop = asyncio.get_running_loop()
    if truth_csv is not None:
        speedup = world.config.speedup  # the nodes' Clock.now_s(): the host loop's time in simulated seconds
        world.record_truth(truth_csv.row, lambda: loop.time() * speedup)
    stop = asyncio.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, stop.set)
    ready = asyncio.Event()
    try:
        async with asyncio.TaskGroup() as tg:
            physics = tg.create_task(world.run())
            server = tg.create_task(world.serve_tcp(host, base_port, ready=ready))
            await _wait_either(ready, server)
            for i, address in enumerate(world.tcp_addresses(host, base_port)):
                print(f"vehicle {i + 1} (sysid {world.vehicles[i].sysid}): {address}", file=so)
            for out in outs:
                for i in range(len(world.vehicles)):
                    world.add_stream(i, await open_connection(out))
                print(f"all vehicles also stream to {out}", file=so)
            so.flush()
            await stop.wait()
            physics.cancel()
            server.cancel()
    except* OSError as group:
        raise group.exceptions[0] from None
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError, RuntimeError):
                loop.remove_signal_handler(sig)


async def _wait_either(ready: asyncio.Event, server: asyncio.Task[None]) -> None:
    waiter = asyncio.ensure_future(ready.wait())
    await asyncio.wait({waiter, server}, return_when=asyncio.FIRST_COMPLETED)
    if not waiter.done():
        waiter.cancel()
    if server.done():
        server.result()  # raises the OSError of a port in use


__all__ = ["SimArgumentError", "SimOptions", "VehicleOptions", "parse_home", "parse_wind", "run_sim"]
