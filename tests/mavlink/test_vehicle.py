"""The Vehicle API against the embedded simulator (no mocks of the vehicle).

Most tests run on the virtual-time loop over in-memory pipes (fast, deterministic); one flies over real
TCP on loopback, and an optional one against ArduPilot SITL when its binary is installed.
"""

from __future__ import annotations

import asyncio
import itertools
import math
import shutil
from collections.abc import Awaitable, Callable
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from swarm_follow.core.geo import thrust_vector_heading_rad, thrust_vector_heading_rate_rad_s
from swarm_follow.mavlink.connection import ByteStream
from swarm_follow.mavlink.vehicle import (
    ATTITUDE_MAX_AGE_S,
    CommandRefused,
    CommandTimeout,
    MissionItem,
    NotReady,
    ParamError,
    Vehicle,
    VehicleError,
    horizontal_distance_m,
)
from swarm_follow.sim.world import SimConfig, SimWorld
from swarm_follow.vtime import run_virtual
from tests.helpers import free_port

Body = Callable[[Vehicle, SimWorld], Awaitable[None]]


class DropOutgoing:
    """A transport fault: drops the first ``count`` outgoing MAVLink 2 frames with message id ``msg_id``.

    MavlinkLink writes exactly one frame per ``write`` (pymavlink's ``MAVLink.send``), so the id is read from
    the frame header (bytes 7..9, little endian). Everything else passes through unchanged.
    """

    def __init__(self, inner: ByteStream, msg_id: int, count: int) -> None:
        self.inner = inner
        self.msg_id = msg_id
        self.remaining = count
        self.dropped = 0

    def write(self, data: bytes) -> None:
        is_frame = len(data) >= 10 and data[0] == 0xFD
        if self.remaining > 0 and is_frame and int.from_bytes(data[7:10], "little") == self.msg_id:
            self.remaining -= 1
            self.dropped += 1
            return
        self.inner.write(data)

    async def read(self) -> bytes:
        return await self.inner.read()

    def close(self) -> None:
        self.inner.close()

    @property
    def closed(self) -> bool:
        return self.inner.closed


def fly(
    body: Body,
    *,
    ready_delay_s: float = 0.0,
    wrap: Callable[[ByteStream], ByteStream] | None = None,
    **cfg: Any,
) -> None:
    """Run ``body(vehicle, world)`` against a one-copter SimWorld on the virtual-time loop."""

    async def main() -> None:
        world = SimWorld(SimConfig(n_vehicles=1, ready_delay_s=ready_delay_s, **cfg))
        sim = asyncio.create_task(world.run())
        try:
            stream = world.connect(0)
            async with Vehicle.connect(wrap(stream) if wrap else stream) as vehicle:
                await body(vehicle, world)
        finally:
            sim.cancel()
            await asyncio.gather(sim, return_exceptions=True)

    run_virtual(main())


async def airborne(vehicle: Vehicle, alt_m: float = 10.0) -> None:
    await vehicle.wait_ready(timeout_s=30.0)
    await vehicle.set_mode("GUIDED")
    await vehicle.arm()
    await vehicle.takeoff(alt_m)
    await vehicle.wait_altitude(alt_m, tolerance_m=0.5, timeout_s=30.0)


def test_wait_ready_fails_before_the_ready_delay_and_succeeds_after() -> None:
    async def body(vehicle: Vehicle, world: SimWorld) -> None:
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        with pytest.raises(NotReady) as info:
            await vehicle.wait_ready(timeout_s=3.0)
        assert loop.time() - t0 == pytest.approx(3.0, abs=0.3)
        assert "vehicle not ready after 3 s" in str(info.value)
        assert any("GPS 3D fix" in m for m in info.value.missing)
        assert any("EKF flags missing" in m for m in info.value.missing)
        assert not vehicle.ekf_ok
        await vehicle.wait_ready(timeout_s=20.0)
        assert loop.time() >= 8.0  # the sim's ready delay
        assert vehicle.ekf_ok and vehicle.gps_fix_type >= 3 and vehicle.home is not None
        assert vehicle.readiness().missing() == []
        home = vehicle.home
        assert home is not None
        assert (home.lat_deg, home.lon_deg) == (
            pytest.approx(39.4825, abs=1e-5),
            pytest.approx(-0.3465, abs=1e-5),
        )

    fly(body, ready_delay_s=8.0)


