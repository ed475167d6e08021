"""Formations: where each UAV of the swarm flies relative to the master, in the master's body frame.

Model
-----
A formation of ``N`` UAVs (the master included) with spacing ``d`` is an ``(N, 2)`` array of body-frame
offsets ``(right_m, forward_m)``, one row per *slot*. One slot, :meth:`Formation.master_slot`, belongs to
the master and is exactly ``(0, 0)``; the others are the followers' slots (:func:`follower_slots`). Every
formation here promises that all pairwise slot distances are at least ``d`` (:meth:`min_spacing_promise`),
so no follower's slot is ever the master's own position.

The offsets turn into earth-frame NED offsets by the master's compass heading ψ (0 = north, clockwise)::

    north = −right·sinψ + forward·cosψ
    east  =  right·cosψ + forward·sinψ

(:func:`body_to_ned`, :func:`slot_offsets_ned`). With ψ = 0 forward is north and right is east; with
ψ = π/2 forward is east and right is south. The rotation is applied for every formation, always.

Formations (registry names)
---------------------------
``linear``          lateral line through the master (ArduSim's *Linear*, the thesis' geometry): centre
                    c = ⌊N/2⌋, slot i at ((i − c)·d, 0). ``--formation linear`` means this lateral line; with
                    N = 2 the follower flies d to the **left** of the master (slot 0).
``trail``           column behind the master ("follower behind"): master slot 0 in front, slot k at (0, −k·d).
``matrix``          regular grid: cols = ⌈√N⌉, rows = ⌈N/cols⌉, filled row by row from the front-left, the
                    partial last row centred; the master takes the cell nearest the grid's centre (ties:
                    lowest slot index) and the grid is shifted so that cell is the origin.
``compact-matrix``  square lattice (pitch d) filled in square rings max(|i|, |j|) = k around the master,
                    nearest-first inside a ring, each group of 4 symmetric points in opposite pairs.
``circle``          master at the centre (slot 0), the others on a ring starting straight ahead, clockwise;
                    radius d for N ≤ 7, else d / (2·sin(π/(N−1))) so ring neighbours are exactly d apart.
                    For N − 1 ≤ 6 ring points at radius d the neighbour distance 2d·sin(π/(N−1)) is ≥ d
                    (equal at N = 7), so the promise holds everywhere.
``compact-mesh``    triangular lattice (pitch d) filled in hexagonal rings, nearest-first, each group of 6
                    symmetric points in opposite pairs.
``random``          seeded rejection sampling in a disc of radius d·(√N + 1) around the master (about 19 %
                    area fill at N = 100, far below the 55 % where random packing jams); every pair ≥ d.
``split-up``        K clusters (default 3) on rays at compass angles 2πk/K from straight ahead; each cluster
                    is a compact mesh around its own centre, the clusters are at least ``gap_spacings``·d
                    (default 2) from each other and from the master. With fewer followers than K, only
                    N − 1 rays are used.

Deliberately unlike ArduSim: the heading rotation is never skipped, a follower is never given the master's
slot, all index arithmetic is exact integer arithmetic (lattice coordinates are integers; sort keys are
integer tuples), and ties are broken by explicit keys, never by hash order.

Bad ``n_uavs``/``spacing_m``/options raise :class:`FormationError`, a :class:`ValueError`.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, ClassVar, overload

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "FORMATIONS",
    "CircleFormation",
    "CompactMatrixFormation",
    "CompactMeshFormation",
    "Formation",
    "FormationError",
    "LinearFormation",
    "MatrixFormation",
    "RandomFormation",
    "SplitUpFormation",
    "TrailFormation",
    "body_to_ned",
    "check_formation_name",
    "follower_slots",
    "formation_names",
    "get_formation",
    "slot_offsets_ned",
]

FloatOrArray = float | NDArray[np.float64]
_SQRT3 = math.sqrt(3.0)


class FormationError(ValueError):
    """Invalid formation request: unknown name, bad option, bad ``n_uavs`` or ``spacing_m``."""


def _check_n_uavs(n_uavs: object) -> int:
    if isinstance(n_uavs, bool) or not isinstance(n_uavs, int | np.integer):
        raise FormationError(f"n_uavs must be an integer, got {n_uavs!r}")
    if n_uavs < 1:
        raise FormationError(f"n_uavs must be >= 1 (it counts the master too), got {n_uavs}")
    return int(n_uavs)


def _check_spacing(spacing_m: object) -> float:
    if isinstance(spacing_m, bool) or not isinstance(spacing_m, int | float | np.integer | np.floating):
        raise FormationError(f"spacing_m must be a number, got {spacing_m!r}")
    if not math.isfinite(spacing_m) or spacing_m <= 0.0:
        raise FormationError(f"spacing_m must be finite and > 0, got {spacing_m!r}")
    return float(spacing_m)


class Formation(ABC):
    """A formation: body-frame slot offsets for any swarm size, with the master's slot at the origin."""

    name: ClassVar[str]
    """Registry name, as given to ``--formation``."""
    description: ClassVar[str]
    """One line for help texts."""

    def body_offsets(self, n_uavs: int, spacing_m: float) -> NDArray[np.float64]:
        """Slot offsets ``(right_m, forward_m)``, shape ``(n_uavs, 2)``; row ``master_slot`` is ``(0, 0)``.

        A fresh array on every call; the same inputs always give the same values."""
        n = _check_n_uavs(n_uavs)
        d = _check_spacing(spacing_m)
        try:
            return _cached_body_offsets(self, n, d).copy()
        except TypeError:  # an unhashable subclass: compute every time
            return _compute_body_offsets(self, n, d)

    def master_slot(self, n_uavs: int) -> int:
        """Index of the master's (centre) slot."""
        _check_n_uavs(n_uavs)
        return 0

    def min_spacing_promise(self, spacing_m: float) -> float | None:
        """The minimum pairwise slot distance this formation guarantees (m), or None for no promise.

        Up to floating-point rounding: the circle's ring neighbours come out d·(1 − 1e-14) apart."""
        return _check_spacing(spacing_m)

    @abstractmethod
    def _offsets(self, n_uavs: int, spacing_m: float) -> NDArray[np.float64]:
        """Offsets for validated inputs; the master's row must be (0, 0) or is shifted there."""


