"""Files a headless run writes: metrics.json, tracks.csv, search.png and formation.png."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from uastb.geo import theta_rad_to_bearing_deg
from uastb.sim.simulation import Simulation

COLOURS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf", "#8c564b", "#e377c2"]


def write_outputs(sim: Simulation, metrics: dict, out_dir: Path) -> list[Path]:
    """Write every output of one run into ``out_dir`` (created); returns the paths written."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [
        _write_metrics(metrics, out_dir / "metrics.json"),
        _write_tracks(sim, out_dir / "tracks.csv"),
    ]
    paths += _write_plots(sim, out_dir)
    return paths


def _write_metrics(metrics: dict, path: Path) -> Path:
    path.write_text(json.dumps(metrics, indent=2, default=_json_default) + "\n")
    return path


def _json_default(obj):
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, tuple):
        return list(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def _write_tracks(sim: Simulation, path: Path) -> Path:
    rows = sim.tracks.rows
    xs = np.array([r[2] for r in rows])
    ys = np.array([r[3] for r in rows])
    lon, lat = sim.frame.to_geodetic(xs, ys) if rows else (np.zeros(0), np.zeros(0))
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["t_s", "uav", "lon_deg", "lat_deg", "bearing_deg", "speed_mps", "mode"])
        for k, (t, uid, _x, _y, theta, speed, mode) in enumerate(rows):
            w.writerow(
                [
                    f"{t:.2f}",
                    uid,
                    f"{lon[k]:.7f}",
                    f"{lat[k]:.7f}",
                    f"{round(theta_rad_to_bearing_deg(theta), 2) % 360.0:.2f}",
                    f"{speed:.2f}",
                    mode,
                ]
            )
    return path


def _phase_window(sim: Simulation, kinds: tuple[str, ...]) -> list[tuple[float, float]]:
    out = []
    for ph in sim.gcs.phases:
        if ph.spec.kind in kinds and ph.started_s is not None:
            out.append((ph.started_s, ph.ended_s if ph.ended_s is not None else sim.t_s))
    return out


def _base_axes(sim: Simulation, title: str):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Polygon

    fig, ax = plt.subplots(figsize=(9, 8), dpi=110)
    w = sim.world
    ax.add_patch(
        Polygon(w.area_m / 1000.0, closed=True, fill=False, ec="k", lw=1.5, label="search area")
    )
    for k, (x, y, _vx, _vy, r) in enumerate(w.obstacles):
        ax.add_patch(
            Circle(
                (x / 1000, y / 1000),
                r / 1000,
                fc="#888",
                ec="k",
                alpha=0.6,
                label="obstacle" if k == 0 else None,
            )
        )
        ax.annotate(w.obstacle_ids[k], (x / 1000, y / 1000), ha="center", va="center", fontsize=8)
    found = sim.gcs.found
    for k, tid in enumerate(w.target_ids):
        x, y = w.targets[k, :2] / 1000
        ok = tid in found
        ax.plot(
            x,
            y,
            marker="*" if ok else "X",
            ms=14,
            color="gold" if ok else "red",
            mec="k",
            ls="none",
            label=("target (found)" if ok else "target (not found)"),
        )
        ax.annotate(tid, (x, y), textcoords="offset points", xytext=(6, 6), fontsize=8)
    ax.set_aspect("equal")
    ax.set_xlabel("east (km)")
    ax.set_ylabel("north (km)")
    ax.set_title(title)
    ax.grid(True, lw=0.3)
    return fig, ax, plt


def _tracks_by_uav(sim: Simulation, windows: list[tuple[float, float]]):
    rows = sim.tracks.rows
    out: dict[int, list[np.ndarray]] = {}
    for t0, t1 in windows:
        for uid in sim.uav_ids:
            pts = np.array([(r[2], r[3]) for r in rows if r[1] == uid and t0 <= r[0] <= t1])
            if len(pts):
                out.setdefault(uid, []).append(pts)
    return out


def _dedupe_legend(ax) -> None:
    handles, labels = ax.get_legend_handles_labels()
    seen = {}
    for h, lab in zip(handles, labels, strict=True):
        seen.setdefault(lab, h)
    ax.legend(seen.values(), seen.keys(), loc="upper right", fontsize=7, framealpha=0.85)


