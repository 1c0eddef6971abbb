#!/usr/bin/env node
// canonnav-plan: plan on one image with a model directory's planner.onnx and print the plan as JSON.
// Usage: see USAGE below (node bin/plan.mjs --help); clients/node/README.md.
import { readFileSync, writeFileSync } from "node:fs";
import { argv, exit, stderr } from "node:process";
import { readRgb } from "../lib/image.mjs";
import { readNpy } from "../lib/npy.mjs";
import { FusedPlanner, gaussianNoise } from "../lib/planner.mjs";

const USAGE = `usage: node bin/plan.mjs --model DIR --image FRAME.png --camera CAMERA.json [--goal X Y]
                         [--noise NOISE.npy | --seed S] [--previous PATH.json] [--threads N] [--json OUT.json]

Plan on one image with DIR's planner.onnx (the embedded default: ../../models/default) and print the plan's
summary as JSON (--json OUT writes the candidates and scores too).

  --model DIR        a model directory with planner.onnx (canonnav fuse adds one; the default ships it)
  --image FRAME      PNG or JPEG, read as RGB
  --camera FILE      the Python CLI's camera file: fx, fy, cx, cy, pitch_deg, height_m and optional dist,
                     camera_model (pinhole or fisheye), roll_deg, yaw_deg, x_m, y_m, goal
  --goal X Y         the goal in the robot frame, metres (default: the camera file's goal)
  --noise NOISE.npy  the sampler's noise, float32 (T, B, N, 2): np.save from Python gives Python's plan exactly
  --seed S           this client's own seeded noise (default 0); NOT NumPy's stream, so --seed 0 is not
                     Python's seed 0: use --noise for identical plans
  --previous FILE    the last path moved into the current robot frame, JSON [[x, y] x N]
  --threads N        onnxruntime intra-op threads
  --json OUT         write the whole plan there`;

function parse(args) {
  const opts = {};
  if (args.includes("--help") || args.includes("-h")) {
    console.log(USAGE);
    exit(0);
  }
  for (let i = 0; i < args.length; i++) {
    const a = args[i];
    if (a === "--goal") { opts.goal = [Number(args[++i]), Number(args[++i])]; continue; }
    if (!a.startsWith("--")) throw new Error(`unexpected argument ${a}`);
    opts[a.slice(2)] = args[++i];
  }
  for (const need of ["model", "image", "camera"]) {
    if (!opts[need]) throw new Error(`--${need} is required (node bin/plan.mjs --help)`);
  }
  return opts;
}

async function main() {
  const opts = parse(argv.slice(2));
  const camera = JSON.parse(readFileSync(opts.camera, "utf8"));
  const goal = opts.goal ?? camera.goal;
  if (!goal || goal.length !== 2 || !goal.every(Number.isFinite)) throw new Error(`goal must be two numbers, got ${goal}`);
  const planner = await FusedPlanner.load(opts.model, { threads: opts.threads ? Number(opts.threads) : undefined });
  const count = planner.steps * planner.candidates * planner.waypoints * 2;
  const noise = opts.noise ? readNpy(opts.noise).data : gaussianNoise(count, Number(opts.seed ?? 0));
  const previousPath = opts.previous ? JSON.parse(readFileSync(opts.previous, "utf8")) : null;
  const plan = await planner.plan({ image: readRgb(opts.image), camera, goal, noise, previousPath });
  const { canonical_image, canonical_valid, ...json } = plan;
  json.model = planner.manifest.name;
  if (opts.json) writeFileSync(opts.json, JSON.stringify(json));
  const { candidates, traversability, scores, reach_points, reach_length, ...summary } = json;
  console.log(JSON.stringify(summary));
}

main().catch((err) => { stderr.write(`canonnav-plan: error: ${err.message}\n`); exit(2); });
