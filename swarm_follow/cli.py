"""The ``swarm-follow`` command: thin, over functions that can be called from Python.

Every bad input (an option out of range, a missing mission file, a bad connection string or key file) ends
in one line ``swarm-follow: error: ...`` on stderr and exit code 2, with nothing started.
"""

from __future__ import annotations

import math
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, NoReturn

import typer

if TYPE_CHECKING:
    from swarm_follow.core.safety import SafetyConfig

try:  # typer ≥ 0.16 vendors click
    from typer._click.exceptions import ClickException
except ImportError:  # pragma: no cover - older typer
    from click.exceptions import ClickException  # type: ignore[no-redef,assignment,unused-ignore]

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

ARDUPILOT_FOLLOW = "ardupilot-follow"
"""The baseline law that hands the follower to ArduPilot's own FOLLOW mode (SITL and real copters)."""

EXIT_USAGE = 2
MAX_CONTROL_RATE_HZ = 100.0
"""Fastest follower control loop: ArduCopter's guided setpoints are consumed at its 400 Hz loop, but a
companion computer's link carries far less."""

# Options shared by `run` and `node follower` (the follower's safety layer and lost-master behaviour).
MinSeparation = Annotated[float, typer.Option(help="Distance kept from every other copter, m.")]
AltitudeFloor = Annotated[
    float, typer.Option(help="Never commanded below this altitude (except landing), m.")
]
FenceRadius = Annotated[float | None, typer.Option(help="Geofence cylinder radius about home, m (off).")]
FenceMaxAlt = Annotated[float | None, typer.Option(help="Geofence ceiling, m (off).")]
MaxSpeed = Annotated[float, typer.Option(help="Horizontal speed cap of the followers, m/s.")]
LandingSpacing = Annotated[
    float,
    typer.Option(help="Spacing of the landing formation the followers land in, m (≥ spacing: in place)."),
]
FormationHeading = Annotated[
    str,
    typer.Option(
        help="What the formation turns with: master (its yaw), track (its course) or fixed (north-up)."
    ),
]
FormationTurnRate = Annotated[
    str,
    typer.Option(
        help="Turn-rate limit of the formation, deg/s: auto (default) derives it from the outermost slot and "
        "the followers' caps; inf: none, the slots swing with the master's heading at once; or a number."
    ),
]
MasterTimeout = Annotated[
    float | None,
    typer.Option(help="Hold after this long without the master, s (default 3 periods, 0.5..5; at most 5)."),
]
LostAction = Annotated[str, typer.Option(help="hold, land or rtl when the master stays lost.")]
LostActionAfter = Annotated[float, typer.Option(help="Seconds of holding before the lost action.")]
LawParams = Annotated[
    list[str] | None,
    typer.Option(help="A follower-law parameter NAME=VALUE (repeatable; `swarm-follow laws`)."),
]
LawParamsFile = Annotated[
    Path | None,
    typer.Option(
        help="A JSON file of follower-law parameters (tune's best.json, or {NAME: VALUE}); "
        "--controller-param overrides it."
    ),
]
EstimatorParams = Annotated[
    list[str] | None, typer.Option(help="An estimator parameter NAME=VALUE (repeatable).")
]
SimParams = Annotated[
    list[str] | None,
    typer.Option(
        help="An embedded-simulator parameter NAME=VALUE for every vehicle (repeatable; e.g. SIM_YAW_TILT=0 "
        "and SIM_BODY_RATES=0 for an ideal attitude)."
    ),
]


class CliError(Exception):
    """A bad input: reported as one line, exit code 2."""


def fail(message: str) -> NoReturn:
    raise CliError(message)


def _turn_rate(text: str) -> float | None:
    """``--formation-turn-rate``: ``auto`` (None: derived), ``inf`` or a number of deg/s (its range is
    checked once, by the configs: ``formation_frame.check_frame_options``)."""
    if text.strip().lower() == "auto":
        return None
    try:
        return float(text)
    except ValueError:
        fail(f"--formation-turn-rate must be auto, inf or a number of deg/s, got {text!r}")


def _check_positive(name: str, value: float) -> None:
    if not (math.isfinite(value) and value > 0):
        fail(f"{name} must be a positive number, got {value}")


