"""The one scale-free pose error of the motion task (DESIGN.md section 12), for everything that scores poses.

    error = sqrt(mean_i |p_i - q_i|^2) / L  +  sqrt(mean_i angle(R_i^T S_i)^2)

p_i, q_i the target's and the design's positions, R_i, S_i their rotations, angle in radians, and
L = sqrt(mean_i |p_i - centroid|^2) the target poses' RMS radius about their centroid (:func:`length_scale`):
a position error of 1e-9 L and a rotation error of 1e-9 rad weigh the same, whatever the user's units.
It lives here, below the design file, the motion environment and ``agents.motion`` that all read it.
"""

from __future__ import annotations

import numpy as np


def length_scale(poses: np.ndarray) -> float:
    """L: the RMS distance of the poses' positions from their centroid.

    Raises:
        ValueError: every position is the same point (L = 0: the pose error has no length scale).
    """
    p = np.asarray(poses)[:, :3, 3]
    scale = float(np.sqrt(((p - p.mean(0)) ** 2).sum(1).mean()))
    if not scale > 1e-12 * max(1.0, float(np.abs(p).max())):  # relative: the positions agree to round-off
        raise ValueError("the poses' positions all coincide: no length scale for the pose error")
    return scale


def rotation_angles(r1: np.ndarray, r2: np.ndarray) -> np.ndarray:
    """Angles (...,) in [0, pi] of the rotations r1^T r2: atan2 of the sine and cosine, exact near 0 (an
    arccos of the trace cannot read angles below about 1e-8)."""
    rel = np.swapaxes(r1, -1, -2) @ r2
    s = 0.5 * np.linalg.norm(
        np.stack(
            [rel[..., 2, 1] - rel[..., 1, 2], rel[..., 0, 2] - rel[..., 2, 0], rel[..., 1, 0] - rel[..., 0, 1]], -1
        ),
        axis=-1,
    )
    c = 0.5 * (np.trace(rel, axis1=-2, axis2=-1) - 1.0)
    return np.arctan2(s, c)


def pose_error(target: np.ndarray, design: np.ndarray, scale: float | None = None) -> float:
    """The module docstring's pose error of ``design`` poses (N, 4, 4) against ``target`` (N, 4, 4)."""
    scale = length_scale(target) if scale is None else scale
    pos = np.sqrt(((target[:, :3, 3] - design[:, :3, 3]) ** 2).sum(1).mean()) / scale
    rot = np.sqrt((rotation_angles(target[:, :3, :3], design[:, :3, :3]) ** 2).mean())
    return float(pos + rot)
