"""Which follower takes which formation slot, and in which order the followers take off.

Slot assignment
---------------
Given the followers' current horizontal positions ``p_k`` (M rows of ``(north_m, east_m)``) and the free
slots ``s_j`` (S ≥ M rows, the master's slot already removed), :func:`assign_slots` returns the injective map
``k → σ(k)`` that minimises the total squared distance::

    min_σ  Σ_k |p_k − s_σ(k)|²

(the criterion of ArduSim's FollowMe, which brute-forced it; this solves it exactly in O(S³) with the
Hungarian / Jonker–Volgenant algorithm, ``scipy.optimize.linear_sum_assignment``). With fewer followers than
slots (M < S) the problem is rectangular and the remaining slots stay empty.

Why squared distances: optimality implies that no pair gains by swapping, i.e. for every pair i, j
``(p_i − p_j)·(s_σ(i) − s_σ(j)) ≥ 0``. If all followers then fly straight to their slots and arrive together
(``x_k(t) = (1 − t)·p_k + t·s_σ(k)``), every pair's distance obeys::

    |x_i − x_j|² = (1−t)²|Δp|² + t²|Δs|² + 2t(1−t)·Δp·Δs ≥ (1−t)²|Δp|² + t²|Δs|² ≥ δ²/2

where δ is the smaller of the pair's start and slot separations: nobody comes closer than δ/√2 on the way
(the argument behind the CAPT planner of Turpin, Michael and Kumar, 2014).

Determinism: the result depends only on the input arrays (no hashing, no randomness), so every node that
computes it from the same numbers gets the same answer. Among several exactly optimal assignments the
solver's own deterministic order picks one.

Take-off order
--------------
:func:`takeoff_order` sorts the followers by the distance from their ground position to their air slot,
largest first (ties: lower index first), as ArduSim does: the follower with the longest way to go leaves
first.

Bad input (wrong shapes, non-finite values, more followers than slots) raises :class:`AssignmentError`, a
:class:`ValueError`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import linear_sum_assignment

__all__ = ["AssignmentError", "assign_slots", "assignment_cost_m2", "takeoff_order"]


class AssignmentError(ValueError):
    """Invalid input to slot assignment or take-off ordering."""


def _points(name: str, value: Any) -> NDArray[np.float64]:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise AssignmentError(f"{name} must be an (n, 2) array of numbers: {exc}") from None
    if arr.shape == (0,):
        arr = arr.reshape(0, 2)  # []: no points
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise AssignmentError(f"{name} must have shape (n, 2) of (north_m, east_m), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise AssignmentError(f"{name} must be finite")
    return arr


def _sq_dist_m2(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    diff = a[:, None, :] - b[None, :, :]
    return np.asarray(np.einsum("ijk,ijk->ij", diff, diff), dtype=np.float64)


def assign_slots(positions_ne_m: Any, slots_ne_m: Any) -> NDArray[np.intp]:
    """Optimal slot for each follower: follower ``k`` gets slot ``result[k]`` (distinct indices into
    ``slots_ne_m``), minimising the sum of squared distances. Needs ``len(positions) <= len(slots)``."""
    positions = _points("positions_ne_m", positions_ne_m)
    slots = _points("slots_ne_m", slots_ne_m)
    m, s = positions.shape[0], slots.shape[0]
    if m > s:
        raise AssignmentError(f"more followers ({m}) than slots ({s})")
    if m == 0:
        return np.zeros(0, dtype=np.intp)
    rows, cols = linear_sum_assignment(_sq_dist_m2(positions, slots))
    result = np.empty(m, dtype=np.intp)
    result[rows] = cols
    return result


def assignment_cost_m2(positions_ne_m: Any, slots_ne_m: Any, assignment: Any) -> float:
    """Σ_k |p_k − s_assignment[k]|² (m²) of a given assignment."""
    positions = _points("positions_ne_m", positions_ne_m)
    slots = _points("slots_ne_m", slots_ne_m)
    idx = np.asarray(assignment, dtype=np.intp)
    if idx.shape != (positions.shape[0],):
        raise AssignmentError(f"assignment must have one slot per follower, got shape {idx.shape}")
    return float(np.sum((positions - slots[idx]) ** 2))


def takeoff_order(ground_ne_m: Any, air_ne_m: Any) -> list[int]:
    """Follower indices in take-off order: largest ground → air distance first, ties by lower index.
    Row ``k`` of ``air_ne_m`` is follower ``k``'s assigned air slot."""
    ground = _points("ground_ne_m", ground_ne_m)
    air = _points("air_ne_m", air_ne_m)
    if ground.shape != air.shape:
        raise AssignmentError(f"ground_ne_m {ground.shape} and air_ne_m {air.shape} must have the same shape")
    dist_m = np.hypot(*(air - ground).T)
    return sorted(range(ground.shape[0]), key=lambda k: (-float(dist_m[k]), k))