def _safety_config(
    min_separation: float,
    altitude_floor: float,
    fence_radius: float | None,
    fence_max_alt: float | None,
    max_speed: float,
) -> SafetyConfig:
    from swarm_follow.core.safety import SafetyConfig

    try:
        return SafetyConfig(
            min_separation_m=min_separation,
            altitude_floor_m=altitude_floor,
            fence_radius_m=fence_radius,
            fence_max_alt_m=fence_max_alt,
            max_speed_h_m_s=max_speed,
        )
    except ValueError as exc:
        fail(str(exc))


def _master_timeout(master_timeout: float | None, period: float, speedup: float = 1.0) -> float:
    from swarm_follow.runner import check_timing, master_timeout_default_s

    try:
        check_timing(period, master_timeout, speedup)
    except ValueError as exc:
        fail(str(exc))
    return master_timeout_default_s(period, speedup) if master_timeout is None else master_timeout


def _law_params(controller: str, params_file: Path | None, pairs: list[str] | None) -> dict[str, float]:
    """``--controller-params FILE`` then ``--controller-param NAME=VALUE`` (which wins)."""
    out: dict[str, float] = {}
    if params_file is not None:
        from swarm_follow.core.lawparams import LawParamsError, load_controller_params

        try:
            out = load_controller_params(params_file, controller)
        except LawParamsError as exc:
            fail(f"--controller-params: {exc}")
    return {**out, **_params("--controller-param", pairs)}


def _params(option: str, pairs: list[str] | None) -> dict[str, float]:
    """``NAME=VALUE`` options as a dict of numbers."""
    out: dict[str, float] = {}
    for pair in pairs or []:
        name, sep, value = pair.partition("=")
        try:
            number = float(value)
        except ValueError:
            number = math.nan
        if not sep or not name.strip() or not math.isfinite(number):
            fail(f"{option} takes NAME=NUMBER, got {pair!r}")
        out[name.strip()] = number
    return out


KEY_FILE_ENV = "SWARM_FOLLOW_KEY_FILE"
"""Environment variable naming the pre-shared key file when ``--key-file`` is not given."""

Insecure = Annotated[
    bool,
    typer.Option(help="Allow unauthenticated broadcasts off loopback (anyone on the network can steer)."),
]
StateDir = Annotated[
    Path | None,
    typer.Option(help="Replay-protection state (stamps sent, accepted), default KEY_FILE.state/."),
]


def _key_path(key_file: Path | None) -> Path | None:
    if key_file is None and os.environ.get(KEY_FILE_ENV):
        return Path(os.environ[KEY_FILE_ENV])
    return key_file


def _load_key(key_file: Path | None) -> bytes | None:
    key_file = _key_path(key_file)
    if key_file is None:
        return None
    from swarm_follow.core import wire

    try:
        return wire.load_key(key_file)
    except (OSError, ValueError) as exc:
        fail(f"key file {key_file}: {exc}")


def _key_notice(key: bytes | None, broadcast: str, insecure: bool, command: str) -> str | None:
    """Unauthenticated broadcasts are for simulations on loopback; anywhere else they need ``--insecure``.
    Returns the line to print once everything else is checked (None with a key)."""
    if key is not None:
        return None
    from swarm_follow import transport

    address = transport.parse_endpoint(broadcast)[0]
    if address.startswith("127."):
        return (f"swarm-follow {command}: state broadcasts unauthenticated (simulation on loopback {broadcast}; "
                "give --key-file to sign them)")  # fmt: skip
    if insecure:
        return (f"swarm-follow {command}: WARNING: unauthenticated broadcasts on {broadcast} (--insecure): "
                "anyone on that network can steer the swarm")  # fmt: skip
    else:
        fail(f"no key: state broadcasts on {broadcast} would be unauthenticated and anyone on that network could "
             "steer the swarm; give --key-file (or $SWARM_FOLLOW_KEY_FILE), or --insecure")  # fmt: skip


def _state_dir(key_file: Path | None, state_dir: Path | None, key: bytes | None) -> Path | None:
    """The replay-protection state folder of a keyed node (checked writable now, before anything starts)."""
    if key is None:
        return None
    from swarm_follow.freshness import FreshnessError, check_state_dir

    key_path = _key_path(key_file)
    folder = state_dir if state_dir is not None else Path(f"{key_path}.state")
    try:
        check_state_dir(folder)
    except FreshnessError as exc:
        fail(f"{exc} (--state-dir)")
    return folder


