// The map legend: what each symbol of the moving map means (small, collapsible, over the map).

import { el } from "./ui.js";

const SVG = "http://www.w3.org/2000/svg";

/** A 24×14 swatch drawn with SVG: `shapes` is a list of [tag, attributes]. */
function swatch(shapes) {
  const svg = document.createElementNS(SVG, "svg");
  for (const [k, v] of Object.entries({ viewBox: "0 0 24 14", width: "24", height: "14", "aria-hidden": "true" })) svg.setAttribute(k, v);
  for (const [tag, attrs] of shapes) {
    const node = document.createElementNS(SVG, tag);
    for (const [k, v] of Object.entries(attrs)) node.setAttribute(k, String(v));
    svg.append(node);
  }
  return svg;
}

const circle = (attrs) => ["circle", { cx: 12, cy: 7, r: 5.5, ...attrs }];
const text = (t, fill) => ["text", { x: 12, y: 11.5, "text-anchor": "middle", "font-size": 12, fill, content: t }];
const glyph = (attrs) => ["path", { d: "M12,1 L17,13 L12,10 L7,13 Z", "stroke-width": 1.2, ...attrs }];

/** [key, label, shapes, only for ground-truth viewers?] in display order, by group. */
const ITEMS = [
  ["Coverage", [
    ["cell-open", "search cell, not visited yet", [circle({ fill: "#4a5568", "fill-opacity": 0.5 })]],
    ["cell-done", "search cell, visited", [circle({ fill: "#38a169", "fill-opacity": 0.6 })]],
    ["footprint", "sensor footprint", [circle({ fill: "#f6e05e", "fill-opacity": 0.15, stroke: "#f6e05e", "stroke-width": 1.5 })]],
  ]],
  ["Obstacles", [
    ["obstacle-static", "obstacle (fixed)", [circle({ fill: "#f56565", "fill-opacity": 0.35, stroke: "#f56565", "stroke-width": 1.5 })]],
    ["obstacle-dynamic", "moving obstacle (line: where it goes in 60 s)", [circle({ fill: "#ed8936", "fill-opacity": 0.35, stroke: "#ed8936", "stroke-width": 1.5, "stroke-dasharray": "3 2" })]],
    ["obstacle-popup", "pop-up or injected obstacle (POP)", [circle({ fill: "#d53f8c", "fill-opacity": 0.35, stroke: "#d53f8c", "stroke-width": 2.5 })]],
    ["obstacle-plan", "moving / pop-up obstacle, where the scenario starts it", [circle({ fill: "none", stroke: "#fc8181", "stroke-width": 1, "stroke-dasharray": "2 3" })]],
  ]],
  ["Targets", [
    ["target-found", "target found (reported)", [text("◆", "#f6e05e")]],
    ["target-truth", "target not found yet (ground truth)", [text("◆", "#fbb6ce")], true],
  ]],
  ["Tasks", [
    ["route", "commanded route and waypoints", [["path", { d: "M2,11 L12,4 L22,9", fill: "none", stroke: "#4fd1c5", "stroke-width": 2 }],
      ["circle", { cx: 12, cy: 4, r: 2, fill: "#4fd1c5" }], ["circle", { cx: 22, cy: 9, r: 2, fill: "#4fd1c5" }]]],
    ["loiter", "loiter zone, a dotted ring (↺ / ↻ direction)", [circle({ fill: "none", stroke: "#4fd1c5", "stroke-width": 2, "stroke-dasharray": "1 3", "stroke-linecap": "round" })]],
    ["plan", "uploaded route (not flown until executed)", [["path", { d: "M2,10 L22,4", stroke: "#e9d8fd", "stroke-width": 2, "stroke-dasharray": "5 3" }]]],
    ["scenario-route", "scenario route", [["path", { d: "M2,7 L22,7", stroke: "#a0aec0", "stroke-width": 1.5, "stroke-dasharray": "1 3" }]]],
  ]],
  ["UAVs", [
    ["uav", "UAV (its colour; trail behind it)", [glyph({ fill: "#4fd1c5", stroke: "#0b1620" })]],
    ["uav-stale", "link lost: last reported position", [glyph({ fill: "#718096", stroke: "#0b1620", "stroke-dasharray": "3 2" }),
      ["text", { x: 21, y: 6, "font-size": 7, fill: "#fc8181", content: "!" }]]],
    ["ghost", "true position (ground truth)", [glyph({ fill: "none", stroke: "#e2e8f0", "stroke-dasharray": "3 2" })], true],
    ["edge", "arrow at the edge: selected UAV off the map (click: pan)", [text("➤", "#f6e05e")]],
  ]],
];

/** The legend as a <details> (closed at first); `truth`: also the ground-truth symbols. */
export function mapLegend({ truth = false } = {}) {
  const groups = ITEMS.map(([title, items]) => {
    const rows = items.filter(([, , , onlyTruth]) => truth || !onlyTruth).map(([key, text, shapes]) => {
      const svg = swatch(shapes);
      for (const t of svg.querySelectorAll("text")) { t.textContent = t.getAttribute("content"); t.removeAttribute("content"); }
      return el("li", { dataset: { legend: key } }, svg, el("span", {}, text));
    });
    return el("div.legend-group", {}, el("h4", {}, title), el("ul", {}, rows));
  });
  return el("details#map-legend.map-legend", {}, el("summary", {}, "Legend"), groups);
}
