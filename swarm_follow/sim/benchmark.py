"""How many vehicles one simulator process carries in real time: ``python -m swarm_follow.sim.benchmark``.

Starts ``python -m swarm_follow.sim --vehicles N`` as a child process and, from this process, connects one TCP
MAVLink client per vehicle that behaves like a follower node: asks for all streams at 4 Hz and
GLOBAL_POSITION_INT at 10 Hz, switches to GUIDED, arms, takes off, then sends a velocity + yaw target at
10 Hz. Over the measurement window it reports

* the real-time factor: simulated time advanced (from each vehicle's ``time_boot_ms``) over wall time, the
  worst vehicle (1.00 = keeping up);
* the GLOBAL_POSITION_INT rate each client received (10 Hz expected);
* the simulator process's CPU (``/proc/PID/stat`` utime + stime; 100 % = one core) and this client process's;
* the lateness of a bare 10 ms sleep loop in this process over the same window (the host's own pauses,
  a host that pauses processes now and then), so the figures can be judged against the machine.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import os
import socket
import sys
import time
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from swarm_follow.mavlink.connection import ByteStream, ConnectionClosed, StreamFile
from swarm_follow.mavlink.connstr import open_connection

M = mavlink2


@dataclass
class _Client:
    stream: ByteStream
    sysid: int
    mav: Any = field(init=False)
    boot_ms: list[tuple[float, int]] = field(default_factory=list)
    n_msgs: int = 0

    def __post_init__(self) -> None:
        self.mav = M.MAVLink(StreamFile(self.stream), srcSystem=255, srcComponent=190)

    async def read(self) -> None:
        parser = M.MAVLink(None)
        parser.robust_parsing = True
        loop = asyncio.get_running_loop()
        with contextlib.suppress(ConnectionClosed):
            while True:
                data = await self.stream.read()
                for msg in parser.parse_buffer(data) or []:
                    self.n_msgs += 1
                    if msg.get_type() == "GLOBAL_POSITION_INT":
                        self.boot_ms.append((loop.time(), msg.time_boot_ms))

    def command(self, cmd: int, *p: float) -> None:
        params = list(p) + [0.0] * (7 - len(p))
        self.mav.send(M.MAVLink_command_long_message(self.sysid, 1, cmd, 0, *params))


def _proc_cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _free_base_port(n: int) -> int:
    for base in range(20000, 60000, 1000):
        ok = True
        for i in range(n):
            with socket.socket() as s:
                try:
                    s.bind(("127.0.0.1", base + 10 * i))
                except OSError:
                    ok = False
                    break
        if ok:
            return base
    raise RuntimeError("no free port range")


async def bench(n: int, measure_s: float = 30.0, warmup_s: float = 10.0) -> dict[str, float]:
    base = _free_base_port(n)
    proc = await asyncio.create_subprocess_exec(
        sys.executable,
        "-P",  # this package, not a swarm_follow/ in the working directory
        "-m",
        "swarm_follow.sim",
        "--vehicles",
        str(n),
        "--base-port",
        str(base),
        "--ready-delay",
        "0",
        stdout=asyncio.subprocess.PIPE,
    )
    clients: list[_Client] = []
    tasks: list[asyncio.Task[None]] = []
    try:
        assert proc.stdout is not None
        for _ in range(n):
            await proc.stdout.readline()
        for i in range(n):
            stream = await open_connection(f"tcp:127.0.0.1:{base + 10 * i}")
            client = _Client(stream, i + 1)
            clients.append(client)
            tasks.append(asyncio.create_task(client.read()))
        for c in clients:
            c.mav.send(M.MAVLink_request_data_stream_message(c.sysid, 1, M.MAV_DATA_STREAM_ALL, 4, 1))
            c.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 100_000)
            c.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4)
            c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            c.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10)
        loop = asyncio.get_running_loop()
        lateness: list[float] = []

        async def sender(until_s: float) -> None:
            k = 0
            t0 = loop.time()
            while loop.time() < until_s:
                k += 1
                for c in clients:
                    c.mav.send(
                        M.MAVLink_set_position_target_global_int_message(
                            0, c.sysid, 1, 6, 0x09C7, 0, 0, 0.0, 2.0, 1.0, 0.0, 0, 0, 0, 0.5, 0.0
                        )
                    )
                await asyncio.sleep(max(0.0, t0 + 0.1 * k - loop.time()))

        async def sleeper(until_s: float) -> None:
            while loop.time() < until_s:
                t = loop.time()
                await asyncio.sleep(0.01)
                lateness.append(loop.time() - t - 0.01)

        await asyncio.sleep(warmup_s)
        t_start = loop.time()
        cpu_sim0, cpu_me0 = _proc_cpu_s(proc.pid), time.process_time()
        end = t_start + measure_s
        await asyncio.gather(sender(end), sleeper(end))
        wall = loop.time() - t_start
        cpu_sim, cpu_me = _proc_cpu_s(proc.pid) - cpu_sim0, time.process_time() - cpu_me0
        factors, rates = [], []
        for c in clients:
            window = [(t, b) for t, b in c.boot_ms if t >= t_start]
            if len(window) < 2:
                factors.append(0.0)
                rates.append(0.0)
                continue
            (ta, ba), (tb, bb) = window[0], window[-1]
            factors.append((bb - ba) / 1000.0 / (tb - ta))
            rates.append(len(window) / wall)
        lateness.sort()
        return {
            "vehicles": n,
            "realtime_factor_min": min(factors),
            "realtime_factor_median": sorted(factors)[len(factors) // 2],
            "gpi_rate_hz_min": min(rates),
            "sim_cpu_pct": 100.0 * cpu_sim / wall,
            "client_cpu_pct": 100.0 * cpu_me / wall,
            "sleep_late_p99_ms": 1000.0 * lateness[int(0.99 * (len(lateness) - 1))],
            "sleep_late_max_ms": 1000.0 * lateness[-1],
        }
    finally:
        for c in clients:
            c.stream.close()
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        if proc.returncode is None:
            proc.terminate()
            assert proc.stdout is not None
            tail = (await proc.stdout.read()).decode(errors="replace").strip().splitlines()
            await proc.wait()
            if tail:
                print(f"  [{n} vehicles] {tail[-1]}", flush=True)


def cpu_cost(n: int, sim_seconds: float = 30.0) -> float:
    """CPU seconds the simulator spends per simulated second for ``n`` vehicles with the same client load,
    measured in one process on the virtual clock (clients only drain bytes and replay pre-encoded commands,
    so almost all of the CPU is the simulator's). Independent of other load on the host."""
    from swarm_follow.sim.world import SimConfig, SimWorld
    from swarm_follow.vtime import run_virtual

    world = SimWorld(SimConfig(n_vehicles=n))

    async def main() -> float:
        runner = asyncio.create_task(world.run())
        streams = [world.connect(i) for i in range(n)]

        async def drain(stream: ByteStream) -> None:
            with contextlib.suppress(ConnectionClosed):
                while True:
                    await stream.read()

        drains = [asyncio.create_task(drain(s)) for s in streams]
        encoders = [M.MAVLink(None, srcSystem=255, srcComponent=190) for _ in range(n)]
        commands = []
        for i, (stream, enc) in enumerate(zip(streams, encoders, strict=True)):
            sysid = i + 1
            setup = [
                M.MAVLink_request_data_stream_message(sysid, 1, M.MAV_DATA_STREAM_ALL, 4, 1),
                M.MAVLink_command_long_message(
                    sysid, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 33, 100_000, 0, 0, 0, 0, 0
                ),
                M.MAVLink_command_long_message(sysid, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 4, 0, 0, 0, 0, 0),
                M.MAVLink_command_long_message(
                    sysid, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0
                ),
                M.MAVLink_command_long_message(sysid, 1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 10),
            ]
            for msg in setup:
                stream.write(msg.pack(enc))
            target = M.MAVLink_set_position_target_global_int_message(
                0, sysid, 1, 6, 0x09C7, 0, 0, 0.0, 2.0, 1.0, 0.0, 0, 0, 0, 0.5, 0.0
            )
            commands.append(target.pack(enc))
        await asyncio.sleep(10.0)
        cpu0 = time.process_time()
        loop = asyncio.get_running_loop()
        end = loop.time() + sim_seconds
        while loop.time() < end:
            for stream, packet in zip(streams, commands, strict=True):
                stream.write(packet)
            await asyncio.sleep(0.1)
        cpu = time.process_time() - cpu0
        runner.cancel()
        for d in drains:
            d.cancel()
        await asyncio.gather(runner, *drains, return_exceptions=True)
        return cpu / sim_seconds

    return run_virtual(main())


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m swarm_follow.sim.benchmark")
    parser.add_argument("--vehicles", type=int, nargs="+", default=[10, 25, 50, 75])
    parser.add_argument("--seconds", type=float, default=30.0, help="measurement window per run")
    parser.add_argument(
        "--warmup", type=float, default=10.0, help="seconds of take-off before each measurement window"
    )
    parser.add_argument("--cpu-only", action="store_true", help="only the in-process CPU cost per vehicle")
    args = parser.parse_args(argv)
    print(f"{'vehicles':>8}  CPU s per simulated s (in-process, virtual time)")
    for n in args.vehicles:
        cost = cpu_cost(n, min(args.seconds, 30.0))
        print(f"{n:>8}  {cost:.3f} = {100 * cost:.0f} % of one core at speedup 1", flush=True)
    if args.cpu_only:
        return 0
    with open("/proc/loadavg") as f:
        print(f"real time over TCP (load average now: {f.read().split()[0]})")
    print(
        f"{'vehicles':>8} {'RT factor':>9} {'GPI Hz':>7} {'sim CPU%':>8} {'client CPU%':>11} {'sleep p99/max ms':>17}"
    )
    for n in args.vehicles:
        r = asyncio.run(bench(n, args.seconds, args.warmup))
        print(
            f"{n:>8} {r['realtime_factor_min']:>9.3f} {r['gpi_rate_hz_min']:>7.1f} {r['sim_cpu_pct']:>8.1f}"
            f" {r['client_cpu_pct']:>11.1f} {r['sleep_late_p99_ms']:>8.1f}/{r['sleep_late_max_ms']:.1f}",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
