"""``swarm-follow report RUN_DIR``: plots, a one-page report and a KML file from a run folder.

What it draws (one PNG each, matplotlib with the Agg canvas, no pyplot state):

* ``slot_error.png``: each follower's **slot error** against the master's *truth* versus time, with the
  master's mission phase shaded (the phase the summary's metrics cover);
* ``plan_view.png``: the plan view (east right, north up, equal scale) of the master's track, each
  follower's track and its **ideal slot track**, as the thesis' figures 2.9, 3.10 and 4.2;
* ``altitude.png``: altitude above home of every vehicle;
* ``velocity.png``: each follower's commanded versus actual velocity, north, east and down;
* ``packets.png``: age of the follower's latest master packet, and its lost (or, where losses are not
  logged, rejected) packets, cumulative;

``report.html`` (self-contained: the PNGs inline as base64) and ``report.md`` (links to the PNGs) show them
with the summary table, and ``tracks.kml`` (:mod:`swarm_follow.kml`) holds every track for Google Earth.
:func:`compare_runs` overlays several runs' slot error against time since each run's mission start (the
thesis' figure 4.1).

Frames and the ideal slot
-------------------------
Each node logs NED in its own local frame, so every log is first re-expressed about the master's first fix
from its lat/lon (:func:`swarm_follow.runner.common_frame`). The ideal slot of a follower at its sample
time ``t`` is the master's true pose interpolated at ``t`` (:func:`swarm_follow.core.metrics.interpolate_pose`)
plus the follower's logged body offset rotated by the master's true heading
(:func:`swarm_follow.core.metrics.slot_position_ned_m`); the slot error is the 3-D distance to it, the same
definition as the run summary's (``rms_error_m`` over the mission phase). Times in the plots are seconds
since the master's first log row (since the mission start in :func:`compare_runs`).

The summary table comes from ``summary.json`` when it holds follower metrics, else it is computed with
:func:`swarm_follow.runlog.summarize_run`. Every bad folder raises :class:`ReportError` (a ``ValueError``)
with one line naming the folder and what is missing.
"""

from __future__ import annotations

import base64
import html
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from swarm_follow import kml, runlog
from swarm_follow.core import metrics
from swarm_follow.core.geo import LocalFrame

FloatArray = npt.NDArray[np.float64]

PLOT_NAMES = ("slot_error", "plan_view", "altitude", "velocity", "packets")
"""The report's figures, in page order (file ``<name>.png``)."""
MASTER_COLOR = "black"
DPI = 110


class ReportError(ValueError):
    """A run folder that cannot be reported on (one line naming the folder and what is wrong)."""


# -------------------------------------------------------------------------------------------- the data


@dataclass
class FollowerTrack:
    """One follower's log in the common frame, with its ideal slot track and slot error."""

    name: str
    log: pd.DataFrame
    """The follower's log (sorted by ``t_s``; NED in the common frame)."""
    t_s: FloatArray
    """Seconds since the run's start (:attr:`RunData.t0_s`)."""
    ned_m: FloatArray
    """(M, 3) position."""
    slot_ned_m: FloatArray
    """(M, 3) the ideal slot from the master's truth (NaN where the master's log does not cover ``t``)."""
    error_m: FloatArray
    """3-D slot error (M,)."""
    error_h_m: FloatArray
    """Horizontal slot error (M,)."""

    def column(self, name: str) -> FloatArray:
        """A numeric column of the log (all NaN when absent)."""
        return _col(self.log, name)

    def mission_mask(self, mission_s: tuple[float, float] | None) -> npt.NDArray[np.bool_]:
        """Samples within the master's mission phase (all, when the run has none)."""
        if mission_s is None:
            return np.ones(self.t_s.size, dtype=bool)
        return metrics.phase_mask(self.t_s, mission_s[0], mission_s[1])


