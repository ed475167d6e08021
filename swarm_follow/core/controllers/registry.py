"""The laws by name: construction from keyword parameters, and the parameter ranges a tuner searches."""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from swarm_follow.core.controllers.laws import (
    FfPidController,
    FollowMeController,
    PredictController,
    ThesisPidController,
    VelocityController,
)
from swarm_follow.core.controllers.slot import CommandLimits, ControlError, Controller

__all__ = [
    "ARDUPILOT_FOLLOW",
    "AUTOPILOT_LAWS",
    "CONTROLLERS",
    "DEFAULT_CONTROLLER",
    "TUNING_RANGES",
    "ParamRange",
    "controller_names",
    "controller_params",
    "law_names",
    "make_controller",
    "param_ranges",
]

_CONTROLLER_CLASSES: dict[str, type] = {
    "followme": FollowMeController,
    "predict": PredictController,
    "velocity": VelocityController,
    "pid": ThesisPidController,
    "ffpid": FfPidController,
}

CONTROLLERS: dict[str, Callable[..., Controller]] = dict(_CONTROLLER_CLASSES)
"""Controller factories by name (``ffpid`` is the project's default)."""


@dataclass(frozen=True)
class ParamRange:
    """The search range of one law parameter (``swarm-follow tune``): ``low ≤ value ≤ high``, sampled on a
    log scale when ``log`` (then ``low > 0``)."""

    low: float
    high: float
    log: bool = False

    def __post_init__(self) -> None:
        if not (math.isfinite(self.low) and math.isfinite(self.high) and self.low < self.high):
            raise ValueError(f"a parameter range needs finite low < high, got {self.low}..{self.high}")
        if self.log and self.low <= 0.0:
            raise ValueError(f"a log-scale range needs low > 0, got {self.low}")


_PID_AXIS_RANGES: dict[str, ParamRange] = {
    "ki_ne": ParamRange(0.0, 0.5),
    "kd_ne": ParamRange(0.0, 1.0),
    "ki_d": ParamRange(0.0, 0.5),
    "kd_d": ParamRange(0.0, 1.0),
}

TUNING_RANGES: dict[str, dict[str, ParamRange]] = {
    "followme": {},
    "predict": {"prediction_s": ParamRange(0.0, 3.0)},
    "velocity": {"prediction_s": ParamRange(0.25, 3.0)},
    "pid": {
        "kp_ne": ParamRange(0.05, 2.0, log=True),
        "kp_d": ParamRange(0.05, 2.0, log=True),
        **_PID_AXIS_RANGES,
        "prediction_s": ParamRange(0.0, 3.0),
    },
    "ffpid": {
        "kp_ne": ParamRange(0.3, 3.0, log=True),
        "kp_d": ParamRange(0.3, 3.0, log=True),
        **_PID_AXIS_RANGES,
        "i_zone_m": ParamRange(0.2, 3.0),
    },
}
"""What ``swarm-follow tune`` searches for each law: parameter → range (every name is one of the law's
keyword parameters; a law with none here cannot be tuned). ``ffpid``'s ranges hold its designed defaults
(:data:`swarm_follow.core.gains.DEFAULT_GAINS`, i_zone 1 m) well inside; ``pid``'s hold the thesis' gains."""


def param_ranges(name: str) -> dict[str, ParamRange]:
    """The tuning ranges of a law (empty: nothing to tune). ValueError on an unknown law."""
    controller_params(name)
    return dict(TUNING_RANGES.get(name, {}))


DEFAULT_CONTROLLER = "ffpid"


def controller_names() -> list[str]:
    """The registered controller names (the laws this package computes)."""
    return list(CONTROLLERS)


ARDUPILOT_FOLLOW = "ardupilot-follow"
"""The baseline law that is not computed here: the follower node hands its vehicle to ArduPilot's own FOLLOW
mode and relays the master's packets to it (``nodes/ardupilot_follow.py``). It takes no parameters."""
AUTOPILOT_LAWS: tuple[str, ...] = (ARDUPILOT_FOLLOW,)
"""Follower laws flown by the autopilot itself."""


def law_names() -> list[str]:
    """Every follower law a run can fly (``--controller``): the registered controllers, then the autopilot's."""
    return [*controller_names(), *AUTOPILOT_LAWS]


def controller_params(name: str) -> list[str]:
    """The keyword parameters a controller accepts (besides ``limits``)."""
    cls = _CONTROLLER_CLASSES.get(name)
    if cls is None:
        raise ValueError(f"unknown controller {name!r}; choose one of: {', '.join(CONTROLLERS)}")
    return [p for p in inspect.signature(cls).parameters if p != "limits"]


def make_controller(name: str, limits: CommandLimits | None = None, **params: Any) -> Controller:
    """Build a controller by name. ValueError (ControlError) on an unknown name, parameter or value.

    Parameter values may be numbers or numeric strings (``--controller pid:kp_ne=0.3`` style callers).
    """
    accepted = controller_params(name)
    unknown = sorted(set(params) - set(accepted))
    if unknown:
        raise ControlError(
            f"controller {name!r}: unknown parameter(s) {', '.join(unknown)}; accepted: "
            f"{', '.join(accepted) or '(none)'}"
        )
    converted: dict[str, float] = {}
    for key, value in params.items():
        try:
            converted[key] = float(value)
        except (TypeError, ValueError) as exc:
            raise ControlError(f"controller {name!r}: {key} must be a number, got {value!r}") from exc
    controller: Controller = CONTROLLERS[name](limits=limits, **converted)
    return controller
