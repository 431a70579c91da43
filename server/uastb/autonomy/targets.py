"""Target detection geometry, UAV-to-target assignment and loiter orbits (seed §6)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import linear_sum_assignment


def detections(uav_xy: ArrayLike, target_xy: ArrayLike, footprint_radius_m: float) -> NDArray:
    """(n, m) bool: target j lies within UAV i's nadir footprint, ‖p_i − t_j‖ ≤ r_s (m)."""
    u = np.asarray(uav_xy, dtype=float).reshape(-1, 2)
    t = np.asarray(target_xy, dtype=float).reshape(-1, 2)
    d2 = np.sum((u[:, None, :] - t[None, :, :]) ** 2, axis=-1)
    return d2 <= footprint_radius_m * footprint_radius_m


def assign_uavs_to_targets(uav_xy: ArrayLike, target_xy: ArrayLike) -> NDArray[np.intp]:
    """Target index (n,) for each UAV with minimum total distance, at most ⌈n/m⌉ UAVs per target
    and, when n ≥ m, at least one on every target.

    linear_sum_assignment on the distance matrix with each target replicated ⌈n/m⌉ times; the
    first copy of every target carries a bonus larger than any total distance, so an optimum
    fills all first copies before any second one. With n < m each UAV gets its own target.
    """
    u = np.asarray(uav_xy, dtype=float).reshape(-1, 2)
    t = np.asarray(target_xy, dtype=float).reshape(-1, 2)
    n, m = len(u), len(t)
    if m == 0:
        raise ValueError("no targets")
    if n == 0:
        return np.zeros(0, dtype=np.intp)
    cost = np.linalg.norm(u[:, None, :] - t[None, :, :], axis=-1)
    cap = math.ceil(n / m)
    big = float(cost.sum()) + 1.0
    rep = np.repeat(cost, cap, axis=1)
    rep[:, ::cap] -= big
    rows, cols = linear_sum_assignment(rep)
    out = np.empty(n, dtype=np.intp)
    out[rows] = cols // cap
    return out


def loiter_slots(
    assignment: ArrayLike, base_radius_m: float, ring_step_m: float = 200.0, direction: int = 1
) -> list[tuple[int, float, int]]:
    """Per UAV (target_idx, radius_m, direction): the k-th UAV (in UAV order) on a target orbits at
    base + k·ring_step. Concentric circles ring_step apart keep those UAVs ≥ ring_step apart;
    all orbit the same way (+1 counter-clockwise, −1 clockwise)."""
    if direction not in (1, -1):
        raise ValueError("direction must be +1 or -1")
    seen: dict[int, int] = {}
    out = []
    for tgt in np.asarray(assignment, dtype=int).tolist():
        k = seen.get(tgt, 0)
        seen[tgt] = k + 1
        out.append((tgt, base_radius_m + k * ring_step_m, direction))
    return out


def loiter_guidance(
    x: float,
    y: float,
    theta: float,
    centre_xy: ArrayLike,
    radius_m: float,
    direction: int,
    speed_mps: float,
    lookahead_m: float,
    approach_m: float | None = None,
) -> tuple[float, float]:
    """Look-ahead velocity (wx, wy) (m/s) that puts the aircraft on a circular orbit.

    The look-ahead point φ = p + L(cos θ, sin θ) of an aircraft on the circle of radius R lies on
    the circle R_φ = √(R² + L²) and moves at V R_φ/R. The field steers φ onto that circle:
    w = V_φ · unit(direction·ê_t − ((ρ − R_φ)/λ) ê_r), ρ = ‖φ − c‖, λ = approach_m
    (default max(L, R/2)); ê_r radial, ê_t counter-clockwise tangent. The trailing aircraft then
    settles on radius R; steady turn rate V/R ≤ ω_max needs R ≥ V/ω_max.
    """
    cx, cy = float(np.asarray(centre_xy)[0]), float(np.asarray(centre_xy)[1])
    r_phi = math.hypot(radius_m, lookahead_m)
    v_phi = speed_mps * r_phi / radius_m
    lam = approach_m if approach_m is not None else max(lookahead_m, 0.5 * radius_m)
    fx = x + lookahead_m * math.cos(theta) - cx
    fy = y + lookahead_m * math.sin(theta) - cy
    rho = math.hypot(fx, fy)
    if rho < 1e-6:
        ex, ey = math.cos(theta), math.sin(theta)
    else:
        ex, ey = fx / rho, fy / rho
    g = (rho - r_phi) / lam
    vx = -direction * ey - g * ex
    vy = direction * ex - g * ey
    scale = v_phi / math.hypot(vx, vy)
    return vx * scale, vy * scale


def circle_clear_of_obstacles(
    centre_xy: ArrayLike, radius_m: float, obstacles_xy_r: ArrayLike, clearance_m: float
) -> bool:
    """True when every point of the orbit circle is ≥ R_o + clearance from each obstacle centre:
    the circle's distance to a point at D from its centre is |D − r|."""
    obs = np.asarray(obstacles_xy_r, dtype=float).reshape(-1, 3)
    c = np.asarray(centre_xy, dtype=float)
    d = np.hypot(obs[:, 0] - c[0], obs[:, 1] - c[1])
    return bool(np.all(np.abs(d - radius_m) >= obs[:, 2] + clearance_m))


def safe_loiter_radius(
    centre_xy: ArrayLike,
    radius_m: float,
    obstacles_xy_r: ArrayLike,
    clearance_m: float,
    min_radius_m: float,
    max_radius_m: float | None = None,
) -> float | None:
    """Orbit radius nearest to `radius_m` within [min_radius_m, max_radius_m] whose circle is clear
    (`circle_clear_of_obstacles`); None if none is. Each obstacle forbids the open interval
    (D − a, D + a), a = R_o + clearance; the answer is `radius_m` or an end of a merged interval."""
    c = np.asarray(centre_xy, dtype=float)
    obs = np.asarray(obstacles_xy_r, dtype=float).reshape(-1, 3)
    hi = math.inf if max_radius_m is None else float(max_radius_m)
    lo = float(min_radius_m)
    if lo > hi:
        return None
    d = np.hypot(obs[:, 0] - c[0], obs[:, 1] - c[1])
    a = obs[:, 2] + clearance_m
    intervals = sorted(zip((d - a).tolist(), (d + a).tolist(), strict=True))
    merged: list[list[float]] = []
    for left, right in intervals:
        if merged and left <= merged[-1][1]:
            merged[-1][1] = max(merged[-1][1], right)
        else:
            merged.append([left, right])
    candidates = [min(max(radius_m, lo), hi)]
    for left, right in merged:
        candidates.extend(v for v in (left, right) if lo <= v <= hi)
    feasible = [r for r in candidates if not any(lf < r < rt for lf, rt in merged)]
    if not feasible:
        return None
    return min(feasible, key=lambda r: (abs(r - radius_m), r))
