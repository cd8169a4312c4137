"""From a 360-frame trajectory to the paper's 64-frame target and 7-d waypoint features.

Shared by the dataset pipeline and the environment so both see exactly the same indices.

* 64 frames: ``np.round(np.arange(64) * 360 / 64)``; numpy rounds the eight halves to even
  (22, 68, 112, ...), pinned here because other roundings shift those frames (DESIGN.md section 3).
* waypoints: ``n_in`` equally spaced of the 64, ``round(i * 64 / n_in)`` (0, 21, 43 for n_in = 3).
* velocity: central difference on the periodic 64-frame trajectory, per frame step
  (``(p[i+1] - p[i-1]) / 2``), so velocities share the positions' units.
* feature x_i = (p_i, v_i, r_i), r_i = |v_i| / max_j |v_j| over the waypoints.
"""

from __future__ import annotations

import numpy as np

from ._checks import last_dim, positive_int

N_FRAMES = 360
N_TRAJ = 64
N_IN = 3


def traj_frame_indices(n_frames: int = N_FRAMES, n_traj: int = N_TRAJ) -> np.ndarray:
    """Indices into the ``n_frames`` solve of the ``n_traj`` kept frames."""
    return np.round(np.arange(n_traj) * n_frames / n_traj).astype(int) % n_frames


def waypoint_indices(n_in: int = N_IN, n_traj: int = N_TRAJ) -> np.ndarray:
    """Indices into the ``n_traj`` trajectory of the ``n_in`` waypoints (0, 21, 43 for 3 of 64)."""
    n_in = positive_int("n_in", n_in, minimum=1)
    return np.round(np.arange(n_in) * n_traj / n_in).astype(int) % n_traj


def waypoint_angles(n_in: int = N_IN, n_frames: int = N_FRAMES, n_traj: int = N_TRAJ) -> np.ndarray:
    """Driving angles theta1 (radians, phase 0) at which the waypoints are taken."""
    frames = traj_frame_indices(n_frames, n_traj)[waypoint_indices(n_in, n_traj)]
    return 2.0 * np.pi * frames / n_frames


def periodic_velocity(traj: np.ndarray) -> np.ndarray:
    """Central difference along the frame axis (-2) of a closed trajectory (..., F, 3)."""
    return 0.5 * (np.roll(traj, -1, axis=-2) - np.roll(traj, 1, axis=-2))


def speed_ratio(vel: np.ndarray) -> np.ndarray:
    """r_i = |v_i| / max_j |v_j| over the waypoint axis (-2); (..., N) in [0, 1]."""
    speed = np.linalg.norm(vel, axis=-1)
    top = speed.max(axis=-1, keepdims=True)
    return np.divide(speed, top, out=np.zeros_like(speed), where=top > 0)


def waypoint_features(traj: np.ndarray, vel: np.ndarray, n_in: int = N_IN) -> np.ndarray:
    """The 7-d features (..., n_in, 7) of ``n_in`` waypoints taken from a 64-frame trajectory."""
    last_dim("traj", traj, 3)
    idx = waypoint_indices(n_in, traj.shape[-2])
    p, v = traj[..., idx, :], vel[..., idx, :]
    return np.concatenate([p, v, speed_ratio(v)[..., None]], axis=-1)
