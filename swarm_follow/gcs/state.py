"""The ground station's state, without textual: vehicles, broadcast senders, roles, slots, events, panels.

:class:`GcsState` is what the screen shows, as plain data: the :class:`~swarm_follow.mavlink.vehicle.Vehicle`
of each link (its latest messages), the latest broadcast packet per sysid with its
:class:`~swarm_follow.gcs.model.SeqStats`, the event log, and from them each table row's cells (text and a
style name), the plan view's marks and the health panel's lines. The textual view
(:mod:`swarm_follow.gcs.app`) reads it every ``refresh_period_s``; the I/O tasks feed it. Time is passed in.
"""

from __future__ import annotations

import collections
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Protocol

from swarm_follow.core import formation_frame, wire
from swarm_follow.core.geo import LocalFrame
from swarm_follow.gcs import commands
from swarm_follow.gcs.model import FormationSpec, PlanMark, RmsWindow, SeqStats, link_level
from swarm_follow.mavlink.vehicle import Vehicle
from swarm_follow.nodes.common import advance_formation_frame

__all__ = ["COLUMNS", "Cell", "GcsSettings", "GcsState", "SenderState", "VehicleState"]

COLUMNS: tuple[tuple[str, str], ...] = (
    ("sysid", "sysid"),
    ("role", "role"),
    ("mode", "mode"),
    ("armed", "armed"),
    ("gps", "GPS"),
    ("battery", "bat %"),
    ("alt", "alt m"),
    ("speed", "gs m/s"),
    ("slot_err", "slot err m"),
    ("link", "link"),
    ("result", "last command"),
    ("status", "STATUSTEXT"),
)
"""The vehicle table's columns: (key, heading)."""
_FIX_NAMES = {0: "none", 1: "none", 2: "2D", 3: "3D", 4: "DGPS", 5: "RTKfl", 6: "RTK"}
_LEVEL_STYLE = {"ok": "green", "amber": "bold yellow", "red": "bold red"}

Cell = tuple[str, str | None]
"""A table cell: its text and a rich style name (``None``: plain text)."""


class _Counts(Protocol):
    packets_out: int
    packets_in: int


