"""Immutable snapshots of a running simulation: what the GCS knows and what is true, at one instant.

The simulation's own objects change every tick and live on the simulation loop; readers on
other threads (the portal's live picture, the 3D view) read only snapshots. ``take`` copies
the containers (their values — state reports, commands, payload status — are frozen
dataclasses already), so a snapshot costs a few dict copies per tick and never changes after.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

import numpy as np

from uastb.domain.messages import Message, PayloadStatus, StateReport


@dataclass(frozen=True)
class Snapshot:
    """One instant of a simulation, safe to read from any thread."""

    seq: int  # increases by one per snapshot of the same simulation
    t_s: float
    reports: MappingProxyType[int, StateReport]  # the last state report that arrived, per UAV
    link_quality: MappingProxyType[int, float]  # fraction of expected reports that arrived
    commanded: MappingProxyType[int, Message]  # the last route/loiter/formation/steering sent
    payload: MappingProxyType[int, PayloadStatus]
    in_control: MappingProxyType[int, bool]  # the GCS holds the vehicle (LOI 4)
    payload_control: MappingProxyType[int, bool]  # the GCS holds the payload (LOI 3)
    controllers: MappingProxyType[tuple[int, int], int | None]  # (UAV, station) → holder
    found: MappingProxyType[str, tuple]  # target reported to the GCS → (x, y, t, reporter)
    search_centres: np.ndarray  # (k, 2) the GCS's coverage waypoints (empty before the search)
    search_labels: np.ndarray  # (k,) index into uav_ids of the UAV each centre is assigned to
    search_visited: np.ndarray  # (k,) a report has come within the acceptance radius
    phase: str  # the mission phase the GCS is in, or "done"
    done: bool
    # ground truth (instructors only)
    truth_xy_m: np.ndarray  # (n, 2) true positions, rows in uav_ids order
    truth_theta_rad: np.ndarray
    alive: np.ndarray
    obstacles: np.ndarray  # (m, 5) active obstacles: x, y, vx, vy, radius
    coverage_fraction: float
    targets: np.ndarray  # (k, 4) true targets: x, y, vx, vy
    target_ids: tuple[str, ...]
    uav_ids: tuple[int, ...]

    def controller(self, uav_id: int, station: int = 0) -> int | None:
        return self.controllers.get((uav_id, station))


def _frozen(mapping: dict) -> MappingProxyType:
    return MappingProxyType(dict(mapping))


def from_reports(
    seq: int,
    t_s: float,
    reports: dict[int, StateReport],
    *,
    payload: dict[int, PayloadStatus] | None = None,
    commanded: dict[int, Message] | None = None,
    found: dict[str, tuple] | None = None,
    search_centres: np.ndarray | None = None,
    search_visited: np.ndarray | None = None,
    obstacles: np.ndarray | None = None,
    targets: np.ndarray | None = None,
    coverage_fraction: float = 0.0,
) -> Snapshot:
    """A GCS picture made from state reports alone — a synthetic swarm for a demo, a test or a
    benchmark of the views: every UAV fully linked, held by the GCS and alive, the truth being
    what the reports say; targets are named T1, T2, …"""
    ids = tuple(reports)
    centres = np.zeros((0, 2)) if search_centres is None else np.asarray(search_centres, float)
    visited = np.zeros(len(centres), bool) if search_visited is None else search_visited
    targets = np.zeros((0, 4)) if targets is None else np.asarray(targets, dtype=float)
    return Snapshot(
        seq=seq,
        t_s=t_s,
        reports=_frozen(reports),
        link_quality=_frozen(dict.fromkeys(ids, 1.0)),
        commanded=_frozen(commanded or {}),
        payload=_frozen(payload or {}),
        in_control=_frozen(dict.fromkeys(ids, True)),
        payload_control=_frozen(dict.fromkeys(ids, True)),
        controllers=_frozen({}),
        found=_frozen(found or {}),
        search_centres=centres,
        search_labels=np.zeros(len(centres), dtype=int),
        search_visited=np.asarray(visited, dtype=bool),
        phase="search",
        done=False,
        truth_xy_m=np.array([[r.x_m, r.y_m] for r in reports.values()]).reshape(-1, 2),
        truth_theta_rad=np.array([r.theta_rad for r in reports.values()]),
        alive=np.ones(len(ids), dtype=bool),
        obstacles=np.zeros((0, 5)) if obstacles is None else np.asarray(obstacles, dtype=float),
        coverage_fraction=coverage_fraction,
        targets=targets,
        target_ids=tuple(f"T{k + 1}" for k in range(len(targets))),
        uav_ids=ids,
    )


def take(sim: Any, seq: int, controllers: dict[tuple[int, int], int | None]) -> Snapshot:
    """Copy what readers need out of a ``uastb.sim.simulation.Simulation`` (``sim``)."""
    gcs = sim.gcs
    t = sim.t_s
    rate = sim.scenario.sim.state_rate_hz
    world = sim.world
    phase = gcs.phase
    return Snapshot(
        seq=seq,
        t_s=t,
        reports=_frozen(gcs.states),
        link_quality=MappingProxyType({uid: gcs.link_quality(uid, t, rate) for uid in sim.uav_ids}),
        commanded=_frozen(gcs.commanded),
        payload=_frozen(gcs.payload),
        in_control=_frozen(gcs.in_control),
        payload_control=_frozen(gcs.payload_control),
        controllers=_frozen(controllers),
        found=_frozen(gcs.found),
        search_centres=_readonly(gcs.search_centres),
        search_labels=_readonly(gcs.search_labels),
        search_visited=_readonly(gcs.search_visited),
        phase=phase.spec.kind if phase is not None else "done",
        done=gcs.done,
        truth_xy_m=_readonly(np.column_stack((world.uav.x_m, world.uav.y_m))),
        truth_theta_rad=_readonly(world.uav.theta_rad),
        alive=_readonly(world.uav.alive),
        obstacles=_readonly(world.active_obstacles()),
        coverage_fraction=float(world.coverage.fraction),
        targets=_readonly(world.targets),
        target_ids=tuple(world.target_ids),
        uav_ids=tuple(sim.uav_ids),
    )


def _readonly(arr: np.ndarray) -> np.ndarray:
    out = np.array(arr, copy=True)
    out.setflags(write=False)
    return out
