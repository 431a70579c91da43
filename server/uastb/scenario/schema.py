"""Scenario data model: area, obstacles, targets, UAVs, sensing, routes, mission."""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from uastb.autonomy.polygon import signed_area
from uastb.domain.defaults import DEFAULT_ALT_M, DEFAULT_BINGO_PCT
from uastb.geo import LocalFrame, bearing_deg_to_theta_rad

G_MPS2 = 9.80665
"""Standard gravity (m/s²) for the coordinated-turn relations of algorithms.md §6."""

_CONFIG = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)


class SpecError(ValueError):
    """A validation failure that knows where, relative to the model raising it, the fault lies.

    `loc` is a path of field names and indices (e.g. ("matrices", 1)); the XML loader appends it
    to pydantic's location to point at the offending element.
    """

    def __init__(self, loc: tuple[str | int, ...], msg: str) -> None:
        self.loc = loc
        self.msg = msg
        path = ".".join(str(p) for p in loc)
        super().__init__(f"{path}: {msg}" if path else msg)


class GeoPoint(BaseModel):
    """A WGS-84 position in degrees."""

    model_config = _CONFIG
    lon_deg: float = Field(ge=-180.0, le=180.0)
    lat_deg: float = Field(ge=-90.0, le=90.0)


class UavLimitsSpec(BaseModel):
    """Speed and bank limits of a fixed-wing UAV (algorithms.md §6)."""

    model_config = _CONFIG
    cruise_mps: float = 30.0
    v_min_mps: float = 22.0
    v_max_mps: float = 40.0
    bank_max_deg: float = 30.0

    @model_validator(mode="after")
    def _check(self) -> UavLimitsSpec:
        if not 0.0 < self.v_min_mps < self.cruise_mps < self.v_max_mps:
            raise SpecError((), "need 0 < v_min_mps < cruise_mps < v_max_mps")
        if not 0.0 < self.bank_max_deg < 80.0:
            raise SpecError(("bank_max_deg",), "bank_max_deg must be in (0, 80)")
        return self

    @property
    def omega_max_rps(self) -> float:
        """Maximum turn rate ω_max = g·tan(φ_max)/V at cruise (rad/s, §6)."""
        return G_MPS2 * math.tan(math.radians(self.bank_max_deg)) / self.cruise_mps

    @property
    def min_turn_radius_m(self) -> float:
        """Minimum turn radius R_min = V²/(g·tan φ_max) at cruise (m, §6)."""
        return self.cruise_mps**2 / (G_MPS2 * math.tan(math.radians(self.bank_max_deg)))


class UavSpec(BaseModel):
    """One UAV: identity, initial state (bearing in degrees), limits and sensor footprint."""

    model_config = _CONFIG
    id: int = Field(ge=1)
    name: str
    start: GeoPoint
    alt_m: float = DEFAULT_ALT_M
    bearing_deg: float = Field(ge=-360.0, le=360.0)
    speed_mps: float = 30.0
    limits: UavLimitsSpec = UavLimitsSpec()
    sensor_radius_m: float = Field(default=750.0, gt=0.0)
    body_radius_m: float = Field(default=1.5, gt=0.0)
    endurance_s: float = Field(default=14400.0, gt=0.0)  # flight time at cruise, full tank
    bingo_pct: float = Field(
        default=DEFAULT_BINGO_PCT, ge=0.0, lt=100.0
    )  # energy left to return on

    @model_validator(mode="after")
    def _check(self) -> UavSpec:
        lim = self.limits
        if not lim.v_min_mps <= self.speed_mps <= lim.v_max_mps:
            raise SpecError(
                ("speed_mps",),
                f"speed_mps={self.speed_mps} outside [{lim.v_min_mps}, {lim.v_max_mps}]",
            )
        return self

    @property
    def theta_rad(self) -> float:
        """Initial model heading θ (CCW from east), from the bearing."""
        return float(bearing_deg_to_theta_rad(self.bearing_deg))


class ObstacleSpec(BaseModel):
    """A circular obstacle, optionally moving at constant velocity and appearing at a time."""

    model_config = _CONFIG
    id: str = Field(min_length=1)
    center: GeoPoint
    radius_m: float = Field(gt=0.0)
    velocity_east_mps: float = 0.0
    velocity_north_mps: float = 0.0
    appears_at_s: float | None = Field(default=None, ge=0.0)


class TargetSpec(BaseModel):
    """A ground target (optionally moving) to be found by the search."""

    model_config = _CONFIG
    id: str = Field(min_length=1)
    name: str
    position: GeoPoint
    velocity_east_mps: float = 0.0
    velocity_north_mps: float = 0.0


