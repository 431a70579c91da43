"""Progress of a UAV along the route or tour it was given (pure): the next waypoint, the
distance and time to it, and how far along the whole route the UAV is.

The GCS knows the commanded waypoints and the UAV's reported position, not which waypoint the
autopilot is flying to (#4000 does not carry it), so progress is estimated geometrically: the
UAV is on the route segment nearest to it (ties: the later one, which it reaches after the
earlier), its next waypoint is that segment's end, and the fraction is the route length up to
its projection on the segment over the whole length.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Progress:
    next_index: int  # index of the next waypoint in the route
    next_xy_m: tuple[float, float]
    distance_m: float  # straight line from the UAV to the next waypoint
    eta_s: float | None  # distance / speed (None when not moving)
    fraction: float  # 0 … 1 along the route
    remaining_m: float  # to the end of the route, through the remaining waypoints


def route_progress(waypoints_m, xy_m: tuple[float, float], speed_mps: float) -> Progress | None:
    """Progress along ``waypoints_m`` (k, 2) of a UAV at ``xy_m`` flying ``speed_mps``."""
    wp = np.asarray(waypoints_m, dtype=float).reshape(-1, 2)
    if not len(wp):
        return None
    p = np.asarray(xy_m, dtype=float)
    if len(wp) == 1:
        d = float(np.linalg.norm(wp[0] - p))
        return Progress(0, (float(wp[0, 0]), float(wp[0, 1])), d, _eta(d, speed_mps), 0.0, d)
    a, b = wp[:-1], wp[1:]
    seg = b - a
    length = np.linalg.norm(seg, axis=1)
    t = np.clip(np.einsum("ij,ij->i", p - a, seg) / np.maximum(length**2, 1e-9), 0.0, 1.0)
    foot = a + seg * t[:, None]
    dist = np.linalg.norm(foot - p, axis=1)
    k = int(np.flatnonzero(dist <= dist.min() + 1e-6)[-1])
    nxt = k + 1
    done = float(length[:k].sum() + t[k] * length[k])
    total = float(length.sum())
    d = float(np.linalg.norm(wp[nxt] - p))
    remaining = d + float(length[nxt:].sum())
    return Progress(
        nxt,
        (float(wp[nxt, 0]), float(wp[nxt, 1])),
        d,
        _eta(d, speed_mps),
        done / total if total > 0 else 1.0,
        remaining,
    )


def _eta(distance_m: float, speed_mps: float) -> float | None:
    return distance_m / speed_mps if speed_mps > 0.5 and math.isfinite(distance_m) else None
