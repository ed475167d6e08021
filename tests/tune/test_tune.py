"""swarm-follow tune: the registry's ranges, the excerpts, the objective, the margins, parameter files, the
command line's errors; and (slow) a real study: resumable, the same on Ray as locally, its outputs."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from swarm_follow import missions, tune
from swarm_follow.cli import _law_params, main
from swarm_follow.cli.checks import MAX_PARAMS_BYTES, read_params_file
from swarm_follow.core import controllers
from swarm_follow.core.lawparams import LawParamsError, parse_controller_params


def one_error_line(capsys: pytest.CaptureFixture[str], argv: list[str], needle: str) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("swarm-follow: error: "), err
    assert needle in err[0], err[0]


# ---------------------------------------------------------------------------------------------- registry


@pytest.mark.parametrize("law", controllers.controller_names())
def test_every_searched_parameter_is_the_laws_and_its_default_lies_inside(law: str) -> None:
    ranges = controllers.param_ranges(law)
    assert set(ranges) <= set(controllers.controller_params(law))
    if not ranges:
        return
    for name, value in tune.default_params(law).items():
        r = ranges[name]
        assert r.low <= value <= r.high, (law, name, value, r)


def test_ffpid_defaults_are_the_designed_gains() -> None:
    from swarm_follow.core.gains import DEFAULT_GAINS

    d = tune.default_params("ffpid")
    assert d["kp_ne"] == pytest.approx(DEFAULT_GAINS.ne.kp) and d["kd_d"] == pytest.approx(DEFAULT_GAINS.d.kd)
    assert d["i_zone_m"] == 1.0


def test_a_range_needs_low_below_high_and_a_positive_log_floor() -> None:
    with pytest.raises(ValueError, match="low < high"):
        controllers.ParamRange(1.0, 1.0)
    with pytest.raises(ValueError, match="log-scale"):
        controllers.ParamRange(0.0, 1.0, log=True)
    with pytest.raises(ValueError, match="unknown controller"):
        controllers.param_ranges("nope")


# ---------------------------------------------------------------------------------------------- flights


def test_an_excerpt_flies_the_missions_first_seconds_then_ramps_to_a_hover(tmp_path: Path) -> None:
    original = missions.load_mission("upv_followme")
    path = tune.mission_excerpt("upv_followme", 40.0, tmp_path)
    excerpt = missions.load_mission(path)
    assert isinstance(excerpt, missions.PilotTrack) and isinstance(original, missions.PilotTrack)
    assert excerpt.duration_s == pytest.approx(40.0 + tune.EXCERPT_RAMP_S)
    for t in np.arange(0.0, 40.0, 0.25):
        assert excerpt.command_at(t) == pytest.approx(original.command_at(t), abs=1e-6)
    assert excerpt.command_at(excerpt.duration_s)[:3] == pytest.approx((0.0, 0.0, 0.0))
    assert tune.mission_excerpt("upv_followme", 40.0, tmp_path) == path  # written once
    assert tune.mission_excerpt("upv_followme", 1e4, tmp_path) == missions.find_mission("upv_followme")


def test_training_flights_put_conditions_outer_and_missions_inner() -> None:
    cfg = tune.TuneConfig()
    flights = tune.set_flights(cfg, "train", {"kp_ne": 1.5}, excerpt=True)
    assert len(flights) == 4 * 2 * 2
    assert [f.spec.mission for f in flights[:4]] == list(tune.DEFAULT_TRAIN_MISSIONS)
    assert {(f.spec.period_s, f.spec.loss) for f in flights[:4]} == {(0.1, 0.0)}
    assert all(
        f.excerpt_s == tune.DEFAULT_EXCERPT_S and dict(f.spec.params) == {"kp_ne": 1.5} for f in flights
    )
    assert {f.spec.spacing_m for f in flights} == {tune.TRAIN_SPACING_M}
    held = tune.set_flights(cfg, "heldout", {}, excerpt=False)
    assert {f.spec.mission for f in held} == {"rotation", "aggressive"} and all(
        f.excerpt_s is None for f in held
    )
    assert not set(f.spec.mission for f in held) & set(cfg.train_missions)


def test_objectives_score_a_flight_row() -> None:
    row = {"rms_error_m": 1.0, "p95_error_m": 2.0, "max_error_m": 4.0}
    assert tune.Objective("rms").score(row) == 1.0
    assert tune.Objective("p95").score(row) == 2.0
    assert tune.Objective("max").score(row) == 4.0
    mix = tune.Objective("mix", (("rms", 1.0), ("max", 0.5)))
    assert mix.score(row) == pytest.approx(3.0)
    for bad in (
        {"kind": "median"},
        {"kind": "mix", "weights": (("rms", 0.0),)},
        {"weights": (("p50", 1.0),)},
    ):
        with pytest.raises(tune.TuneError):
            tune.Objective(**bad)  # type: ignore[arg-type]


def test_set_figures_average_rms_and_p95_take_the_largest_max_and_count_failures() -> None:
    rows = [
        {
            "status": "ok",
            "rms_error_m": 1.0,
            "p95_error_m": 2.0,
            "max_error_m": 3.0,
            "min_separation_m": 40.0,
        },
        {
            "status": "ok",
            "rms_error_m": 3.0,
            "p95_error_m": 4.0,
            "max_error_m": 9.0,
            "min_separation_m": 30.0,
        },
        {"status": "failed", "rms_error_m": math.nan},
    ]
    f = tune.set_figures(rows)
    assert (f["rms_error_m"], f["p95_error_m"], f["max_error_m"]) == (2.0, 3.0, 9.0)
    assert f["min_separation_m"] == 30.0 and f["flights"] == 3 and f["failed"] == 1


def test_margins_accept_the_designed_gains_and_reject_an_unstable_loop() -> None:
    designed = tune.law_margins("ffpid", {}, 0.1)
    assert designed is not None and designed["stable"]
    assert designed["ne"]["phase_margin_deg"] == pytest.approx(60.0, abs=1.0)
    unstable = tune.law_margins("ffpid", {"kp_ne": 3.0, "ki_ne": 0.5, "kd_ne": 0.0}, 0.1)
    assert unstable is not None and not unstable["stable"] and not unstable["ne"]["stable"]
    assert unstable["d"]["stable"]
    assert tune.law_margins("predict", {"prediction_s": 1.0}, 0.1) is None


@pytest.mark.parametrize(
    ("changes", "needle"),
    [
        ({"controller": "followme"}, "no tunable parameters"),
        ({"controller": "nope"}, "unknown controller"),
        ({"trials": 0}, "--trials"),
        ({"excerpt_s": 5.0}, "too short"),
        ({"train_missions": ("nowhere",)}, "train set"),
        ({"heldout_periods_s": ()}, "heldout set"),
        ({"estimator": "crystal-ball"}, "unknown estimator"),
        ({"parallel_trials": 0}, "--parallel-trials"),
    ],
)
def test_bad_study_settings_are_refused(changes: dict[str, object], needle: str) -> None:
    cfg = tune.TuneConfig(**changes)  # type: ignore[arg-type]
    with pytest.raises(tune.TuneError, match=needle):
        cfg.validate()


# ---------------------------------------------------------------------------------------------- params files


def test_a_parameters_file_is_tunes_best_json_or_a_plain_object(tmp_path: Path) -> None:
    best = tmp_path / "best.json"
    best.write_text(json.dumps({"controller": "ffpid", "params": {"kp_ne": 1.2, "i_zone_m": 2}, "train": {}}))
    assert _law_params("ffpid", best, None) == {"kp_ne": 1.2, "i_zone_m": 2.0}
    plain = tmp_path / "plain.json"
    plain.write_text('{"prediction_s": 0.5}')
    assert _law_params("pid", plain, None) == {"prediction_s": 0.5}
    # --controller-param wins over the file
    assert _law_params("ffpid", best, ["kp_ne=0.9"]) == {"kp_ne": 0.9, "i_zone_m": 2.0}


@pytest.mark.parametrize(
    ("text", "controller", "needle"),
    [
        ('{"controller": "pid", "params": {"kp_ne": 1}}', "ffpid", "parameters of controller 'pid'"),
        ('{"kq_ne": 1}', "ffpid", "has no parameter 'kq_ne'"),
        ('{"kp_ne": "fast"}', "ffpid", "must be a finite number"),
        ('{"kp_ne": true}', "ffpid", "must be a finite number"),
        ("[1, 2]", "ffpid", "expected a JSON object"),
        ("{kp_ne: 1", "ffpid", "not JSON"),
        ('{"params": [1]}', "ffpid", "'params' must be an object"),
    ],
)
def test_bad_parameters_files_are_one_line_errors(text: str, controller: str, needle: str) -> None:
    with pytest.raises(LawParamsError, match=needle) as info:
        parse_controller_params(text, controller, "p.json")
    assert "\n" not in str(info.value) and str(info.value).startswith("p.json:")


def test_unreadable_parameters_files_are_one_line_errors(tmp_path: Path) -> None:
    binary = tmp_path / "binary.json"
    binary.write_bytes(b"\xff\xfe{}")
    large = tmp_path / "large.json"
    large.write_text(" " * (MAX_PARAMS_BYTES + 1))
    for path, needle in [
        (tmp_path / "missing.json", "cannot read"),
        (binary, "not a UTF-8 text file"),
        (large, f"larger than {MAX_PARAMS_BYTES} bytes"),
    ]:
        with pytest.raises(LawParamsError, match=needle) as info:
            read_params_file(path)
        assert str(info.value).startswith(f"{path}:") and "\n" not in str(info.value)


def test_run_and_node_follower_refuse_a_bad_parameters_file_in_one_line(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text('{"kq_ne": 1}')
    one_error_line(capsys, ["run", "--virtual", "--controller-params", str(bad)], "--controller-params")
    one_error_line(
        capsys, ["run", "--virtual", "--controller-params", str(tmp_path / "none.json")], "cannot read"
    )
    follower = ["node", "follower", "--connect", "tcp:127.0.0.1:5760", "--slot", "0", "--uavs", "2"]
    one_error_line(capsys, [*follower, "--controller-params", str(bad)], "has no parameter 'kq_ne'")


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--executor", "dask"], "--executor must be one of local, ray"),
        (["--executor", "ray", "--address", "not an address"], "--address must be"),
        (["--address", "127.0.0.1:6379"], "needs --executor ray"),
        (["--controller", "followme"], "no tunable parameters"),
        (["--objective", "median"], "--objective"),
        (["--weights", "rms=x"], "--weights"),
        (["--train-periods", "0.1,abc"], "abc"),
        (["--trials", "0"], "--trials"),
        (["--workers", "0"], "--workers"),
    ],
)
def test_tune_refuses_bad_options_in_one_line_before_flying(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, args: list[str], needle: str
) -> None:
    out = tmp_path / "study"
    one_error_line(capsys, ["tune", "--out", str(out), *args], needle)
    assert not out.exists()


def test_a_folder_holding_another_study_is_refused(tmp_path: Path) -> None:
    pytest.importorskip("optuna")
    tune.open_study(tune.TuneConfig(), tmp_path)
    study = tune.open_study(tune.TuneConfig(trials=80), tmp_path)  # more trials: the same study
    assert len(study.trials) == 1  # the defaults, enqueued once
    tune.open_study(tune.TuneConfig(heldout_losses=(0.3,)), tmp_path)  # evaluated on another held-out set
    with pytest.raises(tune.TuneError, match="settings differ: seed"):
        tune.open_study(tune.TuneConfig(seed=1), tmp_path)


# ---------------------------------------------------------------------------------------------- a real study


def small_study(tmp_path: Path, trials: int) -> tune.TuneConfig:
    """Two 15 s training excerpts, and a held-out mission file (a 20 s excerpt of another mission)."""
    heldout = tune.mission_excerpt("square", 20.0, tmp_path / "missions")
    return tune.TuneConfig(
        trials=trials,
        seed=3,
        train_missions=("upv_followme",),
        train_periods_s=(0.1,),
        train_losses=(0.0, 0.2),
        excerpt_s=15.0,
        heldout_missions=(str(heldout),),
        heldout_periods_s=(0.5,),
        heldout_losses=(0.0,),
        parallel_trials=2,
    )


def trials_of(out: Path) -> pd.DataFrame:
    """The trials table's number, state, value and parameters (the columns a study decides)."""
    table = pd.read_csv(out / tune.TRIALS_CSV)
    return table[["trial", "state", "value", *(c for c in table.columns if c.startswith("param_"))]]


