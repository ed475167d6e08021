"""Find an installed ArduCopter SITL binary and supervise N instances of it (see the package docstring)."""

from __future__ import annotations

import asyncio
import atexit
import contextlib
import math
import os
import shutil
import signal
import subprocess
import time
import weakref
from collections.abc import AsyncIterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any

from swarm_follow.core.geo import LocalFrame

ENV_BINARY = "SWARM_FOLLOW_SITL"
"""Environment variable naming the ``arducopter`` binary to use."""
ENV_ARDUPILOT_HOME = "ARDUPILOT_HOME"
"""Environment variable naming an ArduPilot source tree (its ``build/sitl/bin/arducopter`` is used)."""
DEFAULT_ARDUPILOT_ROOTS = (Path("/opt/ardupilot"),)
"""Where ArduPilot trees are looked for when ``ARDUPILOT_HOME`` is not set (for ``copter.parm``)."""
BINARY_IN_TREE = Path("build/sitl/bin/arducopter")
COPTER_DEFAULTS_IN_TREE = Path("Tools/autotest/default_params/copter.parm")
COPTER_DEFAULTS_INSTALLED = Path("share/ardupilot/copter.parm")
"""Where an installed SITL's ``copter.parm`` is looked for, under the prefix of its ``bin/arducopter``."""
PROJECT_SITL_DIR = Path(__file__).resolve().parents[2] / "sitl"
"""The project's ``sitl/`` folder (param files, locations, README)."""
INSTALL_HINT = (
    "install ArduPilot SITL as ArduPilot's documentation describes "
    "(https://ardupilot.org/dev/docs/building-setup-linux.html and "
    "https://ardupilot.org/dev/docs/sitl-simulator-software-in-the-loop.html), then pass --sitl-binary PATH, "
    f"set {ENV_BINARY}=PATH, set {ENV_ARDUPILOT_HOME} to the source tree, or put arducopter on PATH"
)
SERIAL0_OFFSET = 0
"""SERIAL0 (tcp, waits for a client) is at the instance's base port; SERIAL1/2 at +2/+3."""
_UDP_RCIN_OFFSET = 4
_IRLOCK_OFFSET = 5
_SIM_IN_OFFSET = 6
_SIM_OUT_OFFSET = 7
_PR_SET_PDEATHSIG = 1


class SitlError(RuntimeError):
    """SITL could not be started, did not listen in time, or died."""


class SitlNotFound(SitlError, FileNotFoundError):
    """No ArduCopter SITL binary was found; the message says where it looked and how to get one."""


class SitlConfigError(ValueError):
    """A bad SITL swarm setting (one clear line)."""


# ------------------------------------------------------------------------------------------ finding
def _is_executable(path: Path) -> bool:
    return path.is_file() and os.access(path, os.X_OK)


def find_sitl_binary(explicit: Path | str | None = None) -> Path:
    """The ``arducopter`` binary: ``explicit``, then ``$SWARM_FOLLOW_SITL``, then
    ``$ARDUPILOT_HOME/build/sitl/bin/arducopter``, then ``arducopter`` on ``PATH``.

    An explicit path (argument or ``SWARM_FOLLOW_SITL``) that is not an executable file raises
    :class:`SitlNotFound` at once rather than silently falling back to another binary.
    """
    if explicit is not None:
        path = Path(explicit).expanduser()
        if not _is_executable(path):
            raise SitlNotFound(f"SITL binary {path} is not an executable file; {INSTALL_HINT}")
        return path.resolve()
    env = os.environ.get(ENV_BINARY)
    if env:
        path = Path(env).expanduser()
        if not _is_executable(path):
            raise SitlNotFound(f"{ENV_BINARY}={env} is not an executable file; {INSTALL_HINT}")
        return path.resolve()
    looked = []
    home = os.environ.get(ENV_ARDUPILOT_HOME)
    if home:
        path = Path(home).expanduser() / BINARY_IN_TREE
        if _is_executable(path):
            return path.resolve()
        looked.append(str(path))
    on_path = shutil.which("arducopter")
    if on_path:
        return Path(on_path).resolve()
    looked.append("arducopter on PATH")
    raise SitlNotFound(f"ArduCopter SITL binary not found (looked at: {', '.join(looked)}); {INSTALL_HINT}")


