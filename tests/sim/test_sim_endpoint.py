"""Every MAVLink handler of the simulator, in virtual time over in-memory pipes, as a ground station sees it."""

from __future__ import annotations

import asyncio
import itertools
import math
import os
from collections.abc import Awaitable, Callable
from typing import Any

import pytest
from simgcs import M, SimGcs

from swarm_follow.sim import CopterMode, SimConfig, SimCopter, SimWorld
from swarm_follow.sim.mission_items import MissionItem
from swarm_follow.vtime import run_virtual

Scenario = Callable[[SimWorld, SimGcs], Awaitable[None]]


def fly(scenario: Scenario, **config: object) -> SimWorld:
    """Run ``scenario(world, gcs)`` against a running world on the virtual clock."""
    world = SimWorld(SimConfig(**config))  # type: ignore[arg-type]

    async def main() -> None:
        runner = asyncio.create_task(world.run())
        gcs = SimGcs(world.connect(0))
        try:
            await gcs.wait_for("HEARTBEAT", timeout_s=2.0)
            await scenario(world, gcs)
        finally:
            await gcs.close()
            runner.cancel()
            await asyncio.gather(runner, return_exceptions=True)

    run_virtual(main())
    return world


def test_heartbeat_identifies_an_arducopter_quad() -> None:
    async def scenario(world: SimWorld, gcs: SimGcs) -> None:
        await asyncio.sleep(5.0)
        hbs = gcs.of_type("HEARTBEAT")
        assert 5 <= len(hbs) <= 7  # 1 Hz
        hb = hbs[-1]
        assert (hb.type, hb.autopilot) == (M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA)
        assert (
            hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            and not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
        )
        assert hb.custom_mode == CopterMode.STABILIZE and hb.system_status == M.MAV_STATE_STANDBY
        assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
        assert await gcs.set_mode(CopterMode.GUIDED) == M.MAV_RESULT_ACCEPTED
        assert await gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
        hb = await gcs.wait_for("HEARTBEAT", since=gcs.mark())
        assert hb.custom_mode == CopterMode.GUIDED and hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
        assert hb.system_status == M.MAV_STATE_ACTIVE

    fly(scenario)


def test_streams_silent_until_requested_then_at_the_requested_rates() -> None:
    async def scenario(world: SimWorld, gcs: SimGcs) -> None:
        await asyncio.sleep(10.0)
        assert {m.get_type() for m in gcs.received} <= {"HEARTBEAT", "STATUSTEXT", "HOME_POSITION"}
        start = gcs.mark()
        gcs.request_streams(4)
        await asyncio.sleep(5.0)
        got = gcs.received[start:]
        names = {m.get_type() for m in got}
        for name in (
            "SYS_STATUS",
            "GPS_RAW_INT",
            "GLOBAL_POSITION_INT",
            "LOCAL_POSITION_NED",
            "ATTITUDE",
            "VFR_HUD",
            "EKF_STATUS_REPORT",
            "BATTERY_STATUS",
            "MISSION_CURRENT",
            "SYSTEM_TIME",
        ):
            assert name in names
        n_pos = sum(1 for m in got if m.get_type() == "GLOBAL_POSITION_INT")
        assert 19 <= n_pos <= 21  # 4 Hz for 5 s
        stamps = [m.time_boot_ms for m in got if m.get_type() == "GLOBAL_POSITION_INT"]
        gaps_ms = [b - a for a, b in itertools.pairwise(stamps)]
        # on schedule in simulated time, within one 20 ms physics step (250 ms is not a multiple of 20 ms)
        assert all(230 <= g <= 270 for g in gaps_ms) and (stamps[-1] - stamps[0]) / len(
            gaps_ms
        ) == pytest.approx(250, abs=2)
        # time_boot_ms follows simulated time
        last = [m for m in got if m.get_type() == "GLOBAL_POSITION_INT"][-1]
        assert abs(last.time_boot_ms / 1000.0 - world.time_s) < 0.3
        # per-message interval overrides and stops
        start = gcs.mark()
        ack = await gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 50_000)
        assert ack == M.MAV_RESULT_ACCEPTED
        gcs.send(M.MAVLink_request_data_stream_message(1, 1, M.MAV_DATA_STREAM_POSITION, 0, 0))
        await asyncio.sleep(2.0)
        got = gcs.received[start:]
        assert 38 <= sum(1 for m in got if m.get_type() == "ATTITUDE") <= 42  # 20 Hz
        late = [m for m in got if m.get_type() == "GLOBAL_POSITION_INT" and m._rx_time > world.time_s - 1.5]
        assert not late  # POSITION group stopped
        assert await gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, -1) == 0
        assert await gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 99999, 1000) == M.MAV_RESULT_FAILED

    fly(scenario)


