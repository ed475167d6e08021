"""What every estimator shares: the observation and estimate types, the Estimator protocol, the
one-way clock-offset estimator, and the two packet estimators (``none``: the last packet; ``cv``: constant
velocity from it)."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from swarm_follow.core.geo import wrap_pi

wrap_angle_rad = wrap_pi
"""Wrap an angle to [−π, π) (:func:`swarm_follow.core.geo.wrap_pi`)."""


def _vec3(value: Any, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.shape != (3,):
        raise ValueError(f"{name} must have 3 components (N, E, D), got shape {np.shape(value)}")
    n, e, d = arr.tolist()  # scalar checks: much cheaper than np.all(np.isfinite(arr)) for 3 values
    if not (math.isfinite(n) and math.isfinite(e) and math.isfinite(d)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    return arr


@dataclass(frozen=True)
class MasterObservation:
    """One master state packet as received by a follower (local NED frame).

    ``master_time_s`` is the master's clock at sending (``time_boot_ms / 1000``); ``recv_time_s`` the
    follower's clock at receipt. Arrays are validated and copied (3 finite components) on construction.
    """

    master_time_s: float
    recv_time_s: float
    pos_ned_m: np.ndarray
    vel_ned_m_s: np.ndarray
    acc_ned_m_s2: np.ndarray | None
    heading_rad: float
    heading_rate_rad_s: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "pos_ned_m", _vec3(self.pos_ned_m, "pos_ned_m"))
        object.__setattr__(self, "vel_ned_m_s", _vec3(self.vel_ned_m_s, "vel_ned_m_s"))
        if self.acc_ned_m_s2 is not None:
            object.__setattr__(self, "acc_ned_m_s2", _vec3(self.acc_ned_m_s2, "acc_ned_m_s2"))
        for name in ("master_time_s", "recv_time_s", "heading_rad", "heading_rate_rad_s"):
            value = float(getattr(self, name))
            if not math.isfinite(value):
                raise ValueError(f"{name} must be finite, got {value}")
            object.__setattr__(self, name, value)


@dataclass(frozen=True)
class MasterEstimate:
    """The master's state at follower-clock time ``time_s``.

    ``age_s`` is how old the newest information is at ``time_s`` (after clock-offset correction);
    ``source_master_time_s`` identifies it: the newest packet's ``master_time_s`` (None when unknown).
    """

    pos_ned_m: np.ndarray
    vel_ned_m_s: np.ndarray
    acc_ned_m_s2: np.ndarray
    heading_rad: float
    heading_rate_rad_s: float
    age_s: float
    time_s: float
    source_master_time_s: float | None = None


class Estimator(Protocol):
    """A master predictor. ``update`` with every packet, ``estimate`` on every control tick."""

    name: str

    def update(self, obs: MasterObservation) -> None:
        """Take one packet; ignore packets not newer than the newest (duplicates, out of order)."""
        ...

    def estimate(self, now_s: float) -> MasterEstimate | None:
        """The master's state at follower time ``now_s``; None before the first update."""
        ...

    def reset(self) -> None:
        """Forget everything (including the clock offset)."""
        ...


class ClockOffsetEstimator:
    """Running-minimum estimate of ``offset = recv_time − master_time`` (see the module docstring).

    Parameters
    ----------
    window_s:
        Length of the sliding window, in the follower's clock.
    step_threshold_s:
        An offset sample more than this above the current estimate is a candidate clock step (reboot).
    step_confirm:
        Number of consecutive, mutually consistent candidates that confirm a step.
    assumed_min_latency_s:
        The minimum one-way delay, which the offset absorbs; subtracted when converting master times.
    """

    def __init__(
        self,
        window_s: float = 10.0,
        step_threshold_s: float = 1.0,
        step_confirm: int = 3,
        assumed_min_latency_s: float = 0.0,
    ) -> None:
        if not window_s > 0.0:
            raise ValueError(f"window_s must be > 0, got {window_s}")
        if not step_threshold_s > 0.0:
            raise ValueError(f"step_threshold_s must be > 0, got {step_threshold_s}")
        if int(step_confirm) < 1:
            raise ValueError(f"step_confirm must be ≥ 1, got {step_confirm}")
        if not (math.isfinite(assumed_min_latency_s) and assumed_min_latency_s >= 0.0):
            raise ValueError(f"assumed_min_latency_s must be ≥ 0, got {assumed_min_latency_s}")
        self.window_s = float(window_s)
        self.step_threshold_s = float(step_threshold_s)
        self.step_confirm = int(step_confirm)
        self.assumed_min_latency_s = float(assumed_min_latency_s)
        # Monotonic deque of (recv_time_s, offset_s): offsets increasing from left to right, so the
        # window minimum is the leftmost entry (O(1) amortised per sample).
        self._window: deque[tuple[float, float]] = deque()
        self._candidates: list[tuple[float, float, float]] = []  # (master_time, recv_time, offset)

    @property
    def offset_s(self) -> float | None:
        """The current estimate of ``recv_time − master_time`` (None before the first sample)."""
        return self._window[0][1] if self._window else None

    def reset(self) -> None:
        self._window.clear()
        self._candidates.clear()

    def _push(self, recv_time_s: float, offset_s: float) -> None:
        while self._window and self._window[-1][1] >= offset_s:
            self._window.pop()
        self._window.append((recv_time_s, offset_s))
        while self._window[0][0] < recv_time_s - self.window_s:
            self._window.popleft()

    def update(self, master_time_s: float, recv_time_s: float) -> bool:
        """Add one sample. Returns True when a clock step was confirmed (the window restarted)."""
        if not (math.isfinite(master_time_s) and math.isfinite(recv_time_s)):
            raise ValueError(f"times must be finite, got master {master_time_s}, recv {recv_time_s}")
        sample_s = recv_time_s - master_time_s
        current = self.offset_s
        if current is None:
            self._push(recv_time_s, sample_s)
            return False
        if sample_s > current + self.step_threshold_s:
            cands = self._candidates
            if cands and not (
                master_time_s > cands[-1][0] and abs(sample_s - cands[-1][2]) < self.step_threshold_s
            ):
                cands.clear()
            cands.append((master_time_s, recv_time_s, sample_s))
            if len(cands) >= self.step_confirm:
                self._window.clear()
                for _, recv_s, off_s in cands:
                    self._push(recv_s, off_s)
                cands.clear()
                return True
            return False
        self._candidates.clear()
        self._push(recv_time_s, sample_s)
        return False

    def to_follower_s(self, master_time_s: float) -> float:
        """Convert a master-clock time to the follower's clock (latency-compensated send time)."""
        offset = self.offset_s
        if offset is None:
            raise RuntimeError("no clock offset yet: call update() first")
        return master_time_s + offset - self.assumed_min_latency_s

    def to_master_s(self, follower_time_s: float) -> float:
        """Convert a follower-clock time to the master's clock."""
        offset = self.offset_s
        if offset is None:
            raise RuntimeError("no clock offset yet: call update() first")
        return follower_time_s - offset + self.assumed_min_latency_s


