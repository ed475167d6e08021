"""Run folders: writing logs, reading them back, summarising a run, the thesis export."""

from __future__ import annotations

import csv
import json
import math
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from swarm_follow import runlog
from swarm_follow.core import metrics
from swarm_follow.runlog import (
    FOLLOWER_COLUMNS,
    MASTER_COLUMNS,
    THESIS_COLUMNS,
    CsvLog,
    RunFolder,
    RunLogError,
    column_names,
    columns_markdown,
    format_value,
    load_run,
    summarize_run,
    write_run_outputs,
    write_thesis_csv,
)

LAT0, LON0 = 39.4825, -0.3465
M_PER_DEG_LAT = 111_320.0


def lat_lon(north_m: float, east_m: float) -> tuple[float, float]:
    return LAT0 + north_m / M_PER_DEG_LAT, LON0 + east_m / (M_PER_DEG_LAT * math.cos(math.radians(LAT0)))


def master_state(t_s: float) -> tuple[str, np.ndarray, np.ndarray, float]:
    """Phase, NED, velocity, heading of a synthetic master: hover until 10 s, fly north at 5 m/s with heading
    north until 30 s (the mission), hover, land at 40 s."""
    if t_s < 10.0:
        return "formation", np.array([0.0, 0.0, -20.0]), np.zeros(3), 0.0
    if t_s <= 30.0:
        return "mission", np.array([5.0 * (t_s - 10.0), 0.0, -20.0]), np.array([5.0, 0.0, 0.0]), 0.0
    return ("hover" if t_s < 40 else "landing"), np.array([100.0, 0.0, -20.0]), np.zeros(3), 0.0


def write_synthetic_run(folder: RunFolder) -> None:
    """Master truth at 10 Hz; follower 2 exactly in its slot 50 m to the right; follower 3 in its slot 50 m to
    the left but 3 m too high; both logged at 10 Hz on times offset from the master's."""
    with folder.csv(runlog.MASTER_LOG, MASTER_COLUMNS) as mlog:
        for t in np.arange(0.0, 45.0, 0.1):
            phase, p, v, h = master_state(float(t))
            lat, lon = lat_lon(p[0], p[1])
            mlog.row(t_s=t, time_boot_ms=int(t * 1000) + 5000, phase=phase, lat_deg=lat, lon_deg=lon,
                     alt_rel_m=-p[2], north_m=p[0], east_m=p[1], down_m=p[2], vel_n_m_s=v[0], vel_e_m_s=v[1],
                     vel_d_m_s=v[2], heading_rad=h, heading_rate_rad_s=0.0, packets_sent=int(t * 10))  # fmt: skip
    for sysid, right_m, dz_m in ((2, 50.0, 0.0), (3, -50.0, -3.0)):
        with folder.csv(runlog.follower_log_name(sysid), FOLLOWER_COLUMNS) as flog:
            for k, t in enumerate(np.arange(0.03, 45.0, 0.1)):
                _, p, v, h = master_state(float(t))
                pos = p + np.array([0.0, right_m, dz_m])
                slot = p + np.array([0.0, right_m, 0.0])
                lat, lon = lat_lon(pos[0], pos[1])
                flog.row(t_s=t, time_boot_ms=int(t * 1000), phase="following", lat_deg=lat, lon_deg=lon,
                         alt_rel_m=-pos[2], north_m=pos[0], east_m=pos[1], down_m=pos[2], vel_n_m_s=v[0],
                         vel_e_m_s=v[1], vel_d_m_s=v[2], yaw_rad=h, slot_index=sysid - 1, offset_right_m=right_m,
                         offset_forward_m=0.0, offset_down_m=0.0, slot_north_m=slot[0], slot_east_m=slot[1],
                         slot_down_m=slot[2], belief_error_m=abs(dz_m), master_age_s=0.05,
                         packets_received=k, packets_rejected=0)  # fmt: skip


