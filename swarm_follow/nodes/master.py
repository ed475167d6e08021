"""The master node: publish the master's state, and (in simulation) fly it with a scripted pilot.

The node reads its vehicle's telemetry and broadcasts a :class:`~swarm_follow.core.wire.StatePacket` every
``period_s`` on an absolute schedule (``next += period``: no drift, a late tick never fires twice). Each packet
carries the telemetry sample's own ``time_boot_ms``, so followers can predict the master to *their* now.

The node is the node runtime (:mod:`swarm_follow.nodes.runtime`) with a pilot plugged in. Two ways to fly:

* **passive** (``mission=None``, :class:`PassivePilot`): a person flies the master with RC or a GCS; the node only publishes. When
  the master lands (LAND mode, or the autopilot's EXTENDED_SYS_STATE says LANDING: RTL's final descent over
  home), the node sets the LAND_REQUESTED flag, as ArduSim's FollowMe broadcasts LAND; on the way home of
  an RTL the followers keep their slots. (An autopilot that never sends EXTENDED_SYS_STATE: RTL sets the
  flag at once.)
* **scripted pilot** (:class:`TrackPilot`, :class:`WaypointPilot`): arm, take off, wait for the followers to report IN_SLOT (or a timeout), fly the
  mission (a CSV pilot track in GUIDED with velocity + yaw, or a QGC WPL mission in AUTO), hover, then set
  LAND_REQUESTED and land. An AUTO mission that ends in its own landing (NAV_RETURN_TO_LAUNCH or NAV_LAND)
  ends the mission phase where that descent begins and lands by itself, with no hover.

The master's own telemetry is logged on every GLOBAL_POSITION_INT: the ground truth the metrics use.
"""

from __future__ import annotations

import asyncio
import logging
import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Protocol

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from swarm_follow.clock import Ticker
from swarm_follow.core import wire
from swarm_follow.core.geo import angle_diff_rad, bearing_rad, distance_m
from swarm_follow.mavlink.link import MissionItem as LinkMissionItem
from swarm_follow.mavlink.link import VehicleError
from swarm_follow.missions import MissionItem, PilotTrack, WaypointMission
from swarm_follow.nodes.common import (
    AccelerationEstimator,
    NodeIO,
    maybe_await,
    packet_from_fix,
    request_message,
    request_telemetry,
)
from swarm_follow.nodes.runtime import NodeRuntime

log = logging.getLogger("swarm_follow.master")

ORIENTED_RAD = math.radians(2.0)
LANDED_STATE_RATE_HZ = 2.0
"""EXTENDED_SYS_STATE is in none of ArduCopter's stream groups (libraries/GCS_MAVLink/GCS_MAVLink_Parameters.cpp):
the master asks for it by interval, to see when the autopilot starts its final descent."""
RETURN_MODES = ("RTL", "AUTO_RTL", "SMART_RTL")
"""The scripted master starts the mission once its heading is this close to the mission's first heading."""
NAV_WAYPOINT = 16
"""MAV_CMD_NAV_WAYPOINT."""


def initial_heading_rad(
    mission: PilotTrack | WaypointMission, lat_deg: float, lon_deg: float, wp_yaw_behavior: int = 2
) -> float | None:
    """The heading a mission starts with, seen from the master at ``lat_deg, lon_deg``: a pilot track's first
    ``yaw_deg``; in AUTO, the bearing to the first waypoint more than 2 m away when WP_YAW_BEHAVIOR turns
    the nose to the next waypoint (≥ 1), else None (the copter keeps its heading)."""
    if isinstance(mission, PilotTrack):
        return math.radians(float(mission.yaw_deg[0])) if len(mission.yaw_deg) else None
    if wp_yaw_behavior == 0:
        return None
    for item in mission.items[1:]:
        if item.command != NAV_WAYPOINT or (item.lat_deg == 0.0 and item.lon_deg == 0.0):
            continue
        if distance_m(lat_deg, lon_deg, item.lat_deg, item.lon_deg) > 2.0:
            return float(bearing_rad(lat_deg, lon_deg, item.lat_deg, item.lon_deg))
    return None


