"""Separation from every other copter: a control barrier per peer, solved by the projection.

The floor and fence enter as half-spaces that never require motion, so a correction cannot push the copter
into the ground or out of the fence (docs/design/safety.md).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from swarm_follow.core.safety.config import (
    _EPS,
    Intervention,
    Peer,
    SafetyConfig,
    _delta,
    _home,
    _vec3,
    brake_speed,
)
from swarm_follow.core.safety.projection import _HalfSpace, _project

__all__ = ["separation_correction"]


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


_PeerBound = tuple[float, float, float, float, int, float, float]
"""A peer's constraint ``n·v ≤ bound`` on floats: ``(n_n, n_e, n_d, bound, sysid, distance_m, n·v_j)``."""


def _peer_bound(
    pos: tuple[float, float, float], peer: Peer, config: SafetyConfig, own_sysid: int | None
) -> _PeerBound | None:
    if peer.age_s > config.peer_timeout_s:
        return None
    age_s = max(peer.age_s, 0.0)
    # In float arithmetic: rel = p_j + v_j·age − p, n = rel/|rel|, n·v_j.
    vj_n, vj_e, vj_d = peer.vel_ned_m_s.tolist() if peer.vel_ned_m_s is not None else (0.0, 0.0, 0.0)
    pj_n, pj_e, pj_d = peer.pos_ned_m.tolist()
    p_n, p_e, p_d = pos
    r_n, r_e, r_d = pj_n + vj_n * age_s - p_n, pj_e + vj_e * age_s - p_e, pj_d + vj_d * age_s - p_d
    dist_m = math.sqrt(r_n * r_n + r_e * r_e + r_d * r_d)
    if dist_m > 1e-6:
        n_n, n_e, n_d = r_n / dist_m, r_e / dist_m, r_d / dist_m
    else:  # co-located: a deterministic, opposite choice for the two copters of the pair
        n_n, n_e, n_d = (1.0 if own_sysid is None or own_sysid < peer.sysid else -1.0), 0.0, 0.0
    hold_m = config.hold_distance_m
    if dist_m >= hold_m:
        allowed = brake_speed(dist_m - hold_m, config.separation_decel_m_s2, config.separation_reaction_s)
        if peer.vel_ned_m_s is None:  # it may be closing as fast as we may: take half the closing budget
            allowed *= 0.5
    else:
        allowed = -min(config.separation_push_gain_1_s * (hold_m - dist_m), config.separation_max_push_m_s)
    along_m_s = n_n * vj_n + n_e * vj_e + n_d * vj_d
    return n_n, n_e, n_d, along_m_s + allowed, peer.sysid, dist_m, along_m_s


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
    """The command corrected to keep ``min_separation_m`` from every peer (docs/design/safety.md).

    Returns the corrected velocity and one :class:`Intervention` per peer whose constraint changed the
    command (plus floor/fence ones when those bounded the correction). ``own_vel`` is validated and kept
    for the interface (the braking curve's reaction time models the copter's response); ``own_sysid``
    only breaks the tie of two co-located copters.
    """
    pos = _vec3(own_pos, "own_pos")
    _vec3(own_vel, "own_vel")
    cmd = _vec3(cmd_vel, "cmd_vel")
    home = _home(home_ned_m)
    bounds: list[_PeerBound] = []
    pos_n, pos_e, pos_d = pos.tolist()
    own_ned_m = (pos_n, pos_e, pos_d)
    for peer in sorted(peers, key=lambda p: int(p.sysid)):
        if own_sysid is not None and peer.sysid == own_sysid:
            continue
        bound = _peer_bound(own_ned_m, peer, config, own_sysid)
        if bound is not None:
            bounds.append(bound)
    c_n, c_e, c_d = cmd.tolist()
    if not any(b[0] * c_n + b[1] * c_e + b[2] * c_d > b[3] for b in bounds):
        return cmd, []  # nothing to correct (the floor/fence rules are limit_command's job then)
    cons = [
        _HalfSpace(np.array((n_n, n_e, n_d)), bound, "separation", sysid, dist_m, True, along_m_s)
        for n_n, n_e, n_d, bound, sysid, dist_m, along_m_s in bounds
    ]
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
