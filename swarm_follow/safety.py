"""Safety rules for a follower's velocity command: separation, limits, geofence, lost master.

Pure: no I/O, no clocks (every time is passed in), no logging (every intervention is *returned* so the
node can log it). Local NED metres about the node's frame; altitudes are relative to home
(``alt = home_d − pos_d``); the fence is a cylinder about ``home_ned_m`` (default the frame origin).

Pipeline per control tick (:func:`apply_safety`; :func:`apply_safety_command` for a controller
``Command`` of either kind)::

    controller velocity ─▶ separation_correction ─▶ limit_command ─▶ velocity sent to the copter
                           (peers, floor, fence)    (caps, accel, floor, ceiling, fence, breach)

Braking curve
-------------
Every "approach a boundary" rule below uses one curve: the largest speed ``c`` toward a boundary at
distance ``g`` that can still stop before it, flying ``c`` for a reaction time ``τ`` and then braking at
``a``::

    c·τ + c²/(2a) = g    ⇒    brake_speed(g) = a·(√(τ² + 2g/a) − τ)      (0 for g ≤ 0)

Separation (a control barrier function with a braking-aware class-K term)
-------------------------------------------------------------------------
For each peer *j* heard within ``peer_timeout_s`` its position is first predicted to now,
``p_j + v_j·age`` (``v_j = 0`` when unknown). With ``r = p_j − p``, ``d = |r|``, ``n = r/d`` and the hold
distance ``d_h = min_separation_m + separation_margin_m`` the barrier ``h = d − d_h`` must satisfy
``ḣ = −(v − v_j)·n ≥ −s(h)``, i.e. the *half-space* constraint on our commanded velocity ``v``::

    n·v ≤ b_j = n·v_j + s(d),   s(d) = brake_speed(d − d_h)                     for d ≥ d_h
                                s(d) = −min(k_push·(d_h − d), max_push)         for d < d_h (push out)

(the approaching component of the relative velocity is removed inside the braking zone, and a bounded
push-out velocity is added inside ``d_h``). A peer without a known velocity counts as still, and gets
half of ``s`` (it may be approaching as fast as we are allowed to).

A copter can only follow a velocity command at its own acceleration (2.5 m/s² in ArduCopter's
WPNAV_ACCEL, a jerk-limited ramp, plus the tick and the peers' packet age): the guarantee is therefore on
a *velocity* level and needs a buffer. ``separation_decel_m_s2``
(1.5) is below the copter's acceleration and ``separation_reaction_s`` covers the tick + packet age + the
jerk ramp, so the copter stops inside the ``separation_margin_m`` (1 m) buffer, never below
``min_separation_m``; the tests fly crossings on a lagged, acceleration-limited model and measure it.

The corrected velocity is the Euclidean projection of the (biased, below) command onto the intersection of
all half-spaces — the peers', and the floor's and fence's (``n·v ≤ b`` forms of the rules in
:func:`limit_command` that never require motion), so a correction can never push the copter into the
ground or out of the fence. The projection is exact: constraints violated by the current solution are
added to a working set and the minimum-distance feasible point over the working set's faces (subsets of
≤ 3 linearly independent active constraints, where ``v = c − Nᵀλ``, ``NNᵀλ = Nc − b``, ``λ ≥ 0``) is
taken, until nothing is violated. When the peers' constraints conflict (boxed in), every peer bound is
relaxed by the smallest ``δ ≥ 0`` (bisection) that makes them feasible; the floor and fence never relax.

Symmetric encounters (head-on, slots swapping sides, three-way crossings) would deadlock with a pure
projection, since the command has no tangential part. Every peer whose constraint the command violates
adds a *keep-right* term ``pass_bias·e·(−n_E, n_N, 0)`` before the projection, with
``e = min(n·c − b_j, (c − v_j)·n)`` the removed part that is a relative approach (none for a pure push-out); both copters of
a pair turn to their own right (opposite world directions), so they pass each other, and several form a
roundabout. The term is tangential, so it never adds to the closing speed.

Limits (:func:`limit_command`)
------------------------------
1. speed caps: the whole vector is scaled by ``min(1, v_h,max/|v_NE|, v_up,max/(−v_D), v_dn,max/v_D)`` so
   its direction is kept;
2. acceleration cap: ``|v − v_prev| ≤ a_max·clamp(dt, 0, max_dt_s)`` (``v_prev`` = previous command, or the
   own velocity on the first tick), so ``dt ≈ 0`` (a late tick firing twice) changes nothing and a very late
   tick cannot jump;
3. hard rules, which override 2: altitude floor (unless landing) ``v_D ≤ brake_speed(alt − floor)`` with
   zero reaction time, and a climb-back ``v_D ≤ −min(climb_back_speed, k_floor·(floor − alt))`` below it;
   fence ceiling ``−v_D ≤ brake_speed(fence_max_alt − margin − alt)``; fence cylinder: the outward
   component ``u·v_NE ≤ brake_speed(R − margin − ρ)`` (zero within the margin of the boundary);
   beyond the radius or above the ceiling: a :class:`FenceBreach` and a zero (brake) command — the node
   brakes, then RTLs;
4. the speed caps again (scaling toward zero keeps every rule of 3 that allows zero).

Lost master (:class:`LostMasterMonitor`)
----------------------------------------
``FOLLOWING`` while the last valid packet is at most ``master_timeout_s`` old; ``HOLDING`` after that;
``ACTION`` (hold, land or RTL) once it has held for ``lost_action_after_s``. Land and RTL latch; hold
resumes following when packets return, as does ``HOLDING``. On resuming, :meth:`LostMasterMonitor.resume_factor`
rises 0 → 1 along a smoothstep ``3x² − 2x³`` over ``resume_blend_s`` so the node can blend its hold
command into the following command without a jump.
"""

