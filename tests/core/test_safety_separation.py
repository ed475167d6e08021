"""Separation in closed loop: crossing slots, head-on, roundabouts, rotations, a master flying through.

Each copter is a first-order velocity lag (τ) with an acceleration limit (ArduCopter's WPNAV_ACCEL 2.5
m/s²), integrated at 50 Hz; every copter runs a P + feed-forward slot law and :func:`apply_safety` at
10 Hz, seeing the others through packets published every tick and delivered ``latency_s`` late (so a
peer's fix is 0.1–0.3 s old, as on the radio). The claim under test: the minimum distance between any two
copters stays ≥ ``min_separation_m`` (5 m). The correction stops an approach at the hold distance
``min_separation_m + separation_margin_m`` (6 m) on a velocity level; the copter's lag and acceleration
limit carry it past that point a little, and the 1 m margin is the tolerance that absorbs it (the
measured minima are printed with ``-s``). Without the safety layer the same scenarios collide, and with
it every copter still reaches its slot (no deadlock).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest

from swarm_follow.core.formations import get_formation
from swarm_follow.core.safety import Peer, SafetyConfig, apply_safety

GoalFn = Callable[[float], tuple[np.ndarray, np.ndarray]]
"""Time → (slot position NED m, slot velocity NED m/s)."""

ALT_M = 20.0


@dataclass
class Outcome:
    min_distance_m: float
    final_error_m: float
    interventions: int


def fixed(north_m: float, east_m: float, down_m: float = -ALT_M) -> GoalFn:
    pos = np.array([north_m, east_m, down_m])
    return lambda _t: (pos, np.zeros(3))


def fly(
    starts: list[tuple[float, float, float]],
    goals: list[GoalFn],
    *,
    config: SafetyConfig | None = None,
    duration_s: float = 40.0,
    tau_s: float = 0.5,
    accel_m_s2: float = 2.5,
    kp_1_s: float = 0.8,
    speed_m_s: float = 6.0,
    latency_s: float = 0.1,
    safety: bool = True,
    velocity_known: bool = True,
    passive: frozenset[int] = frozenset(),
) -> Outcome:
    """Simulate; copters in ``passive`` (e.g. a piloted master) fly their goal velocity and ignore safety."""
    cfg = config or SafetyConfig()
    n = len(starts)
    pos = np.array(starts, dtype=float)
    vel = np.zeros((n, 3))
    cmd = np.zeros((n, 3))
    prev: list[np.ndarray | None] = [None] * n
    sim_dt_s, ctrl_dt_s = 0.02, 0.1
    every = round(ctrl_dt_s / sim_dt_s)
    published: list[tuple[float, np.ndarray, np.ndarray]] = []
    min_distance_m = math.inf
    interventions = 0
    for step in range(round(duration_s / sim_dt_s)):
        t_s = step * sim_dt_s
        if step % every == 0:
            published.append((t_s, pos.copy(), vel.copy()))
            delivered = [p for p in published if p[0] <= t_s - latency_s + 1e-9] or published[:1]
            seen_t_s, seen_pos, seen_vel = delivered[-1]
            del published[: max(0, len(published) - 10)]
            for i in range(n):
                goal_pos, goal_vel = goals[i](t_s)
                if i in passive:
                    cmd[i] = goal_vel
                    continue
                c = goal_vel + kp_1_s * (goal_pos - pos[i])
                norm = float(np.linalg.norm(c))
                if norm > speed_m_s:
                    c *= speed_m_s / norm
                if safety:
                    peers = [
                        Peer(j + 1, seen_pos[j], seen_vel[j] if velocity_known else None, t_s - seen_t_s)
                        for j in range(n)
                        if j != i
                    ]
                    result = apply_safety(pos[i], vel[i], c, prev[i], peers, ctrl_dt_s, cfg, own_sysid=i + 1)
                    c = result.vel_ned_m_s
                    interventions += sum(1 for x in result.interventions if x.kind == "separation")
                prev[i] = c.copy()
                cmd[i] = c
        acc = (cmd - vel) / tau_s
        norms = np.linalg.norm(acc, axis=1, keepdims=True)
        acc = np.where(norms > accel_m_s2, acc * accel_m_s2 / np.maximum(norms, 1e-12), acc)
        vel += acc * sim_dt_s
        pos += vel * sim_dt_s
        diff = pos[:, None, :] - pos[None, :, :]
        dist = np.linalg.norm(diff, axis=2) + np.eye(n) * 1e9
        min_distance_m = min(min_distance_m, float(dist.min()))
    final_error_m = max(
        float(np.linalg.norm(pos[i] - goals[i](duration_s)[0])) for i in range(n) if i not in passive
    )
    return Outcome(min_distance_m, final_error_m, interventions)


def ring(n: int, radius_m: float) -> list[tuple[float, float, float]]:
    return [
        (radius_m * math.cos(2 * math.pi * i / n), radius_m * math.sin(2 * math.pi * i / n), -ALT_M)
        for i in range(n)
    ]


def report(name: str, out: Outcome) -> None:
    print(
        f"\n{name}: min distance {out.min_distance_m:.2f} m, final slot error {out.final_error_m:.2f} m, "
        f"{out.interventions} separation interventions"
    )


MIN_SEP_M = SafetyConfig().min_separation_m


@pytest.mark.parametrize("n", [2, 3, 4, 5])
def test_antipodal_swap_keeps_separation_and_everyone_arrives(n: int) -> None:
    """n copters on a 25 m ring fly to the opposite point: all paths cross at the centre (n=2: head-on)."""
    starts = ring(n, 25.0)
    goals = [fixed(-x, -y) for x, y, _ in starts]
    out = fly(starts, goals)
    report(f"{n}-way antipodal swap", out)
    assert out.min_distance_m >= MIN_SEP_M
    assert out.final_error_m < 0.5
    assert out.interventions > 0
    unsafe = fly(starts, goals, safety=False)
    assert unsafe.min_distance_m < 1.0  # the scenario really collides without the safety layer


def test_two_followers_swap_sides_at_formation_speed_with_slow_old_packets() -> None:
    """The slots of two followers swap sides (a reassignment), 10 m/s, lagged copter, 0.3 s old fixes."""
    starts = [(0.0, -30.0, -ALT_M), (0.0, 30.0, -ALT_M)]
    goals = [fixed(0.0, 30.0), fixed(0.0, -30.0)]
    out = fly(starts, goals, speed_m_s=10.0, tau_s=0.8, latency_s=0.3, kp_1_s=1.0, duration_s=50.0)
    report("swap sides 10 m/s, tau 0.8 s, 0.3 s latency", out)
    assert out.min_distance_m >= MIN_SEP_M
    assert out.final_error_m < 0.5


def test_head_on_without_peer_velocities() -> None:
    """Peers that publish no velocity are treated as still: the braking curve alone keeps them apart."""
    starts = [(-25.0, 0.3, -ALT_M), (25.0, -0.3, -ALT_M)]
    goals = [fixed(25.0, 0.3), fixed(-25.0, -0.3)]
    out = fly(starts, goals, velocity_known=False)
    report("head-on, no peer velocities", out)
    assert out.min_distance_m >= MIN_SEP_M
    assert out.final_error_m < 0.5


def test_collinear_line_reversal() -> None:
    """A linear formation of 4 followers 10 m apart reverses its order (every pair crosses, all collinear)."""
    xs = [-15.0, -5.0, 5.0, 15.0]
    starts = [(0.0, x, -ALT_M) for x in xs]
    goals = [fixed(0.0, -x) for x in xs]
    out = fly(starts, goals, duration_s=60.0)
    report("collinear line reversal (4)", out)
    assert out.min_distance_m >= MIN_SEP_M
    assert out.final_error_m < 0.5


def test_formation_change_line_to_circle_with_crossing_assignment() -> None:
    """Followers leave a 10 m lateral line for a circle formation's slots in a crossing (reversed) order."""
    n_uavs = 6

    def follower_offsets(name: str) -> list[tuple[float, float]]:
        """(north, east) of the follower slots about the master, heading north (north = forward)."""
        formation = get_formation(name)
        offsets = formation.body_offsets(n_uavs, 10.0)
        master = formation.master_slot(n_uavs)
        rel = offsets - offsets[master]
        return [(float(f), float(r)) for i, (r, f) in enumerate(rel) if i != master]

    # master at the origin, hovering (a passive peer); followers take the circle's slots in reverse order
    starts = [(0.0, 0.0, -ALT_M)] + [(n, e, -ALT_M) for n, e in follower_offsets("linear")]
    targets = follower_offsets("circle")[::-1]
    goals = [fixed(0.0, 0.0)] + [fixed(north, east) for north, east in targets]
    out = fly(starts, goals, passive=frozenset({0}), duration_s=60.0)
    report("line → circle, crossing assignment, master hovering in the middle", out)
    assert out.min_distance_m >= MIN_SEP_M
    assert out.final_error_m < 1.0


