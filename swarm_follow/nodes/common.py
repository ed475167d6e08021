"""What the master and follower nodes share: their I/O bundle, log sinks, and the state-packet helpers."""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from swarm_follow.clock import Clock
from swarm_follow.core import wire
from swarm_follow.core.formation_frame import FormationFrame
from swarm_follow.core.geo import GeoError, LocalFrame, thrust_vector_heading_rad, wrap_pi
from swarm_follow.freshness import NodeFreshness

log = logging.getLogger("swarm_follow.node")

TELEMETRY_RATE_HZ = 20.0
"""Rate at which a node asks its flight controller for position and attitude telemetry unless it says
otherwise: the master's (twice its default broadcast rate); a follower asks at its control rate."""

SLOW_TELEMETRY_RATE_HZ = 2.0
"""Rate of everything else a node reads (status, GPS, EKF, battery, GPS time): enough for readiness and
health. HOME_POSITION comes at 1 Hz."""

FAST_MESSAGES = ("GLOBAL_POSITION_INT", "ATTITUDE")

SLOW_MESSAGES = ("SYS_STATUS", "GPS_RAW_INT", "EKF_STATUS_REPORT", "BATTERY_STATUS", "SYSTEM_TIME")
"""The slow messages a node reads: readiness (SYS_STATUS, GPS_RAW_INT, EKF_STATUS_REPORT), the battery
(BATTERY_STATUS), the GPS time its replay-protection stamps start from (SYSTEM_TIME)."""


class LogSink(Protocol):
    """Where a node writes one row per sample (a CSV file in a run folder, or memory)."""

    def row(self, **values: Any) -> None: ...


@dataclass
class MemoryLog:
    """A :class:`LogSink` that keeps rows in a list (virtual-time runs and tests)."""

    rows: list[dict[str, Any]] = field(default_factory=list)

    def row(self, **values: Any) -> None:
        self.rows.append(values)

    def __iter__(self) -> Iterator[dict[str, Any]]:
        return iter(self.rows)


class Publisher(Protocol):
    def publish(self, data: bytes) -> None: ...


class Subscriber(Protocol):
    async def recv(self) -> Any: ...

    def poll(self) -> list[Any]: ...


@dataclass
class NodeIO:
    """The I/O shells a node is built on."""

    vehicle: Any
    """A connected :class:`swarm_follow.mavlink.vehicle.Vehicle`."""
    publisher: Publisher
    """Where this node's state packets go."""
    subscriber: Subscriber
    """Where the other nodes' state packets come from."""
    clock: Clock
    """Scheduling clock (simulated seconds)."""
    log: LogSink | None = None
    """One row per sample; None logs nothing."""
    key: bytes | None = None
    """Pre-shared HMAC key for state packets; None sends and accepts untagged packets."""
    freshness: NodeFreshness | None = None
    """Replay-protection memory (stamps sent and accepted); None: a fresh one in memory."""

    def node_freshness(self) -> NodeFreshness:
        """:attr:`freshness`, created in memory on first use when none was given."""
        if self.freshness is None:
            self.freshness = NodeFreshness(None, self.key)
        return self.freshness


@dataclass(frozen=True)
class OwnFix:
    """The vehicle's latest position fix, in the node's local frame."""

    time_s: float
    """Clock time at which the fix was received (simulated seconds)."""
    time_boot_ms: int
    lat_deg: float
    lon_deg: float
    alt_rel_m: float
    pos_ned_m: np.ndarray
    vel_ned_m_s: np.ndarray
    heading_rad: float
    """The heading the autopilot holds (:func:`~swarm_follow.core.geo.thrust_vector_heading_rad`), in [0, 2π)."""
    heading_rate_rad_s: float
    euler_yaw_rad: float = math.nan
    """ATTITUDE's Euler yaw ψ (NaN without ATTITUDE): off the held heading by ≈ φθ/2 when rolled and pitched."""

    def columns(self) -> dict[str, float]:
        """The own-state log columns both nodes write (``runlog``'s ``_OWN_STATE``)."""
        return {
            "lat_deg": self.lat_deg,
            "lon_deg": self.lon_deg,
            "alt_rel_m": self.alt_rel_m,
            **ned_columns("", self.pos_ned_m, self.vel_ned_m_s),
        }