from __future__ import annotations

import enum
import itertools
import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, NamedTuple

import numpy as np

from swarm_follow.controllers import Command

__all__ = [
    "LOST_ACTIONS",
    "MAX_MASTER_TIMEOUT_S",
    "MAX_PERIOD_S",
    "FenceBreach",
    "Intervention",
    "LostMasterMonitor",
    "MasterLinkState",
    "Peer",
    "SafetyConfig",
    "SafetyError",
    "SafetyResult",
    "Transition",
    "apply_safety",
    "apply_safety_command",
    "blend_velocity",
    "brake_speed",
    "default_master_timeout_s",
    "limit_command",
    "separation_correction",
]

LOST_ACTIONS = ("hold", "land", "rtl")
_EPS = 1e-9


class SafetyError(ValueError):
    """Invalid safety configuration or input (non-finite state, wrong shape, bad value)."""


def _vec3(value: Any, name: str) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise SafetyError(f"{name} must be 3 numbers (N, E, D), got {value!r}") from exc
    if arr.shape != (3,):
        raise SafetyError(f"{name} must have 3 components (N, E, D), got shape {np.shape(value)}")
    if not (math.isfinite(arr[0]) and math.isfinite(arr[1]) and math.isfinite(arr[2])):
        raise SafetyError(f"{name} must be finite, got {arr.tolist()}")
    return arr


def _finite(value: Any, name: str) -> float:
    try:
        out = float(value)
    except (TypeError, ValueError) as exc:
        raise SafetyError(f"{name} must be a number, got {value!r}") from exc
    if not math.isfinite(out):
        raise SafetyError(f"{name} must be finite, got {value!r}")
    return out


def brake_speed(gap_m: float, decel_m_s2: float, reaction_s: float = 0.0) -> float:
    """Largest speed toward a boundary ``gap_m`` away that stops before it (module docstring).

    ``c·τ + c²/(2a) = gap`` ⇒ ``c = a·(√(τ² + 2·gap/a) − τ)``; 0 when ``gap ≤ 0``.
    """
    if gap_m <= 0.0:
        return 0.0
    if math.isinf(decel_m_s2):
        return math.inf if reaction_s <= 0.0 else gap_m / reaction_s
    return decel_m_s2 * (math.sqrt(reaction_s * reaction_s + 2.0 * gap_m / decel_m_s2) - reaction_s)


# ---------------------------------------------------------------------------------------- config


