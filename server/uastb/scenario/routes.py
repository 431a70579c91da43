"""Route XML files (xml_routes/): hardened parsing, XSD, RouteDoc, semantic checks, positions."""

from __future__ import annotations

import bisect
import functools
import math
import re
import threading
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from lxml import etree
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from uastb.autonomy.path import ReferencePath
from uastb.autonomy.polygon import distance_to_boundary, points_in_polygon
from uastb.resources import routes_dir
from uastb.scenario.loader import _attrs, _loc_text, _local, _parser, first_validation_error
from uastb.scenario.schema import FormationSpec, Scenario, SpecError

NS = "urn:uastb:route:1"
MAX_BYTES = 256 * 1024
"""Largest route document accepted (bytes)."""

Loc = tuple[str | int, ...]
ErrorKind = Literal["size", "syntax", "doctype", "schema", "semantic"]
_CONFIG = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)
_LXML_WHERE = re.compile(r", line \d+, column \d+$")
_NO_DTD = "DOCTYPE declarations are not allowed (entity expansion / external entity risk)"
_DOCTYPES = tuple(
    re.compile(re.escape("<!DOCTYPE".encode(enc)), re.IGNORECASE)
    for enc in ("utf-8", "utf-16-le", "utf-16-be", "utf-32-le", "utf-32-be")
)


# ---------------------------------------------------------------------------------- errors
@dataclass(frozen=True)
class Problem:
    """One semantic problem: model location (e.g. ("waypoints", 2)) and a readable reason."""

    loc: Loc
    reason: str


class RouteError(ValueError):
    """A route that cannot be accepted: `str(e)` is "source:line:column: reason".

    `kind` is "size", "syntax", "doctype", "schema" or "semantic"; line and column are 1-based
    (None for a size error, which has no position). `problems` lists every semantic problem as
    (line, column, reason), first one first; the reason of the error is the first of them.
    """

    def __init__(
        self,
        source: str,
        line: int | None,
        column: int | None,
        reason: str,
        kind: ErrorKind = "schema",
        problems: tuple[tuple[int | None, int | None, str], ...] = (),
    ) -> None:
        self.source = source
        self.line = line
        self.column = column
        self.reason = reason
        self.kind = kind
        self.problems = problems
        super().__init__(str(self))

    def __str__(self) -> str:
        if self.line is None:
            return f"{self.source}: {self.reason}"
        return f"{self.source}:{self.line}:{self.column}: {self.reason}"


# ---------------------------------------------------------------------------------- model
class WaypointDoc(BaseModel):
    """A route waypoint; alt_m and speed_mps override the route's values when given."""

    model_config = _CONFIG
    lon_deg: float = Field(ge=-180.0, le=180.0)
    lat_deg: float = Field(ge=-90.0, le=90.0)
    alt_m: float | None = None
    speed_mps: float | None = Field(default=None, gt=0.0)


class LoiterDoc(BaseModel):
    """A loiter zone: circle of radius_m about the centre, flown ccw (default) or cw."""

    model_config = _CONFIG
    lon_deg: float = Field(ge=-180.0, le=180.0)
    lat_deg: float = Field(ge=-90.0, le=90.0)
    radius_m: float = Field(gt=0.0)
    direction: Literal["ccw", "cw"] = "ccw"
    duration_s: float | None = Field(default=None, gt=0.0)


class RouteDoc(BaseModel):
    """An uploaded route: waypoints, optional loiter zones, optional formation (ref or inline)."""

    model_config = _CONFIG
    name: str = Field(min_length=1, max_length=80)
    closed: bool = False
    speed_mps: float = Field(default=30.0, gt=0.0)
    waypoints: tuple[WaypointDoc, ...] = Field(min_length=2)
    loiters: tuple[LoiterDoc, ...] = ()
    formation_ref: str | None = None
    formation: FormationSpec | None = None

    @model_validator(mode="after")
    def _check(self) -> RouteDoc:
        if self.closed and len(self.waypoints) < 3:
            raise SpecError(("waypoints",), "a closed route needs at least 3 waypoints")
        if self.formation_ref is not None and self.formation is not None:
            raise SpecError(("formation",), "a formation has either ref= or id= with slots")
        return self

    @property
    def formation_id(self) -> str | None:
        """The id of the formation flown: the reference or the inline formation's id."""
        return self.formation.id if self.formation is not None else self.formation_ref

    def lonlat(self) -> np.ndarray:
        """Waypoints as an (n, 2) array of (lon_deg, lat_deg)."""
        return np.array([(w.lon_deg, w.lat_deg) for w in self.waypoints], dtype=float)