def test_request_message_sends_once_after_the_ack() -> None:
    async def scenario(world: SimWorld, gcs: SimGcs) -> None:
        for msg_id, name in [
            (M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, "AUTOPILOT_VERSION"),
            (M.MAVLINK_MSG_ID_HOME_POSITION, "HOME_POSITION"),
            (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, "GLOBAL_POSITION_INT"),
        ]:
            start = gcs.mark()
            assert await gcs.command(M.MAV_CMD_REQUEST_MESSAGE, msg_id) == M.MAV_RESULT_ACCEPTED
            msg = await gcs.wait_for(name, since=start)
            await asyncio.sleep(3.0)
            assert sum(1 for m in gcs.received[start:] if m.get_type() == name) == 1
        av = gcs.of_type("AUTOPILOT_VERSION")[-1]
        assert av.capabilities & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        assert av.capabilities & M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
        assert await gcs.command(M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1) == M.MAV_RESULT_ACCEPTED
        home = gcs.of_type("HOME_POSITION")[-1]
        assert (home.latitude, home.longitude) == (394825000, -3465000)
        del msg

    fly(scenario)


def test_prearm_refusal_before_ready_then_arm_and_takeoff() -> None:
    async def scenario(world: SimWorld, gcs: SimGcs) -> None:
        gcs.request_streams(2)
        start = gcs.mark()
        assert await gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_FAILED
        text = await gcs.wait_for("STATUSTEXT", lambda m: m.text.startswith("PreArm:"), since=start)
        assert "Position" in text.text
        assert await gcs.set_mode(CopterMode.GUIDED) == M.MAV_RESULT_FAILED
        ekf = await gcs.wait_for("EKF_STATUS_REPORT")
        assert not ekf.flags & M.EKF_POS_HORIZ_ABS
        gps = await gcs.wait_for("GPS_RAW_INT")
        assert gps.fix_type < 3
        await asyncio.sleep(8.0)
        ekf = await gcs.wait_for("EKF_STATUS_REPORT", since=gcs.mark())
        assert ekf.flags & M.EKF_POS_HORIZ_ABS and ekf.flags & M.EKF_PRED_POS_HORIZ_REL
        sys_status = await gcs.wait_for("SYS_STATUS", since=gcs.mark())
        assert sys_status.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK
        assert await gcs.set_mode(CopterMode.GUIDED) == M.MAV_RESULT_ACCEPTED
        # takeoff refused while disarmed
        assert await gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10) == M.MAV_RESULT_FAILED
        assert await gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
        assert await gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10) == M.MAV_RESULT_ACCEPTED
        await asyncio.sleep(10.0)
        pos = await gcs.wait_for("GLOBAL_POSITION_INT", since=gcs.mark())
        assert pos.relative_alt == pytest.approx(10_000, abs=150)
        # disarm refused in flight, forced disarm accepted
        assert await gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0) == M.MAV_RESULT_FAILED
        assert await gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196) == M.MAV_RESULT_ACCEPTED

    fly(scenario, ready_delay_s=8.0)


def test_ftp_is_refused_so_clients_fall_back() -> None:
    async def scenario(world: SimWorld, gcs: SimGcs) -> None:
        import struct

        start = gcs.mark()
        request = struct.pack("<HBBBBBBI", 7, 0, 4, 0, 0, 0, 0, 0) + b"@PARAM/param.pck"
        gcs.send(M.MAVLink_file_transfer_protocol_message(0, 1, 1, list(request.ljust(251, b"\0"))))
        reply = await gcs.wait_for("FILE_TRANSFER_PROTOCOL", since=start)
        seq, _session, opcode, size, req_opcode = struct.unpack_from("<HBBBB", bytes(reply.payload))
        assert (seq, opcode, size, req_opcode, reply.payload[12]) == (8, 129, 1, 4, 10)  # NAK FileNotFound
        assert reply.target_system == 255

    fly(scenario)


def test_force_arm_skips_prearm_checks() -> None:
    async def scenario(world: SimWorld, gcs: SimGcs) -> None:
        assert await gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, 21196) == M.MAV_RESULT_ACCEPTED
        assert world.truth(0).armed

    fly(scenario, ready_delay_s=30.0)


