"""The environment entity: what each UAV's sensors report — obstacle tracks and target detections.

It reads the world's truth and produces, per UAV, the obstacles and other aircraft within the
obstacle-sensing range (with their measured velocities, the planner's moving obstacles), and a
detection whenever a target lies inside the UAV's sensor footprint (seed §6).
"""

from __future__ import annotations

import numpy as np

from uastb.autonomy.targets import detections
from uastb.domain.messages import ObstacleTrack, ObstacleTracks, TargetDetection
from uastb.sim.world import World


class Environment:
    """Turns world truth into per-UAV sensing messages (no noise in this version)."""

    def __init__(self, world: World, sensing_range_m: float) -> None:
        self.world = world
        self.sensing_range_m = sensing_range_m
        self._told: set[tuple[int, int]] = set()  # (uav row, target row) already detected

    def obstacle_tracks(self) -> list[ObstacleTracks]:
        """One ObstacleTracks per UAV row: obstacles and other live UAVs within range."""
        w = self.world
        t = w.t_s
        pos = w.positions()
        obs = w.obstacles
        active = w.active_obstacle_mask()
        u = w.uav
        vel = np.column_stack(
            [u.speed_mps * np.cos(u.theta_rad), u.speed_mps * np.sin(u.theta_rad)]
        )
        r2 = self.sensing_range_m**2
        out = []
        for i in range(len(pos)):
            tracks = []
            if len(obs):
                d2 = (obs[:, 0] - pos[i, 0]) ** 2 + (obs[:, 1] - pos[i, 1]) ** 2
                near = np.nonzero(active & (np.sqrt(d2) - obs[:, 4] <= self.sensing_range_m))[0]
                for k in near:
                    x, y, vx, vy, rad = obs[k]
                    tracks.append(
                        ObstacleTrack(w.obstacle_ids[k], t, x, y, vx, vy, rad, is_uav=False)
                    )
            d2u = (pos[:, 0] - pos[i, 0]) ** 2 + (pos[:, 1] - pos[i, 1]) ** 2
            for j in np.nonzero((d2u <= r2) & u.alive)[0]:
                if j == i:
                    continue
                tracks.append(
                    ObstacleTrack(
                        f"uav{w.uav_ids[j]}",
                        t,
                        pos[j, 0],
                        pos[j, 1],
                        vel[j, 0],
                        vel[j, 1],
                        w.body_radius_m[j],
                        is_uav=True,
                    )
                )
            out.append(ObstacleTracks(t, tuple(tracks)))
        return out

    def new_detections(self) -> list[tuple[int, TargetDetection]]:
        """(UAV row, detection) for every target newly inside a live UAV's footprint."""
        w = self.world
        if not len(w.targets):
            return []
        pos = w.positions()
        hits = np.zeros((len(pos), len(w.targets)), dtype=bool)
        for r in np.unique(w.sensor_radius_m):
            rows = w.sensor_radius_m == r
            hits[rows] = detections(pos[rows], w.targets[:, :2], float(r))
        hits &= w.uav.alive[:, None]
        out = []
        for i, k in zip(*np.nonzero(hits), strict=True):
            if (i, k) in self._told:
                continue
            self._told.add((int(i), int(k)))
            x, y = w.targets[k, :2]
            out.append((int(i), TargetDetection(w.t_s, w.target_ids[k], float(x), float(y))))
        return out
