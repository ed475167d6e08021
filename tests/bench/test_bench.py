"""Tests of the benchmark: matrix construction and pruning, result tables, the reproduction and target
evaluators on synthetic rows, the scale-run parsing on a synthetic run folder, and one real tiny flight
through run_bench."""

from __future__ import annotations

import asyncio
import math
import os
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from swarm_follow import bench, runlog
from tests.helpers import free_base_port

# ----------------------------------------------------------------------------------------------- matrix


def test_default_matrix_is_pruned_and_follows_the_documented_blocks() -> None:
    specs = bench.build_matrix()
    ids = [s.flight_id for s in specs]
    assert len(ids) == len(set(ids)), "duplicates are flown once"
    laws = {s.controller for s in specs}
    assert {"followme", "predict", "velocity", "pid", "ffpid"} <= laws
    # thesis laws only with none/cv, the default law with every estimator
    for s in specs:
        if s.controller in bench.THESIS_LAWS:
            assert s.estimator in ("none", "cv"), s.flight_id
    assert {s.estimator for s in specs if s.controller == "ffpid"} == {"none", "cv", "kalman"}
    # far smaller than the full cross product
    full = bench.build_matrix(full=True)
    assert len(specs) < len(full) / 5
    # block A: every law at every period, primary estimator, reference conditions
    for law, est in (("pid", "none"), ("ffpid", "kalman")):
        periods = {
            s.period_s
            for s in specs
            if s.controller == law
            and s.estimator == est
            and s.mission == "upv_followme"
            and s.loss == 0
            and s.latency_s == 0
            and not s.params
            and s.followers == 1
        }
        assert periods == set(bench.DEFAULT_PERIODS_S)
    # losses only at the fine period, latency 0.2 s with 50 ms jitter
    assert {s.period_s for s in specs if s.loss > 0} == {0.1}
    assert {(s.latency_s, s.jitter_s) for s in specs} == {(0.0, 0.0), (0.2, 0.05)}
    # block F: every shipped mission with 3 followers, the default law only
    three = [s for s in specs if s.followers == 3]
    from swarm_follow import missions

    assert {s.mission for s in three} == set(missions.shipped_missions())
    assert {s.controller for s in three} == {"ffpid"}
    # block G: each mission again ungoverned, with the frame on the course, and north-up
    frames = {(s.mission, s.formation_heading, s.formation_turn_rate_deg_s) for s in three}
    for mission in missions.shipped_missions():
        for frame in (("master", None), ("master", math.inf), ("track", None), ("fixed", None)):
            assert (mission, *frame) in frames
    assert len({s.flight_id for s in three}) == 4 * len(missions.shipped_missions())


def test_prediction_sweeps_use_the_thesis_conditions_and_drop_default_values() -> None:
    specs = bench.build_matrix(controllers=["pid", "predict"], estimators=["none"], missions=["upv_followme"])
    sweep = [s for s in specs if s.controller == "pid" and s.period_s == 1.0 and s.mission == "upv_followme"]
    assert sorted(s.prediction_s for s in sweep) == list(bench.PREDICTION_SWEEPS_S["pid"])
    plain = [s for s in sweep if not s.params]
    assert len(plain) == 1 and plain[0].prediction_s == 0.0  # T = 0 is pid's default: the plain flight
    predict_default = [s for s in specs if s.controller == "predict" and not s.params and s.period_s == 1.0]
    assert predict_default[0].prediction_s == 1.0
    assert all(s.estimator == "none" for s in sweep)


def test_selection_restricts_axes_and_bases_fall_back_to_selected_values() -> None:
    specs = bench.build_matrix(
        controllers=["ffpid"],
        estimators=["kalman"],
        missions=["square"],
        periods_s=[0.2, 0.5],
        losses=[0.1],
        latencies_s=[0.0],
    )
    assert {s.mission for s in specs} == {"square"}
    assert {s.period_s for s in specs} == {0.2, 0.5}
    assert {s.loss for s in specs} == {0.1}  # the only selected loss is the base
    assert {s.controller for s in specs} == {"ffpid"}
    mission_flights = [s for s in specs if s.followers == 3]  # blocks F and G
    assert {s.period_s for s in mission_flights} == {0.2}  # fine period falls back to the first selected


def test_thesis_law_without_an_allowed_estimator_is_not_flown() -> None:
    specs = bench.build_matrix(controllers=["pid", "ffpid"], estimators=["kalman"], missions=["upv_followme"])
    assert specs and all(s.controller == "ffpid" for s in specs)


