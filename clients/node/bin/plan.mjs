#!/usr/bin/env node
// canonnav-plan: plan on one image with a model directory's planner.onnx and print the plan as JSON.
//   node bin/plan.mjs --model DIR --image FRAME.png --camera CAMERA.json [--goal X Y] [--noise NOISE.npy]
//                     [--seed S] [--previous PATH.json] [--threads N] [--json OUT.json]
// CAMERA.json is the Python CLI's camera file (fx, fy, cx, cy, pitch_deg, height_m, dist, optional goal).
import { readFileSync, writeFileSync } from "node:fs";
import { argv, exit, stderr } from "node:process";
import { readRgb } from "../lib/image.mjs";
import { readNpy } from "../lib/npy.mjs";
import { FusedPlanner, gaussianNoise } from "../lib/planner.mjs";

function parse(args) {
  const opts = {};
  for (let i = 0; i < args.length; i++) {
    const a = args[i];
    if (a === "--goal") { opts.goal = [Number(args[++i]), Number(args[++i])]; continue; }
    if (!a.startsWith("--")) throw new Error(`unexpected argument ${a}`);
    opts[a.slice(2)] = args[++i];
  }
  for (const need of ["model", "image", "camera"]) if (!opts[need]) throw new Error(`--${need} is required`);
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
