/* Ground-plane geometry of the camera-setup page: the runtime's conventions (runtime/camera.py, geometry.py).
 *
 * Robot frame: x forward, y left, z up, metres; the camera at the origin, height_m above flat ground.
 * Level camera frame (X right, Y down, Z forward): a ground point (x, y) is (X, Y, Z) = (-y, h, x)
 * (paper Eq. 4 with the sign of v fixed). The source camera is pitched by p (positive = tilted down) and
 * mounted with REP-103 roll r (right side down positive) and yaw y (left positive):
 * level = R source, R = M^T Rz(y) Ry(p) Rx(r) M (M: optical -> body axes; runtime
 * canonicalize.rotation_level_from_camera), so source = R^T level.
 * Pixels: OpenCV's (u right, v down, pixel centres at integers), with OpenCV's polynomial distortion
 * (k1 k2 p1 p2 [k3 [k4 k5 k6 [s1 s2 s3 s4]]]; the tilted-sensor terms tx, ty of a 14-vector are ignored).
 * A camera with camera_model "fisheye" uses OpenCV's cv2.fisheye model instead (dist = k1..k4, Kannala-Brandt;
 * runtime/fisheye.py): seen while less than the lens's fold angle off its axis.
 * The canonical view is the same projection with pitch 0, no distortion and the model's K~ (Eq. 5).
 *
 * A camera here: {fx, fy, cx, cy, pitch_deg, height_m, roll_deg, yaw_deg, x_m, y_m (0 when absent), dist (array
 * or null), camera_model ("pinhole" when absent), width, height}; (x_m, y_m) is its position in the robot's base frame, where every ground point here
 * lives (runtime geometry.to_camera_ground: the camera's ground frame is the base frame moved under it).
 * Browser: window.CanonGeometry; node: require("./geometry.js").
 */