@dataclass(frozen=True)
class SafetyConfig:
    """Every safety limit of a follower; validated on construction (:meth:`validate`)."""

    min_separation_m: float = 5.0
    """Distance (3-D) to keep from every other copter, master included."""
    separation_margin_m: float = 1.0
    """Buffer above ``min_separation_m`` where the braking curve stops the approach (velocity-level
    correction on a copter of finite acceleration: the copter overshoots the stop point a little)."""
    separation_decel_m_s2: float = 1.5
    """Deceleration the separation braking curve assumes (below ArduCopter's WPNAV_ACCEL 2.5 m/s²)."""
    separation_reaction_s: float = 0.4
    """Reaction time of the separation braking curve: tick + peer packet age + the copter's jerk ramp."""
    separation_push_gain_1_s: float = 1.0
    """Push-out speed per metre inside the hold distance."""
    separation_max_push_m_s: float = 2.0
    """Largest push-out speed."""
    separation_pass_bias: float = 0.5
    """Keep-right tangential term per m/s of removed closing speed (breaks head-on symmetry)."""
    max_speed_h_m_s: float = 12.0
    """Horizontal speed cap (ArduPilot applies none in GUIDED velocity mode)."""
    max_speed_up_m_s: float = 2.5
    """Climb-rate cap (WPNAV_SPEED_UP default)."""
    max_speed_down_m_s: float = 1.5
    """Descent-rate cap (WPNAV_SPEED_DN default)."""
    max_accel_m_s2: float = 5.0
    """Cap on the change of the velocity command per second (rate limit)."""
    max_dt_s: float = 0.5
    """A tick later than this allows no more change than a tick of this length."""
    altitude_floor_m: float = 10.0
    """Relative altitude never commanded below except when landing (the thesis clamps below 10 m)."""
    floor_decel_m_s2: float = 0.5
    """Deceleration of the descent approaching the floor (ArduCopter WPNAV_ACCEL_Z is 1 m/s²)."""
    floor_climb_gain_1_s: float = 1.0
    """Climb-back speed per metre below the floor."""
    climb_back_speed_m_s: float = 1.0
    """Largest climb-back speed below the floor (also capped by ``max_speed_up_m_s``)."""
    fence_radius_m: float | None = None
    """Radius of the fence cylinder about home; None = no horizontal fence."""
    fence_max_alt_m: float | None = None
    """Fence ceiling (relative altitude); None = no ceiling."""
    fence_margin_m: float = 5.0
    """Width of the zone inside the fence where no outward (or upward, at the ceiling) command is allowed."""
    fence_decel_m_s2: float = 1.5
    """Deceleration of the approach to the fence margin."""
    peer_timeout_s: float = 2.0
    """Peers not heard for this long are ignored."""

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise :class:`SafetyError` (a ValueError) naming the first bad value."""
        positive = (
            "min_separation_m",
            "separation_decel_m_s2",
            "separation_push_gain_1_s",
            "separation_max_push_m_s",
            "max_speed_h_m_s",
            "max_speed_up_m_s",
            "max_speed_down_m_s",
            "max_accel_m_s2",
            "max_dt_s",
            "floor_decel_m_s2",
            "floor_climb_gain_1_s",
            "climb_back_speed_m_s",
            "fence_decel_m_s2",
            "peer_timeout_s",
        )
        non_negative = (
            "separation_margin_m",
            "separation_reaction_s",
            "separation_pass_bias",
            "fence_margin_m",
        )
        finite_only = ("min_separation_m", "separation_margin_m", "altitude_floor_m", "fence_margin_m")
        for name in (*positive, *non_negative, "altitude_floor_m"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise SafetyError(f"SafetyConfig.{name} must be a number, got {value!r}")
            if math.isnan(value):
                raise SafetyError(f"SafetyConfig.{name} must not be NaN")
        for name in positive:
            if not getattr(self, name) > 0.0:
                raise SafetyError(f"SafetyConfig.{name} must be > 0, got {getattr(self, name)!r}")
        for name in non_negative:
            if not getattr(self, name) >= 0.0:
                raise SafetyError(f"SafetyConfig.{name} must be >= 0, got {getattr(self, name)!r}")
        for name in finite_only:
            if not math.isfinite(getattr(self, name)):
                raise SafetyError(f"SafetyConfig.{name} must be finite, got {getattr(self, name)!r}")
        if self.altitude_floor_m < 0.0:
            raise SafetyError(
                f"SafetyConfig.altitude_floor_m must be >= 0 m (relative), got {self.altitude_floor_m}"
            )
        for name in ("fence_radius_m", "fence_max_alt_m"):
            value = getattr(self, name)
            if value is None:
                continue
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise SafetyError(f"SafetyConfig.{name} must be a finite number or None, got {value!r}")
            if value <= 0.0:
                raise SafetyError(f"SafetyConfig.{name} must be > 0, got {value!r}")
        if self.fence_radius_m is not None and self.fence_radius_m <= self.fence_margin_m:
            raise SafetyError(
                f"SafetyConfig.fence_radius_m ({self.fence_radius_m} m) must exceed "
                f"fence_margin_m ({self.fence_margin_m} m)"
            )
        if self.fence_max_alt_m is not None:
            if self.fence_max_alt_m <= self.altitude_floor_m:
                raise SafetyError(
                    f"SafetyConfig.altitude_floor_m ({self.altitude_floor_m} m) must be below "
                    f"fence_max_alt_m ({self.fence_max_alt_m} m)"
                )
            if self.fence_max_alt_m - self.fence_margin_m <= self.altitude_floor_m:
                raise SafetyError(
                    f"SafetyConfig: no room between the altitude floor ({self.altitude_floor_m} m) and the "
                    f"fence ceiling minus its margin ({self.fence_max_alt_m} - {self.fence_margin_m} m)"
                )

    @property
    def hold_distance_m(self) -> float:
        """Where the separation braking curve stops an approach: ``min_separation_m + separation_margin_m``."""
        return self.min_separation_m + self.separation_margin_m


# ---------------------------------------------------------------------------------------- records


@dataclass(frozen=True)
class Peer:
    """Another copter (master included) as last heard: position, velocity if known, age of that fix."""

    sysid: int
    pos_ned_m: np.ndarray
    vel_ned_m_s: np.ndarray | None
    age_s: float

    def __post_init__(self) -> None:
        if isinstance(self.sysid, bool) or not isinstance(self.sysid, int | np.integer):
            raise SafetyError(f"Peer.sysid must be an integer, got {self.sysid!r}")
        object.__setattr__(self, "pos_ned_m", _vec3(self.pos_ned_m, f"peer {self.sysid} pos_ned_m"))
        if self.vel_ned_m_s is not None:
            object.__setattr__(self, "vel_ned_m_s", _vec3(self.vel_ned_m_s, f"peer {self.sysid} vel_ned_m_s"))
        object.__setattr__(self, "age_s", _finite(self.age_s, f"peer {self.sysid} age_s"))


InterventionKind = Literal[
    "separation",
    "separation_relaxed",
    "speed_cap",
    "accel_cap",
    "altitude_floor",
    "climb_back",
    "fence",
    "fence_ceiling",
    "fence_breach",
]


@dataclass(frozen=True)
class Intervention:
    """One change the safety layer made to the command, for the log.

    ``delta_vel_ned_m_s`` is this rule's share of the change (for separation: the keep-right term plus
    ``−λ·n`` of the peer's constraint; the shares of one call add up to the total change of that step).
    ``distance_m`` is the distance to the peer, or to the floor/fence boundary (negative = beyond it).
    """

    kind: InterventionKind
    sysid: int | None
    distance_m: float
    delta_vel_ned_m_s: tuple[float, float, float]
    detail: str = ""

    @property
    def delta_speed_m_s(self) -> float:
        """Magnitude of ``delta_vel_ned_m_s``."""
        return math.sqrt(sum(x * x for x in self.delta_vel_ned_m_s))


@dataclass(frozen=True)
class FenceBreach(Intervention):
    """The copter is outside the fence (beyond its radius or above its ceiling): brake, then RTL."""


def _delta(after: np.ndarray, before: np.ndarray) -> tuple[float, float, float]:
    d = after - before
    return (float(d[0]), float(d[1]), float(d[2]))


def _home(home_ned_m: Any) -> np.ndarray:
    return np.zeros(3) if home_ned_m is None else _vec3(home_ned_m, "home_ned_m")


# ---------------------------------------------------------------------------------------- projection


@dataclass
class _HalfSpace:
    normal: np.ndarray  # unit vector
    bound: float  # normal·v ≤ bound
    kind: InterventionKind
    sysid: int | None
    distance_m: float
    relaxable: bool
    peer_speed_m_s: float = 0.0  # n·v_j: the peer's own speed along the normal


def _environment_halfspaces(
    pos: np.ndarray, home: np.ndarray, config: SafetyConfig, landing: bool
) -> list[_HalfSpace]:
    """The floor and fence rules as half-spaces that always contain ``v = 0`` (no motion required)."""
    out: list[_HalfSpace] = []
    alt_m = home[2] - pos[2]
    if not landing:
        gap = alt_m - config.altitude_floor_m
        out.append(
            _HalfSpace(
                np.array([0.0, 0.0, 1.0]),
                brake_speed(gap, config.floor_decel_m_s2),
                "altitude_floor",
                None,
                gap,
                False,
            )
        )
    if config.fence_max_alt_m is not None:
        gap = config.fence_max_alt_m - config.fence_margin_m - alt_m
        out.append(
            _HalfSpace(
                np.array([0.0, 0.0, -1.0]),
                brake_speed(gap, config.fence_decel_m_s2),
                "fence_ceiling",
                None,
                config.fence_max_alt_m - alt_m,
                False,
            )
        )
    if config.fence_radius_m is not None:
        rel = pos[:2] - home[:2]
        rho = math.hypot(rel[0], rel[1])
        if rho > _EPS:
            gap = config.fence_radius_m - config.fence_margin_m - rho
            out.append(
                _HalfSpace(
                    np.array([rel[0] / rho, rel[1] / rho, 0.0]),
                    brake_speed(gap, config.fence_decel_m_s2),
                    "fence",
                    None,
                    config.fence_radius_m - rho,
                    False,
                )
            )
    return out


def _violated(v: np.ndarray, cons: Sequence[_HalfSpace], relax: float, tol: float = 1e-9) -> list[int]:
    return [
        i
        for i, h in enumerate(cons)
        if float(h.normal @ v) > h.bound + (relax if h.relaxable else 0.0) + tol * (1.0 + abs(h.bound))
    ]


def _project_working(
    c: np.ndarray, cons: Sequence[_HalfSpace], relax: float
) -> tuple[np.ndarray, dict[int, float]] | None:
    """Exact projection of ``c`` onto the half-spaces (module docstring); None when infeasible."""
    working: list[int] = _violated(c, cons, relax)
    if not working:
        return c.copy(), {}
    bounds = [h.bound + (relax if h.relaxable else 0.0) for h in cons]
    while True:
        best: tuple[float, np.ndarray, dict[int, float]] | None = None
        for k in range(1, min(3, len(working)) + 1):
            for subset in itertools.combinations(working, k):
                normals = np.array([cons[i].normal for i in subset])
                gram = normals @ normals.T
                if abs(float(np.linalg.det(gram))) < 1e-10:
                    continue
                rhs = normals @ c - np.array([bounds[i] for i in subset])
                lam = np.linalg.solve(gram, rhs)
                if np.any(lam < -1e-12):
                    continue
                v = c - normals.T @ lam
                if _violated(v, [cons[i] for i in working], relax):
                    continue
                dist = float(np.dot(v - c, v - c))
                if best is None or dist < best[0] - 1e-15:
                    best = (dist, v, {i: float(x) for i, x in zip(subset, lam, strict=True)})
        if best is None:
            return None
        v = best[1]
        more = [i for i in _violated(v, cons, relax) if i not in working]
        if not more:
            return v, best[2]
        working.extend(more)


def _project(c: np.ndarray, cons: Sequence[_HalfSpace]) -> tuple[np.ndarray, dict[int, float], float]:
    """Projection with the smallest uniform relaxation ``δ`` of the peers' bounds that is feasible."""
    found = _project_working(c, cons, 0.0)
    if found is not None:
        return found[0], found[1], 0.0
    peer_bounds = [h.bound for h in cons if h.relaxable]
    hi = max(0.0, -min(peer_bounds, default=0.0)) + 1e-6
    best = _project_working(c, cons, hi)
    if best is None:  # cannot happen: every half-space then contains v = 0; keep the copter still
        return np.zeros(3), {}, hi
    lo = 0.0
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        trial = _project_working(c, cons, mid)
        if trial is None:
            lo = mid
        else:
            hi, best = mid, trial
        if hi - lo < 1e-4:
            break
    return best[0], best[1], hi


