"""Tests of swarm_follow.core.geo against published values and exact identities."""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_follow.core.geo import (
    MIN_COS_PITCH,
    WGS84_A_M,
    WGS84_B_M,
    GeoError,
    LocalFrame,
    angle_diff_rad,
    bearing_rad,
    body_rates_rad_s,
    distance_m,
    ecef_to_geodetic,
    euler_yaw_rate_rad_s,
    geodetic_to_ecef,
    offset_deg,
    thrust_vector_heading_rad,
    thrust_vector_heading_rate_rad_s,
    track_rad,
    wrap_2pi,
    wrap_pi,
)

UPV_LAT_DEG = 39.4825
UPV_LON_DEG = -0.3465


def dms(deg: float, minutes: float, seconds: float) -> float:
    return deg + minutes / 60.0 + seconds / 3600.0


# Vincenty (1975) / Geoscience Australia test line: Flinders Peak → Buninyong on the ellipsoid.
FLINDERS = (-dms(37, 57, 3.72030), dms(144, 25, 29.52440))
BUNINYONG = (-dms(37, 39, 10.15610), dms(143, 55, 35.38390))
FLINDERS_BUNINYONG_M = 54_972.271
FLINDERS_BUNINYONG_AZIMUTH_DEG = dms(306, 52, 5.37)


def m_per_deg_lat(lat_deg: float) -> float:
    """Published series for the length of one degree of latitude on WGS84 (m)."""
    p = math.radians(lat_deg)
    return 111_132.92 - 559.82 * math.cos(2 * p) + 1.175 * math.cos(4 * p) - 0.0023 * math.cos(6 * p)


def m_per_deg_lon(lat_deg: float) -> float:
    """Published series for the length of one degree of longitude on WGS84 (m)."""
    p = math.radians(lat_deg)
    return 111_412.84 * math.cos(p) - 93.5 * math.cos(3 * p) + 0.118 * math.cos(5 * p)


# --- ECEF ------------------------------------------------------------------------------------------------


def test_ecef_of_equator_and_pole() -> None:
    x, y, z = geodetic_to_ecef(0.0, 0.0, 0.0)
    assert (float(x), float(y), float(z)) == pytest.approx((WGS84_A_M, 0.0, 0.0), abs=1e-9)
    x, y, z = geodetic_to_ecef(90.0, 0.0, 100.0)
    assert float(z) == pytest.approx(WGS84_B_M + 100.0, abs=1e-9)
    assert math.hypot(float(x), float(y)) == pytest.approx(0.0, abs=1e-9)
    lat, lon, alt = ecef_to_geodetic(0.0, 0.0, -WGS84_B_M - 50.0)
    assert (float(lat), float(alt)) == pytest.approx((-90.0, 50.0), abs=1e-9)
    lat, lon, alt = ecef_to_geodetic(0.0, WGS84_A_M + 10.0, 0.0)
    assert (float(lat), float(lon), float(alt)) == pytest.approx((0.0, 90.0, 10.0), abs=1e-9)


@given(
    lat_deg=st.floats(-90.0, 90.0),
    lon_deg=st.floats(-180.0, 180.0),
    alt_m=st.floats(-500.0, 20_000.0),
)
def test_geodetic_ecef_round_trip(lat_deg: float, lon_deg: float, alt_m: float) -> None:
    lat2, lon2, alt2 = ecef_to_geodetic(*geodetic_to_ecef(lat_deg, lon_deg, alt_m))
    assert float(lat2) == pytest.approx(lat_deg, abs=1e-11)
    assert float(alt2) == pytest.approx(alt_m, abs=1e-6)
    if abs(lat_deg) < 89.999:  # longitude is meaningless at the pole
        assert math.cos(math.radians(float(lon2) - lon_deg)) == pytest.approx(1.0, abs=1e-15)


# --- LocalFrame ------------------------------------------------------------------------------------------


def test_reference_point_is_origin() -> None:
    frame = LocalFrame(UPV_LAT_DEG, UPV_LON_DEG, 12.0)
    assert frame.to_ned(UPV_LAT_DEG, UPV_LON_DEG, 12.0) == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)
    assert frame.to_geodetic(0.0, 0.0, 0.0) == pytest.approx((UPV_LAT_DEG, UPV_LON_DEG, 12.0), abs=1e-9)
    assert frame.ref_lat_deg == UPV_LAT_DEG and frame.ref_lon_deg == UPV_LON_DEG and frame.ref_alt_m == 12.0


