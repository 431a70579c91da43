"""Closed-loop trajectory following: replan every period from the measured state, with fallbacks.

One ``TrajectoryFollower`` per UAV (seed §2, algorithms §1.1, §1.8). Each ``update``:

* replans with ``plan_trajectory`` from the measured state when ``t ≥ last plan + period`` or the
  goal changed; between replans it flies the current plan: flatness feed-forward (v1, v2) taken at
  the UAV's progress ξ along the plan plus a heading correction k_θ·wrap(θ_plan − θ), saturated to
  the ``UavLimits``;
* near the goal (closer than 2 R_min, or the plan ends within one period) the last plan is frozen
  (no replans, §1.2 item 4); "arrived" within ``arrive_radius_m`` or once the goal falls behind
  during that final approach;
* TURN_FIRST (start heading beyond the planner's limit): max-rate turn toward the goal bearing
  until |θ − β| ≤ 0.75 × limit, then plan ("turn_first"; not a fallback). The turn goes the
  planner's (shorter) way unless that arc, with the obstacles predicted along it, enters a
  collision distance ρ and the other way keeps farther from every obstacle; a turn that has
  gone a whole circle without reaching its exit (the goal lies inside the turn's circle: the
  bearing turns with the UAV) reverses and goes the long way round, or, when that way enters
  an obstacle's ρ, falls back (below);
* escape: a plan that starts inside an obstacle's ρ (the planner shrinks that disc to the
  current distance), cannot be flown (curvature over the limit) and heads inward is replaced by
  a max-rate turn at the minimum speed (the tightest turn) away from that obstacle
  ("fallback_turn", counted) until the next replan;
* flown-path check: a plan over the curvature limit is flown only if the path the UAV can
  really fly — the tracking law below integrated with the turn rate saturated, 20 s ahead —
  stays within 25 m [PROP] of every obstacle's ρ; otherwise the fallback below;
* turn hysteresis: when a new turn (turn-first or fallback) must be chosen between two arcs
  that both come near an obstacle, a turn flown within the last period goes on unless the other
  way keeps ≥ 50 m farther (choosing afresh each period alternated the turns and flew UAVs
  straight into obstacles);
* free final heading (``theta_rad=None``): the bearing from the plan's start, i.e. θ′_f = 0 at
  every replan; tf = ``arrive_s`` if given (speed set by timing, never faster than v_max), else
  t + 1.05·D/speed, re-planned once with t + length/speed when that differs by > 5 %.

Fallback on INFEASIBLE, always visible as ``fallback=True`` and counted in ``fallback_count``:

1. "fallback_detour": candidate waypoints half-way along the line of sight, on it and offset
   perpendicular to each side by c and c/2, c = 1.2 × (clearance of the obstacles near the line on
   that side) + R_min (5 candidates, about 10 plans); a candidate is kept when
   its leg is OK and the onward leg to the real goal is not INFEASIBLE; the shortest total is
   flown (heading at the waypoint = bisector of the two legs) and the real goal resumes once the
   waypoint is within 2 R_min;
2. "fallback_turn": otherwise a max-rate turn away from the nearest threat (smallest distance − ρ),
   or the other way when that half circle keeps farther from the obstacles, held until the next
   replan.

The curvature limit of the planner defaults to 1/R_min of the limits when the config leaves it None.
The obstacle checks of turns and flown paths use the rows predicted over the whole horizon (other
UAVs, rows with a finite trust, are left to the planner and the agent's collision reflex).
Limitations: the turn-first direction is chosen once, when the turn starts (obstacles that change
course during it are not re-checked); a frozen final approach does not react to obstacles that
appear after it was frozen.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from uastb.autonomy.kinematics import UavLimits, integrate_unicycle, saturate, wrap_angle
from uastb.autonomy.trajectory import (
    START_SHRINK,
    Plan,
    PlannerConfig,
    PlanResult,
    PlanStatus,
    plan_trajectory,
)

_TURN_EXIT_FRACTION = 0.75
_NEAR_TURN_RADII = 2.0
_TIME_SLACK = 1.05
_ARC_STEP_S = 0.5
_ROLLOUT_S = 20.0
_TURN_SWITCH_M = 50.0
_FLOWN_TOLERANCE_M = 25.0  # [PROP] a quarter of the default 100 m safety margin
_ROLLOUT_DT_S = 0.25


@dataclass(frozen=True)
class GuidanceCommand:
    """Speed (m/s) and turn-rate (rad/s) command with the mode that produced it."""

    v1_mps: float
    v2_rps: float
    status: str
    fallback: bool


@dataclass(frozen=True)
class _Goal:
    x_m: float
    y_m: float
    theta_rad: float | None
    arrive_s: float | None
    speed_mps: float


def _whole_horizon_rows(obs: np.ndarray) -> np.ndarray:
    """Which rows are predicted over the whole horizon (obstacles), not the other UAVs, whose
    rows carry a finite trust (they replan; the planner and the collision reflex see them)."""
    if obs.shape[1] > 5:
        return ~np.isfinite(obs[:, 5]) | (obs[:, 5] > 1e9)
    return np.ones(obs.shape[0], dtype=bool)


def _whole_horizon(obs: np.ndarray) -> np.ndarray:
    """The rows of ``_whole_horizon_rows``."""
    return obs[_whole_horizon_rows(obs)]


def _bisector(a: float, b: float) -> float:
    return float(wrap_angle(a + 0.5 * float(wrap_angle(b - a))))


class TrajectoryFollower:
    """Stateful replanning guidance of one UAV toward one goal (see module docstring)."""

    def __init__(
        self,
        limits: UavLimits,
        config: PlannerConfig,
        period_s: float = 1.0,
        heading_gain_per_s: float = 0.5,
        arrive_radius_m: float = 50.0,
    ) -> None:
        self.limits = limits
        if config.max_curvature_per_m is None:
            config = replace(config, max_curvature_per_m=1.0 / limits.min_turn_radius_m)
        self.config = config
        self.period_s = period_s
        self.heading_gain_per_s = heading_gain_per_s
        self.arrive_radius_m = arrive_radius_m
        self._goal: _Goal | None = None
        self._detour: tuple[float, float, float] | None = None
        self._plan: Plan | None = None
        self._last_result: PlanResult | None = None
        self._last_plan_t = -math.inf
        self._force = False
        self._mode = "idle"
        self._turn_sign = 0
        self._turn_speed: float | None = None  # None: the goal's speed; v_min when escaping
        self._arrived = False
        self._fallback_count = 0
        self._now = -math.inf
        self._last_turn = (-math.inf, 0)  # (t_s, sign) of the last max-rate turn command
        self._turn_started_s = -math.inf  # when the current TURN_FIRST turn began

    # ----------------------------------------------------------------- public API
    def set_goal(
        self,
        x_m: float,
        y_m: float,
        theta_rad: float | None,
        arrive_s: float | None = None,
        speed_mps: float | None = None,
    ) -> None:
        """New goal (m, rad or None = free heading); replans at the next update."""
        speed = self.limits.cruise_mps if speed_mps is None else speed_mps
        self._goal = _Goal(x_m, y_m, theta_rad, arrive_s, speed)
        self._detour, self._plan, self._arrived = None, None, False
        self._force, self._mode = True, "track"

    @property
    def plan(self) -> Plan | None:
        return self._plan

    @property
    def last_result(self) -> PlanResult | None:
        return self._last_result

    @property
    def fallback_count(self) -> int:
        return self._fallback_count

    @property
    def detour(self) -> tuple[float, float, float] | None:
        return self._detour

    def distance_to_goal(self, state: tuple[float, float, float]) -> float:
        """Distance (m) from the state to the real goal (inf without a goal)."""
        if self._goal is None:
            return math.inf
        return math.hypot(self._goal.x_m - state[0], self._goal.y_m - state[1])

    def update(
        self, t_s: float, state: tuple[float, float, float], obstacles: np.ndarray
    ) -> GuidanceCommand:
        """Command for the measured state (x_m, y_m, θ_rad) at t_s.

        ``obstacles``: (n, 5) or (n, 6) world rows as for ``plan_trajectory`` (the optional 6th
        column is the prediction trust horizon in seconds).
        """
        if self._goal is None:
            return GuidanceCommand(self.limits.cruise_mps, 0.0, "idle", False)
        self._now = t_s
        if self._arrived or self._check_arrival(t_s, state):
            self._arrived, self._mode = True, "arrived"
            return GuidanceCommand(self._goal.speed_mps, 0.0, "arrived", False)
        obs = np.asarray(obstacles, dtype=float)
        obs = obs.reshape(-1, obs.shape[-1] if obs.ndim == 2 else 5)
        self._check_detour_reached(state)
        if self._mode == "turn_first" and not self._turn_done(state):
            if t_s - self._turn_started_s > 2.0 * math.pi / self.limits.omega_max_rps + 1.0:
                # a whole circle without reaching the exit heading: the target lies inside this
                # turn's circle (the bearing turns with the UAV); the other way reaches it —
                # unless that way runs into an obstacle: then a detour (or a fallback turn)
                self._turn_started_s = t_s
                reverse = self._turn_arc(state, -self._turn_sign)
                if self._arc_clearance(reverse, _whole_horizon(obs)) < 0.0:
                    self._last_plan_t = t_s
                    self._fallback(t_s, state, obs)
                    return self._command(t_s, state)
                self._turn_sign = -self._turn_sign
            return self._turn_command()
        if self._needs_replan(t_s, state):
            self._replan(t_s, state, obs)
        return self._command(t_s, state)

    # ----------------------------------------------------------------- internals
    def _target(self) -> tuple[float, float, float | None]:
        if self._detour is not None:
            return self._detour
        g = self._goal
        return g.x_m, g.y_m, g.theta_rad

    def _near(self, state, target) -> bool:
        r = _NEAR_TURN_RADII * self.limits.min_turn_radius_m
        return math.hypot(target[0] - state[0], target[1] - state[1]) < r

    def _frozen(self, t_s: float, state) -> bool:
        if self._plan is None or self._detour is not None or self._mode != "track":
            return False
        ending = 0.0 < self._plan.tf_s - t_s < self.period_s
        return self._near(state, self._target()) or ending

    def _check_arrival(self, t_s: float, state) -> bool:
        g = self._goal
        dx, dy = g.x_m - state[0], g.y_m - state[1]
        if math.hypot(dx, dy) < self.arrive_radius_m:
            return True
        behind = dx * math.cos(state[2]) + dy * math.sin(state[2]) <= 0.0
        near = self._near(state, (g.x_m, g.y_m))  # a late plan ending far away is no arrival
        return behind and near and self._detour is None and self._frozen(t_s, state)

    def _check_detour_reached(self, state) -> None:
        if self._detour is not None and self._near(state, self._detour):
            self._detour, self._force, self._mode = None, True, "track"

    def _turn_done(self, state) -> bool:
        tx, ty, _ = self._target()
        beta = math.atan2(ty - state[1], tx - state[0])
        lim = _TURN_EXIT_FRACTION * self.config.heading_limit_rad
        if abs(float(wrap_angle(state[2] - beta))) <= lim:
            self._force, self._mode = True, "track"
            return True
        return False

    def _turn_command(self) -> GuidanceCommand:
        self._last_turn = (self._now, self._turn_sign)
        v2 = self._turn_sign * self.limits.omega_max_rps
        v1 = self._turn_speed or self._goal.speed_mps
        return GuidanceCommand(v1, v2, self._mode, self._mode == "fallback_turn")

    def _needs_replan(self, t_s: float, state) -> bool:
        if self._force or (self._plan is None and self._mode != "fallback_turn"):
            return True
        if self._frozen(t_s, state):
            return False
        return t_s >= self._last_plan_t + self.period_s

    def _horizon_end(self, t_s: float, d_m: float, use_arrive: bool) -> float:
        g = self._goal
        if use_arrive and g.arrive_s is not None:
            return max(g.arrive_s, t_s + d_m / self.limits.v_max_mps, t_s + 1e-3)
        return t_s + max(_TIME_SLACK * d_m / g.speed_mps, 1e-3)

    def _plan_to(self, t_s, state, target, obs, use_arrive: bool) -> PlanResult:
        """One plan to ``target`` (x, y, θ or None); tf from timing, refined by path length."""
        d = math.hypot(target[0] - state[0], target[1] - state[1])
        theta_f = target[2]
        if theta_f is None:
            theta_f = math.atan2(target[1] - state[1], target[0] - state[0])
        goal = (target[0], target[1], theta_f)
        tf = self._horizon_end(t_s, d, use_arrive)
        res = plan_trajectory(state, goal, t_s, tf, obs, self.config)
        if res.plan is None or (use_arrive and self._goal.arrive_s is not None):
            return res
        tf2 = t_s + res.plan.length_m() / self._goal.speed_mps
        if abs(tf2 - tf) > 0.05 * (tf - t_s):
            res2 = plan_trajectory(state, goal, t_s, tf2, obs, self.config)
            if res2.plan is not None:
                return res2
        return res

    def _replan(self, t_s: float, state, obs: np.ndarray) -> None:
        self._force, self._last_plan_t = False, t_s
        res = self._plan_to(t_s, state, self._target(), obs, self._detour is None)
        self._last_result = res
        if res.status is PlanStatus.OK and not self._escape_needed(state, obs, res):
            if not self._flyable(t_s, state, res, obs):
                self._fallback(t_s, state, obs)
                return
            self._plan = res.plan
            self._mode = "fallback_detour" if self._detour is not None else "track"
        elif res.status is PlanStatus.TURN_FIRST:
            sign = self._clear_turn_sign(state, obs, res.turn_sign)
            self._plan, self._mode, self._turn_sign = None, "turn_first", sign
            self._turn_speed, self._turn_started_s = None, t_s
        elif res.status is PlanStatus.OK:  # an unflyable plan from inside a disc: get out
            self._fallback_count += 1
            self._plan, self._mode = None, "fallback_turn"
            away = self._away_sign(state, obs[self._obstacle_conflicts(obs, res)])
            self._turn_speed = self.limits.v_min_mps  # the tightest turn out
            self._turn_sign = self._escape_sign(state, obs, away, self._turn_speed)
        else:
            self._fallback(t_s, state, obs)

    def _turn_arc(
        self, state, sign: int, until_exit: bool = True, speed_mps: float | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A max-rate turn (sign +1 = left) from ``state`` at ``speed_mps`` (the goal's speed
        when None), within the limits: sample times (s from now) and positions (m) —
        TURN_FIRST's, until its exit heading (at most one full circle), or without
        ``until_exit`` a half circle (the fallback turn's)."""
        lim = self.limits
        v = self._goal.speed_mps if speed_mps is None else speed_mps
        v, w = min(max(v, lim.v_min_mps), lim.v_max_mps), sign * lim.omega_max_rps
        turn = 2.0 * math.pi if until_exit else math.pi
        tau = np.arange(0.0, turn / abs(w) + _ARC_STEP_S, _ARC_STEP_S)
        th = state[2] + w * tau
        px = state[0] + v / w * (np.sin(th) - math.sin(state[2]))
        py = state[1] - v / w * (np.cos(th) - math.cos(state[2]))
        if not until_exit:
            return tau, px, py
        tx, ty, _ = self._target()
        off = wrap_angle(th - np.arctan2(ty - py, tx - px))
        done = np.flatnonzero(np.abs(off) <= _TURN_EXIT_FRACTION * self.config.heading_limit_rad)
        end = int(done[0]) + 1 if done.size else tau.size
        return tau[:end], px[:end], py[:end]

    def _arc_clearance(self, arc, obs: np.ndarray) -> float:
        """Least distance − ρ (m) from an arc to the obstacles, each predicted along the arc
        (a row's 6th column, when present, ends its prediction); a disc already holding the
        arc's start counts from the distance there (so the arc going no deeper is clear)."""
        tau, px, py = arc
        if obs.shape[0] == 0:
            return math.inf
        # a disc that holds the start counts from the current distance (as the planner's)
        rho = np.minimum(obs[:, 4], START_SHRINK * np.hypot(obs[:, 0] - px[0], obs[:, 1] - py[0]))
        ox = obs[:, 0:1] + obs[:, 2:3] * tau[None, :]
        oy = obs[:, 1:2] + obs[:, 3:4] * tau[None, :]
        gap = np.hypot(px[None, :] - ox, py[None, :] - oy) - rho[:, None]
        if obs.shape[1] > 5:
            gap = np.where(tau[None, :] <= obs[:, 5:6], gap, np.inf)
        return float(gap.min())

    def _turn_under_way(self) -> int:
        """The sign of a max-rate turn flown within the last planning period, else 0."""
        t, sign = self._last_turn
        return sign if self._now - t <= self.period_s + 1e-6 else 0

    def _choose_turn(
        self,
        state,
        obs: np.ndarray,
        preferred: int,
        until_exit: bool,
        speed_mps: float | None = None,
    ) -> int:
        """``preferred`` unless its max-rate arc (TURN_FIRST's until its exit, else a half
        circle) enters an obstacle's ρ and the other way keeps farther from every obstacle
        (whole-horizon rows). Between two arcs that both come close, a turn under way goes on
        unless the other way is better by ``_TURN_SWITCH_M``: deciding afresh each period
        could alternate the turns and fly the UAV straight on into the obstacle."""
        obs = _whole_horizon(obs)
        if obs.shape[0] == 0:
            return preferred
        clear = {
            sign: self._arc_clearance(self._turn_arc(state, sign, until_exit, speed_mps), obs)
            for sign in (preferred, -preferred)
        }
        if clear[preferred] >= 0.0:
            return preferred
        choice = -preferred if clear[-preferred] > clear[preferred] else preferred
        under_way = self._turn_under_way()
        if (
            under_way
            and choice != under_way
            and clear[choice] < 0.0  # a clear way out is always taken
            and clear[choice] <= clear[under_way] + _TURN_SWITCH_M
        ):
            return under_way
        return choice

    def _clear_turn_sign(self, state, obs: np.ndarray, preferred: int) -> int:
        """TURN_FIRST's direction: the planner's (shorter) one, or the other when that keeps
        clear of the obstacles and this does not (``_choose_turn``)."""
        return self._choose_turn(state, obs, preferred, until_exit=True)

    def _escape_sign(
        self, state, obs: np.ndarray, default: int, speed_mps: float | None = None
    ) -> int:
        """The fallback turn's direction: ``default`` (away from the nearest threat) unless the
        other way's half circle keeps farther from the obstacles (``_choose_turn``)."""
        return self._choose_turn(state, obs, default, until_exit=False, speed_mps=speed_mps)

    @staticmethod
    def _obstacle_conflicts(obs: np.ndarray, res: PlanResult) -> list[int]:
        """The plan's start conflicts that are obstacles (rows of whole-horizon trust), not
        other UAVs (the collision reflex keeps the separation)."""
        rows = _whole_horizon_rows(obs)
        return [i for i in res.start_conflicts if rows[i]]

    def _escape_needed(self, state, obs: np.ndarray, res: PlanResult) -> bool:
        """A plan from inside an obstacle's collision distance (the planner shrank that disc)
        that the UAV cannot fly (curvature over the limit) while it heads inward: the UAV would
        fly a max-rate turn deeper into the disc, so it turns away from the obstacle instead."""
        conflicts = self._obstacle_conflicts(obs, res)
        if not conflicts or res.curvature_ok:
            return False
        rows = obs[conflicts]
        rel = rows[:, :2] - np.array(state[:2])
        heading = np.array([math.cos(state[2]), math.sin(state[2])])
        return bool(np.any(rel @ heading > 0.0))

    def _fallback(self, t_s: float, state, obs: np.ndarray) -> None:
        self._fallback_count += 1
        self._detour = None
        best = self._best_detour(t_s, state, obs)
        if best is not None:
            self._detour, res = best
            self._last_result, self._plan, self._mode = res, res.plan, "fallback_detour"
            return
        self._plan, self._mode = None, "fallback_turn"
        self._turn_sign = self._escape_sign(state, obs, self._away_sign(state, obs))
        self._turn_speed = None

    def _away_sign(self, state, obs: np.ndarray) -> int:
        """Turn direction away from the nearest threat (smallest distance − ρ)."""
        if obs.shape[0] == 0:
            return 1
        rel = obs[:, :2] - np.array(state[:2])
        k = int(np.argmin(np.hypot(rel[:, 0], rel[:, 1]) - obs[:, 4]))
        side = float(wrap_angle(math.atan2(rel[k, 1], rel[k, 0]) - state[2]))
        return -1 if side > 0.0 else 1

    def _detour_points(self, state, obs: np.ndarray) -> list[tuple[float, float, float]]:
        """Waypoints half-way along the line of sight: on it and offset to both sides."""
        g = self._goal
        p = np.array(state[:2])
        los = np.array([g.x_m, g.y_m]) - p
        d = float(np.hypot(*los))
        u = los / d
        n = np.array([-u[1], u[0]])
        rel = obs[:, :2] - p
        along, lat, rho = rel @ u, rel @ n, obs[:, 4]
        near = (along > -rho) & (along < d + rho) & (np.abs(lat) < rho + 0.5 * d)
        offsets = [0.0]
        for side in (1.0, -1.0):
            clear = float(np.max(side * lat[near] + rho[near], initial=0.0))
            c = 1.2 * clear + self.limits.min_turn_radius_m
            offsets += [side * c, side * 0.5 * c]
        mid = p + 0.5 * d * u
        pts = []
        for off in offsets:
            w = mid + off * n
            b1 = math.atan2(w[1] - p[1], w[0] - p[0])
            b2 = math.atan2(g.y_m - w[1], g.x_m - w[0])
            pts.append((float(w[0]), float(w[1]), _bisector(b1, b2)))
        return pts

    def _best_detour(self, t_s: float, state, obs: np.ndarray):
        """Feasible detour with the shortest leg + onward length, or None."""
        g = self._goal
        best, best_cost = None, math.inf
        for w in self._detour_points(state, obs):
            leg = self._plan_to(t_s, state, w, obs, use_arrive=False)
            if leg.status is not PlanStatus.OK or not self._flyable(t_s, state, leg, obs):
                continue
            t1 = leg.plan.tf_s
            moved = obs.copy()
            moved[:, :2] += obs[:, 2:4] * (t1 - t_s)
            if moved.shape[1] > 5:
                moved[:, 5] -= t1 - t_s
            onward = self._plan_to(t1, w, (g.x_m, g.y_m, g.theta_rad), moved, use_arrive=False)
            if onward.status is PlanStatus.INFEASIBLE:
                continue
            rest = onward.plan.length_m() if onward.plan else math.hypot(g.x_m - w[0], g.y_m - w[1])
            cost = leg.plan.length_m() + rest
            if cost < best_cost:
                best, best_cost = (w, leg), cost
        return best

    def _track(self, plan: Plan, state) -> tuple[float, float]:
        """The tracking law: feed-forward at the UAV's progress ξ along the plan plus the
        heading correction, saturated to the limits."""
        c, s = math.cos(plan.beta_rad), math.sin(plan.beta_rad)
        xl = c * (state[0] - plan.x0_m) + s * (state[1] - plan.y0_m)
        xi = min(max(xl / plan.d_m, 0.0), 1.0)
        t_eq = plan.t0_s + xi * (plan.tf_s - plan.t0_s)
        _, _, th_p = plan.state(t_eq)
        v1, v2 = plan.controls(t_eq)
        v2 += self.heading_gain_per_s * float(wrap_angle(th_p - state[2]))
        return saturate(v1, v2, self.limits)

    def _flown_clearance(self, t_s: float, state, plan: Plan, obs: np.ndarray) -> float:
        """Least distance − ρ (m) to the obstacles (rows of whole-horizon trust only) of the
        path the UAV would fly tracking ``plan`` — the tracking law integrated with the turn
        rate saturated, for up to ``_ROLLOUT_S`` — with the obstacles predicted straight. A disc
        that already holds the start counts from the current distance (not deeper than now)."""
        obs = _whole_horizon(obs)
        if obs.shape[0] == 0:
            return math.inf
        steps = max(1, int(min(plan.tf_s - t_s, _ROLLOUT_S) / _ROLLOUT_DT_S))
        path = np.empty((steps + 1, 3))
        path[0] = state
        for k in range(steps):
            v1, v2 = self._track(plan, path[k])
            path[k + 1] = integrate_unicycle(*path[k], v1, v2, _ROLLOUT_DT_S)
        tau = np.arange(steps + 1) * _ROLLOUT_DT_S
        return self._arc_clearance((tau, path[:, 0], path[:, 1]), obs)

    def _flyable(self, t_s: float, state, res: PlanResult, obs: np.ndarray) -> bool:
        """A plan within the curvature limit is flown as planned; one beyond it only when the
        path the UAV can really fly stays within ``_FLOWN_TOLERANCE_M`` of every obstacle's ρ
        (ρ holds the safety margin: a plan a few metres over the limit that grazes ρ is better
        flown than replaced by a detour)."""
        if res.curvature_ok:
            return True
        return self._flown_clearance(t_s, state, res.plan, obs) >= -_FLOWN_TOLERANCE_M

    def _command(self, t_s: float, state) -> GuidanceCommand:
        if self._plan is None:
            return self._turn_command()
        v1, v2 = self._track(self._plan, state)
        status = self._mode
        if status == "track" and self._frozen(t_s, state):
            status = "final_approach"
        return GuidanceCommand(float(v1), float(v2), status, self._detour is not None)