def test_run_folder_round_trip_and_summary(tmp_path: Path) -> None:
    folder = RunFolder(tmp_path / "runs", "linear 2 followers")
    assert folder.directory.parent == tmp_path / "runs"
    assert re.fullmatch(r"\d{8}T\d{6}Z_linear-2-followers", folder.directory.name)
    write_synthetic_run(folder)
    run = load_run(folder.directory)
    assert run.master is not None and len(run.master) == 450
    assert list(run.followers) == ["2", "3"]
    assert run.summary is None
    assert run.mission_interval_s() == pytest.approx((10.0, 30.0), abs=1e-9)
    assert run.master["phase"].iloc[0] == "formation"
    assert run.followers["2"]["time_boot_ms"].dtype.kind == "i"

    s = summarize_run(run)
    f2, f3 = s["2"], s["3"]
    assert f2["rms_error_m"] == pytest.approx(0.0, abs=1e-6)
    assert f2["max_error_m"] == pytest.approx(0.0, abs=1e-6)
    assert f3["rms_error_m"] == pytest.approx(3.0, abs=1e-6)
    assert f3["p95_error_m"] == pytest.approx(3.0, abs=1e-6)
    assert f3["rms_error_h_m"] == pytest.approx(0.0, abs=1e-6)
    assert f3["belief_rms_error_m"] == pytest.approx(3.0)
    assert f2["n_samples"] == 200  # 10.03 .. 29.93 s
    assert f2["time_to_settle_s"] == 0.0 and math.isnan(f3["time_to_settle_s"])
    assert f2["min_separation_m"] == pytest.approx(50.0) and f2["min_separation_with"] == "master"
    assert f3["min_separation_m"] == pytest.approx(math.hypot(50.0, 3.0))
    assert f2["packets_received"] == 299 and f2["packets_rejected"] == 0
    assert f2["p99_master_age_s"] == pytest.approx(0.05)
    # an explicit offset overrides the logged one: follower 2 measured against a slot 50 m to the left
    assert summarize_run(run, {"2": (-50.0, 0.0)})["2"]["rms_error_m"] == pytest.approx(100.0)

    summary = write_run_outputs(folder.directory, settings={"formation": "linear", "spacing_m": 50.0})
    back = load_run(folder.directory).summary
    assert back is not None
    assert back["settings"] == {"formation": "linear", "spacing_m": 50.0}
    assert back["followers"]["3"]["rms_error_m"] == pytest.approx(summary["followers"]["3"]["rms_error_m"])
    assert back["followers"]["2"]["time_to_settle_s"] == 0.0
    assert back["followers"]["3"]["time_to_settle_s"] is None  # NaN → null
    assert (folder.directory / "thesis_2.csv").is_file() and (folder.directory / "thesis_3.csv").is_file()
    parquet = sorted(p.name for p in folder.directory.glob("*.parquet"))
    if runlog.parquet_available():
        assert parquet == ["follower_2.parquet", "follower_3.parquet", "master.parquet"]
        assert pd.read_parquet(folder.directory / "master.parquet").shape == run.master.shape
    else:
        assert parquet == []


def test_thesis_csv(tmp_path: Path) -> None:
    folder = RunFolder(tmp_path)
    write_synthetic_run(folder)
    run = load_run(tmp_path)
    assert run.master is not None
    out = write_thesis_csv(tmp_path / "thesis_3.csv", run.master, run.followers["3"])
    lines = out.read_text().splitlines()
    assert lines[0] == "Tiempo;Distancia;Error;Master_track;Master_heading;Esclavo_track;Esclavo_heading;" + (
        "Master_lat;Master_lon;Esclavo_lat;Esclavo_lon"
    )
    rows = list(csv.reader(lines[1:], delimiter=";"))
    assert len(rows) == 200 and all(len(r) == len(THESIS_COLUMNS) for r in rows)
    first = rows[0]
    assert first[0] == "30"  # ms since the master's mission start (10.0 s): follower row at 10.03 s
    assert float(first[1]) == pytest.approx(math.hypot(50.0, 3.0))
    assert float(first[2]) == pytest.approx(3.0)
    assert float(first[3]) == pytest.approx(0.0) and float(first[5]) == pytest.approx(0.0)  # flying north
    assert float(first[7]) == pytest.approx(LAT0 + 0.15 / M_PER_DEG_LAT, abs=1e-8)
    assert float(first[10]) < LON0  # 50 m to the left = west
    df = pd.read_csv(out, sep=";")
    assert list(df.columns) == list(THESIS_COLUMNS)
    assert df["Tiempo"].is_monotonic_increasing and df["Tiempo"].iloc[-1] == 19930


