"""One control tick's safety: separation, then the limits, for a velocity or a position command."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

from swarm_follow.core.controllers import Command
from swarm_follow.core.safety.config import (
    FenceBreach,
    Intervention,
    Peer,
    SafetyConfig,
    SafetyError,
    _home,
    _vec3,
)
from swarm_follow.core.safety.limits import _cap_speed, limit_command
from swarm_follow.core.safety.separation import separation_correction

__all__ = ["SafetyResult", "apply_safety", "apply_safety_command"]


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
    """:func:`apply_safety` for a controller :class:`~swarm_follow.core.controllers.Command` of either kind.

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