def test_quick_is_four_flights_and_respects_the_selection() -> None:
    quick = bench.build_matrix(quick=True)
    assert [(s.controller, s.estimator, s.period_s) for s in quick] == [
        ("ffpid", "kalman", 0.1),
        ("pid", "none", 0.1),
        ("followme", "none", 1.0),
        ("pid", "none", 1.0),
    ]
    assert all(s.followers == 1 and s.mission == "upv_followme" for s in quick)
    only = bench.build_matrix(quick=True, controllers=["velocity"], estimators=["cv"], missions=["zigzag"])
    assert 1 <= len(only) <= 4 and all(s.controller == "velocity" for s in only)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"controllers": ["nope"]}, "unknown controller"),
        ({"estimators": ["nope"]}, "unknown estimator"),
        ({"missions": ["no_such_mission"]}, "no such mission"),
        ({"periods_s": [0.0]}, "periods must be > 0"),
        ({"losses": [30.0]}, "fractions"),
        ({"latencies_s": []}, "no latencies"),
        ({"followers": 0}, "followers"),
    ],
)
def test_bad_settings_raise_bench_error(kwargs: dict[str, Any], message: str) -> None:
    with pytest.raises(bench.BenchError, match=message):
        bench.build_matrix(**kwargs)


def test_run_bench_returns_2_on_bad_settings(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert bench.run_bench(controllers=["nope"], out_dir=tmp_path) == 2
    assert "unknown controller" in capsys.readouterr().err


def test_network_conditions_pair_latency_with_jitter() -> None:
    assert bench.network_conditions([0.0, 0.2], [0.05]) == [(0.0, 0.0), (0.2, 0.05)]
    assert bench.network_conditions([0.1], [0.0, 0.05]) == [(0.1, 0.0), (0.1, 0.05)]


def test_law_parameters_need_the_runner_field_or_are_passed_on() -> None:
    spec = bench.FlightSpec("pid", "none", "upv_followme", 1.0, params=(("prediction_s", 0.5),))
    assert spec.prediction_s == 0.5 and "prediction_s=0.5" in spec.flight_id
    if bench.runner_takes_controller_params():
        assert dict(spec.settings().controller_params) == {"prediction_s": 0.5}
    else:
        with pytest.raises(bench.BenchError, match="controller_params"):
            spec.settings()
        outcome = bench.fly_spec(spec)
        assert outcome.row["status"] == "skipped"
    with pytest.raises(bench.BenchError, match="no parameter"):
        bench.normalize_params("followme", {"prediction_s": 1.0})


def test_parse_args_converts_percent_and_lists() -> None:
    kw = bench.parse_args(["--controllers", "pid,ffpid", "--loss", "0,30", "--periods", "0.1", "--quick"])
    assert kw["controllers"] == ["pid", "ffpid"] and kw["losses"] == [0.0, 0.3]
    assert kw["periods_s"] == [0.1] and kw["quick"] is True and kw["workers"] == 2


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
    assert failed["rms_1.0s"].status == "NOT EVALUATED"
    assert failed["latency_200ms"].status == "NOT EVALUATED"


def test_mission_report_flags_physics_limited_missions() -> None:
    rows = pd.DataFrame(
        [
            _row(
                "ffpid",
                0.8,
                period_s=0.1,
                followers=3,
                mission="zigzag",
                slot_speed_max_m_s=6.0,
                slot_accel_max_m_s2=2.0,
                time_above_speed_limit_s=0.0,
            ),
            _row(
                "ffpid",
                9.0,
                period_s=0.1,
                followers=3,
                mission="rotation",
                slot_speed_max_m_s=13.1,
                slot_accel_max_m_s2=3.4,
                time_above_speed_limit_s=20.0,
            ),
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


# ----------------------------------------------------------------------------------------------- analysis


def test_analyse_flight_overshoot_and_slot_motion() -> None:
    t = np.arange(0.0, 20.0, 0.1)
    master = pd.DataFrame(
        {
            "t_s": t,
            "phase": ["mission"] * t.size,
            "north_m": 5.0 * t,
            "east_m": 0.0,
            "down_m": -20.0,
            "vel_n_m_s": 5.0,
            "vel_e_m_s": 0.0,
            "heading_rad": 0.0,
            "heading_rate_rad_s": 0.0,
        }
    )
    ahead = 2.0 * np.sin(
        np.pi * t / 20.0
    )  # the follower runs up to 2 m ahead of its slot (50 m to the right)
    follower = pd.DataFrame(
        {
            "t_s": t,
            "north_m": 5.0 * t + ahead,
            "east_m": 50.0,
            "down_m": -20.0,
            "offset_right_m": 50.0,
            "offset_forward_m": 0.0,
            "offset_down_m": 0.0,
        }
    )
    a = bench.analyse_flight(master, {"2": follower})["2"]
    assert a.overshoot_m == pytest.approx(2.0, abs=1e-3)
    assert a.slot_speed_max_m_s == pytest.approx(5.0)
    assert a.slot_accel_max_m_s2 == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(a.error_m, np.abs(ahead), atol=1e-9)
    # rotating at 0.3 rad/s about a hovering master: slot speed ψ̇·r = 15 m/s, centripetal ψ̇²·r = 4.5 m/s²
    master["north_m"] = 0.0
    master["vel_n_m_s"] = 0.0
    master["heading_rad"] = (0.3 * t + np.pi) % (2 * np.pi) - np.pi
    master["heading_rate_rad_s"] = 0.3
    a = bench.analyse_flight(master, {"2": follower})["2"]
    assert a.slot_speed_max_m_s == pytest.approx(15.0)
    assert a.slot_accel_max_m_s2 == pytest.approx(4.5, rel=0.01)
    assert a.time_above_speed_limit_s == pytest.approx(19.9, abs=0.11)


# ----------------------------------------------------------------------------------------------- scale parsing


def test_read_proc_cpu_of_this_process() -> None:
    got = bench.read_proc_cpu(os.getpid())
    assert got is not None
    cpu_s, age_s = got
    assert cpu_s > 0.0 and age_s > 0.0 and cpu_s < age_s * (os.cpu_count() or 1) + 1.0
    assert bench.read_proc_cpu(2**31 - 1) is None


def test_cpu_sampler_parses_a_synthetic_proc(tmp_path: Path) -> None:
    (tmp_path / "uptime").write_text("1000.00 1800.00\n")
    (tmp_path / "42").mkdir()
    # comm with spaces and a parenthesis; utime 300, stime 100 ticks; start 90000 ticks (900 s at 100 Hz)
    fields = [
        "S",
        "1",
        "42",
        "42",
        "0",
        "-1",
        "4194560",
        "0",
        "0",
        "0",
        "0",
        "300",
        "100",
        "0",
        "0",
        "20",
        "0",
        "1",
        "0",
        "90000",
    ]
    (tmp_path / "42" / "stat").write_text(f"42 (python (x) y) {' '.join(fields)} 0 0\n")
    sampler = bench.CpuSampler(proc_root=tmp_path)
    sampler.sample("follower_2", 42)
    table = sampler.table()
    tick = bench.scale._CLK_TCK
    assert table["cpu_s"].iloc[0] == pytest.approx(400 / tick)
    assert table["age_s"].iloc[0] == pytest.approx(1000.0 - 90000 / tick)
    assert math.isnan(table["rss_mb"].iloc[0])  # no status file: no memory figure
    (tmp_path / "42" / "status").write_text("Name:\tpython\nVmHWM:\t  204800 kB\nVmRSS:\t  102400 kB\n")
    sampler.sample("follower_2", 42)
    (tmp_path / "42" / "status").write_text("Name:\tpython\nVmHWM:\t  153600 kB\nVmRSS:\t  102400 kB\n")
    sampler.sample("follower_2", 42)  # the largest peak seen is kept
    assert sampler.table()["rss_mb"].iloc[0] == pytest.approx(200.0)


def test_read_proc_rss_of_this_process() -> None:
    got = bench.read_proc_rss_mb(os.getpid())
    assert got is not None
    rss_mb, peak_mb = got
    assert 1.0 < rss_mb <= peak_mb
    assert bench.read_proc_rss_mb(2**31 - 1) is None


def _scale_table(**overrides: Any) -> pd.DataFrame:
    rows = [
        {"followers": 1, "status": "ok", "cpu_follower_mean": 0.015, "p99_tick_lateness_s": 0.004,
         "baseline_p99_lateness_s": 0.003, "rss_follower_max_mb": 80.0, "startup_s": 1.5, "startup_cpu_s": 1.2},
        {"followers": 50, "status": "ok", "cpu_follower_mean": 0.019, "p99_tick_lateness_s": 0.025,
         "baseline_p99_lateness_s": 0.020, "rss_follower_max_mb": 82.0, "startup_s": 1.5, "startup_cpu_s": 1.2},
    ]  # fmt: skip
    rows[1].update(overrides)
    return pd.DataFrame(rows)


def test_scale_checks_pass_and_fail_with_numbers() -> None:
    checks = {c.name: c for c in bench.scale_checks(_scale_table())}
    assert {n: c.status for n, c in checks.items()} == {
        "follower_cpu": "PASS",
        "scale_50_lateness": "PASS",
        "follower_rss": "MEASURED",
        "follower_startup": "MEASURED",
        "follower_startup_cpu": "MEASURED",
    }
    assert checks["follower_cpu"].measured == pytest.approx(0.019)  # the worst run
    assert checks["scale_50_lateness"].measured == pytest.approx(0.005)
    assert (
        checks["follower_rss"].measured == pytest.approx(82.0) and "82.0 MiB" in checks["follower_rss"].detail
    )
    failed = {
        c.name: c for c in bench.scale_checks(_scale_table(cpu_follower_mean=0.05, p99_tick_lateness_s=0.035))
    }
    assert failed["follower_cpu"].status == "FAIL" and "5.0 %" in failed["follower_cpu"].detail
    assert failed["scale_50_lateness"].status == "FAIL" and "+15.0 ms" in failed["scale_50_lateness"].detail
    broken_50 = {c.name: c for c in bench.scale_checks(_scale_table(status="exit 1"))}
    assert (
        broken_50["scale_50_lateness"].status == "FAIL" and "exit 1" in broken_50["scale_50_lateness"].detail
    )
    assert broken_50["follower_cpu"].measured == pytest.approx(0.015)  # only the ok runs count
    without_50 = {c.name: c for c in bench.scale_checks(_scale_table(followers=20))}
    assert without_50["scale_50_lateness"].status == "NOT EVALUATED"
    text = bench.scale_markdown(_scale_table(), bench.scale_checks(_scale_table()))
    assert "| PASS | follower_cpu |" in text and "| MEASURED | follower_startup |" in text


async def test_node_startup_measures_a_real_follower_process() -> None:
    # a real `swarm-follow node follower` process, its flight controller port closed: nothing is flown
    out = await bench.measure_node_startup(port=free_base_port(1), broadcast="127.255.255.255:17648")
    assert math.isfinite(out["startup_s"]) and out["startup_s"] > 0.0  # the ready line came
    assert out["startup_rss_mb"] > 1.0 and out["startup_cpu_s"] > 0.0


def _scale_folder(tmp_path: Path) -> Path:
    d = tmp_path / "run"
    d.mkdir()
    pd.DataFrame(
        {
            "t_s": [0.0, 1.0],
            "phase": ["mission", "mission"],
            "north_m": 0.0,
            "east_m": 0.0,
            "down_m": 0.0,
            "heading_rad": 0.0,
        }
    ).to_csv(d / runlog.MASTER_LOG, index=False)
    rng = np.random.default_rng(1)
    for k in (2, 3):
        lateness = np.concatenate([np.full(980, 0.001), np.full(20, 0.030)])
        rng.shuffle(lateness)
        phase = ["following"] * 900 + ["landing"] * 100
        age = np.concatenate([np.full(900, 0.05), np.full(100, 5.0)])  # the landing ages do not count
        pd.DataFrame(
            {"t_s": np.arange(1000) * 0.1, "tick_lateness_s": lateness, "phase": phase, "master_age_s": age}
        ).to_csv(d / runlog.follower_log_name(k), index=False)
    pd.DataFrame(
        {
            "process": ["follower_2", "follower_3", "master", "simulator"],
            "pid": [1, 2, 3, 4],
            "cpu_s": [1.0, 3.0, 2.0, 8.0],
            "age_s": [100.0] * 4,
            "cpu_fraction": [0.01, 0.03, 0.02, 0.08],
        }
    ).to_csv(d / bench.CPU_CSV, index=False)
    pd.DataFrame({"lateness_s": np.concatenate([np.zeros(5990), np.full(10, 0.1)])}).to_csv(
        d / bench.BASELINE_CSV, index=False
    )
    return d


def test_analyse_scale_run_on_a_synthetic_folder(tmp_path: Path) -> None:
    out = bench.analyse_scale_run(_scale_folder(tmp_path))
    assert out["followers"] == 2
    assert out["p99_tick_lateness_s"] == pytest.approx(0.030, abs=1e-3)  # 2 % of ticks at 30 ms
    assert out["max_tick_lateness_s"] == pytest.approx(0.030)
    assert out["p99_master_age_s"] == pytest.approx(0.05)
    assert out["cpu_follower_mean"] == pytest.approx(0.02) and out["cpu_follower_max"] == pytest.approx(0.03)
    assert out["cpu_simulator"] == pytest.approx(0.08)
    assert out["baseline_max_lateness_s"] == pytest.approx(0.1)
    assert out["baseline_over_50ms_per_min"] == pytest.approx(10.0)  # 10 overruns in 60 s of 10 ms ticks
    line = bench.format_scale_row({**out, "status": "ok"})
    assert "p99 tick lateness 30.0 ms (not met" in line and "CPU per follower 2.0 %" in line


async def test_bare_sleep_loop_writes_its_lateness(tmp_path: Path) -> None:
    path = tmp_path / "baseline.csv"
    await bench.bare_sleep_lateness(0.3, path)
    values = pd.read_csv(path)["lateness_s"].to_numpy(float)
    assert 10 <= values.size <= 31 and np.all(values >= 0.0)
    await asyncio.sleep(0)


# ----------------------------------------------------------------------------------------------- a real flight

SHORT_TRACK = """# 10 s test track: north at 4 m/s, then east
time_s,vel_n_m_s,vel_e_m_s,vel_d_m_s,yaw_deg
0,0,0,0,0
1,4,0,0,0
6,4,0,0,0
7,0,4,0,0
10,0,4,0,0
"""


def test_run_bench_flies_a_tiny_virtual_flight(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    track = tmp_path / "short.csv"
    track.write_text(SHORT_TRACK)
    out = tmp_path / "bench"
    code = bench.run_bench(
        controllers=["ffpid"],
        estimators=["kalman"],
        missions=[str(track)],
        periods_s=[0.1],
        losses=[0.0],
        latencies_s=[0.0],
        jitters_s=[],
        followers=1,
        quick=True,
        out_dir=out,
        workers=1,
    )
    assert code == 0
    flights = pd.read_csv(out / bench.FLIGHTS_CSV)
    assert len(flights) == 1
    r = flights.iloc[0]
    assert r["status"] == "ok" and r["controller"] == "ffpid" and r["mission"] == "short"
    assert 0.0 < r["rms_error_m"] <= r["max_error_m"] < 10.0
    assert r["commands_sent"] > 50 and 40.0 < r["min_separation_m"] < 60.0
    assert r["sim_time_s"] > 20.0 and r["speed_factor"] > 1.0
    # the master's 4 m/s, plus ω × r of its heading's wobble at corners (≤ 0.07 rad/s) at the 50 m lever
    assert 3.7 < r["slot_speed_max_m_s"] < 4.0 + 50.0 * 0.07
    md = (out / bench.REPORT_MD).read_text()
    assert f"{r['rms_error_m']:.2f}" in md
    errors = pd.read_csv(out / bench.ERRORS_CSV)
    assert len(errors) > 50 and errors["error_m"].max() == pytest.approx(r["max_error_m"], abs=0.01)
    assert (out / "error_vs_time_p0.1.png").stat().st_size > 1000
    data = pd.read_csv(out / "error_vs_time_p0.1.csv")
    assert set(data["flight_id"]) == {r["flight_id"]}
    printed = capsys.readouterr().out
    assert "Targets:" in printed and "rms_0.1s" in printed


def test_resume_keeps_earlier_flights_and_flies_only_the_rest(tmp_path: Path) -> None:
    track = tmp_path / "short.csv"
    track.write_text(SHORT_TRACK)
    kwargs: dict[str, Any] = {
        "controllers": ["ffpid"],
        "estimators": ["kalman"],
        "missions": [str(track)],
        "periods_s": [0.1],
        "losses": [0.0],
        "latencies_s": [0.0],
        "jitters_s": [],
        "quick": True,
        "workers": 1,
        "out_dir": tmp_path / "bench",
    }
    (spec,) = bench.build_matrix(**{k: v for k, v in kwargs.items() if k not in ("workers", "out_dir")})
    earlier = bench.empty_outcome(spec, "ok", "")
    earlier.row.update(
        rms_error_m=0.123, max_error_m=0.5, speed_factor=50.0, wall_time_s=1.0, sim_time_s=50.0
    )
    t = np.linspace(0.0, 10.0, 11)
    earlier.series = {"2": (t, np.full(t.size, 0.123))}
    earlier.follower_rows = [{"flight_id": spec.flight_id, "follower": "2", "rms_error_m": 0.123}]
    bench.write_results([earlier], tmp_path / "bench")
    assert bench.run_bench(resume=True, **kwargs) == 0
    flights = pd.read_csv(tmp_path / "bench" / bench.FLIGHTS_CSV)
    assert list(flights["rms_error_m"]) == [0.123]  # kept, not flown again
    assert "0.12" in (tmp_path / "bench" / bench.REPORT_MD).read_text()
    restored = bench.load_outcomes(tmp_path / "bench")
    np.testing.assert_allclose(restored[0].series["2"][1], 0.123)
