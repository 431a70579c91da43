// The moving map (Leaflet, no tile server): scene layers, UAVs with trails, tasks, coverage,
// obstacles, targets, footprints, ground-truth ghosts, selection, follow and map-click tools.

import { gridStep, turn } from "./geo.js";
import { linkLost } from "./meta.js";

const L = window.L;
const TILE_KEY = "uastb.tileUrl";
const TRAIL_POINTS = 150;
const COLOURS = ["#4fd1c5", "#f6ad55", "#90cdf4", "#f687b3", "#b794f4", "#9ae6b4", "#fbd38d", "#feb2b2"];

export const uavColour = (id) => COLOURS[(id - 1 + COLOURS.length) % COLOURS.length];
export const tileUrl = () => localStorage.getItem(TILE_KEY) || "";
export function setTileUrl(url) {
  if (url) localStorage.setItem(TILE_KEY, url);
  else localStorage.removeItem(TILE_KEY);
}

const ll = ([lon, lat]) => [lat, lon];

function uavIcon(id, name) {
  const html = `<div class="uav-marker" data-uav-id="${id}" title="${name}">
    <svg class="uav-glyph" viewBox="-16 -16 32 32" width="30" height="30" aria-hidden="true">
      <path d="M0,-14 L9,11 L0,6 L-9,11 Z" fill="${uavColour(id)}" stroke="#0b1620" stroke-width="1.5"/>
    </svg><span class="uav-label">${name}</span><span class="uav-flag"></span></div>`;
  return L.divIcon({ className: "uav-icon", html, iconSize: [30, 30], iconAnchor: [15, 15] });
}

function ghostIcon(id) {
  const html = `<div class="ghost-marker" data-truth-uav-id="${id}">
    <svg viewBox="-16 -16 32 32" width="26" height="26" aria-hidden="true">
      <path d="M0,-14 L9,11 L0,6 L-9,11 Z" fill="none" stroke="#e2e8f0" stroke-width="1.5" stroke-dasharray="3 2"/>
    </svg></div>`;
  return L.divIcon({ className: "ghost-icon", html, iconSize: [26, 26], iconAnchor: [13, 13] });
}

function targetIcon(id, found) {
  const cls = found ? "target found" : "target truth";
  return L.divIcon({
    className: "target-icon",
    html: `<div class="${cls}" data-target-id="${id}"><span>◆</span><em>${id}</em></div>`,
    iconSize: [18, 18],
    iconAnchor: [9, 9],
  });
}

export class MissionMap {
  /** options: onSelect(uavId), sceneUavs (names) */
  constructor(container, { onSelect } = {}) {
    this.onSelect = onSelect || (() => {});
    this.map = L.map(container, { zoomSnap: 0.25, preferCanvas: false, attributionControl: false });
    this.map.setView([0, 0], 2);
    L.control.scale({ imperial: false, maxWidth: 160 }).addTo(this.map);
    this.tiles = null;
    this.applyTiles();
    const pane = (name, z) => {
      this.map.createPane(name).style.zIndex = z;
      return name;
    };
    this.panes = { grid: pane("grid", 250), coverage: pane("coverage", 360), tasks: pane("tasks", 420) };
    this.layers = {
      grid: L.layerGroup().addTo(this.map),
      scene: L.layerGroup().addTo(this.map),
      coverage: L.layerGroup().addTo(this.map),
      obstacles: L.layerGroup().addTo(this.map),
      tasks: L.layerGroup().addTo(this.map),
      plans: L.layerGroup().addTo(this.map),
      footprints: L.layerGroup().addTo(this.map),
      targets: L.layerGroup().addTo(this.map),
      trails: L.layerGroup().addTo(this.map),
      truth: L.layerGroup().addTo(this.map),
      uavs: L.layerGroup().addTo(this.map),
      draft: L.layerGroup().addTo(this.map),
    };
    L.control.layers(null, {
      "Graticule": this.layers.grid,
      "Scenario (area, routes)": this.layers.scene,
      "Coverage": this.layers.coverage,
      "Obstacles": this.layers.obstacles,
      "Routes & loiter zones": this.layers.tasks,
      "Uploaded routes": this.layers.plans,
      "Sensor footprints": this.layers.footprints,
      "Targets": this.layers.targets,
      "Trails": this.layers.trails,
      "Ground truth": this.layers.truth,
    }, { collapsed: true, position: "topright" }).addTo(this.map);
    this.uavs = new Map(); // id → {marker, trail, from, to, t0, stale}
    this.selected = null;
    this.follow = false;
    this.clickTool = null;
    this.sceneUavs = new Map();
    this.animDuration = 500;
    this.map.on("moveend zoomend", () => this.drawGraticule());
    this.map.on("click", (ev) => this.clickTool && this.clickTool(ev.latlng.lng, ev.latlng.lat));
    this.map.on("dragstart", () => this.follow && this.setFollow(false, true));
    this.edge = this.edgeMarker(container);
    this.map.on("move zoom resize", () => this.placeEdge());
    this.drawGraticule();
    requestAnimationFrame(() => this.animate());
  }

