"""After-action review of a recorded session: what happened, per session and per trainee.

Everything is computed from the recording alone (the frames' snapshots, events), so a session of
before a restart, or one still running, is reviewed the same way:

- coverage over time, time to find each target (from the start and from the search phase),
  formation error over time, minimum separation between UAVs and minimum obstacle clearance
  over time, obstacle incursions (entries into an obstacle's circle), planner fallbacks;
- per trainee: commands sent, how the UAVs answered and how fast (command-to-acknowledgement
  latency), seats held and for how long, handoffs asked, granted and denied, injects.

``review`` returns plain data (JSON-ready); ``plots`` draws it with matplotlib (Agg);
``report_html`` makes the hand-out; ``tracks_csv`` and ``tracks_kml`` export the true tracks.
"""

from __future__ import annotations

import base64
import html
import io
from collections import defaultdict

import numpy as np

from uastb.domain.defaults import DEFAULT_ALT_M
from uastb.geo import LocalFrame, theta_rad_to_bearing_deg
from uastb.record.events import HANDOFF_KINDS
from uastb.record.events import EventKind as K
from uastb.record.store import Recording
from uastb.scenario.schema import Scenario


def _series(rec: Recording):
    """Arrays over the frames' snapshots: t (k,), xy (k, n, 2), alive (k, n), obstacles per
    frame (id, x, y, r), found (target → first report time) …"""
    ts, xy, alive, energy, cover, form, obstacles, found, fallbacks = ([] for _ in range(9))
    ids: list[int] = []
    for snap in rec.snapshots():
        ids = list(snap.uav_ids)
        n = len(ids)
        ts.append(snap.t_s)
        xy.append(snap.truth_xy_m)
        alive.append(snap.alive)
        energy.append(_or(snap.truth_energy_pct, n, 100.0))
        fallbacks.append(_or(snap.planner_fallbacks, n, 0).astype(int).tolist())
        cover.append(snap.coverage_fraction)
        form.append(snap.formation_rms_m)
        obstacles.append(
            [
                (oid, float(row[0]), float(row[1]), float(row[4]))
                for oid, row in zip(snap.obstacle_ids, snap.obstacles, strict=True)
            ]
        )
        found.append({tid: float(v[2]) for tid, v in snap.found.items()})
    return {
        "t": np.array(ts),
        "ids": ids,
        "xy": np.array(xy) if xy else np.zeros((0, 0, 2)),
        "alive": np.array(alive) if alive else np.zeros((0, 0), dtype=bool),
        "energy": np.array(energy) if energy else np.zeros((0, 0)),
        "coverage": np.array(cover),
        "formation": form,
        "obstacles": obstacles,
        "found": found,
        "fallbacks": fallbacks,
    }


def _or(values: np.ndarray | None, n: int, default: float) -> np.ndarray:
    """A per-UAV truth array, or ``default`` for each UAV when the snapshot has none."""
    return np.full(n, default) if values is None else np.asarray(values)


def _separation(xy: np.ndarray, alive: np.ndarray) -> np.ndarray:
    """Minimum distance between two live UAVs, per frame (inf with fewer than two)."""
    out = np.full(len(xy), np.inf)
    for k, (p, a) in enumerate(zip(xy, alive, strict=True)):
        q = p[a]
        if len(q) >= 2:
            d = np.linalg.norm(q[:, None, :] - q[None, :, :], axis=-1)
            d[np.diag_indices(len(q))] = np.inf
            out[k] = d.min()
    return out


def _clearance(xy: np.ndarray, alive: np.ndarray, obstacles: list) -> np.ndarray:
    """Per frame and UAV: distance to the nearest obstacle's edge (negative = inside)."""
    out = np.full(alive.shape, np.inf)
    for k, obs in enumerate(obstacles):
        if not obs:
            continue
        o = np.array([[x, y, r] for _id, x, y, r in obs], dtype=float)
        d = np.linalg.norm(xy[k][:, None, :] - o[None, :, :2], axis=-1) - o[None, :, 2]
        out[k] = np.where(alive[k], d.min(axis=1), np.inf)
    return out