# ---------------------------------------------------------------------------------------------------- run
@app.command()
def run(
    formation: Annotated[
        str, typer.Option(help="Formation name (see `swarm-follow formations`).")
    ] = "linear",
    followers: Annotated[int, typer.Option(help="Number of followers.")] = 3,
    spacing: Annotated[float, typer.Option(help="Formation spacing, m.")] = 50.0,
    mission: Annotated[str, typer.Option(help="Master flight: a name in missions/ or a file path.")] = (
        "upv_followme"
    ),
    period: Annotated[float, typer.Option(help="Master broadcast period, s (0.01..2).")] = 0.1,
    controller: Annotated[str, typer.Option(help="Follower law (see `swarm-follow laws`).")] = "ffpid",
    estimator: Annotated[str, typer.Option(help="Master estimator (see `swarm-follow laws`).")] = "kalman",
    backend: Annotated[str, typer.Option(help="embedded (built-in simulator) or ardupilot (SITL).")] = (
        "embedded"
    ),
    speedup: Annotated[float, typer.Option(help="Simulation speed-up over real time.")] = 1.0,
    log_dir: Annotated[Path, typer.Option(help="Where run folders are created.")] = Path("runs"),
    key_file: Annotated[
        Path | None,
        typer.Option(help="Pre-shared key to authenticate broadcasts (or $SWARM_FOLLOW_KEY_FILE)."),
    ] = None,
    broadcast: Annotated[str, typer.Option(help="Broadcast ADDR:PORT for state packets.")] = (
        "127.255.255.255:14650"
    ),
    base_port: Annotated[int, typer.Option(help="TCP port of vehicle 0 (vehicle i: +10·i), as SITL.")] = 5760,
    takeoff_alt: Annotated[float, typer.Option(help="Take-off altitude, m.")] = 20.0,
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

    _check_positive("--spacing", spacing)
    _check_positive("--period", period)
    _check_positive("--speedup", speedup)
    _check_positive("--takeoff-alt", takeoff_alt)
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
    key = _load_key(key_file)
    try:
        notice = _key_notice(key, broadcast, insecure, "run")
    except ValueError as exc:
        fail(f"--broadcast: {exc}")
    _check_log_dir(log_dir)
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
        safety=_safety_config(min_separation, altitude_floor, fence_radius, fence_max_alt, max_speed),
        master_timeout_s=_master_timeout(master_timeout, period, speedup),
        lost_action=lost_action,
        lost_action_after_s=lost_action_after,
        controller_params=_law_params(controller, controller_params, controller_param),
        estimator_params=_params("--estimator-param", estimator_param),
        landing_spacing_m=landing_spacing,
        formation_heading=formation_heading,
        formation_turn_rate_deg_s=_turn_rate(formation_turn_rate),
        sim_params=_params("--sim-param", sim_param),
    )
    try:
        settings.validate()
    except ValueError as exc:
        fail(str(exc))
    if notice:
        print(notice, file=sys.stderr)
    code = runner.run_virtual_swarm(settings) if virtual else runner.run_realtime_swarm(settings)
    raise typer.Exit(code)


