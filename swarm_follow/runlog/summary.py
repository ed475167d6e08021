"""A run's metrics from its logs (:func:`summarize_run`: slot errors against the master's truth over
the mission phase, separations continued from the truth record, packet counters) and the formation's
turns (:func:`summarize_turns`)."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # pandas is imported where a log is read, not by a node that only writes one
    import pandas as pd

from swarm_follow.core import metrics
from swarm_follow.runlog.columns import MASTER_LOG, MISSION_PHASE, TRUTH_GAP_S, follower_log_name
from swarm_follow.runlog.reading import Run, RunLogError


def ned_m(df: pd.DataFrame) -> np.ndarray:
    return df[["north_m", "east_m", "down_m"]].to_numpy(dtype=float)


def float_column(df: pd.DataFrame, name: str, default: float = math.nan) -> np.ndarray:
    if name in df:
        return df[name].to_numpy(dtype=float)
    return np.full(len(df), default)


def _follower_offsets(
    df: pd.DataFrame, offsets: Mapping[str, Sequence[float]] | None, name: str
) -> tuple[np.ndarray, np.ndarray]:
    if offsets is not None and name in offsets:
        o = list(offsets[name])
        body = np.array([o[0], o[1]], dtype=float)
        down = np.full(len(df), float(o[2]) if len(o) > 2 else 0.0)
        return np.broadcast_to(body, (len(df), 2)).copy(), down
    body = np.column_stack([float_column(df, "offset_right_m"), float_column(df, "offset_forward_m")])
    down = np.nan_to_num(float_column(df, "offset_down_m"), nan=0.0)
    return body, down


def truth_tracks(truth: pd.DataFrame | None) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The truth record's track of every vehicle, ``{str(sysid): (t_s, ned_m)}`` sorted by time."""
    if (
        truth is None
        or truth.empty
        or not {"t_s", "sysid", "north_m", "east_m", "down_m"} <= set(truth.columns)
    ):
        return {}
    out = {}
    for sysid, rows in truth.groupby("sysid", sort=True):
        rows = rows.sort_values("t_s", kind="stable")
        out[str(int(sysid))] = (rows["t_s"].to_numpy(dtype=float), ned_m(rows))
    return out


def continue_from_truth(
    tracks: Mapping[str, tuple[np.ndarray, np.ndarray]],
    truth: Mapping[str, tuple[np.ndarray, np.ndarray]],
    start_s: float,
    end_s: float,
    names: Iterable[str],
) -> tuple[dict[str, tuple[np.ndarray, np.ndarray]], dict[str, float]]:
    """``tracks`` with each of ``names`` whose track stops more than :data:`TRUTH_GAP_S` before ``end_s``
    continued by its truth samples after its last row, within ``[start_s, end_s]``. Returns the tracks and,
    per continued name, the time (``t_s``) from which its track comes from the truth."""
    out = dict(tracks)
    truth_from: dict[str, float] = {}
    for name in names:
        if name not in truth or name not in tracks:
            continue
        t, p = tracks[name]
        finite = t[np.isfinite(t)]
        last_s = float(finite.max()) if finite.size else -math.inf
        if last_s >= end_s - TRUTH_GAP_S:
            continue
        tt, tp = truth[name]
        after = (tt > last_s) & metrics.phase_mask(tt, start_s, end_s)
        if not after.any():
            continue
        out[name] = (np.concatenate([t, tt[after]]), np.concatenate([p.reshape(-1, 3), tp[after]]))
        truth_from[name] = float(tt[after][0])
    return out, truth_from


