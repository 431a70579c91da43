"""The sensor footprint on the map follows the payload's elevation: straight down it is the
image rectangle under the UAV; looking obliquely it is a trapezoid, wider and longer far out."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from uastb.domain.messages import FlightMode, PayloadStatus, StateReport
from uastb.geo import FastLocalMap
from uastb.scenario.loader import load_scenario
from uastb.views import picture
from uastb.views.flags import FULL
from uastb.views.snapshot import from_reports

SC = load_scenario(Path(__file__).resolve().parents[2] / "scenarios" / "crossing.xml")
MAP = FastLocalMap(SC.frame())


def footprint(elevation_deg: float) -> np.ndarray:
    rep = StateReport(1, 5.0, 0.0, 0.0, 0.0, 30.0, 0.0, FlightMode.SEARCH, alt_m=1000.0)
    el = math.radians(elevation_deg)
    ground = 1000.0 / math.tan(-el) if elevation_deg > -90 else 0.0
    centre = (ground, 0.0)  # the UAV looks along its heading θ = 0 (east)
    pay = PayloadStatus(1, 5.0, 0.0, el, math.radians(60.0), centre)
    pic = picture.build(from_reports(1, 5.0, {1: rep}, payload={1: pay}), SC, MAP, {}, FULL)
    poly = pic["uavs"][0]["payload"]["footprint"]["polygon"]
    x, y = MAP.to_local(np.array([p[0] for p in poly]), np.array([p[1] for p in poly]))
    return np.column_stack((x, y))


def test_straight_down_is_the_image_rectangle_under_the_uav():
    xy = footprint(-90.0)
    half_w = 1000.0 * math.tan(math.radians(30.0))
    assert np.abs(xy).max(axis=0) == pytest.approx([half_w * 3 / 4, half_w], abs=2.0)
    assert xy.mean(axis=0) == pytest.approx([0.0, 0.0], abs=2.0)


def test_oblique_is_a_trapezoid_reaching_farther():
    xy = footprint(-30.0)
    near = xy[xy[:, 0] < np.median(xy[:, 0])]
    far = xy[xy[:, 0] >= np.median(xy[:, 0])]
    assert far[:, 0].min() > near[:, 0].max() > 0  # all ahead of the UAV (east)
    assert np.ptp(far[:, 1]) > np.ptp(near[:, 1]) * 1.5  # wider far out
