"""The viser server of a test bed: loopback only, one scene per client, fed from snapshots.

Design. One ``ViserServer`` per portal, bound to 127.0.0.1 on an OS-assigned port. Every scene
node is *client-scoped* (``client.scene``): a browser sees only what was built for its binding
(session, user, kind of view, selected UAV), so sessions and roles never leak into each other and
choosing a session or a UAV only rebinds or rebuilds that one client. Clients reach the server
only through the portal's proxy (portal.view3d_service), which authenticates the user, checks the
seat, and opens the upstream websocket on ``/t/<ticket>`` with a single-use ticket naming the
binding; a connection without a valid ticket (or with another Host than the loopback address) is
closed before any scene node is sent. A background thread reads the sessions' latest snapshots at
``rate_hz``, builds one ``scene.Frame`` per (session, snapshot, view) and applies it to each
client inside ``client.atomic()``, updating only nodes whose state changed.

Nodes: ``/ground``, ``/graticule``, ``/area``, ``/search/centres``, ``/search/progress``,
``/obstacle/<k>``, ``/target/<id>`` (+ ``/label``), ``/route/<id>``, and, so that a pass costs a
few messages per client whatever the number of UAVs: ``/uavs`` (every aircraft glyph in one
batched mesh: per-instance position, attitude, colour; rebuilt when the set of UAVs changes),
``/trails`` (every trail in one line-segments node), ``/frustums`` (every payload frustum in one
line-segments node, views with sensor). Map views label each UAV with ``/uav/<id>`` (a frame at
the UAV, moved in turns: each label every ``LABEL_EVERY`` passes, at once after a jump) holding
``/uav/<id>/label``; the sensor camera has no labels and leaves its own UAV out of ``/uavs``.
"""

from __future__ import annotations

import asyncio
import contextlib
import io
import logging
import math
import secrets
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from uastb.scenario.schema import Scenario
from uastb.views import scene as sc
from uastb.views.snapshot import Snapshot

log = logging.getLogger(__name__)

SourceFn = Callable[[int], "tuple[Snapshot | None, Scenario] | None"]
"""session id → (latest snapshot, scenario), or None when there is no such session."""
RecordingFn = Callable[[int], "Path | None"]
"""session id → the file of its recording (replay views), or None."""

TICKET_TTL_S = 30.0
TRAIL_PERIOD_S = 0.5  # trails and frustums are redrawn at most this often per client
FRUSTUM_PERIOD_S = 0.2
RECHECK_S = 1.0
REPLAY_JUMP_S = 30.0  # a replay view moving back or further than this starts its trails afresh
UAV_SPAN_M = 250.0  # drawn large so the glyphs read at area scale (real span ~10 m)
LABEL_EVERY = 5  # passes between two moves of one UAV label (at 10 Hz: 2 Hz, lag ≤ 0.5 s)
LABEL_TOL_M = 0.5  # a label that moved less stays where it is
LABEL_JUMP_M = 60.0  # a label that moved more (a seek, a new report after a gap) moves at once
LABEL_LIFT_M = 60.0  # labels sit this far above their UAV
AIRCRAFT = sc.aircraft_mesh(UAV_SPAN_M)


@dataclass(frozen=True)
class Binding:
    """Who a viser client is and what it may see (set by the portal's proxy)."""

    session_id: int
    user: str
    kind: str  # "map" (the 3D situational view) | "sensor" (the sensor camera)
    key: str  # the browser view's key (survives reconnects; the UAV choice is kept under it)
    view: sc.ViewFlags
    allowed: Callable[[], bool] = field(default=lambda: True, compare=False)  # re-checked
    replay: bool = False  # the view shows the session's recording at its key's replay time


@dataclass
class ViewState:
    """A browser view's choices, kept under its key: the selected UAV, the replay time (None:
    the live session)."""

    user: str
    session_id: int
    kind: str
    uav: int | None = None
    replay_t_s: float | None = None


