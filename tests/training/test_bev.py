"""BEV grid geometry, bilinear / nearest map sampling, and the augmentation inverse (training/bev.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from canonnav.runtime.geometry import to_yawed_view
from canonnav.training.bev import BevGrid, augment, cell_value, in_grid, inverse_augment, sample_map

UNIT3 = BevGrid(x_min=0.0, y_min=0.0, resolution_m=1.0, rows=3, cols=3)
# Hand-made 3x3 map, rows = x, cols = y. Cell (i, j) centre at (i + 0.5, j + 0.5). Not linear (9, not 8).
MAP3 = torch.tensor([[0.0, 1.0, 2.0], [3.0, 4.0, 5.0], [6.0, 7.0, 9.0]])[None]  # (1, 3, 3)


def pts(*xy: tuple[float, float], dtype: torch.dtype = torch.float64) -> torch.Tensor:
    return torch.tensor([list(xy)], dtype=dtype)  # (1, N, 2)


def test_from_meta_counts_cells_and_rejects_partial_cells():
    g = BevGrid.from_meta({"x_min": 0.0, "x_max": 32.0, "y_min": -32.0, "y_max": 32.0, "resolution_m": 0.1})
    assert (g.rows, g.cols) == (320, 640)
    assert g.x_max == pytest.approx(32.0) and g.y_max == pytest.approx(32.0)
    with pytest.raises(ValueError, match="whole number"):
        BevGrid.from_meta({"x_min": 0.0, "x_max": 1.05, "y_min": 0.0, "y_max": 1.0, "resolution_m": 0.1})
    with pytest.raises(ValueError, match="resolution_m"):
        BevGrid(0.0, 0.0, 0.0, 3, 3)
    with pytest.raises(ValueError, match="rows"):
        BevGrid(0.0, 0.0, 0.1, 0, 3)


def test_edges():
    g = BevGrid(x_min=-1.0, y_min=2.0, resolution_m=0.5, rows=2, cols=3)
    assert torch.allclose(g.row_edges(), torch.tensor([-1.0, -0.5, 0.0]))
    assert torch.allclose(g.col_edges(), torch.tensor([2.0, 2.5, 3.0, 3.5]))


def test_sample_map_exact_at_cell_centres():
    centres = [(i + 0.5, j + 0.5) for i in range(3) for j in range(3)]
    out = sample_map(UNIT3, MAP3, pts(*centres))
    assert torch.allclose(out[0], MAP3.reshape(-1).double(), atol=1e-12)


def test_sample_map_bilinear_between_centres():
    # (1.0, 1.0): midway between the centres of cells (0,0), (0,1), (1,0), (1,1) -> (0 + 1 + 3 + 4) / 4 = 2.
    # (1.75, 2.0): a quarter of the way from row 1 to row 2, halfway between columns 1 and 2:
    #   row 1: (4 + 5) / 2 = 4.5, row 2: (7 + 9) / 2 = 8, 0.75 * 4.5 + 0.25 * 8 = 5.375.
    out = sample_map(UNIT3, MAP3, pts((1.0, 1.0), (1.75, 2.0)))
    assert torch.allclose(out[0], torch.tensor([2.0, 5.375], dtype=torch.float64), atol=1e-12)


def test_sample_map_axis_order_on_ramps():
    # Non-square grid with an offset corner, so a transposed or shifted lookup cannot pass.
    g = BevGrid(x_min=1.0, y_min=-2.0, resolution_m=0.5, rows=5, cols=7)
    xc = g.x_min + (torch.arange(g.rows) + 0.5) * g.resolution_m  # (5,)
    yc = g.y_min + (torch.arange(g.cols) + 0.5) * g.resolution_m  # (7,)
    x_ramp = xc[:, None].expand(g.rows, g.cols)[None]  # value = x of the cell
    y_ramp = yc[None, :].expand(g.rows, g.cols)[None]  # value = y of the cell
    p = pts((1.6, -1.3), (2.9, 1.1), (3.2, 0.0), dtype=torch.float32)  # inside the span of the centres
    assert torch.allclose(sample_map(g, x_ramp, p)[0], p[0, :, 0], atol=1e-6)
    assert torch.allclose(sample_map(g, y_ramp, p)[0], p[0, :, 1], atol=1e-6)


def test_sample_map_border_holds_edge_value():
    # Beyond the outermost centres (x < 0.5 or > 2.5) the edge row's value holds, also far off the map.
    out = sample_map(UNIT3, MAP3, pts((0.2, 0.5), (-4.0, 0.5), (2.8, 2.5), (30.0, 2.5), (2.5, -7.0)))
    assert torch.allclose(out[0], torch.tensor([0.0, 0.0, 9.0, 9.0, 6.0], dtype=torch.float64), atol=1e-12)


def test_sample_map_batches_are_independent_and_dtype_follows_points():
    maps = torch.stack([MAP3[0], 10 * MAP3[0]]).to(torch.float16)  # stored labels may be float16
    p = torch.tensor([[[1.5, 1.5]], [[1.5, 1.5]]], dtype=torch.float64)
    out = sample_map(UNIT3, maps, p)
    assert out.dtype == torch.float64 and out.shape == (2, 1)
    assert torch.allclose(out[:, 0], torch.tensor([4.0, 40.0], dtype=torch.float64))


def test_sample_map_gradcheck_in_points():
    g = torch.Generator().manual_seed(0)
    grid = BevGrid(x_min=-0.3, y_min=-1.0, resolution_m=0.25, rows=6, cols=8)
    maps = torch.randn(2, 6, 8, generator=g, dtype=torch.float64)
    # Centre-lattice coordinates u = (x - x_min) / res - 0.5: kinks at integers, so stay 0.2 away.
    ux = torch.randint(0, 5, (2, 4), generator=g) + 0.2 + 0.6 * torch.rand(2, 4, generator=g)
    uy = torch.randint(0, 7, (2, 4), generator=g) + 0.2 + 0.6 * torch.rand(2, 4, generator=g)
    x = grid.x_min + (ux.double() + 0.5) * grid.resolution_m
    y = grid.y_min + (uy.double() + 0.5) * grid.resolution_m
    p = torch.stack([x, y], dim=-1).requires_grad_(True)
    assert torch.autograd.gradcheck(lambda q: sample_map(grid, maps, q), (p,))


def test_sample_map_gradient_points_along_the_ramp():
    x_ramp = torch.tensor([0.5, 1.5, 2.5])[:, None].expand(3, 3)[None]
    p = pts((1.2, 1.4)).requires_grad_(True)
    sample_map(UNIT3, x_ramp, p).sum().backward()
    assert torch.allclose(p.grad[0, 0], torch.tensor([1.0, 0.0], dtype=torch.float64))


def test_shape_errors():
    with pytest.raises(ValueError, match="maps"):
        sample_map(UNIT3, torch.zeros(1, 3, 4), pts((0.5, 0.5)))
    with pytest.raises(ValueError, match="points"):
        sample_map(UNIT3, MAP3, torch.zeros(2, 1, 2))


def test_cell_value_nearest_cell_and_fill():
    coll = torch.tensor([[1, 0, -1], [0, 1, 0], [0, 0, 1]], dtype=torch.int8)[None]
    p = pts((0.01, 0.99), (1.99, 2.5), (1.0, 1.0), (2.5, 2.999), (-0.01, 1.0), (1.0, 3.0))
    out = cell_value(UNIT3, coll, p)
    # (0.01, 0.99) -> cell (0, 0); (1.99, 2.5) -> (1, 2); (1.0, 1.0) -> (1, 1); (2.5, 2.999) -> (2, 2);
    # x = -0.01 and y = 3.0 (the upper edge belongs to no cell) are off the grid -> fill -1 (unknown).
    assert out.dtype == torch.int8
    assert out[0].tolist() == [1, 0, 1, 1, -1, -1]
    assert in_grid(UNIT3, p)[0].tolist() == [True, True, True, True, False, False]
    assert cell_value(UNIT3, coll, p, fill=7)[0, 4].item() == 7


def test_augment_hand_case_yaw_then_flip():
    # yaw +10 deg, flip: R(-10 deg) (2, 1) = (2c + s, -2s + c) = (2.143275, 0.637511); flip -> (2.143275, -0.637511).
    c, s = math.cos(math.radians(10)), math.sin(math.radians(10))
    yaw, flip = torch.tensor([math.radians(10)], dtype=torch.float64), torch.tensor([True])
    p = pts((2.0, 1.0), dtype=torch.float64)
    p_aug = augment(p, yaw, flip)
    assert torch.allclose(p_aug[0, 0], torch.tensor([2 * c + s, -(-2 * s + c)], dtype=torch.float64))
    assert torch.allclose(p_aug[0, 0], torch.tensor([2.143275, -0.637511], dtype=torch.float64), atol=1e-6)
    back = inverse_augment(p_aug, yaw, flip)
    assert torch.allclose(back[0, 0], torch.tensor([2.0, 1.0], dtype=torch.float64))
    # The other composition order, F(R(yaw) p_aug), is not the inverse: F R(yaw) F R(-yaw) = R(-2 yaw).
    wrong = augment(p_aug, -yaw, flip)  # F(R(yaw) p_aug)
    assert not torch.allclose(wrong, p, atol=1e-3)
    assert np.allclose(wrong[0].numpy(), to_yawed_view(p[0].numpy(), 20.0))


def test_augment_matches_runtime_yawed_view():
    rng = np.random.default_rng(1)
    p = rng.normal(size=(3, 5, 2)) * 3
    yaw_deg = np.array([-15.0, 4.0, 12.5])
    flip = np.array([False, True, True])
    ours = augment(torch.from_numpy(p), torch.from_numpy(np.radians(yaw_deg)), torch.from_numpy(flip)).numpy()
    for b in range(3):
        ref = to_yawed_view(p[b], float(yaw_deg[b])) * (np.array([1.0, -1.0]) if flip[b] else 1.0)
        np.testing.assert_allclose(ours[b], ref, atol=1e-12)


def test_inverse_augment_round_trip_per_batch_element():
    g = torch.Generator().manual_seed(2)
    p = 4 * torch.randn(4, 6, 2, generator=g, dtype=torch.float64)
    yaw = torch.tensor([-0.26, -0.05, 0.1, 0.26], dtype=torch.float64)
    flip = torch.tensor([True, False, True, False])
    assert torch.allclose(inverse_augment(augment(p, yaw, flip), yaw, flip), p, atol=1e-12)
    assert torch.allclose(augment(inverse_augment(p, yaw, flip), yaw, flip), p, atol=1e-12)
    assert torch.autograd.gradcheck(lambda q: inverse_augment(q, yaw, flip), (p.clone().requires_grad_(True),))
