"""A run folder made ready to report on (:func:`prepare_run`): every log in the master's frame, each
follower's ideal slot track and slot error against the master's truth, and the summary table's metrics."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import pandas as pd

from swarm_follow import runlog
from swarm_follow.core import metrics
from swarm_follow.core.geo import LocalFrame

FloatArray = npt.NDArray[np.float64]


class ReportError(ValueError):
    """A run folder that cannot be reported on (one line naming the folder and what is wrong)."""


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
        return float_col(self.log, name)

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
            return finite_or_none(home[2])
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


def float_col(df: pd.DataFrame, name: str) -> FloatArray:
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
    if raw.master.empty or not np.isfinite(float_col(raw.master, "lat_deg")).any():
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
    mt_abs = float_col(m, "t_s")
    t0_s = float(np.nanmin(mt_abs))
    mp = m[["north_m", "east_m", "down_m"]].to_numpy(dtype=float)
    mh = float_col(m, "heading_rad")
    interval = run.mission_interval_s()
    mission_s = None if interval is None else (interval[0] - t0_s, interval[1] - t0_s)

    followers: dict[str, FollowerTrack] = {}
    for name, df in run.followers.items():
        ft_abs = float_col(df, "t_s")
        fp = df[["north_m", "east_m", "down_m"]].to_numpy(dtype=float)
        body = np.column_stack([float_col(df, "offset_right_m"), float_col(df, "offset_forward_m")])
        down = np.nan_to_num(float_col(df, "offset_down_m"), nan=0.0)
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


def as_run_data(run: str | Path | RunData) -> RunData:
    return run if isinstance(run, RunData) else prepare_run(run)


def finite_or_none(value: object) -> float | None:
    """``float(value)`` when it is a finite number, else ``None`` (for optional settings)."""
    try:
        f = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None
