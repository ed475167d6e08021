"""The benchmark's claims and targets as checks (PASS / FAIL / NOT EVALUATED with the numbers): the
thesis' ordering (:func:`evaluate_reproduction`), issue 5's targets and issue 17's virtual-time speeds
(:func:`evaluate_targets`), the per-mission table (:func:`mission_report`). They read only result rows,
so they also work on an old flights.csv."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from swarm_follow.bench.flight import COPTER_ACCEL_LIMIT_M_S2, SLOT_SPEED_LIMIT_M_S
from swarm_follow.bench.matrix import (
    DEFAULT_ESTIMATOR,
    DEFAULT_LAW,
    FINE_PERIOD_S,
    FORMATION,
    MISSION_FOLLOWERS,
    REFERENCE_MISSION,
    SPACING_M,
    THESIS_LAWS,
    THESIS_PERIOD_S,
)

__all__ = [
    "Check",
    "evaluate_reproduction",
    "evaluate_targets",
    "format_checks",
    "mission_report",
    "speed_check",
    "speed_summary",
]

# "slightly better" = 0 < relative RMS improvement <= SLIGHT_MAX; "much better" = improvement > SLIGHT_MAX.
SLIGHT_MAX = 0.30
OVERSHOOT_MIN_M = 0.5


@dataclass
class Check:
    """One claim or target: PASS / FAIL / NOT EVALUATED (no matching flight), with the numbers."""

    name: str
    claim: str
    status: str
    detail: str
    measured: float = math.nan
    threshold: float = math.nan

    @property
    def passed(self) -> bool:
        return self.status == "PASS"


def select_rows(rows: pd.DataFrame, **conditions: Any) -> pd.DataFrame:
    """The ok rows matching every condition (strings exactly, numbers approximately; no law parameters
    unless ``params`` is given)."""
    if rows.empty:
        return rows
    mask = np.ones(len(rows), dtype=bool)
    if "status" in rows:
        mask &= rows["status"].astype(str).eq("ok").to_numpy()
    conditions.setdefault("params", "")
    for key, value in conditions.items():
        if key not in rows:
            return rows.iloc[0:0]
        col = rows[key]
        if isinstance(value, str):
            mask &= col.fillna("").astype(str).eq(value).to_numpy()
        else:
            mask &= np.isclose(col.to_numpy(float), float(value))
    return rows[mask]


def _rms(rows: pd.DataFrame, **conditions: Any) -> float:
    sel = select_rows(rows, **conditions)
    return float(sel["rms_error_m"].iloc[0]) if len(sel) else math.nan


def reference_conditions(**extra: Any) -> dict[str, Any]:
    """The reference conditions (base mission, 1 follower, no loss or latency, linear 50 m) and ``extra``."""
    d: dict[str, Any] = {
        "mission": REFERENCE_MISSION,
        "followers": 1,
        "loss": 0.0,
        "latency_s": 0.0,
        "jitter_s": 0.0,
        "formation": FORMATION,
        "spacing_m": SPACING_M,
    }
    d.update(extra)
    return d


def not_evaluated(name: str, claim: str, what: str) -> Check:
    """The check of a claim that no successful flight could evaluate."""
    return Check(name, claim, "NOT EVALUATED", f"no successful flight for {what}")


def evaluate_reproduction(rows: pd.DataFrame, period_s: float = THESIS_PERIOD_S) -> list[Check]:
    """The thesis' ordering on upv_followme at ``period_s`` (1 follower, no loss, estimator ``none``):
    v0 worst; v1 slightly better than v0 (0 < improvement ≤ 30 %); v2 much better than v1 (> 30 %) and
    overshooting (the largest overshoot of the four, > 0.5 m); v3 best of the four; prediction makes v3
    worse (every swept T > 0 has a larger RMS than T = 0)."""
    ref = reference_conditions(period_s=period_s, estimator="none")
    rms = {law: _rms(rows, controller=law, **ref) for law in THESIS_LAWS}
    text = ", ".join(f"{law} {v:.2f} m" for law, v in rms.items())
    checks: list[Check] = []

    def have(*laws: str) -> bool:
        return all(math.isfinite(rms[law]) for law in laws)

    claim = "v0 followme is the worst of the four"
    if have(*THESIS_LAWS):
        ok = rms["followme"] >= max(rms.values())
        checks.append(Check("v0_worst", claim, "PASS" if ok else "FAIL", f"RMS {text}", rms["followme"]))
    else:
        checks.append(not_evaluated("v0_worst", claim, "all four thesis laws"))
    claim = f"v1 predict slightly better than v0 (0 < improvement ≤ {SLIGHT_MAX:.0%})"
    if have("followme", "predict"):
        gain = 1.0 - rms["predict"] / rms["followme"]
        ok = 0.0 < gain <= SLIGHT_MAX
        detail = f"predict {rms['predict']:.2f} m vs followme {rms['followme']:.2f} m: {gain:+.0%}"
        checks.append(Check("v1_slightly_better", claim, "PASS" if ok else "FAIL", detail, gain, SLIGHT_MAX))
    else:
        checks.append(not_evaluated("v1_slightly_better", claim, "followme and predict"))
    claim = f"v2 velocity much better than v1 (improvement > {SLIGHT_MAX:.0%})"
    if have("predict", "velocity"):
        gain = 1.0 - rms["velocity"] / rms["predict"]
        detail = f"velocity {rms['velocity']:.2f} m vs predict {rms['predict']:.2f} m: {gain:+.0%}"
        checks.append(Check("v2_much_better", claim, "PASS" if gain > SLIGHT_MAX else "FAIL", detail, gain))
    else:
        checks.append(not_evaluated("v2_much_better", claim, "predict and velocity"))
    claim = f"v2 velocity overshoots (largest overshoot of the four, > {OVERSHOOT_MIN_M} m)"
    over = {}
    for law in THESIS_LAWS:
        sel = select_rows(rows, controller=law, **ref)
        over[law] = float(sel["overshoot_m"].iloc[0]) if len(sel) and "overshoot_m" in sel else math.nan
    if all(math.isfinite(v) for v in over.values()):
        ok = over["velocity"] >= max(over.values()) and over["velocity"] > OVERSHOOT_MIN_M
        detail = "overshoot " + ", ".join(f"{law} {v:.2f} m" for law, v in over.items())
        checks.append(Check("v2_overshoot", claim, "PASS" if ok else "FAIL", detail, over["velocity"]))
    else:
        checks.append(not_evaluated("v2_overshoot", claim, "all four thesis laws"))
    claim = "v3 pid is the best of the four"
    if have(*THESIS_LAWS):
        ok = rms["pid"] <= min(rms.values())
        checks.append(Check("v3_best", claim, "PASS" if ok else "FAIL", f"RMS {text}", rms["pid"]))
    else:
        checks.append(not_evaluated("v3_best", claim, "all four thesis laws"))
    claim = "prediction makes v3 worse (RMS at every T > 0 above T = 0)"
    sweep = prediction_sweep(rows, "pid", period_s)
    base = sweep.get(0.0, math.nan)
    others = {t: v for t, v in sweep.items() if t > 0.0}
    if math.isfinite(base) and others:
        ok = all(v > base for v in others.values())
        detail = "pid RMS by T: " + ", ".join(f"T={t:g} s {v:.2f} m" for t, v in sorted(sweep.items()))
        checks.append(
            Check("v3_prediction_worse", claim, "PASS" if ok else "FAIL", detail, min(others.values()), base)
        )
    else:
        checks.append(not_evaluated("v3_prediction_worse", claim, "pid at T = 0 and some T > 0"))
    return checks


def prediction_sweep(
    rows: pd.DataFrame, law: str, period_s: float, column: str = "rms_error_m"
) -> dict[float, float]:
    """``column`` (RMS by default) by prediction time T for ``law`` at the thesis conditions: the flights
    whose only law parameter (if any) is ``prediction_s``."""
    if rows.empty or "prediction_s" not in rows:
        return {}
    ref = reference_conditions(period_s=period_s, estimator="none", controller=law)
    out: dict[float, float] = {}
    for _, r in rows.iterrows():
        if str(r.get("status", "ok")) != "ok" or not all(same_value(r.get(k), v) for k, v in ref.items()):
            continue
        params = r.get("params")
        names = (
            {p.split("=")[0] for p in str(params).split(",")} if isinstance(params, str) and params else set()
        )
        if names <= {"prediction_s"} and math.isfinite(float(r["prediction_s"])):
            out[float(r["prediction_s"])] = float(r[column])
    return dict(sorted(out.items()))


def evaluate_targets(rows: pd.DataFrame) -> list[Check]:
    """Issue 5's targets for the default law (``ffpid`` with ``kalman``) on upv_followme, linear, 50 m,
    1 follower, plus issue 17's virtual-time speeds of 1 master + 3 followers and 1 master + 1 follower."""
    law = {"controller": DEFAULT_LAW, "estimator": DEFAULT_ESTIMATOR}
    checks: list[Check] = []
    fine = select_rows(rows, **law, **reference_conditions(period_s=FINE_PERIOD_S))

    def measured(name: str, claim: str, value: float, threshold: float, detail: str) -> Check:
        if not math.isfinite(value):
            return not_evaluated(name, claim, detail)
        status = "PASS" if value <= threshold else "FAIL"
        return Check(name, claim, status, f"{detail}: {value:.3g} (target ≤ {threshold:g})", value, threshold)

    rms_fine = float(fine["rms_error_m"].iloc[0]) if len(fine) else math.nan
    max_fine = float(fine["max_error_m"].iloc[0]) if len(fine) else math.nan
    checks.append(measured("rms_0.1s", "period 0.1 s, no loss: RMS ≤ 0.5 m", rms_fine, 0.5, "RMS m"))
    checks.append(measured("max_0.1s", "period 0.1 s, no loss: max ≤ 2.0 m", max_fine, 2.0, "max m"))
    pid = _rms(rows, controller="pid", estimator="none", **reference_conditions(period_s=FINE_PERIOD_S))
    claim = "period 0.1 s: RMS ≥ 10× lower than v3 pid"
    if math.isfinite(pid) and math.isfinite(rms_fine) and rms_fine > 0:
        ratio = pid / rms_fine
        detail = f"pid {pid:.2f} m / {DEFAULT_LAW} {rms_fine:.2f} m = {ratio:.1f}× (target ≥ 10×)"
        checks.append(Check("vs_pid_10x", claim, "PASS" if ratio >= 10.0 else "FAIL", detail, ratio, 10.0))
    else:
        checks.append(not_evaluated("vs_pid_10x", claim, f"{DEFAULT_LAW} and pid at 0.1 s"))
    slow = _rms(rows, **law, **reference_conditions(period_s=THESIS_PERIOD_S))
    checks.append(measured("rms_1.0s", "period 1.0 s: RMS ≤ 1.5 m", slow, 1.5, "RMS m"))
    lossy = _rms(rows, **law, **reference_conditions(period_s=FINE_PERIOD_S, loss=0.3))
    claim = "30 % loss at 0.1 s: RMS ≤ 1.5× lossless"
    if math.isfinite(lossy) and math.isfinite(rms_fine) and rms_fine > 0:
        ratio = lossy / rms_fine
        detail = f"{lossy:.2f} m / {rms_fine:.2f} m = {ratio:.2f}× (target ≤ 1.5×)"
        checks.append(Check("loss_30", claim, "PASS" if ratio <= 1.5 else "FAIL", detail, ratio, 1.5))
    else:
        checks.append(not_evaluated("loss_30", claim, "30 % loss and lossless at 0.1 s"))
    late = _rms(rows, **law, **reference_conditions(period_s=FINE_PERIOD_S, latency_s=0.2, jitter_s=0.05))
    checks.append(measured("latency_200ms", "200 ms latency + 50 ms jitter: RMS ≤ 2 m", late, 2.0, "RMS m"))
    checks.append(speed_check(rows, 3, VIRTUAL_SPEED_TARGET_3, "virtual_speed"))
    checks.append(speed_check(rows, 1, VIRTUAL_SPEED_TARGET_1, "virtual_speed_1"))
    return checks


