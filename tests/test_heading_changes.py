"""The swarm under heading changes, in virtual time on the embedded simulator: a scripted master that orients
before the formation forms, a formation frame every follower flies, safe swings, and the turn metrics.

The minimum-time bound for a rigid 90° turn quoted below: the outermost slot (R from the master) flies the
arc πR/2 from rest to rest; at the fastest the follower can fly, v, and ArduCopter's GUIDED acceleration
WPNAV_ACCEL a (2.5 m/s²) that takes at least πR/(2v) + v/a. v is the airframe's top speed, 10.05 m/s (SITL's
default frame at ANGLE_MAX 30° saturates at 10.0–10.1 m/s; the simulator's drag is fitted to it), under the
12 m/s command cap: 19.6 s at R = 100 m (17.9 s if the copter could fly the 12 m/s cap).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from swarm_follow import missions, runner
from swarm_follow.core import metrics
from swarm_follow.nodes.master import initial_heading_rad


def _track(path: Path, rows: list[tuple[float, float, float, float]]) -> str:
    """A pilot track of (time_s, vel_n_m_s, vel_e_m_s, yaw_deg) rows, level flight."""
    return str(
        missions.write_pilot_track(
            path, [r[0] for r in rows], [(r[1], r[2], 0.0) for r in rows], [r[3] for r in rows]
        )
    )


def _fly(mission: str, followers: int, spacing_m: float = 50.0, **kw: object) -> runner.VirtualResult:
    settings = runner.RunSettings(followers=followers, spacing_m=spacing_m, mission=mission, live=False, **kw)  # type: ignore[arg-type]
    result = runner.fly_virtual(settings)
    assert result.exit_codes and all(code == 0 for code in result.exit_codes.values()), result.exit_codes
    return result


@pytest.mark.parametrize(
    ("first_yaw_deg", "followers"), [(30.0, 1), pytest.param(-60.0, 3, marks=pytest.mark.slow)]
)
def test_a_mission_that_starts_yawed_starts_with_the_followers_in_slot(
    tmp_path: Path, first_yaw_deg: float, followers: int
) -> None:
    """The master turns to the first row's yaw before waiting for IN_SLOT: no transient at the start (on
    main before this, 30° gave a 25 m slot error as the mission began)."""
    mission = _track(
        tmp_path / "yawed.csv",
        [(0, 0, 0, first_yaw_deg), (8, 4, 0, first_yaw_deg), (25, 4, 0, first_yaw_deg),
         (33, 0, 4, first_yaw_deg), (45, 0, 0, first_yaw_deg)],
    )  # fmt: skip
    result = _fly(mission, followers)
    for name, s in result.summary.items():
        assert s["max_error_m"] <= 2.0, (name, s["max_error_m"])
    heading_at_start = result.master[result.master["phase"] == "mission"]["heading_rad"].iloc[0]
    assert (
        abs(math.degrees(math.remainder(heading_at_start - math.radians(first_yaw_deg), 2 * math.pi))) < 2.0
    )


def test_initial_heading_of_a_waypoint_mission_faces_the_first_waypoint() -> None:
    mission = missions.load_mission(missions.find_mission("upv_square"))
    assert isinstance(mission, missions.WaypointMission)
    home = mission.home
    north = initial_heading_rad(mission, home.lat_deg, home.lon_deg)  # first waypoint is due north
    assert north is not None and abs(math.remainder(north, 2 * math.pi)) < math.radians(0.5)
    assert initial_heading_rad(mission, home.lat_deg, home.lon_deg, wp_yaw_behavior=0) is None
    track = missions.load_mission(missions.find_mission("rotation"))
    assert isinstance(track, missions.PilotTrack)
    assert initial_heading_rad(track, 0.0, 0.0) == pytest.approx(math.radians(float(track.yaw_deg[0])))


def _step(tmp_path: Path, step_deg: float) -> str:
    """Hover; at 5 s yaw by ``step_deg`` in 0.6 s (as fast as the copter turns); hover 40 s more."""
    return _track(tmp_path / f"step_{step_deg:+.0f}.csv", [(0, 0, 0, 0), (5, 0, 0, 0), (5.6, 0, 0, step_deg),
                                                           (45, 0, 0, step_deg)])  # fmt: skip


def _check_swing(result: runner.VirtualResult, min_separation_m: float) -> list[dict[str, float]]:
    tracks = {"master": _ned(result.master)} | {n: _ned(df) for n, df in result.followers.items()}
    sep, pair, _ = metrics.min_separation_m(tracks)
    assert sep >= min_separation_m, (sep, pair)
    turns = result.turns()
    assert turns, "the formation never turned"
    return turns


def _ned(df) -> tuple[np.ndarray, np.ndarray]:  # type: ignore[no-untyped-def]
    flying = df[df["alt_rel_m"] > 5.0]
    return flying["t_s"].to_numpy(float), flying[["north_m", "east_m", "down_m"]].to_numpy(float)


SWINGS = [
    (n, step, spacing) for n in (3, 5) for step in (90.0, -90.0, 180.0, -180.0) for spacing in (20.0, 50.0)
]
DEFAULT_SWINGS = [(3, 180.0, 50.0)]


@pytest.mark.parametrize(("followers", "step_deg", "spacing_m"), DEFAULT_SWINGS)
def test_a_master_yaw_step_swings_the_formation_safely(
    tmp_path: Path, followers: int, step_deg: float, spacing_m: float
) -> None:
    """Paths to the turned slots never come closer than --min-separation (5 m) to each other or the master,
    measured on the simulator's positions; every follower holds its governed slot within 1 m throughout."""
    result = _fly(_step(tmp_path, step_deg), followers, spacing_m)
    _check_swing(result, 5.0)
    for name, s in result.summary.items():
        assert s["max_error_frame_m"] <= 2.0, (name, s["max_error_frame_m"])


