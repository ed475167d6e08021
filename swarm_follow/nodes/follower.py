"""The follower node: hold a formation slot around the master.

On every control tick (``control_rate_hz``, default 10 Hz, independent of the master's broadcast period)::

    packets ─ validate (decode, HMAC, master sysid, sequence) ─▶ estimator.update
    estimator.estimate(now) ─▶ slot target (master + offset rotated by heading, ω × r)
    own fix (extrapolated to now) + slot target ─▶ controller ─▶ velocity + yaw command ─▶ flight controller
                                                                              └─▶ log row, own state packet

Phases: ``takeoff`` → ``waiting`` (hovering until the master is heard) → ``following`` → (master silent for
``master_timeout_s``) ``holding`` → (silent for ``lost_action_after_s``) the lost action (land, RTL or keep
holding) → ``landing`` → ``landed``. On the master's LAND flag: ``to_landing_slot`` (its slot of the same
formation shrunk to ``landing_spacing_m`` around the master, like ArduSim's LAND phase) → ``landing``. Any exit (Ctrl-C, cancellation, error)
leaves the vehicle braking, never flying a stale velocity.

The node is the node runtime (:mod:`swarm_follow.nodes.runtime`) with a strategy plugged in: the law above
(:class:`FollowerLaw`) or ArduPilot's FOLLOW mode (:class:`swarm_follow.nodes.ardupilot_follow.FollowBaseline`).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from collections.abc import AsyncGenerator
from typing import Any, Protocol

import numpy as np

from swarm_follow.clock import Ticker
from swarm_follow.core import controllers, estimation, formation_frame, formations, safety, wire
from swarm_follow.core.geo import LocalFrame
from swarm_follow.core.plausibility import PlausibilityGate
from swarm_follow.core.rxstats import SeqStats
from swarm_follow.mavlink.errors import VehicleError
from swarm_follow.nodes.common import (
    NodeIO,
    OwnFix,
    advance_formation_frame,
    floats3,
    maybe_await,
    packet_from_fix,
    packet_ned_m,
    separation_m,
)
from swarm_follow.nodes.follower_config import ARDUPILOT_FOLLOW, LOST_ACTIONS, FollowerConfig, FollowerStats
from swarm_follow.nodes.follower_log import write_log_row
from swarm_follow.nodes.runtime import NodeRuntime

log = logging.getLogger("swarm_follow.follower")


class FollowerStrategy(Protocol):
    """How a follower holds its slot, plugged into the node's runtime: the node takes off, then calls
    :meth:`prepare`, then :meth:`tick` on every flying tick; :meth:`heard` sees every accepted master packet."""

    async def prepare(self, node: FollowerNode) -> None:
        """After take-off, before the node waits for the master."""

    async def tick(self, node: FollowerNode, tick_s: float, now_s: float, fix: OwnFix) -> None:
        """One control tick (``tick_s`` scheduled, ``now_s`` the clock): command, publish, log."""

    packets_on_arrival: bool
    """True: the node reads each datagram as it arrives, all flight long (a strategy that relays the master's
    packets at once). False: once the control ticks start, it reads them once per tick, each with its arrival
    time (:meth:`Subscriber.poll <swarm_follow.transport.base._SubscriberBase.poll>`), so a datagram does
    not wake the process: the tick sees the same packets either way."""

    def heard(self, node: FollowerNode, packet: wire.StatePacket, now_s: float) -> None:
        """A master packet the node has just accepted (validated, fed to the estimator)."""


class FollowerLaw:
    """The follower's own law (the configured controller) flown through the safety layer: the default strategy."""

    packets_on_arrival = False

    async def prepare(self, node: FollowerNode) -> None:
        cfg = node.config
        log.info("follower %s airborne, slot %d offset %s", node.sysid, cfg.slot_index, node.offset_body_m)

    async def tick(self, node: FollowerNode, tick_s: float, now_s: float, fix: OwnFix) -> None:
        await node.law_tick(tick_s, now_s, fix)

    def heard(self, node: FollowerNode, packet: wire.StatePacket, now_s: float) -> None:
        return None


def make_strategy(controller: str) -> FollowerStrategy:
    """The strategy that flies ``controller``: ArduPilot's FOLLOW baseline, or the follower's own law."""
    if controller == ARDUPILOT_FOLLOW:
        from swarm_follow.nodes.ardupilot_follow import FollowBaseline

        return FollowBaseline()
    return FollowerLaw()


