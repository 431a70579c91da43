"""Scenario XML files: hardened parsing, XSD validation, conversion to Scenario, error lines."""

from __future__ import annotations

import functools
import re
import textwrap
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from lxml import etree
from pydantic import ValidationError

from uastb.resources import bundled_scenario, scenarios_dir
from uastb.scenario.schema import Scenario, SpecError

NS = "urn:uastb:scenario:1"
MAX_BYTES = 16 * 1024 * 1024
"""Largest scenario file accepted (bytes)."""

Loc = tuple[str | int, ...]
_DOCTYPE = re.compile(rb"<!DOCTYPE", re.IGNORECASE)


class ScenarioError(ValueError):
    """A scenario that cannot be loaded: `str(e)` is "source:line: reason"."""

    def __init__(self, source: str, line: int | None, reason: str) -> None:
        self.source = source
        self.line = line
        self.reason = reason
        super().__init__(str(self))

    def __str__(self) -> str:
        return f"{self.source}:{self.line}: {self.reason}"


def schema_path() -> Path:
    """Location of scenario.xsd: scenarios/ of the checkout or the wheel's package data."""
    return scenarios_dir() / "scenario.xsd"


@functools.cache
def _xml_schema() -> etree.XMLSchema:
    return etree.XMLSchema(etree.parse(str(schema_path()), _parser()))


def _parser() -> etree.XMLParser:
    """Parser that never resolves entities, loads DTDs or touches the network."""
    return etree.XMLParser(
        resolve_entities=False,
        no_network=True,
        load_dtd=False,
        huge_tree=False,
        remove_comments=True,
    )


def load_scenario(path: str | Path) -> Scenario:
    """Read, validate and convert a scenario file; raises ScenarioError.

    A relative path that does not exist but names a bundled scenario (``kabul``, ``kabul.xml``,
    ``scenarios/kabul.xml``) reads the bundled one, so it works from a wheel in any directory."""
    p = Path(path)
    if not p.exists():
        p = bundled_scenario(p) or p
    try:
        size = p.stat().st_size
        if size > MAX_BYTES:
            raise ScenarioError(str(p), None, f"file is {size} bytes, limit {MAX_BYTES}")
        data = p.read_bytes()
    except OSError as exc:
        raise ScenarioError(str(p), None, f"cannot read file: {exc.strerror or exc}") from None
    return parse_scenario(data, source=str(p))


def parse_scenario(xml_bytes: bytes | str, source: str = "<string>") -> Scenario:
    """Validate XML text against scenario.xsd and the pydantic model; raises ScenarioError."""
    root = _parse_xml(xml_bytes, source)
    _validate_xsd(root, source)
    data, lines = _Converter().scenario(root)
    try:
        return Scenario.model_validate(data)
    except ValidationError as exc:
        raise _from_validation(exc, lines, source) from None


def _parse_xml(xml_bytes: bytes | str, source: str) -> etree._Element:
    data = xml_bytes.encode("utf-8") if isinstance(xml_bytes, str) else bytes(xml_bytes)
    if len(data) > MAX_BYTES:
        raise ScenarioError(source, None, f"document is {len(data)} bytes, limit {MAX_BYTES}")
    m = _DOCTYPE.search(data)
    if m is not None:
        raise ScenarioError(source, data.count(b"\n", 0, m.start()) + 1, _NO_DTD)
    try:
        root = etree.fromstring(data, _parser())
    except etree.XMLSyntaxError as exc:
        line = exc.lineno if exc.lineno else None
        raise ScenarioError(source, line, f"malformed XML: {exc.msg}") from None
    except ValueError as exc:
        raise ScenarioError(source, None, f"malformed XML: {exc}") from None
    docinfo = root.getroottree().docinfo
    if docinfo.doctype or docinfo.internalDTD is not None:
        raise ScenarioError(source, 1, _NO_DTD)
    return root


_NO_DTD = "DOCTYPE declarations are not allowed (entity expansion / external entity risk)"


def _validate_xsd(root: etree._Element, source: str) -> None:
    schema = _xml_schema()
    if schema.validate(root):
        return
    err = schema.error_log[0]
    msg = err.message.replace("{" + NS + "}", "")
    raise ScenarioError(source, err.line or None, f"schema: {msg}")


def _from_validation(exc: ValidationError, lines: Mapping[Loc, int], source: str) -> ScenarioError:
    """First pydantic error → ScenarioError at the line of the element that produced it."""
    loc, msg = first_validation_error(exc)
    reason = f"{_loc_text(loc)}: {msg}" if loc else msg
    return ScenarioError(source, _line_of(loc, lines), reason)


