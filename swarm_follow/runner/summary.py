"""What a run leaves besides the node logs: every log in one frame, the per-follower summary, the console
table, the thesis' CSVs and the Parquet copies."""

from __future__ import annotations

import contextlib
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from swarm_follow import runlog
from swarm_follow.core.geo import LocalFrame

if TYPE_CHECKING:  # pandas loads where used: a node process does not need it
    import pandas as pd


def common_frame(run: runlog.Run) -> runlog.Run:
    """Re-express every log's NED columns (and the truth record's) in one frame (about the master's first
    fix), from lat/lon.

    Each node keeps its own local frame; comparing positions across logs needs a shared one."""
    if run.master is None or run.master.empty:
        return run
    m = run.master
    frame = LocalFrame(float(m["lat_deg"].iloc[0]), float(m["lon_deg"].iloc[0]), 0.0)

    def refit(df: pd.DataFrame, slot: bool) -> pd.DataFrame:
        df = df.copy()
        north, east, _ = frame.to_ned(
            df["lat_deg"].to_numpy(float), df["lon_deg"].to_numpy(float), np.zeros(len(df))
        )
        shift_n = north - df["north_m"].to_numpy(float)
        shift_e = east - df["east_m"].to_numpy(float)
        df["north_m"], df["east_m"], df["down_m"] = north, east, -df["alt_rel_m"].to_numpy(float)
        if slot and "slot_north_m" in df:
            df["slot_north_m"] = df["slot_north_m"] + shift_n
            df["slot_east_m"] = df["slot_east_m"] + shift_e
        return df

    return runlog.Run(
        directory=run.directory,
        master=refit(m, False),
        followers={k: refit(v, True) for k, v in run.followers.items()},
        summary=run.summary,
        truth=None if run.truth is None or run.truth.empty else refit(run.truth, False),
    )


def summarize(run: runlog.Run) -> dict[str, dict[str, Any]]:
    return runlog.summarize_run(common_frame(run))


def write_extras(run: runlog.Run) -> None:
    """The thesis' CSV per follower (``thesis_<id>.csv``) and Parquet copies of the logs (with pyarrow)."""
    if run.master is not None and not run.master.empty:
        framed = common_frame(run)
        assert framed.master is not None
        for name, df in framed.followers.items():
            if not df.empty:
                runlog.write_thesis_csv(run.directory / f"thesis_{name}.csv", framed.master, df)
    runlog.write_parquet_copies(run.directory)


def format_summary(
    per_follower: dict[str, dict[str, Any]], turns: list[dict[str, float]] | None = None
) -> str:
    """The console table: slot error against the master's true heading, against the formation frame, and
    the closest approach (a follower whose node died is marked: ``node_died``, exit code and when, and
    whether the simulator's truth carried its copter's separation on to the end); then one line per
    formation turn (re-form time, separation)."""
    lines = [f"{'follower':>9} {'RMS m':>8} {'p95 m':>8} {'max m':>8} {'frame RMS m':>12} {'min sep m':>10}"]
    for name, s in per_follower.items():
        line = (
            f"{name:>9} {s.get('rms_error_m', math.nan):8.2f} {s.get('p95_error_m', math.nan):8.2f} "
            f"{s.get('max_error_m', math.nan):8.2f} {s.get('rms_error_frame_m', math.nan):12.2f} "
            f"{s.get('min_separation_m', math.nan):10.1f}"
        )
        died = s.get("node_died")
        if died:
            line += f"  NODE DIED (exit {died['exit_code']}) {died['after_s']:.0f} s into the run: "
            if s.get("separation_truth_from_t_s") is not None:
                line += ("its slot metrics stop there; min sep covers its copter (simulator truth) to the end "
                         "of the run")  # fmt: skip
            else:
                line += "its metrics stop there (no truth record), its copter flew on"
        lines.append(line)
    for turn in turns or []:
        lines.append(
            f"formation turn at {turn['start_s']:.0f} s into the mission: turned {turn['turn_s']:.1f} s, re-formed "
            f"{turn['reform_s']:.1f} s after it began, min separation {turn['min_separation_m']:.1f} m"
        )
    return "\n".join(lines)


def memory_logs_frames(
    logs: dict[str, Any], *, summarise: bool = True, truth: pd.DataFrame | None = None
) -> tuple[pd.DataFrame, dict[str, pd.DataFrame], dict[str, dict[str, Any]]]:
    """In-memory node logs (``"master"`` and each follower's sysid → ``MemoryLog``) as frames, with the run
    summary (empty when ``summarise`` is False or the logs cannot be summarised; its separation continued
    from ``truth``, the simulator's record, where a follower's log stopped)."""
    import pandas as pd

    master_df = pd.DataFrame(logs["master"].rows)
    follower_dfs = {name: pd.DataFrame(log.rows) for name, log in logs.items() if name != "master"}
    summary: dict[str, dict[str, Any]] = {}
    if summarise:
        run = runlog.Run(directory=Path("."), master=master_df, followers=follower_dfs, truth=truth)
        with contextlib.suppress(runlog.RunLogError, KeyError):
            summary = summarize(run)
    return master_df, follower_dfs, summary