def _incursions(t: np.ndarray, clearance: np.ndarray, ids: list[int]) -> list[dict]:
    """Each entry of a UAV into an obstacle's circle: when, how long, how deep."""
    out = []
    for j, uid in enumerate(ids):
        inside = clearance[:, j] < 0
        k = 0
        while k < len(t):
            if inside[k]:
                start = k
                while k < len(t) and inside[k]:
                    k += 1
                depth = float(-clearance[start:k, j].min())
                out.append(
                    {
                        "uav": uid,
                        "t_s": float(t[start]),
                        "duration_s": float(t[k - 1] - t[start]),
                        "depth_m": round(depth, 1),
                    }
                )
            k += 1
    return out


def _trainees(events, end_s: float = 0.0) -> dict:
    """Per user: commands and their answers and latencies, attempts refused before reaching a
    UAV (by the portal or the page), seats, handoffs, injects."""
    people: dict[str, dict] = defaultdict(
        lambda: {
            "commands": 0,
            "accepted": 0,
            "refused": 0,
            "attempts_refused": [],
            "latencies_s": [],
            "by_type": defaultdict(int),
            "seats": [],
            "handoffs": {"requested": 0, "granted": 0, "denied": 0, "released": 0},
            "injects": 0,
        }
    )
    open_seats: dict[tuple[str, str], float] = {}
    last_t = end_s  # seats still held are counted to the end of the recording
    for e in events:
        last_t = max(last_t, e.t_s)
        who = e.actor
        if e.kind == K.COMMAND and who:
            p = people[who]
            p["commands"] += 1
            p["by_type"][e.data.get("type", "?")] += 1
            for answer in e.data.get("answers", {}).values():
                if answer.get("result") == "accepted":
                    p["accepted"] += 1
                elif answer.get("result") in ("rejected", "not_authorised", "refused"):
                    p["refused"] += 1
                if "latency_s" in answer:
                    p["latencies_s"].append(answer["latency_s"])
        elif e.kind == K.REFUSED and who:
            people[who]["refused"] += 1
            people[who]["attempts_refused"].append(
                {"t_s": e.t_s, "what": e.data.get("what"), "reason": e.data.get("reason")}
            )
        elif e.kind == K.JOIN and who:
            for (user, seat), t0 in list(open_seats.items()):
                if user == who:
                    people[user]["seats"].append({"seat": seat, "from_s": t0, "to_s": e.t_s})
                    del open_seats[(user, seat)]
            open_seats[(who, e.data["position"])] = e.t_s
        elif e.kind in (K.LEAVE, K.HANDOFF_GRANT, K.HANDOFF_RELEASE, K.ASSIGN):
            leaving = (
                [(who, s) for s in e.data.get("positions", [])]
                if e.kind == K.LEAVE
                else [(e.data.get("previous"), e.data.get("seat") or e.data.get("position"))]
            )
            for user, seat in leaving:
                if user and (user, seat) in open_seats:
                    t0 = open_seats.pop((user, seat))
                    people[user]["seats"].append({"seat": seat, "from_s": t0, "to_s": e.t_s})
            if e.kind == K.HANDOFF_GRANT and who:
                people[who]["handoffs"]["granted"] += 1
            if e.kind == K.HANDOFF_RELEASE and who:
                people[who]["handoffs"]["released"] += 1
        elif e.kind == K.HANDOFF_REQUEST and who:
            people[who]["handoffs"]["requested"] += 1
        elif e.kind == K.HANDOFF_DENY and who:
            people[who]["handoffs"]["denied"] += 1
        elif e.kind == K.INJECT and who:
            people[who]["injects"] += 1
    for (user, seat), t0 in open_seats.items():
        people[user]["seats"].append({"seat": seat, "from_s": t0, "to_s": last_t})
    out = {}
    for user, p in people.items():
        lat = np.array(p["latencies_s"], dtype=float)
        out[user] = {
            "commands": p["commands"],
            "accepted": p["accepted"],
            "refused": p["refused"],
            "attempts_refused": p["attempts_refused"],
            "by_type": dict(p["by_type"]),
            "latency_s": (
                {
                    "median": round(float(np.median(lat)), 4),
                    "p90": round(float(np.percentile(lat, 90)), 4),
                    "max": round(float(lat.max()), 4),
                }
                if len(lat)
                else None
            ),
            "seats": p["seats"],
            "seat_time_s": round(sum(s["to_s"] - s["from_s"] for s in p["seats"]), 1),
            "handoffs": p["handoffs"],
            "injects": p["injects"],
        }
    return out


