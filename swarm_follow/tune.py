"""``swarm-follow tune``: a law's gains chosen by Optuna on training flights, checked on held-out ones.

The search
----------
The parameters searched and their ranges are the law's, declared in the registry
(:data:`swarm_follow.core.controllers.TUNING_RANGES`). A **trial** is one set of parameters; it flies every
**training** flight (missions × periods × losses × latencies, ``followers`` followers) one after another
and scores each one (:class:`Objective`: the worst follower's slot RMS, p95 or max error, or a weighted
mix). Its value is the mean score over the training flights. Before flying, the gains' python-control
margins (:func:`law_margins`, the loop model of :mod:`swarm_follow.design`) are checked: a closed loop
that is unstable, or has less than ``MIN_GAIN_MARGIN_DB`` (6 dB) of gain or ``MIN_PHASE_MARGIN_DEG``
(30°) of phase margin, is **rejected** without a flight. After every step (``flights_per_step``
flights) the running mean is reported to Optuna's pruner (a percentile pruner: a trial worse than the
best quarter of the completed ones at the same step stops there), and a flight whose smallest
separation falls below ``min_separation_m`` makes the trial infeasible (a constraint of the TPE
sampler) and stops it; so does a failed flight.
The first trial of a new study flies the law's current defaults, so the search starts from them (and
their training figures are that trial's).

Training flights are mission **excerpts** (the first ``excerpt_s`` seconds of a pilot track, then a 2 s
ramp to a hover) flown with a low take-off (10 m), at a short spacing (``TRAIN_SPACING_M``) and cut
``PREAMBLE_ALLOWANCE_S`` after the excerpt's planned end: the take-off, the join and the landing, which the metrics never see, are most of a full
flight's simulated time. A flight whose mission had not ended by then (a follower that never joined
holds the master in its formation phase) counts as failed.

Parallel and deterministic
--------------------------
Trials are asked in batches of ``parallel_trials``; the batch's live trials fly their next
``flights_per_step`` training flights together on the executor (:mod:`swarm_follow.executors`: local processes or Ray), the results are
reported in trial order, and the batch is told when it is done. So the study depends only on its
settings and seed, never on which executor ran it or which flight finished first: a fixed seed gives the
same best trial locally and on Ray. ``parallel_trials`` (default 4) and ``flights_per_step`` (default 2:
a trial left alone in its batch still keeps two workers busy) are part of the study's settings; the number
of workers is not. The pruner judges a trial after each step.

Held-out set and outputs
------------------------
The best feasible trial's parameters and the law's defaults then fly the **held-out** set (by default
other missions, whole, at other periods and losses: flights the search never saw), and the defaults the
training set too. ``out_dir`` gets ``study.db`` (Optuna's SQLite storage: an interrupted tune continues
from it; trials cut by the interruption are marked failed and flown again), ``tune.json`` (the settings,
so a resumed study must be the same study), ``trials.csv``, ``flights.csv`` (the evaluation flights),
``best.json`` and ``report.md``. ``best.json``'s ``params`` are the whole searched set (name → value):
``swarm-follow run --controller-params best.json`` flies them.

Figures of a set of flights (:func:`set_figures`): ``rms_error_m`` and ``p95_error_m`` are the means over
the flights of each flight's worst follower's value, ``max_error_m`` the largest over the flights.

Optuna and Ray are optional (``pip install -e '.[tune]'``); this module imports Optuna only when a study
runs and Ray only through the ray executor.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import sys
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from swarm_follow import bench, executors, missions, runlog, runner
from swarm_follow.core import controllers

__all__ = [
    "DEFAULT_HELDOUT_LOSSES",
    "DEFAULT_HELDOUT_MISSIONS",
    "DEFAULT_HELDOUT_PERIODS_S",
    "DEFAULT_TRAIN_LOSSES",
    "DEFAULT_TRAIN_MISSIONS",
    "DEFAULT_TRAIN_PERIODS_S",
    "Objective",
    "TuneConfig",
    "TuneError",
    "TuneFlight",
    "fly_tune_flight",
    "law_margins",
    "mission_excerpt",
    "run_tune",
    "set_figures",
]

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


# ============================================================================================ settings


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
                bench._check_axes(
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


# ============================================================================================ flights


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
        return bench._empty_outcome(spec, "failed", bench.describe_exception(exc), time.perf_counter() - started_s).row  # fmt: skip
    if not _mission_done(result.master):
        row = bench._empty_outcome(spec, "failed", f"mission not over after {limit_s:.0f} s simulated").row
        row["wall_time_s"] = result.wall_time_s
        return row
    codes = {k: c for k, c in result.exit_codes.items() if c != runner.EXIT_TIME_LIMIT}
    return bench.outcome_from_logs(
        spec,
        result.master,
        result.followers,
        result.summary,
        sim_time_s=result.sim_time_s,
        wall_time_s=result.wall_time_s,
        exit_codes=codes,
    ).row


def _flights(cfg: TuneConfig, which: str, params: Mapping[str, float], *, excerpt: bool) -> list[TuneFlight]:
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


# ============================================================================================ margins


def law_margins(
    controller: str, params: Mapping[str, float], sample_period_s: float
) -> dict[str, Any] | None:
    """python-control margins of a PID law's two axes (N/E on the horizontal model, D on the vertical),
    or None for a law without a PID loop. ``stable``: both closed loops stable, with at least
    ``MIN_GAIN_MARGIN_DB`` of gain and ``MIN_PHASE_MARGIN_DEG`` of phase margin."""
    if controller not in ("ffpid", "pid"):
        return None
    from swarm_follow import design

    law = controllers.make_controller(controller, None, **dict(params))
    out: dict[str, Any] = {"sample_period_s": sample_period_s}
    stable = True
    for axis, index, model in (("ne", 0, design.DEFAULT_MODEL_H), ("d", 2, design.DEFAULT_MODEL_V)):
        gains = design.AxisGains(
            kp=float(law.kp[index]),  # type: ignore[attr-defined]
            ki=float(law.ki[index]),  # type: ignore[attr-defined]
            kd=float(law.kd[index]),  # type: ignore[attr-defined]
        )
        m = design.loop_margins(gains, model, sample_period_s)
        ok = (
            m.stable and m.gain_margin_db >= MIN_GAIN_MARGIN_DB and m.phase_margin_deg >= MIN_PHASE_MARGIN_DEG
        )
        stable = stable and ok
        out[axis] = {
            "kp": gains.kp,
            "ki": gains.ki,
            "kd": gains.kd,
            "gain_margin_db": m.gain_margin_db,
            "phase_margin_deg": m.phase_margin_deg,
            "crossover_hz": m.crossover_hz,
            "stable": ok,
        }
    out["stable"] = stable
    return out


def _margin_period_s(cfg: TuneConfig) -> float:
    """The loop's sample period for the margins: the control tick for ``ffpid`` (it runs on the
    estimator's prediction), the slowest training broadcast period for ``pid`` (it samples on packets)."""
    from swarm_follow import design

    return max(cfg.train_periods_s) if cfg.controller == "pid" else design.DEFAULT_SAMPLE_PERIOD_S