_NED_COLUMN_NAMES: dict[str, tuple[str, ...]] = {}
""":func:`ned_columns`' six names for each prefix, built once."""


def ned_columns(prefix: str, pos_ned_m: Iterable[float], vel_ned_m_s: Iterable[float]) -> dict[str, float]:
    """The six log columns of a position and velocity: ``<prefix>north_m``, ``_east_m``, ``_down_m``,
    ``<prefix>vel_n_m_s``, ``vel_e_m_s``, ``vel_d_m_s`` (``runlog``'s column names)."""
    names = _NED_COLUMN_NAMES.get(prefix)
    if names is None:
        names = _NED_COLUMN_NAMES[prefix] = tuple(
            prefix + name for name in ("north_m", "east_m", "down_m", "vel_n_m_s", "vel_e_m_s", "vel_d_m_s")
        )
    north, east, down = floats3(pos_ned_m)
    vel_n, vel_e, vel_d = floats3(vel_ned_m_s)
    return {
        names[0]: north,
        names[1]: east,
        names[2]: down,
        names[3]: vel_n,
        names[4]: vel_e,
        names[5]: vel_d,
    }


def floats3(values: Iterable[float]) -> list[float]:
    """Three values as Python floats (an array's ``tolist``, the same numbers as ``float`` of each)."""
    if type(values) is np.ndarray and values.dtype == np.float64 and values.shape == (3,):
        return values.tolist()
    first, second, third = (float(x) for x in values)
    return [first, second, third]


def separation_m(a_ned_m: Iterable[float], b_ned_m: Iterable[float]) -> float:
    """The distance between two NED points, on floats (the same number as ``np.linalg.norm(a - b)``)."""
    a_north_m, a_east_m, a_down_m = floats3(a_ned_m)
    b_north_m, b_east_m, b_down_m = floats3(b_ned_m)
    dn, de, dd = a_north_m - b_north_m, a_east_m - b_east_m, a_down_m - b_down_m
    return math.sqrt(dn * dn + de * de + dd * dd)


def own_fix(vehicle: Any, frame: LocalFrame, clock: Clock) -> OwnFix | None:
    """The vehicle's latest position and attitude as an :class:`OwnFix`, or None before any telemetry."""
    pos = vehicle.position
    if pos is None:
        return None
    north_m, east_m, _ = frame.to_ned(pos.lat_deg, pos.lon_deg, frame.ref_alt_m)
    received_loop_s = getattr(pos, "received_s", None)
    time_s = clock.now_s() if received_loop_s is None else received_loop_s * clock.speedup
    attitude = vehicle.link.last("ATTITUDE")
    heading_rad = pos.heading_rad if math.isfinite(pos.heading_rad) else 0.0
    euler_yaw_rad = math.nan
    if attitude is not None:
        euler_yaw_rad = wrap_pi(float(attitude.yaw))
        # the heading ArduCopter holds, not ATTITUDE's Euler yaw (which swings by ≈ φθ/2 when the copter is
        # rolled and pitched at once): see "The heading a copter holds" in swarm_follow.core.geo
        with contextlib.suppress(GeoError):  # a non-finite sample: GLOBAL_POSITION_INT's heading instead
            heading_rad = thrust_vector_heading_rad(
                float(attitude.roll), float(attitude.pitch), float(attitude.yaw)
            )
    heading_rad %= 2 * math.pi
    # that heading's rate, not ATTITUDE.yawspeed (the body-frame rate r): see Vehicle.heading_rate_rad_s
    heading_rate_rad_s = vehicle.heading_rate_rad_s
    return OwnFix(
        time_s=time_s,
        time_boot_ms=int(pos.time_boot_ms),
        lat_deg=pos.lat_deg,
        lon_deg=pos.lon_deg,
        alt_rel_m=pos.alt_rel_m,
        pos_ned_m=np.array([north_m, east_m, -pos.alt_rel_m]),
        vel_ned_m_s=np.array([pos.vel_n_m_s, pos.vel_e_m_s, pos.vel_d_m_s]),
        heading_rad=heading_rad,
        heading_rate_rad_s=heading_rate_rad_s,
        euler_yaw_rad=euler_yaw_rad,
    )


