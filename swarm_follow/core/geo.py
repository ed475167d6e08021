"""WGS84 geodesy for the swarm: an exact local NED frame about a reference point, and angle helpers.

Local frame
-----------
:class:`LocalFrame` converts between geodetic coordinates (latitude, longitude in degrees, height in metres)
and a local North-East-Down (NED) Cartesian frame whose origin is the reference point. The mapping is exact,
with no flat-earth linearisation:

1. geodetic → ECEF on the WGS84 ellipsoid (a = 6 378 137 m, f = 1/298.257223563)::

       N(φ) = a / sqrt(1 − e² sin²φ)                 (prime-vertical radius of curvature)
       x = (N + h) cosφ cosλ,   y = (N + h) cosφ sinλ,   z = (N (1 − e²) + h) sinφ

2. ECEF difference from the reference point → NED by the rotation R(φ₀, λ₀) whose rows are the local north,
   east and down unit vectors::

       n = −sinφ₀ cosλ₀ dx − sinφ₀ sinλ₀ dy + cosφ₀ dz
       e = −sinλ₀ dx + cosλ₀ dy
       d = −cosφ₀ cosλ₀ dx − cosφ₀ sinλ₀ dy − sinφ₀ dz

3. The inverse applies Rᵀ and converts ECEF → geodetic with Bowring's iteration on the parametric latitude β
   (``tan β = (1 − f) tan φ``; four fixed iterations, far beyond convergence for any terrestrial height),
   and the pole-safe height ``h = p cosφ + z sinφ − a²/N``.

Accuracy (measured by ``tests/core/test_geo.py``): a NED → geodetic → NED round trip anywhere within 10 km of the
reference (heights −100…+2000 m) returns to within 1e-8 m (float64 ECEF resolution is about 1e-9 m). Because
NED is a *tangent plane*, a point at the reference height 10 km away has ``down ≈ +7.85 m`` (d²/2R: the
earth curves away below the plane), and its horizontal NED norm is shorter than the distance along the
ellipsoid by about d³/(6R²) ≈ 4 mm. For comparison, the common flat-earth linearisation
(``north = Δφ·M``, ``east = Δλ·N·cosφ``) differs from the tangent plane by up to about 7 m at 10 km at
Valencia's latitude (the tangent plane's east axis is a great circle, not a parallel: it drifts by
d²·tanφ/2R); this module does not use it.

Heights are treated as heights above the ellipsoid. Feeding AMSL or home-relative altitudes instead, as long
as every caller does the same, only scales horizontal distances by h/R (≈ 8 cm over 10 km for a 50 m offset).

Angles
------
Compass convention throughout: 0 = north, π/2 = east, clockwise positive. :func:`wrap_pi` maps to [−π, π)
(the one ±π convention of the project: +π becomes −π), :func:`wrap_2pi` to [0, 2π). :func:`distance_m` is the **haversine** great-circle distance on the mean
sphere (R = 6 371 008.8 m): fast, robust at all separations, within 0.5 % of the WGS84 geodesic. Use a
:class:`LocalFrame` when millimetres matter.

All functions accept floats or numpy arrays (broadcast together); floats in give floats out. Scalar
conversions take a plain-float path (about 5 µs for ``to_ned``, 10 µs for ``to_geodetic`` here; the numpy
path costs 50–140 µs per call but handles whole arrays at once). Non-finite input
or a latitude outside [−90°, 90°] raises :class:`GeoError`, a :class:`ValueError`.

Attitude rates
--------------
MAVLink's ATTITUDE carries roll φ, pitch θ, yaw ψ (ZYX Euler angles) and ``rollspeed``, ``pitchspeed``,
``yawspeed``: the **body-frame** angular rates p, q, r, not the rates of the angles. The heading's rate is
the Euler rate (ArduPilot's ``AC_AttitudeControl::ang_vel_to_euler_rate``,
``libraries/AC_AttitudeControl/AC_AttitudeControl.cpp``)::

    ψ̇ = (q sinφ + r cosφ) / cosθ

which differs from r as soon as the copter is tilted and its tilt changes: a copter rolled 10° whose pitch
swings at 0.7 rad/s has ψ̇ − r ≈ 0.12 rad/s. :func:`euler_yaw_rate_rad_s` is that formula;
:func:`body_rates_rad_s` is the inverse relation (``euler_rate_to_ang_vel`` in the same file)::

    p = φ̇ − ψ̇ sinθ,   q = θ̇ cosφ + ψ̇ sinφ cosθ,   r = −θ̇ sinφ + ψ̇ cosφ cosθ

The heading a copter holds
--------------------------
ArduCopter's attitude controller does not hold the Euler yaw ψ. Every flight mode that flies a thrust vector
(GUIDED, AUTO, LOITER, RTL, FOLLOW, ...) gives it a *thrust vector and a heading* h
(``AC_AttitudeControl::input_thrust_vector_heading``) and builds the attitude as the tilt that carries the
vertical onto the thrust vector, after a turn h about the vertical (``attitude_from_thrust_vector``, same
file)::

    R = R_tilt(thrust vector) · R_z(h)

so h is the twist about z of the attitude quaternion (w, x, y, z): ``h = 2·atan2(z, w)``. The Euler yaw
differs from it by ≈ φθ/2 when the copter is rolled *and* pitched: a copter flying a zigzag corner at
constant h, rolled 10° while its pitch swings −9° → +19° → +10°, has an Euler yaw of −0.8° → +1.6° → +0.8°
(ArduCopter SITL V4.7.0-dev; its h stays within ±0.15°). :func:`thrust_vector_heading_rad` gives h and
:func:`thrust_vector_heading_rate_rad_s` its rate from the body rates p, q, r::

    ḣ = r + (q·(w x + y z) + p·(x z − w y)) / (w² + z²)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, overload

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "EARTH_MEAN_RADIUS_M",
    "MIN_COS_PITCH",
    "WGS84_A_M",
    "WGS84_F",
    "GeoError",
    "LocalFrame",
    "angle_diff_rad",
    "bearing_rad",
    "body_rates_rad_s",
    "distance_m",
    "ecef_to_geodetic",
    "euler_yaw_rate_rad_s",
    "geodetic_to_ecef",
    "offset_deg",
    "thrust_vector_heading_rad",
    "thrust_vector_heading_rate_rad_s",
    "track_rad",
    "wrap_2pi",
    "wrap_pi",
]

WGS84_A_M = 6_378_137.0
"""WGS84 semi-major axis (m)."""
WGS84_F = 1.0 / 298.257223563
"""WGS84 flattening."""
WGS84_B_M = WGS84_A_M * (1.0 - WGS84_F)
"""WGS84 semi-minor axis (m)."""
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)
"""First eccentricity squared."""
WGS84_EP2 = WGS84_E2 / (1.0 - WGS84_E2)
"""Second eccentricity squared."""
EARTH_MEAN_RADIUS_M = 6_371_008.8
"""IUGG mean earth radius (m), used by the spherical helpers :func:`distance_m` and :func:`bearing_rad`."""

MIN_COS_PITCH = math.cos(math.radians(89.0))
"""Floor of |cos θ| in :func:`euler_yaw_rate_rad_s`: at θ = ±90° the heading is undefined (gimbal lock); a
copter never flies there (ANGLE_MAX ≤ 80°), and the floor keeps the result finite if a sample says so."""

_TWO_PI = 2.0 * math.pi
_BOWRING_ITERATIONS = 4

FloatOrArray = float | NDArray[np.float64]


class GeoError(ValueError):
    """Invalid geodetic input: non-finite numbers or a latitude outside [−90°, 90°]."""


def _as_array(name: str, value: Any) -> NDArray[np.float64]:
    arr = np.asarray(value, dtype=np.float64)
    if not np.all(np.isfinite(arr)):
        raise GeoError(f"{name} must be finite, got {value!r}")
    return arr


def _check_lat(name: str, lat_deg: NDArray[np.float64]) -> None:
    if np.any(np.abs(lat_deg) > 90.0):
        raise GeoError(f"{name} must be within [-90, 90] degrees, got {lat_deg!r}")


def _is_scalar(*values: Any) -> bool:
    return all(isinstance(v, float | int) or np.ndim(v) == 0 for v in values)


def _out(value: NDArray[np.float64], scalar: bool) -> Any:
    return float(value) if scalar else value


# --- ellipsoid -------------------------------------------------------------------------------------------


def geodetic_to_ecef(
    lat_deg: FloatOrArray, lon_deg: FloatOrArray, alt_m: FloatOrArray
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """WGS84 geodetic (deg, deg, m above the ellipsoid) → ECEF (x_m, y_m, z_m) as arrays."""
    lat = _as_array("lat_deg", lat_deg)
    _check_lat("lat_deg", lat)
    lat_rad = np.radians(lat)
    lon_rad = np.radians(_as_array("lon_deg", lon_deg))
    alt = _as_array("alt_m", alt_m)
    sin_lat = np.sin(lat_rad)
    cos_lat = np.cos(lat_rad)
    n_m = WGS84_A_M / np.sqrt(1.0 - WGS84_E2 * sin_lat * sin_lat)
    x_m = (n_m + alt) * cos_lat * np.cos(lon_rad)
    y_m = (n_m + alt) * cos_lat * np.sin(lon_rad)
    z_m = (n_m * (1.0 - WGS84_E2) + alt) * sin_lat
    return x_m, y_m, z_m


def ecef_to_geodetic(
    x_m: FloatOrArray, y_m: FloatOrArray, z_m: FloatOrArray
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """ECEF → WGS84 geodetic (lat_deg, lon_deg, alt_m) by Bowring's iteration (see the module docstring)."""
    x = _as_array("x_m", x_m)
    y = _as_array("y_m", y_m)
    z = _as_array("z_m", z_m)
    p_m = np.hypot(x, y)
    lon_rad = np.arctan2(y, x)
    beta = np.arctan2(WGS84_A_M * z, WGS84_B_M * p_m)
    lat_rad = beta
    for _ in range(_BOWRING_ITERATIONS):
        sin_b = np.sin(beta)
        cos_b = np.cos(beta)
        lat_rad = np.arctan2(
            z + WGS84_EP2 * WGS84_B_M * sin_b**3,
            p_m - WGS84_E2 * WGS84_A_M * cos_b**3,
        )
        beta = np.arctan2(WGS84_B_M * np.sin(lat_rad), WGS84_A_M * np.cos(lat_rad))
    sin_lat = np.sin(lat_rad)
    n_m = WGS84_A_M / np.sqrt(1.0 - WGS84_E2 * sin_lat * sin_lat)
    alt_m = p_m * np.cos(lat_rad) + z * sin_lat - WGS84_A_M**2 / n_m
    return np.degrees(lat_rad), np.degrees(lon_rad), alt_m


