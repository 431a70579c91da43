"""Tests for target detection, UAV-to-target assignment and loiter orbits (seed §6)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uastb.autonomy.targets import (
    assign_uavs_to_targets,
    circle_clear_of_obstacles,
    detections,
    loiter_guidance,
    loiter_slots,
    safe_loiter_radius,
)

V_MPS, L_M, V_MIN, V_MAX, W_MAX = 30.0, 150.0, 22.0, 40.0, 0.189


def test_detection_geometry() -> None:
    uavs = np.array([[0.0, 0.0], [1000.0, 0.0]])
    targets = np.array([[750.0, 0.0], [0.0, 750.0001], [1000.0, 0.0], [600.0, 450.0]])
    got = detections(uavs, targets, 750.0)
    assert got.shape == (2, 4)
    np.testing.assert_array_equal(got, [[True, False, False, True], [True, False, True, True]])
    assert detections(uavs, np.zeros((0, 2)), 750.0).shape == (2, 0)


def _brute_assignment_cost(uavs: np.ndarray, targets: np.ndarray) -> float:
    n, m = len(uavs), len(targets)
    cap = math.ceil(n / m)
    cost = np.linalg.norm(uavs[:, None] - targets[None], axis=-1)
    best = math.inf
    for labels in itertools.product(range(m), repeat=n):
        counts = np.bincount(labels, minlength=m)
        if counts.max() <= cap and (n < m or counts.min() >= 1):
            best = min(best, float(cost[np.arange(n), labels].sum()))
    return best


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 6), st.integers(1, 4), st.integers(0, 10_000))
def test_assignment_covers_targets_balanced_and_optimal(n: int, m: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    uavs, targets = rng.uniform(0, 10_000, (n, 2)), rng.uniform(0, 10_000, (m, 2))
    labels = assign_uavs_to_targets(uavs, targets)
    counts = np.bincount(labels, minlength=m)
    assert labels.shape == (n,)
    assert counts.max() <= math.ceil(n / m)
    if n >= m:
        assert counts.min() >= 1
    else:
        assert len(set(labels.tolist())) == n
    cost = float(np.linalg.norm(uavs - targets[labels], axis=1).sum())
    assert cost == pytest.approx(_brute_assignment_cost(uavs, targets), rel=1e-9, abs=1e-6)


def test_assignment_sends_someone_to_a_far_target() -> None:
    uavs = np.array([[0.0, 0.0], [10.0, 0.0], [20.0, 0.0], [30.0, 0.0]])
    targets = np.array([[0.0, 100.0], [50_000.0, 0.0]])
    labels = assign_uavs_to_targets(uavs, targets)
    assert sorted(np.bincount(labels).tolist()) == [2, 2]
    assert labels[3] == 1  # the nearest UAV to the far target goes


def test_loiter_slots_rings() -> None:
    slots = loiter_slots(np.array([0, 1, 0, 0, 1, 2]), base_radius_m=500.0, ring_step_m=200.0)
    assert slots == [
        (0, 500.0, 1),
        (1, 500.0, 1),
        (0, 700.0, 1),
        (0, 900.0, 1),
        (1, 700.0, 1),
        (2, 500.0, 1),
    ]
    assert all(d == -1 for _, _, d in loiter_slots([0, 0], 400.0, direction=-1))
    # any two points on concentric rings sharing a target are ≥ ring_step apart
    rng = np.random.default_rng(1)
    for (ta, ra, _), (tb, rb, _) in itertools.combinations(slots, 2):
        if ta == tb:
            a, b = rng.uniform(0, 2 * np.pi, (2, 500))
            pa = ra * np.column_stack([np.cos(a), np.sin(a)])
            pb = rb * np.column_stack([np.cos(b), np.sin(b)])
            assert np.linalg.norm(pa - pb, axis=1).min() >= 200.0 - 1e-9
    with pytest.raises(ValueError):
        loiter_slots([0], 500.0, direction=0)


def _fly_orbit(start: tuple[float, float, float], centre, radius, direction, t_end=300.0, dt=0.1):
    """Unicycle with look-ahead controls and saturation (local integration)."""
    x, y, th = start
    radii, v2_raw, v1_raw = [], [], []
    for _ in range(round(t_end / dt)):
        wx, wy = loiter_guidance(x, y, th, centre, radius, direction, V_MPS, L_M)
        c, s = math.cos(th), math.sin(th)
        v1, v2 = wx * c + wy * s, (-wx * s + wy * c) / L_M
        v1_raw.append(v1)
        v2_raw.append(v2)
        v1, v2 = min(max(v1, V_MIN), V_MAX), min(max(v2, -W_MAX), W_MAX)
        mid = th + 0.5 * v2 * dt
        x, y, th = x + v1 * dt * math.cos(mid), y + v1 * dt * math.sin(mid), th + v2 * dt
        radii.append(math.hypot(x - centre[0], y - centre[1]))
    return np.array(radii), np.array(v1_raw), np.array(v2_raw), (x, y, th)


@pytest.mark.parametrize("radius", [300.0, 600.0, 1200.0])
@pytest.mark.parametrize("direction", [1, -1])
@pytest.mark.parametrize(
    "start", [(5000.0, -3000.0, 2.0), (1000.0, 1000.0, 0.0), (1000.0, 1000.0, -1.5)]
)
def test_vector_field_drives_unicycle_onto_circle(radius, direction, start) -> None:
    centre = (1000.0, 1000.0)
    radii, v1, v2, (x, y, th) = _fly_orbit(start, centre, radius, direction)
    last = radii[-600:]  # last 60 s
    assert np.max(np.abs(last - radius)) < 10.0
    # steady orbit: commands inside the limits, turn rate V/R, circulation as asked
    assert np.all(np.abs(v2[-600:]) <= W_MAX)
    assert np.all((v1[-600:] >= V_MIN) & (v1[-600:] <= V_MAX))
    np.testing.assert_allclose(v2[-100:], direction * V_MPS / radius, rtol=0.05)
    rel = np.array([x - centre[0], y - centre[1]])
    vel = np.array([math.cos(th), math.sin(th)])
    assert direction * (rel[0] * vel[1] - rel[1] * vel[0]) > 0.99 * radius


def test_vector_field_speed_and_limits() -> None:
    wx, wy = loiter_guidance(0.0, -1000.0, 0.0, (0.0, 0.0), 1000.0, 1, 30.0, 150.0)
    # on the circle heading along it: φ on its own circle → purely tangential, |w| = V R_φ/R
    r_phi = math.hypot(1000.0, 150.0)
    assert math.hypot(wx, wy) == pytest.approx(30.0 * r_phi / 1000.0)
    phi = np.array([150.0, -1000.0])
    assert float(np.dot([wx, wy], phi)) == pytest.approx(0.0, abs=1e-9)
    # far away it points (almost) straight at the centre
    wx, wy = loiter_guidance(50_000.0, 0.0, 0.0, (0.0, 0.0), 500.0, 1, 30.0, 150.0)
    assert wx < 0 and abs(wy) < 0.02 * abs(wx)
    # exactly at the centre it is finite
    wx, wy = loiter_guidance(-150.0, 0.0, 0.0, (0.0, 0.0), 500.0, 1, 30.0, 150.0)
    assert math.isfinite(wx) and math.isfinite(wy)


def test_circle_clearance_and_safe_radius() -> None:
    obs = np.array([[1000.0, 0.0, 200.0]])
    # orbit radius r clears the obstacle when |1000 − r| ≥ 250
    assert circle_clear_of_obstacles((0.0, 0.0), 700.0, obs, 50.0)
    assert not circle_clear_of_obstacles((0.0, 0.0), 800.0, obs, 50.0)
    assert circle_clear_of_obstacles((0.0, 0.0), 1300.0, obs, 50.0)
    assert circle_clear_of_obstacles((0.0, 0.0), 500.0, np.zeros((0, 3)), 50.0)
    assert safe_loiter_radius((0.0, 0.0), 800.0, obs, 50.0, min_radius_m=300.0) == 750.0
    assert safe_loiter_radius((0.0, 0.0), 1200.0, obs, 50.0, min_radius_m=300.0) == 1250.0
    assert safe_loiter_radius((0.0, 0.0), 500.0, obs, 50.0, min_radius_m=300.0) == 500.0
    assert safe_loiter_radius((0.0, 0.0), 800.0, obs, 50.0, 760.0, 1200.0) is None
    assert safe_loiter_radius((0.0, 0.0), 800.0, obs, 50.0, 760.0) == 1250.0
    # two overlapping forbidden bands merge: (550, 1050) ∪ (900, 1500)
    obs2 = np.array([[800.0, 0.0, 200.0], [0.0, 1200.0, 250.0]])
    r = safe_loiter_radius((0.0, 0.0), 1000.0, obs2, 50.0, 300.0)
    assert r == 550.0
    assert circle_clear_of_obstacles((0.0, 0.0), r, obs2, 50.0)
    # the obstacle sits on the target: only orbits outside it are clear
    r = safe_loiter_radius((0.0, 0.0), 100.0, np.array([[0.0, 0.0, 400.0]]), 100.0, 50.0)
    assert r == 500.0