@dataclass(frozen=True)
class MasterConfig:
    """How the master node publishes and (when scripted) flies."""

    period_s: float = 0.1
    """Broadcast period of the state packet (the thesis used 1.0 s)."""
    mission: PilotTrack | WaypointMission | None = None
    """None: passive (a person flies); otherwise the scripted pilot flies this."""
    takeoff_alt_m: float = 20.0
    expected_followers: int = 0
    """Scripted: how many followers must report IN_SLOT before the mission starts."""
    formation_timeout_s: float = 120.0
    """Scripted: start the mission anyway after this long."""
    settle_s: float = 3.0
    """Scripted: hover this long after the followers are in their slots, and again after the mission."""
    control_rate_hz: float = 10.0
    """Scripted: rate of the pilot's velocity commands."""
    ready_timeout_s: float = 120.0

    def __post_init__(self) -> None:
        if not self.period_s > 0:
            raise ValueError(f"period must be > 0 s, got {self.period_s!r}")
        if not self.control_rate_hz > 0:
            raise ValueError(f"control rate must be > 0 Hz, got {self.control_rate_hz!r}")
        if self.takeoff_alt_m <= 0:
            raise ValueError(f"takeoff altitude must be > 0 m, got {self.takeoff_alt_m!r}")


class MasterNode(NodeRuntime):
    """The master (see the module docstring): the node runtime with a pilot plugged in."""

    def __init__(self, io: NodeIO, config: MasterConfig) -> None:
        super().__init__(io, "master")
        self.config = config
        self.pilot = make_pilot(config.mission)
        """Passive, or the scripted pilot of the mission (:func:`make_pilot`)."""
        self.land_requested = False
        self.mission_done = False
        self.packets_sent = 0
        self.publish_lateness_s: list[float] = []
        self.followers: dict[int, wire.StatePacket] = {}
        self.mission_start_s: float | None = None
        self.mission_end_s: float | None = None
        self._acc = AccelerationEstimator()
        self._last_logged_boot_ms: int | None = None
        self._last_published: bytes | None = None

    async def run(self) -> int:
        """Publish (and fly, when scripted) until done (exit code 0) or cancelled; a scripted master is left
        braking unless landing or landed (:meth:`NodeRuntime.run_flight`)."""
        return await self.run_flight(
            lambda: self.pilot.fly(self),
            beside=[self._publish_loop, self._truth_loop],
            commands_vehicle=self.pilot.commands_vehicle,
        )

    # ------------------------------------------------------------------ telemetry and packets
    def _flags(self) -> wire.Flags:
        flags = wire.Flags(0)
        if self.io.vehicle.armed:
            flags |= wire.Flags.ARMED
        if self.land_requested:
            flags |= wire.Flags.LAND_REQUESTED
        if self.mission_done:
            flags |= wire.Flags.MISSION_DONE
        return flags

    async def _publish_loop(self) -> None:
        ticker = Ticker(self.io.clock, self.config.period_s)
        while True:
            await ticker.wait()
            self.publish_lateness_s.append(ticker.lateness_s)
            self._read_follower_packets()
            fix = self.tick_fix()
            if fix is None:
                continue
            self.pilot.watch(self)
            packet = packet_from_fix(
                fix,
                sysid=self.sysid,
                role=wire.Role.MASTER,
                seq=self.packets_sent + 1,
                flags=self._flags(),
                acc_ned_m_s2=self._acc.acc_ned_m_s2,
                utc_us=self.io.node_freshness().next_stamp_us(),
            )
            self._last_published = wire.encode(packet, self.io.key)
            self.io.publisher.publish(self._last_published)
            self.packets_sent += 1

    def _read_follower_packets(self) -> None:
        """The followers' latest packets, read once per publishing period (so no datagram wakes the process
        between); its own broadcast, heard back, is dropped before decoding."""
        for datagram in self.io.subscriber.poll():
            data = datagram.data
            if data == self._last_published:
                continue
            try:
                packet = wire.decode(data, self.io.key)
            except wire.WireError:
                continue
            if packet.role == wire.Role.FOLLOWER:
                self.followers[packet.sysid] = packet

    def autopilot_landing(self) -> bool:
        """The autopilot is bringing the master down: LAND mode, or EXTENDED_SYS_STATE's landed state LANDING
        (ArduCopter's ``Mode::is_landing()``: RTL's final descent, AUTO on a NAV_LAND item over its point or on
        a NAV_RETURN_TO_LAUNCH item in its descent)."""
        vehicle = self.io.vehicle
        if vehicle.mode_name == "LAND":
            return True
        state = vehicle.link.last("EXTENDED_SYS_STATE")
        return state is not None and state.landed_state == mavlink.MAV_LANDED_STATE_LANDING

    def pilot_landing(self) -> bool:
        """Whether a pilot-flown master is ending the flight: landing (above), or in a return mode on an
        autopilot that never sent EXTENDED_SYS_STATE (then the followers land at once, where the master is).
        With EXTENDED_SYS_STATE the followers fly home in formation and land when the master's descent begins."""
        vehicle = self.io.vehicle
        if self.autopilot_landing():
            return True
        return vehicle.mode_name in RETURN_MODES and vehicle.link.last("EXTENDED_SYS_STATE") is None

    def followers_in_slot(self) -> int:
        return sum(1 for p in self.followers.values() if p.flags & wire.Flags.IN_SLOT)

    async def _truth_loop(self) -> None:
        """Log every new position fix of the master (the truth the metrics use)."""
        async for _ in self.io.vehicle.positions():
            fix = self.tick_fix()
            if fix is None or fix.time_boot_ms == self._last_logged_boot_ms:
                continue
            self._last_logged_boot_ms = fix.time_boot_ms
            acc = self._acc.update(fix.time_s, fix.vel_ned_m_s)
            if self.io.log is not None:
                self.io.log.row(
                    t_s=fix.time_s,
                    time_boot_ms=fix.time_boot_ms,
                    phase=self.phase,
                    **fix.columns(),
                    heading_rad=fix.heading_rad,
                    heading_rate_rad_s=fix.heading_rate_rad_s,
                    euler_yaw_rad=fix.euler_yaw_rad,
                    acc_n_m_s2=acc[0] if acc is not None else math.nan,
                    acc_e_m_s2=acc[1] if acc is not None else math.nan,
                    acc_d_m_s2=acc[2] if acc is not None else math.nan,
                    packets_sent=self.packets_sent,
                )

    async def request_landed_state(self) -> None:
        """Ask for EXTENDED_SYS_STATE; an autopilot without it: the return modes end the flight (:meth:`pilot_landing`)."""
        await request_message(self.io.vehicle, "EXTENDED_SYS_STATE", LANDED_STATE_RATE_HZ)