class FollowerNode(NodeRuntime):
    """One follower (see the module docstring)."""

    @staticmethod
    def check_config(config: FollowerConfig) -> None:
        """Raise ValueError for a law or estimator (or their parameters) that cannot be built."""
        estimation.make_estimator(config.estimator, **config.estimator_params)
        if config.controller != ARDUPILOT_FOLLOW:
            controllers.make_controller(config.controller, limits=config.limits, **config.controller_params)

    def __init__(self, io: NodeIO, config: FollowerConfig) -> None:
        super().__init__(io, "follower")
        self.config = config
        self.strategy = make_strategy(config.controller)
        """The law or the FOLLOW baseline (:func:`make_strategy`)."""
        self.offset_body_m = config.offset_body_m()
        self.estimator = estimation.make_estimator(config.estimator, **config.estimator_params)
        law = controllers.DEFAULT_CONTROLLER if config.controller == ARDUPILOT_FOLLOW else config.controller
        self.controller = controllers.make_controller(law, limits=config.limits, **config.controller_params)
        """The law (unused by the ardupilot-follow baseline, whose law runs on the flight controller)."""
        self.stats = FollowerStats()
        self.formation_frame = config.make_formation_frame()
        """The heading the slots are laid out about, from the master's packets (formation_frame)."""
        self.master_sysid: int | None = config.master_sysid
        self.master_flags = wire.Flags(0)
        self._last_master_time_s: float | None = None
        self.packet_filter = wire.PacketFilter(
            stamped=io.key is not None, remembered=io.node_freshness().remembered()
        )
        """Rejects duplicated, replayed and out-of-order packets, per (sysid, role); with a key, any packet
        not newer than the last accepted from its sender, across restarts (:mod:`swarm_follow.freshness`)."""
        self.last_valid_s: float | None = None
        self.plausibility = PlausibilityGate(config.plausibility)
        """Refuses master packets no copter could send (jumps, speeds, far from home); holds on repeats."""
        self._quarantines_logged = 0
        self._in_slot_since_s: float | None = None
        self._seq = 0
        self.peers: dict[int, tuple[float, np.ndarray, np.ndarray]] = {}
        """Other followers as last heard: receive time, position, velocity."""
        self.monitor = safety.LostMasterMonitor(
            master_timeout_s=config.master_timeout_s,
            lost_action_after_s=config.lost_action_after_s,
            lost_action=config.lost_action,
        )
        self._master_heard: tuple[float, np.ndarray, np.ndarray] | None = None
        self._home_ned_cache: tuple[Any, Any, np.ndarray] | None = None
        """The home and frame :meth:`_home_ned_m` last worked out, and what it gave."""
        self._first_master_seq: int | None = None
        self.master_rx = SeqStats(window_s=5.0)
        """The master's packet rate and loss as this follower hears them (sent in its own packets)."""
        self._breach_s: float | None = None
        self._landing_slot_ned_m: np.ndarray | None = None
        self._landing_started_s: float | None = None
        self._last_cmd_vel: np.ndarray | None = None
        self._last_cmd_s: float | None = None
        self._next_publish_s = -math.inf
        self._receive_task: asyncio.Task[object] | None = None
        """The loop reading datagrams as they arrive, until :meth:`_read_at_tick` stops it."""
        self._reading_at_tick = False
        """Set at the first control tick that reads the broadcast itself (the receive loop then never starts)."""
        self._last_published: bytes | None = None
        """The datagram this node broadcast last: heard back (a broadcast reaches its sender too), it is
        dropped before decoding, as the decoded copy of any own packet would be."""

    # ------------------------------------------------------------------ packets
    def handle_datagram(self, data: bytes, now_s: float) -> wire.StatePacket | None:
        """Validate one received datagram and feed the estimator; the master packet it accepted, else None.
        Never raises on bad input."""
        self.stats.packets_received += 1
        if data == self._last_published:
            return None
        try:
            packet = wire.decode(data, self.io.key)
        except wire.WireError as exc:
            self.stats.reject("invalid packet")
            log.debug("rejected packet: %s", exc)
            return None
        now_utc_us = int(time.time() * 1e6)
        if packet.role == wire.Role.FOLLOWER:
            if packet.sysid != self.sysid and self.frame is not None:
                verdict = self.packet_filter.check(packet, now_utc_us)
                self._note_sender(packet, verdict)
                if verdict.accepted:
                    vel = np.array([packet.vel_n_m_s, packet.vel_e_m_s, packet.vel_d_m_s])
                    self.peers[packet.sysid] = (now_s, packet_ned_m(packet, self.frame), vel)
            return None
        if packet.sysid == self.sysid:  # a master with this follower's own sysid: a collision
            first = self.sysid not in self.packet_filter.collisions
            self.packet_filter.collisions.add(self.sysid)
            self._note_sender(packet, wire.Verdict(False, "own sysid", first))
            self.stats.reject("own sysid")
            return None
        if self.master_sysid is not None and packet.sysid != self.master_sysid:
            self.stats.reject("other master")
            return None
        implausible = self.plausibility.check(packet, now_s, self._swarm_home())
        if implausible is not None:
            self._refuse_implausible(implausible, now_s)
            return None
        if self.master_sysid is None:
            self.master_sysid = packet.sysid
            log.info("locked onto master sysid %d", packet.sysid)
        verdict = self.packet_filter.check(packet, now_utc_us)
        self._note_sender(packet, verdict)
        if not verdict.accepted:
            self.stats.reject(verdict.reason)
            return None
        self.plausibility.accepted(packet, now_s)
        if self.frame is None:
            self.frame = LocalFrame(packet.lat_deg, packet.lon_deg, 0.0)
        self.master_flags = packet.flags
        self.last_valid_s = now_s
        self.stats.packets_accepted += 1
        self.master_rx.add(packet.seq, now_s)
        if self._first_master_seq is None:
            self._first_master_seq = packet.seq
        self.stats.master_packets_lost = max(
            0, packet.seq - self._first_master_seq + 1 - self.stats.packets_accepted
        )
        acc = (
            np.array([packet.acc_n_m_s2, packet.acc_e_m_s2, packet.acc_d_m_s2])
            if packet.flags & wire.Flags.ACCEL_VALID
            else None
        )
        pos_ned_m = packet_ned_m(packet, self.frame)
        vel_ned_m_s = np.array([packet.vel_n_m_s, packet.vel_e_m_s, packet.vel_d_m_s])
        self._master_heard = (now_s, pos_ned_m, vel_ned_m_s)
        self.estimator.update(
            estimation.MasterObservation(
                master_time_s=packet.time_boot_ms / 1000.0,
                recv_time_s=now_s,
                pos_ned_m=pos_ned_m,
                vel_ned_m_s=vel_ned_m_s,
                acc_ned_m_s2=acc,
                heading_rad=packet.heading_rad,
                heading_rate_rad_s=packet.heading_rate_rad_s,
            )
        )
        advance_formation_frame(self.formation_frame, packet)
        return packet

    def frame_heading(self, estimate: estimation.MasterEstimate) -> formation_frame.FrameState:
        """The formation frame at the estimate's time (in the master's clock: its newest packet's time plus
        the estimate's age). Ungoverned on the master's yaw it is the estimate's heading and rate."""
        frame = self.formation_frame
        master_time_s = (estimate.source_master_time_s or 0.0) + estimate.age_s
        if (frame.limits is None and frame.mode == "master") or not frame.started:
            return formation_frame.FrameState(
                master_time_s, estimate.heading_rad, estimate.heading_rate_rad_s, 0.0
            )
        return frame.at(master_time_s)

    def _swarm_home(self) -> tuple[float, float] | None:
        """The swarm's home for the plausibility gate: this vehicle's home, else its position."""
        place = self.io.vehicle.home or self.io.vehicle.position
        return None if place is None else (place.lat_deg, place.lon_deg)

    def _refuse_implausible(self, reason: str, now_s: float) -> None:
        self.stats.reject(reason)
        self.stats.packets_implausible += 1
        quarantines = self.plausibility.quarantines
        if quarantines > self._quarantines_logged:
            self._quarantines_logged = quarantines
            log.warning(
                "follower %s: repeated implausible master packets (latest: %s): ignoring the master, holding",
                self.sysid,
                reason,
            )
        elif reason != "quarantine" and self.stats.packets_implausible in (1, 10, 100, 1000):
            log.warning("follower %s: implausible master packet refused (%s)", self.sysid, reason)

    def _note_sender(self, packet: wire.StatePacket, verdict: wire.Verdict) -> None:
        """Report a sysid collision once; remember accepted stamps (the replay floor across restarts)."""
        if verdict.collision:
            self.stats.sysid_collisions.append(packet.sysid)
            log.warning(
                "sysid collision: sysid %d is heard as both master and follower (two vehicles share one "
                "MAV_SYSID); each role is tracked apart",
                packet.sysid,
            )
        if verdict.accepted:
            self.io.node_freshness().save_if_due(self.packet_filter.stamps)

    async def _receive_loop(self) -> None:
        """Each datagram as it arrives: until the control ticks start, or all flight long for a strategy
        with :attr:`FollowerStrategy.packets_on_arrival`."""
        if self._reading_at_tick:
            return
        self._receive_task = asyncio.current_task()
        while True:
            datagram = await self.io.subscriber.recv()
            self._take_datagram(datagram.data, self.io.clock.now_s())

    def _take_datagram(self, data: bytes, received_s: float) -> None:
        packet = self.handle_datagram(data, received_s)
        if packet is not None:
            self.strategy.heard(self, packet, received_s)

    def _read_at_tick(self) -> None:
        """From the first control tick on (unless the strategy reads packets on arrival): stop the receive
        loop, then take every datagram received since the last tick, at its arrival time."""
        if self.strategy.packets_on_arrival:
            return
        self._reading_at_tick = True
        if self._receive_task is not None:
            self._receive_task.cancel()  # what it was woken for stays queued, for the poll below
            self._receive_task = None
        clock = self.io.clock
        for datagram in self.io.subscriber.poll():
            self._take_datagram(datagram.data, clock.from_loop_s(datagram.recv_time_s))

    # ------------------------------------------------------------------ flight
    async def run(self) -> int:
        """Fly until landed (exit code 0) or cancelled; always leaves the vehicle braking or landed
        (:meth:`NodeRuntime.run_flight`), and the replay-protection state saved."""
        return await self.run_flight(self._fly, beside=[self._receive_loop], on_exit=self._save_freshness)

    def _save_freshness(self) -> None:
        self.io.node_freshness().save_if_due(self.packet_filter.stamps, force=True)

    async def _fly(self) -> int:
        """Take off (or, ``takeoff=False``, only GUIDED), prepare the strategy, fly its ticks until disarmed."""
        cfg = self.config
        await self.take_off(
            cfg.takeoff_alt_m,
            ready_timeout_s=cfg.ready_timeout_s,
            tolerance_m=1.5,
            arm=cfg.takeoff,
            telemetry_hz=cfg.control_rate_hz,
        )
        await self.strategy.prepare(self)
        self.phase = "waiting"
        async with contextlib.aclosing(self._flying_ticks()) as ticks:
            async for tick_s, now_s, fix in ticks:
                await self.strategy.tick(self, tick_s, now_s, fix)
        log.info("follower %s disarmed", self.sysid)
        return 0

    async def _flying_ticks(self) -> AsyncGenerator[tuple[float, float, OwnFix], None]:
        """The control ticks after take-off (``control_rate_hz``) as ``(tick_s, now_s, fix)``, for the
        follower's law and the FOLLOW baseline alike; ticks without an own fix are skipped. While landing
        (or braking after a fence breach, then RTL 2 s later) a tick only publishes and logs and is not
        yielded. Ends once the copter has disarmed (phase ``landed``, its last row logged)."""
        clock = self.io.clock
        ticker = Ticker(clock, 1.0 / self.config.control_rate_hz)
        while True:
            tick_s = await ticker.wait()
            self._read_at_tick()
            now_s = clock.now_s()
            self.record_tick(ticker)
            fix = self.tick_fix()
            if fix is None:
                continue
            if not self.io.vehicle.armed and self.phase != "waiting":
                self.phase = "landed"
                self.log_tick(tick_s, now_s, fix, None, None, None, [])
                return
            if self.phase == "fence_breach" and self._breach_s is not None and now_s - self._breach_s >= 2.0:
                await self.start_landing("rtl")
            if self.phase in ("landing", "fence_breach"):
                self.publish_if_due(now_s, fix)
                self.log_tick(tick_s, now_s, fix, None, None, None, [])
                continue
            yield tick_s, now_s, fix

    async def law_tick(self, tick_s: float, now_s: float, fix: OwnFix) -> None:
        """One tick of the follower's own law: the master's landing request, the landing slot, or the law."""
        if self.master_flags & wire.Flags.LAND_REQUESTED and self.phase in ("following", "holding"):
            self._landing_slot_ned_m = self._landing_slot(fix)
            if self._landing_slot_ned_m is None:
                log.info("master requested landing: follower %s landing in place", self.sysid)
                await self.start_landing("land")
                return
            log.info("master requested landing: follower %s flying to its landing slot", self.sysid)
            self.phase = "to_landing_slot"
            self._landing_started_s = now_s
        if self.phase == "to_landing_slot":
            approach, approach_interventions = await self._approach_landing_slot(now_s, fix)
            self.publish_if_due(now_s, fix)
            self.log_tick(tick_s, now_s, fix, None, None, approach, approach_interventions)
            return
        estimate, target, command, interventions = await self._control(now_s, fix)
        self.update_in_slot(now_s, fix, target)
        self.publish_if_due(now_s, fix)
        self.log_tick(tick_s, now_s, fix, estimate, target, command, interventions)

    async def _control(
        self, now_s: float, fix: OwnFix
    ) -> tuple[
        estimation.MasterEstimate | None,
        controllers.SlotTarget | None,
        controllers.Command | None,
        list[safety.Intervention],
    ]:
        """One control tick: lost-master state, law, safety; sends the command it returns."""
        cfg = self.config
        state = self.monitor.update(now_s, self.last_valid_s)
        transition = self.monitor.last_transition
        if transition is not None:
            log.log(
                logging.WARNING if state is not safety.MasterLinkState.FOLLOWING else logging.INFO,
                "follower %s: %s → %s (%s)",
                self.sysid,
                transition.from_state.value,
                transition.to_state.value,
                transition.reason,
            )
            if state is safety.MasterLinkState.FOLLOWING:
                self.controller.reset()
        estimate = self.estimator.estimate(now_s) if state is safety.MasterLinkState.FOLLOWING else None
        if state is safety.MasterLinkState.ACTION and cfg.lost_action != "hold":
            await self.start_landing(cfg.lost_action)
            return None, None, None, []
        if self.phase == "waiting" and state is not safety.MasterLinkState.FOLLOWING:
            return None, None, None, []  # hovering after take-off until the master is first heard
        own = controllers.OwnState(
            pos_ned_m=fix.pos_ned_m + fix.vel_ned_m_s * max(0.0, now_s - fix.time_s),
            vel_ned_m_s=fix.vel_ned_m_s,
            yaw_rad=fix.heading_rad,
        )
        target: controllers.SlotTarget | None = None
        if estimate is not None:
            self.phase = "following"
            heading = self.frame_heading(estimate)
            target = controllers.slot_target(
                estimate,
                self.offset_body_m,
                cfg.offset_down_m,
                heading_rad=heading.heading_rad,
                heading_rate_rad_s=heading.rate_rad_s,
                heading_accel_rad_s2=heading.accel_rad_s2,
            )
            command = self.controller.update(now_s, own, target)
            if command.kind == "velocity":
                factor = self.monitor.resume_factor(now_s)
                blended = safety.blend_velocity(factor, command.vel_ned_m_s)
                command = controllers.Command(
                    command.kind, blended, command.pos_ned_m, command.yaw_rad, command.acc_ned_m_s2
                )
        else:
            self.phase = "holding"
            command = controllers.Command(
                kind="velocity", vel_ned_m_s=np.zeros(3), pos_ned_m=None, yaw_rad=fix.heading_rad
            )
        feed_forward_acc = command.acc_ned_m_s2
        command, interventions = self._through_safety(command, own.pos_ned_m, own.vel_ned_m_s, now_s)
        for item in interventions:
            if item.kind not in ("speed_cap", "accel_cap"):
                self.stats.interventions[item.kind] = self.stats.interventions.get(item.kind, 0) + 1
        if any(isinstance(item, safety.FenceBreach) for item in interventions):
            log.warning("follower %s outside the fence: braking, then RTL", self.sysid)
            self.phase = "fence_breach"
            self._breach_s = now_s
            try:
                await self.io.vehicle.brake()
            except VehicleError as exc:  # refused or not confirmed: RTL now, without the 2 s of braking
                log.warning("follower %s: BRAKE failed (%s): RTL at once", self.sysid, exc)
                await self.start_landing("rtl")
            return estimate, target, None, interventions
        if command.kind == "velocity":
            self._last_cmd_vel = command.vel_ned_m_s
            self._last_cmd_s = now_s
            if feed_forward_acc is not None and all(i.kind == "accel_cap" for i in interventions):
                # The law's acceleration feed-forward survives a rate-limited command, but once separation,
                # the floor, the fence or a speed cap has changed the velocity it no longer belongs to it.
                command = controllers.Command(
                    command.kind, command.vel_ned_m_s, command.pos_ned_m, command.yaw_rad, feed_forward_acc
                )
        await self._send(command)
        return estimate, target, command, interventions

    def _landing_slot(self, fix: OwnFix) -> np.ndarray | None:
        """Where to land: the master's last position + this slot's offset scaled to the landing spacing."""
        cfg = self.config
        if self._master_heard is None or cfg.landing_spacing_m >= cfg.spacing_m:
            return None
        master_ned_m = self._master_heard[1]
        scale = cfg.landing_spacing_m / cfg.spacing_m
        estimate = self.estimator.estimate(self.io.clock.now_s())
        psi = self.frame_heading(estimate).heading_rad if estimate is not None else fix.heading_rad
        north_m, east_m = formations.body_to_ned(
            self.offset_body_m[0] * scale, self.offset_body_m[1] * scale, psi
        )
        return np.array([master_ned_m[0] + north_m, master_ned_m[1] + east_m, fix.pos_ned_m[2]])

    async def _approach_landing_slot(
        self, now_s: float, fix: OwnFix
    ) -> tuple[controllers.Command | None, list[safety.Intervention]]:
        """Fly (level, at most 5 m/s, through the safety layer) to the landing slot; land there."""
        assert self._landing_slot_ned_m is not None
        error = self._landing_slot_ned_m - fix.pos_ned_m
        error[2] = 0.0
        distance_m = float(np.linalg.norm(error))
        timed_out = self._landing_started_s is not None and now_s - self._landing_started_s > 60.0
        if distance_m < 1.5 or timed_out:
            await self.start_landing("land")  # LAND mode flies from here: no more commands
            return None, []
        speed_m_s = min(5.0, 0.5 * distance_m)
        command = controllers.Command("velocity", error / distance_m * speed_m_s, None, fix.heading_rad)
        command, interventions = self._through_safety(command, fix.pos_ned_m, fix.vel_ned_m_s, now_s)
        self._last_cmd_vel, self._last_cmd_s = command.vel_ned_m_s, now_s
        await self._send(command)
        return command, interventions

    def _through_safety(
        self, command: controllers.Command, pos_ned_m: np.ndarray, vel_ned_m_s: np.ndarray, now_s: float
    ) -> tuple[controllers.Command, list[safety.Intervention]]:
        """``command`` through the safety layer (separation from everyone heard, caps against the last
        command sent, floor, fence about home)."""
        return safety.apply_safety_command(
            command,
            pos_ned_m,
            vel_ned_m_s,
            self._last_cmd_vel if self._last_cmd_vel is not None else vel_ned_m_s,
            self._peer_list(now_s),
            0.0 if self._last_cmd_s is None else now_s - self._last_cmd_s,
            self.config.safety,
            own_sysid=self.sysid,
            home_ned_m=self._home_ned_m(),
        )

    def _peer_list(self, now_s: float) -> list[safety.Peer]:
        """Every other copter heard (the master included, from its latest packet, with its real age)."""
        heard = dict(self.peers)
        if self._master_heard is not None and self.master_sysid is not None:
            heard[self.master_sysid] = self._master_heard
        # from validated packets (packet_ned_m, their velocities), never changed once stored
        return [
            safety.Peer.of_checked(sysid, pos, vel, max(0.0, now_s - received_s))
            for sysid, (received_s, pos, vel) in heard.items()
        ]

    def _home_ned_m(self) -> np.ndarray | None:
        """The vehicle's home in the node's frame (read-only; worked out once per HOME_POSITION heard)."""
        home = self.io.vehicle.home
        if home is None or self.frame is None:
            return None
        cached = self._home_ned_cache
        if cached is None or cached[0] is not home or cached[1] is not self.frame:
            north_m, east_m, _ = self.frame.to_ned(home.lat_deg, home.lon_deg, self.frame.ref_alt_m)
            home_ned_m = np.array([north_m, east_m, 0.0])
            home_ned_m.flags.writeable = False
            cached = self._home_ned_cache = (home, self.frame, home_ned_m)
        return cached[2]

    def publish_if_due(self, now_s: float, fix: OwnFix) -> None:
        if now_s >= self._next_publish_s:
            self._next_publish_s = now_s + self.config.publish_period_s
            self._publish(fix)

    async def _send(self, command: controllers.Command) -> None:
        vehicle = self.io.vehicle
        assert self.frame is not None
        if command.kind == "position" and command.pos_ned_m is not None:
            north_m, east_m, down_m = floats3(command.pos_ned_m)
            lat_deg, lon_deg, _ = self.frame.to_geodetic(north_m, east_m, 0.0)
            await maybe_await(vehicle.send_position(lat_deg, lon_deg, -down_m, command.yaw_rad))
        elif command.acc_ned_m_s2 is not None:
            vel_n, vel_e, vel_d = floats3(command.vel_ned_m_s)
            acc_n, acc_e, acc_d = floats3(command.acc_ned_m_s2)
            await maybe_await(
                vehicle.send_velocity_accel_ned(vel_n, vel_e, vel_d, acc_n, acc_e, acc_d, command.yaw_rad)
            )
        else:
            vel = command.vel_ned_m_s
            await maybe_await(
                vehicle.send_velocity_ned(float(vel[0]), float(vel[1]), float(vel[2]), command.yaw_rad)
            )
        self.stats.commands_sent += 1

    def record_tick(self, ticker: Ticker) -> None:
        self.stats.ticks = ticker.ticks
        self.stats.ticks_skipped = ticker.skipped
        self.stats.max_tick_lateness_s = max(self.stats.max_tick_lateness_s, ticker.lateness_s)
        if len(self.stats.lateness_samples_s) < 100_000:
            self.stats.lateness_samples_s.append(ticker.lateness_s)

    def update_in_slot(self, now_s: float, fix: OwnFix, target: controllers.SlotTarget | None) -> None:
        if target is None or self.phase != "following":
            self._in_slot_since_s = None
            return
        error_m = separation_m(fix.pos_ned_m, target.pos_ned_m)
        if error_m <= self.config.in_slot_threshold_m:
            if self._in_slot_since_s is None:
                self._in_slot_since_s = now_s
        else:
            self._in_slot_since_s = None

    @property
    def in_slot(self) -> bool:
        return self._in_slot_since_s is not None and self.io.clock.now_s() - self._in_slot_since_s >= 2.0

    def _publish(self, fix: OwnFix) -> None:
        flags = wire.Flags(0)
        if self.io.vehicle.armed:
            flags |= wire.Flags.ARMED
        if self.in_slot:
            flags |= wire.Flags.IN_SLOT
        if self.phase == "holding":
            flags |= wire.Flags.HOLDING
        if self.phase == "landing":
            flags |= wire.Flags.LANDING
        self._seq += 1
        now_s = self.io.clock.now_s()
        loss = self.master_rx.loss(now_s)
        packet = packet_from_fix(
            fix,
            sysid=self.sysid,
            role=wire.Role.FOLLOWER,
            seq=self._seq,
            flags=flags,
            slot_index=self.config.slot_index,
            rx_rate_hz=min(255, round(self.master_rx.rate_hz(now_s))),
            rx_loss_pct=wire.RX_LOSS_UNKNOWN if loss is None else round(100.0 * loss),
            utc_us=self.io.node_freshness().next_stamp_us(),
        )
        self._last_published = wire.encode(packet, self.io.key)
        self.io.publisher.publish(self._last_published)

    log_tick = write_log_row
    """One row of the follower log per tick (nothing without a log): :func:`swarm_follow.nodes.follower_log.write_log_row`."""


__all__ = ["ARDUPILOT_FOLLOW", "LOST_ACTIONS", "FollowerConfig", "FollowerNode", "FollowerStats"]