  applyTiles() {
    if (this.tiles) this.tiles.remove();
    this.tiles = null;
    const url = tileUrl();
    if (url) this.tiles = L.tileLayer(url, { maxZoom: 19 }).addTo(this.map);
    this.map.getContainer().classList.toggle("has-tiles", Boolean(url));
  }

  // ---- static scene -----------------------------------------------------------------------
  setScene(scene) {
    const g = this.layers.scene;
    g.clearLayers();
    for (const u of scene.uavs) this.sceneUavs.set(u.id, u);
    if (scene.area.length) {
      const area = L.polygon(scene.area.map(ll), {
        color: "#63b3ed", weight: 2, dashArray: "6 4", fill: true, fillOpacity: 0.04, interactive: false, className: "search-area",
      }).addTo(g);
      this.areaBounds = area.getBounds();
      this.fitArea();
    }
    for (const r of scene.routes) {
      const pts = r.waypoints.map(ll);
      if (r.closed && pts.length > 2) pts.push(pts[0]);
      L.polyline(pts, { color: "#a0aec0", weight: 1.5, dashArray: "2 6", interactive: false })
        .bindTooltip(`route ${r.id}: ${r.name}`, { sticky: true }).addTo(g);
      const last = r.waypoints[r.waypoints.length - 1];
      L.marker(ll(last), {
        interactive: false,
        icon: L.divIcon({ className: "route-tag", html: `<span>${r.id}</span>`, iconSize: [20, 14] }),
      }).addTo(g);
    }
    this.staticObstacles = scene.obstacles.filter((o) => o.appears_at_s === null && !o.moving);
    for (const o of scene.obstacles) {
      if (o.appears_at_s === null && !o.moving) continue; // static ones come with the picture
      L.circle([o.lat_deg, o.lon_deg], {
        radius: o.radius_m, color: "#fc8181", weight: 1, dashArray: "3 5", fill: false, interactive: false,
      }).bindTooltip(`${o.id}: ${o.moving ? "moving" : "pop-up"} obstacle${o.appears_at_s !== null ? ` (appears at sim ${o.appears_at_s} s)` : ""}`)
        .addTo(g);
    }
    this.sensorRadius = Math.max(...scene.uavs.map((u) => u.sensor_radius_m), 0);
  }

  /** The whole search area in view (animated unless `animate` is false). */
  fitArea(animate = true) {
    this.map.invalidateSize();
    if (this.areaBounds) this.map.fitBounds(this.areaBounds, { padding: [24, 24], animate });
  }

  /** Show the area and UAV `id` together (an operator finding their UAV); false before its
   * first position is known. */
  focusUav(id) {
    const v = this.uavs.get(id);
    if (!v) return false;
    this.map.invalidateSize();
    const box = L.latLngBounds([v.to.latlng, v.to.latlng]);
    if (this.areaBounds) box.extend(this.areaBounds);
    this.map.fitBounds(box.pad(0.05), { padding: [24, 24], animate: false });
    this.placeEdge();
    return true;
  }

  // ---- an arrow at the map's edge towards the selected UAV when it is off-screen -----------
  edgeMarker(container) {
    const node = L.DomUtil.create("button", "edge-marker", container);
    node.type = "button";
    node.hidden = true;
    node.innerHTML = '<span class="edge-arrow" aria-hidden="true">➤</span><span class="edge-text"></span>';
    L.DomEvent.disableClickPropagation(node);
    L.DomEvent.on(node, "click", (ev) => {
      L.DomEvent.stop(ev);
      this.centreOnSelected();
    });
    return node;
  }

