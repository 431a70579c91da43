"""Real-time quartic trajectory planner with free coefficient a4 against moving obstacles (seed §2).

Method (algorithms.md §1, eqs. 2–6 of the seed chapter), specialised to the unicycle:

* every plan is computed in the rotated, scaled local frame of §1.2: β = bearing start→goal,
  D = distance, ξ = X/D ∈ [0, 1]; the path is y/D = m0·h10(ξ) + mf·h11(ξ) + α·ξ²(1−ξ)² with
  m = tan of the heading relative to β and α = a4·D³ (§1.3), so every start/goal heading works;
* time profile linear in ξ (§1.4a): ξ(t) = (t − t0)/(tf − t0), Ẋ = D/(tf − t0) constant;
* per obstacle the no-collision condition (6) g2·a4² + g1·a4 + g0 ≥ 0 (g0 with (r+R)²) can fail
  only while the x-projections overlap (closed-form interval, §1.6); over that interval the
  forbidden α-interval is (min of lower ends, max of upper ends), found by dense vectorised
  sampling over an (obstacles × samples) array with cosine spacing, then a 17-point resampling
  around each extreme and a parabolic vertex (clearance error ≲ 1e-5 m in tests); intervals are
  merged (§1.7) and the feasible α nearest the index optimum α* is taken (length: 7(mf − m0)/4,
  bend: 0); exact ties go to the lower α (right of the line of sight, so head-on pairs diverge);
* with ``max_curvature_per_m`` the chosen α is checked on a 129-point grid; if it violates the
  limit the other end of the forbidden interval (then the feasible α nearest 0) is tried; if none
  passes the least-curved candidate is returned with ``curvature_ok=False``.

Start-inside-obstacle choice: an obstacle whose disc already contains the start point has its
collision distance shrunk to 0.999 × the current distance for this plan (the plan may not get any
closer than the UAV is now); its index is reported in ``PlanResult.start_conflicts``.
A goal heading outside the heading limit is clamped to the limit (reported in ``reason``).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from uastb.autonomy.kinematics import wrap_angle

_UNBOUNDED = 1e8  # |α| beyond this is treated as ±∞ (η → 0 at the path ends)
START_SHRINK = 0.999  # a disc holding the start shrinks to this × the current distance
_GL_X, _GL_W = np.polynomial.legendre.leggauss(24)
_GL_X = 0.5 * (_GL_X + 1.0)
_GL_W = 0.5 * _GL_W
_CURV_GRID = np.linspace(0.0, 1.0, 129)


@dataclass(frozen=True)
class PlannerConfig:
    """Planner settings: heading limit (§1.2.4), index (§1.5), samples (§1.6), κ limit (§1.7)."""

    heading_limit_rad: float = math.radians(70.0)
    index: Literal["length", "bend"] = "length"
    samples: int = 96
    max_curvature_per_m: float | None = None


class PlanStatus(enum.Enum):
    OK = "ok"
    TURN_FIRST = "turn_first"
    INFEASIBLE = "infeasible"


def _shape(xi: np.ndarray, m0: float, mf: float, alpha: float):
    """Local scaled path Y(ξ) = y/D and its ξ-derivatives Y′ = dy/dx, Y″ = D·d²y/dx² (§1.3)."""
    one = 1.0 - xi
    y = xi * one * (m0 * one - mf * xi) + alpha * (xi * one) ** 2
    dy = (
        m0 * (3 * xi**2 - 4 * xi + 1)
        + mf * (3 * xi**2 - 2 * xi)
        + alpha * 2 * xi * one * (1 - 2 * xi)
    )
    ddy = m0 * (6 * xi - 4) + mf * (6 * xi - 2) + alpha * (2 - 12 * xi + 12 * xi**2)
    return y, dy, ddy


@dataclass(frozen=True)
class Plan:
    """One quartic plan: start point (m), β (rad), D (m), local slopes, α = a4·D³, times (s)."""

    x0_m: float
    y0_m: float
    beta_rad: float
    d_m: float
    m0: float
    mf: float
    alpha: float
    t0_s: float
    tf_s: float

    def _xi(self, t_s: ArrayLike) -> np.ndarray:
        tau = (np.asarray(t_s, dtype=float) - self.t0_s) / (self.tf_s - self.t0_s)
        return np.clip(tau, 0.0, 1.0)

    def _world(self, xi: np.ndarray, y: np.ndarray):
        c, s = math.cos(self.beta_rad), math.sin(self.beta_rad)
        lx, ly = self.d_m * xi, self.d_m * y
        return self.x0_m + c * lx - s * ly, self.y0_m + s * lx + c * ly

    def position(self, t_s: ArrayLike):
        """World position (m) at time t (clamped to [t0, tf]); x(t) linear in the local frame."""
        xi = self._xi(t_s)
        y, _, _ = _shape(xi, self.m0, self.mf, self.alpha)
        px, py = self._world(xi, y)
        return (float(px), float(py)) if xi.ndim == 0 else (px, py)

    def state(self, t_s: ArrayLike):
        """(x_m, y_m, θ_rad) at time t; θ = β + atan(y′) (§1.8)."""
        xi = self._xi(t_s)
        y, dy, _ = _shape(xi, self.m0, self.mf, self.alpha)
        px, py = self._world(xi, y)
        th = wrap_angle(self.beta_rad + np.arctan(dy))
        return (float(px), float(py), float(th)) if xi.ndim == 0 else (px, py, th)

    def controls(self, t_s: ArrayLike):
        """Flatness inputs (§1.8): v1 = Ẋ·√(1+y′²) m/s, v2 = κ·v1 = y″·Ẋ/(1+y′²) rad/s."""
        xi = self._xi(t_s)
        _, dy, ddy = _shape(xi, self.m0, self.mf, self.alpha)
        rate = 1.0 / (self.tf_s - self.t0_s)
        q = 1.0 + dy * dy
        v1, v2 = self.d_m * rate * np.sqrt(q), ddy * rate / q
        return (float(v1), float(v2)) if xi.ndim == 0 else (v1, v2)

    def curvature_per_m(self, xi: ArrayLike) -> np.ndarray:
        """Signed curvature κ = y″/(1+y′²)^{3/2} (1/m) at local progress ξ."""
        _, dy, ddy = _shape(np.asarray(xi, dtype=float), self.m0, self.mf, self.alpha)
        return ddy / self.d_m / (1.0 + dy * dy) ** 1.5

    def curvature_max_per_m(self) -> float:
        """max |κ| over a 129-point ξ grid (1/m)."""
        return float(np.max(np.abs(self.curvature_per_m(_CURV_GRID))))

    def points(self, n: int = 64) -> np.ndarray:
        """(n, 2) world points (m) evenly spaced in ξ, for drawing."""
        xi = np.linspace(0.0, 1.0, n)
        y, _, _ = _shape(xi, self.m0, self.mf, self.alpha)
        return np.column_stack(self._world(xi, y))

    def length_m(self) -> float:
        """Arc length D·∫₀¹ √(1 + y′²) dξ (24-point Gauss–Legendre), metres."""
        _, dy, _ = _shape(_GL_X, self.m0, self.mf, self.alpha)
        return float(self.d_m * np.dot(_GL_W, np.sqrt(1.0 + dy * dy)))


@dataclass(frozen=True)
class PlanResult:
    """Planner outcome; ``turn_sign`` (±1) is set for TURN_FIRST, ``forbidden`` = merged α-sets."""

    plan: Plan | None
    status: PlanStatus
    a4_moved: bool
    reason: str = ""
    turn_sign: int = 0
    alpha_star: float = math.nan
    forbidden: tuple[tuple[float, float], ...] = ()
    start_conflicts: tuple[int, ...] = ()
    curvature_ok: bool = True


def alpha_star(m0: float, mf: float, index: str = "length") -> float:
    """Unconstrained index optimum (§1.5): length → 7(mf − m0)/4, bend → 0 (dimensionless)."""
    return 1.75 * (mf - m0) if index == "length" else 0.0


def _to_local(obstacles: np.ndarray, x0: float, y0: float, beta: float, d: float) -> np.ndarray:
    """World rows [x, y, vx, vy, ρ] → local scaled rows (rotate by −β, divide by D)."""
    c, s = math.cos(beta), math.sin(beta)
    rot = np.array([[c, -s], [s, c]])
    out = np.empty_like(obstacles)
    pv = obstacles[:, :4].reshape(-1, 2, 2) - np.array([[x0, y0], [0.0, 0.0]])
    out[:, :4] = (pv @ rot).reshape(-1, 4) / d
    out[:, 4] = obstacles[:, 4] / d
    return out


def _collision_windows(loc: np.ndarray, horizon_s: float, trust: np.ndarray | None = None):
    """Potential-collision interval in τ = ξ (§1.6, linear x(t)): |Δ(τ)| < ρ, Δ = ξ − x_o(τ).

    ``trust`` (per obstacle, a fraction of the horizon) cuts each interval at the time up to which
    that obstacle's constant-velocity prediction is believed (another UAV replans too).
    """
    xo, vx, rho = loc[:, 0], loc[:, 2], loc[:, 4]
    cdot = 1.0 - vx * horizon_s
    moving = np.abs(cdot) > 1e-6
    inv = 1.0 / np.where(moving, cdot, 1.0)
    t1, t2 = (xo - rho) * inv, (xo + rho) * inv
    inside = np.abs(xo) < rho
    ta = np.where(moving, np.minimum(t1, t2), np.where(inside, 0.0, np.inf))
    tb = np.where(moving, np.maximum(t1, t2), np.where(inside, 1.0, -np.inf))
    tb = np.minimum(tb, 1.0) if trust is None else np.minimum(tb, np.minimum(trust, 1.0))
    return np.maximum(ta, 0.0), tb, cdot, inv, moving


def _bound_sampler(loc, ta, tb, cdot, inv, moving, horizon_s, m0, mf):
    """Closure u ↦ (lower, upper) α-bounds at window fractions u ∈ [0, 1] (rows = obstacles).

    Moving rows use cosine spacing (Δ = ρ cos ψ, ψ linear in u), which makes w = √(ρ² − Δ²)
    smooth in u; the bounds at local time τ are (y_o − y_H ∓ w)/η (§1.6).
    """
    xo, yo, vyt, rho = loc[:, 0:1], loc[:, 1:2], loc[:, 3:4] * horizon_s, loc[:, 4:5]
    rr = rho[:, 0]
    pa = np.arccos(np.minimum(np.maximum((cdot * ta - xo[:, 0]) / rr, -1.0), 1.0))[:, None]
    dp = np.arccos(np.minimum(np.maximum((cdot * tb - xo[:, 0]) / rr, -1.0), 1.0))[:, None] - pa
    ta_c, tb_c, dt_c = ta[:, None], tb[:, None], (tb - ta)[:, None]
    mv, cd, iv = moving[:, None], cdot[:, None], inv[:, None]

    def bounds(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        tau = np.where(mv, (rho * np.cos(pa + dp * u) + xo) * iv, ta_c + dt_c * u)
        tau = np.where(u <= 0.0, ta_c, np.where(u >= 1.0, tb_c, tau))
        tau = np.minimum(np.maximum(tau, ta_c), tb_c)
        delta = cd * tau - xo
        w = np.sqrt(np.maximum(rho * rho - delta * delta, 0.0))
        one = 1.0 - tau
        tt = tau * one
        eta = tt * tt
        s = yo + vyt * tau - tt * (m0 * one - mf * tau)
        with np.errstate(divide="ignore", invalid="ignore"):
            lo, hi = (s - w) / eta, (s + w) / eta
        return np.where(np.isnan(lo), np.inf, lo), np.where(np.isnan(hi), -np.inf, hi)

    return bounds


def _bracket(u: np.ndarray, j: np.ndarray, m: int) -> np.ndarray:
    """m fractions per row spanning the neighbours of sample j (for the refinement pass)."""
    rows = np.arange(u.shape[0])
    left = u[rows, np.maximum(j - 1, 0)]
    right = u[rows, np.minimum(j + 1, u.shape[1] - 1)]
    return left[:, None] + (right - left)[:, None] * np.linspace(0.0, 1.0, m)


def _forbidden_alpha(loc, horizon_s, m0, mf, samples, refine=17, trust=None):
    """Per-obstacle forbidden open α-intervals from inequality (6), vectorised (§1.6).

    Pass 1 samples each potential-collision window at ``samples`` points; pass 2 resamples
    ``refine`` points around each extreme, and a parabola through the best three ends it.
    """
    ta, tb, cdot, inv, moving = _collision_windows(loc, horizon_s, trust)
    act = tb > ta
    if not act.any():
        return np.empty(0), np.empty(0)
    args = (loc[act], ta[act], tb[act], cdot[act], inv[act], moving[act])
    bounds = _bound_sampler(*args, horizon_s, m0, mf)
    u = np.broadcast_to(np.linspace(0.0, 1.0, samples), (args[0].shape[0], samples))
    lo1, hi1 = bounds(u)
    u2 = np.hstack((_bracket(u, np.argmin(lo1, 1), refine), _bracket(u, np.argmax(hi1, 1), refine)))
    lo2, hi2 = bounds(u2)
    lo = np.minimum(lo1.min(axis=1), -_vertex_max(-lo2[:, :refine]))
    hi = np.maximum(hi1.max(axis=1), _vertex_max(hi2[:, refine:]))
    lo[lo < -_UNBOUNDED] = -np.inf
    hi[hi > _UNBOUNDED] = np.inf
    return lo, hi


def _vertex_max(f: np.ndarray) -> np.ndarray:
    """Row maxima of samples, refined by the parabola through the best sample and its neighbours."""
    rows = np.arange(f.shape[0])
    i = np.argmax(f, axis=1)
    j = np.minimum(np.maximum(i, 1), f.shape[1] - 2)
    f0, f1, f2 = f[rows, j - 1], f[rows, j], f[rows, j + 1]
    best = f[rows, i]
    curv = f0 - 2.0 * f1 + f2
    with np.errstate(divide="ignore", invalid="ignore"):
        corr = (f2 - f0) ** 2 / (-8.0 * curv)
    good = (i == j) & (curv < 0.0) & np.isfinite(corr)
    return np.where(good, best + corr, best)


def _merge(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Union of open intervals (lo_i, hi_i), sorted and merged (§1.7)."""
    order = np.argsort(lo)
    lo_s, cm = lo[order], np.maximum.accumulate(hi[order])
    new = np.empty(lo_s.size, dtype=bool)
    new[0] = True
    new[1:] = lo_s[1:] > cm[:-1]
    last = np.empty_like(new)
    last[:-1] = new[1:]
    last[-1] = True
    return lo_s[new], cm[last]


