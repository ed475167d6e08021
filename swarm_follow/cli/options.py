"""The command line's options declared once: each ``Annotated`` type here is one option (its type and help),
reused by every command that takes it (``run``, ``node master``, ``node follower``, ``sim``, ``sitl``,
``gcs``, ``tune``), so a shared option reads and checks the same everywhere. Defaults stay in the commands'
signatures (``swarm-follow COMMAND --help`` shows them), except those of the option groups: the dataclasses
:class:`FlightOptions` and :class:`NodeProcessOptions` declare options several commands take, defaults
included, and :func:`expand_groups` spells a group out in a command's signature.

An option and the config field it sets share one name, the field's with its unit (``--spacing`` sets
``spacing_m``, ``--ready-delay`` ``ready_delay_s``): :func:`config_from` builds a config dataclass (or a
function's keyword arguments) from a command's option values by that rule, so a command names only the
fields it parses or renames."""

from __future__ import annotations

import dataclasses
import functools
import inspect
import typing
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, TypeVar

import typer

from swarm_follow.cli.checks import (
    fail,
    load_law_params,
    parse_params,
    parse_turn_rate,
    resolve_master_timeout,
)

if TYPE_CHECKING:
    from swarm_follow.core.safety import SafetyConfig

T = TypeVar("T")

# ------------------------------------------------------------------------ the swarm (run, node follower)
Formation = Annotated[str, typer.Option(help="Formation name (see `swarm-follow formations`).")]
Spacing = Annotated[float, typer.Option(help="Formation spacing, m.")]
Controller = Annotated[str, typer.Option(help="Follower law (see `swarm-follow laws`).")]
Estimator = Annotated[str, typer.Option(help="Master estimator (see `swarm-follow laws`).")]
TakeoffAlt = Annotated[float, typer.Option(help="Take-off altitude, m.")]
Broadcast = Annotated[
    str, typer.Option(help="Broadcast ADDR:PORT of the state packets (the swarm network's).")
]
KeyFile = Annotated[
    Path | None,
    typer.Option(help="Pre-shared key to authenticate broadcasts (or $SWARM_FOLLOW_KEY_FILE)."),
]

# ------------------------------------------------------------------------ a node process (node master|follower)
Connect = Annotated[str, typer.Option(help="Flight controller connection string (tcp:, udpin:, /dev/...).")]
NodeSpeedup = Annotated[float, typer.Option(help="Simulator speed-up (scales the node's schedules).")]
NodeLogDir = Annotated[Path | None, typer.Option(help="Write the node's log here.")]
NodeConfig = Annotated[
    Path | None,
    typer.Option(
        help="The node's configuration as a JSON file (what `swarm-follow run` writes into its run folder, "
        "node_<name>.json) instead of its options; the connection, broadcast, key and log options still apply."
    ),
]

# ------------------------------------------------------------------------ safety and lost master (run, node follower)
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
        help="An embedded-simulator parameter NAME=VALUE for every vehicle (repeatable; e.g. WPNAV_ACCEL=300, "
        "or SIM_BODY_RATES=0 for an exact attitude readout)."
    ),
]

# ------------------------------------------------------------------------ broadcast keys (run, node)
Insecure = Annotated[
    bool,
    typer.Option(help="Allow unauthenticated broadcasts off loopback (anyone on the network can steer)."),
]
StateDir = Annotated[
    Path | None,
    typer.Option(help="Replay-protection state (stamps sent, accepted), default KEY_FILE.state/."),
]

# ------------------------------------------------------------------------ the simulators (sim, sitl)
Vehicles = Annotated[int, typer.Option(help="Number of simulated copters.")]
Layout = Annotated[str, typer.Option(help="Ground layout: line or grid.")]
GroundSpacing = Annotated[float, typer.Option(help="Ground spacing between vehicles, m.")]
VehiclePort = Annotated[int, typer.Option(help="TCP port of vehicle 0; vehicle i listens on +10·i.")]
SimSpeedup = Annotated[float, typer.Option(help="Simulated seconds per real second.")]


