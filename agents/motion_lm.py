"""Least-squares motion synthesis of a Bennett linkage on the shared LM engine (:mod:`agents.lm_engine`).

Unknowns per start (15 + N): the Bennett shape as a general chain, links (A, alpha), (B, beta), (A, alpha),
(B, beta) with A = s sin(alpha), B = s sin(beta) (every (alpha, beta, s) is a mobile Bennett linkage, so the
search has no infeasible region; s may be negative), the base rotation (rotation vector) and origin, the body
frame on link 2 (rotation vector, origin) and each pose's input angle. The poses are first centred on their
centroid and divided by their RMS radius L, so every unknown is of order one. Residuals per pose: the
position error (3) and the rotation error (R - R_t) / sqrt(2) (9, of norm 2 sin(angle / 2): radians near
a fit). The Jacobian is by central differences (step 6e-6, the cube root of the double epsilon: truncation
and round-off errors both ~1e-11 relative, so Gauss-Newton still contracts the residual by ~1e-10 a step).
The end design is handed to :func:`agents.motion_bennett.bennett_designs`, which names it in the project's
Bennett convention.
"""

from __future__ import annotations

import math

import numpy as np

from ocon_env.mechanisms.base import dh_transform

from . import lm_engine
from .motion_bennett import BODY_LINK, bennett_designs, chain_lines
from .motion_poses import length_scale

FD_STEP = 6e-6  # central differences: cube root of machine epsilon (module docstring)
FIT_STOP = 1e-13  # a row stops there: four orders below the 1e-9 success threshold
FTOL = 1e-12  # noisy poses: a row whose cost falls by less than this fraction a step is at its minimum
STALL_WINDOW = 20  # a start whose fit has not halved in 20 iterations is crawling (lm_engine.FitStalls)
N_FIXED = 15  # alpha, beta, s, base rotation (3) and origin (3), body rotation (3) and origin (3)


