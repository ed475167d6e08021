"""``swarm-follow gcs``: the field ground station, a textual terminal UI (works over SSH, needs no internet).

Screen
------
* **Vehicle table**, one row per connection: sysid, role (master / follower and slot, from the swarm's
  broadcast), mode, armed, GPS fix/satellites, battery %, altitude above home, ground speed, slot error,
  link age (amber after ``amber_after_s`` without a HEARTBEAT, red and ``STALE`` after ``stale_after_s``),
  the latest command result and the latest STATUSTEXT.
* **Plan view**: every copter (``M`` the master, the last digit of the sysid for the others), its slot
  (``+``) and trail (``·``), north up, centred on the master, scale shown (:func:`~swarm_follow.gcs.model.render_plan`).
* **Swarm health**: each broadcasting node's packet rate and loss as heard at the ground station, computed
  from the packets' sequence numbers, IN_SLOT / HOLDING flags, and the formation's RMS slot error over the
  last 10 s.
* **Event log**: commands, per-vehicle results, STATUSTEXTs, links; also appended to ``gcs_events.log`` in
  the run folder.

Keys (each bulk command asks for confirmation, ``y``/``n``; the emergency stop needs the word ``KILL``
typed): ``a`` arm + take off all, ``f`` / ``s`` start / stop following (followers: GUIDED / BRAKE), ``h``
hold all (BRAKE), ``l`` land all, ``r`` RTL all, ``x`` emergency stop all (force disarm: the motors stop
and the copters fall). The same on the selected row only: ``A``, ``F``, ``S``, ``H``, ``L``, ``R``, ``X``.
``q`` quits (asking first while any vehicle is armed). Quitting only closes the links: no vehicle is sent
anything, whatever it was doing it keeps doing (with ``--sim`` the embedded simulator ends with the app).

The data model is the :class:`~swarm_follow.mavlink.vehicle.Vehicle` of each link (its latest messages),
the broadcast packets (:class:`GcsApp` keeps the latest per sysid and a :class:`~swarm_follow.gcs.model.SeqStats`),
and the loop clock; the screen is redrawn every ``refresh_period_s``.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import logging
import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import IO, Any, ClassVar

from rich.text import Text
from textual.app import App, ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Horizontal, Vertical
from textual.screen import ModalScreen
from textual.widgets import DataTable, Footer, Input, RichLog, Static

from swarm_follow import transport, wire
from swarm_follow.gcs import commands
from swarm_follow.gcs.forward import MavlinkForwarder, check_forward_spec
from swarm_follow.gcs.model import (
    FormationSpec,
    PlanMark,
    RmsWindow,
    SeqStats,
    link_level,
    render_plan,
)
from swarm_follow.geo import LocalFrame
from swarm_follow.mavlink.connection import ByteStream
from swarm_follow.mavlink.connstr import open_connection, parse_connection
from swarm_follow.mavlink.vehicle import Vehicle, VehicleError
from swarm_follow.runlog import RunFolder
from swarm_follow.sim.world import SimConfig, SimWorld

__all__ = ["EVENT_LOG_NAME", "GcsApp", "GcsSettings", "run_gcs"]

EVENT_LOG_NAME = "gcs_events.log"
"""The event log's file name in the run folder."""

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
_FIX_NAMES = {0: "none", 1: "none", 2: "2D", 3: "3D", 4: "DGPS", 5: "RTKfl", 6: "RTK"}
_LEVEL_STYLE = {"ok": "green", "amber": "bold yellow", "red": "bold red"}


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

    def __post_init__(self) -> None:
        FormationSpec(self.formation, self.spacing_m, max(self.n_uavs or 2, 2))  # validates the name/spacing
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