def default_params(controller: str) -> dict[str, float]:
    """The law's current values of its searched parameters."""
    law = controllers.make_controller(controller)
    out: dict[str, float] = {}
    for name in controllers.param_ranges(controller):
        value = getattr(law, name, None)
        if value is None and name.endswith(("_ne", "_d")):
            gain, axis = name.rsplit("_", 1)
            value = getattr(law, gain)[0 if axis == "ne" else 2]
        if value is None:
            value = bench.effective_param(controller, {}, name)
        out[name] = float(value)
    return out


# ============================================================================================ the study


@dataclass
class _Live:
    trial: Any
    params: dict[str, float]
    scores: list[float] = field(default_factory=list)
    rows: list[dict[str, Any]] = field(default_factory=list)


class _Bar:
    """The progress bar: flights done / total (the total shrinks as trials stop early), the best."""

    def __init__(self, total: int, quiet: bool) -> None:
        from rich.console import Console
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

        self.progress = Progress(
            TextColumn("[bold]tune[/bold] {task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("flights"),
            TimeElapsedColumn(),
            console=Console(stderr=True, quiet=quiet),
        )
        self.task = self.progress.add_task("best –", total=total)
        self.total = total

    def __enter__(self) -> _Bar:
        self.progress.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        self.progress.__exit__(None, None, None)

    def advance(self, n: int = 1) -> None:
        self.progress.advance(self.task, n)

    def drop(self, n: int) -> None:
        self.total -= n
        self.progress.update(self.task, total=self.total)

    def best(self, trials_done: int, trials: int, best: float) -> None:
        text = f"best {best:.3f}" if math.isfinite(best) else "best –"
        description = f"trial {trials_done}/{trials}, {text}"
        self.progress.update(self.task, description=description)
        console = self.progress.console
        if not console.is_terminal and not console.quiet:  # a log file: one plain line per step
            done = int(self.progress.tasks[0].completed)
            console.print(f"tune: {description}, {done}/{self.total} flights", markup=False, highlight=False)


def _import_optuna() -> Any:
    try:
        import optuna
    except ImportError:
        raise TuneError("swarm-follow tune needs Optuna: pip install -e '.[tune]'") from None
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    return optuna


def _set_constraint(trial: Any, value: float) -> None:
    """The trial's separation constraint (> 0: infeasible), for the sampler and for :func:`best_trial`."""
    trial.set_user_attr("constraint", float(value))
    trial.set_constraint("separation", float(value))


def _decides_trials(setting: str) -> bool:
    """Whether a setting changes the trials (the number of trials and the held-out set do not: a study
    can be continued, or evaluated again on another held-out set)."""
    return setting != "trials" and not setting.startswith("heldout_")


def open_study(cfg: TuneConfig, out_dir: Path) -> Any:
    """The study in ``out_dir`` (created, or loaded to continue when its ``tune.json`` matches)."""
    optuna = _import_optuna()
    out_dir.mkdir(parents=True, exist_ok=True)
    config_path = out_dir / CONFIG_JSON
    described = cfg.describe()
    saved = {k: v for k, v in described.items() if _decides_trials(k)}
    if config_path.is_file():
        try:
            previous = json.loads(config_path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError):
            raise TuneError(f"{config_path}: unreadable; choose another --out") from None
        old = {k: v for k, v in previous.items() if _decides_trials(k)}
        if old != saved:
            changed = sorted(k for k in saved.keys() | old.keys() if saved.get(k) != old.get(k))
            raise TuneError(
                f"{out_dir} holds a different study (settings differ: {', '.join(changed)}); choose another --out"
            )
    runlog.RunFolder(out_dir).write_json(CONFIG_JSON, described)
    sampler = optuna.samplers.TPESampler(seed=cfg.seed)
    pruner = (
        optuna.pruners.PercentilePruner(PRUNE_PERCENTILE, n_startup_trials=5, n_warmup_steps=0)
        if cfg.prune
        else optuna.pruners.NopPruner()
    )
    study = optuna.create_study(
        storage=f"sqlite:///{(out_dir / STUDY_DB).resolve()}",
        study_name=STUDY_NAME,
        direction="minimize",
        sampler=sampler,
        pruner=pruner,
        load_if_exists=True,
    )
    state = optuna.trial.TrialState
    for t in study.get_trials(deepcopy=False, states=(state.RUNNING, state.WAITING)):
        if t.state == state.RUNNING:  # cut by an interruption: flown again
            study.tell(t.number, state=state.FAIL)
    if not study.trials:
        study.enqueue_trial(default_params(cfg.controller), user_attrs={"defaults": True})
    return study


def _distributions(cfg: TuneConfig) -> dict[str, Any]:
    optuna = _import_optuna()
    return {
        name: optuna.distributions.FloatDistribution(r.low, r.high, log=r.log)
        for name, r in controllers.param_ranges(cfg.controller).items()
    }


def _finished(study: Any) -> list[Any]:
    state = _import_optuna().trial.TrialState
    return [t for t in study.get_trials(deepcopy=False) if t.state in (state.COMPLETE, state.PRUNED)]


def best_trial(study: Any) -> Any | None:
    """The best feasible trial that flew every training flight (ties: the earliest)."""
    state = _import_optuna().trial.TrialState
    good = [
        t
        for t in study.get_trials(deepcopy=False, states=(state.COMPLETE,))
        if t.user_attrs.get("constraint", 1.0) <= 0.0 and t.value is not None and math.isfinite(t.value)
    ]
    return min(good, key=lambda t: (t.value, t.number)) if good else None


def _defaults_trial(study: Any, flights: int) -> Any | None:
    """The enqueued trial of the law's defaults, when it flew every one of the ``flights`` training flights."""
    state = _import_optuna().trial.TrialState
    for t in study.get_trials(deepcopy=False, states=(state.COMPLETE,)):
        train = t.user_attrs.get("train") or {}
        if t.user_attrs.get("defaults") and train.get("flights") == flights and train.get("failed") == 0:
            return t
    return None


def run_study(cfg: TuneConfig, study: Any, executor: executors.Executor, *, quiet: bool = False) -> None:
    """Fly trials until the study has ``cfg.trials`` finished ones (module docstring)."""
    optuna = _import_optuna()
    state = optuna.trial.TrialState
    dists = _distributions(cfg)
    template = _flights(cfg, "train", {}, excerpt=True)
    period_s = _margin_period_s(cfg)
    left = cfg.trials - len(_finished(study))
    best = best_trial(study)
    with _Bar(max(0, left) * len(template), quiet) as bar:
        bar.best(cfg.trials - left, cfg.trials, best.value if best else math.nan)
        while left > 0:
            batch = [study.ask(dists) for _ in range(min(cfg.parallel_trials, left))]
            live: list[_Live] = []
            for trial in batch:
                params = {k: float(v) for k, v in trial.params.items()}
                margins = law_margins(cfg.controller, params, period_s)
                trial.set_user_attr("margins", margins)
                if margins is not None and not margins["stable"]:
                    trial.set_user_attr("rejected", "unstable loop (python-control margins)")
                    _set_constraint(trial, 1.0)
                    study.tell(trial, PENALTY)
                    bar.drop(len(template))
                else:
                    live.append(_Live(trial, params))
            steps = [
                template[i : i + cfg.flights_per_step] for i in range(0, len(template), cfg.flights_per_step)
            ]
            flown = 0
            for step, group in enumerate(steps):
                if not live:
                    break
                flights = [
                    dataclasses.replace(base, spec=_with_params(cfg, base.spec, t.params))
                    for t in live
                    for base in group
                ]
                results = executors.map_ordered(executor, fly_tune_flight, flights)
                flown += len(group)
                remaining = len(template) - flown
                still: list[_Live] = []
                for k, t in enumerate(live):
                    verdict = _score_step(cfg, t, group, results[k * len(group) : (k + 1) * len(group)], bar)
                    if verdict is not None:  # failed, or too close: infeasible, stopped
                        value, violation, why = verdict
                        _tell(study, t, value, violation, why)
                        bar.drop(remaining)
                        continue
                    t.trial.report(float(np.mean(t.scores)), step)
                    if remaining and t.trial.should_prune():
                        _store(t)
                        study.tell(t.trial, state=state.PRUNED)
                        bar.drop(remaining)
                    elif not remaining:
                        _tell(study, t, float(np.mean(t.scores)), 0.0, None)
                    else:
                        still.append(t)
                live = still
                best = best_trial(study)
                bar.best(cfg.trials - left, cfg.trials, best.value if best else math.nan)
            left = cfg.trials - len(_finished(study))
            bar.best(cfg.trials - left, cfg.trials, best.value if best else math.nan)


def _score_step(
    cfg: TuneConfig, t: _Live, group: Sequence[TuneFlight], results: Sequence[Any], bar: _Bar
) -> tuple[float, float, str] | None:
    """Record a step's flights of one trial; ``(value, violation, why)`` when the trial must stop as
    infeasible (a failed flight, a separation below the constraint), else None."""
    stop: tuple[float, float, str] | None = None
    for base, row in zip(group, results, strict=True):
        bar.advance()
        if isinstance(row, BaseException):
            row = bench._empty_outcome(base.spec, "failed", bench.describe_exception(row)).row
        t.rows.append(row)
        score = cfg.objective.score(row) if row.get("status") == "ok" else math.nan
        if not math.isfinite(score):
            stop = stop or (PENALTY, 1.0, f"flight {base.label} failed: {row.get('message', '')}")
            continue
        t.scores.append(score)
        separation = float(row.get("min_separation_m", math.nan))
        if math.isfinite(separation) and separation < cfg.objective.min_separation_m:
            violation = cfg.objective.min_separation_m - separation
            stop = stop or (
                float(np.mean(t.scores)),
                violation,
                f"separation {separation:.1f} m in {base.label}",
            )
    return stop


def _with_params(cfg: TuneConfig, spec: bench.FlightSpec, params: Mapping[str, float]) -> bench.FlightSpec:
    return dataclasses.replace(spec, params=bench.normalize_params(cfg.controller, params))


def _store(t: _Live) -> None:
    t.trial.set_user_attr("train", set_figures(t.rows))
    t.trial.set_user_attr("flights_flown", len(t.rows))


def _tell(study: Any, t: _Live, value: float, constraint: float, why: str | None) -> None:
    _store(t)
    _set_constraint(t.trial, constraint)
    if why:
        t.trial.set_user_attr("rejected", why)
    study.tell(t.trial, value)


# ============================================================================================ outputs


def trials_table(study: Any) -> pd.DataFrame:
    rows = []
    for t in study.get_trials(deepcopy=False):
        train = t.user_attrs.get("train") or {}
        margins = t.user_attrs.get("margins") or {}
        rows.append(
            {
                "trial": t.number,
                "state": t.state.name.lower(),
                "value": t.value if t.value is not None else math.nan,
                "feasible": t.user_attrs.get("constraint", 1.0) <= 0.0,
                "flights_flown": t.user_attrs.get("flights_flown", 0),
                "rejected": t.user_attrs.get("rejected", ""),
                "stable": margins.get("stable", math.nan) if margins else math.nan,
                **{f"train_{k}": train.get(k, math.nan) for k in FIGURES},
                **{f"param_{k}": v for k, v in t.params.items()},
            }
        )
    return pd.DataFrame(rows)


def _fmt(v: Any, spec: str = ".3f") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    return format(v, spec) if isinstance(v, int | float) else str(v)


def report_markdown(best: Mapping[str, Any]) -> str:
    """``report.md``: train vs held-out, tuned vs defaults, the margins, the parameters."""
    cfg = best["config"]
    lines = [
        f"# swarm-follow tune: `{best['controller']}`",
        "",
        f"Objective: {best['objective']}; separation ≥ {cfg['objective']['min_separation_m']:g} m. "
        f"{best['study']['trials']} trials (seed {cfg['seed']}, {cfg['parallel_trials']} at a time): "
        f"{best['study']['complete']} complete, {best['study']['pruned']} pruned, "
        f"{best['study']['rejected']} rejected or infeasible. Best: trial {best['study']['best_trial']}"
        + (" (the law's defaults)" if best["study"]["best_is_defaults"] else "")
        + ".",
        "",
        f"Training set: {', '.join(cfg['train_missions'])} (first {cfg['excerpt_s']:g} s of each; 0 = whole) × "
        f"periods {', '.join(f'{p:g}' for p in cfg['train_periods_s'])} s × losses "
        f"{', '.join(f'{x:g}' for x in cfg['train_losses'])} × latencies "
        f"{', '.join(f'{x:g}' for x in cfg['train_latencies_s'])} s, {cfg['train_followers']} follower(s).",
        f"Held-out set: {', '.join(cfg['heldout_missions'])} (whole) × periods "
        f"{', '.join(f'{p:g}' for p in cfg['heldout_periods_s'])} s × losses "
        f"{', '.join(f'{x:g}' for x in cfg['heldout_losses'])} × latencies "
        f"{', '.join(f'{x:g}' for x in cfg['heldout_latencies_s'])} s, {cfg['heldout_followers']} follower(s).",
        "",
        "RMS and p95: mean over the set's flights of the worst follower's figure; max: the largest.",
        "",
        "| gains | set | RMS m | p95 m | max m | min sep m | flights (failed) |",
        "|---|---|---|---|---|---|---|",
    ]
    for who, key in (("tuned", "train"), ("defaults", "defaults_train"), ("tuned", "heldout"),
                     ("defaults", "defaults_heldout")):  # fmt: skip
        f = best[key]
        which = "training" if "train" in key else "held-out"
        lines.append(
            f"| {who} | {which} | {_fmt(f['rms_error_m'])} | {_fmt(f['p95_error_m'])} | "
            f"{_fmt(f['max_error_m'])} | {_fmt(f['min_separation_m'], '.1f')} | {f['flights']} ({f['failed']}) |"
        )
    verdict = best["verdict"]
    lines += ["", f"**{verdict}**", "", "## Parameters", "", "| parameter | tuned | default | range |",
              "|---|---|---|---|"]  # fmt: skip
    for name, value in best["params"].items():
        r = best["ranges"][name]
        lines.append(
            f"| `{name}` | {value:.4g} | {best['defaults'][name]:.4g} | {r['low']:g}..{r['high']:g}"
            + (" (log)" if r["log"] else "")
            + " |"
        )
    lines += ["", "## Loop margins (python-control, the design's loop model)", ""]
    if best["margins"] is None:
        lines.append("This law has no PID loop: no margins.")
    else:
        lines += ["| gains | axis | kp | ki | kd | gain margin dB | phase margin ° | crossover Hz | stable |",
                  "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
        for who, m in (("tuned", best["margins"]), ("defaults", best["defaults_margins"])):
            for axis in ("ne", "d"):
                a = m[axis]
                lines.append(
                    f"| {who} | {axis.upper()} | {a['kp']:.3f} | {a['ki']:.3f} | {a['kd']:.3f} | "
                    f"{_fmt(a['gain_margin_db'], '.1f')} | {_fmt(a['phase_margin_deg'], '.1f')} | "
                    f"{_fmt(a['crossover_hz'], '.3f')} | {'yes' if a['stable'] else 'no'} |"
                )
        lines.append(f"\nSample period of the loop model: {best['margins']['sample_period_s']:g} s.")
    lines += [
        "",
        f"Fly them: `swarm-follow run --controller {best['controller']} --controller-params best.json`.",
        "",
    ]
    return "\n".join(lines)


def _verdict(tuned: Mapping[str, float], defaults: Mapping[str, float], objective: Objective) -> str:
    t, d = objective.score(tuned), objective.score(defaults)
    if not (math.isfinite(t) and math.isfinite(d)):
        return "The held-out comparison is incomplete (a flight failed): keep the defaults."
    if t < d:
        return f"On the held-out set the tuned gains score {t:.3f} against the defaults' {d:.3f}: better."
    return (
        f"On the held-out set the tuned gains score {t:.3f} against the defaults' {d:.3f}: "
        "not better, keep the defaults."
    )


def evaluate(
    cfg: TuneConfig, study: Any, executor: executors.Executor, out_dir: Path, *, quiet: bool = False
) -> dict[str, Any]:
    """Fly the best trial and the defaults on the held-out set (the defaults on the training set too),
    write best.json, report.md, trials.csv and flights.csv, and return best.json's content."""
    optuna = _import_optuna()
    state = optuna.trial.TrialState
    trials_table(study).to_csv(out_dir / TRIALS_CSV, index=False)
    best = best_trial(study)
    if best is None:
        raise TuneError("no trial flew every training flight within the constraints: no best gains")
    params = {k: float(v) for k, v in best.params.items()}
    defaults = default_params(cfg.controller)
    groups = {
        "heldout": _flights(cfg, "heldout", params, excerpt=False),
        "defaults_heldout": _flights(cfg, "heldout", defaults, excerpt=False),
        "defaults_train": _flights(cfg, "train", defaults, excerpt=True),
    }
    if best.user_attrs.get("defaults"):
        groups["defaults_heldout"] = []  # the same flights as "heldout"
    flown = _defaults_trial(study, len(groups["defaults_train"]))  # it flew the training set already
    if flown is not None:
        groups["defaults_train"] = []
    flat = [(g, f) for g, flights in groups.items() for f in flights]
    if not quiet:
        print(f"tune: evaluating trial {best.number}: {len(flat)} flights", file=sys.stderr)
    results = executors.map_ordered(executor, fly_tune_flight, [f for _, f in flat])
    rows: dict[str, list[dict[str, Any]]] = {g: [] for g in groups}
    for (g, f), row in zip(flat, results, strict=True):
        if isinstance(row, BaseException):
            row = bench._empty_outcome(f.spec, "failed", bench.describe_exception(row)).row
        rows[g].append({"set": g, **row})
    if best.user_attrs.get("defaults"):
        rows["defaults_heldout"] = [{**r, "set": "defaults_heldout"} for r in rows["heldout"]]
    pd.DataFrame([r for g in rows.values() for r in g]).to_csv(out_dir / FLIGHTS_CSV, index=False)
    figures = {g: set_figures(r) for g, r in rows.items()}
    if flown is not None:
        figures["defaults_train"] = flown.user_attrs["train"]
    period_s = _margin_period_s(cfg)
    all_trials = study.get_trials(deepcopy=False)
    out = {
        "controller": cfg.controller,
        "params": params,
        "train": best.user_attrs.get("train"),
        "heldout": figures["heldout"],
        "defaults_heldout": figures["defaults_heldout"],
        "defaults_train": figures["defaults_train"],
        "defaults": defaults,
        "objective": cfg.objective.describe(),
        "objective_value": best.value,
        "margins": law_margins(cfg.controller, params, period_s),
        "defaults_margins": law_margins(cfg.controller, defaults, period_s),
        "ranges": {k: dataclasses.asdict(r) for k, r in controllers.param_ranges(cfg.controller).items()},
        "verdict": _verdict(figures["heldout"], figures["defaults_heldout"], cfg.objective),
        "study": {
            "trials": len(_finished(study)),
            "complete": sum(t.state == state.COMPLETE for t in all_trials),
            "pruned": sum(t.state == state.PRUNED for t in all_trials),
            "rejected": sum(
                t.state == state.COMPLETE and t.user_attrs.get("constraint", 1.0) > 0.0 for t in all_trials
            ),
            "flights_flown": int(sum(t.user_attrs.get("flights_flown", 0) for t in all_trials)),
            "best_trial": best.number,
            "best_is_defaults": bool(best.user_attrs.get("defaults")),
            "storage": STUDY_DB,
        },
        "config": cfg.describe(),
    }
    out = json.loads(json.dumps(out, default=_json_default).replace("NaN", "null"))
    runlog.RunFolder(out_dir).write_json(BEST_JSON, out)
    (out_dir / REPORT_MD).write_text(report_markdown(_nan_back(out)), encoding="utf-8")
    return out


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON: {type(value).__name__}")


def _nan_back(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _nan_back(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_nan_back(v) for v in value]
    return math.nan if value is None else value


def run_tune(
    cfg: TuneConfig,
    out_dir: Path | str,
    *,
    executor: str = "local",
    workers: int = 2,
    address: str | None = None,
    quiet: bool = False,
) -> dict[str, Any]:
    """``swarm-follow tune``: the study (continued if ``out_dir`` holds it), then the held-out flights and
    the outputs. TuneError / ExecutorError (one line) on bad settings."""
    cfg.validate()
    if not 1 <= workers <= 256:
        raise TuneError(f"--workers must be between 1 and 256, got {workers}")
    executors.make_executor(executor, workers, address, check_only=True)
    out = Path(out_dir)
    study = open_study(cfg, out)
    pool = executors.make_executor(executor, workers, address)
    try:
        started_s = time.perf_counter()
        run_study(cfg, study, pool, quiet=quiet)
        result = evaluate(cfg, study, pool, out, quiet=quiet)
        if not quiet:
            print(
                f"tune: {result['study']['trials']} trials, {result['study']['flights_flown']} training flights; "
                f"this run {time.perf_counter() - started_s:.0f} s; {result['verdict']}",
                file=sys.stderr,
            )
            print(f"results: {out / BEST_JSON}, {out / REPORT_MD}")
        return result
    finally:
        pool.close()


# ============================================================================================ scale


def _noop(x: int) -> int:
    return x


def measure_executors(flights: int = 6, excerpt_s: float = 15.0, seed: int = 0) -> list[dict[str, Any]]:
    """Flights per minute on a local pool of 1 and 2 workers and a local Ray of 2 (``flights`` training
    excerpts of the default sets, the same on each), and the Ray path's overhead per flight: a flight's
    round trip through Ray alone minus its own ``wall_time_s``, and an empty task's round trip. A
    benchmark: it prints and returns numbers, it asserts nothing."""
    cfg = TuneConfig(excerpt_s=excerpt_s, seed=seed)
    batch = _flights(cfg, "train", {}, excerpt=True)[:flights]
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


if __name__ == "__main__":  # pragma: no cover - python -m swarm_follow.tune: the scale figures
    measure_executors()