def _alerts(events, end_s: float) -> list[dict]:
    """Each operator alert of the session: what, which UAVs and obstacle, from when to when (an
    alert still on at the end lasts to ``end_s``), its worst severity, who acknowledged it."""
    by_id: dict[int, dict] = {}
    for ev in events:
        if ev.kind not in (K.ALERT, K.ALERT_END, K.ALERT_ACK):
            continue
        aid = ev.data.get("id")
        a = by_id.setdefault(
            aid,
            {"id": aid, "kind": ev.data.get("alert_kind"), "severity": "caution", "acked_by": None},
        )
        if ev.kind == K.ALERT_ACK:
            if a["acked_by"] is None:
                a["acked_by"], a["acked_s"] = ev.actor, ev.t_s
            continue
        for k in ("uavs", "obstacle", "to", "start_s"):
            a.setdefault(k, ev.data.get(k))
        a.setdefault("text", ev.data.get("text"))
        if ev.data.get("severity") == "warning":
            a["severity"] = "warning"
        if ev.kind == K.ALERT_END:
            a["end_s"] = ev.data.get("end_s")
    out = []
    for a in by_id.values():
        start = a.get("start_s") or 0.0
        end = a.get("end_s")
        a["ongoing"] = end is None
        a["duration_s"] = round((end if end is not None else end_s) - start, 2)
        a.setdefault("acked_s", None)
        out.append(a)
    return sorted(out, key=lambda a: (a.get("start_s") or 0.0, a["id"] or 0))


def review(rec: Recording) -> dict:
    """The after-action review of a recording (JSON-ready)."""
    s = _series(rec)
    t, ids = s["t"], s["ids"]
    events = rec.events()
    out: dict = {
        "session": rec.meta.get("session"),
        "name": rec.meta.get("name"),
        "scenario": (rec.meta.get("scenario") or {}).get("name"),
        "span_s": list(rec.span()),
        "frames": len(t),
    }
    if not len(t):
        end = rec.span()[1]
        return out | {"alerts": _alerts(events, end), "trainees": _trainees(events, end)}
    sep = _separation(s["xy"], s["alive"])
    clear = _clearance(s["xy"], s["alive"], s["obstacles"])
    first_found: dict[str, float] = {}
    for found in s["found"]:
        for tid, ft in found.items():
            first_found.setdefault(tid, float(ft))
    search_start = next(
        (e.t_s for e in events if e.kind == K.SIM and "search started" in e.data.get("text", "")),
        None,
    )
    targets = list(next(rec.snapshots()).target_ids)
    fallbacks_end = s["fallbacks"][-1]
    form = [(float(tk), f) for tk, f in zip(t, s["formation"], strict=True) if f is not None]
    finite_sep = sep[np.isfinite(sep)]
    finite_clear = clear[np.isfinite(clear)]
    out.update(
        {
            "coverage": {
                "t_s": t.tolist(),
                "fraction": s["coverage"].tolist(),
                "final": float(s["coverage"][-1]),
            },
            "targets": {
                tid: {
                    "found_at_s": first_found.get(tid),
                    "after_search_start_s": (
                        None
                        if tid not in first_found or search_start is None
                        else round(first_found[tid] - search_start, 2)
                    ),
                }
                for tid in targets
            },
            "formation": {
                "t_s": [a for a, _ in form],
                "rms_m": [b for _, b in form],
                "final_rms_m": form[-1][1] if form else None,
            },
            "separation": {
                "t_s": t.tolist(),
                "min_m": [None if not np.isfinite(v) else round(float(v), 1) for v in sep],
                "overall_min_m": round(float(finite_sep.min()), 1) if len(finite_sep) else None,
            },
            "obstacle_clearance": {
                "overall_min_m": round(float(finite_clear.min()), 1) if len(finite_clear) else None,
                "incursions": _incursions(t, clear, ids),
            },
            "planner_fallbacks": dict(zip(map(str, ids), fallbacks_end, strict=True)),
            "energy_used_pct": {
                str(uid): round(float(s["energy"][0, j] - s["energy"][-1, j]), 2)
                for j, uid in enumerate(ids)
            },
            "handoffs": [
                e.as_dict()
                for e in events
                if e.kind in HANDOFF_KINDS or e.kind in (K.ASSIGN, K.CONTROL)
            ],
            "injects": [e.as_dict() for e in events if e.kind == K.INJECT],
            "bookmarks": [e.as_dict() for e in events if e.kind == K.BOOKMARK],
            "alerts": _alerts(events, float(t[-1])),
            "trainees": _trainees(events, float(t[-1])),
        }
    )
    return out


