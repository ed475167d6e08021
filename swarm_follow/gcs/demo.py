"""A real swarm in this process for the ground station to watch: the demo, its screenshot, its slow test.

:func:`fly_swarm` runs the project's own master node (scripted pilot flying a mission) and follower nodes
against an embedded :class:`~swarm_follow.sim.world.SimWorld`, each node on its own in-memory MAVLink
connection (as a companion computer would have its own serial link), broadcasting real
:class:`~swarm_follow.core.wire.StatePacket` s over UDP on loopback. The plan (ground layout and slot assignment)
is :func:`swarm_follow.runner.plan_swarm`'s, so the world must use the ``line`` layout with 5 m spacing (the
default :class:`~swarm_follow.sim.world.SimConfig`). The nodes' clock is scaled by the world's speed-up.

``python -m swarm_follow.gcs.demo OUT.svg [--flight-s S]`` flies it headless and saves the screen after
``S`` seconds of wall time: how ``docs/gcs-screenshot.svg`` is made.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import socket
import sys
from pathlib import Path

from swarm_follow import missions, transport
from swarm_follow.clock import Clock
from swarm_follow.gcs.app import GcsApp, GcsSettings, log_records_to
from swarm_follow.mavlink.vehicle import Vehicle
from swarm_follow.nodes.common import NodeIO
from swarm_follow.nodes.follower import FollowerConfig, FollowerNode
from swarm_follow.nodes.master import MasterConfig, MasterNode
from swarm_follow.runner import RunSettings, plan_swarm
from swarm_follow.sim.world import SimConfig, SimWorld

__all__ = ["demo_app", "fly_swarm", "free_udp_port", "save_screenshot"]


def free_udp_port() -> int:
    """A UDP port on loopback that nothing is bound to right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


async def fly_swarm(
    world: SimWorld,
    broadcast: str,
    *,
    formation: str = "linear",
    spacing_m: float = 30.0,
    mission: str = "upv_followme",
    takeoff_alt_m: float = 15.0,
) -> dict[str, int]:
    """Fly vehicle 0 as the scripted master and the others as followers until done or cancelled.

    Returns each node's exit code (``master``, then the followers' sysids).
    """
    followers = len(world.vehicles) - 1
    if followers < 1:
        raise ValueError("a swarm needs at least 2 vehicles")
    settings = RunSettings(formation=formation, followers=followers, spacing_m=spacing_m, mission=mission)
    plan = plan_swarm(settings)
    flight = missions.load_mission(missions.find_mission(mission))
    clock = Clock(speedup=world.config.speedup)
    codes: dict[str, int] = {}

    async def fly(index: int) -> None:
        subscriber = transport.UdpSubscriber(broadcast)
        publisher = transport.UdpPublisher(broadcast)
        try:
            async with Vehicle.connect(world.connect(index)) as vehicle:
                io = NodeIO(vehicle=vehicle, publisher=publisher, subscriber=subscriber, clock=clock)
                node: MasterNode | FollowerNode
                if index == 0:
                    config = MasterConfig(
                        mission=flight, takeoff_alt_m=takeoff_alt_m, expected_followers=followers
                    )
                    node = MasterNode(io, config)
                else:
                    node = FollowerNode(
                        io,
                        FollowerConfig(
                            slot_index=plan.follower_slots[index - 1],
                            n_uavs=plan.n_uavs,
                            formation=formation,
                            spacing_m=spacing_m,
                            takeoff_alt_m=takeoff_alt_m,
                            master_sysid=world.config.sysid_base,
                        ),
                    )
                codes["master" if index == 0 else str(vehicle.system_id)] = await node.run()
        finally:
            subscriber.close()
            publisher.close()

    async with asyncio.TaskGroup() as tg:
        for i in range(len(world.vehicles)):
            tg.create_task(fly(i))
    return codes


def demo_app(
    followers: int = 3, *, speedup: float = 3.0, spacing_m: float = 30.0, log_dir: Path | None = None
) -> tuple[GcsApp, SimWorld, str]:
    """A ground station on an embedded world of ``followers + 1`` vehicles, listening to a free broadcast port.

    Returns (app, world, broadcast endpoint); fly the swarm with :func:`fly_swarm` while the app runs.
    """
    world = SimWorld(SimConfig(n_vehicles=followers + 1, ready_delay_s=0.0, speedup=speedup))
    broadcast = f"127.255.255.255:{free_udp_port()}"
    app = GcsApp(
        [world.connect(i) for i in range(followers + 1)],
        world=world,
        broadcast=broadcast,
        log_dir=log_dir,
        settings=GcsSettings(formation="linear", spacing_m=spacing_m, stream_rate_hz=4.0),
    )
    return app, world, broadcast


async def save_screenshot(
    path: Path,
    *,
    followers: int = 3,
    flight_s: float = 45.0,
    speedup: float = 1.0,
    size: tuple[int, int] = (170, 46),
) -> str:
    """Fly the demo swarm headless for ``flight_s`` seconds (wall), save the screen as SVG; returns it.

    Two thirds into the flight the ground station sends "start following" (GUIDED, which the followers
    already fly in), so the table shows real per-vehicle COMMAND_ACK results.
    """
    app, world, broadcast = demo_app(followers, speedup=speedup, log_dir=None)
    with log_records_to(app):
        svg = await _fly_and_shoot(app, world, broadcast, flight_s, size)
    path.write_text(svg, encoding="utf-8")
    return svg


async def _fly_and_shoot(
    app: GcsApp, world: SimWorld, broadcast: str, flight_s: float, size: tuple[int, int]
) -> str:
    async with app.run_test(size=size) as pilot:
        swarm = asyncio.create_task(fly_swarm(world, broadcast))
        try:
            await asyncio.sleep(flight_s * 2.0 / 3.0)
            await app.execute("follow_start", app.station.targets_for("follow_start", app.states))
            await asyncio.sleep(flight_s / 3.0)
            await pilot.pause(0.5)
            svg = app.export_screenshot(title="swarm-follow gcs")
        finally:
            swarm.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await swarm
    return svg


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Fly the demo swarm headless and save the GCS screen.")
    parser.add_argument("out", type=Path, help="SVG file to write")
    parser.add_argument("--flight-s", type=float, default=45.0, help="wall seconds of flight before the shot")
    parser.add_argument("--followers", type=int, default=3)
    parser.add_argument(
        "--speedup", type=float, default=1.0, help="simulator speed-up (rates are per wall s)"
    )
    args = parser.parse_args(argv)
    asyncio.run(
        save_screenshot(args.out, followers=args.followers, flight_s=args.flight_s, speedup=args.speedup)
    )
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