# ----------------------------------------------------------------------------------------------- screens
class ConfirmScreen(ModalScreen[bool]):
    """A y/n question."""

    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("y", "answer(True)", "yes"),
        Binding("n", "answer(False)", "no"),
        Binding("escape", "answer(False)", "no", show=False),
    ]
    DEFAULT_CSS = """
    ConfirmScreen { align: center middle; }
    ConfirmScreen > Static { width: 80; border: thick $warning; padding: 1 2; background: $surface; }
    """

    def __init__(self, prompt: str) -> None:
        super().__init__()
        self.prompt = prompt

    def compose(self) -> ComposeResult:
        yield Static(f"{self.prompt}\n\n[b]y[/b] yes   [b]n[/b] no", id="prompt")

    def action_answer(self, answer: bool) -> None:
        self.dismiss(answer)


class TypedConfirmScreen(ModalScreen[bool]):
    """Confirm by typing a word exactly (the emergency stop)."""

    BINDINGS: ClassVar[list[BindingType]] = [Binding("escape", "cancel", "cancel")]
    DEFAULT_CSS = """
    TypedConfirmScreen { align: center middle; }
    TypedConfirmScreen > Vertical { width: 80; height: auto; border: thick $error; padding: 1 2;
                                    background: $surface; }
    """

    def __init__(self, prompt: str, word: str) -> None:
        super().__init__()
        self.prompt = prompt
        self.word = word

    def compose(self) -> ComposeResult:
        with Vertical():
            yield Static(f"{self.prompt}\n\nType [b]{self.word}[/b] and Enter to confirm, Esc to cancel.")
            yield Input(placeholder=self.word, id="typed")

    def on_mount(self) -> None:
        self.query_one(Input).focus()

    def on_input_submitted(self, event: Input.Submitted) -> None:
        self.dismiss(event.value.strip() == self.word)

    def action_cancel(self) -> None:
        self.dismiss(False)