class ClientView:
    """The scene of one connected viser client and the handles of its nodes."""

    def __init__(self, client, binding: Binding) -> None:
        self.client = client
        self.binding = binding
        self.nodes: dict[str, object] = {}
        self.last: dict[str, object] = {}  # node name → the value last sent
        self.built: str | None = None  # what the static layers were built for
        self.updated: dict[str, float] = {}  # slow layer → monotonic time of its last update
        self.targets: set[str] = set()  # names of the /target/<id> nodes
        self.trail_version: int | None = None  # the feed's trail version last drawn
        self.drawn: tuple[int, ...] = ()  # the UAVs in /uavs, in instance order
        self.labels: tuple[int, ...] = ()  # the UAVs with a /uav/<id> label, in order
        self.label_at = np.zeros((0, 3), np.float32)  # where each label's frame was last sent
        self.tick = 0  # feeding passes applied (schedules the label moves)
        self.checked = time.monotonic()

    # -- node helpers ---------------------------------------------------------------------------
    def _add(self, name: str, factory) -> object:
        handle = self.nodes.get(name)
        if handle is None:
            handle = factory()
            self.nodes[name] = handle
        return handle

    def _remove(self, name: str) -> None:
        handle = self.nodes.pop(name, None)
        for k in [k for k in self.last if k == name or k.startswith(name + "/")]:
            del self.last[k]
        for k in [k for k in self.nodes if k.startswith(name + "/")]:
            del self.nodes[k]
        if handle is not None:
            with contextlib.suppress(Exception):
                handle.remove()

    def _changed(self, name: str, value, tol: float = 0.0) -> bool:
        prev = self.last.get(name)
        if prev is not None:
            if isinstance(value, np.ndarray):
                if prev.shape == value.shape and (
                    np.array_equal(prev, value)
                    if value.dtype.kind in "biu"
                    else float(np.abs(prev - value).max(initial=0.0)) <= tol
                ):
                    return False
            elif prev == value:
                return False
        self.last[name] = value
        return True

    def due(self, layer: str, now: float, period_s: float) -> bool:
        """Rate-limit a slow layer (trails, frustums) to one update per ``period_s``."""
        if now - self.updated.get(layer, -math.inf) < period_s:
            return False
        self.updated[layer] = now
        return True

    def reset(self) -> None:
        self.client.scene.reset()
        self.nodes.clear()
        self.last.clear()
        self.updated.clear()
        self.targets = set()
        self.built = None
        self.trail_version = None
        self.drawn = ()
        self.labels = ()
        self.label_at = np.zeros((0, 3), np.float32)

    def names(self) -> list[str]:
        return sorted(self.nodes)

    def uav_position(self, uid: int) -> np.ndarray | None:
        """Where the glyph of ``uid`` was last sent (None if it is not drawn)."""
        handle = self.nodes.get("/uavs")
        if handle is None or uid not in self.drawn:
            return None
        return np.array(handle.batched_positions[self.drawn.index(uid)], dtype=float)

    # -- static layers --------------------------------------------------------------------------
    def build_static(self, static: sc.StaticScene, pal: sc.Palette, top_down: bool) -> None:
        s = self.client.scene
        x0, x1, y0, y1 = static.bounds_m
        cx, cy, _ = static.centre_m
        s.set_up_direction("+z")
        s.set_background_image(np.full((4, 4, 3), pal.sky, dtype=np.uint8), format="png")
        self.nodes["/ground"] = s.add_box(
            "/ground",
            color=pal.ground,
            dimensions=(x1 - x0, y1 - y0, 2.0),
            position=(cx, cy, -1.0),
            cast_shadow=False,
            receive_shadow=False,
        )
        self.nodes["/graticule"] = s.add_line_segments(
            "/graticule", points=static.graticule, colors=pal.grid, thickness=12.0
        )
        self.nodes["/area"] = s.add_line_segments(
            "/area",
            points=sc.polyline_segments(static.area_m),
            colors=pal.area,
            thickness=40.0 if top_down else 25.0,
        )
        cam = self.client.camera
        cam.near, cam.far = 5.0, 200_000.0
        if top_down:  # an oblique overview of the whole area from the south
            d = static.size_m
            cam.position = (cx, cy - 0.9 * d, 0.75 * d)
            cam.look_at = (cx, cy, 0.0)
            cam.up_direction = (0.0, 0.0, 1.0)

    # -- dynamic layers -------------------------------------------------------------------------
    def apply_obstacles(self, obstacles: np.ndarray, pal: sc.Palette) -> None:
        s = self.client.scene
        for k, (x, y, r) in enumerate(obstacles):
            name = f"/obstacle/{k}"
            if self._changed(name + "#r", round(float(r), 1)):
                self._remove(name)
                self.last[name + "#r"] = round(float(r), 1)
                self.nodes[name] = s.add_cylinder(
                    name,
                    radius=float(r),
                    height=sc.OBSTACLE_HEIGHT_M,
                    color=pal.obstacle,
                    opacity=0.75,
                    position=(float(x), float(y), sc.OBSTACLE_HEIGHT_M / 2),
                )
                self.last[name] = np.array((x, y))
            elif self._changed(name, np.array((x, y)), tol=0.5):
                self.nodes[name].position = (float(x), float(y), sc.OBSTACLE_HEIGHT_M / 2)
        k = len(obstacles)
        while f"/obstacle/{k}" in self.nodes:
            self._remove(f"/obstacle/{k}")
            self.last.pop(f"/obstacle/{k}#r", None)
            k += 1

    def apply_fleet(
        self, fleet: sc.Fleet, pal: sc.Palette, selected: int | None, hide: int | None = None
    ) -> None:
        """Every aircraft glyph in the one batched node ``/uavs`` (less ``hide``): rebuilt when
        the set of UAVs changes, else positions, attitudes, colours each one message when they
        changed."""
        fleet = fleet.without(hide)
        colours = sc.linear_rgb_u8(sc.fleet_colours(fleet, pal, selected))
        handle = self.nodes.get("/uavs")
        if handle is None or fleet.ids != self.drawn:
            self._remove("/uavs")
            self.drawn = fleet.ids
            if not fleet.ids:
                return
            verts, faces = AIRCRAFT
            self.nodes["/uavs"] = self.client.scene.add_batched_meshes_simple(
                "/uavs",
                verts,
                faces,
                batched_wxyzs=fleet.wxyzs,
                batched_positions=fleet.positions,
                batched_colors=colours,
                lod="off",
                side="double",
                flat_shading=True,
            )
            self.last["/uavs"] = fleet.positions
            self.last["/uavs#q"] = fleet.wxyzs
            self.last["/uavs#c"] = colours
            return
        if self._changed("/uavs", fleet.positions, tol=0.05):
            handle.batched_positions = fleet.positions
        if self._changed("/uavs#q", fleet.wxyzs, tol=1e-4):
            handle.batched_wxyzs = fleet.wxyzs
        if self._changed("/uavs#c", colours):
            handle.batched_colors = colours

    def apply_labels(
        self, fleet: sc.Fleet, static: sc.StaticScene, selected: int | None = None
    ) -> None:
        """A ``/uav/<id>`` frame (holding ``/uav/<id>/label``) per UAV, moved in turns
        (``sc.labels_due``); the selected UAV's label every pass."""
        self.tick += 1
        if fleet.ids != self.labels:
            self._relabel(fleet, static)
        if not self.labels:
            return
        moved = np.abs(fleet.positions - self.label_at).max(axis=1)
        urgent = np.array([i == selected for i in fleet.ids], dtype=bool)
        due = sc.labels_due(moved, self.tick, LABEL_EVERY, LABEL_TOL_M, LABEL_JUMP_M, urgent)
        for k in np.flatnonzero(due):
            self.nodes[f"/uav/{fleet.ids[k]}"].position = fleet.positions[k]
            self.label_at[k] = fleet.positions[k]

    def _relabel(self, fleet: sc.Fleet, static: sc.StaticScene) -> None:
        """Labels for a changed set of UAVs: drop the gone, add the new (at their position)."""
        s = self.client.scene
        sent = dict(zip(self.labels, self.label_at, strict=True))
        for uid in set(self.labels) - set(fleet.ids):
            self._remove(f"/uav/{uid}")
        at = np.zeros((len(fleet.ids), 3), np.float32)
        for k, uid in enumerate(fleet.ids):
            if uid in sent:
                at[k] = sent[uid]
                continue
            name = f"/uav/{uid}"
            at[k] = fleet.positions[k]
            self.nodes[name] = s.add_frame(name, show_axes=False, position=fleet.positions[k])
            self.nodes[name + "/label"] = s.add_label(
                name + "/label",
                static.names.get(uid, f"UAV-{uid}"),
                position=(0.0, 0.0, LABEL_LIFT_M),
                anchor="bottom-center",
            )
        self.labels = fleet.ids
        self.label_at = at

    def _lines(self, name: str, segments: np.ndarray, colour, thickness: float) -> None:
        """One line-segments node ``name`` holding ``segments`` (removed while there are none)."""
        handle = self.nodes.get(name)
        if not len(segments):
            self._remove(name)
            return
        if handle is None:
            self.nodes[name] = self.client.scene.add_line_segments(
                name, points=segments, colors=colour, thickness=thickness, thickness_units="screen"
            )
        else:
            handle.points = segments

    def apply_trails(self, segments: np.ndarray, pal: sc.Palette) -> None:
        """Every UAV's trail in the one node ``/trails``."""
        self._lines("/trails", segments, pal.trail, 3.0)

    def apply_tasks(self, tasks: dict[int, sc.TaskNode], uav_ids, pal: sc.Palette) -> None:
        s = self.client.scene
        for uid in uav_ids:
            name = f"/route/{uid}"
            task = tasks.get(uid)
            if task is None:
                if name in self.nodes:
                    self._remove(name)
                continue
            if self.last.get(name) is task.source:
                continue
            self._remove(name)
            self.last[name] = task.source
            seg = sc.polyline_segments(task.points)
            if len(seg):
                self.nodes[name] = s.add_line_segments(
                    name, points=seg, colors=pal.route, thickness=2.0, thickness_units="screen"
                )

    def apply_targets(
        self, targets: tuple[sc.TargetNode, ...], pal: sc.Palette, radius_m: float
    ) -> None:
        s = self.client.scene
        keep = set()
        self.targets |= {f"/target/{t.tid}" for t in targets}
        for t in targets:
            name = f"/target/{t.tid}"
            pos = np.array((t.position[0], t.position[1], radius_m))  # resting on the ground
            keep.add(name)
            colour = pal.target_found if t.found else pal.target
            if self._changed(name + "#c", colour):
                self._remove(name)
                self.last[name + "#c"] = colour
            handle = self._add(
                name,
                lambda name=name, pos=pos, colour=colour: s.add_icosphere(
                    name, radius=radius_m, color=colour, position=pos
                ),
            )
            self._add(
                name + "/label",
                lambda name=name, t=t: s.add_label(
                    name + "/label",
                    t.tid,
                    position=(0.0, 0.0, radius_m * 1.5),
                    anchor="bottom-center",
                ),
            )
            if self._changed(name, pos, tol=0.5):
                handle.position = pos
        for name in self.targets - keep:
            self._remove(name)
            self.last.pop(name + "#c", None)
        self.targets = keep

    def apply_search(self, frame: sc.Frame, pal: sc.Palette) -> None:
        s = self.client.scene
        if len(frame.search_points) and self._changed("/search/centres", frame.search_visited):
            colours = np.where(
                frame.search_visited[:, None], np.array((40, 170, 60)), np.array((230, 120, 30))
            ).astype(np.uint8)
            handle = self.nodes.get("/search/centres")
            if handle is None or len(handle.points) != len(frame.search_points):
                self._remove("/search/centres")
                self.last["/search/centres"] = frame.search_visited
                self.nodes["/search/centres"] = s.add_point_cloud(
                    "/search/centres",
                    points=frame.search_points.astype(np.float32),
                    colors=colours,
                    point_size=60.0,
                    point_shape="circle",
                    point_shading="flat",
                )
            else:
                handle.colors = colours
        text = f"search plan {frame.search_progress:.0%} visited"
        if frame.coverage_fraction is not None:
            text += f" · area covered {frame.coverage_fraction:.0%} (truth)"
        if self._changed("/search/progress", text):
            handle = self.nodes.get("/search/progress")
            if handle is not None:
                handle.text = text
                return
            self.nodes["/search/progress"] = s.add_label(
                "/search/progress", text, position=tuple(self._corner), anchor="bottom-left"
            )

    def apply_frustums(self, segments: np.ndarray, pal: sc.Palette) -> None:
        """Every payload frustum in the one node ``/frustums`` (sent if one moved ≥ 0.5 m)."""
        if len(segments) and "/frustums" in self.nodes:
            if not self._changed("/frustums", segments, tol=0.5):
                return
        else:
            self.last["/frustums"] = segments
        self._lines("/frustums", segments, pal.frustum, 2.0)

    _corner = (0.0, 0.0, 0.0)