@dataclass
class RunData:
    """A run folder prepared for plotting (:func:`prepare_run`)."""

    directory: Path
    run: runlog.Run
    """The logs in the common frame."""
    frame: LocalFrame
    """The common frame: about the master's first fix, height 0 = home."""
    t0_s: float
    """``t_s`` of the master's first row: time zero of the plots."""
    master: pd.DataFrame
    master_t_s: FloatArray
    master_ned_m: FloatArray
    mission_s: tuple[float, float] | None
    """The master's mission phase, seconds since ``t0_s``."""
    followers: dict[str, FollowerTrack]
    summary: dict[str, dict[str, Any]]
    """Per-follower metrics (summary.json's, or computed)."""
    settings: dict[str, Any] = field(default_factory=dict)
    """The run's settings from summary.json (empty when unknown)."""

    @property
    def home_alt_m(self) -> float | None:
        """Home altitude above mean sea level, when the settings record it (``home = [lat, lon, alt, hdg]``)."""
        home = self.settings.get("home")
        if isinstance(home, list | tuple) and len(home) >= 3:
            return kml.finite_or_none(home[2])
        return None

    @property
    def label(self) -> str:
        """A short name of the run for legends: folder name, and the controller and period if known."""
        parts = [self.directory.name or str(self.directory)]
        extra = [str(self.settings[k]) for k in ("controller",) if self.settings.get(k)]
        if self.settings.get("period_s") is not None:
            extra.append(f"{self.settings['period_s']} s")
        if extra:
            parts.append(f"({', '.join(extra)})")
        return " ".join(parts)


def _col(df: pd.DataFrame, name: str) -> FloatArray:
    if name in df:
        return np.asarray(pd.to_numeric(df[name], errors="coerce").to_numpy(dtype=float), dtype=np.float64)
    return np.full(len(df), np.nan)


_NEEDED = ("t_s", "lat_deg", "lon_deg", "alt_rel_m", "north_m", "east_m")


def prepare_run(run_dir: str | Path) -> RunData:
    """Load a run folder, bring every log into the common frame, compute each follower's ideal slot track
    and slot error. Raises :class:`ReportError` for a folder without a usable ``master.csv``."""
    from swarm_follow import runner  # the runner imports the node stack; only needed here

    d = Path(run_dir)
    if not d.is_dir():
        raise ReportError(f"{d}: not a run folder (no such directory)")
    try:
        raw = runlog.load_run(d)
    except runlog.RunLogError as exc:
        raise ReportError(str(exc)) from None
    if raw.master is None:
        raise ReportError(f"{d}: not a run folder (no {runlog.MASTER_LOG})")
    for name, df in [("master", raw.master), *raw.followers.items()]:
        file = runlog.MASTER_LOG if name == "master" else runlog.follower_log_name(name)
        missing = [c for c in (*_NEEDED, *(("heading_rad",) if name == "master" else ())) if c not in df]
        if missing:
            raise ReportError(f"{d / file}: missing column(s) {', '.join(missing)}")
    if raw.master.empty or not np.isfinite(_col(raw.master, "lat_deg")).any():
        raise ReportError(f"{d / runlog.MASTER_LOG}: no position rows")
    master_raw = raw.master.dropna(subset=["lat_deg", "lon_deg"]).sort_values("t_s", kind="stable")
    run = runner.common_frame(
        runlog.Run(
            directory=d,
            master=master_raw.reset_index(drop=True),
            followers={
                k: v.dropna(subset=["lat_deg", "lon_deg"])
                .sort_values("t_s", kind="stable")
                .reset_index(drop=True)
                for k, v in raw.followers.items()
            },
            summary=raw.summary,
        )
    )
    assert run.master is not None
    m = run.master
    frame = LocalFrame(float(m["lat_deg"].iloc[0]), float(m["lon_deg"].iloc[0]), 0.0)
    mt_abs = _col(m, "t_s")
    t0_s = float(np.nanmin(mt_abs))
    mp = m[["north_m", "east_m", "down_m"]].to_numpy(dtype=float)
    mh = _col(m, "heading_rad")
    interval = run.mission_interval_s()
    mission_s = None if interval is None else (interval[0] - t0_s, interval[1] - t0_s)

    followers: dict[str, FollowerTrack] = {}
    for name, df in run.followers.items():
        ft_abs = _col(df, "t_s")
        fp = df[["north_m", "east_m", "down_m"]].to_numpy(dtype=float)
        body = np.column_stack([_col(df, "offset_right_m"), _col(df, "offset_forward_m")])
        down = np.nan_to_num(_col(df, "offset_down_m"), nan=0.0)
        pose, heading = metrics.interpolate_pose(mt_abs, mp, mh, ft_abs)
        slot = metrics.slot_position_ned_m(pose, heading, body, down) if len(df) else np.empty((0, 3))
        e = fp - slot
        followers[name] = FollowerTrack(
            name=name,
            log=df,
            t_s=ft_abs - t0_s,
            ned_m=fp,
            slot_ned_m=slot,
            error_m=np.linalg.norm(e, axis=1),
            error_h_m=np.linalg.norm(e[:, :2], axis=1),
        )

    summary_json = run.summary if isinstance(run.summary, dict) else {}
    settings = summary_json.get("settings") if isinstance(summary_json.get("settings"), dict) else {}
    per_follower = summary_json.get("followers")
    if not (isinstance(per_follower, dict) and per_follower):
        try:
            per_follower = runlog.summarize_run(run)
        except runlog.RunLogError:
            per_follower = {}
    return RunData(
        directory=d,
        run=run,
        frame=frame,
        t0_s=t0_s,
        master=m,
        master_t_s=mt_abs - t0_s,
        master_ned_m=mp,
        mission_s=mission_s,
        followers=followers,
        summary=per_follower,
        settings=dict(settings or {}),
    )