# -------------------------------------------------------------------------------------------------- app
class GcsApp(App[int]):
    """The ground station (see the module docstring)."""

    TITLE = "swarm-follow gcs"
    CSS = """
    #table { height: auto; max-height: 14; }
    #middle { height: 1fr; }
    #plan { width: 3fr; height: 100%; border: round $accent; }
    #health { width: 2fr; height: 100%; border: round $accent; }
    #events { height: 9; border: round $accent; }
    """
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("a", "bulk('arm_takeoff')", "arm+takeoff all"),
        Binding("f", "bulk('follow_start')", "follow"),
        Binding("s", "bulk('follow_stop')", "stop follow"),
        Binding("h", "bulk('hold')", "hold all"),
        Binding("l", "bulk('land')", "land all"),
        Binding("r", "bulk('rtl')", "RTL all"),
        Binding("x", "bulk('emergency_stop')", "EMERGENCY STOP"),
        Binding("A", "one('arm_takeoff')", "arm+takeoff row", show=False),
        Binding("F", "one('follow_start')", "follow row", show=False),
        Binding("S", "one('follow_stop')", "stop follow row", show=False),
        Binding("H", "one('hold')", "hold row", show=False),
        Binding("L", "one('land')", "land row", show=False),
        Binding("R", "one('rtl')", "RTL row", show=False),
        Binding("X", "one('emergency_stop')", "STOP row", show=False),
        Binding("q", "request_quit", "quit"),
    ]

    def __init__(
        self,
        connections: Sequence[str | ByteStream],
        *,
        world: SimWorld | None = None,
        broadcast: str | None = None,
        forward: Sequence[str] = (),
        log_dir: Path | None = None,
        settings: GcsSettings | None = None,
        labels: Sequence[str] | None = None,
    ) -> None:
        super().__init__()
        if not connections:
            raise ValueError("no vehicles: give at least one --connect CONN, or --sim N")
        self.settings = settings or GcsSettings()
        self.connections = list(connections)
        self.world = world
        """The embedded simulator run by the app (``--sim``), else ``None``."""
        self.broadcast = broadcast
        self.forward_specs = list(forward)
        self.states = [
            VehicleState(
                i,
                labels[i] if labels else (c if isinstance(c, str) else f"stream:{i}"),
                trail_ned_m=collections.deque(maxlen=self.settings.trail_points),
            )
            for i, c in enumerate(self.connections)
        ]
        self.senders: dict[int, SenderState] = {}
        self.bad_broadcast_packets = 0
        self.sysid_collisions: set[int] = set()
        """Sysids heard in both roles on the broadcast."""
        self.formation_rms = RmsWindow(10.0)
        self.forwarder: MavlinkForwarder | None = None
        self.frame: LocalFrame | None = None
        self.events: list[str] = []
        """Every event-log line (also in the widget and the file)."""
        self.run_folder = RunFolder(log_dir) if log_dir is not None else None
        self._event_file: IO[str] | None = None
        self._table: DataTable[Any] | None = None
        self._plan: Static | None = None
        self._health: Static | None = None
        self._events_widget: RichLog | None = None
        self._shown_cells: dict[tuple[int, str], str | Text] = {}
        self._shown_texts: dict[str, Text] = {}

    # ------------------------------------------------------------------------------------------ layout
    def compose(self) -> ComposeResult:
        yield DataTable(id="table", cursor_type="row", zebra_stripes=True)
        with Horizontal(id="middle"):
            yield Static(id="plan")
            yield Static(id="health")
        yield RichLog(id="events", wrap=True, markup=False)
        yield Footer()

    def on_mount(self) -> None:
        if self.run_folder is not None:
            self._event_file = self.run_folder.path(EVENT_LOG_NAME).open("a", encoding="utf-8", buffering=1)
        self._table = table = self.query_one("#table", DataTable)
        self._plan = plan = self.query_one("#plan", Static)
        self._health = health = self.query_one("#health", Static)
        self._events_widget = events = self.query_one("#events", RichLog)
        for key, label in COLUMNS:
            table.add_column(label, key=key)
        for state in self.states:
            table.add_row(*(["—"] * len(COLUMNS)), key=str(state.index))
        plan.border_title = "plan (north up)"
        health.border_title = "swarm health"
        events.border_title = "events"
        if self.world is not None:
            self.run_worker(self.world.run(), name="sim", exit_on_error=False)
        if self.forward_specs:
            self.forwarder = MavlinkForwarder([])  # outputs are opened by the task; links attach as they come
            self.run_worker(self._forward_task(self.forwarder), name="forward", exit_on_error=False)
        for state in self.states:
            self.run_worker(self._vehicle_task(state), name=f"vehicle-{state.index}", exit_on_error=False)
        if self.broadcast is not None:
            self.run_worker(self._broadcast_task(self.broadcast), name="broadcast", exit_on_error=False)
        self.set_interval(self.settings.refresh_period_s, self.refresh_view)
        where = self.run_folder.directory if self.run_folder is not None else "nowhere (no run folder)"
        self.log_event(f"ground station up: {len(self.states)} connection(s); event log in {where}")

    def on_unmount(self) -> None:
        if self._event_file is not None:
            self._event_file.close()
            self._event_file = None
        if self.forwarder is not None:
            self.forwarder.close()

    # ------------------------------------------------------------------------------------------ events
    def log_event(self, text: str) -> None:
        """Add a line to the event log (widget and file), stamped with the wall-clock time (UTC)."""
        stamp = datetime.now(UTC)
        line = f"{stamp:%H:%M:%S} {text}"
        self.events.append(line)
        if self._events_widget is not None:
            self._events_widget.write(line)
        if self._event_file is not None:
            self._event_file.write(f"{stamp.isoformat(timespec='milliseconds')} {text}\n")

    # --------------------------------------------------------------------------------------- I/O tasks
    async def _vehicle_task(self, state: VehicleState) -> None:
        conn = self.connections[state.index]
        while True:
            try:
                stream = conn if not isinstance(conn, str) else await open_connection(conn)
                async with Vehicle.connect(stream, heartbeat_timeout_s=None, stream_rate_hz=None) as vehicle:
                    state.vehicle = vehicle
                    await self._watch_vehicle(state, vehicle)
            except (VehicleError, OSError, ConnectionError) as exc:
                self.log_event(f"{state.label}: {exc}")
            if not isinstance(conn, str):
                return  # a given byte stream cannot be reopened
            await asyncio.sleep(self.settings.reconnect_period_s)

    async def _watch_vehicle(self, state: VehicleState, vehicle: Vehicle) -> None:
        link = vehicle.link
        detach: Callable[[], None] | None = (
            self.forwarder.attach(link) if self.forwarder is not None else None
        )

        def on_statustext(msg: Any) -> None:
            self.log_event(f"sysid {vehicle.system_id}: {msg.text}")

        link.on("STATUSTEXT", on_statustext)
        try:
            while not link.closed:
                try:
                    await vehicle.wait_heartbeat(timeout_s=5.0)
                    break
                except VehicleError:
                    continue
            if link.closed:
                return
            self.log_event(f"{state.label}: vehicle sysid {vehicle.system_id} connected")
            with contextlib.suppress(VehicleError):
                await vehicle.request_streams(self.settings.stream_rate_hz)
            while not link.closed:
                await asyncio.sleep(0.2)
        finally:
            if detach is not None:
                detach()
            if link.closed:
                self.log_event(f"sysid {vehicle.system_id}: link closed")

    async def _broadcast_task(self, spec: str) -> None:
        try:
            subscriber = transport.UdpSubscriber(spec)
        except OSError as exc:
            self.log_event(f"broadcast {spec}: cannot listen: {exc}")
            return
        self.log_event(f"listening to the swarm broadcast on {spec}")
        try:
            async for datagram in subscriber:
                try:
                    packet = wire.decode(datagram.data, self.settings.key, require_tag=False)
                except wire.WireError:
                    self.bad_broadcast_packets += 1
                    continue
                self.on_packet(packet, datagram.recv_time_s)
        finally:
            subscriber.close()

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

    async def _forward_task(self, forwarder: MavlinkForwarder) -> None:
        for spec in self.forward_specs:
            try:
                forwarder.outputs.append(await open_connection(spec))
            except (OSError, ConnectionError) as exc:
                self.log_event(f"forward {spec}: {exc}")
        self.log_event(f"forwarding MAVLink to {', '.join(self.forward_specs)}")
        await forwarder.run()

    # ------------------------------------------------------------------------------------------- model
    def _now_s(self) -> float:
        return asyncio.get_running_loop().time()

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

    def _ned(self, vehicle: Vehicle) -> tuple[float, float] | None:
        pos = vehicle.position
        if pos is None:
            return None
        if self.frame is None:
            self.frame = LocalFrame(pos.lat_deg, pos.lon_deg, 0.0)
        north_m, east_m, _ = self.frame.to_ned(pos.lat_deg, pos.lon_deg, 0.0)
        return north_m, east_m

    def formation_spec(self) -> FormationSpec | None:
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
        ned = self._ned(master.vehicle)
        if pos is None or ned is None or not math.isfinite(pos.heading_rad):
            return None
        try:
            return spec.slot_ned_m(slot, ned[0], ned[1], pos.heading_rad)
        except ValueError:
            return None

    def _update_model(self, now_s: float) -> None:
        for state in self.states:
            vehicle = state.vehicle
            state.slot_error_m = None
            if vehicle is None:
                continue
            ned = self._ned(vehicle)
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

    # -------------------------------------------------------------------------------------------- view
    def refresh_view(self) -> None:
        """Recompute the model and redraw table, plan and health (called every ``refresh_period_s``)."""
        now_s = self._now_s()
        self._update_model(now_s)
        self._refresh_table()
        self._refresh_plan()
        self._refresh_health(now_s)

    def row_cells(self, state: VehicleState) -> dict[str, str | Text]:
        """The table cells of one connection (plain strings or styled rich text)."""
        v = state.vehicle
        cells: dict[str, str | Text] = {key: "—" for key, _ in COLUMNS}
        if state.result:
            style = "green" if state.result_ok else "bold red"
            cells["result"] = Text(state.result[:90], style=style)
        if v is None or v.system_id is None:
            cells["link"] = Text("connecting", style="yellow")
            return cells
        age_s = v.heartbeat_age_s
        level = link_level(age_s, self.settings.amber_after_s, self.settings.stale_after_s)
        cells["sysid"] = str(v.system_id)
        role, slot = self.role_of(v.system_id)
        cells["role"] = f"{role} {slot}" if slot is not None else role
        sender = self.senders.get(v.system_id)
        if sender is not None and sender.packet.flags & wire.Flags.HOLDING:
            cells["role"] = Text(f"{cells['role']} HOLD", style="bold yellow")
        if v.system_id in self.sysid_collisions:
            cells["role"] = Text(f"{cells['role']} SYSID COLLISION", style="bold red")
        cells["mode"] = v.mode_name or "—"
        cells["armed"] = Text("ARMED", style="bold red") if v.armed else Text("disarmed", style="green")
        sats = v.satellites
        cells["gps"] = (
            f"{_FIX_NAMES.get(v.gps_fix_type, str(v.gps_fix_type))}/{sats if sats is not None else '?'}"
        )
        battery = v.battery_pct
        cells["battery"] = f"{battery:.0f}" if battery is not None else "—"
        pos = v.position
        if pos is not None:
            cells["alt"] = f"{pos.alt_rel_m:.1f}"
            cells["speed"] = f"{math.hypot(pos.vel_n_m_s, pos.vel_e_m_s):.1f}"
        if state.slot_error_m is not None:
            cells["slot_err"] = f"{state.slot_error_m:.1f}"
        age_text = f"{age_s:.1f}s" if math.isfinite(age_s) else "never"
        cells["link"] = Text(f"STALE {age_text}" if level == "red" else age_text, style=_LEVEL_STYLE[level])
        text = v.last_statustext
        if text:
            cells["status"] = text[:50]
        return cells

    def _refresh_table(self) -> None:
        table = self._table
        if table is None:
            return
        for state in self.states:
            for key, value in self.row_cells(state).items():
                shown = self._shown_cells.get((state.index, key))
                if shown is None or shown != value:  # only changed cells: redraws cost CPU over SSH
                    self._shown_cells[(state.index, key)] = value
                    table.update_cell(str(state.index), key, value, update_width=True)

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
            ned = self._ned(v)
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

    def _refresh_plan(self) -> None:
        plan = self._plan
        if plan is None:
            return
        width = max(plan.content_size.width, 10)
        height = max(plan.content_size.height - 1, 5)
        marks, centre = self.plan_marks()
        raster = render_plan(marks, width, height, centre_north_m=centre[0], centre_east_m=centre[1])
        bar_cols = 10
        text = Text(f"N↑  |{'-' * (bar_cols - 2)}| = {bar_cols * raster.m_per_col:g} m   ", style="bold")
        text.append("M master  digits followers  + slot  · trail", style="dim")
        for row in raster.cells:
            text.append("\n")
            run_chars: list[str] = []
            run_style = ""
            for char, style in row:  # one append per run of equally styled cells, not per cell
                if style != run_style and run_chars:
                    text.append("".join(run_chars), style=run_style or None)
                    run_chars = []
                run_style = style
                run_chars.append(char)
            if run_chars:
                text.append("".join(run_chars), style=run_style or None)
        if self._shown_texts.get("plan") != text:
            self._shown_texts["plan"] = text
            plan.update(text)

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

    def _refresh_health(self, now_s: float) -> None:
        text = Text("\n".join(self.health_lines(now_s)))
        if self._health is not None and self._shown_texts.get("health") != text:
            self._shown_texts["health"] = text
            self._health.update(text)

    # ---------------------------------------------------------------------------------------- commands
    def _connected(self) -> list[VehicleState]:
        return [s for s in self.states if s.vehicle is not None and s.vehicle.system_id is not None]

    def targets_for(self, name: str, states: Sequence[VehicleState]) -> list[VehicleState]:
        """The connections a command applies to (followers only for start/stop following)."""
        spec = commands.COMMANDS[name]
        if not spec.followers_only:
            return list(states)
        return [
            s for s in states if s.vehicle is not None and self.role_of(s.vehicle.system_id)[0] == "follower"
        ]

    def action_bulk(self, name: str) -> None:
        """Ask to confirm command ``name`` on every vehicle, then run it."""
        self._ask_and_run(name, self.targets_for(name, self._connected()), "all")

    def action_one(self, name: str) -> None:
        """Ask to confirm command ``name`` on the selected row's vehicle, then run it."""
        table = self._table
        if table is None or not self.states:
            return
        row = min(max(table.cursor_row, 0), len(self.states) - 1)
        state = self.states[row]
        if state.vehicle is None or state.vehicle.system_id is None:
            self.log_event(f"{commands.COMMANDS[name].label}: {state.label} is not connected")
            return
        self._ask_and_run(name, self.targets_for(name, [state]), f"sysid {state.vehicle.system_id}")

    def _ask_and_run(self, name: str, targets: list[VehicleState], scope: str) -> None:
        spec = commands.COMMANDS[name]
        if not targets:
            why = " (no follower known: the broadcast names them)" if spec.followers_only else ""
            self.log_event(f"{spec.label}: no vehicle to command{why}")
            return
        ids = ", ".join(str(s.vehicle.system_id) for s in targets if s.vehicle is not None)
        prompt = f"{spec.label} — {scope}: sysid {ids}?"

        def confirmed(answer: bool | None) -> None:
            if answer:
                self.run_worker(self.execute(name, targets), exit_on_error=False)
            else:
                self.log_event(f"{spec.label}: cancelled")

        if spec.typed_confirmation is not None:
            self.push_screen(TypedConfirmScreen(f"[b red]{prompt}[/]", spec.typed_confirmation), confirmed)
        else:
            self.push_screen(ConfirmScreen(prompt), confirmed)

    async def execute(self, name: str, targets: Sequence[VehicleState]) -> list[commands.Outcome]:
        """Run command ``name`` (no confirmation) on ``targets``; logs and shows each vehicle's result."""
        spec = commands.COMMANDS[name]
        vehicles = [s.vehicle for s in targets if s.vehicle is not None]
        ids = [v.system_id for v in vehicles]
        self.log_event(f"{spec.label}: sending to sysid {', '.join(str(i) for i in ids)}")
        for s in targets:
            s.result, s.result_ok = f"{name}: …", None
        action = commands.action_for(name, takeoff_alt_m=self.settings.takeoff_alt_m)
        outcomes = await commands.run_on_all(action, vehicles, timeout_s=self.settings.command_timeout_s)
        for state, sysid, outcome in zip(targets, ids, outcomes, strict=True):
            state.result, state.result_ok = f"{name}: {outcome.text}", outcome.ok
            self.log_event(f"{spec.label} sysid {sysid}: {outcome.text}")
        return outcomes

    # -------------------------------------------------------------------------------------------- quit
    def any_armed(self) -> bool:
        return any(s.vehicle is not None and s.vehicle.armed for s in self.states)

    def action_request_quit(self) -> None:
        """Quit; while a vehicle is armed ask first. Vehicles are sent nothing either way."""
        if not self.any_armed():
            self.exit(0)
            return

        def confirmed(answer: bool | None) -> None:
            if answer:
                self.log_event("quit with vehicles armed: they keep doing what they do")
                self.exit(0)

        armed = [str(s.vehicle.system_id) for s in self.states if s.vehicle is not None and s.vehicle.armed]
        self.push_screen(
            ConfirmScreen(
                f"Vehicles {', '.join(armed)} are ARMED. Quit the ground station? "
                "(They are sent nothing and keep doing what they do.)"
            ),
            confirmed,
        )