# ---------------------------------------------------------------------------------------- separation


def _peer_halfspace(
    pos: np.ndarray, peer: Peer, config: SafetyConfig, own_sysid: int | None
) -> _HalfSpace | None:
    if peer.age_s > config.peer_timeout_s:
        return None
    age_s = max(peer.age_s, 0.0)
    vel_j = peer.vel_ned_m_s if peer.vel_ned_m_s is not None else np.zeros(3)
    rel = peer.pos_ned_m + vel_j * age_s - pos
    dist_m = math.sqrt(float(rel @ rel))
    if dist_m > 1e-6:
        normal = rel / dist_m
    else:  # co-located: a deterministic, opposite choice for the two copters of the pair
        sign = 1.0 if own_sysid is None or own_sysid < peer.sysid else -1.0
        normal = np.array([sign, 0.0, 0.0])
    hold_m = config.hold_distance_m
    if dist_m >= hold_m:
        allowed = brake_speed(dist_m - hold_m, config.separation_decel_m_s2, config.separation_reaction_s)
        if peer.vel_ned_m_s is None:  # it may be closing as fast as we may: take half the closing budget
            allowed *= 0.5
    else:
        allowed = -min(config.separation_push_gain_1_s * (hold_m - dist_m), config.separation_max_push_m_s)
    along_m_s = float(normal @ vel_j)
    return _HalfSpace(normal, along_m_s + allowed, "separation", peer.sysid, dist_m, True, along_m_s)


