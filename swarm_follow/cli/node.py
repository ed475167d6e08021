"""``swarm-follow node master|follower``: one drone's process. Its configuration comes from the options a
person types, or from ``--config FILE``, the JSON file ``swarm-follow run`` writes for each node it starts
(:mod:`swarm_follow.nodes.configfile`); the I/O options (connection, broadcast, key, log folder) apply to
both. Either way the same checks run before anything connects."""

from __future__ import annotations

import sys
from dataclasses import fields
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from swarm_follow.cli import options as opt
from swarm_follow.cli.app import node_app
from swarm_follow.cli.checks import (
    MAX_CONTROL_RATE_HZ,
    check_connection,
    check_laws,
    check_log_dir,
    check_positive,
    fail,
    key_notice,
    load_key,
    replay_state_dir,
    resolve_master_timeout,
)

if TYPE_CHECKING:
    from swarm_follow.nodes.follower_config import FollowerConfig
    from swarm_follow.nodes.master import MasterConfig
    from swarm_follow.nodes.process import ProcessOptions

PROCESS_OPTIONS = frozenset({"connect", "broadcast", *(f.name for f in fields(opt.NodeProcessOptions))})
"""The options of a node command that are not its configuration: they still apply with ``--config``."""


@node_app.command("master")
@opt.expand_groups
def node_master(
    ctx: typer.Context,
    connect: opt.Connect,
    period: Annotated[float, typer.Option(help="Broadcast period, s.")] = 0.1,
    broadcast: opt.Broadcast = "127.255.255.255:14650",
    mission: Annotated[str | None, typer.Option(help="Scripted pilot: fly this mission (omit: passive).")] = (
        None
    ),
    followers: Annotated[int, typer.Option(help="Scripted: followers to wait for in slot.")] = 0,
    takeoff_alt: Annotated[float, typer.Option(help="Scripted: take-off altitude, m.")] = 20.0,
    *,
    node: opt.NodeProcessOptions,
) -> None:
    """Publish the master's state (and fly it, with --mission)."""
    from swarm_follow.nodes.master import MasterConfig
    from swarm_follow.nodes.process import run_node_process

    if node.config is not None:
        _no_config_options(ctx, node.config)
        master = _master_from_file(node.config)
        period, takeoff_alt = master.period_s, master.takeoff_alt_m
    check_positive("--period", period)
    resolve_master_timeout(None, period)
    check_positive("--speedup", node.speedup)
    check_positive("--takeoff-alt", takeoff_alt)
    _check_io(connect, node.log_dir, broadcast)
    if node.config is None:
        master = opt.config_from(
            MasterConfig, ctx.params, mission=_load_flight(mission), expected_followers=followers
        )
    options = _process_options(connect, broadcast, node, "node master")
    raise typer.Exit(run_node_process("master", options, master))


@node_app.command("follower")
@opt.expand_groups
def node_follower(
    ctx: typer.Context,
    connect: opt.Connect,
    slot: Annotated[int | None, typer.Option(help="Formation slot this follower holds (0-based).")] = None,
    uavs: Annotated[int | None, typer.Option(help="Formation size, master included.")] = None,
    formation: opt.Formation = "linear",
    spacing: opt.Spacing = 50.0,
    controller: opt.Controller = "ffpid",
    estimator: opt.Estimator = "kalman",
    control_rate: Annotated[float, typer.Option(help="Control loop rate, Hz.")] = 10.0,
    broadcast: opt.Broadcast = "127.255.255.255:14650",
    master_sysid: Annotated[int | None, typer.Option(help="Only follow this master sysid.")] = None,
    period: Annotated[float, typer.Option(help="The master's broadcast period (and ours), s.")] = 0.1,
    *,
    flight: opt.FlightOptions,
    takeoff_alt: opt.TakeoffAlt = 20.0,
    no_takeoff: Annotated[bool, typer.Option(help="The copter is already flying: don't arm or take off.")] = (
        False
    ),
    node: opt.NodeProcessOptions,
) -> None:
    """Hold a formation slot around the master (--slot and --uavs, or --config FILE)."""
    from swarm_follow.nodes.process import run_node_process

    if node.config is not None:
        _no_config_options(ctx, node.config)
        follower = _follower_from_file(node.config, connect, node.log_dir, broadcast, node.speedup)
    else:
        if slot is None or uavs is None:
            fail(f"Missing option '{'--slot' if slot is None else '--uavs'}' (or give --config FILE).")
        for name, value in (
            ("--spacing", spacing),
            ("--control-rate", control_rate),
            ("--speedup", node.speedup),
            ("--period", period),
            ("--takeoff-alt", takeoff_alt),
        ):
            check_positive(name, value)
        _check_follower_ids(control_rate, uavs, master_sysid)
        _check_io(connect, node.log_dir, broadcast)
        check_laws(controller, estimator, formation)
        from swarm_follow.nodes.follower_config import FollowerConfig

        parsed = flight.parsed_fields(controller, period, node.speedup)
        try:
            follower = opt.config_from(
                FollowerConfig, ctx.params, **parsed,
                slot_index=slot, n_uavs=uavs, publish_period_s=period, takeoff=not no_takeoff,
            )  # fmt: skip
            _check_follower_config(follower)
        except ValueError as exc:
            fail(str(exc))
    options = _process_options(connect, broadcast, node, "node follower")
    raise typer.Exit(run_node_process("follower", options, follower))