class MasterPilot(Protocol):
    """Who flies the master, plugged into its runtime: :meth:`fly` is the node's flight, :meth:`watch` runs
    before each state packet."""

    commands_vehicle: bool
    """Whether the node commands the vehicle (then every exit leaves it braking unless landing or landed)."""

    async def fly(self, node: MasterNode) -> int:
        """The flight: its exit code once done."""
        ...

    def watch(self, node: MasterNode) -> None:
        """Before each packet: update the flags the pilot is responsible for."""
        ...


class PassivePilot:
    """A person flies the master with RC or a GCS: the node only publishes, and sets LAND_REQUESTED when the
    master is landing (:meth:`MasterNode.pilot_landing`)."""

    commands_vehicle = False

    async def fly(self, node: MasterNode) -> int:
        node.phase = "passive"
        await request_telemetry(node.io.vehicle)
        await node.request_landed_state()
        log.info("master %s: passive, publishing every %.3f s", node.sysid, node.config.period_s)
        await asyncio.Event().wait()
        return 0

    def watch(self, node: MasterNode) -> None:
        if node.pilot_landing():
            node.land_requested = True


class ScriptedPilot(ABC):
    """The simulated pilot: take off, turn to the mission's first heading while the followers take their
    slots, fly the mission (:meth:`fly_mission`), hover, then ask the followers to land and land."""

    commands_vehicle = True

    async def fly(self, node: MasterNode) -> int:
        cfg = node.config
        vehicle = node.io.vehicle
        clock = node.io.clock
        node.phase = "takeoff"
        await node.request_landed_state()
        await node.take_off(cfg.takeoff_alt_m, ready_timeout_s=cfg.ready_timeout_s, tolerance_m=1.0)
        node.phase = "formation"
        deadline_s = clock.now_s() + cfg.formation_timeout_s
        await self._orient(node, deadline_s)
        log.info("master airborne; waiting for %d follower(s) in slot", cfg.expected_followers)
        while node.followers_in_slot() < cfg.expected_followers and clock.now_s() < deadline_s:
            await clock.sleep(0.2)
        if node.followers_in_slot() < cfg.expected_followers:
            log.warning(
                "only %d of %d followers in slot after %.0f s: starting the mission anyway",
                node.followers_in_slot(),
                cfg.expected_followers,
                cfg.formation_timeout_s,
            )
        await clock.sleep(cfg.settle_s)
        node.phase = "mission"
        node.mission_start_s = clock.now_s()
        await self.fly_mission(node)
        node.mission_end_s = clock.now_s()
        node.mission_done = True
        # A mission that ends in its own landing (a NAV_LAND or NAV_RETURN_TO_LAUNCH item) lands by itself;
        # any other end brakes, hovers and lands here.
        landing_itself = node.autopilot_landing() or vehicle.mode_name in RETURN_MODES
        if vehicle.armed and not landing_itself:
            node.phase = "hover"
            try:
                await vehicle.brake()
            except VehicleError as exc:  # refused (FLTMODE_GCSBLOCK) or not confirmed: land from where it is
                log.warning("master: BRAKE after the mission failed (%s): landing without the hover", exc)
            else:
                await clock.sleep(cfg.settle_s)
        node.land_requested = True
        log.info("mission done; master landing and asking followers to land")
        if vehicle.armed and not landing_itself:
            await node.start_landing("land")
        else:
            node.phase = "landing"
        while vehicle.armed:
            await clock.sleep(0.2)
        node.phase = "landed"
        # Keep broadcasting LAND_REQUESTED a little longer, so every follower hears it.
        await clock.sleep(max(2.0, 5 * cfg.period_s))
        return 0

    def watch(self, node: MasterNode) -> None:
        return None

    @abstractmethod
    async def initial_heading(self, node: MasterNode, lat_deg: float, lon_deg: float) -> float | None:
        """The heading the mission starts with, seen from ``lat_deg, lon_deg`` (None: keep the heading)."""

    @abstractmethod
    async def fly_mission(self, node: MasterNode) -> None:
        """Phase ``mission``: fly it; return when it is done (or the autopilot has begun to land)."""

    async def _orient(self, node: MasterNode, deadline_s: float) -> None:
        """Turn to the mission's initial heading while the formation forms, so that the mission starts with
        every follower in its slot instead of swinging the whole formation round in its first second."""
        vehicle = node.io.vehicle
        pos = vehicle.position
        if pos is None:
            return
        heading_rad = await self.initial_heading(node, pos.lat_deg, pos.lon_deg)
        if heading_rad is None:
            return
        log.info("master turning to the mission's initial heading %.0f°", math.degrees(heading_rad) % 360)
        # A position target never times out in GUIDED: hold the take-off point, nose to the mission.
        await maybe_await(vehicle.send_position(pos.lat_deg, pos.lon_deg, pos.alt_rel_m, heading_rad))
        clock = node.io.clock
        while clock.now_s() < deadline_s:
            fix = node.tick_fix()
            if fix is not None and abs(angle_diff_rad(fix.heading_rad, heading_rad)) <= ORIENTED_RAD:
                return
            await clock.sleep(0.2)
        log.warning("master did not reach the initial heading before the formation timeout")


