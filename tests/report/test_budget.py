"""The error budget (swarm_follow.report.budget, `swarm-follow report --budget`) on a real virtual-time run folder."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pandas as pd
import pytest
from typer.testing import CliRunner

from swarm_follow import missions, runlog, runner
from swarm_follow.cli import app, main
from swarm_follow.report import budget


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("budget")
    mission = missions.write_pilot_track(
        root / "leg.csv", [0, 6, 20, 26, 32], [(0, 0, 0), (4, 0, 0), (4, 0, 0), (0, 4, 0), (0, 0, 0)], [0] * 5
    )
    settings = runner.RunSettings(followers=1, mission=str(mission), log_root=root / "runs", live=False)
    assert runner.run_virtual_swarm(settings) == 0
    (folder,) = (root / "runs").iterdir()
    return folder


def test_the_budget_of_a_clean_run_puts_the_error_where_it_is(run_dir: Path) -> None:
    (b,) = budget.run_budget(run_dir).values()
    summary = json.loads((run_dir / runlog.SUMMARY_JSON).read_text())
    (s,) = summary["followers"].values()
    # The total is the summary's horizontal error (while following).
    assert b["total_rms_m"] == pytest.approx(s["rms_error_h_m"], rel=0.15)
    # In virtual time the follower believes the master within decimetres (0.13 m), at no time shift.
    assert b["belief_rms_m"] < 0.25 and abs(b["belief_best_shift_s"]) <= 0.05
    # The copter follows its command with the loop's lag (model: τ 0.42 s + θ 0.27 s), not instantly.
    assert 0.2 <= b["velocity_best_lag_s"] <= 1.0
    assert b["velocity_tracking_rms_at_best_lag_m_s"] < b["velocity_tracking_rms_m_s"]


def test_a_late_belief_shows_as_a_time_shift(run_dir: Path, tmp_path: Path) -> None:
    """Delay the follower's believed master by 0.3 s in its log: the budget finds the shift."""
    run = runlog.load_run(run_dir)
    ((name, df),) = run.followers.items()
    late = df.copy()
    for col in ("master_north_m", "master_east_m"):
        late[col] = pd.Series(df[col].to_numpy()).shift(3).to_numpy()  # 3 ticks of 0.1 s
    run = runner.common_frame(run)
    assert run.master is not None
    interval = run.mission_interval_s()
    assert interval is not None
    b = budget.follower_budget(
        run.master,
        runner.common_frame(runlog.Run(run_dir, run.master, {name: late})).followers[name],
        *interval,
    )
    assert b["belief_best_shift_s"] == pytest.approx(-0.3, abs=0.06)
    assert b["belief_rms_at_best_shift_m"] < 0.5 * b["belief_rms_m"]


def test_report_budget_prints_one_row_per_follower_and_writes_json(run_dir: Path) -> None:
    result = CliRunner().invoke(app, ["report", "--budget", str(run_dir)])
    assert result.exit_code == 0, result.output
    assert "total RMS m" in result.output and len(result.output.strip().splitlines()) == 3
    written = json.loads((run_dir / budget.BUDGET_JSON).read_text())
    assert set(written) == {"2"} and math.isfinite(written["2"]["feed_forward_rms_m_s"])


def test_report_budget_of_a_folder_without_logs_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["report", "--budget", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "no master.csv" in err and len(err.strip().splitlines()) == 1
