// The fused CanonNav planner (planner.onnx) from Node.js: one onnxruntime session, every number from the
// model directory's manifest.json. Contract: docs/onnx-contract.md.
import { createHash } from "node:crypto";
import { readFileSync } from "node:fs";
import { join } from "node:path";
import ort from "onnxruntime-node";
import { InputError, checkCamera, checkGoal } from "./validate.mjs";

const OUTPUTS = ["path", "selected", "candidates", "traversability", "scores", "s_goal", "s_disp", "s_temp",
  "reach_points", "reach_length", "sor_mean", "sor_std", "goal_beyond_horizon", "num_tied", "canonical_image",
  "canonical_valid"];

function sha256(path) {
  return createHash("sha256").update(readFileSync(path)).digest("hex");
}

function rows(tensor, cols) {
  const out = [];
  for (let i = 0; i < tensor.data.length; i += cols) out.push(Array.from(tensor.data.subarray(i, i + cols)));
  return out;
}

// Seeded standard normal draws (xorshift128+ and Box-Muller): NOT NumPy's stream; pass noise for parity.
export function gaussianNoise(count, seed = 0) {
  let s0 = BigInt(seed) ^ 0x9e3779b97f4a7c15n, s1 = (BigInt(seed) * 0xbf58476d1ce4e5b9n) ^ 0x94d049bb133111ebn;
  const mask = (1n << 64n) - 1n;
  const next = () => {
    let x = s0, y = s1;
    s0 = y;
    x = (x ^ (x << 23n)) & mask;
    s1 = x ^ y ^ (x >> 17n) ^ (y >> 26n);
    return Number(((s1 + y) & mask) >> 11n) / 2 ** 53;
  };
  const out = new Float32Array(count);
  for (let i = 0; i < count; i += 2) {
    const u = Math.max(next(), 1e-300), v = next();
    const r = Math.sqrt(-2 * Math.log(u));
    out[i] = r * Math.cos(2 * Math.PI * v);
    if (i + 1 < count) out[i + 1] = r * Math.sin(2 * Math.PI * v);
  }
  return out;
}

// How much the camera saw (runtime/view.py, the same figures and words): the fraction of canonical pixels
// seen, whether the goal's bearing falls on a seen canonical column, the warning below the manifest's threshold
// or when the lens model folds back inside the image (lensFoldDeg: the graph's lens_fold_deg, 0 = no fold).
export function viewFigures(valid, goalGround, canonical, warnBelow, lensFoldDeg = 0) {
  const [h, w] = valid.dims;
  let seen = 0;
  for (let i = 0; i < valid.data.length; i++) if (valid.data[i]) seen++;
  const fraction = seen / Math.max(valid.data.length, 1);
  let inView = false;
  const [x, y] = goalGround;
  if (x > 0) {
    const column = Math.floor(canonical.cx - canonical.fx * (y / x) + 0.5);
    if (column >= 0 && column < w) for (let r = 0; r < h && !inView; r++) inView = Boolean(valid.data[r * w + column]);
  }
  const parts = [];
  if (lensFoldDeg > 0) {
    parts.push(`the lens calibration folds back ${lensFoldDeg.toFixed(1)} deg off the optical axis, inside the ` +
      "image: the pixels past the fold are left out of the canonical view (calibrate with a model that covers " +
      "the whole image: more coefficients, rational_polynomial, or fisheye)");
  }
  if (warnBelow !== undefined && warnBelow !== null && fraction < warnBelow) {
    parts.push(`the camera sees ${(100 * fraction).toFixed(1)} % of the canonical view (below the model's ` +
      `${+(100 * warnBelow).toFixed(6)} %): check pitch, roll and yaw, the lens model and the image size`);
  }
  if (!inView) {
    parts.push("the goal lies outside what the camera sees (behind, beside, or past the edge of its view): " +
      "the plan is a guess in that direction");
  }
  return { view_fraction: fraction, goal_in_view: inView, view_warning: parts.length ? parts.join("; ") : null };
}

export class FusedPlanner {
  constructor(manifest, session) {
    this.manifest = manifest;
    this.session = session;
    this.steps = manifest.diffusion.sampler.length;
    this.candidates = manifest.num_candidates;
    this.waypoints = manifest.num_waypoints;
    this.distortionLength = manifest.fused.distortion_coefficients;
  }

  // Load MODEL_DIR/manifest.json and its planner.onnx (size and sha256 checked against the manifest).
  static async load(modelDir, { threads } = {}) {
    const manifest = JSON.parse(readFileSync(join(modelDir, "manifest.json"), "utf8"));
    const entry = manifest.graphs?.planner;
    if (!entry || !manifest.fused) throw new Error(`${modelDir}: no planner.onnx in the manifest (run canonnav fuse)`);
    const file = join(modelDir, entry.file);
    const digest = sha256(file);
    if (digest !== entry.sha256) throw new Error(`${file}: sha256 ${digest} does not match the manifest ${entry.sha256}`);
    const options = { executionProviders: ["cpu"], graphOptimizationLevel: "all" };
    if (threads) options.intraOpNumThreads = threads;
    return new FusedPlanner(manifest, await ort.InferenceSession.create(file, options));
  }

