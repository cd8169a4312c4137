"""Generated motion problems: a random linkage (Bennett by default) placed at random, a body frame fixed on
its coupler link, and the body's poses at random input angles (optionally perturbed), with the truth."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ocon_env import mechanisms
from ocon_env.placed import PlacedLinkage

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
        rms = float(np.sqrt(((poses[:, :3, 3] - poses[:, :3, 3].mean(0)) ** 2).sum(1).mean()))
        poses[:, :3, 3] += rng.normal(0.0, noise * rms, (n_poses, 3))
        v = rng.normal(0.0, noise, (n_poses, 3))
        th = np.linalg.norm(v, axis=1, keepdims=True)
        q = np.concatenate([np.cos(0.5 * th), np.sin(0.5 * th) * v / np.maximum(th, 1e-300)], 1)
        poses[:, :3, :3] = poses[:, :3, :3] @ quat_to_matrix(q)
    return MotionProblem(poses, design, frame, theta, float(noise))


__all__ = ["MotionProblem", "make_problem", "random_rotation"]
