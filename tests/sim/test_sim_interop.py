"""Clients nobody here wrote, against the simulator over real TCP on loopback: MAVProxy, MAVSDK, mavwp."""

from __future__ import annotations

import asyncio
import contextlib
import math
import os
import sys
import time
from collections.abc import AsyncIterator
from pathlib import Path

import pytest

from swarm_follow.sim import CopterMode, SimConfig, SimWorld
from tests.helpers import free_port

VENV_BIN = Path(sys.executable).parent


@contextlib.asynccontextmanager
async def serving(speedup: float = 1.0, n: int = 1) -> AsyncIterator[tuple[SimWorld, int]]:
    world = SimWorld(SimConfig(n_vehicles=n, speedup=speedup))
    port = free_port()
    ready = asyncio.Event()
    tasks = [
        asyncio.create_task(world.run()),
        asyncio.create_task(world.serve_tcp("127.0.0.1", port, ready=ready)),
    ]
    try:
        await asyncio.wait_for(ready.wait(), 5.0)
        yield world, port
    finally:
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)


async def until(cond: object, timeout_s: float, what: str) -> None:
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout_s
    while not cond():  # type: ignore[operator]
        if loop.time() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        await asyncio.sleep(0.05)


@pytest.mark.slow
@pytest.mark.timeout(90)
async def test_mavproxy_sees_heartbeat_switches_guided_arms_and_takes_off(tmp_path: Path) -> None:
    mavproxy = VENV_BIN / "mavproxy.py"
    if not mavproxy.exists():
        pytest.skip("mavproxy.py not installed in the venv")
    async with serving(speedup=4.0) as (world, port):
        proc = await asyncio.create_subprocess_exec(
            sys.executable,
            str(mavproxy),
            f"--master=tcp:127.0.0.1:{port}",
            "--state-basedir",
            str(tmp_path),
            "--logfile",
            str(tmp_path / "mav.tlog"),
            stdin=asyncio.subprocess.PIPE,
            stdout=asyncio.subprocess.PIPE,
            stderr=asyncio.subprocess.STDOUT,
            cwd=tmp_path,
            env={**os.environ, "TERM": "dumb", "PYTHONUNBUFFERED": "1"},
        )
        output: list[str] = []

        async def reader() -> None:
            assert proc.stdout is not None
            async for line in proc.stdout:
                output.append(line.decode(errors="replace"))

        read_task = asyncio.create_task(reader())
        assert proc.stdin is not None
        try:
            await until(
                lambda: any("online system 1" in s for s in output), 30.0, "MAVProxy to see the heartbeat"
            )
            proc.stdin.write(b"mode GUIDED\n")
            await until(lambda: world.truth(0).mode == CopterMode.GUIDED, 10.0, "GUIDED")
            proc.stdin.write(b"arm throttle\n")
            await until(lambda: world.truth(0).armed, 10.0, "armed")
            proc.stdin.write(b"takeoff 10\n")
            await until(lambda: world.truth(0).down_m < -9.5, 20.0, "take-off to 10 m")
            # its parameter download (FTP first, then PARAM_REQUEST_LIST after our FTP NAK) completes quickly
            await until(
                lambda: any("Received" in s and "parameters" in s for s in output), 10.0, "parameters"
            )
            assert any("ARMED" in s for s in output)
            assert any("GUIDED" in s for s in output)
        finally:
            with contextlib.suppress(Exception):
                proc.stdin.write(b"exit\n")
            with contextlib.suppress(ProcessLookupError):
                proc.terminate()
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(proc.wait(), 10.0)
            if proc.returncode is None:
                proc.kill()
                await proc.wait()
            read_task.cancel()
            await asyncio.gather(read_task, return_exceptions=True)


