"""Shared fixtures: vehicles on either backend, the embedded simulator or ArduPilot SITL.

* ``sitl_binary`` (session): the installed ``arducopter`` (:func:`swarm_follow.sitl.find_sitl_binary`), or
  the test is skipped with ``ArduPilot SITL binary not found: ...``. Tests marked ``sitl`` are skipped the same
  way when no binary exists (collection hook below), whether or not they use the fixtures.
* ``sitl_swarm``: a factory ``sitl_swarm(n, speedup=10.0, **config) -> SitlSwarm`` that starts n SITL
  instances on free ports in the test's tmp folder (listening, not yet booted: SITL's clock starts when a
  client connects) and stops them all at teardown.
* ``backend``: parametrised ``"embedded"`` / ``"ardupilot"`` (the latter marked ``sitl``).
* ``swarm_backend``: a factory ``await swarm_backend(n, speedup=...) -> BackendSwarm`` giving n vehicles'
  connection strings on the test's ``backend``: an in-process :class:`SimWorld` serving TCP on free ports,
  or SITL instances; torn down at the end of the test.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import os
import random
import socket
from collections.abc import AsyncIterator, Awaitable, Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
from hypothesis import settings as hypothesis_settings

from swarm_follow.sitl import SitlNotFound, SitlSwarm, SitlSwarmConfig, find_sitl_binary
from tests.helpers import port_free

# Property tests draw the same examples on every run (CI on a fresh clone, a developer's machine): a
# failure is reproducible, and a run never fails by the luck of the draw.
hypothesis_settings.register_profile("swarm-follow", derandomize=True, deadline=None)
hypothesis_settings.load_profile("swarm-follow")

_handed_out: set[int] = set()
_counter = itertools.count()


def _sitl_binary_or_reason() -> tuple[Path | None, str]:
    try:
        return find_sitl_binary(), ""
    except SitlNotFound as exc:
        return None, f"ArduPilot SITL binary not found: {exc}"


REAL_TIME_GROUPS = {
    "test_sitl.py": "sitl",
    "test_sitl_flight.py": "sitl",
    "test_node_telemetry.py": "sitl",
    "test_process_faults.py": "node_processes",
    "test_run_e2e.py": "node_processes",
}
"""Test modules that fly in real time with bounds or timeouts that the host's scheduling can move (SITL
flights; node processes killed and restarted), and the xdist group each runs in under ``pytest -n`` (``make
test``): a group runs one test at a time on one worker, so no two SITL swarms, and no two process-fault
flights, ever share the machine. Every other module is a group of its own, so a module-scoped fixture (a
flight shared by a module's tests) is built once."""


SHARED_FLIGHT_GROUPS = {"test_report.py": "report_run", "test_kml.py": "report_run"}
"""Test modules that read the same flight (``tests.report.report_run.short_run_dir``, flown once per process),
grouped onto one worker so that it is flown once."""


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        name = item.path.name
        group = REAL_TIME_GROUPS.get(name) or SHARED_FLIGHT_GROUPS.get(name) or item.nodeid.split("::")[0]
        item.add_marker(pytest.mark.xdist_group(group))
    binary, reason = _sitl_binary_or_reason()
    if binary is not None:
        return
    skip = pytest.mark.skip(reason=reason)
    for item in items:
        if "sitl" in item.keywords:
            item.add_marker(skip)


def free_sitl_base_port(vehicles: int, *, low: int = 21000, high: int = 45000) -> int:
    """A base port such that every port instance i uses (TCP base+10·i+0..3, UDP +4..7) is free, and that
    this test session has not handed out before (two fixtures never race for the same block)."""
    rng = random.Random(os.getpid() * 1000 + next(_counter))
    for _ in range(500):
        base = rng.randrange(low, high - 10 * vehicles) // 10 * 10
        block = range(base, base + 10 * vehicles)
        if _handed_out.intersection(block):
            continue
        tcp_ok = all(
            port_free(base + 10 * i + k, socket.SOCK_STREAM) for i in range(vehicles) for k in range(4)
        )
        udp_ok = all(
            port_free(base + 10 * i + k, socket.SOCK_DGRAM) for i in range(vehicles) for k in range(4, 8)
        )
        if tcp_ok and udp_ok:
            _handed_out.update(block)
            return base
    raise RuntimeError("no free port block found")


@pytest.fixture(scope="session")
def sitl_binary() -> Path:
    binary, reason = _sitl_binary_or_reason()
    if binary is None:
        pytest.skip(reason)
    return binary


@pytest.fixture
def sitl_swarm(sitl_binary: Path, tmp_path: Path) -> Iterator[Callable[..., SitlSwarm]]:
    """Factory: ``sitl_swarm(n, speedup=10.0, **SitlSwarmConfig fields)`` → a listening :class:`SitlSwarm`."""
    swarms: list[SitlSwarm] = []

    def make(n_vehicles: int, *, speedup: float = 10.0, **kwargs: Any) -> SitlSwarm:
        kwargs.setdefault("workdir", tmp_path / f"sitl{len(swarms)}")
        kwargs.setdefault("base_port", free_sitl_base_port(n_vehicles))
        swarm = SitlSwarm(
            SitlSwarmConfig(n_vehicles=n_vehicles, speedup=speedup, binary=sitl_binary, **kwargs)
        )
        swarms.append(swarm)
        swarm.start()
        swarm.wait_listening_sync()
        return swarm

    try:
        yield make
    finally:
        for swarm in swarms:
            swarm.stop_now()


@dataclass
class BackendSwarm:
    """n vehicles listening on TCP, on one backend."""

    backend: str
    connections: list[str]
    speedup: float
    base_port: int
    sitl: SitlSwarm | None = None
    world: Any = None
    """The in-process :class:`SimWorld` (embedded backend)."""
    tasks: list[asyncio.Task[Any]] = field(default_factory=list)


@pytest.fixture(params=["embedded", pytest.param("ardupilot", marks=pytest.mark.sitl)])
def backend(request: pytest.FixtureRequest) -> str:
    return str(request.param)


@pytest.fixture
async def swarm_backend(
    backend: str, request: pytest.FixtureRequest, tmp_path: Path
) -> AsyncIterator[Callable[..., Awaitable[BackendSwarm]]]:
    """Factory: ``await swarm_backend(n, speedup=5.0, ready_delay_s=2.0)`` on the test's ``backend``."""
    made: list[BackendSwarm] = []

    async def make(n_vehicles: int, *, speedup: float = 5.0, ready_delay_s: float = 2.0) -> BackendSwarm:
        base_port = free_sitl_base_port(n_vehicles)
        if backend == "ardupilot":
            factory = request.getfixturevalue("sitl_swarm")
            swarm = factory(n_vehicles, speedup=speedup, base_port=base_port)
            out = BackendSwarm(backend, swarm.connections, speedup, base_port, sitl=swarm)
        else:
            from swarm_follow.sim.world import SimConfig, SimWorld

            world = SimWorld(SimConfig(n_vehicles=n_vehicles, speedup=speedup, ready_delay_s=ready_delay_s))
            ready = asyncio.Event()
            tasks = [
                asyncio.create_task(world.run()),
                asyncio.create_task(world.serve_tcp("127.0.0.1", base_port, ready=ready)),
            ]
            await asyncio.wait_for(ready.wait(), timeout=10.0)
            out = BackendSwarm(
                backend,
                list(world.tcp_addresses("127.0.0.1", base_port)),
                speedup,
                base_port,
                world=world,
                tasks=tasks,
            )
        made.append(out)
        return out

    try:
        yield make
    finally:
        for swarm in made:
            for task in swarm.tasks:
                task.cancel()
            with contextlib.suppress(Exception):
                await asyncio.gather(*swarm.tasks, return_exceptions=True)
            if swarm.sitl is not None:
                await swarm.sitl.stop()
