// The Python runtime's camera and goal checks (canonnav.runtime.Camera, runtime/checks.py), with the bounds the
// manifest publishes (fused.input_bounds) and the same messages: a bad value is refused naming its field, before
// planner.onnx sees it (the graph's own guard, inputs_ok, is the second line).
export class InputError extends Error {
  constructor(field, message) {
    super(message);
    this.field = field;
  }
}

const show = (v) => (typeof v === "number" ? String(v) : JSON.stringify(v));

function finite(field, value) {
  if (typeof value !== "number") throw new InputError(field, `${field} must be a real number, got ${show(value)}`);
  if (!Number.isFinite(value)) throw new InputError(field, `${field} must be finite, got ${show(value)}`);
  return value;
}

// camera: {fx, fy, cx, cy, pitch_deg, height_m, dist, roll_deg, yaw_deg, x_m, y_m, camera_model}; width, height of
// the image; bounds: manifest.fused.input_bounds. Returns nothing; throws InputError.
export function checkCamera(camera, width, height, bounds) {
  const b = bounds;
  const v = {};
  for (const name of ["fx", "fy", "cx", "cy"]) v[name] = finite(name, camera[name]);
  for (const name of ["fx", "fy"]) {
    if (!(v[name] >= b.focal_px[0] && v[name] <= b.focal_px[1])) {
      throw new InputError(name, `${name} must be in [${b.focal_px[0]}, ${b.focal_px[1]}] pixels, got ${show(camera[name])}`);
    }
  }
  const h = finite("height_m", camera.height_m);
  if (!(h >= b.height_m[0] && h <= b.height_m[1])) {
    throw new InputError("height_m", `height_m must be in [${b.height_m[0]}, ${b.height_m[1]}] m (a ground robot's camera), got ${show(camera.height_m)}`);
  }
  const pitch = finite("pitch_deg", camera.pitch_deg);
  if (Math.abs(pitch) >= b.abs_pitch_deg_below) {
    throw new InputError("pitch_deg", `pitch_deg must satisfy |pitch_deg| < ${b.abs_pitch_deg_below}, got ${show(camera.pitch_deg)}`);
  }
  const roll = finite("roll_deg", camera.roll_deg ?? 0);
  if (Math.abs(roll) >= b.abs_roll_deg_below) {
    throw new InputError("roll_deg", `roll_deg must satisfy |roll_deg| < ${b.abs_roll_deg_below}, got ${show(camera.roll_deg)}`);
  }
  const yaw = finite("yaw_deg", camera.yaw_deg ?? 0);
  if (Math.abs(yaw) > b.abs_yaw_deg_at_most) {
    throw new InputError("yaw_deg", `yaw_deg must satisfy |yaw_deg| <= ${b.abs_yaw_deg_at_most}, got ${show(camera.yaw_deg)}`);
  }
  for (const name of ["x_m", "y_m"]) {
    const x = finite(name, camera[name] ?? 0);
    if (Math.abs(x) > b.abs_offset_m_at_most) {
      throw new InputError(name, `${name} (camera position in the base frame) must satisfy |${name}| <= ${b.abs_offset_m_at_most} m, got ${show(camera[name])}`);
    }
  }
  const model = camera.camera_model ?? "pinhole";
  if (!b.camera_models.includes(model)) {
    throw new InputError("camera_model", `camera_model must be one of ${b.camera_models.join(", ")}, got ${show(model)}`);
  }
  const dist = camera.dist ?? null;
  if (model === "fisheye" && (dist === null || dist.length !== b.fisheye_coefficients)) {
    throw new InputError("dist", `camera_model fisheye takes exactly 4 coefficients [k1, k2, k3, k4] (cv2.fisheye), got ${show(dist)}`);
  }
  if (dist !== null) {
    if (!Array.isArray(dist) || !b.dist_lengths.includes(dist.length)) {
      throw new InputError("dist", `dist must have length 4, 5, 8, 12 or 14, got ${show(dist)}`);
    }
    if (!dist.every((k) => typeof k === "number" && Number.isFinite(k))) {
      throw new InputError("dist", `dist entries must be finite, got ${show(dist)}`);
    }
  }
  for (const [f, c, size, axis] of [["fx", "cx", width, "width"], ["fy", "cy", height, "height"]]) {
    const [fov, top] = model === "fisheye"
      ? [(size / v[f]) * 180 / Math.PI, b.fisheye_fov_deg[1]]
      : [2 * Math.atan(size / (2 * v[f])) * 180 / Math.PI, b.fov_deg[1]];
    if (!(fov >= b.fov_deg[0] && fov <= top)) {
      throw new InputError(f, `${f} ${show(v[f])} gives a field of view of ${+fov.toPrecision(4)} deg across the image ${axis} ${size}; a ${model} camera has ${b.fov_deg[0]}-${top} deg`);
    }
    const centre = (size - 1) / 2, limit = b.principal_offset_of_size * size;
    if (!(Math.abs(v[c] - centre) <= limit)) {
      throw new InputError(c, `${c} must lie within ${limit} px of the image centre ${centre} (image ${axis} ${size}), got ${show(v[c])}: intrinsics of another resolution?`);
    }
  }
}

export function checkGoal(goal) {
  if (!Array.isArray(goal) || goal.length !== 2) throw new InputError("goal_xy", `goal_xy must have shape (2,), got ${show(goal)}`);
  if (!goal.every((g) => typeof g === "number" && Number.isFinite(g))) {
    throw new InputError("goal_xy", `goal_xy must be finite, got ${show(goal)}`);
  }
}
