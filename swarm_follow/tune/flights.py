"""A study's flights: training excerpts and whole held-out flights (:class:`TuneFlight`), flown in a
worker by :func:`fly_tune_flight`; :func:`set_figures` sums up a set of flight rows."""

from __future__ import annotations

import hashlib
import math
import os
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from swarm_follow import bench, missions, runner
from swarm_follow.tune.config import EXCERPT_RAMP_S, PREAMBLE_ALLOWANCE_S, TRAIN_TAKEOFF_ALT_M, TuneConfig


@dataclass(frozen=True)
class TuneFlight:
    """One flight of a study: a bench spec, flown from a mission excerpt (``excerpt_s``, 0: whole) with
    the take-off altitude given and cut ``PREAMBLE_ALLOWANCE_S`` after the excerpt (training), or flown
    whole like a bench flight (``excerpt_s`` None)."""

    spec: bench.FlightSpec
    excerpt_s: float | None = None
    takeoff_alt_m: float = TRAIN_TAKEOFF_ALT_M

    @property
    def label(self) -> str:
        mission = self.spec.mission_name + (f"[0-{self.excerpt_s:g}s]" if self.excerpt_s else "")
        return f"{mission} p{self.spec.period_s:g} loss{self.spec.loss:g} lat{self.spec.latency_s:g}"


def mission_excerpt(mission: str, excerpt_s: float, folder: Path | None = None) -> Path:
    """A pilot track of the first ``excerpt_s`` s of ``mission`` then a ramp to a hover over
    ``EXCERPT_RAMP_S``, written once (content-addressed) under ``folder`` (default: the temp folder), so
    every worker (local or on a Ray node) builds its own from the shipped mission. A waypoint mission, or
    a track no longer than the excerpt, is returned whole."""
    track = missions.load_mission(mission)
    path = missions.find_mission(mission)
    if not isinstance(track, missions.PilotTrack) or track.duration_s <= excerpt_s:
        return path
    keep = track.time_s < excerpt_s
    times = [*track.time_s[keep], excerpt_s]
    vels = [*track.vel_ned_m_s[keep], [float(np.interp(excerpt_s, track.time_s, track.vel_ned_m_s[:, i])) for i in range(3)]]  # fmt: skip
    yaws = [*track.yaw_deg[keep], float(np.interp(excerpt_s, track.time_s, track.yaw_deg))]
    if any(abs(v) > 1e-9 for v in vels[-1]):
        times.append(excerpt_s + EXCERPT_RAMP_S)
        vels.append([0.0, 0.0, 0.0])
        yaws.append(yaws[-1])
    digest = hashlib.sha256(path.read_bytes() + f"{excerpt_s!r}".encode()).hexdigest()[:12]
    root = Path(folder) if folder is not None else Path(tempfile.gettempdir()) / "swarm-follow-excerpts"
    root.mkdir(parents=True, exist_ok=True)
    out = root / f"{path.stem}_0-{excerpt_s:g}s_{digest}.csv"
    if not out.is_file():
        tmp = out.with_suffix(f".{os.getpid()}.tmp")
        missions.write_pilot_track(
            tmp, times, vels, yaws, comments=[f"The first {excerpt_s:g} s of {path.name}, then a hover."]
        )
        tmp.replace(out)
    return out


def _mission_done(master: pd.DataFrame) -> bool:
    return bool(not master.empty and master["phase"].isin(["hover", "landing", "landed"]).any())


def fly_tune_flight(flight: TuneFlight) -> dict[str, Any]:
    """Fly one study flight (in this process; the executors call it) and return its bench flight row.
    A whole flight is :func:`swarm_follow.bench.fly_spec`'s; an excerpt is cut after its mission and
    fails when the mission had not ended by then. Never raises."""
    spec = flight.spec
    row = bench.fly_spec(spec).row if flight.excerpt_s is None else _fly_excerpt(flight)
    row["mission"] = flight.label.split(" ")[0]
    return row


def _fly_excerpt(flight: TuneFlight) -> dict[str, Any]:
    spec = flight.spec
    started_s = time.perf_counter()
    try:
        path = mission_excerpt(spec.mission, flight.excerpt_s or 0.0)
        settings = spec.settings(mission=str(path), takeoff_alt_m=flight.takeoff_alt_m)
        track = missions.load_mission(path)
        limit_s = getattr(track, "duration_s", 600.0) + PREAMBLE_ALLOWANCE_S
        result = runner.fly_virtual(settings, max_sim_time_s=limit_s)
    except Exception as exc:  # one broken flight must not stop the study
        return bench.empty_outcome(spec, "failed", bench.describe_exception(exc), time.perf_counter() - started_s).row  # fmt: skip
    if not _mission_done(result.master):
        row = bench.empty_outcome(spec, "failed", f"mission not over after {limit_s:.0f} s simulated").row
        row["wall_time_s"] = result.wall_time_s
        return row
    codes = {k: c for k, c in result.exit_codes.items() if c != runner.EXIT_TIME_LIMIT}
    return bench.outcome_from_result(spec, result, codes).row


def set_flights(
    cfg: TuneConfig, which: str, params: Mapping[str, float], *, excerpt: bool
) -> list[TuneFlight]:
    """The set's flights, conditions outer and missions inner (so a trial's first flights cover every
    mission, and the pruner judges it on them)."""
    out = []
    normalized = bench.normalize_params(cfg.controller, params)
    for period_s in getattr(cfg, f"{which}_periods_s"):
        for loss in getattr(cfg, f"{which}_losses"):
            for latency_s in getattr(cfg, f"{which}_latencies_s"):
                for mission in getattr(cfg, f"{which}_missions"):
                    spec = bench.FlightSpec(
                        controller=cfg.controller,
                        estimator=cfg.estimator,
                        mission=mission,
                        period_s=float(period_s),
                        loss=float(loss),
                        latency_s=float(latency_s),
                        followers=getattr(cfg, f"{which}_followers"),
                        params=normalized,
                        seed=cfg.seed,
                        spacing_m=getattr(cfg, f"{which}_spacing_m"),
                    )
                    out.append(TuneFlight(spec, excerpt_s=(cfg.excerpt_s or None) if excerpt else None))
    return out


def set_figures(rows: Sequence[Mapping[str, Any]]) -> dict[str, float]:
    """``rms_error_m``/``p95_error_m``: mean over the flights; ``max_error_m``: the largest; plus the
    smallest separation and the number of flights (and of failed ones)."""
    ok = [r for r in rows if r.get("status") == "ok"]

    def col(name: str) -> np.ndarray:
        return np.array([float(r.get(name, math.nan)) for r in ok], dtype=float)

    def agg(values: np.ndarray, how: Callable[[np.ndarray], float]) -> float:
        values = values[np.isfinite(values)]
        return float(how(values)) if values.size else math.nan

    return {
        "rms_error_m": agg(col("rms_error_m"), np.mean),
        "p95_error_m": agg(col("p95_error_m"), np.mean),
        "max_error_m": agg(col("max_error_m"), np.max),
        "min_separation_m": agg(col("min_separation_m"), np.min),
        "flights": len(rows),
        "failed": len(rows) - len(ok),
    }