def test_frame_is_frozen_and_hashable() -> None:
    frame = LocalFrame(UPV_LAT_DEG, UPV_LON_DEG)
    with pytest.raises(dataclasses.FrozenInstanceError):
        frame.ref_lat_deg = 1.0  # type: ignore[misc]
    assert frame == LocalFrame(UPV_LAT_DEG, UPV_LON_DEG, 0.0)
    assert len({frame, LocalFrame(UPV_LAT_DEG, UPV_LON_DEG)}) == 1


def test_up_is_minus_down() -> None:
    frame = LocalFrame(UPV_LAT_DEG, UPV_LON_DEG, 0.0)
    assert frame.to_ned(UPV_LAT_DEG, UPV_LON_DEG, 30.0) == pytest.approx((0.0, 0.0, -30.0), abs=1e-9)


def test_1000_m_north_of_upv() -> None:
    lat, lon = offset_deg(UPV_LAT_DEG, UPV_LON_DEG, 1000.0, 0.0)
    # 1000 m / (m per degree of latitude at the mid point): within 1e-7 deg (1 cm).
    expected_lat = UPV_LAT_DEG + 1000.0 / m_per_deg_lat(UPV_LAT_DEG + 0.0045)
    assert lat == pytest.approx(expected_lat, abs=1e-7)
    assert lon == pytest.approx(UPV_LON_DEG, abs=1e-12)
    assert distance_m(UPV_LAT_DEG, UPV_LON_DEG, lat, lon) == pytest.approx(1000.0, rel=5e-3)
    assert bearing_rad(UPV_LAT_DEG, UPV_LON_DEG, lat, lon) == pytest.approx(0.0, abs=1e-9)
    # and back through a frame
    north, east, _ = LocalFrame(UPV_LAT_DEG, UPV_LON_DEG).to_ned(lat, lon, 0.0)
    assert (north, east) == pytest.approx((1000.0, 0.0), abs=1e-4)


def test_1000_m_east_of_upv() -> None:
    lat, lon = offset_deg(UPV_LAT_DEG, UPV_LON_DEG, 0.0, 1000.0)
    assert lon == pytest.approx(UPV_LON_DEG + 1000.0 / m_per_deg_lon(UPV_LAT_DEG), abs=1e-7)
    # the tangent plane's east axis is a great circle: it falls south of the parallel by d²·tanφ/2R
    drop_m = 1000.0**2 * math.tan(math.radians(UPV_LAT_DEG)) / (2 * 6_371_000.0)
    assert (UPV_LAT_DEG - lat) * m_per_deg_lat(UPV_LAT_DEG) == pytest.approx(drop_m, rel=0.02)
    assert math.degrees(bearing_rad(UPV_LAT_DEG, UPV_LON_DEG, lat, lon)) == pytest.approx(90.0, abs=1e-3)


@pytest.mark.parametrize(
    ("lat_deg", "expected_km"),
    [(0.0, 110.574), (15.0, 110.649), (30.0, 110.852), (45.0, 111.132), (60.0, 111.412), (75.0, 111.618)],
)
def test_length_of_one_degree_of_latitude(lat_deg: float, expected_km: float) -> None:
    # Sum 100 chords from lat-0.5 to lat+0.5 along the meridian: the arc length to well below 1 mm.
    lats = np.linspace(lat_deg - 0.5, lat_deg + 0.5, 101)
    arc_m = 0.0
    for a, b in itertools.pairwise(lats):
        north, east, down = LocalFrame(float(a), 10.0).to_ned(float(b), 10.0, 0.0)
        arc_m += math.sqrt(north**2 + east**2 + down**2)
    assert arc_m / 1000.0 == pytest.approx(expected_km, abs=0.0015)