class View3DServer:
    """The loopback viser server, its client bindings and the feeder thread."""

    def __init__(
        self,
        source: SourceFn,
        rate_hz: float = 10.0,
        host: str = "127.0.0.1",
        extrapolate: bool = True,
        trail_length: int = 120,
        recording: RecordingFn | None = None,
    ) -> None:
        if host not in ("127.0.0.1", "::1", "localhost"):
            raise ValueError("the viser server has no authentication: bind it to loopback only")
        self.source = source
        self.recording = recording
        self.rate_hz = rate_hz
        self.host = "127.0.0.1" if host == "localhost" else host
        self.extrapolate = extrapolate
        self.trail_length = trail_length
        self.viser = None
        self._lock = threading.Lock()
        self._tickets: dict[str, tuple[Binding, float]] = {}
        self._clients: dict[int, ClientView] = {}
        self._states: dict[str, ViewState] = {}
        self._feeds: dict[int, _SessionFeed] = {}
        self._replays: dict[str, _ReplayFeed] = {}  # view key → its recording and feed
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.frame_costs_s: list[float] = []  # wall time of each feeding pass (bounded)
        self.refused = 0  # upstream connections closed for want of a valid ticket

    # -- life cycle -----------------------------------------------------------------------------
    @property
    def port(self) -> int:
        return self.viser.get_port()

    @property
    def running(self) -> bool:
        return self.viser is not None

    def start(self, feed: bool = True) -> None:
        """Start viser on a free loopback port (and the feeder thread unless ``feed`` is off)."""
        if self.viser is not None:
            return
        import viser

        with contextlib.redirect_stdout(io.StringIO()):  # viser prints a banner
            server = viser.ViserServer(host=self.host, port=0, verbose=False)
        server.gui.configure_theme(show_logo=False, show_share_button=False)
        server.gui.main_panel.minimize()  # the view is embedded: keep viser's panel out of it
        server.on_client_connect(self._on_connect)
        server.on_client_disconnect(self._on_disconnect)
        self.viser = server
        self._stop.clear()
        if feed:
            self._thread = threading.Thread(target=self._run, name="viser-feed", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5.0)
            self._thread = None
        if self.viser is not None:
            with contextlib.redirect_stdout(io.StringIO()):
                self.viser.stop()
            self.viser = None
        with self._lock:
            self._clients.clear()
            self._tickets.clear()
            self._feeds.clear()
            replays, self._replays = self._replays, {}
        for r in replays.values():
            r.close()

    # -- bindings (called by the portal's proxy) ------------------------------------------------
    def issue_ticket(self, binding: Binding) -> str:
        """A single-use ticket naming ``binding``; the proxy connects upstream on /t/<ticket>."""
        ticket = secrets.token_urlsafe(24)
        now = time.monotonic()
        with self._lock:
            self._tickets = {k: v for k, v in self._tickets.items() if v[1] > now}
            self._tickets[ticket] = (binding, now + TICKET_TTL_S)
            state = self._states.get(binding.key)
            if state is None or state.user != binding.user:
                self._remember(
                    binding.key, ViewState(binding.user, binding.session_id, binding.kind)
                )
        return ticket

    def _remember(self, key: str, state: ViewState) -> None:
        self._states[key] = state
        while len(self._states) > 2000:  # bounded: forget the oldest keys
            self._states.pop(next(iter(self._states)))

    def select(
        self,
        key: str,
        user: str,
        session_id: int,
        kind: str,
        uav: int | None,
        replay_t_s: float | None = None,
    ) -> ViewState:
        """Choose the UAV a browser view follows and (replay views) the sim time it shows;
        connected clients of that view switch at the next frame."""
        with self._lock:
            state = self._states.get(key)
            if state is None or state.user != user or state.session_id != session_id:
                state = ViewState(user, session_id, kind)
                self._remember(key, state)
            state.kind = kind
            state.uav = uav
            state.replay_t_s = replay_t_s
        return state

    def state_of(self, key: str) -> ViewState | None:
        with self._lock:
            return self._states.get(key)

    def clients(self, session_id: int | None = None) -> list[ClientView]:
        with self._lock:
            return [
                v
                for v in self._clients.values()
                if session_id is None or v.binding.session_id == session_id
            ]

    def close_client(self, view: ClientView, code: int = 4403, reason: str = "") -> None:
        conn = self._connection(view.client.client_id)
        if conn is not None and self.viser is not None:
            asyncio.run_coroutine_threadsafe(conn.close(code, reason), self.viser.get_event_loop())

    def _connection(self, client_id: int):
        ws = getattr(self.viser, "_websock_server", None)
        return getattr(ws, "_live_connections", {}).get(client_id)

    async def _on_connect(self, client) -> None:
        conn = self._connection(client.client_id)
        binding = None
        try:
            binding = self._admit(conn)
        finally:  # anything but a valid ticket on the loopback Host: closed, nothing sent
            if binding is None:
                self.refused += 1
                if conn is not None:
                    await conn.close(4403, "reach the 3D view through the portal")
        if binding is not None:
            with self._lock:
                self._clients[client.client_id] = ClientView(client, binding)

    def _admit(self, conn) -> Binding | None:
        """The binding of the ticket in the upstream request's path, if the request is the
        proxy's: exactly one Host header naming the loopback port, an unexpired ticket."""
        request = getattr(conn, "request", None)
        if request is None:
            return None
        path = request.path or ""
        ticket = path[3:] if path.startswith("/t/") else ""
        with self._lock:
            entry = self._tickets.pop(ticket, None)  # presented once, whatever follows
        hosts = request.headers.get_all("Host")
        if hosts not in ([f"127.0.0.1:{self.port}"], [f"[::1]:{self.port}"]):
            return None
        if entry is None or entry[1] < time.monotonic():
            return None
        return entry[0]

    async def _on_disconnect(self, client) -> None:
        with self._lock:
            self._clients.pop(client.client_id, None)

    # -- feeding --------------------------------------------------------------------------------
    def _run(self) -> None:
        period = 1.0 / self.rate_hz
        next_at = time.monotonic()
        while not self._stop.is_set():
            t0 = time.perf_counter()
            try:
                self.step()
            except Exception:  # a bad frame must not stop the view
                log.exception("3D view update failed")
            cost = time.perf_counter() - t0
            if len(self.frame_costs_s) < 100_000:
                self.frame_costs_s.append(cost)
            next_at += period
            delay = next_at - time.monotonic()
            if delay < -period:  # fell behind: skip frames, do not burst
                next_at = time.monotonic()
                delay = 0.0
            self._stop.wait(max(delay, 0.0))

    def step(self) -> int:
        """One feeding pass over every connected client; returns the number of clients fed."""
        views = self.clients()
        by_session: dict[int, list[ClientView]] = {}
        for v in views:
            if not v.binding.replay:
                by_session.setdefault(v.binding.session_id, []).append(v)
        for sid in [s for s in self._feeds if s not in by_session]:
            del self._feeds[sid]
        now = time.monotonic()
        fed = self._step_replays([v for v in views if v.binding.replay], now)
        for sid, group in by_session.items():
            got = self.source(sid)
            if got is None:
                for v in group:
                    self.close_client(v, 4404, f"no session {sid}")
                continue
            snap, scenario = got
            feed = self._feeds.get(sid)
            if feed is None:
                feed = self._feeds[sid] = _SessionFeed(sc.static_scene(scenario), self.trail_length)
            if snap is None:
                continue
            feed.advance(snap)
            for v in group:
                if now - v.checked >= RECHECK_S:
                    v.checked = now
                    if not v.binding.allowed():
                        self.close_client(v, 4403, "the seat no longer permits this view")
                        continue
                state = self.state_of(v.binding.key)
                self._apply(v, feed, snap, state)
                fed += 1
        return fed

    def _step_replays(self, views: list[ClientView], now: float) -> int:
        """Feed the replay views: each key its recording's frame at the key's replay time."""
        keys = {v.binding.key for v in views}
        for key in [k for k in self._replays if k not in keys]:
            self._replays.pop(key).close()
        fed = 0
        for v in views:
            if now - v.checked >= RECHECK_S:
                v.checked = now
                if not v.binding.allowed():
                    self.close_client(v, 4403, "this replay view is no longer permitted")
                    continue
            state = self.state_of(v.binding.key)
            if state is None or state.replay_t_s is None:
                continue
            feed = self._replay_feed(v)
            if feed is None:
                self.close_client(v, 4404, f"no recording of session {v.binding.session_id}")
                continue
            got = feed.at(state.replay_t_s)
            if got is None:
                continue
            snap, _grown = got
            if v.last.get("#epoch") != feed.epoch:  # a seek: redraw the restarted trails now
                v.last["#epoch"] = feed.epoch
                v.updated.pop("trails", None)
            self._apply(v, feed.feed, snap, state)
            fed += 1
        return fed

    def _replay_feed(self, v: ClientView) -> _ReplayFeed | None:
        feed = self._replays.get(v.binding.key)
        if feed is not None and feed.session_id == v.binding.session_id:
            return feed
        if feed is not None:
            self._replays.pop(v.binding.key).close()
        path = self.recording(v.binding.session_id) if self.recording is not None else None
        if path is None or not Path(path).is_file():
            return None
        feed = self._replays[v.binding.key] = _ReplayFeed(
            v.binding.session_id, Path(path), self.trail_length
        )
        return feed

    def _apply(self, v: ClientView, feed: _SessionFeed, snap: Snapshot, state) -> None:
        selected = state.uav if state is not None else None
        if v.binding.kind == "sensor":
            self._apply_sensor(v, feed, snap, selected)
            return
        frame = feed.frame(snap, v.binding.view, self.extrapolate)
        pal = sc.PALETTES["map"]
        with v.client.atomic():
            if v.built is None:
                v.build_static(feed.static, pal, top_down=True)
                x0, _x1, y0, _y1 = feed.static.bounds_m
                v._corner = (x0 + 200.0, y0 + 200.0, 10.0)
                v.built = "map"
            now = time.monotonic()
            v.apply_obstacles(frame.obstacles, pal)
            v.apply_search(frame, pal)
            v.apply_targets(frame.targets, pal, radius_m=90.0)
            v.apply_tasks(frame.tasks, snap.uav_ids, pal)
            if v.trail_version != feed.trail_version and v.due("trails", now, TRAIL_PERIOD_S):
                v.apply_trails(feed.trail_segments(), pal)
                v.trail_version = feed.trail_version
            v.apply_fleet(frame.fleet, pal, selected)
            v.apply_labels(frame.fleet, feed.static, selected)
            if v.binding.view.sensor and v.due("frustums", now, FRUSTUM_PERIOD_S):
                v.apply_frustums(frame.frustum_segments, pal)

    def _apply_sensor(self, v: ClientView, feed: _SessionFeed, snap: Snapshot, selected) -> None:
        uid = selected if selected in snap.uav_ids else (snap.uav_ids[0] if snap.uav_ids else None)
        if uid is None:
            return
        cam = v.client.camera
        try:
            aspect = float(cam.aspect) if cam.aspect and math.isfinite(cam.aspect) else 4 / 3
        except (AssertionError, ZeroDivisionError):
            aspect = 4 / 3
        spec = sc.sensor_spec(snap, feed.static, uid, aspect, extrapolate=self.extrapolate)
        if spec is None:
            return
        pal = sc.sensor_palette(spec.sensor, spec.polarity)
        frame = feed.frame(
            snap, sc.ViewFlags(map=True, sensor=False, truth=False), self.extrapolate
        )
        with v.client.atomic():
            if v.built != pal.name:
                if v.built is not None:
                    v.reset()
                v.build_static(feed.static, pal, top_down=False)
                v.built = pal.name
            v.apply_obstacles(frame.obstacles, pal)
            v.apply_fleet(frame.fleet, pal, None, hide=uid)
            v.apply_targets(spec.in_view, pal, radius_m=25.0)
            pose = spec.pose
            if v._changed("#camera", np.concatenate((pose.position, pose.forward)), tol=1e-3):
                cam.position = pose.position
                cam.look_at = pose.look_at(1000.0)
                cam.up_direction = pose.up
            if v._changed("#fov", round(pose.vfov_rad, 5)):
                cam.fov = pose.vfov_rad


