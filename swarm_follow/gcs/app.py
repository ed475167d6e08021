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

The state (vehicles, broadcast senders, events, and what each panel shows) is
:class:`~swarm_follow.gcs.state.GcsState`, which needs no textual; this module is the view and the I/O tasks
that feed it: the screen is redrawn from it every ``refresh_period_s``.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import Callable, Iterator, Sequence
from datetime import datetime
from pathlib import Path
from typing import IO, Any, ClassVar

from rich.text import Text
from textual.app import App, ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Horizontal, Vertical
from textual.screen import ModalScreen
from textual.widgets import DataTable, Footer, Input, RichLog, Static

from swarm_follow import transport
from swarm_follow.core import wire
from swarm_follow.gcs import commands
from swarm_follow.gcs.forward import MavlinkForwarder, check_forward_spec
from swarm_follow.gcs.model import render_plan
from swarm_follow.gcs.state import COLUMNS, Cell, GcsSettings, GcsState, VehicleState
from swarm_follow.mavlink.connection import ByteStream
from swarm_follow.mavlink.connstr import open_connection, parse_connection
from swarm_follow.mavlink.vehicle import Vehicle, VehicleError
from swarm_follow.runlog import RunFolder
from swarm_follow.sim.world import SimConfig, SimWorld

__all__ = ["COLUMNS", "EVENT_LOG_NAME", "GcsApp", "GcsSettings", "run_gcs"]

EVENT_LOG_NAME = "gcs_events.log"
"""The event log's file name in the run folder."""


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
        self.connections = list(connections)
        self.station = GcsState(
            [
                labels[i] if labels else (c if isinstance(c, str) else f"stream:{i}")
                for i, c in enumerate(self.connections)
            ],
            settings,
            broadcast=broadcast,
            forward=forward,
        )
        """What the screen shows (vehicles, senders, events); the view only draws it."""
        self.settings = self.station.settings
        self.states = self.station.states
        self.world = world
        """The embedded simulator run by the app (``--sim``), else ``None``."""
        self.forwarder: MavlinkForwarder | None = None
        self.run_folder = RunFolder(log_dir) if log_dir is not None else None
        self._event_file: IO[str] | None = None
        self._table: DataTable[Any] | None = None
        self._plan: Static | None = None
        self._health: Static | None = None
        self._events_widget: RichLog | None = None
        self._shown_cells: dict[tuple[int, str], Cell] = {}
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
        self.station.event_sinks.append(self._show_event)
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
        if self.station.forward_specs:
            self.forwarder = MavlinkForwarder([])  # outputs are opened by the task; links attach as they come
            self.station.forwarder = self.forwarder
            self.run_worker(self._forward_task(self.forwarder), name="forward", exit_on_error=False)
        for state in self.states:
            self.run_worker(self._vehicle_task(state), name=f"vehicle-{state.index}", exit_on_error=False)
        if self.station.broadcast is not None:
            self.run_worker(
                self._broadcast_task(self.station.broadcast), name="broadcast", exit_on_error=False
            )
        self.set_interval(self.settings.refresh_period_s, self.refresh_view)
        where = self.run_folder.directory if self.run_folder is not None else "nowhere (no run folder)"
        self.log_event(f"ground station up: {len(self.states)} connection(s); event log in {where}")

    def on_unmount(self) -> None:
        with contextlib.suppress(ValueError):
            self.station.event_sinks.remove(self._show_event)
        if self._event_file is not None:
            self._event_file.close()
            self._event_file = None
        if self.forwarder is not None:
            self.forwarder.close()

    # ------------------------------------------------------------------------------------------ events
    def log_event(self, text: str) -> None:
        """Add a line to the event log (the state's; shown in the widget, appended to the file)."""
        self.station.log_event(text)

    def _show_event(self, stamp: datetime, line: str, text: str) -> None:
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
                    self.station.bad_broadcast_packets += 1
                    continue
                self.station.on_packet(packet, datagram.recv_time_s)
        finally:
            subscriber.close()

    async def _forward_task(self, forwarder: MavlinkForwarder) -> None:
        for spec in self.station.forward_specs:
            try:
                forwarder.outputs.append(await open_connection(spec))
            except (OSError, ConnectionError) as exc:
                self.log_event(f"forward {spec}: {exc}")
        self.log_event(f"forwarding MAVLink to {', '.join(self.station.forward_specs)}")
        await forwarder.run()

    # ------------------------------------------------------------------------------------------- model
    def _now_s(self) -> float:
        return asyncio.get_running_loop().time()

    # -------------------------------------------------------------------------------------------- view
    def refresh_view(self) -> None:
        """Recompute the model and redraw table, plan and health (called every ``refresh_period_s``)."""
        now_s = self._now_s()
        self.station.update(now_s)
        self._refresh_table()
        self._refresh_plan()
        self._refresh_health(now_s)

    def _refresh_table(self) -> None:
        table = self._table
        if table is None:
            return
        for state in self.states:
            for key, cell in self.station.row_cells(state).items():
                shown = self._shown_cells.get((state.index, key))
                if shown is None or shown != cell:  # only changed cells: redraws cost CPU over SSH
                    self._shown_cells[(state.index, key)] = cell
                    table.update_cell(str(state.index), key, _render(cell), update_width=True)

    def _refresh_plan(self) -> None:
        plan = self._plan
        if plan is None:
            return
        width = max(plan.content_size.width, 10)
        height = max(plan.content_size.height - 1, 5)
        marks, centre = self.station.plan_marks()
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

    def _refresh_health(self, now_s: float) -> None:
        text = Text("\n".join(self.station.health_lines(now_s)))
        if self._health is not None and self._shown_texts.get("health") != text:
            self._shown_texts["health"] = text
            self._health.update(text)

    # ---------------------------------------------------------------------------------------- commands
    def action_bulk(self, name: str) -> None:
        """Ask to confirm command ``name`` on every vehicle, then run it."""
        self._ask_and_run(name, self.station.targets_for(name, self.station.connected()), "all")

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
        self._ask_and_run(name, self.station.targets_for(name, [state]), f"sysid {state.vehicle.system_id}")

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
    def action_request_quit(self) -> None:
        """Quit; while a vehicle is armed ask first. Vehicles are sent nothing either way."""
        if not self.station.any_armed():
            self.exit(0)
            return

        def confirmed(answer: bool | None) -> None:
            if answer:
                self.log_event("quit with vehicles armed: they keep doing what they do")
                self.exit(0)

        armed = self.station.armed_sysids()
        self.push_screen(
            ConfirmScreen(
                f"Vehicles {', '.join(armed)} are ARMED. Quit the ground station? "
                "(They are sent nothing and keep doing what they do.)"
            ),
            confirmed,
        )


def _render(cell: Cell) -> str | Text:
    text, style = cell
    return text if style is None else Text(text, style=style)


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
    settings: GcsSettings | None = None,
) -> int:
    """``swarm-follow gcs``: run the ground station until the operator quits; returns the exit code.

    ``connect``: connection strings, one per vehicle; or ``sim``: N vehicles of an embedded simulator in
    this process (in memory). ``forward``: ``udpout:``/``udpin:`` outputs relaying every vehicle's MAVLink
    both ways. ``broadcast``: the swarm's state-packet ``ADDR:PORT`` to show roles, slots, packet rates.
    ``log_dir``: the run folder for ``gcs_events.log`` (``None``: a new ``runs/<UTC>_gcs/``). ``settings``:
    the formation, the broadcast key and the followers' frame options (``None``: the defaults). Bad input
    raises ``ValueError`` with one clear line.
    """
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