class SearchAreaSpec(BaseModel):
    """The search area: a simple polygon of geodetic vertices (not closed: last ≠ first)."""

    model_config = _CONFIG
    polygon: tuple[GeoPoint, ...] = Field(min_length=3)

    @model_validator(mode="after")
    def _check(self) -> SearchAreaSpec:
        pts = [(p.lon_deg, p.lat_deg) for p in self.polygon]
        bad = _self_intersection(pts)
        if bad is not None:
            i, j = bad
            raise SpecError(("polygon", j), f"polygon edge {i}-{i + 1} crosses edge {j}-{j + 1}")
        if abs(signed_area(pts)) <= 1e-12:
            raise SpecError(("polygon",), "polygon has zero area")
        return self

    def lonlat_array(self) -> np.ndarray:
        """Vertices as an (n, 2) array of (lon_deg, lat_deg)."""
        return np.array([(p.lon_deg, p.lat_deg) for p in self.polygon], dtype=float)


class SensingSpec(BaseModel):
    """Switching sensing/communication matrices S_k, leader access b_k and K_c (§2.3, §5.5)."""

    model_config = _CONFIG
    switch_period_s: float = Field(default=2.0, gt=0.0)
    schedule: Literal["cyclic", "random"] = "cyclic"
    matrices: tuple[tuple[tuple[int, ...], ...], ...] = Field(min_length=1)
    leader_access: tuple[tuple[int, ...], ...]
    kc: tuple[tuple[float, float], tuple[float, float]] = ((1.0, 0.0), (0.0, 1.0))

    @model_validator(mode="after")
    def _check(self) -> SensingSpec:
        n = len(self.matrices[0])
        for k, m in enumerate(self.matrices):
            _check_matrix(k, m, n)
        if len(self.leader_access) != len(self.matrices):
            raise SpecError(
                ("leader_access",),
                f"{len(self.leader_access)} leader vectors for {len(self.matrices)} matrices",
            )
        for k, b in enumerate(self.leader_access):
            if len(b) != n:
                raise SpecError(
                    ("leader_access", k), f"leader vector has {len(b)} entries, not {n}"
                )
            if any(v not in (0, 1) for v in b):
                raise SpecError(("leader_access", k), "leader vector must be binary (0/1)")
        kc = np.asarray(self.kc, dtype=float)
        if np.any(kc < 0.0) or not np.allclose(kc.sum(axis=1), 1.0, atol=1e-9):
            raise SpecError(("kc",), "kc must be non-negative with rows summing to 1")
        return self

    @property
    def size(self) -> int:
        """Number of UAVs n (matrix dimension)."""
        return len(self.matrices[0])

    def matrix_arrays(self) -> list[np.ndarray]:
        """S_k as (n, n) int arrays; row = receiver, column = source."""
        return [np.array(m, dtype=int) for m in self.matrices]

    def leader_arrays(self) -> list[np.ndarray]:
        """b_k as (n,) int arrays (1 where the UAV has the reference/virtual leader)."""
        return [np.array(b, dtype=int) for b in self.leader_access]

    def kc_array(self) -> np.ndarray:
        """K_c as a (2, 2) float array."""
        return np.array(self.kc, dtype=float)


class SlotSpec(BaseModel):
    """A formation slot: along-track l and cross-track d (positive = left of travel), metres."""

    model_config = _CONFIG
    uav_id: int = Field(ge=1)
    along_m: float
    cross_m: float


class FormationSpec(BaseModel):
    """A named formation shape: one slot per participating UAV."""

    model_config = _CONFIG
    id: str = Field(min_length=1)
    slots: tuple[SlotSpec, ...] = Field(min_length=1)

    @model_validator(mode="after")
    def _check(self) -> FormationSpec:
        dup = _first_duplicate(s.uav_id for s in self.slots)
        if dup is not None:
            raise SpecError(("slots", dup[0]), f"UAV {dup[1]} has more than one slot")
        return self


class RouteSpec(BaseModel):
    """A formation route through geodetic waypoints, flown at speed_mps."""

    model_config = _CONFIG
    id: str = Field(min_length=1)
    name: str = ""
    waypoints: tuple[GeoPoint, ...] = Field(min_length=2)
    closed: bool = False
    speed_mps: float = Field(default=30.0, gt=0.0)

    @model_validator(mode="after")
    def _check(self) -> RouteSpec:
        if self.closed and len(self.waypoints) < 3:
            raise SpecError(("waypoints",), "a closed route needs at least 3 waypoints")
        return self


