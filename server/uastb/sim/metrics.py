"""Mission figures of merit, accumulated tick by tick from ground truth.

Separation, obstacle clearance (distance from a UAV to an obstacle's edge; negative is an
incursion), coverage, targets found and formation slot error (aircraft position against its slot
P(s) + l·T + d·N on the reference path, seed §3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

FORMATION_CONVERGED_M = 20.0
"""A formation counts as converged once its RMS slot error stays below this for ``HOLD_S``."""
HOLD_S = 10.0


@dataclass
class FormationTrace:
    """Slot errors over one formation phase."""

    route_id: str
    commanded_s: float
    t_s: list[float] = field(default_factory=list)
    rms_m: list[float] = field(default_factory=list)
    max_m: list[float] = field(default_factory=list)
    errors_sq_sum: list[float] = field(default_factory=list)

    def converged_at(self) -> float | None:
        t = np.asarray(self.t_s)
        ok = np.asarray(self.rms_m) < FORMATION_CONVERGED_M
        start = None
        for k in range(len(t)):
            if ok[k]:
                if start is None:
                    start = k
                if t[k] - t[start] >= HOLD_S:
                    return float(t[start])
            else:
                start = None
        return None

    def summary(self, n_uavs: int) -> dict:
        conv = self.converged_at()
        out = {
            "route": self.route_id,
            "converge_s": None if conv is None else conv - self.commanded_s,
            "rms_error_m": None,
            "max_error_m": None,
        }
        if conv is not None:
            t = np.asarray(self.t_s)
            sel = t >= conv
            sq = np.asarray(self.errors_sq_sum)[sel]
            out["rms_error_m"] = float(math.sqrt(sq.sum() / (sel.sum() * n_uavs)))
            out["max_error_m"] = float(np.asarray(self.max_m)[sel].max())
        return out


class MetricsCollector:
    """Running minima and traces over a whole run."""

    def __init__(self, uav_ids: tuple[int, ...]) -> None:
        self.uav_ids = np.asarray(uav_ids, dtype=int)  # by world row
        self.min_separation_m = math.inf
        self.min_separation_at: tuple[float, int, int] | None = None
        self.min_clearance_m = math.inf
        self.min_clearance_at: tuple[float, int, str] | None = None
        self.formations: list[FormationTrace] = []
        self.coverage_t: list[float] = []
        self.coverage: list[float] = []

    def observe(
        self,
        t_s: float,
        pos: np.ndarray,
        alive: np.ndarray,
        obstacles: np.ndarray,
        obstacle_ids: list[str],
    ) -> None:
        """Separation and clearance at one instant (obstacles: (m, 5) active rows)."""
        p = pos[alive]
        ids = self.uav_ids[alive]
        if len(p) >= 2:
            d = np.hypot(p[:, None, 0] - p[None, :, 0], p[:, None, 1] - p[None, :, 1])
            d[np.diag_indices(len(p))] = np.inf
            k = int(np.argmin(d))
            i, j = divmod(k, len(p))
            if d[i, j] < self.min_separation_m:
                self.min_separation_m = float(d[i, j])
                self.min_separation_at = (t_s, int(ids[i]), int(ids[j]))
        if len(obstacles) and len(p):
            c = np.hypot(
                p[:, None, 0] - obstacles[None, :, 0], p[:, None, 1] - obstacles[None, :, 1]
            )
            c -= obstacles[None, :, 4]
            k = int(np.argmin(c))
            i, j = divmod(k, c.shape[1])
            if c[i, j] < self.min_clearance_m:
                self.min_clearance_m = float(c[i, j])
                self.min_clearance_at = (t_s, int(ids[i]), obstacle_ids[j])

    def observe_coverage(self, t_s: float, fraction: float) -> None:
        self.coverage_t.append(t_s)
        self.coverage.append(fraction)

    def start_formation(self, route_id: str, t_s: float) -> FormationTrace:
        tr = FormationTrace(route_id, t_s)
        self.formations.append(tr)
        return tr

    @staticmethod
    def observe_formation(trace: FormationTrace, t_s: float, errors_m: np.ndarray) -> None:
        trace.t_s.append(t_s)
        sq = float(np.sum(errors_m**2))
        trace.errors_sq_sum.append(sq)
        trace.rms_m.append(math.sqrt(sq / len(errors_m)))
        trace.max_m.append(float(errors_m.max()))
