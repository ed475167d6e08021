"""The end of a flight: a master whose autopilot lands by itself (an AUTO mission ending in RTL, a pilot's
RTL) hands the followers their landing at the start of its final descent, not before and not after.

ArduCopter reports that moment as EXTENDED_SYS_STATE.landed_state = MAV_LANDED_STATE_LANDING
(``Mode::is_landing()``); the master asks for the message (it is in none of ArduCopter's stream groups).
"""

from __future__ import annotations

import asyncio
import math

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from swarm_follow import runner, transport
from swarm_follow.clock import Clock
from swarm_follow.core import wire
from swarm_follow.mavlink.vehicle import Vehicle
from swarm_follow.nodes.common import NodeIO
from swarm_follow.nodes.master import MasterConfig, MasterNode
from swarm_follow.sim.world import SimConfig, SimWorld
from swarm_follow.vtime import run_virtual


def test_auto_mission_ending_in_rtl_ends_the_formation_flight_at_the_final_descent() -> None:
    result = runner.fly_virtual(runner.RunSettings(followers=1, mission="upv_square"))
    master = result.master
    phases = [p for i, p in enumerate(master["phase"]) if i == 0 or p != master["phase"].iloc[i - 1]]
    assert phases == ["takeoff", "formation", "mission", "landing", "landed"]  # no hover: it lands itself
    mission = master[master["phase"] == "mission"]
    end = mission.iloc[-1]
    assert math.hypot(end["north_m"], end["east_m"]) < 1.5  # over home, after the RTL's return ...
    assert end["alt_rel_m"] > 18.0  # ... at the return altitude: the descent has just begun
    assert mission["alt_rel_m"].iloc[len(mission) // 4 :].min() > 18.0  # the whole mission at 20 m
    follower = result.followers["2"]
    first_landing_slot = follower[follower["phase"] == "to_landing_slot"]["t_s"].min()
    assert 0.0 < first_landing_slot - float(end["t_s"]) < 2.0
    # Over the mission the follower flies level with the master: no 10 m vertical error from a master that
    # lands while the follower holds above the 10 m altitude floor.
    in_mission = follower[(follower["t_s"] >= mission["t_s"].min()) & (follower["t_s"] <= end["t_s"])]
    master_down = np.interp(in_mission["t_s"], master["t_s"], master["down_m"])
    assert np.max(np.abs(in_mission["down_m"].to_numpy() - master_down)) < 1.5
    assert result.summary["2"]["rms_error_frame_m"] < 1.5
    assert result.exit_codes == {"master": 0, "2": 0}


def test_pilot_rtl_asks_the_followers_to_land_when_the_master_descends_not_when_it_turns_home() -> None:
    """A pilot-flown (passive) master: RTL 60 m from home. LAND_REQUESTED stays clear on the way home and
    the loiter above it, and is set within a second of the descent's start."""
    world = SimWorld(SimConfig(n_vehicles=1, ready_delay_s=0.0))
    samples: list[tuple[float, bool, float, float, int]] = []  # t, LAND_REQUESTED, from home m, alt m, landed

    async def main() -> None:
        bus = transport.MemoryBus()
        listener = bus.subscriber()
        runner_task = asyncio.create_task(world.run())
        async with Vehicle.connect(world.connect(0)) as vehicle:
            await vehicle.wait_heartbeat(timeout_s=10.0)
            io = NodeIO(
                vehicle=vehicle, publisher=bus.publisher(), subscriber=bus.subscriber(), clock=Clock()
            )
            node = asyncio.create_task(MasterNode(io, MasterConfig(mission=None, period_s=0.1)).run())

            async def listen() -> None:
                while True:
                    packet = wire.decode((await listener.recv()).data, None)
                    t = world.truth(0)
                    state = vehicle.link.last("EXTENDED_SYS_STATE")
                    samples.append((
                        asyncio.get_running_loop().time(),
                        bool(packet.flags & wire.Flags.LAND_REQUESTED),
                        math.hypot(t.north_m, t.east_m),
                        -t.down_m,
                        -1 if state is None else int(state.landed_state),
                    ))  # fmt: skip

            listening = asyncio.create_task(listen())
            await vehicle.wait_ready(timeout_s=30.0)
            await vehicle.set_mode("GUIDED")  # the pilot
            await vehicle.arm()
            await vehicle.takeoff(15.0)
            await vehicle.wait_altitude(15.0, tolerance_m=1.0, timeout_s=60.0)
            lat, lon, _ = world.vehicles[0].frame.to_geodetic(60.0, 0.0, 0.0)
            vehicle.send_position(lat, lon, 15.0, 0.0)
            for _ in range(600):
                await asyncio.sleep(0.1)
                if math.hypot(world.truth(0).north_m - 60.0, world.truth(0).east_m) < 1.0:
                    break
            await vehicle.set_mode("RTL")
            for _ in range(1200):
                await asyncio.sleep(0.1)
                if not world.truth(0).armed:
                    break
            await asyncio.sleep(1.0)
            for task in (node, listening, runner_task):
                task.cancel()
            await asyncio.gather(node, listening, runner_task, return_exceptions=True)

    run_virtual(main())
    assert samples and max(d for _, _, d, _, _ in samples) > 55.0
    requested = [s for s in samples if s[1]]
    assert requested, "the master never asked the followers to land"
    first_t, _, first_from_home_m, first_alt_m, _ = requested[0]
    assert first_from_home_m < 1.0 and first_alt_m > 13.0  # over home, at the start of the descent
    descent_t = min(t for t, _, _, _, s in samples if s == mavlink.MAV_LANDED_STATE_LANDING)
    assert 0.0 <= first_t - descent_t < 1.0
    assert not any(flag for t, flag, _, _, _ in samples if t < descent_t)
