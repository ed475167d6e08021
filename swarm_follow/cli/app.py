"""The typer applications: ``swarm-follow`` and its ``node`` group, which the command modules decorate."""

from __future__ import annotations

import typer

app = typer.Typer(
    name="swarm-follow",
    help="Fly a swarm of ArduPilot copters in formation around one manually piloted master.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)
node_app = typer.Typer(help="Run one drone's process (master or follower) by itself.", no_args_is_help=True)
app.add_typer(node_app, name="node")
