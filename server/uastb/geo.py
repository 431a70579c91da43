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
