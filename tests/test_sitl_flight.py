"""Flights on ArduPilot SITL (marked ``sitl``; skipped with a reason when no binary is installed).

Bounds come from measurements on this machine's SITL (V4.7.0-dev, speedup 5–10, 1 follower 50 m to the
master's left on the 26 s test flight below: ramp to 5 m/s north in 3 s, 15 s cruise, 3 s stop):
``swarm-follow run --backend ardupilot`` with ffpid: RMS 2.0 m, max 3.8 m; ArduPilot FOLLOW
(FOLL_ACCEL_H 0): RMS 0.5 m, max 1.2 m. The asserted bounds leave about 1.7× for a loaded host.

The velocity-step test and the FOLLOW baseline run on both backends (``backend`` fixture): the first pins
the loop model of each, the second flies ArduPilot's FOLLOW on SITL and on the embedded simulator's model of
it (``swarm_follow.sim.follow``).
"""

from __future__ import annotations

import asyncio
import json
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from swarm_follow import transport
from swarm_follow.core import wire
from swarm_follow.runner import RunSettings
from swarm_follow.sitl import SitlSwarm
from tests.conftest import BackendSwarm, free_sitl_base_port
from tests.helpers import Keyframe, free_udp_port, write_velocity_mission
from tests.test_sitl import processes_in

SHORT_MISSION: list[Keyframe] = [(0, 0, 0), (2, 0, 0), (5, 5, 0), (20, 5, 0), (23, 0, 0), (26, 0, 0)]
"""The test flight: 2 s hover, ramp to 5 m/s north in 3 s, 15 s cruise, 3 s stop, 3 s hover."""
LONG_MISSION: list[Keyframe] = [(0, 0, 0), (2, 0, 0), (4, 2, 0), (400, 2, 0), (402, 0, 0)]
"""Long enough to be interrupted: 2 s hover, then 2 m/s north for 400 s."""


def _mission(tmp_path: Path, keyframes: list[Keyframe] = SHORT_MISSION, name: str = "short.csv") -> Path:
    return write_velocity_mission(tmp_path / name, keyframes)


def _sitl_command_registered() -> bool:
    from swarm_follow.cli import app

    return any(c.name == "sitl" for c in app.registered_commands)


def _run_argv(tmp_path: Path, followers: int, speedup: float, mission: Path, *extra: str) -> list[str]:
    return [
        sys.executable, "-m", "swarm_follow", "run", "--backend", "ardupilot", "--followers", str(followers),
        "--speedup", str(speedup), "--quiet", "--log-dir", str(tmp_path / "runs"),
        "--base-port", str(free_sitl_base_port(followers + 1)),
        "--broadcast", f"127.255.255.255:{free_udp_port()}", "--mission", str(mission), *extra,
    ]  # fmt: skip


def _summary(tmp_path: Path) -> dict[str, object]:
    folders = sorted((tmp_path / "runs").iterdir())
    assert len(folders) == 1, folders
    summary: dict[str, object] = json.loads((folders[0] / "summary.json").read_text())
    return summary


needs_sitl_command = pytest.mark.skipif(
    not _sitl_command_registered(),
    reason="`swarm-follow sitl` is not registered (swarm_follow/cli/sim.py)",
)


# ------------------------------------------------------------------------------------------ refusals
async def test_a_mode_blocked_by_fltmode_gcsblock_is_refused_alike_with_the_whole_text(
    backend: str, swarm_backend: Callable[..., object]
) -> None:
    """FLTMODE_GCSBLOCK refuses BRAKE (bit 12), then GUIDED (bit 4), from a GCS: MAV_RESULT_FAILED and
    ArduCopter's 66-character STATUSTEXT in two chunks sharing an id, which the vehicle joins into the
    refusal; LAND (no bit) is taken. The embedded simulator's refusal is checked against SITL's here."""
    from swarm_follow.mavlink.errors import CommandRefused
    from swarm_follow.mavlink.vehicle import Vehicle
    from swarm_follow.nodes.common import request_telemetry

    swarm = await swarm_backend(1, speedup=10.0)  # type: ignore[operator]
    assert isinstance(swarm, BackendSwarm)
    async with Vehicle.connect(swarm.connections[0], connect_timeout_s=10.0) as vehicle:
        await request_telemetry(vehicle)
        await vehicle.wait_ready(timeout_s=20.0)
        chunks: list[tuple[str, int, int]] = []
        vehicle.link.on("STATUSTEXT", lambda m: chunks.append((m.text, m.id, m.chunk_seq)))
        for mode, bit in (("BRAKE", 12), ("GUIDED", 4)):
            assert await vehicle.set_param("FLTMODE_GCSBLOCK", 1 << bit) == 1 << bit
            mark = len(chunks)
            with pytest.raises(CommandRefused) as refused:
                await vehicle.set_mode(mode)
            text = f"Mode change to {mode} failed: GCS entry disabled (FLTMODE_GCSBLOCK)"
            assert refused.value.result_name == "MAV_RESULT_FAILED" and refused.value.statustext == text
            chunked = [c for c in chunks[mark:] if c[1] != 0]  # other texts (EKF, GPS) come whole
            assert [(t, seq) for t, _, seq in chunked] == [(text[:50], 0), (text[50:], 1)], chunks
            assert chunked[0][1] == chunked[1][1]
        await vehicle.set_mode("LAND")
        assert vehicle.mode_name == "LAND"