class _SessionFeed:
    """Per session: the static scene, the trails, and the frames of the latest snapshot."""

    def __init__(self, static: sc.StaticScene, trail_length: int) -> None:
        self.static = static
        self.trail_length = trail_length
        self.trails = sc.TrailBuffer(trail_length)
        self.trail_version = 0  # counts the changes of the trails (clients redraw on change)
        self._trail_segments: tuple[int, np.ndarray] | None = None
        self.seq = -1
        self._frames: dict[sc.ViewFlags, sc.Frame] = {}

    def advance(self, snap: Snapshot) -> set[int]:
        if snap.seq == self.seq:
            return set()
        self.seq = snap.seq
        self._frames = {}
        grown = self.trails.update(snap, self.static)
        if grown:
            self.trail_version += 1
        return grown

    def restart_trails(self) -> None:
        """Forget the trails (a replay seek)."""
        self.trails = sc.TrailBuffer(self.trail_length)
        self.trail_version += 1

    def trail_segments(self) -> np.ndarray:
        """All trails as one (m, 2, 3) float32 array, built once per version for all clients."""
        cached = self._trail_segments
        if cached is None or cached[0] != self.trail_version:
            seg = self.trails.all_segments()
            seg.setflags(write=False)
            cached = self._trail_segments = (self.trail_version, seg)
        return cached[1]

    def frame(self, snap: Snapshot, view: sc.ViewFlags, extrapolate: bool) -> sc.Frame:
        f = self._frames.get(view)
        if f is None:
            f = self._frames[view] = sc.build_frame(snap, self.static, view, extrapolate)
        return f