# -- plots and the hand-out ---------------------------------------------------------------------
def plots(aar: dict) -> dict[str, bytes]:
    """PNG figures of the review: coverage, separation, formation error, latencies."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figs: dict[str, bytes] = {}

    def save(name: str, fig) -> None:
        buf = io.BytesIO()
        fig.tight_layout()
        fig.savefig(buf, format="png", dpi=110)
        plt.close(fig)
        figs[name] = buf.getvalue()

    if "coverage" in aar:
        fig, ax = plt.subplots(figsize=(6.4, 3.0))
        ax.plot(aar["coverage"]["t_s"], np.array(aar["coverage"]["fraction"]) * 100)
        for tid, v in aar["targets"].items():
            if v["found_at_s"] is not None:
                ax.axvline(v["found_at_s"], color="tab:red", lw=0.8, alpha=0.6)
                ax.annotate(tid, (v["found_at_s"], 2), fontsize=7, color="tab:red")
        ax.set(xlabel="sim time (s)", ylabel="area covered (%)", title="Coverage and targets found")
        save("coverage", fig)
        fig, ax = plt.subplots(figsize=(6.4, 3.0))
        sep = [np.nan if v is None else v for v in aar["separation"]["min_m"]]
        ax.plot(aar["separation"]["t_s"], sep)
        ax.set(xlabel="sim time (s)", ylabel="min separation (m)", title="Closest pair of UAVs")
        save("separation", fig)
    if aar.get("formation", {}).get("t_s"):
        fig, ax = plt.subplots(figsize=(6.4, 3.0))
        ax.plot(aar["formation"]["t_s"], aar["formation"]["rms_m"])
        ax.set(xlabel="sim time (s)", ylabel="RMS slot error (m)", title="Formation error")
        ax.set_yscale("log")
        save("formation", fig)
    people = {u: p for u, p in aar.get("trainees", {}).items() if p["latency_s"]}
    if people:
        fig, ax = plt.subplots(figsize=(6.4, 3.0))
        names = sorted(people)
        ax.bar(names, [people[n]["latency_s"]["median"] * 1000 for n in names])
        ax.set(ylabel="median ack latency (ms)", title="Command to acknowledgement, per trainee")
        save("latency", fig)
    return figs


def _metres(value, missing: str) -> str:
    """A distance for the review page: "12.3 m", or why there is none."""
    return f"— ({missing})" if value is None else f"{value} m"


def report_html(aar: dict) -> str:
    """A self-contained HTML hand-out (figures embedded)."""
    e = html.escape
    figs = plots(aar)
    parts = [
        "<!doctype html><html lang='en'><meta charset='utf-8'>",
        f"<title>After-action review — {e(str(aar.get('name')))}</title>",
        "<style>body{font:14px system-ui,sans-serif;max-width:60rem;margin:2rem auto;"
        "color:#111}table{border-collapse:collapse;margin:.5rem 0 1rem}td,th{border:1px solid"
        " #ccc;padding:.2rem .5rem;text-align:left}th{background:#eee}img{max-width:100%}"
        "</style>",
        f"<h1>After-action review: {e(str(aar.get('name')))}</h1>",
        f"<p>Scenario <b>{e(str(aar.get('scenario')))}</b>, session {aar.get('session')}, "
        f"sim time {aar['span_s'][0]:.0f}–{aar['span_s'][1]:.0f} s, {aar['frames']} frames.</p>",
    ]
    if "coverage" in aar:
        sep = _metres(aar["separation"]["overall_min_m"], "fewer than two UAVs")
        clr = _metres(aar["obstacle_clearance"]["overall_min_m"], "no obstacles")
        rms = _metres(aar["formation"]["final_rms_m"], "no formation flown")
        parts += [
            "<h2>Mission</h2><table>",
            f"<tr><th>Area covered</th><td>{aar['coverage']['final'] * 100:.1f} %</td></tr>",
            f"<tr><th>Minimum separation</th><td>{sep}</td></tr>",
            f"<tr><th>Minimum obstacle clearance</th><td>{clr}</td></tr>",
            f"<tr><th>Obstacle incursions</th><td>"
            f"{len(aar['obstacle_clearance']['incursions'])}</td></tr>",
            f"<tr><th>Final formation RMS error</th><td>{rms}</td></tr>",
            f"<tr><th>Planner fallbacks</th><td>{sum(aar['planner_fallbacks'].values())}</td></tr>",
            "</table><h3>Targets</h3><table><tr><th>target</th><th>found at (s)</th>"
            "<th>after search start (s)</th></tr>",
        ]
        for tid, v in aar["targets"].items():
            found, after = (
                "—" if v[k] is None else v[k] for k in ("found_at_s", "after_search_start_s")
            )
            parts.append(f"<tr><td>{e(tid)}</td><td>{found}</td><td>{after}</td></tr>")
        parts.append("</table>")
    for name, png in figs.items():
        data = base64.b64encode(png).decode()
        parts.append(f"<figure><img alt='{e(name)}' src='data:image/png;base64,{data}'></figure>")
    parts.append(
        "<h2>Trainees</h2><table><tr><th>user</th><th>commands</th><th>accepted</th>"
        "<th>refused</th><th>median latency (ms)</th><th>seat time (s)</th><th>handoffs "
        "(asked / granted / denied)</th><th>injects</th></tr>"
    )
    for user, p in sorted(aar.get("trainees", {}).items()):
        lat = p["latency_s"]
        h = p["handoffs"]
        parts.append(
            f"<tr><td>{e(user)}</td><td>{p['commands']}</td><td>{p['accepted']}</td>"
            f"<td>{p['refused']}</td><td>{'—' if not lat else round(lat['median'] * 1000, 1)}</td>"
            f"<td>{p['seat_time_s']}</td><td>{h['requested']} / {h['granted']} / "
            f"{h['denied']}</td><td>{p['injects']}</td></tr>"
        )
    parts.append("</table>")
    alerts = aar.get("alerts") or []
    parts.append(f"<h2>Alerts ({len(alerts)})</h2>")
    if alerts:
        parts.append(
            "<table><tr><th>from (s)</th><th>for (s)</th><th>kind</th><th>severity</th>"
            "<th>UAVs</th><th>obstacle</th><th>what</th><th>acknowledged by</th></tr>"
        )
        for a in alerts:
            ack = "—" if a["acked_by"] is None else f"{e(a['acked_by'])} at {a['acked_s']:.1f} s"
            parts.append(
                f"<tr><td>{(a.get('start_s') or 0.0):.1f}</td><td>{a['duration_s']:.1f}"
                f"{' (still on)' if a['ongoing'] else ''}</td><td>{e(str(a['kind']))}</td>"
                f"<td>{e(a['severity'])}</td><td>{e(', '.join(map(str, a.get('uavs') or [])))}"
                f"</td><td>{e(str(a.get('obstacle') or '—'))}</td><td>{e(str(a.get('text')))}</td>"
                f"<td>{ack}</td></tr>"
            )
        parts.append("</table>")
    else:
        parts.append("<p>No alerts were raised.</p>")
    if aar.get("bookmarks"):
        parts.append("<h2>Bookmarks</h2><ul>")
        for b in aar["bookmarks"]:
            parts.append(f"<li>{b['t_s']:.1f} s — {e(str(b['data'].get('label', '')))}</li>")
        parts.append("</ul>")
    parts.append("</html>")
    return "".join(parts)


# -- exports ------------------------------------------------------------------------------------
def _frame_of(rec: Recording) -> LocalFrame:
    """The scenario's local frame (the recording keeps the scenario it ran)."""
    return Scenario.model_validate(rec.meta["scenario"]).frame()


