"""Unicycle kinematics (eq. 1), limits, wrapping and look-ahead linearisation (algorithms §2.1)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uastb.autonomy.kinematics import (
    UavLimits,
    integrate_unicycle,
    lookahead_controls,
    lookahead_point,
    lookahead_velocity,
    saturate,
    wrap_angle,
)

angles = st.floats(-10.0, 10.0, allow_nan=False)
speeds = st.floats(-50.0, 50.0, allow_nan=False)


def test_default_limits_and_from_bank():
    lim = UavLimits()
    assert (lim.v_min_mps, lim.v_max_mps, lim.cruise_mps) == (22.0, 40.0, 30.0)
    assert lim.min_turn_radius_m == pytest.approx(30.0 / 0.189)
    b = UavLimits.from_bank(30.0, 22.0, 40.0, 30.0)
    assert b.omega_max_rps == pytest.approx(9.80665 * math.tan(math.radians(30)) / 30.0)
    assert b.omega_max_rps == pytest.approx(0.189, abs=5e-4)
    assert b.min_turn_radius_m == pytest.approx(30.0**2 / (9.80665 * math.tan(math.radians(30))))


def test_straight_line():
    x, y, th = integrate_unicycle(1.0, 2.0, 0.3, 30.0, 0.0, 2.0)
    assert (x, y, th) == pytest.approx((1 + 60 * math.cos(0.3), 2 + 60 * math.sin(0.3), 0.3))


@pytest.mark.parametrize("steps", [1, 7, 100])
def test_exact_circle_returns_to_start(steps):
    v1, v2, th0 = 30.0, 0.189, 0.7
    radius = v1 / v2
    cx, cy = 10.0 - radius * math.sin(th0), -5.0 + radius * math.cos(th0)
    x, y, th = 10.0, -5.0, th0
    dt = 2 * math.pi / v2 / steps
    for _ in range(steps):
        x, y, th = integrate_unicycle(x, y, th, v1, v2, dt)
        assert math.hypot(x - cx, y - cy) == pytest.approx(radius, abs=1e-7)
    assert (x, y) == pytest.approx((10.0, -5.0), abs=1e-7)
    assert wrap_angle(th - th0) == pytest.approx(0.0, abs=1e-9)


def test_quarter_turn_closed_form():
    v1, v2 = 20.0, -0.1
    r = v1 / abs(v2)
    x, y, th = integrate_unicycle(0.0, 0.0, 0.0, v1, v2, (math.pi / 2) / abs(v2))
    assert (x, y, th) == pytest.approx((r, -r, -math.pi / 2))


def test_euler_fallback_for_tiny_turn_rate():
    x, y, th = integrate_unicycle(0.0, 0.0, 1.0, 25.0, 1e-12, 4.0)
    assert (x, y) == pytest.approx((100 * math.cos(1.0), 100 * math.sin(1.0)), abs=1e-9)
    assert th == pytest.approx(1.0)


def test_vectorised_matches_scalar():
    rng = np.random.default_rng(4)
    xs, ys, ths = rng.normal(size=(3, 6)) * [[100], [100], [3]]
    v1 = rng.uniform(20, 40, 6)
    v2 = np.array([0.0, 1e-12, 0.1, -0.18, 0.05, -0.001])
    out = integrate_unicycle(xs, ys, ths, v1, v2, 0.25)
    for i in range(6):
        single = integrate_unicycle(xs[i], ys[i], ths[i], v1[i], v2[i], 0.25)
        assert isinstance(single[0], float)
        assert [o[i] for o in out] == pytest.approx(list(single))


@settings(max_examples=200, deadline=None)
@given(angles, st.floats(0.05, 5.0), st.floats(15.0, 40.0), st.floats(-0.3, 0.3))
def test_arc_matches_fine_euler(th0, dt, v1, v2):
    x, y, th = integrate_unicycle(0.0, 0.0, th0, v1, v2, dt)
    n = 2000
    ts = (np.arange(n) + 0.5) * dt / n
    ex = np.sum(v1 * np.cos(th0 + v2 * ts)) * dt / n
    ey = np.sum(v1 * np.sin(th0 + v2 * ts)) * dt / n
    assert (x, y) == pytest.approx((ex, ey), abs=1e-6 * v1 * dt + 1e-9)
    assert wrap_angle(th - (th0 + v2 * dt)) == pytest.approx(0.0, abs=1e-9)


@settings(max_examples=300, deadline=None)
@given(st.floats(-100.0, 100.0, allow_nan=False))
def test_wrap_angle_range_and_congruence(a):
    w = wrap_angle(a)
    assert -math.pi < w <= math.pi
    k = (a - w) / (2 * math.pi)
    assert k == pytest.approx(round(k), abs=1e-9)


def test_wrap_angle_edges():
    assert wrap_angle(math.pi) == math.pi
    assert wrap_angle(-math.pi) == pytest.approx(math.pi)
    assert wrap_angle(3 * math.pi) == pytest.approx(math.pi)
    assert wrap_angle(-0.5) == -0.5
    assert np.allclose(
        wrap_angle(np.array([0.0, 2 * math.pi, -1.5 * math.pi])), [0, 0, math.pi / 2]
    )


def test_saturate():
    lim = UavLimits()
    assert saturate(10.0, 1.0, lim) == (22.0, 0.189)
    assert saturate(50.0, -1.0, lim) == (40.0, -0.189)
    assert saturate(30.0, 0.1, lim) == (30.0, 0.1)
    v1, v2 = saturate(np.array([0.0, 35.0]), np.array([0.0, 3.0]), lim)
    assert v1.tolist() == [22.0, 35.0] and v2.tolist() == [0.0, 0.189]


@settings(max_examples=200, deadline=None)
@given(speeds, speeds, angles, st.floats(10.0, 500.0))
def test_lookahead_inverse(wx, wy, th, lookahead):
    v1, v2 = lookahead_controls(wx, wy, th, lookahead)
    assert lookahead_velocity(v1, v2, th, lookahead) == pytest.approx((wx, wy), abs=1e-9)


@settings(max_examples=100, deadline=None)
@given(st.floats(15.0, 40.0), st.floats(-0.3, 0.3), angles, st.floats(50.0, 300.0))
def test_lookahead_velocity_is_derivative_of_point(v1, v2, th, lookahead):
    dt = 1e-4
    p0 = np.array(lookahead_point(5.0, 7.0, th, lookahead))
    x, y, th1 = integrate_unicycle(5.0, 7.0, th, v1, v2, dt)
    p1 = np.array(lookahead_point(x, y, th1, lookahead))
    wx, wy = lookahead_velocity(v1, v2, th + 0.5 * v2 * dt, lookahead)
    assert (p1 - p0) / dt == pytest.approx(np.array([wx, wy]), abs=1e-5)
