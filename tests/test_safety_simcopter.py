"""Safety on the project's ArduCopter-like model (:class:`swarm_follow.sim.copter.SimCopter`).

The same rules as ``test_safety_separation`` but each copter is the embedded simulator's GUIDED velocity
controller: jerk-limited (PSC_JERK_XY 5 m/s³) and acceleration-limited (WPNAV_ACCEL 2.5 m/s²; 1 m/s²
vertically) shaping, i.e. what the follower node really commands. 10 Hz control, peers' fixes 0.1 s old.
Measured here: crossings keep ≥ 5 m, the floor holds within a few centimetres, the fence within its
margin.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from swarm_follow.core.geo import LocalFrame
from swarm_follow.core.safety import Peer, SafetyConfig, apply_safety
from swarm_follow.sim.copter import CopterMode, SimCopter

V_YAW = 0x09C7  # velocity + yaw
DT_S = 0.02
CTRL_EVERY = 5  # 10 Hz
ALT_M = 20.0
FRAME = LocalFrame(39.4825, -0.3465, 0.0)

Law = Callable[[int, float, np.ndarray], np.ndarray]
"""(copter index, time s, position NED m) → desired velocity NED m/s."""


class Swarm:
    """Copters taking off at ``starts`` (NED m in one shared frame) and flying GUIDED velocity commands."""

    def __init__(self, starts: list[tuple[float, float]], alt_m: float = ALT_M) -> None:
        self.offsets = [np.array([n, e, 0.0]) for n, e in starts]
        self.copters = []
        for i, (n, e) in enumerate(starts):
            lat, lon, _ = FRAME.to_geodetic(n, e, 0.0)
            c = SimCopter(lat, lon, 0.0, sysid=i + 1)
            c.step(DT_S)
            assert c.set_mode(CopterMode.GUIDED) and c.arm() and c.takeoff(alt_m)
            self.copters.append(c)
        for _ in range(round(15.0 / DT_S)):
            for c in self.copters:
                c.step(DT_S)

    def pos(self, i: int) -> np.ndarray:
        # each copter's NED is about its own origin; offsets of tens of metres: flat-earth exact to mm
        return self.offsets[i] + np.array(self.copters[i].pos)

    def vel(self, i: int) -> np.ndarray:
        return np.array(self.copters[i].vel)

    def fly(self, law: Law, duration_s: float, config: SafetyConfig, safety: bool = True) -> dict[str, float]:
        n = len(self.copters)
        prev: list[np.ndarray | None] = [None] * n
        seen: tuple[float, list[np.ndarray], list[np.ndarray]] | None = None
        fresh = seen
        min_distance_m, min_alt_m, max_radius_m = math.inf, math.inf, 0.0
        t_s = 0.0
        for step in range(round(duration_s / DT_S)):
            t_s = step * DT_S
            if step % CTRL_EVERY == 0:
                seen = fresh or (t_s, [self.pos(j) for j in range(n)], [self.vel(j) for j in range(n)])
                fresh = (t_s, [self.pos(j) for j in range(n)], [self.vel(j) for j in range(n)])  # next tick's
                for i, c in enumerate(self.copters):
                    cmd = law(i, t_s, self.pos(i))
                    if safety:
                        peers = [
                            Peer(j + 1, seen[1][j], seen[2][j], t_s - seen[0]) for j in range(n) if j != i
                        ]
                        result = apply_safety(
                            self.pos(i), self.vel(i), cmd, prev[i], peers, 0.1, config, own_sysid=i + 1
                        )
                        cmd = result.vel_ned_m_s
                    prev[i] = cmd
                    assert c.set_guided_target(V_YAW, None, tuple(cmd), (0.0, 0.0, 0.0), 0.0, 0.0)
            for c in self.copters:
                c.step(DT_S)
            points = [self.pos(i) for i in range(n)]
            for i in range(n):
                min_alt_m = min(min_alt_m, -points[i][2])
                max_radius_m = max(max_radius_m, math.hypot(points[i][0], points[i][1]))
                for j in range(i + 1, n):
                    min_distance_m = min(min_distance_m, float(np.linalg.norm(points[i] - points[j])))
        return {"min_distance_m": min_distance_m, "min_alt_m": min_alt_m, "max_radius_m": max_radius_m}


def goto_law(goals: list[tuple[float, float, float]], kp_1_s: float = 0.8, speed_m_s: float = 8.0) -> Law:
    def law(i: int, _t_s: float, pos: np.ndarray) -> np.ndarray:
        c = kp_1_s * (np.array(goals[i]) - pos)
        norm = float(np.linalg.norm(c))
        return c * (speed_m_s / norm) if norm > speed_m_s else c

    return law


def test_four_way_crossing_on_the_copter_model() -> None:
    starts = [(25.0 * math.cos(a), 25.0 * math.sin(a)) for a in np.arange(4) * math.pi / 2]
    goals = [(-n, -e, -ALT_M) for n, e in starts]
    swarm = Swarm(starts)
    out = swarm.fly(goto_law(goals), 35.0, SafetyConfig())
    print(f"\nSimCopter 4-way crossing: min distance {out['min_distance_m']:.2f} m")
    assert out["min_distance_m"] >= SafetyConfig().min_separation_m
    for i in range(4):
        assert np.linalg.norm(swarm.pos(i) - np.array(goals[i])) < 1.0


def test_head_on_swap_at_speed_on_the_copter_model() -> None:
    starts = [(0.0, -40.0), (0.0, 40.0)]
    goals = [(0.0, 40.0, -ALT_M), (0.0, -40.0, -ALT_M)]
    out = Swarm(starts).fly(goto_law(goals, kp_1_s=1.0, speed_m_s=12.0), 25.0, SafetyConfig())
    print(f"\nSimCopter head-on swap at 12 m/s: min distance {out['min_distance_m']:.2f} m")
    assert out["min_distance_m"] >= SafetyConfig().min_separation_m


def test_floor_and_fence_hold_on_the_copter_model() -> None:
    """The law dives to 2 m and flies outward at 12 m/s; the copter stops above the floor, inside the fence."""
    cfg = SafetyConfig(fence_radius_m=120.0, fence_max_alt_m=60.0, fence_margin_m=10.0)
    swarm = Swarm([(0.0, 0.0)])
    out = swarm.fly(goto_law([(400.0, 0.0, -2.0)], kp_1_s=1.0, speed_m_s=12.0), 30.0, cfg)
    print(
        f"\nSimCopter floor/fence: min altitude {out['min_alt_m']:.2f} m, max radius {out['max_radius_m']:.2f} m"
    )
    assert out["min_alt_m"] >= cfg.altitude_floor_m - 0.2
    assert out["max_radius_m"] <= cfg.fence_radius_m - 0.5 * cfg.fence_margin_m  # type: ignore[operator]
