"""Pure mapping of a session's scenario and snapshots to 3D scene specs (no viser, no clock).

What is shown is the GCS's picture (state reports that arrived, commanded tasks, found targets);
ground truth (all targets, true coverage) only for views with ``truth``; payload frustums only
for views with ``sensor``. Local ENU metres about the scenario origin, z up; UAVs fly at their
scenario altitude.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from uastb.domain.defaults import DEFAULT_ALT_M, LINK_LOST_S
from uastb.domain.messages import FormationCommand, LoiterCommand, PayloadStatus, SearchCommand
from uastb.scenario.schema import Scenario
from uastb.views import camera
from uastb.views.flags import ViewFlags
from uastb.views.snapshot import Snapshot

OBSTACLE_HEIGHT_M = 600.0
TARGET_HEIGHT_M = 8.0
DEFAULT_GIMBAL = (0.0, -math.pi / 2, math.radians(60.0))  # the agent's initial az, el, hfov


@dataclass(frozen=True)
class StaticScene:
    """The parts of a session's scene that never change: area, graticule, names, altitudes."""

    area_m: np.ndarray  # (n + 1, 3) closed outline of the search area
    bounds_m: tuple[float, float, float, float]  # xmin, xmax, ymin, ymax of the ground plane
    graticule: np.ndarray  # (k, 2, 3) grid-line segments on the ground
    alt_m: dict[int, float]
    names: dict[int, str]
    target_names: dict[str, str]

    @property
    def centre_m(self) -> np.ndarray:
        x0, x1, y0, y1 = self.bounds_m
        return np.array(((x0 + x1) / 2, (y0 + y1) / 2, 0.0))

    @property
    def size_m(self) -> float:
        x0, x1, y0, y1 = self.bounds_m
        return max(x1 - x0, y1 - y0)


def static_scene(scenario: Scenario, step_m: float = 1000.0, pad_m: float = 2000.0) -> StaticScene:
    """Area outline and a graticule of ``step_m`` lines over the area's bounds padded by
    ``pad_m`` (rounded out to whole steps), from the scenario's own local frame."""
    frame = scenario.frame()
    ll = scenario.area.lonlat_array()
    x, y = (np.asarray(v, dtype=float) for v in frame.to_local(ll[:, 0], ll[:, 1]))
    outline = np.column_stack((np.append(x, x[0]), np.append(y, y[0]), np.full(len(x) + 1, 2.0)))
    x0 = math.floor((x.min() - pad_m) / step_m) * step_m
    x1 = math.ceil((x.max() + pad_m) / step_m) * step_m
    y0 = math.floor((y.min() - pad_m) / step_m) * step_m
    y1 = math.ceil((y.max() + pad_m) / step_m) * step_m
    return StaticScene(
        area_m=outline,
        bounds_m=(x0, x1, y0, y1),
        graticule=graticule((x0, x1, y0, y1), step_m),
        alt_m={u.id: float(u.alt_m) for u in scenario.uavs},
        names={u.id: u.name or f"UAV-{u.id}" for u in scenario.uavs},
        target_names={t.id: t.id for t in scenario.targets},
    )


def graticule(bounds_m: tuple[float, float, float, float], step_m: float) -> np.ndarray:
    """Segments (k, 2, 3) of east and north grid lines every ``step_m`` within the bounds, z=1."""
    x0, x1, y0, y1 = bounds_m
    xs = np.arange(x0, x1 + step_m / 2, step_m)
    ys = np.arange(y0, y1 + step_m / 2, step_m)
    vertical = [((x, y0, 1.0), (x, y1, 1.0)) for x in xs]
    horizontal = [((x0, y, 1.0), (x1, y, 1.0)) for y in ys]
    return np.array(vertical + horizontal, dtype=float)


