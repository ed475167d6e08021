"""``swarm-follow bench``: the controller benchmark, the thesis reproduction check and the targets table.

Every flight is a :class:`FlightSpec` (law, law parameters, estimator, mission, broadcast period, packet
loss, latency + jitter, number of followers), flown by :func:`swarm_follow.runner.fly_virtual`: the real
master and follower node code against the embedded simulator on the virtual-time loop, deterministic for a
seed. Flights run in parallel worker processes (``workers``, default 2: this machine has 2 cores).

The default matrix (pruned, not the full cross product)
-------------------------------------------------------
Axes: controllers C, estimators E, missions M, periods P (0.05, 0.1, 0.2, 0.5, 1.0 s), losses L (0, 10,
30 %), network conditions N (no latency, plus every latency > 0 combined with every jitter: by default
200 ms + U(0, 50 ms)). The thesis laws (``followme``, ``predict``, ``velocity``, ``pid``) fly only with the
estimators ``none`` and ``cv`` (as in the thesis); their *primary* estimator is ``none`` (the last packet,
what the thesis did). The default law ``ffpid`` flies with every estimator; its primary one is ``kalman``.
Each block varies one or two axes and holds the others at their **base** value: the reference value when it
is selected (mission ``upv_followme``, loss 0, no latency, the "fine" period 0.1 s and the "thesis" period
1.0 s), else the first selected value (for the thesis period: the largest selected)::

    A  laws × periods                 primary estimator, base mission, no loss, no latency
    B  laws × allowed estimators      at the fine and the thesis period
    C  laws × losses                  at the fine period
    D  laws × network conditions      at the fine period
    E  prediction-time sweeps         predict, velocity, pid × T (PREDICTION_SWEEPS_S), thesis period, ``none``
    F  missions                       the default law, 3 followers, fine period (the per-mission target)
    G  formation frames               F again with the ungoverned frame (turn rate inf, the thesis' slots),
                                      the frame on the course (track) and north-up (fixed), beside F's governed
                                      master heading

Every block uses ``followers`` followers (default 1) except F and G. Duplicates are flown once. With all defaults
this is 95 flights: 67 of 1 follower (15 of them the sweeps) and 28 of 3 followers; about 30 min on this
machine today (2 cores, shared; a 1-follower flight of upv_followme flies at 4–10× real time).
``full=True`` flies the whole cross product C × E (allowed pairs) × M × P × L × N instead (plus E).
``quick=True`` flies four flights (47 s here today, 1.5 min when the machine is loaded): ``ffpid/kalman`` and ``pid/none`` at 0.1 s,
``followme/none`` and ``pid/none`` at 1.0 s, on the base mission (those of them the selection allows).

Law parameters such as the prediction time ``prediction_s`` (:func:`swarm_follow.core.controllers.controller_params`)
reach the nodes through ``RunSettings.controller_params`` when the runner has that field; without it the
sweep flights are recorded as ``skipped``.

Outputs (``out_dir``)
---------------------
``flights.csv``     one row per flight: its settings, then the worst follower's ``rms_error_m``,
                    ``p95_error_m``, ``max_error_m``, ``time_to_settle_s`` (NaN: never settled),
                    ``overshoot_m``, the smallest ``min_separation_m``, ``commands_sent`` (per follower,
                    mission phase), the slot's required speed/acceleration, ``sim_time_s``, ``wall_time_s``
                    and ``speed_factor = sim_time_s / wall_time_s``, ``status`` (ok, failed, skipped)
``followers.csv``   the same metrics per follower
``errors.csv``      slot error vs time of the flights in the error-vs-time figures
``bench.md``        the Markdown tables, the reproduction check and the targets
``*.png`` + ``*.csv`` the figures in the thesis' style and the data behind each

Metrics are :mod:`swarm_follow.core.metrics`' (through :func:`swarm_follow.runner.summarize`): slot error against
the master's *true* pose over the master's mission phase. Two more are defined here:

* **overshoot** ``max(0, max_t e(t)·v̂_slot(t))`` with ``e`` the horizontal error follower − true slot and
  ``v̂_slot`` the slot's direction of travel (samples where the slot moves faster than 1 m/s): how far the
  follower ran *ahead* of its slot. A lagging law has none.
* **required slot motion** ``v_slot = v_master + ψ̇ × r`` (``r`` the offset rotated by the master's
  heading), ``a_slot`` its central difference over 0.5 s, from the master's logged truth. A slot that must
  move faster (12 m/s) or accelerate harder (5 m/s²) than the follower's own command limits
  (:class:`swarm_follow.core.controllers.CommandLimits`) cannot be held: that mission is *limited by physics*,
  whatever the law. (The simulated copter's own shaper accelerates at up to about 2.5–2.9 m/s².)

Checks
------
:func:`evaluate_reproduction` (the thesis' ordering on ``upv_followme`` at 1.0 s, primary estimators) and
:func:`evaluate_targets` (issue 5's targets) read only the result rows, so they also work on an old CSV.

Scale (``scale=True``, real time)
---------------------------------
:func:`run_scale` flies 1, 5, 10, 20, 50 followers with :class:`swarm_follow.runner.RealtimeRun` (one process
per drone, real TCP MAVLink and UDP broadcast), samples each process's CPU from ``/proc/<pid>/stat``
(utime + stime over its lifetime), and meanwhile runs a bare 10 ms asyncio sleep loop in its own process
as the baseline (this machine pauses processes now and then: a bare 10 ms sleep loop overran by more than 50 ms about 24 times a minute, worst 120 ms). :func:`analyse_scale_run` reads
the run folder afterwards: p99 control-tick lateness (``tick_lateness_s``) and p99 packet age at the
follower (``master_age_s``, following phase) against the baseline's p99 lateness, and each follower's peak
resident memory (``VmHWM`` of ``/proc/<pid>/status``). Before the runs :func:`measure_node_startup` times one
follower process from spawn to ready. :func:`scale_checks` prints issue 17's real-time targets as checks:
CPU per follower ≤ 2 % of a core, with 50 followers p99 tick lateness within 10 ms of the bare loop's, and
the follower's memory and start-up (measured).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import dataclasses
import inspect
import math
import os
import re
import sys
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from swarm_follow import executors, missions, runlog, runner
from swarm_follow.core import controllers, estimation, metrics

__all__ = [
    "BenchError",
    "Check",
    "FlightOutcome",
    "FlightSpec",
    "analyse_flight",
    "analyse_scale_run",
    "build_matrix",
    "evaluate_reproduction",
    "evaluate_targets",
    "fly_spec",
    "format_checks",
    "main",
    "markdown_report",
    "mission_report",
    "parse_args",
    "report",
    "run_bench",
    "run_scale",
    "write_plots",
    "write_results",
]

THESIS_LAWS: tuple[str, ...] = ("followme", "predict", "velocity", "pid")
THESIS_ESTIMATORS: tuple[str, ...] = ("none", "cv")
DEFAULT_LAW = controllers.DEFAULT_CONTROLLER
DEFAULT_ESTIMATOR = "kalman"
DEFAULT_PERIODS_S: tuple[float, ...] = (0.05, 0.1, 0.2, 0.5, 1.0)
DEFAULT_LOSSES: tuple[float, ...] = (0.0, 0.1, 0.3)
DEFAULT_LATENCIES_S: tuple[float, ...] = (0.0, 0.2)
DEFAULT_JITTERS_S: tuple[float, ...] = (0.05,)
REFERENCE_MISSION = "upv_followme"
FINE_PERIOD_S = 0.1
THESIS_PERIOD_S = 1.0
MISSION_FOLLOWERS = 3
FORMATION = "linear"
SPACING_M = 50.0
PREDICTION_SWEEPS_S: dict[str, tuple[float, ...]] = {
    "predict": (0.0, 0.5, 1.0, 1.5, 2.0, 3.0),
    "velocity": (0.25, 0.5, 1.0, 1.5, 2.0, 3.0),
    "pid": (0.0, 0.25, 0.5, 1.0, 1.5, 2.0),
}
"""Prediction times T (s) of the sweeps (thesis figures 3.1, 3.5, 3.9, 4.1)."""

SLOT_SPEED_LIMIT_M_S = controllers.CommandLimits().max_speed_h_m_s
"""The fastest a follower commands itself horizontally (its command limit)."""
COPTER_ACCEL_LIMIT_M_S2 = controllers.CommandLimits().max_accel_m_s2
"""The hardest a follower changes its own velocity command (its command acceleration limit, 5 m/s²)."""
OVERSHOOT_MIN_SLOT_SPEED_M_S = 1.0
SLOT_ACCEL_WINDOW_S = 0.5
SCALE_COUNTS: tuple[int, ...] = (1, 5, 10, 20, 50)
REALTIME_BASE_PORT = 17760
"""Real-time bench runs use their own simulator ports (17760 + 10·i) and broadcast port, so they never mix
with a ``swarm-follow run`` on the default ports on the same host."""
REALTIME_BROADCAST = "127.255.255.255:17650"
BASELINE_PERIOD_S = 0.01

# "slightly better" = 0 < relative RMS improvement <= SLIGHT_MAX; "much better" = improvement > SLIGHT_MAX.
SLIGHT_MAX = 0.30
OVERSHOOT_MIN_M = 0.5


class BenchError(ValueError):
    """A bad benchmark setting (unknown name, empty axis, bad value), with one clear message."""


# ============================================================================================ the matrix


def _fmt_num(value: float) -> str:
    return f"{value:g}"


@dataclass(frozen=True)
class FlightSpec:
    """One benchmark flight. ``params`` are the law's keyword parameters, sorted, defaults dropped."""

    controller: str
    estimator: str
    mission: str
    period_s: float
    loss: float = 0.0
    latency_s: float = 0.0
    jitter_s: float = 0.0
    followers: int = 1
    params: tuple[tuple[str, float], ...] = ()
    seed: int = 0
    formation: str = FORMATION
    spacing_m: float = SPACING_M
    formation_heading: str = "master"
    """What the formation frame follows (master, track, fixed)."""
    formation_turn_rate_deg_s: float | None = None
    """The frame's turn-rate limit (None: derived from the caps, governed, the default; inf: ungoverned)."""

    @property
    def frame_text(self) -> str:
        """The formation frame when not the default (governed master heading), for ids and tables."""
        parts = [] if self.formation_heading == "master" else [self.formation_heading]
        rate = self.formation_turn_rate_deg_s
        if rate == math.inf:
            parts.append("ungoverned")
        elif rate is not None:
            parts.append(f"turn{_fmt_num(rate)}")
        return "+".join(parts)

    @property
    def mission_name(self) -> str:
        return Path(self.mission).stem

    @property
    def params_text(self) -> str:
        return ",".join(f"{k}={_fmt_num(v)}" for k, v in self.params)

    @property
    def prediction_s(self) -> float:
        """The law's effective prediction time T (its parameter or its default; NaN if it has none)."""
        return effective_param(self.controller, dict(self.params), "prediction_s")

    @property
    def flight_id(self) -> str:
        law = self.controller + (f"[{self.params_text}]" if self.params else "")
        text = (
            f"{law}-{self.estimator}-{self.mission_name}-p{_fmt_num(self.period_s)}"
            f"-loss{_fmt_num(self.loss)}-lat{_fmt_num(self.latency_s)}+{_fmt_num(self.jitter_s)}"
            f"-n{self.followers}-s{self.seed}"
        ) + (f"-frame_{self.frame_text}" if self.frame_text else "")
        return re.sub(r"[^A-Za-z0-9_.=,+\[\]-]+", "_", text)

    def describe(self) -> dict[str, Any]:
        return {
            "flight_id": self.flight_id,
            "controller": self.controller,
            "params": self.params_text,
            "prediction_s": self.prediction_s,
            "estimator": self.estimator,
            "mission": self.mission_name,
            "formation": self.formation,
            "spacing_m": self.spacing_m,
            "followers": self.followers,
            "period_s": self.period_s,
            "loss": self.loss,
            "latency_s": self.latency_s,
            "jitter_s": self.jitter_s,
            "seed": self.seed,
            "formation_heading": self.formation_heading,
            "formation_turn_rate_deg_s": (
                math.nan if self.formation_turn_rate_deg_s is None else self.formation_turn_rate_deg_s
            ),
        }

    def settings(self, **overrides: Any) -> runner.RunSettings:
        """The runner's settings for this flight. BenchError if the law has parameters the runner cannot
        pass on (no ``RunSettings.controller_params`` field yet)."""
        kwargs: dict[str, Any] = {
            "formation": self.formation,
            "followers": self.followers,
            "spacing_m": self.spacing_m,
            "mission": self.mission,
            "period_s": self.period_s,
            "controller": self.controller,
            "estimator": self.estimator,
            "latency_s": self.latency_s,
            "jitter_s": self.jitter_s,
            "loss": self.loss,
            "seed": self.seed,
            "live": False,
            "formation_heading": self.formation_heading,
            "formation_turn_rate_deg_s": self.formation_turn_rate_deg_s,
        }
        if self.params:
            if not runner_takes_controller_params():
                raise BenchError(
                    f"{self.flight_id}: law parameters need RunSettings.controller_params (not in this runner)"
                )
            kwargs["controller_params"] = dict(self.params)
        kwargs.update(overrides)
        return runner.RunSettings(**kwargs)