def test_length_of_one_degree_at_the_pole_and_on_the_equator() -> None:
    frame = LocalFrame(90.0, 0.0)
    north, _, _ = frame.to_ned(89.99, 180.0, 0.0)  # across the pole, "north" points away from lon 0
    assert abs(north) / 0.01 / 1000 == pytest.approx(111.694, abs=0.0015)
    _, east, _ = LocalFrame(0.0, 0.0).to_ned(0.0, 0.001, 0.0)
    assert east / 0.001 == pytest.approx(WGS84_A_M * math.pi / 180.0, rel=1e-9)  # 111 319.49 m


def test_tangent_plane_curvature_at_10_km() -> None:
    frame = LocalFrame(UPV_LAT_DEG, UPV_LON_DEG, 0.0)
    lat, lon, alt = frame.to_geodetic(10_000.0, 0.0, 0.0)
    assert alt == pytest.approx(10_000.0**2 / (2 * 6_371_000.0), rel=0.01)  # ≈ 7.85 m above the ellipsoid
    _, _, down = frame.to_ned(lat, lon, 0.0)
    assert down == pytest.approx(alt, abs=1e-3)


def test_tangent_plane_matches_vincenty_geodesic() -> None:
    """The exact NED vector from Flinders Peak to Buninyong agrees with Vincenty's published geodesic:
    the azimuth to 1e-3 deg, the length to d³/6R² (0.7 m at 55 km)."""
    frame = LocalFrame(*FLINDERS)
    north, east, _ = frame.to_ned(*BUNINYONG, 0.0)
    assert math.degrees(math.atan2(east, north)) % 360 == pytest.approx(
        FLINDERS_BUNINYONG_AZIMUTH_DEG, abs=1e-3
    )
    expected_shortening_m = FLINDERS_BUNINYONG_M**3 / (6 * 6_371_000.0**2)
    assert math.hypot(north, east) == pytest.approx(FLINDERS_BUNINYONG_M - expected_shortening_m, abs=0.1)


@settings(max_examples=200)
@given(
    ref_lat_deg=st.floats(-89.9, 89.9),
    ref_lon_deg=st.floats(-180.0, 180.0),
    ref_alt_m=st.floats(-100.0, 3000.0),
    range_m=st.floats(0.0, 10_000.0),
    direction_rad=st.floats(0.0, 2 * math.pi),
    down_m=st.floats(-2000.0, 100.0),
)
def test_round_trip_within_10_km(
    ref_lat_deg: float,
    ref_lon_deg: float,
    ref_alt_m: float,
    range_m: float,
    direction_rad: float,
    down_m: float,
) -> None:
    frame = LocalFrame(ref_lat_deg, ref_lon_deg, ref_alt_m)
    north_m = range_m * math.cos(direction_rad)
    east_m = range_m * math.sin(direction_rad)
    lat, lon, alt = frame.to_geodetic(north_m, east_m, down_m)
    assert frame.to_ned(lat, lon, alt) == pytest.approx((north_m, east_m, down_m), abs=1e-8)
    # and the other way round
    assert frame.to_geodetic(*frame.to_ned(lat, lon, alt)) == pytest.approx((lat, lon, alt), abs=1e-8)


def test_antimeridian_is_continuous() -> None:
    frame = LocalFrame(-17.0, 179.999)
    north, east, _ = frame.to_ned(-17.0, -179.999, 0.0)
    assert east == pytest.approx(2 * 0.001 * m_per_deg_lon(-17.0), rel=1e-4)
    assert abs(north) < 0.1
    _, lon, _ = frame.to_geodetic(0.0, 500.0, 0.0)
    assert lon < -179.99


def test_vectorised_equals_scalar() -> None:
    frame = LocalFrame(UPV_LAT_DEG, UPV_LON_DEG, 5.0)
    rng = np.random.default_rng(7)
    north = rng.uniform(-5000, 5000, 50)
    east = rng.uniform(-5000, 5000, 50)
    down = rng.uniform(-300, 10, 50)
    lat, lon, alt = frame.to_geodetic(north, east, down)
    assert isinstance(lat, np.ndarray) and lat.shape == (50,)
    n2, e2, d2 = frame.to_ned(lat, lon, alt)
    for k in range(50):
        scalar = frame.to_geodetic(float(north[k]), float(east[k]), float(down[k]))
        assert all(isinstance(v, float) for v in scalar)
        # the scalar path is plain-float math, the array path numpy: equal to the last few ulps
        assert scalar == pytest.approx((lat[k], lon[k], alt[k]), rel=1e-14, abs=1e-9)
        assert frame.to_ned(*scalar) == pytest.approx((n2[k], e2[k], d2[k]), rel=1e-12, abs=1e-9)
    # broadcasting: a scalar altitude with array positions
    n3, _, _ = frame.to_ned(lat, lon, 5.0)
    assert n3.shape == (50,)
    dist = distance_m(UPV_LAT_DEG, UPV_LON_DEG, lat, lon)
    assert dist[3] == pytest.approx(
        distance_m(UPV_LAT_DEG, UPV_LON_DEG, float(lat[3]), float(lon[3])), rel=1e-14
    )