def _as_data(run: str | Path | RunData) -> RunData:
    return run if isinstance(run, RunData) else prepare_run(run)


# -------------------------------------------------------------------------------------------- figures


def _shade_mission(ax: Axes, data: RunData) -> None:
    if data.mission_s is not None:
        ax.axvspan(data.mission_s[0], data.mission_s[1], color="0.85", alpha=0.6, lw=0, label="mission phase")


def _colors(n: int) -> list[str]:
    return [f"C{i % 10}" for i in range(n)]


def plot_slot_error(run: str | Path | RunData) -> Figure:
    """Slot error (3-D, against the master's truth) versus time, one line per follower."""
    data = _as_data(run)
    fig = Figure(figsize=(9, 4.5), layout="constrained")
    ax = fig.add_subplot()
    _shade_mission(ax, data)
    for color, (name, f) in zip(_colors(len(data.followers)), data.followers.items(), strict=True):
        rms = data.summary.get(name, {}).get("rms_error_m")
        label = f"follower {name}" + (
            f" (RMS {rms:.2f} m)" if isinstance(rms, int | float) and math.isfinite(rms) else ""
        )
        ax.plot(f.t_s, f.error_m, color=color, lw=1.4, label=label)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("slot error (m)")
    ax.set_title("Slot error against the master's true position and heading")
    ax.set_ylim(bottom=0.0)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper right", fontsize="small")
    return fig


def plot_plan_view(run: str | Path | RunData) -> Figure:
    """Plan view: master track, each follower's track and its ideal slot track (east right, north up)."""
    data = _as_data(run)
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
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title("Plan view: tracks and ideal slot tracks (o = start)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize="small")
    return fig


def plot_altitude(run: str | Path | RunData) -> Figure:
    """Altitude above home versus time, master and followers."""
    data = _as_data(run)
    fig = Figure(figsize=(9, 4), layout="constrained")
    ax = fig.add_subplot()
    _shade_mission(ax, data)
    ax.plot(data.master_t_s, _col(data.master, "alt_rel_m"), color=MASTER_COLOR, lw=1.6, label="master")
    for color, (name, f) in zip(_colors(len(data.followers)), data.followers.items(), strict=True):
        ax.plot(f.t_s, f.column("alt_rel_m"), color=color, lw=1.2, label=f"follower {name}")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("altitude above home (m)")
    ax.set_title("Altitude")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize="small")
    return fig


_AXES = (("n", "north"), ("e", "east"), ("d", "down"))


def plot_velocity(run: str | Path | RunData) -> Figure:
    """Commanded (dashed) versus actual (solid) velocity of each follower: north, east and down."""
    data = _as_data(run)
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
    data = _as_data(run)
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


# -------------------------------------------------------------------------------------------- KML