def runner_takes_controller_params() -> bool:
    """Whether :class:`swarm_follow.runner.RunSettings` has a ``controller_params`` field."""
    return "controller_params" in {f.name for f in dataclasses.fields(runner.RunSettings)}


def _param_defaults(controller: str) -> dict[str, Any]:
    if controller == ARDUPILOT_FOLLOW:
        return {}
    factory = controllers.CONTROLLERS[controller]
    return {
        name: p.default
        for name, p in inspect.signature(factory).parameters.items()
        if p.default is not inspect.Parameter.empty and name != "limits"
    }


def effective_param(controller: str, params: Mapping[str, float], name: str) -> float:
    """A law parameter's value: given, else the law's default, else NaN."""
    if name in params:
        return float(params[name])
    default = _param_defaults(controller).get(name)
    return float(default) if isinstance(default, int | float) else math.nan


def normalize_params(controller: str, params: Mapping[str, float]) -> tuple[tuple[str, float], ...]:
    """Sorted ``(name, value)`` pairs without the ones equal to the law's default (so a sweep point at the
    default is the same flight as the plain one). BenchError on a parameter the law does not take."""
    if controller == ARDUPILOT_FOLLOW:
        if params:
            raise BenchError(f"{ARDUPILOT_FOLLOW} takes no law parameters (it is ArduPilot's FOLLOW mode)")
        return ()
    accepted = controllers.controller_params(controller)
    defaults = _param_defaults(controller)
    out = []
    for key, value in sorted(params.items()):
        if key not in accepted:
            raise BenchError(f"controller {controller!r} has no parameter {key!r} (accepted: {accepted})")
        if key in defaults and defaults[key] is not None and float(defaults[key]) == float(value):
            continue
        out.append((key, float(value)))
    return tuple(out)


def allowed_estimators(controller: str, estimators: Sequence[str]) -> list[str]:
    """The estimators a law flies with: the thesis laws only ``none``/``cv`` (as in the thesis);
    ``ardupilot-follow`` one (FOLLOW dead-reckons the relayed packets itself; the node's estimator only
    serves its logged slot estimate, so other estimators would fly the same flight again)."""
    if controller in THESIS_LAWS:
        return [e for e in estimators if e in THESIS_ESTIMATORS]
    if controller == ARDUPILOT_FOLLOW:
        return [DEFAULT_ESTIMATOR] if DEFAULT_ESTIMATOR in estimators else list(estimators[:1])
    return list(estimators)


def primary_estimator(controller: str, estimators: Sequence[str]) -> str | None:
    """``none`` for the thesis laws, ``kalman`` for the others, when selected; else the first allowed."""
    allowed = allowed_estimators(controller, estimators)
    preferred = "none" if controller in THESIS_LAWS else DEFAULT_ESTIMATOR
    if preferred in allowed:
        return preferred
    return allowed[0] if allowed else None


def network_conditions(latencies_s: Sequence[float], jitters_s: Sequence[float]) -> list[tuple[float, float]]:
    """``(latency_s, jitter_s)`` pairs: ``(0, 0)`` if 0 is a selected latency, then every latency > 0 with
    every jitter (jitter is the spread *on top of* a latency: U(0, jitter_s))."""
    out: list[tuple[float, float]] = []
    if any(lat == 0.0 for lat in latencies_s):
        out.append((0.0, 0.0))
    for lat in latencies_s:
        if lat > 0.0:
            for jit in jitters_s or (0.0,):
                out.append((float(lat), float(jit)))
    return out


def _base(values: Sequence[float], reference: float, *, largest: bool = False) -> float:
    for v in values:
        if math.isclose(v, reference):
            return float(v)
    return float(max(values) if largest else values[0])


def _check_axes(
    controllers_: Sequence[str],
    estimators: Sequence[str],
    missions_: Sequence[str],
    periods_s: Sequence[float],
    losses: Sequence[float],
    latencies_s: Sequence[float],
    jitters_s: Sequence[float],
    followers: int,
) -> None:
    for name, axis in (
        ("controllers", controllers_),
        ("estimators", estimators),
        ("missions", missions_),
        ("periods", periods_s),
        ("losses", losses),
        ("latencies", latencies_s),
    ):
        if not axis:
            raise BenchError(f"bench: no {name} selected")
    known = [*controllers.controller_names(), ARDUPILOT_FOLLOW]
    for c in controllers_:
        if c not in known:
            raise BenchError(f"unknown controller {c!r}; choose from: {', '.join(known)}")
    for e in estimators:
        if e not in estimation.estimator_names():
            raise BenchError(
                f"unknown estimator {e!r}; choose from: {', '.join(estimation.estimator_names())}"
            )
    for m in missions_:
        try:
            missions.find_mission(m)
        except missions.MissionError as exc:
            raise BenchError(str(exc)) from None
    for p in periods_s:
        if not (math.isfinite(p) and p > 0.0):
            raise BenchError(f"periods must be > 0 s, got {p}")
    for loss in losses:
        if not (0.0 <= loss < 1.0):
            raise BenchError(f"losses are fractions in [0, 1), got {loss} (10 % is 0.1)")
    for v in (*latencies_s, *jitters_s):
        if not (math.isfinite(v) and v >= 0.0):
            raise BenchError(f"latencies and jitters must be ≥ 0 s, got {v}")
    if followers < 1:
        raise BenchError(f"followers must be ≥ 1, got {followers}")


