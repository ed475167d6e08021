"""MavlinkLink: codec, dispatch, target filtering, heartbeats, request/response with retries, missions.

The link under test talks over an in-memory pipe to a second MavlinkLink playing the vehicle's side of the
protocol (sysid 1, autopilot component 1), on the virtual-time loop, so timeouts cost no wall time.
"""

from __future__ import annotations

import asyncio
import itertools
import math
from collections.abc import Awaitable, Callable
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from swarm_follow.mavlink.connection import memory_pipe
from swarm_follow.mavlink.link import (
    CommandTimeout,
    LinkClosed,
    MavlinkLink,
    MissionError,
    MissionItem,
    NoVehicle,
    ParamError,
    VehicleError,
    VehicleTimeout,
)
from swarm_follow.vtime import run_virtual

Body = Callable[[MavlinkLink, MavlinkLink], Awaitable[None]]


def vehicle_heartbeat() -> Any:
    return mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 4, mavlink.MAV_STATE_STANDBY, 3
    )


def encode_from(sysid: int, compid: int, msg: Any) -> bytes:
    return bytes(msg.pack(mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)))


def run_pair(body: Body, *, beat: bool = True, **gcs_kwargs: Any) -> None:
    """Run ``body(gcs, peer)`` with both links running on the virtual-time loop."""

    async def main() -> None:
        gcs_end, veh_end = memory_pipe()
        gcs = MavlinkLink(gcs_end, **gcs_kwargs)
        peer = MavlinkLink(veh_end, source_system=1, source_component=1, heartbeat_period_s=None)

        async def beats() -> None:
            while True:
                try:
                    peer.send(vehicle_heartbeat())
                except LinkClosed:
                    return
                await asyncio.sleep(1.0)

        async with asyncio.TaskGroup() as tg:
            tg.create_task(gcs.run())
            tg.create_task(peer.run())
            beater = tg.create_task(beats()) if beat else None
            try:
                await body(gcs, peer)
            finally:
                if beater is not None:
                    beater.cancel()
                gcs.close()

    run_virtual(main())


def test_target_fixed_by_first_vehicle_heartbeat_and_gcs_heartbeat_at_1hz() -> None:
    async def body(gcs: MavlinkLink, peer: MavlinkLink) -> None:
        seen: list[Any] = []
        peer.on_any(seen.append)
        assert gcs.heartbeat_age_s == math.inf
        await gcs.wait_target(timeout_s=2.0)
        assert (gcs.target_system, gcs.target_component) == (1, 1)
        t0 = asyncio.get_running_loop().time()
        await asyncio.sleep(10.0)
        assert gcs.heartbeat_age_s <= 1.0
        hb = gcs.last("HEARTBEAT")
        assert hb is not None and hb.type == mavlink.MAV_TYPE_QUADROTOR
        ours = [m for m in seen if m.get_type() == "HEARTBEAT"]
        assert 10 <= len(ours) <= 11  # 1 Hz for ~10 s
        assert all(
            m.type == mavlink.MAV_TYPE_GCS and m.autopilot == mavlink.MAV_AUTOPILOT_INVALID for m in ours
        )
        assert all((m.get_srcSystem(), m.get_srcComponent()) == (255, 190) for m in ours)
        seqs = [m.get_seq() for m in seen]
        assert all((b - a) % 256 == 1 for a, b in itertools.pairwise(seqs))  # one encoder, no gaps
        assert gcs.packets_sent == len(seen)
        received = gcs.last_received("HEARTBEAT")
        assert received is not None and t0 + 9.0 <= received.received_s <= t0 + 10.0

    run_pair(body)


