"""``swarm-follow run``: the whole swarm on a simulator (the body is :mod:`swarm_follow.runner`)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from swarm_follow.cli import options as opt
from swarm_follow.cli.app import app
from swarm_follow.cli.checks import check_log_dir, check_positive, fail, key_notice, load_key, parse_params


@app.command()
@opt.expand_groups
def run(
    ctx: typer.Context,
    formation: opt.Formation = "linear",
    followers: Annotated[int, typer.Option(help="Number of followers.")] = 3,
    spacing: opt.Spacing = 50.0,
    mission: Annotated[str, typer.Option(help="Master flight: a name in missions/ or a file path.")] = (
        "upv_followme"
    ),
    period: Annotated[float, typer.Option(help="Master broadcast period, s (0.01..2).")] = 0.1,
    controller: opt.Controller = "ffpid",
    estimator: opt.Estimator = "kalman",
    backend: Annotated[str, typer.Option(help="embedded (built-in simulator) or ardupilot (SITL).")] = (
        "embedded"
    ),
    speedup: Annotated[float, typer.Option(help="Simulation speed-up over real time.")] = 1.0,
    log_dir: Annotated[Path, typer.Option(help="Where run folders are created.")] = Path("runs"),
    key_file: opt.KeyFile = None,
    broadcast: opt.Broadcast = "127.255.255.255:14650",
    base_port: Annotated[int, typer.Option(help="TCP port of vehicle 0 (vehicle i: +10·i), as SITL.")] = 5760,
    takeoff_alt: opt.TakeoffAlt = 20.0,
    virtual: Annotated[bool, typer.Option(help="Fly in virtual time, one process (fast, no UDP).")] = False,
    sitl_binary: Annotated[Path | None, typer.Option(help="ArduPilot arducopter binary (ardupilot).")] = None,
    quiet: Annotated[bool, typer.Option(help="No live status view.")] = False,
    gcs: Annotated[bool, typer.Option(help="Show the ground station as the live view.")] = False,
    insecure: opt.Insecure = False,
    *,
    flight: opt.FlightOptions,
    sim_param: opt.SimParams = None,
) -> None:
    """Fly the whole swarm: simulator, one process per drone, follow the mission, land, summarise."""
    from swarm_follow import runner

    check_positive("--spacing", spacing)
    check_positive("--period", period)
    check_positive("--speedup", speedup)
    check_positive("--takeoff-alt", takeoff_alt)
    if not 1 <= followers <= 50:
        fail(f"--followers must be between 1 and 50, got {followers}")
    if backend not in ("embedded", "ardupilot"):
        fail(f"--backend must be embedded or ardupilot, got {backend!r}")
    if virtual and backend != "embedded":
        fail("--virtual flies the embedded simulator in virtual time; --backend ardupilot needs real time")
    if virtual and gcs:
        fail("--gcs shows a live ground station; a --virtual run has no real time to watch")
    if not 1024 <= base_port <= 65535 - 10 * (followers + 1):
        fail(f"--base-port {base_port} leaves no room for {followers + 1} vehicles")
    key = load_key(key_file)
    try:
        notice = key_notice(key, broadcast, insecure, "run")
    except ValueError as exc:
        fail(f"--broadcast: {exc}")
    check_log_dir(log_dir)
    settings = opt.config_from(
        runner.RunSettings, ctx.params, **flight.parsed_fields(controller, period, speedup),
        log_root=log_dir, key=key, live=not quiet, sim_params=parse_params("--sim-param", sim_param),
    )  # fmt: skip
    try:
        settings.validate()
    except ValueError as exc:
        fail(str(exc))
    if notice:
        print(notice, file=sys.stderr)
    code = runner.run_virtual_swarm(settings) if virtual else runner.run_realtime_swarm(settings)
    raise typer.Exit(code)
