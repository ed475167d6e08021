"""Formation metrics, defined once: run summaries, the benchmark and the tests all call these.

Slot error (the project's figure of merit)
------------------------------------------
The follower's slot is the master's *true* position plus the formation offset rotated by the master's *true*
compass heading ψ at the same instant (body offset ``right_m`` = x, ``forward_m`` = y, ``down_m``)::

    slot_n = master_n − right·sinψ + forward·cosψ
    slot_e = master_e + right·cosψ + forward·sinψ
    slot_d = master_d + down

and the slot error is ``|follower − slot|`` (:func:`slot_error_ned_m` the vector, :func:`error_norm_m` its
length: 3-D, or ``horizontal=True`` for the N/E part only). The master's truth is sampled at its own times;
it is interpolated at each follower sample time: position linearly, heading linearly on the *unwrapped* angle (so a master turning through ±π interpolates
the short way, as it really turned). Follower samples outside the master's time span give NaN, which the
summaries ignore. The run summary reports both ``rms_error_m`` (3-D) and ``rms_error_h_m`` (horizontal).

Only the following phase counts: from the master's first mission command to its last
(:func:`phase_mask`; the run log marks it ``phase == "mission"`` in the master's log).

Slot error against the formation frame
--------------------------------------
The slots turn with the *formation frame* (:mod:`swarm_follow.core.formation_frame`), a governed heading every
follower computes from the master's packets and logs (``frame_heading_rad``). :func:`frame_slot_error_ned_m` is
the follower against the slot laid out from the master's *true* position and that heading: what the system
promises. Beside the error against the true heading it separates the follower's tracking (this one) from
the formation's deliberate lag behind a master that yaws faster than the slots can fly.

Turns
-----
:func:`formation_turns` finds the intervals where the frame turns (rate ≥ ``min_rate_rad_s`` for at least
``min_turn_s``, gaps shorter than ``merge_gap_s`` merged) and, for each, the re-form time: from the turn's
start until every follower is within ``threshold_m`` (horizontal) of its frame slot, after the turn's end,
for ``hold_s``; and the closest approach between any two vehicles, the master included, from its start to
re-forming.

Belief error (the thesis' measure)
----------------------------------
The thesis measured the follower against the slot computed from the follower's own latest belief of the
master (its last packet or its estimator's prediction). :func:`belief_error_m` is that: follower position
versus the belief slot the follower logs. It hides the follower's lag behind a stale packet, so it is
reported beside the true slot error, never instead of it.

Separation
----------
:func:`min_separation_m` treats each track as piecewise linear between its samples. For a pair it merges
both sample times over their common interval; on each sub-interval the relative position is then linear in
time, so the closest approach is found exactly in closed form (no grid-step error: two tracks that cross
between samples give 0).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from itertools import combinations
from typing import TypeAlias

import numpy as np
import numpy.typing as npt

from swarm_follow.core.geo import wrap_pi

FloatArray: TypeAlias = npt.NDArray[np.float64]
BoolArray: TypeAlias = npt.NDArray[np.bool_]
ArrayLike: TypeAlias = npt.ArrayLike


def _as_times(t_s: ArrayLike, name: str) -> FloatArray:
    t = np.asarray(t_s, dtype=np.float64).reshape(-1)
    return t


def _as_ned(ned_m: ArrayLike, n: int, name: str) -> FloatArray:
    a = np.asarray(ned_m, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3 or a.shape[0] != n:
        raise ValueError(f"{name} must have shape ({n}, 3), got {a.shape}")
    return a


def phase_mask(t_s: ArrayLike, start_s: float, end_s: float) -> BoolArray:
    """True for samples with ``start_s ≤ t ≤ end_s`` (inclusive)."""
    t = np.asarray(t_s, dtype=np.float64)
    return np.asarray((t >= start_s) & (t <= end_s), dtype=np.bool_)


def interpolate_pose(
    t_s: ArrayLike, ned_m: ArrayLike, heading_rad: ArrayLike, at_t_s: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """Interpolate a vehicle's pose at ``at_t_s``: NED linearly, heading on the unwrapped angle.

    Returns ``(ned_m (M, 3), heading_rad (M,))``; the heading is wrapped to [-π, π). Times outside
    ``[t_s[0], t_s[-1]]`` give NaN rows. ``t_s`` must be increasing (ties and NaN samples are dropped).
    """
    t = _as_times(t_s, "t_s")
    p = _as_ned(ned_m, t.size, "ned_m")
    h = np.asarray(heading_rad, dtype=np.float64).reshape(-1)
    if h.size != t.size:
        raise ValueError(f"heading_rad must have {t.size} samples, got {h.size}")
    at = np.asarray(at_t_s, dtype=np.float64).reshape(-1)
    ok = np.isfinite(t) & np.all(np.isfinite(p), axis=1) & np.isfinite(h)
    t, p, h = t[ok], p[ok], h[ok]
    if t.size and np.any(np.diff(t) < 0):
        raise ValueError("t_s must be non-decreasing")
    if t.size:
        keep = np.concatenate([[True], np.diff(t) > 0])
        t, p, h = t[keep], p[keep], h[keep]
    out_p = np.full((at.size, 3), np.nan)
    out_h = np.full(at.size, np.nan)
    if t.size == 0:
        return out_p, out_h
    inside = (at >= t[0]) & (at <= t[-1])
    ai = at[inside]
    for i in range(3):
        out_p[inside, i] = np.interp(ai, t, p[:, i])
    hu = np.unwrap(h)
    out_h[inside] = wrap_pi(np.interp(ai, t, hu))
    return out_p, out_h


def slot_position_ned_m(
    master_ned_m: ArrayLike,
    master_heading_rad: ArrayLike,
    offset_body_m: ArrayLike,
    offset_down_m: ArrayLike = 0.0,
) -> FloatArray:
    """Slot positions (M, 3) from master NED (M, 3), heading (M,), body offset ``(right_m, forward_m)``
    (shape (2,) or (M, 2)) and down offset (scalar or (M,)); formula in the module docstring."""
    m = np.asarray(master_ned_m, dtype=np.float64).reshape(-1, 3)
    psi = np.asarray(master_heading_rad, dtype=np.float64).reshape(-1)
    off = np.asarray(offset_body_m, dtype=np.float64)
    off = np.broadcast_to(off.reshape(-1, 2) if off.ndim == 2 else off.reshape(1, 2), (m.shape[0], 2))
    down = np.broadcast_to(np.asarray(offset_down_m, dtype=np.float64).reshape(-1), (m.shape[0],))
    right, fwd = off[:, 0], off[:, 1]
    s, c = np.sin(psi), np.cos(psi)
    slot = np.empty_like(m)
    slot[:, 0] = m[:, 0] - right * s + fwd * c
    slot[:, 1] = m[:, 1] + right * c + fwd * s
    slot[:, 2] = m[:, 2] + down
    return slot


def slot_error_ned_m(
    master_t_s: ArrayLike,
    master_ned_m: ArrayLike,
    master_heading_rad: ArrayLike,
    follower_t_s: ArrayLike,
    follower_ned_m: ArrayLike,
    offset_body_m: ArrayLike,
    offset_down_m: ArrayLike = 0.0,
) -> FloatArray:
    """Error vector follower − true slot (M, 3), NaN where the master's truth does not cover the sample."""
    ft = _as_times(follower_t_s, "follower_t_s")
    fp = _as_ned(follower_ned_m, ft.size, "follower_ned_m")
    off = np.asarray(offset_body_m, dtype=np.float64)
    if off.ndim == 2 and off.shape != (ft.size, 2):
        raise ValueError(f"offset_body_m must have shape (2,) or ({ft.size}, 2), got {off.shape}")
    if off.ndim < 2 and off.size != 2:
        raise ValueError(f"offset_body_m must be (right_m, forward_m), got shape {off.shape}")
    mp, mh = interpolate_pose(master_t_s, master_ned_m, master_heading_rad, ft)
    return fp - slot_position_ned_m(mp, mh, off, offset_down_m)


