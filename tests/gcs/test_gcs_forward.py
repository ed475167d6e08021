"""MAVLink forwarding (``--forward udpout:...``): a second ground station, a plain pymavlink client, sees every
vehicle through the GCS and can command one of them."""

from __future__ import annotations

import asyncio
import time
from pathlib import Path
from typing import Any

import pytest
from pymavlink import mavutil

from swarm_follow.gcs.app import GcsApp, GcsSettings
from swarm_follow.gcs.forward import check_forward_spec
from swarm_follow.sim.world import SimConfig, SimWorld
from tests.helpers import free_udp_port


def _heartbeats(conn: Any, want: set[int], timeout_s: float) -> set[int]:
    """Vehicle sysids whose HEARTBEAT the client received within ``timeout_s``."""
    seen: set[int] = set()
    deadline_s = time.monotonic() + timeout_s
    while seen != want and time.monotonic() < deadline_s:
        msg = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2)
        if msg is not None and msg.type != mavutil.mavlink.MAV_TYPE_GCS:
            seen.add(msg.get_srcSystem())
    return seen


def _param_value(conn: Any, sysid: int, name: str, timeout_s: float) -> tuple[float | None, set[int]]:
    """Ask ``sysid`` for parameter ``name``; (its value or None, every sysid that answered)."""
    conn.mav.param_request_read_send(sysid, 1, name.encode(), -1)
    answered: set[int] = set()
    value: float | None = None
    deadline_s = time.monotonic() + timeout_s
    while time.monotonic() < deadline_s and value is None:
        msg = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.2)
        if msg is None:
            continue
        param_id = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
        if param_id.rstrip("\0") == name:
            answered.add(msg.get_srcSystem())
            if msg.get_srcSystem() == sysid:
                value = float(msg.param_value)
    return value, answered


async def test_second_gcs_receives_every_heartbeat_and_commands_go_back(tmp_path: Path) -> None:
    port = free_udp_port()
    client = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=250, source_component=190)
    world = SimWorld(SimConfig(n_vehicles=3, ready_delay_s=0.0, speedup=2.0, physics_rate_hz=25.0))
    world.vehicles[1].set_param("LAND_SPEED", 77.0)
    streams = [world.connect(i) for i in range(3)]
    app = GcsApp(
        streams,
        world=world,
        forward=[f"udpout:127.0.0.1:{port}"],
        log_dir=tmp_path,
        settings=GcsSettings(stream_rate_hz=2.0),
    )
    try:
        async with app.run_test(size=(160, 40)):
            seen = await asyncio.to_thread(_heartbeats, client, {1, 2, 3}, 15.0)
            assert seen == {1, 2, 3}
            # the client's request goes back through the GCS to vehicle 2 only
            value, answered = await asyncio.to_thread(_param_value, client, 2, "LAND_SPEED", 10.0)
            assert value == pytest.approx(77.0)
            assert answered == {2}
            # a command from the second GCS reaches its target vehicle and no other
            client.mav.command_long_send(
                3, 1, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 0,
                mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 17, 0, 0, 0, 0, 0,
            )  # fmt: skip
            deadline_s = time.monotonic() + 10.0
            while world.truth(2).mode != 17 and time.monotonic() < deadline_s:
                await asyncio.sleep(0.05)
            assert world.truth(2).mode == 17  # BRAKE
            assert world.truth(0).mode != 17 and world.truth(1).mode != 17
            forwarder = app.forwarder
            assert forwarder is not None and forwarder.packets_out > 0 and forwarder.packets_in >= 2
            assert any("forwarding MAVLink to udpout:127.0.0.1:" in e for e in app.station.events)
    finally:
        client.close()


def test_forward_spec_validation() -> None:
    check_forward_spec("udpout:127.0.0.1:14550")
    check_forward_spec("udpin:0.0.0.0:14551")
    with pytest.raises(ValueError, match="udpout"):
        check_forward_spec("tcp:127.0.0.1:5760")
    with pytest.raises(ValueError):
        check_forward_spec("nonsense")