def test_gcs_and_gimbal_heartbeats_do_not_become_target() -> None:
    async def body(gcs: MavlinkLink, peer: MavlinkLink) -> None:
        other_gcs = mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3
        )
        gimbal = mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_GIMBAL, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3
        )
        peer.stream.write(encode_from(254, 190, other_gcs) + encode_from(1, 154, gimbal))
        await asyncio.sleep(0.1)
        assert gcs.target_component is None
        with pytest.raises(NoVehicle):
            await gcs.command_long(mavlink.MAV_CMD_DO_SET_MODE, 1, 4)
        with pytest.raises(VehicleTimeout, match=r"no HEARTBEAT from any vehicle within 0\.5 s"):
            await gcs.wait_target(timeout_s=0.5)
        assert gcs.packets_ignored == 2
        peer.send(vehicle_heartbeat())
        assert await gcs.wait_target(timeout_s=1.0) == (1, 1)

    run_pair(body, beat=False)


def test_other_systems_are_ignored_for_state_but_seen_raw() -> None:
    async def body(gcs: MavlinkLink, peer: MavlinkLink) -> None:
        raw: list[Any] = []
        gcs.on_any(raw.append)
        await gcs.wait_target(timeout_s=2.0)
        relayed = mavlink.MAVLink_global_position_int_message(1000, 1, 2, 3, 4, 5, 6, 7, 8)
        peer.stream.write(encode_from(2, 1, vehicle_heartbeat()) + encode_from(2, 1, relayed))
        await asyncio.sleep(0.1)
        assert gcs.last("GLOBAL_POSITION_INT") is None
        assert any(m.get_srcSystem() == 2 and m.get_type() == "GLOBAL_POSITION_INT" for m in raw)
        own = mavlink.MAVLink_global_position_int_message(2000, 11, 12, 13, 14, 15, 16, 17, 18)
        peer.send(own)
        await asyncio.sleep(0.1)
        got = gcs.last("GLOBAL_POSITION_INT")
        assert got is not None and got.time_boot_ms == 2000

    run_pair(body)


def test_configured_target_system_picks_that_vehicle() -> None:
    async def body(gcs: MavlinkLink, peer: MavlinkLink) -> None:
        await asyncio.sleep(1.5)  # sysid 1 heartbeats arrive, but we want 2
        assert gcs.target_component is None
        peer.stream.write(encode_from(2, 1, vehicle_heartbeat()))
        assert await gcs.wait_target(timeout_s=1.0) == (2, 1)
        await asyncio.sleep(2.0)
        hb = gcs.last_received("HEARTBEAT")
        assert hb is not None and hb.msg.get_srcSystem() == 2
        assert gcs.heartbeat_age_s > 1.9  # sysid 1's beats do not refresh it

    run_pair(body, target_system=2)


def test_malformed_and_crc_bad_bytes_are_counted_and_skipped() -> None:
    async def body(gcs: MavlinkLink, peer: MavlinkLink) -> None:
        await gcs.wait_target(timeout_s=2.0)
        good = [
            encode_from(1, 1, mavlink.MAVLink_attitude_message(i, 0.1 * i, 0, 0, 0, 0, 0)) for i in range(4)
        ]
        corrupt = bytearray(good[1])
        corrupt[12] ^= 0xFF  # payload byte: CRC no longer matches
        stream = b"\x00\x01garbage" + good[0] + bytes(corrupt) + b"\xfd\x03" + good[2] + good[3]
        got: list[int] = []
        gcs.on("ATTITUDE", lambda m: got.append(m.time_boot_ms))
        bad_before = gcs.bad_packets
        for i in range(0, len(stream), 7):  # arbitrary chunking
            peer.stream.write(stream[i : i + 7])
        await asyncio.sleep(0.1)
        assert 0 in got and 2 in got and 3 in got and 1 not in got
        assert gcs.bad_packets > bad_before
        assert not gcs.closed

    run_pair(body)


def test_handler_exception_does_not_stop_the_link() -> None:
    async def body(gcs: MavlinkLink, peer: MavlinkLink) -> None:
        await gcs.wait_target(timeout_s=2.0)
        calls: list[int] = []

        def broken(_: Any) -> None:
            calls.append(1)
            raise RuntimeError("boom")

        remove = gcs.on("HEARTBEAT", broken)
        await asyncio.sleep(2.05)
        assert len(calls) == 2
        remove()
        await asyncio.sleep(2.0)
        assert len(calls) == 2
        assert gcs.heartbeat_age_s < 1.0

    run_pair(body)


