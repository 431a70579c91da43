"""The GCS picture of a session (live and replayed), built from a snapshot for a viewer.

What the picture shows is what the data link delivered to the GCS (state reports, payload
status, authorisation responses) plus what the GCS itself commanded; ground truth is added for
viewers with ``truth``, sensor data only for viewers with ``sensor`` (views.flags). Pure: a
snapshot in, a dict out (no simulation object is touched, so any thread may build it). A replay
builds each frame's picture with this same code, from the recorded snapshot.
"""

from __future__ import annotations

import functools
import json
import math

import numpy as np

from uastb.autonomy.polygon import points_in_polygon
from uastb.domain.defaults import DEFAULT_BINGO_PCT, DEGRADED_LINK_QUALITY, LINK_LOST_S
from uastb.domain.messages import FormationCommand, LoiterCommand, SearchCommand, SteeringCommand
from uastb.geo import FastLocalMap, theta_rad_to_bearing_deg
from uastb.portal.jsonsafe import replace_non_finite
from uastb.scenario.schema import Scenario, SearchAreaSpec
from uastb.views import camera
from uastb.views.flags import ViewFlags
from uastb.views.progress import route_progress
from uastb.views.snapshot import Snapshot

FOOTPRINT_RANGE_M = 8000.0
"""Image corners looking above the horizon (or farther) are drawn out to this range."""

MODE_LABELS = {
    "idle": "holding (loiter here)",
    "search": "flying waypoints",
    "transit": "transit to loiter",
    "loiter": "loiter",
    "formation_join": "joining formation",
    "formation": "formation",
    "avoid": "avoiding obstacle",
    "lost": "lost",
    "manual": "manual steering",
}
"""What an operator reads for each reported flight mode (the wire value stays in ``mode``)."""


def _ll(frame: FastLocalMap, x: float, y: float) -> list[float]:
    lon, lat = frame.to_geodetic(x, y)
    return [round(float(lon), 7), round(float(lat), 7)]


@functools.lru_cache(maxsize=512)
def _route_ll(frame: FastLocalMap, waypoints_m: tuple) -> list[list[float]]:
    """A commanded route in lon/lat, converted once (routes outlive many snapshots). Callers
    must not modify the list."""
    if not waypoints_m:
        return []
    xy = np.asarray(waypoints_m, dtype=float)
    lon, lat = frame.to_geodetic(xy[:, 0], xy[:, 1])
    return np.round(np.column_stack((lon, lat)), 7).tolist()


@functools.lru_cache(maxsize=64)
def _area_m(frame: FastLocalMap, area: SearchAreaSpec) -> np.ndarray:
    """The search area's polygon in local metres (converted once per scenario; the spec is
    frozen, so it is its own cache key)."""
    poly = area.lonlat_array()
    x, y = frame.to_local(poly[:, 0], poly[:, 1])
    return np.column_stack((x, y))


def _outside_area(snap: Snapshot, frame: FastLocalMap, scenario: Scenario) -> frozenset[int]:
    """The UAVs whose last report puts them outside the search area (one vectorised test)."""
    if not snap.reports:
        return frozenset()
    uids = list(snap.reports)
    pts = np.array([(snap.reports[u].x_m, snap.reports[u].y_m) for u in uids])
    area = _area_m(frame, scenario.area)
    inside = points_in_polygon(pts, area)
    return frozenset(u for u, ok in zip(uids, inside, strict=True) if not ok)


def task_of(snap: Snapshot, frame: FastLocalMap, uid: int) -> dict:
    """The route or loiter zone the GCS last gave this UAV, in lon/lat (for the map)."""
    msg = snap.commanded.get(uid)
    if isinstance(msg, SearchCommand | FormationCommand):
        return {"route": _route_ll(frame, msg.waypoints_m)}
    if isinstance(msg, LoiterCommand):
        return {
            "loiter": {
                "centre": _ll(frame, *msg.centre_m),
                "radius_m": msg.radius_m,
                "direction": "ccw" if msg.direction > 0 else "cw",
            }
        }
    return {}


