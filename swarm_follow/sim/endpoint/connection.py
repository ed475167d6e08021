"""The MAVLink face of one simulated copter on one client connection, answering like ArduCopter
(what it answers and how: ``docs/design/simulator.md``, "The MAVLink endpoint"). :class:`MavlinkEndpoint`
composes the channel's parts: commands, streams, parameters and the mission protocol."""

from __future__ import annotations

import functools
import logging
from collections.abc import Callable
from typing import Any

from swarm_follow.mavlink.connection import ByteStream, ConnectionClosed
from swarm_follow.sim.copter import SimCopter
from swarm_follow.sim.endpoint import telemetry
from swarm_follow.sim.endpoint.channel import M
from swarm_follow.sim.endpoint.commands import Commands
from swarm_follow.sim.endpoint.missions import MissionProtocol
from swarm_follow.sim.endpoint.params import ParamProtocol, _ParamChanged
from swarm_follow.sim.follow import LeadPosition
from swarm_follow.sim.state import (
    CopterEvent,
    HomeChanged,
    MissionCurrentChanged,
    MissionItemReached,
    StatusText,
)

log = logging.getLogger(__name__)


class MavlinkEndpoint(Commands, ParamProtocol, MissionProtocol):
    """ArduCopter's MAVLink behaviour for one client connection (``docs/design/simulator.md``).

    ``tick()`` must be called after every physics step (the world does); ``run()`` reads and handles the
    client's bytes until the stream closes."""

    def __init__(
        self, copter: SimCopter, stream: ByteStream, on_close: Callable[[MavlinkEndpoint], None] | None = None
    ) -> None:
        super().__init__(copter, stream)
        self._on_close = on_close
        self._upload = None
        self._upload_client = (0, 0)
        self.messages_received = 0
        self.bad_packets = 0
        self._send_builders = {
            name: functools.partial(build, copter) for name, build in telemetry.BUILDERS.items()
        }
        self._handlers: dict[str, Callable[[Any], None]] = {
            "COMMAND_LONG": self._on_command_long,
            "COMMAND_INT": self._on_command_int,
            "SET_MODE": self._on_set_mode,
            "SET_POSITION_TARGET_GLOBAL_INT": self._on_set_position_target_global_int,
            "SET_POSITION_TARGET_LOCAL_NED": self._on_set_position_target_local_ned,
            "PARAM_REQUEST_LIST": self._on_param_request_list,
            "PARAM_REQUEST_READ": self._on_param_request_read,
            "PARAM_SET": self._on_param_set,
            "REQUEST_DATA_STREAM": self._on_request_data_stream,
            "MISSION_COUNT": self._on_mission_count,
            "MISSION_ITEM_INT": self._on_mission_item,
            "MISSION_ITEM": self._on_mission_item,
            "MISSION_REQUEST_LIST": self._on_mission_request_list,
            "MISSION_REQUEST_INT": self._on_mission_request,
            "MISSION_REQUEST": self._on_mission_request,
            "MISSION_CLEAR_ALL": self._on_mission_clear_all,
            "MISSION_SET_CURRENT": self._on_mission_set_current,
            "MISSION_ACK": lambda msg: None,
            "TIMESYNC": self._on_timesync,
            "FILE_TRANSFER_PROTOCOL": self._on_file_transfer_protocol,
        }
        copter.listeners.append(self._on_copter_event)

    async def run(self) -> None:
        """Read and handle the client's bytes until the stream closes (or the task is cancelled)."""
        try:
            while not self.closed:
                data = await self.stream.read()
                self.handle_bytes(data)
        except ConnectionClosed:
            pass
        finally:
            self.close()

    def close(self) -> None:
        if self.closed:
            return
        self.flush()  # what this tick sent still goes out
        self.closed = True
        if self._on_copter_event in self.copter.listeners:
            self.copter.listeners.remove(self._on_copter_event)
        self.stream.close()
        if self._on_close is not None:
            self._on_close(self)

    def handle_bytes(self, data: bytes) -> None:
        """Decode and handle received bytes; never raises."""
        try:
            msgs = self.mav.parse_buffer(data) or []
        except Exception as exc:  # pymavlink raises MAVError (and worse) on some malformed input
            self.bad_packets += 1
            log.debug("dropped malformed MAVLink input: %s", exc)
            self.mav.buf = bytearray()
            self.mav.buf_index = 0
            return
        for msg in msgs:
            self.handle_message(msg)
        self.flush()

    def handle_message(self, msg: Any) -> None:
        """Handle one decoded message; never raises."""
        name = msg.get_type()
        if name == "BAD_DATA":
            self.bad_packets += 1
            return
        self.messages_received += 1
        handler = self._handlers.get(name)
        try:
            self.copter.handle_lead_message(
                msg.get_srcSystem(), _lead_position(msg) if name == "GLOBAL_POSITION_INT" else None
            )
            if handler is None:
                return
            handler(msg)
        except Exception:  # a bug or an absurd value must never take the vehicle down
            log.exception("error handling %s", name)

    def tick(self) -> None:
        """Send what is due at the copter's current simulated time."""
        if self.closed:
            return
        now = self.copter.time_s + 1e-6  # tolerate float accumulation of the physics steps
        if now >= self._next_heartbeat_s:
            self.send(telemetry.heartbeat(self.copter))
            self._next_heartbeat_s = max(self._next_heartbeat_s + 1.0, now + 0.5)
        if now >= self._next_stream_due_s:  # most physics steps have no stream due: skip the scan
            self._send_due_streams(now)
        if self._upload is not None:
            self._upload_tick(now)
        self.flush()

    def _on_copter_event(self, event: CopterEvent) -> None:
        if isinstance(event, StatusText):
            self.send_text(event.severity, event.text, event.id)
        elif isinstance(event, MissionItemReached):
            self.send(M.MAVLink_mission_item_reached_message(event.seq))
        elif isinstance(event, MissionCurrentChanged):
            self.send(telemetry.mission_current(self.copter))
        elif isinstance(event, HomeChanged):
            if self.copter.ready:
                self.send(telemetry.home_position(self.copter))
        elif isinstance(event, _ParamChanged):
            self._send_param(event.name, event.index)


def _lead_position(msg: Any) -> LeadPosition:
    return LeadPosition(
        msg.time_boot_ms, msg.lat, msg.lon, msg.alt, msg.relative_alt, msg.vx, msg.vy, msg.vz, msg.hdg
    )
