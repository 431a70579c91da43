// Flat-earth helpers for the display: metres between lon/lat points, nice graticule steps.

const M_PER_DEG_LAT = 110574;

/** East/north metres of [lon, lat] from the origin [lon0, lat0] (equirectangular, fine at km). */
export function enu(lon0, lat0, lon, lat) {
  const kx = 111320 * Math.cos((lat0 * Math.PI) / 180);
  return [(lon - lon0) * kx, (lat - lat0) * M_PER_DEG_LAT];
}

/** Bearing (deg clockwise from north) from the first point to the second. */
export function bearing(lon0, lat0, lon, lat) {
  const [e, n] = enu(lon0, lat0, lon, lat);
  return ((Math.atan2(e, n) * 180) / Math.PI + 360) % 360;
}

/** The graticule spacing (deg) giving about 4–10 lines across a span of `span` degrees. */
export function gridStep(span) {
  const steps = [30, 10, 5, 2, 1, 0.5, 0.2, 0.1, 0.05, 0.02, 0.01, 0.005, 0.002, 0.001, 0.0005];
  return steps.find((s) => span / s >= 4) || steps[steps.length - 1];
}

/** Shortest signed turn (deg) from bearing a to bearing b, in (-180, 180]. */
export function turn(a, b) {
  return ((((b - a) % 360) + 540) % 360) - 180;
}