# ---------------------------------------------------------------------------------------------------- node
@node_app.command("master")
def node_master(
    connect: Annotated[
        str, typer.Option(help="Flight controller connection string (tcp:, udpin:, /dev/...).")
    ],
    period: Annotated[float, typer.Option(help="Broadcast period, s.")] = 0.1,
    broadcast: Annotated[str, typer.Option(help="Broadcast ADDR:PORT (the swarm network's).")] = (
        "127.255.255.255:14650"
    ),
    mission: Annotated[str | None, typer.Option(help="Scripted pilot: fly this mission (omit: passive).")] = (
        None
    ),
    followers: Annotated[int, typer.Option(help="Scripted: followers to wait for in slot.")] = 0,
    takeoff_alt: Annotated[float, typer.Option(help="Scripted: take-off altitude, m.")] = 20.0,
    speedup: Annotated[float, typer.Option(help="Simulator speed-up (scales the node's schedules).")] = 1.0,
    log_dir: Annotated[Path | None, typer.Option(help="Write the master's log here.")] = None,
    key_file: Annotated[
        Path | None, typer.Option(help="Pre-shared key to tag broadcasts (or $SWARM_FOLLOW_KEY_FILE).")
    ] = None,
    state_dir: StateDir = None,
    insecure: Insecure = False,
) -> None:
    """Publish the master's state (and fly it, with --mission)."""
    from swarm_follow import missions, transport
    from swarm_follow.nodes.master import MasterConfig
    from swarm_follow.nodes.process import ProcessOptions, run_node_process

    _check_positive("--period", period)
    _master_timeout(None, period)
    _check_positive("--speedup", speedup)
    _check_positive("--takeoff-alt", takeoff_alt)
    _validate_connection(connect)
    _check_log_dir(log_dir)
    try:
        transport.parse_endpoint(broadcast)
    except ValueError as exc:
        fail(f"--broadcast: {exc}")
    flight = None
    if mission is not None:
        try:
            flight = missions.load_mission(missions.find_mission(mission))
        except (OSError, ValueError) as exc:
            fail(str(exc))
    config = MasterConfig(
        period_s=period, mission=flight, takeoff_alt_m=takeoff_alt, expected_followers=followers
    )
    key = _load_key(key_file)
    notice = _key_notice(key, broadcast, insecure, "node master")
    options = ProcessOptions(
        connect=connect, broadcast=broadcast, speedup=speedup, log_dir=log_dir, key=key,
        state_dir=_state_dir(key_file, state_dir, key),
    )  # fmt: skip
    if notice:
        print(notice, file=sys.stderr)
    raise typer.Exit(run_node_process("master", options, config))


@node_app.command("follower")
def node_follower(
    connect: Annotated[
        str, typer.Option(help="Flight controller connection string (tcp:, udpin:, /dev/...).")
    ],
    slot: Annotated[int, typer.Option(help="Formation slot this follower holds (0-based).")],
    uavs: Annotated[int, typer.Option(help="Formation size, master included.")],
    formation: Annotated[str, typer.Option(help="Formation name.")] = "linear",
    spacing: Annotated[float, typer.Option(help="Formation spacing, m.")] = 50.0,
    controller: Annotated[str, typer.Option(help="Follower law.")] = "ffpid",
    estimator: Annotated[str, typer.Option(help="Master estimator.")] = "kalman",
    control_rate: Annotated[float, typer.Option(help="Control loop rate, Hz.")] = 10.0,
    broadcast: Annotated[str, typer.Option(help="Broadcast ADDR:PORT (the swarm network's).")] = (
        "127.255.255.255:14650"
    ),
    master_sysid: Annotated[int | None, typer.Option(help="Only follow this master sysid.")] = None,
    period: Annotated[float, typer.Option(help="The master's broadcast period (and ours), s.")] = 0.1,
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
    takeoff_alt: Annotated[float, typer.Option(help="Take-off altitude, m.")] = 20.0,
    no_takeoff: Annotated[bool, typer.Option(help="The copter is already flying: don't arm or take off.")] = (
        False
    ),
    speedup: Annotated[float, typer.Option(help="Simulator speed-up (scales the node's schedules).")] = 1.0,
    log_dir: Annotated[Path | None, typer.Option(help="Write the follower's log here.")] = None,
    key_file: Annotated[
        Path | None, typer.Option(help="Pre-shared key to check broadcasts (or $SWARM_FOLLOW_KEY_FILE).")
    ] = None,
    state_dir: StateDir = None,
    insecure: Insecure = False,
) -> None:
    """Hold a formation slot around the master."""
    from swarm_follow import transport
    from swarm_follow.nodes.follower import FollowerConfig, FollowerNode
    from swarm_follow.nodes.process import ProcessOptions, run_node_process

    for name, value in (
        ("--spacing", spacing),
        ("--control-rate", control_rate),
        ("--speedup", speedup),
        ("--period", period),
        ("--takeoff-alt", takeoff_alt),
    ):
        _check_positive(name, value)
    if not 1.0 <= control_rate <= MAX_CONTROL_RATE_HZ:
        fail(f"--control-rate must be between 1 and {MAX_CONTROL_RATE_HZ:g} Hz, got {control_rate:g}")
    if not 2 <= uavs <= 255:
        fail(f"--uavs must be between 2 and 255 (MAVLink system ids), got {uavs}")
    if master_sysid is not None and not 1 <= master_sysid <= 255:
        fail(f"--master-sysid must be a MAVLink system id 1..255, got {master_sysid}")
    safety_config = _safety_config(min_separation, altitude_floor, fence_radius, fence_max_alt, max_speed)
    _validate_connection(connect)
    _check_log_dir(log_dir)
    try:
        transport.parse_endpoint(broadcast)
    except ValueError as exc:
        fail(f"--broadcast: {exc}")
    _validate_laws(controller, estimator, formation)
    try:
        config = FollowerConfig(
            slot_index=slot,
            n_uavs=uavs,
            formation=formation,
            spacing_m=spacing,
            controller=controller,
            estimator=estimator,
            control_rate_hz=control_rate,
            takeoff_alt_m=takeoff_alt,
            takeoff=not no_takeoff,
            master_sysid=master_sysid,
            master_timeout_s=_master_timeout(master_timeout, period, speedup),
            lost_action=lost_action,
            lost_action_after_s=lost_action_after,
            publish_period_s=period,
            safety=safety_config,
            controller_params=_law_params(controller, controller_params, controller_param),
            estimator_params=_params("--estimator-param", estimator_param),
            landing_spacing_m=landing_spacing,
            formation_heading=formation_heading,
            formation_turn_rate_deg_s=_turn_rate(formation_turn_rate),
        )
        from swarm_follow.runner import check_geometry

        check_geometry(safety_config, spacing, takeoff_alt, [config.offset_body_m()])
        FollowerNode.check_config(config)
    except ValueError as exc:
        fail(str(exc))
    key = _load_key(key_file)
    notice = _key_notice(key, broadcast, insecure, "node follower")
    options = ProcessOptions(
        connect=connect, broadcast=broadcast, speedup=speedup, log_dir=log_dir, key=key,
        state_dir=_state_dir(key_file, state_dir, key),
    )  # fmt: skip
    if notice:
        print(notice, file=sys.stderr)
    raise typer.Exit(run_node_process("follower", options, config))


