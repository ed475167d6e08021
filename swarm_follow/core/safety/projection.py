"""The exact Euclidean projection of a velocity onto an intersection of half-spaces ``n·v ≤ b``.

A small active-set quadratic program (docs/design/safety.md): the separation rule's solver.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from swarm_follow.core.safety.config import InterventionKind


@dataclass
class _HalfSpace:
    normal: np.ndarray  # unit vector
    bound: float  # normal·v ≤ bound
    kind: InterventionKind
    sysid: int | None
    distance_m: float
    relaxable: bool
    peer_speed_m_s: float = 0.0  # n·v_j: the peer's own speed along the normal


def _violated(v: np.ndarray, cons: Sequence[_HalfSpace], relax: float, tol: float = 1e-9) -> list[int]:
    return [
        i
        for i, h in enumerate(cons)
        if float(h.normal @ v) > h.bound + (relax if h.relaxable else 0.0) + tol * (1.0 + abs(h.bound))
    ]


def _project_working(
    c: np.ndarray, cons: Sequence[_HalfSpace], relax: float
) -> tuple[np.ndarray, dict[int, float]] | None:
    """Exact projection of ``c`` onto the half-spaces (docs/design/safety.md); None when infeasible."""
    working: list[int] = _violated(c, cons, relax)
    if not working:
        return c.copy(), {}
    bounds = [h.bound + (relax if h.relaxable else 0.0) for h in cons]
    while True:
        best: tuple[float, np.ndarray, dict[int, float]] | None = None
        for k in range(1, min(3, len(working)) + 1):
            for subset in itertools.combinations(working, k):
                normals = np.array([cons[i].normal for i in subset])
                gram = normals @ normals.T
                if abs(float(np.linalg.det(gram))) < 1e-10:
                    continue
                rhs = normals @ c - np.array([bounds[i] for i in subset])
                lam = np.linalg.solve(gram, rhs)
                if np.any(lam < -1e-12):
                    continue
                v = c - normals.T @ lam
                if _violated(v, [cons[i] for i in working], relax):
                    continue
                dist = float(np.dot(v - c, v - c))
                if best is None or dist < best[0] - 1e-15:
                    best = (dist, v, {i: float(x) for i, x in zip(subset, lam, strict=True)})
        if best is None:
            return None
        v = best[1]
        more = [i for i in _violated(v, cons, relax) if i not in working]
        if not more:
            return v, best[2]
        working.extend(more)


def _project(c: np.ndarray, cons: Sequence[_HalfSpace]) -> tuple[np.ndarray, dict[int, float], float]:
    """Projection with the smallest uniform relaxation ``δ`` of the peers' bounds that is feasible."""
    found = _project_working(c, cons, 0.0)
    if found is not None:
        return found[0], found[1], 0.0
    peer_bounds = [h.bound for h in cons if h.relaxable]
    hi = max(0.0, -min(peer_bounds, default=0.0)) + 1e-6
    best = _project_working(c, cons, hi)
    if best is None:  # cannot happen: every half-space then contains v = 0; keep the copter still
        return np.zeros(3), {}, hi
    lo = 0.0
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        trial = _project_working(c, cons, mid)
        if trial is None:
            lo = mid
        else:
            hi, best = mid, trial
        if hi - lo < 1e-4:
            break
    return best[0], best[1], hi