def packet_from_fix(
    fix: OwnFix,
    *,
    sysid: int,
    role: wire.Role,
    seq: int,
    flags: wire.Flags,
    acc_ned_m_s2: np.ndarray | None = None,
    slot_index: int = 255,
    rx_rate_hz: int = 0,
    rx_loss_pct: int = wire.RX_LOSS_UNKNOWN,
    utc_us: int | None = None,
) -> wire.StatePacket:
    """The state packet that describes ``fix``, stamped ``utc_us`` (default: the wall clock now)."""
    acc = [0.0, 0.0, 0.0]
    if acc_ned_m_s2 is not None:
        given = floats3(acc_ned_m_s2)
        if all(math.isfinite(a) for a in given):
            flags |= wire.Flags.ACCEL_VALID
            acc = given
    vel_n_m_s, vel_e_m_s, vel_d_m_s = floats3(fix.vel_ned_m_s)
    return wire.StatePacket(
        sysid=sysid,
        role=role,
        seq=seq & 0xFFFFFFFF,
        time_boot_ms=fix.time_boot_ms & 0xFFFFFFFF,
        utc_us=int(time.time() * 1e6) if utc_us is None else utc_us,
        lat_e7=round(fix.lat_deg * 1e7),
        lon_e7=round(fix.lon_deg * 1e7),
        alt_rel_m=fix.alt_rel_m,
        vel_n_m_s=vel_n_m_s,
        vel_e_m_s=vel_e_m_s,
        vel_d_m_s=vel_d_m_s,
        heading_rad=fix.heading_rad,
        heading_rate_rad_s=fix.heading_rate_rad_s,
        acc_n_m_s2=acc[0],
        acc_e_m_s2=acc[1],
        acc_d_m_s2=acc[2],
        flags=flags,
        slot_index=slot_index,
        rx_rate_hz=rx_rate_hz,
        rx_loss_pct=rx_loss_pct,
    )


def packet_ned_m(packet: wire.StatePacket, frame: LocalFrame) -> np.ndarray:
    """A packet's position in ``frame`` (down from its relative altitude)."""
    north_m, east_m, _ = frame.to_ned(packet.lat_deg, packet.lon_deg, frame.ref_alt_m)
    return np.array([north_m, east_m, -packet.alt_rel_m])


def advance_formation_frame(frame: FormationFrame, packet: wire.StatePacket) -> float:
    """Advance ``frame`` with one master packet in the master's own time (its ``time_boot_ms``, returned in
    seconds), as every follower and the ground station do, so that they all compute the same frame."""
    master_time_s = packet.time_boot_ms / 1000.0
    frame.update(
        master_time_s,
        packet.heading_rad,
        packet.heading_rate_rad_s,
        packet.vel_n_m_s,
        packet.vel_e_m_s,
        packet.acc_n_m_s2,  # zero unless ACCEL_VALID (the decoder refuses anything else)
        packet.acc_e_m_s2,
    )
    return master_time_s


class AccelerationEstimator:
    """Acceleration from successive velocity fixes: a finite difference, low-pass filtered.

    ``a_k = a_{k-1} + α (Δv/Δt − a_{k-1})`` with ``α = Δt / (τ + Δt)``; fixes closer than 10 ms apart are
    skipped so a duplicated sample cannot produce a spike.
    """

    def __init__(self, time_constant_s: float = 0.2) -> None:
        self.time_constant_s = time_constant_s
        self._last: tuple[float, np.ndarray] | None = None
        self.acc_ned_m_s2: np.ndarray | None = None

    def update(self, time_s: float, vel_ned_m_s: np.ndarray) -> np.ndarray | None:
        if self._last is not None:
            dt_s = time_s - self._last[0]
            if dt_s < 0.01:
                return self.acc_ned_m_s2
            raw = (vel_ned_m_s - self._last[1]) / dt_s
            if self.acc_ned_m_s2 is None:
                self.acc_ned_m_s2 = raw
            else:
                alpha = dt_s / (self.time_constant_s + dt_s)
                self.acc_ned_m_s2 = self.acc_ned_m_s2 + alpha * (raw - self.acc_ned_m_s2)
        self._last = (time_s, vel_ned_m_s.copy())
        return self.acc_ned_m_s2


