"""The end-of-run files (:func:`write_run_outputs`): summary.json, the thesis' semicolon-separated CSV
per follower (:func:`write_thesis_csv`) and the Parquet copies of the logs."""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # pandas is imported where a log is read, not by a node that only writes one
    import pandas as pd

from swarm_follow.core import metrics
from swarm_follow.runlog.columns import MASTER_LOG, SUMMARY_JSON, THESIS_COLUMNS
from swarm_follow.runlog.reading import in_mission, load_run, read_log_csv
from swarm_follow.runlog.summary import float_column, ned_m, summarize_run, summarize_turns
from swarm_follow.runlog.writing import RunFolder, format_value


def thesis_table(master: pd.DataFrame, follower: pd.DataFrame, *, mission_only: bool = True) -> pd.DataFrame:
    import pandas as pd

    """The thesis' columns for one follower, a row per follower log row.

    ``Tiempo`` ms since the master's mission start (or the first row), ``Distancia`` 3-D follower–master
    distance m, ``Error`` 3-D slot error against the master's truth m, ``*_track`` course over ground deg
    [0, 360), ``*_heading`` rad, lat/lon deg (the master's interpolated at the follower's times).
    """
    mt = master["t_s"].to_numpy(dtype=float)
    order = np.argsort(mt, kind="stable")
    m = master.iloc[order]
    mt = mt[order]
    mp, mh = ned_m(m), m["heading_rad"].to_numpy(dtype=float)
    f = follower.sort_values("t_s", kind="stable")
    start_s = float(np.nanmin(f["t_s"])) if len(f) else 0.0
    if "phase" in m and in_mission(m["phase"]).any():
        mission_t = mt[in_mission(m["phase"])]
        start_s = float(mission_t.min())
        if mission_only:
            f = f[metrics.phase_mask(f["t_s"].to_numpy(dtype=float), start_s, float(mission_t.max()))]
    ft = f["t_s"].to_numpy(dtype=float)
    fp = ned_m(f)
    body = np.column_stack([float_column(f, "offset_right_m"), float_column(f, "offset_forward_m")])
    down = np.nan_to_num(float_column(f, "offset_down_m"), nan=0.0)
    err = metrics.error_norm_m(metrics.slot_error_ned_m(mt, mp, mh, ft, fp, body, down))
    dist = metrics.distance_m(mt, mp, ft, fp)
    _, m_heading = metrics.interpolate_pose(mt, mp, mh, ft)

    def at(col: str) -> np.ndarray:
        return np.interp(ft, mt, float_column(m, col)) if len(mt) else np.full(len(ft), math.nan)

    m_track = metrics.track_deg(at("vel_n_m_s"), at("vel_e_m_s"))
    f_track = metrics.track_deg(float_column(f, "vel_n_m_s"), float_column(f, "vel_e_m_s"))
    return pd.DataFrame(
        {
            "Tiempo": np.round((ft - start_s) * 1000.0),
            "Distancia": dist,
            "Error": err,
            "Master_track": m_track,
            "Master_heading": m_heading,
            "Esclavo_track": f_track,
            "Esclavo_heading": float_column(f, "yaw_rad"),
            "Master_lat": at("lat_deg"),
            "Master_lon": at("lon_deg"),
            "Esclavo_lat": float_column(f, "lat_deg"),
            "Esclavo_lon": float_column(f, "lon_deg"),
        }
    )


def write_thesis_csv(
    path: str | Path, master: pd.DataFrame, follower: pd.DataFrame, *, mission_only: bool = True
) -> Path:
    """Write :func:`thesis_table` as the thesis' semicolon-separated CSV (decimal point '.', ``Tiempo`` an
    integer of ms, empty cells for NaN)."""
    table = thesis_table(master, follower, mission_only=mission_only)
    buf = io.StringIO()
    w = csv.writer(buf, delimiter=";", lineterminator="\n")
    w.writerow(THESIS_COLUMNS)
    for row in table.itertuples(index=False):
        cells = [format_value(v) for v in row]
        cells[0] = format_value(int(row[0])) if math.isfinite(row[0]) else ""
        w.writerow(cells)
    p = Path(path)
    p.write_text(buf.getvalue(), encoding="utf-8")
    return p


def write_run_outputs(run_dir: str | Path, settings: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """After a run: summarize it, write ``summary.json`` (``{"settings": ..., "followers": {...}}``) and one
    ``thesis_<id>.csv`` per follower. Returns the summary dict."""
    folder = RunFolder(run_dir)
    run = load_run(folder.directory)
    followers = summarize_run(run)
    summary = {"settings": dict(settings or {}), "followers": followers, "turns": summarize_turns(run)}
    folder.write_json(SUMMARY_JSON, summary)
    assert run.master is not None  # summarize_run raised otherwise
    for name, df in run.followers.items():
        write_thesis_csv(folder.path(f"thesis_{name}.csv"), run.master, df)
    write_parquet_copies(folder.directory)
    return summary


def parquet_available() -> bool:
    """True when pandas has a Parquet engine (pyarrow or fastparquet)."""
    import importlib.util

    return any(importlib.util.find_spec(m) is not None for m in ("pyarrow", "fastparquet"))


def write_parquet_copies(run_dir: str | Path) -> list[Path]:
    """A ``.parquet`` copy of ``master.csv`` and every ``follower_<id>.csv`` when a Parquet engine is
    installed (else nothing). Returns the files written."""
    if not parquet_available():
        return []
    d = Path(run_dir)
    written = []
    for f in [d / MASTER_LOG, *sorted(d.glob("follower_*.csv"))]:
        if f.is_file():
            target = f.with_suffix(".parquet")
            read_log_csv(f).to_parquet(target, index=False)
            written.append(target)
    return written
