/* The camera-setup page: inputs, API calls (GET /v1/model, POST /v1/canonicalize, POST /v1/plan) and redraws.
 * It opens on the shipped example (example.jpg and its camera example.json, files of the page). Pitch and
 * height redraw the grids at once (geometry.js, client side) and re-request the canonical view and the plan
 * after a pause; the hFoV field sets a centred pinhole for the frame's size. Every model number comes from
 * GET /v1/model or the responses. */
(function () {
  "use strict";
  const G = window.CanonGeometry, D = window.CanonDraw, C = window.CanonCamera;
  const $ = (id) => document.getElementById(id);
  const API = new URL("../", location.href); // the page is at <root>/ui/
  const CAMERA = C.FIELDS;
  const DEBOUNCE_MS = 300, SCALE = 2; // canonical image drawn SCALE times its size, as runtime/viz.py
  const TOKEN_KEY = "canonnav-token";
  const EXAMPLE = { image: "example.jpg", camera: "example.json" }; // beside the page (server/ui/)
  const state = { model: null, image: null, imageBlob: null, imageName: "frame.png", canonical: null,
                  canonicalImage: null, canonicalKey: null, plan: null, planSeq: 0, request: 0, timer: null,
                  frame: 0 };
  window.canonnavUI = state;

  function status(text, kind = "info") {
    $("status").textContent = text;
    $("status").className = kind;
  }

  function headers() {
    const token = $("token").value.trim();
    return token ? { Authorization: `Bearer ${token}` } : {};
  }

  async function api(path, body) {
    const r = await fetch(new URL(path, API), { method: body ? "POST" : "GET", headers: headers(), body });
    const data = await r.json().catch(() => ({ detail: r.statusText }));
    if (!r.ok) {
      const err = new Error(`${path}: ${r.status} ${data.error || ""}: ${data.detail}`);
      err.field = data.field;
      throw err;
    }
    return data;
  }

  function frameSize() {
    return state.image ? [state.image.width, state.image.height] : null;
  }

  function readCamera() {
    return C.read(frameSize());
  }

  function readGoal() {
    return [Number.parseFloat($("goal_x").value), Number.parseFloat($("goal_y").value)];
  }

  function canonicalCam(cam) {
    return state.model ? G.canonicalCamera(state.model.canonical_camera, cam.height_m, [cam.x_m, cam.y_m]) : null;
  }

  function unknownQ() {
    return state.model.traversability.out_of_view_value;
  }

  function drawSource(cam, goal) {
    const canvas = $("source"), ctx = canvas.getContext("2d");
    if (!state.image) return;
    canvas.width = state.image.width;
    canvas.height = state.image.height;
    ctx.drawImage(state.image, 0, 0);
    if (!cam) return;
    const v = D.view(cam);
    const horizon = G.horizon(cam);
    D.grid(ctx, v, horizon);
    const mid = G.projectLevel(0, 0, 1, cam);
    canvas.dataset.horizonV = mid ? mid[1] : "";
    $("source-note").textContent = mid ? `horizon straight ahead at row v = ${mid[1].toFixed(1)}` :
      "the level horizon is out of this camera's view";
    if (state.plan) D.path(ctx, (a, b) => D.groundSegment(v, a, b, 8), state.plan.path,
      state.plan.traversability[state.plan.selected], true, unknownQ());
    D.ring(ctx, v.px(goal));
  }

  function drawCanonical(cam, goal) {
    const canvas = $("canonical"), ctx = canvas.getContext("2d"), c = state.model && state.model.canonical_camera;
    if (!c) return;
    canvas.width = c.width * SCALE;
    canvas.height = c.height * SCALE;
    canvas.dataset.scale = SCALE;
    ctx.fillStyle = "#000";
    ctx.fillRect(0, 0, canvas.width, canvas.height);
    if (state.canonicalImage) ctx.drawImage(state.canonicalImage, 0, 0, canvas.width, canvas.height);
    if (!cam || (state.canonical && !state.canonical.canonicalize)) return;
    const v = D.view(canonicalCam(cam), SCALE);
    D.grid(ctx, v, G.horizon(v.cam).map(v.map));
    D.label(ctx, "c~y", 4, SCALE * c.cy + (SCALE - 1) / 2 - 4, "rgb(255,210,0)");
    if (state.plan) {
      const end = D.plan(ctx, (a, b) => D.groundSegment(v, a, b, 1), v.px, state.plan, unknownQ());
      const last = state.plan.path[state.plan.path.length - 1];
      canvas.dataset.pathEnd = JSON.stringify(last);
      canvas.dataset.pathEndPx = JSON.stringify(end);
      canvas.dataset.planSeq = state.planSeq;
    }
    D.ring(ctx, v.px(goal));
  }

  function drawBev(cam, goal) {
    const canvas = $("bev"), ctx = canvas.getContext("2d");
    if (!state.model || !cam) return;
    const { end } = D.bev(ctx, canvas, state.plan, goal, canonicalCam(cam), unknownQ());
    if (end) canvas.dataset.pathEndPx = JSON.stringify(end);
  }

  function redraw() {
    const { cam } = readCamera(), goal = readGoal();
    drawSource(cam, goal);
    drawCanonical(cam, goal);
    drawBev(cam, goal);
  }

  function cameraForm(cam) {
    const form = new FormData();
    form.append("image", state.imageBlob, state.imageName);
    for (const key of CAMERA) form.append(key, String(cam[key]));
    if (cam.dist) form.append("dist", JSON.stringify(cam.dist));
    form.append("camera_model", cam.camera_model);
    return form;
  }

  function markField(field) {
    document.querySelectorAll("input.bad").forEach((el) => el.classList.remove("bad"));
    if (field && $(field)) $(field).classList.add("bad");
  }

  /* Re-request the canonical view (when the camera or frame changed) and the plan; stale answers dropped. */
  async function refresh() {
    const { cam, error, field } = readCamera(), goal = readGoal(), id = ++state.request;
    if (error || !state.imageBlob || !state.model) {
      document.body.dataset.busy = "0";
      if (error) { markField(field); status(error, "error"); }
      return;
    }
    document.body.dataset.busy = "1";
    status("planning ...");
    const key = JSON.stringify([cam, state.frame]); // the canonical view depends on the camera and frame only
    const planForm = cameraForm(cam);
    planForm.append("goal_x", String(goal[0]));
    planForm.append("goal_y", String(goal[1]));
    if ($("seed").value !== "") planForm.append("seed", $("seed").value);
    try {
      const [canon, plan] = await Promise.all([
        key === state.canonicalKey ? Promise.resolve(null) : api("v1/canonicalize", cameraForm(cam)),
        api("v1/plan", planForm)]);
      if (id !== state.request) return;
      if (canon) await showCanonical(canon, key);
      state.plan = plan;
      state.planSeq += 1;
      markField(null);
      const warn = plan.warning ? ` warning: ${plan.warning}` : "";
      status(`plan ${state.planSeq}: ${plan.timings_ms.total.toFixed(0)} ms${warn}`, plan.warning ? "warn" : "ok");
      $("plan-note").textContent = `selected ${plan.selected}/${plan.candidates.length}, score ` +
        `${plan.score.toFixed(3)}, end (${plan.path[plan.path.length - 1].map((x) => x.toFixed(2)).join(", ")}) m` +
        (plan.goal_beyond_horizon ? "; goal beyond the planning horizon: a step toward it" : "");
      redraw();
    } catch (e) {
      if (id !== state.request) return;
      markField(e.field);
      status(e.message, "error");
    } finally {
      if (id === state.request) document.body.dataset.busy = "0";
    }
  }

  async function showCanonical(canon, key) {
    const img = new Image();
    img.src = `data:image/png;base64,${canon.image_png}`;
    await img.decode();
    state.canonical = canon;
    state.canonicalImage = img;
    state.canonicalKey = key;
    $("canonical-note").textContent = canon.canonicalize
      ? `valid ${(100 * canon.valid_fraction).toFixed(0)} % of the view; horizon expected on row c~y = ` +
        `${canon.horizon_row} (black: not seen by the camera)` + (canon.warning ? ` — ${canon.warning}` : "")
      : "this model does not canonicalize (ablation): the image is only resized, no ground grid";
  }

  function schedule() {
    state.request += 1; // answers to requests in flight are now stale
    document.body.dataset.busy = "1";
    clearTimeout(state.timer);
    state.timer = setTimeout(refresh, DEBOUNCE_MS);
  }

  async function loadModel() {
    try {
      state.model = await api("v1/model");
      const m = state.model, c = m.canonical_camera;
      $("model-info").textContent = `model ${m.name}${m.trained ? "" : " (UNTRAINED)"}, K~ f ${c.fx} ` +
        `c (${c.cx}, ${c.cy}), ${c.width}x${c.height}`;
      status("model loaded", "ok");
      redraw();
      schedule();
    } catch (e) {
      state.model = null;
      status(`${e.message}${headers().Authorization ? "" : " (enter the API token)"}`, "error");
    }
  }

  async function loadImage(blob, name) {
    state.image = await createImageBitmap(blob);
    state.imageBlob = blob;
    state.imageName = name || "frame.png";
    state.frame += 1;
    state.canonicalKey = null;
    $("image-size").textContent = `${state.image.width} x ${state.image.height} (from ${state.imageName})`;
    showHfov();
    redraw();
    schedule();
  }

  /* The shipped example frame and its camera, unless a frame was given first (page files: no token). */
  async function loadExample() {
    try {
      const [image, camera] = await Promise.all([EXAMPLE.image, EXAMPLE.camera].map(async (name) => {
        const r = await fetch(new URL(name, location.href));
        if (!r.ok) throw new Error(`${name}: ${r.status}`);
        return name.endsWith(".json") ? r.json() : r.blob();
      }));
      if (state.frame > 0) return;
      C.apply(camera, null);
      syncRanges();
      await loadImage(image, EXAMPLE.image);
    } catch (e) {
      status(`the example did not load (${e.message}): upload a frame`, "warn");
    }
  }

  /* The hFoV field from fx, the frame's width and the lens model (empty without a frame or a focal length). */
  function showHfov() {
    const fx = Number.parseFloat($("fx").value), size = frameSize();
    const hfov = size && fx > 0 ? G.hfovDeg(fx, size[0], $("camera_model").value) : NaN;
    $("hfov_deg").value = Number.isFinite(hfov) ? String(Number(hfov.toFixed(2))) : "";
  }

  /* A typed hFoV sets fx = fy and the centred principal point for the frame's size (false: nothing set). */
  function applyHfov() {
    const hfov = Number.parseFloat($("hfov_deg").value), size = frameSize(), model = $("camera_model").value;
    const most = model === "fisheye" ? 360 : 180;
    if (!size) { status("hFoV: load a frame first (the focal length needs its width)", "warn"); return false; }
    if (!(hfov > 0 && hfov < most)) { status(`hFoV: between 0 and ${most} deg for a ${model}`, "warn"); return false; }
    const k = G.intrinsicsFromHfov(hfov, size[0], size[1], model);
    for (const key of ["fx", "fy", "cx", "cy"]) $(key).value = k[key];
    return true;
  }

  function syncRanges() {
    for (const key of ["pitch_deg", "height_m"]) $(`${key}-range`).value = $(key).value;
  }

  /* A click on the ground of a view sets the goal (canvas pixels from the displayed size). */
  function onClick(canvas, toGround) {
    canvas.addEventListener("click", (e) => {
      const r = canvas.getBoundingClientRect();
      const u = (e.clientX - r.left) * canvas.width / r.width, v = (e.clientY - r.top) * canvas.height / r.height;
      const p = toGround(u, v);
      if (!p) { status("that pixel is at or above the horizon: not on the ground", "warn"); return; }
      $("goal_x").value = p[0].toFixed(2);
      $("goal_y").value = p[1].toFixed(2);
      redraw();
      schedule();
    });
  }

  function wire() {
    $("token").value = sessionStorage.getItem(TOKEN_KEY) || "";
    $("token").addEventListener("change", () => { sessionStorage.setItem(TOKEN_KEY, $("token").value); loadModel(); });
    $("image-file").addEventListener("change", (e) => e.target.files[0] && loadImage(e.target.files[0], e.target.files[0].name));
    document.addEventListener("paste", (e) => {
      const item = [...e.clipboardData.items].find((i) => i.type.startsWith("image/"));
      if (item) loadImage(item.getAsFile(), "pasted.png");
    });
    $("camera-file").addEventListener("change", async (e) => {
      try {
        const warning = C.apply(JSON.parse(await e.target.files[0].text()), frameSize());
        if (warning) status(warning, "warn");
      } catch (err) {
        status(`camera JSON: ${err.message}`, "error");
        return;
      }
      syncRanges();
      showHfov();
      redraw();
      schedule();
    });
    $("hfov_deg").addEventListener("input", () => { if (applyHfov()) { redraw(); schedule(); } });
    for (const key of ["fx", "camera_model"]) $(key).addEventListener("input", showHfov);
    for (const key of CAMERA.concat(["camera_model", "dist", "goal_x", "goal_y", "seed"])) {
      $(key).addEventListener("input", () => { syncRanges(); redraw(); schedule(); });
    }
    for (const key of ["pitch_deg", "height_m"]) {
      $(`${key}-range`).addEventListener("input", (e) => { $(key).value = e.target.value; redraw(); schedule(); });
    }
    $("download").addEventListener("click", () => {
      try { C.download(C.toJson(frameSize(), readGoal())); } catch (e) { status(`download: ${e.message}`, "error"); }
    });
    $("plan").addEventListener("click", () => { state.canonicalKey = null; refresh(); });
    onClick($("source"), (u, v) => { const { cam } = readCamera(); return cam ? D.view(cam).toGround(u, v) : null; });
    onClick($("canonical"), (u, v) => {
      const { cam } = readCamera();
      return cam && state.model ? D.view(canonicalCam(cam), SCALE).toGround(u, v) : null;
    });
    onClick($("bev"), (u, v) => D.bevFrame($("bev"), state.plan, readGoal()).toGround(u, v));
  }

  wire();
  loadExample();
  loadModel();
})();