  /** Put the edge arrow on the ray from the map's centre to the selected UAV, wholly inside
   * the map (hidden while the UAV is in view): pixel geometry of the container, 6 px margin. */
  placeEdge() {
    const node = this.edge;
    const v = this.selected === null ? null : this.uavs.get(this.selected);
    const size = this.map.getSize();
    if (!v || !size.x || !size.y) {
      node.hidden = true;
      return;
    }
    const at = this.current(v, performance.now()).latlng;
    const p = this.map.latLngToContainerPoint(at);
    const inside = p.x >= 0 && p.y >= 0 && p.x <= size.x && p.y <= size.y;
    node.hidden = inside;
    if (inside) return;
    const name = this.sceneUavs.get(this.selected)?.name || `UAV-${this.selected}`;
    const km = this.map.distance(this.map.getCenter(), at) / 1000;
    node.querySelector(".edge-text").textContent = `${name} ${km < 10 ? km.toFixed(1) : Math.round(km)} km`;
    node.title = `${name} is off the map: click to pan to it`;
    node.setAttribute("aria-label", `${name} is off the map, ${km.toFixed(1)} km away: pan to it`);
    node.dataset.uavId = String(this.selected);
    const cx = size.x / 2;
    const cy = size.y / 2;
    const dx = p.x - cx;
    const dy = p.y - cy;
    const hx = Math.max(0, cx - node.offsetWidth / 2 - 6); // how far the marker's centre may go
    const hy = Math.max(0, cy - node.offsetHeight / 2 - 6);
    const k = Math.min(hx / Math.max(Math.abs(dx), 1e-9), hy / Math.max(Math.abs(dy), 1e-9));
    node.style.left = `${cx + dx * k}px`;
    node.style.top = `${cy + dy * k}px`;
    node.querySelector(".edge-arrow").style.transform = `rotate(${Math.atan2(dy, dx)}rad)`;
  }

  drawGraticule() {
    const g = this.layers.grid;
    g.clearLayers();
    const b = this.map.getBounds();
    const [w, e, s, n] = [b.getWest(), b.getEast(), b.getSouth(), b.getNorth()];
    const step = gridStep(Math.min(e - w, n - s));
    const digits = Math.max(0, -Math.floor(Math.log10(step) + 1e-9) + (step < 1 && String(step).includes("5") ? 1 : 0));
    const style = { color: "#2d4a5f", weight: 1, interactive: false, pane: this.panes.grid };
    // labels clear of the zoom buttons in the top-left corner and of each other
    const clear = (latlng, side) => {
      const p = this.map.latLngToContainerPoint(latlng);
      return side === "top" ? p.x > 64 : p.y > 120;
    };
    for (let x = Math.ceil(w / step) * step; x <= e; x += step) {
      L.polyline([[s, x], [n, x]], style).addTo(g);
      if (clear([n, x], "top")) this.gridLabel(g, [n, x], `${x.toFixed(digits)}°E`, "top");
    }
    for (let y = Math.ceil(s / step) * step; y <= n; y += step) {
      L.polyline([[y, w], [y, e]], style).addTo(g);
      if (clear([y, w], "left")) this.gridLabel(g, [y, w], `${y.toFixed(digits)}°N`, "left");
    }
  }

  gridLabel(g, latlng, text, side) {
    L.marker(latlng, {
      interactive: false, keyboard: false, pane: this.panes.grid,
      icon: L.divIcon({ className: `grid-label ${side}`, html: `<span>${text}</span>`, iconSize: null }),
    }).addTo(g);
  }

  // ---- live picture -----------------------------------------------------------------------
  update(pic) {
    if (!pic.uavs) return;
    const seen = new Set();
    for (const u of pic.uavs) {
      seen.add(u.id);
      this.updateUav(u);
    }
    for (const [id, v] of this.uavs) {
      if (!seen.has(id)) {
        v.marker.remove();
        v.trail.remove();
        this.uavs.delete(id);
      }
    }
    this.drawTasks(pic.uavs);
    this.drawFootprints(pic.uavs);
    this.drawObstacles(pic.obstacles || []);
    this.drawCoverage(pic.search);
    this.drawTargets(pic.targets || [], pic.truth);
    this.drawTruth(pic.truth);
    if (this.follow && this.selected !== null) {
      const v = this.uavs.get(this.selected);
      if (v) this.map.panTo(v.to.latlng, { animate: true, duration: 0.4 });
    }
    this.placeEdge();
  }

