"""Master-state estimators: what the follower believes the master is doing *now*, from the master's
packets stamped with its own clock (the one-way clock offset, the ``none``, ``cv`` and ``kalman``
estimators, the prediction horizon cap). The design notes: ``docs/design/estimation.md``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from swarm_follow.core.estimation.base import (
    ClockOffsetEstimator,
    ConstantVelocityEstimator,
    Estimator,
    LastPacketEstimator,
    MasterEstimate,
    MasterObservation,
    wrap_angle_rad,
)
from swarm_follow.core.estimation.kalman import KalmanEstimator

__all__ = [
    "ESTIMATORS",
    "ClockOffsetEstimator",
    "ConstantVelocityEstimator",
    "Estimator",
    "KalmanEstimator",
    "LastPacketEstimator",
    "MasterEstimate",
    "MasterObservation",
    "estimator_names",
    "make_estimator",
    "wrap_angle_rad",
]


ESTIMATORS: dict[str, Callable[..., Estimator]] = {
    "none": LastPacketEstimator,
    "cv": ConstantVelocityEstimator,
    "kalman": KalmanEstimator,
}
"""Estimator factories by name; keyword parameters are passed through (see each class)."""


def estimator_names() -> list[str]:
    """The registered estimator names, in registry order."""
    return list(ESTIMATORS)


def make_estimator(name: str, **params: Any) -> Estimator:
    """Build an estimator by name. Raises ValueError for an unknown name or invalid parameters.

    Common parameters: ``window_s``, ``assumed_min_latency_s``, ``max_horizon_s``, ``step_threshold_s``;
    ``kalman`` adds its noise parameters (see :class:`KalmanEstimator`).
    """
    factory = ESTIMATORS.get(name)
    if factory is None:
        raise ValueError(f"unknown estimator {name!r}; choose one of: {', '.join(ESTIMATORS)}")
    try:
        converted = {key: float(value) for key, value in params.items()}
    except (TypeError, ValueError) as exc:
        raise ValueError(f"estimator {name!r}: parameters must be numbers, got {params}") from exc
    try:
        return factory(**converted)
    except TypeError as exc:
        raise ValueError(f"estimator {name!r}: invalid parameters {sorted(params)}: {exc}") from exc
