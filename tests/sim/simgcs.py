"""A tiny MAVLink ground station over a ByteStream, for the simulator's tests (pymavlink codec only)."""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from swarm_follow.mavlink.connection import ByteStream, ConnectionClosed, StreamFile

M = mavlink2


class SimGcs:
    """Collects every message from the vehicle; ``wait_for`` waits (on the loop's clock) for a match."""

    def __init__(self, stream: ByteStream, sysid: int = 255) -> None:
        self.stream = stream
        self.mav = M.MAVLink(StreamFile(stream), srcSystem=sysid, srcComponent=190)
        self.received: list[Any] = []
        self._event = asyncio.Event()
        self._task = asyncio.get_running_loop().create_task(self._reader())

    async def _reader(self) -> None:
        parser = M.MAVLink(None)
        parser.robust_parsing = True
        try:
            while True:
                data = await self.stream.read()
                for msg in parser.parse_buffer(data) or []:
                    if msg.get_type() != "BAD_DATA":
                        msg._rx_time = asyncio.get_running_loop().time()
                        self.received.append(msg)
                self._event.set()
        except ConnectionClosed:
            pass

    def send(self, msg: Any) -> None:
        self.mav.send(msg)

    def of_type(self, name: str) -> list[Any]:
        return [m for m in self.received if m.get_type() == name]

    async def wait_for(
        self, name: str, cond: Callable[[Any], bool] = lambda m: True, timeout_s: float = 5.0, since: int = 0
    ) -> Any:
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        idx = since
        while True:
            while idx < len(self.received):
                m = self.received[idx]
                idx += 1
                if m.get_type() == name and cond(m):
                    return m
            remaining = deadline - loop.time()
            if remaining <= 0:
                raise TimeoutError(f"no {name} within {timeout_s} s")
            self._event.clear()
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._event.wait(), remaining)

    def mark(self) -> int:
        return len(self.received)

    async def command(self, command: int, *params: float, target: int = 1, timeout_s: float = 3.0) -> int:
        p = list(params) + [0.0] * (7 - len(params))
        start = self.mark()
        self.send(M.MAVLink_command_long_message(target, 1, command, 0, *p))
        ack = await self.wait_for("COMMAND_ACK", lambda m: m.command == command, timeout_s, since=start)
        return int(ack.result)

    async def set_mode(self, mode: int, target: int = 1) -> int:
        return await self.command(
            M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode, target=target
        )

    def request_streams(self, rate_hz: int = 10, target: int = 1) -> None:
        self.send(M.MAVLink_request_data_stream_message(target, 1, M.MAV_DATA_STREAM_ALL, rate_hz, 1))

    def velocity(
        self, vn: float, ve: float, vd: float, yaw_rad: float, target: int = 1, mask: int = 0x09C7
    ) -> None:
        self.send(
            M.MAVLink_set_position_target_global_int_message(
                0,
                target,
                1,
                M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                mask,
                0,
                0,
                0.0,
                vn,
                ve,
                vd,
                0,
                0,
                0,
                yaw_rad,
                0.0,
            )
        )

    async def close(self) -> None:
        self.stream.close()
        self._task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await self._task
