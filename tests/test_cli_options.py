"""The command line's options reach the configs they set: each is copied by name (``--spacing`` →
``spacing_m``, :func:`swarm_follow.cli.options.config_from`), so every option of a command is given here
once, with a value other than its default, and the config the command builds is compared field by field."""

from __future__ import annotations

import dataclasses
import functools
import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from swarm_follow import runner
from swarm_follow.cli import main
from swarm_follow.core.safety import SafetyConfig
from swarm_follow.nodes.follower_config import FollowerConfig
from swarm_follow.nodes.master import MasterConfig


def recorder(calls: list[tuple[Any, ...]], function: Callable[..., Any]) -> Callable[..., int]:
    """A stand-in for ``function`` (what a command starts, of the same signature): it records its arguments
    (keyword ones as a last dict, if any) and returns exit code 0."""

    @functools.wraps(function)
    def record(*args: Any, **kwargs: Any) -> int:
        calls.append((*args, kwargs) if kwargs else args)
        return 0

    return record


def test_every_follower_option_reaches_its_config_field(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """The options are copied into FollowerConfig by name (``--spacing`` → ``spacing_m``): each one lands."""
    from swarm_follow.nodes import process

    started: list[tuple[Any, ...]] = []
    monkeypatch.setattr(process, "run_node_process", recorder(started, process.run_node_process))
    law_file = tmp_path / "law.json"
    law_file.write_text(json.dumps({"kp_ne": 1.5, "ki_ne": 0.1}))
    argv = ["node", "follower", "--connect", "tcp:127.0.0.1:5760", "--slot", "2", "--uavs", "4",
            "--formation", "circle", "--spacing", "30", "--controller", "pid", "--estimator", "cv",
            "--control-rate", "20", "--master-sysid", "7", "--period", "0.2", "--master-timeout", "1.5",
            "--lost-action", "hold", "--lost-action-after", "4", "--min-separation", "6",
            "--altitude-floor", "12", "--fence-radius", "500", "--fence-max-alt", "120", "--max-speed", "9",
            "--landing-spacing", "7", "--formation-heading", "track", "--formation-turn-rate", "inf",
            "--controller-params", str(law_file), "--controller-param", "kp_ne=2",
            "--estimator-param", "assumed_min_latency_s=0.05", "--takeoff-alt", "25", "--no-takeoff",
            "--speedup", "2", "--log-dir", str(tmp_path / "logs")]  # fmt: skip
    assert main(argv) == 0
    ((role, options, config),) = started
    assert role == "follower"
    assert config == FollowerConfig(
        slot_index=2, n_uavs=4, formation="circle", spacing_m=30.0, controller="pid", estimator="cv",
        control_rate_hz=20.0, master_sysid=7, publish_period_s=0.2, master_timeout_s=1.5, lost_action="hold",
        lost_action_after_s=4.0, landing_spacing_m=7.0, formation_heading="track",
        formation_turn_rate_deg_s=math.inf, controller_params={"kp_ne": 2.0, "ki_ne": 0.1},
        estimator_params={"assumed_min_latency_s": 0.05}, takeoff_alt_m=25.0, takeoff=False,
        safety=SafetyConfig(min_separation_m=6.0, altitude_floor_m=12.0, fence_radius_m=500.0,
                            fence_max_alt_m=120.0, max_speed_h_m_s=9.0),
    )  # fmt: skip
    assert options == process.ProcessOptions(
        connect="tcp:127.0.0.1:5760",
        broadcast="127.255.255.255:14650",
        speedup=2.0,
        log_dir=tmp_path / "logs",
    )


def test_the_master_options_reach_its_config(monkeypatch: pytest.MonkeyPatch) -> None:
    from swarm_follow.nodes import process

    started: list[tuple[Any, ...]] = []
    monkeypatch.setattr(process, "run_node_process", recorder(started, process.run_node_process))
    argv = ["node", "master", "--connect", "tcp:127.0.0.1:5760", "--period", "0.5", "--mission", "square",
            "--followers", "3", "--takeoff-alt", "15"]  # fmt: skip
    assert main(argv) == 0
    ((role, _, config),) = started
    assert isinstance(config, MasterConfig)
    assert role == "master" and config.mission is not None and config.mission.name == "square"
    assert dataclasses.replace(config, mission=None) == MasterConfig(period_s=0.5, takeoff_alt_m=15.0,
                                                                     expected_followers=3)  # fmt: skip


def test_every_run_option_reaches_its_setting(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    flown: list[tuple[Any, ...]] = []
    monkeypatch.setattr(runner, "run_realtime_swarm", recorder(flown, runner.run_realtime_swarm))
    key = tmp_path / "swarm.key"
    key.write_text(bytes(range(32)).hex())
    argv = ["run", "--formation", "circle", "--followers", "4", "--spacing", "30", "--mission", "square",
            "--period", "0.2", "--controller", "pid", "--estimator", "cv", "--speedup", "2",
            "--log-dir", str(tmp_path / "runs"), "--key-file", str(key), "--broadcast", "127.0.0.255:14700",
            "--base-port", "6000", "--takeoff-alt", "25", "--quiet", "--gcs", "--insecure",
            "--master-timeout", "1.5", "--lost-action", "hold", "--lost-action-after", "4",
            "--min-separation", "6", "--altitude-floor", "12", "--fence-radius", "500", "--fence-max-alt", "120",
            "--max-speed", "9", "--landing-spacing", "7", "--formation-heading", "track",
            "--formation-turn-rate", "45", "--controller-param", "prediction_s=0.3",
            "--estimator-param", "assumed_min_latency_s=0.05", "--sim-param", "SIM_YAW_TILT=0"]  # fmt: skip
    assert main(argv) == 0
    assert flown == [(runner.RunSettings(
        formation="circle", followers=4, spacing_m=30.0, mission="square", period_s=0.2, controller="pid",
        estimator="cv", speedup=2.0, log_root=tmp_path / "runs", key=bytes(range(32)), insecure=True,
        broadcast="127.0.0.255:14700", base_port=6000, takeoff_alt_m=25.0, live=False, gcs=True,
        master_timeout_s=1.5, lost_action="hold", lost_action_after_s=4.0, landing_spacing_m=7.0,
        formation_heading="track", formation_turn_rate_deg_s=45.0, controller_params={"prediction_s": 0.3},
        estimator_params={"assumed_min_latency_s": 0.05}, sim_params={"SIM_YAW_TILT": 0.0},
        safety=SafetyConfig(min_separation_m=6.0, altitude_floor_m=12.0, fence_radius_m=500.0,
                            fence_max_alt_m=120.0, max_speed_h_m_s=9.0),
    ),)]  # fmt: skip


def test_every_sim_and_sitl_option_reaches_the_simulator(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    from swarm_follow.sim import command as sim_command
    from swarm_follow.sitl import command as sitl_command

    started: list[tuple[Any, ...]] = []
    monkeypatch.setattr(sim_command, "run_sim", recorder(started, sim_command.run_sim))
    monkeypatch.setattr(sitl_command, "run_sitl", recorder(started, sitl_command.run_sitl))
    common = ["--vehicles", "3", "--home", "1,2,3,4", "--layout", "grid", "--ground-spacing", "7",
              "--speedup", "2", "--base-port", "6000"]  # fmt: skip
    assert main(["sim", *common, "--seed", "5", "--out", "udpout:127.0.0.1:14550", "--ready-delay", "1",
                 "--host", "127.0.0.2", "--wind", "3,90", "--gps-noise", "0.5", "--param", "SIM_YAW_TILT=0",
                 "--truth-log", str(tmp_path / "truth.csv")]) == 0  # fmt: skip
    assert main(["sitl", *common, "--workdir", str(tmp_path), "--sitl-binary", str(tmp_path / "ac")]) == 0
    same = {
        "vehicles": 3,
        "home": "1,2,3,4",
        "layout": "grid",
        "spacing_m": 7.0,
        "speedup": 2.0,
        "base_port": 6000,
    }
    assert started == [
        (sim_command.SimOptions(**same, seed=5, out=["udpout:127.0.0.1:14550"], ready_delay_s=1.0,
                                host="127.0.0.2", wind="3,90", gps_noise_m=0.5, params={"SIM_YAW_TILT": 0.0},
                                truth_log=tmp_path / "truth.csv"),),
        (sitl_command.SitlOptions(**same, workdir=tmp_path, sitl_binary=tmp_path / "ac"),),
    ]  # fmt: skip


def test_every_gcs_option_reaches_its_settings(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    from swarm_follow.gcs import app as gcs_app

    started: list[tuple[Any, ...]] = []
    monkeypatch.setattr(gcs_app, "run_gcs", recorder(started, gcs_app.run_gcs))
    key = tmp_path / "swarm.key"
    key.write_text(bytes(range(32)).hex())
    assert main(["gcs", "--connect", "tcp:127.0.0.1:5760", "--forward", "udpout:127.0.0.1:14550",
                 "--broadcast", "127.255.255.255:14650", "--log-dir", str(tmp_path), "--formation", "circle",
                 "--spacing", "30", "--takeoff-alt", "15", "--key-file", str(key), "--formation-heading", "track",
                 "--formation-turn-rate", "30", "--max-speed", "9"]) == 0  # fmt: skip
    settings = gcs_app.GcsSettings(formation="circle", spacing_m=30.0, takeoff_alt_m=15.0, key=bytes(range(32)),
                                   formation_heading="track", formation_turn_rate_deg_s=30.0,
                                   follower_max_speed_h_m_s=9.0)  # fmt: skip
    assert started == [(["tcp:127.0.0.1:5760"], None, ["udpout:127.0.0.1:14550"], "127.255.255.255:14650",
                         tmp_path, settings)]  # fmt: skip


def test_every_tune_option_reaches_its_config(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    from swarm_follow import tune

    started: list[tuple[Any, ...]] = []
    monkeypatch.setattr(tune, "run_tune", recorder(started, tune.run_tune))
    assert main(["tune", "--controller", "pid", "--trials", "7", "--executor", "ray", "--address", "auto",
                 "--workers", "3", "--out", str(tmp_path), "--seed", "4", "--objective", "mix",
                 "--weights", "rms=1,max=2", "--min-separation", "4", "--estimator", "cv",
                 "--train-missions", "square", "--train-periods", "0.2", "--train-loss", "5,10",
                 "--train-latency", "0.1", "--train-followers", "2", "--excerpt", "20",
                 "--heldout-missions", "zigzag,rotation", "--heldout-periods", "1", "--heldout-loss", "30",
                 "--heldout-latency", "0.2", "--heldout-followers", "3", "--train-spacing", "12",
                 "--heldout-spacing", "18", "--parallel-trials", "2", "--flights-per-step", "3", "--no-prune",
                 "--quiet"]) == 0  # fmt: skip
    config = tune.TuneConfig(
        controller="pid", estimator="cv", trials=7, seed=4,
        objective=tune.Objective("mix", (("rms", 1.0), ("max", 2.0)), 4.0),
        train_missions=("square",), train_periods_s=(0.2,), train_losses=(0.05, 0.1), train_latencies_s=(0.1,),
        train_followers=2, excerpt_s=20.0, heldout_missions=("zigzag", "rotation"), heldout_periods_s=(1.0,),
        heldout_losses=(0.3,), heldout_latencies_s=(0.2,), heldout_followers=3, train_spacing_m=12.0,
        heldout_spacing_m=18.0, parallel_trials=2, flights_per_step=3, prune=False,
    )  # fmt: skip
    assert started == [
        (config, tmp_path, {"executor": "ray", "workers": 3, "address": "auto", "quiet": True})
    ]


def test_the_option_defaults_are_the_configs_defaults(monkeypatch: pytest.MonkeyPatch) -> None:
    """The defaults stand in the commands' signatures and in the configs: they agree (but for the lost-master
    timeout, which the commands resolve from the period)."""
    from swarm_follow.gcs import app as gcs_app
    from swarm_follow.nodes import process

    started: list[tuple[Any, ...]] = []
    monkeypatch.setattr(runner, "run_realtime_swarm", recorder(started, runner.run_realtime_swarm))
    monkeypatch.setattr(process, "run_node_process", recorder(started, process.run_node_process))
    monkeypatch.setattr(gcs_app, "run_gcs", recorder(started, gcs_app.run_gcs))
    assert main(["run"]) == 0
    assert main(["node", "follower", "--connect", "tcp:127.0.0.1:5760", "--slot", "0", "--uavs", "2"]) == 0
    assert main(["node", "master", "--connect", "tcp:127.0.0.1:5760"]) == 0
    assert main(["gcs", "--sim", "2"]) == 0
    (settings,), (_, _, follower), (_, _, master), gcs = started
    assert dataclasses.replace(settings, master_timeout_s=None) == runner.RunSettings()
    assert follower == FollowerConfig(slot_index=0, n_uavs=2, master_timeout_s=follower.master_timeout_s)
    assert follower.master_timeout_s == runner.master_timeout_default_s(follower.publish_period_s)
    assert master == MasterConfig()
    assert gcs[-1] == gcs_app.GcsSettings()


def test_config_from_copies_by_name_and_unit_and_refuses_a_field_it_lacks() -> None:
    from swarm_follow.cli.options import config_from

    options = {"spacing": 30.0, "ready_delay": 2.0, "formation": "circle", "unused": 1}
    assert config_from(SafetyConfig, options, min_separation_m=3.0) == SafetyConfig(min_separation_m=3.0)
    config = config_from(FollowerConfig, options, slot_index=0, n_uavs=2)
    assert (config.spacing_m, config.formation, config.controller) == (30.0, "circle", "ffpid")
    with pytest.raises(TypeError, match="has no field 'spacing'"):
        config_from(FollowerConfig, options, slot_index=0, n_uavs=2, spacing=1.0)
