"""The error budget of a run: where each follower's slot error comes from (``swarm-follow report --budget``).

Per follower, over the master's mission phase, from the run folder's logs alone (any backend):

* **total**: the follower against its true slot (the master's logged position and heading at the same
  instant, :func:`swarm_follow.core.metrics.slot_error_ned_m`), horizontal;
* **belief**: the master position the follower believed at its tick (``master_*_m``, predicted to the tick)
  against the master's own log at the same time, and again at the time shift that fits best (a clock or
  latency offset shows as a shift, an estimator error does not go away with one);
* **slot belief**: the slot the follower aimed at (``slot_*_m``) against its true slot at the tick: belief
  error plus what the slot's orientation added (the formation frame's deliberate lag shows here; see
  ``rms_error_frame_m`` in ``summary.json`` for the error against the frame);
* **feed-forward**: the slot velocity the follower fed forward (``slot_vel_*``) against the true slot's
  velocity (the derivative of the true slot positions), at the tick;
* **velocity tracking**: the commanded velocity against the velocity the copter flew, raw and at the lag
  that fits best (the copter's response lag: a well-modelled loop lags by its model's delay, an overloaded
  one by more, or never catches up);
* **own state**: the own position the law used (the fix extrapolated to the tick) against the own track at
  the tick (interpolated between fixes).

Each term is an RMS in its own unit; ``share`` gives the position terms' mean square as a share of the
total's (they overlap, so the shares need not add up to 1).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from swarm_follow import runlog
from swarm_follow.core import metrics

SHIFTS_S = np.round(np.arange(-1.0, 1.0001, 0.01), 2)
"""Time shifts tried for the belief (the follower's belief at t against the master's log at t + shift)."""
LAGS_S = np.round(np.arange(0.0, 2.0001, 0.02), 2)
"""Response lags tried for the velocity tracking (the copter's velocity at t + lag against the command at t)."""
BUDGET_JSON = "budget.json"


def _rms(x: np.ndarray) -> float:
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x * x))) if x.size else math.nan