def first_validation_error(exc: ValidationError) -> tuple[Loc, str]:
    """Location and message of pydantic's first error (a SpecError carries its own location)."""
    errors = exc.errors()
    err = errors[0]
    loc: Loc = tuple(err["loc"])
    cause = (err.get("ctx") or {}).get("error")
    if isinstance(cause, SpecError):
        loc += cause.loc
        msg = cause.msg
    else:
        msg = err["msg"]
        if isinstance(err.get("input"), str | int | float):
            msg += f" (got {err['input']!r})"
    if len(errors) > 1:
        msg += f" (and {len(errors) - 1} more)"
    return loc, msg


def _line_of(loc: Loc, lines: Mapping[Loc, int]) -> int | None:
    for k in range(len(loc), -1, -1):
        if loc[:k] in lines:
            return lines[loc[:k]]
    return None


def _loc_text(loc: Loc) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else part)
    return out


def _local(el: etree._Element) -> str:
    return etree.QName(el).localname


def _attrs(el: etree._Element, rename: Mapping[str, str] | None = None) -> dict[str, str]:
    """Attributes as {field: stripped text}; XSD has already restricted names and types."""
    rename = rename or {}
    return {rename.get(k, k): v.strip() for k, v in el.attrib.items()}


def _point(el: etree._Element) -> dict[str, str]:
    return {"lon_deg": el.get("lon_deg").strip(), "lat_deg": el.get("lat_deg").strip()}


def _int_rows(text: str) -> tuple[tuple[int, ...], ...]:
    return tuple(tuple(int(v) for v in row.split()) for row in text.split(";"))


def _float_rows(text: str) -> tuple[tuple[float, ...], ...]:
    return tuple(tuple(float(v) for v in row.split()) for row in text.split(";"))


class _Converter:
    """Turns a schema-valid element tree into model input plus a {model loc: line} map."""

    def __init__(self) -> None:
        self.lines: dict[Loc, int] = {}

    def _mark(self, loc: Loc, el: etree._Element) -> None:
        self.lines[loc] = el.sourceline

    def scenario(self, root: etree._Element) -> tuple[dict[str, Any], dict[Loc, int]]:
        self._mark((), root)
        data: dict[str, Any] = {"name": root.get("name")}
        lists: dict[str, list] = {"formations": [], "routes": []}
        for el in root:
            tag = _local(el)
            handler = getattr(self, f"_{tag}")
            if tag in ("formation", "route"):
                key = tag + "s"
                lists[key].append(handler(el, (key, len(lists[key]))))
            else:
                key, value = handler(el)
                data[key] = value
        data.update({k: tuple(v) for k, v in lists.items()})
        return data, self.lines

    def _description(self, el):
        self._mark(("description",), el)
        return "description", textwrap.dedent(el.text or "").strip()

    def _simple(self, key: str, el: etree._Element):
        self._mark((key,), el)
        return key, _attrs(el)

    def _sim(self, el):
        return self._simple("sim", el)

    def _planner(self, el):
        return self._simple("planner", el)

    def _control(self, el):
        return self._simple("control", el)

    def _links(self, el):
        return self._simple("links", el)

    def _origin(self, el):
        self._mark(("origin",), el)
        return "origin", _point(el)

    def _area(self, el):
        self._mark(("area",), el)
        pts = []
        for i, p in enumerate(el):
            self._mark(("area", "polygon", i), p)
            pts.append(_point(p))
        return "area", {"polygon": tuple(pts)}

    def _items(self, key: str, el: etree._Element, build) -> tuple[str, tuple]:
        self._mark((key,), el)
        out = []
        for i, child in enumerate(el):
            self._mark((key, i), child)
            out.append(build(child, (key, i)))
        return key, tuple(out)

    def _obstacles(self, el):
        def build(o, _loc):
            d = _attrs(o)
            d["center"] = {"lon_deg": d.pop("lon_deg"), "lat_deg": d.pop("lat_deg")}
            return d

        return self._items("obstacles", el, build)

    def _targets(self, el):
        def build(t, _loc):
            d = _attrs(t)
            d["position"] = {"lon_deg": d.pop("lon_deg"), "lat_deg": d.pop("lat_deg")}
            return d

        return self._items("targets", el, build)

    def _uavs(self, el):
        def build(u, loc):
            d = _attrs(u)
            d["start"] = {"lon_deg": d.pop("lon_deg"), "lat_deg": d.pop("lat_deg")}
            for lim in u:
                self._mark((*loc, "limits"), lim)
                d["limits"] = _attrs(lim)
            return d

        return self._items("uavs", el, build)

    def _sensing(self, el):
        self._mark(("sensing",), el)
        d: dict[str, Any] = _attrs(el)
        mats, leaders = [], []
        for child in el:
            if _local(child) == "kc":
                self._mark(("sensing", "kc"), child)
                d["kc"] = _float_rows(child.text or "")
                continue
            k = len(mats)
            self._mark(("sensing", "matrices", k), child)
            self._mark(("sensing", "leader_access", k), child)
            mats.append(_int_rows(child.text or ""))
            leaders.append(tuple(int(v) for v in child.get("leader").split()))
        d["matrices"], d["leader_access"] = tuple(mats), tuple(leaders)
        return "sensing", d

    def _formation(self, el, loc: Loc) -> dict[str, Any]:
        self._mark(loc, el)
        slots = []
        for j, s in enumerate(el):
            self._mark((*loc, "slots", j), s)
            slots.append(_attrs(s, {"uav": "uav_id"}))
        return {"id": el.get("id").strip(), "slots": tuple(slots)}

    def _route(self, el, loc: Loc) -> dict[str, Any]:
        self._mark(loc, el)
        d: dict[str, Any] = _attrs(el)
        wps = []
        for j, w in enumerate(el):
            self._mark((*loc, "waypoints", j), w)
            wps.append(_point(w))
        d["waypoints"] = tuple(wps)
        return d

    def _mission(self, el):
        return self._items("phases", el, lambda p, _loc: _attrs(p))


