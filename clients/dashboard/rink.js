// Rink geometry and drawing, shared by the live dashboard (app.js) and the review (review.js).
// The rink frame is README "Rink frame": station s along the measurement line (0.5 m outside the
// inner edge), 0 at the start of the bottom straight, skating counter-clockwise.
'use strict';

const Rink = (() => {
  // Point at station s, moved `lateral` m outward (toward the outer lane).
  function at(rink, s, lateral) {
    const R = rink.inner_radius_m + 0.5, L = rink.straight_m, curve = Math.PI * R, lap = 2 * L + 2 * curve;
    const w = ((s % lap) + lap) % lap, rr = R + (lateral || 0), half = L / 2;
    if (w < L) return [-half + w, -rr];
    if (w < L + curve) { const phi = -Math.PI / 2 + (w - L) / R; return [half + rr * Math.cos(phi), rr * Math.sin(phi)]; }
    if (w < 2 * L + curve) return [half - (w - L - curve), rr];
    const phi = Math.PI / 2 + (w - 2 * L - curve) / R;
    return [-half + rr * Math.cos(phi), rr * Math.sin(phi)];
  }

  // Metres to canvas pixels: the two lanes and a margin fill the canvas.
  function view(rink, canvas) {
    const outer = rink.inner_radius_m + 2 * rink.lane_width_m + 1;
    const w = rink.straight_m + 2 * outer, h = 2 * outer;
    const scale = Math.min(canvas.width / (w + 4), canvas.height / (h + 4));
    return { scale, toPx: (x, y) => [canvas.width / 2 + x * scale, canvas.height / 2 - y * scale] };
  }

  // Lanes (inner edge, lane boundary, outer edge), the measurement line dashed, the loops as
  // lines across the track with their names.
  function drawBackground(g, rink, loops, v) {
    const path = (radius) => {
      g.beginPath();
      const half = rink.straight_m / 2;
      let [x, y] = v.toPx(-half, -radius); g.moveTo(x, y);
      [x, y] = v.toPx(half, -radius); g.lineTo(x, y);
      const [cx, cy] = v.toPx(half, 0); g.arc(cx, cy, radius * v.scale, Math.PI / 2, -Math.PI / 2, true);
      [x, y] = v.toPx(-half, radius); g.lineTo(x, y);
      const [dx, dy] = v.toPx(-half, 0); g.arc(dx, dy, radius * v.scale, -Math.PI / 2, Math.PI / 2, true);
      g.closePath();
    };
    g.lineWidth = 1.5; g.strokeStyle = '#8aa2b8';
    for (let k = 0; k <= 2; ++k) { path(rink.inner_radius_m + k * rink.lane_width_m); g.stroke(); }
    g.setLineDash([6, 6]); g.strokeStyle = '#50708d';
    path(rink.inner_radius_m + 0.5); g.stroke(); g.setLineDash([]);
    g.font = '12px system-ui, sans-serif'; g.fillStyle = '#2b3a48'; g.strokeStyle = '#2b3a48'; g.lineWidth = 2;
    for (const loop of loops) {
      const [x0, y0] = v.toPx(...at(rink, loop.s_m, -0.5)), [x1, y1] = v.toPx(...at(rink, loop.s_m, 2 * rink.lane_width_m - 0.5));
      g.beginPath(); g.moveTo(x0, y0); g.lineTo(x1, y1); g.stroke();
      const [lx, ly] = v.toPx(...at(rink, loop.s_m, -4));
      g.textAlign = 'center'; g.fillText(loop.name, lx, ly);
    }
  }

  // Blue (slow) to red (fast) between lo and hi m/s.
  function speedColor(mps, lo, hi) {
    const t = Math.max(0, Math.min(1, (mps - lo) / Math.max(0.1, hi - lo)));
    return `hsl(${(1 - t) * 220}, 85%, 45%)`;
  }

  // A path of points [x, y, speed] drawn on the canvas coloured by speed.
  function drawSpeedTrace(g, v, points, lo, hi, width) {
    g.lineWidth = width || 4; g.lineCap = 'round';
    for (let i = 1; i < points.length; ++i) {
      const a = points[i - 1], b = points[i];
      g.strokeStyle = speedColor(b[2], lo, hi);
      g.beginPath(); g.moveTo(...v.toPx(a[0], a[1])); g.lineTo(...v.toPx(b[0], b[1])); g.stroke();
    }
  }

  return { at, view, drawBackground, speedColor, drawSpeedTrace };
})();