def _alt(rec: Recording) -> dict[int, float]:
    return {u["id"]: u.get("alt_m", DEFAULT_ALT_M) for u in rec.meta["scenario"]["uavs"]}


def tracks_csv(rec: Recording) -> str:
    """True tracks: one row per frame and UAV (sim time, lon, lat, alt, bearing, speed …)."""
    frame = _frame_of(rec)
    alt = _alt(rec)
    lines = ["t_s,uav,lon_deg,lat_deg,alt_m,bearing_deg,speed_mps,turn_rate_rps,alive,energy_pct"]
    for snap in rec.snapshots():
        n = len(snap.uav_ids)
        speed = _or(snap.truth_speed_mps, n, np.nan)
        omega = _or(snap.truth_turn_rate_rps, n, np.nan)
        energy = _or(snap.truth_energy_pct, n, np.nan)
        lon, lat = frame.to_geodetic(snap.truth_xy_m[:, 0], snap.truth_xy_m[:, 1])
        bearing = theta_rad_to_bearing_deg(snap.truth_theta_rad)
        for k, uid in enumerate(snap.uav_ids):
            lines.append(
                f"{snap.t_s:.2f},{uid},{float(lon[k]):.7f},{float(lat[k]):.7f},"
                f"{alt.get(uid, 0.0):.0f},{float(bearing[k]):.2f},{speed[k]:.2f},"
                f"{omega[k]:.5f},{int(snap.alive[k])},{energy[k]:.2f}"
            )
    return "\n".join(lines) + "\n"