def _write_plots(sim: Simulation, out_dir: Path) -> list[Path]:
    paths = []
    m = sim.summary(0.0).metrics
    # search.png — coverage waypoints by assigned UAV and the search trajectories (seed Fig. 2)
    fig, ax, plt = _base_axes(
        sim,
        f"{sim.scenario.name}: coverage search — coverage {m['coverage_fraction']:.1%}, "
        f"{m['targets_found']}/{m['targets_total']} targets",
    )
    centres, labels = sim.gcs.search_centres, sim.gcs.search_labels
    ids = sorted(sim.gcs.states) if len(centres) else []
    for k, uid in enumerate(ids):
        c = centres[labels == k] / 1000
        col = COLOURS[sim.uav_ids.index(uid) % len(COLOURS)]
        ax.plot(c[:, 0], c[:, 1], "o", mfc="none", color=col, ms=5)
    windows = _phase_window(sim, ("search", "loiter"))
    for uid, segs in _tracks_by_uav(sim, windows).items():
        col = COLOURS[sim.uav_ids.index(uid) % len(COLOURS)]
        for seg in segs:
            ax.plot(seg[:, 0] / 1000, seg[:, 1] / 1000, "-", color=col, lw=0.9, label=f"UAV {uid}")
            ax.plot(seg[0, 0] / 1000, seg[0, 1] / 1000, "^", color=col, ms=7)
    _dedupe_legend(ax)
    p = out_dir / "search.png"
    fig.savefig(p, bbox_inches="tight")
    plt.close(fig)
    paths.append(p)
    # formation.png — formation routes with the flown tracks and formation snapshots (Figs. 4–5)
    rms = m["formation_rms_error_m"]
    fig, ax, plt = _base_axes(
        sim,
        f"{sim.scenario.name}: formation flight — RMS slot error "
        + (f"{rms:.1f} m" if rms is not None else "n/a"),
    )
    fwins = _phase_window(sim, ("formation",))
    for ph in sim.gcs.phases:
        if ph.spec.kind == "formation" and "task" in ph.detail:
            task = ph.detail["task"]
            wp = task.command.waypoint_array() / 1000
            ax.plot(wp[:, 0], wp[:, 1], "ks--", ms=6, lw=0.8, mfc="w", label="formation waypoints")
            ref = task.path.sample(50.0) / 1000
            ax.plot(ref[:, 0], ref[:, 1], "k-", lw=0.5, alpha=0.6, label="reference path")
    for uid, segs in _tracks_by_uav(sim, fwins).items():
        col = COLOURS[sim.uav_ids.index(uid) % len(COLOURS)]
        for seg in segs:
            ax.plot(seg[:, 0] / 1000, seg[:, 1] / 1000, "-", color=col, lw=0.9, label=f"UAV {uid}")
    _formation_snapshots(sim, ax, fwins)
    _dedupe_legend(ax)
    p = out_dir / "formation.png"
    fig.savefig(p, bbox_inches="tight")
    plt.close(fig)
    paths.append(p)
    return paths


def _formation_snapshots(sim: Simulation, ax, windows) -> None:
    """Draw the formation's shape (UAV positions joined) a few times per formation phase."""
    rows = sim.tracks.rows
    by_t: dict[float, dict[int, tuple[float, float]]] = {}
    for t, uid, x, y, *_ in rows:
        by_t.setdefault(round(t, 2), {})[uid] = (x, y)
    times = sorted(by_t)
    for t0, t1 in windows:
        span = [t for t in times if t0 <= t <= t1]
        if not span:
            continue
        for t in span[len(span) // 3 :: max(1, len(span) // 5)]:
            pts = np.array(list(by_t[t].values())) / 1000
            if len(pts) >= 3:
                order = np.argsort(
                    np.arctan2(pts[:, 1] - pts[:, 1].mean(), pts[:, 0] - pts[:, 0].mean())
                )
                loop = np.vstack([pts[order], pts[order][:1]])
                ax.plot(loop[:, 0], loop[:, 1], "-", color="#444", lw=0.6, alpha=0.7)
                ax.plot(pts[:, 0], pts[:, 1], "k.", ms=3)
