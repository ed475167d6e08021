"""``swarm-follow sim`` and ``swarm-follow sitl``: the two simulator backends as processes, vehicle i on TCP
5760 + 10·i (the flags ``swarm-follow run`` passes are the same for both)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from swarm_follow.cli.app import app
from swarm_follow.cli.checks import parse_params
from swarm_follow.cli.options import GroundSpacing, Layout, SimParams, SimSpeedup, VehiclePort, Vehicles


@app.command()
def sim(
    vehicles: Vehicles = 1,
    home: Annotated[str, typer.Option(help="LAT,LON,ALT,HDG of vehicle 0's home.")] = "39.4825,-0.3465,10,0",
    layout: Layout = "line",
    ground_spacing: GroundSpacing = 5.0,
    speedup: SimSpeedup = 1.0,
    seed: Annotated[int, typer.Option(help="Seed of wind gusts and GPS noise.")] = 0,
    out: Annotated[
        list[str] | None, typer.Option(help="Also stream every vehicle to udpout:HOST:PORT.")
    ] = None,
    ready_delay: Annotated[float, typer.Option(help="Seconds until the EKF/GPS is ready (SITL: ~40).")] = 3.0,
    base_port: VehiclePort = 5760,
    host: Annotated[str, typer.Option(help="Address to listen on.")] = "127.0.0.1",
    wind: Annotated[str, typer.Option(help="Steady wind N,E,D in m/s (e.g. 3,0,0).")] = "",
    gps_noise: Annotated[float, typer.Option(help="GPS position noise, m (1σ).")] = 0.0,
    param: SimParams = None,
    truth_log: Annotated[
        Path | None, typer.Option(help="Write every vehicle's true state here (CSV, 10 Hz simulated).")
    ] = None,
) -> None:
    """Run the embedded ArduCopter-like simulator: vehicle i on TCP 5760+10·i, like SITL, until Ctrl-C."""
    from swarm_follow.sim.command import run_sim

    code = run_sim(
        vehicles=vehicles,
        home=home,
        layout=layout,
        speedup=speedup,
        seed=seed,
        out=out or [],
        ready_delay_s=ready_delay,
        host=host,
        base_port=base_port,
        spacing_m=ground_spacing,
        wind=wind,
        gps_noise_m=gps_noise,
        params=parse_params("--param", param),
        truth_log=truth_log,
    )
    raise typer.Exit(code)


@app.command("sitl")
def sitl(
    vehicles: Vehicles = 1,
    home: Annotated[
        str, typer.Option(help="LAT,LON,ALT,HDG of vehicle 0's home, or a name in sitl/locations.txt.")
    ] = "39.4825,-0.3465,10,0",
    layout: Layout = "line",
    ground_spacing: GroundSpacing = 5.0,
    speedup: SimSpeedup = 1.0,
    base_port: VehiclePort = 5760,
    workdir: Annotated[
        Path, typer.Option(help="Folder for each instance's working directory (eeprom, logs).")
    ] = Path("sitl"),
    sitl_binary: Annotated[
        Path | None,
        typer.Option(help="arducopter binary (default: $SWARM_FOLLOW_SITL, $ARDUPILOT_HOME, PATH)."),
    ] = None,
) -> None:
    """Run ArduPilot SITL copters: vehicle i on TCP 5760+10·i, sysid i+1, until Ctrl-C."""
    from swarm_follow.sitl.command import run_sitl

    code = run_sitl(
        vehicles=vehicles,
        home=home,
        layout=layout,
        speedup=speedup,
        base_port=base_port,
        spacing_m=ground_spacing,
        workdir=workdir,
        sitl_binary=sitl_binary,
    )
    raise typer.Exit(code)
