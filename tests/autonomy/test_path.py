"""Tests for the arc-length reference path (algorithms §4, §5.4)."""

from __future__ import annotations

import math
import timeit

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uastb.autonomy.path import PathFrame, ReferencePath

LOOP_M = np.array(
    [
        (-4000, 800),
        (-1000, 600),
        (2000, 900),
        (2900, 2400),
        (2000, 4000),
        (-1000, 4200),
        (-4000, 4000),
        (-5000, 2400),
    ],
    dtype=float,
)
LOOP = ReferencePath.from_waypoints(LOOP_M, closed=True)


def _circle_points(radius_m: float, n: int, ccw: bool = True) -> np.ndarray:
    a = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    pts = radius_m * np.column_stack([np.cos(a), np.sin(a)])
    return pts if ccw else pts[::-1]


def _circ_diff(a: np.ndarray, b: np.ndarray, length: float) -> np.ndarray:
    return (a - b + length / 2) % length - length / 2


def test_two_points_is_a_straight_line() -> None:
    path = ReferencePath.from_waypoints([[100.0, 50.0], [400.0, 450.0]])
    assert path.length_m == pytest.approx(500.0, rel=1e-12)
    s = np.array([0.0, 125.0, 500.0])
    np.testing.assert_allclose(path.position(s), [[100, 50], [175, 150], [400, 450]], atol=1e-9)
    np.testing.assert_allclose(path.tangent(s), np.tile([0.6, 0.8], (3, 1)), atol=1e-12)
    np.testing.assert_allclose(path.normal(s), np.tile([-0.8, 0.6], (3, 1)), atol=1e-12)
    np.testing.assert_allclose(path.curvature(s), 0.0, atol=1e-15)
    assert math.isinf(path.min_radius_m())
    assert not path.closed and path.route_start_s == 0.0


def test_open_path_is_clamped_and_interpolates_waypoints() -> None:
    pts = np.array([[0, 0], [1000, 500], [500, 1500], [-800, 900], [-200, -300]], dtype=float)
    path = ReferencePath.from_waypoints(pts)
    np.testing.assert_allclose(path.position(0.0), pts[0], atol=1e-9)
    np.testing.assert_allclose(path.position(path.length_m), pts[-1], atol=1e-9)
    np.testing.assert_allclose(path.position(-50.0), pts[0], atol=1e-9)
    np.testing.assert_allclose(path.position(path.length_m + 99.0), pts[-1], atol=1e-9)
    s_way = path.project(pts)
    assert np.all(np.diff(s_way) > 0)
    np.testing.assert_allclose(path.position(s_way), pts, atol=1e-6)


@pytest.mark.parametrize("ccw", [True, False])
def test_closed_circle_length_and_signed_curvature(ccw: bool) -> None:
    radius = 1000.0
    path = ReferencePath.from_waypoints(_circle_points(radius, 24, ccw), closed=True)
    assert path.length_m == pytest.approx(2 * math.pi * radius, rel=1e-4)
    s = np.linspace(0.0, path.length_m, 400, endpoint=False)
    np.testing.assert_allclose(np.linalg.norm(path.position(s), axis=1), radius, rtol=1e-4)
    sign = 1.0 if ccw else -1.0
    np.testing.assert_allclose(path.curvature(s), sign / radius, rtol=1e-2)  # 24-knot spline
    # left normal points to the centre of a counter-clockwise circle
    inward = -path.position(s) / radius
    assert np.all(np.einsum("ij,ij->i", path.normal(s), inward) * sign > 0.999)


