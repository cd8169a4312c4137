"""LM on the world + free path problem of any family: the design and every waypoint's input angle unknown.

A row's parameters are ``z = [shape (k), log s, q (3), r (3), t (3), theta (N)]``: the flat placed design
of :mod:`ocon_env.family_path` followed by the N waypoints' input angles, solved in the waypoints'
canonical frame (centroid 0, RMS radius 1: ``ocon_env.path.canonicalize``), so every row is of order one
and the fit is the RMS residual itself. The residuals are the 3N position differences
``s R p(shape, theta_j, q) + t - w_j`` with p the point q of frame ``link`` in frame 0 (the family's
D-H product, ``Mechanism.link_frames``); the engine is :mod:`agents.lm_engine` (Nielsen's scaled SVD steps).

Jacobian: **analytic** in log s, q, t and the angles (d/dq = s R R_link, d/dtheta_j = s R v_j with v the
point's velocity from the link frames and ``Mechanism.joint_rates``, as ``Mechanism.trace_velocity``),
**central differences** in the shape and the rotation vector (step h = 6e-6, eps^(1/3): truncation
h^2 |p'''| / 6 and round-off eps |p| / h balance near 4e-11 relative, which slows only the last digits of
LM, not the residual it converges to: the residual itself is exact). One evaluation (the engine's count)
is one residual and Jacobian of a row: 2k + 1 D-H products per waypoint.

A trial whose shape stencil leaves the family's feasible set is not scored (cost inf: the engine rejects
the step), so iterates stay feasible; the starts must be feasible.
"""

from __future__ import annotations

import numpy as np

from ocon_env import path as P
from ocon_env.mechanisms import Mechanism

from . import lm_engine as E

STEP = 6e-6  # central-difference step in the shape angles and the rotation vector (module docstring)
N_POSE = 10  # log s, q (3), r (3), t (3)


class PlacedResiduals:
    """The engine's residuals (``agents.lm_engine.Residuals``): row i fits canonical waypoints ``w[owner[i]]``.

    Args:
        mechanism: the family; w: (B, N, 3) waypoints in their canonical frames; owner: (R,) problem per row;
        link: the frame carrying q.
    """

    def __init__(self, mechanism: Mechanism, w: np.ndarray, owner: np.ndarray, link: int, hold=None, held=None):
        self.m, self.w, self.owner, self.link = mechanism, np.asarray(w, dtype=np.float64), np.asarray(owner), link
        self.k = mechanism.shape_space.size
        self.n = self.w.shape[1]
        self.hold, self.held = hold, None if hold is None else np.asarray(held, dtype=np.float64)

    def evaluate(self, rows, z):
        if self.hold is not None:  # the held shape entry is no parameter: put it back, drop its column after
            z = np.insert(z, self.hold, self.held[rows], axis=1)
        cost, J, r = self._evaluate(rows, z)
        return cost, (J if self.hold is None else np.delete(J, self.hold, axis=2)), r

    def _evaluate(self, rows, z):
        M, k, n, link = len(rows), self.k, self.n, self.link
        cost, J, r = np.full(M, np.inf), np.zeros((M, 3 * n, k + N_POSE + n)), np.zeros((M, 3 * n))
        shape = z[:, :k]
        stencil = shape[:, None, :] + np.concatenate([np.zeros((1, k)), STEP * np.eye(k), -STEP * np.eye(k)])[None]
        ok = np.all(self.m.feasible(stencil), axis=1) & np.all(np.isfinite(z), axis=1) & (np.abs(z[:, k]) < 300.0)
        if not ok.any():
            return cost, J, r
        zi = z[ok]
        s = np.exp(zi[:, k])
        q, rv, t, th = zi[:, k + 1 : k + 4], zi[:, k + 4 : k + 7], zi[:, k + 7 : k + 10], zi[:, k + 10 :]
        f = self.m.link_frames(stencil[ok][:, :, None, :], th[:, None, :])  # (M', 2k + 1, N, n + 1, 4, 4)
        fl = f[..., link, :3, :]
        p = np.einsum("msnij,mj->msni", fl[..., :3], q) + fl[..., 3]  # (M', 2k + 1, N, 3)
        p0, f0 = p[:, 0], f[:, 0]  # the row's own point and frames
        # the point's velocity: joint j turns frames j.. about axis j (z of frame j - 1), v = sum rate_j z x (p - o)
        rates = self.m.joint_rates(zi[:, None, :k], th)  # (M', N, n)
        v = np.zeros_like(p0)
        for j in range(link):
            v += rates[..., j, None] * np.cross(f0[..., j, :3, 2], p0 - f0[..., j, :3, 3])
        rot = P.rotation_matrix(rv)  # (M', 3, 3)
        eye = np.eye(3)
        turned = P.rotation_matrix(rv[:, None, :] + np.concatenate([STEP * eye, -STEP * eye])[None])  # (M', 6, 3, 3)
        sr = s[:, None, None] * rot  # s R
        world = np.einsum("mij,mnj->mni", sr, p0) + t[:, None, :]
        res = world - self.w[self.owner[rows[ok]]]  # (M', N, 3)
        Jw = np.zeros((len(zi), n, 3, k + N_POSE + n))
        Jw[..., :k] = np.einsum("mij,msnj->mnis", sr, (p[:, 1 : k + 1] - p[:, k + 1 :]) / (2.0 * STEP))
        Jw[..., k] = world - t[:, None, :]
        Jw[..., k + 1 : k + 4] = np.einsum("mij,mnjl->mnil", sr, fl[:, 0, :, :, :3])
        dr = (turned[:, :3] - turned[:, 3:]) / (2.0 * STEP)  # (M', 3, 3, 3): d R / d r_l
        Jw[..., k + 4 : k + 7] = s[:, None, None, None] * np.einsum("mlij,mnj->mnil", dr, p0)
        Jw[..., k + 7 : k + 10] = eye
        Jw[:, np.arange(n), :, k + 10 + np.arange(n)] = np.einsum("mij,mnj->nmi", sr, v)
        rk = res.reshape(len(zi), 3 * n)
        cost[ok], J[ok], r[ok] = np.sum(rk * rk, axis=1), Jw.reshape(len(zi), 3 * n, -1), rk
        bad = ~np.isfinite(cost) | ~np.all(np.isfinite(J), axis=(1, 2))
        cost[bad], J[bad], r[bad] = np.inf, 0.0, 0.0
        return cost, J, r

    def fit(self, cost):
        """RMS waypoint distance (canonical frame: relative to the waypoints' RMS radius) of rows of cost |r|^2."""
        return np.sqrt(cost / self.n)


