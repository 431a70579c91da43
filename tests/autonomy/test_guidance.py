"""Closed-loop replanning guidance (seed §2, algorithms §1.8) flown with the exact unicycle."""

import math

import numpy as np
import pytest

from uastb.autonomy.guidance import GuidanceCommand, TrajectoryFollower
from uastb.autonomy.kinematics import UavLimits, integrate_unicycle
from uastb.autonomy.trajectory import PlannerConfig

LIM = UavLimits()
KABUL_CENTRES = np.array(
    [[4209.6, 2479.3], [3291.6, -1958.0], [-4052.3, -848.7], [-380.3, -1403.3]]
)
KABUL_RHO = 600.0 + 1.5 + 100.0


def static(centres: np.ndarray, rho: float) -> np.ndarray:
    return np.column_stack([centres, np.zeros((len(centres), 2)), np.full(len(centres), rho)])


def fly(follower, state, obstacles, dt, t_max=900.0):
    """Closed loop; returns (final state, arrival time, trace of (t, x, y, command))."""
    t, trace = 0.0, []
    while t < t_max:
        cmd = follower.update(t, state, obstacles)
        trace.append((t, state[0], state[1], cmd))
        assert LIM.v_min_mps <= cmd.v1_mps <= LIM.v_max_mps
        assert abs(cmd.v2_rps) <= LIM.omega_max_rps + 1e-12
        if cmd.status == "arrived":
            return state, t, trace
        state = integrate_unicycle(*state, cmd.v1_mps, cmd.v2_rps, dt)
        t += dt
    return state, None, trace


def clearance(trace, obstacles) -> float:
    xy = np.array([(x, y) for _, x, y, _ in trace])
    d = np.hypot(xy[:, None, 0] - obstacles[:, 0], xy[:, None, 1] - obstacles[:, 1])
    return float(np.min(d - obstacles[:, 4]))


@pytest.mark.parametrize("dt", [0.1, 0.25])
def test_kabul_single_uav_clears_obstacles(dt):
    obs = static(KABUL_CENTRES, KABUL_RHO)
    f = TrajectoryFollower(LIM, PlannerConfig(), period_s=1.0)
    f.set_goal(5708.0, 0.0, None)
    state, t_arr, trace = fly(f, (-5729.1, 0.0, math.radians(-15.0)), obs, dt)
    assert t_arr is not None and f.distance_to_goal(state) < 50.0
    assert 11437.0 / LIM.v_max_mps < t_arr < 1.2 * 11437.0 / LIM.cruise_mps
    assert clearance(trace, obs) >= -5.0  # measured ≈ −4e-5 m
    assert f.fallback_count == 0
    statuses = {c.status for *_, c in trace}
    assert statuses == {"track", "final_approach", "arrived"}


def test_turn_first_then_arrival():
    f = TrajectoryFollower(LIM, PlannerConfig())
    f.set_goal(0.0, -6000.0, None)
    _, t_arr, trace = fly(f, (0.0, 0.0, math.pi / 2), np.empty((0, 5)), 0.1)
    first = trace[0][3]
    assert first.status == "turn_first" and not first.fallback
    assert abs(first.v2_rps) == pytest.approx(LIM.omega_max_rps)
    n_turn = sum(c.status == "turn_first" for *_, c in trace)
    # turn until |θ − β| ≤ 0.75·70°: (180° − 52.5°)/ω_max ≈ 11.8 s
    assert n_turn * 0.1 == pytest.approx(math.radians(127.5) / LIM.omega_max_rps, abs=0.3)
    assert t_arr is not None and f.fallback_count == 0