def separation_correction(
    own_pos: Any,
    own_vel: Any,
    cmd_vel: Any,
    peers: Sequence[Peer],
    config: SafetyConfig,
    *,
    own_sysid: int | None = None,
    landing: bool = False,
    home_ned_m: Any = None,
) -> tuple[np.ndarray, list[Intervention]]:
    """The command corrected to keep ``min_separation_m`` from every peer (module docstring).

    Returns the corrected velocity and one :class:`Intervention` per peer whose constraint changed the
    command (plus floor/fence ones when those bounded the correction). ``own_vel`` is validated and kept
    for the interface (the braking curve's reaction time models the copter's response); ``own_sysid``
    only breaks the tie of two co-located copters.
    """
    pos = _vec3(own_pos, "own_pos")
    _vec3(own_vel, "own_vel")
    cmd = _vec3(cmd_vel, "cmd_vel")
    home = _home(home_ned_m)
    cons: list[_HalfSpace] = []
    for peer in sorted(peers, key=lambda p: int(p.sysid)):
        if own_sysid is not None and peer.sysid == own_sysid:
            continue
        half = _peer_halfspace(pos, peer, config, own_sysid)
        if half is not None:
            cons.append(half)
    if not any(float(h.normal @ cmd) > h.bound for h in cons):
        return cmd, []  # nothing to correct (the floor/fence rules are limit_command's job then)
    cons.extend(_environment_halfspaces(pos, home, config, landing))
    biased = cmd.copy()
    bias: dict[int, np.ndarray] = {}
    for i, h in enumerate(cons):
        # the removed part of the command that is a relative approach (not a push-out of a still copter)
        excess = min(float(h.normal @ cmd) - h.bound, float(h.normal @ cmd) - h.peer_speed_m_s)
        if h.relaxable and excess > 0.0:
            right = np.array([-h.normal[1], h.normal[0], 0.0])
            bias[i] = config.separation_pass_bias * excess * right
            biased += bias[i]
    vel, lambdas, relax = _project(biased, cons)
    interventions: list[Intervention] = []
    for i, h in enumerate(cons):
        if i not in bias and lambdas.get(i, 0.0) <= 0.0:
            continue
        share = bias.get(i, np.zeros(3)) - lambdas.get(i, 0.0) * h.normal
        detail = f"closing {float(h.normal @ cmd):.2f} m/s, allowed {h.bound:.2f} m/s"
        interventions.append(Intervention(h.kind, h.sysid, h.distance_m, _delta(share, np.zeros(3)), detail))
    if relax > 0.0:
        interventions.append(
            Intervention(
                "separation_relaxed",
                None,
                min(h.distance_m for h in cons if h.relaxable),
                (0.0, 0.0, 0.0),
                f"peer constraints conflict: relaxed by {relax:.3f} m/s",
            )
        )
    return vel, interventions


# ---------------------------------------------------------------------------------------- limits


