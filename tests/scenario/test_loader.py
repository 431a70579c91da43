"""Tests for the scenario XML loader, XSD and schema: bundled files and line-exact errors."""

import math
from pathlib import Path

import numpy as np
import pytest

from uastb.geo import LocalFrame
from uastb.scenario.loader import (
    ScenarioError,
    load_scenario,
    parse_scenario,
    scenario_to_xml,
    schema_path,
)
from uastb.scenario.schema import Scenario

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"

MINIMAL = """<?xml version="1.0" encoding="UTF-8"?>
<scenario xmlns="urn:uastb:scenario:1" name="mini">
  <area>
    <point lon_deg="69.15" lat_deg="34.51"/>
    <point lon_deg="69.15" lat_deg="34.56"/>
    <point lon_deg="69.21" lat_deg="34.56"/>
    <point lon_deg="69.21" lat_deg="34.51"/>
  </area>
  <obstacles>
    <obstacle id="O1" lon_deg="69.18" lat_deg="34.53" radius_m="300"/>
    <obstacle id="O2" lon_deg="69.19" lat_deg="34.54" radius_m="200"/>
  </obstacles>
  <uavs>
    <uav id="1" name="A" lon_deg="69.16" lat_deg="34.52" bearing_deg="45"/>
    <uav id="2" name="B" lon_deg="69.17" lat_deg="34.52" bearing_deg="45"/>
  </uavs>
  <sensing>
    <matrix leader="1 0">1 0; 1 1</matrix>
  </sensing>
  <formation id="pair">
    <slot uav="1" along_m="100" cross_m="0"/><slot uav="2" along_m="-100" cross_m="0"/>
  </formation>
  <route id="R1">
    <waypoint lon_deg="69.16" lat_deg="34.53"/><waypoint lon_deg="69.20" lat_deg="34.53"/>
  </route>
  <mission>
    <phase kind="search"/>
    <phase kind="formation" route="R1" formation="pair"/>
  </mission>
</scenario>
"""


def line_of(text: str, marker: str) -> int:
    """1-based line of the unique occurrence of marker."""
    assert text.count(marker) == 1, marker
    return text[: text.index(marker)].count("\n") + 1


def load_text(tmp_path: Path, text: str) -> Scenario:
    path = tmp_path / "case.xml"
    path.write_text(text, encoding="utf-8")
    return load_scenario(path)


def expect_error(tmp_path: Path, text: str, line: int | None, *words: str) -> ScenarioError:
    with pytest.raises(ScenarioError) as info:
        load_text(tmp_path, text)
    err = info.value
    path = str(tmp_path / "case.xml")
    assert err.source == path
    assert err.line == line, str(err)
    assert str(err) == f"{path}:{line}: {err.reason}"
    for w in words:
        assert w.lower() in err.reason.lower(), str(err)
    return err


# --- bundled scenarios ---------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["kabul", "crossing"])
def test_bundled_scenarios_load_and_round_trip(name):
    sc = load_scenario(SCENARIOS / f"{name}.xml")
    assert sc.name == name
    assert parse_scenario(scenario_to_xml(sc)) == sc


def test_schema_path_exists():
    assert schema_path() == SCENARIOS / "scenario.xsd"
    assert schema_path().is_file()


@pytest.fixture(scope="module")
def kabul() -> Scenario:
    return load_scenario(SCENARIOS / "kabul.xml")


def test_kabul_frame_and_obstacles(kabul):
    frame = kabul.frame()
    assert frame == LocalFrame(69.184143, 34.537651)
    centred = LocalFrame.centred_on(kabul.area.lonlat_array())
    assert centred.lon0_deg == pytest.approx(69.184143, abs=1e-6)
    assert centred.lat0_deg == pytest.approx(34.537651, abs=1e-6)
    ref = {"O1": (4209.6, 2479.3), "O2": (3291.6, -1958.0), "O3": (-4052.3, -848.7),
           "O4": (-380.3, -1403.3)}  # fmt: skip
    assert [o.id for o in kabul.obstacles] == list(ref)
    for o in kabul.obstacles:
        x, y = frame.to_local(o.center.lon_deg, o.center.lat_deg)
        assert math.hypot(x - ref[o.id][0], y - ref[o.id][1]) < 5.0
        assert o.radius_m == 600.0 and o.velocity_east_mps == 0.0 and o.appears_at_s is None