@dataclass(frozen=True)
class RouteLimits:
    """Tolerances of the semantic checks (R_min is the UAVs' minimum turn radius, §6)."""

    area_margin_m: float = 0.0
    """Waypoints and loiter centres must be at least this far inside the search area."""
    obstacle_margin_m: float = 0.0
    """Extra clearance added to every obstacle radius."""
    min_spacing_turn_radii: float = 2.0
    """Consecutive waypoints at least this many R_min apart."""
    max_spacing_m: float = 50_000.0
    loiter_turn_radii: float = 1.2
    """Loiter radius at least this many R_min."""


# ---------------------------------------------------------------------------------- parsing
def schema_path() -> Path:
    """Location of route.xsd: xml_routes/ of the checkout or the wheel's package data."""
    return routes_dir() / "route.xsd"


_SCHEMA_LOCK = threading.Lock()


@functools.cache
def _xml_schema() -> etree.XMLSchema:
    return etree.XMLSchema(etree.parse(str(schema_path()), _parser()))


def parse_route(data: bytes | str, source: str = "upload") -> RouteDoc:
    """Parse and XSD-validate route XML into a RouteDoc; raises RouteError (no scenario checks)."""
    return _parse(data, source)[0]


def validate_route(
    data: bytes | str,
    scenario: Scenario,
    source: str = "upload",
    limits: RouteLimits | None = None,
) -> RouteDoc:
    """parse_route plus check_route against `scenario`; the first problem (in document order)
    becomes the RouteError, at the line and column of the offending element."""
    route, where = _parse(data, source)
    problems = route_problems(route, scenario, limits or RouteLimits())
    if not problems:
        return route
    located = sorted(
        ((*where.at(p.loc), p.reason) for p in problems), key=lambda t: (t[0] or 0, t[1] or 0)
    )
    line, column, reason = located[0]
    if len(located) > 1:
        reason += f" (and {len(located) - 1} more)"
    raise RouteError(source, line, column, reason, "semantic", tuple(located))


def _parse(data: bytes | str, source: str) -> tuple[RouteDoc, _Where]:
    raw = data.encode("utf-8") if isinstance(data, str) else bytes(data)
    root = _parse_xml(raw, source)
    srcmap = _SourceMap(raw, root)
    if root.tag != f"{{{NS}}}route":  # say what is expected, not the validator's root message
        qname = etree.QName(root)
        got = f"<{qname.localname}>" + (
            f" in namespace {qname.namespace!r}" if qname.namespace else " with no namespace"
        )
        line, column = srcmap.element(root, None)
        raise RouteError(
            source,
            line,
            column,
            f'schema: the document must be <route xmlns="{NS}">, not {got}',
            "schema",
        )
    schema = _xml_schema()
    with _SCHEMA_LOCK:  # one shared validator; its error_log is per object, not per call
        err = None if schema.validate(root) else schema.error_log[0]
    if err is not None:
        line, column = srcmap.for_xsd_error(root, err)
        msg = err.message.replace("{" + NS + "}", "")
        raise RouteError(source, line, column, f"schema: {msg}", "schema")
    data_in, elements = _convert(root)
    where = _Where(srcmap, elements)
    bad = _formation_shape(elements.get(("formation",)))
    if bad is not None:
        line, column = srcmap.element(elements[("formation",)], bad[0])
        raise RouteError(source, line, column, f"formation: {bad[1]}", "schema")
    try:
        return RouteDoc.model_validate(data_in), where
    except ValidationError as exc:
        loc, msg = _first_error(exc)
        line, column = where.at(loc)
        text = f"{_loc_text(loc)}: {msg}" if loc else msg
        raise RouteError(source, line, column, text, "schema") from None


def _parse_xml(data: bytes, source: str) -> etree._Element:
    """Size limit, DOCTYPE refusal, then lxml with no DTD, no entities, no network."""
    if len(data) > MAX_BYTES:
        raise RouteError(
            source, None, None, f"document is {len(data)} bytes, limit {MAX_BYTES}", "size"
        )
    for pattern in _DOCTYPES:
        m = pattern.search(data)
        if m is not None:
            line, column = _byte_position(data, m.start())
            raise RouteError(source, line, column, _NO_DTD, "doctype")
    try:
        root = etree.fromstring(data, _parser())
    except etree.XMLSyntaxError as exc:
        line, column = exc.position if exc.position else (1, 1)
        msg = _LXML_WHERE.sub("", exc.msg or "syntax error")
        raise RouteError(
            source, max(line, 1), max(column, 1), f"malformed XML: {msg}", "syntax"
        ) from None
    except (etree.LxmlError, ValueError, LookupError) as exc:
        raise RouteError(source, 1, 1, f"malformed XML: {exc}", "syntax") from None
    if root is None:
        raise RouteError(source, 1, 1, "malformed XML: no root element", "syntax")
    docinfo = root.getroottree().docinfo
    if docinfo.doctype or docinfo.internalDTD is not None:
        raise RouteError(source, 1, 1, _NO_DTD, "doctype")
    return root