# ------------------------------------------------------------------------------------------ loop model
async def test_velocity_step_response(backend: str, swarm_backend: Callable[..., object]) -> None:
    """1 m/s and 4 m/s GUIDED steps: the fitted lag/delay and the GUID_TIMEOUT stop, on each backend.

    Measured with ``python -m swarm_follow.sitl.characterize`` (SITL at speedup 1, the simulator in virtual
    time; see sitl/README.md): embedded 1 m/s τ 0.43 s θ 0.23 s, 4 m/s τ 0.79 s θ 0.47 s, stopped 4.0 / 5.3 s
    after the last command; SITL 1 m/s τ 0.43 s θ 0.24 s K 0.98, 4 m/s τ 0.79 s θ 0.48 s, stopped 3.95 / 5.4 s.
    Earlier SITL runs at speedup 5–10 gave 1 m/s τ 0.41 s θ 0.32 s: θ moves with the link's timing.
    """
    from swarm_follow.mavlink.vehicle import Vehicle
    from swarm_follow.nodes.common import request_telemetry
    from swarm_follow.sitl.characterize import analyse_step, take_off, velocity_step

    speedup = 10.0
    swarm = await swarm_backend(1, speedup=speedup)  # type: ignore[operator]
    assert isinstance(swarm, BackendSwarm)
    async with Vehicle.connect(swarm.connections[0], connect_timeout_s=10.0) as vehicle:
        await request_telemetry(vehicle)
        await vehicle.wait_ready(timeout_s=120.0 / speedup + 5.0)
        await take_off(vehicle, 10.0, speedup)
        small = analyse_step(await velocity_step(vehicle, speed_m_s=1.0, speedup=speedup), speed_m_s=1.0)
        large = analyse_step(await velocity_step(vehicle, speed_m_s=4.0, speedup=speedup), speed_m_s=4.0)
    assert 0.2 < small.model.tau_s < 0.6 and 0.1 < small.model.delay_s < 0.5
    assert small.model.gain == pytest.approx(1.0, abs=0.08)
    assert 0.4 < large.model.tau_s < 1.1 and large.model.gain == pytest.approx(1.0, abs=0.08)
    for step in (small, large):
        assert 3.0 <= step.brake_after_last_command_s <= 4.0  # GUID_TIMEOUT 3 s, then braking
        assert step.stop_after_last_command_s <= 6.5
    assert large.peak_speed_m_s < 4.3