def answer_commands(peer: MavlinkLink, answer: Callable[[Any], int | None]) -> list[Any]:
    """Make the peer ACK COMMAND_LONGs with ``answer(msg)`` (``None``: stay silent). Returns the log."""
    log: list[Any] = []

    def on_msg(msg: Any) -> None:
        if msg.get_type() == "COMMAND_LONG":
            log.append(msg)
            result = answer(msg)
            if result is not None:
                peer.send(mavlink.MAVLink_command_ack_message(msg.command, result, 0, 0, 255, 190))

    peer.on_any(on_msg)
    return log


def test_command_long_retries_until_acked() -> None:
    async def body(gcs: MavlinkLink, peer: MavlinkLink) -> None:
        log = answer_commands(peer, lambda m: mavlink.MAV_RESULT_ACCEPTED if m.confirmation >= 2 else None)
        await gcs.wait_target(timeout_s=2.0)
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        result = await gcs.command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, retries=3, timeout_s=0.5)
        assert result == mavlink.MAV_RESULT_ACCEPTED
        assert [m.confirmation for m in log] == [0, 1, 2]
        assert (log[0].target_system, log[0].target_component, log[0].param1) == (1, 1, 1.0)
        assert loop.time() - t0 == pytest.approx(1.0, abs=0.01)

    run_pair(body)


def test_command_long_times_out_after_all_attempts() -> None:
    async def body(gcs: MavlinkLink, peer: MavlinkLink) -> None:
        log = answer_commands(peer, lambda m: None)
        await gcs.wait_target(timeout_s=2.0)
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        with pytest.raises(
            CommandTimeout, match="MAV_CMD_NAV_TAKEOFF: no COMMAND_ACK after 3 attempts"
        ) as info:
            await gcs.command_long(
                mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10, retries=2, timeout_s=1.0
            )
        assert isinstance(info.value, VehicleError) and isinstance(info.value, TimeoutError)
        assert len(log) == 3
        assert loop.time() - t0 == pytest.approx(3.0, abs=0.01)

    run_pair(body)


def test_command_ack_matched_by_command_id_and_in_progress_waits() -> None:
    async def body(gcs: MavlinkLink, peer: MavlinkLink) -> None:
        def answer(msg: Any) -> int | None:
            # First an unrelated ACK (another command id), then IN_PROGRESS, then the result 3 s later.
            peer.send(mavlink.MAVLink_command_ack_message(mavlink.MAV_CMD_DO_SET_MODE, 0, 0, 0, 255, 190))
            peer.send(
                mavlink.MAVLink_command_ack_message(
                    msg.command, mavlink.MAV_RESULT_IN_PROGRESS, 10, 0, 255, 190
                )
            )
            loop = asyncio.get_running_loop()
            loop.call_later(
                3.0,
                peer.send,
                mavlink.MAVLink_command_ack_message(msg.command, mavlink.MAV_RESULT_FAILED, 0, 0, 255, 190),
            )
            return None

        log = answer_commands(peer, answer)
        await gcs.wait_target(timeout_s=2.0)
        result = await gcs.command_long(mavlink.MAV_CMD_PREFLIGHT_CALIBRATION, 1, timeout_s=1.0)
        assert result == mavlink.MAV_RESULT_FAILED
        assert len(log) == 1  # IN_PROGRESS suppressed the retransmissions

    run_pair(body)


def serve_params(
    peer: MavlinkLink, params: dict[str, float], *, clamp: dict[str, float] | None = None
) -> None:
    def on_msg(msg: Any) -> None:
        t = msg.get_type()
        if t not in ("PARAM_REQUEST_READ", "PARAM_SET"):
            return
        name = msg.param_id
        if name not in params:
            return  # ArduPilot stays silent about unknown names
        if t == "PARAM_SET":
            params[name] = min(msg.param_value, (clamp or {}).get(name, math.inf))
        peer.send(mavlink.MAVLink_param_value_message(name.encode(), params[name], 9, len(params), 0))

    peer.on_any(on_msg)