def test_refused_arm_and_mode_give_clear_errors() -> None:
    async def body(vehicle: Vehicle, world: SimWorld) -> None:
        with pytest.raises(CommandRefused) as info:
            await vehicle.arm()
        assert str(info.value) == (
            "MAV_CMD_COMPONENT_ARM_DISARM refused: MAV_RESULT_FAILED (PreArm: Need Position Estimate)"
        )
        assert (info.value.command_name, info.value.result_name) == (
            "MAV_CMD_COMPONENT_ARM_DISARM",
            "MAV_RESULT_FAILED",
        )
        assert isinstance(info.value, VehicleError)
        with pytest.raises(
            CommandRefused, match=r"MAV_CMD_DO_SET_MODE\(GUIDED\) refused: .*requires position"
        ):
            await vehicle.set_mode("GUIDED")
        assert not world.truth(0).armed
        await vehicle.wait_ready(timeout_s=20.0)
        await vehicle.set_mode("LAND")
        with pytest.raises(CommandRefused, match=r"refused: MAV_RESULT_FAILED \(Arm: Mode not armable\)"):
            await vehicle.arm()
        with pytest.raises(ValueError, match="unknown Copter mode 'hover'"):
            await vehicle.set_mode("hover")
        await vehicle.set_mode("guided")  # names are case-insensitive
        await vehicle.arm()
        assert vehicle.armed and world.truth(0).armed and vehicle.mode_name == "GUIDED"
        await vehicle.disarm()
        assert not world.truth(0).armed

    fly(body, ready_delay_s=5.0)


def test_long_statustexts_come_whole_from_their_chunks() -> None:
    """ArduPilot sends a text over 50 bytes as chunks sharing an id (``GCS::send_textv``): the vehicle joins
    them, whether the last chunk is short or empty (the text fills its chunks); a text whose last chunk was
    lost is kept as far as it came, marked, when the next text starts."""
    texts = ["PreArm: short", "x" * 49 + "yz" + "w" * 15, "a" * 100, "b" * 255]

    async def body(vehicle: Vehicle, world: SimWorld) -> None:
        start = len(vehicle._statustexts)
        for text in texts:
            world.vehicles[0]._text(mavlink.MAV_SEVERITY_WARNING, text)
        await asyncio.sleep(0.5)
        assert [t[2] for t in vehicle._statustexts[start:]] == texts
        assert vehicle.last_statustext == "b" * 255
        # a lost last chunk: id 7's second chunk never comes; the next text (whole or chunked) flushes it
        vehicle._on_statustext(mavlink.MAVLink_statustext_message(4, b"c" * 50, 7, 0))
        vehicle._on_statustext(mavlink.MAVLink_statustext_message(6, b"next", 0, 0))
        assert [t[1:] for t in vehicle._statustexts[-2:]] == [(4, "c" * 50 + "…"), (6, "next")]

    fly(body)


def test_commands_are_retried_over_a_lossy_transport() -> None:
    dropper: list[DropOutgoing] = []

    def wrap(stream: ByteStream) -> ByteStream:
        dropper.append(DropOutgoing(stream, mavlink.MAVLINK_MSG_ID_COMMAND_LONG, count=0))
        return dropper[0]

    async def body(vehicle: Vehicle, world: SimWorld) -> None:
        drop = dropper[0]
        await vehicle.wait_ready(timeout_s=10.0)
        loop = asyncio.get_running_loop()
        drop.remaining = 2
        t0 = loop.time()
        await vehicle.set_mode("GUIDED")
        assert drop.dropped == 2
        # two 1 s ACK timeouts, then success, then up to 1 s until a HEARTBEAT confirms the mode
        assert 2.0 <= loop.time() - t0 <= 3.05
        assert world.truth(0).mode == 4
        drop.remaining = 100
        with pytest.raises(
            CommandTimeout, match="MAV_CMD_COMPONENT_ARM_DISARM: no COMMAND_ACK after 4 attempts"
        ):
            await vehicle.arm()
        assert drop.dropped == 6
        assert not world.truth(0).armed
        drop.remaining = 0
        await vehicle.arm()
        assert world.truth(0).armed

    fly(body, wrap=wrap)


