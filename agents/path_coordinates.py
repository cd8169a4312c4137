"""The Gate-1-safe coordinates of a path design, and LM's residuals in them with the phases projected out.

The coordinates are the Bennett member's (``mechanisms.get("bennett").path_kernel.coordinates``,
:mod:`ocon_env.mechanisms.bennett_path.coordinates`, where the map and its formulas live): a design vector x
(12,) is reached from coordinates z (12,) that never leave Gate 1, so LM never stalls at an infeasibility
wall, on one of two branches of alpha12 (the twins); u and v (z's first two entries) carry the shape and
the other ten coordinates are the design vector's own. Where the two branches meet, each folds back:
:class:`FoldCrossing`, a hook of the LM engine, lets a row cross there to the twin branch (the kernel's
``fold_nearness`` says where a row is).

The phases are projected out: at each design the scorer puts every waypoint at its nearest curve point,
and the Jacobian is the scorer's d residuals / d design there with the component along each waypoint's
curve tangent removed (Kaufman's variable projection: the phase terms vanish in the gradient at the
nearest points). :class:`PathResiduals` is that objective for many (problem, start) rows, the residuals
the engine (``agents.lm_engine``) minimizes.
"""

from __future__ import annotations

import numpy as np

from ocon_env import mechanisms
from ocon_env import path as P

from .lm_engine import LMState, Status

_COORDS = mechanisms.get("bennett").path_kernel.coordinates

GATE1_INSIDE = _COORDS.GATE1_INSIDE
A12_MIN = _COORDS.A12_MIN
FREE_WORLD = np.arange(12)
"""Coordinates that move in frame "world": all twelve."""
FREE_BASE = np.array([0, 1, 3, 4, 5])
"""Coordinates that move in frame "base": the shape and the coupler point (the scorer ignores the pose)."""


def free_coordinates(frame: str) -> np.ndarray:
    """The coordinates that move in ``frame`` (u and v first in both, as :class:`FoldCrossing` reads them)."""
    return FREE_WORLD if frame == "world" else FREE_BASE


# -- the coordinates ------------------------------------------------------------------------------------


gate1_factor = _COORDS.gate1_factor
shape_terms = _COORDS.shape_terms
_alpha12 = _COORDS.branch_alpha12
design_vectors = _COORDS.design_vectors
coordinates = _COORDS.coordinates
design_vector_and_jacobian = _COORDS.design_vector_and_jacobian


# -- the residuals ----------------------------------------------------------------------------------------


def projected_jacobian(jx: np.ndarray, jt: np.ndarray, timing: str) -> np.ndarray:
    """Kaufman's variable-projection Jacobian, rows (..., 3N, 12): d residual / d design with the component
    along the phase direction removed (moving the design along it is absorbed by the phase).

    ``jx`` (..., N, 3, 12) and ``jt`` (..., N, 3) from ``P.fit(..., jacobian=True)``: per waypoint its own
    tangent, or (timed) one shared phase column over all 3N residuals."""
    lead = jx.shape[:-3]
    if timing == "timed":
        col = jt.reshape(lead + (-1,))
        col = col / np.maximum(np.linalg.norm(col, axis=-1, keepdims=True), 1e-300)
        flat = jx.reshape(lead + (-1, 12))
        return flat - col[..., :, None] * np.einsum("...k,...kj->...j", col, flat)[..., None, :]
    t = jt / np.maximum(np.linalg.norm(jt, axis=-1, keepdims=True), 1e-300)
    along = np.einsum("...ni,...nij->...nj", t, jx)
    return (jx - t[..., :, None] * along[..., None, :]).reshape(lead + (-1, 12))


