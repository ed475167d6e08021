"""The follower log row's derived columns."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_follow.nodes.common import separation_m
from swarm_follow.nodes.follower_log import nearest_distance_m

_vector = st.lists(st.floats(-5_000.0, 5_000.0), min_size=3, max_size=3).map(np.array)


@settings(max_examples=300, deadline=None)
@given(_vector, st.lists(_vector, min_size=1, max_size=60))
def test_the_nearest_vehicle_is_the_closest_of_all_heard(own: np.ndarray, others: list[np.ndarray]) -> None:
    """The loop over every peer heard gives what the distance to each, one by one, gives."""
    one_by_one = min(math.dist(own.tolist(), other.tolist()) for other in others)
    assert math.isclose(nearest_distance_m(own, others), one_by_one, rel_tol=1e-12, abs_tol=1e-9)


@settings(max_examples=300, deadline=None)
@given(_vector, _vector)
def test_the_separation_on_floats_is_numpys_norm(a: np.ndarray, b: np.ndarray) -> None:
    """The same number, not only a close one: the follower's in-slot test compares it with a threshold."""
    assert separation_m(a, b) == float(np.linalg.norm(a - b))


def test_a_follower_that_hears_nobody_has_no_nearest_vehicle() -> None:
    assert math.isnan(nearest_distance_m(np.zeros(3), []))


def test_the_nearest_of_three_known_vehicles() -> None:
    own = np.array([10.0, 0.0, -20.0])
    others = [np.array([40.0, 0.0, -20.0]), np.array([10.0, 4.0, -17.0]), np.array([10.0, 0.0, -20.0 + 50.0])]
    assert nearest_distance_m(own, others) == 5.0
