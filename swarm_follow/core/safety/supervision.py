"""Lost-master supervision: following, holding, then the lost action; the blend back into following."""

from __future__ import annotations

import enum
import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from swarm_follow.core.safety.config import SafetyError, _finite, _vec3

__all__ = [
    "LOST_ACTIONS",
    "MAX_MASTER_TIMEOUT_S",
    "MAX_PERIOD_S",
    "LostMasterMonitor",
    "MasterLinkState",
    "Transition",
    "blend_velocity",
    "default_master_timeout_s",
]

LOST_ACTIONS = ("hold", "land", "rtl")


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
    """Lost-master state machine (docs/design/safety.md). Times are seconds on the node's monotonic clock.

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