def test_heading_rotation_of_a_moving_formation() -> None:
    """The master flies north at 4 m/s and turns 180° in 8 s; 4 followers in a 8 m line rotate around it."""
    speed_m_s, rate_rad_s, turn_start_s = 4.0, math.pi / 8.0, 10.0
    rights_m = [-16.0, -8.0, 8.0, 16.0]

    def heading(t_s: float) -> tuple[float, float]:
        if t_s < turn_start_s:
            return 0.0, 0.0
        if t_s < turn_start_s + 8.0:
            return rate_rad_s * (t_s - turn_start_s), rate_rad_s
        return math.pi, 0.0

    def master(t_s: float) -> tuple[np.ndarray, np.ndarray]:
        return np.array([speed_m_s * t_s, 0.0, -ALT_M]), np.array([speed_m_s, 0.0, 0.0])

    def slot(right_m: float) -> GoalFn:
        def goal(t_s: float) -> tuple[np.ndarray, np.ndarray]:
            psi, rate = heading(t_s)
            m_pos, m_vel = master(t_s)
            north, east = -right_m * math.sin(psi), right_m * math.cos(psi)
            return m_pos + np.array([north, east, 0.0]), m_vel + np.array([-rate * east, rate * north, 0.0])

        return goal

    starts = [(0.0, 0.0, -ALT_M)] + [(0.0, r, -ALT_M) for r in rights_m]
    goals = [master] + [slot(r) for r in rights_m]
    out = fly(starts, goals, passive=frozenset({0}), duration_s=30.0, speed_m_s=12.0)
    report("180° heading rotation at 4 m/s", out)
    assert out.min_distance_m >= MIN_SEP_M
    assert out.final_error_m < 1.0


