"""Safety's configuration, the records it takes and returns, its input checks, and the braking curve.

The braking curve (docs/design/safety.md): the largest speed toward a boundary that can still stop before it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

__all__ = [
    "FenceBreach",
    "Intervention",
    "InterventionKind",
    "Peer",
    "SafetyConfig",
    "SafetyError",
    "brake_speed",
]

_EPS = 1e-9


class SafetyError(ValueError):
    """Invalid safety configuration or input (non-finite state, wrong shape, bad value)."""


def _vec3(value: Any, name: str) -> np.ndarray:
    if type(value) is np.ndarray and value.shape == (3,) and value.dtype == np.float64:
        n, e, d = value.tolist()  # the common case: a copy and scalar checks
        if math.isfinite(n) and math.isfinite(e) and math.isfinite(d):
            return value.copy()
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
    """Largest speed toward a boundary ``gap_m`` away that stops before it (docs/design/safety.md).

    ``c·τ + c²/(2a) = gap`` ⇒ ``c = a·(√(τ² + 2·gap/a) − τ)``; 0 when ``gap ≤ 0``.
    """
    if gap_m <= 0.0:
        return 0.0
    if math.isinf(decel_m_s2):
        return math.inf if reaction_s <= 0.0 else gap_m / reaction_s
    return decel_m_s2 * (math.sqrt(reaction_s * reaction_s + 2.0 * gap_m / decel_m_s2) - reaction_s)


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

    @classmethod
    def of_checked(
        cls, sysid: int, pos_ned_m: np.ndarray, vel_ned_m_s: np.ndarray | None, age_s: float
    ) -> Peer:
        """A peer from values its caller has already checked, built without the checks and copies of the
        constructor: an int ``sysid``, finite float64 3-vectors that nobody changes afterwards (shared, not
        copied) and a finite float ``age_s``. For a node's peers, from validated state packets, on every
        control tick."""
        peer = object.__new__(cls)
        peer.__dict__.update(sysid=sysid, pos_ned_m=pos_ned_m, vel_ned_m_s=vel_ned_m_s, age_s=age_s)
        return peer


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
    a_n, a_e, a_d = after.tolist()
    b_n, b_e, b_d = before.tolist()
    return (a_n - b_n, a_e - b_e, a_d - b_d)


def _home(home_ned_m: Any) -> np.ndarray:
    return np.zeros(3) if home_ned_m is None else _vec3(home_ned_m, "home_ned_m")
