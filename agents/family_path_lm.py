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

**Traced families** (Bricard: joint angles by arc-length continuation, :func:`traced`): a shape stencil
through ``Mechanism.link_frames`` would trace 2k + 1 new shapes per row and evaluation (~30 ms each), so
there every waypoint's whole configuration is unknown instead of its input angle (:class:`ClosureResiduals`):
``z = [shape (k), log s, q, r, t, joints (N x n)]``, residuals the 3N positions and the 12 entries of
``F_n - I`` at each waypoint (a local closure solve inside LM: nothing is traced in the loop, every
residual a plain D-H product). The count is unchanged (n joints less the closure's rank n - 1 leave one
unknown per waypoint); a solution's shape is traced once afterwards by the family's own scorer
(``ocon_env.family_path.fit``), which also checks that the configurations lie on the traced branch.
"""

from __future__ import annotations

import functools

import numpy as np

from ocon_env import path as P
from ocon_env.family_path import to_canonical
from ocon_env.family_path_env import random_problem
from ocon_env.mechanisms import Mechanism
from ocon_env.mechanisms.base import chain_frames
from ocon_env.mechanisms.bricard import Bricard
from ocon_env.mechanisms.continuation import closure
from ocon_env.placed import unground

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


def traced(mechanism: Mechanism) -> bool:
    """Whether the family's joint angles come from a traced continuation (its path LM solves the closure itself)."""
    return isinstance(unground(mechanism)[0], Bricard)


def _table_ok(mechanism: Mechanism, x: np.ndarray) -> np.ndarray:
    """Traced families: the shapes whose D-H table is valid (positive lengths, no parallel axes), without the
    trace that ``feasible`` runs (mobility is the scorer's check, afterwards)."""
    return unground(mechanism)[0]._cheap_ok(x)  # Bricard's own table test (bricard.py); nothing public does it alone


