"""The asyncio MAVLink link: one pymavlink codec over one :class:`ByteStream`, talking to one vehicle.

How it receives, whom it takes as its vehicle, and how requests are retried: ``docs/design/mavlink.md``.
All errors derive from :class:`VehicleError`; this module re-exports them and
:class:`~swarm_follow.mavlink.mission.MissionItem`.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import logging
import math
from collections.abc import AsyncGenerator, Callable, Iterator, Sequence
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from swarm_follow.mavlink import mission, params
from swarm_follow.mavlink.codec import FastMAVLink
from swarm_follow.mavlink.connection import ByteStream, ConnectionClosed, StreamFile
from swarm_follow.mavlink.errors import (
    CommandRefused,
    CommandTimeout,
    LinkClosed,
    MAVLinkMessage,
    MissionError,
    NoVehicle,
    ParamError,
    VehicleError,
    VehicleTimeout,
    command_name,
    mission_result_name,
    result_name,
)
from swarm_follow.mavlink.framing import FrameDecoder
from swarm_follow.mavlink.mission import MissionItem
from swarm_follow.mavlink.subscription import CLOSED, Received, Subscription

__all__ = [
    "GCS_SYSTEM_ID",
    "MAV_COMP_ID_MISSIONPLANNER",
    "CommandRefused",
    "CommandTimeout",
    "LinkClosed",
    "MavlinkLink",
    "MissionError",
    "MissionItem",
    "NoVehicle",
    "ParamError",
    "Received",
    "VehicleError",
    "VehicleTimeout",
    "command_name",
    "mission_result_name",
    "result_name",
]

log = logging.getLogger(__name__)

Handler = Callable[[MAVLinkMessage], None]

MAV_COMP_ID_MISSIONPLANNER = 190
"""Component id a ground station uses (as Mission Planner does)."""
GCS_SYSTEM_ID = 255
"""System id of a ground station by convention."""

_MESSAGE_CLASSES: dict[str, Any] = {
    cls.msgname: cls for cls in mavlink.mavlink_map.values() if hasattr(cls, "msgname")
}


# ------------------------------------------------------------------------------------------------ the link


def _is_vehicle_heartbeat(msg: MAVLinkMessage) -> bool:
    return bool(msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID and msg.type != mavlink.MAV_TYPE_GCS)


class MavlinkLink:
    """An asyncio MAVLink 2 link to one vehicle over a byte stream (``docs/design/mavlink.md``)."""

    def __init__(
        self,
        stream: ByteStream,
        *,
        source_system: int = GCS_SYSTEM_ID,
        source_component: int = MAV_COMP_ID_MISSIONPLANNER,
        target_system: int | None = None,
        heartbeat_period_s: float | None = 1.0,
    ) -> None:
        if not 1 <= source_system <= 255 or not 0 <= source_component <= 255:
            raise ValueError(f"source system/component out of range: {source_system}/{source_component}")
        if target_system is not None and not 1 <= target_system <= 255:
            raise ValueError(f"target_system must be 1..255, got {target_system}")
        self.stream = stream
        """The byte stream under the link."""
        self._mav = FastMAVLink(StreamFile(stream), srcSystem=source_system, srcComponent=source_component)
        self._frames = FrameDecoder(self._mav)
        self.source_system = source_system
        """Our system id (255: a GCS)."""
        self.source_component = source_component
        """Our component id."""
        self.target_system: int | None = target_system
        """The vehicle's system id (configured, or fixed by its first HEARTBEAT)."""
        self.target_component: int | None = None
        """The vehicle autopilot's component id, fixed by its first HEARTBEAT."""
        self.heartbeat_period_s = heartbeat_period_s
        """Period of our own GCS HEARTBEAT (``None``: send none)."""
        self._handlers: dict[str, list[Handler]] = collections.defaultdict(list)
        self._raw_handlers: list[Handler] = []
        self._subscriptions: dict[str, list[Subscription]] = collections.defaultdict(list)
        self._last: dict[str, Received] = {}
        self._command_locks: dict[int, asyncio.Lock] = collections.defaultdict(asyncio.Lock)
        self._mission_lock = asyncio.Lock()
        self._param_locks: dict[str, asyncio.Lock] = collections.defaultdict(asyncio.Lock)
        self._target_found = asyncio.Event()
        self._closed = False
        self._running = False
        self._start_s: float | None = None
        self.bytes_received = 0
        """Bytes read from the stream."""
        self.packets_received = 0
        """Well-formed packets decoded (from every system)."""
        self.packets_ignored = 0
        """Decoded packets not from the target vehicle (kept out of state)."""
        self.packets_sent = 0
        """Packets sent."""

    # ----------------------------------------------------------------------------------------- lifecycle
    @property
    def bad_packets(self) -> int:
        """Malformed, CRC-bad or unknown-id chunks the codec skipped."""
        return self._frames.bad_packets

    @property
    def closed(self) -> bool:
        """True once the link has stopped (stream closed or :meth:`close` called)."""
        return self._closed

    def _loop_time(self) -> float:
        return asyncio.get_running_loop().time()

    @property
    def time_boot_ms(self) -> int:
        """Milliseconds since this link was created (for outgoing ``time_boot_ms`` fields)."""
        now_s = self._loop_time()
        if self._start_s is None:
            self._start_s = now_s
        return int((now_s - self._start_s) * 1000.0) & 0xFFFFFFFF

    async def run(self) -> None:
        """Receive and send heartbeats until the stream closes (returns) or the task is cancelled."""
        if self._running:
            raise RuntimeError("MavlinkLink.run() is already running")
        self._running = True
        if self._start_s is None:
            self._start_s = self._loop_time()
        try:
            async with asyncio.TaskGroup() as tg:
                receiver = tg.create_task(self._receive_loop(), name="mavlink-receive")
                heart = None
                if self.heartbeat_period_s is not None:
                    heart = tg.create_task(
                        self._heartbeat_loop(self.heartbeat_period_s), name="mavlink-heartbeat"
                    )
                await receiver
                if heart is not None:
                    heart.cancel()
        finally:
            self.close()

    def close(self) -> None:
        """Close the stream and fail every waiter with :class:`LinkClosed` (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self.stream.close()
        for subs in self._subscriptions.values():
            for sub in subs:
                sub.offer(CLOSED)
        self._target_found.set()  # wake waiters; they check `closed`

    async def _receive_loop(self) -> None:
        now = asyncio.get_running_loop().time
        while True:
            try:
                data = await self.stream.read()
            except ConnectionClosed:
                return
            self.bytes_received += len(data)
            for msg in self._frames.feed(data):
                self.packets_received += 1
                self._dispatch(msg, now())

    async def _heartbeat_loop(self, period_s: float) -> None:
        loop = asyncio.get_running_loop()
        next_s = loop.time()
        while not self._closed:
            try:
                self.send(
                    mavlink.MAVLink_heartbeat_message(
                        mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE, 3
                    )
                )
            except LinkClosed:
                return
            next_s += period_s
            now_s = loop.time()
            if next_s < now_s:  # we were paused: skip missed beats rather than sending a burst
                next_s = now_s + period_s
            await asyncio.sleep(next_s - now_s)

    # -------------------------------------------------------------------------------------------- receive
    def _dispatch(self, msg: MAVLinkMessage, received_s: float) -> None:
        for raw in list(self._raw_handlers):
            self._call(raw, msg)
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        msg_type = msg.get_type()
        if self.target_component is None:
            if (
                msg_type == "HEARTBEAT"
                and _is_vehicle_heartbeat(msg)
                and (self.target_system is None or src[0] == self.target_system)
            ):
                self.target_system, self.target_component = src
                self._target_found.set()
                log.debug("target vehicle %d/%d (autopilot %d)", src[0], src[1], msg.autopilot)
            else:
                self.packets_ignored += 1
                return
        if src != (self.target_system, self.target_component):
            self.packets_ignored += 1
            return
        self._last[msg_type] = Received(msg, received_s)
        for handler in list(self._handlers.get(msg_type, ())):
            self._call(handler, msg)
        for sub in list(self._subscriptions.get(msg_type, ())):
            try:
                matches = sub.predicate is None or sub.predicate(msg)
            except Exception:
                log.exception("predicate for %s failed", msg_type)
                matches = False
            if matches:
                sub.offer(msg)

    @staticmethod
    def _call(handler: Handler, msg: MAVLinkMessage) -> None:
        try:
            handler(msg)
        except Exception:
            log.exception("MAVLink handler %r failed on %s", handler, msg.get_type())

    def on(self, msg_type: str, handler: Handler) -> Callable[[], None]:
        """Call ``handler(msg)`` for every message of ``msg_type`` from the target; returns an unregister."""
        self._check_type(msg_type)
        self._handlers[msg_type].append(handler)

        def remove() -> None:
            with contextlib.suppress(ValueError):
                self._handlers[msg_type].remove(handler)

        return remove

    def on_any(self, handler: Handler) -> Callable[[], None]:
        """Call ``handler(msg)`` for every decoded message of every system; returns an unregister."""
        self._raw_handlers.append(handler)

        def remove() -> None:
            with contextlib.suppress(ValueError):
                self._raw_handlers.remove(handler)

        return remove

    def last(self, msg_type: str) -> MAVLinkMessage | None:
        """The latest message of ``msg_type`` from the target vehicle, or ``None``."""
        got = self._last.get(msg_type)
        return got.msg if got is not None else None

    def last_received(self, msg_type: str) -> Received | None:
        """The latest message of ``msg_type`` with its loop-clock receive time, or ``None``."""
        return self._last.get(msg_type)

    def age_s(self, msg_type: str) -> float:
        """Seconds (loop clock) since the latest ``msg_type`` from the target; ``inf`` if never."""
        got = self._last.get(msg_type)
        return math.inf if got is None else self._loop_time() - got.received_s

    @property
    def heartbeat_age_s(self) -> float:
        """Seconds since the vehicle's latest HEARTBEAT (``inf`` before the first): the link's health."""
        return self.age_s("HEARTBEAT")

    @staticmethod
    def _check_type(msg_type: str) -> None:
        if msg_type not in _MESSAGE_CLASSES:
            raise ValueError(f"unknown MAVLink message type {msg_type!r}")

    @contextlib.contextmanager
    def subscribe(
        self,
        msg_types: str | Sequence[str],
        predicate: Callable[[Any], bool] | None = None,
        *,
        maxsize: int = 256,
    ) -> Iterator[Subscription]:
        """Queue the target's messages of the given types that match ``predicate`` while in the block."""
        types = (msg_types,) if isinstance(msg_types, str) else tuple(msg_types)
        for t in types:
            self._check_type(t)
        sub = Subscription(types, predicate, maxsize)
        if self._closed:
            sub.offer(CLOSED)
        for t in types:
            self._subscriptions[t].append(sub)
        try:
            yield sub
        finally:
            for t in types:
                with contextlib.suppress(ValueError):
                    self._subscriptions[t].remove(sub)

    async def wait_for(
        self,
        msg_type: str,
        predicate: Callable[[Any], bool] | None = None,
        *,
        timeout_s: float | None = 5.0,
    ) -> MAVLinkMessage:
        """The next message of ``msg_type`` from the target matching ``predicate``.

        Raises :class:`VehicleTimeout` after ``timeout_s`` (``None``: wait forever), :class:`LinkClosed` if
        the link closes first.
        """
        with self.subscribe(msg_type, predicate, maxsize=1) as sub:
            try:
                return await sub.get(timeout_s)
            except TimeoutError:
                raise VehicleTimeout(f"no {msg_type} from the vehicle within {timeout_s:g} s") from None

    async def messages(self, msg_type: str, *, maxsize: int = 64) -> AsyncGenerator[MAVLinkMessage, None]:
        """Every further ``msg_type`` message from the target (oldest dropped beyond ``maxsize`` unread).

        Ends by raising :class:`LinkClosed` when the link closes.
        """
        with self.subscribe(msg_type, maxsize=maxsize) as sub:
            while True:
                yield await sub.get(None)

    async def wait_target(self, timeout_s: float | None = 10.0) -> tuple[int, int]:
        """Wait until a vehicle HEARTBEAT fixed the target; returns (system, component)."""
        try:
            async with asyncio.timeout(timeout_s):
                while self.target_component is None and not self._closed:
                    await self._target_found.wait()
        except TimeoutError:
            who = f"system {self.target_system}" if self.target_system is not None else "any vehicle"
            raise VehicleTimeout(f"no HEARTBEAT from {who} within {timeout_s:g} s") from None
        if self.target_component is None:
            raise LinkClosed("MAVLink link closed before a vehicle HEARTBEAT")
        assert self.target_system is not None
        return self.target_system, self.target_component

    def _target(self) -> tuple[int, int]:
        if self.target_system is None or self.target_component is None:
            raise NoVehicle("no vehicle HEARTBEAT received yet: no target to address")
        return self.target_system, self.target_component

    # ----------------------------------------------------------------------------------------------- send
    def send(self, msg: MAVLinkMessage) -> None:
        """Encode (with the next sequence number) and write one message. Raises :class:`LinkClosed`."""
        if self._closed or self.stream.closed:
            raise LinkClosed("MAVLink link closed")
        self._mav.send(msg)
        self.packets_sent += 1

    def send_message(self, msg_type: str, **fields: Any) -> MAVLinkMessage:
        """Build and send a message by name; ``target_system``/``target_component`` default to the target.

        Raises ``ValueError`` naming unknown or missing fields; returns the message sent.
        """
        msg = self.build(msg_type, **fields)
        self.send(msg)
        return msg

    def build(self, msg_type: str, **fields: Any) -> MAVLinkMessage:
        """Build (not send) a message by name, as :meth:`send_message` does."""
        self._check_type(msg_type)
        cls = _MESSAGE_CLASSES[msg_type]
        names = list(cls.fieldnames)
        unknown = sorted(set(fields) - set(names))
        if unknown:
            raise ValueError(f"{msg_type} has no field(s) {', '.join(unknown)}")
        if "target_system" in names and "target_system" not in fields:
            fields["target_system"] = self._target()[0]
        if "target_component" in names and "target_component" not in fields:
            fields["target_component"] = self._target()[1]
        for name, value in list(fields.items()):
            if isinstance(value, str):
                fields[name] = value.encode("ascii")
        try:
            return cls(**fields)
        except TypeError as exc:
            raise ValueError(f"cannot build {msg_type}: {exc}") from None

    # ----------------------------------------------------------------------------------------- commands
    async def command_long(
        self,
        command: int,
        *params: float,
        retries: int = 3,
        timeout_s: float = 1.0,
        in_progress_timeout_s: float = 10.0,
    ) -> int:
        """Send COMMAND_LONG and return the MAV_RESULT of the matching COMMAND_ACK.

        Up to 7 params (missing ones are 0). The command is retransmitted (``confirmation`` counting up)
        when no ACK comes within ``timeout_s``, at most ``retries`` times; then :class:`CommandTimeout`.
        ``MAV_RESULT_IN_PROGRESS`` ACKs extend the wait by ``in_progress_timeout_s`` each without resending.
        Commands with the same id are serialised, so ACKs cannot be confused between them.
        """
        if len(params) > 7:
            raise ValueError(f"COMMAND_LONG takes at most 7 params, got {len(params)}")
        values = [float(p) for p in params] + [0.0] * (7 - len(params))
        name = command_name(command)

        def is_ours(ack: Any) -> bool:
            return bool(ack.command == command and ack.target_system in (0, self.source_system))

        async with self._command_locks[command]:
            target_system, target_component = self._target()
            with self.subscribe("COMMAND_ACK", is_ours) as sub:
                for attempt in range(retries + 1):
                    self.send(
                        mavlink.MAVLink_command_long_message(
                            target_system, target_component, command, min(attempt, 255), *values
                        )
                    )
                    wait_s = timeout_s
                    while True:
                        try:
                            ack = await sub.get(wait_s)
                        except TimeoutError:
                            break
                        if ack.result != mavlink.MAV_RESULT_IN_PROGRESS:
                            return int(ack.result)
                        wait_s = in_progress_timeout_s
        raise CommandTimeout(f"{name}: no COMMAND_ACK after {retries + 1} attempts {timeout_s:g} s apart")

    # ------------------------------------------------------------------------------------------- params
    async def get_param(self, name: str, *, retries: int = 3, timeout_s: float = 1.0) -> float:
        """Read a parameter (PARAM_REQUEST_READ → PARAM_VALUE). Raises :class:`ParamError`."""
        raw = params.check_param_name(name)
        async with self._param_locks[name]:
            ts, tc = self._target()
            request = mavlink.MAVLink_param_request_read_message(ts, tc, raw, -1)
            with self.subscribe("PARAM_VALUE", params.is_param(name)) as sub:
                return await params.exchange(sub, self.send, name, request, retries, timeout_s)

    async def set_param(
        self,
        name: str,
        value: float,
        *,
        param_type: int = mavlink.MAV_PARAM_TYPE_REAL32,
        retries: int = 3,
        timeout_s: float = 1.0,
    ) -> float:
        """Write a parameter (PARAM_SET → PARAM_VALUE) and return the value the vehicle reports.

        Raises :class:`ParamError` when there is no answer or the vehicle kept another value.
        """
        raw = params.check_param_name(name)
        if not math.isfinite(value):
            raise ValueError(f"parameter {name!r}: value must be finite, got {value!r}")
        async with self._param_locks[name]:
            ts, tc = self._target()
            request = mavlink.MAVLink_param_set_message(ts, tc, raw, float(value), param_type)
            with self.subscribe("PARAM_VALUE", params.is_param(name)) as sub:
                got = await params.exchange(sub, self.send, name, request, retries, timeout_s)
        if not math.isclose(got, params.float32(value), rel_tol=1e-6, abs_tol=1e-6):
            raise ParamError(f"parameter {name!r}: set to {value!r} but the vehicle kept {got!r}")
        return got

    # ------------------------------------------------------------------------------------------ missions
    async def upload_mission(
        self,
        items: Sequence[MissionItem],
        *,
        mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION,
        retries: int = 5,
        timeout_s: float = 1.5,
    ) -> None:
        """Upload a mission with the MAVLink mission protocol.

        MISSION_COUNT, then the vehicle requests each item (MISSION_REQUEST_INT, answered with
        MISSION_ITEM_INT; legacy MISSION_REQUEST, answered with MISSION_ITEM) and ends with MISSION_ACK.
        When nothing arrives within ``timeout_s`` the last message sent is retransmitted, at most
        ``retries`` times in a row; then :class:`MissionError`. A non-accepted ACK raises
        :class:`MissionError` with the vehicle's MAV_MISSION_RESULT.
        """
        items = list(items)
        for index, item in enumerate(items):
            mission.check(item, index)
        count = len(items)
        if count > 0xFFFF:
            raise ValueError(f"a mission has at most 65535 items, got {count}")

        def is_ours(msg: Any) -> bool:
            return bool(
                getattr(msg, "mission_type", 0) == mission_type
                and msg.target_system in (0, self.source_system)
            )

        async with self._mission_lock:
            target = self._target()
            with self.subscribe(("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"), is_ours) as sub:
                await mission.upload(
                    mission.Exchange(sub, self.send, target, mission_type, retries, timeout_s), items
                )

    async def clear_mission(
        self,
        *,
        mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION,
        retries: int = 3,
        timeout_s: float = 1.0,
    ) -> None:
        """Delete the vehicle's mission (MISSION_CLEAR_ALL → MISSION_ACK)."""
        async with self._mission_lock:
            target = self._target()

            def is_ours(msg: Any) -> bool:
                return bool(getattr(msg, "mission_type", 0) == mission_type)

            with self.subscribe("MISSION_ACK", is_ours) as sub:
                await mission.clear(
                    mission.Exchange(sub, self.send, target, mission_type, retries, timeout_s)
                )