# ------------------------------------------------------------------------------------------ entry point
def build_app(
    connect: Sequence[str],
    sim: int | None,
    forward: Sequence[str],
    broadcast: str | None,
    log_dir: Path | None,
    *,
    settings: GcsSettings | None = None,
    sim_config: SimConfig | None = None,
) -> GcsApp:
    """Validate the inputs (``ValueError`` with one clear line) and build the app (not run)."""
    connect = list(connect)
    if sim is not None and connect:
        raise ValueError("give either --connect CONN (repeatable) or --sim N, not both")
    if sim is None and not connect:
        raise ValueError("no vehicles: give at least one --connect CONN, or --sim N")
    for conn in connect:
        parse_connection(conn)  # ConnectionStringError (a ValueError) names the string and the problem
    for spec in forward:
        check_forward_spec(spec)
    if broadcast is not None:
        transport.parse_endpoint(broadcast)
    world: SimWorld | None = None
    connections: list[str | ByteStream]
    labels: list[str] | None = None
    if sim is not None:
        if isinstance(sim, bool) or not isinstance(sim, int) or not 1 <= sim <= 250:
            raise ValueError(f"--sim takes a number of vehicles 1..250, got {sim!r}")
        config = sim_config or SimConfig(n_vehicles=sim, ready_delay_s=2.0)
        config.n_vehicles = sim
        world = SimWorld(config)  # SimConfigError is a ValueError
        connections = [world.connect(i) for i in range(sim)]
        labels = [f"sim:{i}" for i in range(sim)]
    else:
        connections = list(connect)
    folder = log_dir if log_dir is not None else RunFolder("runs", "gcs").directory
    return GcsApp(
        connections,
        world=world,
        broadcast=broadcast,
        forward=forward,
        log_dir=folder,
        settings=settings,
        labels=labels,
    )


