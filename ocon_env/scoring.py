"""The one batched FK scorer that the environment and every synthesis method share.

Everything here lives in the dataset's normalized frame (DESIGN.md section 3): a proposal is
(a12n, alpha12) with a12n = a12 / a23 / c99, and the normalized joint-3 position is
and the normalized joint-3 positions are those of the Bennett member in the paper's units
(:mod:`ocon_env.mechanisms.bennett_protocol`, where the formulas live).

Waypoint fit (the quantity every method minimizes and every table reports) is the RMS over the
waypoints of the Euclidean distance between each target waypoint and the proposal's point:

* ``phase="fixed"``: at the same driving angle as the target (the paper's protocol);
* ``phase="free"``: the nearest point of the proposal's whole cycle, found on a grid of
  ``free_grid`` angles and refined by Gauss-Newton in theta below the grid spacing.

An infeasible proposal scores ``INFEASIBLE_FIT + excess`` (excess = |sin alpha12| / (a12n c99) - 1),
finite and decreasing toward the feasible set, so searches are pulled back rather than stalled.
"""

from __future__ import annotations

import math
import warnings
from functools import lru_cache

import numpy as np

from . import features as F
from ._checks import as_finite, last_dim
from .mechanisms.bennett_protocol import _TINY, a12_to_norm, a12_to_raw, alpha23, joint3, joint3_sum_sq_one

INFEASIBLE_FIT = 10.0
"""Base fit of an infeasible proposal (plus its graded excess), above any feasible fit; the one definition:
the path scorer (:mod:`ocon_env.path`), the protocol and the environments import it from here."""
__all__ = ["INFEASIBLE_FIT", "a12_to_norm", "a12_to_raw", "alpha23", "features", "fit_one", "joint3", "waypoint_fit"]