class _EstimatorBase:
    """Shared bookkeeping: clock offset, ordering, horizon cap."""

    name = "base"

    def __init__(
        self,
        window_s: float = 10.0,
        assumed_min_latency_s: float = 0.0,
        max_horizon_s: float = 5.0,
        step_threshold_s: float = 1.0,
    ) -> None:
        if not max_horizon_s >= 0.0:
            raise ValueError(f"max_horizon_s must be ≥ 0, got {max_horizon_s}")
        self.clock = ClockOffsetEstimator(
            window_s=window_s,
            step_threshold_s=step_threshold_s,
            assumed_min_latency_s=assumed_min_latency_s,
        )
        self.max_horizon_s = float(max_horizon_s)
        self._newest_master_s: float | None = None

    def reset(self) -> None:
        self.clock.reset()
        self._newest_master_s = None
        self._reset_state()

    def _reset_state(self) -> None:
        raise NotImplementedError

    def _accept(self, obs: MasterObservation) -> None:
        raise NotImplementedError

    def update(self, obs: MasterObservation) -> None:
        stepped = self.clock.update(obs.master_time_s, obs.recv_time_s)
        if stepped:
            self._newest_master_s = None
            self._reset_state()
        if self._newest_master_s is not None and obs.master_time_s <= self._newest_master_s:
            return  # duplicate or out of order (or an unconfirmed clock step)
        self._newest_master_s = obs.master_time_s
        self._accept(obs)

    def _horizon(self, now_s: float) -> tuple[float, float]:
        """(master-clock time of now, age of the newest packet)."""
        assert self._newest_master_s is not None
        now_master_s = self.clock.to_master_s(now_s)
        return now_master_s, now_master_s - self._newest_master_s

    def _clip(self, dt_s: float) -> float:
        return min(max(dt_s, 0.0), self.max_horizon_s)


class LastPacketEstimator(_EstimatorBase):
    """``none``: the newest packet as is, no prediction (thesis v0 and v3)."""

    name = "none"

    def __init__(self, **kwargs: float) -> None:
        super().__init__(**kwargs)
        self._last: MasterObservation | None = None

    def _reset_state(self) -> None:
        self._last = None

    def _accept(self, obs: MasterObservation) -> None:
        self._last = obs

    def estimate(self, now_s: float) -> MasterEstimate | None:
        obs = self._last
        if obs is None:
            return None
        _, age_s = self._horizon(now_s)
        acc = obs.acc_ned_m_s2 if obs.acc_ned_m_s2 is not None else np.zeros(3)
        return MasterEstimate(
            pos_ned_m=obs.pos_ned_m.copy(),
            vel_ned_m_s=obs.vel_ned_m_s.copy(),
            acc_ned_m_s2=acc.copy(),
            heading_rad=wrap_angle_rad(obs.heading_rad),
            heading_rate_rad_s=obs.heading_rate_rad_s,
            age_s=age_s,
            time_s=now_s,
            source_master_time_s=self._newest_master_s,
        )


class ConstantVelocityEstimator(LastPacketEstimator):
    """``cv``: ``p(now) = p + v·Δt``, ``ψ(now) = ψ + ψ̇·Δt``, ``Δt = now − t_sent`` (thesis v1).

    The packet's acceleration (if any) is passed through unchanged but not used in the prediction.
    """

    name = "cv"

    def estimate(self, now_s: float) -> MasterEstimate | None:
        obs = self._last
        if obs is None:
            return None
        _, age_s = self._horizon(now_s)
        dt_s = self._clip(age_s)
        acc = obs.acc_ned_m_s2 if obs.acc_ned_m_s2 is not None else np.zeros(3)
        return MasterEstimate(
            pos_ned_m=obs.pos_ned_m + obs.vel_ned_m_s * dt_s,
            vel_ned_m_s=obs.vel_ned_m_s.copy(),
            acc_ned_m_s2=acc.copy(),
            heading_rad=wrap_angle_rad(obs.heading_rad + obs.heading_rate_rad_s * dt_s),
            heading_rate_rad_s=obs.heading_rate_rad_s,
            age_s=age_s,
            time_s=now_s,
            source_master_time_s=self._newest_master_s,
        )
