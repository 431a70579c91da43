"""Coverage search: hex circle cover, obstacle adjustment, UAV assignment, tours, grid (§3)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import linear_sum_assignment
from scipy.spatial import ConvexHull, cKDTree

from uastb.autonomy.polygon import distance_to_boundary, points_in_polygon

# ---------------------------------------------------------------------- polygon helpers


def _project_into_hull(points: NDArray[np.float64], polygon: NDArray[np.float64]) -> NDArray:
    """Project points onto the polygon's convex hull (identity inside). Projection onto a convex
    set never increases the distance to points of that set, so coverage is kept (§3.2)."""
    hull = ConvexHull(polygon)
    verts = polygon[hull.vertices]
    inside = np.all(points @ hull.equations[:, :2].T + hull.equations[:, 2] <= 1e-9, axis=1)
    out = points.copy()
    if np.all(inside):
        return out
    q = points[~inside]
    ab = np.roll(verts, -1, axis=0) - verts
    aq = q[:, None, :] - verts[None]
    t = np.clip(np.einsum("kij,ij->ki", aq, ab) / np.einsum("ij,ij->i", ab, ab), 0.0, 1.0)
    foot = verts[None] + t[..., None] * ab[None]
    best = np.argmin(np.sum((foot - q[:, None, :]) ** 2, axis=-1), axis=1)
    out[~inside] = foot[np.arange(len(q)), best]
    return out


# ---------------------------------------------------------------------- hexagonal cover


def hex_cover_count(width_m: float, height_m: float, radius_m: float) -> int:
    """Closed-form count of the §3.2 lattice for a W×H rectangle, rows along W:
    N = ⌈n_r/2⌉·⌈W/(√3r)⌉ + ⌊n_r/2⌋·(⌊W/(√3r) + ½⌋ + 1)."""
    n_r = _row_count(height_m, radius_m)
    q = width_m / (math.sqrt(3.0) * radius_m)
    return math.ceil(n_r / 2) * math.ceil(q) + (n_r // 2) * (math.floor(q + 0.5) + 1)


def _row_count(height_m: float, radius_m: float) -> int:
    """n_r = 1 if H ≤ r, else ⌈(H − r)/(1.5r)⌉ + 1 (§3.2)."""
    if height_m <= radius_m:
        return 1
    return math.ceil((height_m - radius_m) / (1.5 * radius_m)) + 1


def hex_lattice(width_m: float, height_m: float, radius_m: float) -> NDArray[np.float64]:
    """§3.2 staggered rows covering [0, W]×[0, H]: pitch d = √3r, row spacing ≤ 1.5r spread
    from r/2 to H − r/2, even rows offset d/2; centres kept while their cell meets (0, W) and
    clamped into [0, W]. Returns (N, 2)."""
    d = math.sqrt(3.0) * radius_m
    n_r = _row_count(height_m, radius_m)
    if n_r == 1:
        ys = np.array([height_m / 2.0])
    else:
        ys = np.linspace(radius_m / 2.0, height_m - radius_m / 2.0, n_r)
    rows = []
    for k, y in enumerate(ys):
        offset = d / 2.0 if k % 2 == 0 else 0.0
        count = math.ceil((width_m + d / 2.0 - offset) / d)
        xs = np.clip(offset + d * np.arange(count), 0.0, width_m)
        rows.append(np.column_stack([xs, np.full(count, y)]))
    return np.vstack(rows)


def _cover_in_frame(poly: NDArray, radius_m: float, angle_rad: float, swap: bool) -> NDArray:
    """Lattice over the bounding box of `poly` rotated by −angle, rows along x (or y if swap),
    discs not meeting the polygon dropped, centres mapped back to the world frame."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    rot = np.array([[c, -s], [s, c]])
    local = poly @ rot  # world → local: R(−angle)
    lo, hi = local.min(axis=0), local.max(axis=0)
    w, h = hi - lo
    pts = hex_lattice(h, w, radius_m)[:, ::-1] if swap else hex_lattice(w, h, radius_m)
    world = (pts + lo) @ rot.T
    meets = points_in_polygon(world, poly) | (distance_to_boundary(world, poly) <= radius_m)
    return world[meets]


