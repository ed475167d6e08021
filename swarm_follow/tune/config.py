"""A study's settings: :class:`TuneConfig` (everything a study depends on, saved as tune.json),
:class:`Objective` (what a flight scores, the separation constraint) and the tuner's constants."""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from swarm_follow import bench
from swarm_follow.core import controllers

DEFAULT_TRAIN_MISSIONS: tuple[str, ...] = ("upv_followme", "square", "figure_eight", "zigzag")
DEFAULT_TRAIN_PERIODS_S: tuple[float, ...] = (0.1, 0.5)
DEFAULT_TRAIN_LOSSES: tuple[float, ...] = (0.0, 0.2)
DEFAULT_HELDOUT_MISSIONS: tuple[str, ...] = ("rotation", "aggressive")
DEFAULT_HELDOUT_PERIODS_S: tuple[float, ...] = (0.2, 1.0)
DEFAULT_HELDOUT_LOSSES: tuple[float, ...] = (0.1,)
DEFAULT_EXCERPT_S = 30.0
DEFAULT_MIN_SEPARATION_M = 5.0
DEFAULT_PARALLEL_TRIALS = 4
DEFAULT_FLIGHTS_PER_STEP = 2
TRAIN_TAKEOFF_ALT_M = 10.0
"""Take-off altitude of the training flights (the metrics cover the mission phase only)."""
PREAMBLE_ALLOWANCE_S = 50.0
"""Simulated seconds a training flight gets beyond its excerpt: the take-off, the join and the settle
(41 s at 50 m spacing on this simulator, 34 s at 15 m), plus the start of the hover after the mission."""
TRAIN_SPACING_M = 15.0
"""Formation spacing of the training flights. The default training missions fly at a constant heading, so
the slot moves with the master whatever its offset and the slot error does not depend on the spacing; a
short one shortens the join."""
MIN_GAIN_MARGIN_DB = 6.0
MIN_PHASE_MARGIN_DEG = 30.0
"""Gains whose loop model has less gain or phase margin than these are rejected before they fly."""
EXCERPT_RAMP_S = 2.0
PENALTY = 1.0e3
"""The value of a rejected or failed trial (an infeasible one in the sampler's eyes anyway)."""
PRUNE_PERCENTILE = 25.0
OBJECTIVES: tuple[str, ...] = ("rms", "p95", "max", "mix")
FIGURES: tuple[str, ...] = ("rms_error_m", "p95_error_m", "max_error_m")

BEST_JSON = "best.json"
REPORT_MD = "report.md"
TRIALS_CSV = "trials.csv"
FLIGHTS_CSV = "flights.csv"
CONFIG_JSON = "tune.json"
STUDY_DB = "study.db"
STUDY_NAME = "tune"


class TuneError(ValueError):
    """A bad tune setting or a study that cannot go on, one line."""


@dataclass(frozen=True)
class Objective:
    """What a training flight scores: ``rms``, ``p95``, ``max`` slot error (the worst follower's) or
    ``mix``: ``Σ weights[k]·figure_k`` over rms/p95/max. ``min_separation_m``: the constraint."""

    kind: str = "rms"
    weights: tuple[tuple[str, float], ...] = (("rms", 1.0), ("p95", 0.5), ("max", 0.1))
    min_separation_m: float = DEFAULT_MIN_SEPARATION_M

    def __post_init__(self) -> None:
        if self.kind not in OBJECTIVES:
            raise TuneError(f"--objective must be one of {', '.join(OBJECTIVES)}, got {self.kind!r}")
        for name, w in self.weights:
            if name not in OBJECTIVES[:3]:
                raise TuneError(f"--weights: unknown figure {name!r} (rms, p95, max)")
            if not (math.isfinite(w) and w >= 0.0):
                raise TuneError(f"--weights: {name} must be a number ≥ 0, got {w}")
        if self.kind == "mix" and not any(w > 0 for _, w in self.weights):
            raise TuneError("--weights: the mix needs at least one weight > 0")
        if not (math.isfinite(self.min_separation_m) and self.min_separation_m >= 0.0):
            raise TuneError(f"--min-separation must be a number ≥ 0 m, got {self.min_separation_m}")

    def score(self, row: Mapping[str, Any]) -> float:
        """A flight row's score (NaN when its figures are missing)."""
        figures = {k: float(row.get(f"{k}_error_m", math.nan)) for k in OBJECTIVES[:3]}
        if self.kind != "mix":
            return figures[self.kind]
        return float(sum(w * figures[k] for k, w in self.weights if w > 0))

    def describe(self) -> str:
        if self.kind != "mix":
            return f"mean {self.kind} slot error (m)"
        terms = " + ".join(f"{w:g}·{k}" for k, w in self.weights if w > 0)
        return f"mean of {terms} (m)"