def _byte_position(data: bytes, offset: int) -> tuple[int, int]:
    """1-based (line, column) of a byte offset (columns counted in bytes)."""
    line_start = data.rfind(b"\n", 0, offset) + 1
    return data.count(b"\n", 0, offset) + 1, offset - line_start + 1


def _first_error(exc: ValidationError) -> tuple[Loc, str]:
    """Location and message of pydantic's first error (the scenario loader's reading)."""
    return first_validation_error(exc)


def _convert(root: etree._Element) -> tuple[dict[str, Any], dict[Loc, etree._Element]]:
    """Schema-valid tree → RouteDoc input plus {model loc: element}."""
    elements: dict[Loc, etree._Element] = {(): root}
    data: dict[str, Any] = _attrs(root)
    wps, loiters = [], []
    for el in root:
        tag = _local(el)
        if tag == "waypoint":
            elements[("waypoints", len(wps))] = el
            wps.append(_attrs(el))
        elif tag == "loiter":
            elements[("loiters", len(loiters))] = el
            loiters.append(_attrs(el))
        elif tag == "formation":
            elements[("formation",)] = elements[("formation_ref",)] = el
            _formation(el, data, elements)
    data["waypoints"], data["loiters"] = tuple(wps), tuple(loiters)
    return data, elements


def _formation(el: etree._Element, data: dict[str, Any], elements: dict) -> None:
    slots = []
    for j, s in enumerate(el):
        elements[("formation", "slots", j)] = s
        slots.append(_attrs(s, {"uav": "uav_id"}))
    ref, fid = el.get("ref"), el.get("id")
    if ref is not None:
        data["formation_ref"] = ref.strip()
    if fid is not None:
        data["formation"] = {"id": fid.strip(), "slots": tuple(slots)}


def _formation_shape(el: etree._Element | None) -> tuple[str | None, str] | None:
    """(attribute, reason) when a <formation> is neither a bare ref nor an id with slots."""
    if el is None:
        return None
    ref, fid, n_slots = el.get("ref"), el.get("id"), len(el)
    if ref is not None and (fid is not None or n_slots):
        return "ref", "give either ref= (a scenario formation) or id= with slots, not both"
    if ref is None and fid is None:
        return None, "needs ref= (a scenario formation) or id= with slots"
    if fid is not None and not n_slots:
        return "id", f"inline formation {fid.strip()!r} needs at least one <slot>"
    return None


# ---------------------------------------------------------------------------------- positions
_START_TAG = re.compile(r"<[^\s/>]+((?:\s+[^\s=/>]+\s*=\s*(?:\"[^\"]*\"|'[^']*'))*)\s*/?>")
_ATTR = re.compile(r"\s+([^\s=/>]+)\s*=\s*(?:\"[^\"]*\"|'[^']*')")
_ATTR_IN_MSG = re.compile(r"attribute '([^']+)'")


class _SourceMap:
    """1-based (line, column) of every element's start tag and attributes, read from the text
    (lxml's sourceline is the line where a start tag *ends*, and it has no columns)."""

    def __init__(self, raw: bytes, root: etree._Element) -> None:
        self._index = {el: i for i, el in enumerate(root.iter(etree.Element))}
        self._text = _decode(raw, root.getroottree().docinfo.encoding)
        starts = _start_tags(self._text) if self._text is not None else []
        self._starts = starts if len(starts) == len(self._index) else None
        text = self._text or ""
        self._line_starts = [0] + [m.end() for m in re.finditer("\n", text)]

    def _position(self, offset: int) -> tuple[int, int]:
        k = bisect.bisect_right(self._line_starts, offset) - 1
        return k + 1, offset - self._line_starts[k] + 1

    def element(self, el: etree._Element, attr: str | None = None) -> tuple[int, int]:
        """Start of `el` (or of its attribute `attr`, when present)."""
        i = self._index.get(el)
        if self._starts is None or i is None or self._text is None:
            return (el.sourceline or 1), 1
        start = self._starts[i]
        if attr is not None:
            m = _START_TAG.match(self._text, start)
            if m is not None:
                for a in _ATTR.finditer(m.group(1)):
                    if a.group(1) == attr:
                        return self._position(m.start(1) + a.start(1))
        return self._position(start)

    def for_xsd_error(self, root: etree._Element, err: Any) -> tuple[int, int]:
        """Position of an XSD error: its element (found by the error's XPath), its attribute."""
        el = None
        try:
            found = root.getroottree().xpath(err.path) if err.path else []
            el = found[0] if found and isinstance(found[0], etree._Element) else None
        except (etree.XPathError, TypeError, ValueError):
            el = None
        if el is None:
            return (err.line or 1), max(err.column or 0, 1)
        m = _ATTR_IN_MSG.search(err.message)
        return self.element(el, m.group(1) if m else None)


