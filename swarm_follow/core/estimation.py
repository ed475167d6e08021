"""Master-state estimators: what the follower believes the master is doing *now*.

The master broadcasts its state (position, velocity, optionally acceleration, heading and heading rate in
the local NED frame) stamped with its own clock, ``master_time_s`` (the packet's ``time_boot_ms / 1000``).
The follower receives it ``recv_time_s`` later on its own clock, after a network delay, sometimes out of
order, duplicated or not at all. On every control tick the follower asks an :class:`Estimator` for the
master's state at its current time ``now_s``.

Clock offset
------------
The two clocks are unrelated (the master's counts from its boot). For every packet

    recv_time_s = master_time_s + c + d,

with ``c`` the unknown clock difference and ``d ≥ d_min`` the one-way delay. :class:`ClockOffsetEstimator`
estimates ``offset = min(recv_time_s − master_time_s)`` over a sliding window: the minimum filters the
delay's jitter (which only ever adds) and converges to ``c + d_min``. The minimum latency ``d_min`` is
therefore *absorbed* into the offset and cannot be observed from one-way timestamps; give it as
``assumed_min_latency_s`` to compensate it. A packet's send time on the follower's clock is

    t_sent = master_time_s + offset − assumed_min_latency_s.

Clock drift (tens of ppm between crystals, < 1 ms over the default 10 s window) is tracked by the window
sliding. A master reboot steps its clock back (``time_boot_ms`` restarts near 0): the new packets then look
older than the newest one and their offset samples jump up by much more than any jitter. After
``step_confirm`` consecutive such samples (strictly increasing master times, mutually consistent) the
estimator restarts its window on the new clock and reports the step; the estimators then drop their state
and start again from the new packets. A single late packet cannot trigger this (it is not followed by
consistent ones), and a clock that steps *forward* is taken at once because it lowers the minimum.

Internally every estimator works in the master's clock (its filter never needs re-stamping when the offset
estimate improves) and converts ``now_s`` with ``t_master = now_s − offset + assumed_min_latency_s``; the
estimate's ``age_s = t_master − newest master_time_s`` is how old the newest information is.

Estimators (registry :data:`ESTIMATORS`)
---------------------------------------
- ``none``: the last packet as is (thesis v0/v3).
- ``cv``: constant velocity from the last packet, ``p(now) = p + v·(now − t_sent)``, heading
  ``ψ + ψ̇·(now − t_sent)`` (thesis v1's prediction).
- ``kalman``: a constant-acceleration Kalman filter per axis (filterpy's equations, see :class:`_Kalman`),
  white-noise jerk process noise, fusing position, velocity and (when sent) acceleration, predicted to
  ``now``; heading by a 2-state (ψ, ψ̇) Kalman filter on the unwrapped heading.

The prediction horizon is capped at ``max_horizon_s``: beyond it the estimate holds the state predicted to
the cap (the lost-master logic acts on ``age_s``, not the estimator).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from swarm_follow.core.geo import wrap_pi_mod

__all__ = [
    "ESTIMATORS",
    "ClockOffsetEstimator",
    "ConstantVelocityEstimator",
    "Estimator",
    "KalmanEstimator",
    "LastPacketEstimator",
    "MasterEstimate",
    "MasterObservation",
    "estimator_names",
    "make_estimator",
    "wrap_angle_rad",
]


wrap_angle_rad = wrap_pi_mod
"""Wrap an angle to [−π, π) (:func:`swarm_follow.core.geo.wrap_pi_mod`)."""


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


def _ca_transition(dt_s: float) -> np.ndarray:
    """9×9 constant-acceleration transition, state ordered [p_N, v_N, a_N, p_E, v_E, a_E, p_D, v_D, a_D]."""
    f = np.eye(9)
    for i in (0, 3, 6):
        f[i, i + 1] = f[i + 1, i + 2] = dt_s
        f[i, i + 2] = 0.5 * dt_s * dt_s
    return f


def _prediction_transition(dt_s: float, accel_decay_s: float) -> np.ndarray:
    """Transition used to predict to *now*: constant acceleration, or with ``accel_decay_s > 0`` the
    acceleration decaying as ``e^{−t/τa}`` (Singer's model): per axis, with ``ε = e^{−Δt/τa}``,

        p += v·Δt + a·τa²·(Δt/τa − 1 + ε),   v += a·τa·(1 − ε),   a ← a·ε.
    """
    if accel_decay_s <= 0.0:
        return _ca_transition(dt_s)
    tau = accel_decay_s
    eps = math.exp(-dt_s / tau)
    f = np.eye(9)
    for i in (0, 3, 6):
        f[i, i + 1] = dt_s
        f[i, i + 2] = tau * tau * (dt_s / tau - 1.0 + eps)
        f[i + 1, i + 2] = tau * (1.0 - eps)
        f[i + 2, i + 2] = eps
    return f


def _white_jerk_q(dt_s: float, q_axes: tuple[float, float, float]) -> np.ndarray:
    """9×9 block-diagonal ``Q`` of white-noise jerk (PSD ``q`` per axis); the same matrix as filterpy's
    ``Q_continuous_white_noise(dim=3)``, written out because that helper costs ~0.25 ms a call."""
    d2, d3 = dt_s * dt_s, dt_s * dt_s * dt_s
    block = np.array(
        [
            [d3 * d2 / 20.0, d2 * d2 / 8.0, d3 / 6.0],
            [d2 * d2 / 8.0, d3 / 3.0, d2 / 2.0],
            [d3 / 6.0, d2 / 2.0, dt_s],
        ]
    )
    q = np.zeros((9, 9))
    for axis, spectral in enumerate(q_axes):
        q[3 * axis : 3 * axis + 3, 3 * axis : 3 * axis + 3] = spectral * block
    return q


def _white_accel_q(dt_s: float, spectral: float) -> np.ndarray:
    """2×2 ``Q`` of white-noise acceleration for a ``[x, ẋ]`` state (``Q_continuous_white_noise(dim=2)``)."""
    return spectral * np.array([[dt_s**3 / 3.0, dt_s**2 / 2.0], [dt_s**2 / 2.0, dt_s]])


class _Kalman:
    """A linear Kalman filter with filterpy's ``KalmanFilter.predict``/``update`` equations, operation for
    operation (so the numbers are identical), without its per-call bookkeeping (prior/posterior copies, a
    ``deepcopy`` of ``z``, likelihood caches), which cost more than the algebra for these small matrices:

        predict:  x = F x,  P = F P Fᵀ + Q
        update:   y = z − H x,  S = H P Hᵀ + R,  K = P Hᵀ S⁻¹,  x = x + K y,
                  P = (I − K H) P (I − K H)ᵀ + K R Kᵀ   (Joseph form)
    """

    __slots__ = ("H", "P", "R", "_eye", "x")

    def __init__(
        self, x: np.ndarray, p: np.ndarray, h: np.ndarray | None = None, r: np.ndarray | None = None
    ):
        self.x = x
        self.P = p
        self.H = h
        self.R = r
        self._eye = np.eye(x.shape[0])

    def predict(self, f: np.ndarray, q: np.ndarray) -> None:
        self.x = np.dot(f, self.x)
        self.P = np.dot(np.dot(f, self.P), f.T) + q

    def update(self, z: np.ndarray, r: np.ndarray | None = None, h: np.ndarray | None = None) -> None:
        if r is None:
            r = self.R
        if h is None:
            h = self.H
        assert r is not None and h is not None
        y = z - np.dot(h, self.x)
        pht = np.dot(self.P, h.T)
        s = np.dot(h, pht) + r
        k = np.dot(pht, np.linalg.inv(s))
        self.x = self.x + np.dot(k, y)
        i_kh = self._eye - np.dot(k, h)
        self.P = np.dot(np.dot(i_kh, self.P), i_kh.T) + np.dot(np.dot(k, r), k.T)


class KalmanEstimator(_EstimatorBase):
    """``kalman``: constant-acceleration Kalman filter per axis, white-noise jerk (:class:`_Kalman`).

    Per axis the state is ``x = [p, v, a]ᵀ`` and between packets (master-clock step ``Δt``)

        x⁻ = F x,      F = [[1, Δt, Δt²/2], [0, 1, Δt], [0, 0, 1]]
        P⁻ = F P Fᵀ + Q,  Q = q·[[Δt⁵/20, Δt⁴/8, Δt³/6], [Δt⁴/8, Δt³/3, Δt²/2], [Δt³/6, Δt²/2, Δt]]

    (``Q`` of a continuous white-noise jerk of power spectral density ``q``). A packet measures
    ``z = H x + w``, ``w ~ N(0, R)``, ``H`` selecting p and v (and a when sent), ``R`` diagonal with the
    documented sensor standard deviations, and the update is the textbook one:

        y = z − H x⁻,  S = H P⁻ Hᵀ + R,  K = P⁻ Hᵀ S⁻¹,  x = x⁻ + K y,  P = (I − K H) P⁻.

    Process noise from the jerk limit: ArduCopter shapes its motion with PSC_JERK_XY / PSC_JERK_Z (default
    5 m/s³), so over a sample period ``T`` the acceleration changes by at most ``Δa_M = j_max·T``.
    Bar-Shalom's rule for this (Wiener-process acceleration) model takes the process-noise standard
    deviation per sample ``σ = 0.5·Δa_M``, i.e. the continuous PSD ``q = σ²/T = 0.25·j_max²·T`` (m²/s⁵),
    with ``T = nominal_period_s`` (0.1 s, the default broadcast period): ``q = 0.625`` for 5 m/s³. (A larger
    q, e.g. matching a 1 s period, extrapolates noisy acceleration over long gaps and loses to ``cv`` on
    gentle flights; tests/test_estimation.py measures that comparison.) The estimate at ``now`` is
    ``F(now − t_k) x_k`` (the filter itself is not advanced by ``estimate``).

    Predicting to ``now`` over a long horizon (1 s packets, losses), a constant acceleration overshoots at
    the end of every manoeuvre: ArduCopter's jerk-limited shaping reverses an acceleration within about
    ``2a/j`` = 1 s (2.5 m/s², 5 m/s³). So the prediction (not the filter) lets the acceleration decay as
    ``e^{−t/τa}``, ``τa = accel_decay_s`` = 1 s (Singer's model; 0 = constant acceleration). Measured on the
    embedded simulator (upv_followme, ffpid with the acceleration command): 1 s packets, slot RMS 2.74 m
    with constant acceleration, 1.58 m with τa = 1 s (1.64 m with 2 s, 1.91 m with 0.5 s); 0.1 s packets,
    0.266 m either way.

    Heading: a 2-state filter ``[ψ, ψ̇]`` (constant rate, white angular acceleration of PSD
    ``q_psi = 0.25·yaw_accel²·T``, same rule) on the unwrapped heading: the heading residual is wrapped to
    [−π, π) before the update, so the state stays continuous across ±π.
    """

    name = "kalman"

    def __init__(
        self,
        jerk_h_m_s3: float = 5.0,
        jerk_v_m_s3: float = 5.0,
        nominal_period_s: float = 0.1,
        pos_std_m: float = 0.3,
        vel_std_m_s: float = 0.2,
        acc_std_m_s2: float = 0.5,
        yaw_accel_rad_s2: float = 1.0,
        heading_std_rad: float = 0.02,
        heading_rate_std_rad_s: float = 0.05,
        accel_decay_s: float = 1.0,
        **kwargs: float,
    ) -> None:
        super().__init__(**kwargs)
        if not (math.isfinite(accel_decay_s) and accel_decay_s >= 0.0):
            raise ValueError(f"accel_decay_s must be ≥ 0, got {accel_decay_s}")
        self.accel_decay_s = float(accel_decay_s)
        values = {
            "jerk_h_m_s3": jerk_h_m_s3,
            "jerk_v_m_s3": jerk_v_m_s3,
            "nominal_period_s": nominal_period_s,
            "pos_std_m": pos_std_m,
            "vel_std_m_s": vel_std_m_s,
            "acc_std_m_s2": acc_std_m_s2,
            "yaw_accel_rad_s2": yaw_accel_rad_s2,
            "heading_std_rad": heading_std_rad,
            "heading_rate_std_rad_s": heading_rate_std_rad_s,
        }
        for key, value in values.items():
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{key} must be a finite number > 0, got {value}")
        self.q_h = 0.25 * jerk_h_m_s3**2 * nominal_period_s
        self.q_v = 0.25 * jerk_v_m_s3**2 * nominal_period_s
        self.q_psi = 0.25 * yaw_accel_rad_s2**2 * nominal_period_s
        self.pos_std_m = pos_std_m
        self.vel_std_m_s = vel_std_m_s
        self.acc_std_m_s2 = acc_std_m_s2
        self.heading_std_rad = heading_std_rad
        self.heading_rate_std_rad_s = heading_rate_std_rad_s
        # Measurement models: z = [p, v] per axis (H picks rows 0, 1 of each [p, v, a] block), or [p, v, a].
        self._h_pv = np.eye(9)[[0, 1, 3, 4, 6, 7]]
        self._r_pv = np.diag(np.tile([pos_std_m, vel_std_m_s], 3) ** 2)
        self._h_pva = np.eye(9)
        self._r_pva = np.diag(np.tile([pos_std_m, vel_std_m_s, acc_std_m_s2], 3) ** 2)
        self._kf: _Kalman | None = None
        self._kf_psi: _Kalman | None = None
        self._q_key: tuple[float, ...] = ()  # the last step's F and Q, reused while the period repeats
        self._q_cache: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
        self._t_master_s = 0.0

    def _reset_state(self) -> None:
        self._kf = None
        self._kf_psi = None

    def _q(self, dt_s: float) -> np.ndarray:
        return _white_jerk_q(dt_s, (self.q_h, self.q_h, self.q_v))

    def _init(self, obs: MasterObservation) -> None:
        acc = obs.acc_ned_m_s2 if obs.acc_ned_m_s2 is not None else np.zeros(3)
        acc_var = self.acc_std_m_s2**2 if obs.acc_ned_m_s2 is not None else 5.0**2
        self._kf = _Kalman(
            np.column_stack([obs.pos_ned_m, obs.vel_ned_m_s, acc]).reshape(9, 1),
            np.diag(np.tile([self.pos_std_m**2, self.vel_std_m_s**2, acc_var], 3)),
        )
        self._kf_psi = _Kalman(
            np.array([[obs.heading_rad], [obs.heading_rate_rad_s]]),
            np.diag([self.heading_std_rad**2, self.heading_rate_std_rad_s**2]),
            h=np.eye(2),
            r=np.diag([self.heading_std_rad**2, self.heading_rate_std_rad_s**2]),
        )
        self._t_master_s = obs.master_time_s

    def _accept(self, obs: MasterObservation) -> None:
        kf, kp = self._kf, self._kf_psi
        if kf is None or kp is None:
            self._init(obs)
            return
        dt_s = obs.master_time_s - self._t_master_s
        self._t_master_s = obs.master_time_s
        key = (dt_s, self.q_h, self.q_v, self.q_psi)
        if key != self._q_key or self._q_cache is None:  # F and Q depend on these only (used read-only)
            self._q_cache = (
                _ca_transition(dt_s),
                self._q(dt_s),
                np.array([[1.0, dt_s], [0.0, 1.0]]),
                _white_accel_q(dt_s, self.q_psi),
            )
            self._q_key = key
        f, q, f_psi, q_psi = self._q_cache
        kf.predict(f, q)
        if obs.acc_ned_m_s2 is not None:
            z = np.column_stack([obs.pos_ned_m, obs.vel_ned_m_s, obs.acc_ned_m_s2]).reshape(9, 1)
            kf.update(z, r=self._r_pva, h=self._h_pva)
        else:
            z = np.column_stack([obs.pos_ned_m, obs.vel_ned_m_s]).reshape(6, 1)
            kf.update(z, r=self._r_pv, h=self._h_pv)
        kp.predict(f_psi, q_psi)
        psi_pred = float(kp.x[0, 0])
        z_psi = psi_pred + wrap_angle_rad(obs.heading_rad - psi_pred)  # unwrap next to the prediction
        kp.update(np.array([[z_psi], [obs.heading_rate_rad_s]]))

    def estimate(self, now_s: float) -> MasterEstimate | None:
        kf, kp = self._kf, self._kf_psi
        if kf is None or kp is None:
            return None
        now_master_s, age_s = self._horizon(now_s)
        dt_s = self._clip(now_master_s - self._t_master_s)
        x = (_prediction_transition(dt_s, self.accel_decay_s) @ kf.x).reshape(3, 3)  # rows N, E, D; p, v, a
        psi = float(kp.x[0, 0] + kp.x[1, 0] * dt_s)
        return MasterEstimate(
            pos_ned_m=x[:, 0].copy(),
            vel_ned_m_s=x[:, 1].copy(),
            acc_ned_m_s2=x[:, 2].copy(),
            heading_rad=wrap_angle_rad(psi),
            heading_rate_rad_s=float(kp.x[1, 0]),
            age_s=age_s,
            time_s=now_s,
            source_master_time_s=self._newest_master_s,
        )


ESTIMATORS: dict[str, Callable[..., Estimator]] = {
    "none": LastPacketEstimator,
    "cv": ConstantVelocityEstimator,
    "kalman": KalmanEstimator,
}
"""Estimator factories by name; keyword parameters are passed through (see each class)."""


def estimator_names() -> list[str]:
    """The registered estimator names, in registry order."""
    return list(ESTIMATORS)


def make_estimator(name: str, **params: Any) -> Estimator:
    """Build an estimator by name. Raises ValueError for an unknown name or invalid parameters.

    Common parameters: ``window_s``, ``assumed_min_latency_s``, ``max_horizon_s``, ``step_threshold_s``;
    ``kalman`` adds its noise parameters (see :class:`KalmanEstimator`).
    """
    factory = ESTIMATORS.get(name)
    if factory is None:
        raise ValueError(f"unknown estimator {name!r}; choose one of: {', '.join(ESTIMATORS)}")
    try:
        converted = {key: float(value) for key, value in params.items()}
    except (TypeError, ValueError) as exc:
        raise ValueError(f"estimator {name!r}: parameters must be numbers, got {params}") from exc
    try:
        return factory(**converted)
    except TypeError as exc:
        raise ValueError(f"estimator {name!r}: invalid parameters {sorted(params)}: {exc}") from exc