def write_run_kml(
    data: RunData, path: str | Path, *, include_slots: bool = True, home_alt_m: float | None = None
) -> Path:
    """The run's tracks as KML (see :mod:`swarm_follow.kml` for the altitude rule)."""
    home_alt = home_alt_m if home_alt_m is not None else data.home_alt_m
    mode = "absolute" if home_alt is not None else "relativeToGround"
    base = home_alt if home_alt is not None else 0.0
    m = data.master
    tracks = [
        kml.Track(
            name="master",
            lat_deg=_col(m, "lat_deg"),
            lon_deg=_col(m, "lon_deg"),
            alt_m=base + _col(m, "alt_rel_m"),
            color_abgr="ff000000",
            width_px=3.0,
        )
    ]
    for i, (name, f) in enumerate(data.followers.items()):
        color = kml.palette_color(i)
        tracks.append(
            kml.Track(
                name=f"follower {name}",
                lat_deg=f.column("lat_deg"),
                lon_deg=f.column("lon_deg"),
                alt_m=base + f.column("alt_rel_m"),
                color_abgr=color,
            )
        )
        if include_slots and len(f.slot_ned_m):
            s = f.slot_ned_m
            s = s[np.isfinite(s).all(axis=1)]  # no ideal slot where the master's truth log has ended
        if include_slots and len(f.slot_ned_m) and len(s):
            lat, lon, _ = data.frame.to_geodetic(s[:, 0], s[:, 1], np.zeros(len(s)))
            tracks.append(
                kml.Track(
                    name=f"slot {name} (ideal)",
                    lat_deg=np.asarray(lat, dtype=float),
                    lon_deg=np.asarray(lon, dtype=float),
                    alt_m=base - s[:, 2],
                    color_abgr=color,
                    dashed=True,
                    description="where the follower should have been: master truth + rotated offset",
                )
            )
    return kml.write_kml(path, tracks, name=f"swarm-follow {data.directory.name}", altitude_mode=mode)


# -------------------------------------------------------------------------------------------- tables

_TABLE = (
    ("rms_error_m", "RMS error m", "{:.2f}"),
    ("p95_error_m", "p95 m", "{:.2f}"),
    ("max_error_m", "max m", "{:.2f}"),
    ("rms_error_h_m", "RMS horiz. m", "{:.2f}"),
    ("rms_error_frame_m", "RMS vs frame m", "{:.2f}"),
    ("max_error_frame_m", "max vs frame m", "{:.2f}"),
    ("belief_rms_error_m", "belief RMS m", "{:.2f}"),
    ("min_separation_m", "min sep. m", "{:.1f}"),
    ("min_separation_with", "closest to", "{}"),
    ("packets_received", "packets rx", "{}"),
    ("packets_rejected", "rejected", "{}"),
    ("p99_master_age_s", "p99 age s", "{:.2f}"),
)


def _cell(value: Any, fmt: str) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    try:
        return fmt.format(value)
    except (ValueError, TypeError):
        return str(value)


def summary_rows(summary: Mapping[str, Mapping[str, Any]]) -> tuple[list[str], list[list[str]]]:
    """Header and rows of the summary table (one row per follower; ``–`` for missing values)."""
    header = ["follower", *(title for _, title, _ in _TABLE)]
    rows = [[_follower_label(name, s), *(_cell(s.get(key), fmt) for key, _, fmt in _TABLE)]
            for name, s in summary.items()]  # fmt: skip
    return header, rows


def turn_table(summary_json: Any) -> tuple[list[str], list[list[str]]]:
    """Header and rows of the formation's turns (``summary.json``'s ``turns``; none when absent)."""
    turns = summary_json.get("turns") if isinstance(summary_json, dict) else None
    header = ["began s into the mission", "turning s", "re-formed after s", "min separation m"]
    if not isinstance(turns, list):
        return header, []
    rows = [
        [_cell(t.get("start_s"), "{:.1f}"), _cell(t.get("turn_s"), "{:.1f}"), _cell(t.get("reform_s"), "{:.1f}"),
         _cell(t.get("min_separation_m"), "{:.1f}")]
        for t in turns
        if isinstance(t, dict)
    ]  # fmt: skip
    return header, rows


def _follower_label(name: str, s: Mapping[str, Any]) -> str:
    """The follower's name; a node that died says so (its metrics stop there while its copter flew on; its
    separation goes on from the simulator's truth when the run has one)."""
    died = s.get("node_died")
    if not isinstance(died, Mapping):
        return str(name)
    truth = (
        "; min sep from simulator truth to the end" if s.get("separation_truth_from_t_s") is not None else ""
    )
    return f"{name} (NODE DIED: exit {died.get('exit_code')}, {_cell(died.get('after_s'), '{:.0f}')} s in{truth})"


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def html_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


_SETTING_KEYS = ("formation", "followers", "spacing_m", "mission", "controller", "estimator", "period_s",
                 "backend", "latency_s", "loss")  # fmt: skip


def _settings_rows(settings: Mapping[str, Any]) -> list[list[str]]:
    return [[k, str(settings[k])] for k in _SETTING_KEYS if k in settings]