  // image: {data: Uint8Array (H*W*3 RGB), width, height}; camera: {fx, fy, cx, cy, pitch_deg, height_m, dist,
  // roll_deg, yaw_deg, x_m, y_m, camera_model} (default 0: level, forward, at the base frame's origin; a graph
  // fused before they were inputs refuses them; camera_model "pinhole" (default) or "fisheye", whose dist is
  // exactly [k1, k2, k3, k4]); goal and previous path in the base frame, as every output;
  // goal: [x, y] metres, robot frame; noise: Float32Array (T*B*N*2); previousPath: [[x, y] x N] or null.
  mountFeeds(camera, scalar) {
    const roll = camera.roll_deg ?? 0, yaw = camera.yaw_deg ?? 0, x = camera.x_m ?? 0, y = camera.y_m ?? 0;
    if (this.session.inputNames.includes("camera_xy")) {
      return { roll_deg: scalar(roll), yaw_deg: scalar(yaw), camera_xy: new ort.Tensor("float32", Float32Array.of(x, y), [2]) };
    }
    if (roll !== 0 || yaw !== 0 || x !== 0 || y !== 0) {
      throw new Error("this planner.onnx was fused without the camera mount inputs: fuse it again");
    }
    return {};
  }

  lensFeeds(camera) {
    const model = camera.camera_model ?? "pinhole";
    if (model !== "pinhole" && model !== "fisheye") throw new Error(`camera_model must be pinhole or fisheye, got ${model}`);
    if (model === "fisheye" && (camera.dist ?? []).length !== 4) {
      throw new Error(`camera_model fisheye takes exactly 4 coefficients [k1, k2, k3, k4], got ${JSON.stringify(camera.dist ?? null)}`);
    }
    if (this.session.inputNames.includes("fisheye")) return { fisheye: new ort.Tensor("bool", [model === "fisheye"], []) };
    if (model === "fisheye") throw new Error("this planner.onnx was fused without the fisheye input: fuse it again");
    return {};
  }

  async plan({ image, camera, goal, noise, previousPath = null }) {
    const [t, b, n, k] = [this.steps, this.candidates, this.waypoints, this.distortionLength];
    if (noise.length !== t * b * n * 2) throw new Error(`noise must hold ${t}x${b}x${n}x2 values, got ${noise.length}`);
    if (image.data.length !== image.width * image.height * 3) throw new Error("image data must be H*W*3 RGB bytes");
    if (this.manifest.fused.input_bounds) checkCamera(camera, image.width, image.height, this.manifest.fused.input_bounds);
    checkGoal(goal);
    const dist = new Float32Array(k);
    (camera.dist ?? []).forEach((v, i) => {
      if (i >= k) throw new Error(`dist has ${camera.dist.length} coefficients, the graph takes ${k}`);
      dist[i] = v;
    });
    const prev = new Float32Array(n * 2);
    if (previousPath) previousPath.forEach(([x, y], i) => { prev[2 * i] = x; prev[2 * i + 1] = y; });
    const scalar = (v) => new ort.Tensor("float32", Float32Array.of(v), []);
    const feeds = {
      image: new ort.Tensor("uint8", image.data, [image.height, image.width, 3]),
      intrinsics: new ort.Tensor("float32", Float32Array.of(camera.fx, camera.fy, camera.cx, camera.cy), [4]),
      distortion: new ort.Tensor("float32", dist, [k]),
      pitch_deg: scalar(camera.pitch_deg),
      height_m: scalar(camera.height_m),
      ...this.mountFeeds(camera, scalar),
      goal: new ort.Tensor("float32", Float32Array.of(goal[0], goal[1]), [2]),
      ...this.lensFeeds(camera),
      noise: new ort.Tensor("float32", noise, [t, b, n, 2]),
      previous_path: new ort.Tensor("float32", prev, [n, 2]),
      has_previous: new ort.Tensor("bool", Uint8Array.of(previousPath ? 1 : 0), []),
    };
    const start = performance.now();
    const out = await this.session.run(feeds);
    const ms = performance.now() - start;
    const missing = OUTPUTS.filter((o) => !(o in out));
    if (missing.length) throw new Error(`planner.onnx lacks outputs ${missing}`);
    if ("inputs_ok" in out && !out.inputs_ok.data[0]) {  // the graph's own guard: a disagreement of bounds
      const checks = this.manifest.fused.input_checks ?? [];
      const failed = checks.filter((_, i) => (Number(out.input_errors.data[0]) >> i) & 1);
      throw new InputError(failed[0] ?? "camera", `planner.onnx refused its inputs: ${failed.join(", ")}`);
    }
    const selected = Number(out.selected.data[0]);
    return {
      path: rows(out.path, 2),
      selected,
      candidates: Array.from({ length: b }, (_, i) => rows({ data: out.candidates.data.subarray(i * n * 2, (i + 1) * n * 2) }, 2)),
      traversability: rows(out.traversability, n),
      scores: { total: Array.from(out.scores.data), goal: Array.from(out.s_goal.data),
        disp: Array.from(out.s_disp.data), temp: Array.from(out.s_temp.data) },
      reach_points: rows(out.reach_points, 2),
      reach_point: rows(out.reach_points, 2)[selected],
      reach_length: Array.from(out.reach_length.data),
      scope_of_reach: { mean: Array.from(out.sor_mean.data), std: Array.from(out.sor_std.data) },
      goal_beyond_horizon: Boolean(out.goal_beyond_horizon.data[0]),
      num_tied: Number(out.num_tied.data[0]),
      ...viewFigures(out.canonical_valid, [goal[0] - (camera.x_m ?? 0), goal[1] - (camera.y_m ?? 0)],
        this.manifest.canonical_camera, this.manifest.view?.warn_below_fraction,
        "lens_fold_deg" in out ? Number(out.lens_fold_deg.data[0]) : 0),
      canonical_image: out.canonical_image,
      canonical_valid: out.canonical_valid,
      timings_ms: { fused: ms },
    };
  }
}
