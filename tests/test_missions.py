"""Mission files: the shipped missions parse and mean what they say; every bad file gives one clear line."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from swarm_follow.missions import (
    MISSIONS_DIR,
    MissionError,
    MissionItem,
    PilotTrack,
    WaypointMission,
    find_mission,
    load_mission,
    shipped_missions,
    write_pilot_track,
    write_waypoints,
)

HEADER = "time_s,vel_n_m_s,vel_e_m_s,vel_d_m_s,yaw_deg"
EXPECTED_SHIPPED = {
    "upv_followme",
    "square",
    "figure_eight",
    "rotation",
    "aggressive",
    "zigzag",
    "upv_square",
}


def write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


# ------------------------------------------------------------------------------------------ shipped missions


def test_every_expected_mission_is_shipped() -> None:
    assert set(shipped_missions()) >= EXPECTED_SHIPPED


@pytest.mark.parametrize("name", sorted(EXPECTED_SHIPPED))
def test_shipped_mission_parses(name: str) -> None:
    m = load_mission(name)
    assert m.name == name
    assert m.path is not None and m.path.parent == MISSIONS_DIR
    if isinstance(m, PilotTrack):
        assert 24 <= len(m.time_s) <= 500
        assert m.time_s[0] == 0 and np.all(np.diff(m.time_s) > 0)
        # holds still for the first second or more, and ends at rest
        assert m.command_at(1.0)[:3] == (0.0, 0.0, 0.0)
        assert np.allclose(m.vel_ned_m_s[-1], 0.0)
        assert m.max_speed_m_s <= 13.0
    else:
        assert isinstance(m, WaypointMission)


def test_upv_followme_is_the_thesis_flight() -> None:
    m = load_mission("upv_followme")
    assert isinstance(m, PilotTrack)
    assert 95 <= m.duration_s <= 110
    t = np.arange(0.0, m.duration_s, 0.1)
    cmds = np.array([m.command_at(x) for x in t])
    speed = np.hypot(cmds[:, 0], cmds[:, 1])
    cruising = speed > 4.9
    # 5 m/s while cruising, for most of the flight (ramps and the two turn blends excluded)
    assert np.allclose(speed[cruising], 5.0, atol=0.01)
    assert cruising.mean() > 0.85
    # heading constant
    assert np.ptp(cmds[:, 3]) == 0.0
    # track changes: where the commanded course turns fastest
    track = np.unwrap(np.arctan2(cmds[:, 1], cmds[:, 0]))
    rate = np.abs(np.gradient(track, t))
    rate[~(speed > 1.0)] = 0.0
    first = t[np.argmax(np.where(t < 60, rate, 0))]
    second = t[np.argmax(np.where(t >= 60, rate, 0))]
    assert abs(first - 43.0) <= 1.5
    assert abs(second - 80.0) <= 1.5

    # and the course really changes (by more than 60° each time)
    def course(at_s: float) -> float:
        vn, ve, _, _ = m.command_at(at_s)
        return math.degrees(math.atan2(ve, vn)) % 360

    assert abs(((course(50) - course(30)) + 180) % 360 - 180) > 60
    assert abs(((course(90) - course(50)) + 180) % 360 - 180) > 60


def test_zigzag_is_the_context_reference_flight() -> None:
    m = load_mission("zigzag")
    assert isinstance(m, PilotTrack)
    t = np.arange(0.0, m.duration_s, 0.1)
    speed = np.array([math.hypot(*m.command_at(x)[:2]) for x in t])
    fast = t[speed > 5.9]
    assert 88 <= fast[-1] - fast[0] <= 92  # ~90 s at 6 m/s
    assert np.sum(speed > 5.9) * 0.1 > 80  # only the corner blends slower
    assert np.ptp(m.yaw_deg) == 0.0


def test_rotation_turns_the_heading_at_a_moderate_rate() -> None:
    m = load_mission("rotation")
    assert isinstance(m, PilotTrack)
    assert 10.0 <= m.max_yaw_rate_deg_s <= 20.0
    assert np.ptp(m.yaw_deg) >= 360.0
    # it moves while turning
    vn, _, _, y1 = m.command_at(40.0)
    _, _, _, y2 = m.command_at(41.0)
    assert vn > 3.0 and abs(((y2 - y1) + math.pi) % (2 * math.pi) - math.pi) > math.radians(5)


def test_aggressive_is_near_the_limits() -> None:
    m = load_mission("aggressive")
    assert isinstance(m, PilotTrack)
    assert m.max_horizontal_speed_m_s >= 10.0
    accel = np.linalg.norm(np.diff(m.vel_ned_m_s, axis=0), axis=1) / np.diff(m.time_s)
    assert accel.max() >= 20.0  # abrupt reversals (shaped by the copter's own limits)


def test_figure_eight_closes_on_itself() -> None:
    m = load_mission("figure_eight")
    assert isinstance(m, PilotTrack)
    tr = m.predicted_track(0.1)
    assert np.linalg.norm(tr.ned_m[-1]) < 1.0
    assert 70 < np.ptp(tr.ned_m[:, 0]) < 90 and 30 < np.ptp(tr.ned_m[:, 1]) < 50


def test_upv_square_waypoints() -> None:
    m = load_mission("upv_square")
    assert isinstance(m, WaypointMission)
    assert m.home.seq == 0 and abs(m.home.lat_deg - 39.4825) < 1e-6 and abs(m.home.lon_deg + 0.3465) < 1e-6
    names = [it.command_name for it in m.items]
    assert names[1] == "MAV_CMD_NAV_TAKEOFF"
    assert names[2:6] == ["MAV_CMD_NAV_WAYPOINT"] * 4
    assert names[-1] in ("MAV_CMD_NAV_RETURN_TO_LAUNCH", "MAV_CMD_NAV_LAND")
    assert all(it.frame == 3 for it in m.items[1:])
    ints = m.mission_items_int()
    assert [d["seq"] for d in ints] == list(range(len(m.items)))
    assert ints[2]["x"] == round(m.items[2].lat_deg * 1e7) and isinstance(ints[2]["x"], int)
    assert ints[2]["y"] == round(m.items[2].lon_deg * 1e7)
    no_home = m.mission_items_int(include_home=False)
    assert no_home[0]["command"] == 22 and no_home[0]["seq"] == 0


def test_generator_reproduces_the_shipped_files(tmp_path: Path) -> None:
    """make_missions.py writes next to itself: run a copy in a temp folder and compare byte for byte."""
    script = MISSIONS_DIR / "make_missions.py"
    copy = tmp_path / "make_missions.py"
    copy.write_text(script.read_text(encoding="utf-8"), encoding="utf-8")
    subprocess.run([sys.executable, str(copy)], check=True, capture_output=True, timeout=60)
    for name in EXPECTED_SHIPPED:
        shipped = find_mission(name)
        assert (tmp_path / shipped.name).read_bytes() == shipped.read_bytes(), name


# ------------------------------------------------------------------------------------------ semantics


def test_linear_interpolation_and_after_the_end(tmp_path: Path) -> None:
    p = write(tmp_path, "t.csv", f"# a comment\n{HEADER}\n0,0,0,0,350\n\n2,4,-2,1,370\n4,4,-2,1,370\n")
    m = load_mission(p)
    assert isinstance(m, PilotTrack)
    assert m.comments == ("a comment",)
    vn, ve, vd, yaw = m.command_at(1.0)
    assert (vn, ve, vd) == pytest.approx((2.0, -1.0, 0.5))
    assert math.degrees(yaw) == pytest.approx(0.0, abs=1e-9)  # 350 → 370 the short way, as written
    assert m.command_at(-1.0)[:3] == (0.0, 0.0, 0.0)
    after = m.command_at(10.0)
    assert after[:3] == (0.0, 0.0, 0.0) and math.degrees(after[3]) == pytest.approx(10.0)
    assert m.duration_s == 4.0
    assert m.max_speed_m_s == pytest.approx(math.sqrt(21))
    # integration: trapezoids over the ramp, then constant
    tr = m.predicted_track(0.3)
    assert tr.t_s[-1] == 4.0
    assert tr.ned_m[-1] == pytest.approx([4.0 + 8.0, -2.0 - 4.0, 1.0 + 2.0])
    with pytest.raises(ValueError):
        m.command_at(float("nan"))


def test_write_then_load_round_trip(tmp_path: Path) -> None:
    p = write_pilot_track(
        tmp_path / "rt.csv", [0, 1.5, 3], [(0, 0, 0), (1.25, 2, -0.5), (0, 0, 0)], [0, 45, 90]
    )
    m = load_mission(p)
    assert isinstance(m, PilotTrack)
    assert m.vel_ned_m_s[1].tolist() == [1.25, 2.0, -0.5] and m.yaw_deg.tolist() == [0, 45, 90]
    items = [
        MissionItem(0, 0, 16, 0, 0, 0, 0, 39.5, -0.3, 10.0, 1, 1),
        MissionItem(1, 3, 21, 0, 0, 0, 0, 0, 0, 0),
    ]
    w = load_mission(write_waypoints(tmp_path / "rt.waypoints", items))
    assert isinstance(w, WaypointMission) and w.items == tuple(items)


def test_txt_waypoints_and_lookup(tmp_path: Path) -> None:
    src = find_mission("upv_square")
    p = write(tmp_path, "m.txt", src.read_text())
    assert isinstance(load_mission(p), WaypointMission)
    assert find_mission("upv_followme.csv") == MISSIONS_DIR / "upv_followme.csv"
    with pytest.raises(MissionError, match=r"shipped: .*upv_followme"):
        find_mission("no_such_mission")


# ------------------------------------------------------------------------------------------ bad files

BAD_CSV = [
    ("", None, "file is empty"),
    ("# only a comment\n", None, "no header line"),
    ("time,vn,ve,vd,yaw\n0,0,0,0,0\n", 1, "bad header"),
    (f"{HEADER}\n0,0,0,0,0\n", None, "at least 2 data rows"),
    (f"{HEADER}\n0,0,0,0,0\n1,0,0,0\n", 3, "expected 5 columns, got 4"),
    (f"{HEADER}\n0,0,0,0,0\n1,0,0,0,0,0\n", 3, "expected 5 columns, got 6"),
    (f"#c\n{HEADER}\n0,0,0,0,0\n\n1,abc,0,0,0\n", 5, "vel_n_m_s is not a number: 'abc'"),
    (f"{HEADER}\n0,0,0,0,0\n1,0,nan,0,0\n", 3, "vel_e_m_s is not finite: 'nan'"),
    (f"{HEADER}\n0,0,0,0,0\n1,0,0,0,inf\n", 3, "yaw_deg is not finite"),
    (f"{HEADER}\n0,0,0,0,0\n1,0,0,0,0\n1,0,0,0,0\n", 4, "time_s 1 is not after the previous row's 1"),
    (f"{HEADER}\n0,0,0,0,0\n2,0,0,0,0\n1,0,0,0,0\n", 4, "is not after"),
    (f"{HEADER}\n0.5,0,0,0,0\n1,0,0,0,0\n", 2, "first row's time_s must be 0"),
    (f"{HEADER}\n0,0,0,0,0\n1,25,25,0,0\n", 3, "speed 35.4 m/s is above the sanity bound"),
    (f"{HEADER}\n0,0,0,0,0\n1,0,0,0,720\n", 3, "yaw changes at 720 deg/s"),
]


@pytest.mark.parametrize(("text", "line", "problem"), BAD_CSV)
def test_bad_csv_gives_one_clear_line(tmp_path: Path, text: str, line: int | None, problem: str) -> None:
    _assert_one_clear_line(write(tmp_path, "bad.csv", text), line, problem)


def _assert_one_clear_line(p: Path, line: int | None, problem: str) -> None:
    """Loading ``p`` fails with one line: ``path:line: problem`` (``path: problem`` without a line)."""
    with pytest.raises(MissionError) as info:
        load_mission(p)
    msg = str(info.value)
    assert "\n" not in msg
    where = f"{p}:{line}: " if line is not None else f"{p}: "
    assert msg.startswith(where), msg
    assert problem in msg
    assert info.value.line == line


GOOD_WPL_LINE = "1\t0\t3\t16\t0\t0\t0\t0\t39.48\t-0.34\t20\t1"
HOME = "0\t1\t0\t16\t0\t0\t0\t0\t39.48\t-0.34\t0\t1"
BAD_WPL = [
    ("QGC WPL 100\n" + HOME + "\n", 1, "bad header 'QGC WPL 100'"),
    ("QGC WPL 110\n", None, "no mission items"),
    (
        "QGC WPL 110\n" + HOME + "\n1\t0\t3\t16\t0\t0\t0\t39.48\t-0.34\t20\t1\n",
        3,
        "expected 12 tab-separated fields",
    ),
    ("QGC WPL 110\n" + HOME + "\n" + GOOD_WPL_LINE.replace("\t3\t", "\t7\t", 1) + "\n", 3, "unknown frame 7"),
    (
        "QGC WPL 110\n" + HOME + "\n" + GOOD_WPL_LINE.replace("\t16\t", "\t9999\t", 1) + "\n",
        3,
        "unknown command 9999",
    ),
    (
        "QGC WPL 110\n" + HOME + "\n" + GOOD_WPL_LINE.replace("39.48", "x", 1) + "\n",
        3,
        "lat is not a number: 'x'",
    ),
    (
        "QGC WPL 110\n" + HOME + "\n" + GOOD_WPL_LINE.replace("39.48", "139.48", 1) + "\n",
        3,
        "latitude 139.48",
    ),
    ("QGC WPL 110\n" + HOME + "\n" + GOOD_WPL_LINE.replace("1", "2", 1) + "\n", 3, "seq 2 out of order"),
    (
        "QGC WPL 110\n" + HOME + "\n" + GOOD_WPL_LINE.replace("\t0\t", "\t1.5\t", 1) + "\n",
        3,
        "current is not an integer",
    ),
    ("QGC WPL 110\n" + HOME + "\n" + GOOD_WPL_LINE[:-1] + "3\n", 3, "autocontinue must be 0 or 1"),
]


@pytest.mark.parametrize(("text", "line", "problem"), BAD_WPL)
def test_bad_waypoints_give_one_clear_line(tmp_path: Path, text: str, line: int | None, problem: str) -> None:
    _assert_one_clear_line(write(tmp_path, "bad.waypoints", text), line, problem)


def test_missing_unknown_and_unreadable_files(tmp_path: Path) -> None:
    with pytest.raises(MissionError, match=r"nowhere/foo\.csv: no such mission file$"):
        load_mission(tmp_path / "nowhere" / "foo.csv")
    with pytest.raises(MissionError, match=r"unknown mission format '\.json'"):
        load_mission(write(tmp_path, "m.json", "{}"))
    with pytest.raises(MissionError, match=r"m2\.txt:1: a \.txt mission must be a waypoint file"):
        load_mission(write(tmp_path, "m2.txt", HEADER + "\n0,0,0,0,0\n"))
    binary = tmp_path / "b.csv"
    binary.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(MissionError, match="not a UTF-8 text file"):
        load_mission(binary)
    assert issubclass(MissionError, ValueError)