def _check_log_dir(log_dir: Path | None) -> None:
    """The log folder must be writable before anything flies."""
    if log_dir is None:
        return
    from swarm_follow.runlog import check_writable_dir

    try:
        check_writable_dir(log_dir)
    except OSError as exc:
        fail(f"--log-dir: {exc}")


def _validate_connection(connect: str) -> None:
    from swarm_follow.mavlink.connstr import ConnectionStringError, parse_connection

    try:
        parse_connection(connect)
    except ConnectionStringError as exc:
        fail(str(exc))


def _validate_laws(controller: str, estimator: str, formation: str) -> None:
    from swarm_follow.core import controllers, estimation, formations

    names = [*controllers.controller_names(), ARDUPILOT_FOLLOW]
    if controller not in names:
        fail(f"unknown controller {controller!r}; choose one of: {', '.join(names)}")
    if estimator not in estimation.estimator_names():
        fail(f"unknown estimator {estimator!r}; choose one of: {', '.join(estimation.estimator_names())}")
    if formation not in formations.formation_names():
        fail(f"unknown formation {formation!r}; choose one of: {', '.join(formations.formation_names())}")


# ---------------------------------------------------------------------------------------------------- sim
@app.command()
def sim(
    vehicles: Annotated[int, typer.Option(help="Number of simulated copters.")] = 1,
    home: Annotated[str, typer.Option(help="LAT,LON,ALT,HDG of vehicle 0's home.")] = "39.4825,-0.3465,10,0",
    layout: Annotated[str, typer.Option(help="Ground layout: line or grid.")] = "line",
    ground_spacing: Annotated[float, typer.Option(help="Ground spacing between vehicles, m.")] = 5.0,
    speedup: Annotated[float, typer.Option(help="Simulated seconds per real second.")] = 1.0,
    seed: Annotated[int, typer.Option(help="Seed of wind gusts and GPS noise.")] = 0,
    out: Annotated[
        list[str] | None, typer.Option(help="Also stream every vehicle to udpout:HOST:PORT.")
    ] = None,
    ready_delay: Annotated[float, typer.Option(help="Seconds until the EKF/GPS is ready (SITL: ~40).")] = 3.0,
    base_port: Annotated[int, typer.Option(help="TCP port of vehicle 0; vehicle i listens on +10·i.")] = 5760,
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
        params=_params("--param", param),
        truth_log=truth_log,
    )
    raise typer.Exit(code)