def tracks_kml(rec: Recording) -> str:
    """True tracks as KML 2.2: one time-stamped gx:Track per UAV (Google Earth, QGIS …)."""
    from datetime import UTC, datetime, timedelta

    frame = _frame_of(rec)
    alt = _alt(rec)
    epoch = datetime(2027, 1, 1, tzinfo=UTC)  # sim t = 0, as on the wire
    per: dict[int, list[tuple[float, float, float]]] = defaultdict(list)
    for snap in rec.snapshots():
        lon, lat = frame.to_geodetic(snap.truth_xy_m[:, 0], snap.truth_xy_m[:, 1])
        for k, uid in enumerate(snap.uav_ids):
            if snap.alive[k]:
                per[uid].append((snap.t_s, float(lon[k]), float(lat[k])))
    name = html.escape(str(rec.meta.get("name", "session")))
    out = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        '<kml xmlns="http://www.opengis.net/kml/2.2" xmlns:gx="http://www.google.com/kml/ext/2.2">',
        f"<Document><name>{name}</name>",
    ]
    for uid, pts in sorted(per.items()):
        out.append(
            f"<Placemark><name>UAV {uid}</name><gx:Track><altitudeMode>absolute</altitudeMode>"
        )
        for t, _lon, _lat in pts:
            when = (epoch + timedelta(seconds=t)).strftime("%Y-%m-%dT%H:%M:%S.%fZ")
            out.append(f"<when>{when}</when>")
        for _t, lon, lat in pts:
            out.append(f"<gx:coord>{lon:.7f} {lat:.7f} {alt.get(uid, 0.0):.0f}</gx:coord>")
        out.append("</gx:Track></Placemark>")
    out.append("</Document></kml>")
    return "\n".join(out) + "\n"