def test_head_on_pair_keeps_separation():
    rho_uav, dt = 150.0, 0.1
    fs = [TrajectoryFollower(LIM, PlannerConfig()) for _ in range(2)]
    fs[0].set_goal(5000.0, 0.0, None)
    fs[1].set_goal(-5000.0, 0.0, None)
    states = [(-5000.0, 0.0, 0.0), (5000.0, 0.0, math.pi)]
    vel = [np.array([30.0, 0.0]), np.array([-30.0, 0.0])]
    t, sep, done = 0.0, math.inf, False
    while t < 600.0 and not done:
        cmds = []
        for i in (0, 1):
            j = 1 - i
            other = np.array([[*states[j][:2], *vel[j], rho_uav]])
            cmds.append(fs[i].update(t, states[i], other))
        done = all(c.status == "arrived" for c in cmds)
        for i in (0, 1):
            new = integrate_unicycle(*states[i], cmds[i].v1_mps, cmds[i].v2_rps, dt)
            vel[i] = (np.array(new[:2]) - np.array(states[i][:2])) / dt
            states[i] = new
        sep = min(sep, math.hypot(states[0][0] - states[1][0], states[0][1] - states[1][1]))
        t += dt
    assert done
    assert sep >= rho_uav - 1.0  # measured ≈ 150.02 m
    assert sep < rho_uav + 50.0  # they do come close: the avoidance is what kept them apart


@pytest.mark.parametrize("dt", [0.1, 0.25])
def test_infeasible_goal_triggers_detour_fallback(dt):
    d = 6000.0
    obs = np.array([[400.0, 650.0, 0.0, 0.0, 700.0], [d - 400.0, -650.0, 0.0, 0.0, 700.0]])
    f = TrajectoryFollower(LIM, PlannerConfig())
    f.set_goal(d, 0.0, 0.0)
    state, t_arr, trace = fly(f, (0.0, 0.0, 0.0), obs, dt)
    first = trace[0][3]
    assert first.status == "fallback_detour" and first.fallback
    assert f.fallback_count >= 1
    assert clearance(trace, obs) >= -5.0
    radius = 700.0 - 1.5 - 100.0
    xy = np.array([(x, y) for _, x, y, _ in trace])
    assert np.all(np.hypot(xy[:, None, 0] - obs[:, 0], xy[:, None, 1] - obs[:, 1]) > radius)
    assert t_arr is not None and f.distance_to_goal(state) < 50.0


def test_goal_inside_obstacle_fallback_turn_away():
    obs = np.array([[9000.0, 300.0, 0.0, 0.0, 700.0]])
    f = TrajectoryFollower(LIM, PlannerConfig())
    f.set_goal(9000.0, 0.0, None)
    cmd = f.update(0.0, (0.0, 0.0, 0.0), obs)
    assert cmd == GuidanceCommand(LIM.cruise_mps, -LIM.omega_max_rps, "fallback_turn", True)
    assert f.fallback_count == 1
    _, _, trace = fly(f, (0.0, 0.0, 0.0), obs, 0.25, t_max=120.0)
    assert clearance(trace, obs) > 0.0


def test_replans_every_period_and_freezes_near_goal():
    f = TrajectoryFollower(LIM, PlannerConfig(), period_s=1.0)
    f.set_goal(3000.0, 0.0, None)
    state, t, plans = (0.0, 0.0, 0.2), 0.0, []
    while t < 200.0:
        cmd = f.update(t, state, np.empty((0, 5)))
        if cmd.status == "arrived":
            break
        if not plans or plans[-1][1] is not f.plan:
            plans.append((t, f.plan, cmd.status))
        state = integrate_unicycle(*state, cmd.v1_mps, cmd.v2_rps, 0.25)
        t += 0.25
    times = np.array([p[0] for p in plans])
    assert np.allclose(np.diff(times), 1.0)
    frozen_from = 3000.0 - 2 * LIM.min_turn_radius_m
    last_plan = plans[-1][1]
    assert last_plan.x0_m < frozen_from + LIM.v_max_mps + 1.0
    assert t - times[-1] > 5.0  # the final approach flew one frozen plan


def test_arrive_time_sets_speed():
    f = TrajectoryFollower(LIM, PlannerConfig())
    f.set_goal(9000.0, 0.0, None, arrive_s=360.0)
    _, t_arr, trace = fly(f, (0.0, 0.0, 0.3), np.empty((0, 5)), 0.1)
    assert t_arr == pytest.approx(360.0 - 50.0 / 25.0, abs=2.0)
    assert np.median([c.v1_mps for *_, c in trace]) == pytest.approx(25.0, abs=0.5)