# --- local frame -----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class LocalFrame:
    """An exact local NED frame (metres) with its origin at a WGS84 reference point.

    Immutable and hashable. ``to_ned`` and ``to_geodetic`` accept floats or numpy arrays (broadcast
    together) and return a tuple of floats or of arrays accordingly.
    """

    ref_lat_deg: float
    """Reference latitude (deg, WGS84)."""
    ref_lon_deg: float
    """Reference longitude (deg, WGS84)."""
    ref_alt_m: float = 0.0
    """Reference height (m above the ellipsoid, or whatever altitude datum every caller uses)."""
    _ref_ecef_m: NDArray[np.float64] = field(init=False, repr=False, compare=False, hash=False)
    _rot_ned_from_ecef: NDArray[np.float64] = field(init=False, repr=False, compare=False, hash=False)
    _ref_ecef_t: tuple[float, float, float] = field(init=False, repr=False, compare=False, hash=False)
    _rot_t: tuple[float, ...] = field(init=False, repr=False, compare=False, hash=False)

    def __post_init__(self) -> None:
        for name in ("ref_lat_deg", "ref_lon_deg", "ref_alt_m"):
            value = getattr(self, name)
            if (
                isinstance(value, bool)
                or not isinstance(value, int | float | np.floating | np.integer)
                or not math.isfinite(value)
            ):
                raise GeoError(f"{name} must be a finite number, got {value!r}")
            object.__setattr__(self, name, float(value))
        if abs(self.ref_lat_deg) > 90.0:
            raise GeoError(f"ref_lat_deg must be within [-90, 90] degrees, got {self.ref_lat_deg}")
        ref = np.array(geodetic_to_ecef(self.ref_lat_deg, self.ref_lon_deg, self.ref_alt_m), dtype=np.float64)
        lat_rad = math.radians(self.ref_lat_deg)
        lon_rad = math.radians(self.ref_lon_deg)
        sin_lat, cos_lat = math.sin(lat_rad), math.cos(lat_rad)
        sin_lon, cos_lon = math.sin(lon_rad), math.cos(lon_rad)
        rot = np.array(
            [
                [-sin_lat * cos_lon, -sin_lat * sin_lon, cos_lat],
                [-sin_lon, cos_lon, 0.0],
                [-cos_lat * cos_lon, -cos_lat * sin_lon, -sin_lat],
            ],
            dtype=np.float64,
        )
        ref.setflags(write=False)
        rot.setflags(write=False)
        object.__setattr__(self, "_ref_ecef_m", ref)
        object.__setattr__(self, "_rot_ned_from_ecef", rot)
        # plain-float copies for the scalar fast path (a simulator converts every vehicle every step)
        object.__setattr__(self, "_ref_ecef_t", tuple(float(v) for v in ref))
        object.__setattr__(self, "_rot_t", tuple(float(v) for v in rot.ravel()))

    @overload
    def to_ned(self, lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]: ...  # type: ignore[overload-overlap]
    @overload
    def to_ned(
        self, lat_deg: FloatOrArray, lon_deg: FloatOrArray, alt_m: FloatOrArray
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]: ...
    def to_ned(self, lat_deg: Any, lon_deg: Any, alt_m: Any) -> Any:
        """Geodetic (deg, deg, m) → local (north_m, east_m, down_m)."""
        if type(lat_deg) is float and type(lon_deg) is float and type(alt_m) is float:  # the common case
            return self._to_ned_scalar(lat_deg, lon_deg, alt_m)
        scalar = _is_scalar(lat_deg, lon_deg, alt_m)
        if scalar:
            return self._to_ned_scalar(float(lat_deg), float(lon_deg), float(alt_m))
        x_m, y_m, z_m = geodetic_to_ecef(lat_deg, lon_deg, alt_m)
        x_m, y_m, z_m = np.broadcast_arrays(x_m, y_m, z_m)
        r = self._rot_ned_from_ecef
        dx = x_m - self._ref_ecef_m[0]
        dy = y_m - self._ref_ecef_m[1]
        dz = z_m - self._ref_ecef_m[2]
        north_m = r[0, 0] * dx + r[0, 1] * dy + r[0, 2] * dz
        east_m = r[1, 0] * dx + r[1, 1] * dy
        down_m = r[2, 0] * dx + r[2, 1] * dy + r[2, 2] * dz
        return _out(north_m, scalar), _out(east_m, scalar), _out(down_m, scalar)

    @overload
    def to_geodetic(self, north_m: float, east_m: float, down_m: float) -> tuple[float, float, float]: ...  # type: ignore[overload-overlap]
    @overload
    def to_geodetic(
        self, north_m: FloatOrArray, east_m: FloatOrArray, down_m: FloatOrArray
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]: ...
    def to_geodetic(self, north_m: Any, east_m: Any, down_m: Any) -> Any:
        """Local (north_m, east_m, down_m) → geodetic (lat_deg, lon_deg, alt_m); lon in (−180, 180]."""
        if type(north_m) is float and type(east_m) is float and type(down_m) is float:  # the common case
            return self._to_geodetic_scalar(north_m, east_m, down_m)
        scalar = _is_scalar(north_m, east_m, down_m)
        if scalar:
            return self._to_geodetic_scalar(float(north_m), float(east_m), float(down_m))
        n, e, d = np.broadcast_arrays(
            _as_array("north_m", north_m), _as_array("east_m", east_m), _as_array("down_m", down_m)
        )
        r = self._rot_ned_from_ecef
        x_m = self._ref_ecef_m[0] + r[0, 0] * n + r[1, 0] * e + r[2, 0] * d
        y_m = self._ref_ecef_m[1] + r[0, 1] * n + r[1, 1] * e + r[2, 1] * d
        z_m = self._ref_ecef_m[2] + r[0, 2] * n + r[2, 2] * d
        lat_deg, lon_deg, alt_m = ecef_to_geodetic(x_m, y_m, z_m)
        return _out(lat_deg, scalar), _out(lon_deg, scalar), _out(alt_m, scalar)

    # The same math on Python floats: about 20x faster than numpy for one point.

    def _to_ned_scalar(self, lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
        if not (math.isfinite(lat_deg) and math.isfinite(lon_deg) and math.isfinite(alt_m)):
            raise GeoError(f"lat_deg, lon_deg, alt_m must be finite, got {(lat_deg, lon_deg, alt_m)!r}")
        if abs(lat_deg) > 90.0:
            raise GeoError(f"lat_deg must be within [-90, 90] degrees, got {lat_deg!r}")
        lat_rad = math.radians(lat_deg)
        lon_rad = math.radians(lon_deg)
        sin_lat, cos_lat = math.sin(lat_rad), math.cos(lat_rad)
        n_m = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * sin_lat * sin_lat)
        rx, ry, rz = self._ref_ecef_t
        dx = (n_m + alt_m) * cos_lat * math.cos(lon_rad) - rx
        dy = (n_m + alt_m) * cos_lat * math.sin(lon_rad) - ry
        dz = (n_m * (1.0 - WGS84_E2) + alt_m) * sin_lat - rz
        r = self._rot_t
        return (
            r[0] * dx + r[1] * dy + r[2] * dz,
            r[3] * dx + r[4] * dy,
            r[6] * dx + r[7] * dy + r[8] * dz,
        )

    def _to_geodetic_scalar(self, north_m: float, east_m: float, down_m: float) -> tuple[float, float, float]:
        if not (math.isfinite(north_m) and math.isfinite(east_m) and math.isfinite(down_m)):
            raise GeoError(f"north_m, east_m, down_m must be finite, got {(north_m, east_m, down_m)!r}")
        r = self._rot_t
        rx, ry, rz = self._ref_ecef_t
        x = rx + r[0] * north_m + r[3] * east_m + r[6] * down_m
        y = ry + r[1] * north_m + r[4] * east_m + r[7] * down_m
        z = rz + r[2] * north_m + r[8] * down_m
        p_m = math.hypot(x, y)
        lon_rad = math.atan2(y, x)
        beta = math.atan2(WGS84_A_M * z, WGS84_B_M * p_m)
        lat_rad = beta
        for _ in range(_BOWRING_ITERATIONS):
            sin_b, cos_b = math.sin(beta), math.cos(beta)
            lat_rad = math.atan2(
                z + WGS84_EP2 * WGS84_B_M * sin_b**3,
                p_m - WGS84_E2 * WGS84_A_M * cos_b**3,
            )
            beta = math.atan2(WGS84_B_M * math.sin(lat_rad), WGS84_A_M * math.cos(lat_rad))
        sin_lat = math.sin(lat_rad)
        n_m = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * sin_lat * sin_lat)
        alt_m = p_m * math.cos(lat_rad) + z * sin_lat - WGS84_A_M**2 / n_m
        return math.degrees(lat_rad), math.degrees(lon_rad), alt_m


