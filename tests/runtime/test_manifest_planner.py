"""Model directory verification and Planner input validation (on copies of the embedded default model)."""

from __future__ import annotations

import json
import re
import shutil
import warnings

import numpy as np
import pytest

from canonnav.models import default_model_dir
from canonnav.runtime import (
    Camera,
    CameraRangeWarning,
    ModelError,
    Planner,
    ProviderFallbackWarning,
    UntrainedModelWarning,
)
from canonnav.runtime.manifest import Manifest, load_manifest


@pytest.fixture
def model_copy(tmp_path):
    dst = tmp_path / "model"
    shutil.copytree(default_model_dir(), dst)
    return dst


def test_default_manifest_verifies():
    m = load_manifest(default_model_dir())
    assert m.schema_version == 1 and set(m.graphs) == {"encoder", "sor_head", "denoiser", "traversability", "planner"}
    assert len(m.sha256) == 64 and m.summary()["trained"] is m.trained


def test_corrupted_graph_is_refused(model_copy):
    path = model_copy / "sor_head.onnx"
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF  # same size, different content
    path.write_bytes(bytes(data))
    with pytest.raises(ModelError, match="sor_head.onnx: sha256"):
        load_manifest(model_copy)


def test_truncated_or_missing_graph_is_refused(model_copy):
    (model_copy / "encoder.onnx").write_bytes(b"not a model")
    with pytest.raises(ModelError, match="encoder.onnx: size"):
        load_manifest(model_copy)
    (model_copy / "encoder.onnx").unlink()
    with pytest.raises(ModelError, match="missing"):
        load_manifest(model_copy)


@pytest.mark.parametrize("version", [0, 2, "1", None])
def test_unknown_schema_version_is_refused(model_copy, version):
    path = model_copy / "manifest.json"
    data = json.loads(path.read_text())
    data["schema_version"] = version
    path.write_text(json.dumps(data))
    with pytest.raises(ModelError, match="schema_version"):
        load_manifest(model_copy)


def test_no_manifest_and_bad_json(tmp_path):
    with pytest.raises(ModelError, match="no manifest.json"):
        load_manifest(tmp_path)
    (tmp_path / "manifest.json").write_text("{broken")
    with pytest.raises(ModelError, match="not valid JSON"):
        load_manifest(tmp_path)


def test_untrained_model_warns(model_copy):
    path = model_copy / "manifest.json"
    data = json.loads(path.read_text())
    data["trained"] = False  # the manifest's own sha is not pinned; only the graphs' are
    path.write_text(json.dumps(data))
    with pytest.warns(UntrainedModelWarning, match="untrained"):
        Planner.load(model_copy, warmup=False)


def test_camera_below_the_model_range_warns(metric_planner, default_planner, example_image):
    assert default_planner.manifest.trajectory_normalization.min_camera_height_m == 0.0
    assert default_planner.range_warning(Camera(500.0, 500.0, 320.0, 240.0, pitch_deg=10.0, height_m=0.05)) is None
    default_planner = metric_planner
    m = default_planner.manifest
    assert m.trajectory_normalization.min_camera_height_m > 0
    h_min = m.trajectory_normalization.min_camera_height_m
    scale = m.trajectory_normalization.scale[0]
    clip = m.diffusion.clip_sample_range
    low = Camera(500.0, 500.0, 320.0, 240.0, pitch_deg=10.0, height_m=h_min / 2)
    reach = clip * scale * h_min / 2  # the farthest representable coordinate, metres
    assert f"{reach:.2f} m" in default_planner.range_warning(low)
    with pytest.warns(CameraRangeWarning, match=f"height_m {h_min / 2:g} is below"):
        plan = default_planner.plan(example_image, low, (4.0, -1.0), seed=0)
    assert np.abs(plan.candidates).max() <= reach * (1 + 1e-6)  # the limit the warning names is the real one
    ok = Camera(500.0, 500.0, 320.0, 240.0, pitch_deg=10.0, height_m=h_min)
    assert default_planner.range_warning(ok) is None
    with warnings.catch_warnings():
        warnings.simplefilter("error", CameraRangeWarning)
        default_planner.plan(example_image, ok, (4.0, -1.0), seed=0)


def test_unknown_provider_is_refused_when_strict_and_dropped_with_a_warning_otherwise():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UntrainedModelWarning)
        with pytest.raises(ValueError, match="providers"):
            Planner.load(providers=["NoSuchExecutionProvider"], warmup=False, strict_providers=True)
        with pytest.warns(ProviderFallbackWarning, match=r"\['CUDAExecutionProvider'\] are not available here"):
            planner = Planner.load(providers=["CUDAExecutionProvider", "CPUExecutionProvider"], warmup=False,
                                   provider_options=[{"device_id": "0"}, {"arena_extend_strategy": "kSameAsRequested"}])
    assert planner.providers == ["CPUExecutionProvider"]
    assert planner.provider_options == [{"arena_extend_strategy": "kSameAsRequested"}]  # CUDA's options went with it
    with pytest.raises(ValueError, match="non-empty list"):
        Planner.load(providers="CPUExecutionProvider", warmup=False)