# ------------------------------------------------------------------------ option groups
@dataclasses.dataclass(frozen=True)
class FlightOptions:
    """How a follower flies besides its slot and law: the lost master, safety, the formation frame and the
    law's and estimator's parameters. ``run`` and ``node follower`` take them all (``flight: FlightOptions``)."""

    master_timeout: MasterTimeout = None
    lost_action: LostAction = "land"
    lost_action_after: LostActionAfter = 10.0
    min_separation: MinSeparation = 5.0
    altitude_floor: AltitudeFloor = 10.0
    fence_radius: FenceRadius = None
    fence_max_alt: FenceMaxAlt = None
    max_speed: MaxSpeed = 12.0
    landing_spacing: LandingSpacing = 8.0
    formation_heading: FormationHeading = "master"
    formation_turn_rate: FormationTurnRate = "auto"
    controller_param: LawParams = None
    controller_params: LawParamsFile = None
    estimator_param: EstimatorParams = None

    def safety(self) -> SafetyConfig:
        """The safety limits these options set (the others keep their defaults)."""
        from swarm_follow.core.safety import SafetyConfig

        try:
            return config_from(SafetyConfig, vars(self), max_speed_h_m_s=self.max_speed)
        except ValueError as exc:
            fail(str(exc))

    def parsed_fields(self, controller: str, period_s: float, speedup: float) -> dict[str, Any]:
        """The config fields of the options that are parsed or checked together, not copied (the others
        :func:`config_from` copies): one line ``swarm-follow: error: ...`` for a bad one."""
        return {
            "safety": self.safety(),
            "master_timeout_s": resolve_master_timeout(self.master_timeout, period_s, speedup),
            "controller_params": load_law_params(controller, self.controller_params, self.controller_param),
            "estimator_params": parse_params("--estimator-param", self.estimator_param),
            "formation_turn_rate_deg_s": parse_turn_rate(self.formation_turn_rate),
        }


@dataclasses.dataclass(frozen=True)
class NodeProcessOptions:
    """The options of a node process that are not its flight configuration (with ``--connect`` and
    ``--broadcast`` they still apply with ``--config``). ``node master`` and ``node follower`` take them."""

    speedup: NodeSpeedup = 1.0
    log_dir: NodeLogDir = None
    key_file: KeyFile = None
    state_dir: StateDir = None
    insecure: Insecure = False
    config: NodeConfig = None


def expand_groups(command: Callable[..., T]) -> Callable[..., T]:
    """``command`` with each parameter typed by an option group (a dataclass such as :class:`FlightOptions`)
    replaced, in place, by the group's fields: typer sees one option per field (its type, help and default)
    and the command receives the group as one instance. Apply under ``@app.command()``."""
    hints = typing.get_type_hints(command, include_extras=True)
    groups: dict[str, Any] = {}
    parameters: list[inspect.Parameter] = []
    for parameter in inspect.signature(command).parameters.values():
        kind = hints.get(parameter.name, parameter.annotation)
        if not (isinstance(kind, type) and dataclasses.is_dataclass(kind)):
            parameters.append(parameter.replace(kind=inspect.Parameter.KEYWORD_ONLY, annotation=kind))
            continue
        groups[parameter.name] = kind
        field_hints = typing.get_type_hints(kind, include_extras=True)
        parameters += [
            inspect.Parameter(
                f.name, inspect.Parameter.KEYWORD_ONLY, annotation=field_hints[f.name], default=f.default
            )
            for f in dataclasses.fields(kind)
        ]

    @functools.wraps(command)
    def expanded(**values: Any) -> T:
        for name, kind in groups.items():
            values[name] = kind(**{f.name: values.pop(f.name) for f in dataclasses.fields(kind)})
        return command(**values)

    expanded.__signature__ = inspect.Signature(parameters)  # type: ignore[attr-defined]
    expanded.__annotations__ = {p.name: p.annotation for p in parameters}
    return expanded


UNITS = ("_deg_s", "_m_s", "_hz", "_m", "_s")
"""The unit suffixes a config field has and its option has not (``spacing_m`` ← ``--spacing``)."""


def config_from(target: Callable[..., T], options: Mapping[str, Any], **given: Any) -> T:
    """``target`` (a config dataclass, or a function taking keyword arguments) called with what a command's
    ``options`` (``ctx.params``: option name → value) give: each field (parameter) takes ``given``'s value,
    else the option of its own name, else that of its name less its unit (:data:`UNITS`); a field with
    neither keeps its default. ``given`` holds the fields a command parses or renames (an option to parse,
    such as ``--formation-turn-rate auto``, must be given: its field's name would copy it raw)."""
    values: dict[str, Any] = {}
    for name in inspect.signature(target).parameters:
        unitless = next((name.removesuffix(u) for u in UNITS if name.endswith(u)), name)
        if name in given:
            values[name] = given[name]
        elif name in options:
            values[name] = options[name]
        elif unitless in options:
            values[name] = options[unitless]
    unknown = set(given) - set(values)
    if unknown:
        raise TypeError(f"{getattr(target, '__name__', target)} has no field {sorted(unknown)[0]!r}")
    return target(**values)