def _decode(raw: bytes, encoding: str | None) -> str | None:
    try:
        return raw.decode(encoding or "utf-8", errors="replace")
    except LookupError:
        return None


def _start_tags(text: str) -> list[int]:
    """Offsets of every start tag in document order (the document is well-formed)."""
    out: list[int] = []
    skips = (("<!--", "-->"), ("<![CDATA[", "]]>"), ("<?", "?>"))
    i = text.find("<")
    while i >= 0:
        for opener, closer in skips:
            if text.startswith(opener, i):
                end = text.find(closer, i + len(opener))
                i = len(text) if end < 0 else end + len(closer)
                break
        else:
            if not text.startswith("</", i) and not text.startswith("<!", i):
                out.append(i)
            i += 1
        i = text.find("<", i)
    return out


class _Where:
    """Maps a RouteDoc location to the (line, column) of the element that produced it."""

    def __init__(self, srcmap: _SourceMap, elements: Mapping[Loc, etree._Element]) -> None:
        self._srcmap = srcmap
        self._elements = elements

    def at(self, loc: Loc) -> tuple[int, int]:
        for k in range(len(loc), -1, -1):
            el = self._elements.get(loc[:k])
            if el is not None:
                attr = loc[k] if k < len(loc) and isinstance(loc[k], str) else None
                attr = {"uav_id": "uav", "formation_ref": "ref"}.get(attr, attr)
                return self._srcmap.element(el, attr)
        return 1, 1


# ---------------------------------------------------------------------------------- checks
def check_route(
    route: RouteDoc, scenario: Scenario, limits: RouteLimits | None = None
) -> list[str]:
    """Semantic problems of `route` flown in `scenario` (empty list = acceptable)."""
    return [p.reason for p in route_problems(route, scenario, limits or RouteLimits())]


def point_problems(
    lonlat: np.ndarray, scenario: Scenario, what: str = "waypoint", obstacles: bool = True
) -> list[str]:
    """Points of a command given on the map (``(m, 2)`` lon/lat degrees) that lie outside the
    search area or, with ``obstacles``, inside a scenario obstacle — the area and obstacle checks
    of check_route for commands that are not an uploaded route (drawn routes, loiter centres)."""
    geo = _Geometry.of(scenario, RouteLimits())
    pts = geo.local(np.asarray(lonlat, dtype=float).reshape(-1, 2))
    return [p.reason for p in _point_problems(pts, geo, "waypoints" if obstacles else "", what)]


def route_problems(route: RouteDoc, scenario: Scenario, limits: RouteLimits) -> list[Problem]:
    """check_route with locations: area, obstacles, spacing, curvature, speed, loiters,
    formation (R_min = V²/(g·tan φ_max) of the least agile UAV, algorithms.md §6)."""
    geo = _Geometry.of(scenario, limits)
    pts = geo.local(route.lonlat())
    out = _speed_problems(route, scenario)
    out += _point_problems(pts, geo, "waypoints", "waypoint")
    spacing = _spacing_problems(pts, route.closed, geo, limits)
    out += spacing
    path = None if spacing else _path(pts, route.closed)
    if path is not None:
        out += _curvature_problems(path, pts, geo)
    elif not spacing:
        out.append(Problem(("waypoints",), "no smooth path can be built through the waypoints"))
    out += _loiter_problems(route, geo, limits)
    out += _formation_problems(route, scenario, path)
    return out


def _path(pts: np.ndarray, closed: bool) -> ReferencePath | None:
    try:
        return ReferencePath.from_waypoints(pts, closed=closed)
    except ValueError:
        return None