def build_matrix(
    *,
    controllers: Sequence[str] | None = None,
    estimators: Sequence[str] | None = None,
    missions: Sequence[str] | None = None,
    periods_s: Sequence[float] = DEFAULT_PERIODS_S,
    losses: Sequence[float] = DEFAULT_LOSSES,
    latencies_s: Sequence[float] = DEFAULT_LATENCIES_S,
    jitters_s: Sequence[float] = DEFAULT_JITTERS_S,
    followers: int = 1,
    quick: bool = False,
    full: bool = False,
    seed: int = 0,
    sweeps: bool = True,
) -> list[FlightSpec]:
    """The flights to fly, in a stable order, without duplicates (module docstring: blocks A–F)."""
    from swarm_follow import missions as missions_module

    cs = list(controllers) if controllers is not None else _all_controllers()
    es = list(estimators) if estimators is not None else estimation.estimator_names()
    ms = list(missions) if missions is not None else missions_module.shipped_missions()
    ps, ls = [float(p) for p in periods_s], [float(v) for v in losses]
    _check_axes(cs, es, ms, ps, ls, latencies_s, jitters_s, followers)
    nets = network_conditions(latencies_s, jitters_s)
    base_mission = next((m for m in ms if Path(m).stem == REFERENCE_MISSION), ms[0])
    fine = _base(ps, FINE_PERIOD_S)
    thesis = _base(ps, THESIS_PERIOD_S, largest=True)
    base_loss = _base(ls, 0.0)
    base_net = (0.0, 0.0) if (0.0, 0.0) in nets else nets[0]
    out: dict[str, FlightSpec] = {}

    def add(
        c: str,
        e: str | None,
        m: str,
        p: float,
        loss: float = base_loss,
        net: tuple[float, float] = base_net,
        n: int = followers,
        params: Mapping[str, float] | None = None,
        heading: str = "master",
        turn_rate_deg_s: float | None = None,
    ) -> None:
        if e is None or e not in allowed_estimators(c, es):
            return
        spec = FlightSpec(
            controller=c,
            estimator=e,
            mission=m,
            period_s=p,
            loss=loss,
            latency_s=net[0],
            jitter_s=net[1],
            followers=n,
            params=normalize_params(c, params or {}),
            seed=seed,
            formation_heading=heading,
            formation_turn_rate_deg_s=turn_rate_deg_s,
        )
        out.setdefault(spec.flight_id, spec)

    if quick:
        for c, e, p in (
            (DEFAULT_LAW, DEFAULT_ESTIMATOR, fine),
            ("pid", "none", fine),
            ("followme", "none", thesis),
            ("pid", "none", thesis),
        ):
            if c in cs and e in es:
                add(c, e, base_mission, p)
        if out:
            return list(out.values())
        quick, full, sweeps = False, False, False  # nothing of the quick set selected: first 4 of the rest
        return build_matrix(
            controllers=cs,
            estimators=es,
            missions=ms,
            periods_s=ps,
            losses=ls,
            latencies_s=latencies_s,
            jitters_s=jitters_s,
            followers=followers,
            seed=seed,
            sweeps=False,
        )[:4]

    if full:
        for c in cs:
            for e in allowed_estimators(c, es):
                for m in ms:
                    for p in ps:
                        for loss in ls:
                            for net in nets:
                                add(c, e, m, p, loss, net)
    else:
        for c in cs:  # A
            for p in ps:
                add(c, primary_estimator(c, es), base_mission, p)
        for c in cs:  # B
            for e in allowed_estimators(c, es):
                for p in dict.fromkeys((fine, thesis)):
                    add(c, e, base_mission, p)
        for c in cs:  # C
            for loss in ls:
                add(c, primary_estimator(c, es), base_mission, fine, loss)
        for c in cs:  # D
            for net in nets:
                add(c, primary_estimator(c, es), base_mission, fine, base_loss, net)
    if sweeps:  # E
        for c, values in PREDICTION_SWEEPS_S.items():
            if c in cs:
                for t in values:
                    add(c, primary_estimator(c, es), base_mission, thesis, params={"prediction_s": t})
    if not full:  # F
        law = DEFAULT_LAW if DEFAULT_LAW in cs else cs[0]
        for m in ms:
            add(law, primary_estimator(law, es), m, fine, n=max(MISSION_FOLLOWERS, followers))
        for m in ms:  # G: the formation frame's other headings, and the ungoverned frame beside the governed
            for heading, rate in (("master", math.inf), ("track", None), ("fixed", None)):
                add(law, primary_estimator(law, es), m, fine, n=max(MISSION_FOLLOWERS, followers),
                    heading=heading, turn_rate_deg_s=rate)  # fmt: skip
    return list(out.values())


def _all_controllers() -> list[str]:
    names = controllers.controller_names()
    return [*[c for c in THESIS_LAWS if c in names], *[c for c in names if c not in THESIS_LAWS]]


