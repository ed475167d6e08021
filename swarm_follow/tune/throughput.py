"""How fast the executors fly a study's flights (``python -m swarm_follow.tune``): flights per minute
locally and on Ray, and the Ray path's overhead per flight."""

from __future__ import annotations

import json
import os
import time
from typing import Any

import numpy as np

from swarm_follow import executors
from swarm_follow.tune.config import TuneConfig
from swarm_follow.tune.flights import fly_tune_flight, set_flights


def _noop(x: int) -> int:
    return x


def measure_executors(flights: int = 6, excerpt_s: float = 15.0, seed: int = 0) -> list[dict[str, Any]]:
    """Flights per minute on a local pool of 1 and 2 workers and a local Ray of 2 (``flights`` training
    excerpts of the default sets, the same on each), and the Ray path's overhead per flight: a flight's
    round trip through Ray alone minus its own ``wall_time_s``, and an empty task's round trip. A
    benchmark: it prints and returns numbers, it asserts nothing."""
    cfg = TuneConfig(excerpt_s=excerpt_s, seed=seed)
    batch = set_flights(cfg, "train", {}, excerpt=True)[:flights]
    out: list[dict[str, Any]] = []
    for kind, workers in (("local", 1), ("local", 2), ("ray", 2)):
        t0 = time.perf_counter()
        pool = executors.make_executor(kind, workers)
        try:
            start_s = time.perf_counter() - t0
            if kind == "local" and workers > 1:
                executors.map_ordered(pool, _noop, list(range(workers)))  # spawn the workers first
            t1 = time.perf_counter()
            rows = executors.map_ordered(pool, fly_tune_flight, batch)
            elapsed_s = time.perf_counter() - t1
            record: dict[str, Any] = {
                "executor": kind,
                "workers": workers,
                "flights": len(batch),
                "elapsed_s": elapsed_s,
                "flights_per_min": 60.0 * len(batch) / elapsed_s,
                "mean_flight_wall_s": float(np.mean([r["wall_time_s"] for r in rows if isinstance(r, dict)])),
                "start_s": start_s,
                "load_avg_1min": os.getloadavg()[0],
            }
            if kind == "ray":
                trips = []
                for flight in batch[:3]:
                    ts = time.perf_counter()
                    (row,) = executors.map_ordered(pool, fly_tune_flight, [flight])
                    trips.append(time.perf_counter() - ts - float(row["wall_time_s"]))  # type: ignore[index]
                noops = []
                for i in range(20):
                    ts = time.perf_counter()
                    executors.map_ordered(pool, _noop, [i])
                    noops.append(time.perf_counter() - ts)
                record["ray_overhead_per_flight_s"] = float(np.mean(trips))
                record["ray_empty_task_s"] = float(np.median(noops))
        finally:
            pool.close()
        print(json.dumps(record), flush=True)
        out.append(record)
    return out
