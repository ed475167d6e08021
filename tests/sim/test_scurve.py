"""The S-curve leg of RTL's return (AC_WPNav's shape): limits, end state, and RTL flying it."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from swarm_follow.sim.copter import CopterMode
from swarm_follow.sim.scurve import StraightSCurve
from tests.sim.test_sim_dynamics import flying, run, vel


@given(
    length_m=st.floats(0.1, 2000.0),
    jerk_m_s3=st.floats(0.2, 10.0),
    accel_m_s2=st.floats(0.5, 5.0),
    speed_m_s=st.floats(0.5, 20.0),
)
def test_leg_respects_its_limits_and_ends_at_rest(
    length_m: float, jerk_m_s3: float, accel_m_s2: float, speed_m_s: float
) -> None:
    curve = StraightSCurve(length_m, jerk_m_s3, accel_m_s2, speed_m_s)
    t = np.linspace(0.0, curve.duration_s, 400)
    s, v, a = np.array([curve.at(x) for x in t]).T
    assert np.all(np.diff(s) >= -1e-9)  # never backwards
    assert np.max(v) <= speed_m_s * (1 + 1e-9) and np.max(np.abs(a)) <= accel_m_s2 * (1 + 1e-9)
    assert np.max(np.abs(np.diff(a))) <= jerk_m_s3 * (t[1] - t[0]) * (1 + 1e-6) + 1e-12
    assert curve.at(curve.duration_s) == (length_m, 0.0, 0.0)
    end = curve.at(curve.duration_s * (1 - 1e-9))
    assert end[0] == pytest.approx(length_m, rel=1e-6, abs=1e-6) and abs(end[1]) < 1e-3


def test_short_leg_never_reaches_full_speed_and_long_leg_cruises() -> None:
    short = StraightSCurve(37.0, 1.0, 2.5, 10.0)
    # 2.5 s of jerk up to 2.5 m/s², so 37 m peaks at v with v·(2.5 + v/2.5) = 37: 6.99 m/s, in 10.6 s
    assert short.peak_speed_m_s == pytest.approx(6.99, abs=0.01)
    assert short.duration_s == pytest.approx(10.59, abs=0.01)
    long = StraightSCurve(1000.0, 1.0, 2.5, 10.0)
    assert long.peak_speed_m_s == pytest.approx(10.0)
    assert long.at(50.0)[1] == pytest.approx(10.0) and long.at(50.0)[2] == 0.0


@pytest.mark.parametrize("bad", [{"jerk_m_s3": 0.0}, {"accel_m_s2": math.nan}, {"length_m": -1.0}])
def test_bad_limits_are_refused(bad: dict[str, float]) -> None:
    args = {"length_m": 10.0, "jerk_m_s3": 1.0, "accel_m_s2": 2.5, "speed_m_s": 5.0} | bad
    with pytest.raises(ValueError, match=next(iter(bad))):
        StraightSCurve(**args)


def test_rtl_flies_home_on_the_s_curve() -> None:
    """RTL from 37 m: a gentle start (WPNAV_JERK 1 m/s³), a peak near the planned 7 m/s, home in ~9 s.

    SITL V4.7.0-dev measured 11.0–11.2 s and 6.0 m/s: it flies a short leg to the stopping point first and
    its jerk rises over 0.3 s raised cosines (not modelled); the old shaper got home in 7.3 s."""
    c = flying(alt_m=20.0)
    for _ in range(50):  # 4 m/s north for 10 s, then a 4 s hover
        vel(c, 4.0, 0.0)
        run(c, 0.2)
    vel(c, 0.0, 0.0)
    run(c, 4.0)
    start_n_m = c.pos[0]
    assert c.set_mode(CopterMode.RTL)
    t0_s, speeds, home_s = c.time_s, [], None
    while c.time_s - t0_s < 20.0:
        run(c, 0.1)
        speeds.append((c.time_s - t0_s, abs(c.vel[0])))
        if home_s is None and abs(c.pos[0]) < 1.0:
            home_s = c.time_s - t0_s
    assert 35.0 < start_n_m < 42.0
    assert home_s is not None and 8.0 < home_s < 10.5
    assert max(s for _, s in speeds) == pytest.approx(
        StraightSCurve(start_n_m, 1.0, 2.5, 10.0).peak_speed_m_s, abs=0.6
    )
    assert max(s for t, s in speeds if t < 1.0) < 1.2  # jerk-limited start (the old shaper: 2.5 m/s² at once)
