"""Quartic a4 planner (seed eqs. 2–6, algorithms §1): boundary conditions, index, avoidance."""

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.integrate import quad
from scipy.optimize import minimize_scalar

from uastb.autonomy.kinematics import wrap_angle
from uastb.autonomy.trajectory import (
    Plan,
    PlannerConfig,
    PlanStatus,
    alpha_star,
    plan_trajectory,
)

CFG = PlannerConfig()
NO_OBS = np.empty((0, 5))
LIM = math.radians(70.0)
rel_heading = st.floats(-LIM, LIM)


def min_clearance(plan: Plan, obstacles: np.ndarray, n: int = 20001) -> np.ndarray:
    """Minimum over dense times of distance − rho for each obstacle (m)."""
    t = np.linspace(plan.t0_s, plan.tf_s, n)
    px, py = plan.position(t)
    ox = obstacles[:, 0:1] + obstacles[:, 2:3] * (t - plan.t0_s)
    oy = obstacles[:, 1:2] + obstacles[:, 3:4] * (t - plan.t0_s)
    return np.hypot(px - ox, py - oy).min(axis=1) - obstacles[:, 4]


def y_prime(xi, m0, mf, a):
    return (
        m0 * (3 * xi**2 - 4 * xi + 1)
        + mf * (3 * xi**2 - 2 * xi)
        + a * 2 * xi * (1 - xi) * (1 - 2 * xi)
    )


@settings(max_examples=150, deadline=None)
@given(
    st.floats(-2e4, 2e4),
    st.floats(-2e4, 2e4),
    st.floats(-math.pi, math.pi),
    st.floats(200.0, 2e4),
    rel_heading,
    rel_heading,
    st.floats(10.0, 1000.0),
)
def test_boundary_conditions(x0, y0, beta, dist, rel0, relf, horizon):
    start = (x0, y0, float(wrap_angle(beta + rel0)))
    goal = (x0 + dist * math.cos(beta), y0 + dist * math.sin(beta), float(wrap_angle(beta + relf)))
    res = plan_trajectory(start, goal, 5.0, 5.0 + horizon, NO_OBS, CFG)
    assert res.status is PlanStatus.OK and not res.a4_moved
    p = res.plan
    for t, q in ((5.0, start), (5.0 + horizon, goal)):
        x, y, th = p.state(t)
        assert math.hypot(x - q[0], y - q[1]) < 1e-9 * (dist + abs(x0) + abs(y0))
        assert abs(wrap_angle(th - q[2])) < 1e-9


@pytest.mark.parametrize("heading", [math.pi / 2, -math.pi / 2])
def test_goal_due_north_or_south_with_vertical_heading(heading):
    goal = (0.0, 6000.0 * math.copysign(1.0, heading), heading)
    res = plan_trajectory((0.0, 0.0, heading), goal, 0.0, 200.0, NO_OBS, CFG)
    assert res.status is PlanStatus.OK
    t = np.linspace(0.0, 200.0, 11)
    px, py = res.plan.position(t)
    assert np.allclose(px, 0.0, atol=1e-9)
    assert np.allclose(py, goal[1] * t / 200.0)
    v1, v2 = res.plan.controls(t)
    assert np.allclose(v1, 30.0) and np.allclose(v2, 0.0)
    assert res.plan.length_m() == pytest.approx(6000.0)


def test_world_vertical_headings_off_axis_goal():
    start, goal = (0.0, 0.0, math.pi / 2), (3000.0, 5000.0, -math.pi / 2 + 2.0)
    res = plan_trajectory(start, goal, 0.0, 250.0, NO_OBS, CFG)
    assert res.status is PlanStatus.OK
    assert res.plan.state(0.0) == pytest.approx(start)
    assert res.plan.state(250.0) == pytest.approx(goal)


