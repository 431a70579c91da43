// The sensor output view: until the 3D camera lands, a projected 2D picture of what lies inside
// the selected UAV's payload footprint (targets, obstacles, UAVs), north up.

import { enu } from "./geo.js";
import { deg } from "./ui.js";

export class SensorView {
  constructor(canvas, origin = null) {
    this.canvas = canvas;
    this.origin = origin; // [lon, lat] the ground grid is fixed to, so it moves with the view
    this.ctx = canvas.getContext("2d");
    this.mode = "eo";
  }

  draw(pic, uavId, names) {
    const c = this.ctx;
    const { width: w, height: h } = this.canvas;
    const u = (pic.uavs || []).find((x) => x.id === uavId);
    const ir = (u?.payload?.sensor ?? this.mode) === "ir"; // the #302 status, when reported
    const blackHot = ir && u?.payload?.ir_polarity === "black_hot";
    this.canvas.style.filter = blackHot ? "invert(1)" : "";
    this.canvas.dataset.sensor = ir ? "ir" : "eo";
    c.fillStyle = ir ? "#111" : "#1d2a1f";
    c.fillRect(0, 0, w, h);
    const fp = u?.payload?.footprint;
    c.font = "12px system-ui, sans-serif";
    if (!u || !fp) {
      c.fillStyle = "#a0aec0";
      c.fillText(u ? "no footprint (payload not on the ground)" : "select a UAV", 12, h / 2);
      this.canvas.dataset.objects = "0";
      return;
    }
    const [lon0, lat0] = fp.centre;
    const r = fp.radius_m;
    const scale = (Math.min(w, h) / 2 - 8) / r;
    const px = (lon, lat) => {
      const [e, n] = enu(lon0, lat0, lon, lat);
      return [w / 2 + e * scale, h / 2 - n * scale, Math.hypot(e, n)];
    };
    c.save();
    c.beginPath();
    c.arc(w / 2, h / 2, r * scale, 0, 2 * Math.PI);
    c.clip();
    const grd = c.createRadialGradient(w / 2, h / 2, 10, w / 2, h / 2, r * scale);
    grd.addColorStop(0, ir ? "#3a3a3a" : "#4b6b43");
    grd.addColorStop(1, ir ? "#202020" : "#2c4030");
    c.fillStyle = grd;
    c.fillRect(0, 0, w, h);
    this.groundGrid(c, w, h, lon0, lat0, r, scale, ir);
    let objects = 0;
    for (const o of pic.obstacles || []) {
      const [x, y] = px(o.lon_deg, o.lat_deg);
      c.beginPath();
      c.arc(x, y, o.radius_m * scale, 0, 2 * Math.PI);
      c.fillStyle = ir ? "rgba(230,230,230,0.35)" : "rgba(245,101,101,0.35)";
      c.fill();
      objects += 1;
    }
    const targets = new Map();
    for (const t of pic.truth?.targets || []) targets.set(t.id, t);
    for (const t of pic.targets || []) targets.set(t.id, { ...t, found: true });
    for (const t of targets.values()) {
      const [x, y, d] = px(t.lon_deg, t.lat_deg);
      if (d > r) continue;
      objects += 1;
      c.fillStyle = ir ? "#fff" : t.found ? "#f6e05e" : "#fbb6ce";
      c.fillRect(x - 5, y - 5, 10, 10);
      c.fillText(t.id, x + 8, y + 4);
    }
    for (const other of pic.uavs || []) {
      if (other.id === uavId) continue;
      const [x, y, d] = px(other.lon_deg, other.lat_deg);
      if (d > r) continue;
      objects += 1;
      c.fillStyle = ir ? "#eee" : "#90cdf4";
      c.beginPath();
      c.arc(x, y, 4, 0, 2 * Math.PI);
      c.fill();
      c.fillText(names(other.id), x + 6, y - 6);
    }
    c.restore();
    c.strokeStyle = ir ? "#ddd" : "#9ae6b4";
    c.lineWidth = 1;
    c.beginPath();
    c.arc(w / 2, h / 2, r * scale, 0, 2 * Math.PI);
    c.moveTo(w / 2 - 12, h / 2); c.lineTo(w / 2 + 12, h / 2);
    c.moveTo(w / 2, h / 2 - 12); c.lineTo(w / 2, h / 2 + 12);
    c.stroke();
    const p = u.payload;
    c.fillStyle = ir ? "#ddd" : "#c6f6d5";
    c.fillText(`${names(uavId)}  ${ir ? (blackHot ? "IR black-hot" : "IR white-hot") : "EO"}  az ${deg(p.azimuth_deg)}  el ${deg(p.elevation_deg)}  fov ${deg(p.hfov_deg)}`, 8, 16);
    c.fillText(`footprint ⌀ ${Math.round(2 * r)} m  ·  N↑`, 8, h - 8);
    this.canvas.dataset.objects = String(objects);
  }

  /** Faint ground lines every `step` metres, fixed to the ground (they drift as the UAV flies). */
  groundGrid(c, w, h, lon0, lat0, r, scale, ir) {
    if (!this.origin) this.origin = [lon0, lat0];
    const [ec, nc] = enu(this.origin[0], this.origin[1], lon0, lat0);
    const step = [50, 100, 200, 500, 1000, 2000].find((s) => r / s <= 4) || 5000;
    c.strokeStyle = ir ? "rgba(255,255,255,0.08)" : "rgba(198,246,213,0.10)";
    c.lineWidth = 1;
    c.beginPath();
    for (let x = Math.ceil((ec - r) / step) * step; x <= ec + r; x += step) {
      const px = w / 2 + (x - ec) * scale;
      c.moveTo(px, 0);
      c.lineTo(px, h);
    }
    for (let y = Math.ceil((nc - r) / step) * step; y <= nc + r; y += step) {
      const py = h / 2 - (y - nc) * scale;
      c.moveTo(0, py);
      c.lineTo(w, py);
    }
    c.stroke();
  }
}