def test_takeoff_and_velocity_command_move_the_truth() -> None:
    async def body(vehicle: Vehicle, world: SimWorld) -> None:
        await airborne(vehicle, 10.0)
        t = world.truth(0)
        assert -t.down_m == pytest.approx(10.0, abs=0.6)
        start = world.truth(0)
        for _ in range(60):  # 4 m/s north for 6 s at 10 Hz, heading east
            vehicle.send_velocity_ned(4.0, 0.0, 0.0, yaw_rad=math.pi / 2)
            await asyncio.sleep(0.1)
        end = world.truth(0)
        # ArduPilot SITL measured 20.0 m for this (V4.7.0-dev); the copter accelerates, so a bit less
        # than 24 m.
        assert 16.0 <= end.north_m - start.north_m <= 24.0
        assert abs(end.east_m - start.east_m) < 0.5
        assert abs(end.down_m - start.down_m) < 0.5
        assert math.cos(end.yaw_rad - math.pi / 2) > math.cos(math.radians(5))  # yaw honoured (0x09C7)
        pos = vehicle.position
        assert pos is not None and pos.vel_n_m_s == pytest.approx(4.0, abs=0.5)
        assert pos.heading_rad == pytest.approx(math.pi / 2, abs=0.1)
        sent = vehicle.link.packets_sent
        with pytest.raises(ValueError, match="non-finite value"):
            vehicle.send_velocity_ned(math.nan, 0.0, 0.0, 0.0)
        with pytest.raises(ValueError, match="yaw_rad=inf"):
            vehicle.send_velocity_ned(1.0, 0.0, 0.0, math.inf)
        assert vehicle.link.packets_sent == sent  # nothing went out

    fly(body)


def test_goto_with_yaw_hold_land_and_disarm() -> None:
    async def body(vehicle: Vehicle, world: SimWorld) -> None:
        await airborne(vehicle, 8.0)
        here = vehicle.position
        assert here is not None
        target_lat = here.lat_deg + 30.0 / 111_000.0  # about 30 m north
        reached = await vehicle.goto(target_lat, here.lon_deg, 12.0, yaw_rad=math.pi, timeout_s=60.0)
        assert horizontal_distance_m(reached.lat_deg, reached.lon_deg, target_lat, here.lon_deg) < 1.0
        await asyncio.sleep(3.0)
        t = world.truth(0)
        assert horizontal_distance_m(t.lat_deg, t.lon_deg, target_lat, here.lon_deg) < 1.0
        assert -t.down_m == pytest.approx(12.0, abs=0.5)
        assert math.cos(t.yaw_rad - math.pi) > math.cos(math.radians(5))  # position + yaw mask keeps yaw
        vehicle.hold()
        before = world.truth(0)
        await asyncio.sleep(5.0)
        after = world.truth(0)
        assert math.hypot(after.north_m - before.north_m, after.east_m - before.east_m) < 0.5
        await vehicle.land()
        assert vehicle.mode_name == "LAND"
        await vehicle.link.wait_for("HEARTBEAT", lambda hb: not hb.base_mode & 128, timeout_s=60.0)
        assert not vehicle.armed and world.truth(0).landed

    fly(body)