def _compute_body_offsets(formation: Formation, n_uavs: int, spacing_m: float) -> NDArray[np.float64]:
    offsets = np.array(formation._offsets(n_uavs, spacing_m), dtype=np.float64).reshape(n_uavs, 2)
    return offsets - offsets[formation.master_slot(n_uavs)]  # exactly (0, 0) for the master


@lru_cache(maxsize=512)
def _cached_body_offsets(formation: Formation, n_uavs: int, spacing_m: float) -> NDArray[np.float64]:
    """Formations are immutable and deterministic, so a node may ask for its slots every control tick."""
    offsets = _compute_body_offsets(formation, n_uavs, spacing_m)
    offsets.setflags(write=False)
    return offsets


@dataclass(frozen=True)
class LinearFormation(Formation):
    """Lateral line through the master: slot i at ((i − ⌊N/2⌋)·d, 0); with N = 2 the follower is on the
    left."""

    name: ClassVar[str] = "linear"
    description: ClassVar[str] = "lateral line through the master (N=2: follower d to the left)"

    def master_slot(self, n_uavs: int) -> int:
        return _check_n_uavs(n_uavs) // 2

    def _offsets(self, n_uavs: int, spacing_m: float) -> NDArray[np.float64]:
        right = (np.arange(n_uavs) - n_uavs // 2) * spacing_m
        return np.column_stack([right, np.zeros(n_uavs)])


@dataclass(frozen=True)
class TrailFormation(Formation):
    """Column behind the master: master slot 0 in front, slot k at (0, −k·d)."""

    name: ClassVar[str] = "trail"
    description: ClassVar[str] = "column behind the master, d apart"

    def _offsets(self, n_uavs: int, spacing_m: float) -> NDArray[np.float64]:
        forward = -np.arange(n_uavs) * spacing_m
        return np.column_stack([np.zeros(n_uavs), forward])


@lru_cache(maxsize=256)
def _matrix_cells(n_uavs: int) -> tuple[tuple[tuple[int, int], ...], int]:
    """Grid cells in doubled integer coordinates (2·right/d, 2·forward/d) about the grid centre, row-major
    from the front-left, and the index of the cell nearest the centre (ties: lowest index)."""
    cols = math.isqrt(n_uavs - 1) + 1 if n_uavs > 1 else 1  # ⌈√N⌉ exactly
    rows = -(-n_uavs // cols)  # ⌈N / cols⌉
    cells: list[tuple[int, int]] = []
    for row in range(rows):
        in_row = min(cols, n_uavs - row * cols)
        y2 = rows - 1 - 2 * row
        cells.extend((2 * col - in_row + 1, y2) for col in range(in_row))
    master = min(range(n_uavs), key=lambda i: (cells[i][0] ** 2 + cells[i][1] ** 2, i))
    return tuple(cells), master


@dataclass(frozen=True)
class MatrixFormation(Formation):
    """Regular grid, cols = ⌈√N⌉, rows = ⌈N/cols⌉, master at the cell nearest the centre."""

    name: ClassVar[str] = "matrix"
    description: ClassVar[str] = "regular grid of ceil(sqrt(N)) columns, master nearest the centre"

    def master_slot(self, n_uavs: int) -> int:
        return _matrix_cells(_check_n_uavs(n_uavs))[1]

    def _offsets(self, n_uavs: int, spacing_m: float) -> NDArray[np.float64]:
        cells, _ = _matrix_cells(n_uavs)
        return np.array(cells, dtype=np.float64) * (spacing_m / 2.0)


# --- lattice rings ---------------------------------------------------------------------------------------

IntPoint = tuple[int, int]


def _ring_fill(
    n_points: int,
    ring_points: Callable[[int], list[IntPoint]],
    rotate: Callable[[IntPoint], IntPoint],
    pick_rank: Sequence[int],
    norm2: Callable[[IntPoint], int],
) -> list[IntPoint]:
    """The first ``n_points`` lattice points in ring order: ring 0 (the origin), ring 1, …; inside a ring
    nearest-first (exact integer norm), then by orbit under the lattice's rotation symmetry (its
    lexicographically smallest member), then by ``pick_rank`` of the rotation index inside the orbit."""
    order = len(pick_rank)
    chosen: list[IntPoint] = [(0, 0)]
    ring = 1
    while len(chosen) < n_points:
        keyed = []
        for p in ring_points(ring):
            orbit = [p]
            for _ in range(order - 1):
                orbit.append(rotate(orbit[-1]))
            canonical = min(orbit)
            # rotation index r with rotateʳ(canonical) == p
            q, r = canonical, 0
            while q != p:
                q, r = rotate(q), r + 1
            keyed.append(((norm2(p), canonical, pick_rank[r]), p))
        keyed.sort()
        chosen.extend(p for _, p in keyed[: n_points - len(chosen)])
        ring += 1
    return chosen


def _square_ring(k: int) -> list[IntPoint]:
    return [(i, j) for i in range(-k, k + 1) for j in range(-k, k + 1) if max(abs(i), abs(j)) == k]


def _hex_ring(k: int) -> list[IntPoint]:
    return [
        (a, b) for a in range(-k, k + 1) for b in range(-k, k + 1) if (abs(a) + abs(b) + abs(a + b)) // 2 == k
    ]


@lru_cache(maxsize=256)
def _compact_matrix_points(n_uavs: int) -> tuple[IntPoint, ...]:
    return tuple(
        _ring_fill(
            n_uavs,
            _square_ring,
            rotate=lambda p: (p[1], -p[0]),  # 90° clockwise in (right, forward)
            pick_rank=(0, 2, 1, 3),  # p, its opposite, then the other pair
            norm2=lambda p: p[0] * p[0] + p[1] * p[1],
        )
    )


@lru_cache(maxsize=256)
def _hex_points(n_points: int) -> tuple[IntPoint, ...]:
    """Axial coordinates (a, b): right = a + b/2, forward = b·√3/2 (pitch 1)."""
    return tuple(
        _ring_fill(
            n_points,
            _hex_ring,
            rotate=lambda p: (-p[1], p[0] + p[1]),  # 60° about the origin
            pick_rank=(0, 2, 4, 1, 3, 5),  # rotation 0, 3 (opposite), 1, 4, 2, 5
            norm2=lambda p: p[0] * p[0] + p[0] * p[1] + p[1] * p[1],
        )
    )


def _hex_to_body(points: Sequence[IntPoint], spacing_m: float) -> NDArray[np.float64]:
    arr = np.array(points, dtype=np.float64).reshape(-1, 2)
    right = (arr[:, 0] + arr[:, 1] / 2.0) * spacing_m
    forward = arr[:, 1] * (_SQRT3 / 2.0) * spacing_m
    return np.column_stack([right, forward])


@dataclass(frozen=True)
class CompactMatrixFormation(Formation):
    """Square lattice filled in square rings around the master, nearest-first, balanced over the sides."""

    name: ClassVar[str] = "compact-matrix"
    description: ClassVar[str] = "square lattice in rings around the master, nearest first"

    def _offsets(self, n_uavs: int, spacing_m: float) -> NDArray[np.float64]:
        return np.array(_compact_matrix_points(n_uavs), dtype=np.float64) * spacing_m


@dataclass(frozen=True)
class CircleFormation(Formation):
    """Master at the centre, the followers on a ring (radius d, or larger so neighbours are d apart)."""

    name: ClassVar[str] = "circle"
    description: ClassVar[str] = "followers on a ring around the master"

    @staticmethod
    def radius_m(n_uavs: int, spacing_m: float) -> float:
        """Ring radius: d for N ≤ 7, else d / (2·sin(π/(N−1)))."""
        n = _check_n_uavs(n_uavs)
        d = _check_spacing(spacing_m)
        return d if n <= 7 else d / (2.0 * math.sin(math.pi / (n - 1)))

    def _offsets(self, n_uavs: int, spacing_m: float) -> NDArray[np.float64]:
        out = np.zeros((n_uavs, 2))
        if n_uavs > 1:
            radius_m = self.radius_m(n_uavs, spacing_m)
            angle_rad = 2.0 * math.pi * np.arange(n_uavs - 1) / (n_uavs - 1)
            out[1:, 0] = radius_m * np.sin(angle_rad)
            out[1:, 1] = radius_m * np.cos(angle_rad)
        return out


@dataclass(frozen=True)
class CompactMeshFormation(Formation):
    """Triangular lattice filled in hexagonal rings around the master, nearest-first."""

    name: ClassVar[str] = "compact-mesh"
    description: ClassVar[str] = "triangular lattice in hexagonal rings around the master, nearest first"

    def _offsets(self, n_uavs: int, spacing_m: float) -> NDArray[np.float64]:
        return _hex_to_body(_hex_points(n_uavs), spacing_m)


@dataclass(frozen=True)
class RandomFormation(Formation):
    """Seeded rejection sampling in a disc of radius d·(√N + 1); every pair of slots ≥ d apart."""

    name: ClassVar[str] = "random"
    description: ClassVar[str] = "random slots in a disc, at least d apart (seeded)"
    seed: int = 0
    """Seed of ``numpy.random.default_rng``: the same seed gives the same formation."""
    max_attempts_per_uav: int = 10_000
    """Candidates drawn per slot before giving up with :class:`FormationError`."""

    def __post_init__(self) -> None:
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise FormationError(f"random: seed must be an integer >= 0, got {self.seed!r}")
        if not isinstance(self.max_attempts_per_uav, int) or self.max_attempts_per_uav < 1:
            raise FormationError(
                f"random: max_attempts_per_uav must be >= 1, got {self.max_attempts_per_uav!r}"
            )

    @staticmethod
    def disc_radius_m(n_uavs: int, spacing_m: float) -> float:
        return _check_spacing(spacing_m) * (math.sqrt(_check_n_uavs(n_uavs)) + 1.0)

    def _offsets(self, n_uavs: int, spacing_m: float) -> NDArray[np.float64]:
        rng = np.random.default_rng(self.seed)
        radius_m = self.disc_radius_m(n_uavs, spacing_m)
        placed = np.zeros((n_uavs, 2))
        batch = 64
        for k in range(1, n_uavs):
            attempts = 0
            while True:
                if attempts >= self.max_attempts_per_uav:
                    raise FormationError(
                        f"random: could not place slot {k} of {n_uavs} at least {spacing_m} m from the others "
                        f"after {self.max_attempts_per_uav} attempts (seed {self.seed})"
                    )
                r = radius_m * np.sqrt(rng.random(batch))
                theta = 2.0 * math.pi * rng.random(batch)
                cand = np.column_stack([r * np.sin(theta), r * np.cos(theta)])
                dist2 = ((cand[:, None, :] - placed[None, :k, :]) ** 2).sum(axis=2)
                ok = np.flatnonzero(dist2.min(axis=1) >= spacing_m * spacing_m)
                if ok.size:
                    placed[k] = cand[ok[0]]
                    break
                attempts += batch
        return placed


@dataclass(frozen=True)
class SplitUpFormation(Formation):
    """K compact-mesh clusters on rays from the master, well apart from each other and from the master."""

    name: ClassVar[str] = "split-up"
    description: ClassVar[str] = "K clusters on rays from the master (default 3)"
    n_clusters: int = 3
    """Number of clusters (rays); fewer are used when there are fewer followers."""
    gap_spacings: float = 2.0
    """Minimum distance between clusters, and from the master, in units of the spacing (≥ 1)."""

    def __post_init__(self) -> None:
        if isinstance(self.n_clusters, bool) or not isinstance(self.n_clusters, int) or self.n_clusters < 1:
            raise FormationError(f"split-up: n_clusters must be an integer >= 1, got {self.n_clusters!r}")
        gap = self.gap_spacings
        if isinstance(gap, bool) or not isinstance(gap, int | float) or not math.isfinite(gap) or gap < 1.0:
            raise FormationError(f"split-up: gap_spacings must be a number >= 1, got {gap!r}")

    def cluster_sizes(self, n_uavs: int) -> list[int]:
        """Followers per cluster: as even as possible, larger clusters first (slots are assigned in order)."""
        n_followers = _check_n_uavs(n_uavs) - 1
        k = min(self.n_clusters, n_followers)
        return [n_followers // k + (1 if c < n_followers % k else 0) for c in range(k)] if k else []

    def _offsets(self, n_uavs: int, spacing_m: float) -> NDArray[np.float64]:
        sizes = self.cluster_sizes(n_uavs)
        out = [np.zeros((1, 2))]
        if sizes:
            k = len(sizes)
            cluster_radius = float(np.hypot(*_hex_to_body(_hex_points(sizes[0]), 1.0).T).max())
            dist = cluster_radius + self.gap_spacings  # clear of the master
            if k >= 2:  # adjacent clusters: chord 2·L·sin(π/K) ≥ 2ρ + gap
                dist = max(dist, (cluster_radius + self.gap_spacings / 2.0) / math.sin(math.pi / k))
            for c, size in enumerate(sizes):
                ray_rad = 2.0 * math.pi * c / k
                local = _hex_to_body(_hex_points(size), 1.0)  # (right, forward) about the cluster centre
                # rotate the cluster with its ray so clusters are congruent, then push it out along the ray
                cos_r, sin_r = math.cos(ray_rad), math.sin(ray_rad)
                right = local[:, 0] * cos_r + local[:, 1] * sin_r + dist * sin_r
                forward = -local[:, 0] * sin_r + local[:, 1] * cos_r + dist * cos_r
                out.append(np.column_stack([right, forward]) * spacing_m)
        return np.vstack(out)


FORMATIONS: dict[str, type[Formation]] = {
    cls.name: cls
    for cls in (
        LinearFormation,
        TrailFormation,
        MatrixFormation,
        CompactMatrixFormation,
        CircleFormation,
        CompactMeshFormation,
        RandomFormation,
        SplitUpFormation,
    )
}
"""Registry: formation name → class (construct with its options, or use :func:`get_formation`)."""


def formation_names() -> list[str]:
    """The registry names, in registry order."""
    return list(FORMATIONS)


def check_formation_name(name: str) -> None:
    """:class:`FormationError` (a ``ValueError``) unless ``name`` is a registry name as written (a run's
    ``--formation``: exact, where :func:`get_formation` also takes other cases and ``_``)."""
    if name not in FORMATIONS:
        raise FormationError(_unknown_formation(name))


def _unknown_formation(name: object) -> str:
    return f"unknown formation {name!r}; choose one of: {', '.join(FORMATIONS)}"


def get_formation(name: str, **options: Any) -> Formation:
    """The formation called ``name`` (case-insensitive, ``_`` accepted for ``-``), built with ``options``
    (e.g. ``seed=3`` for ``random``, ``n_clusters=2`` for ``split-up``)."""
    key = name.strip().lower().replace("_", "-") if isinstance(name, str) else name
    cls = FORMATIONS.get(key) if isinstance(key, str) else None
    if cls is None:
        raise FormationError(_unknown_formation(name))
    try:
        return cls(**options)
    except TypeError as exc:
        raise FormationError(f"formation {cls.name!r}: bad options {options!r} ({exc})") from None


# --- rotation into the earth frame -----------------------------------------------------------------------


@overload
def body_to_ned(right_m: float, forward_m: float, heading_rad: float) -> tuple[float, float]: ...  # type: ignore[overload-overlap]
@overload
def body_to_ned(
    right_m: FloatOrArray, forward_m: FloatOrArray, heading_rad: FloatOrArray
) -> tuple[NDArray[np.float64], NDArray[np.float64]]: ...
def body_to_ned(right_m: Any, forward_m: Any, heading_rad: Any) -> Any:
    """Body offset (right_m, forward_m) → earth offset (north_m, east_m) for compass heading ψ:
    ``north = −right·sinψ + forward·cosψ``, ``east = right·cosψ + forward·sinψ``."""
    scalar = all(np.ndim(v) == 0 for v in (right_m, forward_m, heading_rad))
    right = np.asarray(right_m, dtype=np.float64)
    forward = np.asarray(forward_m, dtype=np.float64)
    heading = np.asarray(heading_rad, dtype=np.float64)
    sin_h, cos_h = np.sin(heading), np.cos(heading)
    north = -right * sin_h + forward * cos_h
    east = right * cos_h + forward * sin_h
    if scalar:
        return float(north), float(east)
    return north, east


def slot_offsets_ned(
    formation: Formation, n_uavs: int, spacing_m: float, heading_rad: float
) -> NDArray[np.float64]:
    """Every slot's earth-frame offset from the master, shape ``(n_uavs, 2)`` of ``(north_m, east_m)``."""
    if not isinstance(heading_rad, int | float | np.integer | np.floating) or not math.isfinite(heading_rad):
        raise FormationError(f"heading_rad must be a finite number, got {heading_rad!r}")
    offsets = formation.body_offsets(n_uavs, spacing_m)
    north, east = body_to_ned(offsets[:, 0], offsets[:, 1], float(heading_rad))
    return np.column_stack([north, east])


def follower_slots(formation: Formation, n_uavs: int) -> list[int]:
    """All slot indices except the master's, ascending."""
    master = formation.master_slot(n_uavs)
    return [i for i in range(n_uavs) if i != master]
