"""The MAVLink mission protocol, client side: the mission item, its upload and the clearing of a mission.

Upload: MISSION_COUNT, then the vehicle requests each item (MISSION_REQUEST_INT, answered with
MISSION_ITEM_INT; legacy MISSION_REQUEST, answered with MISSION_ITEM) and ends with MISSION_ACK
(https://mavlink.io/en/services/mission.html). The item is :class:`swarm_follow.missions.MissionItem`. The link (:meth:`~swarm_follow.mavlink.link.MavlinkLink.upload_mission`)
holds the lock and the subscription; the exchange itself is here.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from swarm_follow.mavlink.errors import MAVLinkMessage, MissionError, Replies, Send, mission_result_name
from swarm_follow.missions import MissionItem

__all__ = ["Exchange", "MissionItem", "check", "clear", "upload", "xy_int"]

log = logging.getLogger("swarm_follow.mavlink.link")

_GLOBAL_FRAMES = {
    mavlink.MAV_FRAME_GLOBAL,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    mavlink.MAV_FRAME_GLOBAL_INT,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT,
    mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
}
_LOCAL_FRAMES = {
    mavlink.MAV_FRAME_LOCAL_NED,
    mavlink.MAV_FRAME_LOCAL_ENU,
    mavlink.MAV_FRAME_LOCAL_OFFSET_NED,
    mavlink.MAV_FRAME_BODY_NED,
    mavlink.MAV_FRAME_BODY_OFFSET_NED,
    mavlink.MAV_FRAME_BODY_FRD,
    mavlink.MAV_FRAME_LOCAL_FRD,
    mavlink.MAV_FRAME_LOCAL_FLU,
}


def xy_int(item: MissionItem) -> tuple[int, int]:
    """x/y as MISSION_ITEM_INT carries them: 1e-7 degrees (global frames), 1e-4 m (local frames), else as is."""
    if item.frame in _GLOBAL_FRAMES:
        return round(item.param5 * 1e7), round(item.param6 * 1e7)
    if item.frame in _LOCAL_FRAMES:
        return round(item.param5 * 1e4), round(item.param6 * 1e4)
    return round(item.param5), round(item.param6)


def check(item: MissionItem, index: int) -> None:
    """``ValueError`` naming item ``index`` if it cannot be sent (x/y not finite, latitude/longitude out of
    range)."""
    values = (item.param1, item.param2, item.param3, item.param4, item.param5, item.param6, item.param7)
    # NaN is allowed in params 1-4 and 7 by MAVLink ("use current/default"), never in x/y.
    if not (math.isfinite(item.param5) and math.isfinite(item.param6)):
        raise ValueError(f"mission item {index}: param5/param6 (x/y) must be finite, got {values}")
    if item.frame in _GLOBAL_FRAMES and not (-90.0 <= item.param5 <= 90.0 and -180.0 <= item.param6 <= 180):
        raise ValueError(f"mission item {index}: latitude/longitude out of range: {values[4:6]}")


@dataclass(frozen=True)
class Exchange:
    """One conversation of the mission protocol: ``replies`` yields the vehicle's answers to it (requests,
    ACK), ``send`` sends to it; ``target`` is (system, component). When nothing arrives within ``timeout_s``
    the last message is sent again, at most ``retries`` times in a row."""

    replies: Replies
    send: Send
    target: tuple[int, int]
    mission_type: int
    retries: int
    timeout_s: float


async def upload(exchange: Exchange, items: Sequence[MissionItem]) -> None:
    """Upload ``items`` to the exchange's target."""
    replies, send, mission_type = exchange.replies, exchange.send, exchange.mission_type
    retries, timeout_s = exchange.retries, exchange.timeout_s
    ts, tc = exchange.target
    count = len(items)
    last_sent: MAVLinkMessage = mavlink.MAVLink_mission_count_message(ts, tc, count, mission_type)
    what = "MISSION_COUNT"
    send(last_sent)
    highest_sent = -1
    silent = 0
    while True:
        try:
            msg = await replies.get(timeout_s)
        except TimeoutError:
            silent += 1
            if silent > retries:
                raise MissionError(
                    f"mission upload stalled: no answer to {what} after {retries + 1} attempts "
                    f"{timeout_s:g} s apart"
                ) from None
            send(last_sent)
            continue
        silent = 0
        if msg.get_type() == "MISSION_ACK":
            if msg.type != mavlink.MAV_MISSION_ACCEPTED:
                raise MissionError(f"mission upload rejected: {mission_result_name(msg.type)}")
            if highest_sent + 1 < count:
                raise MissionError(
                    f"mission upload: vehicle accepted after {highest_sent + 1} of {count} items"
                )
            return
        seq = int(msg.seq)
        if not 0 <= seq < count:
            log.warning("vehicle requested mission item %d of %d; ignored", seq, count)
            continue
        item = items[seq]
        if msg.get_type() == "MISSION_REQUEST_INT":
            x, y = xy_int(item)
            last_sent = mavlink.MAVLink_mission_item_int_message(
                ts, tc, seq, item.frame, item.command, item.current, item.autocontinue,
                item.param1, item.param2, item.param3, item.param4, x, y, item.param7, mission_type,
            )  # fmt: skip
        else:
            last_sent = mavlink.MAVLink_mission_item_message(
                ts, tc, seq, item.frame, item.command, item.current, item.autocontinue,
                item.param1, item.param2, item.param3, item.param4,
                item.param5, item.param6, item.param7, mission_type,
            )  # fmt: skip
        what = f"mission item {seq}"
        highest_sent = max(highest_sent, seq)
        send(last_sent)


async def clear(exchange: Exchange) -> None:
    """Delete the mission of the exchange's target (MISSION_CLEAR_ALL → MISSION_ACK)."""
    ts, tc = exchange.target
    for _ in range(exchange.retries + 1):
        exchange.send(mavlink.MAVLink_mission_clear_all_message(ts, tc, exchange.mission_type))
        try:
            ack = await exchange.replies.get(exchange.timeout_s)
        except TimeoutError:
            continue
        if ack.type != mavlink.MAV_MISSION_ACCEPTED:
            raise MissionError(f"mission clear rejected: {mission_result_name(ack.type)}")
        return
    raise MissionError(f"mission clear: no MISSION_ACK after {exchange.retries + 1} attempts")