def test_idle_and_goal_change():
    f = TrajectoryFollower(LIM, PlannerConfig())
    assert f.update(0.0, (0.0, 0.0, 0.0), np.empty((0, 5))).status == "idle"
    assert f.distance_to_goal((0.0, 0.0, 0.0)) == math.inf
    f.set_goal(5000.0, 0.0, None)
    f.update(0.0, (0.0, 0.0, 0.0), np.empty((0, 5)))
    first = f.plan
    f.update(0.3, (9.0, 0.0, 0.0), np.empty((0, 5)))
    assert f.plan is first  # within the period: no replan
    f.set_goal(5000.0, 1000.0, None)
    f.update(0.5, (15.0, 0.0, 0.0), np.empty((0, 5)))
    assert f.plan is not first and f.plan.t0_s == 0.5
    assert f.plan.state(f.plan.tf_s)[:2] == pytest.approx((5000.0, 1000.0))


def test_turn_first_goes_the_long_way_when_the_short_turn_crosses_an_obstacle():
    """Heading south with the goal to the north-east, the short turn (left, 135°) sweeps
    through an obstacle on its arc: the UAV turns right (225°) instead and never enters ρ."""
    r = LIM.min_turn_radius_m
    obs = static(np.array([[r, -r]]), 150.0)  # on the left turn's circle, 90° round
    f = TrajectoryFollower(LIM, PlannerConfig())
    f.set_goal(3000.0, 3000.0, None)
    state, t_arr, trace = fly(f, (0.0, 0.0, -math.pi / 2), obs, 0.1)
    first = trace[0][3]
    assert first.status == "turn_first" and not first.fallback
    assert first.v2_rps == pytest.approx(-LIM.omega_max_rps)  # right: the long way round
    assert clearance(trace, obs) > 0.0  # measured ≈ +46 m (the left turn: −149 m)
    assert t_arr is not None and f.distance_to_goal(state) < 50.0


def test_turn_first_keeps_the_short_turn_when_it_is_clear():
    r = LIM.min_turn_radius_m
    obs = static(np.array([[-r, -r]]), 150.0)  # on the right turn's circle: not in the way
    f = TrajectoryFollower(LIM, PlannerConfig())
    f.set_goal(3000.0, 3000.0, None)
    cmd = f.update(0.0, (0.0, 0.0, -math.pi / 2), obs)
    assert cmd.status == "turn_first" and cmd.v2_rps == pytest.approx(LIM.omega_max_rps)


def test_other_uavs_do_not_choose_the_turn_first_direction():
    """Rows with a finite trust horizon (other UAVs: they replan) are left to the planner."""
    r = LIM.min_turn_radius_m
    uav = np.array([[r, -r, 0.0, 0.0, 150.0, 20.0]])
    f = TrajectoryFollower(LIM, PlannerConfig())
    f.set_goal(3000.0, 3000.0, None)
    cmd = f.update(0.0, (0.0, 0.0, -math.pi / 2), uav)
    assert cmd.status == "turn_first" and cmd.v2_rps == pytest.approx(LIM.omega_max_rps)


def test_start_inside_rho_heading_in_turns_out_at_minimum_speed():
    """Inside an obstacle's collision distance, heading at it, with the goal beyond it: the
    plan (not getting closer than now) needs more than the maximum turn rate, so the UAV turns
    away at the tightest radius instead of flying the plan's turn toward the obstacle."""
    obs = static(np.array([[300.0, 100.0]]), 400.0)  # the UAV is 316 m from the centre
    f = TrajectoryFollower(LIM, PlannerConfig())
    f.set_goal(2000.0, 1500.0, None)
    cmd = f.update(0.0, (0.0, 0.0, 0.0), obs)
    assert cmd.status == "fallback_turn" and cmd.fallback
    assert cmd.v2_rps == pytest.approx(-LIM.omega_max_rps)  # the obstacle is on the left
    assert cmd.v1_mps == pytest.approx(LIM.v_min_mps)
    state, t_arr, trace = fly(f, (0.0, 0.0, 0.0), obs, 0.1)
    xy = np.array([(x, y) for _, x, y, _ in trace])
    closest = float(np.min(np.hypot(xy[:, 0] - 300.0, xy[:, 1] - 100.0)))
    assert closest > 230.0  # measured 251 m; flying the plan's left turn: 182 m
    assert t_arr is not None and f.distance_to_goal(state) < 50.0


