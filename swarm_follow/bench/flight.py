"""One benchmark flight: flown (:func:`fly_spec` in virtual time, :class:`RealtimeFlyer` over real
processes), analysed (:func:`analyse_flight`: error series, overshoot, required slot motion) and turned
into its result rows (:class:`FlightOutcome`)."""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from swarm_follow import runlog, runner
from swarm_follow.bench.matrix import BenchError, FlightSpec
from swarm_follow.bench.reference import reference_back_to_back_us
from swarm_follow.core import controllers, metrics

__all__ = [
    "FlightOutcome",
    "analyse_flight",
    "describe_exception",
    "empty_outcome",
    "fly_spec",
    "outcome_from_logs",
    "outcome_from_result",
]

SLOT_SPEED_LIMIT_M_S = controllers.CommandLimits().max_speed_h_m_s
"""The fastest a follower commands itself horizontally (its command limit)."""
COPTER_ACCEL_LIMIT_M_S2 = controllers.CommandLimits().max_accel_m_s2
"""The hardest a follower changes its own velocity command (its command acceleration limit, 5 m/s²)."""
OVERSHOOT_MIN_SLOT_SPEED_M_S = 1.0
SLOT_ACCEL_WINDOW_S = 0.5


REALTIME_BASE_PORT = 17760
"""Real-time bench runs use their own simulator ports (17760 + 10·i) and broadcast port, so they never mix
with a ``swarm-follow run`` on the default ports on the same host."""
REALTIME_BROADCAST = "127.255.255.255:17650"


@dataclass
class FollowerAnalysis:
    """What :func:`analyse_flight` derives per follower (beyond the run summary)."""

    t_s: np.ndarray
    """Seconds since the master's mission start, mission phase only."""
    error_m: np.ndarray
    """3-D slot error against the master's truth at those times."""
    overshoot_m: float
    slot_speed_max_m_s: float
    slot_accel_max_m_s2: float
    time_above_speed_limit_s: float


def analyse_flight(
    master: pd.DataFrame, followers: Mapping[str, pd.DataFrame]
) -> dict[str, FollowerAnalysis]:
    """Error series, overshoot and required slot motion per follower (docs/design/bench.md), over the mission
    phase. The logs must be in one frame (:func:`swarm_follow.runner.common_frame`)."""
    run = runlog.Run(directory=Path("."), master=master, followers=dict(followers))
    interval = run.mission_interval_s()
    if interval is None:
        raise runlog.RunLogError("no mission phase in the master log")
    start_s, end_s = interval
    m = master.sort_values("t_s", kind="stable")
    mt = m["t_s"].to_numpy(float)
    mp = m[["north_m", "east_m", "down_m"]].to_numpy(float)
    mh = m["heading_rad"].to_numpy(float)
    mv = m[["vel_n_m_s", "vel_e_m_s"]].to_numpy(float)
    rate = m["heading_rate_rad_s"].to_numpy(float) if "heading_rate_rad_s" in m else np.zeros(len(m))
    rate = np.nan_to_num(rate)
    in_phase = metrics.phase_mask(mt, start_s, end_s)
    out: dict[str, FollowerAnalysis] = {}
    for name, df in followers.items():
        f = df.sort_values("t_s", kind="stable")
        f = f[metrics.phase_mask(f["t_s"].to_numpy(float), start_s, end_s)]
        ft = f["t_s"].to_numpy(float)
        fp = f[["north_m", "east_m", "down_m"]].to_numpy(float)
        body = f[["offset_right_m", "offset_forward_m"]].to_numpy(float)
        down = np.nan_to_num(f["offset_down_m"].to_numpy(float)) if "offset_down_m" in f else 0.0
        err_ned = metrics.slot_error_ned_m(mt, mp, mh, ft, fp, body, down)
        err = np.linalg.norm(err_ned, axis=1)
        # Required slot motion on the master's samples, with this follower's (first) offset.
        right_m, forward_m = (float(v) for v in body[0]) if len(body) else (0.0, 0.0)
        s, c = np.sin(mh), np.cos(mh)
        r_n, r_e = -right_m * s + forward_m * c, right_m * c + forward_m * s
        v_slot = np.column_stack([mv[:, 0] - rate * r_e, mv[:, 1] + rate * r_n])
        half = SLOT_ACCEL_WINDOW_S / 2.0
        ahead = np.column_stack([np.interp(mt + half, mt, v_slot[:, i]) for i in range(2)])
        behind = np.column_stack([np.interp(mt - half, mt, v_slot[:, i]) for i in range(2)])
        a_slot = np.linalg.norm(ahead - behind, axis=1) / SLOT_ACCEL_WINDOW_S
        speed = np.linalg.norm(v_slot, axis=1)
        sp, ac, tp = speed[in_phase], a_slot[in_phase], mt[in_phase]
        above = sp > SLOT_SPEED_LIMIT_M_S
        dt = np.diff(tp, append=tp[-1]) if tp.size else tp
        # Overshoot: error along the slot's direction of travel, at the follower's samples.
        v_at = (
            np.column_stack([np.interp(ft, mt, v_slot[:, i]) for i in range(2)])
            if ft.size
            else np.zeros((0, 2))
        )
        v_norm = np.linalg.norm(v_at, axis=1)
        moving = v_norm > OVERSHOOT_MIN_SLOT_SPEED_M_S
        along = np.einsum("ij,ij->i", err_ned[moving, :2], v_at[moving] / v_norm[moving, None])
        along = along[np.isfinite(along)]
        out[name] = FollowerAnalysis(
            t_s=ft - start_s,
            error_m=err,
            overshoot_m=float(max(0.0, along.max())) if along.size else 0.0,
            slot_speed_max_m_s=float(np.nanmax(sp)) if sp.size else math.nan,
            slot_accel_max_m_s2=float(np.nanmax(ac)) if ac.size else math.nan,
            time_above_speed_limit_s=float(np.sum(dt[above])),
        )
    return out


