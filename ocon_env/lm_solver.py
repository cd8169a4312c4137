"""The paper's numerical loop closure: Levenberg-Marquardt on T1 T2 T3 T4 = I, frame by frame.

For each driving angle theta1 the unknowns are (theta2, theta3, theta4) and the residuals the 12
non-trivial entries of T1 T2 T3 T4 - I. Frame k starts from frame k-1's solution (warm start); the
first frame starts from the best of a few fixed guesses. A frame counts as converged when the
solver reports success and every residual is below ``tol`` (the paper's epsilon = 1e-6); Gate 2
needs that count. This is the paper's method, the cross-check of the closed form and the slow
anchor of the speed benchmark: the closed form in :mod:`ocon_env.kinematics` replaces it.
"""

from __future__ import annotations

import os

import numpy as np

from . import kinematics
from ._checks import bennett_params, positive_int
from .mechanisms import get
from .mechanisms.base import chain_frames
from .mechanisms.bennett import BENNETT

# Fixed first-frame guesses (theta2, theta3, theta4): deterministic, spread over the torus.
_FIRST_GUESSES = np.array(
    [
        [np.pi, 0.0, np.pi],
        [2.5, 0.5, -2.5],
        [-2.5, -0.5, 2.5],
        [1.0, 1.0, 1.0],
        [-1.0, -1.0, -1.0],
        [np.pi / 2, -np.pi / 2, np.pi],
    ]
)


def solve_trajectory(a12: float, alpha12: float, n_frames: int = 360, tol: float = 1e-6, phase: float = 0.0):
    """Solve the loop for one mechanism over ``n_frames`` driving angles.

    Returns:
        (positions (n_frames, 3) of joint 3, joint angles (n_frames, 4), converged mask (n_frames,)).
        Unconverged frames keep the solver's last iterate (Gate 2 counts them).

    Raises:
        ValueError: on bad input or an infeasible pair (Gate 1).
    """
    a12_arr, alpha12_arr = bennett_params(a12, alpha12)
    if a12_arr.ndim:
        raise ValueError("solve_trajectory takes one mechanism; use solve_many for a batch")
    n_frames = positive_int("n_frames", n_frames)
    x = np.array([a12, alpha12], dtype=float)
    dh = BENNETT.dh(x)  # links 12, 23, 34, 41 (Gate 1 checked there)
    thetas = kinematics.driving_angles(n_frames, phase)
    angles, ok = solve_loop(BENNETT, x, thetas, tol=tol, guesses=_FIRST_GUESSES)
    pos = chain_frames(dh, angles)[:, 2, :3, 3]  # joint 3 = origin of T1 T2
    return pos, angles, ok


def _solve_one(args):
    a12, alpha12, n_frames, tol = args
    pos, _, ok = solve_trajectory(a12, alpha12, n_frames, tol)
    return pos, int(ok.sum())


def solve_many(a12, alpha12, n_frames: int = 360, *, tol: float = 1e-6, workers: int = 0, progress: bool = False):
    """LM trajectories for many mechanisms in a process pool: (positions (M, F, 3), converged counts (M,))."""
    a12, alpha12 = (np.ravel(x) for x in bennett_params(a12, alpha12))
    jobs = [(float(a), float(b), n_frames, tol) for a, b in zip(a12, alpha12, strict=True)]
    workers = workers or os.cpu_count() or 1
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(jobs), desc="LM closure", unit="mech")
    results = []
    if workers == 1 or len(jobs) < 4:
        for job in jobs:
            results.append(_solve_one(job))
            if bar is not None:
                bar.update()
    else:
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(max_workers=workers) as pool:
            for res in pool.map(_solve_one, jobs, chunksize=max(1, len(jobs) // (workers * 16))):
                results.append(res)
                if bar is not None:
                    bar.update()
    if bar is not None:
        bar.close()
    if not results:
        return np.zeros((0, n_frames, 3)), np.zeros(0, dtype=int)
    pos = np.stack([r[0] for r in results])
    n_ok = np.array([r[1] for r in results])
    return pos, n_ok


def _loop_residuals(q, theta, dh, input_joint):
    joints = np.insert(q, input_joint, theta)
    return (chain_frames(dh, joints)[-1] - np.eye(4))[:3, :].ravel()


def solve_loop(mechanism, x, thetas, *, tol: float = 1e-6, start=None, guesses=None) -> tuple[np.ndarray, np.ndarray]:
    """The paper's LM closure generalized to any family of :mod:`ocon_env.mechanisms`, frame by frame.

    For each input angle the unknowns are the other n - 1 joint angles and the residuals the 12
    non-trivial entries of T_1 ... T_n - I; frame k starts from frame k - 1's solution. The first
    frame starts from ``start`` (the other n - 1 angles), else from the best of ``guesses`` (rows of
    n - 1 angles; default a fixed, seeded spread): an n-link loop has several assembly branches, so without ``start`` the branch found
    is the nearest to a guess, not necessarily the closed form's.

    Returns:
        (joints (F, n) with the input angles in place, converged mask (F,)).
    """
    from scipy.optimize import least_squares

    mech = get(mechanism)
    x = mech.check_shape(x)
    if x.ndim != 1:
        raise ValueError(f"solve_loop takes one shape ({mech.shape_space.size},), got {x.shape}")
    dh = mech.dh(x)
    thetas = np.atleast_1d(np.asarray(thetas, dtype=np.float64))
    kw = dict(method="lm", xtol=tol * 1e-3, ftol=tol * 1e-3, gtol=tol * 1e-3)
    args = (dh, mech.input_joint)
    if start is not None:
        guesses = np.asarray(start, dtype=np.float64).reshape(1, mech.n_joints - 1)
    elif guesses is None:
        guesses = np.random.default_rng(0).uniform(-np.pi, np.pi, (24, mech.n_joints - 1))
    best = min(
        (least_squares(_loop_residuals, g, args=(thetas[0], *args), **kw) for g in guesses), key=lambda s: s.cost
    )
    joints = np.empty((len(thetas), mech.n_joints))
    ok = np.zeros(len(thetas), dtype=bool)
    prev = best.x
    for k, th in enumerate(thetas):
        sol = best if k == 0 else least_squares(_loop_residuals, prev, args=(th, *args), **kw)
        joints[k] = np.insert(sol.x, mech.input_joint, th)
        ok[k] = bool(sol.success) and float(np.abs(sol.fun).max()) < tol
        prev = sol.x
    return joints, ok
