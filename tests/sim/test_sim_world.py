"""The world: layouts, configuration errors, the physics clock (speed-up, late ticks), TCP servers, the command."""

from __future__ import annotations

import asyncio
import io
import signal
import socket
import subprocess
import sys
import time

import pytest
from simgcs import M, SimGcs

from swarm_follow.mavlink.connection import StreamPairStream
from swarm_follow.sim import SimConfig, SimConfigError, SimWorld
from swarm_follow.sim.command import SimOptions, run_sim
from swarm_follow.vtime import run_virtual
from tests.helpers import free_base_port


def test_line_and_grid_layouts_rotate_with_the_home_heading() -> None:
    line = SimConfig(n_vehicles=3, spacing_m=5.0, home=(39.4825, -0.3465, 10.0, 90.0)).ground_offsets_m()
    assert line[0] == pytest.approx((0.0, 0.0))
    assert line[2] == pytest.approx((-10.0, 0.0), abs=1e-9)  # facing east, "right" is south
    grid = SimConfig(n_vehicles=5, layout="grid", spacing_m=4.0).ground_offsets_m()
    expected = [(0, 0), (0, 4), (0, 8), (-4, 0), (-4, 4)]
    assert [c for xy in grid for c in xy] == pytest.approx([c for xy in expected for c in xy])
    world = SimWorld(SimConfig(n_vehicles=3, spacing_m=5.0))
    t2 = world.truth(2)
    assert world.vehicles[2].sysid == 3
    assert world.frame.to_ned(t2.lat_deg, t2.lon_deg, t2.alt_m) == pytest.approx((0.0, 10.0, 0.0), abs=1e-4)
    assert world.world_ned(2) == pytest.approx((0.0, 10.0, 0.0))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n_vehicles": 0}, "n_vehicles"),
        ({"home": (91.0, 0.0, 10.0, 0.0)}, "lat"),
        ({"layout": "spiral"}, "layout"),
        ({"speedup": 0.0}, "speedup"),
        ({"physics_rate_hz": 1.0}, "physics_rate_hz"),
        ({"gps_noise_m": -1.0}, "gps_noise_m"),
        ({"params": {"NO_SUCH": 1.0}}, "unknown parameter"),
        ({"n_vehicles": 10, "sysid_base": 250}, "system ids"),
    ],
)
def test_bad_configuration_is_one_clear_error(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(SimConfigError, match=match):
        SimWorld(SimConfig(**kwargs))  # type: ignore[arg-type]


def test_speedup_runs_simulated_time_faster_than_the_loop() -> None:
    world = SimWorld(SimConfig(speedup=8.0))

    async def main() -> float:
        runner = asyncio.create_task(world.run())
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        await asyncio.sleep(5.0)
        runner.cancel()
        await asyncio.gather(runner, return_exceptions=True)
        return loop.time() - t0

    elapsed = run_virtual(main())
    assert world.time_s == pytest.approx(8.0 * elapsed, abs=0.05)
    assert world.vehicles[0].time_s == pytest.approx(world.time_s)


def test_late_ticks_are_stepped_in_physics_periods_and_long_stalls_dropped() -> None:
    world = SimWorld(SimConfig(physics_rate_hz=50.0, max_catchup_s=0.5))
    dts: list[float] = []
    step = world.step

    def recording_step(dt_s: float) -> None:
        dts.append(dt_s)
        step(dt_s)

    world.step = recording_step  # type: ignore[method-assign]

    async def main() -> None:
        runner = asyncio.create_task(world.run())
        await asyncio.sleep(0.3)
        time.sleep(0.3)  # the host pauses the process: a late tick
        await asyncio.sleep(0.3)
        time.sleep(1.2)  # a long stall: beyond max_catchup_s
        await asyncio.sleep(0.3)
        runner.cancel()
        await asyncio.gather(runner, return_exceptions=True)

    t0 = time.monotonic()
    asyncio.run(main())
    wall = time.monotonic() - t0
    assert max(dts) == pytest.approx(0.02)  # never one huge step
    assert world.dropped_s == pytest.approx(0.7, abs=0.15)
    assert world.time_s + world.dropped_s == pytest.approx(wall, abs=0.15)


async def test_tcp_servers_per_vehicle_with_several_clients_each() -> None:
    world = SimWorld(SimConfig(n_vehicles=2, speedup=4.0))
    base = free_base_port(2)
    ready = asyncio.Event()
    tasks = [asyncio.create_task(world.run()), asyncio.create_task(world.serve_tcp("127.0.0.1", base, ready))]
    try:
        await asyncio.wait_for(ready.wait(), 5.0)
        gcss = []
        for port in (base, base, base + 10):
            reader, writer = await asyncio.open_connection("127.0.0.1", port)
            gcss.append(SimGcs(StreamPairStream(reader, writer)))
        hbs = [await g.wait_for("HEARTBEAT") for g in gcss]
        assert [h.get_srcSystem() for h in hbs] == [1, 1, 2]
        gcss[0].request_streams(4)
        await asyncio.sleep(1.0)
        assert gcss[0].of_type("GLOBAL_POSITION_INT")
        assert not gcss[1].of_type("GLOBAL_POSITION_INT")  # stream rates are per connection
        assert await gcss[1].set_mode(4) == M.MAV_RESULT_ACCEPTED  # any client may command
        assert await gcss[2].set_mode(4, target=2) == M.MAV_RESULT_ACCEPTED
        assert [world.truth(i).mode for i in (0, 1)] == [4, 4]
        await gcss[1].close()
        await asyncio.sleep(0.3)
        assert len(world.endpoints[0]) == 1  # the closed client's endpoint is gone
        for g in (gcss[0], gcss[2]):
            await g.close()
    finally:
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
    assert all(not eps for eps in world.endpoints)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"home": "abc"}, "--home"),
        ({"home": "39,-0.3,10,0,5"}, "--home"),
        ({"vehicles": 0}, "n_vehicles"),
        ({"layout": "ring"}, "layout"),
        ({"speedup": -1.0}, "speedup"),
        ({"out": ["tcp:127.0.0.1:1"]}, "--out"),
        ({"out": ["nonsense"]}, "nonsense"),
        ({"wind": "5"}, "--wind"),
        ({"params": {"SIM_NOPE": 1.0}}, "SIM_NOPE"),
    ],
)
def test_run_sim_rejects_bad_input_with_one_line_and_code_2(kwargs: dict[str, object], message: str) -> None:
    out, err = io.StringIO(), io.StringIO()
    assert run_sim(SimOptions(**kwargs), stdout=out, stderr=err) == 2  # type: ignore[arg-type]
    lines = err.getvalue().strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0]


