"""Tests for uastb.geo: local ENU frame about an origin and the bearing/θ conversion."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uastb.geo import LocalFrame, bearing_deg_to_theta_rad, theta_rad_to_bearing_deg

KABUL = LocalFrame(69.184143, 34.537651)
# algorithms.md §5.1 table (flat N·cosφ₀·Δλ, M·Δφ approximation)
CORNERS = {
    "SW": ((69.122650, 34.491754), (-5645.0, -5091.4)),
    "NW": ((69.121734, 34.583547), (-5729.1, 5091.4)),
    "NE": ((69.246323, 34.583034), (5708.0, 5034.5)),
    "SE": ((69.245865, 34.492267), (5666.0, -5034.5)),
}
A_M, F = 6_378_137.0, 1 / 298.257223563


@pytest.mark.parametrize("name", sorted(CORNERS))
def test_kabul_corners_match_reference_table(name):
    (lon, lat), (x_ref, y_ref) = CORNERS[name]
    x, y = KABUL.to_local(lon, lat)
    # exact ENU differs from the flat table by meridian convergence: ≤ 3.1 m at these corners
    assert abs(x - x_ref) < 3.5
    assert abs(y - y_ref) < 2.0


def test_matches_flat_approximation_near_origin():
    """Within 100 m of the origin ENU equals x = N cosφ₀ Δλ, y = M Δφ (§5.1) to < 1 cm."""
    phi0 = math.radians(KABUL.lat0_deg)
    e2 = F * (2 - F)
    n_m = A_M / math.sqrt(1 - e2 * math.sin(phi0) ** 2)
    m_m = A_M * (1 - e2) / (1 - e2 * math.sin(phi0) ** 2) ** 1.5
    assert n_m * math.cos(phi0) * math.pi / 180 == pytest.approx(91_798.7, abs=0.1)
    assert m_m * math.pi / 180 == pytest.approx(110_932.1, abs=0.1)
    dlon, dlat = 60 / 91_798.7, -70 / 110_932.1
    x, y = KABUL.to_local(KABUL.lon0_deg + dlon, KABUL.lat0_deg + dlat)
    assert x == pytest.approx(n_m * math.cos(phi0) * math.radians(dlon), abs=0.01)
    assert y == pytest.approx(m_m * math.radians(dlat), abs=0.01)


def test_origin_maps_to_zero_and_scalars_are_floats():
    x, y = KABUL.to_local(KABUL.lon0_deg, KABUL.lat0_deg)
    assert isinstance(x, float) and isinstance(y, float)
    assert abs(x) < 1e-9 and abs(y) < 1e-9


def test_vectorised_matches_scalar():
    lonlat = np.array([c[0] for c in CORNERS.values()])
    xs, ys = KABUL.to_local(lonlat[:, 0], lonlat[:, 1])
    assert xs.shape == (4,)
    for i, (lon, lat) in enumerate(lonlat):
        x, y = KABUL.to_local(lon, lat)
        assert xs[i] == pytest.approx(x, abs=1e-9) and ys[i] == pytest.approx(y, abs=1e-9)


def test_centred_on_kabul_corners():
    frame = LocalFrame.centred_on([c[0] for c in CORNERS.values()])
    assert frame.lon0_deg == pytest.approx(69.184143, abs=1e-6)
    assert frame.lat0_deg == pytest.approx(34.537651, abs=1e-6)
    assert frame.alt0_m == 0.0


def test_to_local3_up_is_curvature_drop():
    """A point on the ellipsoid at distance d lies ≈ d²/(2R) below the tangent plane."""
    lon, lat = KABUL.to_geodetic3(10_000.0, 0.0, 0.0)[:2]
    _, _, up = KABUL.to_local3(lon, lat, 0.0)
    assert up == pytest.approx(-(10_000.0**2) / (2 * 6_371_000.0), rel=0.01)


offsets = st.floats(-50_000.0, 50_000.0)
origins = st.tuples(st.floats(-180.0, 180.0), st.floats(-80.0, 80.0), st.floats(-100.0, 3000.0))


@settings(max_examples=200, deadline=None)
@given(origin=origins, east=offsets, north=offsets)
def test_geodetic_local_geodetic_round_trip(origin, east, north):
    frame = LocalFrame(*origin)
    lon, lat = frame.to_geodetic(east, north)
    e, n = frame.to_local(lon, lat)
    assert abs(e - east) < 1e-6 and abs(n - north) < 1e-6
    lon2, lat2 = frame.to_geodetic(e, n)
    m_per_deg = 111_320.0
    dlon = (lon2 - lon + 180.0) % 360.0 - 180.0
    assert abs(dlon) * m_per_deg * math.cos(math.radians(lat)) < 1e-6
    assert abs(lat2 - lat) * m_per_deg < 1e-6


@settings(max_examples=100, deadline=None)
@given(origin=origins, east=offsets, north=offsets, up=st.floats(-500.0, 5000.0))
def test_enu3_round_trip(origin, east, north, up):
    frame = LocalFrame(*origin)
    lon, lat, alt = frame.to_geodetic3(east, north, up)
    e, n, u = frame.to_local3(lon, lat, alt)
    assert max(abs(e - east), abs(n - north), abs(u - up)) < 1e-6


@pytest.mark.parametrize(
    ("bearing", "theta"),
    [
        (0.0, math.pi / 2),
        (90.0, 0.0),
        (180.0, -math.pi / 2),
        (270.0, math.pi),
        (105.0, -math.pi / 12),
        (-165.0, -7 * math.pi / 12),
        (-75.0, 11 * math.pi / 12),
        (15.0, 5 * math.pi / 12),
    ],
)
def test_bearing_to_theta(bearing, theta):
    assert bearing_deg_to_theta_rad(bearing) == pytest.approx(theta, abs=1e-12)


@pytest.mark.parametrize(
    ("theta", "bearing"),
    [
        (math.pi / 2, 0.0),
        (0.0, 90.0),
        (-math.pi / 2, 180.0),
        (math.pi, 270.0),
        (-math.pi / 12, 105.0),
    ],
)
def test_theta_to_bearing(theta, bearing):
    assert theta_rad_to_bearing_deg(theta) == pytest.approx(bearing, abs=1e-9)


@settings(max_examples=200, deadline=None)
@given(st.floats(-720.0, 720.0))
def test_bearing_round_trip_and_ranges(bearing):
    theta = bearing_deg_to_theta_rad(bearing)
    assert -math.pi < theta <= math.pi
    back = theta_rad_to_bearing_deg(theta)
    assert 0.0 <= back < 360.0
    diff = (back - bearing + 180.0) % 360.0 - 180.0
    assert abs(diff) < 1e-9


def test_conversions_vectorise():
    b = np.array([0.0, 90.0, 180.0, 270.0])
    np.testing.assert_allclose(bearing_deg_to_theta_rad(b), [math.pi / 2, 0, -math.pi / 2, math.pi])
    np.testing.assert_allclose(theta_rad_to_bearing_deg(bearing_deg_to_theta_rad(b)), b, atol=1e-9)


def test_fast_local_map_matches_the_exact_frame_and_falls_back_outside():
    import numpy as np

    from uastb.geo import FastLocalMap, LocalFrame

    frame = LocalFrame(69.184143, 34.537651)
    fast = FastLocalMap(frame, radius_m=100_000.0)
    assert fast.max_error_m < 1e-6
    rng = np.random.default_rng(4)
    for e, n in rng.uniform(-99_000, 99_000, size=(50, 2)):
        lon, lat = frame.to_geodetic(e, n)
        flon, flat = fast.to_geodetic(e, n)
        assert abs(flon - lon) < 1e-10 and abs(flat - lat) < 1e-10
        fe, fn = fast.to_local(lon, lat)
        assert abs(fe - e) < 1e-5 and abs(fn - n) < 1e-5
    far = fast.to_geodetic(250_000.0, 0.0)  # beyond the fitted radius: exact path
    assert far == frame.to_geodetic(250_000.0, 0.0)
    assert fast.to_local(*far) == frame.to_local(*far)
    # one point (the scalar fast path) and many (the array path) agree
    pts = rng.uniform(-99_000, 99_000, size=(20, 2))
    lon_a, lat_a = fast.to_geodetic(pts[:, 0], pts[:, 1])
    e_a, n_a = fast.to_local(lon_a, lat_a)
    for k, (e, n) in enumerate(pts.tolist()):  # plain Python floats
        lon, lat = fast.to_geodetic(e, n)
        assert type(lon) is float and abs(lon - lon_a[k]) < 1e-12 and abs(lat - lat_a[k]) < 1e-12
        fe, fn = fast.to_local(lon, lat)
        assert type(fe) is float and abs(fe - e_a[k]) < 1e-6 and abs(fn - n_a[k]) < 1e-6
