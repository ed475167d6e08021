"""The machine's speed at the hour of a benchmark: a fixed piece of pure-Python work, timed back to back
and once every control period, in a process of its own beside the swarm (``swarm-follow bench --scale``),
and back to back after each virtual-time flight of ``swarm-follow bench``.

A follower's CPU share depends on the machine as much as on the code: on the 2-core development VM the
same default flight has taken from 1.6 to 3.9 s of CPU depending on the hour. And work run once per 100 ms
cost 1.8–2.6 times what the same work cost back to back in the scale runs of 2026-12-25: between two
ticks the process sleeps and others run, and it most likely wakes to cold caches (the cause is inferred,
not measured). This module's work never changes with the project's code, so its timings say how fast the
machine was during the run they were taken in, and what the 10 Hz rhythm costs there: a figure read
against them compares across runs and hours.
"""

from __future__ import annotations

import asyncio
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

if TYPE_CHECKING:
    from swarm_follow.clock import Ticker

__all__ = [
    "REFERENCE_CSV",
    "REFERENCE_PERIOD_S",
    "machine_reference",
    "reference_back_to_back_us",
    "reference_work",
    "summarize_reference",
    "write_every_period",
]

REFERENCE_CSV = "reference_work.csv"
REFERENCE_PERIOD_S = 0.1
"""The period of the paced timings: a follower's control period at 10 Hz."""
BACK_TO_BACK_RUNS = 200
"""Runs timed back to back at the start (after as many untimed ones, to warm up)."""


def reference_work() -> float:
    """The fixed work: 300 rounds of dict, float and list work and 30 calls, 25–29 µs back to back on the
    development VM (never change it: the figures of earlier runs are only comparable while it stays the
    same)."""
    total = 0.0
    cells: dict[int, float] = {}
    values: list[float] = []
    for i in range(300):
        cells[i % 17] = total
        total += (i * 1.5) ** 0.5
        if i % 10 == 0:
            values.append(_scaled(total, i))
    return total + sum(values) + len(cells)


def _scaled(value: float, i: int) -> float:
    return value / (i + 1.0)


def reference_back_to_back_us(runs: int = 50) -> float:
    """The median CPU time (µs) of ``runs`` back-to-back runs of :func:`reference_work`, after as many
    untimed ones: how fast this process's core is now (a virtual-time flight runs back to back too)."""
    for _ in range(runs):
        reference_work()
    return statistics.median(_timed_us() for _ in range(runs))


def _timed_us() -> float:
    start_ns = time.thread_time_ns()
    reference_work()
    return (time.thread_time_ns() - start_ns) / 1e3


async def write_every_period(
    f: TextIO, period_s: float, duration_s: float, row: Callable[[Ticker], str]
) -> None:
    """For ``duration_s``, one ``row(ticker)`` line into ``f`` at every tick of a drift-free ``period_s``
    :class:`~swarm_follow.clock.Ticker` (the nodes' scheduler), written about once a second so that a run
    stopped early keeps what it measured."""
    from swarm_follow.clock import Clock, Ticker

    ticker = Ticker(Clock(), period_s)
    loop = asyncio.get_running_loop()
    end_s = loop.time() + duration_s
    pending: list[str] = []
    last_flush_s = loop.time()
    while loop.time() < end_s:
        await ticker.wait()
        pending.append(row(ticker))
        if loop.time() - last_flush_s >= 1.0:
            f.writelines(pending)
            f.flush()
            pending.clear()
            last_flush_s = loop.time()
    f.writelines(pending)


async def machine_reference(duration_s: float, path: Path, period_s: float = REFERENCE_PERIOD_S) -> None:
    """Time :func:`reference_work` (thread CPU time, µs): :data:`BACK_TO_BACK_RUNS` runs back to back, then
    one run every ``period_s`` for ``duration_s``; each timing is a row of ``path`` (``kind``, ``cpu_us``)."""
    for _ in range(BACK_TO_BACK_RUNS):
        reference_work()
    with path.open("w", encoding="utf-8") as f:
        f.write("kind,cpu_us\n")
        f.writelines(f"back_to_back,{_timed_us():.3f}\n" for _ in range(BACK_TO_BACK_RUNS))
        f.flush()
        await write_every_period(f, period_s, duration_s, lambda _: f"paced,{_timed_us():.3f}\n")


def reference_main(path: str, duration_s: str) -> None:  # pragma: no cover - runs in a child process
    asyncio.run(machine_reference(float(duration_s), Path(path)))


def summarize_reference(path: Path) -> dict[str, float]:
    """The medians of a :func:`machine_reference` file: ``reference_back_to_back_us``, ``reference_paced_us``
    and their ratio ``reference_paced_factor`` (the keys missing for a kind with no row)."""
    back_to_back: list[float] = []
    paced: list[float] = []
    with path.open(encoding="utf-8") as f:
        next(f, None)
        for line in f:
            kind, _, value = line.strip().partition(",")
            try:
                cpu_us = float(value)
            except ValueError:
                continue
            (back_to_back if kind == "back_to_back" else paced if kind == "paced" else []).append(cpu_us)
    out: dict[str, float] = {}
    if back_to_back:
        out["reference_back_to_back_us"] = statistics.median(back_to_back)
    if paced:
        out["reference_paced_us"] = statistics.median(paced)
    if back_to_back and paced:
        out["reference_paced_factor"] = out["reference_paced_us"] / out["reference_back_to_back_us"]
    return out
