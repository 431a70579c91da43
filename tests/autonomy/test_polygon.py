"""autonomy.polygon, the one polygon module (issue 15 item 6): closed-form cases, and property
tests against brute force written independently (a winding number, per-edge projections)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from uastb.autonomy.polygon import distance_to_boundary, points_in_polygon, signed_area

SQUARE = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]])
ELL = np.array([[0, 0], [4, 0], [4, 1], [1, 1], [1, 3], [0, 3]], dtype=float)  # concave


def test_closed_form_square():
    pts = np.array([[5, 5], [-1, 5], [11, 11], [9.99, 0.01], [5, 12]])
    np.testing.assert_array_equal(points_in_polygon(pts, SQUARE), [1, 0, 0, 1, 0])
    np.testing.assert_allclose(
        distance_to_boundary(pts, SQUARE), [5, 1, math.sqrt(2), 0.01, 2], atol=1e-12
    )
    assert signed_area(SQUARE) == 100.0
    assert signed_area(SQUARE[::-1]) == -100.0  # clockwise


def test_closed_form_concave_ell():
    pts = np.array([[0.5, 2.0], [2.0, 2.0], [3.0, 0.5], [2.0, 0.9]])
    np.testing.assert_array_equal(points_in_polygon(pts, ELL), [1, 0, 1, 1])
    np.testing.assert_allclose(distance_to_boundary(pts, ELL), [0.5, 1.0, 0.5, 0.1], atol=1e-12)
    assert signed_area(ELL) == 4 * 1 + 1 * 2


def test_one_point_and_lists_are_accepted():
    assert points_in_polygon([5.0, 5.0], SQUARE.tolist()).tolist() == [True]
    assert distance_to_boundary((5.0, 1.0), SQUARE).tolist() == [1.0]
    assert signed_area([(0, 0), (2, 0), (0, 3)]) == 3.0


def _winding(p: np.ndarray, poly: np.ndarray) -> int:
    """Winding number by summing the angles each edge subtends (brute force, per point)."""
    total = 0.0
    for a, b in zip(poly, np.roll(poly, -1, axis=0), strict=True):
        u, v = a - p, b - p
        total += math.atan2(u[0] * v[1] - u[1] * v[0], u[0] * v[0] + u[1] * v[1])
    return round(total / (2 * math.pi))


def _edge_distance(p: np.ndarray, poly: np.ndarray) -> float:
    best = math.inf
    for a, b in zip(poly, np.roll(poly, -1, axis=0), strict=True):
        ab = b - a
        t = min(1.0, max(0.0, float(np.dot(p - a, ab) / np.dot(ab, ab))))
        best = min(best, float(np.hypot(*(p - (a + t * ab)))))
    return best


coord = st.floats(-50.0, 50.0, allow_nan=False, allow_infinity=False)


@st.composite
def star_polygons(draw) -> np.ndarray:
    """Simple polygons: vertices at increasing angles round a centre (star-shaped)."""
    n = draw(st.integers(3, 9))
    cx, cy = draw(coord), draw(coord)
    gaps = draw(st.lists(st.floats(0.2, 1.0), min_size=n, max_size=n))
    angles = np.cumsum(gaps) / sum(gaps) * 2 * math.pi
    radii = draw(st.lists(st.floats(1.0, 30.0), min_size=n, max_size=n))
    return np.column_stack([cx + np.cos(angles) * radii, cy + np.sin(angles) * radii])


@settings(max_examples=150, deadline=None)
@given(star_polygons(), st.lists(st.tuples(coord, coord), min_size=1, max_size=20))
def test_point_in_polygon_agrees_with_the_winding_number(poly, points):
    pts = np.array(points)
    got = points_in_polygon(pts, poly)
    d = distance_to_boundary(pts, poly)
    for p, inside, dist in zip(pts, got, d, strict=True):
        np.testing.assert_allclose(dist, _edge_distance(p, poly), rtol=1e-9, atol=1e-9)
        if dist > 1e-6:  # on the boundary either answer is right
            assert inside == (_winding(p, poly) != 0)


@settings(max_examples=100, deadline=None)
@given(
    st.floats(0.1, 1e4),
    st.floats(0.1, 1e4),
    st.floats(-math.pi, math.pi),
    coord,
    coord,
)
def test_area_of_a_rotated_rectangle_is_width_times_height(w, h, angle, x0, y0):
    c, s = math.cos(angle), math.sin(angle)
    rect = np.array([[0, 0], [w, 0], [w, h], [0, h]]) @ np.array([[c, s], [-s, c]]) + (x0, y0)
    assert math.isclose(signed_area(rect), w * h, rel_tol=1e-9, abs_tol=1e-6)
    assert math.isclose(signed_area(rect[::-1]), -w * h, rel_tol=1e-9, abs_tol=1e-6)
    centre = rect.mean(axis=0)
    assert points_in_polygon(centre, rect)[0]
    assert math.isclose(distance_to_boundary(centre, rect)[0], min(w, h) / 2, rel_tol=1e-6)


@settings(max_examples=100, deadline=None)
@given(star_polygons())
def test_area_is_the_sum_of_the_fan_triangles(poly):
    """A star polygon is the union of the triangles from its centre: their areas add up."""
    c = poly.mean(axis=0)
    fan = sum(signed_area([c, a, b]) for a, b in zip(poly, np.roll(poly, -1, axis=0), strict=True))
    assert math.isclose(signed_area(poly), fan, rel_tol=1e-9, abs_tol=1e-9)
