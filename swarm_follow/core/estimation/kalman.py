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


# --- the scalar filter (per axis) ---------------------------------------------------------------------
# The 9-state filter above is block-diagonal: F, Q, H and R act on each axis's [p, v, a] alone and the
# initial P is diagonal, so the blocks of P between axes stay exactly zero. The per-tick filter is therefore
# run per axis on Python floats (state (p, v, a), symmetric covariance as its 6 upper entries
# (P00, P01, P02, P11, P12, P22)), with the same equations; only the float operation order differs from
# the matrix form (numpy's, kept in :class:`_Kalman` and :class:`_MatrixKalmanEstimator`, which the tests
# pin this against).

_Cov3 = tuple[float, float, float, float, float, float]
_Vec3 = tuple[float, float, float]


def _predict_axis(x: _Vec3, cov: _Cov3, dt_s: float, half_dt2: float, q: _Cov3) -> tuple[_Vec3, _Cov3]:
    """``x = F x``, ``P = F P Fᵀ + Q`` for one axis, ``F = [[1, Δt, Δt²/2], [0, 1, Δt], [0, 0, 1]]``."""
    p, v, a = x
    c00, c01, c02, c11, c12, c22 = cov
    # Rows of F P.
    f00 = c00 + dt_s * c01 + half_dt2 * c02
    f01 = c01 + dt_s * c11 + half_dt2 * c12
    f02 = c02 + dt_s * c12 + half_dt2 * c22
    f11 = c11 + dt_s * c12
    f12 = c12 + dt_s * c22
    return (
        (p + dt_s * v + half_dt2 * a, v + dt_s * a, a),
        (
            f00 + dt_s * f01 + half_dt2 * f02 + q[0],
            f01 + dt_s * f02 + q[1],
            f02 + q[2],
            f11 + dt_s * f12 + q[3],
            f12 + q[4],
            c22 + q[5],
        ),
    )


def _joseph_axis(
    cov: _Cov3,
    k: tuple[float, float, float, float, float, float, float, float, float],
    r: _Vec3,
) -> _Cov3:
    """``P = (I − K H) P (I − K H)ᵀ + K R Kᵀ`` for one axis; ``K`` row-major 3×3 with the columns of the
    unmeasured components zero (so ``K H`` is ``K``), ``R`` diagonal (0 for an unmeasured component)."""
    c00, c01, c02, c11, c12, c22 = cov
    k00, k01, k02, k10, k11, k12, k20, k21, k22 = k
    m00, m01, m02 = 1.0 - k00, -k01, -k02
    m10, m11, m12 = -k10, 1.0 - k11, -k12
    m20, m21, m22 = -k20, -k21, 1.0 - k22
    # A = M P (row-major).
    a00 = m00 * c00 + m01 * c01 + m02 * c02
    a01 = m00 * c01 + m01 * c11 + m02 * c12
    a02 = m00 * c02 + m01 * c12 + m02 * c22
    a10 = m10 * c00 + m11 * c01 + m12 * c02
    a11 = m10 * c01 + m11 * c11 + m12 * c12
    a12 = m10 * c02 + m11 * c12 + m12 * c22
    a20 = m20 * c00 + m21 * c01 + m22 * c02
    a21 = m20 * c01 + m21 * c11 + m22 * c12
    a22 = m20 * c02 + m21 * c12 + m22 * c22
    r0, r1, r2 = r
    return (
        a00 * m00 + a01 * m01 + a02 * m02 + (k00 * r0 * k00 + k01 * r1 * k01 + k02 * r2 * k02),
        a00 * m10 + a01 * m11 + a02 * m12 + (k00 * r0 * k10 + k01 * r1 * k11 + k02 * r2 * k12),
        a00 * m20 + a01 * m21 + a02 * m22 + (k00 * r0 * k20 + k01 * r1 * k21 + k02 * r2 * k22),
        a10 * m10 + a11 * m11 + a12 * m12 + (k10 * r0 * k10 + k11 * r1 * k11 + k12 * r2 * k12),
        a10 * m20 + a11 * m21 + a12 * m22 + (k10 * r0 * k20 + k11 * r1 * k21 + k12 * r2 * k22),
        a20 * m20 + a21 * m21 + a22 * m22 + (k20 * r0 * k20 + k21 * r1 * k21 + k22 * r2 * k22),
    )


