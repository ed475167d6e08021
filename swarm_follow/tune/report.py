"""The study's tables: trials.csv (:func:`trials_table`) and report.md (:func:`report_markdown`)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import pandas as pd

from swarm_follow.tune.config import FIGURES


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
