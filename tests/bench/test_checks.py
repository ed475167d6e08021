"""The reproduction and target checks on synthetic rows, the mission table, the result files and figures."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from swarm_follow import bench

# ----------------------------------------------------------------------------------------------- synthetic rows


def _row(controller: str, rms: float, **kw: Any) -> dict[str, Any]:
    spec = bench.FlightSpec(
        controller=controller,
        estimator=kw.pop("estimator", "none" if controller in bench.THESIS_LAWS else "kalman"),
        mission=kw.pop("mission", "upv_followme"),
        period_s=kw.pop("period_s", 1.0),
        loss=kw.pop("loss", 0.0),
        latency_s=kw.pop("latency_s", 0.0),
        jitter_s=kw.pop("jitter_s", 0.0),
        followers=kw.pop("followers", 1),
        params=kw.pop("params", ()),
    )
    outcome = bench.empty_outcome(spec, "ok", "")
    row = outcome.row
    row.update(
        rms_error_m=rms,
        p95_error_m=rms * 1.5,
        max_error_m=kw.pop("max_error_m", rms * 2),
        overshoot_m=kw.pop("overshoot_m", 0.0),
        sim_time_s=300.0,
        wall_time_s=kw.pop("wall_time_s", 2.0),
    )
    row["speed_factor"] = row["sim_time_s"] / row["wall_time_s"]
    row.update(kw)
    return row


def _thesis_rows(**rms: float) -> list[dict[str, Any]]:
    over = {"followme": 0.0, "predict": 0.0, "velocity": 3.0, "pid": 0.2}
    return [_row(law, value, overshoot_m=over[law]) for law, value in rms.items()]


def test_reproduction_passes_on_the_thesis_ordering() -> None:
    rows = _thesis_rows(followme=100.0, predict=85.0, velocity=30.0, pid=10.0)
    rows += [
        _row("pid", 14.0, params=(("prediction_s", 0.5),)),
        _row("pid", 20.0, params=(("prediction_s", 1.0),)),
    ]
    rows += [_row("pid", 1.0, period_s=0.1)]  # another period: ignored
    checks = bench.evaluate_reproduction(pd.DataFrame(rows))
    assert [c.status for c in checks] == ["PASS"] * 6, bench.format_checks(checks)
    text = bench.format_checks(checks)
    assert "followme 100.00 m" in text and "T=0.5 s 14.00 m" in text


def test_reproduction_fails_each_broken_claim_with_numbers() -> None:
    # v3 worse than v0 (the lag v/kp), v1 much better than v0, v2 no better than v1, prediction helps v3
    rows = _thesis_rows(followme=17.0, predict=5.0, velocity=6.0, pid=32.0)
    rows += [_row("pid", 20.0, params=(("prediction_s", 1.0),))]
    rows[2]["overshoot_m"] = 0.1  # velocity overshoots less than pid's 0.2
    checks = {c.name: c for c in bench.evaluate_reproduction(pd.DataFrame(rows))}
    assert {n: c.status for n, c in checks.items()} == {
        "v0_worst": "FAIL",
        "v1_slightly_better": "FAIL",
        "v2_much_better": "FAIL",
        "v2_overshoot": "FAIL",
        "v3_best": "FAIL",
        "v3_prediction_worse": "FAIL",
    }
    assert "pid 32.00 m" in checks["v3_best"].detail
    assert math.isclose(checks["v1_slightly_better"].measured, 1 - 5.0 / 17.0)


def test_reproduction_without_flights_is_not_evaluated() -> None:
    rows = pd.DataFrame([_row("followme", 10.0), _row("pid", 5.0, status="failed")])
    checks = bench.evaluate_reproduction(rows)
    assert all(c.status == "NOT EVALUATED" for c in checks)


def test_targets_met_and_not_met() -> None:
    fast = {"wall_time_s": 1.0}  # 300 s simulated: 300× real time
    good = [
        _row("ffpid", 0.4, period_s=0.1, max_error_m=1.5, **fast),
        _row("pid", 23.0, period_s=0.1, **fast),
        _row("ffpid", 1.2, period_s=1.0, **fast),
        _row("ffpid", 0.5, period_s=0.1, loss=0.3, **fast),
        _row("ffpid", 1.0, period_s=0.1, latency_s=0.2, jitter_s=0.05, **fast),
        _row("ffpid", 0.8, period_s=0.1, followers=3, mission="zigzag", wall_time_s=1.0),
    ]
    checks = bench.evaluate_targets(pd.DataFrame(good))
    assert {c.name: c.status for c in checks} == dict.fromkeys(
        [
            "rms_0.1s",
            "max_0.1s",
            "vs_pid_10x",
            "rms_1.0s",
            "loss_30",
            "latency_200ms",
            "virtual_speed",
            "virtual_speed_1",
        ],
        "PASS",
    ), bench.format_checks(checks)
    by_name = {c.name: c for c in checks}
    assert math.isclose(by_name["vs_pid_10x"].measured, 23.0 / 0.4)
    assert math.isclose(by_name["virtual_speed"].measured, 300.0)
    assert math.isclose(by_name["virtual_speed_1"].measured, 300.0)
    bad = [
        _row("ffpid", 0.62, period_s=0.1, max_error_m=2.96),
        _row("pid", 3.0, period_s=0.1),
        _row("ffpid", 1.0, period_s=0.1, loss=0.3),
        _row("ffpid", 0.9, period_s=0.1, followers=3, wall_time_s=50.0),
    ]
    failed = {c.name: c for c in bench.evaluate_targets(pd.DataFrame(bad))}
    assert failed["rms_0.1s"].status == "FAIL" and "0.62" in failed["rms_0.1s"].detail
    assert failed["max_0.1s"].status == "FAIL"
    assert failed["vs_pid_10x"].status == "FAIL" and math.isclose(failed["vs_pid_10x"].measured, 3.0 / 0.62)
    assert failed["loss_30"].status == "FAIL"
    assert failed["virtual_speed"].status == "FAIL"
    assert failed["virtual_speed_1"].status == "FAIL" and "median 150×" in failed["virtual_speed_1"].detail
    assert "machine" not in failed["virtual_speed_1"].detail  # rows without the machine's timing
    timed = pd.DataFrame(bad).assign(reference_us=[30.0, 28.0, 35.0, 90.0, 31.0][: len(bad)])
    speeds = {c.name: c for c in bench.evaluate_targets(timed)}
    ones = timed[timed["followers"] == 1]["reference_us"].median()
    assert speeds["virtual_speed_1"].detail.endswith(f", machine: reference work {ones:.0f} µs")
    assert bench.speed_summary(timed).endswith(
        f", machine: reference work {timed['reference_us'].median():.0f} µs"
    )
    assert failed["rms_1.0s"].status == "NOT EVALUATED"
    assert failed["latency_200ms"].status == "NOT EVALUATED"


def test_mission_report_flags_physics_limited_missions() -> None:
    missions = [  # mission, RMS error m, slot speed max m/s, slot acceleration max m/s², time above 12 m/s
        ("zigzag", 0.8, 6.0, 2.0, 0.0),
        ("rotation", 9.0, 13.1, 3.4, 20.0),
    ]
    rows = pd.DataFrame(
        [
            _row(
                "ffpid",
                rms_m,
                period_s=0.1,
                followers=3,
                mission=mission,
                slot_speed_max_m_s=speed_m_s,
                slot_accel_max_m_s2=accel_m_s2,
                time_above_speed_limit_s=above_s,
            )
            for mission, rms_m, speed_m_s, accel_m_s2, above_s in missions
        ]
    )
    report = bench.mission_report(rows).set_index("mission")
    assert not report.loc["zigzag", "physics_limited"]
    assert report.loc["rotation", "physics_limited"]
    assert "13.1 m/s > 12 m/s for 20.0 s" in report.loc["rotation", "limit_reason"]


def test_results_tables_and_plots_from_synthetic_outcomes(tmp_path: Path) -> None:
    rows = _thesis_rows(followme=100.0, predict=85.0, velocity=30.0, pid=10.0)
    rows += [
        _row("pid", 14.0, params=(("prediction_s", 0.5),)),
        _row("pid", 20.0, params=(("prediction_s", 1.0),)),
    ]
    rows += [_row("ffpid", 0.5, period_s=p) for p in (0.1, 1.0)]
    outcomes = []
    t = np.linspace(0.0, 100.0, 201)
    for r in rows:
        series = {"2": (t, np.full(t.size, r["rms_error_m"]))}
        outcomes.append(
            bench.FlightOutcome(
                row=r, follower_rows=[{"flight_id": r["flight_id"], "follower": "2"}], series=series
            )
        )
    result = bench.finish_bench(outcomes, tmp_path, quiet=True)
    flights = pd.read_csv(tmp_path / bench.FLIGHTS_CSV)
    assert len(flights) == len(rows) and set(flights["rms_error_m"]) == {r["rms_error_m"] for r in rows}
    md = (tmp_path / bench.REPORT_MD).read_text()
    assert "| PASS | v3 pid is the best of the four |" in md and "100.00" in md
    pngs = {p.name for p in result["plots"]}
    assert {"error_vs_time_p1.png", "sweep_pid.png", "rms_vs_period.png"} <= pngs
    sweep = pd.read_csv(tmp_path / "sweep_pid.csv")
    assert list(sweep["prediction_s"]) == [0.0, 0.5, 1.0] and list(sweep["rms_error_m"]) == [10.0, 14.0, 20.0]
    ev = pd.read_csv(tmp_path / "error_vs_time_p1.csv")
    assert ev["flight_id"].nunique() == 5  # four thesis laws + ffpid at period 1.0
    for name in pngs:
        assert (tmp_path / name).stat().st_size > 1000
    reloaded = bench.load_rows(tmp_path)
    assert [c.status for c in bench.evaluate_reproduction(reloaded)] == ["PASS"] * 6
    (tmp_path / bench.REPORT_MD).unlink()
    again = bench.report(tmp_path, quiet=True)  # re-evaluate from the files alone
    assert {p.name for p in again["plots"]} == pngs and (tmp_path / bench.REPORT_MD).is_file()


def test_describe_exception_lists_task_group_leaves() -> None:
    group = ExceptionGroup(
        "unhandled errors in a TaskGroup", [TimeoutError("no heartbeat"), ValueError("bad")]
    )
    assert bench.describe_exception(group) == "ExceptionGroup: TimeoutError: no heartbeat; ValueError: bad"


def test_error_vs_time_figure_has_one_line_per_law() -> None:
    import matplotlib.pyplot as plt

    rows = pd.DataFrame(_thesis_rows(followme=100.0, predict=85.0, velocity=30.0, pid=10.0))
    errors = pd.concat(
        pd.DataFrame({"flight_id": fid, "follower": "2", "t_s": [0.0, 1.0, 2.0], "error_m": [1.0, 2.0, k]})
        for k, fid in enumerate(rows["flight_id"])
    )
    made = bench.figure_error_vs_time(rows, errors, 1.0)
    assert made is not None
    fig, data = made
    ax = fig.axes[0]
    assert len(ax.get_lines()) == 4
    assert ax.get_xlabel() == "time since mission start (s)" and ax.get_ylabel() == "slot error (m)"
    assert [t.get_text() for t in ax.get_legend().get_texts()] == [
        "followme (none)",
        "predict (none)",
        "velocity (none)",
        "pid (none)",
    ]
    assert [float(line.get_ydata()[-1]) for line in ax.get_lines()] == [0.0, 1.0, 2.0, 3.0]
    assert len(data) == 12
    plt.close(fig)
    assert bench.figure_error_vs_time(rows, errors, 0.1) is None  # no flight at that period
    sweep = bench.figure_sweep(rows, "pid")
    assert sweep is None  # a single value of T is no sweep
