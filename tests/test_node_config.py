"""A node's config file (``node master|follower --config``): what ``swarm-follow run`` writes for each node
process reads back as the same config, and the command refuses a file that does not hold one."""

from __future__ import annotations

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
