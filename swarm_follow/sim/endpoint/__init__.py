"""The MAVLink endpoint of the simulated copter, split as ArduPilot's ``GCS_MAVLINK``: the channel
(:mod:`.channel`), commands (:mod:`.commands`), streams (:mod:`.streams`), parameters (:mod:`.params`), the
mission protocol (:mod:`.missions`) and the telemetry builders (:mod:`.telemetry`), composed by
:class:`~swarm_follow.sim.endpoint.connection.MavlinkEndpoint`."""

from swarm_follow.sim.endpoint.connection import MavlinkEndpoint
from swarm_follow.sim.endpoint.streams import STREAM_GROUPS

__all__ = ["STREAM_GROUPS", "MavlinkEndpoint"]