  updateUav(u) {
    const now = performance.now();
    const latlng = L.latLng(u.lat_deg, u.lon_deg);
    let v = this.uavs.get(u.id);
    if (!v) {
      const name = this.sceneUavs.get(u.id)?.name || `UAV-${u.id}`;
      const marker = L.marker(latlng, { icon: uavIcon(u.id, name), keyboard: true, title: name, riseOnHover: true });
      marker.on("click", (ev) => {
        L.DomEvent.stopPropagation(ev);
        this.select(u.id);
        this.onSelect(u.id);
      });
      marker.addTo(this.layers.uavs);
      const trail = L.polyline([], { color: uavColour(u.id), weight: 2, opacity: 0.55, interactive: false })
        .addTo(this.layers.trails);
      v = { marker, trail, from: { latlng, bearing: u.bearing_deg }, to: { latlng, bearing: u.bearing_deg }, t0: now };
      this.uavs.set(u.id, v);
      this.setGlyph(v, latlng, u.bearing_deg);
    } else {
      const cur = this.current(v, now);
      v.from = cur;
      v.to = { latlng, bearing: u.bearing_deg };
      v.t0 = now;
    }
    const pts = v.trail.getLatLngs();
    const last = pts[pts.length - 1];
    if (!last || last.distanceTo(latlng) > 20) {
      v.trail.addLatLng(latlng);
      if (pts.length > TRAIL_POINTS) v.trail.setLatLngs(pts.slice(-TRAIL_POINTS));
    }
    const stale = linkLost(u);
    const node = v.marker.getElement()?.querySelector(".uav-marker");
    if (node) {
      node.dataset.bearing = String(u.bearing_deg);
      node.dataset.mode = u.mode;
      node.classList.toggle("stale", stale);
      node.classList.toggle("selected", this.selected === u.id);
      node.querySelector(".uav-flag").textContent = stale ? `LINK LOST ${Math.round(u.link_age_s)}s` : "";
    }
  }

  current(v, now) {
    const k = Math.min(1, (now - v.t0) / this.animDuration);
    const a = v.from.latlng;
    const b = v.to.latlng;
    return {
      latlng: L.latLng(a.lat + (b.lat - a.lat) * k, a.lng + (b.lng - a.lng) * k),
      bearing: v.from.bearing + turn(v.from.bearing, v.to.bearing) * k,
    };
  }

  setGlyph(v, latlng, bearing) {
    v.marker.setLatLng(latlng);
    const svg = v.marker.getElement()?.querySelector(".uav-glyph");
    if (svg) svg.style.transform = `rotate(${bearing.toFixed(1)}deg)`;
  }

  animate() {
    const now = performance.now();
    for (const v of this.uavs.values()) {
      if (now - v.t0 > this.animDuration + 50) continue;
      const c = this.current(v, now);
      this.setGlyph(v, c.latlng, c.bearing);
    }
    if (!this.edge.hidden) this.placeEdge();
    requestAnimationFrame(() => this.animate());
  }

  /** True when `key`'s content changed since the last call (skip redrawing what did not). */
  changed(key, value) {
    const sig = JSON.stringify(value);
    this.sigs = this.sigs || {};
    if (this.sigs[key] === sig) return false;
    this.sigs[key] = sig;
    return true;
  }

  drawTasks(uavs) {
    const tasks = uavs.map((u) => [u.id, u.route, u.loiter, u.route ? [u.lat_deg.toFixed(3), u.lon_deg.toFixed(3)] : 0]);
    if (!this.changed("tasks", [this.selected, tasks])) return;
    const g = this.layers.tasks;
    g.clearLayers();
    for (const u of uavs) {
      const colour = uavColour(u.id);
      const mine = this.selected === u.id;
      if (u.route && u.route.length) {
        const pts = u.route.map(ll);
        L.polyline([[u.lat_deg, u.lon_deg], pts[0]], { color: colour, weight: 1, dashArray: "2 4", opacity: 0.6, interactive: false, pane: this.panes.tasks }).addTo(g);
        L.polyline(pts, { color: colour, weight: mine ? 3 : 1.5, opacity: mine ? 0.95 : 0.55, interactive: false, pane: this.panes.tasks })
          .addTo(g);
        pts.forEach((p, i) =>
          L.circleMarker(p, { radius: mine ? 4 : 2.5, color: colour, weight: 1, fillOpacity: 0.9, pane: this.panes.tasks, interactive: mine })
            .bindTooltip(`UAV ${u.id} waypoint ${i + 1}`)
            .addTo(g));
      }
      if (u.loiter) {
        L.circle(ll(u.loiter.centre), {
          radius: u.loiter.radius_m, color: colour, weight: 2, dashArray: "2 6", lineCap: "round", fill: false, interactive: false, pane: this.panes.tasks,
          className: "loiter-zone",
        }).addTo(g);
        L.marker(ll(u.loiter.centre), {
          interactive: false,
          icon: L.divIcon({ className: "loiter-tag", html: `<span>${u.loiter.direction === "cw" ? "↻" : "↺"} ${u.id}</span>`, iconSize: null }),
        }).addTo(g);
      }
    }
  }

