"""The heading rate read from ATTITUDE, pinned on recorded corners (``tests/fixtures/corner_*.tlog``).

At a corner flown with a constant yaw command the copter is rolled (drag of the crosswise speed) while its
pitch swings by ~30°, and its heading wobbles. ATTITUDE's ``yawspeed`` is the body rate r: it misses the
heading's own rate by ~0.1 rad/s there (on SITL V4.7.0-dev: 0.11 rad/s), which at a 50 m lever arm is
5 m/s of slot velocity. The Euler rate ψ̇ = (q sinφ + r cosφ)/cosθ must match the Euler yaw's derivative.

Most of that wobble is not a turn at all: ArduCopter holds a heading h and builds its attitude as a tilt
after a turn h, so the Euler yaw of a copter rolled and pitched at once differs from h by about φθ/2. The
heading it holds (:func:`swarm_follow.core.geo.thrust_vector_heading_rad`) barely moves on SITL, and its rate
from the body rates matches its derivative.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from swarm_follow.sitl.characterize import analyse_corner, attitude_rows_from_tlog

FIXTURES = sorted((Path(__file__).parent / "fixtures").glob("corner_*.tlog"))


def test_there_is_a_corner_fixture() -> None:
    assert FIXTURES and all(f.stat().st_size < 50_000 for f in FIXTURES)


@pytest.mark.parametrize("path", FIXTURES, ids=[f.stem for f in FIXTURES])
def test_euler_rate_is_the_heading_derivative_and_yawspeed_is_not(path: Path) -> None:
    rows = attitude_rows_from_tlog(path)
    a = analyse_corner(rows)
    assert a.samples >= 150  # ~20 Hz over the corner and the seconds after it
    assert a.roll_max_deg > 8.0 and a.pitch_range_deg > 15.0  # tilted, and the tilt changes
    assert a.heading_range_deg > 1.0 and a.heading_rate_peak_rad_s > 0.04  # the heading wobbles
    assert a.yawspeed_error_max_rad_s > 0.08
    assert a.euler_error_max_rad_s < 0.03
    assert a.euler_error_rms_rad_s < 0.005
    # the heading held: a fifth of the Euler yaw's wobble on SITL (0.53° of 2.55°), none on the simulator
    assert a.held_heading_range_deg < 0.6 and a.held_heading_range_deg < a.heading_range_deg / 4
    assert a.held_rate_error_max_rad_s < 0.01


def test_corner_rows_come_from_the_tlog_as_sent() -> None:
    rows = attitude_rows_from_tlog(FIXTURES[0])
    t_s = rows[:, 0]
    assert np.all(np.diff(t_s) > 0)  # in the vehicle's time order
    assert np.all(np.abs(rows[:, 1:4]) <= np.pi)