def scenario_to_xml(scenario: Scenario) -> bytes:
    """Serialise a Scenario to scenario XML (every value written out; round-trips exactly)."""
    E = _Builder()
    root = E.el(None, "scenario", name=scenario.name)
    if scenario.description:
        E.el(root, "description").text = scenario.description
    E.el(root, "sim", **scenario.sim.model_dump())
    if scenario.origin is not None:
        E.el(root, "origin", **scenario.origin.model_dump())
    area = E.el(root, "area")
    for p in scenario.area.polygon:
        E.el(area, "point", **p.model_dump())
    obstacles = E.el(root, "obstacles")
    for o in scenario.obstacles:
        d = o.model_dump(exclude={"center"})
        E.el(obstacles, "obstacle", **_geo_first(d, o.center.model_dump()))
    targets = E.el(root, "targets")
    for t in scenario.targets:
        E.el(
            targets,
            "target",
            **_geo_first(t.model_dump(exclude={"position"}), t.position.model_dump()),
        )
    uavs = E.el(root, "uavs")
    for u in scenario.uavs:
        d = _geo_first(u.model_dump(exclude={"start", "limits"}), u.start.model_dump())
        E.el(E.el(uavs, "uav", **d), "limits", **u.limits.model_dump())
    if scenario.sensing is not None:
        _sensing_xml(E, root, scenario)
    for f in scenario.formations:
        form = E.el(root, "formation", id=f.id)
        for s in f.slots:
            E.el(form, "slot", uav=s.uav_id, along_m=s.along_m, cross_m=s.cross_m)
    for r in scenario.routes:
        route = E.el(root, "route", **r.model_dump(exclude={"waypoints"}))
        for w in r.waypoints:
            E.el(route, "waypoint", **w.model_dump())
    mission = E.el(root, "mission")
    for p in scenario.phases:
        E.el(mission, "phase", **p.model_dump(exclude_unset=True, exclude_none=True))
    E.el(root, "planner", **scenario.planner.model_dump())
    E.el(root, "control", **scenario.control.model_dump())
    E.el(root, "links", **scenario.links.model_dump(exclude_none=True))
    return etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)


def _geo_first(d: dict[str, Any], geo: dict[str, Any]) -> dict[str, Any]:
    head = {k: d.pop(k) for k in [k for k in ("id", "name") if k in d]}
    return head | geo | d


def _sensing_xml(E: _Builder, root: etree._Element, scenario: Scenario) -> None:
    s = scenario.sensing
    sens = E.el(root, "sensing", switch_period_s=s.switch_period_s, schedule=s.schedule)
    for m, b in zip(s.matrices, s.leader_access, strict=True):
        E.el(sens, "matrix", leader=" ".join(map(str, b))).text = "; ".join(
            " ".join(map(str, row)) for row in m
        )
    E.el(sens, "kc").text = "; ".join(" ".join(repr(float(v)) for v in row) for row in s.kc)


class _Builder:
    """Namespaced element factory that formats attribute values (None omitted)."""

    def el(self, parent: etree._Element | None, tag: str, **attrs: Any) -> etree._Element:
        qn = f"{{{NS}}}{tag}"
        el = etree.Element(qn, nsmap={None: NS}) if parent is None else etree.SubElement(parent, qn)
        for k, v in attrs.items():
            if v is not None:
                el.set(k, _fmt(v))
        return el


def _fmt(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    return str(v)