def _interp_cols(t_at: np.ndarray, t: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Columns of ``values`` (K, C) at ``t_at`` (NaN outside ``t``'s span)."""
    out = np.column_stack(
        [np.interp(t_at, t, values[:, i], left=np.nan, right=np.nan) for i in range(values.shape[1])]
    )
    return np.asarray(out, dtype=float)


def _cols(df: pd.DataFrame, names: tuple[str, ...]) -> np.ndarray:
    return np.column_stack([df[n].to_numpy(float) if n in df else np.full(len(df), math.nan) for n in names])


def follower_budget(
    master: pd.DataFrame, follower: pd.DataFrame, start_s: float, end_s: float
) -> dict[str, Any]:
    """The budget of one follower (module docstring); both logs in one frame (``runner.common_frame``)."""
    m = master.sort_values("t_s", kind="stable")
    mt = m["t_s"].to_numpy(float)
    keep = np.concatenate([[True], np.diff(mt) > 0]) if mt.size else np.zeros(0, bool)
    m, mt = m[keep], mt[keep]
    mp = _cols(m, ("north_m", "east_m", "down_m"))
    mh = np.unwrap(m["heading_rad"].to_numpy(float)) if len(m) else np.zeros(0)
    f = follower.sort_values("t_s", kind="stable")
    f = f[
        metrics.phase_mask(f["t_s"].to_numpy(float), start_s, end_s) & f["phase"].eq("following").to_numpy()
    ]
    if f.empty or mt.size < 2:
        return {"n_samples": 0}
    ft = f["t_s"].to_numpy(float)
    tick = f["tick_s"].to_numpy(float) if "tick_s" in f else ft
    fp = _cols(f, ("north_m", "east_m", "down_m"))
    body = _cols(f, ("offset_right_m", "offset_forward_m"))
    down = np.nan_to_num(_cols(f, ("offset_down_m",))[:, 0])
    total = metrics.error_norm_m(metrics.slot_error_ned_m(mt, mp, mh, ft, fp, body, down), horizontal=True)

    believed = _cols(f, ("master_north_m", "master_east_m"))
    shifts = []
    for shift in SHIFTS_S:
        true_at = _interp_cols(tick + shift, mt, mp[:, :2])
        shifts.append(_rms(np.linalg.norm(believed - true_at, axis=1)))
    best = int(np.nanargmin(shifts)) if np.any(np.isfinite(shifts)) else 0
    zero = int(np.argmin(np.abs(SHIFTS_S)))

    # The true slot at the tick, and its velocity (central differences of the slot at master samples).
    def true_slot(at_s: np.ndarray) -> np.ndarray:
        pos = _interp_cols(at_s, mt, mp)
        psi = np.interp(at_s, mt, mh, left=np.nan, right=np.nan)
        return metrics.slot_position_ned_m(pos, psi, body, down)

    slot_at_tick = true_slot(tick)
    slot_belief = np.linalg.norm(_cols(f, ("slot_north_m", "slot_east_m")) - slot_at_tick[:, :2], axis=1)
    h = 0.05
    true_slot_vel = (true_slot(tick + h)[:, :2] - true_slot(tick - h)[:, :2]) / (2 * h)
    ff = np.linalg.norm(_cols(f, ("slot_vel_n_m_s", "slot_vel_e_m_s")) - true_slot_vel, axis=1)

    cmd = _cols(f, ("cmd_vel_n_m_s", "cmd_vel_e_m_s"))
    vel = _cols(f, ("vel_n_m_s", "vel_e_m_s"))
    tracking = []
    for lag in LAGS_S:
        flown = _interp_cols(ft + lag, ft, vel)
        tracking.append(_rms(np.linalg.norm(cmd - flown, axis=1)))
    best_lag = int(np.nanargmin(tracking)) if np.any(np.isfinite(tracking)) else 0

    used = fp[:, :2] + vel * np.maximum(0.0, tick - ft)[:, None]
    own = np.linalg.norm(used - _interp_cols(tick, ft, fp[:, :2]), axis=1)

    total_rms = _rms(total)
    out: dict[str, Any] = {
        "n_samples": int(np.isfinite(total).sum()),
        "total_rms_m": total_rms,
        "total_max_m": float(np.nanmax(total)) if np.any(np.isfinite(total)) else math.nan,
        "belief_rms_m": shifts[zero],
        "belief_best_shift_s": float(SHIFTS_S[best]),
        "belief_rms_at_best_shift_m": shifts[best],
        "slot_belief_rms_m": _rms(slot_belief),
        "feed_forward_rms_m_s": _rms(ff),
        "velocity_tracking_rms_m_s": tracking[0],
        "velocity_best_lag_s": float(LAGS_S[best_lag]),
        "velocity_tracking_rms_at_best_lag_m_s": tracking[best_lag],
        "own_state_rms_m": _rms(own),
    }
    for name in ("belief_rms_m", "slot_belief_rms_m", "own_state_rms_m"):
        share = (out[name] / total_rms) ** 2 if total_rms and math.isfinite(total_rms) else math.nan
        out["share_" + name.removesuffix("_rms_m")] = share
    return out


def run_budget(run_dir: str | Path) -> dict[str, dict[str, Any]]:
    """Every follower's budget in a run folder (:class:`runlog.RunLogError` for a folder that has no
    master log or no mission phase)."""
    from swarm_follow.runner import common_frame

    run = common_frame(runlog.load_run(run_dir))
    if run.master is None:
        raise runlog.RunLogError(f"{run_dir}: no {runlog.MASTER_LOG}: the budget needs the master's truth")
    interval = run.mission_interval_s()
    if interval is None:
        raise runlog.RunLogError(f"{run_dir}: no mission phase in {runlog.MASTER_LOG}")
    return {name: follower_budget(run.master, df, *interval) for name, df in sorted(run.followers.items())}


def format_budget(budget: dict[str, dict[str, Any]]) -> str:
    """The budget as a console table, a row per follower."""
    head = (
        f"{'follower':>8} {'total RMS m':>11} {'belief m':>9} {'(shift s)':>9} {'slot belief m':>13} "
        f"{'ff m/s':>7} {'vel trk m/s':>11} {'(lag s)':>7} {'own m':>6}"
    )
    lines = [head]
    for name, b in budget.items():
        if not b.get("n_samples"):
            lines.append(f"{name:>8}  no samples while following")
            continue
        lines.append(
            f"{name:>8} {b['total_rms_m']:11.2f} {b['belief_rms_at_best_shift_m']:9.2f} "
            f"{b['belief_best_shift_s']:+9.2f} {b['slot_belief_rms_m']:13.2f} {b['feed_forward_rms_m_s']:7.2f} "
            f"{b['velocity_tracking_rms_at_best_lag_m_s']:11.2f} {b['velocity_best_lag_s']:7.2f} "
            f"{b['own_state_rms_m']:6.2f}"
        )
    return "\n".join(lines)


def budget_command(run_dir: Path) -> int:
    """``swarm-follow report --budget RUN_DIR``: print the budget, write ``RUN_DIR/budget.json``."""
    budget = run_budget(run_dir)
    print(format_budget(budget))
    path = Path(run_dir) / BUDGET_JSON
    try:
        path.write_text(json.dumps(budget, indent=2, allow_nan=True) + "\n", encoding="utf-8")
    except OSError as exc:
        raise runlog.RunLogError(f"cannot write {path}: {exc.strerror or exc}") from exc
    print(f"written: {path}")
    return 0


__all__ = ["BUDGET_JSON", "budget_command", "follower_budget", "format_budget", "run_budget"]
