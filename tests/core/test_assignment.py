"""Tests of swarm_follow.core.assignment: optimality against brute force, the no-close-approach property,
take-off order and input validation."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from swarm_follow.core.assignment import AssignmentError, assign_slots, assignment_cost_m2, takeoff_order
from swarm_follow.core.formations import follower_slots, get_formation, slot_offsets_ned

coord = st.floats(-1000.0, 1000.0, allow_nan=False, allow_infinity=False)


def brute_force_cost_m2(positions: np.ndarray, slots: np.ndarray) -> float:
    best = math.inf
    for perm in itertools.permutations(range(len(slots)), len(positions)):
        best = min(best, float(np.sum((positions - slots[list(perm)]) ** 2)))
    return best


@st.composite
def problems(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray]:
    n_slots = draw(st.integers(1, 6))
    n_followers = draw(st.integers(0, n_slots))
    positions = draw(arrays(np.float64, (n_followers, 2), elements=coord))
    slots = draw(arrays(np.float64, (n_slots, 2), elements=coord))
    return positions, slots


@settings(max_examples=300, deadline=None)
@given(problems())
def test_optimal_against_brute_force(problem: tuple[np.ndarray, np.ndarray]) -> None:
    positions, slots = problem
    result = assign_slots(positions, slots)
    assert result.shape == (len(positions),)
    assert result.dtype == np.intp
    assert len(set(result.tolist())) == len(result)  # injective
    assert all(0 <= j < len(slots) for j in result)
    cost = assignment_cost_m2(positions, slots, result)
    best = brute_force_cost_m2(positions, slots)
    assert cost <= best + 1e-9 * max(1.0, best)
    # deterministic
    assert np.array_equal(result, assign_slots(positions.copy(), slots.copy()))


@settings(max_examples=100, deadline=None)
@given(st.integers(2, 12), st.integers(0, 2**32 - 1))
def test_straight_synchronised_paths_keep_delta_over_sqrt2(n: int, seed: int) -> None:
    """Followers flying straight to their optimal slots and arriving together never come closer than
    min(start separation, slot separation)/√2 (see the module docstring)."""
    rng = np.random.default_rng(seed)
    positions = rng.uniform(-100, 100, (n, 2))
    slots = rng.uniform(-100, 100, (n, 2))
    result = assign_slots(positions, slots)
    goals = slots[result]
    for i, j in itertools.combinations(range(n), 2):
        dp = positions[i] - positions[j]
        ds = goals[i] - goals[j]
        assert float(dp @ ds) >= -1e-9 * (1 + float(dp @ dp) + float(ds @ ds))  # no improving swap
        delta = min(float(np.hypot(*dp)), float(np.hypot(*ds)))
        t = np.linspace(0.0, 1.0, 101)[:, None]
        gap = np.hypot(*((1 - t) * dp + t * ds).T)
        assert gap.min() >= delta / math.sqrt(2) - 1e-9


def test_known_small_case() -> None:
    # two followers side by side, slots straight ahead of each: no swap
    positions = np.array([[0.0, 0.0], [0.0, 10.0]])
    slots = np.array([[50.0, 10.0], [50.0, 0.0]])
    assert assign_slots(positions, slots).tolist() == [1, 0]
    # the squared criterion: follower 0 in the middle, one far slot each side
    positions = np.array([[0.0, 0.0], [0.0, 1.0]])
    slots = np.array([[0.0, -10.0], [0.0, 10.0], [0.0, 100.0]])
    assert assign_slots(positions, slots).tolist() == [0, 1]


def test_rectangular_picks_the_nearest_free_slots() -> None:
    slots = np.array([[100.0, 0.0], [0.0, 0.0], [-100.0, 0.0], [5.0, 5.0]])
    positions = np.array([[1.0, 1.0], [4.0, 4.0]])
    result = assign_slots(positions, slots)
    assert sorted(result.tolist()) == [1, 3]
    assert result.tolist() == [1, 3]


def test_followers_already_on_their_slots_stay() -> None:
    formation = get_formation("compact-mesh")
    n_uavs = 19
    ned = slot_offsets_ned(formation, n_uavs, 10.0, 0.7)
    free = ned[follower_slots(formation, n_uavs)]
    rng = np.random.default_rng(3)
    order = rng.permutation(len(free))
    positions = free[order] + rng.normal(0.0, 0.5, free.shape)  # each within ~1 m of a distinct slot
    assert assign_slots(positions, free).tolist() == order.tolist()


def test_ties_are_deterministic() -> None:
    positions = np.zeros((4, 2))  # every assignment costs the same
    slots = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
    first = assign_slots(positions, slots)
    assert sorted(first.tolist()) == [0, 1, 2, 3]
    for _ in range(5):
        assert np.array_equal(assign_slots(positions, slots), first)


def test_empty() -> None:
    assert assign_slots(np.zeros((0, 2)), np.zeros((3, 2))).shape == (0,)
    assert assign_slots([], []).shape == (0,)
    assert takeoff_order(np.zeros((0, 2)), np.zeros((0, 2))) == []


def test_validation() -> None:
    with pytest.raises(AssignmentError, match="more followers"):
        assign_slots(np.zeros((3, 2)), np.zeros((2, 2)))
    with pytest.raises(AssignmentError, match=r"shape \(n, 2\)"):
        assign_slots(np.zeros((3, 3)), np.zeros((3, 3)))
    with pytest.raises(AssignmentError, match="positions_ne_m"):
        assign_slots(np.zeros(4), np.zeros((3, 2)))
    with pytest.raises(AssignmentError, match="finite"):
        assign_slots(np.array([[0.0, math.nan]]), np.zeros((1, 2)))
    with pytest.raises(AssignmentError, match="slots_ne_m"):
        assign_slots(np.zeros((1, 2)), [["a", "b"]])
    with pytest.raises(AssignmentError, match="same shape"):
        takeoff_order(np.zeros((2, 2)), np.zeros((3, 2)))
    with pytest.raises(AssignmentError, match="one slot per follower"):
        assignment_cost_m2(np.zeros((2, 2)), np.zeros((2, 2)), [0])
    assert issubclass(AssignmentError, ValueError)


def test_takeoff_order_largest_first_ties_by_index() -> None:
    ground = np.zeros((5, 2))
    air = np.array([[3.0, 4.0], [10.0, 0.0], [0.0, 5.0], [1.0, 0.0], [0.0, -10.0]])
    # distances 5, 10, 5, 1, 10
    assert takeoff_order(ground, air) == [1, 4, 0, 2, 3]


@given(arrays(np.float64, (7, 2), elements=coord), arrays(np.float64, (7, 2), elements=coord))
def test_takeoff_order_is_a_sorted_permutation(ground: np.ndarray, air: np.ndarray) -> None:
    order = takeoff_order(ground, air)
    assert sorted(order) == list(range(7))
    dist = np.hypot(*(air - ground).T)[order]
    assert np.all(np.diff(dist) <= 0)