def commanded_of(snap: Snapshot, frame: FastLocalMap, uid: int) -> dict:
    """What the operator last asked for beside what the UAV does: the steering command's
    heading, speed and altitude (for the instruments); progress along a commanded route or
    tour (next waypoint, distance, time to it, fraction flown: views.progress)."""
    msg = snap.commanded.get(uid)
    rep = snap.reports.get(uid)
    out: dict = {}
    if isinstance(msg, SteeringCommand):
        out["commanded"] = {
            "heading_deg": None
            if msg.heading_rad is None
            else round(float(theta_rad_to_bearing_deg(msg.heading_rad)), 1),
            "speed_mps": msg.speed_mps,
            "altitude_m": msg.altitude_m,
        }
    elif isinstance(msg, SearchCommand | FormationCommand) and rep is not None:
        p = route_progress(msg.waypoints_m, (rep.x_m, rep.y_m), rep.speed_mps)
        if p is not None:
            out["progress"] = {
                "next_index": p.next_index,
                "waypoints": len(msg.waypoints_m),
                "next": _ll(frame, *p.next_xy_m),
                "distance_m": round(p.distance_m, 1),
                "eta_s": None if p.eta_s is None else round(p.eta_s, 1),
                "fraction": round(p.fraction, 3),
                "remaining_m": round(p.remaining_m, 1),
            }
    return out


def payload_of(snap: Snapshot, frame: FastLocalMap, uid: int, alt_m: float) -> dict:
    """Where the UAV's EO/IR payload looks and its ground footprint (sensor data)."""
    p = snap.payload.get(uid)
    if p is None:
        return {}
    out: dict = {
        "azimuth_deg": round(math.degrees(p.azimuth_rad), 2),
        "elevation_deg": round(math.degrees(p.elevation_rad), 2),
        "hfov_deg": round(math.degrees(p.hfov_rad), 2),
        "sensor": p.sensor,
        "ir_polarity": p.ir_polarity,
    }
    rep = snap.reports.get(uid)
    if p.centre_m is not None:
        ground = math.dist(p.centre_m, (rep.x_m, rep.y_m)) if rep is not None else 0.0
        slant = math.hypot(alt_m, ground)
        out["footprint"] = {
            "centre": _ll(frame, *p.centre_m),
            "radius_m": round(slant * math.tan(p.hfov_rad / 2), 1),
        }
        if rep is not None:  # the oblique footprint: the image corners on the ground
            pose = camera.gimbal_pose(
                rep.x_m, rep.y_m, alt_m, rep.theta_rad, p.azimuth_rad, p.elevation_rad, p.hfov_rad
            )
            corners = camera.ground_footprint(pose, FOOTPRINT_RANGE_M)
            out["footprint"]["polygon"] = [_ll(frame, x, y) for x, y, _z in corners]
    return {"payload": out}