class _ReplayFeed:
    """Per replay view: its session's recording, the scene feed, the snapshot of the frame."""

    def __init__(self, session_id: int, path: Path, trail_length: int) -> None:
        from uastb.record.store import Recording

        self.session_id = session_id
        self.rec = Recording(path)
        scenario = Scenario.model_validate(self.rec.meta["scenario"])
        self.trail_length = trail_length
        self.feed = _SessionFeed(sc.static_scene(scenario), trail_length)
        self.memo: dict = {}  # equal commands → one object (routes are redrawn only on change)
        self.frame_t: float | None = None
        self.snap: Snapshot | None = None
        self.epoch = 0  # counts the seeks that restarted the trails
        self.asked: float | None = None  # the replay time of the last lookup

    def at(self, t_s: float) -> tuple[Snapshot, set[int]] | None:
        """The snapshot of the last frame at or before ``t_s`` and the UAVs whose trail grew."""
        if t_s == self.asked and self.snap is not None:
            return self.snap, set()
        if self.frame_t is not None and self.snap is not None:
            t = self.rec.frame_time_at(t_s)  # the same frame as before: no need to read it
            if t == self.frame_t:
                self.asked = t_s
                return self.snap, set()
        got = self.rec.frame_at(t_s, self.memo)
        if got is None:
            return None
        self.asked = t_s
        t, snap, _context = got
        if self.frame_t is not None and not 0.0 <= t - self.frame_t <= REPLAY_JUMP_S:
            self.feed.restart_trails()
            self.epoch += 1
        if len(self.memo) > 4096:
            self.memo.clear()
        self.frame_t = t
        self.snap = snap
        return self.snap, self.feed.advance(self.snap)

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.rec.close()