def circle(centre_m: tuple[float, float], radius_m: float, z_m: float, n: int = 48) -> np.ndarray:
    """A closed polyline (n + 1, 3) of a horizontal circle."""
    a = np.linspace(0.0, 2 * math.pi, n + 1)
    return np.column_stack(
        (
            centre_m[0] + radius_m * np.cos(a),
            centre_m[1] + radius_m * np.sin(a),
            np.full(n + 1, z_m),
        )
    )


def polyline_segments(points: np.ndarray) -> np.ndarray:
    """Consecutive points (n, 3) → segments (n − 1, 2, 3) (an empty (0, 2, 3) below 2 points)."""
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    if len(p) < 2:
        return np.zeros((0, 2, 3))
    return np.stack((p[:-1], p[1:]), axis=1)


@dataclass(frozen=True)
class UavNode:
    """One UAV as the GCS knows it (its last report, dead-reckoned to the snapshot's time)."""

    uid: int
    position: np.ndarray  # (3,)
    theta_rad: float
    bank_rad: float
    wxyz: np.ndarray  # body → ENU
    stale: bool  # the last report is older than LINK_LOST_S


@dataclass(frozen=True)
class TaskNode:
    """The task the GCS last commanded a UAV: a route (waypoints) or a loiter circle."""

    uid: int
    kind: str  # "route" | "loiter"
    points: np.ndarray  # (n, 3) polyline
    source: object  # the command message (identity tells when it changed)


@dataclass(frozen=True)
class TargetNode:
    tid: str
    position: np.ndarray  # (3,)
    found: bool


@dataclass(frozen=True)
class Frame:
    """Everything dynamic in one snapshot, for one kind of view."""

    seq: int
    t_s: float
    uavs: tuple[UavNode, ...]
    tasks: dict[int, TaskNode]
    obstacles: np.ndarray  # (m, 3): x, y, radius
    targets: tuple[TargetNode, ...]
    search_points: np.ndarray  # (k, 3)
    search_visited: np.ndarray  # (k,) bool
    search_progress: float
    coverage_fraction: float | None  # truth only
    frustums: dict[int, np.ndarray] = field(default_factory=dict)  # uid → (8, 2, 3)
    fleet: Fleet = field(default_factory=lambda: fleet_of(()))  # the UAVs as arrays
    frustum_segments: np.ndarray = field(  # all frustums (8k, 2, 3) float32, one node
        default_factory=lambda: np.zeros((0, 2, 3), np.float32)
    )


@dataclass(frozen=True)
class Fleet:
    """The UAVs of a frame as read-only arrays (row k is ``ids[k]``), drawn as one batched
    glyph node: positions (n, 3) ENU m, body → ENU quaternions (n, 4), link lost (n,)."""

    ids: tuple[int, ...]
    positions: np.ndarray  # (n, 3) float32
    wxyzs: np.ndarray  # (n, 4) float32
    stale: np.ndarray  # (n,) bool

    def without(self, uid: int | None) -> Fleet:
        """The fleet less ``uid`` (the sensor camera's own UAV); itself if ``uid`` is absent."""
        if uid not in self.ids:
            return self
        keep = np.array([i != uid for i in self.ids], dtype=bool)
        ids = tuple(i for i in self.ids if i != uid)
        return Fleet(ids, *(_ro(a[keep]) for a in (self.positions, self.wxyzs, self.stale)))

    def position_of(self, uid: int) -> np.ndarray | None:
        return self.positions[self.ids.index(uid)] if uid in self.ids else None