def _project(value: float, glo: np.ndarray, ghi: np.ndarray) -> list[float]:
    """Feasible candidates nearest ``value``: itself if free, else the finite ends, nearest 1st."""
    inside = np.flatnonzero((glo < value) & (value < ghi))
    if inside.size == 0:
        return [value]
    lo, hi = float(glo[inside[0]]), float(ghi[inside[0]])
    ends = [e for e in (lo, hi) if math.isfinite(e)]
    # ties (symmetric encounters) go to the lower end = right-hand side of the line of sight
    return sorted(ends, key=lambda e: (round(abs(e - value), 9), e))


def _pick_alpha(cands: list[float], base: Plan, kmax: float | None) -> tuple[float, bool]:
    """First candidate meeting the curvature limit (§1.7), else the least-curved one."""
    if kmax is None:
        return cands[0], True
    a = np.asarray(cands)[:, None]
    _, dy, ddy = _shape(_CURV_GRID[None, :], base.m0, base.mf, a)
    kap = np.max(np.abs(ddy / (1.0 + dy * dy) ** 1.5), axis=1) / base.d_m
    ok = np.flatnonzero(kap <= kmax * (1.0 + 1e-9))
    if ok.size:
        return cands[int(ok[0])], True
    return cands[int(np.argmin(kap))], False