VIRTUAL_SPEED_TARGET_3 = 100.0
"""Issue 17: virtual time ≥ 100× real time for 1 master + 3 followers (median over the flights)."""
VIRTUAL_SPEED_TARGET_1 = 250.0
"""Issue 17: virtual time ≥ 250× real time for 1 master + 1 follower (median over the flights)."""


def speed_check(rows: pd.DataFrame, followers: int, target: float, name: str) -> Check:
    """The virtual-time speed (sim / wall) of the ok flights with ``followers`` followers: PASS when the
    median reaches ``target``; the detail gives the median, the minimum and the number of flights."""
    plural = "s" if followers > 1 else ""
    claim = f"virtual time ≥ {target:.0f}× real time for 1 master + {followers} follower{plural}"
    sel = rows[(rows.get("followers", pd.Series(dtype=float)) == followers)] if not rows.empty else rows
    if "status" in sel:
        sel = sel[sel["status"].astype(str).eq("ok")]
    if not len(sel) or "speed_factor" not in sel:
        return not_evaluated(name, claim, f"{followers} follower{plural}")
    factor = sel["speed_factor"].astype(float)
    median = float(factor.median())
    detail = f"median {median:.0f}×, min {float(factor.min()):.0f}× over {len(sel)} flights (target median ≥ {target:.0f}×)"
    detail += _reference_note(sel)
    return Check(name, claim, "PASS" if median >= target else "FAIL", detail, median, target)