# --- angles ----------------------------------------------------------------------------------------------


@overload
def wrap_pi(angle_rad: float) -> float: ...
@overload
def wrap_pi(angle_rad: NDArray[np.float64]) -> NDArray[np.float64]: ...
def wrap_pi(angle_rad: Any) -> Any:
    """Wrap an angle to [−π, π): −π included, +π maps to −π. The project's one ±π convention.

    ``(a + π) mod 2π − π``, with its one rounding case folded: an angle a hair below −π (mod 2π) makes the
    remainder round up to 2π, i.e. +π, which is returned as −π. Not validated (NaN stays NaN), and about as
    cheap as the expression for a float: the estimators wrap every packet's heading.

    Exactly ±π does occur: a pilot track's yaw of ±180° (``math.radians(180.0) == math.pi``), and the course
    :func:`track_rad` of a due-south velocity (east exactly 0, as a cm/s telemetry velocity often is): both
    wrap to −π.
    """
    if isinstance(angle_rad, np.ndarray):
        wrapped = np.remainder(angle_rad + math.pi, _TWO_PI) - math.pi
        return np.where(wrapped >= math.pi, -math.pi, wrapped)
    wrapped = (angle_rad + math.pi) % _TWO_PI - math.pi
    return -math.pi if wrapped >= math.pi else wrapped