def principal_axis_rad(polygon_m: ArrayLike) -> float:
    """Angle (rad) of the polygon's major principal axis, from its area second moments."""
    p = np.asarray(polygon_m, dtype=float)
    q = np.roll(p, -1, axis=0)
    cross = p[:, 0] * q[:, 1] - q[:, 0] * p[:, 1]
    area = cross.sum() / 2.0
    cx = ((p[:, 0] + q[:, 0]) * cross).sum() / (6 * area)
    cy = ((p[:, 1] + q[:, 1]) * cross).sum() / (6 * area)
    x, y, xq, yq = p[:, 0] - cx, p[:, 1] - cy, q[:, 0] - cx, q[:, 1] - cy
    cr = x * yq - xq * y
    ixx = ((y * y + y * yq + yq * yq) * cr).sum() / 12
    iyy = ((x * x + x * xq + xq * xq) * cr).sum() / 12
    ixy = ((x * yq + 2 * x * y + 2 * xq * yq + xq * y) * cr).sum() / 24
    sign = 1.0 if area > 0 else -1.0  # clockwise vertex order flips every moment's sign
    return 0.5 * math.atan2(2 * ixy * sign, (iyy - ixx) * sign)


def circle_cover(
    polygon_m: ArrayLike, radius_m: float, principal_axis: bool = True
) -> NDArray[np.float64]:
    """Centres (k, 2) of discs of radius r that cover the polygon (§3.2).

    Tries the hex lattice over the bounding box with rows along x and along y (and, with
    `principal_axis`, in the frame of the polygon's principal axis), keeps the smallest set after
    dropping discs that miss the polygon, then projects centres into the polygon's convex hull
    (= the polygon when convex). Every point of the polygon lies within r of some centre.
    """
    poly = np.asarray(polygon_m, dtype=float)
    if radius_m <= 0.0:
        raise ValueError("radius_m must be positive")
    angles = [0.0]
    if principal_axis:
        a = principal_axis_rad(poly)
        if abs(math.remainder(a, math.pi / 2)) > 1e-6:
            angles.append(a)
    best = None
    for angle in angles:
        for swap in (False, True):
            cand = _cover_in_frame(poly, radius_m, angle, swap)
            if best is None or len(cand) < len(best):
                best = cand
    assert best is not None
    return _project_into_hull(best, poly)


# ---------------------------------------------------------------------- obstacles


def adjust_for_obstacles(
    centres: ArrayLike,
    obstacles_xy_r: ArrayLike,
    clearance_m: float,
    radius_m: float | None = None,
    passes: int = 3,
) -> NDArray[np.float64]:
    """§3.4: drop a centre whose whole sensing disc (radius_m, if given) lies inside an obstacle
    (‖c − o‖ + r ≤ R); move a centre closer than R + clearance to an obstacle radially out to
    distance R + clearance (a centre exactly at o moves east). Repeated `passes` times so a move
    out of one obstacle into another is corrected; returns the kept centres (k', 2)."""
    pts = np.asarray(centres, dtype=float).reshape(-1, 2).copy()
    obs = np.asarray(obstacles_xy_r, dtype=float).reshape(-1, 3)
    if len(obs) == 0 or len(pts) == 0:
        return pts
    if radius_m is not None:
        dist = np.linalg.norm(pts[:, None, :] - obs[None, :, :2], axis=-1)
        pts = pts[~np.any(dist + radius_m <= obs[None, :, 2], axis=1)]
    for _ in range(passes):
        moved = False
        for ox, oy, r_o in obs:
            vec = pts - (ox, oy)
            dist = np.hypot(vec[:, 0], vec[:, 1])
            near = dist < r_o + clearance_m - 1e-9
            if not np.any(near):
                continue
            moved = True
            safe = np.where(dist[near] > 1e-9, dist[near], 1.0)
            unit = np.where((dist[near] > 1e-9)[:, None], vec[near] / safe[:, None], (1.0, 0.0))
            pts[near] = (ox, oy) + unit * (r_o + clearance_m)
        if not moved:
            break
    return pts


