"""The Optuna study: opened or resumed from its folder (:func:`open_study`), and flown in batches of
trials, step by step, with pruning and the separation constraint (:func:`run_study`).

A batch's trials are asked together, fly their steps together, and are told in trial order when the
batch is done (a trial stopped early, pruned or infeasible, stops flying but is told with the others).
What a batch asks and how its trials are judged depend only on the study's seed and its finished
history, never on how many processes the study took:

* **The sampler.** Before each batch the study gets a fresh ``TPESampler`` seeded from the study's seed
  and the number of finished (complete or pruned) trials (:func:`batch_seed`, a SHA-256 of both), so the
  random start-up trials and TPE's candidates are drawn from the same random state whether the study
  ran in one process or was interrupted and resumed. (Optuna 5.1's TPE, multivariate and with
  ``constant_liar`` by default, reads only complete and pruned trials, plus the running ones as
  constant liars: the batch's earlier trials while it asks; never failed ones. It orders them by
  trial number but uses no number otherwise, so failed trials in between change nothing; its
  start-up count, before which its inner ``RandomSampler`` draws, is of complete and pruned trials.
  The first trial of a new study is the law's defaults, enqueued: no draw.)
* **The pruner.** Optuna's ``PercentilePruner`` compares a trial's last reported step with the
  complete trials' values at that step, and counts complete trials for its ``n_startup_trials``
  (pruned and failed ones are not read; trial numbers not at all). A batch's trials are told only
  when the batch ends, so every judgment in a batch sees the same complete trials: the earlier
  batches' and the batch's margin rejections (told before any flight).
* **An interruption.** The trials it cut stay running in the storage, with their parameters and the
  steps they reported; :func:`run_study` flies them again first, under their own numbers, as the
  batch they were (a step already reported is not reported again, and the pruner, which then judges
  the trial's last reported step, is asked again only from that step on). So a resumed study asks,
  flies and tells the same trials as an uninterrupted one, unless the interruption fell while a
  batch was being told (milliseconds), or the study was continued to more trials from a number of
  trials that was not a multiple of ``parallel_trials`` (the last batch was then a smaller one).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from swarm_follow import bench, executors, runlog
from swarm_follow.core import controllers
from swarm_follow.tune.config import (
    CONFIG_JSON,
    PENALTY,
    PRUNE_PERCENTILE,
    STUDY_DB,
    STUDY_NAME,
    TuneConfig,
    TuneError,
)
from swarm_follow.tune.flights import TuneFlight, fly_tune_flight, set_figures, set_flights
from swarm_follow.tune.margins import default_params, law_margins, margin_period_s


@dataclass
class _Live:
    trial: Any
    params: dict[str, float]
    scores: list[float] = field(default_factory=list)
    rows: list[dict[str, Any]] = field(default_factory=list)
    reported: int = -1
    """The last step this trial had reported before an interruption cut it (-1: none)."""
    verdict: tuple[Any, ...] | None = None
    """How the trial ends, told when its batch is done: ``("pruned",)`` or ``("value", value,
    violation, why)``."""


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


def import_optuna() -> Any:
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
    optuna = import_optuna()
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
    pruner = (
        optuna.pruners.PercentilePruner(PRUNE_PERCENTILE, n_startup_trials=5, n_warmup_steps=0)
        if cfg.prune
        else optuna.pruners.NopPruner()
    )
    study = optuna.create_study(
        storage=f"sqlite:///{(out_dir / STUDY_DB).resolve()}",
        study_name=STUDY_NAME,
        direction="minimize",
        sampler=batch_sampler(cfg, 0),  # replaced before each batch (run_study)
        pruner=pruner,
        load_if_exists=True,
    )
    # Trials cut by an interruption stay running: run_study flies them again first.
    if not study.trials:
        study.enqueue_trial(default_params(cfg.controller), user_attrs={"defaults": True})
    return study


def batch_seed(seed: int, finished: int) -> int:
    """The sampler's seed for the batch asked after ``finished`` finished trials of a study seeded
    ``seed`` (a stable hash of both, not Python's per-process ``hash``)."""
    digest = hashlib.sha256(f"swarm-follow tune {seed} {finished}".encode()).digest()
    return int.from_bytes(digest[:4], "big")


def batch_sampler(cfg: TuneConfig, finished: int) -> Any:
    """A fresh TPE sampler for the batch asked after ``finished`` finished trials."""
    return import_optuna().samplers.TPESampler(seed=batch_seed(cfg.seed, finished))


def cut_trials(study: Any) -> list[Any]:
    """The trials an interruption cut (running in the storage, by number): the next batch to fly."""
    state = import_optuna().trial.TrialState
    return sorted(study.get_trials(deepcopy=False, states=(state.RUNNING,)), key=lambda t: t.number)


def _distributions(cfg: TuneConfig) -> dict[str, Any]:
    optuna = import_optuna()
    return {
        name: optuna.distributions.FloatDistribution(r.low, r.high, log=r.log)
        for name, r in controllers.param_ranges(cfg.controller).items()
    }


def finished_trials(study: Any) -> list[Any]:
    state = import_optuna().trial.TrialState
    return [t for t in study.get_trials(deepcopy=False) if t.state in (state.COMPLETE, state.PRUNED)]


def best_trial(study: Any) -> Any | None:
    """The best feasible trial that flew every training flight (ties: the earliest). Failed trials
    are not read, so they change neither the best nor, in a tie, which trial is the earliest."""
    state = import_optuna().trial.TrialState
    good = [
        t
        for t in study.get_trials(deepcopy=False, states=(state.COMPLETE,))
        if t.user_attrs.get("constraint", 1.0) <= 0.0 and t.value is not None and math.isfinite(t.value)
    ]
    return min(good, key=lambda t: (t.value, t.number)) if good else None


def defaults_trial(study: Any, flights: int) -> Any | None:
    """The enqueued trial of the law's defaults, when it flew every one of the ``flights`` training flights."""
    state = import_optuna().trial.TrialState
    for t in study.get_trials(deepcopy=False, states=(state.COMPLETE,)):
        train = t.user_attrs.get("train") or {}
        if t.user_attrs.get("defaults") and train.get("flights") == flights and train.get("failed") == 0:
            return t
    return None


def run_study(cfg: TuneConfig, study: Any, executor: executors.Executor, *, quiet: bool = False) -> None:
    """Fly trials until the study has ``cfg.trials`` finished ones (docs/design/tune.md)."""
    optuna = import_optuna()
    state = optuna.trial.TrialState
    dists = _distributions(cfg)
    template = set_flights(cfg, "train", {}, excerpt=True)
    period_s = margin_period_s(cfg)
    left = cfg.trials - len(finished_trials(study))
    best = best_trial(study)
    with _Bar(max(0, left) * len(template), quiet) as bar:
        bar.best(cfg.trials - left, cfg.trials, best.value if best else math.nan)
        while left > 0:
            cut = cut_trials(study)
            if cut:  # the batch an interruption cut, whole (its trials hold their parameters)
                batch = [optuna.trial.Trial(study, t._trial_id) for t in cut]
                reported = [max(t.intermediate_values, default=-1) for t in cut]
            else:
                study.sampler = batch_sampler(cfg, len(finished_trials(study)))
                batch = [study.ask(dists) for _ in range(min(cfg.parallel_trials, left))]
                reported = [-1] * len(batch)
            live: list[_Live] = []
            for trial, last in zip(batch, reported, strict=True):
                params = {k: float(v) for k, v in trial.params.items()}
                margins = law_margins(cfg.controller, params, period_s)
                trial.set_user_attr("margins", margins)
                if margins is not None and not margins["stable"]:
                    trial.set_user_attr("rejected", "unstable loop (python-control margins)")
                    _set_constraint(trial, 1.0)
                    study.tell(trial, PENALTY)
                    bar.drop(len(template))
                else:
                    live.append(_Live(trial, params, reported=last))
            batch_live = list(live)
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
                        t.verdict = ("value", *verdict)
                        bar.drop(remaining)
                        continue
                    if step > t.reported:  # (a step reported before an interruption holds its value)
                        t.trial.report(float(np.mean(t.scores)), step)
                    # Before its last reported step, a resumed trial is known to have gone on.
                    if remaining and step >= t.reported and t.trial.should_prune():
                        t.verdict = ("pruned",)
                        bar.drop(remaining)
                    elif not remaining:
                        t.verdict = ("value", float(np.mean(t.scores)), 0.0, None)
                    else:
                        still.append(t)
                live = still
            for t in batch_live:  # told together, in trial order: the pruner saw none of them
                if t.verdict == ("pruned",):
                    _store(t)
                    study.tell(t.trial, state=state.PRUNED)
                elif t.verdict is not None:
                    _tell(study, t, *t.verdict[1:])
            best = best_trial(study)
            left = cfg.trials - len(finished_trials(study))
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
            row = bench.empty_outcome(base.spec, "failed", bench.describe_exception(row)).row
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