def run_gcs(
    connect: list[str],
    sim: int | None,
    forward: list[str],
    broadcast: str | None,
    log_dir: Path | None,
    *,
    formation: str = "linear",
    spacing_m: float = 50.0,
    n_uavs: int | None = None,
    master_sysid: int | None = None,
    takeoff_alt_m: float = 10.0,
    stale_after_s: float = 5.0,
    key: bytes | None = None,
) -> int:
    """``swarm-follow gcs``: run the ground station until the operator quits; returns the exit code.

    ``connect``: connection strings, one per vehicle; or ``sim``: N vehicles of an embedded simulator in
    this process (in memory). ``forward``: ``udpout:``/``udpin:`` outputs relaying every vehicle's MAVLink
    both ways. ``broadcast``: the swarm's state-packet ``ADDR:PORT`` to show roles, slots, packet rates.
    ``log_dir``: the run folder for ``gcs_events.log`` (``None``: a new ``runs/<UTC>_gcs/``). Bad input
    raises ``ValueError`` with one clear line.
    """
    settings = GcsSettings(
        formation=formation,
        spacing_m=spacing_m,
        n_uavs=n_uavs,
        master_sysid=master_sysid,
        takeoff_alt_m=takeoff_alt_m,
        stale_after_s=stale_after_s,
        amber_after_s=min(2.0, stale_after_s / 2.0),
        key=key,
    )
    app = build_app(connect, sim, forward, broadcast, log_dir, settings=settings)
    with log_records_to(app):
        result = app.run()
    return int(result or 0)


class _EventLogHandler(logging.Handler):
    """Sends the project's log records to the app's event log (a stderr handler would garble the screen)."""

    def __init__(self, app: GcsApp) -> None:
        super().__init__(logging.INFO)
        self.app = app

    def emit(self, record: logging.LogRecord) -> None:
        with contextlib.suppress(Exception):
            self.app.log_event(f"{record.levelname.lower()}: {record.getMessage()}")


@contextlib.contextmanager
def log_records_to(app: GcsApp) -> Iterator[None]:
    """While the app runs, ``swarm_follow`` log records go to its event log only (not up to stderr)."""
    logger = logging.getLogger("swarm_follow")
    handler = _EventLogHandler(app)
    propagate = logger.propagate
    logger.addHandler(handler)
    logger.propagate = False
    try:
        yield
    finally:
        logger.removeHandler(handler)
        logger.propagate = propagate
