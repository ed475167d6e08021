"""ArduPilot's shaping primitives: ``saturating_error`` is ``sqrt_controller``'s inverse."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from swarm_follow.core.shaping import saturating_error, sqrt_controller

positive = st.floats(min_value=1e-3, max_value=1e3)


@given(
    rate=positive,
    p=st.just(0.0) | st.floats(min_value=1e-3, max_value=10.0),
    lim=st.just(0.0) | st.floats(min_value=1e-3, max_value=100.0),
)
def test_saturating_error_is_the_smallest_error_that_asks_for_the_rate(
    rate: float, p: float, lim: float
) -> None:
    if p == 0.0 and lim == 0.0:
        assert saturating_error(rate, p, lim) == math.inf  # a controller that never asks for anything
        return
    e = saturating_error(rate, p, lim)
    assert sqrt_controller(e, p, lim, 0.0) == pytest.approx(rate, rel=1e-9)
    assert sqrt_controller(e * (1 - 1e-6), p, lim, 0.0) < rate


def test_saturating_error_of_no_rate_is_zero() -> None:
    assert saturating_error(0.0, 1.0, 0.5) == 0.0