def test_mode_commands_land_rtl_and_set_mode_message() -> None:
    async def scenario(world: SimWorld, gcs: SimGcs) -> None:
        assert await gcs.command(M.MAV_CMD_DO_SET_MODE, 0, CopterMode.GUIDED) == M.MAV_RESULT_DENIED
        assert await gcs.set_mode(42) == M.MAV_RESULT_FAILED
        start = gcs.mark()
        gcs.send(M.MAVLink_set_mode_message(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, CopterMode.GUIDED))
        ack = await gcs.wait_for("COMMAND_ACK", since=start)
        assert ack.command == M.MAV_CMD_DO_SET_MODE and ack.result == M.MAV_RESULT_ACCEPTED
        await gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        await gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5)
        await asyncio.sleep(8.0)
        assert await gcs.command(M.MAV_CMD_DO_CHANGE_SPEED, 1, 3.0, -1) == M.MAV_RESULT_ACCEPTED
        assert world.vehicles[0].speed_override_m_s == 3.0
        assert await gcs.command(M.MAV_CMD_DO_CHANGE_SPEED, 1, math.nan) == M.MAV_RESULT_FAILED
        assert await gcs.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH) == M.MAV_RESULT_ACCEPTED
        assert world.truth(0).mode == CopterMode.RTL
        assert await gcs.command(M.MAV_CMD_NAV_LAND) == M.MAV_RESULT_ACCEPTED
        await asyncio.sleep(20.0)
        t = world.truth(0)
        assert t.mode == CopterMode.LAND and t.landed and not t.armed
        assert any(m.text == "Land complete" for m in gcs.of_type("STATUSTEXT"))

    fly(scenario)


def test_fltmode_gcsblock_refuses_a_blocked_mode_from_the_gcs_only() -> None:
    """Bit 12 of FLTMODE_GCSBLOCK is BRAKE (``Copter::gcs_mode_enabled``): DO_SET_MODE and SET_MODE to it are
    refused with a STATUSTEXT; the mode already flown and LAND (no bit) are not."""

    async def scenario(world: SimWorld, gcs: SimGcs) -> None:
        assert await gcs.set_mode(CopterMode.GUIDED) == M.MAV_RESULT_ACCEPTED
        await gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        await gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5)
        await asyncio.sleep(8.0)
        start = gcs.mark()
        assert await gcs.set_mode(CopterMode.BRAKE) == M.MAV_RESULT_FAILED
        gcs.send(M.MAVLink_set_mode_message(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, CopterMode.BRAKE))
        ack = await gcs.wait_for("COMMAND_ACK", since=gcs.mark())
        assert ack.result == M.MAV_RESULT_FAILED and world.truth(0).mode == CopterMode.GUIDED
        # 66 characters: two chunks (GCS::send_textv), 50 and 16, sharing an id, a new one per text
        chunks = [(m.text, m.id, m.chunk_seq) for m in gcs.received[start:] if m.get_type() == "STATUSTEXT"]
        first, second = chunks[0][1], chunks[2][1]
        assert chunks == [
            ("Mode change to BRAKE failed: GCS entry disabled (F", first, 0), ("LTMODE_GCSBLOCK)", first, 1),
            ("Mode change to BRAKE failed: GCS entry disabled (F", second, 0), ("LTMODE_GCSBLOCK)", second, 1),
        ] and 0 < first < second, chunks  # fmt: skip
        assert await gcs.set_mode(CopterMode.GUIDED) == M.MAV_RESULT_ACCEPTED  # the current mode: always
        assert await gcs.set_mode(CopterMode.LOITER) == M.MAV_RESULT_ACCEPTED  # bit 5 is clear
        world.vehicles[0].set_param("FLTMODE_GCSBLOCK", 0)
        assert await gcs.set_mode(CopterMode.BRAKE) == M.MAV_RESULT_ACCEPTED
        world.vehicles[0].set_param("FLTMODE_GCSBLOCK", 1 << 12 | 1 << 5)
        assert await gcs.set_mode(CopterMode.LOITER) == M.MAV_RESULT_FAILED
        assert await gcs.set_mode(CopterMode.LAND) == M.MAV_RESULT_ACCEPTED  # LAND has no bit

    fly(scenario, params={"FLTMODE_GCSBLOCK": 1 << 12})