@overload
def wrap_2pi(angle_rad: float) -> float: ...
@overload
def wrap_2pi(angle_rad: NDArray[np.float64]) -> NDArray[np.float64]: ...
def wrap_2pi(angle_rad: Any) -> Any:
    """Wrap an angle to [0, 2π). Validated: a non-finite angle raises :class:`GeoError`."""
    if type(angle_rad) is float:  # the math path, bit-identical to numpy's remainder
        if not math.isfinite(angle_rad):
            raise GeoError(f"angle_rad must be finite, got {angle_rad!r}")
        w = angle_rad % _TWO_PI
        return 0.0 if w >= _TWO_PI else w
    scalar = _is_scalar(angle_rad)
    a = _as_array("angle_rad", angle_rad)
    wrapped = np.remainder(a, _TWO_PI)
    # remainder(−1e-20, 2π) rounds to exactly 2π: fold it back to 0.
    wrapped = np.where(wrapped >= _TWO_PI, 0.0, wrapped)
    return _out(wrapped, scalar)


@overload
def angle_diff_rad(a_rad: float, b_rad: float) -> float: ...  # type: ignore[overload-overlap]
@overload
def angle_diff_rad(a_rad: FloatOrArray, b_rad: FloatOrArray) -> NDArray[np.float64]: ...
def angle_diff_rad(a_rad: Any, b_rad: Any) -> Any:
    """Signed smallest rotation from ``b`` to ``a``: ``wrap_pi(a − b)``, in [−π, π) (half a turn is −π).
    Validated: a non-finite angle raises :class:`GeoError`. Two Python floats take a ``math`` path,
    bit-identical to the numpy one: 1.5 µs a call, against 42 µs for two ``np.float64`` (their
    construction included; timeit, beside a test run). The formation frame calls it on every packet."""
    if type(a_rad) is float and type(b_rad) is float:
        _check_finite(_ANGLE_DIFF_ARGS, (a_rad, b_rad))
        return wrap_pi(a_rad - b_rad)
    scalar = _is_scalar(a_rad, b_rad)
    diff = _as_array("a_rad", a_rad) - _as_array("b_rad", b_rad)
    return _out(np.asarray(wrap_pi(diff)), scalar)


