"""Gimbal camera and aircraft attitude math (uastb.views.camera) against closed forms."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from uastb.views import camera as cam

angles = st.floats(-math.pi, math.pi, allow_nan=False)
down = st.floats(-math.pi / 2 + 1e-3, -0.05, allow_nan=False)
fovs = st.floats(math.radians(1.0), math.radians(90.0), allow_nan=False)


def test_bank_is_the_coordinated_turn_angle():
    # 30 m/s at the rate that gives tan φ = 1 → 45°
    assert math.isclose(cam.bank_rad(30.0, cam.G0_MPS2 / 30.0), math.pi / 4)
    assert cam.bank_rad(30.0, 0.0) == 0.0
    assert cam.bank_rad(30.0, -0.1) == -cam.bank_rad(30.0, 0.1)


@settings(max_examples=60, deadline=None)
@given(theta=angles, bank=st.floats(-1.2, 1.2))
def test_aircraft_nose_follows_heading_and_left_turn_drops_left_wing(theta, bank):
    q = cam.aircraft_wxyz(theta, bank)
    nose = cam.rotate(q, np.array((1.0, 0.0, 0.0)))
    np.testing.assert_allclose(nose, (math.cos(theta), math.sin(theta), 0.0), atol=1e-12)
    left = cam.rotate(q, np.array((0.0, 1.0, 0.0)))
    assert math.isclose(left[2], -math.sin(bank), abs_tol=1e-12)  # bank > 0: left wing down
    assert math.isclose(np.linalg.norm(q), 1.0)


@settings(max_examples=80, deadline=None)
@given(theta=angles, az=angles, el=down)
def test_boresight_meets_the_ground_where_the_agent_reports_it(theta, az, el):
    """uav_agent._payload_tick: ground = alt / tan(−el), b = nose + az, centre = (x + g sin b,
    y + g cos b)."""
    x, y, alt = 120.0, -340.0, 1000.0
    d = cam.boresight(theta, az, el)
    t = -alt / d[2]
    hit = np.array((x, y, alt)) + t * d
    g = alt / math.tan(-el)
    b = math.pi / 2 - theta + az
    np.testing.assert_allclose(hit[:2], (x + g * math.sin(b), y + g * math.cos(b)), atol=1e-6)
    assert math.isclose(np.linalg.norm(d), 1.0)


@settings(max_examples=60, deadline=None)
@given(theta=angles, az=angles, el=st.floats(-math.pi / 2, 0.0))
def test_image_up_is_perpendicular_and_never_below_the_horizon(theta, az, el):
    f = cam.boresight(theta, az, el)
    u = cam.image_up(theta, az, el)
    assert abs(f @ u) < 1e-12
    assert math.isclose(np.linalg.norm(u), 1.0)
    assert u[2] >= -1e-12


def test_straight_down_image_top_points_along_the_look_bearing():
    theta = math.radians(30.0)  # heading 30° CCW from east
    u = cam.image_up(theta, 0.0, -math.pi / 2)
    np.testing.assert_allclose(u, (math.cos(theta), math.sin(theta), 0.0), atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(h=fovs, aspect=st.floats(0.5, 3.0))
def test_vertical_fov(h, aspect):
    v = cam.vertical_fov(h, aspect)
    assert math.isclose(math.tan(v / 2) * aspect, math.tan(h / 2), rel_tol=1e-12)
    assert math.isclose(cam.vertical_fov(h, 1.0), h)


def test_footprint_straight_down_is_the_closed_form_rectangle():
    alt, h = 1000.0, math.radians(60.0)
    pose = cam.gimbal_pose(0.0, 0.0, alt, 0.0, 0.0, -math.pi / 2, h, aspect=4 / 3)
    foot = cam.ground_footprint(pose)
    half_w = alt * math.tan(h / 2)
    half_h = alt * math.tan(pose.vfov_rad / 2)
    np.testing.assert_allclose(np.abs(foot[:, 2]), 0.0, atol=1e-9)
    # heading east (θ=0): image up = east, image right = south
    np.testing.assert_allclose(np.sort(np.abs(foot[:, 0])), [half_h] * 4, rtol=1e-9)
    np.testing.assert_allclose(np.sort(np.abs(foot[:, 1])), [half_w] * 4, rtol=1e-9)
    seg = cam.frustum_segments(pose)
    assert seg.shape == (8, 2, 3)


def test_rays_above_the_horizon_stop_at_max_range():
    pose = cam.gimbal_pose(0.0, 0.0, 1000.0, 0.0, 0.0, 0.0, math.radians(40.0))
    foot = cam.ground_footprint(pose, max_range_m=5000.0)
    dist = np.linalg.norm(foot - pose.position, axis=1)
    assert np.all(dist <= 5000.0 + 1e-6)
    assert np.isclose(dist.max(), 5000.0)


@settings(max_examples=60, deadline=None)
@given(theta=angles, az=angles, el=down, h=fovs)
def test_in_view_pyramid(theta, az, el, h):
    pose = cam.gimbal_pose(0.0, 0.0, 1000.0, theta, az, el, h)
    on_axis = pose.look_at(800.0)
    beside = pose.position + 800.0 * (pose.forward + 1.05 * math.tan(h / 2) * pose.right)
    inside_edge = pose.position + 800.0 * (pose.forward + 0.95 * math.tan(h / 2) * pose.right)
    behind = pose.position - 800.0 * pose.forward
    mask = cam.in_view(pose, np.array([on_axis, beside, inside_edge, behind]))
    assert mask.tolist() == [True, False, True, False]
    assert not cam.in_view(pose, on_axis[None, :], max_range_m=500.0)[0]


@settings(max_examples=60, deadline=None)
@given(theta=angles, az=angles, el=st.floats(-math.pi / 2, 0.0))
def test_opencv_orientation_maps_axes(theta, az, el):
    pose = cam.gimbal_pose(0.0, 0.0, 100.0, theta, az, el, 1.0)
    q = pose.wxyz_opencv()
    np.testing.assert_allclose(cam.rotate(q, np.array((0.0, 0.0, 1.0))), pose.forward, atol=1e-9)
    np.testing.assert_allclose(cam.rotate(q, np.array((0.0, -1.0, 0.0))), pose.up, atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(
    theta=angles,
    v=st.floats(10.0, 50.0),
    w=st.floats(-0.3, 0.3).filter(lambda w: abs(w) > 1e-3),
)
def test_dead_reckoning_stays_on_the_turn_circle(theta, v, w):
    r = v / w
    cx, cy = -r * math.sin(theta), r * math.cos(theta)  # centre of the turn from (0, 0)
    for dt in (0.5, 3.0, 2 * math.pi / abs(w)):
        x, y, th = cam.dead_reckon(0.0, 0.0, theta, v, w, dt)
        assert math.isclose(math.hypot(x - cx, y - cy), abs(r), rel_tol=1e-9)
        assert math.isclose(th, theta + w * dt)
    x, y, _ = cam.dead_reckon(0.0, 0.0, theta, v, w, 2 * math.pi / abs(w))
    assert math.hypot(x, y) < 1e-6 * abs(r)  # a full turn comes back
    x, y, _ = cam.dead_reckon(5.0, 6.0, theta, v, 0.0, 2.0)
    assert math.isclose(x, 5.0 + 2 * v * math.cos(theta)) and math.isclose(
        y, 6.0 + 2 * v * math.sin(theta)
    )


@settings(max_examples=30, deadline=None)
@given(
    st.lists(st.tuples(angles, angles, st.floats(-math.pi / 2, 0.0), fovs), min_size=1, max_size=6)
)
def test_batched_frustums_equal_the_single_camera_ones(cams):
    xyz = np.array([(100.0 * k, -50.0 * k, 1000.0 + k) for k in range(len(cams))])
    th, az, el, h = (np.array(c) for c in zip(*cams, strict=True))
    batch = cam.frustums_batch(xyz, th, az, el, h, aspect=1.5, max_range_m=9000.0)
    for k in range(len(cams)):
        pose = cam.gimbal_pose(*xyz[k], th[k], az[k], el[k], h[k], aspect=1.5)
        np.testing.assert_allclose(batch[k], cam.frustum_segments(pose, 9000.0), atol=1e-6)