def test_master_flying_through_the_formation_is_avoided() -> None:
    """A piloted master (no safety of its own) flies through a follower's position at 4 m/s."""
    starts = [(-60.0, 0.0, -ALT_M), (0.0, 0.0, -ALT_M), (0.0, 10.0, -ALT_M)]

    def master(t_s: float) -> tuple[np.ndarray, np.ndarray]:
        return np.array([-60.0 + 4.0 * t_s, 0.0, -ALT_M]), np.array([4.0, 0.0, 0.0])

    goals = [master, fixed(0.0, 0.0), fixed(0.0, 10.0)]
    out = fly(starts, goals, passive=frozenset({0}), duration_s=40.0)
    report("master flies through a follower's slot", out)
    assert out.min_distance_m >= MIN_SEP_M
    assert out.final_error_m < 1.0  # the follower returned to its slot after the master passed


def random_points(rng: np.random.Generator, n: int, spread_m: float, min_gap_m: float) -> list[np.ndarray]:
    points: list[np.ndarray] = []
    while len(points) < n:
        p = rng.uniform(-spread_m, spread_m, 2)
        if all(np.linalg.norm(p - q) >= min_gap_m for q in points):
            points.append(p)
    return points


@pytest.mark.slow
def test_random_reassignments_soak() -> None:
    """80 random scenarios: 2–5 copters, random starts and slots (≥ 8 m apart), 3–12 m/s, τ 0.3–0.9 s,
    0.1–0.3 s latency. Measured: worst minimum distance 5.45 m, no copter left more than 1 m off its slot."""
    worst_m = math.inf
    for seed in range(80):
        rng = np.random.default_rng(seed)
        n = int(rng.integers(2, 6))
        starts = [(float(p[0]), float(p[1]), -ALT_M) for p in random_points(rng, n, 30.0, 8.0)]
        goals = [fixed(float(p[0]), float(p[1])) for p in random_points(rng, n, 30.0, 8.0)]
        out = fly(
            starts,
            goals,
            speed_m_s=float(rng.uniform(3.0, 12.0)),
            tau_s=float(rng.uniform(0.3, 0.9)),
            latency_s=float(rng.choice([0.1, 0.2, 0.3])),
            duration_s=60.0,
        )
        worst_m = min(worst_m, out.min_distance_m)
        assert out.min_distance_m >= MIN_SEP_M, f"seed {seed}: {out}"
        assert out.final_error_m < 1.0, f"seed {seed}: stuck {out}"
    print(f"\nrandom soak: worst minimum distance {worst_m:.2f} m")
