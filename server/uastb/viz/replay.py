"""A recorded frame (the instructors' picture and the truth) as the Snapshot the 3D scene reads."""

from __future__ import annotations

import math
from types import MappingProxyType

import numpy as np

from uastb.domain.messages import (
    FlightMode,
    LoiterCommand,
    PayloadStatus,
    SearchCommand,
    StateReport,
)
from uastb.geo import bearing_deg_to_theta_rad
from uastb.sim.snapshot import Snapshot


def _local(frame, lonlat: list) -> np.ndarray:
    """lon/lat pairs (n, 2) → local metres (n, 2) in ``frame`` (a ``LocalFrame``)."""
    ll = np.asarray(lonlat, dtype=float).reshape(-1, 2)
    if not len(ll):
        return np.zeros((0, 2))
    x, y = frame.to_local(ll[:, 0], ll[:, 1])
    return np.column_stack((np.atleast_1d(x), np.atleast_1d(y))).astype(float)


def _mode(value) -> FlightMode:
    try:
        return FlightMode(value)
    except ValueError:
        return FlightMode.IDLE


def _ro(arr) -> np.ndarray:
    out = np.array(arr, copy=True)
    out.setflags(write=False)
    return out


def _reports(t_s: float, uavs: list[dict], xy: np.ndarray, omega: dict) -> dict:
    """The last state report of each UAV as the GCS had it: position, bearing, speed, report
    time ``t_s − link_age_s``; the turn rate (absent from the picture) from the truth."""
    out = {}
    for k, u in enumerate(uavs):
        uid = int(u["id"])
        out[uid] = StateReport(
            uav_id=uid,
            t_s=t_s - float(u.get("link_age_s", 0.0)),
            x_m=float(xy[k, 0]),
            y_m=float(xy[k, 1]),
            theta_rad=float(bearing_deg_to_theta_rad(float(u.get("bearing_deg", 90.0)))),
            speed_mps=float(u.get("speed_mps", 0.0)),
            turn_rate_rps=float(omega.get(uid, 0.0)),
            mode=_mode(u.get("mode", "idle")),
            energy_pct=float((u.get("health") or {}).get("energy_pct", 100.0)),
        )
    return out


def _command(frame, u: dict, memo: dict):
    """The route (as a search tour) or loiter the GCS last gave the UAV; equal commands are
    the same object across frames (``memo``), so the scene redraws a route only on change."""
    if u.get("route"):
        wp = _local(frame, u["route"])
        msg = SearchCommand(0.0, tuple((round(x, 1), round(y, 1)) for x, y in wp), 0.0)
    elif u.get("loiter"):
        lo = u["loiter"]
        ((cx, cy),) = _local(frame, [lo["centre"]])
        direction = 1 if lo.get("direction", "ccw") == "ccw" else -1
        msg = LoiterCommand(
            0.0, (round(cx, 1), round(cy, 1)), float(lo["radius_m"]), direction, None
        )
    else:
        return None
    return memo.setdefault(msg, msg)


def _payload(frame, t_s: float, u: dict) -> PayloadStatus | None:
    p = u.get("payload")
    if not p:
        return None
    centre = None
    if p.get("footprint"):
        ((cx, cy),) = _local(frame, [p["footprint"]["centre"]])
        centre = (float(cx), float(cy))
    return PayloadStatus(
        uav_id=int(u["id"]),
        t_s=t_s,
        azimuth_rad=math.radians(float(p["azimuth_deg"])),
        elevation_rad=math.radians(float(p["elevation_deg"])),
        hfov_rad=math.radians(float(p["hfov_deg"])),
        centre_m=centre,
        sensor=p.get("sensor", "eo"),
        ir_polarity=p.get("ir_polarity", "white_hot"),
    )


