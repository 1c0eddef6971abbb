"""Torch twins of the runtime's numpy stages, traced into ``planner.onnx`` around the network's own graphs.

``Preprocess``: raw image + camera -> the canonical image (Eq. 3), its validity mask, g~ and the scale h.
``Postprocess``: height-normalized candidates + q -> metric candidates and the S1 selection.
Every constant comes from the model's typed manifest (canonical camera, normalization, selection); the
code mirrors ``runtime.canonicalize``, ``runtime.geometry`` and ``runtime.selection`` in float32 and
uses only ops that TensorRT's ONNX parser and onnxruntime's CUDA provider take (no Loop, no double).

Canonical warp, per canonical pixel: the unit ray K~^{-1} (u~, v~, 1) is rotated into the source camera
(R^T, R = ``rotation_level_from_camera`` of its pitch, roll and yaw), divided by its depth, pushed through
OpenCV's full distortion model (k1 k2 p1 p2 k3 k4 k5 k6 s1 s2 s3 s4 tauX tauY, the 14-vector
``cv2.initUndistortRectifyMap`` uses; shorter vectors are zero-padded, as OpenCV does; ``fused_lens``) and K,
then sampled as ``cv2.remap`` samples uint8 images with float maps
(``_remap_linear``: bilinear at the exact position, rounded; gathers, no GridSample).
A fisheye camera (input ``fisheye`` true) takes the first 4 distortion entries as OpenCV's fisheye k1..k4
(``fisheye_glue.fisheye_distort``) and its lens view is the ray's angle below the fold angle
(``fisheye_glue.fold_angle``); the pinhole branch then runs with zero distortion and is discarded.
Validity is the runtime's: the ray is in front of the camera, less than the lens's fold angle off its axis
(``runtime.lens``: ``fused_lens.standard_fold_angle`` or ``fisheye_glue.fold_angle``) and its forward projection
lands in [0, W-1] x [0, H-1]. ``lens_fold_deg`` is ``lens.fold_in_image``: the fold angle in degrees when an image
corner lies past the largest radius the model images, else 0.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn

from canonnav.runtime.canonicalize import BEHIND_EPS, CanonicalCamera
from canonnav.runtime.sampler import TrajectoryNormalization
from canonnav.runtime.selection import TIE_TOL, SelectionParams

from .fisheye_glue import fisheye_distort, fold_angle, theta_distorted
from .fused_lens import DIST_COEFFS, distort, radial_distorted_radius, standard_fold_angle

__all__ = ["DIST_COEFFS", "Postprocess", "Preprocess", "SamplerToWaypoints", "distort"]

def _remap_linear(image: torch.Tensor, u: torch.Tensor, v: torch.Tensor, width: torch.Tensor,
                  height: torch.Tensor) -> torch.Tensor:
    """``cv2.remap(image, u, v, INTER_LINEAR)`` of a uint8 image with float maps: bilinear interpolation at the
    exact position, rounded (what OpenCV 5 computes; OpenCV 4 rounded the position to 1/32 pixel first).
    image (H, W, 3) uint8, u, v (P,) -> (3, P) float32 whole grey levels, channels first; neighbours off the
    image clamp (the caller masks every pixel whose position is not inside it). Gathers, not GridSample.
    Every per-pixel tensor is (P,) or (3, P): onnxruntime broadcasts a trailing axis of 1 element by element
    (a (H~, W~, 1) op took ~0.9 ms here, the same op on (P,) ~0.01 ms)."""
    u, v = torch.minimum(torch.clamp(u, min=-2.0), width + 1), torch.minimum(torch.clamp(v, min=-2.0), height + 1)
    ix, iy = torch.floor(u), torch.floor(v)
    fx, fy = u - ix, v - iy
    w = image.shape[1]

    def inside(i: torch.Tensor, size: torch.Tensor) -> torch.Tensor:
        return torch.minimum(torch.clamp(i, min=0.0), size - 1)

    x0, x1, y0, y1 = (inside(i, size).to(torch.int32) for i, size in
                      ((ix, width), (ix + 1, width), (iy, height), (iy + 1, height)))  # whole pixels
    index = torch.cat([y0 * w + x0, y0 * w + x1, y1 * w + x0, y1 * w + x1])  # (4 P,) int32: exact to 2^31 px
    corners = torch.index_select(image.reshape(-1, 3), 0, index).reshape(4, -1, 3)  # (4, P, 3): one Gather
    c00, c01, c10, c11 = corners.permute(0, 2, 1).to(torch.float32).unbind(0)  # (3, P) each (four Gathers of
    # a (P,) index each measured slower)
    top = (1 - fx) * c00 + fx * c01
    bottom = (1 - fx) * c10 + fx * c11
    return torch.clamp(torch.round((1 - fy) * top + fy * bottom), 0, 255)


def _canonical_rays(c: CanonicalCamera) -> torch.Tensor:
    """Unit rays K~^{-1} (u~, v~, 1) of the canonical pixels, (3, P) with P = H~ W~ in row-major order."""
    u, v = np.meshgrid(np.arange(c.width, dtype=np.float64), np.arange(c.height, dtype=np.float64))
    rays = np.stack([(u - c.cx) / c.fx, (v - c.cy) / c.fy, np.ones_like(u)], axis=-1)
    rays = (rays / np.linalg.norm(rays, axis=-1, keepdims=True)).astype(np.float32)
    return torch.from_numpy(np.ascontiguousarray(rays.reshape(-1, 3).T))


def _level_from_camera(pitch_deg: torch.Tensor, roll_deg: torch.Tensor, yaw_deg: torch.Tensor) -> torch.Tensor:
    """``canonicalize.rotation_level_from_camera(pitch, 0, roll, yaw)`` in float32: source optical -> canonical
    optical, (3, 3) = M^T Rz(yaw) Ry(pitch) Rx(roll) M with M the optical -> body (REP-103) axes."""
    def cs(deg: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        a = deg * (math.pi / 180.0)
        return torch.cos(a), torch.sin(a)

    (cp, sp), (cr, sr), (cy, sy) = cs(pitch_deg), cs(roll_deg), cs(yaw_deg)
    one, zero = torch.ones_like(cp), torch.zeros_like(cp)
    rz = torch.stack([cy, -sy, zero, sy, cy, zero, zero, zero, one]).reshape(3, 3)
    ry = torch.stack([cp, zero, sp, zero, one, zero, -sp, zero, cp]).reshape(3, 3)
    rx = torch.stack([one, zero, zero, zero, cr, -sr, zero, sr, cr]).reshape(3, 3)
    m = torch.tensor([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    return m.transpose(0, 1) @ rz @ ry @ rx @ m


class Preprocess(nn.Module):
    """image (H, W, 3) uint8 RGB, intrinsics (4,) [fx, fy, cx, cy], distortion (14,), pitch_deg (), height_m (),
    roll_deg (), yaw_deg (), camera_xy (2,) m in the base frame, goal (2,) m in the base frame, fisheye () bool
    (OpenCV's fisheye model, k1..k4 = distortion[:4]) -> canonical
    (1, H~, W~, 3) uint8, canonical_valid (H~, W~) bool, goal_tilde (1, 2) (of the goal in the camera's ground
    frame), scale () = height_m, canonical_image (H~, W~, 3), lens_fold_deg () (0: the lens does not fold inside
    the image)."""

    def __init__(self, canonical: CanonicalCamera) -> None:
        super().__init__()
        self.size = (canonical.height, canonical.width)
        rays = _canonical_rays(canonical)
        for i, axis in enumerate("xyz"):  # three (P,) rows: per-pixel work stays one-dimensional
            self.register_buffer(f"ray_{axis}", rays[i].clone(), persistent=False)

    def forward(self, image: torch.Tensor, intrinsics: torch.Tensor, distortion: torch.Tensor,
                pitch_deg: torch.Tensor, height_m: torch.Tensor, roll_deg: torch.Tensor, yaw_deg: torch.Tensor,
                camera_xy: torch.Tensor, goal: torch.Tensor, fisheye: torch.Tensor):
        height = torch.ones((), dtype=torch.float32) * image.shape[0]
        width = torch.ones((), dtype=torch.float32) * image.shape[1]
        fx, fy, cx, cy = intrinsics[0], intrinsics[1], intrinsics[2], intrinsics[3]
        r = _level_from_camera(pitch_deg, roll_deg, yaw_deg)  # (3, 3) source -> canonical
        rx, ry, rz = self.ray_x, self.ray_y, self.ray_z  # (P,) each
        sx = r[0, 0] * rx + r[1, 0] * ry + r[2, 0] * rz  # R^T ray: canonical -> source camera
        sy = r[0, 1] * rx + r[1, 1] * ry + r[2, 1] * rz
        sz = r[0, 2] * rx + r[1, 2] * ry + r[2, 2] * rz
        usable = sz > BEHIND_EPS
        depth = torch.where(usable, sz, 1.0)
        xn, yn = sx / depth, sy / depth
        kb = distortion[:4]
        polynomial = torch.where(fisheye, torch.zeros_like(distortion), distortion)
        xd, yd = distort(xn, yn, polynomial)
        xf, yf, theta = fisheye_distort(xn, yn, kb)
        xd, yd = torch.where(fisheye, xf, xd), torch.where(fisheye, yf, yd)
        u, v = fx * xd + cx, fy * yd + cy
        fold = torch.where(fisheye, fold_angle(kb), standard_fold_angle(polynomial))  # () rad, at most pi/2
        usable = usable & (theta < fold)  # theta = atan r of the undistorted ray, either model
        # lens.fold_in_image: an image corner past the largest radius the model images (its radius at the fold)
        limit = torch.where(fisheye, theta_distorted(fold, kb),
                            radial_distorted_radius(torch.clamp(fold, max=math.pi / 2 - 1e-3), polynomial))
        corner_x, corner_y = torch.maximum(cx, width - 1 - cx) / fx, torch.maximum(cy, height - 1 - cy) / fy
        corner = torch.sqrt(corner_x * corner_x + corner_y * corner_y)  # lens.image_corner_radius
        folds = (fold < math.pi / 2) & (corner > limit)
        lens_fold_deg = torch.where(folds, fold * (180.0 / math.pi), torch.zeros_like(fold))
        valid = usable & (u >= 0) & (u <= width - 1) & (v >= 0) & (v <= height - 1)  # (P,)
        warped = torch.where(valid, _remap_linear(image, u, v, width, height), 0.0)  # (3, P)
        canonical = warped.to(torch.uint8).transpose(0, 1).reshape(1, *self.size, 3)  # (1, H~, W~, 3)
        goal = goal - camera_xy  # the camera's ground frame (geometry.to_camera_ground)
        r = torch.sqrt(goal[0] * goal[0] + goal[1] * goal[1])
        goal_tilde = torch.stack([r / height_m, torch.atan2(goal[1], goal[0])])[None]
        return canonical, valid.reshape(self.size), goal_tilde, height_m * 1.0, canonical[0], lens_fold_deg


class SamplerToWaypoints(nn.Module):
    """x_0 (B, N, 2) in diffusion space -> height-normalized waypoints, the manifest's normalization."""

    def __init__(self, norm: TrajectoryNormalization) -> None:
        super().__init__()
        self.increments = norm.representation == "increments"
        self.register_buffer("center", torch.tensor(norm.center, dtype=torch.float32), persistent=False)
        self.register_buffer("scale", torch.tensor(norm.scale, dtype=torch.float32), persistent=False)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        v = z * self.scale + self.center
        return torch.cumsum(v, dim=-2) if self.increments else v


def _h(a: torch.Tensor) -> torch.Tensor:
    """expm1(a) / a for a <= 0 (1 at 0, 0 at -inf) without Expm1 (not an ONNX op): a series where |a| < 0.1."""
    series = 1 + a * (1 / 2 + a * (1 / 6 + a * (1 / 24 + a * (1 / 120 + a / 720))))
    safe = torch.where(a < -0.1, a, -torch.ones_like(a))
    return torch.where(a < -0.1, (torch.exp(safe) - 1) / safe, series)


class Postprocess(nn.Module):
    """tau (B, N, 2) height-normalized in the camera's ground frame, q (B, N), scale (), goal (2,) m and
    previous_path (N, 2) m in the base frame, has_previous () bool, sor_mean/sor_std (1, 2), camera_xy (2,) ->
    the plan's metric outputs in the base frame (Supplementary S1.1, selected in the base frame)."""

    OUTPUTS = ("path", "selected", "candidates", "traversability", "scores", "s_goal", "s_disp", "s_temp",
               "reach_points", "reach_length", "sor_mean", "sor_std", "goal_beyond_horizon", "num_tied")

    def __init__(self, params: SelectionParams) -> None:
        super().__init__()
        self.p = params

    def forward(self, tau: torch.Tensor, q: torch.Tensor, scale: torch.Tensor, goal: torch.Tensor,
                previous_path: torch.Tensor, has_previous: torch.Tensor, sor_mean: torch.Tensor,
                sor_std: torch.Tensor, camera_xy: torch.Tensor):
        p = self.p
        pts = tau * scale + camera_xy  # (B, N, 2) metres in the base frame (geometry.from_camera_ground), where
        # S1 selects from the robot (p_0 = the origin), as Planner.plan does
        starts = torch.cat([torch.zeros_like(pts[:, :1]), pts[:, :-1]], dim=1)
        lengths = torch.linalg.vector_norm(pts - starts, dim=-1)  # (B, N) l_i
        positive = lengths > 0
        a = torch.where(positive, lengths * torch.log(q), torch.zeros_like(q))  # ln q_i^l_i
        log_r_all = torch.cumsum(a, dim=1)
        log_r = torch.cat([torch.zeros_like(a[:, :1]), log_r_all[:, :-1]], dim=1)
        reach = torch.exp(log_r) * lengths * _h(a)  # R_i d_i
        cum = torch.cumsum(lengths, dim=1)  # C_1..C_N
        length = torch.minimum(reach.sum(dim=1), cum[:, -1])  # L-hat (B,)
        point = self._point_at(pts, lengths, cum, length)  # p-bar (B, 2)
        distance = torch.linalg.vector_norm(point - goal, dim=-1)
        goal_norm = torch.linalg.vector_norm(goal)
        s_goal = torch.clamp((goal_norm - distance) / p.rho_goal_m, max=1.0)
        s_disp = torch.clamp(torch.linalg.vector_norm(point, dim=-1) / p.rho_disp_m, max=1.0)
        dphi = torch.atan2(pts[..., 1], pts[..., 0]) - torch.atan2(previous_path[:, 1], previous_path[:, 0])
        dphi = dphi - 2 * math.pi * torch.ceil((dphi - math.pi) / (2 * math.pi))
        s_temp = torch.clamp(1 - dphi.abs().mean(dim=1) / p.phi_temp_rad, 0.0, 1.0)
        s_temp = torch.where(has_previous, s_temp, torch.zeros_like(s_temp))
        scores = p.lambda_goal * s_goal + p.lambda_disp * s_disp + p.lambda_temp * s_temp
        index, tied = self._break_ties(scores, distance, log_r_all[:, -1])
        return (pts[index], index, pts, q, scores, s_goal, s_disp, s_temp, point, length,
                sor_mean[0] * scale + camera_xy, sor_std[0] * scale, goal_norm > p.rho_goal_m, tied)

    @staticmethod
    def _point_at(pts: torch.Tensor, lengths: torch.Tensor, cum: torch.Tensor, arc: torch.Tensor) -> torch.Tensor:
        """``selection._point_at_arc_length``: the point at arc length ``arc`` (B,) along p_0..p_N, (B, 2)."""
        cum_prev = torch.cat([torch.zeros_like(cum[:, :1]), cum[:, :-1]], dim=1)
        hit = (cum >= arc[:, None]) & (lengths > 0)
        found = hit.any(dim=1)
        k = torch.argmax(hit.to(torch.float32), dim=1, keepdim=True)  # (B, 1) first hit
        l_k = torch.gather(lengths, 1, k)[:, 0]
        safe = torch.where(found, l_k, torch.ones_like(l_k))
        alpha = torch.clamp((arc - torch.gather(cum_prev, 1, k)[:, 0]) / safe, 0.0, 1.0)
        alpha = torch.where(arc >= torch.gather(cum, 1, k)[:, 0], torch.ones_like(alpha), alpha)
        alpha = torch.where(found, alpha, torch.zeros_like(alpha))[:, None]
        nodes = torch.cat([torch.zeros_like(pts[:, :1]), pts], dim=1)  # (B, N+1, 2)
        a = torch.gather(nodes, 1, k[:, :, None].expand(-1, 1, 2))[:, 0]
        b = torch.gather(nodes, 1, (k + 1)[:, :, None].expand(-1, 1, 2))[:, 0]
        return (1 - alpha) * a + alpha * b

    @staticmethod
    def _break_ties(scores: torch.Tensor, distance: torch.Tensor, log_end: torch.Tensor):
        """``selection._break_ties`` in float32: (index () int64, tied () int64)."""
        tied = scores >= scores.max() - TIE_TOL
        closest = torch.where(tied, distance, torch.full_like(distance, float("inf")))
        tied_closest = tied & (closest <= closest.min() + TIE_TOL)
        safest = torch.where(tied_closest, log_end, torch.full_like(log_end, float("-inf")))
        chosen = tied_closest & (safest >= safest.max() - TIE_TOL)
        return torch.argmax(chosen.to(torch.float32)), tied.to(torch.int64).sum()
