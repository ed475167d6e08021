"""The soak (slow, `make test-slow`): 5 followers, 30 minutes of simulated flight over a random mission
with 20 % packet loss, in virtual time. Zero separation violations (measured on the simulator's truth,
not on the nodes' beliefs), zero crashes, memory flat."""

from __future__ import annotations

import asyncio
import math
import os
import random
from pathlib import Path
from typing import Any

import pytest

from swarm_follow import transport
from swarm_follow.bench.faults import mission_separation_m
from swarm_follow.runner import RunSettings, fly_virtual

DURATION_S = 1800.0


MAX_YAW_RATE_DEG_S = 12.0
"""Heading turns the formation can fly: a 15 m slot swings at ω·r = 3.1 m/s, which with the master's 7 m/s
stays under the followers' 12 m/s cap. (At the copter's own 60 °/s the slots would need 15.7 m/s: a follower
then cuts across the circle, and the velocity-level separation cannot promise 5 m from a master that does
not avoid anyone; see the safety module's docstring.)"""


def random_mission(path: Path, duration_s: float, seed: int) -> None:
    """Legs of 15–60 s at 0–7 m/s in random directions, some with heading turns of up to 12 °/s."""
    rng = random.Random(seed)
    rows = ["time_s,vel_n_m_s,vel_e_m_s,vel_d_m_s,yaw_deg", "0,0,0,0,0", "2,0,0,0,0"]
    t_s, yaw_deg = 2.0, 0.0
    while t_s < duration_s:
        speed = rng.uniform(0.0, 7.0)
        track = rng.uniform(0.0, 2 * math.pi)
        leg_s = rng.uniform(15.0, 60.0)
        turn_deg = rng.uniform(-180.0, 180.0) * rng.choice([0.0, 0.0, 1.0])
        ramp_s = max(3.0, abs(turn_deg) / MAX_YAW_RATE_DEG_S)
        yaw_deg += turn_deg
        vn, ve = speed * math.cos(track), speed * math.sin(track)
        rows.append(f"{t_s + ramp_s:.1f},{vn:.3f},{ve:.3f},0,{yaw_deg:.2f}")
        t_s += max(leg_s, ramp_s + 1.0)
        rows.append(f"{t_s:.1f},{vn:.3f},{ve:.3f},0,{yaw_deg:.2f}")
    rows.append(f"{t_s + 3:.1f},0,0,0,{yaw_deg:.2f}")
    path.write_text("\n".join(rows) + "\n")


@pytest.mark.slow
@pytest.mark.timeout(3000)
def test_soak_five_followers_thirty_minutes_lossy(tmp_path: Path) -> None:
    mission = tmp_path / "soak.csv"
    random_mission(mission, DURATION_S, seed=11)
    samples: dict[str, Any] = {"min_distance_m": math.inf, "memory_mb": []}

    async def watch(world: Any, bus: transport.MemoryBus, nodes: dict[str, Any]) -> None:
        page_mb = os.sysconf("SC_PAGE_SIZE") / 1e6
        while True:
            await asyncio.sleep(0.5)
            separation_m = mission_separation_m(world, nodes)
            if separation_m is None:
                continue
            samples["min_distance_m"] = min(samples["min_distance_m"], separation_m)
            minute = int(asyncio.get_running_loop().time() // 60)
            if minute != samples.get("minute"):
                samples["minute"] = minute
                with open("/proc/self/statm") as statm:  # resident set size, in pages
                    samples["memory_mb"].append(int(statm.read().split()[1]) * page_mb)

    settings = RunSettings(
        followers=5, formation="circle", spacing_m=15.0, mission=str(mission), loss=0.2, seed=5
    )
    result = fly_virtual(settings, during=watch, keep_logs=False, max_sim_time_s=DURATION_S + 600.0)
    assert result.exit_codes == {"master": 0, **{str(k): 0 for k in range(2, 7)}}, result.exit_codes
    assert samples["min_distance_m"] >= settings.safety.min_separation_m, samples["min_distance_m"]
    memory = samples["memory_mb"]
    assert len(memory) >= 20
    # Flat: after the first ten minutes, the resident set grows by less than 20 MB over the next twenty.
    assert max(memory[10:]) - memory[10] < 20.0, memory
    for stats in result.follower_stats.values():
        assert stats.packets_accepted > 0