def test_params_get_set_and_errors() -> None:
    async def body(gcs: MavlinkLink, peer: MavlinkLink) -> None:
        params = {"GUID_TIMEOUT": 3.0, "WPNAV_SPEED": 1000.0}
        serve_params(peer, params, clamp={"WPNAV_SPEED": 2000.0})
        await gcs.wait_target(timeout_s=2.0)
        assert await gcs.get_param("GUID_TIMEOUT") == 3.0
        assert await gcs.set_param("GUID_TIMEOUT", 1.5) == 1.5
        assert params["GUID_TIMEOUT"] == 1.5
        with pytest.raises(ParamError, match="set to 5000 but the vehicle kept 2000"):
            await gcs.set_param("WPNAV_SPEED", 5000)
        with pytest.raises(ParamError, match="'NO_SUCH_PARAM': no PARAM_VALUE after 2 attempts"):
            await gcs.get_param("NO_SUCH_PARAM", retries=1, timeout_s=0.2)
        with pytest.raises(ValueError, match=r"1\.\.16 characters"):
            await gcs.get_param("A_VERY_LONG_PARAMETER_NAME")
        with pytest.raises(ValueError, match="finite"):
            await gcs.set_param("GUID_TIMEOUT", math.nan)

    run_pair(body)


class MissionPeer:
    """The vehicle's side of the mission upload protocol, with optional faults."""

    def __init__(
        self, peer: MavlinkLink, *, legacy: bool = False, drop_item_once: int | None = None, reject: int = 0
    ) -> None:
        self.peer = peer
        self.legacy = legacy
        self.drop_item_once = drop_item_once
        self.reject = reject
        self.count = 0
        self.items: dict[int, Any] = {}
        self.requests = 0
        peer.on_any(self.on_msg)

    def request(self, seq: int) -> None:
        self.requests += 1
        cls = (
            mavlink.MAVLink_mission_request_message
            if self.legacy
            else mavlink.MAVLink_mission_request_int_message
        )
        self.peer.send(cls(255, 190, seq, 0))
        loop = asyncio.get_running_loop()
        self._timer = loop.call_later(2.0, self._rerequest, seq)  # the vehicle's own retry

    def _rerequest(self, seq: int) -> None:
        if seq not in self.items:
            self.request(seq)

    def on_msg(self, msg: Any) -> None:
        t = msg.get_type()
        if t == "MISSION_COUNT":
            self.count, self.items = msg.count, {}
            if self.count == 0:
                self.peer.send(mavlink.MAVLink_mission_ack_message(255, 190, 0, 0))
            else:
                self.request(0)
        elif t in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            if msg.seq == self.drop_item_once:
                self.drop_item_once = None
                return
            self.items[msg.seq] = msg
            if self.reject and msg.seq == self.count - 1:
                self.peer.send(mavlink.MAVLink_mission_ack_message(255, 190, self.reject, 0))
            elif msg.seq + 1 < self.count:
                self.request(msg.seq + 1)
            else:
                self.peer.send(mavlink.MAVLink_mission_ack_message(255, 190, mavlink.MAV_MISSION_ACCEPTED, 0))


MISSION = [
    MissionItem.waypoint(39.4825, -0.3465, 0.0),  # home
    MissionItem.takeoff(20.0),
    MissionItem.waypoint(39.4830, -0.3460, 25.0, hold_s=2.0),
    MissionItem(command=mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH),
]


@pytest.mark.parametrize("legacy", [False, True])
def test_mission_upload_with_a_lost_item(legacy: bool) -> None:
    async def body(gcs: MavlinkLink, peer: MavlinkLink) -> None:
        vehicle = MissionPeer(peer, legacy=legacy, drop_item_once=2)
        await gcs.wait_target(timeout_s=2.0)
        await gcs.upload_mission(MISSION, timeout_s=1.0)
        assert sorted(vehicle.items) == [0, 1, 2, 3]
        wp = vehicle.items[2]
        assert wp.get_type() == ("MISSION_ITEM" if legacy else "MISSION_ITEM_INT")
        if legacy:
            assert (wp.x, wp.y) == (pytest.approx(39.4830), pytest.approx(-0.3460))
        else:
            assert (wp.x, wp.y) == (394830000, -3460000)
        assert (wp.command, wp.param1, wp.z, wp.frame) == (
            16,
            2.0,
            25.0,
            mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
        )
        assert vehicle.items[1].command == mavlink.MAV_CMD_NAV_TAKEOFF
        assert vehicle.requests == 4  # item 2 was resent on our timeout, before the vehicle re-requested

    run_pair(body)