def summarize_run(
    run: Run,
    offsets: Mapping[str, Sequence[float]] | None = None,
    *,
    settle_threshold_m: float = 1.0,
    settle_hold_s: float = 5.0,
) -> dict[str, dict[str, Any]]:
    """Per-follower metrics over the master's mission phase, against the master's true log.

    ``offsets`` overrides a follower's ``(right_m, forward_m[, down_m])``; by default they are read from its
    log's ``offset_*`` columns, row by row. Keys per follower: ``rms_error_m, p95_error_m, max_error_m,
    mean_error_m, n_samples`` (3-D), ``rms_error_h_m, p95_error_h_m, max_error_h_m`` (horizontal),
    ``rms_error_frame_m, p95_error_frame_m, max_error_frame_m`` (against the formation frame's slot, when
    logged),
    ``belief_rms_error_m, belief_max_error_m`` (the thesis' measure), ``time_to_settle_s`` (first time the
    3-D error stays ≤ ``settle_threshold_m`` for ``settle_hold_s``), ``min_separation_m`` with
    ``min_separation_with`` and ``min_separation_t_s`` (closest approach to any other vehicle, master
    included, during the phase; a follower's track continued from ``run.truth`` where its log stopped, see
    :func:`continue_from_truth`), ``separation_truth_from_t_s`` (when its own track in the separation turns
    to the truth, None if its log covers the phase) and ``separation_end_t_s`` (where its track ends),
    ``mission_start_s, mission_end_s``, and packet counters when logged.
    """
    if run.master is None:
        raise RunLogError(f"{run.directory}: no {MASTER_LOG}: the metrics need the master's truth")
    m = run.master
    for col in ("t_s", "north_m", "east_m", "down_m", "heading_rad"):
        if col not in m:
            raise RunLogError(f"{run.directory / MASTER_LOG}: missing column {col!r}")
    interval = run.mission_interval_s()
    if interval is None:
        raise RunLogError(f"{run.directory / MASTER_LOG}: no rows with phase == {MISSION_PHASE!r}")
    start_s, end_s = interval
    mt, mp, mh = m["t_s"].to_numpy(dtype=float), ned_m(m), m["heading_rad"].to_numpy(dtype=float)
    order = np.argsort(mt, kind="stable")
    mt, mp, mh = mt[order], mp[order], mh[order]

    tracks: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    mm = metrics.phase_mask(mt, start_s, end_s)
    tracks["master"] = (mt[mm], mp[mm])
    windows: dict[str, pd.DataFrame] = {}
    for name, df in run.followers.items():
        if "t_s" not in df or not {"north_m", "east_m", "down_m"} <= set(df.columns):
            raise RunLogError(f"{run.directory / follower_log_name(name)}: missing t_s or NED columns")
        df = df.sort_values("t_s", kind="stable")
        w = df[metrics.phase_mask(df["t_s"].to_numpy(dtype=float), start_s, end_s)]
        windows[name] = w
        tracks[name] = (w["t_s"].to_numpy(dtype=float), ned_m(w))

    truth = truth_tracks(run.truth)
    sep_tracks, truth_from = continue_from_truth(tracks, truth, start_s, end_s, windows)
    out: dict[str, dict[str, Any]] = {}
    for name, w in windows.items():
        ft, fp = tracks[name]
        body, down = _follower_offsets(w, offsets, name)
        error_ned = metrics.slot_error_ned_m(mt, mp, mh, ft, fp, body, down)
        e3 = metrics.error_norm_m(error_ned)
        eh = metrics.error_norm_m(error_ned, horizontal=True)
        s: dict[str, Any] = dict(metrics.summarize_errors(e3))
        sh = metrics.summarize_errors(eh)
        s["rms_error_h_m"] = sh["rms_error_m"]
        s["p95_error_h_m"] = sh["p95_error_m"]
        s["max_error_h_m"] = sh["max_error_m"]
        if "belief_error_m" in w:
            sb = metrics.summarize_errors(w["belief_error_m"].to_numpy(dtype=float))
        elif {"slot_north_m", "slot_east_m", "slot_down_m"} <= set(w.columns):
            slot = w[["slot_north_m", "slot_east_m", "slot_down_m"]].to_numpy(dtype=float)
            sb = metrics.summarize_errors(metrics.belief_error_m(fp, slot))
        else:
            sb = metrics.summarize_errors([])
        if "frame_heading_rad" in w and w["frame_heading_rad"].notna().any():
            psi = w["frame_heading_rad"].to_numpy(dtype=float)
            ef = metrics.error_norm_m(metrics.frame_slot_error_ned_m(mt, mp, ft, fp, psi, body, down))
            sf = metrics.summarize_errors(ef)
            s["rms_error_frame_m"] = sf["rms_error_m"]
            s["p95_error_frame_m"] = sf["p95_error_m"]
            s["max_error_frame_m"] = sf["max_error_m"]
        s["belief_rms_error_m"] = sb["rms_error_m"]
        s["belief_max_error_m"] = sb["max_error_m"]
        s["time_to_settle_s"] = metrics.time_to_settle_s(ft, e3, settle_threshold_m, settle_hold_s)
        sep, pair, sep_t = metrics.min_separation_m(sep_tracks, involving=name)
        s["min_separation_m"] = sep
        s["min_separation_with"] = None if pair is None else (pair[1] if pair[0] == name else pair[0])
        s["min_separation_t_s"] = sep_t
        s["separation_truth_from_t_s"] = truth_from.get(name)
        sep_t_own = sep_tracks[name][0]
        sep_t_own = sep_t_own[np.isfinite(sep_t_own)]
        s["separation_end_t_s"] = float(sep_t_own.max()) if sep_t_own.size else math.nan
        s["mission_start_s"] = start_s
        s["mission_end_s"] = end_s
        for counter in (
            "packets_received",
            "packets_rejected",
            "packets_lost",
            "packets_implausible",
            "sysid_collisions",
            "commands_sent",
        ):
            if counter in w and w[counter].notna().any():
                s[counter] = int(w[counter].dropna().iloc[-1])
        if "master_age_s" in w and w["master_age_s"].notna().any():
            s["p99_master_age_s"] = float(np.nanpercentile(w["master_age_s"].to_numpy(dtype=float), 99))
        out[name] = s
    return out