def _uav(
    snap: Snapshot,
    frame: FastLocalMap,
    uid: int,
    view: ViewFlags,
    names: dict[int, str],
    bingo_pct: dict[int, float],
    outside: frozenset[int] = frozenset(),
) -> dict | None:
    rep = snap.reports.get(uid)
    if rep is None:
        return None
    alt_m = round(rep.alt_m, 1)  # as reported (the autopilot's altitude hold)
    lon, lat = frame.to_geodetic(rep.x_m, rep.y_m)
    age = snap.t_s - rep.t_s
    quality = snap.link_quality.get(uid, 0.0)
    warnings = []
    if age > LINK_LOST_S:
        warnings.append("link lost")
    elif quality < DEGRADED_LINK_QUALITY:
        warnings.append("degraded link")
    if rep.mode.value == "manual":
        warnings.append("under manual steering")
    if uid in outside:
        warnings.append("outside the search area")
    bingo = bingo_pct.get(uid, DEFAULT_BINGO_PCT)
    if rep.energy_pct <= 0.0:
        warnings.append("engine out: no energy left")
    elif rep.energy_pct < bingo:
        warnings.append(f"bingo energy: {rep.energy_pct:.0f} % left")
    rate_per_min = rep.energy_rate_pctps * 60.0
    left_min = rep.energy_pct / rate_per_min if rate_per_min > 0 else None
    return {
        "id": uid,
        "lon_deg": round(float(lon), 7),
        "lat_deg": round(float(lat), 7),
        "alt_m": alt_m,
        "climb_mps": round(rep.climb_mps, 2),
        "bearing_deg": round(float(theta_rad_to_bearing_deg(rep.theta_rad)), 2),
        "speed_mps": round(rep.speed_mps, 2),
        "turn_rate_dps": round(-math.degrees(rep.turn_rate_rps), 2),  # clockwise positive
        "mode": rep.mode.value,
        "mode_label": MODE_LABELS.get(rep.mode.value, rep.mode.value),
        "link_age_s": round(age, 2),
        "controlled_by_gcs": snap.in_control.get(uid, False),
        "vehicle_station": snap.controller(uid, 0),
        "payload_station": snap.controller(uid, 1),
        "vehicle_holder": _holder(names, snap.controller(uid, 0)),
        "payload_holder": _holder(names, snap.controller(uid, 1)),
        "health": {
            "link_quality": round(quality, 2),
            "autopilot_mode": rep.mode.value,
            "energy_pct": round(rep.energy_pct, 1),
            "energy_use_pct_per_min": round(rate_per_min, 3),
            "endurance_left_min": None if left_min is None else round(left_min, 1),
            "engine": "running" if rep.energy_pct > 0.0 else "out",
            "warnings": warnings,
        },
        **task_of(snap, frame, uid),
        **commanded_of(snap, frame, uid),
        **(payload_of(snap, frame, uid, alt_m) if view.sensor else {}),
    }


def _holder(names: dict[int, str], station_id: int | None) -> str | None:
    return None if station_id is None else names.get(station_id, str(station_id))


def build(
    snap: Snapshot | None,
    scenario: Scenario,
    frame: FastLocalMap,
    summary: dict,
    view: ViewFlags,
    names: dict[int, str] | None = None,
    alerts: list[dict] | None = None,
) -> dict:
    """The picture: the session summary, and (for map viewers) UAVs, obstacles, targets,
    the active alerts (views.alerts listings, newest first) …

    ``names`` maps control-station ids to who sits there (the GCS, an operator), to show who
    holds each UAV's vehicle and payload."""
    out: dict = {"type": "picture", "session": summary}
    if snap is None or not view.map:
        return out
    names = names or {}
    bingo = {u.id: u.bingo_pct for u in scenario.uavs}
    outside = _outside_area(snap, frame, scenario)
    uavs = [_uav(snap, frame, uid, view, names, bingo, outside) for uid in snap.uav_ids]
    out["t_s"] = round(snap.t_s, 2)
    out["uavs"] = [u for u in uavs if u is not None]
    out["obstacles"] = [
        dict(zip(("lon_deg", "lat_deg"), map(float, frame.to_geodetic(o[0], o[1])), strict=True))
        | {
            "radius_m": float(o[4]),
            "velocity_east_mps": round(float(o[2]), 2),
            "velocity_north_mps": round(float(o[3]), 2),
            "moving": bool(o[2] or o[3]),
        }
        for o in snap.obstacles
    ]
    out["targets_found"] = sorted(snap.found)
    out["targets"] = [
        {
            "id": tid,
            **_lonlat(frame, x, y),
            "found_t_s": round(float(t), 2),
            "reporter": int(reporter),
        }
        for tid, (x, y, t, reporter) in sorted(snap.found.items())
    ]
    out["phase"] = snap.phase
    out["search"] = _search(snap, frame)
    out["alerts"] = list(alerts or [])
    east, north = snap.wind_mps
    speed = math.hypot(east, north)
    out["wind"] = {
        "speed_mps": round(speed, 2),
        "from_deg": round(math.degrees(math.atan2(-east, -north)) % 360.0, 1) if speed else None,
    }
    if view.truth:
        out["truth"] = _truth(snap, frame)
    return out


