"""The one node runtime (issue 13): however a node's flight ends (done, an error, a cancellation), its loops are
cancelled, its exit hook runs, and a vehicle it commands is left braking unless it is landing or landed."""

from __future__ import annotations

import asyncio
from pathlib import Path
from typing import Any

import pytest

from swarm_follow import missions
from swarm_follow.clock import Clock
from swarm_follow.nodes import ardupilot_follow
from swarm_follow.nodes.common import MemoryLog, NodeIO
from swarm_follow.nodes.follower import FollowerLaw, FollowerNode, make_strategy
from swarm_follow.nodes.follower_config import ARDUPILOT_FOLLOW, FollowerConfig
from swarm_follow.nodes.master import PassivePilot, TrackPilot, WaypointPilot, make_pilot
from swarm_follow.nodes.runtime import NodeRuntime

MISSIONS = Path(__file__).resolve().parents[1] / "missions"


class FakeVehicle:
    """What the runtime touches: the system id, armed, brake, land, rtl (each call recorded)."""

    def __init__(self) -> None:
        self.system_id = 7
        self.armed = True
        self.position = None
        self.calls: list[str] = []

    async def brake(self) -> None:
        self.calls.append("brake")

    async def land(self) -> None:
        self.calls.append("land")

    async def rtl(self) -> None:
        self.calls.append("rtl")


class Quiet:
    def publish(self, data: bytes) -> None:
        pass

    async def recv(self) -> Any:
        await asyncio.Event().wait()


def _runtime() -> tuple[NodeRuntime, FakeVehicle]:
    vehicle = FakeVehicle()
    io = NodeIO(vehicle=vehicle, publisher=Quiet(), subscriber=Quiet(), clock=Clock(), log=MemoryLog())
    return NodeRuntime(io, "follower"), vehicle


async def _loop_until_cancelled(cancelled: list[str]) -> None:
    try:
        await asyncio.Event().wait()
    except asyncio.CancelledError:
        cancelled.append("loop")
        raise


def test_a_finished_flight_cancels_its_loops_runs_the_exit_hook_and_brakes_a_flying_vehicle() -> None:
    node, vehicle = _runtime()
    events: list[str] = []

    async def fly() -> int:
        node.phase = "following"
        await asyncio.sleep(0)
        return 0

    code = asyncio.run(
        node.run_flight(
            fly, beside=[lambda: _loop_until_cancelled(events)], on_exit=lambda: events.append("exit")
        )
    )
    assert code == 0
    assert events == ["loop", "exit"]
    assert vehicle.calls == ["brake"]


@pytest.mark.parametrize("ending", ["error", "cancel"])
def test_an_error_or_a_cancellation_mid_flight_leaves_the_vehicle_braking(ending: str) -> None:
    node, vehicle = _runtime()
    events: list[str] = []

    async def fly() -> int:
        node.phase = "following"
        await asyncio.sleep(0.001)  # the loops beside it are running
        if ending == "error":
            raise RuntimeError("the law fell over")
        await asyncio.Event().wait()
        return 0

    async def main() -> None:
        flight = asyncio.create_task(
            node.run_flight(
                fly, beside=[lambda: _loop_until_cancelled(events)], on_exit=lambda: events.append("exit")
            )
        )
        await asyncio.sleep(0.01)
        flight.cancel()  # Ctrl-C in a node process cancels the node's task
        await flight

    with pytest.raises((ExceptionGroup, asyncio.CancelledError)):
        asyncio.run(main())
    assert events == ["loop", "exit"]
    assert vehicle.calls == ["brake"]


@pytest.mark.parametrize("phase", ["landing", "landed"])
def test_a_landing_or_landed_vehicle_is_left_alone(phase: str) -> None:
    node, vehicle = _runtime()

    async def fly() -> int:
        await node.start_landing("rtl")
        node.phase = phase
        return 0

    assert asyncio.run(node.run_flight(fly)) == 0
    assert vehicle.calls == ["rtl"]  # no brake after the RTL


def test_an_exit_hook_that_fails_still_leaves_the_vehicle_braking() -> None:
    node, vehicle = _runtime()

    async def fly() -> int:
        node.phase = "following"
        return 0

    def hook() -> None:
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        asyncio.run(node.run_flight(fly, on_exit=hook))
    assert vehicle.calls == ["brake"]


def test_a_vehicle_the_node_does_not_command_is_never_braked() -> None:
    node, vehicle = _runtime()

    async def fly() -> int:
        node.phase = "passive"
        raise RuntimeError("lost the link")

    with pytest.raises(ExceptionGroup):
        asyncio.run(node.run_flight(fly, commands_vehicle=False))
    assert vehicle.calls == []


def test_the_strategies_are_chosen_by_the_controller_and_the_mission() -> None:
    assert isinstance(make_strategy(ARDUPILOT_FOLLOW), ardupilot_follow.FollowBaseline)
    assert isinstance(make_strategy("ffpid"), FollowerLaw)
    assert isinstance(make_pilot(None), PassivePilot)
    assert not make_pilot(None).commands_vehicle
    assert isinstance(make_pilot(missions.load_mission(MISSIONS / "square.csv")), TrackPilot)
    pilot = make_pilot(missions.load_mission(MISSIONS / "upv_square.waypoints"))
    assert isinstance(pilot, WaypointPilot) and pilot.commands_vehicle


class RecordingFreshness:
    """A replay-protection memory that records the forced saves."""

    def __init__(self) -> None:
        self.forced_saves = 0

    def remembered(self) -> dict[tuple[int, int], int]:
        return {}

    def save_if_due(self, stamps: Any, *, force: bool = False) -> None:
        self.forced_saves += int(force)


class FailingStartVehicle(FakeVehicle):
    """Airborne already (armed), but its link fails when the node asks for telemetry."""

    async def request_messages(self, rates_hz: dict[str, float]) -> None:
        raise ConnectionError("link lost")


@pytest.mark.parametrize("controller", ["ffpid", ARDUPILOT_FOLLOW])
def test_either_follower_strategy_saves_its_replay_floor_and_brakes_when_its_flight_fails(
    controller: str,
) -> None:
    """The FOLLOW baseline had its own run skeleton, which braked but never saved the replay floor."""
    vehicle = FailingStartVehicle()
    freshness = RecordingFreshness()
    io = NodeIO(vehicle, Quiet(), Quiet(), Clock(), MemoryLog(), freshness=freshness)  # type: ignore[arg-type]
    node = FollowerNode(io, FollowerConfig(slot_index=0, n_uavs=2, controller=controller))
    with pytest.raises(ExceptionGroup):
        asyncio.run(node.run())
    assert node.phase == "takeoff"
    assert freshness.forced_saves == 1
    assert vehicle.calls == ["brake"]
