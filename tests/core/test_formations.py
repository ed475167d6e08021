"""Tests of swarm_follow.core.formations: hand-written small layouts and properties for N = 1..100."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.distance import pdist

from swarm_follow.core.formations import (
    FORMATIONS,
    CircleFormation,
    Formation,
    FormationError,
    RandomFormation,
    SplitUpFormation,
    _cached_body_offsets,
    _compute_body_offsets,
    body_to_ned,
    follower_slots,
    formation_names,
    get_formation,
    slot_offsets_ned,
)

ALL_NAMES = [
    "linear",
    "trail",
    "matrix",
    "compact-matrix",
    "circle",
    "compact-mesh",
    "random",
    "split-up",
]
S3 = math.sqrt(3.0)


def test_registry_names() -> None:
    assert formation_names() == ALL_NAMES
    assert set(FORMATIONS) == set(ALL_NAMES)
    for name in ALL_NAMES:
        formation = get_formation(name)
        assert isinstance(formation, Formation)
        assert formation.name == name
        assert formation.description


def test_get_formation_errors_and_aliases() -> None:
    with pytest.raises(FormationError, match=r"unknown formation 'hexagon'; choose one of: linear, trail"):
        get_formation("hexagon")
    with pytest.raises(ValueError, match="unknown formation"):
        get_formation("")
    assert isinstance(get_formation("Compact_Matrix"), type(get_formation("compact-matrix")))
    assert get_formation("random", seed=5) == RandomFormation(seed=5)
    with pytest.raises(FormationError, match="bad options"):
        get_formation("linear", seed=1)
    with pytest.raises(FormationError, match="seed"):
        get_formation("random", seed=-1)
    with pytest.raises(FormationError, match="n_clusters"):
        get_formation("split-up", n_clusters=0)
    with pytest.raises(FormationError, match="gap_spacings"):
        get_formation("split-up", gap_spacings=0.5)


@pytest.mark.parametrize("name", ALL_NAMES)
@pytest.mark.parametrize("bad_n", [0, -3, 2.5, True, "4"])
def test_bad_n_uavs(name: str, bad_n: object) -> None:
    with pytest.raises(FormationError, match="n_uavs"):
        get_formation(name).body_offsets(bad_n, 10.0)  # type: ignore[arg-type]


@pytest.mark.parametrize("name", ALL_NAMES)
@pytest.mark.parametrize("bad_d", [0.0, -1.0, math.nan, math.inf, None])
def test_bad_spacing(name: str, bad_d: object) -> None:
    with pytest.raises(FormationError, match="spacing_m"):
        get_formation(name).body_offsets(4, bad_d)  # type: ignore[arg-type]


@pytest.mark.parametrize("name", ALL_NAMES)
def test_single_uav_is_the_master(name: str) -> None:
    formation = get_formation(name)
    assert formation.body_offsets(1, 10.0).tolist() == [[0.0, 0.0]]
    assert formation.master_slot(1) == 0
    assert follower_slots(formation, 1) == []


# --- hand-written layouts (right_m, forward_m), d = 10 ---------------------------------------------------


def test_linear_small() -> None:
    f = get_formation("linear")
    assert f.body_offsets(2, 10.0).tolist() == [[-10.0, 0.0], [0.0, 0.0]]  # follower 10 m to the left
    assert f.master_slot(2) == 1
    assert f.body_offsets(3, 10.0).tolist() == [[-10.0, 0.0], [0.0, 0.0], [10.0, 0.0]]
    assert f.body_offsets(4, 10.0).tolist() == [[-20.0, 0.0], [-10.0, 0.0], [0.0, 0.0], [10.0, 0.0]]
    assert follower_slots(f, 4) == [0, 1, 3]


def test_trail_small() -> None:
    f = get_formation("trail")
    assert f.body_offsets(3, 10.0).tolist() == [[0.0, 0.0], [0.0, -10.0], [0.0, -20.0]]
    assert f.master_slot(3) == 0


def test_matrix_small() -> None:
    f = get_formation("matrix")
    # 2 x 2: all cells equidistant from the centre, master takes slot 0 (front-left)
    assert f.master_slot(4) == 0
    assert f.body_offsets(4, 10.0).tolist() == [[0.0, 0.0], [10.0, 0.0], [0.0, -10.0], [10.0, -10.0]]
    # 3 rows x 3 cols with the master in the middle
    assert f.master_slot(9) == 4
    expected9 = [[x, y] for y in (10.0, 0.0, -10.0) for x in (-10.0, 0.0, 10.0)]
    assert f.body_offsets(9, 10.0).tolist() == expected9
    # N = 3: two in front, the partial back row centred and holding the master
    assert f.master_slot(3) == 2
    assert f.body_offsets(3, 10.0).tolist() == [[-5.0, 10.0], [5.0, 10.0], [0.0, 0.0]]


@pytest.mark.parametrize("n", [2, 3, 5, 10, 17, 30, 64, 99, 100])
def test_matrix_grid_dimensions(n: int) -> None:
    offsets = get_formation("matrix").body_offsets(n, 1.0)
    cols = math.ceil(math.sqrt(n))
    rows = math.ceil(n / cols)
    forwards = np.unique(np.round(offsets[:, 1], 9))
    assert len(forwards) == rows
    per_row = [int(np.sum(np.isclose(offsets[:, 1], y))) for y in forwards]
    assert max(per_row) == cols and sum(per_row) == n
    # the master is one of the cells nearest the bounding-box centre
    centre = (offsets.min(axis=0) + offsets.max(axis=0)) / 2
    dist = np.hypot(*(offsets - centre).T)
    assert dist[get_formation("matrix").master_slot(n)] == pytest.approx(dist.min())


def test_circle_small() -> None:
    f = get_formation("circle")
    # 4 followers on a ring of radius d: ahead, right, behind, left
    expected = np.array([[0.0, 0.0], [0.0, 10.0], [10.0, 0.0], [0.0, -10.0], [-10.0, 0.0]])
    np.testing.assert_allclose(f.body_offsets(5, 10.0), expected, atol=1e-12)
    # N = 7: six on the ring, neighbours exactly d apart
    ring = f.body_offsets(7, 10.0)[1:]
    np.testing.assert_allclose(np.hypot(*ring.T), 10.0)
    np.testing.assert_allclose(np.hypot(*(ring - np.roll(ring, 1, axis=0)).T), 10.0)


@pytest.mark.parametrize("n", [8, 9, 20, 100])
def test_circle_large_ring_neighbours_are_d_apart(n: int) -> None:
    offsets = get_formation("circle").body_offsets(n, 10.0)
    ring = offsets[1:]
    radius = 10.0 / (2 * math.sin(math.pi / (n - 1)))
    assert CircleFormation.radius_m(n, 10.0) == pytest.approx(radius)
    np.testing.assert_allclose(np.hypot(*ring.T), radius)
    np.testing.assert_allclose(np.hypot(*(ring - np.roll(ring, 1, axis=0)).T), 10.0)


def test_compact_matrix_fills_square_rings() -> None:
    f = get_formation("compact-matrix")
    first5 = f.body_offsets(5, 10.0)
    assert sorted(map(tuple, first5.tolist())) == sorted(
        [(0.0, 0.0), (10.0, 0.0), (-10.0, 0.0), (0.0, 10.0), (0.0, -10.0)]
    )
    for k in (1, 2, 3, 4):
        n = (2 * k + 1) ** 2
        offsets = f.body_offsets(n, 10.0)
        expected = {(i * 10.0, j * 10.0) for i in range(-k, k + 1) for j in range(-k, k + 1)}
        assert set(map(tuple, offsets.tolist())) == expected  # a full (2k+1)² square
    offsets = f.body_offsets(49, 1.0)
    ring = np.max(np.abs(offsets), axis=1)
    norm = np.hypot(*offsets.T)
    assert np.all(np.diff(ring) >= 0)  # ring by ring
    same_ring = np.diff(ring) == 0
    assert np.all(np.diff(norm)[same_ring] >= -1e-12)  # nearest-first inside a ring


def test_compact_mesh_fills_hexagonal_rings() -> None:
    f = get_formation("compact-mesh")
    hexagon = f.body_offsets(7, 10.0)
    np.testing.assert_allclose(np.hypot(*hexagon[1:].T), 10.0)
    angles = np.sort(np.degrees(np.arctan2(hexagon[1:, 0], hexagon[1:, 1])) % 360)
    np.testing.assert_allclose(angles, [30, 90, 150, 210, 270, 330], atol=1e-9)
    ring2 = f.body_offsets(19, 10.0)[7:]
    norms = np.hypot(*ring2.T)
    np.testing.assert_allclose(sorted(norms), [10 * S3] * 6 + [20.0] * 6, atol=1e-9)
    assert np.all(np.diff(norms) >= -1e-9)  # the √3 d points come first: nearest-first


@pytest.mark.parametrize(("name", "n"), [("compact-matrix", 9), ("compact-matrix", 25), ("compact-mesh", 7)])
def test_complete_rings_are_balanced(name: str, n: int) -> None:
    offsets = get_formation(name).body_offsets(n, 10.0)
    np.testing.assert_allclose(offsets.mean(axis=0), [0.0, 0.0], atol=1e-9)


@pytest.mark.parametrize(("name", "n"), [("compact-matrix", 3), ("compact-mesh", 3), ("compact-mesh", 5)])
def test_opposite_pairs_first(name: str, n: int) -> None:
    """Each symmetric group is filled in opposite pairs: an odd count of followers filled so far from a
    group of 4 or 6 still has its first pairs balanced about the master."""
    offsets = get_formation(name).body_offsets(n, 10.0)
    np.testing.assert_allclose(offsets.sum(axis=0), [0.0, 0.0], atol=1e-9)


def test_random_is_seeded() -> None:
    a = RandomFormation(seed=1).body_offsets(30, 10.0)
    _cached_body_offsets.cache_clear()
    b = get_formation("random", seed=1).body_offsets(30, 10.0)
    c = RandomFormation(seed=2).body_offsets(30, 10.0)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    assert np.all(np.hypot(*a.T) <= RandomFormation.disc_radius_m(30, 10.0))


def test_random_raises_when_it_cannot_place() -> None:
    class TooSmall(RandomFormation):
        @staticmethod
        def disc_radius_m(n_uavs: int, spacing_m: float) -> float:
            return 0.5 * spacing_m  # nothing fits d away from the master

    with pytest.raises(FormationError, match=r"could not place slot 1 of 3"):
        TooSmall(max_attempts_per_uav=500).body_offsets(3, 10.0)


def test_split_up_clusters() -> None:
    f = SplitUpFormation()
    assert f.cluster_sizes(1) == []
    assert f.cluster_sizes(3) == [1, 1]
    assert f.cluster_sizes(11) == [4, 3, 3]
    four = f.body_offsets(4, 10.0)  # one follower on each of three rays, 2 d out
    np.testing.assert_allclose(np.hypot(*four[1:].T), 20.0)
    angles = np.sort(np.degrees(np.arctan2(four[1:, 0], four[1:, 1])) % 360)
    np.testing.assert_allclose(angles, [0.0, 120.0, 240.0], atol=1e-9)
    # clusters keep at least gap·d from each other and from the master
    offsets = SplitUpFormation(n_clusters=4, gap_spacings=3.0).body_offsets(41, 1.0)
    sizes = SplitUpFormation(n_clusters=4).cluster_sizes(41)
    bounds = np.cumsum([1, *sizes])
    groups = [offsets[lo:hi] for lo, hi in itertools.pairwise(bounds)]
    for i, g in enumerate(groups):
        assert np.hypot(*g.T).min() >= 3.0 - 1e-9
        for h in groups[i + 1 :]:
            assert np.hypot(*(g[:, None, :] - h[None, :, :]).transpose(2, 0, 1)).min() >= 3.0 - 1e-9


# --- rotation --------------------------------------------------------------------------------------------


def test_body_to_ned_cardinal_headings() -> None:
    assert body_to_ned(0.0, 1.0, 0.0) == pytest.approx((1.0, 0.0))  # forward = north
    assert body_to_ned(1.0, 0.0, 0.0) == pytest.approx((0.0, 1.0))  # right = east
    assert body_to_ned(0.0, 1.0, math.pi / 2) == pytest.approx((0.0, 1.0))  # forward = east
    assert body_to_ned(1.0, 0.0, math.pi / 2) == pytest.approx((-1.0, 0.0))  # right = south
    assert body_to_ned(1.0, 0.0, math.pi) == pytest.approx((0.0, -1.0))  # right = west
    north, east = body_to_ned(np.array([1.0, 0.0]), np.array([0.0, 1.0]), math.pi / 2)
    np.testing.assert_allclose(north, [-1.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(east, [0.0, 1.0], atol=1e-15)
    assert all(isinstance(v, float) for v in body_to_ned(1.0, 2.0, 0.3))


def test_slot_offsets_ned_linear_follower_left_of_a_master_heading_east() -> None:
    ned = slot_offsets_ned(get_formation("linear"), 2, 50.0, math.pi / 2)
    np.testing.assert_allclose(ned, [[50.0, 0.0], [0.0, 0.0]], atol=1e-12)  # left of east-facing = north
    with pytest.raises(FormationError, match="heading_rad"):
        slot_offsets_ned(get_formation("linear"), 2, 50.0, math.nan)


# --- properties ------------------------------------------------------------------------------------------


@settings(max_examples=300, deadline=None)
@given(
    name=st.sampled_from(ALL_NAMES),
    n_uavs=st.integers(2, 100),
    spacing_m=st.floats(0.5, 200.0),
    heading_rad=st.floats(-10.0, 10.0),
)
def test_formation_properties(name: str, n_uavs: int, spacing_m: float, heading_rad: float) -> None:
    formation = get_formation(name)
    offsets = formation.body_offsets(n_uavs, spacing_m)
    assert offsets.shape == (n_uavs, 2) and offsets.dtype == np.float64
    assert np.all(np.isfinite(offsets))
    master = formation.master_slot(n_uavs)
    assert 0 <= master < n_uavs
    assert offsets[master].tolist() == [0.0, 0.0]
    assert follower_slots(formation, n_uavs) == sorted(set(range(n_uavs)) - {master})

    promise = formation.min_spacing_promise(spacing_m)
    assert promise == spacing_m  # every formation here promises d
    distances = pdist(offsets)
    assert distances.min() >= promise - 1e-9 * max(1.0, spacing_m)

    # determinism: a fresh computation (bypassing the cache) gives the same array, and callers get copies
    assert np.array_equal(offsets, _compute_body_offsets(get_formation(name), n_uavs, spacing_m))
    offsets[0, 0] += 1.0
    assert not np.array_equal(offsets, formation.body_offsets(n_uavs, spacing_m))
    offsets[0, 0] -= 1.0

    # rotation preserves all pairwise distances and keeps the master at the origin
    ned = slot_offsets_ned(formation, n_uavs, spacing_m, heading_rad)
    assert ned.shape == (n_uavs, 2)
    np.testing.assert_allclose(pdist(ned), distances, rtol=1e-12, atol=1e-9)
    assert ned[master] == pytest.approx([0.0, 0.0], abs=0.0)

    # heading 0: forward = north, right = east; heading π/2: forward = east, right = south
    np.testing.assert_array_equal(slot_offsets_ned(formation, n_uavs, spacing_m, 0.0), offsets[:, ::-1])
    east_facing = slot_offsets_ned(formation, n_uavs, spacing_m, math.pi / 2)
    np.testing.assert_allclose(east_facing[:, 0], -offsets[:, 0], atol=1e-9 * spacing_m * n_uavs)
    np.testing.assert_allclose(east_facing[:, 1], offsets[:, 1], atol=1e-9 * spacing_m * n_uavs)


@settings(max_examples=50, deadline=None)
@given(name=st.sampled_from(ALL_NAMES), n_uavs=st.integers(2, 60), spacing_m=st.floats(1.0, 100.0))
def test_offsets_scale_with_spacing(name: str, n_uavs: int, spacing_m: float) -> None:
    formation = get_formation(name)
    unit = formation.body_offsets(n_uavs, 1.0)
    np.testing.assert_allclose(
        formation.body_offsets(n_uavs, spacing_m), unit * spacing_m, rtol=1e-12, atol=1e-9
    )
