"""Amortized lookup: nearest neighbours in the training split's waypoint features.

The atlas holds the exact FK features (``ocon_env.scoring.features``) of every training mechanism,
for the number of waypoints and the columns (positions; + velocities; + speed ratios) the query has,
built on first use and cached per (dataset, N, columns). Features are standardized per column with
the training statistics (the paper's normalization leaves most coordinates tiny, DESIGN.md section 4)
and searched with a KD-tree.

* ``atlas``: the nearest entry's parameters;
* ``atlas_cvx``: the simplex-weighted combination of the ``k`` nearest entries that best reproduces the
  target features, min ||F^T w - f||^2 s.t. w >= 0, sum w = 1 (a convex QP, cvxpy with a named solver
  that ships with it, CLARABEL by default), returning sum w a12n and the circular mean of alpha12
  (atan2 of the weighted sines and cosines).
"""

from __future__ import annotations

import functools
import warnings

import numpy as np

from ocon_env import scoring

from .output import SolverOutput
from .problem import TWO_PI, Problem, default_dataset


class Atlas:
    """Standardized training features with a KD-tree; ``query(features (B, N, k), k)``."""

    def __init__(self, a12n: np.ndarray, alpha12: np.ndarray, c99: float, n_waypoints: int, n_cols: int):
        from scipy.spatial import cKDTree

        feats = scoring.features(a12n, alpha12, c99, n_waypoints=n_waypoints)[..., :n_cols]
        flat = feats.reshape(len(a12n), -1)
        self.mean = flat.mean(axis=0)
        self.std = np.maximum(flat.std(axis=0), 1e-12)
        self.points = (flat - self.mean) / self.std
        self.tree = cKDTree(self.points)
        self.a12n, self.alpha12, self.c99 = a12n, np.mod(alpha12, TWO_PI), c99
        self.shape = (n_waypoints, n_cols)

    def standardize(self, features: np.ndarray) -> np.ndarray:
        return (features.reshape(features.shape[0], -1) - self.mean) / self.std

    def query(self, features: np.ndarray, k: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """(distances, indices) of the k nearest entries, shapes (B,) or (B, k)."""
        return self.tree.query(self.standardize(features), k=k)


@functools.lru_cache(maxsize=8)
def _atlas_for(c99: float, n_waypoints: int, n_cols: int, dataset_key: str) -> Atlas:
    ds = default_dataset()
    tr = ds.split("train")
    return Atlas(scoring.a12_to_norm(tr.a12, c99), tr.alpha12, c99, n_waypoints, n_cols)


def get_atlas(problem: Problem) -> Atlas:
    """The atlas matching the problem's waypoint count and columns (built once, then cached)."""
    ds = default_dataset()  # cached; its identity (not its hash, which costs a pass over it) keys the atlas
    # the training mechanisms are re-featurized in the problem's frame (its c99), so a custom c99 works
    return _atlas_for(problem.c99, problem.n_waypoints, problem.features.shape[-1], str(id(ds)))


def solve_atlas(problem: Problem, *, rng=None, budget=None, x0=None) -> SolverOutput:
    """Nearest neighbour. ``budget``/``x0`` are ignored (no FK evaluations)."""
    atlas = get_atlas(problem)
    dist, idx = atlas.query(problem.features, k=1)
    n = problem.size
    return SolverOutput(
        a12n=atlas.a12n[idx].copy(),
        alpha12=atlas.alpha12[idx].copy(),
        nfev=np.zeros(n, int),
        nit=np.ones(n, int),
        messages=["nearest training mechanism"] * n,
        converged=np.ones(n, bool),
        extras=dict(atlas_index=idx, atlas_distance=dist),
    )


@functools.lru_cache(maxsize=4)
def _qp(k: int, dim: int, solver: str):
    import cvxpy as cp

    F = cp.Parameter((k, dim))
    f = cp.Parameter(dim)
    w = cp.Variable(k)
    prob = cp.Problem(cp.Minimize(cp.sum_squares(F.T @ w - f)), [w >= 0, cp.sum(w) == 1])
    return prob, F, f, w


def solve_atlas_cvx(
    problem: Problem, *, rng=None, budget=None, x0=None, k: int = 8, solver: str = "CLARABEL"
) -> SolverOutput:
    """Convex combination of the k nearest atlas entries. Options: ``k`` (>= 2), ``solver``."""
    import cvxpy as cp

    if not isinstance(k, (int, np.integer)) or k < 2:
        raise ValueError(f"atlas_cvx: k must be an integer >= 2, got {k!r}")
    if solver not in cp.installed_solvers():
        raise ValueError(f"atlas_cvx: solver {solver!r} is not installed; cvxpy has {cp.installed_solvers()}")
    atlas = get_atlas(problem)
    dist, idx = atlas.query(problem.features, k=int(k))
    target = atlas.standardize(problem.features)
    prob, F, f, w = _qp(int(k), target.shape[1], solver)
    n = problem.size
    a12n, alpha12 = np.empty(n), np.empty(n)
    conv = np.zeros(n, bool)
    msgs, weights = [], np.zeros((n, int(k)))
    for i in range(n):
        # centre on the target so the QP is well scaled: min ||(F - f)^T w||^2 (sum w = 1)
        F.value = atlas.points[idx[i]] - target[i]
        f.value = np.zeros(target.shape[1])
        try:
            with warnings.catch_warnings():  # "solution may be inaccurate" is reported via the status below
                warnings.simplefilter("ignore", UserWarning)
                prob.solve(solver=solver)
            wi = np.asarray(w.value, dtype=np.float64) if w.value is not None else None
        except cp.SolverError as exc:
            wi, status = None, f"solver error: {exc}"
        else:
            status = prob.status
        if wi is None or not np.all(np.isfinite(wi)):
            wi = np.eye(int(k))[0]
            msgs.append(f"QP failed ({status}): returned the nearest entry")
        else:
            wi = np.maximum(wi, 0.0)
            wi = wi / wi.sum() if wi.sum() > 0 else np.eye(int(k))[0]
            msgs.append(f"simplex combination of {k} neighbours ({solver}: {status})")
            conv[i] = status == cp.OPTIMAL
        weights[i] = wi
        a12n[i] = wi @ atlas.a12n[idx[i]]
        al = atlas.alpha12[idx[i]]
        alpha12[i] = np.mod(np.arctan2(wi @ np.sin(al), wi @ np.cos(al)), TWO_PI)
    return SolverOutput(
        a12n=a12n,
        alpha12=alpha12,
        nfev=np.zeros(n, int),
        nit=np.ones(n, int),
        messages=msgs,
        converged=conv,
        extras=dict(atlas_index=idx, weights=weights),
    )
