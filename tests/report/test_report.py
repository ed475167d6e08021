"""`swarm-follow report` on a real short virtual-time run: every file, and the figures' content."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from matplotlib.figure import Figure

from swarm_follow import report, runlog
from tests.report.report_run import FOLLOWERS, SPACING_M, TAKEOFF_ALT_M, short_run_dir


@pytest.fixture(scope="module")
def run_dir() -> Path:
    return short_run_dir()


@pytest.fixture(scope="module")
def files(run_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> report.ReportFiles:
    return report.make_report(run_dir, tmp_path_factory.mktemp("report"))


def _lines(fig: Figure, ax_index: int = 0) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    ax = fig.axes[ax_index]
    return {
        str(line.get_label()): (np.asarray(line.get_xdata(), float), np.asarray(line.get_ydata(), float))
        for line in ax.get_lines()
    }


def test_every_file_is_written(files: report.ReportFiles) -> None:
    assert set(files.plots) == set(report.PLOT_NAMES)
    for path in files.plots.values():
        data = path.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000, path
    html = files.html.read_text(encoding="utf-8")
    assert html.count("data:image/png;base64,") == len(report.PLOT_NAMES)  # self-contained page
    assert "<table>" in html and "RMS error m" in html and "tracks.kml" in html
    md = files.markdown.read_text(encoding="utf-8")
    for name in report.PLOT_NAMES:
        assert f"({name}.png)" in md
    assert files.kml is not None and files.kml.stat().st_size > 1000


def test_summary_table_matches_summary_json(files: report.ReportFiles, run_dir: Path) -> None:
    summary = json.loads((run_dir / runlog.SUMMARY_JSON).read_text())["followers"]
    header, rows = report.summary_rows(files.data.summary)
    assert len(rows) == FOLLOWERS
    name = rows[0][0]
    rms_col = header.index("RMS error m")
    assert rows[0][rms_col] == f"{summary[name]['rms_error_m']:.2f}"
    assert f"<td>{rows[0][rms_col]}</td>" in files.html.read_text(encoding="utf-8")
    assert "| controller | ffpid |" in files.markdown.read_text(encoding="utf-8")


def test_slot_error_figure(files: report.ReportFiles, run_dir: Path) -> None:
    fig = files.figures["slot_error"]
    ax = fig.axes[0]
    assert ax.get_xlabel() == "time (s)" and ax.get_ylabel() == "slot error (m)"
    lines = _lines(fig)
    assert len(lines) == FOLLOWERS
    (label, (t, err)), = lines.items()  # fmt: skip
    name = label.split()[1]
    summary = json.loads((run_dir / runlog.SUMMARY_JSON).read_text())["followers"][name]
    assert f"RMS {summary['rms_error_m']:.2f} m" in label
    mission = files.data.mission_s
    assert mission is not None
    inside = (t >= mission[0]) & (t <= mission[1])
    # the plotted error over the mission phase is the summary's error, sample for sample
    rms = math.sqrt(np.nanmean(err[inside] ** 2))
    assert rms == pytest.approx(summary["rms_error_m"], rel=1e-6)
    assert np.nanmax(err[inside]) == pytest.approx(summary["max_error_m"], rel=1e-6)
    # the follower starts on the ground far from its slot (5 m right of home, slot 15 m left, 12 m up)
    assert err[0] > 10.0
    assert np.nanmin(err) >= 0.0 and np.nanmax(err[inside]) < 5.0
    assert t[0] >= 0.0
    # Followers land after the master (at their landing slots): no error once the master's truth ends.
    assert not np.isfinite(err[t > files.data.master_t_s[-1] + 1.0]).any()


def test_plan_view_figure(files: report.ReportFiles) -> None:
    fig = files.figures["plan_view"]
    ax = fig.axes[0]
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("east (m)", "north (m)")
    assert ax.get_aspect() == 1.0
    lines = _lines(fig)
    assert len(lines) == 1 + 2 * FOLLOWERS
    east, north = lines["master"]
    mission = files.data.mission_s
    assert mission is not None
    # the mission: ~40 m north then ~22 m east (trapezoid speed profile), starting at home
    assert abs(east[0]) < 1.0 and abs(north[0]) < 1.0
    assert np.nanmax(north) == pytest.approx(40.0, abs=5.0)
    assert np.nanmax(east) == pytest.approx(22.0, abs=5.0)
    slot_label = next(k for k in lines if k.startswith("slot"))
    follower_label = next(k for k in lines if k.startswith("follower"))
    se, sn = lines[slot_label]
    fe, fn = lines[follower_label]
    # heading north all flight, linear formation: the ideal slot is SPACING_M to the master's left (west)
    f = files.data.followers[follower_label.split()[1]]
    mt = files.data.master_t_s
    me_at = np.interp(f.t_s, mt, files.data.master_ned_m[:, 1])
    mn_at = np.interp(f.t_s, mt, files.data.master_ned_m[:, 0])
    ok = np.isfinite(se)
    assert np.allclose(me_at[ok] - se[ok], SPACING_M, atol=0.5)
    assert np.allclose(mn_at[ok] - sn[ok], 0.0, atol=0.5)
    # and the follower is near it at the end of the mission (then it flies to its landing slot)
    last = np.flatnonzero(ok & (f.t_s <= mission[1]))[-1]
    assert math.hypot(fe[last] - se[last], fn[last] - sn[last]) < 2.0


def test_altitude_velocity_and_packet_figures(files: report.ReportFiles) -> None:
    alt = files.figures["altitude"]
    assert alt.axes[0].get_ylabel() == "altitude above home (m)"
    lines = _lines(alt)
    assert len(lines) == 1 + FOLLOWERS
    for _, (_, a) in lines.items():
        assert np.nanmax(a) == pytest.approx(TAKEOFF_ALT_M, abs=1.0)
    assert np.nanmin(lines["master"][1]) < 0.5  # from the ground

    vel = files.figures["velocity"]
    assert [ax.get_ylabel() for ax in vel.axes] == [
        "velocity north (m/s)",
        "velocity east (m/s)",
        "velocity down (m/s)",
    ]
    north = _lines(vel, 0)
    assert len(north) == 2 * FOLLOWERS  # actual + commanded per follower
    actual = next(v for k, v in north.items() if k.endswith("actual"))[1]
    commanded = next(v for k, v in north.items() if k.endswith("commanded"))[1]
    # The master's 4 m/s leg; the follower briefly flies faster to close the gap after the master accelerates.
    assert 3.0 <= np.nanmax(actual) <= 6.5
    assert np.nanmax(np.abs(commanded)) <= 12.0 + 1e-6  # the controller's speed limit
    assert np.nanmax(commanded) > 3.0

    packets = files.figures["packets"]
    top = _lines(packets, 0)
    ages = [v[1] for k, v in top.items() if k.startswith("follower")]
    assert len(ages) == FOLLOWERS
    assert np.nanmin(ages[0]) >= 0.0 and np.nanmax(ages[0]) < 1.0
    assert packets.axes[1].get_ylabel().startswith("packets lost")
    assert len(packets.axes[1].get_lines()) == FOLLOWERS


def test_kml_of_the_report_is_parseable(files: report.ReportFiles) -> None:
    import xml.etree.ElementTree as ET

    root = ET.parse(files.kml).getroot()  # type: ignore[arg-type]
    names = [el.text for el in root.iter("{http://www.opengis.net/kml/2.2}name")]
    assert "master" in names


def test_compare_runs_overlays_every_run(run_dir: Path, tmp_path: Path) -> None:
    twin = tmp_path / "twin_run"
    shutil.copytree(run_dir, twin)
    out = report.compare_runs([run_dir, twin], tmp_path / "cmp")
    assert out.plot.read_bytes()[:4] == b"\x89PNG"
    ax = out.figure.axes[0]
    assert ax.get_xlabel() == "time since mission start (s)" and ax.get_ylabel() == "slot error (m)"
    lines = ax.get_lines()
    assert len(lines) == 2 * FOLLOWERS
    labels = [str(line.get_label()) for line in lines]
    assert len(set(labels)) == len(labels) and any("twin_run" in lab for lab in labels)
    mission = out.runs[0].mission_s
    assert mission is not None
    for line in lines:
        t = np.asarray(line.get_xdata(), float)
        assert t[0] == pytest.approx(0.0, abs=0.2)
        assert t[-1] == pytest.approx(mission[1] - mission[0], abs=0.2)
    # the same run twice: identical curves
    assert np.array_equal(np.asarray(lines[0].get_ydata()), np.asarray(lines[1].get_ydata()))
    table = out.markdown.read_text()
    assert table.count("twin_run") == FOLLOWERS


def test_report_command(run_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    twin = tmp_path / "other"
    shutil.copytree(run_dir, twin)
    assert report.report_command(run_dir, [twin], tmp_path / "out") == 0
    printed = capsys.readouterr().out.split()
    assert str(tmp_path / "out" / "report.html") in printed
    assert str(tmp_path / "out" / "compare" / "compare_error.png") in printed
    assert all(Path(p).is_file() for p in printed)


def test_bad_run_folders_raise_one_clear_line(run_dir: Path, tmp_path: Path) -> None:
    cases: list[tuple[Path, str]] = []
    cases.append((tmp_path / "missing", "no such directory"))
    empty = tmp_path / "empty"
    empty.mkdir()
    cases.append((empty, "no master.csv"))
    broken = tmp_path / "broken"
    shutil.copytree(run_dir, broken)
    m = pd.read_csv(broken / runlog.MASTER_LOG).drop(columns=["heading_rad"])
    m.to_csv(broken / runlog.MASTER_LOG, index=False)
    cases.append((broken, "missing column(s) heading_rad"))
    garbage = tmp_path / "garbage"
    garbage.mkdir()
    (garbage / runlog.MASTER_LOG).write_text("")
    cases.append((garbage, "empty log"))
    for folder, message in cases:
        with pytest.raises(ValueError) as info:
            report.report_command(folder, [], None)
        text = str(info.value)
        assert message in text and "\n" not in text and str(folder.name) in text
    with pytest.raises(ValueError, match="no run folders"):
        report.compare_runs([], tmp_path / "x")


def test_run_without_summary_json_is_summarized(run_dir: Path, tmp_path: Path) -> None:
    bare = tmp_path / "bare"
    shutil.copytree(run_dir, bare)
    (bare / runlog.SUMMARY_JSON).unlink()
    data = report.prepare_run(bare)
    original = report.prepare_run(run_dir)
    assert data.settings == {} and data.home_alt_m is None
    for name, s in original.summary.items():
        assert data.summary[name]["rms_error_m"] == pytest.approx(s["rms_error_m"], rel=1e-9)


def test_run_without_mission_phase_and_with_an_empty_follower_log(run_dir: Path, tmp_path: Path) -> None:
    odd = tmp_path / "odd"
    shutil.copytree(run_dir, odd)
    (odd / runlog.SUMMARY_JSON).unlink()
    m = pd.read_csv(odd / runlog.MASTER_LOG)
    m["phase"] = "hover"  # the master never flew its mission (e.g. stopped early)
    m.to_csv(odd / runlog.MASTER_LOG, index=False)
    name = next(p for p in odd.glob("follower_*.csv"))
    pd.read_csv(name).iloc[:0].to_csv(odd / "follower_99.csv", index=False)  # a follower that logged nothing
    files = report.make_report(odd)
    assert files.data.mission_s is None and files.data.summary == {}
    assert all(p.is_file() for p in files.all_files())
    assert len(files.figures["slot_error"].axes[0].get_lines()) == FOLLOWERS + 1
    assert (
        "no mission phase logged" in files.markdown.read_text() and "(no metrics)" in files.html.read_text()
    )


def test_turn_table_lists_the_formation_turns_of_summary_json() -> None:
    from swarm_follow.report import turn_table

    summary = {
        "turns": [
            {"start_s": 12.04, "end_s": 30.0, "turn_s": 17.96, "reform_s": 21.5, "min_separation_m": 49.9}
        ]
    }
    header, rows = turn_table(summary)
    assert rows == [["12.0", "18.0", "21.5", "49.9"]] and len(header) == 4
    assert turn_table({"followers": {}})[1] == [] and turn_table(None)[1] == []


def test_a_follower_whose_node_died_is_marked_in_the_table() -> None:
    """Issue 16 row 10: the report listed a dead follower with ordinary-looking metrics."""
    summary = {
        "2": {"rms_error_m": 0.5},
        "3": {"rms_error_m": 0.4, "node_died": {"exit_code": -9, "after_s": 37.2}},
    }
    _, rows = report.summary_rows(summary)
    assert rows[0][0] == "2"
    assert rows[1][0] == "3 (NODE DIED: exit -9, 37 s in)"


def test_a_dead_follower_covered_by_the_truth_record_says_so() -> None:
    """Issue 16 item 6: its separation goes on from the simulator's truth to the end of the run."""
    summary = {"3": {"node_died": {"exit_code": -9, "after_s": 37.2}, "separation_truth_from_t_s": 512.3}}
    _, rows = report.summary_rows(summary)
    assert rows[0][0] == "3 (NODE DIED: exit -9, 37 s in; min sep from simulator truth to the end)"