def _goal_blocked(loc: np.ndarray, horizon_s: float) -> bool:
    """Necessary condition §1.7.1: the goal (ξ = 1, y = 0) must be outside every disc at tf."""
    gx = 1.0 - (loc[:, 0] + loc[:, 2] * horizon_s)
    gy = loc[:, 1] + loc[:, 3] * horizon_s
    return bool(np.any(gx * gx + gy * gy < loc[:, 4] ** 2))


def _start_conflicts(loc: np.ndarray) -> tuple[int, ...]:
    """Shrink ρ of discs that already contain the start (module docstring); return their indices."""
    d2 = loc[:, 0] ** 2 + loc[:, 1] ** 2
    bad = np.flatnonzero(d2 < loc[:, 4] ** 2)
    if bad.size:
        loc[bad, 4] = START_SHRINK * np.sqrt(d2[bad])
    return tuple(int(i) for i in bad)


def _local_slopes(th0_l: float, goal_heading_l: float, lim: float) -> tuple[float, float, str]:
    """Boundary slopes m0 = tan θ′_start, mf = tan θ′_goal (§1.2 item 3), goal heading clamped."""
    if abs(goal_heading_l) > lim:
        return math.tan(th0_l), math.tan(math.copysign(lim, goal_heading_l)), "goal heading clamped"
    return math.tan(th0_l), math.tan(goal_heading_l), ""