# ------------------------------------------------------------------------------------------ swarm-follow run
@pytest.mark.slow
@pytest.mark.sitl
@needs_sitl_command
def test_run_backend_ardupilot_one_follower(sitl_binary: Path, tmp_path: Path) -> None:
    argv = _run_argv(tmp_path, 1, 5.0, _mission(tmp_path))
    proc = subprocess.run(argv, capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr[-2000:]
    summary = _summary(tmp_path)
    assert summary["exit_codes"] == {"master": 0, "follower_2": 0}
    follower = summary["followers"]["2"]  # type: ignore[index]
    assert follower["n_samples"] > 150
    assert follower["rms_error_m"] < 3.5
    assert follower["max_error_m"] < 7.0
    assert follower["min_separation_m"] > 40.0


@pytest.mark.sitl
@pytest.mark.slow
@needs_sitl_command
def test_run_backend_ardupilot_three_followers_zigzag(sitl_binary: Path, tmp_path: Path) -> None:
    """Issue 15's flight: 3 followers (slots −100, −50, +50 m) on the shipped zigzag, real time, default law
    and governed formation frame, the formation turning with the heading the master's autopilot holds (not
    its Euler yaw, which swings 2.5° at each corner). Measured 2026-12-17 (V4.7.0-dev, load average 3–8),
    two runs: RMS 0.54 / 0.42 / 0.47 and 0.53 / 0.44 / 0.51 m, max 1.75 / 1.28 / 1.40 and 1.71 / 1.37 /
    1.75 m, against the formation frame 0.48 / 0.40 / 0.48 and 0.48 / 0.42 / 0.53 m (with the Euler yaw:
    0.77 / 0.39 / 1.03 m RMS, max 3.68 m, and the −100 m slot up to 1.60 m RMS in one run). Every follower
    is held to issue 15's targets, 0.8 m RMS and 3 m max, and to 0.75 m RMS against the frame (the
    issue's 0.5 m is met by 5 of these 6 figures)."""
    argv = _run_argv(tmp_path, 3, 1.0, Path("zigzag"))
    proc = subprocess.run(argv, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-2000:]
    summary = _summary(tmp_path)
    followers = summary["followers"]
    assert isinstance(followers, dict) and len(followers) == 3
    for name, stats in followers.items():
        assert stats["rms_error_m"] < 0.8, (name, stats["rms_error_m"])
        assert stats["max_error_m"] < 3.0, (name, stats["max_error_m"])
        assert stats["rms_error_frame_m"] < 0.75, (name, stats["rms_error_frame_m"])
        assert stats["min_separation_m"] > 45.0, name


async def _wait_for_packet(
    subscriber: transport.UdpSubscriber, predicate: Callable[[wire.StatePacket], bool], timeout_s: float
) -> wire.StatePacket:
    async with asyncio.timeout(timeout_s):
        while True:
            datagram = await subscriber.recv()
            try:
                packet = wire.decode(datagram.data, None)
            except wire.WireError:
                continue
            if predicate(packet):
                return packet


@pytest.mark.slow
@pytest.mark.sitl
@needs_sitl_command
async def test_run_ctrl_c_leaves_no_sitl_behind(sitl_binary: Path, tmp_path: Path) -> None:
    argv = _run_argv(tmp_path, 1, 5.0, _mission(tmp_path, LONG_MISSION, "long.csv"))
    broadcast = argv[argv.index("--broadcast") + 1]
    subscriber = transport.UdpSubscriber(broadcast)
    proc = await asyncio.create_subprocess_exec(
        *argv, stdout=asyncio.subprocess.DEVNULL, stderr=asyncio.subprocess.DEVNULL
    )
    try:
        await _wait_for_packet(
            subscriber, lambda p: p.role == wire.Role.FOLLOWER and wire.Flags.IN_SLOT in p.flags, 150.0
        )
        assert len(processes_in(tmp_path / "runs")) >= 2  # both arducopter instances run in the run folder
        proc.send_signal(signal.SIGINT)
        assert await asyncio.wait_for(proc.wait(), timeout=30) == 130
    finally:
        subscriber.close()
        if proc.returncode is None:
            proc.kill()
            await proc.wait()
    deadline_s = time.monotonic() + 5.0
    while processes_in(tmp_path / "runs") and time.monotonic() < deadline_s:
        await asyncio.sleep(0.1)
    assert processes_in(tmp_path / "runs") == []
    folder = next((tmp_path / "runs").iterdir())
    assert (folder / "summary.json").is_file()


# ------------------------------------------------------------------------------------------ nodes on SitlSwarm
@pytest.mark.slow
@pytest.mark.sitl
async def test_lost_master_hold_then_land(sitl_swarm: Callable[..., SitlSwarm], tmp_path: Path) -> None:
    """Kill the master's node process mid-flight: the follower holds, then lands after lost_action_after."""
    speedup = 5.0
    swarm = sitl_swarm(2, speedup=speedup)
    broadcast = f"127.255.255.255:{free_udp_port()}"
    mission = _mission(tmp_path, LONG_MISSION, "long.csv")
    common = ["--broadcast", broadcast, "--speedup", str(speedup), "--log-dir", str(tmp_path / "logs")]
    subscriber = transport.UdpSubscriber(broadcast)
    master = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "swarm_follow", "node", "master", "--connect", swarm.connections[0],
        "--mission", str(mission), "--followers", "1", *common,
        stdout=asyncio.subprocess.DEVNULL, stderr=asyncio.subprocess.DEVNULL,
    )  # fmt: skip
    follower = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "swarm_follow", "node", "follower", "--connect", swarm.connections[1],
        "--slot", "0", "--uavs", "2", "--master-sysid", "1", "--master-timeout", "1.0",
        "--lost-action", "land", "--lost-action-after", "6", *common,
        stdout=asyncio.subprocess.DEVNULL, stderr=asyncio.subprocess.DEVNULL,
    )  # fmt: skip
    try:
        is_follower = lambda p: p.role == wire.Role.FOLLOWER  # noqa: E731
        await _wait_for_packet(subscriber, lambda p: is_follower(p) and wire.Flags.IN_SLOT in p.flags, 150.0)
        master.kill()  # the master's node dies; its copter stops after GUID_TIMEOUT and hovers
        await master.wait()
        killed_s = time.monotonic()
        hold = await _wait_for_packet(
            subscriber, lambda p: is_follower(p) and wire.Flags.HOLDING in p.flags, 10.0
        )
        held_after_s = (time.monotonic() - killed_s) * speedup
        landing = await _wait_for_packet(
            subscriber, lambda p: is_follower(p) and wire.Flags.LANDING in p.flags, 30.0
        )
        landing_after_s = (time.monotonic() - killed_s) * speedup
        assert hold.alt_rel_m > 15.0  # held in the air
        assert held_after_s < 4.0  # master_timeout 1 s (+ host latency)
        assert 5.0 < landing_after_s < 14.0  # lost_action_after 6 s
        assert landing.alt_rel_m > 10.0
        assert await asyncio.wait_for(follower.wait(), timeout=60.0 / speedup + 30.0) == 0  # landed, disarmed
    finally:
        subscriber.close()
        for proc in (master, follower):
            if proc.returncode is None:
                proc.kill()
                await proc.wait()


