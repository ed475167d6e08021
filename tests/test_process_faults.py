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

from tests.helpers import (
    Keyframe,
    free_base_port,
    free_udp_port,
    processes_mentioning,
    write_velocity_mission,
)

SPEEDUP = 4.0
MISSION: list[Keyframe] = [(0, 0, 0), (2, 0, 0), (4, 4, 0), (80, 4, 0), (82, 0, 4),
                           (150, 0, 4), (152, 0, 0), (154, 0, 0)]  # fmt: skip
"""2 s hover, 76 s north at 4 m/s, 68 s east at 4 m/s, stop."""


class Swarm:
    """One simulator process and the node processes of a 1-master, 2-follower linear formation."""

    def __init__(self, tmp_path: Path) -> None:
        self.tmp_path = tmp_path
        self.base_port = free_base_port(3)
        self.broadcast = f"127.255.255.255:{free_udp_port()}"
        self.mission = tmp_path / "mission.csv"
        write_velocity_mission(self.mission, MISSION)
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


@pytest.mark.slow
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


@pytest.mark.slow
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


SPOOF_SOCKETS = r"""
port, seconds = int(sys.argv[1]), float(sys.argv[2])
rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
rx.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
rx.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
rx.bind(("0.0.0.0", port))
rx.settimeout(0.5)
tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
tx.setsockopt(socket.SOL_SOCKET, socket.SO_BROADCAST, 1)
"""
"""The spoofers' sockets: ``rx`` hears the swarm's broadcast port beside the nodes, ``tx`` broadcasts."""

