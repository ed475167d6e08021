"""Process faults in real time: the embedded simulator and the node processes, each its own process.

* a follower killed with SIGKILL leaves its copter hovering (GUID_TIMEOUT), the others unaffected, and a
  restarted follower (``--no-takeoff``) rejoins its slot;
* a killed master is a lost master: the followers hold, then land.
"""

from __future__ import annotations

import contextlib
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pandas as pd
import pytest
from pymavlink import mavutil

from tests.helpers import free_base_port, free_udp_port, processes_mentioning

SPEEDUP = 4.0
MISSION = (
    "time_s,vel_n_m_s,vel_e_m_s,vel_d_m_s,yaw_deg\n"
    "0,0,0,0,0\n2,0,0,0,0\n4,4,0,0,0\n80,4,0,0,0\n82,0,4,0,0\n150,0,4,0,0\n152,0,0,0,0\n154,0,0,0,0\n"
)


class Swarm:
    """One simulator process and the node processes of a 1-master, 2-follower linear formation."""

    def __init__(self, tmp_path: Path) -> None:
        self.tmp_path = tmp_path
        self.base_port = free_base_port(3)
        self.broadcast = f"127.255.255.255:{free_udp_port()}"
        self.mission = tmp_path / "mission.csv"
        self.mission.write_text(MISSION)
        self.procs: dict[str, subprocess.Popen[bytes]] = {}

    def _spawn(self, name: str, *args: str) -> subprocess.Popen[bytes]:
        log = (self.tmp_path / f"{name}.log").open("wb")
        proc = subprocess.Popen([sys.executable, "-m", "swarm_follow", *args], stdout=log, stderr=log)
        self.procs[name] = proc
        return proc

    def start_sim(self) -> None:
        # the ideal attitude (no heading wobble at corners): the bounds here are about faults, not the wobble
        sim = self._spawn("sim", "sim", "--vehicles", "3", "--ground-spacing", "10", "--base-port",
                          str(self.base_port), "--speedup", str(SPEEDUP), "--ready-delay", "1",
                          "--param", "SIM_YAW_TILT=0", "--param", "SIM_BODY_RATES=0")  # fmt: skip
        deadline = time.monotonic() + 30
        while (self.tmp_path / "sim.log").read_text().count("tcp:") < 3:
            assert sim.poll() is None and time.monotonic() < deadline, (self.tmp_path / "sim.log").read_text()
            time.sleep(0.2)

    def common(self, i: int) -> list[str]:
        return ["--connect", f"tcp:127.0.0.1:{self.base_port + 10 * i}", "--broadcast", self.broadcast,
                "--speedup", str(SPEEDUP)]  # fmt: skip

    def start_master(self) -> None:
        self._spawn("master", "node", "master", *self.common(0), "--mission", str(self.mission),
                    "--followers", "2", "--log-dir", str(self.tmp_path / "master"))  # fmt: skip

    def start_follower(self, i: int, *extra: str, name: str | None = None) -> subprocess.Popen[bytes]:
        slot = {1: 0, 2: 2}[i]  # linear, 3 UAVs: master in slot 1, followers left (0) and right (2)
        name = name or f"follower{i}"
        return self._spawn(name, "node", "follower", *self.common(i), "--slot", str(slot), "--uavs", "3",
                           "--lost-action-after", "3", "--log-dir", str(self.tmp_path / name), *extra)  # fmt: skip

    def log(self, name: str) -> pd.DataFrame:
        files = list((self.tmp_path / name).glob("follower_*.csv"))
        assert len(files) == 1, files
        return pd.read_csv(files[0])

    def wait_phase(self, name: str, phase: str, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with contextlib.suppress(AssertionError, pd.errors.EmptyDataError, KeyError):
                if (self.log(name)["phase"] == phase).any():
                    return
            time.sleep(0.5)
        raise AssertionError(
            f"{name} never reached phase {phase}: {(self.tmp_path / f'{name}.log').read_text()}"
        )

    def stop(self) -> None:
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        for proc in self.procs.values():
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


@pytest.fixture
def swarm(tmp_path: Path) -> Iterator[Swarm]:
    s = Swarm(tmp_path)
    s.start_sim()
    try:
        yield s
    finally:
        s.stop()
    assert processes_mentioning(str(tmp_path)) == []


def _speed_m_s(conn: mavutil.mavfile, sysid: int, timeout_s: float = 5.0) -> float:
    """The copter's latest ground speed: drain what is buffered, keep the newest sample."""
    speed: float | None = None
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = conn.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=0.3)
        if msg is None and speed is not None:
            return speed
        if msg is not None and msg.get_srcSystem() == sysid:
            speed = float((msg.vx**2 + msg.vy**2) ** 0.5 / 100.0)
    if speed is None:
        raise AssertionError("no telemetry")
    return speed


