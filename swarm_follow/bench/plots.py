"""The benchmark's figures in the thesis' style (error vs time, prediction-time sweeps, RMS vs period),
each written as a PNG with the CSV of the data behind it."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pandas as pd

from swarm_follow.bench.checks import prediction_sweep, reference_conditions, select_rows
from swarm_follow.bench.matrix import (
    DEFAULT_ESTIMATOR,
    FINE_PERIOD_S,
    PREDICTION_SWEEPS_S,
    REFERENCE_MISSION,
    THESIS_LAWS,
    THESIS_PERIOD_S,
)

__all__ = [
    "figure_error_vs_time",
    "figure_sweep",
    "write_plots",
]


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _decorate(ax: Any, xlabel: str, ylabel: str, title: str, which: str = "major") -> None:
    """Axis labels, title, a light grid (of the ``which`` ticks) and the legend."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, which=which, alpha=0.3)
    ax.legend()


def plot_mission(rows: pd.DataFrame) -> str:
    """The mission the figures show: the reference mission when flown, else the first one in the rows."""
    if rows.empty or "mission" not in rows:
        return REFERENCE_MISSION
    names = [str(m) for m in pd.unique(rows["mission"])]
    return REFERENCE_MISSION if REFERENCE_MISSION in names else names[0]


def error_vs_time_flights(rows: pd.DataFrame, period_s: float) -> pd.DataFrame:
    """One flight per law at the reference conditions and ``period_s``, with its primary estimator."""
    picked = []
    mission = plot_mission(rows)
    for law in pd.unique(rows["controller"]) if not rows.empty else []:
        est = "none" if law in THESIS_LAWS else DEFAULT_ESTIMATOR
        sel = select_rows(
            rows, controller=law, estimator=est, **reference_conditions(period_s=period_s, mission=mission)
        )
        if len(sel):
            picked.append(sel.iloc[0])
    return pd.DataFrame(picked)


def figure_error_vs_time(
    rows: pd.DataFrame, errors: pd.DataFrame, period_s: float
) -> tuple[Any, pd.DataFrame] | None:
    """Slot error vs time, one line per law (its primary estimator, first follower), thesis style; with
    the data plotted. None when no flight matches."""
    plt = _pyplot()
    picked = error_vs_time_flights(rows, period_s)
    if picked.empty or errors.empty:
        return None
    data = errors[errors["flight_id"].isin(picked["flight_id"])]
    if data.empty:
        return None
    fig, ax = plt.subplots(figsize=(9, 4.5))
    for _, r in picked.iterrows():
        d = data[data["flight_id"] == r["flight_id"]]
        d = d[d["follower"].astype(str) == str(d["follower"].iloc[0])] if len(d) else d
        if len(d):
            ax.plot(d["t_s"], d["error_m"], label=f"{r['controller']} ({r['estimator']})", linewidth=1.2)
    _decorate(
        ax,
        "time since mission start (s)",
        "slot error (m)",
        f"Slot error vs time, {plot_mission(rows)}, period {period_s:g} s",
    )
    fig.tight_layout()
    return fig, data


def figure_sweep(rows: pd.DataFrame, law: str) -> tuple[Any, pd.DataFrame] | None:
    """RMS and max slot error vs prediction time T for ``law`` at the thesis conditions (thesis figures
    3.1, 3.5, 3.9, 4.1). None with fewer than two values of T."""
    plt = _pyplot()
    sweep = prediction_sweep(rows, law, THESIS_PERIOD_S)
    if len(sweep) < 2:
        return None
    maxima = prediction_sweep(rows, law, THESIS_PERIOD_S, "max_error_m")
    table = pd.DataFrame(
        {
            "prediction_s": list(sweep),
            "rms_error_m": list(sweep.values()),
            "max_error_m": [maxima.get(t, math.nan) for t in sweep],
        }
    )
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(table["prediction_s"], table["rms_error_m"], "o-", label="RMS")
    ax.plot(table["prediction_s"], table["max_error_m"], "s--", label="max")
    _decorate(
        ax,
        "prediction time T (s)",
        "slot error (m)",
        f"{law}: error vs prediction time ({REFERENCE_MISSION}, period {THESIS_PERIOD_S:g} s)",
    )
    fig.tight_layout()
    return fig, table


def figure_rms_vs_period(rows: pd.DataFrame) -> tuple[Any, pd.DataFrame] | None:
    """RMS slot error vs broadcast period, one line per law (primary estimator, reference conditions)."""
    plt = _pyplot()
    curves = []
    mission = plot_mission(rows)
    for law in pd.unique(rows["controller"]) if not rows.empty else []:
        est = "none" if law in THESIS_LAWS else DEFAULT_ESTIMATOR
        sel = select_rows(
            rows, controller=law, **reference_conditions(estimator=est, mission=mission)
        ).sort_values("period_s")
        if len(sel) >= 2:
            curves.append(sel.assign(law=f"{law} ({est})")[["law", "period_s", "rms_error_m", "max_error_m"]])
    if not curves:
        return None
    fig, ax = plt.subplots(figsize=(6, 4))
    for c in curves:
        ax.plot(c["period_s"], c["rms_error_m"], "o-", label=c["law"].iloc[0])
    ax.set_xscale("log")
    ax.set_yscale("log")
    _decorate(
        ax,
        "broadcast period (s)",
        "RMS slot error (m)",
        f"RMS slot error vs period ({mission})",
        which="both",
    )
    fig.tight_layout()
    return fig, pd.concat(curves)


def write_plots(rows: pd.DataFrame, errors: pd.DataFrame, out_dir: Path) -> list[Path]:
    """The figures (PNG) and the data behind each (CSV of the same stem); returns the PNG paths:
    ``error_vs_time_p1.png`` and ``error_vs_time_p0.1.png`` (:func:`figure_error_vs_time`),
    ``sweep_<law>.png`` (:func:`figure_sweep`), ``rms_vs_period.png`` (:func:`figure_rms_vs_period`).
    A figure with nothing to show is not drawn."""
    plt = _pyplot()
    out_dir.mkdir(parents=True, exist_ok=True)
    figures: list[tuple[str, tuple[Any, pd.DataFrame] | None]] = [
        (f"error_vs_time_p{p:g}", figure_error_vs_time(rows, errors, p))
        for p in (THESIS_PERIOD_S, FINE_PERIOD_S)
    ]
    figures += [(f"sweep_{law}", figure_sweep(rows, law)) for law in PREDICTION_SWEEPS_S]
    figures.append(("rms_vs_period", figure_rms_vs_period(rows)))
    written: list[Path] = []
    for stem, made in figures:
        if made is None:
            continue
        fig, data = made
        fig.savefig(out_dir / f"{stem}.png", dpi=110)
        plt.close(fig)
        data.to_csv(out_dir / f"{stem}.csv", index=False, float_format="%.4g")
        written.append(out_dir / f"{stem}.png")
    return written