def frame_slot_error_ned_m(
    master_t_s: ArrayLike,
    master_ned_m: ArrayLike,
    follower_t_s: ArrayLike,
    follower_ned_m: ArrayLike,
    frame_heading_rad: ArrayLike,
    offset_body_m: ArrayLike,
    offset_down_m: ArrayLike = 0.0,
) -> FloatArray:
    """Error vector follower − slot (M, 3), the slot laid out from the master's true position at the same
    instant and the formation frame heading the follower logged for that sample (M,). NaN outside the
    master's time span and where the frame is unknown."""
    ft = _as_times(follower_t_s, "follower_t_s")
    fp = _as_ned(follower_ned_m, ft.size, "follower_ned_m")
    psi = np.asarray(frame_heading_rad, dtype=np.float64).reshape(-1)
    if psi.size != ft.size:
        raise ValueError(f"frame_heading_rad must have {ft.size} samples, got {psi.size}")
    mt = _as_times(master_t_s, "master_t_s")
    mp, _ = interpolate_pose(mt, master_ned_m, np.zeros(mt.size), ft)
    return fp - slot_position_ned_m(mp, psi, offset_body_m, offset_down_m)


def error_norm_m(error_ned_m: FloatArray, *, horizontal: bool = False) -> FloatArray:
    """The length (M,) of each error vector (M, 3), e.g. :func:`slot_error_ned_m`'s: 3-D, or N/E only with
    ``horizontal=True``. NaN where the vector is."""
    e = error_ned_m
    return np.asarray(np.linalg.norm(e[:, :2] if horizontal else e, axis=1), dtype=np.float64)


