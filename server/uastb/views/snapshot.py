"""Immutable snapshots of a running simulation: what the GCS knows and what is true, at one instant.

The Snapshot is the one state of a session that is published, recorded and replayed: the live
picture, the 3D scene and the after-action review are functions of it (and of who is looking,
views.flags). The simulation's own objects change every tick and live on the simulation loop;
readers on other threads read only snapshots. ``take`` copies the containers (their values —
state reports, commands, payload status — are frozen dataclasses already), so a snapshot costs a
few dict copies per tick and never changes after.

``to_json``/``from_json`` give a snapshot a versioned, plain-JSON form (``FORMAT_VERSION``): what a
recording keeps per frame. Floats go out as Python writes them, so a round trip is exact.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import typing
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

import numpy as np

from uastb.domain import messages
from uastb.domain.messages import Message, PayloadStatus, StateReport

FORMAT_VERSION = 1
"""Version of ``to_json``'s output; ``from_json`` refuses others (SnapshotFormatError)."""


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
    truth_speed_mps: np.ndarray | None = None  # (n,) true airspeed
    truth_turn_rate_rps: np.ndarray | None = None  # (n,)
    truth_energy_pct: np.ndarray | None = None  # (n,) energy left
    planner_fallbacks: np.ndarray | None = None  # (n,) planner fallbacks so far, per agent
    obstacle_ids: tuple[str, ...] = ()  # ids of the rows of ``obstacles``
    formation_rms_m: float | None = None  # the formation's shape error now (None: none flying)
    wind_mps: tuple[float, float] = (0.0, 0.0)  # the wind (east, north) the air mass moves at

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
        truth_speed_mps=np.array([r.speed_mps for r in reports.values()]),
        truth_turn_rate_rps=np.array([r.turn_rate_rps for r in reports.values()]),
        truth_energy_pct=np.array([r.energy_pct for r in reports.values()]),
        planner_fallbacks=np.zeros(len(ids), dtype=int),
        obstacle_ids=tuple(f"O{k + 1}" for k in range(0 if obstacles is None else len(obstacles))),
    )


def take(sim: Any, seq: int, controllers: dict[tuple[int, int], int | None]) -> Snapshot:
    """Copy what readers need out of a ``uastb.sim.simulation.Simulation`` (``sim``)."""
    gcs = sim.gcs
    t = sim.t_s
    rate = sim.scenario.sim.state_rate_hz
    world = sim.world
    phase = gcs.phase
    trace = getattr(sim, "_formation_trace", None)
    rms = trace.rms_m[-1] if trace is not None and trace.rms_m else None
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
        truth_speed_mps=_readonly(world.uav.speed_mps),
        truth_turn_rate_rps=_readonly(world.uav.turn_rate_rps),
        truth_energy_pct=_readonly(world.energy_pct),
        planner_fallbacks=_readonly(
            np.array([int(getattr(a, "fallbacks", 0)) for a in sim.agents], dtype=int)
        ),
        obstacle_ids=tuple(
            oid
            for oid, on in zip(world.obstacle_ids, world.active_obstacle_mask(), strict=True)
            if on
        ),
        formation_rms_m=None if rms is None else float(rms),
        wind_mps=(float(world.wind_mps[0]), float(world.wind_mps[1])),
    )


def _readonly(arr: np.ndarray) -> np.ndarray:
    out = np.array(arr, copy=True)
    out.setflags(write=False)
    return out


# -- the versioned JSON form (recordings) ---------------------------------------------------------
class SnapshotFormatError(ValueError):
    """Not a snapshot's JSON, or one of another ``FORMAT_VERSION``."""


@functools.cache
def _message_types() -> dict[str, type]:
    """The domain's message dataclasses by class name (what ``commanded``/``payload`` hold)."""
    return {
        name: obj
        for name, obj in vars(messages).items()
        if isinstance(obj, type) and dataclasses.is_dataclass(obj)
    }