@settings(max_examples=60, deadline=None)
@given(st.floats(-2.5, 2.5), st.floats(-2.5, 2.5))
def test_alpha_star_minimises_length_index(m0, mf):
    def j_len(a):
        return quad(lambda xi: 1.0 + y_prime(xi, m0, mf, a) ** 2, 0.0, 1.0)[0]

    num = minimize_scalar(j_len, bracket=(-10.0, 10.0), tol=1e-12).x
    assert alpha_star(m0, mf, "length") == pytest.approx(num, abs=1e-5)
    assert alpha_star(m0, mf, "length") == pytest.approx(7.0 * (mf - m0) / 4.0)


@settings(max_examples=30, deadline=None)
@given(st.floats(-2.5, 2.5), st.floats(-2.5, 2.5))
def test_bend_index_minimised_at_zero(m0, mf):
    def j_bend(a):
        return quad(
            lambda x: (m0 * (6 * x - 4) + mf * (6 * x - 2) + a * (2 - 12 * x + 12 * x * x)) ** 2,
            0,
            1,
        )[0]

    assert minimize_scalar(j_bend, bracket=(-5, 5), tol=1e-12).x == pytest.approx(0.0, abs=1e-5)
    assert alpha_star(m0, mf, "bend") == 0.0


@settings(max_examples=60, deadline=None)
@given(rel_heading, rel_heading, st.floats(-5.0, 5.0))
def test_flatness_controls_match_finite_differences(rel0, relf, alpha):
    d, horizon = 8000.0, 300.0
    p = Plan(100.0, -50.0, 0.4, d, math.tan(rel0), math.tan(relf), alpha, 0.0, horizon)
    t = np.linspace(1.0, horizon - 1.0, 50)
    h = 1e-4
    xa, ya, tha = p.state(t - h)
    xb, yb, thb = p.state(t + h)
    v1, v2 = p.controls(t)
    assert np.allclose(np.hypot(xb - xa, yb - ya) / (2 * h), v1, rtol=1e-6)
    assert np.allclose(wrap_angle(thb - tha) / (2 * h), v2, atol=1e-7)
    kap = p.curvature_per_m(t / horizon)
    assert np.allclose(kap * v1, v2, atol=1e-12)


def test_length_and_points_and_curvature_max():
    p = Plan(0.0, 0.0, 1.0, 5000.0, 0.5, -0.3, 1.2, 0.0, 200.0)
    pts = p.points(20001)
    assert pts.shape == (20001, 2)
    assert pts[0] == pytest.approx([0.0, 0.0])
    assert pts[-1] == pytest.approx([5000 * math.cos(1.0), 5000 * math.sin(1.0)])
    poly = np.sum(np.hypot(*np.diff(pts, axis=0).T))
    assert p.length_m() == pytest.approx(poly, rel=1e-7)
    fine = np.max(np.abs(p.curvature_per_m(np.linspace(0, 1, 100001))))
    assert p.curvature_max_per_m() == pytest.approx(fine, rel=1e-3)


def test_static_obstacle_on_line_passed_at_rho():
    obs = np.array([[5000.0, 0.0, 0.0, 0.0, 700.0]])
    res = plan_trajectory((0.0, 0.0, 0.0), (10000.0, 0.0, 0.0), 0.0, 350.0, obs, CFG)
    assert res.status is PlanStatus.OK and res.a4_moved
    clearance = min_clearance(res.plan, obs)[0]
    assert -0.05 <= clearance < 1.0
    lo, hi = res.forbidden[0]
    assert lo == pytest.approx(-hi)
    assert res.plan.alpha == lo  # symmetric tie → right-hand side (lower α)
    assert res.plan.position(175.0)[1] < -699.0


