"""The benchmark's flights: :class:`FlightSpec` (one flight's settings) and :func:`build_matrix` (the
pruned matrix of blocks A–G, or the full cross product; docs/design/bench.md)."""

from __future__ import annotations

import dataclasses
import inspect
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from swarm_follow import missions, runner
from swarm_follow.core import controllers, estimation
from swarm_follow.nodes.follower_config import ARDUPILOT_FOLLOW

__all__ = [
    "ARDUPILOT_FOLLOW",
    "DEFAULT_ESTIMATOR",
    "DEFAULT_LAW",
    "DEFAULT_PERIODS_S",
    "PREDICTION_SWEEPS_S",
    "THESIS_LAWS",
    "BenchError",
    "FlightSpec",
    "build_matrix",
    "check_axes",
    "effective_param",
    "network_conditions",
    "normalize_params",
    "runner_takes_controller_params",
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


# ARDUPILOT_FOLLOW: ArduPilot's own FOLLOW mode as a follower law (the baseline), on the embedded simulator's
# FOLLOW model (swarm_follow.sim.follow, virtual time like every law) or on SITL (--backend ardupilot).


class BenchError(ValueError):
    """A bad benchmark setting (unknown name, empty axis, bad value), with one clear message."""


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


def base_value(values: Sequence[float], reference: float, *, largest: bool = False) -> float:
    """An axis' base value: ``reference`` when selected, else the first value (the largest if ``largest``)."""
    for v in values:
        if math.isclose(v, reference):
            return float(v)
    return float(max(values) if largest else values[0])


def check_axes(
    controllers_: Sequence[str],
    estimators: Sequence[str],
    missions_: Sequence[str],
    periods_s: Sequence[float],
    losses: Sequence[float],
    latencies_s: Sequence[float],
    jitters_s: Sequence[float],
    followers: int,
) -> None:
    """BenchError with one clear line on an empty axis, an unknown name or a value out of range."""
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
    known = controllers.law_names()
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
    """The flights to fly, in a stable order, without duplicates (docs/design/bench.md: blocks A–G)."""
    from swarm_follow import missions as missions_module

    cs = list(controllers) if controllers is not None else _all_controllers()
    es = list(estimators) if estimators is not None else estimation.estimator_names()
    ms = list(missions) if missions is not None else missions_module.shipped_missions()
    ps, ls = [float(p) for p in periods_s], [float(v) for v in losses]
    check_axes(cs, es, ms, ps, ls, latencies_s, jitters_s, followers)
    nets = network_conditions(latencies_s, jitters_s)
    base_mission = next((m for m in ms if Path(m).stem == REFERENCE_MISSION), ms[0])
    fine = base_value(ps, FINE_PERIOD_S)
    thesis = base_value(ps, THESIS_PERIOD_S, largest=True)
    base_loss = base_value(ls, 0.0)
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