def test_mission_upload_reaches_the_vehicle() -> None:
    async def body(vehicle: Vehicle, world: SimWorld) -> None:
        items = [
            MissionItem.waypoint(39.4825, -0.3465, 0.0),
            MissionItem.takeoff(15.0),
            MissionItem.waypoint(39.4830, -0.3460, 20.0, hold_s=1.0),
            MissionItem.waypoint(39.4835, -0.3465, 25.0),
            MissionItem(command=mavlink.MAV_CMD_NAV_LAND),
        ]
        await vehicle.upload_mission(items)
        mission = world.vehicles[0].mission
        assert [m.command for m in mission[1:]] == [22, 16, 16, 21]
        wp = mission[2]
        assert (wp.x, wp.y, wp.z, wp.param1) == (394830000, -3460000, 20.0, 1.0)
        await vehicle.upload_mission(items[:2])  # replaces it
        assert len(world.vehicles[0].mission) == 2

    fly(body)


def test_params_telemetry_and_link_health() -> None:
    async def body(vehicle: Vehicle, world: SimWorld) -> None:
        assert await vehicle.get_param("GUID_TIMEOUT") == 3.0
        assert await vehicle.set_param("GUID_TIMEOUT", 2.0) == 2.0
        assert world.vehicles[0].params["GUID_TIMEOUT"] == 2.0
        with pytest.raises(ParamError, match="NO_SUCH_PARAM"):
            await vehicle.get_param("NO_SUCH_PARAM")
        samples = []
        async for pos in vehicle.positions():
            samples.append(pos)
            if len(samples) == 11:
                break
        gaps_ms = [b.time_boot_ms - a.time_boot_ms for a, b in itertools.pairwise(samples)]
        assert all(90 <= g <= 110 for g in gaps_ms)  # request_streams asked for 10 Hz
        assert vehicle.heartbeat_age_s <= 1.05
        assert vehicle.battery_pct is not None and 0 < vehicle.battery_pct <= 100
        assert vehicle.system_id == 1
        assert vehicle.link.bad_packets == 0

    fly(body)


async def test_real_tcp_loopback_take_off() -> None:
    world = SimWorld(SimConfig(n_vehicles=1, ready_delay_s=1.0, speedup=4.0))
    port = free_port()
    ready = asyncio.Event()
    sim = asyncio.create_task(world.run())
    server = asyncio.create_task(world.serve_tcp("127.0.0.1", port, ready=ready))
    try:
        await asyncio.wait_for(ready.wait(), 5.0)
        async with Vehicle.connect(f"tcp:127.0.0.1:{port}", connect_timeout_s=5.0) as vehicle:
            assert vehicle.system_id == 1
            with pytest.raises(CommandRefused, match="PreArm"):
                await vehicle.arm()
            await vehicle.wait_ready(timeout_s=10.0)
            await vehicle.set_mode("GUIDED")
            await vehicle.arm()
            await vehicle.takeoff(3.0)
            pos = await vehicle.wait_altitude(3.0, tolerance_m=0.5, timeout_s=15.0)
            assert pos.alt_rel_m == pytest.approx(3.0, abs=0.5)
            assert -world.truth(0).down_m == pytest.approx(3.0, abs=0.7)
            await vehicle.land()
    finally:
        server.cancel()
        sim.cancel()
        await asyncio.gather(server, sim, return_exceptions=True)


@pytest.mark.sitl
@pytest.mark.skipif(
    shutil.which("arducopter") is None, reason="ArduPilot SITL binary `arducopter` not on PATH"
)
async def test_sitl_heartbeat_and_params(tmp_path: Any) -> None:
    port = free_port()
    proc = await asyncio.create_subprocess_exec(
        "arducopter", "--model", "+", "--home", "39.4825,-0.3465,10,0", "--base-port", str(port),
        "--speedup", "5", "-w",
        cwd=tmp_path, stdout=asyncio.subprocess.DEVNULL, stderr=asyncio.subprocess.DEVNULL,
    )  # fmt: skip
    try:
        async with Vehicle.connect(f"tcp:127.0.0.1:{port}", connect_timeout_s=20.0) as vehicle:
            assert vehicle.system_id == 1
            assert vehicle.mode_name is not None
            assert await vehicle.get_param("GUID_TIMEOUT") == pytest.approx(3.0)
    finally:
        proc.terminate()
        await proc.wait()