def _frame_suffix(rate: Any) -> str:
    """How a bench row's frame turned: governed (auto, logged NaN), ungoverned (inf), or a fixed cap."""
    if isinstance(rate, float) and math.isnan(rate):
        return ", governed"
    return ", ungoverned" if rate == math.inf else f", turn ≤ {rate:g}°/s"


def mission_report(rows: pd.DataFrame, followers: int = MISSION_FOLLOWERS) -> pd.DataFrame:
    """Per mission, the default law with ``followers`` followers at 0.1 s: worst p95/RMS and the slot's
    required speed and acceleration against the copter's limits (``physics_limited``, ``limit_reason``)."""
    law = DEFAULT_LAW
    sel = select_rows(
        rows, controller=law, period_s=FINE_PERIOD_S, followers=followers, loss=0.0, latency_s=0.0
    )
    out = []
    for _, r in sel.iterrows():
        reasons = []
        if r["slot_speed_max_m_s"] > SLOT_SPEED_LIMIT_M_S:
            reasons.append(
                f"slot speed {r['slot_speed_max_m_s']:.1f} m/s > {SLOT_SPEED_LIMIT_M_S:g} m/s "
                f"for {r['time_above_speed_limit_s']:.1f} s"
            )
        if r["slot_accel_max_m_s2"] > COPTER_ACCEL_LIMIT_M_S2:
            reasons.append(
                f"slot accel {r['slot_accel_max_m_s2']:.1f} m/s² > {COPTER_ACCEL_LIMIT_M_S2:g} m/s²"
            )
        rate = r.get("formation_turn_rate_deg_s", math.nan)
        heading = r.get("formation_heading", "master")
        out.append(
            {
                "mission": r["mission"],
                "estimator": r["estimator"],
                "frame": f"{heading}{'' if heading == 'fixed' else _frame_suffix(rate)}",
                "rms_error_frame_m": r.get("rms_error_frame_m", math.nan),
                "p95_error_m": r["p95_error_m"],
                "rms_error_m": r["rms_error_m"],
                "max_error_m": r["max_error_m"],
                "slot_speed_max_m_s": r["slot_speed_max_m_s"],
                "slot_accel_max_m_s2": r["slot_accel_max_m_s2"],
                "physics_limited": bool(reasons),
                "limit_reason": "; ".join(reasons) if reasons else "within limits",
            }
        )
    return pd.DataFrame(out)


