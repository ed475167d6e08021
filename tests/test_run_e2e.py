"""End to end: `swarm-follow run` on the embedded simulator, one process per drone, over real TCP and UDP."""

from __future__ import annotations

import asyncio
import collections
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pandas as pd
import pytest

from tests.helpers import free_base_port, free_udp_port, processes_mentioning, write_velocity_mission

# Bound on each follower's RMS slot error for the default law (ffpid + kalman, period 0.1 s, 50 m linear).
# Measured here at speedup 5: 0.86–0.89 m (virtual time, no scheduling noise: 0.64 m). The bound leaves
# room for a loaded 2-core CI machine (scheduling jitter at 5x is 5x larger in simulated time) while still
# failing for the thesis' v3 PID (23 m RMS on a similar flight on ArduPilot SITL) or a follower that never arrives.
RMS_BOUND_M = 2.5


def _run_args(tmp_path: Path, followers: int) -> list[str]:
    base_port = free_base_port(followers + 1)
    return [
        sys.executable,
        "-m",
        "swarm_follow",
        "run",
        "--formation",
        "linear",
        "--followers",
        str(followers),
        "--speedup",
        "5",
        "--quiet",
        "--log-dir",
        str(tmp_path),
        "--base-port",
        str(base_port),
        "--broadcast",
        f"127.255.255.255:{free_udp_port()}",
    ]


def _run_folder(tmp_path: Path) -> Path:
    folders = [p for p in tmp_path.iterdir() if p.is_dir()]
    assert len(folders) == 1, folders
    return folders[0]


def _signal_mid_run(
    args: list[str], target: Callable[[int], int | None], sig: signal.Signals, what: str
) -> tuple[int, str, str]:
    """Start ``args`` (a ``swarm-follow run``); poll ``target(run's pid)`` once a second for up to 120 s
    until it names the process to send ``sig``; then the run's exit code, stdout and stderr."""
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        pid: int | None = None
        while time.monotonic() < deadline and pid is None:
            time.sleep(1.0)
            pid = target(proc.pid)
        assert pid is not None, what
        os.kill(pid, sig)
        out, err = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return proc.returncode, out, err


def _tlog_rates_hz(path: Path, sysid: int) -> dict[str, float]:
    """Messages a second from vehicle ``sysid`` in a tlog, by type, over the time from its first to its last."""
    from pymavlink import mavutil

    tlog = mavutil.mavlink_connection(str(path))
    counts: collections.Counter[str] = collections.Counter()
    stamps: list[float] = []
    while (msg := tlog.recv_match()) is not None:
        if msg.get_srcSystem() == sysid:
            counts[msg.get_type()] += 1
            stamps.append(msg._timestamp)
    span_s = stamps[-1] - stamps[0]
    return {name: n / span_s for name, n in counts.items()}


@pytest.mark.slow
def test_run_linear_two_followers(tmp_path: Path) -> None:
    proc = subprocess.run(_run_args(tmp_path, 2), capture_output=True, text=True, timeout=400)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    folder = _run_folder(tmp_path)
    summary = json.loads((folder / "summary.json").read_text())
    assert set(summary["followers"]) == {"2", "3"}
    for name, stats in summary["followers"].items():
        assert stats["rms_error_m"] < RMS_BOUND_M, (name, stats)
        assert stats["min_separation_m"] > 40.0, (name, stats)  # 50 m slots, never closer than 40 m
    assert summary["exit_codes"] == {"master": 0, "follower_2": 0, "follower_3": 0}
    # Landed: each node exits 0 only once its copter has disarmed; the logs end on the ground.
    for log in ["master.csv", "follower_2.csv", "follower_3.csv"]:
        df = pd.read_csv(folder / log)
        assert df["alt_rel_m"].iloc[-1] < 1.0, log
        assert df["alt_rel_m"].max() > 15.0, log
    # The rest of the run folder: the thesis' CSV per follower, a .tlog per vehicle, the processes' logs.
    for name in ("2", "3"):
        header = (folder / f"thesis_{name}.csv").read_text().splitlines()[0]
        assert header.startswith("Tiempo;Distancia;Error;Master_track")
    for log in ("master", "follower_2", "follower_3"):
        assert (folder / f"{log}.tlog").stat().st_size > 10_000
        assert (folder / "logs" / f"{log}.log").exists()
    # Each node got what it asked its autopilot for, and nothing else: position at 20 Hz on the master and at
    # the control rate (10 Hz) on a follower, none of the stream groups' messages nobody reads.
    speedup = float(summary["settings"]["speedup"])  # the tlogs are stamped in wall time
    for log, sysid, position_hz in (("master", 1, 20.0), ("follower_2", 2, 10.0), ("follower_3", 3, 10.0)):
        rates = {name: hz / speedup for name, hz in _tlog_rates_hz(folder / f"{log}.tlog", sysid).items()}
        assert rates["GLOBAL_POSITION_INT"] == pytest.approx(position_hz, rel=0.1), log
        assert rates["ATTITUDE"] == pytest.approx(position_hz, rel=0.1), log
        assert rates["SYS_STATUS"] == pytest.approx(2.0, rel=0.1), log
        assert not {"LOCAL_POSITION_NED", "VFR_HUD", "MISSION_CURRENT"} & set(rates), log
    assert processes_mentioning(str(tmp_path)) == []
    assert "RMS" in proc.stdout