def test_invalid_input_raises_geo_error() -> None:
    with pytest.raises(GeoError, match="ref_lat_deg"):
        LocalFrame(91.0, 0.0)
    with pytest.raises(GeoError, match="finite"):
        LocalFrame(float("nan"), 0.0)
    with pytest.raises(GeoError, match="finite"):
        LocalFrame(0.0, 0.0, float("inf"))
    with pytest.raises(GeoError):
        LocalFrame("39.5", 0.0)  # type: ignore[arg-type]
    frame = LocalFrame(0.0, 0.0)
    with pytest.raises(GeoError, match="lat_deg"):
        frame.to_ned(90.5, 0.0, 0.0)
    with pytest.raises(GeoError, match="north_m"):
        frame.to_geodetic(float("nan"), 0.0, 0.0)
    with pytest.raises(GeoError, match="east_m"):
        frame.to_geodetic(0.0, np.array([0.0, np.inf]), 0.0)
    with pytest.raises(GeoError):
        distance_m(0.0, 0.0, -91.0, 0.0)
    with pytest.raises(GeoError):
        angle_diff_rad(float("nan"), 0.0)
    assert issubclass(GeoError, ValueError)


# --- spherical helpers -----------------------------------------------------------------------------------


def test_haversine_known_distances() -> None:
    r = 6_371_008.8
    assert distance_m(0.0, 0.0, 0.0, 90.0) == pytest.approx(math.pi * r / 2, rel=1e-12)
    # antipodes: haversine's h rounds near 1 there, costing ~0.2 m
    assert distance_m(10.0, 20.0, -10.0, -160.0) == pytest.approx(math.pi * r, rel=1e-7)
    assert distance_m(UPV_LAT_DEG, UPV_LON_DEG, UPV_LAT_DEG, UPV_LON_DEG) == 0.0
    # WGS84 geodesic (Vincenty) within the sphere's 0.5 %
    assert distance_m(*FLINDERS, *BUNINYONG) == pytest.approx(FLINDERS_BUNINYONG_M, rel=5e-3)
    # city centres: London–Paris ≈ 344 km, Madrid–Barcelona ≈ 505 km
    assert distance_m(51.5074, -0.1278, 48.8566, 2.3522) == pytest.approx(343_500.0, rel=0.01)
    assert distance_m(40.4168, -3.7038, 41.3874, 2.1686) == pytest.approx(505_000.0, rel=0.01)
    # symmetric
    assert distance_m(*FLINDERS, *BUNINYONG) == pytest.approx(distance_m(*BUNINYONG, *FLINDERS), rel=1e-14)


def test_bearings() -> None:
    assert bearing_rad(0.0, 0.0, 1.0, 0.0) == pytest.approx(0.0, abs=1e-12)
    assert bearing_rad(0.0, 0.0, 0.0, 1.0) == pytest.approx(math.pi / 2, abs=1e-12)
    assert bearing_rad(0.0, 0.0, -1.0, 0.0) == pytest.approx(math.pi, abs=1e-12)
    assert bearing_rad(0.0, 0.0, 0.0, -1.0) == pytest.approx(3 * math.pi / 2, abs=1e-12)
    # sphere vs ellipsoid: within 0.2 deg of Vincenty's azimuth
    az = math.degrees(bearing_rad(*FLINDERS, *BUNINYONG))
    assert az == pytest.approx(FLINDERS_BUNINYONG_AZIMUTH_DEG, abs=0.2)
    # great circle from London heading to New York starts north of west
    assert 280.0 < math.degrees(bearing_rad(51.5, -0.13, 40.7, -74.0)) < 290.0