# ---------------------------------------------------------------------------------------------------- bench
@app.command(
    context_settings={"allow_extra_args": True, "ignore_unknown_options": True},
    add_help_option=False,
)
def bench(ctx: typer.Context) -> None:
    """Benchmark the follower laws: controllers × estimators × missions × periods × loss × latency.

    Its options are declared once, in swarm_follow.bench.cli (`swarm-follow bench --help`)."""
    from swarm_follow.bench.cli import main as bench_main

    raise typer.Exit(bench_main(ctx.args))


# ---------------------------------------------------------------------------------------------------- tune
@app.command()
def tune(
    controller: Annotated[str, typer.Option(help="The law to tune (see `swarm-follow laws`).")] = "ffpid",
    trials: Annotated[int, typer.Option(help="Trials (parameter sets) in the study.")] = 50,
    executor: Annotated[str, typer.Option(help="Where flights run: local (processes) or ray.")] = "local",
    address: Annotated[
        str | None,
        typer.Option(help="Ray cluster HOST:PORT, ray://HOST:PORT or auto (default: a local Ray)."),
    ] = None,
    workers: Annotated[
        int, typer.Option(help="Parallel flights (local processes, or a local Ray's CPUs).")
    ] = 2,
    out: Annotated[
        Path, typer.Option(help="Study folder (study.db, best.json, report.md); resumed if there.")
    ] = (Path("runs/tune")),
    seed: Annotated[int, typer.Option(help="Seed of the sampler and of every flight's network model.")] = 0,
    objective: Annotated[str, typer.Option(help="rms, p95, max (slot error) or mix (--weights).")] = "rms",
    weights: Annotated[str, typer.Option(help="The mix: rms=W,p95=W,max=W.")] = "rms=1,p95=0.5,max=0.1",
    min_separation: Annotated[
        float, typer.Option(help="Constraint: a flight closer than this fails the trial, m.")
    ] = 5.0,
    estimator: Annotated[str, typer.Option(help="Master estimator of every flight.")] = "kalman",
    train_missions: Annotated[
        str, typer.Option(help="Training missions.")
    ] = "upv_followme,square,figure_eight,zigzag",
    train_periods: Annotated[str, typer.Option(help="Training broadcast periods, s.")] = "0.1,0.5",
    train_loss: Annotated[str, typer.Option(help="Training packet losses, percent.")] = "0,20",
    train_latency: Annotated[str, typer.Option(help="Training broadcast latencies, s.")] = "0",
    train_followers: Annotated[int, typer.Option(help="Followers per training flight.")] = 1,
    excerpt: Annotated[
        float, typer.Option(help="Training flights fly the first S seconds of each mission (0: all).")
    ] = 30.0,
    heldout_missions: Annotated[
        str, typer.Option(help="Held-out missions (flown whole).")
    ] = "rotation,aggressive",
    heldout_periods: Annotated[str, typer.Option(help="Held-out broadcast periods, s.")] = "0.2,1.0",
    heldout_loss: Annotated[str, typer.Option(help="Held-out packet losses, percent.")] = "10",
    heldout_latency: Annotated[str, typer.Option(help="Held-out broadcast latencies, s.")] = "0",
    heldout_followers: Annotated[int, typer.Option(help="Followers per held-out flight.")] = 1,
    train_spacing: Annotated[
        float, typer.Option(help="Formation spacing of the training flights, m.")
    ] = 15.0,
    heldout_spacing: Annotated[
        float, typer.Option(help="Formation spacing of the held-out flights, m.")
    ] = 15.0,
    parallel_trials: Annotated[
        int, typer.Option(help="Trials flown side by side (part of the study: fixed seed, same result).")
    ] = 4,
    flights_per_step: Annotated[
        int, typer.Option(help="A trial's training flights flown side by side before the pruner judges it.")
    ] = 2,
    no_prune: Annotated[
        bool, typer.Option(help="Fly every trial's every training flight (no pruning).")
    ] = False,
    quiet: Annotated[bool, typer.Option(help="No progress bar.")] = False,
) -> None:
    """Search a law's parameters (Optuna) on training flights; check the best on held-out flights."""
    import argparse

    from swarm_follow import bench as bench_module
    from swarm_follow import executors
    from swarm_follow import tune as tune_module

    try:
        axes = {
            "train": (
                bench_module._names(train_missions), bench_module._floats(train_periods),
                bench_module._percentages(train_loss), bench_module._floats(train_latency),
            ),
            "heldout": (
                bench_module._names(heldout_missions), bench_module._floats(heldout_periods),
                bench_module._percentages(heldout_loss), bench_module._floats(heldout_latency),
            ),
        }  # fmt: skip
        weight_pairs = _params("--weights", [w for w in weights.split(",") if w.strip()])
        cfg = tune_module.TuneConfig(
            controller=controller, estimator=estimator, trials=trials, seed=seed,
            objective=tune_module.Objective(objective, tuple(weight_pairs.items()), min_separation),
            train_missions=tuple(axes["train"][0]), train_periods_s=tuple(axes["train"][1]),
            train_losses=tuple(axes["train"][2]), train_latencies_s=tuple(axes["train"][3]),
            train_followers=train_followers, excerpt_s=excerpt,
            heldout_missions=tuple(axes["heldout"][0]), heldout_periods_s=tuple(axes["heldout"][1]),
            heldout_losses=tuple(axes["heldout"][2]), heldout_latencies_s=tuple(axes["heldout"][3]),
            heldout_followers=heldout_followers, train_spacing_m=train_spacing, heldout_spacing_m=heldout_spacing,
            parallel_trials=parallel_trials, flights_per_step=flights_per_step,
            prune=not no_prune,
        )  # fmt: skip
        tune_module.run_tune(cfg, out, executor=executor, workers=workers, address=address, quiet=quiet)
    except (argparse.ArgumentTypeError, tune_module.TuneError, executors.ExecutorError) as exc:
        fail(str(exc))
    except KeyboardInterrupt:
        print(f"swarm-follow tune: interrupted; run the same command again to continue the study in {out}",
              file=sys.stderr)  # fmt: skip
        raise typer.Exit(130) from None


