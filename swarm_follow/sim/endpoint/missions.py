"""The simulated copter's mission protocol on one channel (ArduPilot's ``MissionItemProtocol.cpp``): upload
and download of the mission, fence and rally items, clearing, the current item, and MAVProxy's GUIDED
"fly to here" item."""

from __future__ import annotations

import math
from typing import Any

from swarm_follow.sim.endpoint.channel import Channel, M
from swarm_follow.sim.mission_items import GLOBAL_FRAMES, MissionItem
from swarm_follow.sim.state import CopterMode

_UPLOAD_RETRY_S = 1.0
_UPLOAD_TIMEOUT_S = 8.0
_MAX_MISSION_ITEMS = 700


class _Upload:
    def __init__(self, mission_type: int, count: int, now_s: float) -> None:
        self.mission_type = mission_type
        self.count = count
        self.items: list[MissionItem] = []
        self.last_request_s = now_s
        self.last_progress_s = now_s
        self.use_int = True


class MissionProtocol(Channel):
    """Mission transfers and the mission commands of one channel."""

    _upload: _Upload | None
    _upload_client: tuple[int, int]

    def _items(self, mission_type: int) -> list[MissionItem] | None:
        c = self.copter
        if mission_type == M.MAV_MISSION_TYPE_MISSION:
            return c.mission
        if mission_type in (M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY):
            return c.other_items.setdefault(mission_type, [])
        return None

    def _mission_ack(self, msg: Any, result: int, mission_type: int) -> None:
        self.send(
            M.MAVLink_mission_ack_message(msg.get_srcSystem(), msg.get_srcComponent(), result, mission_type)
        )

    def _on_mission_count(self, msg: Any) -> None:
        if not self._for_us(msg):
            return
        mtype = getattr(msg, "mission_type", 0)
        if self._items(mtype) is None:
            self._mission_ack(msg, M.MAV_MISSION_UNSUPPORTED, mtype)
            return
        if msg.count > _MAX_MISSION_ITEMS:
            self._mission_ack(msg, M.MAV_MISSION_NO_SPACE, mtype)
            return
        if msg.count == 0:
            self._store(mtype, [])
            self._mission_ack(msg, M.MAV_MISSION_ACCEPTED, mtype)
            return
        up = self._upload
        if up is not None and (msg.get_srcSystem(), msg.get_srcComponent()) != self._upload_client:
            self._mission_ack(msg, M.MAV_MISSION_DENIED, mtype)  # someone else is uploading
            return
        self._upload = _Upload(mtype, msg.count, self.copter.time_s)
        self._upload_client = (msg.get_srcSystem(), msg.get_srcComponent())
        self._request_item(0)

    def _request_item(self, seq: int) -> None:
        up = self._upload
        assert up is not None
        sysid, compid = self._upload_client
        up.last_request_s = self.copter.time_s
        if up.use_int:
            self.send(M.MAVLink_mission_request_int_message(sysid, compid, seq, up.mission_type))
        else:
            self.send(M.MAVLink_mission_request_message(sysid, compid, seq, up.mission_type))

    def _upload_tick(self, now_s: float) -> None:
        up = self._upload
        assert up is not None
        if now_s - up.last_progress_s > _UPLOAD_TIMEOUT_S:
            self._upload = None
            sysid, compid = self._upload_client
            self.send(
                M.MAVLink_mission_ack_message(
                    sysid, compid, M.MAV_MISSION_OPERATION_CANCELLED, up.mission_type
                )
            )
            return
        if now_s - up.last_request_s >= _UPLOAD_RETRY_S:
            self._request_item(len(up.items))

    def _on_mission_item(self, msg: Any) -> None:
        if not self._for_us(msg):
            return
        is_int = msg.get_type() == "MISSION_ITEM_INT"
        item = _to_item(msg, is_int)
        if item is None:
            return
        mtype = getattr(msg, "mission_type", 0)
        if msg.current == 2 and mtype == 0:
            self._guided_goto(item, msg)
            return
        up = self._upload
        if up is None or mtype != up.mission_type:
            return
        if not is_int:
            up.use_int = False
        if msg.seq != len(up.items):  # ArduPilot: INVALID_SEQUENCE, the upload goes on (re-requested in 1 s)
            self._mission_ack(msg, M.MAV_MISSION_INVALID_SEQUENCE, mtype)
            return
        if (msg.get_srcSystem(), msg.get_srcComponent()) != self._upload_client:
            self._mission_ack(msg, M.MAV_MISSION_DENIED, mtype)
            return
        up.items.append(item)
        up.last_progress_s = self.copter.time_s
        if len(up.items) < up.count:
            self._request_item(len(up.items))
            return
        self._upload = None
        self._store(mtype, up.items)
        self._mission_ack(msg, M.MAV_MISSION_ACCEPTED, mtype)

    def _store(self, mission_type: int, items: list[MissionItem]) -> None:
        c = self.copter
        if mission_type == M.MAV_MISSION_TYPE_MISSION:
            c.set_mission(items)
            if items:
                c._text(6, f"Flight plan received ({len(items)} items)")
        else:
            c.other_items[mission_type] = list(items)

    def _guided_goto(self, item: MissionItem, msg: Any) -> None:
        c = self.copter
        target = c.mission_item_ned(item)
        if c.mode != CopterMode.GUIDED or target is None:
            self._mission_ack(msg, M.MAV_MISSION_ERROR, 0)
            return
        c.set_guided_target(0x0DF8, target, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0)
        self._mission_ack(msg, M.MAV_MISSION_ACCEPTED, 0)

    def _download_items(self, msg: Any) -> tuple[int, list[MissionItem]] | None:
        """The mission type a download request asks for and its items, or None when refused (answered with
        DENIED during an upload, UNSUPPORTED for an unknown type)."""
        if not self._for_us(msg):
            return None
        if self._upload is not None:
            # our own requests are MISSION_REQUEST(_INT) too, but addressed to the client: this is a download
            self._mission_ack(msg, M.MAV_MISSION_DENIED, getattr(msg, "mission_type", 0))
            return None
        mtype = getattr(msg, "mission_type", 0)
        items = self._items(mtype)
        if items is None:
            self._mission_ack(msg, M.MAV_MISSION_UNSUPPORTED, mtype)
            return None
        return mtype, items

    def _on_mission_request_list(self, msg: Any) -> None:
        download = self._download_items(msg)
        if download is None:
            return
        mtype, items = download
        count = max(len(items), 1) if mtype == 0 else len(items)
        self.send(M.MAVLink_mission_count_message(msg.get_srcSystem(), msg.get_srcComponent(), count, mtype))

    def _on_mission_request(self, msg: Any) -> None:
        download = self._download_items(msg)
        if download is None:
            return
        mtype, items = download
        c = self.copter
        if mtype == 0 and msg.seq == 0:
            lat, lon, alt = c.home_geodetic
            item = MissionItem(0, 0, 16, x=round(lat * 1e7), y=round(lon * 1e7), z=alt)
        elif 0 <= msg.seq < len(items):
            item = items[msg.seq]
        else:
            self._mission_ack(msg, M.MAV_MISSION_INVALID_SEQUENCE, mtype)
            return
        current = 1 if (mtype == 0 and msg.seq == c.mission_current) else 0
        x: float
        y: float
        if msg.get_type() == "MISSION_REQUEST_INT":
            build, x, y = M.MAVLink_mission_item_int_message, item.x, item.y
        else:  # legacy MISSION_ITEM: degrees for global frames
            glob = item.frame in GLOBAL_FRAMES
            build = M.MAVLink_mission_item_message
            x = item.x * 1e-7 if glob else float(item.x)
            y = item.y * 1e-7 if glob else float(item.y)
        self.send(
            build(
                msg.get_srcSystem(),
                msg.get_srcComponent(),
                msg.seq,
                item.frame,
                item.command,
                current,
                item.autocontinue,
                item.param1,
                item.param2,
                item.param3,
                item.param4,
                x,
                y,
                item.z,
                mtype,
            )
        )

    def _on_mission_clear_all(self, msg: Any) -> None:
        if not self._for_us(msg):
            return
        if self._upload is not None:
            self._mission_ack(msg, M.MAV_MISSION_ERROR, getattr(msg, "mission_type", 0))
            return
        mtype = getattr(msg, "mission_type", 0)
        if mtype == M.MAV_MISSION_TYPE_ALL:
            for t in (0, 1, 2):
                self._store(t, [])
        elif self._items(mtype) is None:
            self._mission_ack(msg, M.MAV_MISSION_UNSUPPORTED, mtype)
            return
        else:
            self._store(mtype, [])
        self._mission_ack(msg, M.MAV_MISSION_ACCEPTED, mtype)

    def _on_mission_set_current(self, msg: Any) -> None:
        if not self._for_us(msg):
            return
        if not self.copter.set_mission_current(msg.seq):
            self.copter._text(4, f"Mission set current failed: {msg.seq}")


def _to_item(msg: Any, is_int: bool) -> MissionItem | None:
    vals = (msg.param1, msg.param2, msg.param3, msg.param4, msg.z)
    if not all(math.isfinite(v) for v in vals):
        return None
    if is_int:
        x, y = int(msg.x), int(msg.y)
    else:
        if not (math.isfinite(msg.x) and math.isfinite(msg.y)):
            return None
        if msg.frame in GLOBAL_FRAMES:
            x, y = round(msg.x * 1e7), round(msg.y * 1e7)
        else:
            x, y = round(msg.x), round(msg.y)
    return MissionItem(
        msg.seq,
        msg.frame,
        msg.command,
        msg.param1,
        msg.param2,
        msg.param3,
        msg.param4,
        x,
        y,
        msg.z,
        msg.autocontinue,
    )
