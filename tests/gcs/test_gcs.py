"""The ground station driven by textual's headless pilot against the embedded simulator (in memory, real time).

The simulator runs at speed-up 5 (physics at 25 Hz, telemetry asked at 2 Hz) so take-off and landing take about a second of wall time.
"""

from __future__ import annotations

import asyncio
import logging
import math
import re
import socket
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from textual import events
from textual.pilot import Pilot
from textual.widgets import DataTable

from swarm_follow.core import wire
from swarm_follow.gcs.app import (
    EVENT_LOG_NAME,
    ConfirmScreen,
    GcsApp,
    GcsSettings,
    TypedConfirmScreen,
    build_app,
    log_records_to,
)
from swarm_follow.mavlink.connection import ByteStream
from swarm_follow.sim.world import SimConfig, SimWorld
from swarm_follow.transport import UdpPublisher
from tests.helpers import free_udp_port

SIZE = (170, 44)
SPEEDUP = 5.0


def make_app(
    tmp_path: Path, n: int = 3, *, ready_delay_s: float = 0.0, **settings: object
) -> tuple[GcsApp, SimWorld, list[ByteStream]]:
    world = SimWorld(
        SimConfig(n_vehicles=n, ready_delay_s=ready_delay_s, speedup=SPEEDUP, physics_rate_hz=25.0)
    )
    streams = [world.connect(i) for i in range(n)]
    defaults: dict[str, object] = {"takeoff_alt_m": 3.0, "refresh_period_s": 0.1, "stream_rate_hz": 2.0}
    defaults.update(settings)
    app = GcsApp(streams, world=world, log_dir=tmp_path, settings=GcsSettings(**defaults))  # type: ignore[arg-type]
    return app, world, streams


async def wait_until(pilot: Pilot[int], predicate: Callable[[], bool], timeout_s: float, what: str) -> float:
    """Poll ``predicate`` while the app runs; returns the wall time it took."""
    start_s = time.monotonic()
    while not predicate():
        if time.monotonic() - start_s > timeout_s:
            raise AssertionError(f"{what}: not within {timeout_s} s")
        await pilot.pause(0.05)
    return time.monotonic() - start_s


def cell(app: GcsApp, row: int, column: str) -> str:
    table = app.query_one("#table", DataTable)
    return str(table.get_cell(str(row), column))


def all_connected(app: GcsApp) -> Callable[[], bool]:
    return lambda: all(
        s.vehicle is not None and s.vehicle.position is not None and cell(app, s.index, "sysid") != "—"
        for s in app.states
    )


async def press(pilot: Pilot[int], *keys: str) -> None:
    """Key presses without ``Pilot.press``'s wait for an idle CPU (with a simulator running the process is
    never idle, so every ``Pilot.press`` would take its 1 s maximum twice)."""
    for key in keys:
        char = "\r" if key == "enter" else key if len(key) == 1 else None
        pilot.app.post_message(events.Key(key, char))
        await asyncio.sleep(0.03)


async def confirm(pilot: Pilot[int], key: str, answer: str = "y") -> None:
    await press(pilot, key)
    await wait_until(pilot, lambda: isinstance(pilot.app.screen, ConfirmScreen), 2.0, f"confirm {key}")
    await press(pilot, answer)
    await wait_until(pilot, lambda: not isinstance(pilot.app.screen, ConfirmScreen), 2.0, "dismissed")


async def take_off_all(pilot: Pilot[int], app: GcsApp, world: SimWorld) -> None:
    """Once every vehicle is connected, "arm and take off all" (confirmed) and wait until all are above 2.7 m."""
    await wait_until(pilot, all_connected(app), 10.0, "vehicles connected")
    await confirm(pilot, "a")
    vehicles = range(len(world.vehicles))
    await wait_until(pilot, lambda: all(world.truth(i).down_m < -2.7 for i in vehicles), 20.0, "airborne")


async def test_table_shows_every_vehicle(tmp_path: Path) -> None:
    app, _world, _ = make_app(tmp_path, 3, master_sysid=1)
    async with app.run_test(size=SIZE) as pilot:
        await wait_until(pilot, all_connected(app), 10.0, "vehicles in the table")
        await pilot.pause(0.3)
        assert [cell(app, i, "sysid") for i in range(3)] == ["1", "2", "3"]
        assert cell(app, 0, "role") == "master"
        for i in range(3):
            assert cell(app, i, "mode") == "STABILIZE"
            assert cell(app, i, "armed") == "disarmed"
            assert cell(app, i, "gps").startswith("3D/")
            assert float(cell(app, i, "alt")) == pytest.approx(0.0, abs=0.2)
            assert not cell(app, i, "link").startswith("STALE")
            assert float(cell(app, i, "battery")) > 50
        assert "M" in str(app.query_one("#plan").render())
    log_text = (tmp_path / EVENT_LOG_NAME).read_text()
    assert "vehicle sysid 3 connected" in log_text


