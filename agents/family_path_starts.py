"""Starts for a family's path LM: sampled linkages placed on the waypoints by their principal frames.

A candidate is a shape of the family's sampler and a point q on link ``link`` (q ~ N(midpoint of the
link, 0.5^2 I), the distribution of ``ocon_env.family_path_env.random_problem``). Its curve, sampled at
:data:`N_CURVE` input angles, has a canonical frame (centroid, RMS radius, principal axes, the signs of
axes 1 and 2 from the third moments, as ``ocon_env.path.canonicalize``); the curve in that frame is the
candidate's **pose-free descriptor**. Against waypoints in their own canonical frame, a candidate is placed
by mapping its canonical frame onto theirs, in each of the four proper sign flips of the axes (N random
curve points' principal frame is near the curve's but their third-moment signs need not agree), and is
ranked by the RMS distance of the waypoints to the nearest of its curve samples. Its LM start is that
placement, with each waypoint's input angle the nearest sample's.

A traced family (Bricard: :func:`agents.family_path_lm.traced`) samples at ~0.1 s (line) to ~1 s (plane) a
shape (most geometric draws are rejected: rocking inputs), so its candidates' shapes are drawn from a pool
instead: the shapes of the family's default dataset (``ocon_env.family_data.default``: 1,569 line-symmetric,
220 plane-symmetric cranks, cached on disk), each traced once per process; the points q stay fresh draws.
"""

from __future__ import annotations

import functools

import numpy as np

from ocon_env import family_data
from ocon_env import path as P
from ocon_env.mechanisms import Mechanism
from ocon_env.placed import unground

from . import family_path_lm as L

N_CURVE = 64  # curve samples per candidate: 5.6 degrees of input apart, inside the LM's basin in the angles
_FLIPS = np.array([[1, 1, 1], [-1, -1, 1], [-1, 1, -1], [1, -1, -1]], dtype=np.float64)  # proper sign flips
_GRID = 2.0 * np.pi * np.arange(N_CURVE) / N_CURVE
ICP_ITERS = 6  # similarity ICP rounds of align (measured: the RMS distance stops falling after about 5)
_CHUNK = 512  # candidates per block in the ranking: (chunk, 4, N, 64) distances stay a few MB


def sample_candidates(m: Mechanism, rng, count: int, link: int) -> tuple[np.ndarray, np.ndarray]:
    """``count`` random (shape (count, k), q (count, 3)) of the family, q near the middle of link ``link`` (a
    traced family's shapes drawn from :func:`shape_pool` with replacement)."""
    if L.traced(m):
        pool = shape_pool(unground(m)[0].name)
        shapes = pool[rng.integers(0, len(pool), count)]
    else:
        shapes = m.sample(rng, count)
    mid = np.zeros((count, 3))
    mid[:, 0] = -0.5 * m.dh(shapes)[:, link - 1, 0]  # link j ends at (-a_j, 0, 0) in frame j
    return shapes, mid + rng.normal(0.0, 0.5, (count, 3))


@functools.lru_cache(maxsize=4)
def shape_pool(name: str) -> np.ndarray:
    """The shapes (K, k) of family ``name``'s default dataset, every split (module docstring)."""
    return np.array(family_data.default(name).shape, dtype=np.float64)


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
    distance, nearest sample (K, 4, N)), the principal-frame placement."""
    curve = desc["curve"]
    scores, nearest = [], []
    for lo in range(0, len(curve), _CHUNK):
        cf = curve[lo : lo + _CHUNK, None, :, :] * _FLIPS[None, :, None, :]  # (C, 4, G, 3)
        d2 = np.sum((w[None, None, :, None, :] - cf[:, :, None, :, :]) ** 2, -1)  # (C, 4, N, G)
        idx = np.argmin(d2, axis=-1)
        scores.append(np.sqrt(np.mean(np.take_along_axis(d2, idx[..., None], -1)[..., 0], -1)))
        nearest.append(idx)
    return np.concatenate(scores), np.concatenate(nearest)


def align(desc: dict, w: np.ndarray, pick: np.ndarray, flip: np.ndarray, iters: int = ICP_ITERS) -> dict:
    """Similarity ICP of candidates ``pick`` in flips ``flip`` onto canonical waypoints w (N, 3): each round
    pairs every waypoint with its nearest curve sample and fits (s, R, t) to the pairs in closed form
    (Umeyama), from the identity (the principal-frame placement). Returns ``s`` (M,), ``rot`` (M, 3, 3), ``t``
    (M, 3) (on the flipped canonical curve), ``score`` (M,) the RMS nearest-sample distance after it and
    ``nearest`` (M, N) the samples."""
    curve = desc["curve"][pick] * _FLIPS[flip][:, None, :]  # (M, G, 3)
    M = len(pick)
    s, rot, t = np.ones(M), np.broadcast_to(np.eye(3), (M, 3, 3)).copy(), np.zeros((M, 3))
    for it in range(iters + 1):
        placed = s[:, None, None] * np.einsum("mij,mgj->mgi", rot, curve) + t[:, None, :]
        d2 = np.sum((w[None, :, None, :] - placed[:, None, :, :]) ** 2, -1)  # (M, N, G)
        nearest = np.argmin(d2, axis=-1)
        score = np.sqrt(np.mean(np.take_along_axis(d2, nearest[..., None], -1)[..., 0], -1))
        if it == iters:
            break
        x = np.take_along_axis(curve, nearest[..., None], 1)  # (M, N, 3): the paired samples
        mx, my = x.mean(1), w.mean(0)
        xc, yc = x - mx[:, None, :], w - my
        u, sv, vt = np.linalg.svd(np.einsum("ni,mnj->mij", yc, xc) / len(w))
        sign = np.where(np.linalg.det(u @ vt) < 0.0, -1.0, 1.0)
        u[..., 2] *= sign[:, None]
        sv[:, 2] *= sign
        var = np.mean(np.sum(xc * xc, -1), -1)
        good = var > 1e-12  # all waypoints paired with one sample: keep the previous placement
        rot = np.where(good[:, None, None], u @ vt, rot)
        s = np.where(good, np.sum(sv, -1) / np.maximum(var, 1e-300), s)
        t = np.where(good[:, None], my - s[:, None] * np.einsum("mij,mj->mi", rot, mx), t)
    return dict(s=s, rot=rot, t=t, score=score, nearest=nearest)


def starts(m: Mechanism, shapes, qs, desc: dict, pick: np.ndarray, flip: np.ndarray, fitted: dict) -> np.ndarray:
    """LM rows (len(pick), k + 10 + N) in the waypoints' canonical frame for candidates ``pick`` in flips
    ``flip`` placed by :func:`align` (``fitted``), each waypoint's angle its nearest sample's."""
    axes, rho, cen = desc["axes"][pick], desc["rho"][pick], desc["centroid"][pick]
    # y = s_a R_a D A^T (p - centroid) / rho + t_a  (D the flip, A the principal axes)
    rot = fitted["rot"] @ (_FLIPS[flip][:, :, None] * np.swapaxes(axes, 1, 2))
    s = fitted["s"] / rho
    t = fitted["t"] - s[:, None] * np.einsum("kij,kj->ki", rot, cen)
    theta = _GRID[fitted["nearest"]]
    return np.concatenate([shapes[pick], np.log(s)[:, None], qs[pick], P.rotation_vector(rot), t, theta], axis=1)


__all__ = ["ICP_ITERS", "N_CURVE", "align", "descriptors", "rank", "sample_candidates", "shape_pool", "starts"]