def twist23(a12n, alpha12, c99: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Deprecated alias of :func:`alpha23` (kept for one release)."""
    warnings.warn(
        "ocon_env.scoring.twist23 is deprecated: use ocon_env.scoring.alpha23", DeprecationWarning, stacklevel=2
    )
    return alpha23(a12n, alpha12, c99)


def features(a12n, alpha12, c99: float, n_waypoints: int = F.N_IN, phase=0.0) -> np.ndarray:
    """Exact waypoint features (..., n_waypoints, 7) of proposals, in the dataset's convention.

    Positions at the waypoint frames, velocities by the same central difference over the 64-frame
    neighbours the dataset uses, speed ratio over the waypoints. ``phase`` (scalar or (...,))
    shifts every driving angle. Infeasible proposals raise ``ValueError``.
    """
    a12n = as_finite("a12n", a12n)
    alpha12 = as_finite("alpha12", alpha12)
    if not np.all(alpha23(a12n, alpha12, c99)[1]):
        raise ValueError("features() needs feasible proposals (Gate 1)")
    th = _waypoint_theta(n_waypoints, phase)
    prev, nxt = _stencil(n_waypoints)
    args = (a12n[..., None], alpha12[..., None])
    p = joint3(*args, th, c99)
    v = _central_velocity(*args, th, prev, nxt, c99)
    return np.concatenate([p, v, F.speed_ratio(v)[..., None]], axis=-1)


def _stencil(n_waypoints: int | None) -> tuple[np.ndarray, np.ndarray]:
    """Angle offsets to the previous and next 64-frame samples of each waypoint.

    For the paper's waypoints these are the dataset's own (irregular, rounded) frame neighbours; for
    waypoints at arbitrary angles (``None``) the uniform spacing 2 pi / 64.
    """
    if n_waypoints is None:
        h = 2.0 * np.pi / F.N_TRAJ
        return np.array(-h), np.array(h)
    step = 2.0 * np.pi / F.N_FRAMES
    frames = F.traj_frame_indices()
    idx = F.waypoint_indices(n_waypoints)
    prev = frames[(idx - 1) % F.N_TRAJ] - frames[idx]
    nxt = frames[(idx + 1) % F.N_TRAJ] - frames[idx]
    prev = np.where(prev > 0, prev - F.N_FRAMES, prev) * step
    nxt = np.where(nxt < 0, nxt + F.N_FRAMES, nxt) * step
    return prev, nxt


def _central_velocity(a12n, alpha12, theta, prev, nxt, c99: float) -> np.ndarray:
    """The dataset's velocity convention, (p(theta + next) - p(theta + prev)) / 2, per frame step."""
    return 0.5 * (joint3(a12n, alpha12, theta + nxt, c99) - joint3(a12n, alpha12, theta + prev, c99))


def _waypoint_theta(n_waypoints: int, phase) -> np.ndarray:
    phase = np.asarray(phase, dtype=np.float64)
    return F.waypoint_angles(n_waypoints) + phase[..., None]


def waypoint_fit(
    a12n,
    alpha12,
    targets,
    c99: float,
    *,
    theta=None,
    phase: str = "fixed",
    target_velocity=None,
    velocity_weight: float = 0.0,
    free_grid: int = 360,
) -> tuple[np.ndarray, np.ndarray]:
    """Waypoint fit of proposals against target positions; returns (fit, feasible).

    Args:
        a12n, alpha12: proposals, shape (...).
        targets: target waypoint positions (..., N, 3), broadcast against the proposals.
        c99: the dataset's stage-2 divisor.
        theta: driving angles (N,) or (..., N) of the targets (default: the paper's waypoint angles
            for N waypoints); ignored for ``phase="free"``.
        phase: "fixed" or "free" (see module docstring).
        target_velocity: optional (..., N, 3); adds ``velocity_weight * mean(1 - cos)`` between the
            target's and the proposal's velocity directions, the proposal's taken with the dataset's
            central difference (so the true mechanism scores exactly 0).
        free_grid: grid size of the nearest-point search for ``phase="free"``.
    """
    targets = np.asarray(targets, dtype=np.float64)
    last_dim("targets", targets, 3)
    a12n = np.asarray(a12n, dtype=np.float64)
    alpha12 = np.asarray(alpha12, dtype=np.float64)
    n_wp = targets.shape[-2]
    if (
        a12n.ndim == 0
        and alpha12.ndim == 0
        and targets.ndim == 2
        and phase == "fixed"
        and (target_velocity is None or velocity_weight == 0.0)
    ):
        th = (
            _paper_half_angles(n_wp)
            if theta is None
            else _half_angles(tuple(np.broadcast_to(np.asarray(theta, dtype=np.float64), (n_wp,))))
        )
        fit, ok = _fit_one(float(a12n), float(alpha12), targets, c99, th)
        return np.asarray(fit), np.asarray(ok)
    _, feasible, excess = alpha23(a12n, alpha12, c99)
    pa, pb = a12n[..., None], alpha12[..., None]
    if phase == "fixed":
        th = F.waypoint_angles(n_wp) if theta is None else np.asarray(theta, dtype=np.float64)
    elif phase == "free":
        th = nearest_theta(pa, pb, targets, c99, free_grid)
    else:
        raise ValueError(f"phase must be 'fixed' or 'free', got {phase!r}")
    p = joint3(pa, pb, th, c99)
    fit = np.sqrt(np.mean(np.sum((p - targets) ** 2, axis=-1), axis=-1))
    if target_velocity is not None and velocity_weight != 0.0:
        paper_angles = phase == "fixed" and theta is None
        prev, nxt = _stencil(n_wp if paper_angles else None)
        v = _central_velocity(pa, pb, th, prev, nxt, c99)
        tv = np.asarray(target_velocity, dtype=np.float64)
        cos = np.sum(v * tv, -1) / np.maximum(np.linalg.norm(v, axis=-1) * np.linalg.norm(tv, axis=-1), _TINY)
        fit = fit + velocity_weight * np.mean(1.0 - cos, axis=-1)
    fit = np.where(feasible, fit, INFEASIBLE_FIT + excess)
    return fit, feasible


def nearest_theta(pa, pb, targets, c99, grid: int = 360, newton_steps: int = 4) -> np.ndarray:
    """Driving angle (..., N) of the proposal's point nearest each target waypoint.

    ``pa``, ``pb``: proposals with a trailing waypoint axis of 1, (..., 1); targets (..., N, 3).
    Grid search over ``grid`` angles, then Gauss-Newton steps in theta (clipped to half a grid cell).
    """
    grid_theta = 2.0 * np.pi * np.arange(grid) / grid
    curve = joint3(pa, pb, grid_theta, c99)  # (..., G, 3)
    d2 = np.sum((curve[..., None, :, :] - targets[..., :, None, :]) ** 2, axis=-1)  # (..., N, G)
    th = grid_theta[np.argmin(d2, axis=-1)]
    for _ in range(newton_steps):  # Gauss-Newton on |p(theta) - w|^2, one angle per waypoint
        p, dp = joint3(pa, pb, th, c99, derivative=True)
        step = np.sum((p - targets) * dp, -1) / np.maximum(np.sum(dp * dp, -1), _TINY)
        th = th - np.clip(step, -np.pi / grid, np.pi / grid)
    return th


@lru_cache(maxsize=64)
def _half_angles(theta: tuple) -> tuple:
    return tuple((math.sin(0.5 * t), math.cos(0.5 * t)) for t in theta)


@lru_cache(maxsize=16)
def _paper_half_angles(n_wp: int) -> tuple:
    return _half_angles(tuple(float(t) for t in F.waypoint_angles(n_wp)))


def fit_one(a12n: float, alpha12: float, targets: np.ndarray, c99: float, theta=None) -> tuple[float, bool]:
    """Scalar twin of :func:`waypoint_fit` for one proposal at fixed phase (the env's per-step call).

    Same formulas with ``math`` instead of numpy, about 6x faster per call (8 us); agrees with the
    batched scorer to round-off (libm and numpy's vectorized sin/cos may differ in the last bit).
    ``targets`` (N, 3); ``theta`` (N,) or None for the paper's waypoint angles.
    """
    targets = np.asarray(targets, dtype=np.float64)
    last_dim("targets", targets, 3)
    n_wp = targets.shape[0]
    if theta is None:
        half_angles = _paper_half_angles(n_wp)
    else:
        half_angles = _half_angles(
            tuple(float(t) for t in np.broadcast_to(np.asarray(theta, dtype=np.float64), (n_wp,)))
        )
    return _fit_one(float(a12n), float(alpha12), targets, c99, half_angles)


def _fit_one(a12n: float, alpha12: float, targets: np.ndarray, c99: float, half_angles: tuple) -> tuple[float, bool]:
    total, excess = joint3_sum_sq_one(a12n, alpha12, targets.tolist(), c99, half_angles)
    if total is None:
        return INFEASIBLE_FIT + (excess if math.isfinite(excess) else 1e300), False
    return math.sqrt(total / len(half_angles)), True