@overload
def track_rad(vel_n_m_s: float, vel_e_m_s: float) -> float: ...  # type: ignore[overload-overlap]
@overload
def track_rad(vel_n_m_s: FloatOrArray, vel_e_m_s: FloatOrArray) -> NDArray[np.float64]: ...
def track_rad(vel_n_m_s: Any, vel_e_m_s: Any) -> Any:
    """Course over ground in [0, 2π), compass (0 = north, π/2 = east). Zero velocity gives 0 (undefined:
    callers should check the ground speed first). Two Python floats take a ``math`` path: the C library's
    atan2, where numpy may use its own SIMD arctan2 (on AVX-512 machines: 1 ulp apart in about 8 % of
    calls)."""
    if type(vel_n_m_s) is float and type(vel_e_m_s) is float:
        _check_finite(_TRACK_ARGS, (vel_e_m_s, vel_n_m_s))
        return wrap_2pi(math.atan2(vel_e_m_s, vel_n_m_s))
    scalar = _is_scalar(vel_n_m_s, vel_e_m_s)
    track = np.arctan2(_as_array("vel_e_m_s", vel_e_m_s), _as_array("vel_n_m_s", vel_n_m_s))
    return _out(np.asarray(wrap_2pi(track)), scalar)


@overload
def bearing_rad(lat1_deg: float, lon1_deg: float, lat2_deg: float, lon2_deg: float) -> float: ...  # type: ignore[overload-overlap]
@overload
def bearing_rad(
    lat1_deg: FloatOrArray, lon1_deg: FloatOrArray, lat2_deg: FloatOrArray, lon2_deg: FloatOrArray
) -> NDArray[np.float64]: ...
def bearing_rad(lat1_deg: Any, lon1_deg: Any, lat2_deg: Any, lon2_deg: Any) -> Any:
    """Initial great-circle bearing from point 1 to point 2 on the sphere, compass, in [0, 2π).

    ``θ = atan2(sinΔλ cosφ₂, cosφ₁ sinφ₂ − sinφ₁ cosφ₂ cosΔλ)``. Coincident points give 0."""
    scalar = _is_scalar(lat1_deg, lon1_deg, lat2_deg, lon2_deg)
    lat1 = _as_array("lat1_deg", lat1_deg)
    lat2 = _as_array("lat2_deg", lat2_deg)
    _check_lat("lat1_deg", lat1)
    _check_lat("lat2_deg", lat2)
    phi1, phi2 = np.radians(lat1), np.radians(lat2)
    dlon = np.radians(_as_array("lon2_deg", lon2_deg) - _as_array("lon1_deg", lon1_deg))
    y = np.sin(dlon) * np.cos(phi2)
    x = np.cos(phi1) * np.sin(phi2) - np.sin(phi1) * np.cos(phi2) * np.cos(dlon)
    return _out(np.asarray(wrap_2pi(np.arctan2(y, x))), scalar)