def test_plan_beyond_the_curvature_limit_is_not_flown_into_an_obstacle():
    """A sharp goal (150, 350) m needs about twice the maximum turn rate: the saturated flight
    swings about 120 m wide of the plan, to x ≈ 280 m. An obstacle out there, clear of the plan
    by 35–55 m but not of the flown path: the follower checks the path the UAV can really fly
    and replaces such plans (detour, turn), so the UAV keeps out of ρ."""
    for rho in (180.0, 200.0):
        obs = static(np.array([[400.0, 220.0]]), rho)
        f = TrajectoryFollower(LIM, PlannerConfig())
        f.set_goal(150.0, 350.0, None)
        state, t_arr, trace = fly(f, (0.0, 0.0, 0.0), obs, 0.1, t_max=300.0)
        assert clearance(trace, obs) > 0.0  # measured +8.6 / +26.7 m; plans as flown: −35 / −44
        assert f.fallback_count > 0
        assert t_arr is not None and f.distance_to_goal(state) < 50.0


def _turn_follower(now_s: float = 10.0) -> TrajectoryFollower:
    f = TrajectoryFollower(LIM, PlannerConfig())
    f.set_goal(3000.0, 3000.0, None)
    f.update(now_s, (5000.0, -5000.0, 0.0), np.empty((0, 5)))  # sets its clock
    f._last_turn = (-math.inf, 0)  # no turn under way
    return f


def test_turn_choice_from_inside_a_disc_counts_it_from_the_current_depth():
    """80 m inside disc A: both half circles start at −80 m, but only the left one also runs
    into disc B — the choice must see B (A counts from the current distance)."""
    r = LIM.min_turn_radius_m
    obs = np.array([[-200.0, 150.0, 0, 0, 330.0], [0.0, 2 * r + 110.0, 0, 0, 150.0]])
    f = _turn_follower()
    assert f._choose_turn((0.0, 0.0, 0.0), obs, 1, until_exit=False) == -1


def test_a_turn_under_way_gives_way_to_a_clear_one():
    """Hysteresis keeps a turn only between two that both come near: the left turn under way
    enters ρ (−15 m), the right one is clear (+30 m) — the UAV turns right."""
    r = LIM.min_turn_radius_m
    obs = np.array([[0.0, 2 * r + 135.0, 0, 0, 150.0], [0.0, -2 * r - 180.0, 0, 0, 150.0]])
    f = _turn_follower()
    f._last_turn = (f._now - 0.1, 1)
    assert f._choose_turn((0.0, 0.0, 0.0), obs, 1, until_exit=False) == -1


def test_a_goal_inside_the_short_turns_circle_is_reached_the_long_way_round():
    """Heading north, the goal 112 m behind on the left lies inside the left turn's circle
    (R_min ≈ 159 m): turning left the UAV would circle for ever (the bearing turns with it;
    at 35 m/s cruise whole Kabul search tours stalled so). After one whole circle it reverses
    and goes the long way round."""
    f = TrajectoryFollower(LIM, PlannerConfig())
    f.set_goal(-100.0, -50.0, None)
    state, t_arr, trace = fly(f, (0.0, 0.0, math.pi / 2), np.empty((0, 5)), 0.1, t_max=300.0)
    first = trace[0][3]
    assert first.status == "turn_first" and first.v2_rps == pytest.approx(LIM.omega_max_rps)
    circle_s = 2 * math.pi / LIM.omega_max_rps
    right = [t for t, _, _, c in trace if c.status == "turn_first" and c.v2_rps < 0]
    assert right and right[0] == pytest.approx(circle_s + 1.0, abs=0.2)  # then the other way
    assert t_arr is not None and t_arr < circle_s + 60.0 and f.distance_to_goal(state) < 50.0