@dataclass(frozen=True)
class TuneConfig:
    """Everything a study depends on (saved as ``tune.json``; a resumed study must match it)."""

    controller: str = controllers.DEFAULT_CONTROLLER
    estimator: str = bench.DEFAULT_ESTIMATOR
    trials: int = 50
    seed: int = 0
    objective: Objective = field(default_factory=Objective)
    train_missions: tuple[str, ...] = DEFAULT_TRAIN_MISSIONS
    train_periods_s: tuple[float, ...] = DEFAULT_TRAIN_PERIODS_S
    train_losses: tuple[float, ...] = DEFAULT_TRAIN_LOSSES
    train_latencies_s: tuple[float, ...] = (0.0,)
    train_followers: int = 1
    excerpt_s: float = DEFAULT_EXCERPT_S
    """Training flights fly the first ``excerpt_s`` s of each pilot track (0: the whole mission)."""
    heldout_missions: tuple[str, ...] = DEFAULT_HELDOUT_MISSIONS
    heldout_periods_s: tuple[float, ...] = DEFAULT_HELDOUT_PERIODS_S
    heldout_losses: tuple[float, ...] = DEFAULT_HELDOUT_LOSSES
    heldout_latencies_s: tuple[float, ...] = (0.0,)
    heldout_followers: int = 1
    train_spacing_m: float = TRAIN_SPACING_M
    heldout_spacing_m: float = TRAIN_SPACING_M
    """15 m too: at the run's 50 m the rotation mission's slot must move at 13 m/s, above the followers'
    12 m/s cap, and every law is limited by physics there (40 m RMS measured, defaults and tuned alike)."""
    parallel_trials: int = DEFAULT_PARALLEL_TRIALS
    flights_per_step: int = DEFAULT_FLIGHTS_PER_STEP
    """A trial's training flights fly this many at a time (in parallel), then the pruner judges it."""
    prune: bool = True

    def validate(self) -> None:
        try:
            ranges = controllers.param_ranges(self.controller)
        except ValueError as exc:
            raise TuneError(str(exc)) from None
        if not ranges:
            raise TuneError(f"controller {self.controller!r} has no tunable parameters")
        from swarm_follow.core import estimation

        if self.estimator not in estimation.estimator_names():
            raise TuneError(
                f"unknown estimator {self.estimator!r}; choose from: {', '.join(estimation.estimator_names())}"
            )
        if not 1 <= self.trials <= 100_000:
            raise TuneError(f"--trials must be between 1 and 100000, got {self.trials}")
        if not 1 <= self.parallel_trials <= 256:
            raise TuneError(f"--parallel-trials must be between 1 and 256, got {self.parallel_trials}")
        if not 1 <= self.flights_per_step <= 256:
            raise TuneError(f"--flights-per-step must be between 1 and 256, got {self.flights_per_step}")
        if not (math.isfinite(self.excerpt_s) and self.excerpt_s >= 0.0):
            raise TuneError(f"--excerpt must be a number of seconds ≥ 0, got {self.excerpt_s}")
        if 0.0 < self.excerpt_s < 10.0:
            raise TuneError(f"--excerpt of {self.excerpt_s:g} s is too short to score a law (0 or ≥ 10 s)")
        for which in ("train", "heldout"):
            n = getattr(self, f"{which}_followers")
            if not 1 <= n <= 20:
                raise TuneError(f"--{which}-followers must be between 1 and 20, got {n}")
            try:
                bench.check_axes(
                    [self.controller],
                    [self.estimator],
                    getattr(self, f"{which}_missions"),
                    getattr(self, f"{which}_periods_s"),
                    getattr(self, f"{which}_losses"),
                    getattr(self, f"{which}_latencies_s"),
                    (),
                    n,
                )
            except bench.BenchError as exc:
                raise TuneError(f"{which} set: {exc}".replace("bench: ", "")) from None
        for which in ("train", "heldout"):
            spacing_m = getattr(self, f"{which}_spacing_m")
            if not (math.isfinite(spacing_m) and spacing_m > self.objective.min_separation_m):
                raise TuneError(
                    f"--{which}-spacing must be more than --min-separation "
                    f"({self.objective.min_separation_m:g} m), got {spacing_m:g}"
                )

    def describe(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["objective"] = {
            "kind": self.objective.kind,
            "weights": dict(self.objective.weights),
            "min_separation_m": self.objective.min_separation_m,
        }
        return json.loads(json.dumps(d))  # tuples → lists, as read back
