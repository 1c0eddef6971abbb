/* Canvas drawing of the camera-setup page: ground grid, horizon, plan (as runtime/viz.py draws it) and the
 * bird's-eye view. Projections come from geometry.js; colours from viz.py (q: red 0 -> yellow -> green 1,
 * "unknown" q grey and dashed, Scope-of-Reach magenta, goal red). Browser: window.CanonDraw. */
(function (root) {
  "use strict";
  const G = root.CanonGeometry;
  const UNKNOWN = "rgb(160,160,160)", SOR = "rgb(225,90,235)", RED = "rgb(235,40,40)";
  const GRID = "rgba(80,220,255,0.75)", GRID_AXIS = "rgba(255,255,255,0.95)", HORIZON = "rgb(255,210,0)";
  const FAR_PX = 1e5; // pixels farther than this break a polyline (points near the camera plane)

  /* viz.q_colours: traversability q in [0, 1] -> CSS colour. */
  function qColour(q) {
    q = Math.min(1, Math.max(0, Number.isFinite(q) ? q : 0.5));
    const r = Math.round(Math.min(1, 2 * (1 - q)) * 235 + 20), g = Math.round(Math.min(1, 2 * q) * 215 + 20);
    return `rgb(${r},${g},30)`;
  }

  /* q equal to the model's "unknown" value, compared in float32 like viz.unknown_mask. */
  function isUnknown(q, unknownQ) {
    return Math.fround(q) === Math.fround(unknownQ);
  }

  /* A view: a camera (geometry.js) and the canvas scale S (pixel centres: u_canvas = S u + (S - 1) / 2). */
  function view(cam, scale = 1) {
    const map = (p) => (p && Math.abs(p[0]) < FAR_PX && Math.abs(p[1]) < FAR_PX)
      ? [scale * p[0] + (scale - 1) / 2, scale * p[1] + (scale - 1) / 2] : null;
    return { cam, scale, near: G.nearPlane(cam), px: (ground) => map(G.projectGround(ground, cam)),
             map, toGround: (u, v) => G.pixelToGround((u - (scale - 1) / 2) / scale, (v - (scale - 1) / 2) / scale, cam) };
  }

  function polyline(ctx, pixels) {
    ctx.beginPath();
    let open = false;
    for (const p of pixels) {
      if (!p) { open = false; continue; }
      if (open) ctx.lineTo(p[0], p[1]); else ctx.moveTo(p[0], p[1]);
      open = true;
    }
    ctx.stroke();
  }

  /* Ground segment a -> b, cut at the view's near plane, sampled (distortion bends lines) and projected. */
  function groundSegment(v, a, b, samples) {
    const cut = G.clipNear(a, b, v.near);
    if (!cut) return [];
    const n = v.cam.dist && v.cam.dist.length ? samples : 1, out = [];
    for (let i = 0; i <= n; i++) {
      const t = i / n;
      out.push(v.px([cut[0][0] + t * (cut[1][0] - cut[0][0]), cut[0][1] + t * (cut[1][1] - cut[0][1])]));
    }
    return out;
  }

  /* The 1 m ground grid (robot centre line white) and the horizon line; returns the horizon pixels. */
  function grid(ctx, v, horizonPx) {
    ctx.save();
    ctx.lineWidth = Math.max(1, v.scale);
    for (const line of G.groundGrid()) {
      const pts = line.points;
      ctx.strokeStyle = line.kind === "y" && line.value === 0 ? GRID_AXIS : GRID;
      polyline(ctx, groundSegment(v, pts[0], pts[pts.length - 1], 60));
      if (line.kind === "x" && [1, 2, 3, 5, 10].includes(line.value)) {
        const p = v.px([line.value, 0]);
        if (p) label(ctx, `${line.value} m`, p[0] + 4, p[1] - 3, "#fff");
      }
    }
    ctx.strokeStyle = HORIZON;
    ctx.setLineDash([10, 6]);
    ctx.lineWidth = 2;
    polyline(ctx, horizonPx);
    ctx.restore();
  }

  function label(ctx, text, x, y, colour) {
    ctx.save();
    ctx.font = "12px sans-serif";
    ctx.lineWidth = 3;
    ctx.strokeStyle = "rgba(0,0,0,0.8)";
    ctx.strokeText(text, x, y);
    ctx.fillStyle = colour;
    ctx.fillText(text, x, y);
    ctx.restore();
  }

  /* One path [[x, y], ...] from the robot origin; segment p_{i-1} -> p_i coloured by q_i (viz._path_segments). */
  function path(ctx, toPx, pts, q, bold, unknownQ) {
    const all = [[0, 0]].concat(pts);
    ctx.save();
    ctx.lineCap = "round";
    for (let i = 1; i < all.length; i++) {
      const seg = toPx(all[i - 1], all[i]);
      if (seg.length < 2) continue;
      const unknown = isUnknown(q[i - 1], unknownQ);
      if (bold) { ctx.strokeStyle = "#fff"; ctx.lineWidth = 8; ctx.setLineDash([]); polyline(ctx, seg); }
      ctx.strokeStyle = unknown ? UNKNOWN : qColour(q[i - 1]);
      ctx.lineWidth = bold ? 4 : 1.5;
      ctx.setLineDash(unknown ? [8, 5] : []);
      polyline(ctx, seg);
    }
    ctx.restore();
  }

  function ring(ctx, p) {
    if (!p) return;
    ctx.save();
    for (const [colour, width] of [["#fff", 4], [RED, 2]]) {
      ctx.strokeStyle = colour; ctx.lineWidth = width;
      ctx.beginPath(); ctx.arc(p[0], p[1], 7, 0, 2 * Math.PI); ctx.stroke();
    }
    ctx.restore();
  }

  /* Scope-of-Reach 1-sigma ellipse (viz.sor_boundary), ground points. */
  function sorBoundary(sor, samples = 96) {
    const pts = [];
    for (let i = 0; i < samples; i++) {
      const t = 2 * Math.PI * i / samples;
      pts.push([sor.mean[0] + Math.abs(sor.std[0]) * Math.cos(t), sor.mean[1] + Math.abs(sor.std[1]) * Math.sin(t)]);
    }
    return pts;
  }

  function polygon(ctx, pixels, colour) {
    const pts = pixels.filter(Boolean);
    if (pts.length < 3) return;
    ctx.save();
    ctx.beginPath();
    pts.forEach((p, i) => (i ? ctx.lineTo(p[0], p[1]) : ctx.moveTo(p[0], p[1])));
    ctx.closePath();
    ctx.globalAlpha = 0.2; ctx.fillStyle = colour; ctx.fill();
    ctx.globalAlpha = 1; ctx.strokeStyle = colour; ctx.lineWidth = 2; ctx.stroke();
    ctx.restore();
  }

  /* The whole plan in a view (canonical or source); toPx(a, b) projects one ground segment. Returns the
   * selected path's end point in canvas pixels (or null out of view). */
  function plan(ctx, toPx, toPoint, result, unknownQ) {
    polygon(ctx, sorBoundary(result.scope_of_reach).map(toPoint), SOR);
    const order = result.scores.total.map((s, i) => [s, i]).sort((a, b) => a[0] - b[0]);
    for (const [, i] of order) {
      if (i !== result.selected) path(ctx, toPx, result.candidates[i], result.traversability[i], false, unknownQ);
    }
    path(ctx, toPx, result.path, result.traversability[result.selected], true, unknownQ);
    return toPoint(result.path[result.path.length - 1]);
  }

  /* Bird's-eye view: x up, y left, robot at the bottom centre; returns {px(ground), toGround(u, v)}. */
  function bevFrame(canvas, result, goal) {
    const pts = [goal, [4, 0]].concat(result ? result.candidates.flat() : []);
    const range = 1.15 * Math.max(...pts.map((p) => Math.max(p[0], 2 * Math.abs(p[1]))));
    const s = (canvas.height - 30) / range, ox = canvas.width / 2, oy = canvas.height - 20;
    return { range, px: (p) => [ox - s * p[1], oy - s * p[0]], toGround: (u, v) => [(oy - v) / s, (ox - u) / s] };
  }

  function bev(ctx, canvas, result, goal, canonicalCam, unknownQ) {
    const f = bevFrame(canvas, result, goal);
    ctx.fillStyle = "#202020";
    ctx.fillRect(0, 0, canvas.width, canvas.height);
    const step = f.range <= 12 ? 1 : f.range <= 30 ? 2 : 5;
    ctx.save();
    ctx.lineWidth = 1;
    for (let d = -60; d <= 60; d += step) {
      ctx.strokeStyle = d === 0 ? "#888" : "#444";
      polyline(ctx, [f.px([d, -60]), f.px([d, 60])]);
      polyline(ctx, [f.px([-60, d]), f.px([60, d])]);
      if (d > 0 && d <= f.range) label(ctx, `${d}`, 3, f.px([d, 0])[1] - 2, "#aaa");
    }
    const c = canonicalCam, h = c.height_m;
    if (c.height > c.cy) { // the ground the canonical view sees (viz.ground_footprint)
      const near = h * c.fy / (c.height - c.cy), far = 100, l = c.cx / c.fx, r = -(c.width - c.cx) / c.fx;
      ctx.strokeStyle = "rgb(120,160,200)";
      polyline(ctx, [[near, near * l], [far, far * l], null, [far, far * r], [near, near * r], [near, near * l]]
        .map((p) => p && f.px(p)));
    }
    ctx.restore();
    let end = null;
    if (result) {
      const seg = (a, b) => [f.px(a), f.px(b)];
      end = plan(ctx, seg, f.px, result, unknownQ);
    }
    ring(ctx, f.px(goal));
    ctx.fillStyle = "rgb(80,170,255)";
    ctx.beginPath();
    [[0.35, 0], [-0.15, 0.18], [-0.15, -0.18]].map(f.px).forEach((p, i) => (i ? ctx.lineTo(...p) : ctx.moveTo(...p)));
    ctx.fill();
    label(ctx, "x fwd [m]", canvas.width / 2 + 6, 14, "#aaa");
    return { frame: f, end };
  }

  root.CanonDraw = { qColour, isUnknown, view, grid, groundSegment, path, ring, plan, polygon, sorBoundary,
                     bev, bevFrame, label, polyline };
})(window);
