"""A node's config file (``node master|follower --config``): what ``swarm-follow run`` writes for each node
process reads back as the same config, and the command refuses a file that does not hold one."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import pytest

from swarm_follow import missions
from swarm_follow.cli import main
from swarm_follow.core.safety import SafetyConfig
from swarm_follow.nodes.configfile import ConfigFileError, from_data, load_config, to_data, write_config_file
from swarm_follow.nodes.follower_config import FollowerConfig
from swarm_follow.nodes.master import MasterConfig
from swarm_follow.runner import RealtimeRun, RunSettings, follower_config, master_config, plan_swarm


def test_a_follower_config_round_trips_through_its_file(tmp_path: Path) -> None:
    settings = RunSettings(
        followers=2,
        formation_turn_rate_deg_s=math.inf,
        safety=SafetyConfig(fence_radius_m=400.0, min_separation_m=4.0),
        controller_params={"kp_ne": 1.25},
        estimator_params={"assumed_min_latency_s": 0.05},
    )
    config = follower_config(settings, plan_swarm(settings), 2)
    path = write_config_file(tmp_path / "node_follower_3.json", "follower", config)
    assert json.loads(path.read_text())["config"]["formation_turn_rate_deg_s"] == "inf"
    assert load_config(FollowerConfig, path, "follower") == config


def test_a_master_config_keeps_its_mission_by_name(tmp_path: Path) -> None:
    settings = RunSettings(followers=1)
    flight = missions.load_mission(missions.find_mission(settings.mission))
    config = master_config(settings, flight)
    data = to_data(config, exclude=("mission",))
    assert "mission" not in data
    assert from_data(MasterConfig, json.loads(json.dumps(data)), mission=config.mission) == config


def test_a_run_writes_one_config_per_node(tmp_path: Path) -> None:
    run = RealtimeRun(RunSettings(followers=2, log_root=tmp_path))
    argvs = [run.node_argv(i) for i in range(3)]
    assert [a[1] for a in argvs] == ["master", "follower", "follower"]
    names = sorted(p.name for p in run.folder.directory.glob("node_*.json"))
    assert names == ["node_follower_2.json", "node_follower_3.json", "node_master.json"]
    master = json.loads((run.folder.directory / "node_master.json").read_text())
    assert master["mission"] == "upv_followme" and master["config"]["expected_followers"] == 2


def test_a_wrong_file_is_one_line(tmp_path: Path) -> None:
    path = write_config_file(tmp_path / "m.json", "master", MasterConfig())
    with pytest.raises(ConfigFileError, match="not a 'follower' one"):
        load_config(FollowerConfig, path, "follower")
    (tmp_path / "bad.json").write_text(json.dumps({"format": 1, "role": "follower", "config": {"slot": 1}}))
    with pytest.raises(ConfigFileError, match="has no field 'slot'"):
        load_config(FollowerConfig, tmp_path / "bad.json", "follower")


def test_the_follower_command_takes_a_config_or_options_not_both(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    config = FollowerConfig(slot_index=0, n_uavs=2, spacing_m=0.5)
    path = write_config_file(tmp_path / "f.json", "follower", config)
    base = ["node", "follower", "--connect", "tcp:127.0.0.1:5760", "--config", str(path)]
    assert main([*base, "--spacing", "20"]) == 2
    assert "--spacing cannot be given with --config" in capsys.readouterr().err
    assert main(base) == 2  # the same checks as typed options: neighbours 0.5 m apart cannot be separated
    assert "--min-separation 5 m is not below the --spacing 0.5 m" in capsys.readouterr().err
    assert main(["node", "follower", "--connect", "tcp:127.0.0.1:5760", "--uavs", "2"]) == 2
    assert "Missing option '--slot'" in capsys.readouterr().err


def test_every_follower_option_reaches_its_config_field(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """The options are copied into FollowerConfig by name (``--spacing`` → ``spacing_m``): each one lands."""
    from swarm_follow.nodes import process

    started: list[tuple[str, object, object]] = []
    monkeypatch.setattr(process, "run_node_process", lambda *args: started.append(args) or 0)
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

    started: list[tuple[str, object, object]] = []
    monkeypatch.setattr(process, "run_node_process", lambda *args: started.append(args) or 0)
    argv = ["node", "master", "--connect", "tcp:127.0.0.1:5760", "--period", "0.5", "--mission", "square",
            "--followers", "3", "--takeoff-alt", "15"]  # fmt: skip
    assert main(argv) == 0
    ((role, _, config),) = started
    assert isinstance(config, MasterConfig)
    assert role == "master" and config.mission.name == "square"
    assert dataclasses.replace(config, mission=None) == MasterConfig(period_s=0.5, takeoff_alt_m=15.0,
                                                                     expected_followers=3)  # fmt: skip
