/* The camera fields of the page and the camera JSON: the format of `canonnav plan --camera FILE.json`
 * (runtime/cli.py camera_from_args: fx, fy, cx, cy, pitch_deg, height_m, optional roll_deg, yaw_deg, x_m, y_m,
 * camera_model, dist, image_size, goal)
 * plus `intrinsic`, the 3x3 matrix the NavDP reset takes with pitch_deg and height_m (NavDP has no
 * distortion). Browser: window.CanonCamera. */
(function (root) {
  "use strict";
  const $ = (id) => document.getElementById(id);
  const FIELDS = ["fx", "fy", "cx", "cy", "pitch_deg", "height_m", "roll_deg", "yaw_deg", "x_m", "y_m"];
  const DEFAULTS = { roll_deg: 0, yaw_deg: 0, x_m: 0, y_m: 0 }; // without them: level, forward, at the origin

  /* The camera of the fields, with the frame's size when there is one: {cam} or {error, field}. */
  function read(size) {
    const cam = {};
    for (const key of FIELDS) {
      cam[key] = Number.parseFloat($(key).value);
      if (!Number.isFinite(cam[key])) return { error: `${key}: enter a number`, field: key };
    }
    const text = $("dist").value.trim();
    try {
      cam.dist = text === "" || text === "null" ? null : JSON.parse(text);
    } catch (e) {
      return { error: `dist: not JSON (${e.message})`, field: "dist" };
    }
    if (cam.dist !== null && !(Array.isArray(cam.dist) && cam.dist.every(Number.isFinite))) {
      return { error: "dist: a JSON list of numbers", field: "dist" };
    }
    cam.camera_model = $("camera_model").value;
    if (cam.camera_model === "fisheye" && (cam.dist === null || cam.dist.length !== 4)) {
      return { error: "dist: a fisheye takes exactly 4 coefficients [k1, k2, k3, k4]", field: "dist" };
    }
    if (size) Object.assign(cam, { width: size[0], height: size[1] });
    return { cam };
  }

  /* Fill the fields (and the goal, when the file has one) from a camera JSON object; returns a warning when
   * its image_size is not the frame's (intrinsics of another resolution), else null. */
  function apply(data, size) {
    for (const key of FIELDS) {
      const value = data[key] ?? DEFAULTS[key];
      if (value !== undefined && value !== null) $(key).value = value;
    }
    $("dist").value = data.dist ? JSON.stringify(data.dist) : "";
    $("camera_model").value = data.camera_model === "fisheye" ? "fisheye" : "pinhole";
    if (Array.isArray(data.goal)) [$("goal_x").value, $("goal_y").value] = data.goal;
    const want = data.image_size;
    if (want && size && (want[0] !== size[0] || want[1] !== size[1])) {
      return `camera image_size ${want.join("x")} differs from the frame's ${size.join("x")}: ` +
        "intrinsics of another resolution?";
    }
    return null;
  }

  /* The camera JSON of the fields (throws naming a bad field). */
  function toJson(size, goal) {
    const { cam, error } = read(size);
    if (error) throw new Error(error);
    const out = {};
    for (const key of FIELDS) out[key] = cam[key];
    Object.assign(out, { camera_model: cam.camera_model, dist: cam.dist, image_size: size || null, goal,
                         intrinsic: [[cam.fx, 0, cam.cx], [0, cam.fy, cam.cy], [0, 0, 1]] });
    return out;
  }

  function download(obj, name = "camera.json") {
    const blob = new Blob([JSON.stringify(obj, null, 2) + "\n"], { type: "application/json" });
    const a = document.createElement("a");
    a.href = URL.createObjectURL(blob);
    a.download = name;
    a.click();
    setTimeout(() => URL.revokeObjectURL(a.href), 1000);
  }

  root.CanonCamera = { FIELDS, read, apply, toJson, download };
})(window);