def fit_rows(x: np.ndarray, w: np.ndarray, timing: str, frame: str, delta):
    """``P.fit(x, w, ..., jacobian=True)`` for designs x (M, 12) that LM proposed (absurd ones included):
    (residuals (M, N, 3), jacobian (M, N, 3, 12), jacobian_theta (M, N, 3), ok (M,)). A design whose
    scoring overflows (an arithmetic error, or non-finite output) is not ok and gets zeros; the batch
    is retried one design at a time only when the batched call raises."""
    with np.errstate(all="ignore"):
        try:
            res = P.fit(x, w, timing, frame, delta=delta, jacobian=True)
            out = (res.residuals, res.jacobian, res.jacobian_theta)
        except ArithmeticError:
            if len(x) == 1:
                n = w.shape[-2]
                return np.zeros((1, n, 3)), np.zeros((1, n, 3, 12)), np.ones((1, n, 3)), np.zeros(1, dtype=bool)
            rows = [fit_rows(x[i : i + 1], w[i : i + 1], timing, frame, None if delta is None else delta[i : i + 1])
                    for i in range(len(x))]  # fmt: skip
            return tuple(np.concatenate(parts) for parts in zip(*rows, strict=True))
    r, jx, jt = out
    ok = (
        np.all(np.isfinite(r), axis=(1, 2))
        & np.all(np.isfinite(jx), axis=(1, 2, 3))
        & np.all(np.isfinite(jt), axis=(1, 2))
    )
    if not ok.all():
        r, jx = np.where(ok[:, None, None], r, 0.0), np.where(ok[:, None, None, None], jx, 0.0)
        jt = np.where(ok[:, None, None], jt, 1.0)
    return r, jx, jt, ok


class PathResiduals:
    """The engine's residuals (``agents.lm_engine.Residuals``) for R (problem, start) rows: residuals / rho
    and their projected Jacobian in the Gate-1-safe coordinates that move (:func:`free_coordinates`).

    Args:
        w: waypoints (B, N, 3); rows: each row's problem (R,).
        z: (R, 12) the rows' starting coordinates (those outside the free ones stay there); branch: (R,),
            updated in place by :class:`FoldCrossing`.
        timing, frame: as ``ocon_env.path.fit``; delta: (R, N) each row's offsets (timed) or None.
    """

    def __init__(self, w, rows, z, branch, timing: str, frame: str, delta=None):
        self.w, self.rows, self.z, self.branch = w, rows, z, branch
        self.timing, self.frame, self.delta = timing, frame, delta
        self.free = free_coordinates(frame)
        self.rho = P.waypoint_radius(w)[rows]
        self.n_waypoints = w.shape[1]

    def full(self, rows, zf) -> np.ndarray:
        """Full coordinate vectors (M, 12) of rows ``rows`` at free coordinates zf (M, n)."""
        z = self.z[rows].copy()
        z[:, self.free] = zf
        return z

    def evaluate(self, rows, zf, branch=None):
        """(cost, J, r) of rows at free coordinates zf, on their own branch or ``branch`` (M,)."""
        x, j2 = design_vectors(self.full(rows, zf), self.branch[rows] if branch is None else branch, jacobian=True)
        # absurd trial designs (overflowing scales) score inf and are rejected
        res_r, res_j, res_t, fit_ok = fit_rows(
            x, self.w[self.rows[rows]], self.timing, self.frame, None if self.delta is None else self.delta[rows]
        )
        rho = self.rho[rows]
        with np.errstate(all="ignore"):
            r = res_r.reshape(len(rows), -1) / rho[:, None]
            jac = projected_jacobian(res_j, res_t, self.timing)  # (rows, 3N, 12)
            jac[..., :2] = jac[..., :2] @ j2
            jac = jac[..., self.free] / rho[:, None, None]
            ok = fit_ok & np.all(np.isfinite(r), axis=1) & np.all(np.isfinite(jac), axis=(1, 2))
            r, jac = np.where(ok[:, None], r, 0.0), np.where(ok[:, None, None], jac, 0.0)
            cost = np.where(ok, 0.5 * np.einsum("bk,bk->b", r, r), np.inf)
            return cost, jac, r

    def fit(self, cost):
        """Relative fit of rows of cost 0.5 |r / rho|^2 = N fit^2 / 2."""
        return np.sqrt(2.0 * cost / self.n_waypoints)

    def designs(self, zf) -> np.ndarray:
        """Design vectors (R, 12) of every row at free coordinates zf (R, n)."""
        return design_vectors(self.full(np.arange(len(zf)), zf), self.branch)


# -- the fold crossing: a hook of the LM engine ---------------------------------------------------------------

