"""The python-control margins of a PID law's loops (:func:`law_margins`): weak gains are rejected
before they fly; and a law's current values of its searched parameters (:func:`default_params`)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from swarm_follow import bench
from swarm_follow.core import controllers
from swarm_follow.tune.config import MIN_GAIN_MARGIN_DB, MIN_PHASE_MARGIN_DEG, TuneConfig


def law_margins(
    controller: str, params: Mapping[str, float], sample_period_s: float
) -> dict[str, Any] | None:
    """python-control margins of a PID law's two axes (N/E on the horizontal model, D on the vertical),
    or None for a law without a PID loop. ``stable``: both closed loops stable, with at least
    ``MIN_GAIN_MARGIN_DB`` of gain and ``MIN_PHASE_MARGIN_DEG`` of phase margin."""
    if controller not in ("ffpid", "pid"):
        return None
    from swarm_follow import design

    law = controllers.make_controller(controller, None, **dict(params))
    out: dict[str, Any] = {"sample_period_s": sample_period_s}
    stable = True
    for axis, index, model in (("ne", 0, design.DEFAULT_MODEL_H), ("d", 2, design.DEFAULT_MODEL_V)):
        gains = design.AxisGains(
            kp=float(law.kp[index]),  # type: ignore[attr-defined]
            ki=float(law.ki[index]),  # type: ignore[attr-defined]
            kd=float(law.kd[index]),  # type: ignore[attr-defined]
        )
        m = design.loop_margins(gains, model, sample_period_s)
        ok = (
            m.stable and m.gain_margin_db >= MIN_GAIN_MARGIN_DB and m.phase_margin_deg >= MIN_PHASE_MARGIN_DEG
        )
        stable = stable and ok
        out[axis] = {
            "kp": gains.kp,
            "ki": gains.ki,
            "kd": gains.kd,
            "gain_margin_db": m.gain_margin_db,
            "phase_margin_deg": m.phase_margin_deg,
            "crossover_hz": m.crossover_hz,
            "stable": ok,
        }
    out["stable"] = stable
    return out


def margin_period_s(cfg: TuneConfig) -> float:
    """The loop's sample period for the margins: the control tick for ``ffpid`` (it runs on the
    estimator's prediction), the slowest training broadcast period for ``pid`` (it samples on packets)."""
    from swarm_follow import design

    return max(cfg.train_periods_s) if cfg.controller == "pid" else design.DEFAULT_SAMPLE_PERIOD_S


def default_params(controller: str) -> dict[str, float]:
    """The law's current values of its searched parameters."""
    law = controllers.make_controller(controller)
    out: dict[str, float] = {}
    for name in controllers.param_ranges(controller):
        value = getattr(law, name, None)
        if value is None and name.endswith(("_ne", "_d")):
            gain, axis = name.rsplit("_", 1)
            value = getattr(law, gain)[0 if axis == "ne" else 2]
        if value is None:
            value = bench.effective_param(controller, {}, name)
        out[name] = float(value)
    return out