class PhaseSpec(BaseModel):
    """One mission phase: search the area, loiter over found targets, or fly a formation route."""

    model_config = _CONFIG
    kind: Literal["search", "loiter", "formation"]
    until: Literal["area_searched", "targets_found", "either"] = "either"
    route: str | None = None
    formation: str | None = None
    laps: int = Field(default=1, ge=1)
    duration_s: float | None = Field(default=None, gt=0.0)
    start_at_s: float | None = Field(default=None, ge=0.0)

    @model_validator(mode="after")
    def _check(self) -> PhaseSpec:
        only = {"until": "search", "route": "formation", "formation": "formation"}
        only |= {"laps": "formation", "duration_s": "loiter"}
        for name, kind in only.items():
            if name in self.model_fields_set and self.kind != kind:
                if getattr(self, name) is not None:
                    raise SpecError((name,), f"'{name}' applies only to {kind} phases")
        if self.kind == "formation":
            for name in ("route", "formation"):
                if getattr(self, name) is None:
                    raise SpecError((name,), f"a formation phase needs '{name}'")
        return self


class PlannerSpec(BaseModel):
    """Real-time trajectory planner settings (algorithms.md §1)."""

    model_config = _CONFIG
    period_s: float = Field(default=1.0, gt=0.0)
    safety_margin_m: float = Field(default=100.0, ge=0.0)
    heading_limit_deg: float = Field(default=70.0, gt=0.0, lt=90.0)
    index: Literal["length", "bend"] = "length"
    sensing_range_m: float = Field(default=3000.0, gt=0.0)
    uav_separation_m: float = Field(default=150.0, ge=0.0)


class ControlSpec(BaseModel):
    """Formation/consensus control settings (algorithms.md §2)."""

    model_config = _CONFIG
    lookahead_m: float = Field(default=150.0, gt=0.0)
    consensus_gain_per_s: float = Field(default=0.2, gt=0.0)
    correction_max_mps: float = Field(default=10.0, ge=0.0)
    loiter_radius_m: float = Field(default=450.0, gt=0.0)


class LinkSpec(BaseModel):
    """The inter-UAV data link beyond S(t): delay, random loss, range (None = unlimited)."""

    model_config = _CONFIG
    latency_s: float = Field(0.0, ge=0.0, le=10.0)
    loss: float = Field(0.0, ge=0.0, lt=1.0)
    range_m: float | None = Field(None, gt=0.0)


class SimSpec(BaseModel):
    """Simulation clock, duration, random seed and state-publication rate."""

    model_config = _CONFIG
    dt_s: float = Field(default=0.25, gt=0.0)
    duration_s: float = Field(default=4000.0, gt=0.0)
    seed: int = Field(default=1, ge=0)
    state_rate_hz: float = Field(default=4.0, gt=0.0)

    @model_validator(mode="after")
    def _check(self) -> SimSpec:
        if self.dt_s > self.duration_s:
            raise SpecError(("dt_s",), "dt_s exceeds duration_s")
        return self