# ---------------------------------------------------------------------------------------------------- report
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
    spacing: Annotated[float, typer.Option(help="Formation spacing, m.")] = 50.0,
    takeoff_alt: Annotated[float, typer.Option(help="Altitude of 'arm + take off all', m.")] = 10.0,
    key_file: Annotated[Path | None, typer.Option(help="Pre-shared key of the broadcasts.")] = None,
    formation_heading: FormationHeading = "master",
    formation_turn_rate: FormationTurnRate = "auto",
    max_speed: MaxSpeed = 12.0,
) -> None:
    """The field ground station: every copter's health, the plan view, bulk commands. With --broadcast, slot
    errors are measured about the followers' formation frame (give it their --formation-* and --max-speed)."""
    from swarm_follow.gcs.app import run_gcs

    _check_positive("--spacing", spacing)
    _check_positive("--takeoff-alt", takeoff_alt)
    _check_positive("--max-speed", max_speed)
    try:
        code = run_gcs(
            connect or [], sim, forward or [], broadcast, log_dir, formation=formation, spacing_m=spacing,
            takeoff_alt_m=takeoff_alt, key=_load_key(key_file), formation_heading=formation_heading,
            formation_turn_rate_deg_s=_turn_rate(formation_turn_rate), follower_max_speed_h_m_s=max_speed,
        )  # fmt: skip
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

    typer.echo("controllers: " + ", ".join([*controllers.controller_names(), ARDUPILOT_FOLLOW]))
    typer.echo("estimators:  " + ", ".join(estimation.estimator_names()))


def _register_sitl() -> None:
    from swarm_follow.sitl.cli import register

    register(app)


_register_sitl()


def main(argv: list[str] | None = None) -> int:
    """Console-script entry point: bad input → one error line and exit code 2."""
    try:
        result = app(args=argv, standalone_mode=False)
    except CliError as exc:
        print(f"swarm-follow: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except ClickException as exc:
        print(f"swarm-follow: error: {exc.format_message()}", file=sys.stderr)
        return EXIT_USAGE
    except typer.Exit as exc:
        return int(exc.exit_code)
    except typer.Abort:
        print("swarm-follow: aborted", file=sys.stderr)
        return 130
    except KeyboardInterrupt:
        print("swarm-follow: interrupted", file=sys.stderr)
        return 130
    return int(result) if isinstance(result, int) else 0


if __name__ == "__main__":
    sys.exit(main())