  drawFootprints(uavs) {
    const g = this.layers.footprints;
    g.clearLayers();
    for (const u of uavs) {
      const fp = u.payload?.footprint;
      if (!fp) continue;
      L.polyline([[u.lat_deg, u.lon_deg], ll(fp.centre)], { color: "#f6e05e", weight: 1, opacity: 0.5, interactive: false }).addTo(g);
      const style = { color: "#f6e05e", weight: this.selected === u.id ? 2 : 1, fillOpacity: 0.08, interactive: false, className: "footprint" };
      // the oblique footprint (the image corners on the ground) when the server gives it
      if (fp.polygon && fp.polygon.length >= 3) L.polygon(fp.polygon.map(ll), style).addTo(g);
      else L.circle(ll(fp.centre), { radius: fp.radius_m, ...style }).addTo(g);
    }
  }

  /** True when a picture obstacle is one of the scenario's fixed ones (same place and size,
   * within 5 m); the others move, popped up or were injected. */
  isStatic(o) {
    if (o.moving) return false; // the picture says so (velocity ≠ 0)
    return (this.staticObstacles || []).some((s) => Math.abs(s.radius_m - o.radius_m) < 1
      && this.map.distance([s.lat_deg, s.lon_deg], [o.lat_deg, o.lon_deg]) < 5);
  }

  drawObstacles(obstacles) {
    const g = this.layers.obstacles;
    g.clearLayers();
    // three kinds, three symbols: fixed (red, solid), moving (orange, dashed, with its
    // velocity), popped up / injected (magenta, thick, "POP"); loiter zones are rings without fill
    for (const o of obstacles) {
      const fixed = this.isStatic(o);
      const kind = fixed ? "static" : o.moving ? "moving" : "popup";
      const colour = { static: "#f56565", moving: "#ed8936", popup: "#d53f8c" }[kind];
      L.circle([o.lat_deg, o.lon_deg], {
        radius: o.radius_m, color: colour, weight: kind === "popup" ? 3 : 1.5, dashArray: kind === "moving" ? "6 3" : null,
        fillColor: colour, fillOpacity: kind === "popup" ? 0.3 : 0.22,
        interactive: false, className: `obstacle ${fixed ? "static" : "dynamic"} ${kind}`,
      }).addTo(g);
      if (kind === "moving") {
        const ahead = 60; // s of motion drawn as an arrow
        const to = L.latLng(o.lat_deg + (o.velocity_north_mps * ahead) / 111320,
          o.lon_deg + (o.velocity_east_mps * ahead) / (111320 * Math.cos((o.lat_deg * Math.PI) / 180)));
        L.polyline([[o.lat_deg, o.lon_deg], to], { color: colour, weight: 2, interactive: false, className: "obstacle-velocity" }).addTo(g);
      } else if (kind === "popup") {
        L.marker([o.lat_deg, o.lon_deg], { interactive: false, icon: L.divIcon({ className: "popup-tag", html: "<span>POP</span>", iconSize: null }) }).addTo(g);
      }
    }
  }

  drawCoverage(search) {
    if (!this.changed("coverage", search && search.visited)) return;
    const g = this.layers.coverage;
    g.clearLayers();
    if (!search || !search.centres.length) return;
    const r = this.sensorRadius || 300;
    search.centres.forEach((c, i) => {
      const done = search.visited[i];
      L.circle(ll(c), {
        radius: r * 0.72, stroke: false, fillColor: done ? "#38a169" : "#4a5568", fillOpacity: done ? 0.22 : 0.1,
        interactive: false, pane: this.panes.coverage,
      }).addTo(g);
      L.circleMarker(ll(c), { radius: 2, stroke: false, fillColor: done ? "#68d391" : "#718096", fillOpacity: 0.9, interactive: false, pane: this.panes.coverage })
        .addTo(g);
    });
  }