# ---------------------------------------------------------------------- assignment


def assign_voronoi(centres: ArrayLike, uav_xy: ArrayLike) -> NDArray[np.intp]:
    """Seed §4.2: each centre goes to the nearest UAV (Voronoi cell) via a cKDTree; labels (k,)."""
    _, labels = cKDTree(np.asarray(uav_xy, dtype=float)).query(np.asarray(centres, dtype=float))
    return np.asarray(labels, dtype=np.intp)


def assign_balanced(centres: ArrayLike, uav_xy: ArrayLike) -> NDArray[np.intp]:
    """§3.5 capacity-limited nearest assignment: each UAV replicated ⌈k/M⌉ times as columns of the
    centre–UAV distance matrix, solved by linear_sum_assignment (minimum total distance)."""
    c = np.asarray(centres, dtype=float).reshape(-1, 2)
    u = np.asarray(uav_xy, dtype=float).reshape(-1, 2)
    if len(c) == 0:
        return np.zeros(0, dtype=np.intp)
    cap = math.ceil(len(c) / len(u))
    cost = np.linalg.norm(c[:, None, :] - u[None, :, :], axis=-1)
    rows, cols = linear_sum_assignment(np.repeat(cost, cap, axis=1))
    labels = np.empty(len(c), dtype=np.intp)
    labels[rows] = cols // cap
    return labels


# ---------------------------------------------------------------------- tours


def tour_length_m(start_xy: ArrayLike, centres: ArrayLike, order: ArrayLike) -> float:
    """Length (m) of the open path start → centres[order[0]] → … → centres[order[-1]]."""
    pts = np.vstack([np.asarray(start_xy, float).reshape(1, 2), np.asarray(centres, float)[order]])
    return float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1)))


def tour_nearest_unvisited(start_xy: ArrayLike, centres: ArrayLike) -> NDArray[np.intp]:
    """Seed §4.2 greedy order: from the start fly to the nearest centre, then repeatedly to the
    nearest unvisited one. Returns a permutation of range(k)."""
    c = np.asarray(centres, dtype=float).reshape(-1, 2)
    here = np.asarray(start_xy, dtype=float).reshape(2)
    left = np.ones(len(c), dtype=bool)
    order = np.empty(len(c), dtype=np.intp)
    for step in range(len(c)):
        d = np.where(left, np.sum((c - here) ** 2, axis=1), np.inf)
        nxt = int(np.argmin(d))
        order[step] = nxt
        left[nxt] = False
        here = c[nxt]
    return order


def improve_two_opt(
    start_xy: ArrayLike, centres: ArrayLike, order: ArrayLike, max_rounds: int = 50
) -> NDArray[np.intp]:
    """2-opt on the open path from a fixed start (§3.6): reverse order[i..j] whenever that
    shortens the path; stops when no reversal helps or after `max_rounds` sweeps."""
    c = np.asarray(centres, dtype=float).reshape(-1, 2)
    route = np.asarray(order, dtype=np.intp).copy()
    start = np.asarray(start_xy, dtype=float).reshape(1, 2)
    n = len(route)
    for _ in range(max_rounds):
        improved = False
        for i in range(n - 1):
            pts = np.vstack([start, c[route]])  # pts[k + 1] is route[k]
            a, b = pts[i], pts[i + 1]
            j = np.arange(i + 1, n)
            pj, pj1 = pts[j + 1], pts[np.minimum(j + 2, n)]
            tail = j + 1 < n
            old = np.linalg.norm(a - b) + np.where(tail, np.linalg.norm(pj - pj1, axis=1), 0.0)
            new = np.linalg.norm(pj - a, axis=1) + np.where(
                tail, np.linalg.norm(b - pj1, axis=1), 0.0
            )
            gain = old - new
            best = int(np.argmax(gain))
            if gain[best] > 1e-9:
                jj = j[best]
                route[i : jj + 1] = route[i : jj + 1][::-1]
                improved = True
        if not improved:
            break
    return route