def test_wrap_pi_is_the_one_convention_minus_pi_kept_plus_pi_folded() -> None:
    assert wrap_pi(0.0) == 0.0
    assert wrap_pi(-math.pi) == -math.pi  # [−π, π): −π is kept, +π maps to −π
    assert wrap_pi(math.pi) == -math.pi
    assert wrap_pi(3 * math.pi) == -math.pi
    assert wrap_pi(1.5 * math.pi) == pytest.approx(-0.5 * math.pi)
    assert wrap_pi(-7.0) == pytest.approx(-7.0 + 2 * math.pi)
    # a hair below −π: (a + π) mod 2π rounds up to 2π, the expression gives +π; folded to −π
    below = math.nextafter(-math.pi, -math.inf)
    assert (below + math.pi) % (2.0 * math.pi) - math.pi == math.pi
    assert wrap_pi(below) == -math.pi
    assert wrap_pi(np.array([below]))[0] == -math.pi
    for a in (-7.0, -1.0, 0.0, 0.3, 3.3, 12.0):  # elsewhere the same float as the expression
        assert wrap_pi(a) == (a + math.pi) % (2.0 * math.pi) - math.pi
    arr = np.array([-7.0, math.pi, 0.1, -math.pi, 4.0])
    out = wrap_pi(arr)
    assert out[1] == out[3] == -math.pi
    assert np.array_equal(out[[0, 2, 4]], (arr[[0, 2, 4]] + math.pi) % (2.0 * math.pi) - math.pi)
    assert math.isnan(wrap_pi(math.nan))  # not validated: NaN stays NaN
    # where exactly ±π comes from in flight: a yaw of ±180° in a pilot track, a due-south course
    assert wrap_pi(math.radians(180.0)) == wrap_pi(math.radians(-180.0)) == -math.pi
    assert track_rad(-5.0, 0.0) == math.pi and wrap_pi(track_rad(-5.0, 0.0)) == -math.pi
    assert np.isnan(wrap_pi(np.array([math.nan, 0.0]))[0])


def test_wrap_2pi() -> None:
    assert wrap_2pi(0.0) == 0.0
    assert wrap_2pi(2 * math.pi) == 0.0
    assert wrap_2pi(-1e-20) == 0.0  # not 2π
    assert wrap_2pi(-math.pi / 2) == pytest.approx(1.5 * math.pi)
    assert wrap_2pi(7.0) == pytest.approx(7.0 - 2 * math.pi)


@given(st.floats(-1e6, 1e6))
def test_wrap_ranges(angle_rad: float) -> None:
    w = wrap_pi(angle_rad)
    assert -math.pi <= w < math.pi
    assert math.cos(w) == pytest.approx(math.cos(angle_rad), abs=1e-9)
    assert math.sin(w) == pytest.approx(math.sin(angle_rad), abs=1e-9)
    w2 = wrap_2pi(angle_rad)
    assert 0.0 <= w2 < 2 * math.pi
    assert math.sin(w2) == pytest.approx(math.sin(angle_rad), abs=1e-9)


def test_angle_diff() -> None:
    assert angle_diff_rad(math.radians(10), math.radians(350)) == pytest.approx(math.radians(20))
    assert angle_diff_rad(math.radians(350), math.radians(10)) == pytest.approx(math.radians(-20))
    assert angle_diff_rad(0.0, math.pi) == -math.pi  # half a turn: −π, as wrap_pi
    assert angle_diff_rad(math.pi, 0.0) == -math.pi
    assert angle_diff_rad(np.array([0.0, 1.0]), 0.5) == pytest.approx([-0.5, 0.5])


def test_track() -> None:
    assert track_rad(1.0, 0.0) == 0.0
    assert track_rad(0.0, 1.0) == pytest.approx(math.pi / 2)
    assert track_rad(-1.0, 0.0) == pytest.approx(math.pi)
    assert track_rad(0.0, -2.0) == pytest.approx(1.5 * math.pi)
    assert track_rad(-1.0, -1e-300) < 2 * math.pi
    assert track_rad(0.0, 0.0) == 0.0
    assert track_rad(np.array([1.0, 0.0]), np.array([1.0, -1.0])) == pytest.approx(
        [math.pi / 4, 1.5 * math.pi]
    )