class ClosureResiduals(PlacedResiduals):
    """:class:`PlacedResiduals` of a traced family with each waypoint's configuration unknown (module docstring):
    rows ``z = [shape (k), log s, q, r, t, joints (N x n)]``, residuals ``[positions (3N), F_n - I (12N)]``.

    Jacobian: the positions as in :class:`PlacedResiduals` (joint j moves the point by z_{j-1} x (p - o_{j-1})
    for j <= link); the closure's joint columns exact (``continuation.closure``); both central differences
    in the shape (the table is linear in x, so only round-off and the h^2 term of the product enter) and the
    rotation vector.
    """

    weight = 1.0  # the closure entries' weight against the canonical positions

    def _evaluate(self, rows, z):
        M, k, n, link, nj = len(rows), self.k, self.n, self.link, self.m.n_joints
        width = k + N_POSE + n * nj
        cost, J, r = np.full(M, np.inf), np.zeros((M, 15 * n, width)), np.zeros((M, 15 * n))
        shape = z[:, :k]
        stencil = shape[:, None, :] + np.concatenate([np.zeros((1, k)), STEP * np.eye(k), -STEP * np.eye(k)])[None]
        ok = np.all(_table_ok(self.m, stencil), axis=1) & np.all(np.isfinite(z), axis=1) & (np.abs(z[:, k]) < 300.0)
        if not ok.any():
            return cost, J, r
        zi = z[ok]
        mi = len(zi)
        s = np.exp(zi[:, k])
        q, rv, t = zi[:, k + 1 : k + 4], zi[:, k + 4 : k + 7], zi[:, k + 7 : k + 10]
        th = zi[:, k + 10 :].reshape(mi, n, nj)
        dh = self.m.dh(stencil[ok])  # (M', 2k + 1, n_j, 3)
        f = chain_frames(dh[:, :, None], th[:, None])  # (M', 2k + 1, N, n_j + 1, 4, 4)
        fl = f[..., link, :3, :]
        p = np.einsum("msnij,mj->msni", fl[..., :3], q) + fl[..., 3]  # (M', 2k + 1, N, 3)
        p0, f0 = p[:, 0], f[:, 0]
        gap = (f[..., -1, :3, :] - np.eye(4)[:3]).reshape(mi, 2 * k + 1, n, 12)  # F_n - I
        rot = P.rotation_matrix(rv)
        eye = np.eye(3)
        turned = P.rotation_matrix(rv[:, None, :] + np.concatenate([STEP * eye, -STEP * eye])[None])
        sr = s[:, None, None] * rot
        world = np.einsum("mij,mnj->mni", sr, p0) + t[:, None, :]
        res = world - self.w[self.owner[rows[ok]]]  # (M', N, 3)
        Jp = np.zeros((mi, n, 3, width))
        Jp[..., :k] = np.einsum("mij,msnj->mnis", sr, (p[:, 1 : k + 1] - p[:, k + 1 :]) / (2.0 * STEP))
        Jp[..., k] = world - t[:, None, :]
        Jp[..., k + 1 : k + 4] = np.einsum("mij,mnjl->mnil", sr, fl[:, 0, :, :, :3])
        dr = (turned[:, :3] - turned[:, 3:]) / (2.0 * STEP)
        Jp[..., k + 4 : k + 7] = s[:, None, None, None] * np.einsum("mlij,mnj->mnil", dr, p0)
        Jp[..., k + 7 : k + 10] = eye
        Jc = np.zeros((mi, n, 12, width))
        Jc[..., :k] = np.moveaxis((gap[:, 1 : k + 1] - gap[:, k + 1 :]) / (2.0 * STEP), 1, -1)
        _, cj = closure(dh[:, 0, None], th)  # (M', N, 12, n_j): exact
        for w_ in range(n):
            cols = slice(k + 10 + w_ * nj, k + 10 + (w_ + 1) * nj)
            Jc[:, w_, :, cols] = cj[:, w_]
            for j in range(link):  # joint j + 1 turns frames j + 1 .. about the z of frame j
                v = np.cross(f0[:, w_, j, :3, 2], p0[:, w_] - f0[:, w_, j, :3, 3])
                Jp[:, w_, :, k + 10 + w_ * nj + j] = np.einsum("mij,mj->mi", sr, v)
        rk = np.concatenate([res.reshape(mi, 3 * n), self.weight * gap[:, 0].reshape(mi, 12 * n)], axis=1)
        Jk = np.concatenate([Jp.reshape(mi, 3 * n, width), self.weight * Jc.reshape(mi, 12 * n, width)], axis=1)
        cost[ok], J[ok], r[ok] = np.sum(rk * rk, axis=1), Jk, rk
        bad = ~np.isfinite(cost) | ~np.all(np.isfinite(J), axis=(1, 2))
        cost[bad], J[bad], r[bad] = np.inf, 0.0, 0.0
        return cost, J, r


def with_joints(mechanism: Mechanism, z: np.ndarray) -> np.ndarray:
    """Rows in the input-angle layout ``[design (k + 10), theta (N)]`` -> a traced family's joint layout
    ``[design, joints (N x n)]`` (the family's configurations at those angles, on its traced branch)."""
    k = mechanism.shape_space.size
    q = mechanism.joint_angles(z[:, None, :k], z[:, k + 10 :])  # (R, N, n)
    return np.concatenate([z[:, : k + 10], q.reshape(len(z), -1)], axis=1)


