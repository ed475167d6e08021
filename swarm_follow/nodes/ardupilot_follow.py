"""``--controller ardupilot-follow``: the baseline of ArduPilot's onboard FOLLOW mode (Copter mode 23).

Instead of computing velocity commands, the follower node hands the control loop to its flight controller:

1. take off like every follower (GUIDED, arm, take off, wait for the altitude);
2. configure AP_Follow: ``FOLL_ENABLE 1``, ``FOLL_SYSID`` = the master's system id, ``FOLL_OFS_TYPE 1``
   (offsets in the lead's heading frame: **+X forward, +Y right, +Z down**, so ``X = forward_m``,
   ``Y = right_m``, ``Z = offset_down_m`` of the slot), ``FOLL_YAW_BEHAVE 2`` (same heading as the lead, as
   the project's own laws fly), ``FOLL_ALT_TYPE 1`` (relative altitude), ``FOLL_DIST_MAX`` large enough
   for the slot, and ``FOLL_ACCEL_H 0``;
3. relay every valid master state packet (validated by :meth:`FollowerNode.handle_datagram`: HMAC, master
   sysid, replay filter, plausibility) to the flight controller as GLOBAL_POSITION_INT, plus a HEARTBEAT each second;
4. switch to FOLLOW once the master is heard.

Why ``FOLL_ACCEL_H 0``: on ArduPilot builds before May 2026 (like V4.7.0-dev 90700977) FOLLOW's kinematic
shaping of the lead's heading adds ``(offset × ẑ)·|offset|·ψ̇`` to the offset velocity (wrong sign, and it
scales with |offset|², so a 50 m slot gets a huge spurious term from any heading rate) and its vertical
estimate drifts (fixed upstream by PRs #33038 and #33109). With FOLL_ACCEL_H = 0 the heading shaping is off
and FOLLOW dead-reckons the offset point with the lead's velocity: its best working configuration here.

Source system. AP_Follow accepts a GLOBAL_POSITION_INT only when the message's *sender* sysid equals
``FOLL_SYSID`` (and never its own sysid). The node's vehicle link speaks as the GCS (sysid 255), so the relay
uses a second pymavlink encoder with ``srcSystem = master sysid`` writing to the same byte stream. Relayed
packets bypass the link's tlog. The fields: lat/lon (1e-7 deg), ``relative_alt`` (mm), ``alt`` (mm AMSL,
from the follower's home altitude, unused with FOLL_ALT_TYPE 1), velocity (cm/s), ``hdg`` (cdeg),
``time_boot_ms`` the master's own sample time (AP_Follow corrects its jitter against its own clock).

Lost master: the node's :class:`~swarm_follow.core.safety.LostMasterMonitor` applies as for the other laws:
silent for ``master_timeout_s`` → GUIDED, hold position; silent for ``lost_action_after_s`` → the lost
action; heard again → FOLLOW. The master's LAND flag → LAND. (FOLLOW itself would only hover after 3 s.)
"""

from __future__ import annotations

import contextlib
import logging
import math
from typing import TYPE_CHECKING, Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from swarm_follow.core import controllers, safety, wire
from swarm_follow.nodes.common import OwnFix
from swarm_follow.nodes.follower_config import ARDUPILOT_FOLLOW

if TYPE_CHECKING:
    from swarm_follow.nodes.follower import FollowerNode

log = logging.getLogger("swarm_follow.ardupilot_follow")

CONTROLLER_NAME = ARDUPILOT_FOLLOW
"""The controller name of this baseline (one constant: :data:`swarm_follow.nodes.follower_config.ARDUPILOT_FOLLOW`)."""
FOLLOW_MODE = 23
HEARTBEAT_PERIOD_S = 1.0


def follow_params(
    master_sysid: int, offset_body_m: tuple[float, float], offset_down_m: float = 0.0
) -> dict[str, float]:
    """AP_Follow parameters for a slot ``(right_m, forward_m)`` (see the module docstring), in write order."""
    if not 1 <= master_sysid <= 255:
        raise ValueError(f"master sysid must be 1..255, got {master_sysid}")
    right_m, forward_m = offset_body_m
    if not all(math.isfinite(v) for v in (right_m, forward_m, offset_down_m)):
        raise ValueError(f"slot offset must be finite, got {offset_body_m}, {offset_down_m}")
    distance_m = math.sqrt(right_m**2 + forward_m**2 + offset_down_m**2)
    return {
        "FOLL_ENABLE": 1.0,
        "FOLL_SYSID": float(master_sysid),
        "FOLL_OFS_TYPE": 1.0,
        "FOLL_OFS_X": forward_m,
        "FOLL_OFS_Y": right_m,
        "FOLL_OFS_Z": offset_down_m,
        "FOLL_YAW_BEHAVE": 2.0,
        "FOLL_ALT_TYPE": 1.0,
        "FOLL_DIST_MAX": max(100.0, 3.0 * distance_m),
        "FOLL_ACCEL_H": 0.0,
    }