def test_kabul_uavs(kabul):
    theta_deg = [-15.0, -105.0, -105.0, 165.0, 75.0, 75.0]
    xy = [(-5729.1, 0.0), (-1916.8, 5091.3), (1895.6, 5091.3), (5708.0, 0.0),
          (1895.6, -5091.5), (-1916.8, -5091.5)]  # fmt: skip
    frame = kabul.frame()
    assert [u.id for u in kabul.uavs] == [1, 2, 3, 4, 5, 6]
    for u, th, (x_ref, y_ref) in zip(kabul.uavs, theta_deg, xy, strict=True):
        assert math.degrees(u.theta_rad) == pytest.approx(th, abs=1e-9)
        x, y = frame.to_local(u.start.lon_deg, u.start.lat_deg)
        assert abs(x - x_ref) < 5.0 and abs(y - y_ref) < 5.0
        assert (u.speed_mps, u.sensor_radius_m, u.body_radius_m) == (30.0, 750.0, 1.5)
        lim = u.limits
        assert (lim.v_min_mps, lim.cruise_mps, lim.v_max_mps, lim.bank_max_deg) == (22, 30, 40, 30)
        assert lim.omega_max_rps == pytest.approx(0.1887, abs=1e-4)  # §6: 0.189 rad/s
        assert lim.min_turn_radius_m == pytest.approx(158.9, abs=0.1)  # §6: 159 m
    assert kabul.uav_index(4) == 3