def input_angles(mechanism: Mechanism, z: np.ndarray) -> np.ndarray:
    """Each row's waypoint input angles (R, N), from either layout."""
    k = mechanism.shape_space.size
    tail = z[:, k + 10 :]
    if traced(mechanism):
        return tail.reshape(len(z), -1, mechanism.n_joints)[..., mechanism.input_joint]
    return tail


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
    (the gauge of :func:`gauge`); the returned state's z has it put back. A traced family (:func:`traced`) runs
    :class:`ClosureResiduals`: rows in the input-angle layout are given their joints first (:func:`with_joints`),
    and the state's z is in the joint layout."""
    z0 = np.asarray(z0, dtype=np.float64)
    w = np.asarray(w, dtype=np.float64)
    kind = PlacedResiduals
    if traced(mechanism):
        kind = ClosureResiduals
        if z0.shape[1] == mechanism.shape_space.size + N_POSE + w.shape[1]:
            z0 = with_joints(mechanism, z0)
    res = kind(mechanism, w, owner, link, hold, None if hold is None else z0[:, hold])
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
    Any other family or ground: the entry is measured (:func:`measured_gauge`).
    """
    if mechanism.name == "goldberg5r":
        return 2 if link in (1, 2) else 1
    return measured_gauge(mechanism, int(link))


GAUGE_N = 9  # waypoints of the problem the gauge is measured on: more equations than unknowns for every family
_GAUGE_SHARE = 0.1  # a null vector whose shape part is below this share moves the pose only: no shape gauge


@functools.lru_cache(maxsize=64)
def measured_gauge(mechanism: Mechanism, link: int) -> int | None:
    """The shape entry to hold for a point on ``link``, measured: at the true design of one generated problem
    (seed 0, :data:`GAUGE_N` waypoints) the world + free Jacobian's null vectors; where there is one with a
    shape part, the entry it moves most, kept only if holding it lowers the nullity by one. Links 1 and n - 1
    turn about a ground axis (their points trace circles: no generated problem, no gauge measured)."""
    if not 2 <= link <= mechanism.n_joints - 2:
        return None
    pr = random_problem(mechanism, np.random.default_rng(0), GAUGE_N, link=link)
    canon = P.canonicalize(pr["wp"])
    z = np.r_[to_canonical(mechanism, canon, pr["x"]), pr["theta"]]
    J = jacobian(mechanism, canon.points, z, link)
    sv, vt = scaled_svd(J)
    rank = int(np.sum(sv > RANK_RTOL))
    if rank == J.shape[1]:
        return None
    k = mechanism.shape_space.size
    null = vt[rank:]
    v = null[np.argmax(np.linalg.norm(null[:, :k], axis=1))]
    if np.linalg.norm(v[:k]) < _GAUGE_SHARE:
        return None
    entry = int(np.argmax(np.abs(v[:k])))
    held, _ = scaled_svd(np.delete(J, entry, axis=1))
    return entry if int(np.sum(held > RANK_RTOL)) == rank else None


RANK_RTOL = 1e-10
"""A singular value of the column-scaled Jacobian (:func:`scaled_svd`) below this is zero. Measured on generated
problems of every family: the exact null directions read 2e-13 .. 1e-11 (the finite-difference columns' error),
the smallest genuine ones 1e-9 .. 1e-2 (the lowest at nearly degenerate waypoint sets)."""


def scaled_svd(J: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Singular values (relative to the largest) and right singular vectors of J with its columns scaled to unit
    norm: the unknowns mix angles, lengths, a log scale and (traced families) joint angles, so an unscaled
    spectrum puts a unit's size, not a dependence, at its low end; the nullity does not change. The vectors are
    in the scaled columns (a null vector's support is what :func:`measured_gauge` reads)."""
    norm = np.linalg.norm(J, axis=0)
    _, sv, vt = np.linalg.svd(J / np.where(norm > 0.0, norm, 1.0))
    return sv / sv[0], vt


def jacobian(mechanism: Mechanism, w: np.ndarray, z: np.ndarray, link: int) -> np.ndarray:
    """The Jacobian of one row z against canonical waypoints w (N, 3) (for the DOF count): (3N, k + 10 + N);
    a traced family's (15N, k + 10 + nN) of :class:`ClosureResiduals` (z in either layout), whose nullity is the
    same (each waypoint's closure block has rank n - 1 in its joints on the mobile curve)."""
    z = np.asarray(z, dtype=np.float64)[None]
    kind = PlacedResiduals
    if traced(mechanism):
        kind = ClosureResiduals
        if z.shape[1] == mechanism.shape_space.size + N_POSE + len(w):
            z = with_joints(mechanism, z)
    res = kind(mechanism, np.asarray(w)[None], np.zeros(1, dtype=int), link)
    cost, J, _ = res.evaluate(np.zeros(1, dtype=int), z)
    if not np.isfinite(cost[0]):
        raise ValueError("the design is not a feasible linkage of the family (no Jacobian)")
    return J[0]


__all__ = ["N_POSE", "STEP", "ClosureResiduals", "PlacedResiduals", "gauge", "input_angles", "jacobian",
           "measured_gauge", "refine", "traced", "with_joints"]  # fmt: skip