def summarize_turns(run: Run) -> list[dict[str, float]]:
    """The formation's turns during the mission (:func:`metrics.formation_turns`): when the frame turned
    (``start_s``/``end_s`` since the mission's start), how long the swarm took to re-form within 1 m of the
    frame's slots, and the closest approach meanwhile."""
    if run.master is None or not run.followers:
        return []
    interval = run.mission_interval_s()
    if interval is None:
        return []
    m = run.master
    mt, mp = m["t_s"].to_numpy(dtype=float), ned_m(m)
    order = np.argsort(mt, kind="stable")
    mt, mp = mt[order], mp[order]
    start_s, end_s = interval
    mm = metrics.phase_mask(mt, start_s, end_s)
    tracks: dict[str, tuple[np.ndarray, np.ndarray]] = {"master": (mt[mm], mp[mm])}
    errors: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    rate_log: tuple[np.ndarray, np.ndarray] | None = None
    for name, df in sorted(run.followers.items()):
        if "frame_heading_rad" not in df:
            return []
        df = df.sort_values("t_s", kind="stable")
        w = df[metrics.phase_mask(df["t_s"].to_numpy(dtype=float), start_s, end_s)]
        ft, fp = w["t_s"].to_numpy(dtype=float), ned_m(w)
        body, down = _follower_offsets(w, None, name)
        psi = w["frame_heading_rad"].to_numpy(dtype=float)
        error_ned = metrics.frame_slot_error_ned_m(mt, mp, ft, fp, psi, body, down)
        errors[name] = (ft, metrics.error_norm_m(error_ned, horizontal=True))
        tracks[name] = (ft, fp)
        if rate_log is None:
            rate_log = (ft, w["frame_heading_rate_rad_s"].to_numpy(dtype=float))
    assert rate_log is not None
    tracks, _ = continue_from_truth(tracks, truth_tracks(run.truth), start_s, end_s, run.followers)
    turns = metrics.formation_turns(rate_log[0], rate_log[1], errors, tracks)
    for turn in turns:  # times since the mission's start, as the rest of the summary reads
        turn["start_s"] -= start_s
        turn["end_s"] -= start_s
    return turns