@overload
def distance_m(lat1_deg: float, lon1_deg: float, lat2_deg: float, lon2_deg: float) -> float: ...  # type: ignore[overload-overlap]
@overload
def distance_m(
    lat1_deg: FloatOrArray, lon1_deg: FloatOrArray, lat2_deg: FloatOrArray, lon2_deg: FloatOrArray
) -> NDArray[np.float64]: ...
def distance_m(lat1_deg: Any, lon1_deg: Any, lat2_deg: Any, lon2_deg: Any) -> Any:
    """Haversine great-circle distance (m) on the mean sphere R = 6 371 008.8 m (within 0.5 % of WGS84)."""
    scalar = _is_scalar(lat1_deg, lon1_deg, lat2_deg, lon2_deg)
    lat1 = _as_array("lat1_deg", lat1_deg)
    lat2 = _as_array("lat2_deg", lat2_deg)
    _check_lat("lat1_deg", lat1)
    _check_lat("lat2_deg", lat2)
    phi1, phi2 = np.radians(lat1), np.radians(lat2)
    dphi = phi2 - phi1
    dlon = np.radians(_as_array("lon2_deg", lon2_deg) - _as_array("lon1_deg", lon1_deg))
    h = np.sin(dphi / 2.0) ** 2 + np.cos(phi1) * np.cos(phi2) * np.sin(dlon / 2.0) ** 2
    h = np.clip(h, 0.0, 1.0)
    # atan2 form: well conditioned from coincident points to antipodes (arcsin loses digits near h = 1)
    dist = 2.0 * EARTH_MEAN_RADIUS_M * np.arctan2(np.sqrt(h), np.sqrt(1.0 - h))
    return _out(dist, scalar)


