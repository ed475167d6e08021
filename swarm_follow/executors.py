"""Where flights run: a local process pool (the default) or a Ray cluster, behind one small interface.

``bench`` and ``tune`` hand an :class:`Executor` a module-level function and a list of picklable items (a
:class:`swarm_follow.bench.FlightSpec`, a tune flight) and get the results back, as they finish
(:meth:`Executor.imap_unordered`) or in order (:meth:`Executor.map`). Every flight is a pure function of
its settings and seed (virtual time, seeded network model and simulator), so the results are the same
whichever executor ran them; only ``wall_time_s`` differs.

* :class:`LocalExecutor`: ``workers`` spawned processes (``concurrent.futures``, the "spawn" start method so
  no event loop or socket is inherited); 1 worker flies in this process.
* :class:`RayExecutor`: Ray tasks, one CPU each. With no address a local Ray is started in this process
  (``ray.init``, ``workers`` CPUs, bound to 127.0.0.1, no dashboard, no usage report) and shut down on
  :meth:`close`; with ``--address`` (``HOST:PORT`` of a running head, ``ray://HOST:PORT`` for Ray Client,
  or ``auto``) it joins that cluster and leaves it running. Ray is an optional dependency (``pip install
  -e '.[tune]'``); asking for it without it installed is one clear error.
"""

from __future__ import annotations

import concurrent.futures
import multiprocessing
import os
import re
from collections.abc import Callable, Iterator, Sequence
from typing import Any, Protocol, TypeVar

from swarm_follow.closing import Closing

__all__ = [
    "EXECUTORS",
    "Executor",
    "ExecutorError",
    "LocalExecutor",
    "RayExecutor",
    "check_address",
    "make_executor",
]

T = TypeVar("T")
R = TypeVar("R")

EXECUTORS: tuple[str, ...] = ("local", "ray")
LOCAL_RAY_HOST = "127.0.0.1"
"""A local Ray started in-process binds here (loopback only)."""
WORKER_START_TIMEOUT_S = 600
"""How long a local Ray waits for a worker process to start."""
_ADDRESS = re.compile(r"^(ray://)?([A-Za-z0-9.\-]+|\[[0-9A-Fa-f:]+\]):(\d{1,5})$")


class ExecutorError(ValueError):
    """A bad executor setting (unknown name, bad address, Ray missing or unreachable), one line."""


class Executor(Protocol):
    """Runs ``fn(item)`` for many items, in parallel."""

    workers: int

    def imap_unordered(self, fn: Callable[[T], R], items: Sequence[T]) -> Iterator[tuple[int, R]]:
        """``(index, fn(items[index]))`` as each finishes. An item whose worker crashed yields the
        exception instead of a result (the caller decides)."""
        ...

    def close(self) -> None: ...


def map_ordered(executor: Executor, fn: Callable[[T], R], items: Sequence[T]) -> list[R | BaseException]:
    """``fn`` over ``items`` on ``executor``, the results in the items' order."""
    out: dict[int, R | BaseException] = dict(executor.imap_unordered(fn, items))
    return [out[i] for i in range(len(items))]


class LocalExecutor(Closing):
    """A pool of ``workers`` spawned processes, kept for the executor's life (1: this process)."""

    def __init__(self, workers: int = 2) -> None:
        if workers < 1:
            raise ExecutorError(f"workers must be ≥ 1, got {workers}")
        self.workers = workers
        self._pool: concurrent.futures.ProcessPoolExecutor | None = None

    def imap_unordered(self, fn: Callable[[T], R], items: Sequence[T]) -> Iterator[tuple[int, R]]:
        if self.workers <= 1 or len(items) <= 1:
            for i, item in enumerate(items):
                yield i, fn(item)
            return
        if self._pool is None:
            context = multiprocessing.get_context("spawn")
            self._pool = concurrent.futures.ProcessPoolExecutor(max_workers=self.workers, mp_context=context)
        futures = {self._pool.submit(fn, item): i for i, item in enumerate(items)}
        try:
            for future in concurrent.futures.as_completed(futures):
                try:
                    yield futures[future], future.result()
                except Exception as exc:  # a crashed worker: the caller records it
                    yield futures[future], exc  # type: ignore[misc]
        finally:
            for future in futures:
                future.cancel()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