FOLLOWER_METRICS: tuple[str, ...] = (
    "rms_error_m",
    "p95_error_m",
    "max_error_m",
    "rms_error_h_m",
    "rms_error_frame_m",
    "max_error_frame_m",
    "belief_rms_error_m",
    "time_to_settle_s",
    "min_separation_m",
    "commands_sent",
    "packets_received",
)
ANALYSIS_METRICS: tuple[str, ...] = (
    "overshoot_m",
    "slot_speed_max_m_s",
    "slot_accel_max_m_s2",
    "time_above_speed_limit_s",
)


@dataclass
class FlightOutcome:
    """A flown (or failed, or skipped) flight: the flight row, per-follower rows, error series."""

    row: dict[str, Any]
    follower_rows: list[dict[str, Any]] = field(default_factory=list)
    series: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)


def _flight_row(
    spec: FlightSpec, follower_rows: list[dict[str, Any]], sim_time_s: float, wall_time_s: float
) -> dict[str, Any]:
    row: dict[str, Any] = spec.describe()
    frame = pd.DataFrame(follower_rows)

    def worst(col: str, how: Callable[[np.ndarray], float]) -> float:
        if frame.empty or col not in frame:
            return math.nan
        values = frame[col].to_numpy(float)
        return float(how(values))

    for col in ("rms_error_m", "p95_error_m", "max_error_m", "rms_error_h_m", "belief_rms_error_m",
                "rms_error_frame_m", "max_error_frame_m"):  # fmt: skip
        row[col] = worst(col, np.nanmax)
    row["time_to_settle_s"] = worst("time_to_settle_s", np.max)  # NaN (never settled) propagates
    row["min_separation_m"] = worst("min_separation_m", np.nanmin)
    row["commands_sent"] = worst("commands_sent", np.nanmax)
    row["packets_received"] = worst("packets_received", np.nanmax)
    for col in ANALYSIS_METRICS:
        row[col] = worst(col, np.nanmax)
    row["physics_limited"] = bool(
        row["slot_speed_max_m_s"] > SLOT_SPEED_LIMIT_M_S
        or row["slot_accel_max_m_s2"] > COPTER_ACCEL_LIMIT_M_S2
    )
    row["sim_time_s"] = sim_time_s
    row["wall_time_s"] = wall_time_s
    row["speed_factor"] = sim_time_s / wall_time_s if wall_time_s > 0 else math.nan
    return row


def outcome_from_logs(
    spec: FlightSpec,
    master: pd.DataFrame,
    followers: Mapping[str, pd.DataFrame],
    summary: Mapping[str, Mapping[str, Any]],
    *,
    sim_time_s: float,
    wall_time_s: float,
    exit_codes: Mapping[str, int],
) -> FlightOutcome:
    """Turn a flight's logs and run summary into its bench rows (shared by virtual and real-time flights)."""
    problems = [f"{name} exited {code}" for name, code in exit_codes.items() if code != 0]
    missing = [name for name in followers if name not in summary]
    if missing:
        problems.append(f"no summary for follower(s) {', '.join(missing)}")
    analysis: dict[str, FollowerAnalysis] = {}
    try:
        common = runner.common_frame(runlog.Run(Path("."), master, dict(followers)))
        assert common.master is not None
        analysis = analyse_flight(common.master, common.followers)
    except (runlog.RunLogError, KeyError, ValueError) as exc:
        problems.append(f"analysis failed: {exc}")
    follower_rows = []
    for name in followers:
        frow: dict[str, Any] = {"flight_id": spec.flight_id, "follower": name}
        s = summary.get(name, {})
        for col in FOLLOWER_METRICS:
            value = s.get(col)
            frow[col] = math.nan if value is None else value
        a = analysis.get(name)
        for col in ANALYSIS_METRICS:
            frow[col] = getattr(a, col) if a is not None else math.nan
        follower_rows.append(frow)
    row = _flight_row(spec, follower_rows, sim_time_s, wall_time_s)
    row["status"] = "failed" if problems else "ok"
    row["message"] = "; ".join(problems)
    series = {name: (a.t_s, a.error_m) for name, a in analysis.items()}
    return FlightOutcome(row=row, follower_rows=follower_rows, series=series)