def same_trials(a: pd.DataFrame, b: pd.DataFrame) -> None:
    pd.testing.assert_frame_equal(a.reset_index(drop=True), b.reset_index(drop=True), check_dtype=False)


@pytest.mark.slow
@pytest.mark.timeout(1800)  # 24 short flights on each executor: minutes on a loaded 2-core machine
def test_a_study_writes_its_outputs_resumes_and_gives_the_same_trials_on_ray(tmp_path: Path) -> None:
    pytest.importorskip("optuna")
    pytest.importorskip("ray")
    local, ray_dir = tmp_path / "local", tmp_path / "ray"
    tune.run_tune(small_study(tmp_path, 2), local, executor="local", workers=2, quiet=True)
    first = trials_of(local)
    best = tune.run_tune(small_study(tmp_path, 4), local, executor="local", workers=2, quiet=True)  # resumed
    resumed = trials_of(local)
    assert len(resumed) == 4
    same_trials(resumed.iloc[:2], first)
    assert set(best) >= {"params", "train", "heldout", "defaults_heldout"}
    for key in ("train", "heldout", "defaults_heldout"):
        assert all(math.isfinite(best[key][f]) for f in tune.FIGURES), best[key]
    assert set(best["params"]) == set(controllers.param_ranges("ffpid"))
    assert best["margins"]["stable"]
    report = (local / tune.REPORT_MD).read_text()
    assert "held-out" in report and "phase margin" in report
    # The parameters file flies: run accepts it (validated with the law).
    assert _law_params("ffpid", local / tune.BEST_JSON, None) == best["params"]

    # The same two runs on Ray: the same trials, the same best, the same held-out figures.
    tune.run_tune(small_study(tmp_path, 2), ray_dir, executor="ray", workers=2, quiet=True)
    on_ray = tune.run_tune(small_study(tmp_path, 4), ray_dir, executor="ray", workers=2, quiet=True)
    assert on_ray["params"] == best["params"] and on_ray["study"]["best_trial"] == best["study"]["best_trial"]
    assert on_ray["heldout"] == best["heldout"]
    same_trials(trials_of(ray_dir), resumed)


def test_a_parameters_file_reaches_the_follower_processes(tmp_path: Path) -> None:
    """run's settings carry the file's parameters; each follower process gets them in its config file
    (``--config``), and the follower command line reads them back (through the same loader)."""
    from swarm_follow.nodes.configfile import load_config
    from swarm_follow.nodes.follower_config import FollowerConfig
    from swarm_follow.runner import RealtimeRun, RunSettings

    best = tmp_path / "best.json"
    best.write_text(json.dumps({"controller": "ffpid", "params": {"kp_ne": 1.25, "i_zone_m": 0.4}}))
    settings = RunSettings(controller_params=_law_params("ffpid", best, None), log_root=tmp_path / "runs")
    args = RealtimeRun(settings).node_argv(1)
    config = load_config(FollowerConfig, Path(args[args.index("--config") + 1]), "follower")
    assert config.controller_params == {"kp_ne": 1.25, "i_zone_m": 0.4}