def _ro(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def fleet_wxyz(theta_rad: np.ndarray, bank_rad: np.ndarray) -> np.ndarray:
    """Body → ENU quaternions (n, 4) of ``camera.aircraft_wxyz`` for arrays of headings and
    banks: q = q_z(θ) ⊗ q_x(−φ) = (cθ·cφ, −cθ·sφ, −sθ·sφ, sθ·cφ), c·/s· of the half angles."""
    h = np.asarray(theta_rad, dtype=float) / 2
    b = np.asarray(bank_rad, dtype=float) / 2
    ch, sh, cb, sb = np.cos(h), np.sin(h), np.cos(b), np.sin(b)
    return np.stack((ch * cb, -ch * sb, -sh * sb, sh * cb), axis=-1)


def fleet_of(uavs) -> Fleet:
    """The UAV nodes as one Fleet (float32 positions/quaternions, as viser sends them)."""
    uavs = tuple(uavs)
    th = np.array([u.theta_rad for u in uavs], dtype=float)
    bank = np.array([u.bank_rad for u in uavs], dtype=float)
    pos = np.array([u.position for u in uavs], dtype=np.float32).reshape(-1, 3)
    return Fleet(
        ids=tuple(u.uid for u in uavs),
        positions=_ro(pos),
        wxyzs=_ro(fleet_wxyz(th, bank).astype(np.float32).reshape(-1, 4)),
        stale=_ro(np.array([u.stale for u in uavs], dtype=bool)),
    )


def fleet_colours(fleet: Fleet, pal: Palette, selected: int | None = None) -> np.ndarray:
    """Per-instance glyph colours (n, 3) uint8: link lost grey (``pal.uav_stale``, before the
    selection), the selected UAV ``pal.uav_selected``, the others ``pal.uav``."""
    sel = np.array([i == selected for i in fleet.ids], dtype=bool)
    out = np.where(sel[:, None], np.array(pal.uav_selected), np.array(pal.uav))
    out = np.where(fleet.stale[:, None], np.array(pal.uav_stale), out)
    return out.astype(np.uint8).reshape(-1, 3)


def linear_rgb_u8(colours: np.ndarray) -> np.ndarray:
    """sRGB colours (…, 3) 0–255 → linear-light RGB 0–255 (uint8), the form viser's batched
    meshes take per-instance colours in (three.js ``Color.setRGB`` without a colour space), so a
    batched glyph shows the palette colour a single mesh would: c_lin = c/12.92 for c ≤ 0.04045,
    else ((c + 0.055)/1.055)^2.4 (IEC 61966-2-1), c = sRGB/255."""
    c = np.asarray(colours, dtype=float) / 255.0
    lin = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    return np.rint(255.0 * lin).astype(np.uint8)


def labels_due(
    moved_m: np.ndarray,
    tick: int,
    every: int,
    tol_m: float,
    jump_m: float,
    urgent: np.ndarray | None = None,
) -> np.ndarray:
    """Which UAV labels to move this pass (bool (n,)): label k in its turn (k + tick ≡ 0 mod
    ``every``, so each label is refreshed every ``every`` passes, ~n/every per pass) if it moved
    more than ``tol_m``; any label that moved more than ``jump_m``, or is ``urgent`` and moved."""
    moved_m = np.asarray(moved_m, dtype=float).reshape(-1)
    turn = (np.arange(len(moved_m)) + tick) % max(every, 1) == 0
    due = (turn & (moved_m > tol_m)) | (moved_m > jump_m)
    if urgent is not None:
        due |= np.asarray(urgent, dtype=bool) & (moved_m > tol_m)
    return due


def uav_node(snap: Snapshot, uid: int, alt_m: float, extrapolate: bool = True) -> UavNode | None:
    """The UAV from its last state report (position, reported altitude); bank from the reported
    turn rate (tan φ = vω/g). ``alt_m`` (the scenario's) is used when no altitude is known."""
    rep = snap.reports.get(uid)
    if rep is None:
        return None
    age = snap.t_s - rep.t_s
    stale = age > LINK_LOST_S
    x, y, th = rep.x_m, rep.y_m, rep.theta_rad
    if extrapolate and not stale and age > 0:
        x, y, th = camera.dead_reckon(x, y, th, rep.speed_mps, rep.turn_rate_rps, age)
    bank = camera.bank_rad(rep.speed_mps, rep.turn_rate_rps)
    return UavNode(
        uid=uid,
        position=np.array((x, y, rep.alt_m if math.isfinite(rep.alt_m) else alt_m)),
        theta_rad=th,
        bank_rad=bank,
        wxyz=camera.aircraft_wxyz(th, bank),
        stale=stale,
    )


def task_node(snap: Snapshot, uid: int, alt_m: float) -> TaskNode | None:
    """The commanded route (search tour, formation path) or loiter circle, at the UAV's height."""
    msg = snap.commanded.get(uid)
    if isinstance(msg, SearchCommand | FormationCommand):
        wp = np.asarray(msg.waypoints_m, dtype=float).reshape(-1, 2)
        if isinstance(msg, FormationCommand) and msg.closed and len(wp) > 1:
            wp = np.vstack((wp, wp[:1]))
        pts = np.column_stack((wp, np.full(len(wp), alt_m)))
        return TaskNode(uid, "route", pts, msg)
    if isinstance(msg, LoiterCommand):
        return TaskNode(uid, "loiter", circle(msg.centre_m, msg.radius_m, alt_m), msg)
    return None


def payload_of(snap: Snapshot, uid: int) -> tuple[float, float, float, str, str, bool]:
    """(azimuth, elevation, hfov, sensor, polarity, reported) of a UAV's payload; the agent's
    initial gimbal before its first #302 status arrived."""
    p: PayloadStatus | None = snap.payload.get(uid)
    if p is None:
        return (*DEFAULT_GIMBAL, "eo", "white_hot", False)
    return (p.azimuth_rad, p.elevation_rad, p.hfov_rad, p.sensor, p.ir_polarity, True)


def pose_of(node: UavNode, snap: Snapshot, aspect: float = 4.0 / 3.0) -> camera.CameraPose:
    """The sensor camera of a UAV node (gimbal from its payload status)."""
    az, el, fov, *_ = payload_of(snap, node.uid)
    x, y, z = node.position
    return camera.gimbal_pose(x, y, z, node.theta_rad, az, el, fov, aspect)


def targets_of(snap: Snapshot, truth: bool) -> tuple[TargetNode, ...]:
    """Found targets where the GCS was told they are; with ``truth`` every true target too."""
    out = {
        tid: TargetNode(tid, np.array((float(x), float(y), TARGET_HEIGHT_M)), True)
        for tid, (x, y, *_rest) in snap.found.items()
    }
    if truth:
        for tid, row in zip(snap.target_ids, snap.targets, strict=True):
            pos = np.array((float(row[0]), float(row[1]), TARGET_HEIGHT_M))
            out[tid] = TargetNode(tid, pos, tid in snap.found)
    return tuple(out[k] for k in sorted(out))


def build_frame(
    snap: Snapshot, static: StaticScene, view: ViewFlags, extrapolate: bool = True
) -> Frame:
    """The dynamic scene of one snapshot for one view."""
    uavs = []
    tasks = {}
    for uid in snap.uav_ids:
        alt = static.alt_m.get(uid, DEFAULT_ALT_M)
        node = uav_node(snap, uid, alt, extrapolate)
        if node is None:
            continue
        uavs.append(node)
        task = task_node(snap, uid, alt)
        if task is not None:
            tasks[uid] = task
    frustums = frustums_of(snap, uavs) if view.sensor else {}
    fseg = [frustums[u.uid] for u in uavs if u.uid in frustums]
    frustum_segments = np.concatenate(fseg).astype(np.float32) if fseg else np.zeros((0, 2, 3))
    centres = np.asarray(snap.search_centres, dtype=float).reshape(-1, 2)
    visited = np.asarray(snap.search_visited, dtype=bool).reshape(-1)
    obstacles = np.asarray(snap.obstacles, dtype=float).reshape(-1, 5)
    return Frame(
        seq=snap.seq,
        t_s=snap.t_s,
        uavs=tuple(uavs),
        tasks=tasks,
        obstacles=obstacles[:, [0, 1, 4]].copy(),
        targets=targets_of(snap, view.truth),
        search_points=np.column_stack((centres, np.full(len(centres), 3.0))),
        search_visited=visited,
        search_progress=float(visited.mean()) if len(visited) else 0.0,
        coverage_fraction=float(snap.coverage_fraction) if view.truth else None,
        frustums=frustums,
        fleet=fleet_of(uavs),
        frustum_segments=_ro(np.asarray(frustum_segments, dtype=np.float32)),
    )


def frustums_of(snap: Snapshot, uavs: list[UavNode], max_range_m: float = 8000.0) -> dict:
    """uid → view-pyramid segments (8, 2, 3) of every UAV with a payload status."""
    have = [u for u in uavs if u.uid in snap.payload]
    if not have:
        return {}
    gim = np.array([payload_of(snap, u.uid)[:3] for u in have])
    seg = camera.frustums_batch(
        np.array([u.position for u in have]),
        np.array([u.theta_rad for u in have]),
        gim[:, 0],
        gim[:, 1],
        gim[:, 2],
        max_range_m=max_range_m,
    )
    return {u.uid: seg[k] for k, u in enumerate(have)}


@dataclass(frozen=True)
class SensorSpec:
    """What the sensor camera of one UAV shows: its pose, the sensor, the targets in view."""

    uid: int
    pose: camera.CameraPose
    sensor: str  # "eo" | "ir"
    polarity: str  # "white_hot" | "black_hot"
    reported: bool  # a payload status has arrived (else the initial gimbal is assumed)
    in_view: tuple[TargetNode, ...]  # true targets inside the field of view


def sensor_spec(
    snap: Snapshot,
    static: StaticScene,
    uid: int,
    aspect: float = 4.0 / 3.0,
    max_range_m: float = 15_000.0,
    extrapolate: bool = True,
) -> SensorSpec | None:
    """The sensor camera of ``uid``: the physical targets its field of view holds (what the
    camera sees), None while the GCS has no report of that UAV."""
    node = uav_node(snap, uid, static.alt_m.get(uid, DEFAULT_ALT_M), extrapolate)
    if node is None:
        return None
    az, el, fov, sensor, polarity, reported = payload_of(snap, uid)
    x, y, z = node.position
    pose = camera.gimbal_pose(x, y, z, node.theta_rad, az, el, fov, aspect)
    targets = np.asarray(snap.targets, dtype=float).reshape(-1, 4)
    pts = np.column_stack((targets[:, :2], np.full(len(targets), TARGET_HEIGHT_M)))
    mask = camera.in_view(pose, pts, max_range_m) if len(pts) else np.zeros(0, bool)
    seen = tuple(
        TargetNode(tid, pts[k], tid in snap.found)
        for k, tid in enumerate(snap.target_ids)
        if mask[k]
    )
    return SensorSpec(uid, pose, sensor, polarity, reported, seen)


class TrailBuffer:
    """The last ``length`` reported positions per UAV (appended when a new report arrives)."""

    def __init__(self, length: int = 120) -> None:
        self.length = length
        self._points: dict[int, deque] = {}
        self._last_t: dict[int, float] = {}

    def update(self, snap: Snapshot, static: StaticScene) -> set[int]:
        """Append the new reports of ``snap``; the ids of the UAVs whose trail grew."""
        grown = set()
        for uid, rep in snap.reports.items():
            if self._last_t.get(uid) == rep.t_s:
                continue
            self._last_t[uid] = rep.t_s
            q = self._points.setdefault(uid, deque(maxlen=self.length))
            q.append((rep.x_m, rep.y_m, rep.alt_m))
            grown.add(uid)
        return grown

    def segments(self, uid: int) -> np.ndarray:
        return polyline_segments(np.array(self._points.get(uid, ()), dtype=float))

    def all_segments(self) -> np.ndarray:
        """Every UAV's trail (in id order) as one (m, 2, 3) float32 array (one line node)."""
        parts = [self.segments(uid) for uid in sorted(self._points)]
        parts = [p for p in parts if len(p)]
        if not parts:
            return np.zeros((0, 2, 3), np.float32)
        return np.concatenate(parts).astype(np.float32)


@dataclass(frozen=True)
class Palette:
    """Colours of one rendering (RGB 0–255)."""

    name: str
    sky: tuple[int, int, int]
    ground: tuple[int, int, int]
    grid: tuple[int, int, int]
    area: tuple[int, int, int]
    obstacle: tuple[int, int, int]
    target: tuple[int, int, int]
    target_found: tuple[int, int, int]
    uav: tuple[int, int, int]
    uav_selected: tuple[int, int, int]
    uav_stale: tuple[int, int, int]
    route: tuple[int, int, int]
    trail: tuple[int, int, int]
    frustum: tuple[int, int, int]


PALETTES = {
    "map": Palette(
        "map",
        (235, 240, 245),
        (196, 204, 168),
        (150, 150, 140),
        (40, 90, 200),
        (220, 70, 60),
        (250, 200, 0),
        (255, 140, 0),
        (40, 120, 230),
        (230, 30, 200),
        (140, 140, 140),
        (120, 60, 200),
        (30, 160, 255),
        (255, 255, 0),
    ),
    "eo": Palette(
        "eo",
        (170, 200, 230),
        (120, 140, 95),
        (100, 115, 80),
        (200, 200, 200),
        (150, 110, 90),
        (255, 210, 40),
        (255, 210, 40),
        (220, 220, 230),
        (220, 220, 230),
        (160, 160, 160),
        (0, 0, 0),
        (0, 0, 0),
        (0, 0, 0),
    ),
    "ir_white_hot": Palette(
        "ir_white_hot",
        (12, 12, 12),
        (45, 45, 45),
        (60, 60, 60),
        (80, 80, 80),
        (25, 25, 25),
        (255, 255, 255),
        (255, 255, 255),
        (200, 200, 200),
        (200, 200, 200),
        (120, 120, 120),
        (0, 0, 0),
        (0, 0, 0),
        (0, 0, 0),
    ),
    "ir_black_hot": Palette(
        "ir_black_hot",
        (235, 235, 235),
        (200, 200, 200),
        (185, 185, 185),
        (170, 170, 170),
        (225, 225, 225),
        (0, 0, 0),
        (0, 0, 0),
        (50, 50, 50),
        (50, 50, 50),
        (120, 120, 120),
        (0, 0, 0),
        (0, 0, 0),
        (0, 0, 0),
    ),
}


def sensor_palette(sensor: str, polarity: str) -> Palette:
    """EO colours, or the thermal palette (hot targets white, or black for black-hot)."""
    if sensor != "ir":
        return PALETTES["eo"]
    return PALETTES["ir_black_hot" if polarity == "black_hot" else "ir_white_hot"]


def aircraft_mesh(span_m: float = 120.0) -> tuple[np.ndarray, np.ndarray]:
    """A flat aircraft glyph in the body frame (x nose, y left, z up): fuselage, wings, tail
    (vertices (n, 3), triangle faces (k, 3)); drawn ``span_m`` wide so it reads at area scale."""
    s = span_m / 2
    v = np.array(
        [
            (1.0, 0.0, 0.0),  # 0 nose
            (-0.9, 0.08, 0.0),  # 1 tail left
            (-0.9, -0.08, 0.0),  # 2 tail right
            (0.15, 0.0, 0.0),  # 3 wing root front
            (-0.25, 1.0, 0.0),  # 4 left tip
            (-0.25, -1.0, 0.0),  # 5 right tip
            (-0.35, 0.0, 0.0),  # 6 wing root back
            (-0.7, 0.0, 0.0),  # 7 tailplane front
            (-1.0, 0.4, 0.0),  # 8 tailplane left
            (-1.0, -0.4, 0.0),  # 9 tailplane right
            (-1.0, 0.0, 0.35),  # 10 fin top
            (-0.75, 0.0, 0.0),  # 11 fin front
            (-1.0, 0.0, 0.0),  # 12 fin root back
        ]
    )
    f = np.array([(0, 1, 2), (3, 4, 6), (3, 6, 5), (7, 8, 9), (11, 12, 10)], dtype=np.uint32)
    return v * s, f
