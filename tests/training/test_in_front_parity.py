"""Eq. 5 in numpy (runtime) and torch (traversability graph, L_trav targets) share one "in front" threshold."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from canonnav.export.config import get_config  # noqa: E402
from canonnav.export.network import project_canonical as project_torch  # noqa: E402
from canonnav.runtime.canonicalize import CanonicalCamera  # noqa: E402
from canonnav.runtime.geometry import IN_FRONT_EPS, in_view, project_canonical  # noqa: E402


def _canonical(cfg) -> CanonicalCamera:
    return CanonicalCamera(cfg.canonical_fx, cfg.canonical_fy, cfg.canonical_cx, cfg.canonical_cy,
                           cfg.canonical_width, cfg.canonical_height)


def test_the_torch_threshold_is_the_runtime_constant() -> None:
    for name in ("paper", "tiny"):
        assert get_config(name).trav_min_depth == IN_FRONT_EPS


def test_numpy_and_torch_agree_on_points_near_the_threshold() -> None:
    # A canonical camera with tiny focal lengths and c~y = 0, so points a hair in front of x~ = eps still
    # project into the image: here only the threshold decides whether a point is seen.
    cfg = replace(get_config("tiny"), canonical_fx=1e-4, canonical_fy=1e-4, canonical_cy=0.0)
    rel = np.array([-1.0, -1e-3, -1e-9, 0.0, 1e-9, 1e-6, 1e-3, 0.5, 2.0, 900.0])
    x = IN_FRONT_EPS * (1.0 + rel)
    pts = np.stack([np.concatenate([x, -x]), np.full(2 * len(x), 1e-7)], -1)  # (20, 2) height-normalized
    uv, front = project_canonical(pts, _canonical(cfg))
    seen = front & in_view(uv, _canonical(cfg))
    uv_t, seen_t = project_torch(torch.from_numpy(pts)[None], cfg)
    assert seen_t[0].numpy().tolist() == seen.tolist()
    assert seen.sum() >= 4 and (~seen[:len(x)]).sum() >= 4  # both sides of the threshold are exercised
    np.testing.assert_allclose(uv_t[0].numpy()[front], uv[front], rtol=1e-12)


def test_the_old_threshold_gives_the_same_in_view_flags_with_the_models_camera() -> None:
    """Models exported with trav_min_depth 1e-3 behave as with IN_FRONT_EPS: every x~ below
    f~y / (H~ - c~y) = 1.31 projects below the image anyway."""
    cfg = get_config("tiny")
    assert cfg.canonical_fy / (cfg.canonical_height - cfg.canonical_cy) > 1e-3
    x, y = np.meshgrid(np.geomspace(1e-8, 5.0, 400), np.linspace(-3.0, 3.0, 41))
    pts = torch.from_numpy(np.stack([x.ravel(), y.ravel()], -1))[None]  # (1, K, 2)
    _, new = project_torch(pts, cfg)
    _, old = project_torch(pts, replace(cfg, trav_min_depth=1e-3))
    assert torch.equal(new, old) and new.any() and not new.all()