def refine(
    mechanism: Mechanism,
    w: np.ndarray,
    z0: np.ndarray,
    owner: np.ndarray,
    *,
    link: int,
    max_nfev: int = 200,
    fit_stop: float = 1e-15,
    stop_rules=(),
    hold: int | None = None,
) -> E.LMState:
    """The LM engine (Nielsen's SVD steps: the scaled problem is ill-conditioned, 1e-6 .. 1e-3) on rows z0
    (R, k + 10 + N), row i fitting canonical waypoints w[owner[i]]. ``hold``: a shape entry kept at its start
    (the gauge of :func:`gauge`); the returned state's z has it put back."""
    z0 = np.asarray(z0, dtype=np.float64)
    res = PlacedResiduals(mechanism, w, owner, link, hold, None if hold is None else z0[:, hold])
    state = E.solve(
        res, z0 if hold is None else np.delete(z0, hold, axis=1), max_nfev=max_nfev, strategy=E.Nielsen(),
        xtol=1e-15, ftol=0.0, fit_stop=fit_stop, stop_rules=stop_rules,
    )  # fmt: skip
    if hold is not None:
        state.z = np.insert(state.z, hold, z0[:, hold], axis=1)
    return state


def gauge(mechanism: Mechanism, link: int) -> int | None:
    """The shape entry the traced curve of a point on ``link`` does not see up to a rigid motion, or None.

    Goldberg 5R: frames 1, 2 (T_1 T_2, theta_1) hold Bennett A's (beta, alpha) only, so a point on link 1 or
    2 is blind to gamma; links 3 and 4 move against the ground as Bennett B's links (theta_3 + theta_1,
    theta_4, theta_5 depend on beta, gamma and the input only) and alpha only moves frame 0 against them,
    a rigid re-placement: their points' curves are blind to alpha up to the pose (measured: the world + free
    Jacobian's one null vector moves alpha and the pose only). Holding that entry removes the null direction.
    """
    if mechanism.name != "goldberg5r":
        return None
    return 2 if link in (1, 2) else 1


def jacobian(mechanism: Mechanism, w: np.ndarray, z: np.ndarray, link: int) -> np.ndarray:
    """The (3N, k + 10 + N) Jacobian of one row z against canonical waypoints w (N, 3) (for the DOF count)."""
    res = PlacedResiduals(mechanism, np.asarray(w)[None], np.zeros(1, dtype=int), link)
    cost, J, _ = res.evaluate(np.zeros(1, dtype=int), np.asarray(z, dtype=np.float64)[None])
    if not np.isfinite(cost[0]):
        raise ValueError("the design is not a feasible linkage of the family (no Jacobian)")
    return J[0]


__all__ = ["N_POSE", "STEP", "PlacedResiduals", "gauge", "jacobian", "refine"]
