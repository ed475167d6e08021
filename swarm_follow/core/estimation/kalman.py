"""``kalman``: a constant-acceleration Kalman filter per axis (filterpy's equations) and a (ψ, ψ̇) filter
on the unwrapped heading, predicted to the follower's now."""

from __future__ import annotations

import math

import numpy as np

from swarm_follow.core.estimation.base import (
    MasterEstimate,
    MasterObservation,
    _EstimatorBase,
    wrap_angle_rad,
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
    gentle flights; tests/core/test_estimation.py measures that comparison.) The estimate at ``now`` is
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