@pytest.mark.timeout(90)
async def test_mavsdk_reads_position_arms_takes_off_and_flies_velocity() -> None:
    mavsdk_asyncio = pytest.importorskip("mavsdk.asyncio")
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.offboard import OffboardAsync, VelocityNedYaw
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    async with serving(speedup=2.0) as (world, port):
        config = mavsdk_asyncio.Configuration.create_with_component_type(
            mavsdk_asyncio.ComponentType.GROUND_STATION
        )
        async with mavsdk_asyncio.Mavsdk(config) as mavsdk:
            await mavsdk.add_any_connection(f"tcpout://127.0.0.1:{port}")
            system = await mavsdk.first_autopilot(20.0)
            assert system is not None
            assert await system.autopilot_type() == mavsdk_asyncio.Autopilot.ARDUPILOT
            telemetry, action, offboard = TelemetryAsync(system), ActionAsync(system), OffboardAsync(system)
            await telemetry.set_rate_position(5.0)  # ArduPilot streams nothing until asked
            position = await anext(aiter(telemetry.subscribe_position()))
            assert position.latitude_deg == pytest.approx(39.4825, abs=1e-6)
            assert position.relative_altitude_m == pytest.approx(0.0, abs=0.1)
            await action.set_takeoff_altitude(5.0)
            await action.arm()
            assert world.truth(0).armed
            await action.takeoff()
            await until(lambda: world.truth(0).down_m < -4.7, 20.0, "take-off to 5 m")
            async for position in telemetry.subscribe_position():
                if position.relative_altitude_m > 4.7:  # the client sees the climb too
                    break
            north0 = world.truth(0).north_m
            await offboard.set_velocity_ned(VelocityNedYaw(3.0, 0.0, 0.0, 0.0))
            await offboard.start()  # MAVSDK's offboard is GUIDED + SET_POSITION_TARGET_LOCAL_NED on ArduPilot
            await until(lambda: world.truth(0).north_m > north0 + 10.0, 20.0, "10 m north at 3 m/s")
            t = world.truth(0)
            assert t.vel_n_m_s == pytest.approx(3.0, abs=0.2) and abs(t.vel_e_m_s) < 0.2
            await offboard.stop()


WAYPOINTS = """QGC WPL 110
0\t1\t0\t16\t0\t0\t0\t0\t{lat0:.7f}\t{lon0:.7f}\t10.000000\t1
1\t0\t3\t22\t0\t0\t0\t0\t0.0000000\t0.0000000\t10.000000\t1
2\t0\t3\t16\t0\t0\t0\t0\t{lat1:.7f}\t{lon1:.7f}\t10.000000\t1
3\t0\t3\t16\t0\t0\t0\t0\t{lat2:.7f}\t{lon2:.7f}\t15.000000\t1
4\t0\t3\t21\t0\t0\t0\t0\t0.0000000\t0.0000000\t0.000000\t1
"""


def _mavwp_upload_and_fly(port: int, path: Path, timeout_s: float) -> list[int]:
    """Blocking pymavlink client: load with mavwp, upload, arm and fly in AUTO; returns reached items."""
    from pymavlink import mavutil, mavwp

    conn = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=255)
    try:
        conn.wait_heartbeat(timeout=10)
        loader = mavwp.MAVWPLoader(conn.target_system, conn.target_component)
        assert loader.load(str(path)) == 5
        conn.waypoint_clear_all_send()
        ack = conn.recv_match(type="MISSION_ACK", blocking=True, timeout=5)
        assert ack is not None and ack.type == mavutil.mavlink.MAV_MISSION_ACCEPTED
        conn.waypoint_count_send(loader.count())
        while True:
            msg = conn.recv_match(
                type=["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"], blocking=True, timeout=5
            )
            assert msg is not None, "the vehicle stopped asking for items"
            if msg.get_type() == "MISSION_ACK":
                assert msg.type == mavutil.mavlink.MAV_MISSION_ACCEPTED
                break
            conn.mav.send(loader.wp(msg.seq))
        conn.set_mode("GUIDED")
        conn.arducopter_arm()
        conn.motors_armed_wait()
        conn.set_mode("AUTO")
        reached: list[int] = []
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            msg = conn.recv_match(type=["MISSION_ITEM_REACHED", "HEARTBEAT"], blocking=True, timeout=1)
            if msg is None:
                continue
            if msg.get_type() == "MISSION_ITEM_REACHED" and msg.seq not in reached:
                reached.append(msg.seq)
            if (
                msg.get_type() == "HEARTBEAT"
                and reached
                and not msg.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED
            ):
                break  # landed and disarmed
        return reached
    finally:
        conn.close()


@pytest.mark.timeout(90)
async def test_mavwp_uploads_a_qgc_wpl_file_and_the_vehicle_flies_it_in_auto(tmp_path: Path) -> None:
    async with serving(speedup=8.0) as (world, port):
        frame = world.vehicles[0].frame
        lat0, lon0 = frame.ref_lat_deg, frame.ref_lon_deg
        lat1, lon1, _ = frame.to_geodetic(40.0, 0.0, 0.0)
        lat2, lon2, _ = frame.to_geodetic(40.0, 30.0, 0.0)
        path = tmp_path / "square.waypoints"
        path.write_text(WAYPOINTS.format(lat0=lat0, lon0=lon0, lat1=lat1, lon1=lon1, lat2=lat2, lon2=lon2))
        reached = await asyncio.to_thread(_mavwp_upload_and_fly, port, path, 40.0)
        assert reached == [1, 2, 3, 4]
        t = world.truth(0)
        assert t.landed and not t.armed
        assert math.hypot(t.north_m - 40.0, t.east_m - 30.0) < 3.0  # landed at the last waypoint
        assert len(world.vehicles[0].mission) == 5