def test_killed_follower_hovers_and_a_restarted_one_rejoins(swarm: Swarm) -> None:
    swarm.start_master()
    swarm.start_follower(1)
    victim = swarm.start_follower(2)
    swarm.wait_phase("follower2", "following", 120)
    swarm.wait_phase("follower1", "following", 30)
    time.sleep(20 / SPEEDUP)  # into the mission: both move at 4 m/s
    victim.send_signal(signal.SIGKILL)
    victim.wait()
    # A second MAVLink client on the dead follower's copter: it stops within GUID_TIMEOUT + braking.
    watch = mavutil.mavlink_connection(f"tcp:127.0.0.1:{swarm.base_port + 20}", source_system=250)
    try:
        watch.wait_heartbeat(timeout=10)
        watch.mav.request_data_stream_send(3, 1, mavutil.mavlink.MAV_DATA_STREAM_ALL, 2, 1)
        time.sleep(8.0 / SPEEDUP)  # 8 s simulated: GUID_TIMEOUT (3 s) + the ArduCopter-like brake
        assert _speed_m_s(watch, 3) < 0.5
    finally:
        watch.close()
    assert swarm.procs["follower1"].poll() is None  # the other follower flies on
    swarm.start_follower(2, "--no-takeoff", name="follower2b")
    swarm.wait_phase("follower2b", "following", 60)
    for name in ("master", "follower1", "follower2b"):
        assert swarm.procs[name].wait(timeout=200) == 0, (swarm.tmp_path / f"{name}.log").read_text()[-3000:]
    rejoined = swarm.log("follower2b")
    assert rejoined["phase"].iloc[-1] == "landed"
    following = rejoined[rejoined["phase"] == "following"]
    assert following["belief_error_m"].iloc[-20:].max() < 3.0  # back in its slot before the landing


def test_killed_master_is_a_lost_master(swarm: Swarm) -> None:
    master = swarm._spawn("master", "node", "master", *swarm.common(0), "--mission", str(swarm.mission),
                          "--followers", "2")  # fmt: skip
    swarm.start_follower(1)
    swarm.start_follower(2)
    swarm.wait_phase("follower1", "following", 120)
    swarm.wait_phase("follower2", "following", 30)
    master.send_signal(signal.SIGKILL)
    master.wait()
    for name in ("follower1", "follower2"):
        assert swarm.procs[name].wait(timeout=120) == 0
        phases = list(dict.fromkeys(swarm.log(name)["phase"]))
        assert phases[-3:] == ["holding", "landing", "landed"], phases


SPOOFER = r"""
import random, socket, struct, sys, time
from swarm_follow import wire
port, seconds = int(sys.argv[1]), float(sys.argv[2])
rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
rx.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
rx.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
rx.bind(("0.0.0.0", port))
rx.settimeout(0.5)
tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
tx.setsockopt(socket.SOL_SOCKET, socket.SO_BROADCAST, 1)
rng, captured, sent, deadline = random.Random(3), [], 0, time.monotonic() + seconds
while time.monotonic() < deadline and sent < 20000:   # bounded in time and count
    try:
        data, _ = rx.recvfrom(2048)
    except TimeoutError:
        continue
    if len(data) != wire.TAGGED_PACKET_SIZE or data in captured or data[4] != 1:
        continue   # only the master's genuine (tagged) packets
    captured.append(data)
    # Forged: the master's sysid and a fresh sequence number, 200 m away, untagged and wrongly tagged.
    body = bytearray(data[:wire.PACKET_SIZE])
    struct.pack_into("<I", body, 8, struct.unpack_from("<I", body, 8)[0] + 3)
    struct.pack_into("<i", body, 24, struct.unpack_from("<i", body, 24)[0] + 18000)
    untagged = bytes(body[:3]) + b"\0" + bytes(body[4:])
    for packet in (untagged, bytes(body) + bytes(16), *([captured[-20]] if len(captured) > 20 else [])):
        tx.sendto(packet, ("127.255.255.255", port))
        sent += 1
print(sent, flush=True)
"""


def test_a_spoofing_process_on_the_port_never_moves_a_follower(swarm: Swarm) -> None:
    key_file = swarm.tmp_path / "swarm.key"
    key_file.write_text(bytes(range(32)).hex())
    key = ["--key-file", str(key_file)]
    swarm._spawn("master", "node", "master", *swarm.common(0), "--mission", str(swarm.mission),
                 "--followers", "2", "--log-dir", str(swarm.tmp_path / "master"), *key)  # fmt: skip
    swarm.start_follower(1, *key)
    swarm.start_follower(2, *key)
    swarm.wait_phase("follower1", "following", 120)
    swarm.wait_phase("follower2", "following", 30)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:  # both in their slots before the attack
        logs = [swarm.log(n) for n in ("follower1", "follower2")]
        if all(len(log) > 20 and log["belief_error_m"].iloc[-10:].max() < 3.0 for log in logs):
            break
        time.sleep(1.0)
    before = {n: len(swarm.log(n)) for n in ("follower1", "follower2")}
    port = swarm.broadcast.rsplit(":", 1)[1]
    spoofer = subprocess.run([sys.executable, "-c", SPOOFER, port, "8.0"], capture_output=True, text=True,
                             timeout=120)  # fmt: skip
    assert spoofer.returncode == 0, spoofer.stderr
    assert int(spoofer.stdout.split()[0]) > 100
    for name in ("follower1", "follower2"):
        during = swarm.log(name).iloc[before[name] :]
        assert during["packets_rejected"].iloc[-1] - during["packets_rejected"].iloc[0] > 100  # all refused
        following = during[during["phase"] == "following"]
        assert len(following) > 10  # (the mission may end while the spoofer runs: then it lands)
        # In its slot the whole time the spoofer ran: the forged master 200 m away never pulled it.
        assert following["belief_error_m"].max() < 5.0