def _cap_speed(v: np.ndarray, config: SafetyConfig) -> np.ndarray:
    scale = 1.0
    speed_h = math.hypot(v[0], v[1])
    if speed_h > config.max_speed_h_m_s:
        scale = config.max_speed_h_m_s / speed_h
    if v[2] > config.max_speed_down_m_s:
        scale = min(scale, config.max_speed_down_m_s / v[2])
    if -v[2] > config.max_speed_up_m_s:
        scale = min(scale, config.max_speed_up_m_s / -v[2])
    return v * scale if scale < 1.0 else v


def limit_command(
    own_pos: Any,
    own_vel: Any,
    cmd_vel: Any,
    prev_cmd_vel: Any,
    dt_s: float,
    config: SafetyConfig,
    landing: bool = False,
    *,
    home_ned_m: Any = None,
) -> tuple[np.ndarray, list[Intervention]]:
    """Speed caps, acceleration cap, floor, ceiling and fence applied to a velocity command (module docstring).

    ``prev_cmd_vel`` is the velocity sent on the previous tick (None on the first: ``own_vel`` is the base of
    the rate limit then), ``dt_s`` the time since it. A :class:`FenceBreach` among the interventions means
    the copter is already outside: the returned command is zero (brake); the node should then RTL.
    """
    pos = _vec3(own_pos, "own_pos")
    vel_own = _vec3(own_vel, "own_vel")
    v = _vec3(cmd_vel, "cmd_vel")
    prev = vel_own if prev_cmd_vel is None else _vec3(prev_cmd_vel, "prev_cmd_vel")
    dt = _finite(dt_s, "dt_s")
    home = _home(home_ned_m)
    out: list[Intervention] = []
    alt_m = home[2] - pos[2]

    breach: list[Intervention] = []
    if config.fence_radius_m is not None:
        rho = math.hypot(pos[0] - home[0], pos[1] - home[1])
        if rho > config.fence_radius_m:
            breach.append(
                FenceBreach(
                    "fence_breach", None, config.fence_radius_m - rho, _delta(np.zeros(3), v), "radius"
                )
            )
    if config.fence_max_alt_m is not None and alt_m > config.fence_max_alt_m:
        breach.append(
            FenceBreach(
                "fence_breach", None, config.fence_max_alt_m - alt_m, _delta(np.zeros(3), v), "ceiling"
            )
        )
    if breach:
        return np.zeros(3), breach

    capped = _cap_speed(v, config)
    if not np.array_equal(capped, v):
        out.append(Intervention("speed_cap", None, math.nan, _delta(capped, v)))
    v = capped

    max_step = config.max_accel_m_s2 * min(max(dt, 0.0), config.max_dt_s)
    change = v - prev
    norm = math.sqrt(float(change @ change))
    if norm > max_step:
        limited = prev + change * (max_step / norm) if norm > 0.0 else prev.copy()
        out.append(Intervention("accel_cap", None, math.nan, _delta(limited, v), f"dt {dt:.3f} s"))
        v = limited

    if not landing:
        gap = alt_m - config.altitude_floor_m
        if gap < 0.0:
            climb = min(
                config.climb_back_speed_m_s, config.max_speed_up_m_s, config.floor_climb_gain_1_s * -gap
            )
            if v[2] > -climb:
                new = v.copy()
                new[2] = -climb
                out.append(
                    Intervention("climb_back", None, gap, _delta(new, v), f"{-gap:.2f} m below the floor")
                )
                v = new
        else:
            allowed = brake_speed(gap, config.floor_decel_m_s2)
            if v[2] > allowed:
                new = v.copy()
                new[2] = allowed
                out.append(Intervention("altitude_floor", None, gap, _delta(new, v)))
                v = new
    if config.fence_max_alt_m is not None:
        gap = config.fence_max_alt_m - config.fence_margin_m - alt_m
        allowed = brake_speed(gap, config.fence_decel_m_s2)
        if -v[2] > allowed:
            new = v.copy()
            new[2] = -allowed
            out.append(Intervention("fence_ceiling", None, config.fence_max_alt_m - alt_m, _delta(new, v)))
            v = new
    if config.fence_radius_m is not None:
        rel = pos[:2] - home[:2]
        rho = math.hypot(rel[0], rel[1])
        if rho > _EPS:
            u = rel / rho
            allowed = brake_speed(
                config.fence_radius_m - config.fence_margin_m - rho, config.fence_decel_m_s2
            )
            outward = float(u @ v[:2])
            if outward > allowed:
                new = v.copy()
                new[:2] -= (outward - allowed) * u
                out.append(Intervention("fence", None, config.fence_radius_m - rho, _delta(new, v)))
                v = new

    capped = _cap_speed(v, config)
    if not np.array_equal(capped, v):
        out.append(Intervention("speed_cap", None, math.nan, _delta(capped, v)))
    return capped, out


# ---------------------------------------------------------------------------------------- pipeline


class SafetyResult(NamedTuple):
    """Final velocity command and every intervention (separation first, then limits)."""

    vel_ned_m_s: np.ndarray
    interventions: list[Intervention]

    @property
    def fence_breach(self) -> FenceBreach | None:
        """The breach, if the copter is outside the fence (brake, then RTL)."""
        for item in self.interventions:
            if isinstance(item, FenceBreach):
                return item
        return None