async def test_position_is_none_while_the_vehicle_reports_lat_lon_zero() -> None:
    """ArduPilot (SITL for its first seconds) sends GLOBAL_POSITION_INT with lat = lon = 0 before it has a
    position: that is no position, not a fix at 0°N 0°E (the run logs used to plot a 4,000 km track)."""
    from swarm_follow.mavlink.connection import memory_pipe

    ours, theirs = memory_pipe()
    autopilot = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)

    def send(msg: Any) -> None:
        theirs.write(msg.pack(autopilot))

    def global_position(lat_e7: int, lon_e7: int, boot_ms: int) -> Any:
        return mavlink.MAVLink_global_position_int_message(boot_ms, lat_e7, lon_e7, 12000, 0, 0, 0, 0, 9000)

    heartbeat = mavlink.MAVLink_heartbeat_message(2, 3, 0, 0, 3, 3)
    send(heartbeat)
    async with Vehicle.connect(ours, stream_rate_hz=None) as vehicle:
        received = vehicle.positions()
        next_position = asyncio.ensure_future(anext(received))
        await asyncio.sleep(0.05)  # subscribed
        send(global_position(0, 0, 1000))
        await asyncio.sleep(0.05)
        assert vehicle.position is None and not next_position.done()
        send(global_position(394825000, -3465000, 1100))
        first = await asyncio.wait_for(next_position, 1.0)
        assert first.time_boot_ms == 1100  # the lat = lon = 0 sample was skipped
        assert vehicle.position is not None
        assert vehicle.position.lat_deg == pytest.approx(39.4825)
        assert vehicle.position is vehicle.position  # read once per message
        send(global_position(394825000, -3465000, 1150))
        await asyncio.sleep(0.05)
        assert vehicle.position.time_boot_ms == 1150  # a new message, a new position
        send(global_position(0, 0, 1200))
        await asyncio.sleep(0.05)
        assert vehicle.position is None
        send(global_position(394826000, -3465000, 1250))
        await asyncio.sleep(0.05)
        assert vehicle.position.time_boot_ms == 1250 and vehicle.position.lat_deg == pytest.approx(39.4826)
        await received.aclose()


async def test_home_follows_the_latest_home_position() -> None:
    """Home is read once per HOME_POSITION, and a new one (a home reset in flight) replaces it."""
    from swarm_follow.mavlink.connection import memory_pipe

    ours, theirs = memory_pipe()
    autopilot = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)

    def send(msg: Any) -> None:
        theirs.write(msg.pack(autopilot))

    def home_position(lat_e7: int) -> Any:
        return mavlink.MAVLink_home_position_message(lat_e7, -3465000, 10000, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0)

    send(mavlink.MAVLink_heartbeat_message(2, 3, 0, 0, 3, 3))
    async with Vehicle.connect(ours, stream_rate_hz=None) as vehicle:
        assert vehicle.home is None
        send(home_position(394825000))
        await asyncio.sleep(0.05)
        first = vehicle.home
        assert first is not None and first.lat_deg == pytest.approx(39.4825) and vehicle.home is first
        send(home_position(394835000))
        await asyncio.sleep(0.05)
        assert vehicle.home is not None and vehicle.home.lat_deg == pytest.approx(39.4835)


