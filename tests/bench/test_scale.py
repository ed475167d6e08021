"""The scale runs' parsing: /proc readings, the CPU sampler, the checks, a synthetic run folder, the bare loop and a real node's start-up."""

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
from swarm_follow.bench.reference import (
    BACK_TO_BACK_RUNS,
    REFERENCE_CSV,
    machine_reference,
    summarize_reference,
)
from tests.helpers import free_base_port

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


def _write_proc_stat(root: Path, pid: int, *, uptime_s: float, cpu_s: float, start_s: float = 0.0) -> None:
    """A /proc with one process: ``cpu_s`` of user time, started ``start_s`` after boot, now ``uptime_s``."""
    tick = bench.scale._CLK_TCK
    (root / "uptime").write_text(f"{uptime_s:.2f} 0.00\n")
    (root / str(pid)).mkdir(exist_ok=True)
    fields = ["S", "1", str(pid), str(pid)] + ["0"] * 7 + [str(round(cpu_s * tick)), "0"] + ["0"] * 8
    fields[19] = str(round(start_s * tick))  # starttime: field 22 of stat, the 20th after the comm
    (root / str(pid) / "stat").write_text(f"{pid} (python) {' '.join(fields)} 0 0\n")


def test_cpu_sampler_steady_fraction_leaves_out_the_start_up(tmp_path: Path) -> None:
    # 2 s of CPU in the first 10 s of a 200 s life (start-up, take-off), then 1 % of a core
    sampler = bench.CpuSampler(proc_root=tmp_path)
    for age_s in range(10, 201, 10):
        _write_proc_stat(tmp_path, 7, uptime_s=100.0 + age_s, cpu_s=2.0 + 0.01 * (age_s - 10), start_s=100.0)
        sampler.sample("follower_2", 7)
    row = sampler.table().iloc[0]
    assert row["cpu_fraction"] == pytest.approx((2.0 + 1.9) / 200.0, abs=1e-3)
    assert row["cpu_fraction_steady"] == pytest.approx(0.01, abs=1e-3)
    lone = bench.CpuSampler(proc_root=tmp_path)
    lone.sample("follower_3", 7)
    assert math.isnan(lone.table()["cpu_fraction_steady"].iloc[0])  # one sample: no steady figure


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
        "machine_reference": "NOT EVALUATED",
    }
    assert checks["follower_cpu"].measured == pytest.approx(0.019)  # the worst run
    assert "over its life" in checks["follower_cpu"].detail  # a table without in-flight figures
    in_flight = {
        c.name: c
        for c in bench.scale_checks(
            _scale_table(cpu_follower_mean=0.03, cpu_follower_steady_mean=0.018).assign(
                cpu_follower_steady_mean=[0.012, 0.018]
            )
        )
    }
    assert in_flight["follower_cpu"].status == "PASS" and in_flight["follower_cpu"].measured == pytest.approx(
        0.018
    )
    assert "in flight" in in_flight["follower_cpu"].detail
    assert in_flight["follower_cpu_lifetime"].status == "MEASURED"
    assert in_flight["follower_cpu_lifetime"].measured == pytest.approx(0.03)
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
    timed = _scale_table().assign(reference_back_to_back_us=[52.0, 61.0], reference_paced_us=[104.0, 130.0])
    reference = {c.name: c for c in bench.scale_checks(timed)}["machine_reference"]
    assert reference.status == "MEASURED" and reference.measured == pytest.approx(130.0)
    assert reference.detail == "1 followers: 52 / 104 µs; 50 followers: 61 / 130 µs"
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
            "cpu_fraction_steady": [0.005, 0.025, 0.015, 0.07],
        }
    ).to_csv(d / bench.CPU_CSV, index=False)
    pd.DataFrame({"lateness_s": np.concatenate([np.zeros(5990), np.full(10, 0.1)])}).to_csv(
        d / bench.BASELINE_CSV, index=False
    )
    pd.DataFrame(
        {
            "kind": ["back_to_back"] * 3 + ["paced"] * 4,
            "cpu_us": [40.0, 50.0, 45.0, 90.0, 100.0, 110.0, 500.0],
        }
    ).to_csv(d / REFERENCE_CSV, index=False)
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
    assert out["cpu_follower_steady_mean"] == pytest.approx(0.015)
    assert out["cpu_follower_steady_max"] == pytest.approx(0.025)
    assert "p99 tick lateness 30.0 ms (not met" in line
    assert "CPU per follower 1.5 % in flight, 2.0 % over its life" in line
    assert out["reference_back_to_back_us"] == pytest.approx(45.0)
    assert out["reference_paced_us"] == pytest.approx(105.0)  # the median: one slow run does not move it
    assert out["reference_paced_factor"] == pytest.approx(105.0 / 45.0)
    assert "reference work 45 µs back to back, 105 µs at 10 Hz" in line


async def test_the_machine_reference_times_its_work_back_to_back_and_paced(tmp_path: Path) -> None:
    path = tmp_path / REFERENCE_CSV
    await machine_reference(0.35, path, period_s=0.05)
    table = pd.read_csv(path)
    counts = table["kind"].value_counts()
    assert counts["back_to_back"] == BACK_TO_BACK_RUNS and 5 <= counts["paced"] <= 8
    assert (table["cpu_us"] > 0.0).all()
    summary = summarize_reference(path)
    assert set(summary) == {"reference_back_to_back_us", "reference_paced_us", "reference_paced_factor"}


def test_a_reference_file_without_paced_rows_gives_only_the_back_to_back_figure(tmp_path: Path) -> None:
    path = tmp_path / REFERENCE_CSV
    path.write_text("kind,cpu_us\nback_to_back,40\nback_to_back,not a number\nback_to_back,60\n")
    assert summarize_reference(path) == {"reference_back_to_back_us": 50.0}


async def test_bare_sleep_loop_writes_its_lateness(tmp_path: Path) -> None:
    path = tmp_path / "baseline.csv"
    await bench.bare_sleep_lateness(0.3, path)
    values = pd.read_csv(path)["lateness_s"].to_numpy(float)
    assert 10 <= values.size <= 31 and np.all(values >= 0.0)
    await asyncio.sleep(0)


def test_scale_runs_refuse_an_unknown_backend_before_flying(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from swarm_follow.bench.run import run_bench

    assert run_bench(scale=True, scale_counts=[1], backend="gazebo", out_dir=tmp_path / "bench") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["bench: --backend must be embedded or ardupilot, got 'gazebo'"]
    assert not (tmp_path / "bench").exists()


def test_the_scale_table_names_its_backend() -> None:
    table = _scale_table().assign(backend=["embedded", "ardupilot"])
    text = bench.scale_markdown(table)
    assert "| followers | backend |" in text and "| 50 | ardupilot |" in text
    line = bench.format_scale_row(table.iloc[1].to_dict())
    assert "(ardupilot)" in line and "SITL launcher" in line and "simulator" not in line
    assert "simulator" in bench.format_scale_row(table.iloc[0].to_dict())


@pytest.mark.parametrize("backend", ["embedded", "ardupilot"])
def test_a_scale_run_flies_on_the_backend_asked_for(tmp_path: Path, backend: str) -> None:
    from swarm_follow.bench.scale import scale_settings

    settings = scale_settings(
        5, mission="upv_followme", controller="ffpid", estimator="kalman", period_s=0.1, out_dir=tmp_path, seed=0,
        backend=backend,
    )  # fmt: skip
    assert (settings.backend, settings.followers) == (backend, 5)
    assert settings.log_root == tmp_path / "scale_runs" and settings.broadcast.startswith("127.")