def test_unknown_commands_other_targets_and_garbage_never_crash() -> None:
    async def scenario(world: SimWorld, gcs: SimGcs) -> None:
        assert await gcs.command(31337 % 65536) == M.MAV_RESULT_UNSUPPORTED
        start = gcs.mark()
        gcs.send(M.MAVLink_command_long_message(7, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
        gcs.send(
            M.MAVLink_command_long_message(1, 100, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        )
        gcs.send(M.MAVLink_param_request_list_message(9, 1))
        rng = __import__("random").Random(1)
        gcs.stream.write(bytes(rng.randrange(256) for _ in range(5000)))
        gcs.stream.write(b"\xfd\xff\x00\x00\x00\x01\x01" + os.urandom(300))  # a header claiming 255 bytes
        gcs.stream.write(b"\xfe\x05" + b"\x00" * 20)  # truncated MAVLink 1
        # a bogus length swallows what follows it (as in ArduPilot's parser): flush it, then talk again
        gcs.stream.write(b"\x00" * 600)
        await asyncio.sleep(0.5)
        gcs.send(M.MAVLink_debug_message(0, 1, 2.0))  # a message the vehicle does not handle
        gcs.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_NAV_TAKEOFF, 0, *([math.nan] * 7)))
        gcs.send(
            M.MAVLink_set_position_target_global_int_message(
                0, 1, 1, 6, 0x0DF8, 2_000_000_000, 2_000_000_000, math.inf, 0, 0, 0, 0, 0, 0, 0, 0
            )
        )
        await asyncio.sleep(3.0)
        new = [m.get_type() for m in gcs.received[start:]]
        assert "PARAM_VALUE" not in new
        assert not world.truth(0).armed
        acks = [m for m in gcs.received[start:] if m.get_type() == "COMMAND_ACK"]
        assert [a.command for a in acks] == [M.MAV_CMD_NAV_TAKEOFF]  # only the one addressed to us
        # still answering afterwards
        assert await gcs.set_mode(CopterMode.GUIDED) == M.MAV_RESULT_ACCEPTED

    fly(scenario)


def test_guided_targets_global_and_local_frames() -> None:
    async def scenario(world: SimWorld, gcs: SimGcs) -> None:
        c = world.vehicles[0]
        gcs.velocity(3.0, 0.0, 0.0, 0.0)  # ignored outside GUIDED (and on the ground)
        await gcs.set_mode(CopterMode.GUIDED)
        await gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        await gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10)
        await asyncio.sleep(10.0)
        lat, lon, _ = c.frame.to_geodetic(20.0, -10.0, 0.0)
        for frame, alt, expect_down in [(6, 15.0, -15.0), (5, 10.0 + 12.0, -12.0), (11, 8.0, -8.0)]:
            gcs.send(
                M.MAVLink_set_position_target_global_int_message(
                    0, 1, 1, frame, 0x0DF8, round(lat * 1e7), round(lon * 1e7), alt, 0, 0, 0, 0, 0, 0, 0, 0
                )
            )
            await asyncio.sleep(15.0)
            t = world.truth(0)
            assert (t.north_m, t.east_m, t.down_m) == pytest.approx((20.0, -10.0, expect_down), abs=0.3)
        gcs.send(
            M.MAVLink_set_position_target_global_int_message(
                0, 1, 1, 4, 0x0DF8, 0, 0, 30.0, 0, 0, 0, 0, 0, 0, 0, 0
            )
        )  # unsupported frame: ignored
        gcs.send(
            M.MAVLink_set_position_target_local_ned_message(
                0, 1, 1, M.MAV_FRAME_LOCAL_NED, 0x0DF8, 0.0, 0.0, -10.0, 0, 0, 0, 0, 0, 0, 0, 0
            )
        )
        await asyncio.sleep(15.0)
        t = world.truth(0)
        assert (t.north_m, t.east_m, t.down_m) == pytest.approx((0.0, 0.0, -10.0), abs=0.3)
        # body-frame velocity: facing east, 2 m/s forward → east
        gcs.velocity(0.0, 0.0, 0.0, math.pi / 2)
        await asyncio.sleep(3.0)
        for _ in range(20):
            gcs.send(
                M.MAVLink_set_position_target_local_ned_message(
                    0, 1, 1, M.MAV_FRAME_BODY_NED, 0x09C7, 0, 0, 0, 2.0, 0, 0, 0, 0, 0, math.pi / 2, 0
                )
            )
            await asyncio.sleep(0.25)
        t = world.truth(0)
        # body frame: 2 m/s along the copter's own heading, which is π/2 give or take what the tilt changes
        # of the flight so far have turned it by (SIM_YAW_TILT: a few degrees, as on SITL)
        assert abs(math.remainder(t.yaw_rad - math.pi / 2, 2 * math.pi)) < math.radians(5)
        assert math.hypot(t.vel_n_m_s, t.vel_e_m_s) == pytest.approx(2.0, abs=0.1)
        assert math.atan2(t.vel_e_m_s, t.vel_n_m_s) == pytest.approx(t.yaw_rad, abs=0.03)

    fly(scenario)


