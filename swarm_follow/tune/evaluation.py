"""The best trial and the law's defaults flown on the held-out set (:func:`evaluate`): best.json,
report.md, trials.csv, flights.csv; and :func:`run_tune`, the whole ``swarm-follow tune``."""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from swarm_follow import bench, executors, runlog
from swarm_follow.core import controllers
from swarm_follow.tune.config import (
    BEST_JSON,
    FLIGHTS_CSV,
    REPORT_MD,
    STUDY_DB,
    TRIALS_CSV,
    Objective,
    TuneConfig,
    TuneError,
)
from swarm_follow.tune.flights import fly_tune_flight, set_figures, set_flights
from swarm_follow.tune.margins import default_params, law_margins, margin_period_s
from swarm_follow.tune.report import report_markdown, trials_table
from swarm_follow.tune.study import (
    best_trial,
    defaults_trial,
    finished_trials,
    import_optuna,
    open_study,
    run_study,
)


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
    optuna = import_optuna()
    state = optuna.trial.TrialState
    trials_table(study).to_csv(out_dir / TRIALS_CSV, index=False)
    best = best_trial(study)
    if best is None:
        raise TuneError("no trial flew every training flight within the constraints: no best gains")
    params = {k: float(v) for k, v in best.params.items()}
    defaults = default_params(cfg.controller)
    groups = {
        "heldout": set_flights(cfg, "heldout", params, excerpt=False),
        "defaults_heldout": set_flights(cfg, "heldout", defaults, excerpt=False),
        "defaults_train": set_flights(cfg, "train", defaults, excerpt=True),
    }
    if best.user_attrs.get("defaults"):
        groups["defaults_heldout"] = []  # the same flights as "heldout"
    flown = defaults_trial(study, len(groups["defaults_train"]))  # it flew the training set already
    if flown is not None:
        groups["defaults_train"] = []
    flat = [(g, f) for g, flights in groups.items() for f in flights]
    if not quiet:
        print(f"tune: evaluating trial {best.number}: {len(flat)} flights", file=sys.stderr)
    results = executors.map_ordered(executor, fly_tune_flight, [f for _, f in flat])
    rows: dict[str, list[dict[str, Any]]] = {g: [] for g in groups}
    for (g, f), row in zip(flat, results, strict=True):
        if isinstance(row, BaseException):
            row = bench.empty_outcome(f.spec, "failed", bench.describe_exception(row)).row
        rows[g].append({"set": g, **row})
    if best.user_attrs.get("defaults"):
        rows["defaults_heldout"] = [{**r, "set": "defaults_heldout"} for r in rows["heldout"]]
    pd.DataFrame([r for g in rows.values() for r in g]).to_csv(out_dir / FLIGHTS_CSV, index=False)
    figures = {g: set_figures(r) for g, r in rows.items()}
    if flown is not None:
        figures["defaults_train"] = flown.user_attrs["train"]
    period_s = margin_period_s(cfg)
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
            "trials": len(finished_trials(study)),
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