FOLD = 1e-2
"""|cos v| below which a row with a12 >= a23 sits at the fold of its alpha12 arc (alpha12 within about
0.01 rad of +-pi/2), where it may cross to the twin arc."""
FOLD_LOSS = 4.0
"""A row stopped at the fold crosses when the twin point's cost is at most this factor higher (its fit at
most doubled): the two points are only 2 |pi/2 - |alpha12|| apart, a stuck row has no other move, and
only the twin branch can carry alpha12 on past pi/2 (measured: a row stuck at fit 3.5e-7 whose twin
point scored 3.9e-7, with the solution on the twin side)."""
_REVIVABLE = np.array([Status.RUNNING, Status.XTOL, Status.FTOL, Status.STALLED], dtype=np.int64)


class FoldCrossing:
    """Rows at an artificial fold cross to the twin branch: a hook of the engine (``hook(state, rows)``)
    that the path coordinates provide, updating the engine's state and ``residuals.branch`` in place.

    For a12 >= a23 every alpha12 is feasible, but each branch covers half the circle and folds back at
    alpha12 = +-pi/2 (alpha12 = asin(sin v) turns round at v = +-pi/2: a step past it lowers alpha12 again;
    before c = 1 there, a margin also left a 9e-5 rad gap): a row whose solution lies past the fold crawls
    towards it and never gets through (measured: a third of the unsolved N = 6 problems of the prior + LM ended at
    alpha12 = +-1.57 with fits 1e-5-5e-4 after 10,000 evaluations). The same z on the twin branch is
    alpha12's mirror about +-pi/2, 2 |pi/2 - |alpha12|| away: one evaluation, kept if it scores lower, or,
    for a row that stopped there (converged or stalled), at most :data:`FOLD_LOSS` times higher (a stopped
    row that crosses runs on). A running row tries again only once it is twice as close to the fold as at
    its last try (``tried``: |cos v| then), and a stopped row at most twice (``stuck``), so a row held at the
    fold costs a few evaluations, not one per iteration, and cannot swing between the branches. Reads u
    and v from the engine's columns 0 and 1 (:func:`free_coordinates` puts them first)."""

    def __init__(self, residuals: PathResiduals):
        rows = len(residuals.branch)
        self.residuals = residuals
        self.tried = np.full(rows, FOLD)
        self.stuck = np.zeros(rows, dtype=np.int64)

    def __call__(self, state: LMState, idx: np.ndarray) -> None:
        rows = idx[np.isin(state.status[idx], _REVIVABLE)]
        z, status, nfev, branch = state.z, state.status, state.nfev, self.residuals.branch
        near, meet = _COORDS.fold_nearness(z[rows])
        stopped = status[rows] != Status.RUNNING
        again = np.where(stopped, (near < FOLD) & (self.stuck[rows] < 2), near < self.tried[rows])
        pick = meet & again & (nfev[rows] < state.max_nfev)
        at_fold, stopped = rows[pick], stopped[pick]
        if not at_fold.size:
            return
        self.tried[at_fold] = np.where(stopped, self.tried[at_fold], 0.5 * near[pick])
        self.stuck[at_fold] += stopped
        flipped = 1 - branch[at_fold]
        c_f, J_f, r_f = self.residuals.evaluate(at_fold, z[at_fold], flipped)
        nfev[at_fold] += 1
        better = (c_f < state.cost[at_fold]) | (stopped & (c_f <= FOLD_LOSS * state.cost[at_fold]))
        moved = at_fold[better]
        branch[moved] = flipped[better]
        state.replace(moved, c_f[better], J_f[better], r_f[better])
        status[moved] = np.where(nfev[moved] >= state.max_nfev, Status.MAX_NFEV, Status.RUNNING)


__all__ = [
    "A12_MIN",
    "FREE_BASE",
    "FREE_WORLD",
    "GATE1_INSIDE",
    "FoldCrossing",
    "PathResiduals",
    "coordinates",
    "design_vector_and_jacobian",
    "design_vectors",
    "fit_rows",
    "free_coordinates",
    "gate1_factor",
    "projected_jacobian",
    "shape_terms",
]