# --- attitude rates --------------------------------------------------------------------------------------


def _body_rates_from_rotations(
    euler_rad: tuple[float, float, float], euler_rate_rad_s: tuple[float, float, float], dt_s: float = 1e-6
) -> np.ndarray:
    """Body-frame angular velocity of a body whose (roll, pitch, yaw) move at the given rates, from the
    rotation matrices themselves: R(t)ᵀ R(t + dt) = exp([ω]× dt) (independent of the formulas under test)."""
    from scipy.spatial.transform import Rotation

    def rot(angles: tuple[float, float, float]) -> Rotation:
        roll, pitch, yaw = angles
        return Rotation.from_euler("ZYX", [yaw, pitch, roll])  # aerospace: yaw, then pitch, then roll

    later = tuple(a + r * dt_s for a, r in zip(euler_rad, euler_rate_rad_s, strict=True))
    earlier = tuple(a - r * dt_s for a, r in zip(euler_rad, euler_rate_rad_s, strict=True))
    return (rot(earlier).inv() * rot(later)).as_rotvec() / (2 * dt_s)  # type: ignore[arg-type]


def test_body_rates_match_the_rotation_matrices() -> None:
    # a SITL zigzag corner: rolled 10°, pitch swinging through −9°…+10°, heading rising at 0.065 rad/s
    cases = [
        ((math.radians(10), math.radians(-3), 0.3), (0.05, 0.66, 0.065)),
        ((math.radians(-25), math.radians(20), -2.0), (-0.4, 0.2, -0.3)),
        ((0.0, 0.0, 1.0), (0.1, 0.2, 0.3)),
    ]
    for euler, rates in cases:
        expected = _body_rates_from_rotations(euler, rates)
        p, q, r = body_rates_rad_s(euler[0], euler[1], *rates)
        assert [p, q, r] == pytest.approx(list(expected), abs=1e-7)
        # and the heading rate comes back from the body rates: the round trip of the two relations
        assert euler_yaw_rate_rad_s(euler[0], euler[1], q, r) == pytest.approx(rates[2], abs=1e-12)


def test_yawspeed_is_not_the_heading_rate_when_tilt_changes() -> None:
    """At the SITL corner of issue 15, r is −0.054 rad/s while the heading rises at +0.065 rad/s."""
    roll_rad, pitch_rad = math.radians(10.0), 0.0
    pitch_rate_rad_s, heading_rate_rad_s = 0.68, 0.065
    _p, q, r = body_rates_rad_s(roll_rad, pitch_rad, 0.0, pitch_rate_rad_s, heading_rate_rad_s)
    assert r == pytest.approx(-0.054, abs=0.003)  # of the opposite sign
    assert euler_yaw_rate_rad_s(roll_rad, pitch_rad, q, r) == pytest.approx(heading_rate_rad_s)


def test_level_copter_heading_rate_is_yawspeed() -> None:
    assert euler_yaw_rate_rad_s(0.0, 0.0, 0.7, 0.2) == 0.2
    assert isinstance(euler_yaw_rate_rad_s(0.0, 0.0, 0.7, 0.2), float)


def test_euler_yaw_rate_vectorised_and_guarded_at_gimbal_lock() -> None:
    roll = np.array([0.0, 0.2, -0.3])
    pitch = np.array([0.1, -0.2, 0.3])
    q = np.array([0.5, -0.1, 0.2])
    r = np.array([0.05, 0.3, -0.2])
    out = euler_yaw_rate_rad_s(roll, pitch, q, r)
    assert out == pytest.approx([euler_yaw_rate_rad_s(*v) for v in zip(roll, pitch, q, r, strict=True)])
    for pitch_rad in (math.pi / 2, -math.pi / 2, math.pi / 2 + 1e-9):
        rate = euler_yaw_rate_rad_s(0.0, pitch_rad, 0.0, 0.1)
        assert math.isfinite(rate)
        assert abs(rate) == pytest.approx(0.1 / MIN_COS_PITCH)
    with pytest.raises(GeoError):
        euler_yaw_rate_rad_s(0.0, float("nan"), 0.0, 0.1)
    with pytest.raises(GeoError):
        body_rates_rad_s(0.0, 0.0, 0.0, float("inf"), 0.1)