def _update_axis_pv(
    x: _Vec3, cov: _Cov3, z_p: float, z_v: float, r_p: float, r_v: float
) -> tuple[_Vec3, _Cov3]:
    """Kalman update of one axis by a measured ``[p, v]`` (``H`` = the first two rows of ``I``)."""
    c00, c01, c02, c11, c12, _ = cov
    s00, s01, s11 = c00 + r_p, c01, c11 + r_v
    det = s00 * s11 - s01 * s01
    i00, i01, i11 = s11 / det, -s01 / det, s00 / det
    k00, k01 = c00 * i00 + c01 * i01, c00 * i01 + c01 * i11
    k10, k11 = c01 * i00 + c11 * i01, c01 * i01 + c11 * i11
    k20, k21 = c02 * i00 + c12 * i01, c02 * i01 + c12 * i11
    p, v, a = x
    y_p, y_v = z_p - p, z_v - v
    return (
        (p + (k00 * y_p + k01 * y_v), v + (k10 * y_p + k11 * y_v), a + (k20 * y_p + k21 * y_v)),
        _joseph_axis(cov, (k00, k01, 0.0, k10, k11, 0.0, k20, k21, 0.0), (r_p, r_v, 0.0)),
    )


def _update_axis_pva(x: _Vec3, cov: _Cov3, z: _Vec3, r: _Vec3) -> tuple[_Vec3, _Cov3]:
    """Kalman update of one axis by a measured ``[p, v, a]`` (``H = I``)."""
    c00, c01, c02, c11, c12, c22 = cov
    s00, s01, s02, s11, s12, s22 = c00 + r[0], c01, c02, c11 + r[1], c12, c22 + r[2]
    # S⁻¹ of the symmetric S by its cofactors.
    j00 = s11 * s22 - s12 * s12
    j01 = s02 * s12 - s01 * s22
    j02 = s01 * s12 - s02 * s11
    det = s00 * j00 + s01 * j01 + s02 * j02
    i00, i01, i02 = j00 / det, j01 / det, j02 / det
    i11 = (s00 * s22 - s02 * s02) / det
    i12 = (s01 * s02 - s00 * s12) / det
    i22 = (s00 * s11 - s01 * s01) / det
    k = (
        c00 * i00 + c01 * i01 + c02 * i02,
        c00 * i01 + c01 * i11 + c02 * i12,
        c00 * i02 + c01 * i12 + c02 * i22,
        c01 * i00 + c11 * i01 + c12 * i02,
        c01 * i01 + c11 * i11 + c12 * i12,
        c01 * i02 + c11 * i12 + c12 * i22,
        c02 * i00 + c12 * i01 + c22 * i02,
        c02 * i01 + c12 * i11 + c22 * i12,
        c02 * i02 + c12 * i12 + c22 * i22,
    )
    p, v, a = x
    y0, y1, y2 = z[0] - p, z[1] - v, z[2] - a
    return (
        (
            p + (k[0] * y0 + k[1] * y1 + k[2] * y2),
            v + (k[3] * y0 + k[4] * y1 + k[5] * y2),
            a + (k[6] * y0 + k[7] * y1 + k[8] * y2),
        ),
        _joseph_axis(cov, k, r),
    )