_CSS = (
    "body{font-family:sans-serif;max-width:1000px;margin:2em auto;color:#222}"
    "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;padding:3px 8px;text-align:right}"
    "th{background:#eee}img{max-width:100%;border:1px solid #ddd;margin:0.5em 0}"
)
_TITLES = {
    "slot_error": "Slot error",
    "plan_view": "Plan view",
    "altitude": "Altitude",
    "velocity": "Commanded vs actual velocity",
    "packets": "Packets",
}


def _img_data_uri(path: Path) -> str:
    return "data:image/png;base64," + base64.b64encode(path.read_bytes()).decode("ascii")


# -------------------------------------------------------------------------------------------- reports


@dataclass
class ReportFiles:
    """What :func:`make_report` wrote, and the figures it drew (for inspection or notebooks)."""

    directory: Path
    plots: dict[str, Path]
    """PNG per figure name (:data:`PLOT_NAMES`)."""
    html: Path
    markdown: Path
    kml: Path | None
    figures: dict[str, Figure]
    data: RunData

    def all_files(self) -> list[Path]:
        files = [*self.plots.values(), self.html, self.markdown]
        return files + ([self.kml] if self.kml is not None else [])


def make_report(
    run_dir: str | Path, out_dir: str | Path | None = None, *, kml_slots: bool = True
) -> ReportFiles:
    """Every figure as PNG, ``report.html``, ``report.md`` and ``tracks.kml`` in ``out_dir`` (default
    ``RUN_DIR/report``). Raises :class:`ReportError` for a folder that is not a run."""
    data = prepare_run(run_dir)
    out = Path(out_dir) if out_dir is not None else data.directory / "report"
    out.mkdir(parents=True, exist_ok=True)
    figures = {name: PLOTTERS[name](data) for name in PLOT_NAMES}
    plots: dict[str, Path] = {}
    for name, fig in figures.items():
        plots[name] = out / f"{name}.png"
        fig.savefig(plots[name], dpi=DPI)
    kml_path = write_run_kml(data, out / "tracks.kml", include_slots=kml_slots)

    header, rows = summary_rows(data.summary)
    settings_rows = _settings_rows(data.settings)
    title = f"swarm-follow run {data.directory.name}"
    mission = (
        f"mission phase {data.mission_s[0]:.1f}–{data.mission_s[1]:.1f} s"
        if data.mission_s is not None
        else "no mission phase logged"
    )
    intro = (
        f"{len(data.followers)} follower(s), {mission} (time since the master's first log row). Slot error is "
        "measured against the master's true position and heading; metrics cover the mission phase."
    )
    md = [
        f"# {title}",
        "",
        intro,
        "",
        "## Summary",
        "",
        markdown_table(header, rows) if rows else "(no metrics)\n",
    ]
    turn_header, turn_rows = turn_table(data.run.summary)
    if turn_rows:
        md += ["## Formation turns", "", markdown_table(turn_header, turn_rows)]
    if settings_rows:
        md += ["## Settings", "", markdown_table(["setting", "value"], settings_rows)]
    for name in PLOT_NAMES:
        md += [f"## {_TITLES[name]}", "", f"![{_TITLES[name]}]({plots[name].name})", ""]
    md += [f"Tracks for Google Earth: [{kml_path.name}]({kml_path.name})", ""]
    md_path = out / "report.md"
    md_path.write_text("\n".join(md), encoding="utf-8")

    body = [f"<h1>{html.escape(title)}</h1>", f"<p>{html.escape(intro)}</p>", "<h2>Summary</h2>"]
    body.append(html_table(header, rows) if rows else "<p>(no metrics)</p>")
    if turn_rows:
        body += ["<h2>Formation turns</h2>", html_table(turn_header, turn_rows)]
    if settings_rows:
        body += ["<h2>Settings</h2>", html_table(["setting", "value"], settings_rows)]
    for name in PLOT_NAMES:
        body += [
            f"<h2>{html.escape(_TITLES[name])}</h2>",
            f'<img alt="{html.escape(_TITLES[name])}" src="{_img_data_uri(plots[name])}">',
        ]
    body.append(f'<p>Tracks for Google Earth: <a href="{kml_path.name}">{kml_path.name}</a></p>')
    html_path = out / "report.html"
    html_path.write_text(
        f'<!DOCTYPE html><html><head><meta charset="utf-8"><title>{html.escape(title)}</title>'
        f"<style>{_CSS}</style></head><body>{''.join(body)}</body></html>\n",
        encoding="utf-8",
    )
    return ReportFiles(
        directory=out, plots=plots, html=html_path, markdown=md_path, kml=kml_path, figures=figures, data=data
    )