def apply_safety(
    own_pos: Any,
    own_vel: Any,
    cmd_vel: Any,
    prev_cmd_vel: Any,
    peers: Sequence[Peer],
    dt_s: float,
    config: SafetyConfig,
    *,
    landing: bool = False,
    own_sysid: int | None = None,
    home_ned_m: Any = None,
) -> SafetyResult:
    """Separation, then limits (caps, acceleration, floor, fence): the velocity to send and why it changed.

    Separation first, so the limits have the last word: the speed caps, floor and fence hold on the output
    whatever the peers do; the separation braking curve decelerates at ``separation_decel_m_s2`` <
    ``max_accel_m_s2``, so the rate limit does not undo it. (A correction needed all at once — a peer first
    heard close by — is spread over ``|Δv|/max_accel_m_s2`` seconds, as the copter would anyway.)
    """
    vel, interventions = separation_correction(
        own_pos, own_vel, cmd_vel, peers, config, own_sysid=own_sysid, landing=landing, home_ned_m=home_ned_m
    )
    final, more = limit_command(
        own_pos, own_vel, vel, prev_cmd_vel, dt_s, config, landing, home_ned_m=home_ned_m
    )
    return SafetyResult(final, interventions + more)


def _clamp_position(
    target: np.ndarray, home: np.ndarray, config: SafetyConfig, landing: bool
) -> tuple[np.ndarray, list[Intervention]]:
    out: list[Intervention] = []
    t = target.copy()
    alt_m = home[2] - t[2]
    if not landing and alt_m < config.altitude_floor_m:
        t[2] = home[2] - config.altitude_floor_m
        out.append(
            Intervention(
                "altitude_floor",
                None,
                alt_m - config.altitude_floor_m,
                (0.0, 0.0, 0.0),
                "position target raised to the floor",
            )
        )
    if config.fence_max_alt_m is not None:
        top_m = config.fence_max_alt_m - config.fence_margin_m
        if home[2] - t[2] > top_m:
            out.append(
                Intervention(
                    "fence_ceiling",
                    None,
                    config.fence_max_alt_m - (home[2] - t[2]),
                    (0.0, 0.0, 0.0),
                    "position target lowered below the ceiling margin",
                )
            )
            t[2] = home[2] - top_m
    if config.fence_radius_m is not None:
        rel = t[:2] - home[:2]
        rho = math.hypot(rel[0], rel[1])
        inner_m = config.fence_radius_m - config.fence_margin_m
        if rho > inner_m:
            t[:2] = home[:2] + rel * (inner_m / rho)
            out.append(
                Intervention(
                    "fence",
                    None,
                    config.fence_radius_m - rho,
                    (0.0, 0.0, 0.0),
                    "position target pulled inside the fence margin",
                )
            )
    return t, out


def apply_safety_command(
    command: Command,
    own_pos: Any,
    own_vel: Any,
    prev_cmd_vel: Any,
    peers: Sequence[Peer],
    dt_s: float,
    config: SafetyConfig,
    *,
    landing: bool = False,
    own_sysid: int | None = None,
    home_ned_m: Any = None,
) -> tuple[Command, list[Intervention]]:
    """:func:`apply_safety` for a controller :class:`~swarm_follow.controllers.Command` of either kind.

    Velocity commands go through :func:`apply_safety`. Position commands (the thesis' v0/v1 laws) have
    their target moved above the floor, below the ceiling margin and inside the fence margin; the velocity
    the copter will fly toward it is approximated as ``(target − pos)·1 s⁻¹`` (capped), and when the
    separation rule would change that velocity, or the copter is outside the fence, this tick's command is
    replaced by the safe *velocity* command (GUIDED accepts either on any tick). The yaw is kept.
    """
    if command.kind == "velocity":
        result = apply_safety(
            own_pos,
            own_vel,
            command.vel_ned_m_s,
            prev_cmd_vel,
            peers,
            dt_s,
            config,
            landing=landing,
            own_sysid=own_sysid,
            home_ned_m=home_ned_m,
        )
        return Command("velocity", result.vel_ned_m_s, None, command.yaw_rad), result.interventions
    if command.pos_ned_m is None:
        raise SafetyError("a position command needs pos_ned_m")
    pos = _vec3(own_pos, "own_pos")
    target, clamped = _clamp_position(
        _vec3(command.pos_ned_m, "command.pos_ned_m"), _home(home_ned_m), config, landing
    )
    intended = _cap_speed(target - pos, config)
    sep_vel, sep = separation_correction(
        pos, own_vel, intended, peers, config, own_sysid=own_sysid, landing=landing, home_ned_m=home_ned_m
    )
    _, breach = limit_command(
        pos, own_vel, intended, prev_cmd_vel, dt_s, config, landing, home_ned_m=home_ned_m
    )
    if not sep and not any(isinstance(x, FenceBreach) for x in breach):
        return Command("position", np.zeros(3), target, command.yaw_rad), clamped
    final, more = limit_command(
        pos, own_vel, sep_vel, prev_cmd_vel, dt_s, config, landing, home_ned_m=home_ned_m
    )
    return Command("velocity", final, None, command.yaw_rad), clamped + sep + more


# ---------------------------------------------------------------------------------------- lost master