def _truth_arrays(truth: dict, ids: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rows = {int(i): r for i, r in zip(truth.get("ids", []), truth.get("uav", []), strict=False)}
    xy = np.array([rows[i][:2] if i in rows else (np.nan, np.nan) for i in ids], dtype=float)
    theta = np.array([rows[i][2] if i in rows else np.nan for i in ids], dtype=float)
    alive = np.array([bool(rows[i][5]) if i in rows else False for i in ids], dtype=bool)
    return xy.reshape(-1, 2), theta, alive


def snapshot_of(
    t_s: float, picture: dict, truth: dict, frame, memo: dict | None = None
) -> Snapshot:
    """The Snapshot of a recording frame at sim time ``t_s``: the GCS's knowledge (reports,
    commands, payload status, found targets, search plan) from the recorded ``picture`` (lon/lat,
    converted with the scenario's ``frame``), the ground truth (true UAV states, obstacles,
    targets, coverage) from ``truth`` (local metres). Like a live snapshot it holds everything;
    the scene shows truth only to views that may see it. ``seq`` is the frame time in ms."""
    memo = {} if memo is None else memo
    uavs = [u for u in picture.get("uavs", []) if "lon_deg" in u]
    ids = tuple(int(i) for i in truth.get("ids", [])) or tuple(int(u["id"]) for u in uavs)
    omega = {
        int(i): float(r[4])
        for i, r in zip(truth.get("ids", []), truth.get("uav", []), strict=False)
    }
    xy = _local(frame, [(u["lon_deg"], u["lat_deg"]) for u in uavs])
    pic_t = float(picture.get("t_s", t_s))
    commanded = {int(u["id"]): c for u in uavs if (c := _command(frame, u, memo)) is not None}
    payload = {int(u["id"]): p for u in uavs if (p := _payload(frame, pic_t, u)) is not None}
    found = {}
    targets_found = picture.get("targets", [])
    fxy = _local(frame, [(t["lon_deg"], t["lat_deg"]) for t in targets_found])
    for k, t in enumerate(targets_found):
        found[t["id"]] = (
            fxy[k, 0],
            fxy[k, 1],
            float(t.get("found_t_s", 0.0)),
            int(t.get("reporter", 0)),
        )
    search = picture.get("search") or {}
    centres = _local(frame, search.get("centres", []))
    index = {uid: k for k, uid in enumerate(ids)}
    labels = np.array([index.get(int(u), 0) for u in search.get("uav", [])], dtype=int)
    visited = np.array(search.get("visited", []), dtype=bool)
    obstacles = np.array(
        [(o[1], o[2], 0.0, 0.0, o[3]) for o in truth.get("obstacles", [])], dtype=float
    ).reshape(-1, 5)
    targets = np.array(
        [(t[1], t[2], 0.0, 0.0) for t in truth.get("targets", [])], dtype=float
    ).reshape(-1, 4)
    txy, ttheta, alive = _truth_arrays(truth, ids)
    return Snapshot(
        seq=round(float(t_s) * 1000),
        t_s=float(t_s),
        reports=MappingProxyType(_reports(pic_t, uavs, xy, omega)),
        link_quality=MappingProxyType(
            {int(u["id"]): float((u.get("health") or {}).get("link_quality", 1.0)) for u in uavs}
        ),
        commanded=MappingProxyType(commanded),
        payload=MappingProxyType(payload),
        in_control=MappingProxyType({int(u["id"]): bool(u.get("controlled_by_gcs")) for u in uavs}),
        payload_control=MappingProxyType({}),
        controllers=MappingProxyType(
            {(int(u["id"]), 0): u.get("vehicle_station") for u in uavs}
            | {(int(u["id"]), 1): u.get("payload_station") for u in uavs}
        ),
        found=MappingProxyType(found),
        search_centres=_ro(centres),
        search_labels=_ro(labels),
        search_visited=_ro(visited),
        phase=str(truth.get("phase") or picture.get("phase") or "done"),
        done=False,
        truth_xy_m=_ro(txy),
        truth_theta_rad=_ro(ttheta),
        alive=_ro(alive),
        obstacles=_ro(obstacles),
        coverage_fraction=float(truth.get("coverage", 0.0)),
        targets=_ro(targets),
        target_ids=tuple(str(t[0]) for t in truth.get("targets", [])),
        uav_ids=ids,
    )