def _heading_step(
    x: tuple[float, float],
    cov: tuple[float, float, float],
    dt_s: float,
    q: tuple[float, float, float],
    z_psi_of: float,
    z_rate: float,
    r: tuple[float, float],
) -> tuple[tuple[float, float], tuple[float, float, float]]:
    """Predict and update the ``[ψ, ψ̇]`` filter (``F = [[1, Δt], [0, 1]]``, ``H = I``, Joseph form);
    ``z_psi_of`` is the measured heading, unwrapped next to the predicted one here."""
    psi, rate = x
    c00, c01, c11 = cov
    f00 = c00 + dt_s * c01
    f01 = c01 + dt_s * c11
    psi = psi + dt_s * rate
    c00, c01, c11 = f00 + dt_s * f01 + q[0], f01 + q[1], c11 + q[2]
    z_psi = psi + wrap_angle_rad(z_psi_of - psi)  # unwrap next to the prediction
    r0, r1 = r
    s00, s01, s11 = c00 + r0, c01, c11 + r1
    det = s00 * s11 - s01 * s01
    i00, i01, i11 = s11 / det, -s01 / det, s00 / det
    k00, k01 = c00 * i00 + c01 * i01, c00 * i01 + c01 * i11
    k10, k11 = c01 * i00 + c11 * i01, c01 * i01 + c11 * i11
    y0, y1 = z_psi - psi, z_rate - rate
    m00, m01, m10, m11 = 1.0 - k00, -k01, -k10, 1.0 - k11
    a00 = m00 * c00 + m01 * c01
    a01 = m00 * c01 + m01 * c11
    a10 = m10 * c00 + m11 * c01
    a11 = m10 * c01 + m11 * c11
    return (
        (psi + (k00 * y0 + k01 * y1), rate + (k10 * y0 + k11 * y1)),
        (
            a00 * m00 + a01 * m01 + (k00 * r0 * k00 + k01 * r1 * k01),
            a00 * m10 + a01 * m11 + (k00 * r0 * k10 + k01 * r1 * k11),
            a10 * m10 + a11 * m11 + (k10 * r0 * k10 + k11 * r1 * k11),
        ),
    )