# ============================================================================================ one flight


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
    """Error series, overshoot and required slot motion per follower (module docstring), over the mission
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


def fly_spec(spec: FlightSpec, **overrides: Any) -> FlightOutcome:
    """Fly one spec in virtual time (in this process) and analyse it. Never raises: a flight that cannot
    be flown comes back with ``status`` skipped or failed and the reason in ``message``. ``overrides``
    go to :meth:`FlightSpec.settings` (e.g. the take-off altitude, a mission file)."""
    started_s = time.perf_counter()
    try:
        settings = spec.settings(**overrides)
    except BenchError as exc:
        return _empty_outcome(spec, "skipped", str(exc))
    try:
        result = runner.fly_virtual(settings)
    except Exception as exc:  # one broken flight must not stop the benchmark
        return _empty_outcome(spec, "failed", describe_exception(exc), time.perf_counter() - started_s)
    outcome = outcome_from_logs(
        spec,
        result.master,
        result.followers,
        result.summary,
        sim_time_s=result.sim_time_s,
        wall_time_s=result.wall_time_s,
        exit_codes=result.exit_codes,
    )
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


def _empty_outcome(spec: FlightSpec, status: str, message: str, wall_time_s: float = 0.0) -> FlightOutcome:
    row = _flight_row(spec, [], math.nan, wall_time_s)
    row["status"] = status
    row["message"] = message
    return FlightOutcome(row=row)


# ============================================================================================ outputs

FLIGHTS_CSV = "flights.csv"
FOLLOWERS_CSV = "followers.csv"
ERRORS_CSV = "errors.csv"
REPORT_MD = "bench.md"
CHECKS_JSON = "checks.json"

MARKDOWN_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("controller", "law", "s"),
    ("params", "params", "s"),
    ("estimator", "estimator", "s"),
    ("mission", "mission", "s"),
    ("followers", "N", "d"),
    ("period_s", "period s", "g"),
    ("loss", "loss", "g"),
    ("latency_s", "latency s", "g"),
    ("jitter_s", "jitter s", "g"),
    ("rms_error_m", "RMS m", ".2f"),
    ("p95_error_m", "p95 m", ".2f"),
    ("max_error_m", "max m", ".2f"),
    ("overshoot_m", "overshoot m", ".2f"),
    ("time_to_settle_s", "settle s", ".1f"),
    ("min_separation_m", "min sep m", ".1f"),
    ("commands_sent", "commands", ".0f"),
    ("speed_factor", "speed ×", ".0f"),
    ("status", "status", "s"),
)


def _cell(value: Any, fmt: str) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "–"
    if fmt == "s":
        return str(value)
    if fmt == "d":
        return str(int(value))
    return format(float(value), fmt)


def markdown_table(rows: pd.DataFrame, columns: Sequence[tuple[str, str, str]] = MARKDOWN_COLUMNS) -> str:
    """A Markdown table of result rows (NaN as –)."""
    cols = [c for c in columns if c[0] in rows.columns]
    lines = ["| " + " | ".join(c[1] for c in cols) + " |", "|" + "---|" * len(cols)]
    for _, r in rows.iterrows():
        lines.append("| " + " | ".join(_cell(r[c[0]], c[2]) for c in cols) + " |")
    return "\n".join(lines) + "\n"


def write_results(
    outcomes: Sequence[FlightOutcome], out_dir: Path, *, series_ids: Iterable[str] | None = None
) -> pd.DataFrame:
    """Write flights.csv, followers.csv and (for ``series_ids``, default all) errors.csv; return the rows."""
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = pd.DataFrame([o.row for o in outcomes])
    rows.to_csv(out_dir / FLIGHTS_CSV, index=False)
    frows = pd.DataFrame([fr for o in outcomes for fr in o.follower_rows])
    frows.to_csv(out_dir / FOLLOWERS_CSV, index=False)
    wanted = None if series_ids is None else set(series_ids)
    parts = []
    for o in outcomes:
        fid = o.row["flight_id"]
        if wanted is not None and fid not in wanted:
            continue
        for name, (t, e) in o.series.items():
            parts.append(pd.DataFrame({"flight_id": fid, "follower": name, "t_s": t, "error_m": e}))
    errors = pd.concat(parts) if parts else pd.DataFrame(columns=["flight_id", "follower", "t_s", "error_m"])
    errors.to_csv(out_dir / ERRORS_CSV, index=False, float_format="%.3f")
    return rows


def load_rows(out_dir: Path) -> pd.DataFrame:
    """flights.csv of an earlier bench (the evaluators take these rows)."""
    path = Path(out_dir) / FLIGHTS_CSV
    if not path.is_file():
        raise BenchError(f"{path}: no such results file")
    rows = pd.read_csv(path, keep_default_na=True, dtype={"params": str, "message": str, "status": str})
    for col in ("params", "message"):
        if col in rows:
            rows[col] = rows[col].fillna("")
    return rows


def load_outcomes(out_dir: Path) -> list[FlightOutcome]:
    """The outcomes of an earlier bench in ``out_dir`` (rows, follower rows, error series), for resuming."""
    out_dir = Path(out_dir)
    rows = load_rows(out_dir)
    fpath, epath = out_dir / FOLLOWERS_CSV, out_dir / ERRORS_CSV
    frows = (
        pd.read_csv(fpath, dtype={"follower": str}) if fpath.is_file() and fpath.stat().st_size > 1 else None
    )
    errors = pd.read_csv(epath, dtype={"follower": str}) if epath.is_file() else None
    outcomes = []
    for _, r in rows.iterrows():
        fid = r["flight_id"]
        follower_rows = (
            frows[frows["flight_id"] == fid].to_dict("records") if frows is not None and len(frows) else []
        )
        series = {}
        if errors is not None and len(errors):
            for name, g in errors[errors["flight_id"] == fid].groupby("follower"):
                series[str(name)] = (g["t_s"].to_numpy(float), g["error_m"].to_numpy(float))
        outcomes.append(FlightOutcome(row=r.to_dict(), follower_rows=follower_rows, series=series))
    return outcomes


# ============================================================================================ checks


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


def _select(rows: pd.DataFrame, **conditions: Any) -> pd.DataFrame:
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
    sel = _select(rows, **conditions)
    return float(sel["rms_error_m"].iloc[0]) if len(sel) else math.nan


def _reference(**extra: Any) -> dict[str, Any]:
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


def _missing(name: str, claim: str, what: str) -> Check:
    return Check(name, claim, "NOT EVALUATED", f"no successful flight for {what}")


def evaluate_reproduction(rows: pd.DataFrame, period_s: float = THESIS_PERIOD_S) -> list[Check]:
    """The thesis' ordering on upv_followme at ``period_s`` (1 follower, no loss, estimator ``none``):
    v0 worst; v1 slightly better than v0 (0 < improvement ≤ 30 %); v2 much better than v1 (> 30 %) and
    overshooting (the largest overshoot of the four, > 0.5 m); v3 best of the four; prediction makes v3
    worse (every swept T > 0 has a larger RMS than T = 0)."""
    ref = _reference(period_s=period_s, estimator="none")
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
        checks.append(_missing("v0_worst", claim, "all four thesis laws"))
    claim = f"v1 predict slightly better than v0 (0 < improvement ≤ {SLIGHT_MAX:.0%})"
    if have("followme", "predict"):
        gain = 1.0 - rms["predict"] / rms["followme"]
        ok = 0.0 < gain <= SLIGHT_MAX
        detail = f"predict {rms['predict']:.2f} m vs followme {rms['followme']:.2f} m: {gain:+.0%}"
        checks.append(Check("v1_slightly_better", claim, "PASS" if ok else "FAIL", detail, gain, SLIGHT_MAX))
    else:
        checks.append(_missing("v1_slightly_better", claim, "followme and predict"))
    claim = f"v2 velocity much better than v1 (improvement > {SLIGHT_MAX:.0%})"
    if have("predict", "velocity"):
        gain = 1.0 - rms["velocity"] / rms["predict"]
        detail = f"velocity {rms['velocity']:.2f} m vs predict {rms['predict']:.2f} m: {gain:+.0%}"
        checks.append(Check("v2_much_better", claim, "PASS" if gain > SLIGHT_MAX else "FAIL", detail, gain))
    else:
        checks.append(_missing("v2_much_better", claim, "predict and velocity"))
    claim = f"v2 velocity overshoots (largest overshoot of the four, > {OVERSHOOT_MIN_M} m)"
    over = {}
    for law in THESIS_LAWS:
        sel = _select(rows, controller=law, **ref)
        over[law] = float(sel["overshoot_m"].iloc[0]) if len(sel) and "overshoot_m" in sel else math.nan
    if all(math.isfinite(v) for v in over.values()):
        ok = over["velocity"] >= max(over.values()) and over["velocity"] > OVERSHOOT_MIN_M
        detail = "overshoot " + ", ".join(f"{law} {v:.2f} m" for law, v in over.items())
        checks.append(Check("v2_overshoot", claim, "PASS" if ok else "FAIL", detail, over["velocity"]))
    else:
        checks.append(_missing("v2_overshoot", claim, "all four thesis laws"))
    claim = "v3 pid is the best of the four"
    if have(*THESIS_LAWS):
        ok = rms["pid"] <= min(rms.values())
        checks.append(Check("v3_best", claim, "PASS" if ok else "FAIL", f"RMS {text}", rms["pid"]))
    else:
        checks.append(_missing("v3_best", claim, "all four thesis laws"))
    claim = "prediction makes v3 worse (RMS at every T > 0 above T = 0)"
    sweep = _prediction_sweep(rows, "pid", period_s)
    base = sweep.get(0.0, math.nan)
    others = {t: v for t, v in sweep.items() if t > 0.0}
    if math.isfinite(base) and others:
        ok = all(v > base for v in others.values())
        detail = "pid RMS by T: " + ", ".join(f"T={t:g} s {v:.2f} m" for t, v in sorted(sweep.items()))
        checks.append(
            Check("v3_prediction_worse", claim, "PASS" if ok else "FAIL", detail, min(others.values()), base)
        )
    else:
        checks.append(_missing("v3_prediction_worse", claim, "pid at T = 0 and some T > 0"))
    return checks


def _prediction_sweep(
    rows: pd.DataFrame, law: str, period_s: float, column: str = "rms_error_m"
) -> dict[float, float]:
    """``column`` (RMS by default) by prediction time T for ``law`` at the thesis conditions: the flights
    whose only law parameter (if any) is ``prediction_s``."""
    if rows.empty or "prediction_s" not in rows:
        return {}
    ref = _reference(period_s=period_s, estimator="none", controller=law)
    out: dict[float, float] = {}
    for _, r in rows.iterrows():
        if str(r.get("status", "ok")) != "ok" or not all(_same(r.get(k), v) for k, v in ref.items()):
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
    fine = _select(rows, **law, **_reference(period_s=FINE_PERIOD_S))

    def measured(name: str, claim: str, value: float, threshold: float, detail: str) -> Check:
        if not math.isfinite(value):
            return _missing(name, claim, detail)
        status = "PASS" if value <= threshold else "FAIL"
        return Check(name, claim, status, f"{detail}: {value:.3g} (target ≤ {threshold:g})", value, threshold)

    rms_fine = float(fine["rms_error_m"].iloc[0]) if len(fine) else math.nan
    max_fine = float(fine["max_error_m"].iloc[0]) if len(fine) else math.nan
    checks.append(measured("rms_0.1s", "period 0.1 s, no loss: RMS ≤ 0.5 m", rms_fine, 0.5, "RMS m"))
    checks.append(measured("max_0.1s", "period 0.1 s, no loss: max ≤ 2.0 m", max_fine, 2.0, "max m"))
    pid = _rms(rows, controller="pid", estimator="none", **_reference(period_s=FINE_PERIOD_S))
    claim = "period 0.1 s: RMS ≥ 10× lower than v3 pid"
    if math.isfinite(pid) and math.isfinite(rms_fine) and rms_fine > 0:
        ratio = pid / rms_fine
        detail = f"pid {pid:.2f} m / {DEFAULT_LAW} {rms_fine:.2f} m = {ratio:.1f}× (target ≥ 10×)"
        checks.append(Check("vs_pid_10x", claim, "PASS" if ratio >= 10.0 else "FAIL", detail, ratio, 10.0))
    else:
        checks.append(_missing("vs_pid_10x", claim, f"{DEFAULT_LAW} and pid at 0.1 s"))
    slow = _rms(rows, **law, **_reference(period_s=THESIS_PERIOD_S))
    checks.append(measured("rms_1.0s", "period 1.0 s: RMS ≤ 1.5 m", slow, 1.5, "RMS m"))
    lossy = _rms(rows, **law, **_reference(period_s=FINE_PERIOD_S, loss=0.3))
    claim = "30 % loss at 0.1 s: RMS ≤ 1.5× lossless"
    if math.isfinite(lossy) and math.isfinite(rms_fine) and rms_fine > 0:
        ratio = lossy / rms_fine
        detail = f"{lossy:.2f} m / {rms_fine:.2f} m = {ratio:.2f}× (target ≤ 1.5×)"
        checks.append(Check("loss_30", claim, "PASS" if ratio <= 1.5 else "FAIL", detail, ratio, 1.5))
    else:
        checks.append(_missing("loss_30", claim, "30 % loss and lossless at 0.1 s"))
    late = _rms(rows, **law, **_reference(period_s=FINE_PERIOD_S, latency_s=0.2, jitter_s=0.05))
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
        return _missing(name, claim, f"{followers} follower{plural}")
    factor = sel["speed_factor"].astype(float)
    median = float(factor.median())
    detail = f"median {median:.0f}×, min {float(factor.min()):.0f}× over {len(sel)} flights (target median ≥ {target:.0f}×)"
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
    sel = _select(rows, controller=law, period_s=FINE_PERIOD_S, followers=followers, loss=0.0, latency_s=0.0)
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
    """Virtual-time speed factor (sim / wall) by number of followers."""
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
    return "; ".join(parts)


def markdown_report(
    rows: pd.DataFrame, checks_repro: Sequence[Check], checks_targets: Sequence[Check]
) -> str:
    """bench.md: the flight table, the reproduction check, the targets, the missions, the speed."""

    def check_table(checks: Sequence[Check]) -> str:
        lines = ["| result | check | numbers |", "|---|---|---|"]
        lines += [f"| {c.status} | {c.claim} | {c.detail} |" for c in checks]
        return "\n".join(lines) + "\n"

    from datetime import UTC, datetime

    counts = rows["status"].astype(str).value_counts().to_dict() if "status" in rows else {}
    status_text = ", ".join(f"{n} {k}" for k, n in sorted(counts.items()))
    skipped = rows[rows["status"].astype(str).eq("skipped")] if "status" in rows else rows.iloc[0:0]
    parts = [
        "# swarm-follow bench\n",
        f"Generated {datetime.now(UTC):%Y-%m-%d %H:%M} UTC by `swarm_follow.bench` (the matrix is described in "
        f"its module docstring). {len(rows)} flights ({status_text}); virtual-time speed: {speed_summary(rows)}.\n",
        "Metrics: slot error against the master's true pose and heading over the master's mission phase; a "
        "flight's row is its worst follower. Formation linear, 50 m spacing, seed 0.\n",
        "## Reproduction of the thesis (upv_followme, period 1.0 s, estimator none)\n",
        check_table(checks_repro),
        "## Targets (issue 5)\n",
        check_table(checks_targets),
    ]
    mr = mission_report(rows)
    if not mr.empty:
        parts += [
            f"## Missions ({DEFAULT_LAW}, {MISSION_FOLLOWERS} followers, period 0.1 s)\n",
            markdown_table(
                mr,
                (
                    ("mission", "mission", "s"),
                    ("frame", "formation frame", "s"),
                    ("p95_error_m", "p95 m", ".2f"),
                    ("rms_error_m", "RMS m", ".2f"),
                    ("rms_error_frame_m", "RMS vs frame m", ".2f"),
                    ("max_error_m", "max m", ".2f"),
                    ("slot_speed_max_m_s", "slot speed max m/s", ".1f"),
                    ("slot_accel_max_m_s2", "slot accel max m/s²", ".1f"),
                    ("limit_reason", "limited by physics?", "s"),
                ),
            ),
        ]
    if len(skipped):
        reasons = sorted({str(m) for m in skipped["message"]})
        parts.append(f"{len(skipped)} flights skipped: " + "; ".join(reasons) + "\n")
    parts += ["## All flights\n", markdown_table(rows)]
    return "\n".join(parts)


# ============================================================================================ plots


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_mission(rows: pd.DataFrame) -> str:
    """The mission the figures show: the reference mission when flown, else the first one in the rows."""
    if rows.empty or "mission" not in rows:
        return REFERENCE_MISSION
    names = [str(m) for m in pd.unique(rows["mission"])]
    return REFERENCE_MISSION if REFERENCE_MISSION in names else names[0]


def _error_vs_time_flights(rows: pd.DataFrame, period_s: float) -> pd.DataFrame:
    """One flight per law at the reference conditions and ``period_s``, with its primary estimator."""
    picked = []
    mission = plot_mission(rows)
    for law in pd.unique(rows["controller"]) if not rows.empty else []:
        est = "none" if law in THESIS_LAWS else DEFAULT_ESTIMATOR
        sel = _select(rows, controller=law, estimator=est, **_reference(period_s=period_s, mission=mission))
        if len(sel):
            picked.append(sel.iloc[0])
    return pd.DataFrame(picked)


def figure_error_vs_time(
    rows: pd.DataFrame, errors: pd.DataFrame, period_s: float
) -> tuple[Any, pd.DataFrame] | None:
    """Slot error vs time, one line per law (its primary estimator, first follower), thesis style; with
    the data plotted. None when no flight matches."""
    plt = _pyplot()
    picked = _error_vs_time_flights(rows, period_s)
    if picked.empty or errors.empty:
        return None
    data = errors[errors["flight_id"].isin(picked["flight_id"])]
    if data.empty:
        return None
    fig, ax = plt.subplots(figsize=(9, 4.5))
    for _, r in picked.iterrows():
        d = data[data["flight_id"] == r["flight_id"]]
        d = d[d["follower"].astype(str) == str(d["follower"].iloc[0])] if len(d) else d
        if len(d):
            ax.plot(d["t_s"], d["error_m"], label=f"{r['controller']} ({r['estimator']})", linewidth=1.2)
    ax.set_xlabel("time since mission start (s)")
    ax.set_ylabel("slot error (m)")
    ax.set_title(f"Slot error vs time, {plot_mission(rows)}, period {period_s:g} s")
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    return fig, data


def figure_sweep(rows: pd.DataFrame, law: str) -> tuple[Any, pd.DataFrame] | None:
    """RMS and max slot error vs prediction time T for ``law`` at the thesis conditions (thesis figures
    3.1, 3.5, 3.9, 4.1). None with fewer than two values of T."""
    plt = _pyplot()
    sweep = _prediction_sweep(rows, law, THESIS_PERIOD_S)
    if len(sweep) < 2:
        return None
    maxima = _prediction_sweep(rows, law, THESIS_PERIOD_S, "max_error_m")
    table = pd.DataFrame(
        {
            "prediction_s": list(sweep),
            "rms_error_m": list(sweep.values()),
            "max_error_m": [maxima.get(t, math.nan) for t in sweep],
        }
    )
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(table["prediction_s"], table["rms_error_m"], "o-", label="RMS")
    ax.plot(table["prediction_s"], table["max_error_m"], "s--", label="max")
    ax.set_xlabel("prediction time T (s)")
    ax.set_ylabel("slot error (m)")
    ax.set_title(f"{law}: error vs prediction time ({REFERENCE_MISSION}, period {THESIS_PERIOD_S:g} s)")
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    return fig, table


def figure_rms_vs_period(rows: pd.DataFrame) -> tuple[Any, pd.DataFrame] | None:
    """RMS slot error vs broadcast period, one line per law (primary estimator, reference conditions)."""
    plt = _pyplot()
    curves = []
    mission = plot_mission(rows)
    for law in pd.unique(rows["controller"]) if not rows.empty else []:
        est = "none" if law in THESIS_LAWS else DEFAULT_ESTIMATOR
        sel = _select(rows, controller=law, **_reference(estimator=est, mission=mission)).sort_values(
            "period_s"
        )
        if len(sel) >= 2:
            curves.append(sel.assign(law=f"{law} ({est})")[["law", "period_s", "rms_error_m", "max_error_m"]])
    if not curves:
        return None
    fig, ax = plt.subplots(figsize=(6, 4))
    for c in curves:
        ax.plot(c["period_s"], c["rms_error_m"], "o-", label=c["law"].iloc[0])
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("broadcast period (s)")
    ax.set_ylabel("RMS slot error (m)")
    ax.set_title(f"RMS slot error vs period ({mission})")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    return fig, pd.concat(curves)


def write_plots(rows: pd.DataFrame, errors: pd.DataFrame, out_dir: Path) -> list[Path]:
    """The figures (PNG) and the data behind each (CSV of the same stem); returns the PNG paths:
    ``error_vs_time_p1.png`` and ``error_vs_time_p0.1.png`` (:func:`figure_error_vs_time`),
    ``sweep_<law>.png`` (:func:`figure_sweep`), ``rms_vs_period.png`` (:func:`figure_rms_vs_period`).
    A figure with nothing to show is not drawn."""
    plt = _pyplot()
    out_dir.mkdir(parents=True, exist_ok=True)
    figures: list[tuple[str, tuple[Any, pd.DataFrame] | None]] = [
        (f"error_vs_time_p{p:g}", figure_error_vs_time(rows, errors, p))
        for p in (THESIS_PERIOD_S, FINE_PERIOD_S)
    ]
    figures += [(f"sweep_{law}", figure_sweep(rows, law)) for law in PREDICTION_SWEEPS_S]
    figures.append(("rms_vs_period", figure_rms_vs_period(rows)))
    written: list[Path] = []
    for stem, made in figures:
        if made is None:
            continue
        fig, data = made
        fig.savefig(out_dir / f"{stem}.png", dpi=110)
        plt.close(fig)
        data.to_csv(out_dir / f"{stem}.csv", index=False, float_format="%.4g")
        written.append(out_dir / f"{stem}.png")
    return written


def _same(a: Any, b: Any) -> bool:
    if isinstance(b, str):
        return str(a) == b
    try:
        return math.isclose(float(a), float(b))
    except (TypeError, ValueError):
        return False


# ============================================================================================ running


def _run_flights(
    specs: Sequence[FlightSpec],
    workers: int,
    on_done: Callable[[FlightOutcome], None],
    flyer: Callable[[FlightSpec], FlightOutcome] = fly_spec,
    executor: executors.Executor | None = None,
) -> list[FlightOutcome]:
    """Fly every spec with a progress bar, on ``executor`` (default: a local pool of ``workers`` processes;
    1 = in this process)."""
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    console = Console(stderr=True)
    outcomes: dict[str, FlightOutcome] = {}
    with Progress(
        TextColumn("[bold]bench[/bold] {task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=console,
        transient=False,
    ) as progress:
        task = progress.add_task("flights", total=len(specs))

        def done(outcome: FlightOutcome) -> None:
            outcomes[outcome.row["flight_id"]] = outcome
            r = outcome.row
            progress.console.print(
                f"{r['status']:>7} {r['flight_id']}: RMS {r['rms_error_m']:.2f} m, {r['speed_factor']:.0f}×"
                + (f" ({r['message']})" if r["message"] else ""),
                soft_wrap=True,
                markup=False,
            )
            progress.advance(task)
            on_done(outcome)

        own = executor is None
        pool = executors.LocalExecutor(workers) if executor is None else executor
        try:
            for i, result in pool.imap_unordered(flyer, specs):
                if isinstance(result, BaseException):  # a crashed worker: record, go on
                    result = _empty_outcome(specs[i], "failed", f"worker: {describe_exception(result)}")
                done(result)
        finally:
            if own:
                pool.close()
    return [outcomes[s.flight_id] for s in specs if s.flight_id in outcomes]


def _series_ids(rows: pd.DataFrame) -> set[str]:
    ids: set[str] = set()
    for period_s in (THESIS_PERIOD_S, FINE_PERIOD_S):
        picked = _error_vs_time_flights(rows, period_s)
        if not picked.empty:
            ids |= set(picked["flight_id"])
    return ids


def finish_bench(outcomes: Sequence[FlightOutcome], out_dir: Path, *, quiet: bool = False) -> dict[str, Any]:
    """Write every output of a finished (or interrupted) bench and print the checks."""
    rows = pd.DataFrame([o.row for o in outcomes])
    rows = write_results(outcomes, out_dir, series_ids=_series_ids(rows))
    return report(out_dir, rows=rows, quiet=quiet)


def report(out_dir: Path | str, *, rows: pd.DataFrame | None = None, quiet: bool = False) -> dict[str, Any]:
    """Evaluate and write bench.md, the figures and checks.json from the results in ``out_dir``
    (flights.csv and errors.csv; ``rows`` if given): also re-evaluates an earlier bench without flying."""
    out_dir = Path(out_dir)
    rows = load_rows(out_dir) if rows is None else rows
    errors_path = out_dir / ERRORS_CSV
    errors = pd.read_csv(errors_path) if errors_path.is_file() else pd.DataFrame()
    repro = evaluate_reproduction(rows)
    targets = evaluate_targets(rows)
    (out_dir / REPORT_MD).write_text(markdown_report(rows, repro, targets), encoding="utf-8")
    plots = write_plots(rows, errors, out_dir)
    checks = {
        "reproduction": [dataclasses.asdict(c) for c in repro],
        "targets": [dataclasses.asdict(c) for c in targets],
        "speed": speed_summary(rows),
    }
    runlog.RunFolder(out_dir).write_json(CHECKS_JSON, checks)
    if not quiet:
        print("Reproduction of the thesis (upv_followme, period 1.0 s):")
        print(format_checks(repro))
        print("Targets:")
        print(format_checks(targets))
        mr = mission_report(rows)
        if not mr.empty:
            print(f"Missions ({DEFAULT_LAW}, {MISSION_FOLLOWERS} followers, 0.1 s):")
            for _, r in mr.iterrows():
                print(f"  {r['mission']:>14}: p95 {r['p95_error_m']:.2f} m, {r['limit_reason']}")
        print(f"Virtual-time speed: {speed_summary(rows)}")
        print(f"results: {out_dir / FLIGHTS_CSV}, {out_dir / REPORT_MD}, {len(plots)} figures")
    return {"rows": rows, "reproduction": repro, "targets": targets, "plots": plots}


def run_bench(
    *,
    controllers: Sequence[str] | None = None,
    estimators: Sequence[str] | None = None,
    missions: Sequence[str] | None = None,
    periods_s: Sequence[float] = DEFAULT_PERIODS_S,
    losses: Sequence[float] = DEFAULT_LOSSES,
    latencies_s: Sequence[float] = DEFAULT_LATENCIES_S,
    jitters_s: Sequence[float] = DEFAULT_JITTERS_S,
    followers: int = 1,
    quick: bool = False,
    realtime: bool = False,
    scale: bool = False,
    out_dir: Path | str = Path("runs/bench"),
    workers: int = 2,
    seed: int = 0,
    full: bool = False,
    scale_counts: Sequence[int] = SCALE_COUNTS,
    resume: bool = False,
    backend: str = "embedded",
    executor: str = "local",
    address: str | None = None,
) -> int:
    """``swarm-follow bench``: fly the matrix, write the outputs, print the checks. Returns the exit code:
    0 when every flight flew (targets not met are results, not errors), 1 if any failed, 2 on bad settings.

    ``realtime``: the same matrix over real processes (:class:`swarm_follow.runner.RealtimeRun`), one flight
    at a time; flights with loss or latency (modelled in virtual time only) are skipped. ``scale``: the
    real-time scale runs (:func:`run_scale`) instead of the matrix. ``resume``: keep the flights already in
    ``out_dir``'s flights.csv (ok or failed; skipped ones are flown again) and fly only the others.
    ``executor``/``address``: where the virtual-time flights run (:mod:`swarm_follow.executors`: a local
    pool of ``workers`` processes, or Ray)."""
    out = Path(out_dir)
    try:
        if scale:
            mission = missions[0] if missions else REFERENCE_MISSION
            law = controllers[0] if controllers else DEFAULT_LAW
            est = estimators[0] if estimators else DEFAULT_ESTIMATOR
            period = _base([float(p) for p in periods_s], FINE_PERIOD_S)
            results = run_scale(
                scale_counts,
                mission=mission,
                controller=law,
                estimator=est,
                period_s=period,
                out_dir=out,
                seed=seed,
            )
            return 0 if all(r.get("status") == "ok" for r in results) else 1
        specs = build_matrix(
            controllers=controllers,
            estimators=estimators,
            missions=missions,
            periods_s=periods_s,
            losses=losses,
            latencies_s=latencies_s,
            jitters_s=jitters_s,
            followers=followers,
            quick=quick,
            full=full,
            seed=seed,
        )
        if workers < 1:
            raise BenchError(f"workers must be ≥ 1, got {workers}")
        executors.make_executor(executor, workers, address, check_only=True)
    except (BenchError, ValueError) as exc:
        print(f"swarm-follow bench: {exc}", file=sys.stderr)
        return 2
    out.mkdir(parents=True, exist_ok=True)
    previous: dict[str, FlightOutcome] = {}
    if resume and (out / FLIGHTS_CSV).is_file():
        previous = {
            o.row["flight_id"]: o for o in load_outcomes(out) if str(o.row.get("status")) in ("ok", "failed")
        }
        specs = [s for s in specs if s.flight_id not in previous]
    print(
        f"bench: {len(specs)} flights to fly ({len(previous)} kept from {out}), {workers} worker(s)",
        file=sys.stderr,
    )
    done: list[FlightOutcome] = list(previous.values())
    flyer: Callable[[FlightSpec], FlightOutcome] = fly_spec
    if backend not in ("embedded", "ardupilot"):
        print(f"bench: --backend must be embedded or ardupilot, got {backend!r}", file=sys.stderr)
        return 2
    if realtime or backend == "ardupilot":
        flyer = _RealtimeFlyer(out / "runs", backend)
        workers = 1

    def partial(outcome: FlightOutcome) -> None:
        done.append(outcome)
        pd.DataFrame([o.row for o in done]).to_csv(out / FLIGHTS_CSV, index=False)

    try:
        pool = executors.make_executor("local" if flyer is not fly_spec else executor, workers, address)
    except executors.ExecutorError as exc:
        print(f"swarm-follow bench: {exc}", file=sys.stderr)
        return 2
    try:
        outcomes = [*previous.values(), *_run_flights(specs, workers, partial, flyer, pool)]
    except KeyboardInterrupt:
        print("bench interrupted: writing the flights done so far", file=sys.stderr)
        finish_bench(done, out)
        return 130
    finally:
        pool.close()
    finish_bench(outcomes, out)
    return 0 if all(o.row["status"] in ("ok", "skipped") for o in outcomes) else 1


ARDUPILOT_FOLLOW = "ardupilot-follow"
"""ArduPilot's own FOLLOW mode as a follower law (the baseline): on the embedded simulator's FOLLOW model
(:mod:`swarm_follow.sim.follow`, virtual time like every law) or on SITL (``--backend ardupilot``)."""


@dataclass
class _RealtimeFlyer:
    """Flies a spec over real processes and UDP (``--realtime``) and analyses its run folder."""

    log_root: Path
    backend: str = "embedded"

    def __call__(self, spec: FlightSpec) -> FlightOutcome:
        if spec.loss or spec.latency_s or spec.jitter_s:
            return _empty_outcome(spec, "skipped", "loss/latency are modelled in virtual time only")
        try:
            settings = spec.settings(
                log_root=self.log_root,
                base_port=REALTIME_BASE_PORT,
                broadcast=REALTIME_BROADCAST,
                backend=self.backend,
            )
        except BenchError as exc:
            return _empty_outcome(spec, "skipped", str(exc))
        started_s = time.perf_counter()
        realtime = runner.RealtimeRun(settings)
        try:
            asyncio.run(realtime.run())
            run = runlog.load_run(realtime.folder.directory)
            summary = runner.summarize(run)
        except Exception as exc:
            return _empty_outcome(spec, "failed", describe_exception(exc), time.perf_counter() - started_s)
        wall_s = time.perf_counter() - started_s
        assert run.master is not None
        return outcome_from_logs(
            spec, run.master, run.followers, summary, sim_time_s=wall_s, wall_time_s=wall_s, exit_codes={}
        )


# ============================================================================================ scale

_CLK_TCK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


def read_proc_cpu(pid: int, proc_root: Path = Path("/proc")) -> tuple[float, float] | None:
    """``(cpu_s, age_s)`` of a process from ``/proc/<pid>/stat`` (utime + stime; age from its start time
    and ``/proc/uptime``), or None when it is gone."""
    try:
        stat = (proc_root / str(pid) / "stat").read_text()
        uptime_s = float((proc_root / "uptime").read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return None
    rest = stat.rsplit(")", 1)[-1].split()
    try:
        utime, stime, start = int(rest[11]), int(rest[12]), int(rest[19])
    except (IndexError, ValueError):
        return None
    return (utime + stime) / _CLK_TCK, uptime_s - start / _CLK_TCK


def read_proc_rss_mb(pid: int, proc_root: Path = Path("/proc")) -> tuple[float, float] | None:
    """``(rss_mb, peak_rss_mb)`` of a process (``VmRSS`` and ``VmHWM`` of ``/proc/<pid>/status``, MiB), or
    None when it is gone."""
    try:
        status = (proc_root / str(pid) / "status").read_text()
    except OSError:
        return None
    fields: dict[str, float] = {}
    for line in status.splitlines():
        key, _, value = line.partition(":")
        if key in ("VmRSS", "VmHWM"):
            with contextlib.suppress(ValueError, IndexError):
                fields[key] = float(value.split()[0]) / 1024.0  # kB
    if "VmRSS" not in fields:
        return None
    return fields["VmRSS"], fields.get("VmHWM", fields["VmRSS"])


@dataclass
class CpuSampler:
    """Keeps each named process's latest ``(cpu_s, age_s)``; ``cpu_fraction`` = cpu_s / age_s; and its
    peak resident memory (``rss_mb``, MiB; NaN where /proc has no status)."""

    proc_root: Path = Path("/proc")
    latest: dict[str, tuple[int, float, float]] = field(default_factory=dict)
    peak_rss_mb: dict[str, float] = field(default_factory=dict)

    def sample(self, name: str, pid: int) -> None:
        got = read_proc_cpu(pid, self.proc_root)
        if got is not None:
            self.latest[name] = (pid, got[0], got[1])
        rss = read_proc_rss_mb(pid, self.proc_root)
        if rss is not None:
            self.peak_rss_mb[name] = max(self.peak_rss_mb.get(name, 0.0), rss[1])

    def table(self) -> pd.DataFrame:
        return pd.DataFrame(
            [
                {
                    "process": n,
                    "pid": pid,
                    "cpu_s": c,
                    "age_s": a,
                    "cpu_fraction": c / a if a > 0 else math.nan,
                    "rss_mb": self.peak_rss_mb.get(n, math.nan),
                }
                for n, (pid, c, a) in sorted(self.latest.items())
            ],
            columns=["process", "pid", "cpu_s", "age_s", "cpu_fraction", "rss_mb"],
        )


CPU_CSV = "cpu.csv"
BASELINE_CSV = "baseline_lateness.csv"


async def bare_sleep_lateness(duration_s: float, path: Path, period_s: float = BASELINE_PERIOD_S) -> None:
    """The baseline: a bare ``period_s`` asyncio sleep loop on the same drift-free scheduler as the nodes
    (:class:`swarm_follow.clock.Ticker`), lateness of each tick appended to ``path`` about once a second."""
    from swarm_follow.clock import Clock, Ticker

    ticker = Ticker(Clock(), period_s)
    loop = asyncio.get_running_loop()
    end_s = loop.time() + duration_s
    pending: list[str] = []
    last_flush_s = loop.time()
    with path.open("w", encoding="utf-8") as f:
        f.write("lateness_s\n")
        while loop.time() < end_s:
            await ticker.wait()
            pending.append(f"{ticker.lateness_s:.6f}\n")
            if loop.time() - last_flush_s >= 1.0:
                f.writelines(pending)
                f.flush()
                pending.clear()
                last_flush_s = loop.time()
        f.writelines(pending)


def _baseline_main(path: str, duration_s: float) -> None:  # pragma: no cover - runs in a child process
    asyncio.run(bare_sleep_lateness(float(duration_s), Path(path)))


def _p99(values: np.ndarray) -> float:
    v = values[np.isfinite(values)]
    return float(np.percentile(v, 99)) if v.size else math.nan


def analyse_scale_run(run_dir: Path | str) -> dict[str, Any]:
    """Read a scale run folder: p99/max tick lateness and p99 packet age over every follower (following
    phase for the age; all ticks for the lateness), CPU per process (``cpu.csv``), baseline lateness
    (``baseline_lateness.csv``). Missing parts give NaN."""
    d = Path(run_dir)
    run = runlog.load_run(d)
    lateness, age = [], []
    for df in run.followers.values():
        if "tick_lateness_s" in df:
            lateness.append(df["tick_lateness_s"].to_numpy(float))
        if "master_age_s" in df:
            following = df["phase"].astype("string").eq("following").fillna(False).to_numpy(bool)
            age.append(df["master_age_s"].to_numpy(float)[following])
    lat = np.concatenate(lateness) if lateness else np.array([])
    ages = np.concatenate(age) if age else np.array([])
    out: dict[str, Any] = {
        "followers": len(run.followers),
        "p99_tick_lateness_s": _p99(lat),
        "max_tick_lateness_s": float(np.nanmax(lat)) if lat.size else math.nan,
        "p99_master_age_s": _p99(ages),
    }
    cpu_path = d / CPU_CSV
    if cpu_path.is_file():
        cpu = pd.read_csv(cpu_path)
        fol = cpu[cpu["process"].astype(str).str.startswith("follower")]
        out["cpu_follower_mean"] = float(fol["cpu_fraction"].mean()) if len(fol) else math.nan
        out["cpu_follower_max"] = float(fol["cpu_fraction"].max()) if len(fol) else math.nan
        if "rss_mb" in fol:
            out["rss_follower_mb"] = float(fol["rss_mb"].mean()) if len(fol) else math.nan
            out["rss_follower_max_mb"] = float(fol["rss_mb"].max()) if len(fol) else math.nan
        for name in ("master", "simulator"):
            m = cpu[cpu["process"] == name]
            out[f"cpu_{name}"] = float(m["cpu_fraction"].iloc[0]) if len(m) else math.nan
    base_path = d / BASELINE_CSV
    if base_path.is_file():
        b = pd.read_csv(base_path)["lateness_s"].to_numpy(float)
        out["baseline_p99_lateness_s"] = _p99(b)
        out["baseline_max_lateness_s"] = float(np.nanmax(b)) if b.size else math.nan
        out["baseline_over_50ms_per_min"] = (
            float(np.sum(b > 0.05)) / (b.size * BASELINE_PERIOD_S / 60.0) if b.size else math.nan
        )
    return out


STARTUP_READY_TEXT = "state broadcasts unauthenticated"
"""What ``swarm-follow node follower`` prints (unsigned, on loopback) once it has imported everything and
checked its options, just before it connects to its flight controller: the end of its start-up."""


async def measure_node_startup(
    port: int = REALTIME_BASE_PORT - 1, broadcast: str = "127.255.255.255:17649", timeout_s: float = 60.0
) -> dict[str, float]:
    """Start-up of one follower node process: seconds from spawning ``swarm-follow node follower`` to
    :data:`STARTUP_READY_TEXT` on its stderr (interpreter, imports, option checks; ``startup_s`` wall,
    ``startup_cpu_s`` its CPU time, which a loaded machine does not stretch), and its resident memory then
    (``startup_rss_mb``, MiB). Its flight controller address (loopback ``port``) has no listener, so it connects to
    nothing and sends nothing; it is terminated once measured. NaN when the line never came."""
    started_s = time.perf_counter()
    process = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "swarm_follow", "node", "follower", "--connect", f"tcp:127.0.0.1:{port}",
        "--slot", "0", "--uavs", "2", "--broadcast", broadcast,
        stdin=asyncio.subprocess.DEVNULL, stdout=asyncio.subprocess.DEVNULL, stderr=asyncio.subprocess.PIPE,
    )  # fmt: skip
    out = {"startup_s": math.nan, "startup_cpu_s": math.nan, "startup_rss_mb": math.nan}
    try:
        assert process.stderr is not None
        async with asyncio.timeout(timeout_s):
            while line := await process.stderr.readline():
                if STARTUP_READY_TEXT in line.decode(errors="replace"):
                    out["startup_s"] = time.perf_counter() - started_s
                    rss, cpu = read_proc_rss_mb(process.pid), read_proc_cpu(process.pid)
                    if rss is not None:
                        out["startup_rss_mb"] = rss[0]
                    if cpu is not None:
                        out["startup_cpu_s"] = cpu[0]
                    break
    except TimeoutError:
        pass
    finally:
        if process.returncode is None:
            process.terminate()
        await process.wait()
    return out


FOLLOWER_CPU_TARGET = 0.02
"""Issue 17: a follower node ≤ 2 % of a core at 10 Hz control and 10 Hz broadcast."""
SCALE_TARGET_FOLLOWERS = 50
LATENESS_MARGIN_S = 0.010
"""Issue 17: with 50 followers, p99 tick lateness within 10 ms of the bare 10 ms sleep loop's."""