(function (root) {
  "use strict";
  const BEHIND_EPS = 1e-6; // rays with source z at or below this are behind the camera (canonicalize.py)
  const BORDER_SAMPLES = 64; // per image side, for the lens view of a distorted camera (canonicalize.py)

  function coeffs(dist) {
    const d = (dist || []).concat(new Array(14).fill(0)).slice(0, 14);
    return { k1: d[0], k2: d[1], p1: d[2], p2: d[3], k3: d[4], k4: d[5], k5: d[6], k6: d[7],
             s1: d[8], s2: d[9], s3: d[10], s4: d[11], tilted: d[12] !== 0 || d[13] !== 0 };
  }

  /* Undistorted normalized (x, y) -> distorted normalized, OpenCV's projectPoints model. */
  function distort(x, y, dist) {
    if (!dist || dist.length === 0) return [x, y];
    const c = coeffs(dist), r2 = x * x + y * y, r4 = r2 * r2, r6 = r4 * r2;
    const radial = (1 + c.k1 * r2 + c.k2 * r4 + c.k3 * r6) / (1 + c.k4 * r2 + c.k5 * r4 + c.k6 * r6);
    return [x * radial + 2 * c.p1 * x * y + c.p2 * (r2 + 2 * x * x) + c.s1 * r2 + c.s2 * r4,
            y * radial + c.p1 * (r2 + 2 * y * y) + 2 * c.p2 * x * y + c.s3 * r2 + c.s4 * r4];
  }

  /* Distorted normalized -> undistorted, OpenCV's undistortPoints fixed-point iteration. */
  function undistort(xd, yd, dist, iterations = 100) {
    if (!dist || dist.length === 0) return [xd, yd];
    const c = coeffs(dist);
    let x = xd, y = yd;
    for (let i = 0; i < iterations; i++) {
      const r2 = x * x + y * y;
      const icdist = (1 + ((c.k6 * r2 + c.k5) * r2 + c.k4) * r2) / (1 + ((c.k3 * r2 + c.k2) * r2 + c.k1) * r2);
      if (icdist < 0) return [xd, yd]; // OpenCV's answer where the model folds over
      const dx = 2 * c.p1 * x * y + c.p2 * (r2 + 2 * x * x) + c.s1 * r2 + c.s2 * r2 * r2;
      const dy = c.p1 * (r2 + 2 * y * y) + 2 * c.p2 * x * y + c.s3 * r2 + c.s4 * r2 * r2;
      const nx = (xd - dx) * icdist, ny = (yd - dy) * icdist;
      if (Math.abs(nx - x) < 1e-12 && Math.abs(ny - y) < 1e-12) return [nx, ny];
      x = nx; y = ny;
    }
    return [x, y];
  }

  /* OpenCV's fisheye model (cv2.fisheye): theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8). */
  const FOLD_GRID = 1024, FOLD_BISECTIONS = 40; // runtime/fisheye.py
  const thetaD = (t, k) => { const t2 = t * t; return t * (1 + t2 * (k[0] + t2 * (k[1] + t2 * (k[2] + t2 * k[3])))); };
  const slope = (t, k) => { const t2 = t * t; return 1 + t2 * (3 * k[0] + t2 * (5 * k[1] + t2 * (7 * k[2] + t2 * 9 * k[3]))); };

  /* The lens's usable half field of view, radians (runtime fisheye.fold_angle, the same grid and bisections). */
  function foldAngle(k) {
    const step = Math.PI / 2 / FOLD_GRID;
    for (let i = 1; i <= FOLD_GRID; i++) {
      if (slope(i * step, k) > 0) continue;
      let lo = (i - 1) * step, hi = i * step;
      for (let j = 0; j < FOLD_BISECTIONS; j++) {
        const mid = 0.5 * (lo + hi);
        if (slope(mid, k) > 0) lo = mid; else hi = mid;
      }
      return lo;
    }
    return Math.PI / 2;
  }

  function fisheyeDistort(x, y, k) {
    const r = Math.hypot(x, y);
    if (r === 0) return [x, y];
    const s = thetaD(Math.atan(r), k) / r;
    return [x * s, y * s];
  }

  /* Distorted normalized -> undistorted, or null beyond the lens's fold (no ray is imaged there): bisection of
   * theta_d(theta) = |(xd, yd)| on [0, fold], where theta_d grows (cv2.fisheye.undistortPoints caps theta_d at
   * pi / 2 and answers wrong rays past it). */
  function fisheyeUndistort(xd, yd, k) {
    const rd = Math.hypot(xd, yd);
    if (rd === 0) return [xd, yd];
    const limit = Math.min(foldAngle(k), Math.PI / 2 - 1e-9);
    if (!(rd < thetaD(limit, k))) return null;
    let lo = 0, hi = limit;
    for (let i = 0; i < 60; i++) {
      const mid = 0.5 * (lo + hi);
      if (thetaD(mid, k) < rd) lo = mid; else hi = mid;
    }
    const s = Math.tan(0.5 * (lo + hi)) / rd;
    return [xd * s, yd * s];
  }

  const isFisheye = (cam) => cam.camera_model === "fisheye";
  const lensDistort = (x, y, cam) => (isFisheye(cam) ? fisheyeDistort(x, y, cam.dist) : distort(x, y, cam.dist));
  const lensUndistort = (x, y, cam) => (isFisheye(cam) ? fisheyeUndistort(x, y, cam.dist) : undistort(x, y, cam.dist));

  const mul = (a, b) => a.map((row) => [0, 1, 2].map((j) => row[0] * b[0][j] + row[1] * b[1][j] + row[2] * b[2][j]));

  /* R (3x3, rows): source optical -> level optical, the runtime's rotation_level_from_camera. */
  function levelFromCamera(cam) {
    const rad = (d) => (d || 0) * Math.PI / 180;
    const [p, r, y] = [rad(cam.pitch_deg), rad(cam.roll_deg), rad(cam.yaw_deg)];
    const [cp, sp, cr, sr, cy, sy] = [Math.cos(p), Math.sin(p), Math.cos(r), Math.sin(r), Math.cos(y), Math.sin(y)];
    const m = [[0, 0, 1], [-1, 0, 0], [0, -1, 0]], mt = [[0, -1, 0], [0, 0, -1], [1, 0, 0]];
    const rz = [[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]], ry = [[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]];
    const rx = [[1, 0, 0], [0, cr, -sr], [0, sr, cr]];
    return mul(mul(mul(mul(mt, rz), ry), rx), m);
  }

  /* Undistorted image border in normalized coordinates, a closed polygon (canonicalize._undistorted_border). */
  const borders = new Map();
  function lensBorder(cam) {
    const key = JSON.stringify([cam.fx, cam.fy, cam.cx, cam.cy, cam.dist, cam.width, cam.height]);
    if (borders.has(key)) return borders.get(key);
    const n = BORDER_SAMPLES, w = cam.width - 1, h = cam.height - 1, pts = [];
    const at = (i) => i / (n - 1);
    for (let i = 0; i < n; i++) pts.push([w * at(i), 0]);
    for (let i = 0; i < n; i++) pts.push([w, h * at(i)]);
    for (let i = 0; i < n; i++) pts.push([w * (1 - at(i)), h]);
    for (let i = 0; i < n; i++) pts.push([0, h * (1 - at(i))]);
    const poly = pts.map(([u, v]) => undistort((u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, cam.dist));
    if (borders.size > 16) borders.clear();
    borders.set(key, poly);
    return poly;
  }

  function insidePolygon(x, y, poly) {
    let inside = false;
    for (let i = 0, j = poly.length - 1; i < poly.length; j = i++) {
      const [ax, ay] = poly[j], [bx, by] = poly[i];
      if (ay !== by && (ay > y) !== (by > y) && x < ax + (y - ay) * (bx - ax) / (by - ay)) inside = !inside;
    }
    return inside;
  }

  /* A ray seen by the camera (within the lens view, runtime canonicalize.within_lens_view). */
  function inLensView(xn, yn, cam) {
    if (isFisheye(cam)) return Math.atan(Math.hypot(xn, yn)) < foldAngle(cam.dist);
    if (!cam.dist || cam.dist.length === 0 || !cam.width) return true;
    return insidePolygon(xn, yn, lensBorder(cam));
  }

  /* Level-camera direction (X, Y, Z) -> pixel [u, v], or null behind the camera or outside its lens view. */
  function projectLevel(X, Y, Z, cam) {
    const R = levelFromCamera(cam); // source = R^T level
    const Xs = R[0][0] * X + R[1][0] * Y + R[2][0] * Z;
    const Ys = R[0][1] * X + R[1][1] * Y + R[2][1] * Z;
    const Zs = R[0][2] * X + R[1][2] * Y + R[2][2] * Z;
    const norm = Math.hypot(Xs, Ys, Zs);
    if (!(Zs > BEHIND_EPS * norm)) return null;
    const xn = Xs / Zs, yn = Ys / Zs;
    if (!inLensView(xn, yn, cam)) return null;
    const [xd, yd] = lensDistort(xn, yn, cam);
    return [cam.fx * xd + cam.cx, cam.fy * yd + cam.cy];
  }

  const offset = (cam) => [cam.x_m || 0, cam.y_m || 0];

  /* Base-frame ground point [x, y] (metres) -> pixel [u, v] of the camera, or null. */
  function projectGround(point, cam) {
    const [ox, oy] = offset(cam);
    return projectLevel(-(point[1] - oy), cam.height_m, point[0] - ox, cam);
  }

  /* Pixel [u, v] -> robot-frame ground point [x, y], or null at or above the horizon or where the lens sees
   * nothing (the inverse). */
  function pixelToGround(u, v, cam) {
    const ray = lensUndistort((u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, cam);
    if (ray === null) return null; // a fisheye pixel beyond the lens's fold sees nothing
    const [xn, yn] = ray;
    const R = levelFromCamera(cam); // level = R (xn, yn, 1)
    const X = R[0][0] * xn + R[0][1] * yn + R[0][2];
    const Y = R[1][0] * xn + R[1][1] * yn + R[1][2];
    const Z = R[2][0] * xn + R[2][1] * yn + R[2][2];
    if (!(Y > 1e-9 * Math.hypot(X, Y, Z))) return null;
    const t = cam.height_m / Y, [ox, oy] = offset(cam);
    return Z * t > 0 ? [Z * t + ox, -X * t + oy] : null;
  }

  /* The level horizon, pixels: directions (X, 0, 1) for X across the view; a straight row without distortion. */
  function horizon(cam, samples = 81) {
    const pts = [];
    for (let i = 0; i < samples; i++) pts.push(projectLevel(-4 + 8 * i / (samples - 1), 0, 1, cam));
    return pts;
  }

  /* The camera of the canonical view: the model's K~ (from GET /v1/model), level, no distortion, where the
   * source camera is ([x_m, y_m]). */
  function canonicalCamera(canonical, heightM, position = [0, 0]) {
    return { fx: canonical.fx, fy: canonical.fy, cx: canonical.cx, cy: canonical.cy, pitch_deg: 0, roll_deg: 0,
             yaw_deg: 0, x_m: position[0] || 0, y_m: position[1] || 0, height_m: heightM, dist: null, width: canonical.width, height: canonical.height };
  }

  /* The metre grid: polylines of ground points, lines x = 1..maxX (then every 5 m to farX) and y = -maxY..maxY,
   * 1 m apart (the far lines would crowd the horizon). */
  function groundGrid(maxX = 10, farX = 20, maxY = 5) {
    const lines = [];
    for (let x = 1; x <= farX; x += x < maxX ? 1 : 5) lines.push({ kind: "x", value: x, points: [[x, -maxY], [x, maxY]] });
    for (let y = -maxY; y <= maxY; y++) lines.push({ kind: "y", value: y, points: [[0, y], [farX, y]] });
    return lines;
  }

  /* Cut a ground segment a -> b (metres) to x >= xNear, the near plane in front of the camera; null when
   * it lies behind (runtime viz: segments are cut on the ground first, so lines stay straight). */
  function clipNear(a, b, xNear) {
    if (a[0] < xNear && b[0] < xNear) return null;
    const cut = (p, q) => { const t = (xNear - p[0]) / (q[0] - p[0]); return [xNear, p[1] + t * (q[1] - p[1])]; };
    return [a[0] < xNear ? cut(a, b) : a, b[0] < xNear ? cut(b, a) : b];
  }

  /* Near plane of a camera, base-frame x in metres: its ground row lies four image heights below the view
   * (viz._near_plane), ahead of the camera's position. */
  function nearPlane(cam) {
    return cam.height_m * cam.fy / (4 * cam.height) + (cam.x_m || 0);
  }

  /* The centred camera of horizontal field of view hfovDeg for a width x height image: (cx, cy) = ((W-1)/2,
   * (H-1)/2) (OpenCV's pixel centres) and fx = fy = (W/2) / tan(hfov/2) for a pinhole, (W/2) / (hfov/2) (radians)
   * for a fisheye (equidistant, the Kannala-Brandt model with k1..k4 = 0); examples/make_examples.py. */
  function intrinsicsFromHfov(hfovDeg, width, height, model = "pinhole") {
    const half = hfovDeg * Math.PI / 360, f = (width / 2) / (model === "fisheye" ? half : Math.tan(half));
    return { fx: f, fy: f, cx: (width - 1) / 2, cy: (height - 1) / 2 };
  }

  /* The horizontal field of view, degrees, of focal length fx (px) across an image width px wide (the inverse). */
  function hfovDeg(fx, width, model = "pinhole") {
    const r = (width / 2) / fx;
    return (model === "fisheye" ? r : Math.atan(r)) * 360 / Math.PI;
  }

  const api = { intrinsicsFromHfov, hfovDeg, clipNear, nearPlane, distort, undistort, foldAngle, fisheyeDistort, fisheyeUndistort, inLensView, projectLevel, projectGround, pixelToGround, horizon,
                canonicalCamera, groundGrid, coeffs, levelFromCamera };
  if (typeof module !== "undefined" && module.exports) module.exports = api;
  else root.CanonGeometry = api;
})(typeof window !== "undefined" ? window : globalThis);
