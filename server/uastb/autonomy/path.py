"""Arc-length-parameterised reference path through waypoints, with its Frenet frame (§4)."""

from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import CubicSpline
from scipy.spatial import cKDTree

_KNOT_EXPONENT = {"centripetal": 0.5, "chord": 1.0, "uniform": 0.0}
_GL_T, _GL_W = np.polynomial.legendre.leggauss(8)
_GL3_T, _GL3_W = np.polynomial.legendre.leggauss(3)
_TABLE_SUBINTERVALS = 4096  # total Gauss–Legendre sub-intervals of the arc-length table (§4 step 3)


@dataclass(frozen=True, slots=True)
class PathFrame:
    """Frenet frame at arc length s: position p (m), unit tangent T, left normal N, curvature kappa
    (1/m, + for a left turn). Scalar s gives (2,) arrays and a float; array s adds leading axes."""

    p: NDArray[np.float64]
    T: NDArray[np.float64]
    N: NDArray[np.float64]
    kappa: float | NDArray[np.float64]


class ReferencePath:
    """Planar C² path P(s), s in metres of arc length; immutable after construction.

    Internally a piecewise cubic P(u) in a knot parameter u (PPoly form, coefficients of
    (u − u_i)³ … (u − u_i)⁰), an (s, u) table from 8-point Gauss–Legendre quadrature of |P′(u)|,
    and the inverse u(s) by linear interpolation plus one Newton step (§4 steps 1–4).
    """

    def __init__(
        self,
        breaks: NDArray[np.float64],
        coeffs: NDArray[np.float64],
        closed: bool,
        route_start_s: float,
    ) -> None:
        """Use `from_waypoints`; `coeffs` is (4, pieces, 2) over `breaks` (pieces + 1,)."""
        self._x = np.asarray(breaks, dtype=float)
        self._c = np.asarray(coeffs, dtype=float)
        self._closed = bool(closed)
        self._route_start_s = float(route_start_s)
        self._build_table()
        self._py_breaks = self._x.tolist()
        self._py_coeffs = [
            tuple(self._c[:, k, :].T.ravel().tolist()) for k in range(self._c.shape[1])
        ]
        self._py_s = self._s_tab.tolist()
        self._py_u = self._u_tab.tolist()
        self._tree = cKDTree(self._node_xy)

    def __reduce__(self):
        """Pickled as its defining spline (breaks, coefficients): the arc-length table and the
        k-d tree are derived from it and rebuilt identically on loading (checkpoints stay small)."""
        return (type(self), (self._x, self._c, self._closed, self._route_start_s))

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_waypoints(
        cls,
        points_m: ArrayLike,
        closed: bool = False,
        knots: str = "centripetal",
        lead_in_m: float = 0.0,
    ) -> ReferencePath:
        """Path through `points_m` (n, 2) in order (§4).

        Knots u_{i+1} = u_i + ‖P_{i+1} − P_i‖^e with e = 0.5 ("centripetal"), 1 ("chord") or
        0 ("uniform"). Open: natural cubic spline (n == 2: straight line). Closed: periodic
        spline through the points and back to the first (n ≥ 3; a repeated last point is
        ignored). `lead_in_m` > 0 prepends a straight segment of that length along the initial
        tangent ending at the first waypoint; s = 0 is then the start of the lead-in.
        """
        pts = np.asarray(points_m, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 2:
            raise ValueError("points_m must have shape (n, 2)")
        if closed and len(pts) > 1 and np.allclose(pts[0], pts[-1]):
            pts = pts[:-1]
        if closed:
            pts = np.vstack([pts, pts[:1]])
        if len(pts) < (4 if closed else 2):
            raise ValueError("need at least 2 waypoints (3 distinct ones for a closed path)")
        if knots not in _KNOT_EXPONENT:
            raise ValueError(f"knots must be one of {sorted(_KNOT_EXPONENT)}")
        chords = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        if np.any(chords <= 1e-9):
            raise ValueError("consecutive waypoints must be distinct")
        if lead_in_m < 0.0:
            raise ValueError("lead_in_m must be >= 0")
        u = np.concatenate([[0.0], np.cumsum(chords ** _KNOT_EXPONENT[knots])])
        if len(pts) == 2:
            breaks = u
            coeffs = np.zeros((4, 1, 2))
            coeffs[2, 0] = (pts[1] - pts[0]) / u[1]
            coeffs[3, 0] = pts[0]
        else:
            spline = CubicSpline(u, pts, axis=0, bc_type="periodic" if closed else "natural")
            breaks, coeffs = np.asarray(spline.x), np.asarray(spline.c)
        if lead_in_m > 0.0:
            breaks, coeffs = _prepend_lead_in(breaks, coeffs, float(lead_in_m))
        return cls(breaks, coeffs, closed, float(lead_in_m))

    def _build_table(self) -> None:
        """Arc-length table s(u) on m sub-intervals per piece, 8-point Gauss–Legendre (§4.3)."""
        pieces = self._c.shape[1]
        m = max(8, math.ceil(_TABLE_SUBINTERVALS / pieces))
        frac = np.arange(m) / m
        width = np.diff(self._x)
        left = (self._x[:-1, None] + width[:, None] * frac[None, :]).ravel()
        u_tab = np.concatenate([left, self._x[-1:]])
        half = 0.5 * np.diff(u_tab)
        mid = 0.5 * (u_tab[:-1] + u_tab[1:])
        piece = np.repeat(np.arange(pieces), m)
        uq = mid[:, None] + half[:, None] * _GL_T[None, :]
        d1 = self._deriv(piece[:, None], uq - self._x[piece][:, None], 1)
        ds = half * (np.linalg.norm(d1, axis=-1) @ _GL_W)
        self._m = m
        self._u_tab = u_tab
        self._s_tab = np.concatenate([[0.0], np.cumsum(ds)])
        self._length = float(self._s_tab[-1])
        node_piece = np.minimum(np.arange(len(u_tab)) // m, pieces - 1)
        self._node_xy = self._deriv(node_piece, u_tab - self._x[node_piece], 0)

    # ------------------------------------------------------------------ properties
    @property
    def length_m(self) -> float:
        """Total arc length including any lead-in (m)."""
        return self._length

    @property
    def route_length_m(self) -> float:
        """Arc length of the waypoint part (the loop length for a closed path), m."""
        return self._length - self._route_start_s

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def route_start_s(self) -> float:
        """Arc length at the first waypoint (= lead_in_m)."""
        return self._route_start_s

    # ------------------------------------------------------------------ evaluation core
    def _deriv(self, piece: NDArray, du: NDArray, order: int) -> NDArray[np.float64]:
        """P^(order)(u) for pieces `piece` at local offsets `du` (vectorised, order 0–2)."""
        c = self._c[:, piece, :]
        dd = du[..., None]
        if order == 0:
            return ((c[0] * dd + c[1]) * dd + c[2]) * dd + c[3]
        if order == 1:
            return (3.0 * c[0] * dd + 2.0 * c[1]) * dd + c[2]
        return 6.0 * c[0] * dd + 2.0 * c[1]

    def _wrap(self, s: NDArray[np.float64]) -> NDArray[np.float64]:
        """Clamp s to [0, L] (open) or wrap it onto the loop (closed; s below a lead-in clamps)."""
        if not self._closed:
            return np.clip(s, 0.0, self._length)
        s0 = self._route_start_s
        loop = self._length - s0
        wrapped = s0 + np.mod(s - s0, loop)
        return wrapped if s0 == 0.0 else np.where(s >= s0, wrapped, np.maximum(s, 0.0))

    def _locate(self, s: ArrayLike) -> tuple[NDArray, NDArray]:
        """(piece, du) for arc lengths s: u = interp(s) then one Newton step (§4 step 4)."""
        s = self._wrap(np.asarray(s, dtype=float))
        n_int = len(self._s_tab) - 1
        k = np.clip(np.searchsorted(self._s_tab, s, side="right") - 1, 0, n_int - 1)
        u = np.interp(s, self._s_tab, self._u_tab)
        piece = np.minimum(k // self._m, self._c.shape[1] - 1)
        u0 = self._u_tab[k]
        half = 0.5 * (u - u0)
        uq = (u0 + half)[..., None] + half[..., None] * _GL3_T
        sp = np.linalg.norm(
            self._deriv(piece[..., None], uq - self._x[piece][..., None], 1), axis=-1
        )
        s_u = self._s_tab[k] + half * (sp @ _GL3_W)
        speed = np.linalg.norm(self._deriv(piece, u - self._x[piece], 1), axis=-1)
        u = np.clip(u - (s_u - s) / speed, self._u_tab[k], self._u_tab[k + 1])
        return piece, u - self._x[piece]

    def position(self, s: ArrayLike) -> NDArray[np.float64]:
        """P(s), shape (…, 2), m."""
        piece, du = self._locate(s)
        return self._deriv(piece, du, 0)

    def tangent(self, s: ArrayLike) -> NDArray[np.float64]:
        """Unit tangent T = P′/|P′| (§4 step 6), shape (…, 2)."""
        piece, du = self._locate(s)
        d1 = self._deriv(piece, du, 1)
        return d1 / np.linalg.norm(d1, axis=-1, keepdims=True)

    def normal(self, s: ArrayLike) -> NDArray[np.float64]:
        """Left normal N = [−T_y, T_x], shape (…, 2)."""
        t = self.tangent(s)
        return np.stack([-t[..., 1], t[..., 0]], axis=-1)

    def curvature(self, s: ArrayLike) -> NDArray[np.float64]:
        """Signed curvature κ = (x′y″ − y′x″)/|P′|³ (1/m, + left), shape (…)."""
        piece, du = self._locate(s)
        return _kappa(self._deriv(piece, du, 1), self._deriv(piece, du, 2))

    def frame(self, s: ArrayLike) -> PathFrame:
        """P, T, N and κ in one evaluation; scalar s takes a fast pure-float path."""
        if np.ndim(s) == 0:
            return self._frame_scalar(float(s))
        piece, du = self._locate(s)
        p = self._deriv(piece, du, 0)
        d1 = self._deriv(piece, du, 1)
        d2 = self._deriv(piece, du, 2)
        t = d1 / np.linalg.norm(d1, axis=-1, keepdims=True)
        n = np.stack([-t[..., 1], t[..., 0]], axis=-1)
        return PathFrame(p, t, n, _kappa(d1, d2))

    def _frame_scalar(self, s: float) -> PathFrame:
        """Scalar `frame` with Python floats (same maths as `_locate` + `frame`)."""
        big = self._length
        if not self._closed:
            s = min(max(s, 0.0), big)
        elif s >= self._route_start_s or self._route_start_s == 0.0:
            s0 = self._route_start_s
            s = s0 + (s - s0) % (big - s0)
        else:
            s = max(s, 0.0)
        s_tab, u_tab = self._py_s, self._py_u
        k = min(max(bisect_right(s_tab, s) - 1, 0), len(s_tab) - 2)
        sk, uk, uk1 = s_tab[k], u_tab[k], u_tab[k + 1]
        u = uk + (s - sk) / (s_tab[k + 1] - sk) * (uk1 - uk)
        piece = min(k // self._m, len(self._py_coeffs) - 1)
        a0, a1, a2, a3, b0, b1, b2, b3 = self._py_coeffs[piece]
        xb = self._py_breaks[piece]
        half = 0.5 * (u - uk)
        acc = 0.0
        for tq, wq in zip(_GL3_T_PY, _GL3_W_PY, strict=True):
            d = uk + half * (1.0 + tq) - xb
            acc += wq * math.hypot((3 * a0 * d + 2 * a1) * d + a2, (3 * b0 * d + 2 * b1) * d + b2)
        d = u - xb
        speed = math.hypot((3 * a0 * d + 2 * a1) * d + a2, (3 * b0 * d + 2 * b1) * d + b2)
        u = min(max(u - (sk + half * acc - s) / speed, uk), uk1)
        d = u - xb
        px = ((a0 * d + a1) * d + a2) * d + a3
        py = ((b0 * d + b1) * d + b2) * d + b3
        dx = (3 * a0 * d + 2 * a1) * d + a2
        dy = (3 * b0 * d + 2 * b1) * d + b2
        ddx = 6 * a0 * d + 2 * a1
        ddy = 6 * b0 * d + 2 * b1
        sp = math.hypot(dx, dy)
        tx, ty = dx / sp, dy / sp
        kappa = (dx * ddy - dy * ddx) / (sp * sp * sp)
        return PathFrame(np.array((px, py)), np.array((tx, ty)), np.array((-ty, tx)), kappa)

    # ------------------------------------------------------------------ queries
    def project(self, point_m: ArrayLike, iterations: int = 4) -> float | NDArray[np.float64]:
        """Arc length of the nearest path point to `point_m` (…, 2): nearest table node, then
        Newton on f(s) = ½|P(s) − q|² with f′ = (P − q)·T, f″ = 1 + κ (P − q)·N."""
        q = np.asarray(point_m, dtype=float)
        flat = q.reshape(-1, 2)
        _, idx = self._tree.query(flat)
        s = self._s_tab[idx]
        for _ in range(iterations):
            fr = self.frame(s)
            diff = fr.p - flat
            g = np.einsum("ij,ij->i", diff, fr.T)
            h = 1.0 + fr.kappa * np.einsum("ij,ij->i", diff, fr.N)
            s = self._wrap(s - g / np.where(h > 0.1, h, 1.0))
        return float(s[0]) if q.ndim == 1 else s.reshape(q.shape[:-1])

    def sample(self, ds_m: float) -> NDArray[np.float64]:
        """Points at (near-)uniform arc-length spacing ≤ ds_m, (k, 2); both ends for an open path,
        one lap without the repeated end point for a closed one."""
        if ds_m <= 0.0:
            raise ValueError("ds_m must be positive")
        n = max(1, math.ceil(self._length / ds_m))
        s = np.linspace(0.0, self._length, n + 1)
        return self.position(s[:-1] if self._closed else s)

    def min_radius_m(self) -> float:
        """Minimum radius of curvature 1/max|κ| over the table nodes (inf for a straight path)."""
        kmax = float(np.max(np.abs(self.curvature(self._s_tab))))
        return math.inf if kmax < 1e-12 else 1.0 / kmax


_GL3_T_PY = tuple(float(v) for v in _GL3_T)
_GL3_W_PY = tuple(float(v) for v in _GL3_W)


def _kappa(d1: NDArray[np.float64], d2: NDArray[np.float64]) -> NDArray[np.float64]:
    """Signed curvature (x′y″ − y′x″)/|P′|³ from parametric derivatives (§4 step 6)."""
    cross = d1[..., 0] * d2[..., 1] - d1[..., 1] * d2[..., 0]
    return cross / np.linalg.norm(d1, axis=-1) ** 3


def _prepend_lead_in(
    breaks: NDArray[np.float64], coeffs: NDArray[np.float64], lead_in_m: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Add a linear piece of length lead_in_m ending at P(u₀) with the same parameter speed."""
    p0 = coeffs[3, 0]
    d0 = coeffs[2, 0]
    speed0 = float(np.linalg.norm(d0))
    piece = np.zeros((4, 1, 2))
    piece[2, 0] = d0
    piece[3, 0] = p0 - d0 / speed0 * lead_in_m
    new_breaks = np.concatenate([[breaks[0] - lead_in_m / speed0], breaks])
    return new_breaks, np.concatenate([piece, coeffs], axis=1)
