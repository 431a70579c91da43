"""Pure pose math of the 3D view: aircraft attitude from heading and bank, gimbal camera pose.

Frames: local ENU metres (x east, y north, z up) about the scenario origin; heading θ is
counter-clockwise from east (rad). Aircraft body frame: x forward (nose), y left wing, z up.
The gimbal follows the UAV agent's convention (sim.uav_agent._steer_payload): azimuth from the
nose, clockwise positive; elevation from the horizontal, −π/2 straight down; horizontal field of
view ``hfov``. The gimbal is stabilised: its pointing ignores the aircraft's bank.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

G0_MPS2 = 9.80665


def bank_rad(speed_mps: float, turn_rate_rps: float, g_mps2: float = G0_MPS2) -> float:
    """Coordinated-turn bank angle: tan φ = v·ω / g (rad; positive in a CCW = left turn)."""
    return math.atan(speed_mps * turn_rate_rps / g_mps2)


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a ⊗ b of (w, x, y, z) quaternions."""
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array(
        (
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        )
    )


def aircraft_wxyz(theta_rad: float, bank: float) -> np.ndarray:
    """Body → ENU rotation: yaw θ about z, then roll about the nose (left wing down for bank > 0).

    q = q_z(θ) ⊗ q_x(−φ); a left (CCW) turn, ω > 0, banks the left wing (+y body) down."""
    qz = np.array((math.cos(theta_rad / 2), 0.0, 0.0, math.sin(theta_rad / 2)))
    qx = np.array((math.cos(-bank / 2), math.sin(-bank / 2), 0.0, 0.0))
    return quat_mul(qz, qx)