async def test_arm_takeoff_all_then_land_all_lands_every_vehicle(tmp_path: Path) -> None:
    app, world, _ = make_app(tmp_path, 3)
    async with app.run_test(size=SIZE) as pilot:
        await wait_until(pilot, all_connected(app), 10.0, "vehicles connected")
        await confirm(pilot, "l", "n")  # a refused confirmation sends nothing
        assert "land: cancelled" in app.station.events[-1]
        await confirm(pilot, "a")
        await wait_until(
            pilot, lambda: all(world.truth(i).down_m < -2.7 for i in range(3)), 20.0, "take-off to 3 m"
        )
        for i in range(3):
            assert cell(app, i, "result") == "arm_takeoff: MAV_RESULT_ACCEPTED"
        await wait_until(pilot, lambda: all(cell(app, i, "armed") == "ARMED" for i in range(3)), 3.0, "ARMED")
        await confirm(pilot, "l")
        took_s = await wait_until(
            pilot,
            lambda: all(world.truth(i).landed and not world.truth(i).armed for i in range(3)),
            25.0,
            "all landed and disarmed",
        )
        for i in range(3):
            assert cell(app, i, "result") == "land: MAV_RESULT_ACCEPTED"
            assert world.truth(i).down_m == pytest.approx(0.0, abs=0.05)
        assert took_s < 25.0
        await wait_until(pilot, lambda: cell(app, 0, "mode") == "LAND", 2.0, "LAND shown")
    text = (tmp_path / EVENT_LOG_NAME).read_text()
    assert re.search(r"land sysid 2: MAV_RESULT_ACCEPTED", text)


async def test_lost_vehicle_row_turns_stale_within_its_timeout(tmp_path: Path) -> None:
    app, _world, streams = make_app(tmp_path, 3, amber_after_s=0.6, stale_after_s=1.5)
    async with app.run_test(size=SIZE) as pilot:
        await wait_until(pilot, all_connected(app), 10.0, "vehicles connected")
        streams[1].close()  # vehicle 2's link dies
        took_s = await wait_until(pilot, lambda: cell(app, 1, "link").startswith("STALE"), 4.0, "row 2 stale")
        # heartbeats come at 1 Hz simulated = 10 Hz wall, so it is stale about 1.5 s after the close
        assert took_s <= 1.5 + 0.5
        assert not cell(app, 0, "link").startswith("STALE")
        assert not cell(app, 2, "link").startswith("STALE")
        assert any("sysid 2: link closed" in e for e in app.station.events)


async def test_refused_arm_shows_the_refusal(tmp_path: Path) -> None:
    app, world, _ = make_app(tmp_path, 2, ready_delay_s=1000.0)
    async with app.run_test(size=SIZE) as pilot:
        await wait_until(pilot, all_connected(app), 10.0, "vehicles connected")
        await confirm(pilot, "a")
        await wait_until(pilot, lambda: "refused" in cell(app, 0, "result"), 10.0, "refusal shown")
        for i in range(2):
            assert "refused" in cell(app, i, "result")
            result = app.states[i].result
            # GUIDED needs a position estimate: ArduPilot refuses the mode change first, and says why
            assert re.search(r"refused: MAV_RESULT_(FAILED|DENIED|TEMPORARILY_REJECTED) \(.+\)", result), (
                result
            )
            assert not world.truth(i).armed
        assert any("refused" in e for e in app.station.events)


async def test_emergency_stop_needs_the_typed_word(tmp_path: Path) -> None:
    app, world, _ = make_app(tmp_path, 2)
    async with app.run_test(size=SIZE) as pilot:
        await take_off_all(pilot, app, world)
        await press(pilot, "x")
        await wait_until(pilot, lambda: isinstance(app.screen, TypedConfirmScreen), 2.0, "typed confirmation")
        await press(pilot, *"yes", "enter")  # the wrong word: nothing happens
        await pilot.pause(0.5)
        assert all(world.truth(i).armed for i in range(2))
        # per-vehicle: the selected row (row 0) only
        await press(pilot, "X")
        await wait_until(pilot, lambda: isinstance(app.screen, TypedConfirmScreen), 2.0, "typed confirmation")
        await press(pilot, *"KILL", "enter")
        await wait_until(pilot, lambda: not world.truth(0).armed, 5.0, "vehicle 1 force-disarmed")
        assert world.truth(1).armed  # the other one keeps flying
        await wait_until(
            pilot, lambda: cell(app, 0, "result") == "emergency_stop: MAV_RESULT_ACCEPTED", 3.0, "result"
        )


