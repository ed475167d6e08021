"""The one node runtime: what every node does around its strategy, written once.

A node is a :class:`NodeRuntime` (its I/O, system id, phase and local frame) plus a strategy: the follower's
law or ArduPilot's FOLLOW baseline (:mod:`swarm_follow.nodes.follower`, :mod:`swarm_follow.nodes.ardupilot_follow`),
or the master's pilot, passive or scripted (:mod:`swarm_follow.nodes.master`). The runtime gives them:

* :meth:`NodeRuntime.take_off`: phase ``takeoff``; telemetry, EKF/GPS ready, GUIDED, arm, climb;
* :meth:`NodeRuntime.tick_fix`: the own fix of a tick in the node's frame (fixed at the first fix);
* :meth:`NodeRuntime.start_landing`: phase ``landing``; LAND in place or RTL;
* :meth:`NodeRuntime.run_flight`: the flight with its loops beside it (packet reception, publishing,
  logging) and the one shutdown path. However the flight ends (done, an error, a cancellation: Ctrl-C or
  SIGTERM in a node process), the loops are cancelled, the exit hook runs, and a vehicle the node commands
  is left braking unless it is already landing or landed: never flying a stale velocity command.

The tick loop is :class:`swarm_follow.clock.Ticker` (an absolute grid at the configured rate); the log rows are
each node's own (:mod:`swarm_follow.nodes.follower_log`, the master's truth rows).
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Awaitable, Callable, Coroutine, Sequence
from typing import Any

from swarm_follow.core.geo import LocalFrame
from swarm_follow.nodes.common import (
    TELEMETRY_RATE_HZ,
    NodeIO,
    OwnFix,
    brake_safely,
    own_fix,
    sysid_of,
    take_off,
)

LANDED_PHASES = ("landing", "landed")
"""Phases in which the vehicle is coming down (or down) by itself: the shutdown path leaves it so."""


class NodeRuntime:
    """A node's I/O, identity, phase and local frame, and the skeleton its strategy flies in."""

    def __init__(self, io: NodeIO, role: str) -> None:
        self.io = io
        self.role = role
        """"master" or "follower": the name in log messages (logger ``swarm_follow.<role>``)."""
        self.log = logging.getLogger(f"swarm_follow.{role}")
        self.sysid = sysid_of(io.vehicle)
        self.phase = "start"
        self.frame: LocalFrame | None = None
        """The node's local NED frame: about its first fix (a follower may fix it at the master's first packet)."""

    def tick_fix(self) -> OwnFix | None:
        """The vehicle's latest fix in the node's frame (fixed at the first fix); None before any telemetry."""
        pos = self.io.vehicle.position
        if pos is None:
            return None
        if self.frame is None:
            self.frame = LocalFrame(pos.lat_deg, pos.lon_deg, 0.0)
        return own_fix(self.io.vehicle, self.frame, self.io.clock)

    async def take_off(
        self,
        altitude_m: float,
        *,
        ready_timeout_s: float,
        tolerance_m: float,
        arm: bool = True,
        telemetry_hz: float = TELEMETRY_RATE_HZ,
    ) -> None:
        """Phase ``takeoff``: :func:`swarm_follow.nodes.common.take_off` (``arm=False``: only GUIDED), with
        position and attitude asked for at ``telemetry_hz``."""
        self.phase = "takeoff"
        await take_off(
            self.io.vehicle,
            self.io.clock,
            altitude_m,
            ready_timeout_s=ready_timeout_s,
            tolerance_m=tolerance_m,
            arm=arm,
            telemetry_hz=telemetry_hz,
        )

    async def start_landing(self, action: str) -> None:
        """Phase ``landing``: LAND in place (``action`` "land") or return to launch ("rtl")."""
        self.phase = "landing"
        self.log.info(
            "%s %s: %s", self.role, self.sysid, "returning to launch" if action == "rtl" else "landing"
        )
        if action == "rtl":
            await self.io.vehicle.rtl()
        else:
            await self.io.vehicle.land()

    async def run_flight(
        self,
        fly: Callable[[], Awaitable[int]],
        *,
        beside: Sequence[Callable[[], Coroutine[Any, Any, None]]] = (),
        on_exit: Callable[[], None] | None = None,
        commands_vehicle: bool = True,
    ) -> int:
        """Run ``fly`` (its exit code is returned) with the ``beside`` loops as tasks next to it, started in
        that order and cancelled when it ends. On every exit, ``on_exit`` runs, then a vehicle the node
        ``commands_vehicle`` (a passive master's does not: a person flies it) is braked unless its phase is
        landing or landed (:func:`swarm_follow.nodes.common.brake_safely`, which never raises), even if the
        hook raised."""
        try:
            async with asyncio.TaskGroup() as tg:
                tasks = [tg.create_task(loop()) for loop in beside]
                try:
                    return await fly()
                finally:
                    for task in tasks:
                        task.cancel()
        finally:
            try:
                if on_exit is not None:
                    on_exit()
            finally:  # an exit hook that fails still leaves the vehicle braking
                if commands_vehicle and self.phase not in LANDED_PHASES:
                    await brake_safely(self.io.vehicle)