@overload
def offset_deg(lat_deg: float, lon_deg: float, north_m: float, east_m: float) -> tuple[float, float]: ...  # type: ignore[overload-overlap]
@overload
def offset_deg(
    lat_deg: FloatOrArray, lon_deg: FloatOrArray, north_m: FloatOrArray, east_m: FloatOrArray
) -> tuple[NDArray[np.float64], NDArray[np.float64]]: ...
def offset_deg(lat_deg: Any, lon_deg: Any, north_m: Any, east_m: Any) -> Any:
    """The point ``north_m``, ``east_m`` away from (lat, lon) in that point's tangent plane → (lat, lon).

    Exact via :class:`LocalFrame` (the height change of the tangent-plane point is dropped). Only the
    reference point must be a scalar; the offsets may be arrays."""
    if not _is_scalar(lat_deg, lon_deg):
        raise GeoError("offset_deg: lat_deg and lon_deg must be scalars (the offsets may be arrays)")
    frame = LocalFrame(float(lat_deg), float(lon_deg), 0.0)
    lat_out, lon_out, _ = frame.to_geodetic(north_m, east_m, 0.0)
    return lat_out, lon_out


# --- attitude rates --------------------------------------------------------------------------------------


@overload
def euler_yaw_rate_rad_s(  # type: ignore[overload-overlap]
    roll_rad: float, pitch_rad: float, body_q_rad_s: float, body_r_rad_s: float
) -> float: ...
@overload
def euler_yaw_rate_rad_s(
    roll_rad: FloatOrArray, pitch_rad: FloatOrArray, body_q_rad_s: FloatOrArray, body_r_rad_s: FloatOrArray
) -> NDArray[np.float64]: ...
def euler_yaw_rate_rad_s(roll_rad: Any, pitch_rad: Any, body_q_rad_s: Any, body_r_rad_s: Any) -> Any:
    """The heading's rate ψ̇ = (q sinφ + r cosφ) / cosθ from ATTITUDE's roll, pitch, pitchspeed (q) and
    yawspeed (r) (see "Attitude rates" in the module docstring). |cos θ| is floored at
    :data:`MIN_COS_PITCH`, keeping its sign."""
    if all(type(v) is float for v in (roll_rad, pitch_rad, body_q_rad_s, body_r_rad_s)):
        # the common case (one ATTITUDE): the same math on Python floats, bit-identical, ~30× cheaper here
        return _euler_yaw_rate_scalar(roll_rad, pitch_rad, body_q_rad_s, body_r_rad_s)
    scalar = _is_scalar(roll_rad, pitch_rad, body_q_rad_s, body_r_rad_s)
    phi = _as_array("roll_rad", roll_rad)
    cos_theta = np.cos(_as_array("pitch_rad", pitch_rad))
    cos_theta = np.where(np.abs(cos_theta) < MIN_COS_PITCH, np.copysign(MIN_COS_PITCH, cos_theta), cos_theta)
    q = _as_array("body_q_rad_s", body_q_rad_s)
    r = _as_array("body_r_rad_s", body_r_rad_s)
    return _out((q * np.sin(phi) + r * np.cos(phi)) / cos_theta, scalar)


def _check_finite(names: tuple[str, ...], values: tuple[float, ...]) -> None:
    """GeoError naming the first non-finite value."""
    if math.isfinite(sum(values)):  # the common case: a sum of floats is finite only if every one is
        return
    for name, value in zip(names, values, strict=True):
        if not math.isfinite(value):
            raise GeoError(f"{name} must be finite, got {value!r}")


_ANGLE_DIFF_ARGS = ("a_rad", "b_rad")
_TRACK_ARGS = ("vel_e_m_s", "vel_n_m_s")
_EULER_RATE_ARGS = ("roll_rad", "pitch_rad", "body_q_rad_s", "body_r_rad_s")
_BODY_RATES_ARGS = ("roll_rad", "pitch_rad", "roll_rate_rad_s", "pitch_rate_rad_s", "yaw_rate_rad_s")