def find_ardupilot_root(binary: Path | None = None) -> Path | None:
    """An ArduPilot tree: the one ``binary`` was built in, ``$ARDUPILOT_HOME``, or /opt/ardupilot."""
    candidates: list[Path] = []
    if binary is not None:
        resolved = Path(binary).resolve()
        if len(resolved.parents) >= 4 and resolved.parent.parent.name == "sitl":
            candidates.append(resolved.parents[3])
    home = os.environ.get(ENV_ARDUPILOT_HOME)
    if home:
        candidates.append(Path(home).expanduser())
    candidates.extend(DEFAULT_ARDUPILOT_ROOTS)
    for root in candidates:
        if (root / COPTER_DEFAULTS_IN_TREE).is_file():
            return root
    return None


def project_param_files() -> list[Path]:
    """The project's own parameter files, ``sitl/*.parm`` (sorted by name)."""
    if not PROJECT_SITL_DIR.is_dir():
        return []
    return sorted(PROJECT_SITL_DIR.glob("*.parm"))


def find_copter_defaults(binary: Path | None = None) -> list[Path]:
    """``--defaults`` files in order: ArduPilot's ``copter.parm`` (from an ArduPilot tree, or installed beside
    the binary: :func:`installed_copter_defaults`), then the project's ``sitl/*.parm`` (later files override
    earlier ones)."""
    out: list[Path] = []
    root = find_ardupilot_root(binary)
    if root is not None:
        out.append(root / COPTER_DEFAULTS_IN_TREE)
    elif (installed := installed_copter_defaults(binary)) is not None:
        out.append(installed)
    out.extend(project_param_files())
    return out


def installed_copter_defaults(binary: Path | None) -> Path | None:
    """``copter.parm`` installed with a binary outside its tree: ``PREFIX/share/ardupilot/copter.parm`` for
    ``PREFIX/bin/arducopter`` (e.g. /usr/local), the link followed; None when there is none."""
    if binary is None:
        return None
    for path in dict.fromkeys((Path(binary).absolute(), Path(binary).resolve())):
        candidate = path.parent.parent / COPTER_DEFAULTS_INSTALLED
        if path.parent.name == "bin" and candidate.is_file():
            return candidate
    return None


