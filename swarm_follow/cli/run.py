"""``swarm-follow run``: the whole swarm on a simulator (the body is :mod:`swarm_follow.runner`)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from swarm_follow.cli.app import app
from swarm_follow.cli.checks import (
    build_safety_config,
    check_log_dir,
    check_positive,
    fail,
    key_notice,
    load_key,
    load_law_params,
    parse_params,
    parse_turn_rate,
    resolve_master_timeout,
)
from swarm_follow.cli.options import (
    AltitudeFloor,
    Broadcast,
    Controller,
    Estimator,
    EstimatorParams,
    FenceMaxAlt,
    FenceRadius,
    Formation,
    FormationHeading,
    FormationTurnRate,
    Insecure,
    KeyFile,
    LandingSpacing,
    LawParams,
    LawParamsFile,
    LostAction,
    LostActionAfter,
    MasterTimeout,
    MaxSpeed,
    MinSeparation,
    SimParams,
    Spacing,
    TakeoffAlt,
)


@app.command()
def run(
    formation: Formation = "linear",
    followers: Annotated[int, typer.Option(help="Number of followers.")] = 3,
    spacing: Spacing = 50.0,
    mission: Annotated[str, typer.Option(help="Master flight: a name in missions/ or a file path.")] = (
        "upv_followme"
    ),
    period: Annotated[float, typer.Option(help="Master broadcast period, s (0.01..2).")] = 0.1,
    controller: Controller = "ffpid",
    estimator: Estimator = "kalman",
    backend: Annotated[str, typer.Option(help="embedded (built-in simulator) or ardupilot (SITL).")] = (
        "embedded"
    ),
    speedup: Annotated[float, typer.Option(help="Simulation speed-up over real time.")] = 1.0,
    log_dir: Annotated[Path, typer.Option(help="Where run folders are created.")] = Path("runs"),
    key_file: KeyFile = None,
    broadcast: Broadcast = "127.255.255.255:14650",
    base_port: Annotated[int, typer.Option(help="TCP port of vehicle 0 (vehicle i: +10·i), as SITL.")] = 5760,
    takeoff_alt: TakeoffAlt = 20.0,
    virtual: Annotated[bool, typer.Option(help="Fly in virtual time, one process (fast, no UDP).")] = False,
    sitl_binary: Annotated[Path | None, typer.Option(help="ArduPilot arducopter binary (ardupilot).")] = None,
    quiet: Annotated[bool, typer.Option(help="No live status view.")] = False,
    gcs: Annotated[bool, typer.Option(help="Show the ground station as the live view.")] = False,
    insecure: Insecure = False,
    master_timeout: MasterTimeout = None,
    lost_action: LostAction = "land",
    lost_action_after: LostActionAfter = 10.0,
    min_separation: MinSeparation = 5.0,
    altitude_floor: AltitudeFloor = 10.0,
    fence_radius: FenceRadius = None,
    fence_max_alt: FenceMaxAlt = None,
    max_speed: MaxSpeed = 12.0,
    landing_spacing: LandingSpacing = 8.0,
    formation_heading: FormationHeading = "master",
    formation_turn_rate: FormationTurnRate = "auto",
    controller_param: LawParams = None,
    controller_params: LawParamsFile = None,
    estimator_param: EstimatorParams = None,
    sim_param: SimParams = None,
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
    settings = runner.RunSettings(
        formation=formation,
        followers=followers,
        spacing_m=spacing,
        mission=mission,
        period_s=period,
        controller=controller,
        estimator=estimator,
        backend=backend,
        speedup=speedup,
        log_root=log_dir,
        key=key,
        insecure=insecure,
        broadcast=broadcast,
        base_port=base_port,
        takeoff_alt_m=takeoff_alt,
        sitl_binary=sitl_binary,
        live=not quiet,
        gcs=gcs,
        safety=build_safety_config(min_separation, altitude_floor, fence_radius, fence_max_alt, max_speed),
        master_timeout_s=resolve_master_timeout(master_timeout, period, speedup),
        lost_action=lost_action,
        lost_action_after_s=lost_action_after,
        controller_params=load_law_params(controller, controller_params, controller_param),
        estimator_params=parse_params("--estimator-param", estimator_param),
        landing_spacing_m=landing_spacing,
        formation_heading=formation_heading,
        formation_turn_rate_deg_s=parse_turn_rate(formation_turn_rate),
        sim_params=parse_params("--sim-param", sim_param),
    )
    try:
        settings.validate()
    except ValueError as exc:
        fail(str(exc))
    if notice:
        print(notice, file=sys.stderr)
    code = runner.run_virtual_swarm(settings) if virtual else runner.run_realtime_swarm(settings)
    raise typer.Exit(code)