def rodrigues(r: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of rotation vectors (..., 3) (exact series below 1e-8 rad)."""
    th = np.linalg.norm(r, axis=-1)
    small = th < 1e-8
    safe = np.where(small, 1.0, th)
    a = np.where(small, 1.0 - th**2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - th**2 / 24.0, (1.0 - np.cos(safe)) / safe**2)
    x, y, z = np.moveaxis(r, -1, 0)
    zero = np.zeros_like(x)
    k = np.stack([np.stack([zero, -z, y], -1), np.stack([z, zero, -x], -1), np.stack([-y, x, zero], -1)], -2)
    return np.eye(3) + a[..., None, None] * k + b[..., None, None] * (k @ k)


def _log(r: np.ndarray) -> np.ndarray:
    """A rotation vector (3,) of a rotation matrix (away from a half-turn, where the start's value is moot)."""
    c = float(np.clip(0.5 * (np.trace(r) - 1.0), -1.0, 1.0))
    v = 0.5 * np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    th = math.atan2(float(np.linalg.norm(v)), c)
    n = np.linalg.norm(v)
    return v * (th / n) if n > 1e-300 else np.zeros(3)


def chain_poses(z: np.ndarray) -> np.ndarray:
    """Body poses (M, N, 4, 4) of parameter rows z (M, 15 + N) (module docstring), normalized units."""
    al, be, s = z[:, 0:1], z[:, 1:2], z[:, 2:3]
    theta = z[:, N_FIXED:]
    t2 = 2.0 * np.arctan2(np.sin(0.5 * (be + al)) * np.cos(0.5 * theta), np.sin(0.5 * (be - al)) * np.sin(0.5 * theta))
    f = dh_transform(theta, s * np.sin(al), al) @ dh_transform(t2, s * np.sin(be), be)  # (M, N, 4, 4)
    base = np.zeros((len(z), 4, 4))
    base[:, :3, :3], base[:, :3, 3], base[:, 3, 3] = rodrigues(z[:, 3:6]), z[:, 6:9], 1.0
    body = np.zeros((len(z), 4, 4))
    body[:, :3, :3], body[:, :3, 3], body[:, 3, 3] = rodrigues(z[:, 9:12]), z[:, 12:15], 1.0
    return base[:, None] @ f @ body[:, None]


def pose_residual(p: np.ndarray, target: np.ndarray) -> np.ndarray:
    """(M, 12 N) of poses p (M, N, 4, 4): per pose the position error (3) and (R - R_t) / sqrt(2) (9):
    |R - R_t|_F / sqrt(2) = 2 sin(angle / 2), zero only at angle 0 (vee(R_t^T R - R^T R_t) / 2 also
    vanishes at a half-turn, where LM from random starts does stop)."""
    dp = p[..., :3, 3] - target[:, :3, 3]
    dr = (p[..., :3, :3] - target[:, :3, :3]).reshape(len(p), len(target), 9) / math.sqrt(2.0)
    return np.concatenate([dp, dr], -1).reshape(len(p), -1)


def _residual(z: np.ndarray, target: np.ndarray) -> np.ndarray:
    return pose_residual(chain_poses(z), target)


class MotionResiduals:
    """The engine's :class:`agents.lm_engine.Residuals` for one problem's normalized target poses (N, 4, 4).

    ``poses_fn(z) -> (M, N, 4, 4)`` maps parameter rows to body poses (default: this module's Bennett
    chain, :func:`chain_poses`); a row whose poses are not finite (an infeasible shape) costs inf."""

    def __init__(self, target: np.ndarray, poses_fn=None):
        self.target = target
        self.n = len(target)
        self.poses_fn = chain_poses if poses_fn is None else poses_fn

    def evaluate(self, rows, z):
        n = z.shape[1]
        zz = np.repeat(z[:, None, :], 2 * n + 1, axis=1)  # (M, 2n + 1, n): the row, then +h and -h per column
        idx = np.arange(n)
        zz[:, 1 + 2 * idx, idx] += FD_STEP
        zz[:, 2 + 2 * idx, idx] -= FD_STEP
        with np.errstate(invalid="ignore"):
            rr = pose_residual(self.poses_fn(zz.reshape(-1, n)), self.target).reshape(len(z), 2 * n + 1, -1)
        r = rr[:, 0]
        jac = np.swapaxes((rr[:, 1::2] - rr[:, 2::2]) / (2.0 * FD_STEP), 1, 2)  # (M, 12N, n)
        cost = 0.5 * (r * r).sum(1)
        bad = ~np.isfinite(cost) | ~np.all(np.isfinite(jac), axis=(1, 2))
        cost[bad] = np.inf
        jac[bad], r[bad] = 0.0, 0.0
        return cost, jac, r

    def fit(self, cost):
        return np.sqrt(2.0 * cost / self.n)  # RMS over poses of the per-pose residual norm


def normalize(poses: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Poses centred on their positions' centroid and divided by their RMS radius: (poses, centroid, L)."""
    centre, scale = poses[:, :3, 3].mean(0), length_scale(poses)
    out = poses.copy()
    out[:, :3, 3] = (poses[:, :3, 3] - centre) / scale
    return out, centre, scale


def start_of(placed, frame, theta, centre, scale) -> np.ndarray:
    """The LM row (15 + N,) of a project Bennett design (user units) in the normalized problem."""
    al, be = float(placed.shape[1]), float(placed.dh()[1, 1])
    s = placed.scale * float(placed.shape[0]) / math.sin(al) / scale  # A = a12 scale = s sin(alpha) L
    z = np.empty(N_FIXED + len(theta))
    z[:3] = al, be, s
    z[3:6], z[6:9] = _log(placed.rotation), (placed.translation - centre) / scale
    z[9:12], z[12:15] = _log(frame[:3, :3]), frame[:3, 3] / scale
    z[N_FIXED:] = theta
    return z


def random_starts(rng: np.random.Generator, k: int, n_poses: int) -> np.ndarray:
    """k random rows: shape angles uniform, |s| in [0.5, 2], rotations uniform, origins N(0, 1), inputs uniform."""
    z = np.empty((k, N_FIXED + n_poses))
    z[:, :2] = rng.uniform(0.0, 2.0 * math.pi, (k, 2))
    z[:, 2] = rng.choice((-1.0, 1.0), k) * rng.uniform(0.5, 2.0, k)
    for col in (3, 9):
        axis = rng.normal(size=(k, 3))
        axis /= np.linalg.norm(axis, axis=1, keepdims=True)
        z[:, col : col + 3] = axis * rng.uniform(0.0, math.pi, (k, 1))
    z[:, 6:9], z[:, 12:15] = rng.normal(size=(k, 3)), rng.normal(size=(k, 3))
    z[:, N_FIXED:] = rng.uniform(0.0, 2.0 * math.pi, (k, n_poses))
    return z


def nearest_inputs(z: np.ndarray, target: np.ndarray, known: np.ndarray, n_grid: int = 720) -> np.ndarray:
    """Row z with the inputs of poses not in ``known`` (bool (N,)) set to the best of ``n_grid`` input angles."""
    z = z.copy()
    grid = np.linspace(0.0, 2.0 * math.pi, n_grid, endpoint=False)
    for i in np.flatnonzero(~known):
        rows = np.repeat(z[None], n_grid, 0)
        rows[:, N_FIXED + i] = grid
        one = _residual(rows, target).reshape(n_grid, -1, 12)[:, i]
        z[N_FIXED + i] = grid[np.argmin((one * one).sum(1))]
    return z


def profile_inputs(fixed: np.ndarray, target: np.ndarray, n_grid: int) -> tuple[np.ndarray, np.ndarray]:
    """Each design's best of ``n_grid`` input angles for each target pose, in one batched chain call.

    Args:
        fixed: the rows' 15 fixed unknowns (M, 15); target: normalized poses (N, 4, 4).

    Returns:
        (fits (M,): RMS over poses of the per-pose residual norm of :func:`pose_residual` at those angles
        (non-finite rows: inf), angles (M, N)).
    """
    grid = np.linspace(0.0, 2.0 * math.pi, n_grid, endpoint=False)
    z = np.concatenate([fixed, np.broadcast_to(grid, (len(fixed), n_grid))], 1)
    with np.errstate(all="ignore"):
        p = chain_poses(z)  # (M, G, 4, 4)
        dp = p[:, :, None, :3, 3] - target[None, None, :, :3, 3]
        dr = p[:, :, None, :3, :3] - target[None, None, :, :3, :3]
        sq = (dp * dp).sum(-1) + 0.5 * (dr * dr).sum((-1, -2))  # (M, G, N): residual norm^2 at each angle
    sq = np.where(np.isfinite(sq), sq, np.inf)
    best = np.argmin(sq, axis=1)  # (M, N)
    fit = np.sqrt(np.take_along_axis(sq, best[:, None], 1)[:, 0].mean(-1))
    return fit, grid[best]


def solve_rows(target: np.ndarray, z0: np.ndarray, max_nfev: int, poses_fn=None) -> lm_engine.LMState:
    """LM on every start row (one problem: the first row to reach FIT_STOP ends the others)."""
    res = MotionResiduals(target, poses_fn)
    stop = lm_engine.EnoughSolved(np.zeros(len(z0), dtype=np.int64), 1, FIT_STOP, res.fit)
    stalls = lm_engine.FitStalls(res.fit, window=STALL_WINDOW)
    return lm_engine.solve(res, z0, max_nfev=max_nfev, fit_stop=FIT_STOP, ftol=FTOL, stop_rules=[stop, stalls])


def designs_of(z: np.ndarray, poses: np.ndarray, centre: np.ndarray, scale: float):
    """A solved row -> :func:`agents.motion_bennett.bennett_designs` in user units (best first)."""
    reached = chain_poses(z[None])[0]
    reached[:, :3, 3] = reached[:, :3, 3] * scale + centre
    base = np.eye(4)
    base[:3, :3], base[:3, 3] = rodrigues(z[3:6]), z[6:9] * scale + centre
    lines = chain_lines((z[0], z[1]), z[2] * scale, base, z[N_FIXED])
    return bennett_designs(lines, reached, poses)


__all__ = ["BODY_LINK", "FIT_STOP", "MotionResiduals", "chain_poses", "designs_of", "nearest_inputs", "normalize",
           "pose_residual", "profile_inputs", "random_starts", "rodrigues", "solve_rows", "start_of"]  # fmt: skip