@dataclass(frozen=True)
class _Geometry:
    """The scenario in local metres: area polygon, obstacle discs, R_min and margins."""

    frame: Any
    polygon_m: np.ndarray
    obstacles: tuple[tuple[str, float, float, float], ...]  # id, x, y, radius incl. margin
    r_min_m: float
    area_margin_m: float

    @classmethod
    def of(cls, scenario: Scenario, limits: RouteLimits) -> _Geometry:
        frame = scenario.frame()
        poly = scenario.area.lonlat_array()
        px, py = frame.to_local(poly[:, 0], poly[:, 1])
        obstacles = []
        for o in scenario.obstacles:
            ox, oy = frame.to_local(o.center.lon_deg, o.center.lat_deg)
            obstacles.append((o.id, float(ox), float(oy), o.radius_m + limits.obstacle_margin_m))
        r_min = max(u.limits.min_turn_radius_m for u in scenario.uavs)
        return cls(frame, np.column_stack([px, py]), tuple(obstacles), r_min, limits.area_margin_m)

    def local(self, lonlat: np.ndarray) -> np.ndarray:
        x, y = self.frame.to_local(lonlat[:, 0], lonlat[:, 1])
        return np.column_stack([np.atleast_1d(x), np.atleast_1d(y)])


def _point_problems(pts: np.ndarray, geo: _Geometry, key: str, what: str) -> list[Problem]:
    """Points outside the area (or closer than the margin to its edge) or inside an obstacle."""
    out = []
    inside = points_in_polygon(pts, geo.polygon_m)
    edge = distance_to_boundary(pts, geo.polygon_m)
    for i, (x, y) in enumerate(pts):
        if not inside[i]:
            out.append(Problem((key, i), f"{what} {i + 1} is outside the search area"))
        elif edge[i] < geo.area_margin_m:
            out.append(
                Problem(
                    (key, i),
                    f"{what} {i + 1} is {edge[i]:.0f} m from the area edge "
                    f"(margin {geo.area_margin_m:.0f} m)",
                )
            )
        if key == "waypoints":
            for oid, ox, oy, r in geo.obstacles:
                d = math.hypot(x - ox, y - oy)
                if d < r:
                    out.append(
                        Problem((key, i), f"{what} {i + 1} is inside obstacle {oid} ({d:.0f} m)")
                    )
    return out


def _spacing_problems(
    pts: np.ndarray, closed: bool, geo: _Geometry, limits: RouteLimits
) -> list[Problem]:
    """Chord lengths between consecutive waypoints within [k·R_min, max_spacing_m]."""
    lo = limits.min_spacing_turn_radii * geo.r_min_m
    nxt = np.roll(pts, -1, axis=0) if closed else pts[1:]
    chords = np.linalg.norm(nxt - pts[: len(nxt)], axis=1)
    out = []
    for i, c in enumerate(chords):
        j = (i + 1) % len(pts)
        pair = f"waypoints {i + 1} and {j + 1}"
        if c < lo:
            msg = f"{pair} are {c:.0f} m apart, less than {limits.min_spacing_turn_radii:g}·R_min"
            out.append(Problem(("waypoints", j), f"{msg} = {lo:.0f} m"))
        elif c > limits.max_spacing_m:
            msg = f"{pair} are {c / 1000:.1f} km apart, more than {limits.max_spacing_m:.0f} m"
            out.append(Problem(("waypoints", j), msg))
    return out


def _curvature_problems(path: ReferencePath, pts: np.ndarray, geo: _Geometry) -> list[Problem]:
    """The spline's minimum radius of curvature (§4) must be at least R_min (§6)."""
    r = path.min_radius_m()
    if r >= geo.r_min_m:
        return []
    s = np.linspace(0.0, path.length_m, 4097)
    worst = path.position(s[int(np.argmax(np.abs(path.curvature(s))))])
    i = int(np.argmin(np.linalg.norm(pts - worst, axis=1)))
    return [
        Problem(
            ("waypoints", i),
            f"the path turns too tightly near waypoint {i + 1}: minimum radius {r:.0f} m "
            f"< UAV minimum turn radius {geo.r_min_m:.0f} m",
        )
    ]


