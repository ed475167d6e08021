"""``swarm-follow report``, ``gcs``, ``formations`` and ``laws``: looking at runs, at the swarm in the field,
and at what the formations and follower laws are."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from swarm_follow.cli import options as opt
from swarm_follow.cli.app import app
from swarm_follow.cli.checks import check_positive, fail, load_key, parse_turn_rate


@app.command()
def report(
    run_dir: Annotated[Path, typer.Argument(help="A run folder (runs/<time>_<name>).")],
    compare: Annotated[list[Path] | None, typer.Option(help="Overlay these runs' errors too.")] = None,
    out: Annotated[Path | None, typer.Option(help="Output folder (default RUN_DIR/report).")] = None,
    budget: Annotated[
        bool, typer.Option(help="Print where each follower's error comes from; write RUN_DIR/budget.json.")
    ] = False,
) -> None:
    """Plots, an HTML/Markdown page and a KML of a run; --compare overlays several runs."""
    from swarm_follow.report import report_command

    try:
        if budget:
            from swarm_follow.report.budget import budget_command

            raise typer.Exit(budget_command(run_dir))
        code = report_command(run_dir, compare or [], out)
    except ValueError as exc:
        fail(str(exc))
    raise typer.Exit(code)


# ---------------------------------------------------------------------------------------------------- gcs
@app.command()
def gcs(
    ctx: typer.Context,
    connect: Annotated[
        list[str] | None, typer.Option(help="A vehicle's connection string (repeatable).")
    ] = None,
    sim: Annotated[
        int | None, typer.Option(help="Start N embedded simulated vehicles in this process.")
    ] = None,
    forward: Annotated[
        list[str] | None, typer.Option(help="Relay MAVLink to udpout:HOST:PORT (QGC).")
    ] = None,
    broadcast: Annotated[str | None, typer.Option(help="The swarm's state broadcast ADDR:PORT.")] = None,
    log_dir: Annotated[Path | None, typer.Option(help="Run folder for the event log.")] = None,
    formation: Annotated[str, typer.Option(help="Formation, for the plan view.")] = "linear",
    spacing: opt.Spacing = 50.0,
    takeoff_alt: Annotated[float, typer.Option(help="Altitude of 'arm + take off all', m.")] = 10.0,
    key_file: Annotated[Path | None, typer.Option(help="Pre-shared key of the broadcasts.")] = None,
    formation_heading: opt.FormationHeading = "master",
    formation_turn_rate: opt.FormationTurnRate = "auto",
    max_speed: opt.MaxSpeed = 12.0,
) -> None:
    """The field ground station: every copter's health, the plan view, bulk commands. With --broadcast, slot
    errors are measured about the followers' formation frame (give it their --formation-* and --max-speed)."""
    from swarm_follow.gcs.app import GcsSettings, run_gcs

    check_positive("--spacing", spacing)
    check_positive("--takeoff-alt", takeoff_alt)
    check_positive("--max-speed", max_speed)
    try:
        settings = opt.config_from(
            GcsSettings, ctx.params, key=load_key(key_file),
            formation_turn_rate_deg_s=parse_turn_rate(formation_turn_rate), follower_max_speed_h_m_s=max_speed,
        )  # fmt: skip
        code = run_gcs(connect or [], sim, forward or [], broadcast, log_dir, settings)
    except ValueError as exc:
        fail(str(exc))
    raise typer.Exit(code)


# ---------------------------------------------------------------------------------------------------- info
@app.command("formations")
def formations_cmd(
    name: Annotated[str | None, typer.Argument(help="Show this formation's slots.")] = None,
    uavs: Annotated[int, typer.Option(help="Formation size, master included.")] = 4,
    spacing: Annotated[float, typer.Option(help="Spacing, m.")] = 50.0,
) -> None:
    """List the formations, or print one's slot offsets (right_m, forward_m)."""
    from swarm_follow.core import formations

    if name is None:
        for fname in formations.formation_names():
            typer.echo(f"{fname:15s} {formations.get_formation(fname).description}")
        return
    try:
        formation = formations.get_formation(name)
        offsets = formation.body_offsets(uavs, spacing)
        master = formation.master_slot(uavs)
    except ValueError as exc:
        fail(str(exc))
    for i, (right_m, forward_m) in enumerate(offsets):
        role = "master" if i == master else "follower"
        typer.echo(f"slot {i:3d} {role:8s} right {right_m:9.2f} m  forward {forward_m:9.2f} m")


@app.command("laws")
def laws_cmd() -> None:
    """List the follower laws (controllers) and master estimators."""
    from swarm_follow.core import controllers, estimation

    typer.echo("controllers: " + ", ".join(controllers.law_names()))
    typer.echo("estimators:  " + ", ".join(estimation.estimator_names()))
