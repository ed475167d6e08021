"""A world of simulated copters: ground layout, the physics clock, and their MAVLink endpoints.

:class:`SimWorld` owns N :class:`~swarm_follow.sim.copter.SimCopter` and steps them on the running event
loop's clock (``loop.time()``), so it runs unchanged in real time and on :mod:`swarm_follow.vtime`'s virtual
loop. With ``speedup = K`` simulated time advances K× loop time.

Clock. Ticks are scheduled on an absolute grid (``t0 + k·period``, no drift). A late tick does not replay the
missed ticks back to back: it advances the simulation by the elapsed simulated time in whole physics steps of
``1/physics_rate_hz`` (the remainder waits for the next tick), and never by more than ``max_catchup_s``; time
beyond that is dropped (counted in ``dropped_s``), the way SITL slows down when the host is busy. Endpoints are ticked after every sub-step, so telemetry timestamps and
rates follow simulated time.

Ports. :meth:`SimWorld.serve_tcp` opens one TCP server per vehicle at ``base_port + 10·i`` (SITL's SERIAL0 of
instance i); every accepted client gets its own endpoint. :meth:`SimWorld.connect` gives an in-memory client
end instead (virtual-time runs, tests). :meth:`SimWorld.add_stream` attaches any ByteStream (``udpout``).

Truth. :meth:`SimWorld.record_truth` adds a :class:`TruthRecorder`: every vehicle's true state every
``period_s`` of simulated time (10 Hz by default), stamped with a host clock (the one the nodes log:
the loop's time × the speed-up), independent of any node: ``swarm-follow sim --truth-log`` writes it as ``truth.csv``
(:data:`swarm_follow.runlog.TRUTH_COLUMNS`), virtual-time runs keep it in memory; the run summary's
separation continues a follower's track from it when that follower's node (and its log) stopped.

Layout. Vehicle i's ground position (its EKF origin) is offset from the world home by the layout, in the
home heading's body frame (x right, y forward): ``line`` puts vehicle i at ``right = i·spacing``; ``grid``
fills rows of ⌈√N⌉ vehicles, rows stepping backwards. Every vehicle starts facing the home heading.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field

from swarm_follow.core.geo import LocalFrame
from swarm_follow.mavlink.connection import ByteStream, StreamPairStream, memory_pipe
from swarm_follow.sim.copter import CopterError, SimCopter, Truth
from swarm_follow.sim.endpoint import MavlinkEndpoint

LAYOUTS = ("line", "grid")


class SimConfigError(ValueError):
    """Invalid simulator configuration."""


@dataclass
class SimConfig:
    """Everything that defines a simulated world."""

    n_vehicles: int = 1
    home: tuple[float, float, float, float] = (39.4825, -0.3465, 10.0, 0.0)
    """Vehicle 0's home: latitude °, longitude °, altitude m AMSL, heading ° (as ``parse_home`` gives it)."""
    layout: str = "line"
    spacing_m: float = 5.0
    speedup: float = 1.0
    seed: int = 0
    ready_delay_s: float = 0.0
    wind_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    wind_gust_m_s: float = 0.0
    gps_noise_m: float = 0.0
    physics_rate_hz: float = 50.0
    max_catchup_s: float = 0.5
    sysid_base: int = 1
    params: dict[str, float] = field(default_factory=dict)

    def validate(self) -> None:
        """Raise :class:`SimConfigError` with a clear message for any bad value."""
        if not isinstance(self.n_vehicles, int) or not 1 <= self.n_vehicles <= 250:
            raise SimConfigError(f"n_vehicles must be an integer 1..250, got {self.n_vehicles!r}")
        if not self.sysid_base >= 1 or self.sysid_base + self.n_vehicles - 1 > 255:
            raise SimConfigError("system ids must stay within 1..255")
        lat, lon, alt, hdg = self.home
        for name, value in (("home latitude", lat), ("home longitude", lon), ("home altitude", alt),
                            ("home heading", hdg), ("spacing_m", self.spacing_m)):  # fmt: skip
            if not math.isfinite(value):
                raise SimConfigError(f"{name} must be finite")
        if abs(lat) > 90 or abs(lon) > 180:
            raise SimConfigError(f"home {lat},{lon} is not a valid lat,lon")
        if self.layout not in LAYOUTS:
            raise SimConfigError(f"layout must be one of {', '.join(LAYOUTS)}, got {self.layout!r}")
        if not (math.isfinite(self.speedup) and 0.01 <= self.speedup <= 1000):
            raise SimConfigError(f"speedup must be within 0.01..1000, got {self.speedup}")
        if not (math.isfinite(self.physics_rate_hz) and 10 <= self.physics_rate_hz <= 1000):
            raise SimConfigError(f"physics_rate_hz must be within 10..1000, got {self.physics_rate_hz}")
        if not (math.isfinite(self.ready_delay_s) and self.ready_delay_s >= 0):
            raise SimConfigError(f"ready_delay_s must be >= 0, got {self.ready_delay_s}")
        if not all(math.isfinite(w) for w in self.wind_ned_m_s) or not math.isfinite(self.wind_gust_m_s):
            raise SimConfigError("wind must be finite")
        if not (math.isfinite(self.gps_noise_m) and self.gps_noise_m >= 0):
            raise SimConfigError(f"gps_noise_m must be >= 0, got {self.gps_noise_m}")

    def ground_offsets_m(self) -> list[tuple[float, float]]:
        """(north_m, east_m) of every vehicle's start point from the world home."""
        psi = math.radians(self.home[3])
        cols = math.ceil(math.sqrt(self.n_vehicles))
        out = []
        for i in range(self.n_vehicles):
            if self.layout == "line":
                right, forward = i * self.spacing_m, 0.0
            else:
                right, forward = (i % cols) * self.spacing_m, -(i // cols) * self.spacing_m
            out.append(
                (
                    -right * math.sin(psi) + forward * math.cos(psi),
                    right * math.cos(psi) + forward * math.sin(psi),
                )
            )
        return out


TRUTH_PERIOD_S = 0.1
"""Simulated seconds between two truth samples of every vehicle (10 Hz, the nodes' control rate)."""


class TruthRecorder:
    """Samples every vehicle's true state each ``period_s`` of simulated time into ``write_row(**row)``
    (the :data:`swarm_follow.runlog.TRUTH_COLUMNS`), ``t_s`` from ``clock`` (the host loop's time)."""

    def __init__(
        self,
        world: SimWorld,
        write_row: Callable[..., None],
        clock: Callable[[], float],
        period_s: float = TRUTH_PERIOD_S,
    ) -> None:
        if not (math.isfinite(period_s) and period_s > 0):
            raise SimConfigError(f"truth period must be > 0 s, got {period_s}")
        self.world = world
        self.write_row = write_row
        self.clock = clock
        self.period_s = period_s
        self.next_sim_s = world.time_s
        self.samples = 0

    def on_step(self) -> None:
        """Called by the world after each physics step: one row per vehicle when a sample is due."""
        world = self.world
        if world.time_s < self.next_sim_s - 1e-9:
            return
        self.next_sim_s = (math.floor(world.time_s / self.period_s + 1e-6) + 1) * self.period_s
        t_s = self.clock()
        for i, copter in enumerate(world.vehicles):
            t = copter.truth()
            north_m, east_m, down_m = world.world_ned(i)
            self.write_row(
                t_s=t_s, sim_time_s=world.time_s, sysid=copter.sysid, lat_deg=t.lat_deg, lon_deg=t.lon_deg,
                alt_rel_m=-t.down_m, north_m=north_m, east_m=east_m, down_m=down_m, vel_n_m_s=t.vel_n_m_s,
                vel_e_m_s=t.vel_e_m_s, vel_d_m_s=t.vel_d_m_s, armed=int(t.armed), landed=int(t.landed),
            )  # fmt: skip
        self.samples += 1


class SimWorld:
    """N simulated copters, their physics clock and MAVLink endpoints (see module docstring)."""

    def __init__(self, config: SimConfig) -> None:
        config.validate()
        self.config = config
        home_lat_deg, home_lon_deg, home_alt_m, home_heading_deg = config.home
        self.frame = LocalFrame(home_lat_deg, home_lon_deg, home_alt_m)
        self.vehicles: list[SimCopter] = []
        self.ground_ned_m: list[tuple[float, float]] = config.ground_offsets_m()
        for i, (north, east) in enumerate(self.ground_ned_m):
            lat, lon, _ = self.frame.to_geodetic(north, east, 0.0)
            try:
                copter = SimCopter(
                    lat,
                    lon,
                    home_alt_m,
                    heading_deg=home_heading_deg,
                    sysid=config.sysid_base + i,
                    ready_delay_s=config.ready_delay_s,
                    wind_ned_m_s=config.wind_ned_m_s,
                    wind_gust_m_s=config.wind_gust_m_s,
                    gps_noise_m=config.gps_noise_m,
                    seed=config.seed * 1000 + i,
                    param_overrides=dict(config.params),
                )
            except CopterError as exc:
                raise SimConfigError(str(exc)) from exc
            copter.params["SIM_SPEEDUP"] = float(config.speedup)
            self.vehicles.append(copter)
        self.endpoints: list[list[MavlinkEndpoint]] = [[] for _ in self.vehicles]
        self.time_s = 0.0
        self.steps = 0
        self.dropped_s = 0.0
        self.truth_recorders: list[TruthRecorder] = []
        self._tg: asyncio.TaskGroup | None = None
        self._started: set[MavlinkEndpoint] = set()

    # ------------------------------------------------------------------ connections

    def _check_index(self, index: int) -> None:
        if not 0 <= index < len(self.vehicles):
            raise IndexError(f"vehicle index {index} out of range 0..{len(self.vehicles) - 1}")

    def add_stream(self, index: int, stream: ByteStream) -> MavlinkEndpoint:
        """Attach a client byte stream to vehicle ``index``; its endpoint runs while the world runs."""
        self._check_index(index)
        endpoints = self.endpoints[index]

        def _remove(ep: MavlinkEndpoint) -> None:
            if ep in endpoints:
                endpoints.remove(ep)
            self._started.discard(ep)

        endpoint = MavlinkEndpoint(self.vehicles[index], stream, on_close=_remove)
        endpoints.append(endpoint)
        self._spawn(endpoint)
        return endpoint

    def connect(self, index: int) -> ByteStream:
        """A new in-memory MAVLink connection to vehicle ``index``: returns the client end."""
        client, server = memory_pipe()
        self.add_stream(index, server)
        return client

    def _spawn(self, endpoint: MavlinkEndpoint) -> None:
        """Start the endpoint's reader in the running world's TaskGroup (or when :meth:`run` starts)."""
        if self._tg is not None and endpoint not in self._started:
            self._started.add(endpoint)
            self._tg.create_task(endpoint.run())

    def truth(self, index: int) -> Truth:
        """The true state of vehicle ``index``."""
        self._check_index(index)
        return self.vehicles[index].truth()

    def world_ned(self, index: int) -> tuple[float, float, float]:
        """Vehicle ``index``'s true position in NED about the world home (m)."""
        t = self.truth(index)
        g_n, g_e = self.ground_ned_m[index]
        return t.north_m + g_n, t.east_m + g_e, t.down_m

    def record_truth(
        self, write_row: Callable[..., None], clock: Callable[[], float], period_s: float = TRUTH_PERIOD_S
    ) -> TruthRecorder:
        """Record every vehicle's truth from now on (see :class:`TruthRecorder`); the first sample is now."""
        recorder = TruthRecorder(self, write_row, clock, period_s)
        self.truth_recorders.append(recorder)
        recorder.on_step()
        return recorder

    # ------------------------------------------------------------------ clock

    def step(self, dt_s: float) -> None:
        """Advance every vehicle by ``dt_s`` (≤ one physics period) and tick their endpoints."""
        for copter in self.vehicles:
            copter.step(dt_s)
        self.time_s += dt_s
        self.steps += 1
        for recorder in self.truth_recorders:
            recorder.on_step()
        for endpoints in self.endpoints:
            for endpoint in list(endpoints):
                endpoint.tick()

    def advance(self, duration_s: float) -> None:
        """Step the physics synchronously by ``duration_s`` of simulated time (pure tests, no event loop)."""
        dt = 1.0 / self.config.physics_rate_hz
        end = self.time_s + duration_s
        while self.time_s < end - 1e-9:
            self.step(min(dt, end - self.time_s))

    async def run(self) -> None:
        """Step the physics on the running loop's clock until cancelled; closes all endpoints on exit."""
        loop = asyncio.get_running_loop()
        cfg = self.config
        dt_max = 1.0 / cfg.physics_rate_hz
        period_s = max(dt_max / cfg.speedup, 0.005)
        t0 = loop.time()
        sim_at_t0 = self.time_s
        k = 0
        async with asyncio.TaskGroup() as tg:
            self._tg = tg
            for endpoints in self.endpoints:  # endpoints attached before the world ran
                for ep in endpoints:
                    self._spawn(ep)
            try:
                while True:
                    k += 1
                    next_t = t0 + k * period_s
                    delay = next_t - loop.time()
                    if delay > 0:
                        await asyncio.sleep(delay)
                    else:
                        # late: skip missed grid points (no back-to-back replays), yield to others
                        k = math.floor((loop.time() - t0) / period_s)
                        await asyncio.sleep(0)
                    target_sim = sim_at_t0 + (loop.time() - t0) * cfg.speedup
                    behind = target_sim - self.time_s
                    if behind > cfg.max_catchup_s:
                        # the host fell far behind: drop the excess instead of replaying it
                        excess = behind - cfg.max_catchup_s
                        self.dropped_s += excess
                        sim_at_t0 -= excess
                        behind = cfg.max_catchup_s
                    # whole physics periods only (the remainder waits for the next tick): a constant dt
                    n_steps = math.floor(behind / dt_max + 1e-6)
                    for _ in range(n_steps):
                        self.step(dt_max)
            finally:
                self._tg = None
                self.close_endpoints()

    def close_endpoints(self) -> None:
        """Close every endpoint (their clients see the connection close)."""
        for endpoints in self.endpoints:
            for ep in list(endpoints):
                ep.close()
        self._started.clear()

    # ------------------------------------------------------------------ TCP

    async def serve_tcp(
        self, host: str = "127.0.0.1", base_port: int = 5760, ready: asyncio.Event | None = None
    ) -> None:
        """Serve vehicle i on TCP ``base_port + 10·i`` (any number of clients each) until cancelled."""
        servers: list[asyncio.Server] = []

        def handler_for(
            index: int,
        ) -> Callable[[asyncio.StreamReader, asyncio.StreamWriter], Awaitable[None]]:
            async def handle(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
                stream = StreamPairStream(reader, writer)
                self._check_index(index)
                endpoints = self.endpoints[index]

                def _remove(ep: MavlinkEndpoint) -> None:
                    if ep in endpoints:
                        endpoints.remove(ep)

                endpoint = MavlinkEndpoint(self.vehicles[index], stream, on_close=_remove)
                endpoints.append(endpoint)
                with contextlib.suppress(asyncio.CancelledError):
                    await endpoint.run()

            return handle

        try:
            for i in range(len(self.vehicles)):
                servers.append(await asyncio.start_server(handler_for(i), host, base_port + 10 * i))
            if ready is not None:
                ready.set()
            await asyncio.Event().wait()
        finally:
            for server in servers:
                server.close()
            for endpoints in self.endpoints:
                for ep in list(endpoints):
                    if isinstance(ep.stream, StreamPairStream):
                        ep.close()
            for server in servers:
                with contextlib.suppress(Exception):
                    await asyncio.wait_for(server.wait_closed(), 1.0)

    def tcp_addresses(self, host: str = "127.0.0.1", base_port: int = 5760) -> list[str]:
        return [f"tcp:{host}:{base_port + 10 * i}" for i in range(len(self.vehicles))]


__all__ = ["LAYOUTS", "TRUTH_PERIOD_S", "SimConfig", "SimConfigError", "SimWorld", "TruthRecorder"]