def test_mission_upload_rejected_and_stalled() -> None:
    async def body(gcs: MavlinkLink, peer: MavlinkLink) -> None:
        MissionPeer(peer, reject=mavlink.MAV_MISSION_NO_SPACE)
        await gcs.wait_target(timeout_s=2.0)
        with pytest.raises(MissionError, match="rejected: MAV_MISSION_NO_SPACE"):
            await gcs.upload_mission(MISSION)
        await gcs.upload_mission([])  # count 0 is acknowledged at once

    run_pair(body)

    async def silent(gcs: MavlinkLink, peer: MavlinkLink) -> None:
        await gcs.wait_target(timeout_s=2.0)
        with pytest.raises(MissionError, match="no answer to MISSION_COUNT after 3 attempts"):
            await gcs.upload_mission(MISSION, retries=2, timeout_s=0.5)
        with pytest.raises(ValueError, match="mission item 0"):
            await gcs.upload_mission([MissionItem.waypoint(123.0, 0.0, 10.0)])

    run_pair(silent)


def test_wait_for_messages_iterator_and_close() -> None:
    async def body(gcs: MavlinkLink, peer: MavlinkLink) -> None:
        await gcs.wait_target(timeout_s=2.0)

        async def feed() -> None:
            for i in range(5):
                peer.send(mavlink.MAVLink_attitude_message(i * 100, 0, 0, 0.1 * i, 0, 0, 0))
                await asyncio.sleep(0.1)

        feeder = asyncio.create_task(feed())
        msg = await gcs.wait_for("ATTITUDE", lambda m: m.time_boot_ms >= 200, timeout_s=1.0)
        assert msg.time_boot_ms == 200
        stamps = []
        async for m in gcs.messages("ATTITUDE"):
            stamps.append(m.time_boot_ms)
            if len(stamps) == 2:
                break
        assert stamps == [300, 400]
        await feeder
        with pytest.raises(VehicleTimeout, match=r"no VFR_HUD from the vehicle within 0\.3 s"):
            await gcs.wait_for("VFR_HUD", timeout_s=0.3)
        with pytest.raises(ValueError, match="unknown MAVLink message type 'NOT_A_MESSAGE'"):
            gcs.on("NOT_A_MESSAGE", lambda m: None)
        with pytest.raises(ValueError, match="has no field"):
            gcs.send_message("COMMAND_LONG", command=1, bogus=2)
        waiter = asyncio.create_task(gcs.wait_for("VFR_HUD", timeout_s=None))
        iterator = gcs.messages("VFR_HUD")

        async def next_message() -> Any:
            return await anext(iterator)

        nxt = asyncio.create_task(next_message())
        await asyncio.sleep(0.1)
        peer.close()  # the vehicle goes away
        with pytest.raises(LinkClosed):
            await waiter
        with pytest.raises(LinkClosed):
            await nxt
        await asyncio.sleep(0)
        assert gcs.closed
        with pytest.raises(LinkClosed):
            gcs.send_message(
                "HEARTBEAT",
                type=6,
                autopilot=8,
                base_mode=0,
                custom_mode=0,
                system_status=4,
                mavlink_version=3,
            )

    run_pair(body)


async def test_run_cancel_closes_cleanly() -> None:
    a, b = memory_pipe()
    link = MavlinkLink(a)
    task = asyncio.create_task(link.run())
    await asyncio.sleep(0.05)
    assert (await b.read())[0] == 0xFD  # a MAVLink 2 heartbeat went out at once
    task.cancel()
    with pytest.raises(asyncio.CancelledError):
        await task
    assert link.closed and a.closed and b.closed
