"""The `Vehicle` API: one ArduCopter over a :class:`~swarm_follow.mavlink.link.MavlinkLink`, units in names.

Usage::

    async with Vehicle.connect("tcp:127.0.0.1:5760") as vehicle:      # or a ByteStream
        await vehicle.wait_ready(timeout_s=60)
        await vehicle.set_mode("GUIDED")
        await vehicle.arm()
        await vehicle.takeoff(20.0)
        await vehicle.wait_altitude(20.0, tolerance_m=1.0, timeout_s=30)
        vehicle.send_velocity_ned(5.0, 0.0, 0.0, yaw_rad=0.0)      # re-send faster than GUID_TIMEOUT (3 s)
        async for pos in vehicle.positions(): ...

Commands are COMMAND_LONG with ACK, retried on silence (:class:`CommandTimeout` when all attempts go
unanswered). A refused command raises one :class:`CommandRefused` naming the command and ArduPilot's
MAV_RESULT, with the STATUSTEXT the vehicle sent about it (ArduPilot explains PreArm failures that way,
sometimes just after the ACK, so a refusal waits a moment for it). Everything raises a :class:`VehicleError`.

Guided targets use SET_POSITION_TARGET_GLOBAL_INT in ``MAV_FRAME_GLOBAL_RELATIVE_ALT_INT`` (6). Its
``type_mask`` bits *ignore* fields: bits 0–2 position, 3–5 velocity, 6–8 acceleration, 10 yaw, 11 yaw rate.
Velocity + yaw is ``0x09C7`` (position, accel and yaw rate ignored); position + yaw is ``0x09F8`` (velocity,
accel and yaw rate ignored). Yaw is always sent: when both yaw fields are ignored ArduCopter falls back to
WP_YAW_BEHAVIOR and turns the nose by itself. Velocity is earth-frame NED (m/s), yaw a compass angle
(rad, 0 = north, clockwise). ArduCopter drops a velocity target after GUID_TIMEOUT (3 s): re-send at ≥ 1 Hz.

Readiness (:meth:`Vehicle.wait_ready`) follows ArduPilot's autotest: a HEARTBEAT, GPS 3D fix, the EKF
flags ATTITUDE, VEL_H, VEL_V, POS_H_REL, PRED_POS_H_REL, POS_H_ABS, POS_V_ABS, PRED_POS_H_ABS (and no
GPS-glitch/accel-error/constant-position flag), HOME_POSITION received, and the SYS_STATUS pre-arm check
bit healthy when the vehicle reports it.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
from collections.abc import AsyncIterator, Mapping, Sequence
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from swarm_follow.mavlink.connection import ByteStream
from swarm_follow.mavlink.connstr import DEFAULT_BAUD, ConnectionSpec, open_connection
from swarm_follow.mavlink.guided import (
    TYPE_MASK_POSITION_YAW,
    TYPE_MASK_VELOCITY_ACCEL_YAW,
    TYPE_MASK_VELOCITY_YAW,
    GuidedTargets,
    check_finite,
    horizontal_distance_m,
)
from swarm_follow.mavlink.link import (
    GCS_SYSTEM_ID,
    MAV_COMP_ID_MISSIONPLANNER,
    CommandRefused,
    CommandTimeout,
    LinkClosed,
    MavlinkLink,
    MissionError,
    MissionItem,
    NoVehicle,
    ParamError,
    VehicleError,
    VehicleTimeout,
    command_name,
    result_name,
)
from swarm_follow.mavlink.telemetry import (
    ATTITUDE_MAX_AGE_S,
    COPTER_MODES,
    EKF_BAD_FLAGS,
    EKF_REQUIRED_FLAGS,
    STREAM_MESSAGES,
    HeadingRateFilter,
    Home,
    Position,
    Readiness,
    ends_a_text,
    mode_name,
    mode_number,
)

__all__ = [
    "ATTITUDE_MAX_AGE_S",
    "COPTER_MODES",
    "EKF_BAD_FLAGS",
    "EKF_REQUIRED_FLAGS",
    "STREAM_MESSAGES",
    "TYPE_MASK_POSITION_YAW",
    "TYPE_MASK_VELOCITY_ACCEL_YAW",
    "TYPE_MASK_VELOCITY_YAW",
    "CommandRefused",
    "CommandTimeout",
    "HeadingRateFilter",
    "Home",
    "LinkClosed",
    "MissionError",
    "MissionItem",
    "NoVehicle",
    "NotReady",
    "ParamError",
    "Position",
    "Readiness",
    "Vehicle",
    "VehicleError",
    "VehicleTimeout",
    "horizontal_distance_m",
    "mode_name",
    "mode_number",
]

_ARM_FORCE_MAGIC = 21196


class NotReady(VehicleTimeout):
    """:meth:`Vehicle.wait_ready` timed out; the message lists what was still missing."""

    def __init__(self, timeout_s: float, missing: Sequence[str]) -> None:
        super().__init__(f"vehicle not ready after {timeout_s:g} s: {'; '.join(missing)}")
        self.missing = list(missing)
        """The readiness checks that had not passed."""


def _check_message_rates(rates_hz: Mapping[str, float]) -> None:
    """Refuse (ValueError) an unknown message name or a rate that is not a positive number of Hz."""
    for name, rate_hz in rates_hz.items():
        if not hasattr(mavlink, f"MAVLINK_MSG_ID_{name}"):
            raise ValueError(f"unknown MAVLink message {name!r}")
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"{name}: rate must be a positive number of Hz, got {rate_hz!r}")


class Vehicle(GuidedTargets):
    """One ArduCopter (see the module docstring). Build with :meth:`connect`, or over a running link."""

    @classmethod
    @contextlib.asynccontextmanager
    async def connect(
        cls,
        conn: str | ConnectionSpec | ByteStream,
        *,
        baud: int = DEFAULT_BAUD,
        target_system: int | None = None,
        source_system: int = GCS_SYSTEM_ID,
        source_component: int = MAV_COMP_ID_MISSIONPLANNER,
        connect_timeout_s: float = 10.0,
        heartbeat_timeout_s: float | None = 10.0,
        stream_rate_hz: float | None = 10.0,
    ) -> AsyncIterator[Vehicle]:
        """Open ``conn`` (connection string, parsed spec or byte stream), run the link, yield the vehicle.

        Waits for the vehicle's first HEARTBEAT (unless ``heartbeat_timeout_s`` is ``None``) and asks for
        telemetry at ``stream_rate_hz`` (unless ``None``). On exit the link stops and the stream closes.
        """
        if isinstance(conn, str | ConnectionSpec):
            stream = await open_connection(conn, baud=baud, connect_timeout_s=connect_timeout_s)
        else:
            stream = conn
        link = MavlinkLink(
            stream,
            source_system=source_system,
            source_component=source_component,
            target_system=target_system,
        )
        runner = asyncio.create_task(link.run(), name="mavlink-link")
        try:
            vehicle = cls(link)
            if heartbeat_timeout_s is not None:
                await vehicle.wait_heartbeat(heartbeat_timeout_s)
                if stream_rate_hz is not None:
                    await vehicle.request_streams(stream_rate_hz)
            yield vehicle
        finally:
            link.close()
            runner.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await runner

    async def request_streams(self, rate_hz: float = 10.0) -> dict[str, str]:
        """Ask for telemetry: REQUEST_DATA_STREAM (all streams) and MAV_CMD_SET_MESSAGE_INTERVAL.

        HOME_POSITION is asked for at most 1 Hz. Returns each message's MAV_RESULT name (or
        ``"no answer"``); an unsupported message does not raise.
        """
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"rate_hz must be a positive number, got {rate_hz!r}")
        ts, tc = await self.link.wait_target(10.0)
        stream_rate_hz = min(max(1, round(rate_hz)), 0xFFFF)  # an integer field: 0 would stop the streams
        self.link.send(
            mavlink.MAVLink_request_data_stream_message(
                ts, tc, mavlink.MAV_DATA_STREAM_ALL, stream_rate_hz, 1
            )
        )
        return await self._set_message_intervals(
            {name: min(rate_hz, 1.0) if name == "HOME_POSITION" else rate_hz for name in STREAM_MESSAGES}
        )

    async def request_messages(self, rates_hz: Mapping[str, float]) -> dict[str, str]:
        """Ask for these messages at these rates and for no others: every stream group is stopped first
        (REQUEST_DATA_STREAM, all streams, stop; ArduPilot then sends none of the groups' messages,
        ``GCS_MAVLINK::handle_request_data_stream`` in libraries/GCS_MAVLink/GCS_Param.cpp), then each message
        gets its interval (MAV_CMD_SET_MESSAGE_INTERVAL). HEARTBEAT and STATUSTEXT come regardless.

        Returns each message's MAV_RESULT name (or ``"no answer"``); an unsupported message does not raise, a
        lost link does."""
        _check_message_rates(rates_hz)  # before anything is sent
        ts, tc = await self.link.wait_target(10.0)
        self.link.send(mavlink.MAVLink_request_data_stream_message(ts, tc, mavlink.MAV_DATA_STREAM_ALL, 0, 0))
        return await self._set_message_intervals(rates_hz)

    async def set_message_interval(self, name: str, rate_hz: float) -> str:
        """Ask for one message at ``rate_hz`` (MAV_CMD_SET_MESSAGE_INTERVAL), beside whatever else comes.
        Returns the MAV_RESULT name, or ``"no answer"``; a refusal does not raise, a lost link does."""
        return (await self._set_message_intervals({name: rate_hz}))[name]

    async def _set_message_intervals(self, rates_hz: Mapping[str, float]) -> dict[str, str]:
        _check_message_rates(rates_hz)
        results: dict[str, str] = {}
        for name, rate_hz in rates_hz.items():
            msg_id = getattr(mavlink, f"MAVLINK_MSG_ID_{name}")
            try:
                result = await self.link.command_long(
                    mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / rate_hz, retries=2, timeout_s=0.5
                )
                results[name] = result_name(result)
            except CommandTimeout:
                results[name] = "no answer"
        return results

    async def wait_ready(self, timeout_s: float = 60.0, *, require_prearm: bool = True) -> None:
        """Wait until the readiness checks pass; raises :class:`NotReady` listing what is missing.

        While HOME_POSITION is missing it is requested (MAV_CMD_REQUEST_MESSAGE) every 2 s.
        """
        loop = asyncio.get_running_loop()
        deadline_s = loop.time() + timeout_s
        next_home_request_s = loop.time()
        while True:
            missing = self.readiness().missing(require_prearm=require_prearm)
            if not missing:
                return
            now_s = loop.time()
            if now_s >= deadline_s:
                raise NotReady(timeout_s, missing)
            if self.link.last("HOME_POSITION") is None and now_s >= next_home_request_s and self.system_id:
                next_home_request_s = now_s + 2.0
                self.link.send_message(
                    "COMMAND_LONG",
                    command=mavlink.MAV_CMD_REQUEST_MESSAGE,
                    confirmation=0,
                    param1=mavlink.MAVLINK_MSG_ID_HOME_POSITION,
                    param2=0, param3=0, param4=0, param5=0, param6=0, param7=0,
                )  # fmt: skip
            await asyncio.sleep(min(0.25, max(deadline_s - now_s, 0.0)))

    async def command(self, command: int, *params: float, retries: int = 3, timeout_s: float = 1.0) -> None:
        """Send a COMMAND_LONG; raise :class:`CommandRefused` unless ACCEPTED, :class:`CommandTimeout` on silence."""
        sent_s = self._now_s()
        result = await self.link.command_long(command, *params, retries=retries, timeout_s=timeout_s)
        if result != mavlink.MAV_RESULT_ACCEPTED:
            raise CommandRefused(command_name(command), result_name(result), await self._explanation(sent_s))

    async def _explanation(self, since_s: float, wait_s: float = 0.3) -> str | None:
        """The latest STATUSTEXT since ``since_s``; waits up to ``wait_s`` for one when there is none yet."""
        texts = [t for t in self._statustexts if t[0] >= since_s]
        if not texts:
            with contextlib.suppress(VehicleTimeout, LinkClosed):
                await self.link.wait_for("STATUSTEXT", ends_a_text, timeout_s=wait_s)
                return self._statustexts[-1][2] if self._statustexts else None
            return None
        warnings = [t for t in texts if t[1] <= mavlink.MAV_SEVERITY_WARNING]
        return (warnings or texts)[-1][2]

    async def _wait_heartbeat_where(self, what: str, predicate: Any, timeout_s: float) -> None:
        hb = self.link.last("HEARTBEAT")
        if hb is not None and predicate(hb):
            return
        try:
            await self.link.wait_for("HEARTBEAT", predicate, timeout_s=timeout_s)
        except VehicleTimeout:
            raise VehicleTimeout(f"{what} not confirmed by HEARTBEAT within {timeout_s:g} s") from None

    async def set_mode(self, mode: str | int, *, timeout_s: float = 3.0) -> None:
        """Change flight mode (name or number) and wait until HEARTBEAT shows it.

        MAV_CMD_DO_SET_MODE with ACK first; if the vehicle does not support that command (or stays
        silent), the SET_MODE message, re-sent each second until HEARTBEAT confirms.
        """
        number = mode_number(mode)
        name = mode_name(number)
        try:
            result: int | None = await self.link.command_long(
                mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, number, retries=2
            )
        except CommandTimeout:
            result = None
        if result == mavlink.MAV_RESULT_ACCEPTED:
            await self._wait_heartbeat_where(f"mode {name}", lambda hb: hb.custom_mode == number, timeout_s)
            return
        if result is not None and result != mavlink.MAV_RESULT_UNSUPPORTED:
            raise CommandRefused(
                f"{command_name(mavlink.MAV_CMD_DO_SET_MODE)}({name})",
                result_name(result),
                await self._explanation(self._now_s() - 1.0),
            )
        loop = asyncio.get_running_loop()
        deadline_s = loop.time() + timeout_s
        while True:
            self.link.send_message(
                "SET_MODE", base_mode=mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom_mode=number
            )
            remaining_s = deadline_s - loop.time()
            try:
                await self._wait_heartbeat_where(
                    f"mode {name}", lambda hb: hb.custom_mode == number, min(1.0, max(remaining_s, 0.0))
                )
                return
            except VehicleTimeout:
                if loop.time() >= deadline_s:
                    raise VehicleTimeout(
                        f"mode {name} (SET_MODE) not confirmed by HEARTBEAT within {timeout_s:g} s"
                    ) from None

    async def arm(self, *, force: bool = False, timeout_s: float = 3.0) -> None:
        """Arm (``force`` skips the pre-arm checks) and wait until HEARTBEAT shows it armed."""
        await self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, _ARM_FORCE_MAGIC if force else 0)
        await self._wait_heartbeat_where("arming", lambda hb: hb.base_mode & 128, timeout_s)

    async def disarm(self, *, force: bool = False, timeout_s: float = 3.0) -> None:
        """Disarm (``force``: even in flight, the motors stop) and wait until HEARTBEAT shows it."""
        await self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, _ARM_FORCE_MAGIC if force else 0)
        await self._wait_heartbeat_where("disarming", lambda hb: not hb.base_mode & 128, timeout_s)

    async def takeoff(self, alt_m: float) -> None:
        """MAV_CMD_NAV_TAKEOFF to ``alt_m`` above home (needs GUIDED and armed; does not wait)."""
        check_finite(alt_m=alt_m)
        if alt_m <= 0:
            raise ValueError(f"take-off altitude must be positive, got {alt_m} m")
        await self.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, 0, 0, alt_m)

    async def wait_altitude(
        self, alt_m: float, tolerance_m: float = 0.5, timeout_s: float = 30.0
    ) -> Position:
        """Wait until the altitude above home is within ``tolerance_m`` of ``alt_m``; returns that sample."""
        pos = self.position
        if pos is not None and abs(pos.alt_rel_m - alt_m) <= tolerance_m:
            return pos
        try:
            async with asyncio.timeout(timeout_s), contextlib.aclosing(self.positions()) as positions:
                async for pos in positions:
                    if abs(pos.alt_rel_m - alt_m) <= tolerance_m:
                        return pos
        except TimeoutError:
            pass
        now = self.position
        at = f"{now.alt_rel_m:.1f} m" if now is not None else "unknown"
        raise VehicleTimeout(
            f"altitude {alt_m:g} ± {tolerance_m:g} m not reached within {timeout_s:g} s (at {at})"
        )

    async def start_mission(self) -> None:
        """MAV_CMD_MISSION_START (in AUTO, armed): fly the uploaded mission from its first item."""
        await self.command(mavlink.MAV_CMD_MISSION_START, 0, 0)

    async def upload_mission(self, items: Sequence[MissionItem]) -> None:
        """Upload a mission (for ArduPilot item 0 is home and is overwritten by it)."""
        await self.link.upload_mission(items)

    async def get_param(self, name: str) -> float:
        """Read a parameter's value."""
        return await self.link.get_param(name)

    async def set_param(self, name: str, value: float) -> float:
        """Write a parameter; returns the value the vehicle reports (raises :class:`ParamError` if not kept)."""
        return await self.link.set_param(name, value)

    async def land(self) -> None:
        """Switch to LAND: descend where it is, disarm on the ground."""
        await self.set_mode("LAND")

    async def rtl(self) -> None:
        """Switch to RTL: climb to RTL_ALT, return home, land."""
        await self.set_mode("RTL")

    async def brake(self) -> None:
        """Switch to BRAKE: stop as fast as possible and hold position."""
        await self.set_mode("BRAKE")
