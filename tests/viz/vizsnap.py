"""Synthetic snapshots for the 3D-view tests and benchmark (any number of UAVs)."""

from __future__ import annotations

import math

import numpy as np

from uastb.domain.messages import (
    FlightMode,
    LoiterCommand,
    PayloadStatus,
    SearchCommand,
    StateReport,
)
from uastb.views.snapshot import Snapshot, from_reports


def snapshot(
    n: int = 3,
    t_s: float = 10.0,
    seq: int = 1,
    report_age_s: float = 0.0,
    payload: dict | None = None,
    commanded: dict | None = None,
    targets: np.ndarray | None = None,
    found: dict | None = None,
    turn_rate_rps: float = 0.0,
) -> Snapshot:
    """n UAVs on a ring of 3 km radius, heading CCW, reports ``report_age_s`` old."""
    ids = tuple(range(1, n + 1))
    reports = {}
    for k, uid in enumerate(ids):
        a = 2 * math.pi * k / n + 0.01 * t_s
        reports[uid] = StateReport(
            uid,
            t_s - report_age_s,
            3000.0 * math.cos(a),
            3000.0 * math.sin(a),
            a + math.pi / 2,
            30.0,
            turn_rate_rps,
            FlightMode.SEARCH,
        )
    targets = (
        np.array([[500.0, 0.0, 0.0, 0.0], [-2500.0, 2500.0, 0.0, 0.0]])
        if targets is None
        else targets
    )
    return from_reports(
        seq,
        t_s,
        reports,
        payload=payload,
        commanded=commanded,
        found=found,
        search_centres=np.array([[0, 0], [1000, 1000], [-1000, 500], [2000, -2000]], dtype=float),
        search_visited=np.array([True, False, False, True]),
        obstacles=np.array([[1500.0, -800.0, 0.0, 0.0, 600.0], [-900.0, 1200.0, 2.0, 0.0, 400.0]]),
        targets=targets,
        coverage_fraction=0.25,
    )


def camera_message() -> bytes:
    """The first message a viser browser client sends (it counts as connected after it)."""
    import msgspec

    return msgspec.msgpack.encode(
        {
            "type": "ViewerCameraMessage",
            "wxyz": [1.0, 0.0, 0.0, 0.0],
            "position": [0.0, -10.0, 10.0],
            "fov": 1.0,
            "near": 1.0,
            "far": 1e5,
            "image_height": 480,
            "image_width": 640,
            "look_at": [0.0, 0.0, 0.0],
            "up_direction": [0.0, 0.0, 1.0],
        }
    )


def look(uid: int, t_s: float, az: float, el: float, fov: float, sensor: str = "eo"):
    return PayloadStatus(uid, t_s, az, el, fov, None, sensor)


__all__ = ["LoiterCommand", "SearchCommand", "camera_message", "look", "snapshot"]
