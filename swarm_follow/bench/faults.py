"""Fault injection in virtual time: the broadcast degraded every way the field degrades it.

``swarm-follow bench --faults`` flies the real nodes against the embedded simulator once per case (loss
0–50 %, 2 s silences, duplicates, reordering, 500 ms latency), 3 followers in a 15 m circle around the
master on ``upv_followme``, and prints (and writes as Markdown/CSV) per case: the slot error, the
separation minimum measured on the simulator's *truth* (every pair, master included, during the mission),
how often followers held for a lost master, and the fastest command a holding follower sent (it must only
brake: never fly toward a stale target).
"""

from __future__ import annotations

import asyncio
import itertools
import math
from collections.abc import Callable, Coroutine
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from swarm_follow import transport
from swarm_follow.runner import RunSettings, fly_virtual


@dataclass(frozen=True)
class FaultCase:
    """One way of degrading the broadcast."""

    name: str
    bus: dict[str, Any] = field(default_factory=dict)
    """MemoryBus keyword arguments (loss, duplicate, reorder, latency_s, jitter_s)."""
    silence_every_s: float | None = None
    """A 2 s outage every this many seconds of the mission."""


CASES: tuple[FaultCase, ...] = (
    FaultCase("clean"),
    FaultCase("loss 10 %", {"loss": 0.1}),
    FaultCase("loss 30 %", {"loss": 0.3}),
    FaultCase("loss 50 %", {"loss": 0.5}),
    FaultCase("2 s silence every 20 s", silence_every_s=20.0),
    FaultCase("duplicates 30 %", {"duplicate": 0.3}),
    FaultCase("reordering 30 % (+50 ms jitter)", {"reorder": 0.3, "jitter_s": 0.05}),
    FaultCase("latency 500 ms", {"latency_s": 0.5}),
)

SETTINGS = RunSettings(followers=3, formation="circle", spacing_m=15.0, mission="upv_followme", seed=1)


def _silences(
    every_s: float,
) -> Callable[[Any, transport.MemoryBus, dict[str, Any]], Coroutine[Any, Any, None]]:
    async def inject(world: Any, bus: transport.MemoryBus, nodes: dict[str, Any]) -> None:
        while nodes.get("master") is None or nodes["master"].phase != "mission":
            await asyncio.sleep(0.5)
        while True:
            await asyncio.sleep(every_s)
            bus.silence(asyncio.get_running_loop().time(), 2.0)

    return inject


def mission_separation_m(world: Any, nodes: dict[str, Any]) -> float | None:
    """The true distance between the two closest vehicles of ``world`` now, once the master flies its
    mission (None before: on the ground the vehicles stand their spacing apart, or closer)."""
    master = nodes.get("master")
    if master is None or master.phase != "mission":
        return None
    positions = [np.array(world.world_ned(i)) for i in range(len(world.vehicles))]
    return min(float(np.linalg.norm(a - b)) for a, b in itertools.combinations(positions, 2))


def fly_case(case: FaultCase) -> dict[str, Any]:
    """Fly one case; its row of the table."""
    truth: dict[str, float] = {"min_separation_m": math.inf}
    silences = _silences(case.silence_every_s) if case.silence_every_s else None

    async def during(world: Any, bus: transport.MemoryBus, nodes: dict[str, Any]) -> None:
        tasks = [asyncio.ensure_future(silences(world, bus, nodes))] if silences else []
        try:
            while True:
                await asyncio.sleep(0.2)
                separation_m = mission_separation_m(world, nodes)
                if separation_m is not None:
                    truth["min_separation_m"] = min(truth["min_separation_m"], separation_m)
        finally:
            for task in tasks:
                task.cancel()

    bus = transport.MemoryBus(seed=SETTINGS.seed, **case.bus)
    result = fly_virtual(SETTINGS, bus=bus, during=during, max_sim_time_s=600.0)
    rms = [s["rms_error_m"] for s in result.summary.values()]
    worst = [s["max_error_m"] for s in result.summary.values()]
    holds = 0
    hold_speed = 0.0
    for df in result.followers.values():
        phase = df["phase"].astype(str)
        holds += int(((phase == "holding") & (phase.shift() == "following")).sum())
        held = df[phase == "holding"]
        if not held.empty:
            speed = np.hypot(held["cmd_vel_n_m_s"], held["cmd_vel_e_m_s"]).to_numpy()
            hold_speed = max(hold_speed, float(np.nanmax(speed)) if np.isfinite(speed).any() else 0.0)
    return {
        "case": case.name,
        "rms_error_m": max(rms) if rms else math.nan,
        "max_error_m": max(worst) if worst else math.nan,
        "min_separation_truth_m": truth["min_separation_m"],
        "holds": holds,
        "max_hold_command_m_s": hold_speed,
        "all_landed": all(code == 0 for code in result.exit_codes.values()),
    }


def run_faults(out_dir: Path, workers: int = 2) -> int:
    """Fly every case (in parallel processes), print the table, write ``faults.md`` and ``faults.csv``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    with ProcessPoolExecutor(max_workers=workers) as pool:
        rows = list(pool.map(fly_case, CASES))
    df = pd.DataFrame(rows)
    df.to_csv(out_dir / "faults.csv", index=False)
    lines = [
        "# Fault injection (virtual time)",
        "",
        "3 followers in a 15 m circle around the master, `upv_followme`, period 0.1 s, ffpid + kalman; worst",
        "follower per case. Separation minimum over every pair (master included) on the simulator's truth;",
        '"holds" counts following → holding transitions; a holding follower may only brake, so its fastest',
        "command is the speed it was braking from. Generated by `swarm-follow bench --faults`.",
        "",
        "| case | RMS m | max m | min separation m | holds | fastest hold command m/s | all landed |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['case']} | {r['rms_error_m']:.2f} | {r['max_error_m']:.2f} | {r['min_separation_truth_m']:.1f}"
            f" | {r['holds']} | {r['max_hold_command_m_s']:.1f} | {'yes' if r['all_landed'] else 'NO'} |"
        )
    text = "\n".join(lines) + "\n"
    (out_dir / "faults.md").write_text(text, encoding="utf-8")
    print(text)
    return 0 if all(r["all_landed"] for r in rows) else 1
