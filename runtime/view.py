"""How much the camera saw: the fraction of the canonical view it covers, whether the goal's bearing is inside what
it saw, and the warning (or refusal) when a plan rests on too little.

A plan is only as good as the view it was made from. A camera yawed 90 deg, a fisheye whose polynomial folds, a
1x1 image or a narrow lens pitched at the floor leaves most of the canonical image black (``canonical_valid``
False), and the network still returns a confident-looking path. Every plan therefore carries
``view_fraction`` (seen pixels / all canonical pixels) and ``goal_in_view`` (the goal's bearing from the camera
falls on a canonical column the camera saw); below the model's ``view.warn_below_fraction`` (manifest) or with
the goal out of view the planner warns (``ViewWarning``), and a deployment may refuse plans below its own
``min_view_fraction`` (``InputError`` naming ``camera``). A lens whose calibrated model folds back inside the
image (``lens.fold_in_image``) is warned about too: the pixels past its fold are left out.

For scale (the embedded default's 336x256 canonical camera, 90 deg across): an 80 deg camera pitched 12 deg
sees 0.63 of it, a 90 deg one 0.78, a 60 deg one 0.36, a level 45 deg one 0.17, a 45 deg one pitched 35 deg
down 0.14, a 90 deg camera yawed 90 deg 0.015.
"""

from __future__ import annotations

import math

import numpy as np

from .canonicalize import CanonicalCamera
from .errors import InputError

__all__ = ["ViewWarning", "check_min_view_fraction", "goal_in_view", "refusal_message", "view_fraction",
           "view_warning"]


class ViewWarning(UserWarning):
    """The plan rests on little of the canonical view, or its goal lies outside what the camera saw."""


def view_fraction(valid: np.ndarray) -> float:
    """(H~, W~) bool canonical validity mask -> the fraction of canonical pixels the source camera saw, in [0, 1]."""
    return float(np.count_nonzero(valid)) / max(valid.size, 1)


def goal_in_view(goal_ground: np.ndarray, valid: np.ndarray, canonical: CanonicalCamera) -> bool:
    """Whether the goal's bearing falls on a canonical column the camera saw.

    Args:
        goal_ground: (2,) the goal in the camera's ground frame (x forward, y left, metres); the canonical view
            looks along +x, level (canonicalization rotates the mount away).
        valid: (H~, W~) bool, the pixels the camera saw.
    """
    x, y = float(goal_ground[0]), float(goal_ground[1])
    if not x > 0.0:  # beside or behind the camera: no canonical column looks there
        return False
    u = canonical.cx - canonical.fx * (y / x)  # image u grows to the right, y to the left
    column = int(math.floor(u + 0.5))
    return 0 <= column < valid.shape[1] and bool(valid[:, column].any())


def view_warning(fraction: float, in_view: bool, warn_below: float | None,
                 lens_fold_deg: float | None = None) -> str | None:
    """The warning text for a plan, or None: too little seen (below ``warn_below``), the goal out of view, or a
    lens model that folds back inside the image (``lens_fold_deg``: its fold angle, ``lens.fold_in_image``)."""
    parts = []
    if lens_fold_deg is not None:
        parts.append(f"the lens calibration folds back {lens_fold_deg:.1f} deg off the optical axis, inside the "
                     "image: the pixels past the fold are left out of the canonical view (calibrate with a model "
                     "that covers the whole image: more coefficients, rational_polynomial, or fisheye)")
    if warn_below is not None and fraction < warn_below:
        parts.append(f"the camera sees {100 * fraction:.1f} % of the canonical view (below the model's "
                     f"{100 * warn_below:g} %): check pitch, roll and yaw, the lens model and the image size")
    if not in_view:
        parts.append("the goal lies outside what the camera sees (behind, beside, or past the edge of its view): "
                     "the plan is a guess in that direction")
    return "; ".join(parts) or None


def refusal_message(fraction: float, min_fraction: float) -> str:
    """Why a plan is refused below a deployment's ``min_view_fraction`` (InputError naming ``camera``)."""
    return (f"the camera sees {100 * fraction:.1f} % of the canonical view, below this deployment's "
            f"min_view_fraction {100 * min_fraction:g} %: check pitch, roll and yaw, the lens model and the image size")


def check_min_view_fraction(value: object) -> float:
    """A deployment's refusal threshold in [0, 1) (0: never refuse); InputError naming ``min_view_fraction``."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not 0.0 <= float(value) < 1.0:
        raise InputError("min_view_fraction", f"min_view_fraction must be a number in [0, 1), got {value!r}")
    return float(value)
