"""Numeric motion synthesis for any family of :mod:`ocon_env.mechanisms` (Goldberg 5R, Bricard, ...).

The same least squares as Bennett's (:mod:`agents.motion_lm`: normalized poses, position and rotation
residuals, central-difference Jacobian, the shared LM engine), over the family's own shape vector x, a
log scale, the base rotation (rotation vector) and origin, the body frame on link ``link`` (rotation
vector, origin) and each pose's input angle: k + 13 + N unknowns. Body pose, in normalized units::

    [R_b, t_b] @ S_s(F_link(x, theta)) @ [R_f, t_f]      (S_s: the frame's translation times e^log_s)

An infeasible shape scores inf (the step is rejected). Starts: the family's sampler for x, placement as
Bennett's random starts. The family supplies only its link frames, so this is what any new family gets.
"""

from __future__ import annotations

import math

import numpy as np

from ocon_env.mechanisms.base import Mechanism
from ocon_env.placed import PlacedLinkage

from .motion_lm import normalize, random_starts, rodrigues, solve_rows
from .motion_poses import pose_error

N_PLACE = 13  # log scale, base rotation (3) and origin (3), body rotation (3) and origin (3)


def family_poses(family: Mechanism, link: int):
    """``poses_fn(z) -> (M, N, 4, 4)`` for rows z (M, k + 13 + N) of ``family`` (module docstring)."""
    k = family.shape_space.size

    def poses(z: np.ndarray) -> np.ndarray:
        x, theta = z[:, :k], z[:, k + N_PLACE :]
        out = np.full((len(z), theta.shape[1], 4, 4), np.nan)
        ok = family.feasible(x)
        if not ok.any():
            return out
        try:
            f = family.link_frames(x[ok][:, None, :], theta[ok])[:, :, link]  # (m, N, 4, 4)
        except ValueError:  # some row's input is out of its linkage's reach (a turning point): row by row
            f = np.full((int(ok.sum()), theta.shape[1], 4, 4), np.nan)
            for j, i in enumerate(np.flatnonzero(ok)):
                try:
                    f[j] = family.link_frames(x[i], theta[i])[:, link]
                except ValueError:
                    ok[i] = False
            f = f[ok[np.flatnonzero(family.feasible(x))]]
        zk = z[ok]
        scale = np.exp(zk[:, k])[:, None, None]
        rb, tb = rodrigues(zk[:, k + 1 : k + 4]), zk[:, k + 4 : k + 7]
        rf, tf = rodrigues(zk[:, k + 7 : k + 10]), zk[:, k + 10 : k + 13]
        rot = f[..., :3, :3]
        p = scale * f[..., :3, 3] + np.einsum("mnij,mj->mni", rot, tf)
        res = np.empty((len(zk), theta.shape[1], 4, 4))
        res[..., :3, :3] = rb[:, None] @ rot @ rf[:, None]
        res[..., :3, 3] = np.einsum("mij,mnj->mni", rb, p) + tb[:, None]
        res[..., 3, :] = (0.0, 0.0, 0.0, 1.0)
        out[ok] = res
        return out

    return poses


def family_starts(family: Mechanism, rng: np.random.Generator, n_starts: int, n_poses: int) -> np.ndarray:
    """Random rows: x from the family's sampler, log scale in [log 0.5, log 2], placement and inputs random."""
    k = family.shape_space.size
    bennett_like = random_starts(rng, n_starts, n_poses)  # columns 3: base/body placement and the inputs
    z = np.empty((n_starts, k + N_PLACE + n_poses))
    z[:, :k] = family.sample(rng, n_starts)
    z[:, k] = rng.uniform(math.log(0.5), math.log(2.0), n_starts)
    z[:, k + 1 :] = bennett_like[:, 3:]
    return z


def solve_family(family: Mechanism, poses: np.ndarray, *, link: int, rng, n_starts: int, max_nfev: int):
    """LM from ``n_starts`` random starts; (candidates (error, placed, frame, theta) best first, nfev, nit, msg)."""
    rng = np.random.default_rng(rng)
    target, centre, scale = normalize(poses)
    fn = family_poses(family, link)
    state = solve_rows(target, family_starts(family, rng, n_starts, len(poses)), max_nfev, fn)
    fit = np.sqrt(2.0 * state.cost / len(poses))
    k = family.shape_space.size
    cands = []
    for i in np.argsort(fit)[:4]:
        if not np.isfinite(fit[i]):
            break
        z = state.z[i]
        frame = np.eye(4)
        frame[:3, :3], frame[:3, 3] = rodrigues(z[k + 7 : k + 10]), z[k + 10 : k + 13] * scale
        placed = PlacedLinkage(
            family.name, z[:k], math.exp(z[k]) * scale, rotation=rodrigues(z[k + 1 : k + 4]),
            translation=z[k + 4 : k + 7] * scale + centre, link=link,
        )  # fmt: skip
        theta = np.mod(z[k + N_PLACE :], 2.0 * math.pi)
        got = placed.link_frames(theta)[:, link] @ frame
        cands.append((pose_error(poses, got), placed, frame, theta))
    if not cands:
        raise ValueError(f"{family.name} lm: no start reached a feasible shape")
    best = int(np.argmin(fit))
    return cands, int(state.nfev.sum()), int(state.nit[best]), f"{family.name} lm: best of {n_starts} random starts"


__all__ = ["family_poses", "family_starts", "solve_family"]