def test_params_list_read_set_like_arducopter() -> None:
    async def scenario(world: SimWorld, gcs: SimGcs) -> None:
        start = gcs.mark()
        gcs.send(M.MAVLink_param_request_list_message(1, 1))
        await asyncio.sleep(1.0)
        values = [m for m in gcs.received[start:] if m.get_type() == "PARAM_VALUE"]
        names = {m.param_id for m in values}
        for name in (
            "MAV_SYSID",
            "GUID_TIMEOUT",
            "GUID_OPTIONS",
            "WPNAV_SPEED",
            "WPNAV_ACCEL",
            "WPNAV_SPEED_UP",
            "WPNAV_SPEED_DN",
            "PSC_JERK_XY",
            "RTL_ALT",
            "FENCE_ENABLE",
            "LAND_SPEED",
        ):
            assert name in names
        texts = [m.text for m in gcs.received[start:] if m.get_type() == "STATUSTEXT"]
        assert texts and texts[0].startswith("ArduCopter V4.7")  # the banner comes first
        assert len(values) == values[0].param_count and sorted(m.param_index for m in values) == list(
            range(len(values))
        )
        # read by name (alias too) and by index
        start = gcs.mark()
        gcs.send(M.MAVLink_param_request_read_message(1, 1, b"SYSID_THISMAV", -1))
        v = await gcs.wait_for("PARAM_VALUE", since=start)
        assert (v.param_id, v.param_value, v.param_type) == ("SYSID_THISMAV", 1.0, M.MAV_PARAM_TYPE_INT16)
        assert v.param_index == 65535  # -1: ArduPilot's answer to a read by name
        gcs.send(M.MAVLink_param_request_read_message(1, 1, b"", 0))
        v = await gcs.wait_for("PARAM_VALUE", lambda m: m.param_id == "MAV_SYSID", since=start)
        assert v.param_index == 0
        # set: echoed; float stored as float32; integer rounded and clamped to its type
        start = gcs.mark()
        gcs.send(M.MAVLink_param_set_message(1, 1, b"GUID_TIMEOUT", 1.5, M.MAV_PARAM_TYPE_REAL32))
        v = await gcs.wait_for("PARAM_VALUE", since=start)
        assert (v.param_id, v.param_value) == ("GUID_TIMEOUT", 1.5)
        assert world.vehicles[0].params["GUID_TIMEOUT"] == 1.5
        gcs.send(M.MAVLink_param_set_message(1, 1, b"FENCE_TYPE", 1000.0, M.MAV_PARAM_TYPE_INT8))
        v = await gcs.wait_for("PARAM_VALUE", lambda m: m.param_id == "FENCE_TYPE", since=start)
        assert v.param_value == 127.0  # clamped to INT8
        # unknown names, NaN values, other systems: no answer, nothing changes
        start = gcs.mark()
        gcs.send(M.MAVLink_param_request_read_message(1, 1, b"NO_SUCH_PARAM", -1))
        gcs.send(M.MAVLink_param_request_read_message(1, 1, b"", 9999))
        gcs.send(M.MAVLink_param_set_message(1, 1, b"NO_SUCH_PARAM", 1.0, 9))
        gcs.send(M.MAVLink_param_set_message(1, 1, b"WPNAV_SPEED", math.nan, 9))
        gcs.send(M.MAVLink_param_set_message(2, 1, b"WPNAV_SPEED", 123.0, 9))
        await asyncio.sleep(2.0)
        assert not [m for m in gcs.received[start:] if m.get_type() == "PARAM_VALUE"]
        assert world.vehicles[0].params["WPNAV_SPEED"] == 1000.0
        # MAV_SYSID applies at once: the vehicle now speaks as system 7
        gcs.send(M.MAVLink_param_set_message(1, 1, b"MAV_SYSID", 7.0, M.MAV_PARAM_TYPE_INT16))
        await asyncio.sleep(2.0)
        assert gcs.of_type("HEARTBEAT")[-1].get_srcSystem() == 7

    fly(scenario)


async def _upload(gcs: SimGcs, items: list[object], mission_type: int = 0, legacy: bool = False) -> int:
    start = gcs.mark()
    gcs.send(M.MAVLink_mission_count_message(1, 1, len(items), mission_type))
    sent = 0
    while True:
        msg = await gcs.wait_for("MISSION_REQUEST_INT", since=start) if sent < len(items) else None
        if msg is None:
            break
        start = gcs.mark()
        gcs.send(items[msg.seq])
        sent = msg.seq + 1
    ack = await gcs.wait_for("MISSION_ACK", since=start - 1 if start else 0)
    return int(ack.type)


REL = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


def _item(item: MissionItem, mission_type: int = 0) -> object:
    """The MISSION_ITEM_INT (not current) a GCS sends to system 1, component 1 to have it store ``item``."""
    return M.MAVLink_mission_item_int_message(
        1, 1, item.seq, item.frame, item.command, 0, item.autocontinue,
        item.param1, item.param2, item.param3, item.param4, item.x, item.y, item.z, mission_type,
    )  # fmt: skip


def _out_and_home(
    c: SimCopter, north_m: float, east_m: float, *, speed_m_s: float | None = None
) -> list[Any]:
    """Home, take off to 10 m, (DO_CHANGE_SPEED to ``speed_m_s`` ground speed,) a waypoint at 10 m
    ``north_m``/``east_m`` of home, return to launch: MISSION_ITEM_INTs numbered from 0."""
    lat, lon, _ = c.frame.to_geodetic(north_m, east_m, 0.0)
    items = [
        MissionItem(0, M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_WAYPOINT),
        MissionItem(1, REL, M.MAV_CMD_NAV_TAKEOFF, z=10.0),
    ]
    if speed_m_s is not None:  # param1 1: ground speed; param3 -1: throttle unchanged
        items.append(
            MissionItem(
                2, M.MAV_FRAME_MISSION, M.MAV_CMD_DO_CHANGE_SPEED, param1=1, param2=speed_m_s, param3=-1
            )
        )
    seq = len(items)
    items.append(
        MissionItem(seq, REL, M.MAV_CMD_NAV_WAYPOINT, x=round(lat * 1e7), y=round(lon * 1e7), z=10.0)
    )
    items.append(MissionItem(seq + 1, REL, M.MAV_CMD_NAV_RETURN_TO_LAUNCH))
    return [_item(item) for item in items]