  drawTargets(found, truth) {
    if (!this.changed("targets", [found, truth && truth.targets])) return;
    const g = this.layers.targets;
    g.clearLayers();
    for (const t of found) {
      L.marker([t.lat_deg, t.lon_deg], { icon: targetIcon(t.id, true), keyboard: false })
        .bindTooltip(`target ${t.id} found at sim ${Math.round(t.found_t_s)} s by UAV ${t.reporter}`).addTo(g);
    }
    if (truth) {
      for (const t of truth.targets.filter((x) => !x.found)) {
        L.marker([t.lat_deg, t.lon_deg], { icon: targetIcon(t.id, false), keyboard: false })
          .bindTooltip(`target ${t.id} (truth, not found yet)`).addTo(g);
      }
    }
  }

  drawTruth(truth) {
    const g = this.layers.truth;
    g.clearLayers();
    if (!truth) return;
    for (const u of truth.uavs) {
      const m = L.marker([u.lat_deg, u.lon_deg], { icon: ghostIcon(u.id), interactive: false, keyboard: false }).addTo(g);
      const node = m.getElement()?.querySelector(".ghost-marker");
      if (node) {
        node.querySelector("svg").style.transform = `rotate(${u.bearing_deg}deg)`;
        node.classList.toggle("dead", !u.alive);
      }
    }
  }

  // ---- uploaded / drafted plans -----------------------------------------------------------
  showPlan(id, waypoints, closed = false) {
    const pts = waypoints.map(ll);
    if (closed && pts.length > 2) pts.push(pts[0]);
    const line = L.polyline(pts, { color: "#e9d8fd", weight: 2.5, dashArray: "10 6", className: "plan-route" })
      .bindTooltip(`uploaded route ${id}`);
    line.addTo(this.layers.plans);
    const el = line.getElement();
    if (el) el.dataset.routeId = id;
    waypoints.forEach((p) => L.circleMarker(ll(p), { radius: 3, color: "#e9d8fd", weight: 1, fillOpacity: 1, interactive: false }).addTo(this.layers.plans));
    return line;
  }

  clearPlans() {
    this.layers.plans.clearLayers();
  }

  /** Draft route/loiter shown while the operator clicks on the map. */
  drawDraft(points, { loiter } = {}) {
    const g = this.layers.draft;
    g.clearLayers();
    if (loiter) {
      L.circle(ll(loiter.centre), { radius: loiter.radius_m, color: "#fefcbf", weight: 2, dashArray: "4 4", fillOpacity: 0.05, interactive: false }).addTo(g);
      return;
    }
    if (!points.length) return;
    L.polyline(points.map(ll), { color: "#fefcbf", weight: 2, dashArray: "4 4", interactive: false, className: "draft-route" }).addTo(g);
    points.forEach((p, i) =>
      L.marker(ll(p), { interactive: false, icon: L.divIcon({ className: "draft-wp", html: `<span>${i + 1}</span>`, iconSize: [18, 18] }) }).addTo(g));
  }

  /** Route map clicks to fn(lon, lat) (a tool), or back to selection with null. */
  setClickTool(fn) {
    this.clickTool = fn;
    this.map.getContainer().classList.toggle("picking", Boolean(fn));
  }

  select(id) {
    this.selected = id;
    if (this.sigs) this.sigs.tasks = null;
    for (const [uid, v] of this.uavs) {
      v.marker.getElement()?.querySelector(".uav-marker")?.classList.toggle("selected", uid === id);
      v.marker.setZIndexOffset(uid === id ? 1000 : 0);
    }
    if (this.follow) this.centreOnSelected();
    this.placeEdge();
  }

  centreOnSelected() {
    const v = this.uavs.get(this.selected);
    if (v) this.map.panTo(v.to.latlng);
  }

  setFollow(on, fromDrag = false) {
    this.follow = on;
    if (on) this.centreOnSelected();
    if (this.onFollowChange) this.onFollowChange(on, fromDrag);
  }

  invalidate() {
    this.map.invalidateSize();
  }
}