def test_kabul_loop_figures_and_unit_speed() -> None:
    """§5.4: loop length 19.9 km, min radius 1.49 km centripetal, 1.34 km chord; §4: |dP/ds| ≈ 1."""
    assert LOOP.length_m == pytest.approx(19_900, abs=50)
    assert LOOP.min_radius_m() == pytest.approx(1490, abs=10)
    chord = ReferencePath.from_waypoints(LOOP_M, closed=True, knots="chord")
    assert chord.min_radius_m() == pytest.approx(1340, abs=10)
    s = np.linspace(0.0, LOOP.length_m, 40_001)
    step = np.linalg.norm(np.diff(LOOP.position(s), axis=0), axis=1) / (s[1] - s[0])
    assert np.max(np.abs(step - 1.0)) < 1e-5
    np.testing.assert_allclose(LOOP.position(LOOP.length_m), LOOP.position(0.0), atol=1e-9)


def test_closed_path_wraps() -> None:
    s = np.linspace(-3000.0, 3000.0, 13)
    length = LOOP.length_m
    np.testing.assert_allclose(LOOP.position(s + length), LOOP.position(s), atol=1e-6)
    np.testing.assert_allclose(LOOP.position(s + 3 * length), LOOP.position(s), atol=1e-6)
    np.testing.assert_allclose(LOOP.position(-500.0), LOOP.position(length - 500.0), atol=1e-6)


def test_frame_matches_separate_queries_and_geometry() -> None:
    s = np.linspace(0.0, LOOP.length_m, 257)
    fr = LOOP.frame(s)
    np.testing.assert_allclose(fr.p, LOOP.position(s), atol=1e-9)
    np.testing.assert_allclose(fr.T, LOOP.tangent(s), atol=1e-12)
    np.testing.assert_allclose(fr.N, LOOP.normal(s), atol=1e-12)
    np.testing.assert_allclose(fr.kappa, LOOP.curvature(s), atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(fr.T, axis=1), 1.0, atol=1e-12)
    cross = fr.T[:, 0] * fr.N[:, 1] - fr.T[:, 1] * fr.N[:, 0]
    np.testing.assert_allclose(cross, 1.0, atol=1e-12)
    for k in range(0, len(s), 16):
        one = LOOP.frame(float(s[k]))
        assert isinstance(one, PathFrame) and isinstance(one.kappa, float)
        np.testing.assert_allclose(one.p, fr.p[k], atol=1e-9)
        np.testing.assert_allclose(one.T, fr.T[k], atol=1e-12)
        assert one.kappa == pytest.approx(float(fr.kappa[k]), abs=1e-15)


def test_curvature_is_derivative_of_heading_and_tangent_of_position() -> None:
    ds = 0.5
    s = np.linspace(100.0, LOOP.length_m - 100.0, 97)
    heading = np.unwrap(np.arctan2(*LOOP.tangent(np.stack([s - ds, s + ds]))[..., ::-1].T), axis=1)
    np.testing.assert_allclose(
        (heading[:, 1] - heading[:, 0]) / (2 * ds), LOOP.curvature(s), atol=1e-8
    )
    dp = (LOOP.position(s + ds) - LOOP.position(s - ds)) / (2 * ds)
    np.testing.assert_allclose(dp, LOOP.tangent(s), atol=1e-6)


def test_lead_in_segment() -> None:
    pts = np.array([[0, 0], [2000, 0], [3000, 1500]], dtype=float)
    base = ReferencePath.from_waypoints(pts)
    path = ReferencePath.from_waypoints(pts, lead_in_m=800.0)
    assert path.route_start_s == 800.0
    assert path.length_m == pytest.approx(base.length_m + 800.0, rel=1e-9)
    assert path.route_length_m == pytest.approx(base.length_m, rel=1e-9)
    t0 = base.tangent(0.0)
    np.testing.assert_allclose(path.position(800.0), pts[0], atol=1e-9)
    np.testing.assert_allclose(path.position(0.0), pts[0] - 800.0 * t0, atol=1e-9)
    np.testing.assert_allclose(path.position(300.0), pts[0] - 500.0 * t0, atol=1e-9)
    np.testing.assert_allclose(path.curvature(np.linspace(0, 799, 20)), 0.0, atol=1e-15)
    np.testing.assert_allclose(path.tangent(799.999), path.tangent(800.001), atol=1e-5)
    s = np.linspace(0.0, base.length_m, 50)
    np.testing.assert_allclose(path.position(s + 800.0), base.position(s), atol=1e-6)