def test_mission_upload_download_clear_and_auto_flight() -> None:
    async def scenario(world: SimWorld, gcs: SimGcs) -> None:
        c = world.vehicles[0]
        items = _out_and_home(c, 25.0, 25.0, speed_m_s=4.0)
        assert await _upload(gcs, items) == M.MAV_MISSION_ACCEPTED
        assert len(c.mission) == 5
        # download
        start = gcs.mark()
        gcs.send(M.MAVLink_mission_request_list_message(1, 1, 0))
        count = await gcs.wait_for("MISSION_COUNT", since=start)
        assert count.count == 5
        gcs.send(M.MAVLink_mission_request_int_message(1, 1, 3, 0))
        item = await gcs.wait_for("MISSION_ITEM_INT", since=start)
        assert (item.seq, item.command, item.x, item.y) == (3, 16, items[3].x, items[3].y)
        gcs.send(M.MAVLink_mission_request_message(1, 1, 0, 0))
        home = await gcs.wait_for("MISSION_ITEM", since=start)
        assert home.x == pytest.approx(39.4825, abs=1e-5)  # float32 degrees
        gcs.send(M.MAVLink_mission_request_int_message(1, 1, 99, 0))
        bad = await gcs.wait_for("MISSION_ACK", since=start)
        assert bad.type == M.MAV_MISSION_INVALID_SEQUENCE
        # fly it
        await gcs.set_mode(CopterMode.GUIDED)
        await gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert await gcs.set_mode(CopterMode.AUTO) == M.MAV_RESULT_ACCEPTED
        await asyncio.sleep(80.0)
        reached = [m.seq for m in gcs.of_type("MISSION_ITEM_REACHED")]
        assert reached[:2] == [1, 3]
        assert c.speed_override_m_s == 4.0
        t = world.truth(0)
        assert t.landed and not t.armed and math.hypot(t.north_m, t.east_m) < 0.5  # RTL item
        assert gcs.of_type("MISSION_CURRENT")
        # clear
        start = gcs.mark()
        gcs.send(M.MAVLink_mission_clear_all_message(1, 1, 0))
        ack = await gcs.wait_for("MISSION_ACK", since=start)
        assert ack.type == M.MAV_MISSION_ACCEPTED and c.mission == []

    fly(scenario)


def test_mission_upload_rerequests_lost_items_and_accepts_legacy_items() -> None:
    async def scenario(world: SimWorld, gcs: SimGcs) -> None:
        start = gcs.mark()
        gcs.send(M.MAVLink_mission_count_message(1, 1, 2, 0))
        await gcs.wait_for("MISSION_REQUEST_INT", lambda m: m.seq == 0, since=start)
        # say nothing: the vehicle asks again after 1 s
        start2 = gcs.mark()
        again = await gcs.wait_for("MISSION_REQUEST_INT", since=start2, timeout_s=2.0)
        assert again.seq == 0
        gcs.send(M.MAVLink_mission_item_message(1, 1, 0, 0, 16, 0, 1, 0, 0, 0, 0, 39.4825, -0.3465, 10.0, 0))
        req = await gcs.wait_for("MISSION_REQUEST", since=start2)  # legacy client: legacy requests
        assert req.seq == 1
        gcs.send(M.MAVLink_mission_item_message(1, 1, 1, 3, 22, 0, 1, 0, 0, 0, 0, 0, 0, 12.0, 0))
        ack = await gcs.wait_for("MISSION_ACK", since=start2)
        assert ack.type == M.MAV_MISSION_ACCEPTED
        assert world.vehicles[0].mission[1].z == 12.0
        # protocol errors answered like MissionItemProtocol.cpp
        start = gcs.mark()
        gcs.send(M.MAVLink_mission_count_message(1, 1, 3, 0))
        await gcs.wait_for("MISSION_REQUEST_INT", lambda m: m.seq == 0, since=start)
        gcs.send(_item(MissionItem(2, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_CMD_NAV_WAYPOINT, z=5.0)))
        ack = await gcs.wait_for("MISSION_ACK", since=start)
        assert ack.type == M.MAV_MISSION_INVALID_SEQUENCE
        gcs.send(M.MAVLink_mission_request_list_message(1, 1, 0))
        ack = await gcs.wait_for("MISSION_ACK", lambda m: m.type == M.MAV_MISSION_DENIED, since=start)
        other = M.MAVLink(gcs.mav.file, srcSystem=254, srcComponent=190)
        other.send(M.MAVLink_mission_count_message(1, 1, 1, 0))
        await asyncio.sleep(0.1)
        assert (
            sum(
                1
                for m in gcs.received[start:]
                if m.get_type() == "MISSION_ACK" and m.type == M.MAV_MISSION_DENIED
            )
            == 2
        )
        cancelled = await gcs.wait_for(
            "MISSION_ACK", lambda m: m.type == M.MAV_MISSION_OPERATION_CANCELLED, since=start, timeout_s=10.0
        )
        assert cancelled.target_system == 255
        assert world.vehicles[0].mission[1].z == 12.0  # the abandoned upload changed nothing
        # fence and rally types are stored too
        vertex = MissionItem(0, M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, x=1, y=1)
        assert await _upload(gcs, [_item(vertex, mission_type=1)], mission_type=1) == M.MAV_MISSION_ACCEPTED

    fly(scenario)