def test_plan_shapes_and_timings(default_planner, example_image):
    camera = Camera(500.0, 500.0, 320.0, 240.0, pitch_deg=10.0, height_m=0.6)
    plan = default_planner.plan(example_image, camera, (4.0, -1.0), seed=0)
    n, b = default_planner.num_waypoints, default_planner.num_candidates
    assert plan.path.shape == (n, 2) and plan.candidates.shape == (b, n, 2)
    assert np.array_equal(plan.path, plan.candidates[plan.selected])
    assert plan.traversability.shape == (b, n) and plan.scores.shape == (b,)
    assert plan.selected == int(np.argmax(plan.scores))
    stages = {"canonicalize", "encoder", "sor_head", "traversability", "selection", "total"}
    assert stages <= set(plan.timings_ms) and sum(k.startswith("denoise_") for k in plan.timings_ms) == 10
    assert np.all(plan.sor_std > 0)
    json.dumps(plan.to_dict())  # JSON-ready
    assert "candidates" not in plan.to_dict(include_candidates=False)
    # seeded: reproducible
    again = default_planner.plan(example_image, camera, (4.0, -1.0), seed=0)
    assert np.array_equal(plan.candidates, again.candidates)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"goal_xy": (np.nan, 1.0)}, "goal_xy"),
        ({"goal_xy": (1.0, 2.0, 3.0)}, "goal_xy"),
        ({"goal_xy": "ahead"}, "goal_xy"),
        ({"previous_path": np.zeros((3, 2))}, "previous_path"),
        ({"previous_path": np.full((16, 2), np.inf)}, "previous_path"),
        ({"noise": np.zeros((2, 2))}, "noise"),
    ],
)
def test_plan_rejects_bad_input(default_planner, example_image, kwargs, field):
    camera = Camera(500.0, 500.0, 320.0, 240.0, pitch_deg=0.0, height_m=0.5)
    args = {"goal_xy": (3.0, 0.0), **kwargs}
    with pytest.raises(ValueError, match=field):
        default_planner.plan(example_image, camera, **args)


@pytest.mark.parametrize(
    ("image", "field"),
    [(np.zeros((0, 0, 3), np.uint8), "image"), (np.zeros((10, 10), np.uint8), "image"),
     (np.zeros((10, 10, 4), np.uint8), "image")],
)
def test_plan_rejects_bad_image(default_planner, image, field):
    camera = Camera(5.0, 5.0, 5.0, 5.0, pitch_deg=0.0, height_m=0.5)
    with pytest.raises(ValueError, match=field):
        default_planner.plan(image, camera, (3.0, 0.0))


def test_principal_point_outside_image_is_refused(default_planner, example_image):
    camera = Camera(500.0, 500.0, 900.0, 240.0, pitch_deg=0.0, height_m=0.5)
    with pytest.raises(ValueError, match="cx"):
        default_planner.plan(example_image, camera, (3.0, 0.0))


def _without_descriptions(d):
    if isinstance(d, dict):
        return {k: _without_descriptions(v) for k, v in d.items() if k != "description"}
    return [_without_descriptions(v) for v in d] if isinstance(d, list) else d


def test_manifest_round_trips_through_the_typed_model():
    """The one reader and the one writer agree: from_dict -> to_dict reproduces the shipped JSON."""
    raw = json.loads((default_model_dir() / "manifest.json").read_text())
    m = Manifest.from_dict(raw)
    written = _without_descriptions(m.to_dict())
    if "representation" not in raw["trajectory_normalization"]:  # written before 0.3: positions, now explicit
        assert written["trajectory_normalization"].pop("representation") == "positions"
    assert written == _without_descriptions(raw)
    assert Manifest.from_dict(m.to_dict()) == m
    assert m.selection.rho_goal_m == raw["selection"]["rho_goal_m"]
    assert m.trajectory_normalization.scale == tuple(raw["trajectory_normalization"]["scale"])