def _speed_problems(route: RouteDoc, scenario: Scenario) -> list[Problem]:
    """Route and waypoint speeds inside [v_min, v_max] of every UAV (§6)."""
    lo = max(u.limits.v_min_mps for u in scenario.uavs)
    hi = min(u.limits.v_max_mps for u in scenario.uavs)
    out = []
    if not lo <= route.speed_mps <= hi:
        out.append(
            Problem(
                ("speed_mps",),
                f"route speed {route.speed_mps:g} m/s outside the UAVs' range [{lo:g}, {hi:g}]",
            )
        )
    for i, w in enumerate(route.waypoints):
        if w.speed_mps is not None and not lo <= w.speed_mps <= hi:
            out.append(
                Problem(
                    ("waypoints", i, "speed_mps"),
                    f"waypoint {i + 1} speed {w.speed_mps:g} m/s outside [{lo:g}, {hi:g}]",
                )
            )
    return out


def _loiter_problems(route: RouteDoc, geo: _Geometry, limits: RouteLimits) -> list[Problem]:
    """Loiter centre inside the area, radius ≥ k·R_min, circle clear of every obstacle disc."""
    if not route.loiters:
        return []
    centres = geo.local(np.array([(z.lon_deg, z.lat_deg) for z in route.loiters]))
    out = _point_problems(centres, geo, "loiters", "loiter")
    r_lo = limits.loiter_turn_radii * geo.r_min_m
    for j, (z, (x, y)) in enumerate(zip(route.loiters, centres, strict=True)):
        loc = ("loiters", j, "radius_m")
        if z.radius_m < r_lo:
            msg = f"loiter {j + 1} radius {z.radius_m:g} m < {limits.loiter_turn_radii:g}·R_min"
            out.append(Problem(loc, f"{msg} = {r_lo:.0f} m"))
        for oid, ox, oy, r in geo.obstacles:
            gap = abs(math.hypot(x - ox, y - oy) - z.radius_m) - r
            if gap < 0.0:
                out.append(Problem(loc, f"loiter {j + 1} circle crosses obstacle {oid}"))
    return out


def _formation_problems(
    route: RouteDoc, scenario: Scenario, path: ReferencePath | None
) -> list[Problem]:
    """Formation known (ref) or over known UAVs (inline); slots flyable on the path (§4 step 8)."""
    if route.formation_ref is not None:
        known = [f.id for f in scenario.formations]
        if route.formation_ref not in known:
            msg = f"unknown formation {route.formation_ref!r}; the scenario has {known}"
            return [Problem(("formation", "ref"), msg)]
        form = scenario.formation(route.formation_ref)
    elif route.formation is not None:
        form = route.formation
        ids = {u.id for u in scenario.uavs}
        bad = [
            Problem(("formation", "slots", j, "uav_id"), f"formation slot: unknown UAV {s.uav_id}")
            for j, s in enumerate(form.slots)
            if s.uav_id not in ids
        ]
        if bad:
            return bad
    else:
        return []
    return [] if path is None else _slot_problems(route, scenario, form, path)


def _slot_problems(
    route: RouteDoc, scenario: Scenario, form: FormationSpec, path: ReferencePath
) -> list[Problem]:
    """Slot speed V·√((1 − dκ)² + (lκ)²) within [v_min, v_max] and slot radius 1/κ − d ≥ R_min
    of that UAV, over the path (algorithms.md §4 steps 7–8)."""
    s = np.linspace(0.0, path.length_m, 2049)
    kappa = path.curvature(s)
    speeds = [route.speed_mps, *(w.speed_mps for w in route.waypoints if w.speed_mps)]
    uavs = {u.id: u for u in scenario.uavs}
    for slot in form.slots:
        lim = uavs[slot.uav_id].limits
        factor = np.hypot(1.0 - slot.cross_m * kappa, slot.along_m * kappa)
        radius = np.abs(1.0 - slot.cross_m * kappa) / np.maximum(np.abs(kappa), 1e-12)
        if np.any(slot.cross_m * kappa >= 1.0) or np.min(radius) < lim.min_turn_radius_m:
            msg = f"UAV {slot.uav_id}'s slot turns tighter than its minimum turn radius"
            return [Problem(("formation",), f"formation {form.id!r}: {msg}")]
        v_lo, v_hi = min(speeds) * float(factor.min()), max(speeds) * float(factor.max())
        if v_lo < lim.v_min_mps or v_hi > lim.v_max_mps:
            msg = (
                f"UAV {slot.uav_id}'s slot needs {v_lo:.1f}–{v_hi:.1f} m/s on this path, "
                f"outside [{lim.v_min_mps:g}, {lim.v_max_mps:g}]"
            )
            return [Problem(("formation",), f"formation {form.id!r}: {msg}")]
    return []