def test_ten_vehicles_for_60_s_each_commanded_independently() -> None:
    n = 10
    world = SimWorld(SimConfig(n_vehicles=n, layout="grid", spacing_m=10.0))

    async def main() -> None:
        runner = asyncio.create_task(world.run())
        gcss = [SimGcs(world.connect(i)) for i in range(n)]
        for i, g in enumerate(gcss):
            await g.set_mode(CopterMode.GUIDED, target=i + 1)
            assert await g.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, target=i + 1) == 0
            assert await g.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5 + i, target=i + 1) == 0
        await asyncio.sleep(10.0)
        starts = [world.truth(i) for i in range(n)]
        t0 = world.time_s
        cmds = [(math.cos(2 * math.pi * i / n) * 3.0, math.sin(2 * math.pi * i / n) * 3.0) for i in range(n)]
        while world.time_s < t0 + 50.0:
            for i, g in enumerate(gcss):
                g.velocity(cmds[i][0], cmds[i][1], 0.0, math.atan2(cmds[i][1], cmds[i][0]), target=i + 1)
            await asyncio.sleep(0.2)
        for i in range(n):
            t = world.truth(i)
            assert t.armed and t.mode == CopterMode.GUIDED
            expect_n = starts[i].north_m + cmds[i][0] * 50.0
            expect_e = starts[i].east_m + cmds[i][1] * 50.0
            # 50 s at 3 m/s less the acceleration lag (≈ one second's worth)
            assert math.hypot(t.north_m - expect_n, t.east_m - expect_e) < 5.0
            assert math.hypot(t.vel_n_m_s - cmds[i][0], t.vel_e_m_s - cmds[i][1]) < 0.1
            assert t.down_m == pytest.approx(-(5 + i), abs=0.2)
            assert abs(math.remainder(t.yaw_rad - math.atan2(cmds[i][1], cmds[i][0]), 2 * math.pi)) < 0.02
        for g in gcss:
            await g.close()
        runner.cancel()
        await asyncio.gather(runner, return_exceptions=True)

    run_virtual(main())
    assert world.time_s >= 60.0


def test_a_command_with_a_nan_where_an_integer_belongs_is_acked_failed() -> None:
    """Issue 16 row 9: REQUEST_MESSAGE with a NaN param left a traceback in the simulator's log, no ACK."""

    async def scenario(world: SimWorld, gcs: SimGcs) -> None:
        nan = float("nan")
        assert await gcs.command(M.MAV_CMD_REQUEST_MESSAGE, nan) == M.MAV_RESULT_FAILED
        assert await gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, float("inf"), 1000) == M.MAV_RESULT_FAILED
        assert await gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION) == (
            M.MAV_RESULT_ACCEPTED
        )  # the endpoint lives on

    fly(scenario)