def formation_turns(
    t_s: ArrayLike,
    frame_rate_rad_s: ArrayLike,
    frame_error_m: Mapping[str, tuple[ArrayLike, ArrayLike]],
    tracks: Mapping[str, tuple[ArrayLike, ArrayLike]],
    *,
    min_rate_rad_s: float = math.radians(0.5),
    min_turn_s: float = 1.0,
    merge_gap_s: float = 2.0,
    threshold_m: float = 1.0,
    hold_s: float = 1.0,
) -> list[dict[str, float]]:
    """The formation's turns (module docstring): ``[{start_s, end_s, turn_s, reform_s, min_separation_m}]``.

    ``t_s``/``frame_rate_rad_s``: one follower's log of the frame's rate (every follower computes the same
    frame); ``frame_error_m``: per follower ``(t_s, error_m)`` against its frame slot; ``tracks``: every
    vehicle's ``(t_s, ned_m)`` for the separation. ``reform_s`` is NaN when the swarm never re-forms.
    """
    t = _as_times(t_s, "t_s")
    rate = np.abs(np.asarray(frame_rate_rad_s, dtype=np.float64).reshape(-1))
    turning = np.isfinite(rate) & (rate >= min_rate_rad_s)
    spans: list[list[float]] = []
    for i in np.flatnonzero(turning):
        if spans and t[i] - spans[-1][1] <= merge_gap_s:
            spans[-1][1] = float(t[i])
        else:
            spans.append([float(t[i]), float(t[i])])
    out: list[dict[str, float]] = []
    for start_s, end_s in spans:
        if end_s - start_s < min_turn_s:
            continue
        reformed_s = _all_within_after(frame_error_m, end_s, threshold_m, hold_s)
        until_s = reformed_s if math.isfinite(reformed_s) else math.inf
        window = {}
        for name, (tt, pp) in tracks.items():
            tt_a = _as_times(tt, name)
            keep = (tt_a >= start_s) & (tt_a <= until_s)
            window[name] = (tt_a[keep], np.asarray(pp, dtype=np.float64).reshape(-1, 3)[keep])
        sep, _, _ = min_separation_m(window)
        out.append(
            {
                "start_s": start_s,
                "end_s": end_s,
                "turn_s": end_s - start_s,
                "reform_s": reformed_s - start_s,
                "min_separation_m": sep,
            }
        )
    return out