class Scenario(BaseModel):
    """A complete test-bed scenario; UAV order defines the rows of the sensing matrices."""

    model_config = _CONFIG
    name: str = Field(min_length=1)
    description: str = ""
    origin: GeoPoint | None = None
    sim: SimSpec = SimSpec()
    area: SearchAreaSpec
    obstacles: tuple[ObstacleSpec, ...] = ()
    targets: tuple[TargetSpec, ...] = ()
    uavs: tuple[UavSpec, ...] = Field(min_length=1)
    sensing: SensingSpec | None = None
    formations: tuple[FormationSpec, ...] = ()
    routes: tuple[RouteSpec, ...] = ()
    phases: tuple[PhaseSpec, ...] = ()
    planner: PlannerSpec = PlannerSpec()
    control: ControlSpec = ControlSpec()
    links: LinkSpec = LinkSpec()

    @model_validator(mode="after")
    def _check(self) -> Scenario:
        for field in ("uavs", "obstacles", "targets", "routes", "formations"):
            dup = _first_duplicate(item.id for item in getattr(self, field))
            if dup is not None:
                what = "UAV" if field == "uavs" else field[:-1]
                raise SpecError((field, dup[0], "id"), f"duplicate {what} id {dup[1]!r}")
        self._check_sensing()
        self._check_formations()
        self._check_phases()
        return self

    def _check_sensing(self) -> None:
        if self.sensing is not None and self.sensing.size != len(self.uavs):
            raise SpecError(
                ("sensing", "matrices", 0),
                f"sensing matrices are {self.sensing.size}x{self.sensing.size} "
                f"but the scenario has {len(self.uavs)} UAVs",
            )

    def _check_formations(self) -> None:
        ids = {u.id for u in self.uavs}
        for i, f in enumerate(self.formations):
            for j, slot in enumerate(f.slots):
                if slot.uav_id not in ids:
                    raise SpecError(
                        ("formations", i, "slots", j, "uav_id"),
                        f"formation {f.id!r} slot refers to unknown UAV {slot.uav_id}",
                    )

    def _check_phases(self) -> None:
        routes = {r.id for r in self.routes}
        forms = {f.id for f in self.formations}
        for i, p in enumerate(self.phases):
            if p.kind != "formation":
                continue
            if p.route not in routes:
                raise SpecError(("phases", i, "route"), f"unknown route {p.route!r}")
            if p.formation not in forms:
                raise SpecError(("phases", i, "formation"), f"unknown formation {p.formation!r}")
            if self.sensing is None:
                raise SpecError(("phases", i), "a formation phase needs a <sensing> section")

    def frame(self) -> LocalFrame:
        """Local ENU frame: at the origin if given, else at the mean of the area's vertices."""
        if self.origin is not None:
            return LocalFrame(self.origin.lon_deg, self.origin.lat_deg)
        return LocalFrame.centred_on(self.area.lonlat_array())

    def uav_index(self, uav_id: int) -> int:
        """Row/column of UAV `uav_id` in the sensing matrices (UAVs in listed order)."""
        for i, u in enumerate(self.uavs):
            if u.id == uav_id:
                return i
        raise KeyError(f"no UAV with id {uav_id}")

    def route(self, route_id: str) -> RouteSpec:
        """The route with id `route_id`."""
        return _by_id(self.routes, route_id, "route")

    def formation(self, formation_id: str) -> FormationSpec:
        """The formation with id `formation_id`."""
        return _by_id(self.formations, formation_id, "formation")


def _check_matrix(k: int, m: tuple[tuple[int, ...], ...], n: int) -> None:
    """Square n×n, binary, unit diagonal (s_ii ≡ 1, §2.3)."""
    loc = ("matrices", k)
    if len(m) != n or any(len(row) != n for row in m):
        shape = f"{len(m)} rows of lengths {sorted({len(r) for r in m})}"
        raise SpecError(loc, f"matrix {k + 1} must be {n}x{n} like matrix 1 (got {shape})")
    if any(v not in (0, 1) for row in m for v in row):
        raise SpecError(loc, f"matrix {k + 1} must be binary (entries 0 or 1)")
    if any(m[i][i] != 1 for i in range(n)):
        raise SpecError(loc, f"matrix {k + 1} must have a unit diagonal (s_ii = 1)")


def _first_duplicate(values: Iterable[object]) -> tuple[int, object] | None:
    """Index and value of the first repeated element, or None."""
    seen: set[object] = set()
    for i, v in enumerate(values):
        if v in seen:
            return i, v
        seen.add(v)
    return None


def _by_id(items: tuple, item_id: str, what: str):
    for item in items:
        if item.id == item_id:
            return item
    raise KeyError(f"no {what} with id {item_id!r}")


def _self_intersection(pts: list[tuple[float, float]]) -> tuple[int, int] | None:
    """First pair (i, j) of non-adjacent polygon edges that intersect, else None (O(n²))."""
    n = len(pts)
    edges = [(pts[i], pts[(i + 1) % n]) for i in range(n)]
    for i in range(n):
        for j in range(i + 1, n):
            if j == i + 1 or (i == 0 and j == n - 1):
                continue
            if _segments_intersect(*edges[i], *edges[j]):
                return i, j
    return None


def _segments_intersect(p1, p2, q1, q2) -> bool:
    """Closed-segment intersection by orientation tests."""

    def orient(a, b, c) -> float:
        return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])

    def on_seg(a, b, c) -> bool:
        return min(a[0], b[0]) <= c[0] <= max(a[0], b[0]) and min(a[1], b[1]) <= c[1] <= max(
            a[1], b[1]
        )

    d1, d2 = orient(q1, q2, p1), orient(q1, q2, p2)
    d3, d4 = orient(p1, p2, q1), orient(p1, p2, q2)
    if ((d1 > 0) != (d2 > 0)) and ((d3 > 0) != (d4 > 0)) and 0 not in (d1, d2, d3, d4):
        return True
    return any(
        d == 0 and on_seg(a, b, c)
        for d, a, b, c in ((d1, q1, q2, p1), (d2, q1, q2, p2), (d3, p1, p2, q1), (d4, p1, p2, q2))
    )