@functools.cache
def _field_types(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _plain(value):
    if isinstance(value, enum.Enum):
        return value.value
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def _tuples(value):
    return tuple(_tuples(v) for v in value) if isinstance(value, list) else value


def message_to_json(msg) -> dict:
    """A domain message as a JSON object: its class name as ``type``, its fields."""
    out = {"type": type(msg).__name__}
    for f in dataclasses.fields(msg):
        out[f.name] = _plain(getattr(msg, f.name))
    return out


def message_from_json(obj: dict):
    """The domain message of ``message_to_json``'s object (lists back to tuples, enums back)."""
    cls = _message_types().get(obj.get("type"))
    if cls is None:
        raise SnapshotFormatError(f"unknown message type {obj.get('type')!r}")
    hints = _field_types(cls)
    kw = {}
    for f in dataclasses.fields(cls):
        if f.name not in obj:
            continue
        value, hint = obj[f.name], hints.get(f.name)
        if isinstance(hint, type) and issubclass(hint, enum.Enum):
            value = hint(value)
        kw[f.name] = _tuples(value)
    return cls(**kw)


def _array(values, dtype, width: int | None = None) -> np.ndarray:
    arr = np.array(values, dtype=dtype)
    if width is not None:
        arr = arr.reshape(-1, width)
    arr.setflags(write=False)
    return arr


def _opt_list(arr: np.ndarray | None):
    return None if arr is None else arr.tolist()


def to_json(snap: Snapshot) -> dict:
    """The snapshot as plain JSON data (``FORMAT_VERSION``): everything it holds, GCS knowledge
    and ground truth, in local metres and radians (nothing rounded)."""
    return {
        "version": FORMAT_VERSION,
        "seq": snap.seq,
        "t_s": snap.t_s,
        "uav_ids": list(snap.uav_ids),
        "reports": [message_to_json(r) for r in snap.reports.values()],
        "link_quality": [[u, q] for u, q in snap.link_quality.items()],
        "commanded": [[u, message_to_json(m)] for u, m in snap.commanded.items()],
        "payload": [message_to_json(p) for p in snap.payload.values()],
        "in_control": [[u, bool(v)] for u, v in snap.in_control.items()],
        "payload_control": [[u, bool(v)] for u, v in snap.payload_control.items()],
        "controllers": [[u, st, h] for (u, st), h in snap.controllers.items()],
        "found": [[tid, *map(_plain, v)] for tid, v in snap.found.items()],
        "search": {
            "centres": snap.search_centres.tolist(),
            "labels": snap.search_labels.tolist(),
            "visited": snap.search_visited.tolist(),
        },
        "phase": snap.phase,
        "done": snap.done,
        "truth": {
            "xy_m": snap.truth_xy_m.tolist(),
            "theta_rad": snap.truth_theta_rad.tolist(),
            "alive": snap.alive.tolist(),
            "speed_mps": _opt_list(snap.truth_speed_mps),
            "turn_rate_rps": _opt_list(snap.truth_turn_rate_rps),
            "energy_pct": _opt_list(snap.truth_energy_pct),
            "planner_fallbacks": _opt_list(snap.planner_fallbacks),
        },
        "obstacles": {"ids": list(snap.obstacle_ids), "rows": snap.obstacles.tolist()},
        "targets": {"ids": list(snap.target_ids), "rows": snap.targets.tolist()},
        "coverage_fraction": snap.coverage_fraction,
        "formation_rms_m": snap.formation_rms_m,
        "wind_mps": list(snap.wind_mps),
    }


def from_json(obj: dict, memo: dict | None = None) -> Snapshot:
    """The Snapshot of ``to_json``'s data; SnapshotFormatError for another version or a broken
    object. With ``memo``, equal commands come back as one object across calls (a viewer that
    redraws a route only when its command changes can compare by identity)."""
    if not isinstance(obj, dict) or obj.get("version") != FORMAT_VERSION:
        version = obj.get("version") if isinstance(obj, dict) else None
        raise SnapshotFormatError(
            f"snapshot format version {version!r}; this version reads {FORMAT_VERSION}"
        )
    try:
        return _from_json(obj, memo)
    except (KeyError, TypeError, ValueError) as exc:
        raise SnapshotFormatError(f"broken snapshot: {exc!r}") from None


def _from_json(obj: dict, memo: dict | None) -> Snapshot:
    commanded = {}
    for uid, m in obj["commanded"]:
        msg = message_from_json(m)
        commanded[int(uid)] = msg if memo is None else memo.setdefault(msg, msg)
    truth = obj["truth"]

    def opt(key: str, dtype) -> np.ndarray | None:
        return None if truth.get(key) is None else _array(truth[key], dtype)

    reports = [message_from_json(r) for r in obj["reports"]]
    payload = [message_from_json(p) for p in obj["payload"]]
    return Snapshot(
        seq=int(obj["seq"]),
        t_s=float(obj["t_s"]),
        reports=MappingProxyType({r.uav_id: r for r in reports}),
        link_quality=MappingProxyType({int(u): float(q) for u, q in obj["link_quality"]}),
        commanded=MappingProxyType(commanded),
        payload=MappingProxyType({p.uav_id: p for p in payload}),
        in_control=MappingProxyType({int(u): bool(v) for u, v in obj["in_control"]}),
        payload_control=MappingProxyType({int(u): bool(v) for u, v in obj["payload_control"]}),
        controllers=MappingProxyType(
            {(int(u), int(st)): (None if h is None else int(h)) for u, st, h in obj["controllers"]}
        ),
        found=MappingProxyType({str(f[0]): tuple(f[1:]) for f in obj["found"]}),
        search_centres=_array(obj["search"]["centres"], float, 2),
        search_labels=_array(obj["search"]["labels"], int),
        search_visited=_array(obj["search"]["visited"], bool),
        phase=str(obj["phase"]),
        done=bool(obj["done"]),
        truth_xy_m=_array(truth["xy_m"], float, 2),
        truth_theta_rad=_array(truth["theta_rad"], float),
        alive=_array(truth["alive"], bool),
        obstacles=_array(obj["obstacles"]["rows"], float, 5),
        coverage_fraction=float(obj["coverage_fraction"]),
        targets=_array(obj["targets"]["rows"], float, 4),
        target_ids=tuple(str(t) for t in obj["targets"]["ids"]),
        uav_ids=tuple(int(u) for u in obj["uav_ids"]),
        truth_speed_mps=opt("speed_mps", float),
        truth_turn_rate_rps=opt("turn_rate_rps", float),
        truth_energy_pct=opt("energy_pct", float),
        planner_fallbacks=opt("planner_fallbacks", int),
        obstacle_ids=tuple(str(o) for o in obj["obstacles"]["ids"]),
        formation_rms_m=None
        if obj.get("formation_rms_m") is None
        else float(obj["formation_rms_m"]),
        wind_mps=tuple(float(w) for w in obj.get("wind_mps", (0.0, 0.0))),
    )
