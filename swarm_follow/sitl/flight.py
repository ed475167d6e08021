"""Fly a swarm in this process on already running vehicles (SITL or the embedded simulator over TCP).

:func:`fly_swarm` is :func:`swarm_follow.runner.fly_virtual_async` for real time: the master and follower
nodes run as tasks of the current event loop, each with its own TCP MAVLink connection, joined by the real
UDP broadcast (``settings.broadcast``, loopback only), with their logs kept in memory and summarised with
the same metrics as ``swarm-follow run``. It serves measurements (the ``ardupilot-follow`` baseline before
the CLI knows it, step responses) and tests; ``swarm-follow run`` itself runs one process per drone.

``settings.controller == "ardupilot-follow"`` flies the followers with
:class:`swarm_follow.nodes.ardupilot_follow.FollowBaseline` (ArduPilot's FOLLOW mode, the follower node's strategy).
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from typing import Any

from swarm_follow import missions, transport
from swarm_follow.runner import FlightResult, RunSettings, make_node, plan_swarm


async def fly_swarm(
    connections: list[str], settings: RunSettings, *, time_budget_s: float | None = None
) -> FlightResult:
    """Fly ``settings``' mission with vehicle i on ``connections[i]`` (0 = master); see the module docstring.

    ``time_budget_s`` (wall seconds; default mission + 300 s simulated, over the speedup) cancels the nodes
    (they brake) when exceeded.
    """
    from swarm_follow.clock import Clock
    from swarm_follow.mavlink.vehicle import Vehicle
    from swarm_follow.nodes.common import MemoryLog, NodeIO

    plan = plan_swarm(settings)
    if len(connections) != plan.n_uavs:
        raise ValueError(f"{plan.n_uavs} vehicles needed, {len(connections)} connections given")
    mission = missions.load_mission(missions.find_mission(settings.mission))
    clock = Clock(speedup=settings.speedup)
    wall_start_s = time.perf_counter()
    logs: dict[str, MemoryLog] = {"master": MemoryLog()}
    nodes: dict[str, Any] = {}
    codes: dict[str, int] = {}
    budget_s = time_budget_s
    if budget_s is None:
        budget_s = (getattr(mission, "duration_s", 600.0) + 300.0) / settings.speedup

    async def fly(name: str, index: int) -> None:
        publisher = transport.UdpPublisher(settings.broadcast)
        subscriber = transport.UdpSubscriber(settings.broadcast)
        try:
            async with Vehicle.connect(
                connections[index], connect_timeout_s=10.0, stream_rate_hz=None
            ) as vehicle:
                io = NodeIO(
                    vehicle=vehicle,
                    publisher=publisher,
                    subscriber=subscriber,
                    clock=clock,
                    log=logs[name],
                    key=settings.key,
                )
                node = nodes[name] = make_node(settings, plan, mission, io, index)
                codes[name] = await node.run()  # ardupilot-follow: FollowerNode hands over to FOLLOW mode
        finally:
            publisher.close()
            subscriber.close()

    for k in range(settings.followers):
        logs[f"{k + 2}"] = MemoryLog()
    tasks = [asyncio.create_task(fly("master", 0))]
    tasks += [asyncio.create_task(fly(f"{k + 2}", k + 1)) for k in range(settings.followers)]
    try:
        async with asyncio.timeout(budget_s):
            await asyncio.gather(*tasks)
    except TimeoutError:
        pass
    finally:
        for task in tasks:
            task.cancel()
        with contextlib.suppress(Exception):
            await asyncio.gather(*tasks, return_exceptions=True)
    return FlightResult.from_logs(logs, nodes, codes, wall_start_s)


__all__ = ["FlightResult", "fly_swarm"]
