"""Plane polygon maths, one copy for every layer: the coverage search (autonomy.coverage), the
route checks (scenario.routes), the search-area validation (scenario.schema) and the GCS
picture (views.picture). Points are ``(k, 2)`` and a polygon ``(n, 2)`` of vertices in order
(not repeated at the end), in any one unit (local metres, or degrees). Arguments run points
first, polygon second."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray


def points_in_polygon(points: ArrayLike, polygon: ArrayLike) -> NDArray[np.bool_]:
    """Even–odd ray-casting test, vectorised over points (k, 2) for a simple polygon (n, 2):
    (k,) bool, True where a point lies inside."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    poly = np.asarray(polygon, dtype=float)
    x, y = pts[:, 0:1], pts[:, 1:2]
    x0, y0 = poly[:, 0], poly[:, 1]
    x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
    straddle = (y0 > y) != (y1 > y)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        x_cross = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
    return np.logical_xor.reduce(straddle & (x < x_cross), axis=1)


def distance_to_boundary(points: ArrayLike, polygon: ArrayLike) -> NDArray[np.float64]:
    """Euclidean distance from points (k, 2) to the nearest of the polygon's edges: (k,)."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    a = np.asarray(polygon, dtype=float)
    ab = np.roll(a, -1, axis=0) - a
    ap = pts[:, None, :] - a[None, :, :]
    t = np.clip(np.einsum("kij,ij->ki", ap, ab) / np.einsum("ij,ij->i", ab, ab), 0.0, 1.0)
    d = ap - t[..., None] * ab[None]
    return np.sqrt(np.min(np.einsum("kij,kij->ki", d, d), axis=1))


def signed_area(polygon: ArrayLike) -> float:
    """Shoelace formula: the area enclosed (units squared), positive for counter-clockwise
    vertices, negative for clockwise."""
    p = np.asarray(polygon, dtype=float).reshape(-1, 2)
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))