def test_ctrl_c_brakes_every_follower_and_leaves_nothing(tmp_path: Path) -> None:
    def following(run_pid: int) -> int | None:
        logs = list(tmp_path.glob("*/follower_*.csv"))
        phases = [pd.read_csv(p)["phase"].astype(str) for p in logs if p.stat().st_size > 200]
        return run_pid if len(phases) == 2 and all((ph == "following").any() for ph in phases) else None

    code, out, err = _signal_mid_run(
        _run_args(tmp_path, 2), following, signal.SIGINT, "followers never started following"
    )
    assert code == 130, out + err
    folder = _run_folder(tmp_path)
    for name in ("follower_2", "follower_3"):
        text = (folder / "logs" / f"{name}.log").read_text()
        assert "braking" in text, text[-2000:]
    assert processes_mentioning(str(tmp_path)) == []


def _command_lines() -> list[tuple[int, list[str]]]:
    """(pid, argv) of every process readable in /proc (no truncation, unlike ``ps`` into a pipe)."""
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                out.append((int(entry.name), (entry / "cmdline").read_bytes().decode().split("\0")))
            except OSError:
                continue
    return out


def test_a_follower_node_that_dies_is_marked_in_the_summary(tmp_path: Path) -> None:
    """Issue 16 row 10: a follower killed mid-run was listed with ordinary-looking metrics, and the separation
    figures stopped covering its still-hovering copter (item 6: now continued from the simulator's truth)."""
    mission = write_velocity_mission(
        tmp_path / "short.csv", [(0, 0, 0), (2, 0, 0), (4, 3, 0), (20, 3, 0), (22, 0, 0), (24, 0, 0)]
    )
    runs = tmp_path / "runs"
    args = [*_run_args(runs, 2), "--mission", str(mission)]
    base_port = int(args[args.index("--base-port") + 1])
    connect = f"tcp:127.0.0.1:{base_port + 20}"

    def follower_3_mid_flight(_run_pid: int) -> int | None:
        # Killed once its own log (as flushed: a killed node loses the rows it had not flushed) reaches a
        # second into the master's mission: mid-flight.
        logs = list(runs.glob("*/follower_3.csv"))
        masters = list(runs.glob("*/master.csv"))
        if not (logs and masters and logs[0].stat().st_size > 200):
            return None
        master = pd.read_csv(masters[0])
        mission_t_s = master.loc[master["phase"] == "mission", "t_s"]
        follower = pd.read_csv(logs[0])
        if len(mission_t_s) and follower["t_s"].max() > mission_t_s.min() + 1.0:
            return next(pid for pid, argv in _command_lines() if connect in argv and "follower" in argv)
        return None

    code, out, err = _signal_mid_run(
        args, follower_3_mid_flight, signal.SIGKILL, "follower 3 never started following"
    )
    assert code == 1, out + err
    folder = _run_folder(runs)
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["nodes_died"]["follower_3"]["exit_code"] == -9
    assert summary["followers"]["3"]["node_died"]["after_s"] > 0
    assert "node_died" not in summary["followers"]["2"]
    (row,) = [line for line in out.splitlines() if line.split()[:1] == ["3"]]
    assert "NODE DIED (exit -9)" in row
    assert "min sep covers its copter (simulator truth) to the end of the run" in row
    assert "node follower_3 died (exit -9)" in err
    # Issue 16 item 6: the separation keeps covering the dead follower's copter, from the simulator's truth.
    assert summary["truth_log"] == "truth.csv"
    truth = pd.read_csv(folder / "truth.csv")
    assert set(truth["sysid"]) == {1, 2, 3}
    dead, alive = summary["followers"]["3"], summary["followers"]["2"]
    log_end_s = float(pd.read_csv(folder / "follower_3.csv")["t_s"].max())
    assert dead["mission_start_s"] < log_end_s < dead["mission_end_s"] - 2.0  # it died mid-mission
    assert log_end_s < dead["separation_truth_from_t_s"] < log_end_s + 0.5  # the truth takes over there
    assert dead["separation_end_t_s"] > dead["mission_end_s"] - 0.5  # ... and carries it to the end
    after = truth[
        (truth["sysid"] == 3) & (truth["t_s"] > log_end_s) & (truth["t_s"] <= dead["mission_end_s"])
    ]
    assert len(after) > 10 and after["alt_rel_m"].min() > 10.0  # its copter hovered on, airborne
    assert alive["separation_truth_from_t_s"] is None  # a live follower's own log covers the phase
    assert alive["separation_end_t_s"] > alive["mission_end_s"] - 0.5


def test_node_processes_run_the_runners_package_not_a_swarm_follow_folder_in_the_working_directory(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A run started from a directory holding another checkout must not start its nodes from that checkout
    (``python -m`` puts the working directory first on sys.path; the runner passes ``-P``)."""
    from swarm_follow.runner import RealtimeRun, RunSettings

    decoy = tmp_path / "checkout"
    (decoy / "swarm_follow").mkdir(parents=True)
    (decoy / "swarm_follow" / "__init__.py").write_text("")
    (decoy / "swarm_follow" / "__main__.py").write_text("import sys\nprint('decoy')\nsys.exit(99)\n")
    monkeypatch.chdir(decoy)
    run = RealtimeRun(RunSettings(log_root=tmp_path / "runs"))

    async def spawn_help() -> tuple[int, bytes]:
        child = await run._spawn("probe", ["--help"], stdout_pipe=True)
        out, _ = await child.process.communicate()
        return child.process.returncode or 0, out

    code, out = asyncio.run(spawn_help())
    assert code == 0 and b"decoy" not in out and b"Usage" in out
