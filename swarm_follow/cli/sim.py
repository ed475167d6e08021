"""``swarm-follow sim`` and ``swarm-follow sitl``: the two simulator backends as processes, vehicle i on TCP
5760 + 10·i (the flags ``swarm-follow run`` passes are the same for both)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from swarm_follow.cli import options as opt
from swarm_follow.cli.app import app
from swarm_follow.cli.checks import parse_params


@app.command()
def sim(
    ctx: typer.Context,
    vehicles: opt.Vehicles = 1,
    home: Annotated[str, typer.Option(help="LAT,LON,ALT,HDG of vehicle 0's home.")] = "39.4825,-0.3465,10,0",
    layout: opt.Layout = "line",
    ground_spacing: opt.GroundSpacing = 5.0,
    speedup: opt.SimSpeedup = 1.0,
    seed: Annotated[int, typer.Option(help="Seed of wind gusts and GPS noise.")] = 0,
    out: Annotated[
        list[str] | None, typer.Option(help="Also stream every vehicle to udpout:HOST:PORT.")
    ] = None,
    ready_delay: Annotated[float, typer.Option(help="Seconds until the EKF/GPS is ready (SITL: ~40).")] = 3.0,
    base_port: opt.VehiclePort = 5760,
    host: Annotated[str, typer.Option(help="Address to listen on.")] = "127.0.0.1",
    wind: Annotated[str, typer.Option(help="Steady wind N,E,D in m/s (e.g. 3,0,0).")] = "",
    gps_noise: Annotated[float, typer.Option(help="GPS position noise, m (1σ).")] = 0.0,
    param: opt.SimParams = None,
    truth_log: Annotated[
        Path | None, typer.Option(help="Write every vehicle's true state here (CSV, 10 Hz simulated).")
    ] = None,
) -> None:
    """Run the embedded ArduCopter-like simulator: vehicle i on TCP 5760+10·i, like SITL, until Ctrl-C."""
    from swarm_follow.sim.command import SimOptions, run_sim

    code = run_sim(
        opt.config_from(
            SimOptions, ctx.params, spacing_m=ground_spacing, params=parse_params("--param", param)
        )
    )
    raise typer.Exit(code)


@app.command("sitl")
def sitl(
    ctx: typer.Context,
    vehicles: opt.Vehicles = 1,
    home: Annotated[
        str, typer.Option(help="LAT,LON,ALT,HDG of vehicle 0's home, or a name in sitl/locations.txt.")
    ] = "39.4825,-0.3465,10,0",
    layout: opt.Layout = "line",
    ground_spacing: opt.GroundSpacing = 5.0,
    speedup: opt.SimSpeedup = 1.0,
    base_port: opt.VehiclePort = 5760,
    workdir: Annotated[
        Path, typer.Option(help="Folder for each instance's working directory (eeprom, logs).")
    ] = Path("sitl"),
    sitl_binary: Annotated[
        Path | None,
        typer.Option(help="arducopter binary (default: $SWARM_FOLLOW_SITL, $ARDUPILOT_HOME, PATH)."),
    ] = None,
) -> None:
    """Run ArduPilot SITL copters: vehicle i on TCP 5760+10·i, sysid i+1, until Ctrl-C."""
    from swarm_follow.sitl.command import SitlOptions, run_sitl

    code = run_sitl(opt.config_from(SitlOptions, ctx.params, spacing_m=ground_spacing))
    raise typer.Exit(code)