def scale_checks(table: pd.DataFrame) -> list[Check]:
    """Issue 17's real-time targets from a ``bench --scale`` table: CPU per follower (the worst run's mean
    over its followers), p99 tick lateness with 50 followers against the bare loop measured in that run,
    and the follower's resident memory and start-up time (measured, no target)."""
    checks: list[Check] = []
    ok = table[table["status"].astype(str).eq("ok")] if "status" in table else table
    claim = f"a follower node ≤ {100 * FOLLOWER_CPU_TARGET:g} % of a core at 10 Hz control and broadcast"
    cpu = ok["cpu_follower_mean"].dropna() if "cpu_follower_mean" in ok else pd.Series(dtype=float)
    if len(cpu):
        worst = float(cpu.max())
        detail = f"worst run {100 * worst:.1f} % (runs with {', '.join(str(int(n)) for n in ok['followers'])} followers)"
        status = "PASS" if worst <= FOLLOWER_CPU_TARGET else "FAIL"
        checks.append(Check("follower_cpu", claim, status, detail, worst, FOLLOWER_CPU_TARGET))
    else:
        checks.append(_missing("follower_cpu", claim, "an ok scale run with CPU samples"))
    n = SCALE_TARGET_FOLLOWERS
    claim = f"{n} followers in real time: p99 tick lateness ≤ bare 10 ms loop's p99 + {1000 * LATENESS_MARGIN_S:g} ms"
    big = ok[ok["followers"] == n] if "followers" in ok else ok.iloc[0:0]
    if len(big) and {"p99_tick_lateness_s", "baseline_p99_lateness_s"} <= set(big.columns):
        lat, base = float(big["p99_tick_lateness_s"].iloc[0]), float(big["baseline_p99_lateness_s"].iloc[0])
        excess = lat - base
        detail = f"p99 {1000 * lat:.1f} ms, bare loop p99 {1000 * base:.1f} ms: {1000 * excess:+.1f} ms"
        status = "PASS" if math.isfinite(excess) and excess <= LATENESS_MARGIN_S else "FAIL"
        checks.append(Check("scale_50_lateness", claim, status, detail, excess, LATENESS_MARGIN_S))
    elif "followers" in table and (table["followers"] == n).any():
        status_text = str(table.loc[table["followers"] == n, "status"].iloc[0])
        checks.append(Check("scale_50_lateness", claim, "FAIL", f"the run with {n} followers: {status_text}"))
    else:
        checks.append(_missing("scale_50_lateness", claim, f"an ok run with {n} followers"))
    for name, col, what, fmt in (
        ("follower_rss", "rss_follower_max_mb", "peak resident memory of a follower node", "{:.1f} MiB"),
        (
            "follower_startup",
            "startup_s",
            "start-up of a follower node (spawn to ready to connect), wall",
            "{:.2f} s",
        ),
        ("follower_startup_cpu", "startup_cpu_s", "start-up of a follower node, its CPU time", "{:.2f} s"),
    ):
        values = table[col].dropna() if col in table else pd.Series(dtype=float)
        if len(values):
            v = float(values.max())
            checks.append(Check(name, what, "MEASURED", fmt.format(v), v))
        else:
            checks.append(_missing(name, what, col))
    return checks


