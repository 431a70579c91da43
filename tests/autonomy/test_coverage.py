"""Tests for coverage search: circle cover, obstacles, assignment, tours, coverage grid (§3)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from uastb.autonomy.coverage import (
    CoverageGrid,
    adjust_for_obstacles,
    assign_balanced,
    assign_voronoi,
    circle_cover,
    distance_to_boundary,
    hex_cover_count,
    hex_lattice,
    improve_two_opt,
    points_in_polygon,
    tour_length_m,
    tour_nearest_unvisited,
)

KABUL_M = np.array([(-5645.0, -5091.4), (5666.0, -5034.5), (5708.0, 5034.5), (-5729.1, 5091.4)])
OBSTACLES_M = np.array(
    [
        (4209.6, 2479.3, 600.0),
        (3291.6, -1958.0, 600.0),
        (-4052.3, -848.7, 600.0),
        (-380.3, -1403.3, 600.0),
    ]
)


def _dense_points(polygon: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """Uniform points inside the polygon plus points on its boundary and its vertices."""
    lo, hi = polygon.min(axis=0), polygon.max(axis=0)
    pts = rng.uniform(lo, hi, size=(n, 2))
    pts = pts[points_in_polygon(pts, polygon)]
    t = rng.uniform(0, 1, size=(n // 4, 1))
    k = rng.integers(0, len(polygon), n // 4)
    edge = polygon[k] + t * (np.roll(polygon, -1, axis=0)[k] - polygon[k])
    return np.vstack([pts, edge, polygon])


def _max_gap(centres: np.ndarray, pts: np.ndarray) -> float:
    return float(cKDTree(centres).query(pts)[0].max())


def _rect(w: float, h: float, angle: float = 0.0, origin=(0.0, 0.0)) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    base = np.array([[0, 0], [w, 0], [w, h], [0, h]], dtype=float)
    return base @ np.array([[c, s], [-s, c]]) + origin


# ---------------------------------------------------------------------- polygon helpers


def test_point_in_polygon_and_boundary_distance() -> None:
    square = _rect(10.0, 10.0)
    pts = np.array([[5, 5], [-1, 5], [11, 11], [9.99, 0.01]])
    np.testing.assert_array_equal(points_in_polygon(pts, square), [True, False, False, True])
    np.testing.assert_allclose(
        distance_to_boundary(pts, square), [5, 1, math.sqrt(2), 0.01], atol=1e-12
    )


# ---------------------------------------------------------------------- hex lattice


@settings(max_examples=80, deadline=None)
@given(st.floats(10.0, 20000.0), st.floats(10.0, 20000.0), st.floats(100.0, 3000.0))
def test_lattice_count_matches_closed_form(w: float, h: float, r: float) -> None:
    assert len(hex_lattice(w, h, r)) == hex_cover_count(w, h, r)


def test_lattice_covers_rectangle_exactly_at_the_critical_points() -> None:
    r, w, h = 750.0, 11437.0, 10183.0
    centres = hex_lattice(w, h, r)
    assert centres[:, 0].min() >= 0 and centres[:, 0].max() <= w
    gx, gy = np.meshgrid(np.linspace(0, w, 400), np.linspace(0, h, 400))
    assert _max_gap(centres, np.column_stack([gx.ravel(), gy.ravel()])) <= r * (1 + 1e-9)


def test_kabul_counts_of_section_3_3() -> None:
    assert hex_cover_count(11437, 10183, 750) == 95
    assert hex_cover_count(10183, 11437, 750) == 93
    assert hex_cover_count(11437, 10183, 1000) == 60
    assert hex_cover_count(10183, 11437, 1000) == 52
    assert min(hex_cover_count(11437, 10183, 1500), hex_cover_count(10183, 11437, 1500)) == 25
    centres = circle_cover(KABUL_M, 750.0)
    assert len(centres) <= 95
    assert len(centres) == 93
    pts = _dense_points(KABUL_M, 60_000, np.random.default_rng(0))
    assert _max_gap(centres, pts) <= 750.0 * (1 + 1e-9)
    assert np.all(
        points_in_polygon(centres, KABUL_M) | (distance_to_boundary(centres, KABUL_M) < 1e-6)
    )


@settings(max_examples=40, deadline=None)
@given(
    st.floats(200.0, 12000.0),
    st.floats(200.0, 12000.0),
    st.floats(150.0, 2500.0),
    st.floats(-math.pi, math.pi),
    st.booleans(),
)
def test_cover_really_covers_rectangles(
    w: float, h: float, r: float, angle: float, pa: bool
) -> None:
    poly = _rect(w, h, angle, origin=(-3000.0, 1234.0))
    centres = circle_cover(poly, r, principal_axis=pa)
    pts = _dense_points(poly, 4000, np.random.default_rng(1))
    assert _max_gap(centres, pts) <= r * (1 + 1e-9)
    # never more than the axis-aligned bounding-box lattice
    lo, hi = poly.min(axis=0), poly.max(axis=0)
    bw, bh = hi - lo
    assert len(centres) <= min(hex_cover_count(bw, bh, r), hex_cover_count(bh, bw, r))


def test_principal_axis_helps_a_rotated_strip() -> None:
    poly = _rect(10000.0, 1000.0, math.radians(35.0))
    aligned = circle_cover(poly, 600.0, principal_axis=False)
    rotated = circle_cover(poly, 600.0, principal_axis=True)
    assert len(rotated) < len(aligned)
    pts = _dense_points(poly, 20_000, np.random.default_rng(2))
    assert _max_gap(rotated, pts) <= 600.0 * (1 + 1e-9)


def test_cover_of_non_convex_polygon() -> None:
    ell = np.array([[0, 0], [6000, 0], [6000, 2000], [2000, 2000], [2000, 6000], [0, 6000]], float)
    centres = circle_cover(ell, 700.0)
    pts = _dense_points(ell, 40_000, np.random.default_rng(3))
    assert _max_gap(centres, pts) <= 700.0 * (1 + 1e-9)
    # discs that miss the L entirely were dropped
    assert np.all(
        points_in_polygon(centres, ell) | (distance_to_boundary(centres, ell) <= 700.0 + 1e-9)
    )
    full = circle_cover(_rect(6000, 6000), 700.0)
    assert len(centres) < len(full)


# ---------------------------------------------------------------------- obstacles


def test_adjust_for_obstacles_kabul() -> None:
    centres = circle_cover(KABUL_M, 750.0)
    d_before = np.linalg.norm(centres[:, None] - OBSTACLES_M[None, :, :2], axis=-1)
    inside_before = int(np.sum(np.any(d_before < 600.0, axis=1)))
    assert inside_before >= 1
    moved = adjust_for_obstacles(centres, OBSTACLES_M, clearance_m=100.0, radius_m=750.0)
    assert len(moved) == len(centres)  # a 750 m disc never fits inside a 600 m obstacle
    d_after = np.linalg.norm(moved[:, None] - OBSTACLES_M[None, :, :2], axis=-1)
    assert np.all(d_after >= 700.0 - 1e-6)
    changed = np.any(np.abs(moved - centres) > 1e-9, axis=1)
    assert np.all(changed == np.any(d_before < 700.0, axis=1))
    # moved radially: direction from the obstacle centre is kept
    for i in np.flatnonzero(changed):
        o = OBSTACLES_M[np.argmin(d_before[i]), :2]
        u0 = (centres[i] - o) / np.linalg.norm(centres[i] - o)
        u1 = (moved[i] - o) / np.linalg.norm(moved[i] - o)
        np.testing.assert_allclose(u0, u1, atol=1e-9)
        assert np.linalg.norm(moved[i] - o) == pytest.approx(700.0)


def test_adjust_for_obstacles_drop_and_degenerate_cases() -> None:
    obs = np.array([[0.0, 0.0, 1000.0]])
    centres = np.array([[100.0, 0.0], [0.0, 0.0], [0.0, 900.0], [5000.0, 0.0]])
    out = adjust_for_obstacles(centres, obs, clearance_m=50.0, radius_m=500.0)
    # [100, 0]: disc inside (100 + 500 ≤ 1000) → dropped; [0, 0] likewise
    np.testing.assert_allclose(out, [[0.0, 1050.0], [5000.0, 0.0]], atol=1e-9)
    out = adjust_for_obstacles(centres, obs, clearance_m=50.0)  # no radius: move only
    np.testing.assert_allclose(out[:2], [[1050.0, 0.0], [1050.0, 0.0]], atol=1e-9)
    assert len(adjust_for_obstacles(centres, np.zeros((0, 3)), 10.0)) == 4


# ---------------------------------------------------------------------- assignment


def test_assign_voronoi_is_nearest() -> None:
    rng = np.random.default_rng(4)
    centres, uavs = rng.uniform(0, 10_000, (200, 2)), rng.uniform(0, 10_000, (6, 2))
    labels = assign_voronoi(centres, uavs)
    brute = np.argmin(np.linalg.norm(centres[:, None] - uavs[None], axis=-1), axis=1)
    np.testing.assert_array_equal(labels, brute)


def _brute_balanced_cost(centres: np.ndarray, uavs: np.ndarray) -> float:
    cap = math.ceil(len(centres) / len(uavs))
    cost = np.linalg.norm(centres[:, None] - uavs[None], axis=-1)
    best = math.inf
    for labels in itertools.product(range(len(uavs)), repeat=len(centres)):
        if max(np.bincount(labels, minlength=len(uavs))) <= cap:
            best = min(best, float(cost[np.arange(len(centres)), labels].sum()))
    return best


@settings(max_examples=30, deadline=None)
@given(st.integers(1, 7), st.integers(1, 3), st.integers(0, 10_000))
def test_assign_balanced_is_capacity_optimal(k: int, m: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    centres, uavs = rng.uniform(0, 5000, (k, 2)), rng.uniform(0, 5000, (m, 2))
    labels = assign_balanced(centres, uavs)
    assert labels.shape == (k,)
    assert np.bincount(labels, minlength=m).max() <= math.ceil(k / m)
    cost = float(np.linalg.norm(centres - uavs[labels], axis=1).sum())
    assert cost == pytest.approx(_brute_balanced_cost(centres, uavs), rel=1e-9, abs=1e-6)


def test_assign_balanced_evens_out_the_west_edge_case() -> None:
    centres = circle_cover(KABUL_M, 750.0)
    uavs = np.column_stack([np.full(6, -5729.0), np.linspace(-4000, 4000, 6)])
    vor = np.bincount(assign_voronoi(centres, uavs), minlength=6)
    bal = np.bincount(assign_balanced(centres, uavs), minlength=6)
    assert vor.sum() == bal.sum() == len(centres)
    assert bal.max() <= math.ceil(len(centres) / 6)  # capacity ⌈k/M⌉ = 16 (93 = 5·16 + 13)
    assert vor.max() - vor.min() > bal.max() - bal.min()


# ---------------------------------------------------------------------- tours


def test_greedy_tour_visits_every_centre_once() -> None:
    rng = np.random.default_rng(6)
    centres = rng.uniform(0, 8000, (40, 2))
    start = np.array([-500.0, 4000.0])
    order = tour_nearest_unvisited(start, centres)
    assert sorted(order.tolist()) == list(range(40))
    assert order[0] == int(np.argmin(np.linalg.norm(centres - start, axis=1)))
    for a, b in itertools.pairwise(order[:10]):
        rest = [i for i in range(40) if i not in order[: list(order).index(b)]]
        d = np.linalg.norm(centres[rest] - centres[a], axis=1)
        assert np.linalg.norm(centres[b] - centres[a]) == pytest.approx(d.min())
    improved = improve_two_opt(start, centres, order)
    assert sorted(improved.tolist()) == list(range(40))
    assert tour_length_m(start, centres, improved) <= tour_length_m(start, centres, order) + 1e-9
    assert len(tour_nearest_unvisited(start, np.zeros((0, 2)))) == 0


def test_two_opt_untangles_a_line() -> None:
    xs = np.arange(1, 13, dtype=float) * 100.0
    centres = np.column_stack([xs, np.zeros_like(xs)])
    bad = np.random.default_rng(8).permutation(12)
    best = improve_two_opt(np.array([0.0, 0.0]), centres, bad)
    assert tour_length_m(np.array([0.0, 0.0]), centres, best) == pytest.approx(1200.0)
    np.testing.assert_array_equal(best, np.arange(12))


# ---------------------------------------------------------------------- coverage grid


def test_grid_single_disc_fraction() -> None:
    grid = CoverageGrid(_rect(10_000.0, 8000.0), cell_m=25.0)
    assert grid.fraction == 0.0
    added = grid.mark_discs(np.array([[5000.0, 4000.0]]), 1500.0)
    expected = math.pi * 1500.0**2 / 80e6
    assert grid.fraction == pytest.approx(expected, rel=5e-3)
    assert added == int(grid.covered_mask.sum())
    assert grid.mark_discs(np.array([[5000.0, 4000.0]]), 1500.0) == 0  # idempotent
    xy = grid.cells_xy[grid.covered_mask]
    assert np.all(np.linalg.norm(xy - (5000.0, 4000.0), axis=1) <= 1500.0)


def test_grid_window_update_matches_brute_force() -> None:
    grid = CoverageGrid(KABUL_M, cell_m=50.0)
    rng = np.random.default_rng(9)
    centres = rng.uniform([-7000, -6000], [7000, 6000], (30, 2))
    for chunk in np.array_split(centres, 5):
        grid.mark_discs(chunk, 750.0)
    d = cKDTree(centres).query(grid.cells_xy)[0]
    np.testing.assert_array_equal(grid.covered_mask, d <= 750.0)
    assert grid.fraction == pytest.approx(float(np.mean(d <= 750.0)))
    assert grid.inside_grid.sum() == len(grid.cells_xy)
    assert grid.covered_grid.sum() == grid.covered_mask.sum()


def test_grid_full_cover_reaches_one() -> None:
    grid = CoverageGrid(KABUL_M, cell_m=50.0)
    grid.mark_discs(circle_cover(KABUL_M, 750.0), 750.0)
    assert grid.fraction == 1.0
