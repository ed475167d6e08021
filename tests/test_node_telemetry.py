"""What a node asks its flight controller for: the messages it reads, each at its rate, and nothing else
(no stream group), on the embedded simulator and (marked ``sitl``) on ArduPilot SITL, after a ground
station on the same link had asked for every stream group."""

from __future__ import annotations

import asyncio
import collections
import re
from typing import Any

import pytest

from swarm_follow.mavlink.vehicle import Vehicle
from swarm_follow.nodes.common import request_telemetry, telemetry_rates_hz
from swarm_follow.sim.world import SimConfig, SimWorld
from swarm_follow.vtime import run_virtual

ALWAYS_SENT = {"HEARTBEAT", "STATUSTEXT", "COMMAND_ACK", "PARAM_VALUE", "TIMESYNC"}
"""Messages an autopilot sends without being asked for a stream: ArduPilot announces a parameter's change
with PARAM_VALUE (REQUEST_DATA_STREAM for all streams leaves its parameter stream alone) and probes the
link's round trip with TIMESYNC every few seconds."""


async def _count_types(vehicle: Vehicle, duration_s: float) -> collections.Counter[str]:
    seen: collections.Counter[str] = collections.Counter()

    def count(msg: Any) -> None:
        if msg.get_srcSystem() == vehicle.system_id:
            seen[msg.get_type()] += 1

    remove = vehicle.link.on_any(count)
    try:
        await asyncio.sleep(duration_s)
    finally:
        remove()
    return seen


def test_a_node_gets_only_the_messages_it_reads_on_the_simulator() -> None:
    async def main() -> collections.Counter[str]:
        world = SimWorld(SimConfig(n_vehicles=1, ready_delay_s=0.0))
        sim = asyncio.create_task(world.run())
        try:
            # Vehicle.connect asks for every stream group at 10 Hz, as a ground station does
            async with Vehicle.connect(world.connect(0)) as vehicle:
                await request_telemetry(vehicle)
                await asyncio.sleep(1.0)
                return await _count_types(vehicle, 10.0)
        finally:
            sim.cancel()
            await asyncio.gather(sim, return_exceptions=True)

    seen = run_virtual(main())
    rates = telemetry_rates_hz()
    assert set(seen) - ALWAYS_SENT == set(rates)  # LOCAL_POSITION_NED, VFR_HUD, MISSION_CURRENT: stopped
    for name, rate_hz in rates.items():
        assert seen[name] == pytest.approx(10.0 * rate_hz, abs=1), name


@pytest.mark.parametrize(
    ("rates", "message"),
    [({"NOT_A_MESSAGE": 1.0}, "unknown MAVLink message 'NOT_A_MESSAGE'"),
     ({"ATTITUDE": 0.0}, "ATTITUDE: rate must be a positive number of Hz, got 0.0"),
     ({"ATTITUDE": float("nan")}, "ATTITUDE: rate must be a positive number of Hz, got nan")],
)  # fmt: skip
def test_request_messages_refuses_a_bad_request_before_sending_anything(
    rates: dict[str, float], message: str
) -> None:
    async def main() -> int:
        world = SimWorld(SimConfig(n_vehicles=1, ready_delay_s=0.0))
        sim = asyncio.create_task(world.run())
        try:
            async with Vehicle.connect(world.connect(0), stream_rate_hz=None) as vehicle:
                sent = vehicle.link.packets_sent
                with pytest.raises(ValueError, match=re.escape(message)):
                    await vehicle.request_messages(rates)
                return vehicle.link.packets_sent - sent
        finally:
            sim.cancel()
            await asyncio.gather(sim, return_exceptions=True)

    assert run_virtual(main()) == 0


@pytest.mark.sitl
async def test_a_node_gets_only_the_messages_it_reads_on_sitl(sitl_swarm: Any) -> None:
    swarm = sitl_swarm(1, speedup=1.0)
    async with swarm.vehicles(ready=False, stream_rate_hz=10.0) as (vehicle,):
        await request_telemetry(vehicle)
        await asyncio.sleep(1.0)
        seen = await _count_types(vehicle, 5.0)
    rates = telemetry_rates_hz()
    extra = set(seen) - ALWAYS_SENT - set(rates)
    assert not extra, f"streamed though nobody asked: {sorted(extra)}"
    for name, rate_hz in rates.items():
        if name == "HOME_POSITION":  # only once ArduPilot has a home, which it may lack this early
            continue
        assert seen[name] == pytest.approx(5.0 * rate_hz, rel=0.3, abs=2), name


def test_one_more_message_comes_beside_the_rest_and_a_refusal_is_a_result() -> None:
    """``set_message_interval`` (the master's EXTENDED_SYS_STATE) adds a message without stopping the others;
    a message the autopilot cannot send is a result, not an error; a bad request sends nothing."""

    async def main() -> tuple[collections.Counter[str], str, str]:
        world = SimWorld(SimConfig(n_vehicles=1, ready_delay_s=0.0))
        sim = asyncio.create_task(world.run())
        try:
            async with Vehicle.connect(world.connect(0), stream_rate_hz=None) as vehicle:
                await request_telemetry(vehicle)
                accepted = await vehicle.set_message_interval("EXTENDED_SYS_STATE", 2.0)
                refused = await vehicle.set_message_interval(
                    "ADSB_VEHICLE", 2.0
                )  # no builder in the simulator
                sent = vehicle.link.packets_sent
                with pytest.raises(ValueError, match="unknown MAVLink message 'NOPE'"):
                    await vehicle.set_message_interval("NOPE", 1.0)
                assert vehicle.link.packets_sent == sent
                await asyncio.sleep(1.0)
                return await _count_types(vehicle, 10.0), accepted, refused
        finally:
            sim.cancel()
            await asyncio.gather(sim, return_exceptions=True)

    seen, accepted, refused = run_virtual(main())
    assert (accepted, refused) == ("MAV_RESULT_ACCEPTED", "MAV_RESULT_FAILED")
    assert seen["EXTENDED_SYS_STATE"] == pytest.approx(20, abs=1)
    for name, rate_hz in telemetry_rates_hz().items():
        assert seen[name] == pytest.approx(10.0 * rate_hz, abs=1), name