class LeadRelay:
    """Writes the master's state to a flight controller as if the master itself sent it."""

    def __init__(self, stream: Any, master_sysid: int, home_alt_amsl_m: float = 0.0) -> None:
        self.stream = stream
        self.master_sysid = master_sysid
        self.home_alt_amsl_m = home_alt_amsl_m
        self._mav = mavlink.MAVLink(_Writer(stream), srcSystem=master_sysid, srcComponent=1)
        self.sent = 0

    def position(self, packet: wire.StatePacket) -> None:
        """GLOBAL_POSITION_INT from a master state packet."""
        heading_cdeg = round(math.degrees(packet.heading_rad % (2 * math.pi)) * 100) % 36000
        self._mav.send(
            mavlink.MAVLink_global_position_int_message(
                time_boot_ms=packet.time_boot_ms,
                lat=packet.lat_e7,
                lon=packet.lon_e7,
                alt=round((self.home_alt_amsl_m + packet.alt_rel_m) * 1000),
                relative_alt=round(packet.alt_rel_m * 1000),
                vx=_cm_s(packet.vel_n_m_s),
                vy=_cm_s(packet.vel_e_m_s),
                vz=_cm_s(packet.vel_d_m_s),
                hdg=heading_cdeg,
            )
        )
        self.sent += 1

    def heartbeat(self) -> None:
        self._mav.send(
            mavlink.MAVLink_heartbeat_message(
                mavlink.MAV_TYPE_QUADROTOR,
                mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_SAFETY_ARMED,
                4,
                mavlink.MAV_STATE_ACTIVE,
                3,
            )
        )


class _Writer:
    def __init__(self, stream: Any) -> None:
        self.stream = stream

    def write(self, data: bytes) -> None:
        if not self.stream.closed:
            self.stream.write(bytes(data))


def _cm_s(value_m_s: float) -> int:
    return max(-32768, min(32767, round(value_m_s * 100)))


async def configure_follow(vehicle: Any, params: dict[str, float]) -> None:
    """Write the AP_Follow parameters (FOLL_ENABLE first: it unhides the others)."""
    for name, value in params.items():
        await vehicle.set_param(name, value)


class FollowBaseline:
    """The follower strategy that hands the control loop to the flight controller's FOLLOW mode (see the module
    docstring): :class:`~swarm_follow.nodes.follower.FollowerNode` takes off, validates the packets, runs the
    lost-master monitor, logs and broadcasts as for its own laws; only the law is ArduPilot's."""

    packets_on_arrival = True
    """A master packet goes on to the autopilot as it arrives: AP_Follow extrapolates from its own receipt."""

    def __init__(self) -> None:
        self.relay: LeadRelay | None = None
        """Set up after take-off (:meth:`prepare`); None until then (nothing is relayed)."""
        self._next_heartbeat_s = 0.0
        self._next_mode_try_s = -math.inf

    async def prepare(self, node: FollowerNode) -> None:
        """Configure AP_Follow for the master and this slot, and start relaying the master to the autopilot."""
        cfg = node.config
        vehicle = node.io.vehicle
        master_sysid = cfg.master_sysid or node.master_sysid or 1
        node.master_sysid = master_sysid
        await configure_follow(vehicle, follow_params(master_sysid, node.offset_body_m, cfg.offset_down_m))
        home = vehicle.home
        self.relay = LeadRelay(vehicle.link.stream, master_sysid, home.alt_amsl_m if home else 0.0)
        log.info("follower %s: FOLLOW for sysid %d, slot %s", node.sysid, master_sysid, node.offset_body_m)

    def heard(self, node: FollowerNode, packet: wire.StatePacket, now_s: float) -> None:
        """Relay an accepted master packet as GLOBAL_POSITION_INT, plus a HEARTBEAT each second."""
        if self.relay is None:
            return
        try:
            self.relay.position(packet)
            if now_s >= self._next_heartbeat_s:
                self._next_heartbeat_s = now_s + HEARTBEAT_PERIOD_S
                self.relay.heartbeat()
        except (OSError, ValueError) as exc:
            log.debug("relay failed: %s", exc)

    async def tick(self, node: FollowerNode, tick_s: float, now_s: float, fix: OwnFix) -> None:
        """FOLLOW while the master is heard, GUIDED hold while it is not, the lost action or the master's
        landing request; a refused FOLLOW is tried again 2 s later, not every tick."""
        cfg = node.config
        vehicle = node.io.vehicle
        if node.master_flags & wire.Flags.LAND_REQUESTED and node.phase in ("following", "holding"):
            log.info("master requested landing: follower %s landing", node.sysid)
            await node.start_landing("land")
            return
        state = node.monitor.update(now_s, node.last_valid_s)
        estimate = None
        target = None
        if state is safety.MasterLinkState.ACTION and cfg.lost_action != "hold":
            await node.start_landing(cfg.lost_action)
            return
        if state is safety.MasterLinkState.FOLLOWING:
            estimate = node.estimator.estimate(now_s)
            if estimate is not None:
                target = controllers.slot_target(estimate, node.offset_body_m, cfg.offset_down_m)
                if vehicle.mode_number != FOLLOW_MODE and now_s >= self._next_mode_try_s:
                    self._next_mode_try_s = now_s + 2.0
                    await _set_mode_quietly(vehicle, FOLLOW_MODE)
                node.phase = "following"
        elif node.phase != "waiting":
            if node.phase != "holding":
                log.warning("follower %s: master silent, holding in GUIDED", node.sysid)
                await _set_mode_quietly(vehicle, "GUIDED")
                with contextlib.suppress(Exception):
                    vehicle.hold()
            node.phase = "holding"
        node.update_in_slot(now_s, fix, target)
        node.publish_if_due(now_s, fix)
        node.log_tick(tick_s, now_s, fix, estimate, target, None, [])


async def _set_mode_quietly(vehicle: Any, mode: int | str) -> None:
    try:
        await vehicle.set_mode(mode)
    except Exception as exc:  # a refused mode change must not crash a flying node; retried next tick
        log.warning("mode change to %s failed: %s", mode, exc)


__all__ = [
    "CONTROLLER_NAME",
    "FOLLOW_MODE",
    "FollowBaseline",
    "LeadRelay",
    "configure_follow",
    "follow_params",
]