def rotate(wxyz: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vector(s) ``v`` (…, 3) by the unit quaternion ``wxyz``."""
    w, x, y, z = wxyz
    r = np.array(
        (
            (1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)),
            (2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)),
            (2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)),
        )
    )
    return np.asarray(v, dtype=float) @ r.T


def boresight(theta_rad: float, azimuth_rad: float, elevation_rad: float) -> np.ndarray:
    """Unit pointing vector in ENU: bearing b = (π/2 − θ) + az, d = (sin b cos e, cos b cos e,
    sin e)."""
    b = math.pi / 2 - theta_rad + azimuth_rad
    ce = math.cos(elevation_rad)
    return np.array((math.sin(b) * ce, math.cos(b) * ce, math.sin(elevation_rad)))


def image_up(theta_rad: float, azimuth_rad: float, elevation_rad: float) -> np.ndarray:
    """The camera's image-up vector: in the vertical plane of the boresight, perpendicular to it,
    u = (−sin e sin b, −sin e cos b, cos e) — world up when level, the look bearing when down."""
    b = math.pi / 2 - theta_rad + azimuth_rad
    se = math.sin(elevation_rad)
    return np.array((-se * math.sin(b), -se * math.cos(b), math.cos(elevation_rad)))


def vertical_fov(hfov_rad: float, aspect: float) -> float:
    """Vertical FOV of an image of width/height ``aspect``: tan(v/2) = tan(h/2) / aspect (rad)."""
    return 2.0 * math.atan(math.tan(hfov_rad / 2.0) / max(aspect, 1e-6))


@dataclass(frozen=True)
class CameraPose:
    """A pinhole camera in ENU metres: where it is, where it looks, its image axes and FOV."""

    position: np.ndarray  # (3,)
    forward: np.ndarray  # unit boresight
    up: np.ndarray  # unit image up
    right: np.ndarray  # unit image right = forward × up
    hfov_rad: float
    vfov_rad: float

    def look_at(self, distance_m: float) -> np.ndarray:
        return self.position + self.forward * distance_m

    def wxyz_opencv(self) -> np.ndarray:
        """Camera → world rotation in the OpenCV convention (+z forward, +y down, +x right), as
        viser's camera frustums and ``client.camera.wxyz`` use."""
        return matrix_to_wxyz(np.column_stack((self.right, -self.up, self.forward)))


def gimbal_pose(
    x_m: float,
    y_m: float,
    alt_m: float,
    theta_rad: float,
    azimuth_rad: float,
    elevation_rad: float,
    hfov_rad: float,
    aspect: float = 4.0 / 3.0,
) -> CameraPose:
    """The sensor camera of a UAV at (x, y, alt) with heading θ and the given gimbal."""
    f = boresight(theta_rad, azimuth_rad, elevation_rad)
    u = image_up(theta_rad, azimuth_rad, elevation_rad)
    return CameraPose(
        position=np.array((x_m, y_m, alt_m), dtype=float),
        forward=f,
        up=u,
        right=np.cross(f, u),
        hfov_rad=hfov_rad,
        vfov_rad=vertical_fov(hfov_rad, aspect),
    )


def in_view(pose: CameraPose, points: np.ndarray, max_range_m: float = math.inf) -> np.ndarray:
    """Mask of points (n, 3) inside the camera's view pyramid: depth z = (p−c)·f > 0 and
    |(p−c)·r| ≤ z tan(h/2), |(p−c)·u| ≤ z tan(v/2), range ≤ ``max_range_m``."""
    p = np.asarray(points, dtype=float).reshape(-1, 3) - pose.position
    z = p @ pose.forward
    x = p @ pose.right
    y = p @ pose.up
    inside = (z > 0) & (np.abs(x) <= z * math.tan(pose.hfov_rad / 2))
    inside &= np.abs(y) <= z * math.tan(pose.vfov_rad / 2)
    return inside & (np.linalg.norm(p, axis=1) <= max_range_m)


def corner_rays(pose: CameraPose) -> np.ndarray:
    """Unit rays (4, 3) through the image corners: top-left, top-right, bottom-right, bottom-left
    (CORNERS)."""
    th, tv = math.tan(pose.hfov_rad / 2), math.tan(pose.vfov_rad / 2)
    rays = np.array([pose.forward + sx * th * pose.right + sy * tv * pose.up for sx, sy in CORNERS])
    return rays / np.linalg.norm(rays, axis=1, keepdims=True)


CORNERS = ((-1, 1), (1, 1), (1, -1), (-1, -1))


def ground_footprint(pose: CameraPose, max_range_m: float = 20_000.0) -> np.ndarray:
    """Where the corner rays meet the ground z = 0 (4, 3): c + t·d with t = −c_z / d_z; a ray
    that does not descend (or would go beyond ``max_range_m``) stops at that range."""
    rays = corner_rays(pose)
    cz = pose.position[2]
    with np.errstate(divide="ignore"):
        t = np.where(rays[:, 2] < 0, -cz / rays[:, 2], np.inf)
    t = np.minimum(t, max_range_m)
    return pose.position + rays * t[:, None]


def frustum_segments(pose: CameraPose, max_range_m: float = 20_000.0) -> np.ndarray:
    """Line segments (8, 2, 3) drawing the view pyramid: four rays to the ground footprint and
    the footprint's outline."""
    foot = ground_footprint(pose, max_range_m)
    rays = np.stack((np.broadcast_to(pose.position, (4, 3)), foot), axis=1)
    outline = np.stack((foot, np.roll(foot, -1, axis=0)), axis=1)
    return np.concatenate((rays, outline))


def matrix_to_wxyz(m: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation matrix (Shepperd's method)."""
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        q = (0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s)
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        q = ((m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s)
    elif m[1, 1] > m[2, 2]:
        s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        q = ((m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s)
    else:
        s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        q = ((m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s)
    out = np.array(q)
    return out / np.linalg.norm(out)


def dead_reckon(
    x_m: float, y_m: float, theta_rad: float, speed_mps: float, turn_rate_rps: float, dt_s: float
) -> tuple[float, float, float]:
    """Unicycle prediction over dt (seed eq. 1 integrated exactly at constant v, ω):
    θ' = θ + ω dt; x' = x + v/ω (sin θ' − sin θ), y' = y − v/ω (cos θ' − cos θ); straight if ω≈0."""
    th = theta_rad + turn_rate_rps * dt_s
    if abs(turn_rate_rps) < 1e-9:
        return (
            x_m + speed_mps * math.cos(theta_rad) * dt_s,
            y_m + speed_mps * math.sin(theta_rad) * dt_s,
            th,
        )
    r = speed_mps / turn_rate_rps
    return (
        x_m + r * (math.sin(th) - math.sin(theta_rad)),
        y_m - r * (math.cos(th) - math.cos(theta_rad)),
        th,
    )


def frustums_batch(
    xyz_m: np.ndarray,
    theta_rad: np.ndarray,
    azimuth_rad: np.ndarray,
    elevation_rad: np.ndarray,
    hfov_rad: np.ndarray,
    aspect: float = 4.0 / 3.0,
    max_range_m: float = 20_000.0,
) -> np.ndarray:
    """``frustum_segments`` of n cameras at once (n, 8, 2, 3): the same boresight, image-up and
    corner-ray equations, vectorised over the UAVs."""
    b = np.pi / 2 - theta_rad + azimuth_rad
    ce, se = np.cos(elevation_rad), np.sin(elevation_rad)
    f = np.stack((np.sin(b) * ce, np.cos(b) * ce, se), axis=1)
    u = np.stack((-se * np.sin(b), -se * np.cos(b), ce), axis=1)
    r = np.cross(f, u)
    th = np.tan(hfov_rad / 2)[:, None]
    tv = (np.tan(hfov_rad / 2) / max(aspect, 1e-6))[:, None]
    rays = np.stack([f + sx * th * r + sy * tv * u for sx, sy in CORNERS], axis=1)
    rays /= np.linalg.norm(rays, axis=2, keepdims=True)
    with np.errstate(divide="ignore"):
        t = np.where(rays[..., 2] < 0, -xyz_m[:, None, 2] / rays[..., 2], np.inf)
    foot = xyz_m[:, None, :] + rays * np.minimum(t, max_range_m)[..., None]
    apex = np.broadcast_to(xyz_m[:, None, :], foot.shape)
    spokes = np.stack((apex, foot), axis=2)
    outline = np.stack((foot, np.roll(foot, -1, axis=1)), axis=2)
    return np.concatenate((spokes, outline), axis=1)