@settings(max_examples=80, deadline=None)
@given(
    st.floats(5.0, 40.0),
    st.floats(math.radians(30), math.radians(150)),
    st.sampled_from([-1.0, 1.0]),
    st.floats(0.25, 0.75),
    st.floats(100.0, 600.0),
)
def test_moving_obstacle_crossing_line_is_cleared(speed, angle, side, frac, rho):
    d, horizon = 9000.0, 300.0
    direction = side * angle
    vx, vy = speed * math.cos(direction), speed * math.sin(direction)
    tc = frac * horizon
    obs = np.array([[frac * d - vx * tc, -vy * tc, vx, vy, rho]])
    # window |x_uav(t) − x_o(t)| < rho strictly inside (0, T): both sides available (§1.7.2)
    rel = d / horizon - vx
    ends = sorted(((obs[0, 0] - rho) / rel, (obs[0, 0] + rho) / rel)) if rel else [-1.0, 0.0]
    assume(0.0 < ends[0] and ends[1] < horizon)
    straight = Plan(0.0, 0.0, 0.0, d, 0.0, 0.0, 0.0, 0.0, horizon)
    assert min_clearance(straight, obs)[0] < 0.0
    res = plan_trajectory((0.0, 0.0, 0.0), (d, 0.0, 0.0), 0.0, horizon, obs, CFG)
    assert res.status is PlanStatus.OK and res.a4_moved
    assert min_clearance(res.plan, obs)[0] >= -0.05


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_random_moving_obstacles_cleared(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 6))
    obs = np.column_stack(
        [
            rng.uniform(1000, 9000, n),
            rng.uniform(-3000, 3000, n),
            rng.uniform(-40, 40, (n, 2)),
            rng.uniform(100, 800, n),
        ]
    )
    start, goal = (0.0, 0.0, rng.uniform(-1, 1)), (10000.0, 0.0, rng.uniform(-1, 1))
    res = plan_trajectory(start, goal, 0.0, 350.0, obs, CFG)
    assume(res.status is PlanStatus.OK)
    assert np.all(min_clearance(res.plan, obs) >= -0.05)


def test_planner_is_frame_invariant():
    obs = np.array([[4000.0, 300.0, -5.0, 10.0, 500.0], [7000.0, -900.0, 0.0, 0.0, 400.0]])
    base = plan_trajectory((0.0, 0.0, 0.2), (9000.0, 0.0, -0.1), 0.0, 300.0, obs, CFG)
    rot, (tx, ty) = 2.0, (1234.0, -987.0)
    c, s = math.cos(rot), math.sin(rot)
    o2 = obs.copy()
    o2[:, 0], o2[:, 1] = c * obs[:, 0] - s * obs[:, 1] + tx, s * obs[:, 0] + c * obs[:, 1] + ty
    o2[:, 2], o2[:, 3] = c * obs[:, 2] - s * obs[:, 3], s * obs[:, 2] + c * obs[:, 3]
    goal = (c * 9000.0 + tx, s * 9000.0 + ty, -0.1 + rot)
    moved = plan_trajectory((tx, ty, 0.2 + rot), goal, 0.0, 300.0, o2, CFG)
    assert moved.plan.alpha == pytest.approx(base.plan.alpha, rel=1e-9)


def end_touching_pair(d: float = 6000.0) -> np.ndarray:
    return np.array([[400.0, 650.0, 0.0, 0.0, 700.0], [d - 400.0, -650.0, 0.0, 0.0, 700.0]])


def test_two_end_touching_obstacles_infeasible():
    obs = end_touching_pair()
    near_start = plan_trajectory((0.0, 0.0, 0.0), (6000.0, 0.0, 0.0), 0.0, 210.0, obs[:1], CFG)
    near_goal = plan_trajectory((0.0, 0.0, 0.0), (6000.0, 0.0, 0.0), 0.0, 210.0, obs[1:], CFG)
    assert near_start.status is PlanStatus.OK and near_start.plan.alpha < 0.0  # below the first
    assert near_goal.status is PlanStatus.OK and near_goal.plan.alpha > 0.0  # above the second
    assert near_start.forbidden[0][1] == math.inf and near_goal.forbidden[0][0] == -math.inf
    both = plan_trajectory((0.0, 0.0, 0.0), (6000.0, 0.0, 0.0), 0.0, 210.0, obs, CFG)
    assert both.status is PlanStatus.INFEASIBLE and both.plan is None
    assert both.forbidden == ((-math.inf, math.inf),)