class TrackPilot(ScriptedPilot):
    """Flies a CSV pilot track in GUIDED: velocity + yaw commands at the configured control rate."""

    def __init__(self, track: PilotTrack) -> None:
        self.track = track

    async def initial_heading(self, node: MasterNode, lat_deg: float, lon_deg: float) -> float | None:
        return initial_heading_rad(self.track, lat_deg, lon_deg)

    async def fly_mission(self, node: MasterNode) -> None:
        track = self.track
        vehicle = node.io.vehicle
        ticker = Ticker(node.io.clock, 1.0 / node.config.control_rate_hz)
        start_s = node.io.clock.now_s()
        while True:
            tick_s = await ticker.wait()
            t_s = tick_s - start_s
            if t_s > track.duration_s:
                return
            vel_n, vel_e, vel_d, yaw_rad = track.command_at(t_s)
            await maybe_await(vehicle.send_velocity_ned(vel_n, vel_e, vel_d, yaw_rad))


class WaypointPilot(ScriptedPilot):
    """Flies a QGC WPL mission in AUTO."""

    def __init__(self, mission: WaypointMission) -> None:
        self.mission = mission

    async def initial_heading(self, node: MasterNode, lat_deg: float, lon_deg: float) -> float | None:
        try:
            yaw_behaviour = await node.io.vehicle.get_param("WP_YAW_BEHAVIOR")
        except VehicleError as exc:  # a vehicle that cannot say: assume ArduPilot's default (face the WP)
            log.debug("WP_YAW_BEHAVIOR unreadable (%s): assuming 2", exc)
            yaw_behaviour = 2.0
        return initial_heading_rad(self.mission, lat_deg, lon_deg, int(yaw_behaviour))

    async def fly_mission(self, node: MasterNode) -> None:
        """Upload the mission, fly it in AUTO; done at the last item, when AUTO ends (RTL, disarm), or when
        the autopilot starts to land (the mission's NAV_LAND or NAV_RETURN_TO_LAUNCH descent: the formation's
        flight ends there, and the followers take their landing slots about the master's landing point)."""
        mission = self.mission
        vehicle = node.io.vehicle
        await vehicle.upload_mission([_link_item(item) for item in mission.items])
        await vehicle.set_mode("AUTO")
        last_seq = max(item.seq for item in mission.items)
        while vehicle.armed and vehicle.mode_name == "AUTO":
            reached = vehicle.link.last("MISSION_ITEM_REACHED")
            if (reached is not None and reached.seq >= last_seq) or node.autopilot_landing():
                return
            await node.io.clock.sleep(0.2)


def make_pilot(mission: PilotTrack | WaypointMission | None) -> MasterPilot:
    """The pilot for ``mission``: passive without one, else the scripted pilot of its kind."""
    if mission is None:
        return PassivePilot()
    if isinstance(mission, PilotTrack):
        return TrackPilot(mission)
    return WaypointPilot(mission)


def _link_item(item: MissionItem) -> LinkMissionItem:
    """A QGC WPL line as the vehicle link uploads it (params 5–7 are lat, lon, alt)."""
    return LinkMissionItem(
        command=item.command,
        frame=item.frame,
        param1=item.param1,
        param2=item.param2,
        param3=item.param3,
        param4=item.param4,
        param5=item.lat_deg,
        param6=item.lon_deg,
        param7=item.alt_m,
        current=item.current,
        autocontinue=item.autocontinue,
    )