async def test_quit_asks_while_armed_and_leaves_vehicles_alone(tmp_path: Path) -> None:
    app, world, _ = make_app(tmp_path, 2)
    async with app.run_test(size=SIZE) as pilot:
        await take_off_all(pilot, app, world)
        await wait_until(pilot, app.station.any_armed, 2.0, "armed seen")
        await confirm(pilot, "q", "n")
        assert app.is_running
        await confirm(pilot, "q", "y")
        await wait_until(pilot, lambda: not app.is_running, 3.0, "app exits")
    for i in range(2):  # nothing was sent on the way out: still armed, GUIDED, hovering
        truth = world.truth(i)
        assert truth.armed and truth.mode == 4 and truth.down_m < -2.7


async def test_quit_without_armed_vehicles_does_not_ask(tmp_path: Path) -> None:
    app, _world, _ = make_app(tmp_path, 1)
    async with app.run_test(size=SIZE) as pilot:
        await wait_until(pilot, all_connected(app), 10.0, "vehicle connected")
        await press(pilot, "q")
        await wait_until(pilot, lambda: not app.is_running, 3.0, "app exits")


async def test_broadcast_roles_slots_packet_loss_and_slot_error(tmp_path: Path) -> None:
    """The swarm's real wire format over real loopback broadcast: roles, slots, rate/loss, slot error."""
    port = free_udp_port()
    world = SimWorld(SimConfig(n_vehicles=2, ready_delay_s=0.0, speedup=5.0, spacing_m=5.0))
    streams = [world.connect(i) for i in range(2)]
    settings = GcsSettings(formation="linear", spacing_m=50.0, refresh_period_s=0.1)
    app = GcsApp(
        streams, world=world, broadcast=f"127.255.255.255:{port}", log_dir=tmp_path, settings=settings
    )
    publisher = UdpPublisher(f"127.255.255.255:{port}")

    def packet(sysid: int, role: wire.Role, seq: int, slot: int) -> bytes:
        truth = world.truth(sysid - 1)
        return wire.encode(
            wire.StatePacket(
                sysid=sysid, role=role, seq=seq, time_boot_ms=seq * 100, utc_us=int(time.time() * 1e6),
                lat_e7=round(truth.lat_deg * 1e7), lon_e7=round(truth.lon_deg * 1e7), alt_rel_m=0.0,
                flags=wire.Flags.IN_SLOT if role == wire.Role.FOLLOWER else wire.Flags.NONE, slot_index=slot,
            )
        )  # fmt: skip

    async def broadcast(stop: asyncio.Event) -> None:
        seq = 0
        while not stop.is_set() and seq < 400:  # bounded: 40 s at 10 Hz
            seq += 1
            if seq % 5 != 0:  # the master loses every 5th packet: 20 %
                publisher.publish(packet(1, wire.Role.MASTER, seq, wire.SLOT_NONE))
                master_sent_s.append(asyncio.get_running_loop().time())
            publisher.publish(packet(2, wire.Role.FOLLOWER, seq, 0))
            await asyncio.sleep(0.1)

    stop = asyncio.Event()
    master_sent_s: list[float] = []
    try:
        async with app.run_test(size=SIZE) as pilot:
            task = asyncio.create_task(broadcast(stop))
            await wait_until(pilot, all_connected(app), 10.0, "vehicles connected")
            await wait_until(
                pilot, lambda: cell(app, 1, "role") == "follower 0", 10.0, "roles from broadcast"
            )
            assert cell(app, 0, "role") == "master"
            await pilot.pause(2.5)
            now_s = asyncio.get_running_loop().time()
            master_stats = app.station.senders[1].stats
            loss = master_stats.loss(now_s)
            assert loss is not None and loss == pytest.approx(0.2, abs=0.07)
            window_s = master_stats.window_s
            sent_in_window = [t for t in master_sent_s if now_s - window_s <= t <= now_s]
            span_s = min(window_s, now_s - master_sent_s[0])
            assert master_stats.rate_hz(now_s) == pytest.approx(len(sent_in_window) / span_s, rel=0.3)
            lines = "\n".join(app.station.health_lines(now_s))
            assert re.search(r"master 1: [\d.]+ Hz, loss (1[5-9]|2[0-7])\.\d %", lines), lines
            assert re.search(r"follower 2 slot 0: [\d.]+ Hz, loss 0\.0 %, IN_SLOT", lines), lines
            # linear N=2: slot 0 is 50 m left (west) of the master; vehicle 2 stands 5 m east of vehicle 1
            assert float(cell(app, 1, "slot_err")) == pytest.approx(55.0, abs=0.5)
            plan = app.station.plan_marks()[0]
            slot = [m for m in plan if m.char == "+"]
            assert len(slot) == 1 and slot[0].east_m == pytest.approx(-50.0, abs=0.5)
            stop.set()
            await task
    finally:
        publisher.close()