async def brake_safely(vehicle: Any, timeout_s: float = 2.0) -> None:
    """Leave the vehicle braking (mode BRAKE) if it is flying; never raises. Used on every exit path."""
    with contextlib.suppress(Exception):
        if not vehicle.armed:
            return
        async with asyncio.timeout(timeout_s):
            await vehicle.brake()
        log.info("vehicle %s braking", vehicle.system_id)


def telemetry_rates_hz(fast_hz: float = TELEMETRY_RATE_HZ) -> dict[str, float]:
    """What a node asks its flight controller for, message by message: :data:`FAST_MESSAGES` at ``fast_hz``,
    :data:`SLOW_MESSAGES` at :data:`SLOW_TELEMETRY_RATE_HZ` and HOME_POSITION at 1 Hz."""
    rates = dict.fromkeys(FAST_MESSAGES, fast_hz)
    rates.update(dict.fromkeys(SLOW_MESSAGES, SLOW_TELEMETRY_RATE_HZ))
    rates["HOME_POSITION"] = 1.0
    return rates


async def request_telemetry(vehicle: Any, fast_hz: float = TELEMETRY_RATE_HZ) -> None:
    """Ask for the messages a node reads, each at its own rate (:func:`telemetry_rates_hz`), and no others.

    ArduCopter streams nothing on a new link until asked (its MAVn_* stream rates default to 0). A node asks
    message by message (MAV_CMD_SET_MESSAGE_INTERVAL), not by stream group (REQUEST_DATA_STREAM): a group
    brings messages nobody on the node reads, which its link carries and it decodes all the same.
    """
    await vehicle.request_messages(telemetry_rates_hz(fast_hz))


async def request_message(vehicle: Any, name: str, rate_hz: float) -> None:
    """Ask for one message at ``rate_hz`` (``Vehicle.set_message_interval``); an autopilot that refuses, or
    never answers, is left as it is (the caller copes without the message); a lost link raises."""
    result = await vehicle.set_message_interval(name, rate_hz)
    if result != "MAV_RESULT_ACCEPTED":
        log.info("the autopilot did not take %s at %g Hz: %s", name, rate_hz, result)


async def take_off(
    vehicle: Any,
    clock: Clock,
    altitude_m: float,
    *,
    ready_timeout_s: float,
    tolerance_m: float,
    arm: bool = True,
    telemetry_hz: float = TELEMETRY_RATE_HZ,
) -> None:
    """Every node's start: ask for telemetry (position and attitude at ``telemetry_hz``), wait for the EKF/GPS
    (``ready_timeout_s`` of node time), GUIDED, then (``arm``) arm, take off and climb to ``altitude_m``
    within ``tolerance_m`` (at most max(60 s, 4 s a metre)). ``arm=False``: the vehicle is already flying,
    only GUIDED is set."""
    await request_telemetry(vehicle, telemetry_hz)
    await vehicle.wait_ready(timeout_s=clock.to_loop_s(ready_timeout_s))
    await vehicle.set_mode("GUIDED")
    if not arm:
        return
    await vehicle.arm()
    await vehicle.takeoff(altitude_m)
    await vehicle.wait_altitude(
        altitude_m, tolerance_m=tolerance_m, timeout_s=clock.to_loop_s(max(60.0, altitude_m * 4))
    )


def sysid_of(vehicle: Any) -> int:
    """The vehicle's MAVLink system id (known after its first heartbeat)."""
    sysid = vehicle.system_id
    if sysid is None:
        raise RuntimeError("no heartbeat from the vehicle yet: its system id is unknown")
    return int(sysid)


async def maybe_await(result: Any) -> None:
    """Await ``result`` if it is awaitable (vehicle send calls may be plain or coroutine functions)."""
    if asyncio.iscoroutine(result) or isinstance(result, asyncio.Future):
        await result
