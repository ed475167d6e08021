"""ArduPilot SITL as a backend: find an installed ``arducopter`` and supervise N instances of it.

The project never builds ArduPilot: it *finds* an installed SITL binary (:func:`find_sitl_binary`: an
explicit path, ``$SWARM_FOLLOW_SITL``, ``$ARDUPILOT_HOME/build/sitl/bin/arducopter``, then ``PATH``) and
raises :class:`SitlNotFound` with a pointer to ArduPilot's documentation when there is none.

:class:`SitlSwarm` starts instance i (0-based, sysid i+1) standing at its ground slot of the same ``line``
layout the embedded simulator uses (``right = i·spacing`` from the home in the home heading's frame), with
SERIAL0 on ``tcp:127.0.0.1:<base + 10·i>``, in its own working directory, and stops all of them by PID.
SITL's SERIAL0 waits for a client before its clock starts, and SITL exits when its parent dies, so the
process that owns a :class:`SitlSwarm` is the supervisor for as long as the copters should fly.

``--defaults`` are ArduPilot's ``Tools/autotest/default_params/copter.parm`` (RC calibration, sensor
offsets: what the autotest flies with) when an ArduPilot tree is found, followed by the project's
``sitl/*.parm`` (see ``sitl/README.md``).

:func:`run_sitl` is the ``swarm-follow sitl`` command (its options a :class:`SitlOptions`).
"""

from swarm_follow.sitl import launcher as _launcher
from swarm_follow.sitl.command import SitlOptions, run_sitl
from swarm_follow.sitl.launcher import *  # noqa: F403  (its __all__: the names listed once, there)

__all__ = [*_launcher.__all__, "SitlOptions", "run_sitl"]