def outcome_from_result(
    spec: FlightSpec, result: runner.VirtualResult, exit_codes: Mapping[str, int] | None = None
) -> FlightOutcome:
    """:func:`outcome_from_logs` of a virtual-time flight's result (its own exit codes unless given)."""
    return outcome_from_logs(
        spec,
        result.master,
        result.followers,
        result.summary,
        sim_time_s=result.sim_time_s,
        wall_time_s=result.wall_time_s,
        exit_codes=result.exit_codes if exit_codes is None else exit_codes,
    )


def fly_spec(spec: FlightSpec, **overrides: Any) -> FlightOutcome:
    """Fly one spec in virtual time (in this process) and analyse it. Never raises: a flight that cannot
    be flown comes back with ``status`` skipped or failed and the reason in ``message``. ``overrides``
    go to :meth:`FlightSpec.settings` (e.g. the take-off altitude, a mission file)."""
    started_s = time.perf_counter()
    try:
        settings = spec.settings(**overrides)
    except BenchError as exc:
        return empty_outcome(spec, "skipped", str(exc))
    try:
        result = runner.fly_virtual(settings)
    except Exception as exc:  # one broken flight must not stop the benchmark
        return empty_outcome(spec, "failed", describe_exception(exc), time.perf_counter() - started_s)
    outcome = outcome_from_result(spec, result)
    outcome.row["reference_us"] = reference_back_to_back_us()  # the machine's speed as this flight ended
    stats = result.follower_stats
    for frow in outcome.follower_rows:
        st = stats.get(frow["follower"])
        if st is not None:
            frow["commands_sent_total"] = st.commands_sent
            frow["packets_accepted"] = st.packets_accepted
    return outcome


def describe_exception(exc: BaseException) -> str:
    """``Type: message``; an exception group lists its leaves (``TaskGroup`` failures say what failed)."""
    if isinstance(exc, BaseExceptionGroup):
        leaves = "; ".join(describe_exception(e) for e in exc.exceptions)
        return f"{type(exc).__name__}: {leaves}"
    return f"{type(exc).__name__}: {exc}"


def empty_outcome(spec: FlightSpec, status: str, message: str, wall_time_s: float = 0.0) -> FlightOutcome:
    """The outcome of a flight that did not fly (``status`` skipped or failed, the reason in ``message``)."""
    row = _flight_row(spec, [], math.nan, wall_time_s)
    row["status"] = status
    row["message"] = message
    return FlightOutcome(row=row)


@dataclass
class RealtimeFlyer:
    """Flies a spec over real processes and UDP (``--realtime``) and analyses its run folder."""

    log_root: Path
    backend: str = "embedded"

    def __call__(self, spec: FlightSpec) -> FlightOutcome:
        if spec.loss or spec.latency_s or spec.jitter_s:
            return empty_outcome(spec, "skipped", "loss/latency are modelled in virtual time only")
        try:
            settings = spec.settings(
                log_root=self.log_root,
                base_port=REALTIME_BASE_PORT,
                broadcast=REALTIME_BROADCAST,
                backend=self.backend,
            )
        except BenchError as exc:
            return empty_outcome(spec, "skipped", str(exc))
        started_s = time.perf_counter()
        realtime = runner.RealtimeRun(settings)
        try:
            asyncio.run(realtime.run())
            run = runlog.load_run(realtime.folder.directory)
            summary = runner.summarize(run)
        except Exception as exc:
            return empty_outcome(spec, "failed", describe_exception(exc), time.perf_counter() - started_s)
        wall_s = time.perf_counter() - started_s
        assert run.master is not None
        return outcome_from_logs(
            spec, run.master, run.followers, summary, sim_time_s=wall_s, wall_time_s=wall_s, exit_codes={}
        )
