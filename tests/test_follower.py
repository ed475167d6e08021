"""The follower node under the in-memory transport, in virtual time: the real master and follower nodes
against the embedded simulator, with outages, forged, replayed, duplicated, reordered and garbage packets."""

from __future__ import annotations

import asyncio
import itertools
import random
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from swarm_follow import transport
from swarm_follow.core import wire
from swarm_follow.core.safety import SafetyConfig
from swarm_follow.runner import RunSettings, VirtualResult, fly_virtual
from swarm_follow.sim.copter import IDEAL_ATTITUDE


@pytest.fixture(scope="module")
def short_mission(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """25 s north at 5 m/s, then 5 s east: a short flight with one direction change."""
    path = tmp_path_factory.mktemp("missions") / "short.csv"
    path.write_text(
        "time_s,vel_n_m_s,vel_e_m_s,vel_d_m_s,yaw_deg\n"
        "0,0,0,0,0\n1,0,0,0,0\n3,5,0,0,0\n20,5,0,0,0\n22,0,5,0,0\n27,0,5,0,0\n28,0,0,0,0\n30,0,0,0,0\n"
    )
    return path


def _fly(mission: Path, **kwargs: Any) -> VirtualResult:
    """A flight with the ideal attitude (the error bounds here test packet handling, not the heading's
    wobble at corners) unless ``sim_params`` says otherwise."""
    during = kwargs.pop("during", None)
    bus = kwargs.pop("bus", None)
    kwargs.setdefault("sim_params", dict(IDEAL_ATTITUDE))
    settings = RunSettings(followers=1, mission=str(mission), **kwargs)
    return fly_virtual(settings, during=during, bus=bus, max_sim_time_s=400.0)


async def _wait_following(nodes: dict[str, Any], name: str = "2") -> Any:
    while name not in nodes or nodes[name].phase != "following":
        await asyncio.sleep(0.5)
    return nodes[name]


def _phases(df: pd.DataFrame) -> list[str]:
    """The distinct phases in order of appearance (runs collapsed)."""
    out: list[str] = []
    for phase in df["phase"]:
        if not out or out[-1] != phase:
            out.append(phase)
    return out


@pytest.fixture(scope="module")
def plain_flight(short_mission: Path) -> VirtualResult:
    """The short mission flown with nothing in the way (read, never changed, by the tests that use it)."""
    return _fly(short_mission)


def test_follows_and_lands(plain_flight: VirtualResult) -> None:
    result = plain_flight
    assert result.exit_codes == {"master": 0, "2": 0}
    assert result.summary["2"]["rms_error_m"] < 1.0, result.summary
    df = result.followers["2"]
    assert _phases(df)[-4:] == ["following", "to_landing_slot", "landing", "landed"]
    assert df["alt_rel_m"].iloc[-1] < 0.5
    # Landed at its landing slot: the 50 m slot to the master's left shrunk to the 8 m landing spacing.
    master = result.master
    frame_ref = (float(master["lat_deg"].iloc[0]), float(master["lon_deg"].iloc[0]))
    from swarm_follow.core.geo import LocalFrame

    frame = LocalFrame(*frame_ref, 0.0)
    m_n, m_e, _ = frame.to_ned(float(master["lat_deg"].iloc[-1]), float(master["lon_deg"].iloc[-1]), 0.0)
    f_n, f_e, _ = frame.to_ned(float(df["lat_deg"].iloc[-1]), float(df["lon_deg"].iloc[-1]), 0.0)
    assert f_n - m_n == pytest.approx(0.0, abs=2.0)
    assert f_e - m_e == pytest.approx(-8.0, abs=2.0)


def test_a_master_refused_brake_after_its_mission_lands_at_once_and_the_swarm_with_it(
    short_mission: Path, caplog: pytest.LogCaptureFixture
) -> None:
    """FLTMODE_GCSBLOCK with BRAKE's bit: the master's post-mission BRAKE is refused (as it can also go
    unconfirmed on a loaded link). It logs why, skips the hover and lands; the flight ends as usual."""
    caplog.set_level("WARNING", logger="swarm_follow")
    result = _fly(short_mission, sim_params={**IDEAL_ATTITUDE, "FLTMODE_GCSBLOCK": 1 << 12})
    assert result.exit_codes == {"master": 0, "2": 0}
    assert _phases(result.master) == ["takeoff", "formation", "mission", "hover", "landing", "landed"]
    hover = result.master[result.master["phase"] == "hover"]
    assert hover["t_s"].max() - hover["t_s"].min() < 0.5  # no settle_s hover
    refused = [r.getMessage() for r in caplog.records if "BRAKE after the mission failed" in r.getMessage()]
    assert len(refused) == 1 and "GCS entry disabled (FLTMODE_GCSBLOCK)" in refused[0], refused  # 2 chunks
    assert result.master["alt_rel_m"].iloc[-1] < 0.5 and result.followers["2"]["alt_rel_m"].iloc[-1] < 0.5
    assert _phases(result.followers["2"])[-3:] == ["to_landing_slot", "landing", "landed"]


@pytest.mark.parametrize("brake_refused", [False, True], ids=["brake", "brake_refused"])
def test_a_gust_out_of_the_fence_brakes_then_returns_home_or_returns_at_once_when_brake_is_refused(
    short_mission: Path, caplog: pytest.LogCaptureFixture, brake_refused: bool
) -> None:
    """An 80 m fence about home; a 21 m/s gust, outward once the mission is under way, carries the follower
    past it. It brakes for 2 s, then RTLs; with BRAKE refused (FLTMODE_GCSBLOCK), it RTLs at once."""

    async def gust(world: Any, bus: transport.MemoryBus, nodes: dict[str, Any]) -> None:
        while "master" not in nodes or nodes["master"].phase != "mission":
            await asyncio.sleep(0.1)
        while np.hypot(world.truth(1).north_m, world.truth(1).east_m) < 60.0:
            await asyncio.sleep(0.1)
        world.vehicles[1].wind_ned_m_s = (15.0, -15.0, 0.0)
        await asyncio.sleep(6.0)
        world.vehicles[1].wind_ned_m_s = (0.0, 0.0, 0.0)

    caplog.set_level("WARNING", logger="swarm_follow")
    blocked = {"FLTMODE_GCSBLOCK": 1 << 12} if brake_refused else {}
    result = _fly(short_mission, during=gust, sim_params={**IDEAL_ATTITUDE, **blocked},
                  safety=SafetyConfig(fence_radius_m=80.0))  # fmt: skip
    assert result.exit_codes == {"master": 0, "2": 0}
    df = result.followers["2"]
    distance_m = np.hypot(df["north_m"], df["east_m"])
    assert distance_m.max() > 85.0 and distance_m.iloc[-1] < 15.0 and df["alt_rel_m"].iloc[-1] < 0.5  # home
    messages = [r.getMessage() for r in caplog.records if r.name == "swarm_follow.follower"]
    assert messages[0] == "follower 2 outside the fence: braking, then RTL", messages
    if brake_refused:
        assert _phases(df) == ["following", "landing", "landed"]
        assert len(messages) == 2 and "BRAKE failed" in messages[1] and "RTL at once" in messages[1], messages
    else:
        assert _phases(df) == ["following", "fence_breach", "landing", "landed"]
        breach = df[df["phase"] == "fence_breach"]
        assert 1.9 <= breach["t_s"].max() - breach["t_s"].min() <= 2.2 and len(messages) == 1, messages


def test_short_outage_holds_then_resumes_smoothly(short_mission: Path) -> None:
    async def outage(world: Any, bus: transport.MemoryBus, nodes: dict[str, Any]) -> None:
        await _wait_following(nodes)
        await asyncio.sleep(5.0)
        bus.silence(asyncio.get_running_loop().time(), 3.0)

    result = _fly(short_mission, during=outage)
    df = result.followers["2"]
    phases = _phases(df)
    assert "holding" in phases
    assert phases.index("holding") < len(phases) - 1 and phases[phases.index("holding") + 1] == "following"
    assert "landing" not in phases[: phases.index("holding") + 2]  # no lost action for a 3 s outage
    holding = df[df["phase"] == "holding"]
    speed = np.hypot(holding["cmd_vel_n_m_s"], holding["cmd_vel_e_m_s"]).to_numpy()
    # Holding never flies toward the stale slot: the command only decreases (braking toward zero).
    assert np.all(np.diff(speed) <= 1e-6), speed
    assert speed[-1] < 0.5
    # The resume is blended: no command jump larger than the 5 m/s² acceleration cap allows.
    cmd = df[["cmd_vel_n_m_s", "cmd_vel_e_m_s"]].to_numpy()
    jumps = np.linalg.norm(np.diff(cmd, axis=0), axis=1)
    assert np.nanmax(jumps) <= 5.0 * 0.1 + 1e-6
    assert result.exit_codes["2"] == 0


def test_long_outage_lands_after_lost_action_delay(short_mission: Path) -> None:
    times: dict[str, float] = {}

    async def outage(world: Any, bus: transport.MemoryBus, nodes: dict[str, Any]) -> None:
        await _wait_following(nodes)
        times["silence_s"] = asyncio.get_running_loop().time()
        bus.silence(times["silence_s"], 1000.0)

    result = _fly(short_mission, during=outage, lost_action_after_s=3.0)
    df = result.followers["2"]
    phases = _phases(df)
    assert phases[-3:] == ["holding", "landing", "landed"]
    landing_start_s = float(df[df["phase"] == "landing"]["tick_s"].iloc[0])
    timeout_s = RunSettings().effective_master_timeout_s
    # Hold after the master timeout, land lost_action_after_s later (± one 0.1 s control tick).
    assert landing_start_s - times["silence_s"] == pytest.approx(timeout_s + 3.0, abs=0.25)
    assert result.exit_codes["2"] == 0
    assert df["alt_rel_m"].iloc[-1] < 0.5


def test_forged_replayed_and_garbage_packets_never_move_the_follower(short_mission: Path) -> None:
    counts = {"forged": 0, "replayed": 0, "garbage": 0}

    async def attacker(world: Any, bus: transport.MemoryBus, nodes: dict[str, Any]) -> None:
        follower = await _wait_following(nodes)
        sniffer = bus.subscriber()
        spoofer = bus.publisher()
        rng = random.Random(7)
        captured: list[bytes] = []
        for _ in range(3000):  # bounded: about 60 s of traffic
            if follower.phase not in ("following", "holding"):
                return  # it is landing: nobody listens any more
            datagram = await sniffer.recv()
            try:
                packet = wire.decode(datagram.data)
            except wire.WireError:
                continue  # our own garbage
            if packet.role == wire.Role.MASTER and packet.sysid == 1 and datagram.data not in captured:
                captured.append(datagram.data)
                # A forged master 200 m away under another sysid; the follower locked onto sysid 1.
                forged = wire.StatePacket(**{**packet.__dict__, "sysid": 9, "lat_e7": packet.lat_e7 + 18000})
                spoofer.publish(wire.encode(forged))
                counts["forged"] += 1
                if len(captured) > 20:  # replay a packet from 2 s ago
                    spoofer.publish(captured[-20])
                    counts["replayed"] += 1
                spoofer.publish(rng.randbytes(rng.choice([0, 5, 72, 88, 200])))
                counts["garbage"] += 1

    result = _fly(short_mission, during=attacker)
    stats = result.follower_stats["2"]
    assert counts["forged"] > 100 and counts["replayed"] > 100
    assert stats.reject_reasons.get("other master", 0) >= counts["forged"] * 0.9
    replay_rejections = sum(stats.reject_reasons.get(k, 0) for k in ("replay", "out_of_order", "duplicate"))
    assert replay_rejections >= counts["replayed"] * 0.9
    assert stats.reject_reasons.get("invalid packet", 0) > counts["garbage"] * 0.5
    assert result.summary["2"]["rms_error_m"] < 1.0
    assert result.exit_codes["2"] == 0


def test_its_own_packets_echoed_replayed_or_forged_are_never_a_peer(
    short_mission: Path, plain_flight: VirtualResult
) -> None:
    """A broadcast reaches its sender: the follower hears each of its own packets back (dropped before
    decoding), and here also old copies of them and forged ones under its sysid 25 m off its position."""
    sent = {"replayed": 0, "forged": 0}
    peers_seen: set[int] = set()

    async def echo(world: Any, bus: transport.MemoryBus, nodes: dict[str, Any]) -> None:
        follower = await _wait_following(nodes)
        sniffer = bus.subscriber()
        spoofer = bus.publisher()
        own: list[bytes] = []
        spoofed: set[bytes] = set()
        for _ in range(2000):  # bounded: about 60 s of traffic
            if follower.phase not in ("following", "holding"):
                return
            datagram = await sniffer.recv()
            peers_seen.update(follower.peers)
            packet = wire.decode(datagram.data)
            if packet.role != wire.Role.FOLLOWER or packet.sysid != 2 or datagram.data in own:
                continue
            if datagram.data in spoofed:  # its own forgery, heard back
                continue
            own.append(datagram.data)
            if len(own) > 10:
                spoofer.publish(own[-10])  # a copy from a second ago
                sent["replayed"] += 1
            forged = wire.StatePacket(
                **{**packet.__dict__, "lat_e7": packet.lat_e7 + 2250, "seq": packet.seq + 5}
            )
            spoofed.add(wire.encode(forged))
            spoofer.publish(wire.encode(forged))
            sent["forged"] += 1

    result = _fly(short_mission, during=echo)
    assert sent["replayed"] > 50 and sent["forged"] > 50
    assert peers_seen == set()  # 1 follower: nobody but itself, which never counts
    assert result.exit_codes["2"] == 0
    # and nothing it did changed: every command is the one of the same flight without the copies
    plain = plain_flight
    columns = ["cmd_vel_n_m_s", "cmd_vel_e_m_s", "cmd_vel_d_m_s", "safety_state", "nearest_vehicle_m"]
    pd.testing.assert_frame_equal(result.followers["2"][columns], plain.followers["2"][columns])


def test_a_follower_reads_its_packets_at_its_ticks_each_at_its_arrival_time(short_mission: Path) -> None:
    """Once its control ticks run, a follower reads the broadcast once per tick, so no datagram wakes it in
    between: what it has heard of the master changes only across a tick, and a packet counts from when it
    arrived (37 ms after the master sent it), not from the tick that read it."""
    arrivals_s: set[float] = set()
    samples: list[tuple[int, float | None]] = []

    async def watch(world: Any, bus: transport.MemoryBus, nodes: dict[str, Any]) -> None:
        follower = await _wait_following(nodes)
        sniffer = bus.subscriber()

        async def sniff() -> None:
            async for datagram in sniffer:
                if wire.decode(datagram.data).role == wire.Role.MASTER:
                    arrivals_s.add(datagram.recv_time_s)

        sniffing = asyncio.create_task(sniff())
        for _ in range(300):  # 3.9 s, several samples per tick
            samples.append((follower.stats.ticks, follower.last_valid_s))
            await asyncio.sleep(0.013)
        sniffing.cancel()

    _fly(short_mission, bus=transport.MemoryBus(latency_s=0.037), during=watch)
    changes = [(a, b) for a, b in itertools.pairwise(samples) if a[1] != b[1]]
    assert len(changes) > 30
    assert all(after[0] > before[0] for before, after in changes)  # only across a tick
    heard = {last for _, last in samples[20:]}  # what arrived since the sniffer listens
    assert heard <= arrivals_s and len(heard) > 30


def test_duplicated_and_reordered_packets(short_mission: Path) -> None:
    bus = transport.MemoryBus(duplicate=0.2, reorder=0.2, jitter_s=0.05, seed=3)
    result = _fly(short_mission, bus=bus)
    stats = result.follower_stats["2"]
    assert sum(stats.reject_reasons.values()) > 50  # the duplicates and the late ones
    assert result.summary["2"]["rms_error_m"] < 1.5
    assert result.exit_codes["2"] == 0


def test_master_flies_a_waypoint_mission_in_auto(tmp_path: Path) -> None:
    from swarm_follow import missions

    mission = missions.load_mission("upv_square")
    assert isinstance(mission, missions.WaypointMission)
    result = fly_virtual(RunSettings(followers=1, mission="upv_square"), max_sim_time_s=400.0)
    assert result.exit_codes == {"master": 0, "2": 0}
    flown = result.master[result.master["phase"] == "mission"]
    # The square's corners are ~100 m apart: the master really went round it in AUTO.
    assert flown["north_m"].max() - flown["north_m"].min() > 80.0
    assert flown["east_m"].max() - flown["east_m"].min() > 80.0
    assert result.followers["2"]["phase"].iloc[-1] == "landed"


def test_with_a_key_forged_untagged_wrongly_tagged_and_replayed_packets_are_rejected(
    short_mission: Path,
) -> None:
    key = bytes(range(16))
    counts = {"untagged": 0, "wrong_key": 0, "replayed": 0}

    async def attacker(world: Any, bus: transport.MemoryBus, nodes: dict[str, Any]) -> None:
        follower = await _wait_following(nodes)
        sniffer, spoofer = bus.subscriber(), bus.publisher()
        captured: list[bytes] = []
        for _ in range(3000):  # bounded: about 60 s of traffic
            if follower.phase not in ("following", "holding"):
                return
            datagram = await sniffer.recv()
            try:
                packet = wire.decode(datagram.data, key)
            except wire.WireError:
                continue  # ours
            if packet.role != wire.Role.MASTER or datagram.data in captured:
                continue
            captured.append(datagram.data)
            # The real master's sysid, moved 200 m: untagged, then tagged with the wrong key.
            forged = wire.StatePacket(
                **{**packet.__dict__, "lat_e7": packet.lat_e7 + 18000, "seq": packet.seq + 5}
            )
            spoofer.publish(wire.encode(forged))
            spoofer.publish(wire.encode(forged, bytes(16)))
            counts["untagged"] += 1
            counts["wrong_key"] += 1
            if len(captured) > 20:
                spoofer.publish(captured[-20])  # a genuine tagged packet from 2 s ago
                counts["replayed"] += 1

    result = _fly(short_mission, during=attacker, key=key)
    stats = result.follower_stats["2"]
    assert counts["untagged"] > 100 and counts["replayed"] > 100
    assert stats.reject_reasons.get("invalid packet", 0) >= 0.9 * (counts["untagged"] + counts["wrong_key"])
    replays = sum(stats.reject_reasons.get(k, 0) for k in ("replay", "out_of_order", "duplicate"))
    assert replays >= 0.9 * counts["replayed"]
    assert result.summary["2"]["rms_error_m"] < 1.0
    assert result.exit_codes["2"] == 0


def test_followers_report_how_they_hear_the_master(short_mission: Path) -> None:
    heard: list[wire.StatePacket] = []

    async def listen(world: Any, bus: transport.MemoryBus, nodes: dict[str, Any]) -> None:
        follower = await _wait_following(nodes)
        await asyncio.sleep(8.0)  # a full 5 s window of the 10 Hz master
        sniffer = bus.subscriber()
        while follower.phase in ("following", "holding") and len(heard) < 50:
            packet = wire.decode((await sniffer.recv()).data)
            if packet.role == wire.Role.FOLLOWER:
                heard.append(packet)

    result = _fly(short_mission, bus=transport.MemoryBus(loss=0.3, seed=4), during=listen)
    assert result.exit_codes["2"] == 0
    assert len(heard) >= 10
    # The master sends 10 Hz; this follower misses 30 % of it (the bus drops per packet and subscriber).
    assert all(5 <= p.rx_rate_hz <= 9 for p in heard), [p.rx_rate_hz for p in heard]
    assert all(15 <= p.rx_loss_pct <= 45 for p in heard), [p.rx_loss_pct for p in heard]


def test_a_second_vehicle_with_the_masters_sysid_locks_nobody_out_and_is_reported(
    short_mission: Path,
) -> None:
    """Row 2 of issue 16: a key holder (or a second copter left on MAV_SYSID 1) sends follower-role packets
    with the master's sysid and a far newer vehicle clock. Per-(sysid, role) state keeps the master flowing;
    the collision is counted, logged in every row after it and in the summary."""
    key = bytes(range(16))
    sent = [0]

    async def twin(world: Any, bus: transport.MemoryBus, nodes: dict[str, Any]) -> None:
        follower = await _wait_following(nodes)
        publisher = bus.publisher()
        for seq in range(1, 400):  # bounded: 40 s at 10 Hz
            if follower.phase not in ("following", "holding"):
                return
            packet = wire.StatePacket(
                sysid=1, role=wire.Role.FOLLOWER, seq=seq, time_boot_ms=4_000_000_000 + seq,
                utc_us=nodes["2"].io.node_freshness().clock_us() + 5_000_000, lat_e7=394825000, lon_e7=-3465000,
                alt_rel_m=20.0, slot_index=7,
            )  # fmt: skip
            publisher.publish(wire.encode(packet, key))
            sent[0] += 1
            await asyncio.sleep(0.1)

    result = _fly(short_mission, during=twin, key=key)
    assert sent[0] > 100
    stats = result.follower_stats["2"]
    assert stats.sysid_collisions == [1]
    assert stats.reject_reasons.get("time_backwards", 0) == 0
    assert result.summary["2"]["sysid_collisions"] == 1
    assert result.summary["2"]["rms_error_m"] < 1.0  # it kept following the real master
    assert _phases(result.followers["2"])[-4:] == ["following", "to_landing_slot", "landing", "landed"]


def _corner_rates(master: pd.DataFrame) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(heading_deg, Euler yaw_deg, logged heading rate, the heading's central difference) around the
    mission's corner, the angles as changes from the mission's start."""
    m = master[master["phase"] == "mission"].drop_duplicates("time_boot_ms")
    t_s = m["time_boot_ms"].to_numpy(float) / 1000.0
    heading = np.unwrap(m["heading_rad"].to_numpy(float))
    yaw = np.unwrap(m["euler_yaw_rad"].to_numpy(float))
    derivative = (heading[2:] - heading[:-2]) / (t_s[2:] - t_s[:-2])
    logged = m["heading_rate_rad_s"].to_numpy(float)[1:-1]
    return np.degrees(heading - heading[0]), np.degrees(yaw - yaw[0]), logged, derivative


def test_master_publishes_the_heading_it_holds_not_its_euler_yaw(short_mission: Path) -> None:
    """At the corner the master's Euler yaw (ATTITUDE.yaw) swings as SITL's does, rolled and pitched at once,
    while the heading its autopilot holds stays still: that heading, and its rate (not ATTITUDE.yawspeed,
    up to ~0.1 rad/s off), is what it logs and broadcasts. With the exact readout (``IDEAL_ATTITUDE``) its
    rate is exactly zero."""
    result = _fly(short_mission, sim_params={})  # the default: SITL's attitude effects on
    heading_deg, yaw_deg, logged, derivative = _corner_rates(result.master)
    assert np.ptp(yaw_deg) > 0.8  # the nose did swing
    # (the rate from the simulator's body rates, themselves per-step differences of its angles: within 0.005)
    assert np.ptp(heading_deg) < 0.01 and np.max(np.abs(logged)) < 0.005
    assert np.max(np.abs(logged - derivative)) < 0.005
    believed = result.followers["2"]["master_heading_rate_rad_s"].to_numpy(float)
    assert np.nanmax(np.abs(believed)) < 0.005  # so the slots do not swing with the nose
    ideal = _fly(short_mission, sim_params=dict(IDEAL_ATTITUDE))
    heading_deg, yaw_deg, logged, _ = _corner_rates(ideal.master)
    assert np.ptp(heading_deg) < 1e-6 and np.all(np.abs(logged) < 1e-9)  # yawspeed is ḣ itself there


def test_simulator_parameters_are_checked() -> None:
    with pytest.raises(ValueError, match="unknown simulator parameter 'SIM_NOPE'"):
        RunSettings(sim_params={"SIM_NOPE": 1}).validate()
    with pytest.raises(ValueError, match="embedded backend only"):
        RunSettings(backend="ardupilot", sim_params={"SIM_YAW_TILT": 0}).validate()
    with pytest.raises(ValueError, match="unknown simulator parameter"):
        RunSettings(sim_params={"sim_yaw_tilt": 0}).validate()  # names as ArduPilot spells them
    RunSettings(sim_params={"SIM_YAW_TILT": 0, "WPNAV_ACCEL": 300.0}).validate()


def test_a_follower_node_that_raises_dies_alone_and_the_truth_covers_its_copter(short_mission: Path) -> None:
    """Issue 16 item 6 in virtual time: follower 3's node raises mid-mission; the flight goes on without it
    (exit code 1 for it, its death in ``nodes_died`` and the summary), and the separation keeps covering
    its braked, hovering copter to the end of the mission from the world's truth."""

    async def kill_follower_3(world: Any, bus: Any, nodes: dict[str, Any]) -> None:
        node = await _wait_following(nodes, "3")
        while nodes["master"].phase != "mission":
            await asyncio.sleep(0.5)
        await asyncio.sleep(5.0)

        def broken(*_: Any, **__: Any) -> None:
            raise RuntimeError("injected fault")

        node.record_tick = broken

    settings = RunSettings(followers=2, mission=str(short_mission), sim_params=dict(IDEAL_ATTITUDE))
    result = fly_virtual(settings, during=kill_follower_3, max_sim_time_s=400.0)
    assert result.exit_codes == {"master": 0, "2": 0, "3": 1}
    died = result.nodes_died["follower_3"]
    assert died["exit_code"] == 1 and "RuntimeError: injected fault" in died["error"]
    dead, alive = result.summary["3"], result.summary["2"]
    assert dead["node_died"] == died and "node_died" not in alive
    log_end_s = float(result.followers["3"]["t_s"].max())
    assert dead["mission_start_s"] < log_end_s < dead["mission_end_s"] - 10.0
    assert log_end_s < dead["separation_truth_from_t_s"] < log_end_s + 0.2
    assert dead["separation_end_t_s"] > dead["mission_end_s"] - 0.2
    assert alive["separation_truth_from_t_s"] is None
