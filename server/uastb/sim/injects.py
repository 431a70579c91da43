"""Instructor injects into a running simulation: a pop-up obstacle, a new target, a link down or
up, a UAV lost, wind. Each changes the ground truth (world, link model) only — the GCS and the
agents learn of it the way they would in flight: through sensing and through what stops
arriving.

Every inject is logged in ``sim.events`` and returned as an ``Inject`` record (sim time, kind,
what it created or changed), which sessions keep for review.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uastb.domain.messages import GCS_ID


class InjectError(ValueError):
    """An inject that cannot apply (unknown UAV, a link to itself, a UAV already lost …)."""


@dataclass(frozen=True)
class Inject:
    t_s: float
    kind: str
    id: str | None
    detail: str


def _record(sim, kind: str, ident: str | None, detail: str) -> Inject:
    sim.events.append((sim.t_s, f"inject {kind}: {detail}"))
    return Inject(sim.t_s, kind, ident, detail)


def _row(sim, uav_id: int) -> int:
    try:
        return sim.uav_ids.index(uav_id)
    except ValueError:
        raise InjectError(f"no UAV {uav_id}; have {list(sim.uav_ids)}") from None


def add_obstacle(
    sim, x_m: float, y_m: float, radius_m: float, vx_mps: float = 0.0, vy_mps: float = 0.0
) -> Inject:
    """A pop-up obstacle (static or moving) from now on."""
    if not radius_m > 0:
        raise InjectError("an obstacle needs a positive radius")
    w = sim.world
    ident = f"pop-{len(w.obstacle_ids) + 1}"  # ≤ 15 characters: a C16 track id
    w.obstacles = np.vstack([w.obstacles, [[x_m, y_m, vx_mps, vy_mps, radius_m]]])
    w.obstacle_appears_s = np.append(w.obstacle_appears_s, w.t_s)
    w.obstacle_ids = (*w.obstacle_ids, ident)
    moving = f", moving {vx_mps:.1f} E / {vy_mps:.1f} N m/s" if vx_mps or vy_mps else ""
    return _record(sim, "obstacle", ident, f"{ident} r={radius_m:.0f} m{moving}")


def add_target(sim, x_m: float, y_m: float, vx_mps: float = 0.0, vy_mps: float = 0.0) -> Inject:
    """A new target on the ground, to be found by the sensors like the others."""
    w = sim.world
    ident = f"tgt-{len(w.target_ids) + 1}"
    w.targets = np.vstack([w.targets, [[x_m, y_m, vx_mps, vy_mps]]])
    w.target_ids = (*w.target_ids, ident)
    return _record(sim, "target", ident, ident)


def set_link(sim, a: int, b: int, up: bool) -> Inject:
    """Cut (``up=False``) or restore the link between two entities, both directions: two UAVs
    (an override of S(t)), or a UAV and the GCS (id 0)."""
    for e in (a, b):
        if e != GCS_ID:
            _row(sim, e)
    if a == b:
        raise InjectError("a link joins two different entities")
    pairs = {(a, b), (b, a)}
    if up:
        sim.links.cut_links -= pairs
    else:
        sim.links.cut_links |= pairs
    name = " - ".join("GCS" if e == GCS_ID else f"UAV {e}" for e in (a, b))
    kind = "link_up" if up else "link_down"
    return _record(sim, kind, None, f"{name} {'restored' if up else 'cut'}")


def set_wind(sim, east_mps: float, north_mps: float) -> Inject:
    """A constant wind from now on: every flying UAV drifts with it (its guidance, which knows
    only where it is, has to correct); 0, 0 is calm."""
    speed = float(np.hypot(east_mps, north_mps))
    if not speed <= 60.0:
        raise InjectError("wind above 60 m/s is not a training condition")
    sim.world.wind_mps = np.array([east_mps, north_mps], dtype=float)
    if speed == 0.0:
        return _record(sim, "wind", None, "calm")
    towards = float(np.degrees(np.arctan2(east_mps, north_mps))) % 360.0
    blowing_from = (towards + 180.0) % 360.0
    return _record(sim, "wind", None, f"wind {speed:.1f} m/s from {blowing_from:03.0f}°")


def lose_uav(sim, uav_id: int) -> Inject:
    """The UAV is lost (crashed, shot down): it stops flying, sensing and reporting."""
    k = _row(sim, uav_id)
    if not sim.world.uav.alive[k]:
        raise InjectError(f"UAV {uav_id} is already lost")
    sim.world.uav.alive[k] = False
    return _record(sim, "uav_lost", str(uav_id), f"UAV {uav_id} lost")


KINDS = ("obstacle", "target", "link_down", "link_up", "uav_lost", "wind")


def apply(sim, kind: str, args: dict) -> Inject:
    """Apply inject ``kind`` with the operator's ``args`` (positions as lon_deg/lat_deg in the
    scenario frame, velocities east/north in m/s, UAV ids); InjectError when it cannot be."""
    if kind in ("obstacle", "target"):
        x, y = sim.frame.to_local(args["lon_deg"], args["lat_deg"])
        if kind == "target":
            return add_target(sim, float(x), float(y))
        return add_obstacle(
            sim,
            float(x),
            float(y),
            args["radius_m"],
            args.get("velocity_east_mps", 0.0),
            args.get("velocity_north_mps", 0.0),
        )
    if kind in ("link_down", "link_up"):
        a, b = args["uavs"]
        return set_link(sim, a, b, up=kind == "link_up")
    if kind == "uav_lost":
        return lose_uav(sim, args["uav"])
    if kind == "wind":
        return set_wind(sim, args["east_mps"], args["north_mps"])
    raise InjectError(f"unknown inject {kind!r}")
