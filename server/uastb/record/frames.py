"""What a recording frame keeps of the ground truth, in local metres (for review and exports)."""

from __future__ import annotations


def truth_frame(sim) -> dict:
    """The truth of a ``uastb.sim.simulation.Simulation`` now: per UAV (rows in ``ids`` order)
    x, y, θ, v, ω, alive, energy %, planner fallbacks; active obstacles x, y, r; targets x, y;
    what the GCS has found; coverage fraction; the GCS's phase."""
    w = sim.world
    u = w.uav
    rows = []
    for k, agent in enumerate(sim.agents):
        rows.append(
            [
                round(float(u.x_m[k]), 2),
                round(float(u.y_m[k]), 2),
                round(float(u.theta_rad[k]), 5),
                round(float(u.speed_mps[k]), 3),
                round(float(u.turn_rate_rps[k]), 5),
                bool(u.alive[k]),
                round(float(w.energy_pct[k]), 3),
                int(getattr(agent, "fallbacks", 0)),
            ]
        )
    mask = w.active_obstacle_mask()
    obstacles = [
        [oid, round(float(o[0]), 2), round(float(o[1]), 2), float(o[4])]
        for oid, o, m in zip(w.obstacle_ids, w.obstacles, mask, strict=True)
        if m
    ]
    phase = sim.gcs.phase
    trace = getattr(sim, "_formation_trace", None)
    rms = trace.rms_m[-1] if trace is not None and trace.rms_m else None
    return {
        "ids": list(sim.uav_ids),
        "uav": rows,
        "obstacles": obstacles,
        "targets": [
            [tid, round(float(t[0]), 2), round(float(t[1]), 2)]
            for tid, t in zip(w.target_ids, w.targets, strict=True)
        ],
        "found": {tid: round(v[2], 2) for tid, v in sim.gcs.found.items()},
        "coverage": round(float(w.coverage.fraction), 5),
        "phase": phase.spec.kind if phase is not None else "done",
        "formation_rms_m": None if rms is None else round(float(rms), 2),
    }