# ------------------------------------------------------------------------------------------ checks
def _check_io(connect: str, log_dir: Path | None, broadcast: str) -> None:
    """The flight controller's connection string, the log folder (writable) and the broadcast endpoint."""
    from swarm_follow import transport

    check_connection(connect)
    check_log_dir(log_dir)
    try:
        transport.parse_endpoint(broadcast)
    except ValueError as exc:
        fail(f"--broadcast: {exc}")


def _check_follower_ids(control_rate_hz: float, uavs: int, master_sysid: int | None) -> None:
    if not 1.0 <= control_rate_hz <= MAX_CONTROL_RATE_HZ:
        fail(f"--control-rate must be between 1 and {MAX_CONTROL_RATE_HZ:g} Hz, got {control_rate_hz:g}")
    if not 2 <= uavs <= 255:
        fail(f"--uavs must be between 2 and 255 (MAVLink system ids), got {uavs}")
    if master_sysid is not None and not 1 <= master_sysid <= 255:
        fail(f"--master-sysid must be a MAVLink system id 1..255, got {master_sysid}")


def _check_follower_config(config: FollowerConfig) -> None:
    """ValueError for a slot the safety settings cannot hold, or a law or estimator that cannot be built."""
    from swarm_follow.nodes.follower import FollowerNode
    from swarm_follow.runner.settings import check_geometry

    check_geometry(config.safety, config.spacing_m, config.takeoff_alt_m, [config.offset_body_m()])
    FollowerNode.check_config(config)


def _no_config_options(ctx: typer.Context, config: Path) -> None:
    """With ``--config``, the configuration options must not be given too (which would win is unclear)."""
    for param in ctx.command.params:
        if param.name is None or param.name in PROCESS_OPTIONS:
            continue
        source = ctx.get_parameter_source(param.name)
        if source is not None and source.name == "COMMANDLINE":
            option = param.opts[0] if param.opts else param.name
            fail(f"{option} cannot be given with --config {config}: the file holds the node's configuration")


# ------------------------------------------------------------------------------------------ configs
def _master_from_file(path: Path) -> MasterConfig:
    from swarm_follow.nodes.configfile import ConfigFileError, from_data, read_config_file
    from swarm_follow.nodes.master import MasterConfig

    try:
        document = read_config_file(path, "master")
        flight = _load_flight(document.get("mission"))
        return from_data(MasterConfig, document["config"], mission=flight)
    except ConfigFileError as exc:
        fail(str(exc))
    except ValueError as exc:
        fail(f"--config {path}: {exc}")


def _load_flight(mission: str | None) -> Any:
    """The scripted pilot's flight (None: a passive master)."""
    if mission is None:
        return None
    from swarm_follow import missions

    try:
        return missions.load_mission(missions.find_mission(mission))
    except (OSError, ValueError) as exc:
        fail(str(exc))


def _follower_from_file(
    path: Path, connect: str, log_dir: Path | None, broadcast: str, speedup: float
) -> FollowerConfig:
    """The follower config in ``path``, through the checks the typed options go through."""
    from swarm_follow.nodes.configfile import ConfigFileError, load_config
    from swarm_follow.nodes.follower_config import FollowerConfig
    from swarm_follow.runner.settings import check_timing

    try:
        config = load_config(FollowerConfig, path, "follower")
    except ConfigFileError as exc:
        fail(str(exc))
    check_positive("--speedup", speedup)
    _check_follower_ids(config.control_rate_hz, config.n_uavs, config.master_sysid)
    _check_io(connect, log_dir, broadcast)
    check_laws(config.controller, config.estimator, config.formation)
    try:
        check_timing(config.publish_period_s, config.master_timeout_s, speedup)
        _check_follower_config(config)
    except ValueError as exc:
        fail(f"--config {path}: {exc}")
    return config


# ------------------------------------------------------------------------------------------ the process
def _process_options(
    connect: str, broadcast: str, node: opt.NodeProcessOptions, command: str
) -> ProcessOptions:
    """The node process's I/O side; prints the broadcast-key notice once everything is checked."""
    from swarm_follow.nodes.process import ProcessOptions

    key = load_key(node.key_file)
    notice = key_notice(key, broadcast, node.insecure, command)
    options = ProcessOptions(
        connect=connect, broadcast=broadcast, speedup=node.speedup, log_dir=node.log_dir, key=key,
        state_dir=replay_state_dir(node.key_file, node.state_dir, key),
    )  # fmt: skip
    if notice:
        print(notice, file=sys.stderr)
    return options
