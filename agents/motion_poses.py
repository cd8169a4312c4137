"""Poses of a rigid body for motion synthesis: reading them, and the one scale-free pose error.

A pose is the body's frame in the user's world, a 4 x 4 homogeneous matrix ``[[R, p], [0, 1]]``, or a row
``(x, y, z, qw, qx, qy, qz)`` (position and unit quaternion, scalar first). :func:`as_poses` turns either
into (N, 4, 4) and refuses what is not a rigid pose.

**Pose error** (:func:`pose_error`, defined in :mod:`ocon_env.pose_error`), the number every motion method reports and ``success`` reads::

    error = sqrt(mean_i |p_i - q_i|^2) / L  +  sqrt(mean_i angle(R_i^T S_i)^2)

p_i, q_i the target's and the design's positions, R_i, S_i their rotations, angle in radians, and
L = sqrt(mean_i |p_i - centroid|^2) the poses' RMS radius about their centroid (:func:`length_scale`):
a position error of 1e-9 L and a rotation error of 1e-9 rad weigh the same, whatever the user's units.
A problem is solved at error <= :data:`agents.result.SUCCESS_FIT` (1e-9).
"""

from __future__ import annotations

import numpy as np

from ocon_env._checks import as_finite
from ocon_env.pose_error import length_scale, pose_error, rotation_angles  # the one definition

RIGID_TOL = 1e-9
"""|R^T R - I|, |det R - 1|, the bottom row's and |quaternion| - 1's deviation allowed in a pose: a pose off
by more carries an orientation ambiguity above the 1e-9 success threshold, so it cannot be met exactly."""

MIN_POSES = 3


def as_poses(poses) -> np.ndarray:
    """(N, 4, 4) rigid poses from (N, 4, 4) matrices or (N, 7) rows ``x, y, z, qw, qx, qy, qz``.

    Raises:
        ValueError: fewer than 3 poses, another shape, a non-finite value, a matrix whose rotation is not
            orthonormal with det +1 or whose bottom row is not (0, 0, 0, 1), a quaternion not of unit norm
            (each within :data:`RIGID_TOL`).
    """
    a = as_finite("poses", poses)
    if a.ndim == 2 and a.shape[1] == 7:
        q = a[:, 3:]
        norm = np.linalg.norm(q, axis=1)
        bad = np.flatnonzero(np.abs(norm - 1.0) > RIGID_TOL)
        if bad.size:
            raise ValueError(
                f"poses rows must hold unit quaternions (qw, qx, qy, qz); row {int(bad[0])} has norm "
                f"{norm[bad[0]]:.12g} (allowed |norm - 1| <= {RIGID_TOL:g}: normalize it first)"
            )
        out = np.zeros((len(a), 4, 4))
        out[:, :3, :3] = quat_to_matrix(q)
        out[:, :3, 3], out[:, 3, 3] = a[:, :3], 1.0
    elif a.ndim == 3 and a.shape[1:] == (4, 4):
        out = a.copy()
        bottom = np.abs(out[:, 3, :] - (0.0, 0.0, 0.0, 1.0)).max(axis=1)
        r = out[:, :3, :3]
        ortho = np.abs(np.swapaxes(r, 1, 2) @ r - np.eye(3)).max(axis=(1, 2))
        det = np.linalg.det(r)
        for name, err in (("bottom row (0, 0, 0, 1)", bottom), ("orthonormal rotation", ortho)):
            bad = np.flatnonzero(err > RIGID_TOL)
            if bad.size:
                raise ValueError(
                    f"poses must be rigid: pose {int(bad[0])} breaks its {name} by {err[bad[0]]:.3g} "
                    f"(allowed {RIGID_TOL:g})"
                )
        bad = np.flatnonzero(np.abs(det - 1.0) > RIGID_TOL)
        if bad.size:
            raise ValueError(f"poses must be proper rigid motions: pose {int(bad[0])} has det R = {det[bad[0]]:.6g}")
    else:
        raise ValueError(f"poses must have shape (N, 4, 4) or (N, 7) (x, y, z, qw, qx, qy, qz), got {a.shape}")
    if len(out) < MIN_POSES:
        raise ValueError(f"motion synthesis needs at least {MIN_POSES} poses, got {len(out)}")
    return out


def quat_to_matrix(q) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of unit quaternions (..., 4), scalar first."""
    q = np.asarray(q, dtype=np.float64)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


__all__ = ["MIN_POSES", "RIGID_TOL", "as_poses", "length_scale", "pose_error", "quat_to_matrix", "rotation_angles"]