def test_python_m_sim_serves_streams_udpout_and_stops_cleanly_on_sigterm() -> None:
    base = free_base_port(2)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as udp:
        udp.bind(("127.0.0.1", 0))
        udp.settimeout(5.0)
        udp_port = udp.getsockname()[1]
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "swarm_follow.sim",
                "--vehicles",
                "2",
                "--base-port",
                str(base),
                "--out",
                f"udpout:127.0.0.1:{udp_port}",
                "--ready-delay",
                "0",
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            assert proc.stdout is not None
            lines = [proc.stdout.readline().strip() for _ in range(2)]
            assert lines == [
                f"vehicle 1 (sysid 1): tcp:127.0.0.1:{base}",
                f"vehicle 2 (sysid 2): tcp:127.0.0.1:{base + 10}",
            ]
            parser = M.MAVLink(None)
            sysids: set[int] = set()
            deadline = time.monotonic() + 5.0
            while len(sysids) < 2 and time.monotonic() < deadline:
                data, _ = udp.recvfrom(4096)
                sysids |= {
                    m.get_srcSystem() for m in parser.parse_buffer(data) or [] if m.get_type() == "HEARTBEAT"
                }
            assert sysids == {1, 2}
            with socket.create_connection(("127.0.0.1", base + 10), timeout=5.0) as tcp:
                data = tcp.recv(4096)
                assert any(m.get_type() == "HEARTBEAT" for m in M.MAVLink(None).parse_buffer(data) or [])
        finally:
            proc.send_signal(signal.SIGTERM)
            out, err = proc.communicate(timeout=10)
        assert proc.returncode == 0, err
        assert "simulator stopped" in out and "Traceback" not in err


def test_truth_recorder_samples_every_vehicle_at_10_hz_simulated_on_the_given_clock() -> None:
    world = SimWorld(SimConfig(n_vehicles=3, spacing_m=10.0))
    rows: list[dict[str, float]] = []
    host_s = [100.0]
    world.record_truth(lambda **row: rows.append(row), lambda: host_s[0])
    for _ in range(50):  # 1 s simulated at 50 Hz, the host clock advancing 2 s per simulated second
        host_s[0] += 0.04
        world.step(0.02)
    assert len(rows) == 3 * 11  # t = 0, 0.1, ..., 1.0 s, every vehicle
    assert [r["sysid"] for r in rows[:3]] == [1, 2, 3]
    assert rows[-1]["sim_time_s"] == pytest.approx(1.0)
    assert rows[-1]["t_s"] == pytest.approx(102.0)
    assert rows[-1]["east_m"] == pytest.approx(20.0)  # the world frame: vehicle 3 stands 20 m to the right
    assert rows[0]["alt_rel_m"] == 0.0 and rows[0]["landed"] == 1
