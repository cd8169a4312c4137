"""Starts for a family's path LM: sampled linkages placed on the waypoints by their principal frames.

A candidate is a shape of the family's sampler and a point q on link ``link`` (q ~ N(midpoint of the
link, 0.5^2 I), the distribution of ``ocon_env.family_env.random_problem``). Its curve, sampled at
:data:`N_CURVE` input angles, has a canonical frame (centroid, RMS radius, principal axes, the signs of
axes 1 and 2 from the third moments, as ``ocon_env.path.canonicalize``); the curve in that frame is the
candidate's **pose-free descriptor**. Against waypoints in their own canonical frame, a candidate is placed
by mapping its canonical frame onto theirs, in each of the four proper sign flips of the axes (N random
curve points' principal frame is near the curve's but their third-moment signs need not agree), and is
ranked by the RMS distance of the waypoints to the nearest of its curve samples. Its LM start is that
placement, with each waypoint's input angle the nearest sample's.
"""

from __future__ import annotations

import numpy as np

from ocon_env import path as P
from ocon_env.mechanisms import Mechanism

N_CURVE = 64  # curve samples per candidate: 5.6 degrees of input apart, inside the LM's basin in the angles
_FLIPS = np.array([[1, 1, 1], [-1, -1, 1], [-1, 1, -1], [1, -1, -1]], dtype=np.float64)  # proper sign flips
_GRID = 2.0 * np.pi * np.arange(N_CURVE) / N_CURVE
_CHUNK = 512  # candidates per block in the ranking: (chunk, 4, N, 64) distances stay a few MB


def sample_candidates(m: Mechanism, rng, count: int, link: int) -> tuple[np.ndarray, np.ndarray]:
    """``count`` random (shape (count, k), q (count, 3)) of the family, q near the middle of link ``link``."""
    shapes = m.sample(rng, count)
    mid = np.zeros((count, 3))
    mid[:, 0] = -0.5 * m.dh(shapes)[:, link - 1, 0]  # link j ends at (-a_j, 0, 0) in frame j
    return shapes, mid + rng.normal(0.0, 0.5, (count, 3))


def descriptors(m: Mechanism, shapes, qs, link: int) -> dict:
    """Each candidate's curve in its canonical frame: ``curve`` (K, G, 3), and ``centroid`` (K, 3), ``rho``
    (K,), ``axes`` (K, 3, 3) (columns) of that frame in the family's frame 0."""
    f = m.link_frames(shapes[:, None, :], _GRID[None, :])[..., link, :3, :]  # (K, G, 3, 4)
    curve = np.einsum("kgij,kj->kgi", f[..., :3], qs) + f[..., 3]
    centroid = curve.mean(axis=1)
    c = curve - centroid[:, None, :]
    rho = np.sqrt(np.mean(np.sum(c * c, -1), -1))
    _, vec = np.linalg.eigh(np.einsum("kgi,kgj->kij", c, c))
    axes = vec[..., ::-1]  # decreasing variance
    third = np.sum(np.einsum("kgi,kij->kgj", c, axes) ** 3, axis=1)  # (K, 3)
    sign = np.where(third[:, :2] < 0.0, -1.0, 1.0)
    axes[..., 0] *= sign[:, 0, None]
    axes[..., 1] *= sign[:, 1, None]
    axes[..., 2] = np.cross(axes[..., 0], axes[..., 1])
    rho = np.maximum(rho, 1e-300)
    return dict(curve=np.einsum("kgi,kij->kgj", c, axes) / rho[:, None, None], centroid=centroid, rho=rho, axes=axes)


def rank(desc: dict, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every candidate x flip against canonical waypoints w (N, 3): (score (K, 4) the RMS nearest-sample
    distance, nearest sample (K, 4, N))."""
    curve = desc["curve"]
    scores, nearest = [], []
    for lo in range(0, len(curve), _CHUNK):
        cf = curve[lo : lo + _CHUNK, None, :, :] * _FLIPS[None, :, None, :]  # (C, 4, G, 3)
        d2 = np.sum((w[None, None, :, None, :] - cf[:, :, None, :, :]) ** 2, -1)  # (C, 4, N, G)
        idx = np.argmin(d2, axis=-1)
        scores.append(np.sqrt(np.mean(np.take_along_axis(d2, idx[..., None], -1)[..., 0], -1)))
        nearest.append(idx)
    return np.concatenate(scores), np.concatenate(nearest)


def starts(m: Mechanism, shapes, qs, desc: dict, pick: np.ndarray, flip: np.ndarray, nearest: np.ndarray) -> np.ndarray:
    """LM rows (len(pick), k + 10 + N) in the waypoints' canonical frame for candidates ``pick`` in flips
    ``flip``, each waypoint's angle the nearest sample's (``nearest`` (K, 4, N) of :func:`rank`)."""
    axes, rho, cen = desc["axes"][pick], desc["rho"][pick], desc["centroid"][pick]
    rot = _FLIPS[flip][:, :, None] * np.swapaxes(axes, 1, 2)  # D A^T: frame 0 -> the waypoints' frame
    s = 1.0 / rho
    t = -s[:, None] * np.einsum("kij,kj->ki", rot, cen)
    theta = _GRID[nearest[pick, flip]]
    return np.concatenate(
        [shapes[pick], np.log(s)[:, None], qs[pick], P.rotation_vector(rot), t, theta], axis=1
    )


__all__ = ["N_CURVE", "descriptors", "rank", "sample_candidates", "starts"]