def test_kabul_sensing(kabul):
    s = kabul.sensing
    assert s is not None and s.schedule == "cyclic" and s.switch_period_s == 2.0
    eye = np.eye(6, dtype=int)
    links = [[(2, 1), (4, 2)], [(3, 1), (5, 3), (5, 4)], [(2, 3), (3, 2), (6, 5)]]
    for m, ls in zip(s.matrix_arrays(), links, strict=True):
        want = eye.copy()
        for i, j in ls:
            want[i - 1, j - 1] = 1
        np.testing.assert_array_equal(m, want)
    for b in s.leader_arrays():
        np.testing.assert_array_equal(b, [1, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(s.kc_array(), np.eye(2))


def test_kabul_formation_routes_mission(kabul):
    (f,) = kabul.formations
    slots = {s.uav_id: (s.along_m, s.cross_m) for s in f.slots}
    assert slots == {1: (346.4, 0), 2: (86.6, 150), 3: (86.6, -150), 4: (-173.2, 300),
                     5: (-173.2, 0), 6: (-173.2, -300)}  # fmt: skip
    frame = kabul.frame()
    want = {"A": [(-4500, 1500), (-1500, 1800), (1500, 1000), (4500, 300)],
            "B": [(4500, -4000), (1500, -3800), (-1500, -3300), (-4500, -2800)]}  # fmt: skip
    for rid, pts in want.items():
        r = kabul.route(rid)
        for w, (x_ref, y_ref) in zip(r.waypoints, pts, strict=True):
            x, y = frame.to_local(w.lon_deg, w.lat_deg)
            assert abs(x - x_ref) < 5.0 and abs(y - y_ref) < 5.0  # 5-decimal lon/lat of §5.4
    kinds = [(p.kind, p.until, p.route, p.duration_s) for p in kabul.phases]
    assert kinds == [
        ("search", "area_searched", None, None),
        ("loiter", "either", None, 120.0),
        ("formation", "either", "A", None),
        ("formation", "either", "B", None),
    ]


def _inside_clearance_m(poly: np.ndarray, p: np.ndarray) -> float:
    """Signed distance from p to the polygon edges (positive inside, convex polygon)."""
    area2 = np.sum(poly[:, 0] * np.roll(poly[:, 1], -1) - np.roll(poly[:, 0], -1) * poly[:, 1])
    out = []
    for a, b in zip(poly, np.roll(poly, -1, axis=0), strict=True):
        t = b - a
        cross = t[0] * (p[1] - a[1]) - t[1] * (p[0] - a[0])
        out.append(np.sign(area2) * cross / np.linalg.norm(t))
    return float(min(out))


@pytest.mark.parametrize("name", ["kabul", "crossing"])
def test_targets_and_starts_clear(name):
    sc = load_scenario(SCENARIOS / f"{name}.xml")
    frame = sc.frame()
    poly = np.column_stack(frame.to_local(*sc.area.lonlat_array().T))
    obst = np.array([frame.to_local(o.center.lon_deg, o.center.lat_deg) for o in sc.obstacles])
    edge_m, obstacle_m = (1000.0, 1500.0) if name == "kabul" else (500.0, 800.0)
    for t in sc.targets:
        p = np.array(frame.to_local(t.position.lon_deg, t.position.lat_deg))
        assert _inside_clearance_m(poly, p) >= edge_m
        assert np.min(np.linalg.norm(obst - p, axis=1)) >= obstacle_m
    for u in sc.uavs:
        p = np.array(frame.to_local(u.start.lon_deg, u.start.lat_deg))
        # the chapter's UAV 1 lies 42 m west of the (slanted) west edge: starts are "on the edge"
        assert _inside_clearance_m(poly, p) >= -50.0
        for o, c in zip(sc.obstacles, obst, strict=True):
            assert np.linalg.norm(c - p) > o.radius_m + sc.planner.safety_margin_m


def test_crossing_design():
    sc = load_scenario(SCENARIOS / "crossing.xml")
    frame = sc.frame()
    assert [u.bearing_deg for u in sc.uavs] == [90, 270, 0, 180]
    assert sc.uavs[2].theta_rad == pytest.approx(math.pi / 2, abs=1e-12)
    p1 = np.array(frame.to_local(sc.uavs[0].start.lon_deg, sc.uavs[0].start.lat_deg))
    p2 = np.array(frame.to_local(sc.uavs[1].start.lon_deg, sc.uavs[1].start.lat_deg))
    assert abs(p1[1] - p2[1]) < 1.0 and np.linalg.norm(p1 - p2) == pytest.approx(4000, abs=2)
    moving = [o for o in sc.obstacles if (o.velocity_east_mps, o.velocity_north_mps) != (0, 0)]
    assert len(moving) == 2 and len(sc.obstacles) == 3 and len(sc.targets) == 2
    for o in moving:
        assert (
            o.radius_m == 300 and 8 <= math.hypot(o.velocity_east_mps, o.velocity_north_mps) <= 12
        )
    # union of the sensing matrices has a spanning tree rooted at UAV 1 (reachability closure)
    union = np.any(np.array(sc.sensing.matrix_arrays()), axis=0).astype(int)
    reach = np.linalg.matrix_power(union, len(sc.uavs))
    assert np.all(reach[:, 0] > 0)
    assert [p.kind for p in sc.phases] == ["search", "loiter", "formation"]
    assert sc.phases[0].until == "either" and sc.phases[1].duration_s == 60


def test_optional_attributes_use_defaults(tmp_path):
    sc = load_text(tmp_path, MINIMAL)
    assert sc.frame() == LocalFrame.centred_on(sc.area.lonlat_array())
    u = sc.uavs[0]
    assert (u.alt_m, u.speed_mps, u.sensor_radius_m, u.body_radius_m) == (1000, 30, 750, 1.5)
    assert u.limits.cruise_mps == 30.0
    assert sc.sim.dt_s == 0.25 and sc.planner.index == "length" and sc.control.lookahead_m == 150
    assert sc.sensing.kc_array().tolist() == [[1, 0], [0, 1]] and sc.sensing.schedule == "cyclic"
    assert sc.phases[0].until == "either" and sc.routes[0].speed_mps == 30.0


# --- errors: file name and line ------------------------------------------------------------------


def test_malformed_xml_reports_line(tmp_path):
    text = MINIMAL.replace('radius_m="200"/>', 'radius_m="200">')
    expect_error(tmp_path, text, line_of(text, "</obstacles>"), "malformed")


def test_doctype_entity_bomb_rejected(tmp_path):
    bomb = (
        '<?xml version="1.0"?>\n'
        '<!DOCTYPE lolz [\n <!ENTITY lol "lol">\n'
        ' <!ENTITY lol2 "&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;">\n'
        ' <!ENTITY lol3 "&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;">\n]>\n'
        '<scenario xmlns="urn:uastb:scenario:1" name="&lol3;"/>\n'
    )
    expect_error(tmp_path, bomb, 2, "DOCTYPE")


def test_external_entity_rejected(tmp_path):
    xxe = '<?xml version="1.0"?>\n\n<!DOCTYPE s [<!ENTITY x SYSTEM "file:///etc/passwd">]>\n<s>&x;</s>'
    expect_error(tmp_path, xxe, 3, "DOCTYPE")


def test_doctype_in_utf16_rejected_after_parse():
    xml = '<?xml version="1.0" encoding="UTF-16"?>\n<!DOCTYPE s>\n<scenario name="x"/>'
    with pytest.raises(ScenarioError, match="DOCTYPE"):
        parse_scenario(xml.encode("utf-16"))


def test_missing_required_attribute(tmp_path):
    text = MINIMAL.replace(' radius_m="300"', "")
    err = expect_error(tmp_path, text, line_of(text, 'id="O1"'), "radius_m", "required")
    assert "{urn" not in err.reason


def test_wrong_element_order_is_schema_error(tmp_path):
    text = MINIMAL.replace("<area>", "<planner/>\n  <area>")
    expect_error(tmp_path, text, line_of(text, "<planner/>"), "schema")


def test_negative_radius_points_at_obstacle(tmp_path):
    text = MINIMAL.replace('radius_m="200"', 'radius_m="-5"')
    expect_error(
        tmp_path, text, line_of(text, 'id="O2"'), "obstacles[1].radius_m", "greater than 0"
    )


def test_sensing_matrix_wrong_size(tmp_path):
    text = MINIMAL.replace('<matrix leader="1 0">1 0; 1 1</matrix>',
                           '<matrix leader="1 0">1 0; 1 1</matrix>\n'
                           '    <matrix leader="1 0 0">1 0 0; 0 1 0; 0 0 1</matrix>')  # fmt: skip
    expect_error(tmp_path, text, line_of(text, 'leader="1 0 0"'), "matrix 2", "2x2")


def test_sensing_size_differs_from_uav_count(tmp_path):
    text = MINIMAL.replace('<matrix leader="1 0">1 0; 1 1</matrix>',
                           '<matrix leader="1 0 0">1 0 0; 0 1 0; 0 0 1</matrix>')  # fmt: skip
    expect_error(tmp_path, text, line_of(text, "<matrix"), "3x3", "2 UAVs")


def test_non_binary_matrix(tmp_path):
    text = MINIMAL.replace("1 0; 1 1</matrix>", "1 0; 2 1</matrix>")
    expect_error(tmp_path, text, line_of(text, "<matrix"), "binary")


def test_matrix_without_unit_diagonal(tmp_path):
    text = MINIMAL.replace("1 0; 1 1</matrix>", "1 0; 1 0</matrix>")
    expect_error(tmp_path, text, line_of(text, "<matrix"), "diagonal")


def test_kc_not_row_stochastic(tmp_path):
    text = MINIMAL.replace("1 1</matrix>", "1 1</matrix>\n    <kc>1 0.5; 0 1</kc>")
    expect_error(tmp_path, text, line_of(text, "<kc>"), "kc")


def test_unknown_route_reference(tmp_path):
    text = MINIMAL.replace('route="R1" formation', 'route="NOPE" formation')
    expect_error(tmp_path, text, line_of(text, 'route="NOPE"'), "unknown route", "NOPE")


def test_unknown_formation_reference(tmp_path):
    text = MINIMAL.replace('formation="pair"', 'formation="wedge"')
    expect_error(tmp_path, text, line_of(text, 'formation="wedge"'), "unknown formation")


def test_duplicate_uav_ids(tmp_path):
    text = MINIMAL.replace('<uav id="2" name="B"', '<uav id="1" name="B"')
    expect_error(tmp_path, text, line_of(text, 'name="B"'), "uavs[1].id", "duplicate")


def test_formation_slot_unknown_uav(tmp_path):
    text = MINIMAL.replace('<slot uav="2"', '<slot uav="9"')
    expect_error(tmp_path, text, line_of(text, 'uav="9"'), "unknown UAV 9")


def test_limits_error_points_at_limits_element(tmp_path):
    text = MINIMAL.replace(
        'bearing_deg="45"/>\n    <uav id="2"',
        'bearing_deg="45">\n      <limits v_min_mps="35"/>\n    </uav>\n    <uav id="2"',
    )
    expect_error(tmp_path, text, line_of(text, "<limits"), "v_min_mps < cruise_mps")


def test_phase_attribute_for_wrong_kind(tmp_path):
    text = MINIMAL.replace('<phase kind="search"/>', '<phase kind="search" duration_s="5"/>')
    expect_error(tmp_path, text, line_of(text, 'duration_s="5"'), "loiter")


def test_self_intersecting_area(tmp_path):
    text = MINIMAL.replace(
        '<point lon_deg="69.21" lat_deg="34.56"/>\n    <point lon_deg="69.21" lat_deg="34.51"/>',
        '<point lon_deg="69.21" lat_deg="34.51"/>\n    <point lon_deg="69.21" lat_deg="34.56"/>',
    )
    err = expect_error(tmp_path, text, line_of(text, 'lon_deg="69.21" lat_deg="34.56"'), "crosses")
    assert "area.polygon[3]" in err.reason


def test_nan_rejected(tmp_path):
    text = MINIMAL.replace('radius_m="300"', 'radius_m="NaN"')
    expect_error(tmp_path, text, line_of(text, 'id="O1"'), "finite")


def test_missing_formation_phase_needs_sensing(tmp_path):
    start, end = MINIMAL.index("  <sensing>"), MINIMAL.index("  <formation")
    text = MINIMAL[:start] + MINIMAL[end:]
    expect_error(tmp_path, text, line_of(text, 'kind="formation"'), "sensing")


def test_unreadable_file(tmp_path):
    with pytest.raises(ScenarioError) as info:
        load_scenario(tmp_path / "missing.xml")
    assert info.value.line is None and "cannot read" in info.value.reason


def test_parse_scenario_default_source():
    with pytest.raises(ScenarioError) as info:
        parse_scenario(b"<scenario")
    assert str(info.value).startswith("<string>:1: malformed XML")