def _all_within_after(
    errors: Mapping[str, tuple[ArrayLike, ArrayLike]], after_s: float, threshold_m: float, hold_s: float
) -> float:
    """First time ≥ ``after_s`` from which every follower's error stays ≤ ``threshold_m`` for ``hold_s``
    (NaN if there is none)."""
    series = []
    for tt, ee in errors.values():
        t = _as_times(tt, "t_s")
        e = np.asarray(ee, dtype=np.float64).reshape(-1)
        keep = t >= after_s
        series.append((t[keep], e[keep]))
    candidate = after_s
    while True:
        latest = candidate
        for t, e in series:  # each follower's first settled time from the candidate on
            keep = t >= candidate
            if not np.any(keep):
                return float("nan")
            settle = time_to_settle_s(t[keep], e[keep], threshold_m, hold_s)
            if not math.isfinite(settle):
                return float("nan")
            latest = max(latest, float(t[keep][0]) + settle)
        if all(_within(t, e, latest, hold_s, threshold_m) for t, e in series):
            return latest
        candidate = latest + 0.05


def _within(t: FloatArray, e: FloatArray, from_s: float, hold_s: float, threshold_m: float) -> bool:
    span = (t >= from_s) & (t <= from_s + hold_s)
    return bool(np.any(span)) and bool(np.all(np.isfinite(e[span]) & (e[span] <= threshold_m)))


def belief_error_m(
    follower_ned_m: ArrayLike, belief_slot_ned_m: ArrayLike, *, horizontal: bool = False
) -> FloatArray:
    """The thesis' error (M,): follower position versus the slot from its own belief of the master."""
    f = np.asarray(follower_ned_m, dtype=np.float64).reshape(-1, 3)
    b = _as_ned(belief_slot_ned_m, f.shape[0], "belief_slot_ned_m")
    e = f - b
    return np.asarray(np.linalg.norm(e[:, :2] if horizontal else e, axis=1), dtype=np.float64)


def distance_m(
    a_t_s: ArrayLike, a_ned_m: ArrayLike, b_t_s: ArrayLike, b_ned_m: ArrayLike, *, horizontal: bool = False
) -> FloatArray:
    """Distance from each sample of track ``b`` to track ``a`` interpolated at the same time (NaN outside)."""
    bt = _as_times(b_t_s, "b_t_s")
    bp = _as_ned(b_ned_m, bt.size, "b_ned_m")
    at = _as_times(a_t_s, "a_t_s")
    ap, _ = interpolate_pose(at, a_ned_m, np.zeros(at.size), bt)
    return error_norm_m(bp - ap, horizontal=horizontal)


def summarize_errors(err_m: ArrayLike) -> dict[str, float | int]:
    """``rms_error_m, p95_error_m, max_error_m, mean_error_m, n_samples`` over the finite samples (NaN values
    when there are none)."""
    e = np.asarray(err_m, dtype=np.float64).reshape(-1)
    e = e[np.isfinite(e)]
    if e.size == 0:
        nan = float("nan")
        return {
            "rms_error_m": nan,
            "p95_error_m": nan,
            "max_error_m": nan,
            "mean_error_m": nan,
            "n_samples": 0,
        }
    return {
        "rms_error_m": float(np.sqrt(np.mean(e * e))),
        "p95_error_m": float(np.percentile(e, 95)),
        "max_error_m": float(np.max(e)),
        "mean_error_m": float(np.mean(e)),
        "n_samples": int(e.size),
    }


def time_to_settle_s(t_s: ArrayLike, err_m: ArrayLike, threshold_m: float, hold_s: float) -> float:
    """Seconds from ``t_s[0]`` to the first sample after which the error stays ≤ ``threshold_m`` for at
    least ``hold_s`` (consecutive samples; NaN samples break a run). 0 when settled from the start; NaN if
    it never settles for that long."""
    t = _as_times(t_s, "t_s")
    e = np.asarray(err_m, dtype=np.float64).reshape(-1)
    if e.size != t.size:
        raise ValueError(f"err_m must have {t.size} samples, got {e.size}")
    if t.size == 0:
        return float("nan")
    within = np.isfinite(e) & (e <= threshold_m)
    start: int | None = None
    for i in range(t.size):
        if within[i]:
            if start is None:
                start = i
            if t[i] - t[start] >= hold_s:
                return float(t[start] - t[0])
        else:
            start = None
    return float("nan")