def _lonlat(frame: FastLocalMap, x: float, y: float) -> dict:
    lon, lat = frame.to_geodetic(x, y)
    return {"lon_deg": round(float(lon), 7), "lat_deg": round(float(lat), 7)}


def _search(snap: Snapshot, frame: FastLocalMap) -> dict:
    """The GCS's coverage plan and its progress (centres some report passed)."""
    if not len(snap.search_centres):
        return {"centres": [], "uav": [], "visited": [], "progress": 0.0}
    lon, lat = frame.to_geodetic(snap.search_centres[:, 0], snap.search_centres[:, 1])
    visited = [bool(v) for v in snap.search_visited]
    return {
        "centres": np.round(np.column_stack((lon, lat)), 7).tolist(),
        "uav": [int(snap.uav_ids[k]) for k in snap.search_labels],
        "visited": visited,
        "progress": round(sum(visited) / len(visited), 3),
    }


def _truth(snap: Snapshot, frame: FastLocalMap) -> dict:
    """Ground truth beside the GCS picture (instructors): true UAV states, all targets."""
    uavs = []
    for k, uid in enumerate(snap.uav_ids):
        x, y = snap.truth_xy_m[k]
        uavs.append(
            {
                "id": uid,
                **_lonlat(frame, x, y),
                "bearing_deg": round(float(theta_rad_to_bearing_deg(snap.truth_theta_rad[k])), 2),
                "alive": bool(snap.alive[k]),
            }
        )
    targets = [
        {"id": tid, **_lonlat(frame, row[0], row[1]), "found": tid in snap.found}
        for tid, row in zip(snap.target_ids, snap.targets, strict=True)
    ]
    return {
        "uavs": uavs,
        "targets": targets,
        "coverage_fraction": round(snap.coverage_fraction, 4),
    }


def scene(scenario: Scenario) -> dict:
    """The static layers of a session's map (the same for every role that may see the map)."""

    def ll(p) -> list[float]:
        return [p.lon_deg, p.lat_deg]

    return {
        "name": scenario.name,
        "description": scenario.description,
        "area": [ll(p) for p in scenario.area.polygon],
        "obstacles": [
            {
                "id": o.id,
                "lon_deg": o.center.lon_deg,
                "lat_deg": o.center.lat_deg,
                "radius_m": o.radius_m,
                "moving": bool(o.velocity_east_mps or o.velocity_north_mps),
                "appears_at_s": o.appears_at_s,
            }
            for o in scenario.obstacles
        ],
        "routes": [
            {
                "id": r.id,
                "name": r.name,
                "closed": r.closed,
                "waypoints": [ll(p) for p in r.waypoints],
            }
            for r in scenario.routes
        ],
        "formations": [
            {
                "id": f.id,
                "slots": [
                    {"uav_id": s.uav_id, "along_m": s.along_m, "cross_m": s.cross_m}
                    for s in f.slots
                ],
            }
            for f in scenario.formations
        ],
        "uavs": [
            {
                "id": u.id,
                "name": u.name,
                "alt_m": u.alt_m,
                "sensor_radius_m": u.sensor_radius_m,
                "cruise_mps": u.limits.cruise_mps,
                "v_min_mps": u.limits.v_min_mps,
                "v_max_mps": u.limits.v_max_mps,
                "min_turn_radius_m": round(u.limits.min_turn_radius_m, 1),
            }
            for u in scenario.uavs
        ],
        "loiter_radius_m": scenario.control.loiter_radius_m,
        "duration_s": scenario.sim.duration_s,
    }


def to_json(pic: dict) -> str:
    """The picture as compact JSON. JSON has no NaN or Infinity (browsers refuse the whole
    picture), so a non-finite number — which validated input never makes, but a numerical
    corner might — goes out as null."""
    text = json.dumps(pic, separators=(",", ":"))
    if "NaN" in text or "Infinity" in text:  # rare: then look properly (strings may hold these)
        finite = replace_non_finite(pic, lambda _x: None)
        text = json.dumps(finite, separators=(",", ":"), allow_nan=False)
    return text
