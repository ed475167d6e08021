"""The errors of the MAVLink link and the Vehicle API (all derive from :class:`VehicleError`), and the names
of MAV_CMD, MAV_RESULT and MAV_MISSION_RESULT values for their messages."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol, TypeAlias

from pymavlink.dialects.v20 import ardupilotmega as mavlink

__all__ = [
    "CommandRefused",
    "CommandTimeout",
    "LinkClosed",
    "MAVLinkMessage",
    "MissionError",
    "NoVehicle",
    "ParamError",
    "Replies",
    "Send",
    "VehicleError",
    "VehicleTimeout",
    "command_name",
    "mission_result_name",
    "result_name",
]

MAVLinkMessage: TypeAlias = Any
"""A decoded pymavlink message (fields are dynamic attributes, so it is typed loosely)."""
Send = Callable[[MAVLinkMessage], None]
"""Encode and write one message (:meth:`~swarm_follow.mavlink.link.MavlinkLink.send`)."""


class Replies(Protocol):
    """The matching messages a request waits for (a link subscription)."""

    async def get(self, timeout_s: float | None) -> MAVLinkMessage: ...


class VehicleError(Exception):
    """Base of every error of the MAVLink link and the Vehicle API."""


class LinkClosed(VehicleError):
    """The link's byte stream is closed: nothing more can be sent or received."""


class NoVehicle(VehicleError):
    """No target vehicle yet (no vehicle HEARTBEAT received), so there is nobody to address."""


class VehicleTimeout(VehicleError, TimeoutError):
    """Something expected from the vehicle did not arrive in time."""


class CommandTimeout(VehicleTimeout):
    """A command (or request) got no answer after all its retransmissions."""


class CommandRefused(VehicleError):
    """The vehicle answered a command with a result other than MAV_RESULT_ACCEPTED."""

    def __init__(self, command_name: str, result_name: str, statustext: str | None = None) -> None:
        detail = f" ({statustext})" if statustext else ""
        super().__init__(f"{command_name} refused: {result_name}{detail}")
        self.command_name = command_name
        """The command's MAV_CMD name, e.g. ``MAV_CMD_COMPONENT_ARM_DISARM``."""
        self.result_name = result_name
        """The vehicle's MAV_RESULT name, e.g. ``MAV_RESULT_FAILED``."""
        self.statustext = statustext
        """The STATUSTEXT the vehicle sent while refusing (ArduPilot explains PreArm failures so)."""


class ParamError(VehicleError):
    """A parameter could not be read or written (unknown name, value not kept)."""


class MissionError(VehicleError):
    """A mission upload failed (rejected by the vehicle, or the protocol stalled)."""


def command_name(command: int) -> str:
    """The MAV_CMD name of a command id (``MAV_CMD_<id>`` for ids the dialect does not know)."""
    entry = mavlink.enums["MAV_CMD"].get(command)
    return entry.name if entry is not None else f"MAV_CMD_{command}"


def result_name(result: int) -> str:
    """The MAV_RESULT name of a command result."""
    entry = mavlink.enums["MAV_RESULT"].get(result)
    return entry.name if entry is not None else f"MAV_RESULT_{result}"


def mission_result_name(result: int) -> str:
    """The MAV_MISSION_RESULT name of a mission ACK type."""
    entry = mavlink.enums["MAV_MISSION_RESULT"].get(result)
    return entry.name if entry is not None else f"MAV_MISSION_RESULT_{result}"