def check_address(address: str) -> str:
    """A Ray cluster address: ``auto``, ``HOST:PORT`` or ``ray://HOST:PORT`` (port 1..65535)."""
    text = address.strip()
    if text == "auto":
        return text
    match = _ADDRESS.match(text)
    if match is None or not 1 <= int(match.group(3)) <= 65535:
        raise ExecutorError(f"--address must be auto, HOST:PORT or ray://HOST:PORT, got {address!r}")
    return text


def _import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise ExecutorError(
            "the ray executor needs Ray: pip install -e '.[tune]' (or choose --executor local)"
        ) from None
    return ray


class RayExecutor(Closing):
    """Ray tasks (one CPU each). ``address`` None: a local Ray of ``workers`` CPUs started here."""

    def __init__(self, workers: int = 2, address: str | None = None) -> None:
        if workers < 1:
            raise ExecutorError(f"workers must be ≥ 1, got {workers}")
        self.address = None if address is None else check_address(address)
        ray = _import_ray()
        self._ray = ray
        # Ray reports usage to its vendor unless told not to; nothing here leaves the machine.
        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
        self._started = False
        try:
            if not ray.is_initialized():
                if self.address is None:
                    ray.init(
                        num_cpus=workers,
                        include_dashboard=False,
                        _node_ip_address=LOCAL_RAY_HOST,
                        log_to_driver=False,
                        configure_logging=False,
                        # A worker process that takes longer than Ray's 60 s to start (a machine loaded 30
                        # deep did that here) is given up and never replaced: the tasks then wait forever.
                        _system_config={"worker_register_timeout_seconds": WORKER_START_TIMEOUT_S},
                    )
                else:
                    ray.init(address=self.address, log_to_driver=False, configure_logging=False)
                self._started = True
        except (ConnectionError, RuntimeError, ValueError) as exc:
            where = self.address or "a local Ray"
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise ExecutorError(f"cannot start or reach Ray at {where}: {first}") from None
        self.workers = workers if self.address is None else max(1, int(ray.cluster_resources().get("CPU", 1)))
        self._remotes: dict[Any, Any] = {}

    def _remote(self, fn: Callable[..., Any]) -> Any:
        remote = self._remotes.get(fn)
        if remote is None:
            remote = self._remotes[fn] = self._ray.remote(num_cpus=1, max_retries=0)(fn)
        return remote

    def imap_unordered(self, fn: Callable[[T], R], items: Sequence[T]) -> Iterator[tuple[int, R]]:
        ray = self._ray
        remote = self._remote(fn)
        refs = {remote.remote(item): i for i, item in enumerate(items)}
        pending = list(refs)
        try:
            while pending:
                ready, pending = ray.wait(pending, num_returns=1)
                for ref in ready:
                    try:
                        yield refs[ref], ray.get(ref)
                    except Exception as exc:  # a task that raised or a worker that died
                        yield refs[ref], exc  # type: ignore[misc]
        finally:
            for ref in pending:
                ray.cancel(ref, force=True)

    def close(self) -> None:
        if self._started and self._ray.is_initialized():
            self._ray.shutdown()
        self._started = False


def make_executor(
    kind: str = "local", workers: int = 2, address: str | None = None, *, check_only: bool = False
) -> Executor:
    """The executor named ``kind`` (``local`` or ``ray``). ExecutorError (one line) on a bad setting.
    ``check_only``: only check the settings (nothing started; the returned local pool is unused)."""
    if kind not in EXECUTORS:
        raise ExecutorError(f"--executor must be one of {', '.join(EXECUTORS)}, got {kind!r}")
    if address is not None:
        if kind != "ray":
            raise ExecutorError("--address is the Ray cluster's; it needs --executor ray")
        check_address(address)
    if kind == "local" or check_only:
        return LocalExecutor(workers)
    return RayExecutor(workers, address)