def _select(base: Plan, obs: np.ndarray, config: PlannerConfig, reason: str) -> PlanResult:
    """Feasible α nearest α* over the merged forbidden set of all obstacles (§1.6–1.7)."""
    a_star, horizon = base.alpha, base.tf_s - base.t0_s
    trust = obs[:, 5] / horizon if obs.shape[1] > 5 else None
    loc = _to_local(obs[:, :5], base.x0_m, base.y0_m, base.beta_rad, base.d_m)
    at_goal = loc if trust is None else loc[trust >= 1.0]
    if at_goal.shape[0] and _goal_blocked(at_goal, horizon):
        return PlanResult(None, PlanStatus.INFEASIBLE, False, "goal inside an obstacle at tf")
    conflicts = _start_conflicts(loc) if obs.shape[0] else ()
    lo, hi = _forbidden_alpha(loc, horizon, base.m0, base.mf, config.samples, trust=trust)
    glo, ghi = _merge(lo, hi) if lo.size else (lo, hi)
    forbidden = tuple(zip(glo.tolist(), ghi.tolist(), strict=True))
    cands = _project(a_star, glo, ghi)
    if not cands:
        why = "forbidden set covers R"
        return PlanResult(None, PlanStatus.INFEASIBLE, True, why, 0, a_star, forbidden, conflicts)
    if config.max_curvature_per_m is not None and config.index == "length":
        cands += [c for c in _project(0.0, glo, ghi) if c not in cands]
    alpha, k_ok = _pick_alpha(cands, base, config.max_curvature_per_m)
    plan = replace(base, alpha=alpha)
    moved = alpha != a_star
    return PlanResult(plan, PlanStatus.OK, moved, reason, 0, a_star, forbidden, conflicts, k_ok)