# ---------------------------------------------------------------------- coverage grid


class CoverageGrid:
    """Square cells of `cell_m` over the polygon's bounding box; a cell counts when its centre is
    inside the polygon and is covered once it lies within a marked disc."""

    def __init__(self, polygon_m: ArrayLike, cell_m: float = 50.0) -> None:
        poly = np.asarray(polygon_m, dtype=float)
        lo, hi = poly.min(axis=0), poly.max(axis=0)
        nx, ny = (max(1, math.ceil(v)) for v in (hi - lo) / cell_m)
        self._cell = float(cell_m)
        self._x = lo[0] + (np.arange(nx) + 0.5) * cell_m
        self._y = lo[1] + (np.arange(ny) + 0.5) * cell_m
        gx, gy = np.meshgrid(self._x, self._y)
        inside = points_in_polygon(np.column_stack([gx.ravel(), gy.ravel()]), poly)
        self._inside = inside.reshape(ny, nx)
        self._covered = np.zeros_like(self._inside)
        self._n_inside = int(self._inside.sum())
        self._n_covered = 0

    def mark_discs(self, centres: ArrayLike, radius_m: float) -> int:
        """Mark inside cells whose centres are within radius_m of any centre (k, 2); only each
        disc's bounding-box window is touched. Returns the number of newly covered cells."""
        c = np.asarray(centres, dtype=float).reshape(-1, 2)
        x0, y0, h = self._x[0], self._y[0], self._cell
        nx, ny = len(self._x), len(self._y)
        added = 0
        r2 = radius_m * radius_m
        for cx, cy in c.tolist():
            i0 = max(0, math.ceil((cx - radius_m - x0) / h))
            i1 = min(nx, math.floor((cx + radius_m - x0) / h) + 1)
            j0 = max(0, math.ceil((cy - radius_m - y0) / h))
            j1 = min(ny, math.floor((cy + radius_m - y0) / h) + 1)
            if i0 >= i1 or j0 >= j1:
                continue
            dx = self._x[i0:i1] - cx
            dy = self._y[j0:j1] - cy
            hit = (dy[:, None] ** 2 + dx[None, :] ** 2) <= r2
            win = self._covered[j0:j1, i0:i1]
            new = hit & ~win & self._inside[j0:j1, i0:i1]
            win |= new
            added += int(new.sum())
        self._n_covered += added
        return added

    @property
    def fraction(self) -> float:
        """Covered share of the inside cells (0 when the polygon holds no cell centre)."""
        return self._n_covered / self._n_inside if self._n_inside else 0.0

    @property
    def cell_m(self) -> float:
        return self._cell

    @property
    def inside_grid(self) -> NDArray[np.bool_]:
        """(ny, nx) cells whose centres are inside the polygon (row j ↔ y, column i ↔ x)."""
        return self._inside.copy()

    @property
    def covered_grid(self) -> NDArray[np.bool_]:
        """(ny, nx) covered inside cells."""
        return self._covered.copy()

    @property
    def cells_xy(self) -> NDArray[np.float64]:
        """Centres (K, 2) of the inside cells, row-major (y then x)."""
        gx, gy = np.meshgrid(self._x, self._y)
        return np.column_stack([gx[self._inside], gy[self._inside]])

    @property
    def covered_mask(self) -> NDArray[np.bool_]:
        """(K,) covered flags aligned with `cells_xy`."""
        return self._covered[self._inside]