async def _scale_one(realtime: runner.RealtimeRun, duration_s: float) -> int:
    """Run one real-time swarm while sampling CPU and running the baseline loop beside it."""
    sampler = CpuSampler()
    folder = realtime.folder.directory
    baseline = await asyncio.create_subprocess_exec(
        sys.executable,
        "-c",
        "import sys; from swarm_follow.bench import _baseline_main; _baseline_main(sys.argv[1], sys.argv[2])",
        str(folder / BASELINE_CSV),
        str(duration_s),
        stdin=asyncio.subprocess.DEVNULL,
    )
    sampler.sample("baseline", baseline.pid)

    async def sample() -> None:
        while True:
            children = ([realtime.sim] if realtime.sim is not None else []) + list(realtime.nodes)
            for child in children:
                sampler.sample(child.name, child.process.pid)
            sampler.sample("baseline", baseline.pid)
            await asyncio.sleep(1.0)

    sampling = asyncio.create_task(sample())
    try:
        code = await realtime.run()
    finally:
        sampling.cancel()
        if baseline.returncode is None:
            baseline.terminate()
        await baseline.wait()
        sampler.table().to_csv(folder / CPU_CSV, index=False)
    return code


def run_scale(
    counts: Sequence[int] = SCALE_COUNTS,
    *,
    mission: str = REFERENCE_MISSION,
    controller: str = DEFAULT_LAW,
    estimator: str = DEFAULT_ESTIMATOR,
    period_s: float = FINE_PERIOD_S,
    out_dir: Path = Path("runs/bench"),
    seed: int = 0,
) -> list[dict[str, Any]]:
    """Real-time scale runs (module docstring); writes ``scale.csv`` and ``scale.md`` into ``out_dir``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    track = missions.load_mission(missions.find_mission(mission))
    duration_s = float(getattr(track, "duration_s", 600.0)) + 300.0
    results: list[dict[str, Any]] = []
    startup = asyncio.run(measure_node_startup())
    print(
        f"follower node start-up: {startup['startup_s']:.2f} s to ready ({startup['startup_cpu_s']:.2f} s CPU), "
        f"{startup['startup_rss_mb']:.0f} MiB resident"
    )
    for n in counts:
        settings = runner.RunSettings(
            followers=int(n),
            mission=mission,
            controller=controller,
            estimator=estimator,
            period_s=period_s,
            live=False,
            log_root=out_dir / "scale_runs",
            seed=seed,
            base_port=REALTIME_BASE_PORT,
            broadcast=REALTIME_BROADCAST,
        )
        settings.validate()
        started_s = time.perf_counter()
        realtime = runner.RealtimeRun(settings)
        row: dict[str, Any] = {"followers": int(n), "run_dir": str(realtime.folder.directory), **startup}
        try:
            code = asyncio.run(_scale_one(realtime, duration_s))
            row["status"] = "ok" if code == 0 else f"exit {code}"
        except Exception as exc:  # report and go on with the next size
            row["status"] = f"failed: {describe_exception(exc)}"
        row["wall_time_s"] = time.perf_counter() - started_s
        try:
            row.update(analyse_scale_run(realtime.folder.directory))
        except runlog.RunLogError as exc:
            row["status"] = f"{row['status']}; no logs: {exc}"
        results.append(row)
        print(format_scale_row(row))
    table = pd.DataFrame(results)
    table.to_csv(out_dir / "scale.csv", index=False)
    checks = scale_checks(table)
    print(format_checks(checks))
    (out_dir / "scale.md").write_text(scale_markdown(table, checks), encoding="utf-8")
    return results


def format_scale_row(row: Mapping[str, Any]) -> str:
    def ms(key: str) -> str:
        v = row.get(key, math.nan)
        return f"{1000 * v:.1f} ms" if isinstance(v, float) and math.isfinite(v) else "–"

    def pct(key: str) -> str:
        v = row.get(key, math.nan)
        return f"{100 * v:.1f} %" if isinstance(v, float) and math.isfinite(v) else "–"

    target = row.get("p99_tick_lateness_s", math.nan)
    met = "met" if isinstance(target, float) and target <= 0.020 else "not met"
    return (
        f"{row['followers']:>3} followers: p99 tick lateness {ms('p99_tick_lateness_s')} ({met}, target ≤ 20 ms; "
        f"bare 10 ms loop p99 {ms('baseline_p99_lateness_s')}), p99 packet age {ms('p99_master_age_s')}, "
        f"CPU per follower {pct('cpu_follower_mean')} (max {pct('cpu_follower_max')}), simulator "
        f"{pct('cpu_simulator')}, master {pct('cpu_master')}; {row.get('status')}"
    )


def scale_markdown(table: pd.DataFrame, checks: Sequence[Check] = ()) -> str:
    cols = (
        ("followers", "followers", "d"),
        ("p99_tick_lateness_s", "p99 tick lateness s", ".4f"),
        ("max_tick_lateness_s", "max tick lateness s", ".3f"),
        ("baseline_p99_lateness_s", "bare loop p99 s", ".4f"),
        ("baseline_max_lateness_s", "bare loop max s", ".3f"),
        ("p99_master_age_s", "p99 packet age s", ".3f"),
        ("cpu_follower_mean", "CPU/follower", ".3f"),
        ("cpu_follower_max", "CPU/follower max", ".3f"),
        ("cpu_simulator", "CPU simulator", ".3f"),
        ("cpu_master", "CPU master", ".3f"),
        ("rss_follower_max_mb", "RSS/follower max MiB", ".0f"),
        ("status", "status", "s"),
    )
    text = "# swarm-follow bench --scale (real time)\n\n" + markdown_table(table, cols)
    if checks:
        text += "\n\n| status | check | claim | measured |\n|---|---|---|---|\n"
        text += "\n".join(f"| {c.status} | {c.name} | {c.claim} | {c.detail} |" for c in checks) + "\n"
    return text


# ============================================================================================ command line


def _floats(text: str) -> list[float]:
    try:
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None


def _names(text: str) -> list[str]:
    return [v.strip() for v in text.split(",") if v.strip()]


def _percentages(text: str) -> list[float]:
    return [v / 100.0 for v in _floats(text)]


def parse_args(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """Parse ``swarm-follow bench`` options into :func:`run_bench` keyword arguments."""
    p = argparse.ArgumentParser(prog="swarm-follow bench", description="The controller benchmark.")
    p.add_argument("--controllers", type=_names, default=None, help="comma-separated laws (default: all)")
    p.add_argument(
        "--estimators", type=_names, default=None, help="comma-separated estimators (default: all)"
    )
    p.add_argument(
        "--missions", type=_names, default=None, help="missions, names or paths (default: shipped)"
    )
    p.add_argument(
        "--periods", dest="periods_s", type=_floats, default=list(DEFAULT_PERIODS_S), help="seconds"
    )
    p.add_argument(
        "--loss", dest="losses", type=_percentages, default=list(DEFAULT_LOSSES), help="percent, e.g. 0,10,30"
    )
    p.add_argument(
        "--latency", dest="latencies_s", type=_floats, default=list(DEFAULT_LATENCIES_S), help="seconds"
    )
    p.add_argument(
        "--jitter", dest="jitters_s", type=_floats, default=list(DEFAULT_JITTERS_S), help="seconds"
    )
    p.add_argument("--followers", type=int, default=1)
    p.add_argument("--quick", action="store_true", help="four flights, about a minute")
    p.add_argument("--full", action="store_true", help="the whole cross product instead of the pruned matrix")
    p.add_argument("--realtime", action="store_true", help="real processes and UDP instead of virtual time")
    p.add_argument("--scale", action="store_true", help="real-time scale runs: 1, 5, 10, 20, 50 followers")
    p.add_argument(
        "--scale-counts",
        dest="scale_counts",
        type=lambda s: [int(v) for v in _floats(s)],
        default=list(SCALE_COUNTS),
    )
    p.add_argument("--out", dest="out_dir", type=Path, default=Path("runs/bench"))
    p.add_argument("--resume", action="store_true", help="keep the flights already in --out, fly the rest")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--backend", default="embedded", help="embedded, or ardupilot (SITL, real time)")
    return vars(p.parse_args(argv))


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m swarm_follow.bench [options]``."""
    return run_bench(**parse_args(argv))


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