def format_checks(checks: Sequence[Check]) -> str:
    """One line per check: ``PASS  name: claim — numbers``."""
    return "\n".join(f"{c.status:<13} {c.name}: {c.claim} — {c.detail}" for c in checks)


def speed_summary(rows: pd.DataFrame) -> str:
    """Virtual-time speed factor (sim / wall) by number of followers, and the machine's reference timing."""
    ok = rows[rows["status"].astype(str).eq("ok")] if "status" in rows else rows
    if ok.empty:
        return "no successful flights"
    parts = []
    for n, g in ok.groupby("followers"):
        f = g["speed_factor"]
        parts.append(
            f"{int(n)} follower(s): median {f.median():.0f}×, min {f.min():.0f}× over {len(g)} flights "
            f"(wall {g['wall_time_s'].median():.1f} s per flight)"
        )
    return "; ".join(parts) + _reference_note(ok)


def _reference_note(rows: pd.DataFrame) -> str:
    """``, machine: reference work N µs`` (the median over ``rows``' flights of
    :func:`swarm_follow.bench.reference.reference_back_to_back_us`), or nothing for rows without it."""
    if "reference_us" not in rows:
        return ""
    values = rows["reference_us"].astype(float).dropna()
    return f", machine: reference work {float(values.median()):.0f} µs" if len(values) else ""


def same_value(a: Any, b: Any) -> bool:
    """Equal as strings when ``b`` is one, else approximately equal as numbers (False if not numbers)."""
    if isinstance(b, str):
        return str(a) == b
    try:
        return math.isclose(float(a), float(b))
    except (TypeError, ValueError):
        return False
