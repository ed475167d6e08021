"""The benchmark's matrix: construction and pruning, the axes' checks, law parameters, the command line."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pytest

from swarm_follow import bench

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