def test_overlapping_intervals_merge_and_empty_windows_skipped():
    obs = np.array(
        [
            [3000.0, 100.0, 0.0, 0.0, 300.0],
            [3300.0, -100.0, 0.0, 0.0, 300.0],
            [-2000.0, 0.0, 0.0, 0.0, 300.0],  # behind the start
            [20000.0, 0.0, 10.0, 0.0, 300.0],  # beyond the goal, moving away
        ]
    )
    res = plan_trajectory((0.0, 0.0, 0.0), (9000.0, 0.0, 0.0), 0.0, 300.0, obs, CFG)
    assert res.status is PlanStatus.OK and len(res.forbidden) == 1
    assert np.all(min_clearance(res.plan, obs) >= -0.05)
    free = plan_trajectory((0.0, 0.0, 0.3), (9000.0, 0.0, 0.0), 0.0, 300.0, obs[2:], CFG)
    assert free.forbidden == () and not free.a4_moved
    assert free.plan.alpha == pytest.approx(1.75 * (0.0 - math.tan(0.3)))


@pytest.mark.parametrize(("rel", "sign"), [(math.radians(80), -1), (math.radians(-80), 1)])
def test_heading_outside_limit_turn_first(rel, sign):
    res = plan_trajectory((0.0, 0.0, rel), (5000.0, 0.0, 0.0), 0.0, 200.0, NO_OBS, CFG)
    assert res.status is PlanStatus.TURN_FIRST and res.plan is None and res.turn_sign == sign


def test_goal_heading_outside_limit_is_clamped():
    res = plan_trajectory((0.0, 0.0, 0.0), (5000.0, 0.0, 1.6), 0.0, 200.0, NO_OBS, CFG)
    assert res.status is PlanStatus.OK and "clamped" in res.reason
    assert res.plan.state(200.0)[2] == pytest.approx(LIM)


def test_goal_inside_obstacle_at_tf_infeasible():
    obs = np.array([[5000.0, 0.0, 20.0, 0.0, 300.0]])  # reaches the goal at tf = 200 s
    res = plan_trajectory((0.0, 0.0, 0.0), (9000.0, 0.0, 0.0), 0.0, 200.0, obs, CFG)
    assert res.status is PlanStatus.INFEASIBLE and "goal" in res.reason


def test_start_inside_obstacle_shrinks_rho():
    obs = np.array([[200.0, 100.0, 0.0, 0.0, 400.0]])
    res = plan_trajectory((0.0, 0.0, 0.0), (6000.0, 0.0, 0.0), 0.0, 200.0, obs, CFG)
    assert res.status is PlanStatus.OK and res.start_conflicts == (0,)
    d0 = math.hypot(200.0, 100.0)
    shrunk = obs.copy()
    shrunk[0, 4] = 0.999 * d0
    assert min_clearance(res.plan, shrunk)[0] >= -0.05


def test_curvature_limit_picks_other_side():
    start, goal = (0.0, 0.0, -0.857), (3000.0, 0.0, -0.021)
    obs = np.array([[2317.6, 23.5, 0.0, 0.0, 428.9]])
    free = plan_trajectory(start, goal, 0.0, 100.0, obs, CFG)
    kmax = 1.0 / 159.0
    lim = plan_trajectory(start, goal, 0.0, 100.0, obs, PlannerConfig(max_curvature_per_m=kmax))
    assert free.plan.curvature_max_per_m() > kmax
    assert lim.curvature_ok and lim.plan.curvature_max_per_m() <= kmax
    assert np.sign(lim.plan.alpha - free.alpha_star) != np.sign(free.plan.alpha - free.alpha_star)
    assert min_clearance(lim.plan, obs)[0] >= -0.05


def test_invalid_horizon_raises():
    with pytest.raises(ValueError):
        plan_trajectory((0.0, 0.0, 0.0), (1000.0, 0.0, 0.0), 5.0, 5.0, NO_OBS, CFG)