# --- the heading a copter holds ---------------------------------------------------------------------------


def _euler_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch),
                              math.cos(yaw), math.sin(yaw))  # fmt: skip
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    return rz @ ry @ rx


def _axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return np.eye(3) + math.sin(angle) * k + (1.0 - math.cos(angle)) * k @ k


def _euler_of(r: np.ndarray) -> tuple[float, float, float]:
    return math.atan2(r[2, 1], r[2, 2]), -math.asin(r[2, 0]), math.atan2(r[1, 0], r[0, 0])


@settings(max_examples=300, deadline=None)
@given(
    st.floats(-0.8, 0.8), st.floats(-0.8, 0.8), st.floats(-3.14, 3.14),
    st.tuples(*(st.floats(-1.0, 1.0),) * 3),
)  # fmt: skip
def test_thrust_vector_heading_is_the_turn_after_which_the_tilt_carries_the_vertical_onto_the_body_z(
    roll: float, pitch: float, yaw: float, rates: tuple[float, float, float]
) -> None:
    """R = R_tilt · R_z(h), R_tilt the shortest rotation of the vertical onto the body's z axis (ArduPilot's
    attitude_from_thrust_vector); and ḣ from the body rates is the derivative of h along the motion."""
    r = _euler_matrix(roll, pitch, yaw)
    b3 = r[:, 2]
    cross = np.cross([0.0, 0.0, 1.0], b3)
    tilt = np.eye(3)
    if np.linalg.norm(cross) > 1e-12:
        tilt = _axis_angle(cross / np.linalg.norm(cross), math.atan2(np.linalg.norm(cross), b3[2]))
    twist = tilt.T @ r
    assert twist[2, 2] == pytest.approx(1.0, abs=1e-9)  # what is left is a turn about the vertical
    h = thrust_vector_heading_rad(roll, pitch, yaw)
    assert angle_diff_rad(h, math.atan2(twist[1, 0], twist[0, 0])) == pytest.approx(0.0, abs=1e-9)
    omega = np.array(rates)
    dt = 1e-6
    norm = float(np.linalg.norm(omega))
    r2 = r @ _axis_angle(omega / norm, norm * dt) if norm > 0 else r
    h2 = thrust_vector_heading_rad(*_euler_of(r2))
    rate = thrust_vector_heading_rate_rad_s(roll, pitch, yaw, *rates)
    assert angle_diff_rad(h2, h) / dt == pytest.approx(rate, abs=1e-4)


def test_thrust_vector_heading_is_the_yaw_when_level_or_tilted_about_one_axis_and_not_otherwise() -> None:
    assert thrust_vector_heading_rad(0.0, 0.0, 1.2) == pytest.approx(1.2)
    assert thrust_vector_heading_rad(0.3, 0.0, -2.0) == pytest.approx(-2.0)
    assert thrust_vector_heading_rad(0.0, -0.3, 0.5) == pytest.approx(0.5)
    assert thrust_vector_heading_rad(0.0, 0.0, math.pi) == -math.pi  # the project's one convention
    # rolled 10°, pitched −9.4° (SITL's zigzag leg): the Euler yaw reads −0.82° at a held heading of 0
    roll, pitch = math.radians(10.0), math.radians(-9.4)
    yaw = roll * pitch / 2.0
    assert math.degrees(thrust_vector_heading_rad(roll, pitch, yaw)) == pytest.approx(0.0, abs=0.01)
    # a level copter's heading rate is yawspeed; a tilted one holding still turns at none
    assert thrust_vector_heading_rate_rad_s(0.0, 0.0, 0.4, 0.2, -0.1, 0.05) == pytest.approx(0.05)
    assert thrust_vector_heading_rate_rad_s(0.2, -0.3, 1.0, 0.0, 0.0, 0.0) == 0.0
    with pytest.raises(GeoError, match="pitch_rad"):
        thrust_vector_heading_rad(0.0, math.nan, 0.0)
    with pytest.raises(GeoError, match="body_q_rad_s"):
        thrust_vector_heading_rate_rad_s(0.0, 0.0, 0.0, 0.0, math.inf, 0.0)