class MasterLinkState(enum.Enum):
    """What a follower does about the master's packets."""

    FOLLOWING = "following"
    HOLDING = "holding"
    ACTION = "action"


@dataclass(frozen=True)
class Transition:
    """One state change of :class:`LostMasterMonitor`, for the log."""

    time_s: float
    from_state: MasterLinkState
    to_state: MasterLinkState
    silence_s: float
    reason: str


MAX_MASTER_TIMEOUT_S = 5.0
"""The lost-master timeout never exceeds this (real seconds), whatever the broadcast period."""
MAX_PERIOD_S = 2.0
"""The longest master broadcast period the swarm accepts (the thesis flew 1 s)."""


def default_master_timeout_s(period_s: float) -> float:
    """The default master timeout: three broadcast periods, at least 0.5 s, at most
    :data:`MAX_MASTER_TIMEOUT_S` (a huge period must not disable the lost-master failsafe)."""
    return min(MAX_MASTER_TIMEOUT_S, max(0.5, 3.0 * _finite(period_s, "period_s")))


@dataclass
class LostMasterMonitor:
    """Lost-master state machine (module docstring). Times are seconds on the node's monotonic clock.

    Before any valid packet it is HOLDING and never escalates (a follower that never heard a master
    hovers; the lost action counts from losing a master it had).
    """

    master_timeout_s: float
    lost_action_after_s: float
    lost_action: str = "land"
    resume_blend_s: float = 2.0
    state: MasterLinkState = field(default=MasterLinkState.HOLDING, init=False)
    transitions: deque[Transition] = field(default_factory=lambda: deque(maxlen=256), init=False)
    """The most recent transitions (bounded)."""
    last_transition: Transition | None = field(default=None, init=False)
    """The transition made by the latest :meth:`update`, or None if it kept the state."""
    _resume_s: float | None = field(default=None, init=False, repr=False)
    _now_s: float = field(default=-math.inf, init=False, repr=False)

    def __post_init__(self) -> None:
        for name in ("master_timeout_s", "lost_action_after_s", "resume_blend_s"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise SafetyError(f"LostMasterMonitor.{name} must be a finite number, got {value!r}")
        if self.master_timeout_s <= 0.0:
            raise SafetyError(f"master timeout must be > 0 s, got {self.master_timeout_s}")
        if self.lost_action_after_s < 0.0:
            raise SafetyError(f"lost action delay must be >= 0 s, got {self.lost_action_after_s}")
        if self.resume_blend_s < 0.0:
            raise SafetyError(f"resume blend time must be >= 0 s, got {self.resume_blend_s}")
        if self.lost_action not in LOST_ACTIONS:
            raise SafetyError(
                f"lost action must be one of {', '.join(LOST_ACTIONS)}, got {self.lost_action!r}"
            )

    @property
    def latched(self) -> bool:
        """True once a land/RTL action has started: packets no longer resume following."""
        return self.state is MasterLinkState.ACTION and self.lost_action != "hold"

    def update(self, now_s: float, last_valid_packet_s: float | None) -> MasterLinkState:
        """The state at ``now_s`` given the receive time of the last valid master packet (None: never)."""
        now = max(_finite(now_s, "now_s"), self._now_s)  # a clock never runs backwards here
        self._now_s = now
        if last_valid_packet_s is None:
            silence = math.inf
        else:
            silence = max(0.0, now - _finite(last_valid_packet_s, "last_valid_packet_s"))
        if self.latched:
            new, reason = self.state, ""
        elif silence <= self.master_timeout_s:
            new, reason = MasterLinkState.FOLLOWING, "master packets received"
        elif last_valid_packet_s is None:
            new, reason = MasterLinkState.HOLDING, "no master heard yet"
        elif silence >= self.master_timeout_s + self.lost_action_after_s:
            new, reason = MasterLinkState.ACTION, f"master lost: {self.lost_action}"
        else:
            new, reason = MasterLinkState.HOLDING, "master silent: holding"
        self.last_transition = None
        if new is not self.state:
            self.last_transition = Transition(now, self.state, new, silence, reason)
            self.transitions.append(self.last_transition)
            if new is MasterLinkState.FOLLOWING:
                self._resume_s = now
            self.state = new
        return self.state

    def resume_factor(self, now_s: float) -> float:
        """Weight of the following command (0 → 1 smoothstep over ``resume_blend_s`` after (re)starting)."""
        if self.state is not MasterLinkState.FOLLOWING or self._resume_s is None:
            return 0.0
        if self.resume_blend_s <= 0.0:
            return 1.0
        x = min(max((_finite(now_s, "now_s") - self._resume_s) / self.resume_blend_s, 0.0), 1.0)
        return x * x * (3.0 - 2.0 * x)


def blend_velocity(factor: float, follow_vel: Any, hold_vel: Any = None) -> np.ndarray:
    """``factor·follow + (1 − factor)·hold`` (hold defaults to zero velocity), factor clamped to [0, 1]."""
    f = min(max(_finite(factor, "factor"), 0.0), 1.0)
    follow = _vec3(follow_vel, "follow_vel")
    hold = np.zeros(3) if hold_vel is None else _vec3(hold_vel, "hold_vel")
    return f * follow + (1.0 - f) * hold
