"""Route XML: bundled samples validate; hostile, malformed and infeasible routes are refused
with the line and column of the offending element."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uastb.autonomy.path import ReferencePath
from uastb.scenario.loader import load_scenario
from uastb.scenario.routes import (
    MAX_BYTES,
    RouteDoc,
    RouteError,
    RouteLimits,
    check_route,
    parse_route,
    schema_path,
    validate_route,
)

ROOT = Path(__file__).resolve().parents[2]
ROUTES = ROOT / "xml_routes"
SAMPLES = sorted(ROUTES.glob("*.xml"))
LAM0, PHI0 = 69.184143, 34.537651  # Kabul origin (algorithms.md §5.1)


@pytest.fixture(scope="module")
def kabul():
    return load_scenario(ROOT / "scenarios" / "kabul.xml")


def lonlat(x_m: float, y_m: float) -> tuple[float, float]:
    """algorithms.md §5.4: λ = λ₀ + x/91 798.7, φ = φ₀ + y/110 932.1."""
    return LAM0 + x_m / 91798.7, PHI0 + y_m / 110932.1


def route_xml(points_m, extra: str = "", attrs: str = 'name="t"') -> bytes:
    """A route document, one element per line: line 1 is <route>, waypoint k is on line k + 1."""
    lines = [f'<route xmlns="urn:uastb:route:1" {attrs}>']
    for x, y in points_m:
        lon, lat = lonlat(x, y)
        lines.append(f'  <waypoint lon_deg="{lon:.6f}" lat_deg="{lat:.6f}"/>')
    lines += [*([extra] if extra else []), "</route>"]
    return "\n".join(lines).encode()


GOOD = [(-4500, 1500), (-1500, 1800), (1500, 1000), (4500, 300)]  # set A (§5.4)


def refused(data: bytes, scenario=None) -> RouteError:
    with pytest.raises(RouteError) as info:
        if scenario is None:
            parse_route(data)
        else:
            validate_route(data, scenario)
    return info.value


# ---------------------------------------------------------------------------------- samples
def test_schema_and_samples_are_present():
    assert schema_path() == ROUTES / "route.xsd" and schema_path().is_file()
    names = {p.name for p in SAMPLES}
    assert {
        "kabul_route_a.xml",
        "kabul_route_b.xml",
        "kabul_loop.xml",
        "kabul_patrol_with_loiter.xml",
    } <= names


@pytest.mark.parametrize("path", SAMPLES, ids=lambda p: p.stem)
def test_every_sample_validates_against_kabul(path, kabul):
    route = validate_route(path.read_bytes(), kabul, str(path))
    assert isinstance(route, RouteDoc)
    assert check_route(route, kabul) == []


def test_route_a_and_b_match_the_scenario_routes_and_fly_triangle6(kabul):
    for stem, rid in (("kabul_route_a", "A"), ("kabul_route_b", "B")):
        doc = parse_route((ROUTES / f"{stem}.xml").read_bytes())
        spec = kabul.route(rid)
        got = doc.lonlat()
        want = np.array([(w.lon_deg, w.lat_deg) for w in spec.waypoints])
        np.testing.assert_allclose(got, want, atol=0)
        assert doc.formation_ref == "triangle6" and not doc.closed and doc.speed_mps == 30.0


def test_loop_is_the_closed_eight_point_loop_of_5_4(kabul):
    doc = parse_route((ROUTES / "kabul_loop.xml").read_bytes())
    assert doc.closed and len(doc.waypoints) == 8
    want = [(-4000, 800), (-1000, 600), (2000, 900), (2900, 2400)]
    want += [(2000, 4000), (-1000, 4200), (-4000, 4000), (-5000, 2400)]
    got = doc.lonlat()
    np.testing.assert_allclose(got, [lonlat(x, y) for x, y in want], atol=6e-7)
    frame = kabul.frame()
    x, y = frame.to_local(got[:, 0], got[:, 1])
    path = ReferencePath.from_waypoints(np.column_stack([x, y]), closed=True)
    # §5.4: length 19.9 km, minimum radius 1.49 km with centripetal knots
    assert path.route_length_m == pytest.approx(19_900, abs=100)
    assert path.min_radius_m() == pytest.approx(1490, abs=30)


def test_patrol_has_two_loiter_zones():
    doc = parse_route((ROUTES / "kabul_patrol_with_loiter.xml").read_bytes())
    assert [z.direction for z in doc.loiters] == ["ccw", "cw"]
    assert all(z.radius_m == 450 and z.duration_s == 180 for z in doc.loiters)
    assert doc.formation_id is None and doc.waypoints[2].speed_mps == 28


def test_inline_formation_and_defaults(kabul):
    extra = (
        '  <formation id="pair">\n    <slot uav="1" along_m="100" cross_m="0"/>\n'
        '    <slot uav="2" along_m="-100" cross_m="0"/>\n  </formation>'
    )
    doc = validate_route(route_xml(GOOD, extra), kabul)
    assert doc.formation is not None and doc.formation_id == "pair"
    assert [s.uav_id for s in doc.formation.slots] == [1, 2]
    assert doc.closed is False and doc.speed_mps == 30.0 and doc.loiters == ()


# ---------------------------------------------------------------------------------- hostile
def test_malformed_xml_reports_line_and_column():
    data = (
        b'<route xmlns="urn:uastb:route:1" name="t">\n  <waypoint lon_deg="1" lat_deg="2"\n</route>'
    )
    err = refused(data)
    assert (err.kind, err.line, err.column) == ("syntax", 3, 1)
    assert str(err) == f"upload:3:1: {err.reason}" and err.reason.startswith("malformed XML")
    bad = b"<route><waypoint></route>"
    err = refused(bad)
    assert (err.line, err.column) == (1, len(bad) + 1)  # libxml2: just after the mismatched tag
    assert "mismatch" in err.reason


def test_xxe_is_rejected_without_reading_the_file():
    data = (
        b'<?xml version="1.0"?>\n<!DOCTYPE r [<!ENTITY x SYSTEM "file:///etc/passwd">]>\n<r>&x;</r>'
    )
    err = refused(data)
    assert (err.kind, err.line, err.column) == ("doctype", 2, 1)
    assert "DOCTYPE" in err.reason and "root:" not in str(err)


def _billion_laughs(encoding: str = "utf-8") -> bytes:
    ents = [' <!ENTITY l0 "lol">']
    ents += [f' <!ENTITY l{i} "{f"&l{i - 1};" * 10}">' for i in range(1, 10)]
    doc = f'<?xml version="1.0" encoding="{encoding}"?>\n<!DOCTYPE r [\n'
    doc += "\n".join(ents) + "\n]>\n<r>&l9;</r>"
    return doc.encode(encoding)


@pytest.mark.parametrize("encoding", ["utf-8", "utf-16"])
def test_billion_laughs_is_rejected_quickly(encoding):
    t0 = time.perf_counter()
    err = refused(_billion_laughs(encoding))
    assert time.perf_counter() - t0 < 0.1
    assert err.kind == "doctype" and err.line == 2


def test_oversize_is_rejected_before_parsing():
    data = route_xml(GOOD, "<!--" + "x" * MAX_BYTES + "-->")
    err = refused(data)
    assert err.kind == "size" and err.line is None and str(MAX_BYTES) in err.reason
    assert str(err).startswith("upload: document is")


def test_schema_error_gives_the_attribute_line_and_column():
    data = route_xml(GOOD).replace(b'lat_deg="34.553877"', b'lat_deg="north"', 1)
    assert b"north" in data
    err = refused(data)
    assert err.kind == "schema" and err.line == 3  # second waypoint
    assert err.column == len('  <waypoint lon_deg="69.167802" ') + 1
    assert "lat_deg" in err.reason and "north" in err.reason


def test_a_route_without_its_namespace_is_told_what_the_root_must_be():
    data = route_xml(GOOD).replace(b' xmlns="urn:uastb:route:1"', b"", 1)
    assert b"xmlns" not in data
    err = refused(data)
    assert err.kind == "schema" and err.line is not None
    assert 'must be <route xmlns="urn:uastb:route:1">' in err.reason
    assert "no namespace" in err.reason
    err = refused(b'<plan xmlns="urn:other"/>')
    assert "not <plan> in namespace 'urn:other'" in err.reason


def test_multi_line_start_tag_is_located_at_its_start():
    data = (
        b'<route xmlns="urn:uastb:route:1" name="t">\n  <waypoint lon_deg="69.1" lat_deg="34.5"/>\n'
        b'  <waypoint\n      lon_deg="69.2"/>\n</route>'
    )
    err = refused(data)
    assert (err.line, err.column) == (3, 3) and "lat_deg" in err.reason and "missing" in err.reason


def test_structure_errors(kabul):
    one = route_xml(GOOD[:1])
    assert refused(one).kind == "schema"
    closed2 = route_xml(GOOD[:2], attrs='name="t" closed="true"')
    assert "at least 3 waypoints" in refused(closed2).reason
    both = route_xml(
        GOOD,
        '  <formation ref="triangle6" id="x"><slot uav="1" along_m="0" cross_m="0"/></formation>',
    )
    err = refused(both)
    assert err.line == 6 and "not both" in err.reason
    wrong_ns = b'<route name="t"><waypoint/></route>'
    assert refused(wrong_ns).kind == "schema"


# ---------------------------------------------------------------------------------- semantic
def test_out_of_area_waypoint_reports_its_line(kabul):
    pts = list(GOOD)
    pts[2] = (1500, 5300)  # north of the 5091 m north edge
    err = refused(route_xml(pts), kabul)
    assert err.kind == "semantic" and (err.line, err.column) == (4, 3)
    assert "waypoint 3 is outside the search area" in err.reason


def test_area_margin_is_configurable(kabul):
    pts = list(GOOD)
    pts[2] = (1500, 4900)  # ~190 m inside the north edge
    route = validate_route(route_xml(pts), kabul)
    problems = check_route(route, kabul, RouteLimits(area_margin_m=500))
    assert len(problems) == 1 and "from the area edge" in problems[0]


def test_too_tight_turn(kabul):
    # a 90° corner with 400 m legs: the spline's radius is far below R_min = 159 m
    pts = [(-2000, 2500), (-1600, 2500), (-1600, 2900)]
    err = refused(route_xml(pts), kabul)
    assert "turns too tightly" in err.reason and err.line == 3  # near waypoint 2
    assert "159 m" in err.reason


def test_waypoint_spacing(kabul):
    close = [(-2000, 2500), (-1800, 2500), (1000, 2500)]  # 200 m < 2·R_min = 318 m
    err = refused(route_xml(close), kabul)
    assert "200 m apart" in err.reason and err.line == 3


def test_unknown_formation(kabul):
    err = refused(route_xml(GOOD, '  <formation ref="diamond"/>'), kabul)
    assert "unknown formation 'diamond'" in err.reason
    assert (err.line, err.column) == (6, len("  <formation ") + 1)
    inline = '  <formation id="x">\n    <slot uav="9" along_m="0" cross_m="0"/>\n  </formation>'
    err = refused(route_xml(GOOD, inline), kabul)
    assert "unknown UAV 9" in err.reason and err.line == 7


def test_speed_out_of_range(kabul):
    err = refused(route_xml(GOOD, attrs='name="t" speed_mps="45"'), kabul)
    assert "route speed 45 m/s outside the UAVs' range [22, 40]" in err.reason and err.line == 1
    data = route_xml(GOOD).replace(b'"/>', b'" speed_mps="20"/>', 1)
    err = refused(data, kabul)
    assert "waypoint 1 speed 20 m/s" in err.reason and err.line == 2


def test_loiter_inside_obstacle(kabul):
    o4 = kabul.obstacles[3]
    loiter = (
        f'  <loiter lon_deg="{o4.center.lon_deg}" lat_deg="{o4.center.lat_deg}" radius_m="400"/>'
    )
    err = refused(route_xml(GOOD, loiter), kabul)
    assert "loiter 1 circle crosses obstacle O4" in err.reason and err.line == 6


def test_loiter_radius_and_waypoint_in_obstacle(kabul):
    lon, lat = lonlat(-2500, 3500)
    small = f'  <loiter lon_deg="{lon}" lat_deg="{lat}" radius_m="150"/>'
    err = refused(route_xml(GOOD, small), kabul)
    assert "radius 150 m < 1.2·R_min = 191 m" in err.reason
    pts = [(-4500, 1500), (-380, -1403), (4500, 300)]  # through the centre of O4
    err = refused(route_xml(pts), kabul)
    assert "inside obstacle O4" in err.reason and err.line == 3


def test_every_problem_is_listed_in_document_order(kabul):
    pts = [(-4500, 1500), (-380, -1403), (4500, 300)]
    err = refused(route_xml(pts, '  <formation ref="nope"/>', 'name="t" speed_mps="50"'), kabul)
    lines = [p[0] for p in err.problems]
    assert lines == sorted(lines) and len(lines) >= 3 and err.line == 1
    assert "(and " in err.reason


# ---------------------------------------------------------------------------------- fuzz
@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=2048))
def test_random_bytes_only_raise_route_error(data):
    try:
        parse_route(data)
    except RouteError:
        pass


SAMPLE_A = (ROUTES / "kabul_route_a.xml").read_bytes()


@settings(max_examples=80, deadline=None)
@given(st.integers(0, len(SAMPLE_A) - 1), st.integers(0, 16), st.binary(max_size=8))
def test_mutated_sample_only_raises_route_error(kabul, pos, cut, insert):
    data = SAMPLE_A[:pos] + insert + SAMPLE_A[pos + cut :]
    try:
        validate_route(data, kabul)
    except RouteError as exc:
        assert exc.line is None or exc.line >= 1