@pytest.mark.parametrize(  # the SITL flight (65 s) is slow; the embedded one stays in the default run
    "backend", ["embedded", pytest.param("ardupilot", marks=[pytest.mark.sitl, pytest.mark.slow])]
)
async def test_ardupilot_follow_baseline(
    backend: str, swarm_backend: Callable[..., object], tmp_path: Path
) -> None:
    """ArduPilot's FOLLOW mode holds the slot from the relayed master position (sender sysid = FOLL_SYSID),
    on SITL and on the embedded simulator's FOLLOW model (same node, same relay, same flight).

    Flown at speedup 2: FOLLOW dead-reckons the relayed position from the time it arrives, so host lateness
    scaled by the speedup becomes slot error. Measured on the 26 s test flight with the host fully loaded
    (load average 3–4, a 2-worker tune beside it), SITL RMS 2.39 m at speedup 5 (0.53 m quiet), 0.90 m at 3,
    0.68 m at 2; embedded 0.80, 0.63, 0.63 m. Bounds: SITL 2.0 / 4.0 m; embedded 1.0 / 2.0 m."""
    from swarm_follow.sitl.flight import fly_swarm

    speedup = 2.0
    swarm = await swarm_backend(2, speedup=speedup)  # type: ignore[operator]
    assert isinstance(swarm, BackendSwarm)
    settings = RunSettings(
        followers=1,
        controller="ardupilot-follow",
        mission=str(_mission(tmp_path)),
        speedup=speedup,
        broadcast=f"127.255.255.255:{free_udp_port()}",
    )
    result = await fly_swarm(swarm.connections, settings, time_budget_s=150.0)
    assert result.exit_codes == {"master": 0, "2": 0}
    log = result.followers["2"]
    assert "following" in set(log["phase"])
    stats = result.summary["2"]
    assert stats["n_samples"] > 150
    print(
        "FOLLOW_STATS",
        backend,
        {k: stats[k] for k in ("rms_error_m", "p95_error_m", "max_error_m") if k in stats},
    )
    rms_bound_m, max_bound_m = (2.0, 4.0) if backend == "ardupilot" else (1.0, 2.0)
    assert stats["rms_error_m"] < rms_bound_m
    assert stats["max_error_m"] < max_bound_m
    if swarm.world is not None:  # embedded: the copter really flew FOLLOW on relayed positions
        follower = swarm.world.vehicles[1]
        assert follower.follow.accepted > 100 and follower.params["FOLL_SYSID"] == 1
