"""WGS-84 geodetic ↔ local ENU metres about a scenario origin, and the bearing ↔ θ conversion."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import pymap3d

ArrayLike = float | npt.ArrayLike


@dataclass(frozen=True)
class LocalFrame:
    """East-north-up tangent plane at (lon0_deg, lat0_deg, alt0_m) on the WGS-84 ellipsoid.

    x = east, y = north, metres (algorithms.md §5.1; exact ENU via pymap3d instead of the flat
    N·cosφ₀·Δλ, M·Δφ approximation, which differs by ≤ 3.1 m at the Kabul corners).
    """

    lon0_deg: float
    lat0_deg: float
    alt0_m: float = 0.0

    @classmethod
    def centred_on(cls, lonlat_deg: npt.ArrayLike, alt0_m: float = 0.0) -> LocalFrame:
        """Frame at the arithmetic mean of points given as rows (lon_deg, lat_deg)."""
        pts = np.asarray(lonlat_deg, dtype=float).reshape(-1, 2)
        if pts.shape[0] == 0:
            raise ValueError("centred_on needs at least one point")
        lon0, lat0 = pts.mean(axis=0)
        return cls(float(lon0), float(lat0), alt0_m)

    def to_local3(
        self, lon_deg: ArrayLike, lat_deg: ArrayLike, alt_m: ArrayLike | None = None
    ) -> tuple[ArrayLike, ArrayLike, ArrayLike]:
        """Geodetic (deg, deg, m) → (east_m, north_m, up_m); alt defaults to the frame altitude."""
        alt = self.alt0_m if alt_m is None else alt_m
        e, n, u = pymap3d.geodetic2enu(
            _arr(lat_deg), _arr(lon_deg), _arr(alt), self.lat0_deg, self.lon0_deg, self.alt0_m
        )
        return _out(e), _out(n), _out(u)

    def to_local(
        self, lon_deg: ArrayLike, lat_deg: ArrayLike, alt_m: ArrayLike | None = None
    ) -> tuple[ArrayLike, ArrayLike]:
        """Geodetic → (east_m, north_m); the up component is dropped (2-D sim)."""
        e, n, _ = self.to_local3(lon_deg, lat_deg, alt_m)
        return e, n

    def to_geodetic3(
        self, east_m: ArrayLike, north_m: ArrayLike, up_m: ArrayLike = 0.0
    ) -> tuple[ArrayLike, ArrayLike, ArrayLike]:
        """Local ENU (m) → (lon_deg, lat_deg, alt_m)."""
        lat, lon, alt = pymap3d.enu2geodetic(
            _arr(east_m), _arr(north_m), _arr(up_m), self.lat0_deg, self.lon0_deg, self.alt0_m
        )
        return _out(lon), _out(lat), _out(alt)

    def to_geodetic(
        self, east_m: ArrayLike, north_m: ArrayLike, up_m: ArrayLike = 0.0
    ) -> tuple[ArrayLike, ArrayLike]:
        """Local (east_m, north_m) → (lon_deg, lat_deg) of the point at height alt0_m + up_m.

        Exact inverse of `to_local` (which drops the ENU up component): the ENU up u is solved by
        fixed-point iteration u ← u − (h(u) − h_target), starting from u = up_m − (e² + n²)/(2R),
        R = 6371 km; the contraction factor is ≈ 1 − cos(d/R) (< 1e-4 within 100 km).
        """
        e, n = _arr(east_m), _arr(north_m)
        target = self.alt0_m + _arr(up_m)
        u = _arr(up_m) - (e**2 + n**2) / (2.0 * _EARTH_RADIUS_M)
        for _ in range(_UP_ITERATIONS):
            lon, lat, alt = self.to_geodetic3(e, n, u)
            u = u - (_arr(alt) - target)
        lon, lat, _ = self.to_geodetic3(e, n, u)
        return lon, lat


_EARTH_RADIUS_M = 6_371_000.0
_UP_ITERATIONS = 2


class FastLocalMap:
    """Fast scalar local ↔ geodetic mapping of a LocalFrame within ``radius_m`` of its origin.

    ``LocalFrame.to_local``/``to_geodetic`` (pymap3d, exact, iterative inverse) cost
    ~0.1–0.5 ms per scalar call; the wire adapters convert every position of every message.
    This map fits 2-D polynomials of degree ``degree`` in normalised coordinates to the exact
    mapping on a
    grid once (pymap3d stays the truth) and evaluates them in microseconds. The fit is checked
    on an offset grid; if its worst error exceeds ``tolerance_m`` construction raises.
    """

    def __init__(
        self,
        frame: LocalFrame,
        radius_m: float = 60_000.0,
        degree: int = 5,
        tolerance_m: float = 1e-3,
    ) -> None:
        self.frame, self.radius_m, self.degree = frame, radius_m, degree
        g = np.linspace(-1.0, 1.0, 3 * degree)
        u, v = (a.ravel() for a in np.meshgrid(g, g))
        lon, lat = frame.to_geodetic(u * radius_m, v * radius_m)
        self._dlon0 = float(np.ptp(lon)) / 2 or 1.0
        self._dlat0 = float(np.ptp(lat)) / 2 or 1.0
        a, b = self._norm_geo(lon, lat)
        vand_local = np.polynomial.polynomial.polyvander2d(u, v, (degree, degree))
        vand_geo = np.polynomial.polynomial.polyvander2d(a, b, (degree, degree))
        self._c_lon = np.linalg.lstsq(vand_local, lon - frame.lon0_deg, rcond=None)[0]
        self._c_lat = np.linalg.lstsq(vand_local, lat - frame.lat0_deg, rcond=None)[0]
        self._c_e = np.linalg.lstsq(vand_geo, u, rcond=None)[0]
        self._c_n = np.linalg.lstsq(vand_geo, v, rcond=None)[0]
        self._check(tolerance_m)

    def _norm_geo(self, lon, lat):
        return (
            (np.asarray(lon) - self.frame.lon0_deg) / self._dlon0,
            (np.asarray(lat) - self.frame.lat0_deg) / self._dlat0,
        )

    def _eval(self, coef: np.ndarray, a, b):
        c = coef.reshape(self.degree + 1, self.degree + 1)
        if np.ndim(a) == 0 and np.ndim(b) == 0:  # scalar fast path: Horner in both variables
            a, b = float(a), float(b)
            total = 0.0
            for row in c[::-1].tolist():
                inner = 0.0
                for coef_ij in row[::-1]:
                    inner = inner * b + coef_ij
                total = total * a + inner
            return total
        return np.polynomial.polynomial.polyval2d(a, b, c)

    def to_geodetic(self, east_m: ArrayLike, north_m: ArrayLike) -> tuple[ArrayLike, ArrayLike]:
        """(east_m, north_m) → (lon_deg, lat_deg), as LocalFrame.to_geodetic."""
        if isinstance(east_m, float | int) and isinstance(north_m, float | int):  # one point
            u, v = east_m / self.radius_m, north_m / self.radius_m
            if abs(u) > 1.0 or abs(v) > 1.0:
                return self.frame.to_geodetic(east_m, north_m)  # outside the fit: exact
            return (
                self.frame.lon0_deg + self._eval(self._c_lon, u, v),
                self.frame.lat0_deg + self._eval(self._c_lat, u, v),
            )
        u, v = _arr(east_m) / self.radius_m, _arr(north_m) / self.radius_m
        if np.max(np.abs(u), initial=0.0) > 1.0 or np.max(np.abs(v), initial=0.0) > 1.0:
            return self.frame.to_geodetic(east_m, north_m)  # outside the fit: exact
        lon = self.frame.lon0_deg + self._eval(self._c_lon, u, v)
        lat = self.frame.lat0_deg + self._eval(self._c_lat, u, v)
        return _out(lon), _out(lat)

    def to_local(self, lon_deg: ArrayLike, lat_deg: ArrayLike) -> tuple[ArrayLike, ArrayLike]:
        """(lon_deg, lat_deg) → (east_m, north_m), as LocalFrame.to_local at the frame height."""
        if isinstance(lon_deg, float | int) and isinstance(lat_deg, float | int):  # one point
            a = (lon_deg - self.frame.lon0_deg) / self._dlon0
            b = (lat_deg - self.frame.lat0_deg) / self._dlat0
            if abs(a) > 1.0 or abs(b) > 1.0:
                return self.frame.to_local(lon_deg, lat_deg)  # outside the fit: exact
            return (
                self._eval(self._c_e, a, b) * self.radius_m,
                self._eval(self._c_n, a, b) * self.radius_m,
            )
        a, b = self._norm_geo(lon_deg, lat_deg)
        if np.max(np.abs(a), initial=0.0) > 1.0 or np.max(np.abs(b), initial=0.0) > 1.0:
            return self.frame.to_local(lon_deg, lat_deg)  # outside the fit: exact
        return _out(self._eval(self._c_e, a, b) * self.radius_m), _out(
            self._eval(self._c_n, a, b) * self.radius_m
        )

    def _check(self, tolerance_m: float) -> None:
        g = np.linspace(-0.97, 0.97, 3 * self.degree + 1) * self.radius_m
        e, n = (a.ravel() for a in np.meshgrid(g, g))
        lon, lat = self.frame.to_geodetic(e, n)
        lon_f, lat_f = self.to_geodetic(e, n)
        e_f, n_f = self.to_local(lon, lat)
        m_per_deg = 111_320.0
        err_geo = np.hypot(
            (lon_f - lon) * m_per_deg * np.cos(np.radians(lat)), (lat_f - lat) * m_per_deg
        ).max()
        err_loc = np.hypot(e_f - e, n_f - n).max()
        self.max_error_m = float(max(err_geo, err_loc))
        if self.max_error_m > tolerance_m:
            raise ValueError(
                f"polynomial map error {self.max_error_m:.2e} m exceeds {tolerance_m} m; "
                "use a higher degree or a smaller radius"
            )


def bearing_deg_to_theta_rad(bearing_deg: ArrayLike) -> ArrayLike:
    """Bearing ψ (deg, clockwise from north) → θ = π/2 − ψ (rad, CCW from east) in (−π, π]."""
    theta = np.pi / 2 - np.deg2rad(np.asarray(bearing_deg, dtype=float))
    wrapped = np.pi - np.mod(np.pi - theta, 2 * np.pi)
    return _out(wrapped)


def theta_rad_to_bearing_deg(theta_rad: ArrayLike) -> ArrayLike:
    """θ (rad, CCW from east) → bearing ψ = 90° − θ in degrees, in [0, 360)."""
    bearing = np.mod(90.0 - np.rad2deg(np.asarray(theta_rad, dtype=float)), 360.0)
    bearing = np.where(bearing >= 360.0, 0.0, bearing)  # guard fmod rounding up to 360
    return _out(bearing)


def _arr(x: ArrayLike) -> np.ndarray:
    return np.asarray(x, dtype=float)


def _out(x: ArrayLike) -> ArrayLike:
    """Return a Python float for 0-d results, an ndarray otherwise."""
    a = np.asarray(x, dtype=float)
    return float(a) if a.ndim == 0 else a