def parse_param_file(path: Path) -> dict[str, float]:
    """A ``.parm`` file (``NAME VALUE`` per line, ``#`` comments) as a dict; :class:`SitlConfigError` if bad."""
    params: dict[str, float] = {}
    for number, raw in enumerate(Path(path).read_text().splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.replace(",", " ").split()
        try:
            if len(parts) != 2:
                raise ValueError
            params[parts[0]] = float(parts[1])
        except ValueError:
            raise SitlConfigError(f"{path}:{number}: expected 'NAME VALUE', got {raw!r}") from None
    return params


def load_locations(path: Path | None = None) -> dict[str, str]:
    """Named homes (``NAME=lat,lon,alt,heading``, ArduPilot's locations.txt format) from ``sitl/locations.txt``."""
    path = PROJECT_SITL_DIR / "locations.txt" if path is None else path
    out: dict[str, str] = {}
    with contextlib.suppress(OSError):
        for raw in path.read_text().splitlines():
            line = raw.split("#", 1)[0].strip()
            if "=" in line:
                name, value = line.split("=", 1)
                out[name.strip().upper()] = value.strip()
    return out


# ------------------------------------------------------------------------------------------ layout
def ground_homes(
    home: tuple[float, float, float, float], n_vehicles: int, spacing_m: float, layout: str = "line"
) -> list[tuple[float, float, float, float]]:
    """Each vehicle's ``--home`` (lat_deg, lon_deg, alt_m, heading_deg), as the embedded simulator lays them out.

    ``line``: vehicle i stands ``right = i·spacing_m`` from ``home`` in the home heading's frame (x right,
    y forward): ``north = -right·sin ψ``, ``east = right·cos ψ``. ``grid``: rows of ⌈√N⌉, rows stepping back.
    """
    if layout not in ("line", "grid"):
        raise SitlConfigError(f"layout must be line or grid, got {layout!r}")
    lat_deg, lon_deg, alt_m, heading_deg = home
    psi_rad = math.radians(heading_deg)
    frame = LocalFrame(lat_deg, lon_deg, alt_m)
    cols = math.ceil(math.sqrt(n_vehicles))
    out = []
    for i in range(n_vehicles):
        if layout == "line":
            right_m, forward_m = i * spacing_m, 0.0
        else:
            right_m, forward_m = (i % cols) * spacing_m, -(i // cols) * spacing_m
        north_m = -right_m * math.sin(psi_rad) + forward_m * math.cos(psi_rad)
        east_m = right_m * math.cos(psi_rad) + forward_m * math.sin(psi_rad)
        lat_i, lon_i, _ = frame.to_geodetic(north_m, east_m, 0.0)
        out.append((float(lat_i), float(lon_i), alt_m, heading_deg))
    return out


# ------------------------------------------------------------------------------------------ processes
def _die_with_supervisor() -> None:  # pragma: no cover - runs in the child between fork and exec
    """PR_SET_PDEATHSIG: the kernel sends SIGTERM to the child when its supervisor dies."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    except (OSError, AttributeError):
        pass


_LIVE: weakref.WeakSet[SitlSwarm] = weakref.WeakSet()


def _stop_all_at_exit() -> None:
    for swarm in list(_LIVE):
        swarm.stop_now(grace_s=2.0)


atexit.register(_stop_all_at_exit)


def _listening_tcp_ports() -> set[int]:
    """Local TCP ports in LISTEN state (Linux /proc/net/tcp{,6})."""
    ports: set[int] = set()
    for name in ("/proc/net/tcp", "/proc/net/tcp6"):
        with contextlib.suppress(OSError):
            for line in Path(name).read_text().splitlines()[1:]:
                fields = line.split()
                if len(fields) > 3 and fields[3] == "0A":
                    ports.add(int(fields[1].rsplit(":", 1)[1], 16))
    return ports


@dataclass
class SitlInstance:
    """One running ``arducopter``."""

    index: int
    """Instance number (``-I``), 0-based; vehicle index in the swarm."""
    sysid: int
    port: int
    """SERIAL0's TCP port (waits for one client before the simulation starts)."""
    home: tuple[float, float, float, float]
    workdir: Path
    argv: list[str]
    process: subprocess.Popen[bytes] | None = None

    @property
    def connection(self) -> str:
        """SERIAL0 as a connection string (``tcp:127.0.0.1:PORT``)."""
        return f"tcp:127.0.0.1:{self.port}"

    @property
    def extra_connections(self) -> list[str]:
        """SERIAL1 and SERIAL2 (base + 2, + 3): further clients, e.g. a ground station."""
        return [f"tcp:127.0.0.1:{self.port + 2}", f"tcp:127.0.0.1:{self.port + 3}"]

    @property
    def pid(self) -> int | None:
        return self.process.pid if self.process is not None else None

    @property
    def log_path(self) -> Path:
        return self.workdir / "arducopter.log"

    def alive(self) -> bool:
        return self.process is not None and self.process.poll() is None


@dataclass
class SitlSwarmConfig:
    """N SITL copters: where they stand, their ports and files."""

    n_vehicles: int
    workdir: Path
    home: tuple[float, float, float, float] = (39.4825, -0.3465, 10.0, 0.0)
    layout: str = "line"
    spacing_m: float = 5.0
    base_port: int = 5760
    speedup: float = 1.0
    binary: Path | None = None
    """None: :func:`find_sitl_binary`."""
    defaults: Sequence[Path] | None = None
    """None: :func:`find_copter_defaults`."""
    model: str = "+"
    sysid_base: int = 1
    wipe: bool = True
    """Start from the defaults (``-w``), not from an eeprom left by an earlier run in the same folder."""
    listen_timeout_s: float = 20.0
    extra_args: Sequence[str] = field(default_factory=tuple)

    def validate(self) -> None:
        if not isinstance(self.n_vehicles, int) or not 1 <= self.n_vehicles <= 100:
            raise SitlConfigError(f"vehicles must be an integer 1..100, got {self.n_vehicles!r}")
        if not 1024 <= self.base_port <= 65535 - 10 * self.n_vehicles:
            raise SitlConfigError(f"base port {self.base_port} leaves no room for {self.n_vehicles} vehicles")
        if not (math.isfinite(self.speedup) and 0.1 <= self.speedup <= 100):
            raise SitlConfigError(f"speedup must be within 0.1..100, got {self.speedup}")
        if not (math.isfinite(self.spacing_m) and self.spacing_m > 0):
            raise SitlConfigError(f"ground spacing must be > 0 m, got {self.spacing_m}")
        if not 1 <= self.sysid_base <= 256 - self.n_vehicles:
            raise SitlConfigError("system ids must stay within 1..255")
        lat, lon, alt, hdg = self.home
        if not all(math.isfinite(v) for v in self.home) or abs(lat) > 90 or abs(lon) > 180:
            raise SitlConfigError(f"home {lat},{lon},{alt},{hdg} is not a valid lat,lon,alt,heading")
        if self.layout not in ("line", "grid"):
            raise SitlConfigError(f"layout must be line or grid, got {self.layout!r}")


class SitlSwarm:
    """Supervise N ArduCopter SITL instances (an async context manager; also usable synchronously).

    Instance i runs ``arducopter -I i --model + --home <its ground slot> --defaults copter.parm,sitl/*.parm
    --sysid <sysid_base + i> --speedup K --base-port <base + 10·i>`` in ``workdir/vehicle<i+1>`` (its own
    eeprom.bin and logs), with stdout/stderr in ``arducopter.log`` there. Every other port SITL opens (UDP RC
    input, IRLock, external-simulator ports) is moved to ``base + 10·i + 4..7`` so swarms on different base
    ports never collide. Each child is a session leader (``start_new_session``) with PR_SET_PDEATHSIG, and
    SITL itself exits when its parent dies; :meth:`stop` (also on exit, error, Ctrl-C and at interpreter
    exit) sends SIGTERM to each process group and SIGKILL after a grace period.
    """

    def __init__(self, config: SitlSwarmConfig) -> None:
        config.validate()
        self.config = config
        self.binary = find_sitl_binary(config.binary)
        defaults = list(config.defaults) if config.defaults is not None else find_copter_defaults(self.binary)
        for path in defaults:
            if not Path(path).is_file():
                raise SitlConfigError(f"defaults file {path} does not exist")
        self.defaults = [Path(p).resolve() for p in defaults]
        self.workdir = Path(config.workdir).resolve()
        homes = ground_homes(config.home, config.n_vehicles, config.spacing_m, config.layout)
        self.instances = [self._instance(i, homes[i]) for i in range(config.n_vehicles)]
        self.started_s: float | None = None

    def _instance(self, i: int, home: tuple[float, float, float, float]) -> SitlInstance:
        cfg = self.config
        base = cfg.base_port + 10 * i
        argv = [
            str(self.binary),
            "--base-port", str(base),  # before -I, so -I does not shift it again
            "--rc-in-port", str(base + _UDP_RCIN_OFFSET),
            "--irlock-port", str(base + _IRLOCK_OFFSET),
            "--sim-port-in", str(base + _SIM_IN_OFFSET),
            "--sim-port-out", str(base + _SIM_OUT_OFFSET),
            "-I", str(i),
            "--model", cfg.model,
            "--home", ",".join(f"{v:.8f}" if k < 2 else f"{v:g}" for k, v in enumerate(home)),
            "--sysid", str(cfg.sysid_base + i),
            "--speedup", f"{cfg.speedup:g}",
        ]  # fmt: skip
        if self.defaults:
            argv += ["--defaults", ",".join(str(p) for p in self.defaults)]
        if cfg.wipe:
            argv.append("-w")
        argv += list(cfg.extra_args)
        return SitlInstance(
            index=i,
            sysid=cfg.sysid_base + i,
            port=base + SERIAL0_OFFSET,
            home=home,
            workdir=self.workdir / f"vehicle{i + 1}",
            argv=argv,
        )

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> None:
        """Spawn every instance (returns at once; :meth:`wait_listening` waits for their ports)."""
        busy = _listening_tcp_ports()
        for inst in self.instances:
            if inst.port in busy:
                raise SitlError(f"TCP port {inst.port} (vehicle {inst.index + 1}) is already in use")
        _LIVE.add(self)
        self.started_s = time.monotonic()
        try:
            for inst in self.instances:
                inst.workdir.mkdir(parents=True, exist_ok=True)
                with inst.log_path.open("wb") as log_file:
                    inst.process = subprocess.Popen(
                        inst.argv,
                        cwd=inst.workdir,
                        stdin=subprocess.DEVNULL,
                        stdout=log_file,
                        stderr=subprocess.STDOUT,
                        start_new_session=True,
                        preexec_fn=_die_with_supervisor,
                    )
        except OSError as exc:
            self.stop_now()
            raise SitlError(f"cannot start {self.binary}: {exc}") from exc

    def _check_alive(self) -> None:
        for inst in self.instances:
            if inst.process is not None and inst.process.poll() is not None:
                tail = ""
                with contextlib.suppress(OSError):
                    tail = " | ".join(inst.log_path.read_text(errors="replace").strip().splitlines()[-3:])
                raise SitlError(
                    f"SITL vehicle {inst.index + 1} exited with code {inst.process.returncode}"
                    f" (log {inst.log_path}): {tail}"
                )

    def _all_listening(self, deadline_s: float, limit_s: float) -> bool:
        self._check_alive()
        listening = _listening_tcp_ports()
        waiting = [inst for inst in self.instances if inst.port not in listening]
        if not waiting:
            return True
        if time.monotonic() >= deadline_s:
            names = ", ".join(f"vehicle {i.index + 1} (port {i.port})" for i in waiting)
            raise SitlError(f"SITL not listening after {limit_s:g} s: {names}")
        return False

    async def wait_listening(self, timeout_s: float | None = None) -> None:
        """Wait until every instance's SERIAL0 listens; :class:`SitlError` if one dies or times out."""
        limit_s = self.config.listen_timeout_s if timeout_s is None else timeout_s
        deadline_s = time.monotonic() + limit_s
        while not self._all_listening(deadline_s, limit_s):
            await asyncio.sleep(0.05)

    def wait_listening_sync(self, timeout_s: float | None = None) -> None:
        """:meth:`wait_listening` for code without an event loop (or inside one: it takes ~0.1 s)."""
        limit_s = self.config.listen_timeout_s if timeout_s is None else timeout_s
        deadline_s = time.monotonic() + limit_s
        while not self._all_listening(deadline_s, limit_s):
            time.sleep(0.05)

    def _terminate_running(self) -> list[SitlInstance]:
        """SIGTERM the process group of every instance still running; those instances."""
        running = [i for i in self.instances if i.process is not None and i.process.poll() is None]
        for inst in running:
            assert inst.process is not None
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(inst.process.pid, signal.SIGTERM)
        return running

    def stop_now(self, grace_s: float = 5.0) -> None:
        """SIGTERM every instance's process group, SIGKILL whatever is left after ``grace_s``. Idempotent."""
        running = self._terminate_running()
        deadline_s = time.monotonic() + grace_s
        for inst in running:
            assert inst.process is not None
            with contextlib.suppress(subprocess.TimeoutExpired):
                inst.process.wait(timeout=max(0.0, deadline_s - time.monotonic()))
        for inst in running:
            assert inst.process is not None
            if inst.process.poll() is None:
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    os.killpg(inst.process.pid, signal.SIGKILL)
                inst.process.wait()
        _LIVE.discard(self)

    async def stop(self, grace_s: float = 5.0) -> None:
        """:meth:`stop_now` without blocking the event loop."""
        running = self._terminate_running()
        deadline_s = time.monotonic() + grace_s
        while any(i.alive() for i in running) and time.monotonic() < deadline_s:
            await asyncio.sleep(0.05)
        self.stop_now(grace_s=0.0)

    async def __aenter__(self) -> SitlSwarm:
        self.start()
        try:
            await self.wait_listening()
        except BaseException:
            self.stop_now()
            raise
        return self

    async def __aexit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        try:
            await self.stop()
        except BaseException:  # cancelled mid-stop (Ctrl-C): finish synchronously, never leave one running
            self.stop_now(grace_s=2.0)
            raise

    def __enter__(self) -> SitlSwarm:
        self.start()
        try:
            self.wait_listening_sync()
        except BaseException:
            self.stop_now()
            raise
        return self

    def __exit__(self, *exc: Any) -> None:
        self.stop_now()

    # ------------------------------------------------------------------ conveniences
    @property
    def connections(self) -> list[str]:
        return [inst.connection for inst in self.instances]

    @property
    def pids(self) -> list[int]:
        return [inst.pid for inst in self.instances if inst.pid is not None]

    @contextlib.asynccontextmanager
    async def vehicles(
        self, *, ready: bool = True, ready_timeout_s: float = 120.0, stream_rate_hz: float = 10.0
    ) -> AsyncIterator[list[Any]]:
        """Connect a :class:`~swarm_follow.mavlink.vehicle.Vehicle` to every SERIAL0 and (``ready``) wait until
        each passes ArduPilot's autotest readiness checks. ``ready_timeout_s`` is in simulated seconds."""
        from swarm_follow.mavlink.vehicle import Vehicle

        async with contextlib.AsyncExitStack() as stack:
            vehicles = [
                await stack.enter_async_context(
                    Vehicle.connect(inst.connection, connect_timeout_s=10.0, stream_rate_hz=stream_rate_hz)
                )
                for inst in self.instances
            ]
            if ready:
                timeout_s = ready_timeout_s / self.config.speedup + 10.0
                await asyncio.gather(*(v.wait_ready(timeout_s=timeout_s) for v in vehicles))
            yield vehicles


__all__ = [
    "ENV_ARDUPILOT_HOME",
    "ENV_BINARY",
    "INSTALL_HINT",
    "PROJECT_SITL_DIR",
    "SitlConfigError",
    "SitlError",
    "SitlInstance",
    "SitlNotFound",
    "SitlSwarm",
    "SitlSwarmConfig",
    "find_ardupilot_root",
    "find_copter_defaults",
    "find_sitl_binary",
    "ground_homes",
    "load_locations",
    "parse_param_file",
    "project_param_files",
]