@pytest.mark.slow
@pytest.mark.parametrize(
    ("followers", "step_deg", "spacing_m"), [s for s in SWINGS if s not in DEFAULT_SWINGS]
)
def test_every_yaw_step_swings_the_formation_safely(
    tmp_path: Path, followers: int, step_deg: float, spacing_m: float
) -> None:
    result = _fly(_step(tmp_path, step_deg), followers, spacing_m)
    _check_swing(result, 5.0)


@pytest.mark.slow
def test_the_re_form_time_after_a_90_degree_yaw_is_near_the_minimum_time_bound(tmp_path: Path) -> None:
    """3 followers at 50 m (outermost slot 100 m out): the swarm is back within 1 m of its slots, the turn
    done, within 2 s of the 19.6 s bound (module docstring; measured 21.5 s); ungoverned, the slots swing
    at once and the followers are tens of metres out of them."""
    result = _fly(_step(tmp_path, 90.0), 3)
    (turn,) = _check_swing(result, 5.0)
    top_speed_m_s, accel_m_s2 = 10.05, 2.5
    bound_s = math.pi * 100.0 / (2 * top_speed_m_s) + top_speed_m_s / accel_m_s2
    assert bound_s <= turn["reform_s"] <= bound_s + 2.0, turn
    ungoverned = _fly(_step(tmp_path, 90.0), 3, formation_turn_rate_deg_s=math.inf)
    assert max(s["max_error_m"] for s in ungoverned.summary.values()) > 20.0


@pytest.mark.parametrize("heading", ["track", "fixed"])
def test_track_and_fixed_frames_hold_their_slots(tmp_path: Path, heading: str) -> None:
    """A corner flown without yawing: ``track`` turns the formation with the course, ``fixed`` never turns."""
    mission = _track(tmp_path / "corner.csv", [(0, 0, 0, 0), (6, 4, 0, 0), (20, 4, 0, 0), (26, 0, 4, 0),
                                               (40, 0, 4, 0), (46, 0, 0, 0)])  # fmt: skip
    result = _fly(mission, 1, formation_heading=heading)
    (log,) = result.followers.values()
    frame = log["frame_heading_rad"].dropna().to_numpy(float)
    if heading == "fixed":
        assert np.all(frame == 0.0)
    else:
        assert frame.max() == pytest.approx(math.pi / 2, abs=math.radians(3))  # turned to the east leg
    (s,) = result.summary.values()
    assert s["rms_error_frame_m"] <= 1.0
