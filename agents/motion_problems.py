"""Generated motion problems: a random linkage (Bennett by default) placed at random, a body frame fixed on
its coupler link, and the body's poses at random input angles (optionally perturbed), with the truth.

:func:`make_problem` builds one problem through the family's own link frames; :func:`make_batch` draws B
Bennett problems from the same distribution at array speed through the least squares' chain
(:func:`agents.motion_lm.chain_poses`), for training the motion prior."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ocon_env import mechanisms
from ocon_env.placed import PlacedLinkage

from .motion_lm import N_FIXED, chain_poses, normalize
from .motion_poses import quat_to_matrix


@dataclass(frozen=True)
class MotionProblem:
    """Target poses (N, 4, 4) and the linkage, body frame and inputs that generated them (before noise)."""

    poses: np.ndarray
    design: PlacedLinkage
    frame: np.ndarray
    theta: np.ndarray
    noise: float


def random_rotation(rng: np.random.Generator, n: int | None = None) -> np.ndarray:
    """Uniform rotations: normalized Gaussian quaternions."""
    q = rng.normal(size=(4,) if n is None else (n, 4))
    return quat_to_matrix(q / np.linalg.norm(q, axis=-1, keepdims=True))


def make_problem(rng, n_poses: int, noise: float = 0.0, mechanism: str = "bennett") -> MotionProblem:
    """One problem: shape from the family's sampler (the body on its coupler link: Bennett's link 2), scale in [0.5, 5], rotation uniform, origin N(0, 3^2),
    body frame uniform rotation with origin N(0, scale^2) in the link's frame, inputs uniform on the circle.
    ``noise``: each pose's position moves by N(0, (noise L)^2) per axis (L the poses' RMS radius) and its
    rotation by a rotation vector N(0, noise^2) per axis."""
    rng = np.random.default_rng(rng)
    family = mechanisms.get(mechanism)
    x = family.sample(rng, 1)[0]
    scale = float(rng.uniform(0.5, 5.0))
    design = PlacedLinkage(
        family.name, x, scale, rotation=random_rotation(rng), translation=rng.normal(0.0, 3.0, 3),
        link=family.coupler_link,
    )  # fmt: skip
    frame = np.eye(4)
    frame[:3, :3], frame[:3, 3] = random_rotation(rng), rng.normal(0.0, scale, 3)
    theta = rng.uniform(0.0, 2.0 * math.pi, n_poses)
    poses = design.link_frames(theta)[:, design.link] @ frame
    if noise > 0.0:
        _perturb(rng, poses[None], noise)
    return MotionProblem(poses, design, frame, theta, float(noise))


def _perturb(rng: np.random.Generator, poses: np.ndarray, noise: float) -> None:
    """Noise on poses (B, N, 4, 4) in place (:func:`make_problem`'s rule, per problem's RMS radius)."""
    b, n = poses.shape[:2]
    pos = poses[..., :3, 3]
    rms = np.sqrt(((pos - pos.mean(1, keepdims=True)) ** 2).sum(-1).mean(-1))  # (B,)
    poses[..., :3, 3] += rng.normal(0.0, 1.0, (b, n, 3)) * (noise * rms)[:, None, None]
    v = rng.normal(0.0, noise, (b, n, 3))
    th = np.linalg.norm(v, axis=-1, keepdims=True)
    q = np.concatenate([np.cos(0.5 * th), np.sin(0.5 * th) * v / np.maximum(th, 1e-300)], -1)
    poses[..., :3, :3] = poses[..., :3, :3] @ quat_to_matrix(q)


def make_batch(rng, size: int, n_poses: int, noise: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """``size`` Bennett problems of :func:`make_problem`'s distribution, normalized
    (:func:`agents.motion_lm.normalize`: centroid 0, RMS radius 1): (poses (B, N, 4, 4), truth rows
    (B, 15 + N) in :mod:`agents.motion_lm`'s layout, reaching the poses before noise)."""
    from ocon_env.mechanisms.bennett import alpha23

    rng = np.random.default_rng(rng)
    x = mechanisms.get("bennett").sample(rng, size)  # (a12 / (a12 + a23), alpha12), Gate 1 passed
    scale = rng.uniform(0.5, 5.0, size)
    z = np.empty((size, N_FIXED + n_poses))
    z[:, 0], z[:, 1] = x[:, 1], alpha23(x[:, 0], x[:, 1])[0]
    z[:, 2] = scale * x[:, 0] / np.sin(x[:, 1])  # A = a12 scale = s sin(alpha): motion_lm.start_of's map
    z[:, 3:6], z[:, 6:9] = _rotation_vectors(rng, size), rng.normal(0.0, 3.0, (size, 3))
    z[:, 9:12], z[:, 12:15] = _rotation_vectors(rng, size), rng.normal(0.0, 1.0, (size, 3)) * scale[:, None]
    z[:, N_FIXED:] = rng.uniform(0.0, 2.0 * math.pi, (size, n_poses))
    poses = chain_poses(z)
    out = np.empty_like(poses)
    for b in range(size):  # to normalized units, the truth row with them
        out[b], centre, s = normalize(poses[b])
        z[b, 2] /= s
        z[b, 6:9] = (z[b, 6:9] - centre) / s
        z[b, 12:15] /= s
    if noise > 0.0:
        _perturb(rng, out, noise)
    return out, z


def _rotation_vectors(rng: np.random.Generator, n: int) -> np.ndarray:
    """Rotation vectors of uniform rotations (normalized Gaussian quaternions, as :func:`random_rotation`)."""
    q = rng.normal(size=(n, 4))
    q *= np.sign(q[:, :1]) / np.linalg.norm(q, axis=1, keepdims=True)  # w >= 0: angle in [0, pi]
    half = np.arccos(np.clip(q[:, 0], -1.0, 1.0))
    s = np.sin(half)
    return np.where(s[:, None] > 1e-12, q[:, 1:] * (2.0 * half / np.maximum(s, 1e-300))[:, None], 2.0 * q[:, 1:])


__all__ = ["MotionProblem", "make_batch", "make_problem", "random_rotation"]
