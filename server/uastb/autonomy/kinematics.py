"""Unicycle UAV kinematics (seed eq. 1), speed/turn-rate limits and look-ahead linearisation."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

G_MPS2 = 9.80665


@dataclass(frozen=True)
class UavLimits:
    """Airspeed range, turn-rate limit and cruise speed of one fixed-wing UAV (algorithms §6)."""

    v_min_mps: float = 22.0
    v_max_mps: float = 40.0
    omega_max_rps: float = 0.189
    cruise_mps: float = 30.0

    @classmethod
    def from_bank(
        cls, cruise_mps: float, v_min_mps: float, v_max_mps: float, bank_max_deg: float
    ) -> UavLimits:
        """Coordinated-turn rate limit ω_max = g·tan(φ_max)/V at cruise (algorithms §6), rad/s."""
        omega = G_MPS2 * math.tan(math.radians(bank_max_deg)) / cruise_mps
        return cls(v_min_mps, v_max_mps, omega, cruise_mps)

    @property
    def min_turn_radius_m(self) -> float:
        """R_min = V_cruise / ω_max in metres."""
        return self.cruise_mps / self.omega_max_rps


def _out(a: np.ndarray) -> float | np.ndarray:
    return float(a) if a.ndim == 0 else a


def wrap_angle(a: ArrayLike) -> float | np.ndarray:
    """Wrap an angle (rad) to (−π, π]."""
    if isinstance(a, float | int):  # scalar fast path, same formula
        return float(a) - 2.0 * math.pi * math.ceil((float(a) - math.pi) / (2.0 * math.pi))
    arr = np.asarray(a, dtype=float)
    return _out(arr - 2.0 * np.pi * np.ceil((arr - np.pi) / (2.0 * np.pi)))


def integrate_unicycle(
    x: ArrayLike, y: ArrayLike, theta: ArrayLike, v1: ArrayLike, v2: ArrayLike, dt: float
) -> tuple[float | np.ndarray, float | np.ndarray, float | np.ndarray]:
    """Exact arc of eq. (1) (ẋ = v1 cos θ, ẏ = v1 sin θ, θ̇ = v2) for constant inputs over dt.

    x⁺ = x + (v1/v2)(sin θ⁺ − sin θ), y⁺ = y − (v1/v2)(cos θ⁺ − cos θ), θ⁺ = θ + v2·dt
    (algorithms §2.5 step 7), evaluated in the cancellation-free form
    p⁺ = p + v1·dt·sinc(v2·dt/2)·[cos θ_m, sin θ_m] with θ_m = θ + v2·dt/2; for |v2| → 0 this is
    (midpoint) Euler, so no branch is needed. Metres, m/s, rad, rad/s, s. Vectorised over arrays
    (all UAVs at once); θ⁺ is wrapped to (−π, π].
    """
    x, y, th, v1, v2 = (np.asarray(a, dtype=float) for a in (x, y, theta, v1, v2))
    half = 0.5 * v2 * dt
    th_mid = th + half
    step = v1 * dt * np.sinc(half / np.pi)
    x_new, y_new = x + step * np.cos(th_mid), y + step * np.sin(th_mid)
    return _out(x_new), _out(y_new), wrap_angle(th + v2 * dt)


def saturate(
    v1: ArrayLike, v2: ArrayLike, limits: UavLimits
) -> tuple[float | np.ndarray, float | np.ndarray]:
    """Clip v1 to [v_min, v_max] (m/s) and v2 to [−ω_max, ω_max] (rad/s)."""
    if isinstance(v1, float | int) and isinstance(v2, float | int):  # scalar fast path
        w = limits.omega_max_rps
        return (
            float(min(max(v1, limits.v_min_mps), limits.v_max_mps)),
            float(min(max(v2, -w), w)),
        )
    v1c = np.clip(np.asarray(v1, dtype=float), limits.v_min_mps, limits.v_max_mps)
    v2c = np.clip(np.asarray(v2, dtype=float), -limits.omega_max_rps, limits.omega_max_rps)
    return _out(v1c), _out(v2c)


def lookahead_point(
    x: ArrayLike, y: ArrayLike, theta: ArrayLike, lookahead_m: float
) -> tuple[float | np.ndarray, float | np.ndarray]:
    """Hand position φ = p + L·[cos θ, sin θ] (algorithms §2.1, seed §3.2), metres."""
    th = np.asarray(theta, dtype=float)
    px = np.asarray(x, dtype=float) + lookahead_m * np.cos(th)
    py = np.asarray(y, dtype=float) + lookahead_m * np.sin(th)
    return _out(px), _out(py)


def lookahead_controls(
    wx: ArrayLike, wy: ArrayLike, theta: ArrayLike, lookahead_m: float
) -> tuple[float | np.ndarray, float | np.ndarray]:
    """[v1, v2] = M(θ)⁻¹·w: v1 = wx cos θ + wy sin θ, v2 = (−wx sin θ + wy cos θ)/L (§2.1)."""
    th = np.asarray(theta, dtype=float)
    c, s = np.cos(th), np.sin(th)
    wx, wy = np.asarray(wx, dtype=float), np.asarray(wy, dtype=float)
    return _out(wx * c + wy * s), _out((-wx * s + wy * c) / lookahead_m)


def lookahead_velocity(
    v1: ArrayLike, v2: ArrayLike, theta: ArrayLike, lookahead_m: float
) -> tuple[float | np.ndarray, float | np.ndarray]:
    """φ̇ = M(θ)·[v1, v2], M = [[cos θ, −L sin θ], [sin θ, L cos θ]] (algorithms §2.1), m/s."""
    th = np.asarray(theta, dtype=float)
    c, s = np.cos(th), np.sin(th)
    v1, v2 = np.asarray(v1, dtype=float), np.asarray(v2, dtype=float)
    return _out(v1 * c - lookahead_m * v2 * s), _out(v1 * s + lookahead_m * v2 * c)