SPOOFER = (
    r"""
import random, socket, struct, sys, time
from swarm_follow.core import wire
"""
    + SPOOF_SOCKETS
    + r"""rng, captured, sent, deadline = random.Random(3), [], 0, time.monotonic() + seconds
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
)


@pytest.mark.slow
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


RECORDER = r"""
import socket, struct, sys, time
mode, port, path = sys.argv[1], int(sys.argv[2]), sys.argv[3]
if mode == "record":   # the master's genuine tagged packets (88 bytes, role byte 1) with their times
    seconds = float(sys.argv[4])
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    rx.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
    rx.bind(("0.0.0.0", port))
    rx.settimeout(0.2)
    out, start, deadline = [], time.monotonic(), time.monotonic() + seconds
    while time.monotonic() < deadline and len(out) < 5000:   # bounded in time and count
        try:
            data, _ = rx.recvfrom(2048)
        except TimeoutError:
            continue
        if len(data) == 88 and data[4] == 1:
            out.append(struct.pack("<dH", time.monotonic() - start, len(data)) + data)
    open(path, "wb").write(b"".join(out))
    print(len(out), flush=True)
else:                  # replay them at their original spacing
    blob, packets, at = open(path, "rb").read(), [], 0
    while at < len(blob):
        t, n = struct.unpack_from("<dH", blob, at)
        packets.append((t, blob[at + 10 : at + 10 + n]))
        at += 10 + n
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx.setsockopt(socket.SOL_SOCKET, socket.SO_BROADCAST, 1)
    start = time.monotonic()
    for t, data in packets:
        time.sleep(max(0.0, start + t - packets[0][0] - time.monotonic()))
        tx.sendto(data, ("127.255.255.255", port))
    print(len(packets), flush=True)
"""


@pytest.mark.slow
def test_replayed_master_packets_after_a_silence_never_move_a_follower_even_a_restarted_one(
    swarm: Swarm,
) -> None:
    """Row 1 of issue 16: the master falls silent, an attacker replays its own tagged packets from seconds
    earlier. Before the fix the follower took the first as a master restart and flew the stale track.
    Now neither the follower that held through the silence nor one restarted meanwhile (its replay memory
    persisted in the state folder) accepts one of them: the first holds and lands, the second hovers."""
    key_file = swarm.tmp_path / "swarm.key"
    key_file.write_text(bytes(range(32)).hex())
    key = ["--key-file", str(key_file)]
    master = swarm._spawn("master", "node", "master", *swarm.common(0), "--mission", str(swarm.mission),
                          "--followers", "2", *key)  # fmt: skip
    follower1 = swarm.start_follower(1, *key, "--lost-action-after", "60")
    swarm.start_follower(2, *key, "--lost-action-after", "60")
    swarm.wait_phase("follower1", "following", 120)
    swarm.wait_phase("follower2", "following", 30)
    port = swarm.broadcast.rsplit(":", 1)[1]
    recording = swarm.tmp_path / "recording.bin"
    recorder = subprocess.run([sys.executable, "-c", RECORDER, "record", port, str(recording), "2.5"],
                              capture_output=True, text=True, timeout=60)  # fmt: skip
    assert recorder.returncode == 0, recorder.stderr
    recorded = int(recorder.stdout.split()[0])
    assert recorded > 30  # 10 Hz for 2.5 s
    master.send_signal(signal.SIGKILL)  # the master falls silent
    follower1.send_signal(signal.SIGKILL)  # and follower 1 restarts: its memory is only the state folder
    master.wait(), follower1.wait()
    silent_from = {"follower2": len(swarm.log("follower2"))}
    swarm.start_follower(1, *key, "--no-takeoff", "--lost-action-after", "60", name="follower1b")
    swarm.wait_phase("follower1b", "waiting", 60)
    replay = subprocess.run([sys.executable, "-c", RECORDER, "replay", port, str(recording)],
                            capture_output=True, text=True, timeout=60)  # fmt: skip
    assert replay.returncode == 0, replay.stderr
    time.sleep(1.0)
    restarted = swarm.log("follower1b")
    assert restarted["packets_rejected"].iloc[-1] >= 0.9 * recorded  # every replayed packet refused
    assert (restarted["phase"] != "following").all()  # hovering, waiting for a real master
    assert swarm.procs["follower2"].wait(timeout=120) == 0
    after = swarm.log("follower2").iloc[silent_from["follower2"] :]
    phases = list(dict.fromkeys(after["phase"]))
    assert "following" not in phases[1:], phases  # (a row or two may predate the silence)
    assert phases[-3:] == ["holding", "landing", "landed"], phases
    assert after["packets_rejected"].iloc[-1] - after["packets_rejected"].iloc[0] >= 0.9 * recorded


FAR_SPOOFER = (
    r"""
import socket, struct, sys, time
"""
    + SPOOF_SOCKETS
    + r"""tx.bind(("0.0.0.0", 0))
own_port = tx.getsockname()[1]
sent, deadline = 0, time.monotonic() + seconds
while time.monotonic() < deadline and sent < 20000:   # bounded in time and count
    try:
        data, source = rx.recvfrom(2048)
    except TimeoutError:
        continue
    if len(data) != 72 or data[4] != 1 or source[1] == own_port:
        continue   # only the master's (untagged) packets, not our own forgeries
    # Forged: the master's sysid, the next seq (so the real one would be a duplicate), then lat 89.9°,
    # 500 m/s north, or 5 km north: each inside the wire's limits.
    seq = struct.unpack_from("<I", data, 8)[0] + 1
    for kind in range(3):
        body = bytearray(data)
        struct.pack_into("<I", body, 8, seq)
        if kind == 0:
            struct.pack_into("<i", body, 24, 899_000_000)
        elif kind == 1:
            struct.pack_into("<f", body, 36, 500.0)
        else:
            struct.pack_into("<i", body, 24, struct.unpack_from("<i", body, 24)[0] + 450_000)
        tx.sendto(bytes(body), ("127.255.255.255", port))
        sent += 1
print(sent, flush=True)
"""
)


def test_without_a_key_a_forged_master_far_away_is_refused_and_the_follower_holds(swarm: Swarm) -> None:
    """Row 3 of issue 16: unkeyed, master-role packets with the master's sysid, seq + 1 and lat 89.9° were
    accepted and the follower flew north at its speed cap. The plausibility gate refuses them (and the
    500 m/s and 5 km-jump variants); repeated refusals make the follower hold, then land."""
    swarm.start_master()
    swarm.start_follower(1)
    swarm.wait_phase("follower1", "following", 120)
    before = len(swarm.log("follower1"))
    port = swarm.broadcast.rsplit(":", 1)[1]
    spoofer = subprocess.run([sys.executable, "-c", FAR_SPOOFER, port, "4.0"], capture_output=True, text=True,
                             timeout=60)  # fmt: skip
    assert spoofer.returncode == 0, spoofer.stderr
    sent = int(spoofer.stdout.split()[0])
    assert sent > 60
    assert swarm.procs["follower1"].wait(timeout=120) == 0
    during = swarm.log("follower1").iloc[before:]
    assert during["packets_implausible"].iloc[-1] >= 0.9 * sent
    assert during["master_north_m"].abs().max() < 1000.0  # its belief of the master never left the area
    assert during["north_m"].max() - during["north_m"].iloc[0] < 200.0  # (the real mission: 4 m/s)
    phases = list(dict.fromkeys(during["phase"]))
    assert phases[-3:] == ["holding", "landing", "landed"], phases
    assert "repeated implausible master packets" in (swarm.tmp_path / "follower1.log").read_text()


TWIN = r"""
import socket, sys, time
from swarm_follow.core import wire
port, seconds, key = int(sys.argv[1]), float(sys.argv[2]), bytes.fromhex(open(sys.argv[3]).read())
tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
tx.setsockopt(socket.SOL_SOCKET, socket.SO_BROADCAST, 1)
sent, deadline = 0, time.monotonic() + seconds
while time.monotonic() < deadline and sent < 1000:   # bounded: 10 Hz
    sent += 1
    packet = wire.StatePacket(sysid=1, role=wire.Role.FOLLOWER, seq=sent, time_boot_ms=4_000_000_000 + sent,
                              utc_us=int(time.time() * 1e6) + 5_000_000, lat_e7=394825000, lon_e7=-3465000,
                              alt_rel_m=20.0, slot_index=9)
    tx.sendto(wire.encode(packet, key), ("127.255.255.255", port))
    time.sleep(0.1)
print(sent, flush=True)
"""


def test_a_key_holder_on_the_masters_sysid_locks_nobody_out_and_is_reported(swarm: Swarm) -> None:
    """Row 2 of issue 16: tagged follower-role packets with sysid 1, a newer vehicle clock (and a stamp 5 s
    ahead) made every real master packet fail as time_backwards; the follower held, then landed, and
    nothing reported the collision. Per-(sysid, role) state keeps the master flowing; it is reported."""
    key_file = swarm.tmp_path / "swarm.key"
    key_file.write_text(bytes(range(32)).hex())
    key = ["--key-file", str(key_file)]
    swarm._spawn("master", "node", "master", *swarm.common(0), "--mission", str(swarm.mission),
                 "--followers", "1", *key)  # fmt: skip
    swarm.start_follower(1, *key)
    swarm.wait_phase("follower1", "following", 120)
    before = len(swarm.log("follower1"))
    port = swarm.broadcast.rsplit(":", 1)[1]
    twin = subprocess.run([sys.executable, "-c", TWIN, port, "5.0", str(key_file)], capture_output=True,
                          text=True, timeout=60)  # fmt: skip
    assert twin.returncode == 0, twin.stderr
    assert int(twin.stdout.split()[0]) > 30
    during = swarm.log("follower1").iloc[before:]
    assert during["sysid_collisions"].iloc[-1] == 1
    assert (during["phase"] == "following").all(), list(dict.fromkeys(during["phase"]))
    assert during["master_age_s"].max() < 1.0  # the real master's packets kept coming through
    assert "sysid collision: sysid 1" in (swarm.tmp_path / "follower1.log").read_text()