def test_csv_log_formats_compactly_and_never_raises(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    log = CsvLog(tmp_path / "x.csv", ["a", "b", "c", "d", "e"])
    log.row(a=1, b=0.1 + 0.2, c=float("nan"), d=None, e="mission")
    log.row(a=np.int64(7), b=np.float32(1.5), c=float("inf"), d=True, e=object())
    log.row(a=39.48251234567, b=-0.0, nope=3, also_nope=4)
    log.row(nope=5)
    assert log.unknown_columns == {"nope", "also_nope"}
    assert sum("unknown column 'nope'" in r.message for r in caplog.records) == 1
    log.close()
    log.close()  # idempotent
    log.row(a=1)  # after close: ignored, no exception
    lines = (tmp_path / "x.csv").read_text().splitlines()
    assert lines[0] == "a,b,c,d,e"
    assert lines[1] == "1,0.3,,,mission"
    assert lines[2].startswith("7,1.5,inf,1,")
    assert lines[3] == "39.48251235,0,,,"
    assert lines[4] == ",,,,"
    df = pd.read_csv(tmp_path / "x.csv")
    assert math.isnan(df["c"].iloc[0]) and df["c"].iloc[1] == math.inf
    assert log.rows_written == 4


def test_format_value() -> None:
    assert format_value(12345.678901234) == "12345.6789"
    assert format_value(1e-12) == "1e-12"
    assert format_value(np.nan) == ""
    assert format_value(False) == "0"
    assert format_value(np.bool_(True)) == "1"
    assert format_value(-np.inf) == "-inf"


@pytest.mark.parametrize(
    "value",
    [0.0, -0.0, 1.5, -2.25e-300, 1e300, 39.48251235, math.nan, math.inf, -math.inf, np.float64(-0.0),
     np.float64(12345.678901234), np.float64(np.nan), np.float64(-np.inf), 0, -7, 2**70, "holding", ""],
)  # fmt: skip
def test_format_value_fast_path_writes_what_the_general_path_writes(value: object) -> None:
    from swarm_follow.runlog.writing import _format_general

    assert format_value(value) == _format_general(value)


@pytest.mark.parametrize(
    "values",
    [
        {"a": 1.5, "b": -0.0, "c": 2**70, "d": "following", "e": math.nan},
        {"a": "speed_cap+separation", "b": 'say "hi"', "c": "a,b", "d": "two\nlines", "e": "cr\r"},
        {"a": np.float64(-0.0), "b": np.float32(0.1), "c": True, "d": None, "e": math.inf},
        {"a": -math.inf, "b": 1e-300, "c": 0, "d": "", "e": np.int64(-3)},
    ],
)
def test_csv_log_writes_what_csv_writer_writes(tmp_path: Path, values: dict[str, object]) -> None:
    """The row path that skips :mod:`csv` for cells needing no quotes writes the same text as
    ``csv.writer`` on :func:`format_value`'s cells."""
    import csv
    import io

    log = CsvLog(tmp_path / "x.csv", list(values), flush_interval_s=0.0)
    log.row(**values)
    log.close()
    expected = io.StringIO()
    writer = csv.writer(expected, lineterminator="\n")
    writer.writerow(list(values))
    writer.writerow([format_value(v) for v in values.values()])
    assert (tmp_path / "x.csv").read_bytes().decode() == expected.getvalue()


def test_csv_log_quotes_a_lone_empty_cell(tmp_path: Path) -> None:
    log = CsvLog(tmp_path / "x.csv", ["a"], flush_interval_s=0.0)
    log.row(a=math.nan)
    log.row(a="")
    log.close()
    assert (tmp_path / "x.csv").read_text() == 'a\n""\n""\n'


def test_csv_flushes_periodically(tmp_path: Path) -> None:
    log = CsvLog(tmp_path / "f.csv", ["a"], flush_interval_s=0.0)
    log.row(a=1)
    assert (tmp_path / "f.csv").read_text() == "a\n1\n"  # visible before close
    log.close()


def test_run_folder_paths_json_and_collisions(tmp_path: Path) -> None:
    a = RunFolder(tmp_path, "same")
    b = RunFolder(tmp_path, "same")
    assert a.directory != b.directory and b.directory.is_dir()
    given = RunFolder(tmp_path / "mine" / "deep")
    assert given.directory == tmp_path / "mine" / "deep" and given.directory.is_dir()
    for bad in ("../x", "/etc/passwd", "a/b", ""):
        with pytest.raises(ValueError, match="plain name"):
            a.path(bad)
    p = a.write_json(
        "summary.json",
        {"x": np.float64(1.5), "n": np.int32(3), "bad": float("nan"), "arr": np.array([1.0, np.inf])},
    )
    assert json.loads(p.read_text()) == {"x": 1.5, "n": 3, "bad": None, "arr": [1.0, None]}
    assert not list(a.directory.glob(".*tmp*"))
    log = a.csv("l.csv", FOLLOWER_COLUMNS)
    a.close()
    assert log.closed
    with pytest.raises(ValueError, match="duplicate"):
        a.csv("d.csv", ["x", "x"])


def test_column_definitions() -> None:
    for cols in (FOLLOWER_COLUMNS, MASTER_COLUMNS):
        names = column_names(cols)
        assert len(names) == len(set(names))
        assert names[:2] in (["t_s", "time_boot_ms"], ["t_s", "tick_s"])
        for c in cols:
            assert c.description and str(c) == c.name
            # units in names: a column with a unit carries it as its suffix (or is an angle/position in deg)
            suffix = {
                "m": "_m",
                "m/s": "_m_s",
                "s": "_s",
                "ms": "_ms",
                "rad": "_rad",
                "deg": "_deg",
                "rad/s": "_rad_s",
            }
            if c.unit in suffix:
                assert c.name.endswith(suffix[c.unit]), c.name
    needed = {
        "t_s",
        "phase",
        "north_m",
        "east_m",
        "down_m",
        "offset_right_m",
        "offset_forward_m",
        "belief_error_m",
    }
    assert needed <= set(column_names(FOLLOWER_COLUMNS))
    assert {"t_s", "phase", "north_m", "east_m", "down_m", "heading_rad"} <= set(column_names(MASTER_COLUMNS))
    md = columns_markdown(MASTER_COLUMNS)
    assert md.startswith("| column | unit | meaning |\n|---|---|---|\n")
    assert "| `heading_rate_rad_s` | rad/s |" in md
    assert md.count("\n") == len(MASTER_COLUMNS) + 2


def test_load_and_summarize_errors(tmp_path: Path) -> None:
    with pytest.raises(RunLogError, match="no such run folder"):
        load_run(tmp_path / "nope")
    (tmp_path / runlog.MASTER_LOG).write_text("")
    with pytest.raises(RunLogError, match="empty log"):
        load_run(tmp_path)
    (tmp_path / runlog.MASTER_LOG).write_text(
        "t_s,phase,north_m,east_m,down_m,heading_rad\n0,takeoff,0,0,0,0\n"
    )
    run = load_run(tmp_path)
    with pytest.raises(RunLogError, match="no rows with phase == 'mission'"):
        summarize_run(run)
    (tmp_path / runlog.SUMMARY_JSON).write_text("{not json")
    with pytest.raises(RunLogError, match="not valid JSON"):
        load_run(tmp_path)


def _master_north_at_5_m_s(folder: RunFolder, t: np.ndarray) -> None:
    """master.csv: flying north at 5 m/s, 10 m up, heading north, its mission phase from 1 s."""
    with folder.csv("master.csv", MASTER_COLUMNS) as m:
        for x in t:
            m.row(
                t_s=x,
                phase="mission" if x >= 1.0 else None,
                north_m=5 * x,
                east_m=0,
                down_m=-10,
                heading_rad=0,
            )


def test_summary_uses_the_metrics_module(tmp_path: Path) -> None:
    """A follower lagging 10 m behind its slot: the summary equals the metrics module's slot error on the same data."""
    folder = RunFolder(tmp_path)
    t = np.arange(0.0, 20.0, 0.1)
    _master_north_at_5_m_s(folder, t)
    with folder.csv("follower_2.csv", FOLLOWER_COLUMNS) as f:
        for x in t:
            f.row(t_s=x, north_m=5 * x - 10, east_m=20, down_m=-10, offset_right_m=20, offset_forward_m=0)
    run = load_run(tmp_path)
    assert run.mission_interval_s() == pytest.approx((1.0, 19.9))  # empty phase cells are not "mission"
    s = summarize_run(run)["2"]
    err = metrics.error_norm_m(metrics.slot_error_ned_m(
        t, np.column_stack([5 * t, 0 * t, -10 + 0 * t]), 0 * t, t,
        np.column_stack([5 * t - 10, 20 + 0 * t, -10 + 0 * t]), (20.0, 0.0)))  # fmt: skip
    assert (
        s["rms_error_m"] == pytest.approx(metrics.summarize_errors(err)["rms_error_m"]) == pytest.approx(10.0)
    )
    assert math.isnan(s["belief_rms_error_m"])  # column present but empty
    assert s["min_separation_m"] == pytest.approx(math.hypot(10.0, 20.0))


def test_separation_continues_from_the_truth_where_a_follower_log_stops(tmp_path: Path) -> None:
    """Issue 16 item 6: follower 3's node dies at 5 s (its log stops) while its copter hovers at (60, 3) m; the
    master flies past it 3 m away at 12 s. The truth record carries its track on, so the summary sees that
    pass (for both), and says from when its track is the truth's; follower 2's own log covers the phase."""
    folder = RunFolder(tmp_path)
    t = np.arange(0.0, 20.0, 0.1)
    _master_north_at_5_m_s(folder, t)
    with folder.csv("follower_2.csv", FOLLOWER_COLUMNS) as f:
        for x in t:
            f.row(t_s=x, north_m=5 * x, east_m=20, down_m=-10, offset_right_m=20, offset_forward_m=0)
    with folder.csv("follower_3.csv", FOLLOWER_COLUMNS) as f:
        for x in t[t <= 5.0]:
            f.row(t_s=x, north_m=60, east_m=3, down_m=-10, offset_right_m=3, offset_forward_m=60)
    with folder.csv(runlog.TRUTH_LOG, runlog.TRUTH_COLUMNS) as truth:
        for x in t:
            for sysid, (n, e) in ((1, (5 * x, 0)), (2, (5 * x, 20)), (3, (60, 3))):
                truth.row(t_s=x + 0.01, sysid=sysid, north_m=n, east_m=e, down_m=-10, alt_rel_m=10)
    run = load_run(tmp_path)
    assert run.truth is not None and len(run.truth) == 3 * len(t)
    s = summarize_run(run)
    dead, alive = s["3"], s["2"]
    assert dead["min_separation_m"] == pytest.approx(3.0, abs=0.01)
    assert dead["min_separation_with"] == "master"
    assert dead["min_separation_t_s"] == pytest.approx(12.0, abs=0.05)
    assert dead["separation_truth_from_t_s"] == pytest.approx(5.01)
    assert dead["separation_end_t_s"] == pytest.approx(19.81)  # the last truth sample in the phase
    assert alive["min_separation_m"] == pytest.approx(17.0, abs=0.01)  # passing the dead one's copter
    assert alive["min_separation_with"] == "3"
    assert alive["separation_truth_from_t_s"] is None
    # Without the truth record the separation stops with the log: the pass is missed.
    run.truth = None
    blind = summarize_run(run)
    assert blind["3"]["min_separation_m"] > 30.0 and blind["3"]["separation_truth_from_t_s"] is None
    assert blind["3"]["separation_end_t_s"] == pytest.approx(5.0)
