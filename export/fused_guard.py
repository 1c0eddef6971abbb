"""``planner.onnx``'s own input check: every bound ``runtime.Camera`` checks, applied inside the graph, so a caller
in any language that feeds it directly gets an honest answer instead of a NaN path or a Gather error.

``InputGuard`` takes the fused inputs and returns them sanitized plus ``inputs_ok`` () bool and ``input_errors``
() int32, a bitmask whose bit i says check ``INPUT_CHECKS[i]`` failed (the manifest's ``fused.input_checks``
lists them, ``fused.input_bounds`` the numbers). When any check fails, the whole camera is replaced by a safe
one (90 deg pinhole, level, 1 m up, at the origin), the goal by (1, 0) and non-finite noise and previous-path
entries by 0, so every value the graph computes stays finite; ``PathGate`` then zeroes ``path`` (the robot stays
put) and a caller must read ``inputs_ok`` before using any output. Bounds are the runtime's
(``canonnav.runtime.camera.input_bounds``): the same numbers, the same pass or fail.
"""

from __future__ import annotations

import math

import torch
from torch import nn

__all__ = ["INPUT_CHECKS", "InputGuard", "PathGate"]

INPUT_CHECKS = ("focal", "fov", "principal_point", "distortion", "fisheye_distortion", "pitch_deg", "height_m",
                "roll_deg", "yaw_deg", "camera_xy", "goal", "noise", "previous_path")
"""What bit i of ``input_errors`` means: fx or fy non-finite or outside focal_px; the field of view across the
image outside fov_deg (fisheye_fov_deg for a fisheye); cx or cy farther than principal_offset_of_size x the size
from the centre; a non-finite distortion entry; a fisheye with a nonzero distortion[4:]; |pitch_deg|, height_m,
|roll_deg|, |yaw_deg| outside their bounds; camera_xy beyond abs_offset_m_at_most; a non-finite goal, noise or
(with has_previous) previous path."""


def _finite(x: torch.Tensor) -> torch.Tensor:
    return torch.isfinite(x).all()


class InputGuard(nn.Module):
    """(image, intrinsics (4,), distortion (D,), pitch_deg, height_m, roll_deg, yaw_deg, camera_xy (2,), goal (2,),
    fisheye, noise (T, B, N, 2), previous_path (N, 2), has_previous) -> the same, sanitized, then inputs_ok,
    input_errors."""

    def __init__(self, bounds: dict) -> None:
        super().__init__()
        self.focal = tuple(float(v) for v in bounds["focal_px"])
        self.fov = tuple(math.radians(float(v)) for v in bounds["fov_deg"])
        self.fisheye_fov = tuple(math.radians(float(v)) for v in bounds["fisheye_fov_deg"])
        self.principal = float(bounds["principal_offset_of_size"])
        self.height = tuple(float(v) for v in bounds["height_m"])
        self.pitch, self.roll = float(bounds["abs_pitch_deg_below"]), float(bounds["abs_roll_deg_below"])
        self.yaw, self.offset = float(bounds["abs_yaw_deg_at_most"]), float(bounds["abs_offset_m_at_most"])
        self.fisheye_k = int(bounds["fisheye_coefficients"])

    def _lens_checks(self, intrinsics, distortion, fisheye, width, height):
        fx, fy, cx, cy = intrinsics[0], intrinsics[1], intrinsics[2], intrinsics[3]
        focal = _finite(intrinsics) & (fx >= self.focal[0]) & (fx <= self.focal[1]) & (fy >= self.focal[0]) \
            & (fy <= self.focal[1])
        safe_fx, safe_fy = torch.where(focal, fx, 1.0), torch.where(focal, fy, 1.0)
        pin_x, pin_y = 2.0 * torch.atan(width / (2.0 * safe_fx)), 2.0 * torch.atan(height / (2.0 * safe_fy))
        fish_x, fish_y = width / safe_fx, height / safe_fy
        pin_ok = (pin_x >= self.fov[0]) & (pin_x <= self.fov[1]) & (pin_y >= self.fov[0]) & (pin_y <= self.fov[1])
        fish_ok = (fish_x >= self.fisheye_fov[0]) & (fish_x <= self.fisheye_fov[1]) \
            & (fish_y >= self.fisheye_fov[0]) & (fish_y <= self.fisheye_fov[1])
        fov = focal & ((fisheye & fish_ok) | (~fisheye & pin_ok))
        principal = (torch.abs(cx - (width - 1.0) / 2.0) <= self.principal * width) \
            & (torch.abs(cy - (height - 1.0) / 2.0) <= self.principal * height)
        dist = _finite(distortion)
        fisheye_dist = ~fisheye | (torch.abs(distortion[self.fisheye_k:]).sum() == 0.0)
        return [focal, fov, principal, dist, fisheye_dist]

    def forward(self, image, intrinsics, distortion, pitch_deg, height_m, roll_deg, yaw_deg, camera_xy, goal,
                fisheye, noise, previous_path, has_previous):
        height = torch.ones((), dtype=torch.float32) * image.shape[0]
        width = torch.ones((), dtype=torch.float32) * image.shape[1]
        checks = self._lens_checks(intrinsics, distortion, fisheye, width, height) + [
            torch.abs(pitch_deg) < self.pitch, (height_m >= self.height[0]) & (height_m <= self.height[1]),
            torch.abs(roll_deg) < self.roll, torch.abs(yaw_deg) <= self.yaw,
            _finite(camera_xy) & (torch.abs(camera_xy) <= self.offset).all(), _finite(goal), _finite(noise),
            ~has_previous | _finite(previous_path)]
        errors = torch.zeros((), dtype=torch.int32)
        for i, ok in enumerate(checks):  # NaN fails every comparison above: a NaN input is never in bounds
            errors = errors + torch.where(ok, 0, 1 << i).to(torch.int32)
        ok = errors == 0
        safe = torch.stack([width / 2.0, width / 2.0, (width - 1.0) / 2.0, (height - 1.0) / 2.0])
        zero = torch.zeros((), dtype=torch.float32)
        return (torch.where(ok, intrinsics, safe), torch.where(ok, distortion, 0.0),
                torch.where(ok, pitch_deg, zero), torch.where(ok, height_m, zero + 1.0),
                torch.where(ok, roll_deg, zero), torch.where(ok, yaw_deg, zero), torch.where(ok, camera_xy, 0.0),
                torch.where(ok, goal, torch.tensor([1.0, 0.0])), fisheye & ok,  # bools: logical ops, not Where
                torch.where(torch.isfinite(noise), noise, 0.0),
                torch.where(torch.isfinite(previous_path), previous_path, 0.0), ok, errors)


class PathGate(nn.Module):
    """path (N, 2), inputs_ok () -> the path, or zeros when the inputs were out of bounds."""

    def forward(self, path: torch.Tensor, ok: torch.Tensor) -> torch.Tensor:
        return torch.where(ok, path, 0.0)
