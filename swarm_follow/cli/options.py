"""The command line's options declared once: each ``Annotated`` type here is one option (its type and help),
reused by every command that takes it (``run``, ``node master``, ``node follower``, ``sim``, ``sitl``,
``gcs``, ``tune``), so a shared option reads and checks the same everywhere. Defaults stay in the commands'
signatures (``swarm-follow COMMAND --help`` shows them)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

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
        help="An embedded-simulator parameter NAME=VALUE for every vehicle (repeatable; e.g. SIM_YAW_TILT=0 "
        "and SIM_BODY_RATES=0 for an ideal attitude)."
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
