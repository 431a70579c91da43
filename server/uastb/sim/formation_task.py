"""A formation route being flown: reference path, timing and slots (agents, GCS, metrics)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uastb.autonomy.formation import Slot
from uastb.autonomy.path import ReferencePath
from uastb.domain.messages import FormationCommand


def same_formation(a: FormationCommand, b: FormationCommand) -> bool:
    """Two commands of one formation: the same route and start (its slots may differ, given
    out anew while it flies; an agent's decoded copy keeps the start to within rounding)."""
    return a.route_id == b.route_id and abs(a.t_start_s - b.t_start_s) < 1e-3


@dataclass(frozen=True)
class FormationTask:
    """Reference s(t) = V·(t − t_start) along the path (lead-in first), and every UAV's slot."""

    command: FormationCommand
    path: ReferencePath
    slots: dict[int, Slot]
    end_s: float  # travelled distance at which the task ends

    @classmethod
    def from_command(cls, cmd: FormationCommand) -> FormationTask:
        path = ReferencePath.from_waypoints(
            cmd.waypoint_array(), closed=cmd.closed, lead_in_m=cmd.lead_in_m
        )
        if cmd.closed:
            end = path.route_start_s + cmd.laps * (path.length_m - path.route_start_s)
        else:
            end = path.length_m
        slots = {uid: Slot(uid, along, cross) for uid, along, cross in cmd.slots}
        return cls(cmd, path, slots, end)

    @property
    def end_time_s(self) -> float:
        return self.command.t_start_s + self.end_s / self.command.speed_mps

    def arc_at(self, t_s: float | np.ndarray) -> float | np.ndarray:
        """Arc length on the path of the reference point at time t (laps wrap on closed routes)."""
        if isinstance(t_s, float | int) and not self.path.closed:  # scalar fast path
            s = self.command.speed_mps * (t_s - self.command.t_start_s)
            return min(max(s, 0.0), self.end_s)
        travelled = np.clip(
            self.command.speed_mps * (np.asarray(t_s) - self.command.t_start_s), 0.0, self.end_s
        )
        if self.path.closed:
            start = self.path.route_start_s
            loop = self.path.length_m - start
            travelled = np.where(
                travelled > start, start + np.mod(travelled - start, loop), travelled
            )
        return travelled if np.ndim(travelled) else float(travelled)

    def slot_positions(self, t_s: float | np.ndarray, uav_id: int) -> np.ndarray:
        """Where the aircraft of ``uav_id`` should be (P + l·T + d·N), for one or many times."""
        f = self.path.frame(self.arc_at(t_s))
        sl = self.slots[uav_id]
        return np.asarray(f.p) + sl.along_m * np.asarray(f.T) + sl.cross_m * np.asarray(f.N)

    def slot_positions_at(self, t_s: float, uav_ids) -> np.ndarray:
        """(n, 2) slot positions of several UAVs at one time (one path evaluation)."""
        f = self.path.frame(self.arc_at(t_s))
        offs = np.array([(self.slots[u].along_m, self.slots[u].cross_m) for u in uav_ids])
        return np.asarray(f.p) + offs[:, :1] * np.asarray(f.T) + offs[:, 1:] * np.asarray(f.N)