@dataclass
class CompareFiles:
    """What :func:`compare_runs` wrote."""

    directory: Path
    plot: Path
    html: Path
    markdown: Path
    figure: Figure
    runs: list[RunData]


def _unique_labels(runs: Sequence[RunData]) -> list[str]:
    labels = [r.label for r in runs]
    return [f"{lab} [{i + 1}]" if labels.count(lab) > 1 else lab for i, lab in enumerate(labels)]


def plot_compare(runs: Sequence[str | Path | RunData]) -> Figure:
    """Slot error versus time since each run's mission start, every follower of every run (figure 4.1).

    Only mission-phase samples are drawn (the whole log for a run without a mission phase, from its start).
    """
    datas = [_as_data(r) for r in runs]
    fig = Figure(figsize=(10, 5), layout="constrained")
    ax = fig.add_subplot()
    for i, (data, label) in enumerate(zip(datas, _unique_labels(datas), strict=True)):
        start_s = data.mission_s[0] if data.mission_s is not None else 0.0
        for j, (name, f) in enumerate(data.followers.items()):
            mask = f.mission_mask(data.mission_s)
            style = ("-", "--", ":", "-.")[j % 4]
            ax.plot(f.t_s[mask] - start_s, f.error_m[mask], color=f"C{i % 10}", ls=style, lw=1.3,
                    label=f"{label} · follower {name}")  # fmt: skip
    ax.set_xlabel("time since mission start (s)")
    ax.set_ylabel("slot error (m)")
    ax.set_title("Slot error, runs compared")
    ax.set_ylim(bottom=0.0)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper right", fontsize="small")
    return fig


def compare_runs(run_dirs: Sequence[str | Path], out_dir: str | Path) -> CompareFiles:
    """Overlay runs' slot error (``compare_error.png``) with a table of each run's metrics
    (``compare.html``, ``compare.md``) in ``out_dir``. Raises :class:`ReportError` for a bad folder or none."""
    if not run_dirs:
        raise ReportError("compare: no run folders given")
    datas = [prepare_run(d) for d in run_dirs]
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    fig = plot_compare(datas)
    plot = out / "compare_error.png"
    fig.savefig(plot, dpi=DPI)
    header = ["run", "follower", "RMS error m", "p95 m", "max m", "min sep. m"]
    rows = []
    for data, label in zip(datas, _unique_labels(datas), strict=True):
        for name, s in data.summary.items():
            rows.append(
                [
                    label,
                    str(name),
                    _cell(s.get("rms_error_m"), "{:.2f}"),
                    _cell(s.get("p95_error_m"), "{:.2f}"),
                    _cell(s.get("max_error_m"), "{:.2f}"),
                    _cell(s.get("min_separation_m"), "{:.1f}"),
                ]
            )
    md_path = out / "compare.md"
    md_path.write_text(
        "# swarm-follow: runs compared\n\n"
        + markdown_table(header, rows)
        + f"\n![slot error]({plot.name})\n",
        encoding="utf-8",
    )
    html_path = out / "compare.html"
    html_path.write_text(
        f'<!DOCTYPE html><html><head><meta charset="utf-8"><title>runs compared</title><style>{_CSS}</style>'
        f"</head><body><h1>swarm-follow: runs compared</h1>{html_table(header, rows)}"
        f'<img alt="slot error" src="{_img_data_uri(plot)}"></body></html>\n',
        encoding="utf-8",
    )
    return CompareFiles(directory=out, plot=plot, html=html_path, markdown=md_path, figure=fig, runs=datas)


def report_command(run_dir: Path, compare: list[Path] | None = None, out: Path | None = None) -> int:
    """``swarm-follow report RUN_DIR [--compare RUN ...] [--out DIR]``: print the files written; 0 on success.

    Raises :class:`ReportError` (a ValueError, one line) for a bad run folder or an unwritable output
    folder (checked before anything is drawn)."""
    from swarm_follow.runlog import check_writable_dir

    if out is not None:
        try:
            check_writable_dir(out)
        except OSError as exc:
            raise ReportError(f"--out: {exc}") from None
    files = make_report(run_dir, out)
    for path in files.all_files():
        print(path)
    if compare:
        cmp = compare_runs([run_dir, *compare], files.directory / "compare")
        for path in (cmp.plot, cmp.html, cmp.markdown):
            print(path)
    return 0