def min_separation_m(
    tracks: Mapping[str, tuple[ArrayLike, ArrayLike]],
    *,
    involving: str | None = None,
    horizontal: bool = False,
) -> tuple[float, tuple[str, str] | None, float]:
    """Closest approach between any two tracks ``{name: (t_s (K,), ned_m (K, 3))}``.

    Returns ``(distance_m, (name_a, name_b), t_s)``; ``involving`` restricts to pairs with that name.
    Exact for piecewise-linear tracks (see module docstring). ``(nan, None, nan)`` when no pair overlaps
    in time.
    """
    clean: dict[str, tuple[FloatArray, FloatArray]] = {}
    for name, (t_s, ned_m) in tracks.items():
        t = _as_times(t_s, name)
        p = _as_ned(ned_m, t.size, f"{name} ned_m")
        ok = np.isfinite(t) & np.all(np.isfinite(p), axis=1)
        t, p = t[ok], p[ok]
        if t.size and np.any(np.diff(t) < 0):
            raise ValueError(f"{name}: t_s must be non-decreasing")
        if t.size:
            keep = np.concatenate([[True], np.diff(t) > 0])
            t, p = t[keep], p[keep]
        if horizontal:
            p = p.copy()
            p[:, 2] = 0.0
        clean[name] = (t, p)
    best: tuple[float, tuple[str, str] | None, float] = (float("nan"), None, float("nan"))
    for a, b in combinations(clean, 2):
        if involving is not None and involving not in (a, b):
            continue
        ta, pa = clean[a]
        tb, pb = clean[b]
        if ta.size == 0 or tb.size == 0:
            continue
        lo, hi = max(ta[0], tb[0]), min(ta[-1], tb[-1])
        if lo > hi:
            continue
        grid = np.union1d(ta[(ta >= lo) & (ta <= hi)], tb[(tb >= lo) & (tb <= hi)])
        grid = np.union1d(grid, [lo, hi])
        r = np.column_stack([np.interp(grid, ta, pa[:, i]) - np.interp(grid, tb, pb[:, i]) for i in range(3)])
        d_here, t_here = _closest_approach(grid, r)
        if not math.isfinite(best[0]) or d_here < best[0]:
            best = (d_here, (a, b), t_here)
    return best


def _closest_approach(grid: FloatArray, r: FloatArray) -> tuple[float, float]:
    """Minimum of |r(t)| for r linear between grid samples: (distance, time)."""
    if grid.size == 1:
        return float(np.linalg.norm(r[0])), float(grid[0])
    r0, r1 = r[:-1], r[1:]
    dr = r1 - r0
    dd = np.einsum("ij,ij->i", dr, dr)
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.where(dd > 0, -np.einsum("ij,ij->i", r0, dr) / dd, 0.0)
    s = np.clip(s, 0.0, 1.0)
    closest = r0 + s[:, None] * dr
    d = np.linalg.norm(closest, axis=1)
    k = int(np.argmin(d))
    t = grid[k] + s[k] * (grid[k + 1] - grid[k])
    return float(d[k]), float(t)


def track_deg(vel_n_m_s: ArrayLike, vel_e_m_s: ArrayLike) -> FloatArray:
    """Course over ground in compass degrees [0, 360) from NED velocity (0 where the vehicle is still)."""
    vn = np.asarray(vel_n_m_s, dtype=np.float64)
    ve = np.asarray(vel_e_m_s, dtype=np.float64)
    return np.asarray(np.degrees(np.arctan2(ve, vn)) % 360.0, dtype=np.float64)


__all__: Sequence[str] = (
    "belief_error_m",
    "distance_m",
    "error_norm_m",
    "frame_slot_error_ned_m",
    "interpolate_pose",
    "min_separation_m",
    "phase_mask",
    "slot_error_ned_m",
    "slot_position_ned_m",
    "summarize_errors",
    "time_to_settle_s",
    "track_deg",
)