def test_extended_sys_state_reports_landing_only_in_the_final_descent() -> None:
    """EXTENDED_SYS_STATE.landed_state as ArduCopter's GCS_MAVLINK_Copter::landed_state gives it: ON_GROUND,
    TAKEOFF while climbing out, IN_AIR on the mission and on RTL's climb, return and loiter, LANDING only in
    the descent over home (Mode::is_landing()), then ON_GROUND again; and LANDING in LAND mode."""

    async def scenario(world: SimWorld, gcs: SimGcs) -> None:
        assert await _upload(gcs, _out_and_home(world.vehicles[0], 40.0, 0.0)) == M.MAV_MISSION_ACCEPTED
        msg_id = M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE
        assert await gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 100_000) == M.MAV_RESULT_ACCEPTED
        await asyncio.sleep(0.5)
        await gcs.set_mode(CopterMode.GUIDED)
        await gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert await gcs.set_mode(CopterMode.AUTO) == M.MAV_RESULT_ACCEPTED
        seen: list[tuple[int, float, float]] = []  # landed state, distance from home m, altitude m
        for _ in range(1200):
            await asyncio.sleep(0.1)
            states = gcs.of_type("EXTENDED_SYS_STATE")
            t = world.truth(0)
            if states:
                seen.append((states[-1].landed_state, math.hypot(t.north_m, t.east_m), -t.down_m))
            if not t.armed and t.landed:
                break
        await asyncio.sleep(0.5)
        order = [m.landed_state for m in gcs.of_type("EXTENDED_SYS_STATE")]
        phases = [k for k, _ in itertools.groupby(order)]
        assert phases == [
            M.MAV_LANDED_STATE_ON_GROUND,
            M.MAV_LANDED_STATE_TAKEOFF,
            M.MAV_LANDED_STATE_IN_AIR,
            M.MAV_LANDED_STATE_LANDING,
            M.MAV_LANDED_STATE_ON_GROUND,
        ], phases
        landing = [(d, alt) for s, d, alt in seen if s == M.MAV_LANDED_STATE_LANDING]
        far = max(d for s, d, _ in seen if s == M.MAV_LANDED_STATE_IN_AIR)
        assert far > 35.0  # the mission flew out; the return home was IN_AIR
        assert max(d for d, _ in landing) < 1.0  # the descent began over home ...
        assert landing[0][1] > 9.0  # ... from the return altitude
        # LAND mode is landing from its first moment
        await gcs.set_mode(CopterMode.GUIDED)
        await gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        await gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 8)
        await asyncio.sleep(10.0)
        assert gcs.of_type("EXTENDED_SYS_STATE")[-1].landed_state == M.MAV_LANDED_STATE_IN_AIR
        assert await gcs.command(M.MAV_CMD_NAV_LAND) == M.MAV_RESULT_ACCEPTED
        await asyncio.sleep(0.5)
        assert gcs.of_type("EXTENDED_SYS_STATE")[-1].landed_state == M.MAV_LANDED_STATE_LANDING

    fly(scenario)


def test_what_one_physics_step_sends_arrives_in_one_chunk_of_at_most_1400_bytes() -> None:
    """The endpoint writes a step's messages (and its answers to one read) as one chunk of whole packets, as
    an autopilot's serial buffer goes out: a client wakes once per step, not once per message, and a
    datagram of a UDP link stays under an Ethernet MTU."""
    from swarm_follow.mavlink.framing import FrameDecoder

    world = SimWorld(SimConfig())
    chunks: list[tuple[float, list[str], int]] = []
    param_counts: list[int] = []

    async def main() -> None:
        loop = asyncio.get_running_loop()
        runner = asyncio.create_task(world.run())
        client = world.connect(0)
        frames = FrameDecoder(M.MAVLink(None))
        mav = M.MAVLink(_Sink(client), srcSystem=255, srcComponent=190)

        async def read() -> None:
            while True:
                data = await client.read()
                msgs = list(frames.feed(data))
                chunks.append((loop.time(), [m.get_type() for m in msgs], len(data)))
                param_counts.extend(m.param_count for m in msgs if m.get_type() == "PARAM_VALUE")

        reader = asyncio.create_task(read())
        try:
            await asyncio.sleep(1.0)
            for msg_id in (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_ATTITUDE):
                mav.send(
                    M.MAVLink_command_long_message(
                        1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, 1e5, 0, 0, 0, 0, 0
                    )
                )
            await asyncio.sleep(5.0)
            asked_s = loop.time()
            mav.send(M.MAVLink_param_request_list_message(1, 1))
            await asyncio.sleep(1.0)
        finally:
            reader.cancel()
            runner.cancel()
            await asyncio.gather(reader, runner, return_exceptions=True)
        params = [c for c in chunks if "PARAM_VALUE" in c[1]]
        assert {t for t, _, _ in params} == {asked_s}  # the whole list answers the one read, at once
        assert len(params) > 1  # in several chunks
        assert sum(names.count("PARAM_VALUE") for _, names, _ in params) == param_counts[0] > 40

    run_virtual(main())
    streaming = [(t, names) for t, names, _ in chunks if "GLOBAL_POSITION_INT" in names and t < 6.0]
    assert 45 <= len(streaming) <= 52  # 10 Hz for about 5 s
    assert all(names.count("GLOBAL_POSITION_INT") == 1 and "ATTITUDE" in names for _, names in streaming)
    assert len({t for t, _ in streaming}) == len(streaming)  # one chunk per step
    acks = [names for _, names, _ in chunks if "COMMAND_ACK" in names]
    assert acks and all(size <= 1400 for _, _, size in chunks)


class _Sink:
    def __init__(self, stream: Any) -> None:
        self.stream = stream

    def write(self, data: bytes) -> None:
        self.stream.write(bytes(data))