def _euler_yaw_rate_scalar(roll_rad: float, pitch_rad: float, q: float, r: float) -> float:
    _check_finite(_EULER_RATE_ARGS, (roll_rad, pitch_rad, q, r))
    cos_theta = math.cos(pitch_rad)
    if abs(cos_theta) < MIN_COS_PITCH:
        cos_theta = math.copysign(MIN_COS_PITCH, cos_theta)
    return (q * math.sin(roll_rad) + r * math.cos(roll_rad)) / cos_theta


def body_rates_rad_s(
    roll_rad: float, pitch_rad: float, roll_rate_rad_s: float, pitch_rate_rad_s: float, yaw_rate_rad_s: float
) -> tuple[float, float, float]:
    """Body-frame rates (p, q, r), as ATTITUDE's rollspeed, pitchspeed, yawspeed, of a body whose Euler
    angles φ, θ change at φ̇, θ̇ and whose heading changes at ψ̇ (the inverse of
    :func:`euler_yaw_rate_rad_s`; see the module docstring)."""
    _check_finite(_BODY_RATES_ARGS, (roll_rad, pitch_rad, roll_rate_rad_s, pitch_rate_rad_s, yaw_rate_rad_s))
    sin_phi, cos_phi = math.sin(roll_rad), math.cos(roll_rad)
    sin_theta, cos_theta = math.sin(pitch_rad), math.cos(pitch_rad)
    p = roll_rate_rad_s - yaw_rate_rad_s * sin_theta
    q = pitch_rate_rad_s * cos_phi + yaw_rate_rad_s * sin_phi * cos_theta
    r = -pitch_rate_rad_s * sin_phi + yaw_rate_rad_s * cos_phi * cos_theta
    return p, q, r


# --- the heading ArduCopter holds (thrust vector and heading) ------------------------------------------

_ATTITUDE_ARGS = ("roll_rad", "pitch_rad", "yaw_rad")
_ATTITUDE_RATE_ARGS = (*_ATTITUDE_ARGS, "body_p_rad_s", "body_q_rad_s", "body_r_rad_s")


def _attitude_quaternion(
    roll_rad: float, pitch_rad: float, yaw_rad: float
) -> tuple[float, float, float, float]:
    """(w, x, y, z) of the ZYX Euler attitude (ArduPilot's ``Quaternion::from_euler``)."""
    cr, sr = math.cos(0.5 * roll_rad), math.sin(0.5 * roll_rad)
    cp, sp = math.cos(0.5 * pitch_rad), math.sin(0.5 * pitch_rad)
    cy, sy = math.cos(0.5 * yaw_rad), math.sin(0.5 * yaw_rad)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def thrust_vector_heading_rad(roll_rad: float, pitch_rad: float, yaw_rad: float) -> float:
    """The heading h (rad, clockwise from north, in [−π, π)) that ArduCopter's attitude controller holds, of
    the attitude with ATTITUDE's roll, pitch and yaw: the twist about the vertical of ``R_tilt · R_z(h)``
    ("The heading a copter holds" in the module docstring). Equals the yaw when the copter is level."""
    _check_finite(_ATTITUDE_ARGS, (roll_rad, pitch_rad, yaw_rad))
    w, _, _, z = _attitude_quaternion(roll_rad, pitch_rad, yaw_rad)
    return wrap_pi(2.0 * math.atan2(z, w))


def thrust_vector_heading_rate_rad_s(
    roll_rad: float,
    pitch_rad: float,
    yaw_rad: float,
    body_p_rad_s: float,
    body_q_rad_s: float,
    body_r_rad_s: float,
) -> float:
    """The rate ḣ (rad/s, clockwise) of :func:`thrust_vector_heading_rad` from ATTITUDE's angles and body
    rates (rollspeed p, pitchspeed q, yawspeed r): zero for a copter whose attitude holds still, however
    tilted, and r for a level one. The tilt stays below 90° in flight; ``w² + z²`` is floored there."""
    _check_finite(
        _ATTITUDE_RATE_ARGS, (roll_rad, pitch_rad, yaw_rad, body_p_rad_s, body_q_rad_s, body_r_rad_s)
    )
    w, x, y, z = _attitude_quaternion(roll_rad, pitch_rad, yaw_rad)
    twist = max(w * w + z * z, 1e-6)
    return body_r_rad_s + (body_q_rad_s * (w * x + y * z) + body_p_rad_s * (x * z - w * y)) / twist