@pytest.mark.parametrize(("edit", "message"), [
    (lambda d: d.pop("selection"), "missing key 'selection'"),
    (lambda d: d.update(num_waypoints="16"), "num_waypoints must be a int"),
    (lambda d: d.update(num_candidates=30.5), "num_candidates must be a int"),
    (lambda d: d.update(trained="yes"), "trained must be true or false"),
    (lambda d: d["selection"].update(rho_goal_m=-1.0), "rho_goal_m must be > 0"),
    (lambda d: d["canonical_camera"].update(width=0), "width must be a positive int"),
    (lambda d: d["trajectory_normalization"].update(scale=[1.0]), "scale must be 2 finite numbers"),
    (lambda d: d["diffusion"]["sampler"][-1].update(std=0.5), "last step must add no noise"),
    (lambda d: d["diffusion"].update(prediction_type="v_prediction"), "epsilon / fixed_small"),
    (lambda d: d["graphs"].pop("denoiser"), "no graph for ['denoiser']"),
])
def test_bad_manifest_values_are_named(model_copy, edit, message):
    path = model_copy / "manifest.json"
    data = json.loads(path.read_text())
    edit(data)
    path.write_text(json.dumps(data))
    with pytest.raises(ModelError, match=re.escape(message)):
        load_manifest(model_copy)


def test_one_condition_row_broadcasts_over_candidates(default_planner):
    """The loop feeds one f_cond row and one step per call: the same epsilon as B identical rows."""
    sess = default_planner.sessions["denoiser"]
    rng = np.random.default_rng(0)
    b, n = default_planner.num_candidates, default_planner.num_waypoints
    x = rng.standard_normal((b, n, 2), dtype=np.float32)
    f = rng.standard_normal((1, sess.get_inputs()[2].shape[1]), dtype=np.float32)
    full = sess.run(None, {"sample": x, "step": np.full(b, 7, np.int64), "f_cond": np.repeat(f, b, 0)})[0]
    one = sess.run(None, {"sample": x, "step": np.full(1, 7, np.int64), "f_cond": f})[0]
    np.testing.assert_array_equal(full, one)


def test_record_inputs_and_mode_errors(default_planner, example_image):
    cam = Camera(500.0, 500.0, 320.0, 240.0, pitch_deg=10.0, height_m=0.6)
    feeds = default_planner.record_inputs(example_image, cam, (4.0, 0.0), seed=0)
    assert set(feeds) == {"encoder", "sor_head", "denoiser", "traversability"}
    assert len(feeds["denoiser"]) == default_planner.sampler.num_steps
    assert feeds["sor_head"][0]["f_cond"].shape[0] == 1
    with pytest.raises(ValueError, match="sampler must be one of"):
        Planner.load(warmup=False, sampler="fast")
    with pytest.raises(ValueError, match="provider_options must be a list of 1"):
        Planner.load(warmup=False, provider_options=[{}, {}])


def test_unknown_graph_and_precision_are_refused(model_copy):
    path = model_copy / "manifest.json"
    data = json.loads(path.read_text())
    path.write_text(json.dumps({**data, "precision": {"encoder": "int4"}}))
    with pytest.raises(ModelError, match="precision"):
        load_manifest(model_copy)
    path.write_text(json.dumps({**data, "graphs": {**data["graphs"], "extra": data["graphs"]["encoder"]}}))
    with pytest.raises(ModelError, match="unknown graph"):
        load_manifest(model_copy)


def test_head_probability_absorbs_the_sigmoid_kernels_rounding_and_nothing_more() -> None:
    """onnxruntime's CPU Sigmoid can return 1 + 2^-23 (a closed-loop run died on it in selection's q check):
    such values become 1, in-range values are untouched, a real excursion or NaN is a ModelError."""
    import onnxruntime as ort
    from onnx import TensorProto, helper

    from canonnav.runtime.planner import SIGMOID_ROUNDING, head_probability

    x = np.linspace(-40.0, 40.0, 200_001).astype(np.float32)
    x = np.concatenate([x, np.array([17.844, 17.89196, 17.89684], np.float32)])
    graph = helper.make_graph([helper.make_node("Sigmoid", ["x"], ["y"])], "s",
                              [helper.make_tensor_value_info("x", TensorProto.FLOAT, [None])],
                              [helper.make_tensor_value_info("y", TensorProto.FLOAT, [None])])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    y = ort.InferenceSession(model.SerializeToString(), providers=["CPUExecutionProvider"]).run(None, {"x": x})[0]
    q = head_probability(y)
    assert q.dtype == np.float32 and q.min() >= 0.0 and q.max() <= 1.0
    inside = (y >= 0) & (y <= 1)
    np.testing.assert_array_equal(q[inside], y[inside])
    np.testing.assert_array_equal(head_probability(np.float32([1 + 2**-23, -1e-8, 0.25])), np.float32([1, 0, 0.25]))
    for bad in (1.0 + 2 * SIGMOID_ROUNDING, -0.01, np.nan):
        with pytest.raises(ModelError, match="traversability graph output must be a probability in"):
            head_probability(np.float32([[0.5, bad]]))