async def test_project_log_records_go_to_the_event_log_not_stderr(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    app, _world, _ = make_app(tmp_path, 1)
    with log_records_to(app):
        async with app.run_test(size=SIZE) as pilot:
            logging.getLogger("swarm_follow.nodes.test").warning("follower 9 lost the master")
            await pilot.pause(0.1)
    assert any("warning: follower 9 lost the master" in e for e in app.station.events)
    assert "follower 9" in (tmp_path / EVENT_LOG_NAME).read_text()
    assert "follower 9" not in capsys.readouterr().err
    assert logging.getLogger("swarm_follow").propagate  # restored


async def test_connection_strings_over_tcp_and_reconnect(tmp_path: Path) -> None:
    """``--connect tcp:...`` as in the field: the embedded simulator's TCP servers (SITL's port layout)."""
    world = SimWorld(SimConfig(n_vehicles=2, ready_delay_s=0.0, speedup=5.0, physics_rate_hz=25.0))
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        base_port = int(probe.getsockname()[1])
    conns = world.tcp_addresses("127.0.0.1", base_port)
    app = build_app(
        conns, None, [], None, tmp_path, settings=GcsSettings(stream_rate_hz=2.0, reconnect_period_s=0.2)
    )
    ready = asyncio.Event()
    async with app.run_test(size=SIZE) as pilot:
        physics = asyncio.create_task(world.run())
        servers = asyncio.create_task(world.serve_tcp("127.0.0.1", base_port, ready))
        try:
            await wait_until(pilot, all_connected(app), 20.0, "vehicles connected over TCP")
            assert [cell(app, i, "sysid") for i in range(2)] == ["1", "2"]
            first = app.states[1].vehicle
            for endpoint in list(world.endpoints[1]):
                endpoint.close()  # the vehicle drops the TCP client
            await wait_until(
                pilot,
                lambda: app.states[1].vehicle is not first and all_connected(app)(),
                20.0,
                "reconnected",
            )
        finally:
            servers.cancel()
            physics.cancel()
            await asyncio.gather(servers, physics, return_exceptions=True)


def test_build_app_validates_inputs(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="not both"):
        build_app(["tcp:127.0.0.1:5760"], 2, [], None, tmp_path)
    with pytest.raises(ValueError, match="no vehicles"):
        build_app([], None, [], None, tmp_path)
    with pytest.raises(ValueError, match="bogus"):
        build_app(["bogus:1"], None, [], None, tmp_path)
    with pytest.raises(ValueError, match="udpout"):
        build_app(["tcp:127.0.0.1:5760"], None, ["tcp:127.0.0.1:14550"], None, tmp_path)
    with pytest.raises(ValueError, match="endpoint"):
        build_app(["tcp:127.0.0.1:5760"], None, [], "nowhere", tmp_path)
    with pytest.raises(ValueError, match="--sim"):
        build_app([], 0, [], None, tmp_path)
    with pytest.raises(ValueError, match="unknown formation"):
        GcsSettings(formation="blob")
    with pytest.raises(ValueError, match="stale_after_s"):
        GcsSettings(amber_after_s=5.0, stale_after_s=2.0)
    app = build_app([], 3, ["udpout:127.0.0.1:14550"], "127.255.255.255:14650", tmp_path)
    assert app.world is not None and len(app.states) == 3
    assert math.isfinite(app.settings.spacing_m)


async def test_a_sysid_heard_as_master_and_follower_is_flagged_in_its_row_health_and_event_log(
    tmp_path: Path,
) -> None:
    """Row 2 of issue 16: a second vehicle left on MAV_SYSID 1 broadcasting as a follower is reported."""
    app, _world, _ = make_app(tmp_path, 2)

    def packet(role: wire.Role, seq: int) -> wire.StatePacket:
        return wire.StatePacket(sysid=1, role=role, seq=seq, time_boot_ms=seq, utc_us=seq, lat_e7=0, lon_e7=0,
                                alt_rel_m=0.0)  # fmt: skip

    async with app.run_test(size=SIZE) as pilot:
        await wait_until(pilot, all_connected(app), 10.0, "vehicles connected")
        app.station.on_packet(packet(wire.Role.MASTER, 1), 0.0)
        app.station.on_packet(packet(wire.Role.MASTER, 2), 0.1)
        assert app.station.sysid_collisions == set()
        app.station.on_packet(packet(wire.Role.FOLLOWER, 7), 0.2)
        app.station.on_packet(packet(wire.Role.FOLLOWER, 8), 0.3)
        await wait_until(
            pilot, lambda: "SYSID COLLISION" in cell(app, 0, "role"), 5.0, "collision in the row"
        )
        assert app.station.sysid_collisions == {1}
        assert sum("SYSID COLLISION" in e for e in app.station.events) == 1  # reported once
        assert any("SYSID COLLISION" in line and "1" in line for line in app.station.health_lines(0.5))
        assert "SYSID COLLISION" not in cell(app, 1, "role")