def plan_trajectory(
    start: tuple[float, float, float],
    goal: tuple[float, float, float],
    t0_s: float,
    tf_s: float,
    obstacles: np.ndarray,
    config: PlannerConfig = PlannerConfig(),
) -> PlanResult:
    """Plan start (x_m, y_m, θ_rad) → goal over [t0_s, tf_s] avoiding moving discs (seed eqs. 2–6).

    ``obstacles``: (n, 5) world rows [x_m, y_m, vx_mps, vy_mps, rho_m] at t0, rho = full collision
    distance r + R + margin; an optional 6th column ``trust_s`` limits how far ahead (seconds from
    t0) each obstacle's constant-velocity prediction is used (inf = the whole horizon).
    Returns OK with a Plan, TURN_FIRST (|θ′_start| > heading limit, with
    ``turn_sign``), or INFEASIBLE (merged forbidden set covers ℝ, or goal inside a disc at tf).
    """
    if not tf_s > t0_s:
        raise ValueError("tf_s must be later than t0_s")
    x0, y0, th0 = start
    d = math.hypot(goal[0] - x0, goal[1] - y0)
    if d < 1e-6:
        return PlanResult(None, PlanStatus.INFEASIBLE, False, "start coincides with goal")
    beta = math.atan2(goal[1] - y0, goal[0] - x0)
    th0_l = float(wrap_angle(th0 - beta))
    if abs(th0_l) > config.heading_limit_rad + 1e-9:  # at the limit (to rounding) is inside
        sign = -1 if th0_l > 0 else 1
        return PlanResult(None, PlanStatus.TURN_FIRST, False, "start heading outside limit", sign)
    thf_l = float(wrap_angle(goal[2] - beta))
    m0, mf, reason = _local_slopes(th0_l, thf_l, config.heading_limit_rad)
    a_star = alpha_star(m0, mf, config.index)
    base = Plan(x0, y0, beta, d, m0, mf, a_star, t0_s, tf_s)
    obs = np.asarray(obstacles, dtype=float)
    obs = obs.reshape(-1, obs.shape[1] if obs.ndim == 2 else 5)
    return _select(base, obs, config, reason)