def test_closed_path_with_lead_in_wraps_on_the_loop_only() -> None:
    path = ReferencePath.from_waypoints(LOOP_M, closed=True, lead_in_m=1000.0)
    assert path.closed and path.route_start_s == 1000.0
    loop = path.route_length_m
    assert loop == pytest.approx(LOOP.length_m, rel=1e-9)
    s = np.linspace(1000.0, 1000.0 + loop, 11)
    np.testing.assert_allclose(path.position(s + loop), path.position(s), atol=1e-6)
    np.testing.assert_allclose(path.position(s), LOOP.position(s - 1000.0), atol=1e-6)
    np.testing.assert_allclose(path.position(-10.0), path.position(0.0), atol=1e-12)
    np.testing.assert_allclose(path.position(1000.0), LOOP_M[0], atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(st.floats(0.0, 1.0), st.floats(-400.0, 400.0))
def test_project_recovers_arc_length(frac: float, offset_m: float) -> None:
    """Offsets below the minimum radius (1.49 km) project back to the foot point."""
    s = frac * LOOP.length_m
    q = LOOP.position(s) + offset_m * LOOP.normal(s)
    err = _circ_diff(np.array(LOOP.project(q)), np.array(s), LOOP.length_m)
    assert abs(float(err)) < 1e-6


def test_project_is_vectorised_and_nearest() -> None:
    rng = np.random.default_rng(7)
    q = rng.uniform([-6000, -1000], [4000, 6000], size=(200, 2))
    s = LOOP.project(q)
    assert s.shape == (200,)
    dense = LOOP.sample(2.0)
    d_dense = np.min(np.linalg.norm(q[:, None, :] - dense[None], axis=-1), axis=1)
    d_proj = np.linalg.norm(LOOP.position(s) - q, axis=1)
    assert np.all(d_proj <= d_dense + 1e-6)


def test_sample_spacing() -> None:
    pts = LOOP.sample(100.0)
    gaps = np.linalg.norm(np.diff(np.vstack([pts, pts[:1]]), axis=0), axis=1)
    assert np.all(gaps <= 100.0) and np.all(gaps > 99.0)
    line = ReferencePath.from_waypoints([[0, 0], [1000, 0]]).sample(300.0)
    np.testing.assert_allclose(line[:, 0], [0, 250, 500, 750, 1000], atol=1e-9)


def test_non_monotone_hairpin() -> None:
    pts = np.array([[0, 0], [3000, 0], [3500, 1000], [3000, 2000], [0, 2000]], dtype=float)
    path = ReferencePath.from_waypoints(pts, knots="chord")
    x = path.position(np.linspace(0.0, path.length_m, 500))[:, 0]
    assert np.any(np.diff(x) > 0) and np.any(np.diff(x) < 0)
    assert float(np.max(path.curvature(np.linspace(0, path.length_m, 500)))) > 0.0


def test_invalid_inputs() -> None:
    with pytest.raises(ValueError):
        ReferencePath.from_waypoints([[0, 0]])
    with pytest.raises(ValueError):
        ReferencePath.from_waypoints([[0, 0], [0, 0], [1, 1]])
    with pytest.raises(ValueError):
        ReferencePath.from_waypoints([[0, 0], [1, 1]], closed=True)
    with pytest.raises(ValueError):
        ReferencePath.from_waypoints([[0, 0], [1, 1]], knots="bogus")


def test_scalar_frame_is_fast() -> None:
    """Target: < 30 µs for one scalar frame (called every simulation step)."""
    per_call = min(timeit.repeat(lambda: LOOP.frame(1234.5), number=2000, repeat=5)) / 2000
    assert per_call < 30e-6
