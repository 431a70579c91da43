"""Ground truth of one simulated mission: UAV states, obstacles, targets, sensor coverage.

The world owns time. ``World.advance(dt, v1, v2, alt)`` integrates every UAV with the unicycle
model (eq. 1), burns energy (climbs included), moves the obstacles and targets, and marks what
the sensors saw. It knows nothing of
agents, messages or missions; the simulation composes those around it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uastb.autonomy.coverage import CoverageGrid
from uastb.autonomy.kinematics import integrate_unicycle
from uastb.geo import LocalFrame, bearing_deg_to_theta_rad
from uastb.scenario.schema import Scenario


@dataclass
class WorldArrays:
    """Per-UAV truth, one row per UAV in scenario order."""

    x_m: np.ndarray
    y_m: np.ndarray
    theta_rad: np.ndarray
    speed_mps: np.ndarray
    turn_rate_rps: np.ndarray
    alive: np.ndarray


COVERAGE_EVERY = 2
"""Sensor footprints are marked on the coverage grid every this many steps (0.5 s at dt 0.25)."""

LIFT_TO_DRAG = 10.0
"""[PROP] Lift-to-drag ratio of the airframe at cruise (small fixed-wing UAVs: about 8–15).
Climbing at ḣ adds m·g·ḣ to the cruise power m·g·v_c/(L/D): ΔP/P_c = (L/D)·ḣ/v_c."""
IDLE_POWER = 0.1
"""[PROP] Power while descending, relative to cruise: the engine idles (never below zero)."""


class World:
    """The environment's truth: advances at fixed dt in simulation time only."""

    def __init__(self, scenario: Scenario, frame: LocalFrame | None = None) -> None:
        self.scenario = scenario
        self.frame = frame or scenario.frame()
        self.t_s = 0.0
        self.uav_ids = tuple(u.id for u in scenario.uavs)
        starts = np.array(
            [self.frame.to_local(u.start.lon_deg, u.start.lat_deg) for u in scenario.uavs]
        )
        self.uav = WorldArrays(
            x_m=starts[:, 0].astype(float),
            y_m=starts[:, 1].astype(float),
            theta_rad=np.array([bearing_deg_to_theta_rad(u.bearing_deg) for u in scenario.uavs]),
            speed_mps=np.array([u.speed_mps for u in scenario.uavs], dtype=float),
            turn_rate_rps=np.zeros(len(scenario.uavs)),
            alive=np.ones(len(scenario.uavs), dtype=bool),
        )
        self.sensor_radius_m = np.array([u.sensor_radius_m for u in scenario.uavs], dtype=float)
        self.body_radius_m = np.array([u.body_radius_m for u in scenario.uavs], dtype=float)
        self.endurance_s = np.array([u.endurance_s for u in scenario.uavs], dtype=float)
        self.cruise_mps = np.array([u.limits.cruise_mps for u in scenario.uavs], dtype=float)
        self.energy_pct = np.full(len(scenario.uavs), 100.0)  # fuel or battery left
        self.alt_m = np.array([u.alt_m for u in scenario.uavs], dtype=float)  # as last reported
        self.energy_rate_pctps = np.zeros(len(scenario.uavs))
        self.engine_out_s: dict[int, float] = {}  # UAV row → when its tank ran dry
        self.wind_mps = np.zeros(2)  # constant wind (east, north), set by an inject
        self.obstacle_ids = tuple(o.id for o in scenario.obstacles)
        obs = [
            (
                *self.frame.to_local(o.center.lon_deg, o.center.lat_deg),
                o.velocity_east_mps,
                o.velocity_north_mps,
                o.radius_m,
            )
            for o in scenario.obstacles
        ]
        self.obstacles = np.array(obs, dtype=float).reshape(-1, 5)  # x, y, vx, vy, radius
        self.obstacle_appears_s = np.array(
            [o.appears_at_s if o.appears_at_s is not None else 0.0 for o in scenario.obstacles]
        )
        self.target_ids = tuple(t.id for t in scenario.targets)
        tgt = [
            (
                *self.frame.to_local(t.position.lon_deg, t.position.lat_deg),
                t.velocity_east_mps,
                t.velocity_north_mps,
            )
            for t in scenario.targets
        ]
        self.targets = np.array(tgt, dtype=float).reshape(-1, 4)
        self.area_m = np.array(
            [self.frame.to_local(p.lon_deg, p.lat_deg) for p in scenario.area.polygon], dtype=float
        )
        self.coverage = CoverageGrid(self.area_m, cell_m=50.0)
        self._steps = 0
        self.mark_coverage()

    # -- queries -------------------------------------------------------------------------------
    def positions(self) -> np.ndarray:
        """(n, 2) UAV positions in metres."""
        return np.column_stack([self.uav.x_m, self.uav.y_m])

    def active_obstacles(self) -> np.ndarray:
        """Obstacles present now: (m, 5) rows x, y, vx, vy, radius."""
        return self.obstacles[self.obstacle_appears_s <= self.t_s + 1e-9]

    def active_obstacle_mask(self) -> np.ndarray:
        return self.obstacle_appears_s <= self.t_s + 1e-9

    # -- evolution ------------------------------------------------------------------------------
    def advance(
        self,
        dt_s: float,
        v1_mps: np.ndarray,
        v2_rps: np.ndarray,
        alt_m: np.ndarray | None = None,
    ) -> None:
        """Integrate one step of eq. (1) for every live UAV and move obstacles and targets.
        ``alt_m``: the UAVs' altitudes after the step (their autopilots hold them); the climb
        since the last step costs energy. Without it the altitudes stay where they were."""
        u = self.uav
        climb = np.zeros(len(self.uav_ids))
        if alt_m is not None:
            alt = np.asarray(alt_m, dtype=float)
            climb = np.where(u.alive, (alt - self.alt_m) / dt_s, 0.0)
            self.alt_m = alt.copy()
        v1 = np.where(u.alive, v1_mps, 0.0)
        v2 = np.where(u.alive, v2_rps, 0.0)
        u.x_m, u.y_m, u.theta_rad = integrate_unicycle(u.x_m, u.y_m, u.theta_rad, v1, v2, dt_s)
        if self.wind_mps.any():  # eq. (1) is air-relative: the air mass drifts the live UAVs
            u.x_m = u.x_m + np.where(u.alive, self.wind_mps[0] * dt_s, 0.0)
            u.y_m = u.y_m + np.where(u.alive, self.wind_mps[1] * dt_s, 0.0)
        u.speed_mps = np.asarray(v1, dtype=float)
        u.turn_rate_rps = np.asarray(v2, dtype=float)
        self._burn(dt_s, u.speed_mps, climb)
        if len(self.obstacles):
            self.obstacles[:, 0:2] += self.obstacles[:, 2:4] * dt_s
        if len(self.targets):
            self.targets[:, 0:2] += self.targets[:, 2:4] * dt_s
        self.t_s += dt_s
        self._steps += 1
        if self._steps % COVERAGE_EVERY == 0:
            self.mark_coverage()

    def _burn(self, dt_s: float, speed_mps: np.ndarray, climb_mps: np.ndarray) -> None:
        """Energy use: power relative to cruise P/Pc = ½(v/vc)³ + ½(vc/v) (parasitic + induced
        drag of a fixed wing) + (L/D)·ḣ/vc (climbing), at least ``IDLE_POWER``; so a full tank
        lasts ``endurance_s`` level at cruise and less when flown fast, slow or climbing. A UAV
        whose tank runs dry is lost (engine out)."""
        alive = self.uav.alive
        ratio = np.maximum(speed_mps, 1.0) / self.cruise_mps
        power = 0.5 * ratio**3 + 0.5 / ratio + LIFT_TO_DRAG * climb_mps / self.cruise_mps
        power = np.maximum(power, IDLE_POWER)
        self.energy_rate_pctps = np.where(alive, 100.0 / self.endurance_s * power, 0.0)
        self.energy_pct = np.maximum(self.energy_pct - self.energy_rate_pctps * dt_s, 0.0)
        for k in np.nonzero(alive & (self.energy_pct <= 0.0))[0]:
            alive[k] = False
            self.engine_out_s[int(k)] = self.t_s + dt_s

    def mark_coverage(self) -> None:
        alive = self.uav.alive
        if not alive.any():
            return
        pos = self.positions()[alive]
        radii = self.sensor_radius_m[alive]
        for r in np.unique(radii):
            self.coverage.mark_discs(pos[radii == r], float(r))