@dataclass(frozen=True)
class GcsSettings:
    """How the ground station behaves (validated on construction: ``ValueError`` with one clear line)."""

    formation: str = "linear"
    spacing_m: float = 50.0
    n_uavs: int | None = None
    """Formation size, master included (``None``: the number of connections)."""
    master_sysid: int | None = None
    """The master's sysid when no broadcast says so."""
    takeoff_alt_m: float = 10.0
    amber_after_s: float = 2.0
    """Heartbeat age at which a link turns amber."""
    stale_after_s: float = 5.0
    """Heartbeat age at which a link turns red and its row is marked STALE."""
    stream_rate_hz: float = 5.0
    refresh_period_s: float = 0.25
    command_timeout_s: float = 15.0
    trail_points: int = 60
    key: bytes | None = None
    """Pre-shared key of the swarm's broadcast (tagged packets are verified with it)."""
    reconnect_period_s: float = 3.0
    formation_heading: str = "master"
    """The followers' ``--formation-heading``: the ground station lays the slots out about the same
    formation frame they fly, computed from the master's broadcast packets with the same code."""
    formation_turn_rate_deg_s: float | None = None
    """The followers' ``--formation-turn-rate`` (None: derived, ``auto``; inf: ungoverned)."""
    follower_max_speed_h_m_s: float = 12.0
    """The followers' horizontal speed cap (``--max-speed``): the frame's derived turn limits use it."""
    follower_max_accel_m_s2: float = 5.0
    """The followers' acceleration cap."""

    def __post_init__(self) -> None:
        FormationSpec(self.formation, self.spacing_m, max(self.n_uavs or 2, 2))  # validates the name/spacing
        formation_frame.check_frame_options(self.formation_heading, self.formation_turn_rate_deg_s)
        for cap in ("follower_max_speed_h_m_s", "follower_max_accel_m_s2"):
            if not getattr(self, cap) > 0:
                raise ValueError(f"{cap} must be > 0, got {getattr(self, cap)!r}")
        if self.n_uavs is not None and self.n_uavs < 2:
            raise ValueError(f"formation size must be at least 2 UAVs, got {self.n_uavs}")
        if self.master_sysid is not None and not 1 <= self.master_sysid <= 255:
            raise ValueError(f"master sysid must be 1..255, got {self.master_sysid}")
        for name in ("takeoff_alt_m", "amber_after_s", "stale_after_s", "stream_rate_hz", "refresh_period_s"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        if self.stale_after_s <= self.amber_after_s:
            raise ValueError(
                f"stale_after_s ({self.stale_after_s:g}) must exceed amber_after_s ({self.amber_after_s:g})"
            )


@dataclass
class VehicleState:
    """What the ground station keeps about one connection."""

    index: int
    label: str
    """The connection string (or ``sim:i``)."""
    vehicle: Vehicle | None = None
    trail_ned_m: collections.deque[tuple[float, float]] = field(
        default_factory=lambda: collections.deque(maxlen=60)
    )
    result: str = ""
    result_ok: bool | None = None
    slot_error_m: float | None = None


@dataclass
class SenderState:
    """The latest broadcast packet of one sysid and its sequence statistics."""

    packet: wire.StatePacket
    stats: SeqStats


class GcsState:
    """Everything the ground station knows, and what its panels show (see the module docstring)."""

    def __init__(
        self,
        labels: Sequence[str],
        settings: GcsSettings | None = None,
        *,
        broadcast: str | None = None,
        forward: Sequence[str] = (),
    ) -> None:
        self.settings = settings or GcsSettings()
        self.broadcast = broadcast
        """The swarm broadcast's endpoint listened to, else ``None``."""
        self.forward_specs = list(forward)
        self.states = [
            VehicleState(i, label, trail_ned_m=collections.deque(maxlen=self.settings.trail_points))
            for i, label in enumerate(labels)
        ]
        self.senders: dict[int, SenderState] = {}
        self.bad_broadcast_packets = 0
        self.sysid_collisions: set[int] = set()
        """Sysids heard in both roles on the broadcast."""
        self.formation_rms = RmsWindow(10.0)
        self.forwarder: _Counts | None = None
        """The MAVLink forwarder's packet counts, once forwarding runs."""
        self.frame: LocalFrame | None = None
        self.formation_frame: formation_frame.FormationFrame | None = None
        """The followers' formation frame, fed with the master's broadcast packets (None until one)."""
        self._frame_packet: tuple[float, float] | None = None
        """(master time, receive time) of the newest master packet the frame took."""
        self.frame_heading_rad: float | None = None
        """The frame's heading at the last :meth:`update` (None: no master packet heard; the slots are then
        laid out about the master's own heading from its telemetry)."""
        self.events: list[str] = []
        """Every event-log line."""
        self.event_sinks: list[Callable[[datetime, str, str], None]] = []
        """Called with (time, line, text) for each event (the view's widget and file)."""

    # ------------------------------------------------------------------------------------------ events
    def log_event(self, text: str) -> None:
        """Add a line to the event log, stamped with the wall-clock time (UTC), and pass it to the sinks."""
        stamp = datetime.now(UTC)
        line = f"{stamp:%H:%M:%S} {text}"
        self.events.append(line)
        for sink in self.event_sinks:
            sink(stamp, line, text)

    def on_packet(self, packet: wire.StatePacket, recv_time_s: float) -> None:
        """Take one decoded broadcast packet (role, slot, flags, sequence statistics of its sender)."""
        sender = self.senders.get(packet.sysid)
        if sender is None:
            sender = self.senders[packet.sysid] = SenderState(packet, SeqStats(5.0))
            self.log_event(f"broadcast: heard {packet.role.name.lower()} sysid {packet.sysid}")
        elif sender.packet.role != packet.role and packet.sysid not in self.sysid_collisions:
            self.sysid_collisions.add(packet.sysid)
            self.log_event(
                f"SYSID COLLISION: sysid {packet.sysid} is heard as both master and follower (two vehicles "
                "share one MAV_SYSID)"
            )
        sender.packet = packet
        sender.stats.add(packet.seq, recv_time_s)
        if packet.role == wire.Role.MASTER and packet.sysid not in self.sysid_collisions:
            self._feed_frame(packet, recv_time_s)

    def _feed_frame(self, packet: wire.StatePacket, recv_time_s: float) -> None:
        """Advance the formation frame with one master packet, as every follower does."""
        if self.formation_frame is None:
            spec = self.formation_spec()
            if spec is None:
                return
            self.formation_frame = formation_frame.frame_for(
                self.settings.formation_heading,
                max(math.hypot(r, f) for r, f in spec.offsets_body_m()),
                self.settings.follower_max_speed_h_m_s,
                self.settings.follower_max_accel_m_s2,
                self.settings.formation_turn_rate_deg_s,
            )
        master_time_s = advance_formation_frame(self.formation_frame, packet)
        if self.formation_frame.started:
            self._frame_packet = (master_time_s, recv_time_s)

    # ------------------------------------------------------------------------------------------- model
    def role_of(self, sysid: int | None) -> tuple[str, int | None]:
        """(``master``/``follower``/``?``, slot index) of a sysid, from its broadcast or the settings."""
        if sysid is None:
            return "?", None
        sender = self.senders.get(sysid)
        if sender is not None:
            slot = None if sender.packet.slot_index == wire.SLOT_NONE else sender.packet.slot_index
            return ("master" if sender.packet.role == wire.Role.MASTER else "follower"), slot
        if self.settings.master_sysid == sysid:
            return "master", None
        return "?", None

    def master_state(self) -> VehicleState | None:
        """The connection of the master (by broadcast role, else ``master_sysid``)."""
        for state in self.states:
            if state.vehicle is not None and self.role_of(state.vehicle.system_id)[0] == "master":
                return state
        return None

    def ned(self, vehicle: Vehicle) -> tuple[float, float] | None:
        """A vehicle's (north, east) about the first position heard (``None`` before a fix)."""
        pos = vehicle.position
        if pos is None:
            return None
        if self.frame is None:
            self.frame = LocalFrame(pos.lat_deg, pos.lon_deg, 0.0)
        north_m, east_m, _ = self.frame.to_ned(pos.lat_deg, pos.lon_deg, 0.0)
        return north_m, east_m

    def formation_spec(self) -> FormationSpec | None:
        """The formation the settings name, sized by them or by the connections (``None`` below 2)."""
        n_uavs = self.settings.n_uavs or len(self.states)
        if n_uavs < 2:
            return None
        return FormationSpec(self.settings.formation, self.settings.spacing_m, n_uavs)

    def slot_target_ned(self, slot: int) -> tuple[float, float] | None:
        """Where slot ``slot`` is now, from the master's telemetry (``None`` when unknown)."""
        master = self.master_state()
        spec = self.formation_spec()
        if master is None or master.vehicle is None or spec is None:
            return None
        pos = master.vehicle.position
        ned = self.ned(master.vehicle)
        heading_rad = (
            pos.heading_rad if pos is not None and self.frame_heading_rad is None else self.frame_heading_rad
        )
        if pos is None or ned is None or heading_rad is None or not math.isfinite(heading_rad):
            return None
        try:
            return spec.slot_ned_m(slot, ned[0], ned[1], heading_rad)
        except ValueError:
            return None

    def update(self, now_s: float) -> None:
        """Recompute the frame's heading, trails, slot errors and the formation RMS from the latest
        telemetry (``now_s`` on the clock the packets' receive times are on)."""
        if self.formation_frame is not None and self._frame_packet is not None:
            master_time_s, recv_time_s = self._frame_packet
            frame_now = self.formation_frame.at(master_time_s + max(now_s - recv_time_s, 0.0))
            self.frame_heading_rad = frame_now.heading_rad
        for state in self.states:
            vehicle = state.vehicle
            state.slot_error_m = None
            if vehicle is None:
                continue
            ned = self.ned(vehicle)
            if ned is not None and (not state.trail_ned_m or state.trail_ned_m[-1] != ned):
                state.trail_ned_m.append(ned)
            role, slot = self.role_of(vehicle.system_id)
            if (
                role == "follower"
                and slot is not None
                and ned is not None
                and vehicle.link.heartbeat_age_s < (self.settings.stale_after_s)
            ):
                target = self.slot_target_ned(slot)
                if target is not None:
                    state.slot_error_m = math.hypot(ned[0] - target[0], ned[1] - target[1])
                    if vehicle.armed:
                        self.formation_rms.add(now_s, state.slot_error_m)

    # ---------------------------------------------------------------------------------------- panels
    def row_cells(self, state: VehicleState) -> dict[str, Cell]:
        """The table cells of one connection: (text, style), style ``None`` for plain text."""
        v = state.vehicle
        cells: dict[str, Cell] = {key: ("—", None) for key, _ in COLUMNS}
        if state.result:
            style = "green" if state.result_ok else "bold red"
            cells["result"] = (state.result[:90], style)
        if v is None or v.system_id is None:
            cells["link"] = ("connecting", "yellow")
            return cells
        age_s = v.heartbeat_age_s
        level = link_level(age_s, self.settings.amber_after_s, self.settings.stale_after_s)
        role, slot = self.role_of(v.system_id)
        role_text = f"{role} {slot}" if slot is not None else role
        role_style: str | None = None
        sender = self.senders.get(v.system_id)
        if sender is not None and sender.packet.flags & wire.Flags.HOLDING:
            role_text, role_style = f"{role_text} HOLD", "bold yellow"
        if v.system_id in self.sysid_collisions:
            role_text, role_style = f"{role_text} SYSID COLLISION", "bold red"
        sats = v.satellites
        fix = _FIX_NAMES.get(v.gps_fix_type, str(v.gps_fix_type))
        battery = v.battery_pct
        age_text = f"{age_s:.1f}s" if math.isfinite(age_s) else "never"
        cells.update(
            sysid=(str(v.system_id), None),
            role=(role_text, role_style),
            mode=(v.mode_name or "—", None),
            armed=("ARMED", "bold red") if v.armed else ("disarmed", "green"),
            gps=(f"{fix}/{sats if sats is not None else '?'}", None),
            battery=(f"{battery:.0f}" if battery is not None else "—", None),
            link=(f"STALE {age_text}" if level == "red" else age_text, _LEVEL_STYLE[level]),
        )
        pos = v.position
        if pos is not None:
            cells["alt"] = (f"{pos.alt_rel_m:.1f}", None)
            cells["speed"] = (f"{math.hypot(pos.vel_n_m_s, pos.vel_e_m_s):.1f}", None)
        if state.slot_error_m is not None:
            cells["slot_err"] = (f"{state.slot_error_m:.1f}", None)
        text = v.last_statustext
        if text:
            cells["status"] = (text[:50], None)
        return cells

    def plan_marks(self) -> tuple[list[PlanMark], tuple[float, float]]:
        """Everything the plan view draws (trails, then slots, then vehicles) and its centre (north, east)."""
        marks: list[PlanMark] = []
        vehicles: list[PlanMark] = []
        centre: tuple[float, float] | None = None
        master = self.master_state()
        for state in self.states:
            v = state.vehicle
            if v is None:
                continue
            for north_m, east_m in list(state.trail_ned_m)[:-1]:
                marks.append(PlanMark(north_m, east_m, "·", "dim", fit=False))
            ned = self.ned(v)
            if ned is None:
                continue
            role, slot = self.role_of(v.system_id)
            stale = v.heartbeat_age_s >= self.settings.stale_after_s
            if role == "master":
                vehicles.append(PlanMark(ned[0], ned[1], "M", "bold red" if stale else "bold cyan"))
                if state is master:
                    centre = ned
            else:
                char = str((v.system_id or 0) % 10)
                vehicles.append(PlanMark(ned[0], ned[1], char, "bold red" if stale else "bold green"))
                if slot is not None:
                    target = self.slot_target_ned(slot)
                    if target is not None:
                        marks.append(PlanMark(target[0], target[1], "+", "yellow"))
        if centre is None:
            points = [(m.north_m, m.east_m) for m in vehicles]
            centre = (
                (sum(p[0] for p in points) / len(points), sum(p[1] for p in points) / len(points))
                if points
                else (0.0, 0.0)
            )
        return marks + vehicles, centre

    def health_lines(self, now_s: float) -> list[str]:
        """The swarm-health panel as lines of text."""
        lines: list[str] = []
        if self.broadcast is None and not self.senders:
            lines.append("no --broadcast: roles, slots and packet rates unknown")
        else:
            lines.append(f"broadcast {self.broadcast or ''} (as heard at this GCS):")
            if not self.senders:
                lines.append("  nothing heard yet")
            for sysid in sorted(self.senders, key=lambda s: (self.senders[s].packet.role, s)):
                sender = self.senders[sysid]
                packet, stats = sender.packet, sender.stats
                loss = stats.loss(now_s)
                loss_text = f"{100.0 * loss:.1f} %" if loss is not None else "—"
                flags = [
                    f.name
                    for f in (wire.Flags.IN_SLOT, wire.Flags.HOLDING, wire.Flags.LANDING)
                    if packet.flags & f
                ]
                role = packet.role.name.lower()
                slot = "" if packet.slot_index == wire.SLOT_NONE else f" slot {packet.slot_index}"
                lines.append(
                    f"  {role} {sysid}{slot}: {stats.rate_hz(now_s):.1f} Hz, loss {loss_text}"
                    + (f", {' '.join(str(f) for f in flags)}" if flags else "")
                )
                if packet.role == wire.Role.FOLLOWER:
                    seen = "—" if packet.rx_loss_pct == wire.RX_LOSS_UNKNOWN else f"{packet.rx_loss_pct} %"
                    lines.append(f"    hears the master at {packet.rx_rate_hz} Hz, loss {seen}")
            if self.bad_broadcast_packets:
                lines.append(f"  rejected packets: {self.bad_broadcast_packets}")
            if self.sysid_collisions:
                sysids = ", ".join(str(s) for s in sorted(self.sysid_collisions))
                lines.append(f"  SYSID COLLISION (master and follower share): {sysids}")
        rms = self.formation_rms.rms(now_s)
        count = self.formation_rms.count(now_s)
        lines.append(
            f"formation RMS slot error (10 s): {rms:.2f} m over {count} samples"
            if rms is not None
            else "formation RMS slot error (10 s): —"
        )
        if self.forwarder is not None:
            lines.append(
                f"forward {', '.join(self.forward_specs)}: {self.forwarder.packets_out} out, "
                f"{self.forwarder.packets_in} in"
            )
        return lines

    # ---------------------------------------------------------------------------------------- commands
    def connected(self) -> list[VehicleState]:
        """The connections whose vehicle has a sysid (a HEARTBEAT was heard)."""
        return [s for s in self.states if s.vehicle is not None and s.vehicle.system_id is not None]

    def targets_for(self, name: str, states: Sequence[VehicleState]) -> list[VehicleState]:
        """The connections a command applies to (followers only for start/stop following)."""
        spec = commands.COMMANDS[name]
        if not spec.followers_only:
            return list(states)
        return [
            s for s in states if s.vehicle is not None and self.role_of(s.vehicle.system_id)[0] == "follower"
        ]

    def any_armed(self) -> bool:
        """Whether any connected vehicle is armed."""
        return any(s.vehicle is not None and s.vehicle.armed for s in self.states)

    def armed_sysids(self) -> list[str]:
        """The sysids of the armed vehicles."""
        return [str(s.vehicle.system_id) for s in self.states if s.vehicle is not None and s.vehicle.armed]