def test_heading_rate_is_the_held_headings_not_yawspeed_at_a_tilted_corner() -> None:
    """At a zigzag corner (rolled ~10°, pitch swinging by 30°, constant yaw command) ATTITUDE.yawspeed is
    the body rate r, and the Euler yaw swings by φθ/2; the heading rate the vehicle reports must be the
    derivative of the heading the autopilot holds (:func:`thrust_vector_heading_rad`), which stays still."""

    async def body(vehicle: Vehicle, world: SimWorld) -> None:
        await airborne(vehicle, 10.0)
        await vehicle.link.command_long(
            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE, 20_000
        )
        samples: list[tuple[float, float, float, float]] = []
        euler_yaw: list[float] = []

        def on_attitude(msg: Any) -> None:
            held = thrust_vector_heading_rad(msg.roll, msg.pitch, msg.yaw)
            samples.append((msg.time_boot_ms / 1000.0, held, msg.yawspeed, vehicle.heading_rate_rad_s))
            euler_yaw.append(msg.yaw)

        vehicle.link.on("ATTITUDE", on_attitude)
        speed = 6.0 / math.sqrt(2.0)
        for k in range(200):  # 15 s on track 45°, a 1 s blend to 135°, 4 s more; yaw 0 throughout
            blend = min(max(k * 0.1 - 15.0, 0.0), 1.0)
            vehicle.send_velocity_ned(speed * (1.0 - 2.0 * blend), speed, 0.0, yaw_rad=0.0)
            await asyncio.sleep(0.1)
        corner = [s for s in samples if s[0] >= samples[-1][0] - 6.0]
        euler_err, yawspeed_err = [], []
        for (t0, y0, _, _), (_t1, _y1, r1, rate1), (t2, y2, _, _) in zip(
            corner, corner[1:], corner[2:], strict=False
        ):
            derivative = math.remainder(y2 - y0, 2 * math.pi) / (t2 - t0)
            euler_err.append(abs(rate1 - derivative))
            yawspeed_err.append(abs(r1 - derivative))
        assert len(euler_err) > 200
        assert max(euler_yaw) - min(euler_yaw) > math.radians(1.5)  # the nose swung
        assert max(yawspeed_err) > 0.05  # the body rate r is off by ~0.06 rad/s
        assert math.sqrt(sum(e * e for e in euler_err) / len(euler_err)) < 0.002
        assert max(euler_err) < 0.005

    fly(body)


def test_heading_rate_without_attitude_is_the_filtered_heading_derivative() -> None:
    """No ATTITUDE (or a stale one): the rate of GLOBAL_POSITION_INT's heading, across north (0/360°)."""
    from swarm_follow.mavlink.connection import memory_pipe

    async def main() -> None:
        ours, theirs = memory_pipe()
        autopilot = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)

        def send(msg: Any) -> None:
            theirs.write(msg.pack(autopilot))

        send(mavlink.MAVLink_heartbeat_message(2, 3, 0, 0, 3, 3))
        async with Vehicle.connect(ours, stream_rate_hz=None) as vehicle:
            assert vehicle.heading_rate_rad_s == 0.0  # nothing known yet
            hdg_cdeg = 35000
            for k in range(30):  # +10°/s for 3 s at 10 Hz, from 350° through north to 19°
                send(
                    mavlink.MAVLink_global_position_int_message(
                        1000 + 100 * k, 394825000, -3465000, 12000, 2000, 0, 0, 0, hdg_cdeg % 36000
                    )
                )
                hdg_cdeg += 100
                await asyncio.sleep(0.1)
            assert vehicle.heading_rate_rad_s == pytest.approx(math.radians(10.0), rel=0.01)
            # a (rolled, pitching) ATTITUDE takes over, and is dropped again once stale
            send(mavlink.MAVLink_attitude_message(4000, 0.2, 0.1, 0.5, 0.0, 0.4, -0.05))
            await asyncio.sleep(0.05)
            expected = thrust_vector_heading_rate_rad_s(0.2, 0.1, 0.5, 0.0, 0.4, -0.05)
            assert vehicle.heading_rate_rad_s == pytest.approx(expected)
            assert abs(expected - -0.05) > 0.01  # not yawspeed
            await asyncio.sleep(ATTITUDE_MAX_AGE_S + 0.1)
            assert vehicle.heading_rate_rad_s == pytest.approx(math.radians(10.0), rel=0.01)

    run_virtual(main())