def _jerk_q_axis(dt_s: float, spectral: float) -> _Cov3:
    """One axis's block of :func:`_white_jerk_q` (same operations), upper entries."""
    d2, d3 = dt_s * dt_s, dt_s * dt_s * dt_s
    return (
        spectral * (d3 * d2 / 20.0),
        spectral * (d2 * d2 / 8.0),
        spectral * (d3 / 6.0),
        spectral * (d3 / 3.0),
        spectral * (d2 / 2.0),
        spectral * dt_s,
    )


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
        self._r_p = pos_std_m**2
        self._r_v = vel_std_m_s**2
        self._r_axis_pva = (pos_std_m**2, vel_std_m_s**2, acc_std_m_s2**2)
        self._r_psi = (heading_std_rad**2, heading_rate_std_rad_s**2)
        self._x: list[_Vec3] = []  # per axis N, E, D: (p, v, a); empty before the first packet
        self._cov: list[_Cov3] = []  # per axis: P's upper entries (P00, P01, P02, P11, P12, P22)
        self._x_psi = (0.0, 0.0)
        self._cov_psi = (0.0, 0.0, 0.0)  # (P00, P01, P11)
        self._q_key: tuple[float, ...] = ()  # the last step's Q, reused while the period repeats
        self._q_axes: tuple[_Cov3, _Cov3, _Cov3] | None = None
        self._q_psi_step: tuple[float, float, float] | None = None
        self._t_master_s = 0.0

    def _reset_state(self) -> None:
        self._x = []
        self._cov = []

    def _init(self, obs: MasterObservation) -> None:
        acc = obs.acc_ned_m_s2.tolist() if obs.acc_ned_m_s2 is not None else [0.0, 0.0, 0.0]
        acc_var = self.acc_std_m_s2**2 if obs.acc_ned_m_s2 is not None else 5.0**2
        pos, vel = obs.pos_ned_m.tolist(), obs.vel_ned_m_s.tolist()
        self._x = [(pos[i], vel[i], acc[i]) for i in range(3)]
        self._cov = [(self.pos_std_m**2, 0.0, 0.0, self.vel_std_m_s**2, 0.0, acc_var)] * 3
        self._x_psi = (obs.heading_rad, obs.heading_rate_rad_s)
        self._cov_psi = (self.heading_std_rad**2, 0.0, self.heading_rate_std_rad_s**2)
        self._t_master_s = obs.master_time_s

    def _accept(self, obs: MasterObservation) -> None:
        if not self._x:
            self._init(obs)
            return
        dt_s = obs.master_time_s - self._t_master_s
        self._t_master_s = obs.master_time_s
        key = (dt_s, self.q_h, self.q_v, self.q_psi)
        q_axes, q_psi = self._q_axes, self._q_psi_step
        if key != self._q_key or q_axes is None or q_psi is None:  # Q depends on these only
            q_h = _jerk_q_axis(dt_s, self.q_h)
            q_axes = (q_h, q_h, _jerk_q_axis(dt_s, self.q_v))
            spectral = self.q_psi  # :func:`_white_accel_q`
            q_psi = (spectral * (dt_s**3 / 3.0), spectral * (dt_s**2 / 2.0), spectral * dt_s)
            self._q_axes, self._q_psi_step, self._q_key = q_axes, q_psi, key
        half_dt2 = 0.5 * dt_s * dt_s
        pos, vel = obs.pos_ned_m.tolist(), obs.vel_ned_m_s.tolist()
        xs, covs = self._x, self._cov
        if obs.acc_ned_m_s2 is not None:
            acc = obs.acc_ned_m_s2.tolist()
            r = self._r_axis_pva
            for i in range(3):
                x, cov = _predict_axis(xs[i], covs[i], dt_s, half_dt2, q_axes[i])
                xs[i], covs[i] = _update_axis_pva(x, cov, (pos[i], vel[i], acc[i]), r)
        else:
            r_p, r_v = self._r_p, self._r_v
            for i in range(3):
                x, cov = _predict_axis(xs[i], covs[i], dt_s, half_dt2, q_axes[i])
                xs[i], covs[i] = _update_axis_pv(x, cov, pos[i], vel[i], r_p, r_v)
        self._x_psi, self._cov_psi = _heading_step(
            self._x_psi,
            self._cov_psi,
            dt_s,
            q_psi,
            obs.heading_rad,
            obs.heading_rate_rad_s,
            self._r_psi,
        )

    def estimate(self, now_s: float) -> MasterEstimate | None:
        if not self._x:
            return None
        now_master_s, age_s = self._horizon(now_s)
        dt_s = self._clip(now_master_s - self._t_master_s)
        tau = self.accel_decay_s
        if tau <= 0.0:  # constant acceleration (:func:`_ca_transition`)
            c_pa, c_va, c_aa = 0.5 * dt_s * dt_s, dt_s, 1.0
        else:  # decaying acceleration (:func:`_prediction_transition`)
            eps = math.exp(-dt_s / tau)
            c_pa, c_va, c_aa = tau * tau * (dt_s / tau - 1.0 + eps), tau * (1.0 - eps), eps
        (pn, vn, an), (pe, ve, ae), (pd, vd, ad) = self._x
        psi, rate = self._x_psi
        return MasterEstimate(
            pos_ned_m=np.array(
                (pn + dt_s * vn + c_pa * an, pe + dt_s * ve + c_pa * ae, pd + dt_s * vd + c_pa * ad)
            ),
            vel_ned_m_s=np.array((vn + c_va * an, ve + c_va * ae, vd + c_va * ad)),
            acc_ned_m_s2=np.array((c_aa * an, c_aa * ae, c_aa * ad)),
            heading_rad=wrap_angle_rad(psi + rate * dt_s),
            heading_rate_rad_s=rate,
            age_s=age_s,
            time_s=now_s,
            source_master_time_s=self._newest_master_s,
        )


class _MatrixKalmanEstimator(KalmanEstimator):
    """The same filter in its 9-state matrix form on numpy (:class:`_Kalman`, filterpy's equations): the
    reference the scalar :class:`KalmanEstimator` is tested against; not used by the nodes."""

    def __init__(self, **kwargs: float) -> None:
        super().__init__(**kwargs)
        pos_std_m, vel_std_m_s, acc_std_m_s2 = self.pos_std_m, self.vel_std_m_s, self.acc_std_m_s2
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
