"""The embedded ArduCopter-like simulator: the project's default backend (design notes:
``docs/design/simulator.md``).

* :mod:`swarm_follow.sim.copter`: :class:`SimCopter`, a pure model of one copter, composed of its parts as
  ArduCopter's code is: :mod:`~swarm_follow.sim.state`, :mod:`~swarm_follow.sim.params`,
  :mod:`~swarm_follow.sim.airframe`, :mod:`~swarm_follow.sim.poscontrol`,
  :mod:`~swarm_follow.sim.guided`, :mod:`~swarm_follow.sim.mode_targets` (LAND, RTL, FOLLOW),
  :mod:`~swarm_follow.sim.mission` (AUTO, with :mod:`~swarm_follow.sim.mission_items`), :mod:`~swarm_follow.sim.modes`;
  :mod:`~swarm_follow.sim.follow` is AP_Follow and :mod:`~swarm_follow.sim.scurve` AC_WPNav's S-curve;
* :mod:`swarm_follow.sim.endpoint`: :class:`MavlinkEndpoint`, ArduCopter's MAVLink behaviour on one link
  (channel, commands, streams, params, missions, telemetry);
* :mod:`swarm_follow.sim.world`: :class:`SimConfig`, :class:`SimWorld` (physics clock, layouts, TCP servers
  at 5760 + 10·i like SITL, in-memory connections for virtual-time runs);
* :mod:`swarm_follow.sim.command`: ``run_sim``, the ``swarm-follow sim`` command; :mod:`swarm_follow.sim.benchmark`
  its real-time benchmark.
"""

from swarm_follow.sim.copter import CopterMode, SimCopter, Truth
from swarm_follow.sim.endpoint import MavlinkEndpoint
from swarm_follow.sim.world import SimConfig, SimConfigError, SimWorld

__all__ = ["CopterMode", "MavlinkEndpoint", "SimConfig", "SimConfigError", "SimCopter", "SimWorld", "Truth"]
