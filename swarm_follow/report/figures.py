"""The report's figures (matplotlib, the Agg canvas, no pyplot state): slot error, plan view, altitude,
velocity, packets; and the comparison of several runs (the thesis' figure 4.1)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Literal

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from swarm_follow.report.data import FloatArray, FollowerTrack, RunData, as_run_data, float_col

PLOT_NAMES = ("slot_error", "plan_view", "altitude", "velocity", "packets")
"""The report's figures, in page order (file ``<name>.png``)."""
MASTER_COLOR = "black"
DPI = 110


def _shade_mission(ax: Axes, data: RunData) -> None:
    if data.mission_s is not None:
        ax.axvspan(data.mission_s[0], data.mission_s[1], color="0.85", alpha=0.6, lw=0, label="mission phase")


def _decorate(
    ax: Axes, xlabel: str, ylabel: str, title: str, *, legend: Literal["best", "upper right"]
) -> None:
    """Axis labels, title, a light grid and a small legend at ``legend``."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(loc=legend, fontsize="small")


def _colors(n: int) -> list[str]:
    return [f"C{i % 10}" for i in range(n)]


def plot_slot_error(run: str | Path | RunData) -> Figure:
    """Slot error (3-D, against the master's truth) versus time, one line per follower."""
    data = as_run_data(run)
    fig = Figure(figsize=(9, 4.5), layout="constrained")
    ax = fig.add_subplot()
    _shade_mission(ax, data)
    for color, (name, f) in zip(_colors(len(data.followers)), data.followers.items(), strict=True):
        rms = data.summary.get(name, {}).get("rms_error_m")
        label = f"follower {name}" + (
            f" (RMS {rms:.2f} m)" if isinstance(rms, int | float) and math.isfinite(rms) else ""
        )
        ax.plot(f.t_s, f.error_m, color=color, lw=1.4, label=label)
    ax.set_ylim(bottom=0.0)
    _decorate(
        ax,
        "time (s)",
        "slot error (m)",
        "Slot error against the master's true position and heading",
        legend="upper right",
    )
    return fig


def plot_plan_view(run: str | Path | RunData) -> Figure:
    """Plan view: master track, each follower's track and its ideal slot track (east right, north up)."""
    data = as_run_data(run)
    fig = Figure(figsize=(8, 8), layout="constrained")
    ax = fig.add_subplot()
    mp = data.master_ned_m
    ax.plot(mp[:, 1], mp[:, 0], color=MASTER_COLOR, lw=1.8, label="master")
    ax.scatter(mp[:1, 1], mp[:1, 0], color=MASTER_COLOR, marker="o", s=25, zorder=3)
    for color, (name, f) in zip(_colors(len(data.followers)), data.followers.items(), strict=True):
        ax.plot(f.ned_m[:, 1], f.ned_m[:, 0], color=color, lw=1.4, label=f"follower {name}")
        ax.plot(f.slot_ned_m[:, 1], f.slot_ned_m[:, 0], color=color, lw=1.0, ls="--", alpha=0.8,
                label=f"slot {name} (ideal)")  # fmt: skip
        if len(f.ned_m):
            ax.scatter(f.ned_m[:1, 1], f.ned_m[:1, 0], color=color, marker="o", s=20, zorder=3)
    ax.set_aspect("equal", adjustable="datalim")
    _decorate(
        ax, "east (m)", "north (m)", "Plan view: tracks and ideal slot tracks (o = start)", legend="best"
    )
    return fig


def plot_altitude(run: str | Path | RunData) -> Figure:
    """Altitude above home versus time, master and followers."""
    data = as_run_data(run)
    fig = Figure(figsize=(9, 4), layout="constrained")
    ax = fig.add_subplot()
    _shade_mission(ax, data)
    ax.plot(data.master_t_s, float_col(data.master, "alt_rel_m"), color=MASTER_COLOR, lw=1.6, label="master")
    for color, (name, f) in zip(_colors(len(data.followers)), data.followers.items(), strict=True):
        ax.plot(f.t_s, f.column("alt_rel_m"), color=color, lw=1.2, label=f"follower {name}")
    _decorate(ax, "time (s)", "altitude above home (m)", "Altitude", legend="best")
    return fig


_AXES = (("n", "north"), ("e", "east"), ("d", "down"))


def plot_velocity(run: str | Path | RunData) -> Figure:
    """Commanded (dashed) versus actual (solid) velocity of each follower: north, east and down."""
    data = as_run_data(run)
    fig = Figure(figsize=(9, 7.5), layout="constrained")
    axes = fig.subplots(3, 1, sharex=True)
    colors = _colors(len(data.followers))
    for ax, (k, word) in zip(axes, _AXES, strict=True):
        _shade_mission(ax, data)
        for color, (name, f) in zip(colors, data.followers.items(), strict=True):
            ax.plot(f.t_s, f.column(f"vel_{k}_m_s"), color=color, lw=1.2, label=f"{name} actual")
            cmd = f.column(f"cmd_vel_{k}_m_s")
            if np.isfinite(cmd).any():
                ax.plot(f.t_s, cmd, color=color, lw=1.0, ls="--", label=f"{name} commanded")
        ax.set_ylabel(f"velocity {word} (m/s)")
        ax.grid(True, alpha=0.3)
    axes[0].set_title("Followers: commanded (dashed) vs actual (solid) velocity")
    axes[0].legend(loc="upper right", fontsize="small", ncol=2)
    axes[-1].set_xlabel("time (s)")
    return fig


def _loss_counter(f: FollowerTrack) -> tuple[str, FloatArray] | None:
    for name in ("packets_lost", "packets_rejected"):
        values = f.column(name)
        if np.isfinite(values).any():
            return name.removeprefix("packets_"), values
    return None


def plot_packets(run: str | Path | RunData) -> Figure:
    """Master packet age at each follower tick (top) and lost, else rejected, packets (bottom)."""
    data = as_run_data(run)
    fig = Figure(figsize=(9, 6), layout="constrained")
    top, bottom = fig.subplots(2, 1, sharex=True)
    for ax in (top, bottom):
        _shade_mission(ax, data)
    for color, (name, f) in zip(_colors(len(data.followers)), data.followers.items(), strict=True):
        top.plot(f.t_s, f.column("master_age_s"), color=color, lw=1.0, label=f"follower {name}")
        counter = _loss_counter(f)
        if counter is not None:
            bottom.plot(f.t_s, counter[1], color=color, lw=1.2, label=f"follower {name}: {counter[0]}")
    period = data.settings.get("period_s")
    if isinstance(period, int | float) and period > 0:
        top.axhline(float(period), color="0.4", ls=":", lw=1.0, label=f"broadcast period {period} s")
    top.set_ylabel("master packet age (s)")
    top.set_title("Master packets at the followers")
    top.grid(True, alpha=0.3)
    top.legend(loc="upper right", fontsize="small")
    bottom.set_ylabel("packets lost / rejected (cumulative)")
    bottom.set_xlabel("time (s)")
    bottom.grid(True, alpha=0.3)
    if bottom.get_lines():
        bottom.legend(loc="upper left", fontsize="small")
    return fig


PLOTTERS = {
    "slot_error": plot_slot_error,
    "plan_view": plot_plan_view,
    "altitude": plot_altitude,
    "velocity": plot_velocity,
    "packets": plot_packets,
}


def unique_labels(runs: Sequence[RunData]) -> list[str]:
    labels = [r.label for r in runs]
    return [f"{lab} [{i + 1}]" if labels.count(lab) > 1 else lab for i, lab in enumerate(labels)]


def plot_compare(runs: Sequence[str | Path | RunData]) -> Figure:
    """Slot error versus time since each run's mission start, every follower of every run (figure 4.1).

    Only mission-phase samples are drawn (the whole log for a run without a mission phase, from its start).
    """
    datas = [as_run_data(r) for r in runs]
    fig = Figure(figsize=(10, 5), layout="constrained")
    ax = fig.add_subplot()
    for i, (data, label) in enumerate(zip(datas, unique_labels(datas), strict=True)):
        start_s = data.mission_s[0] if data.mission_s is not None else 0.0
        for j, (name, f) in enumerate(data.followers.items()):
            mask = f.mission_mask(data.mission_s)
            style = ("-", "--", ":", "-.")[j % 4]
            ax.plot(f.t_s[mask] - start_s, f.error_m[mask], color=f"C{i % 10}", ls=style, lw=1.3,
                    label=f"{label} · follower {name}")  # fmt: skip
    ax.set_ylim(bottom=0.0)
    _decorate(
        ax,
        "time since mission start (s)",
        "slot error (m)",
        "Slot error, runs compared",
        legend="upper right",
    )
    return fig
