"""The nearest point of a design's curve to each waypoint: the dense search, then Newton on theta1.

:func:`_free_phases` (free and ordered timing) and :func:`_timed_phases` (one unknown phase) are what
the scorer calls. Each phase takes Newton steps from its dense start, kept within one sample cell of
it, then a few more only while it still moves (:func:`_moving`); the last few are finished one by one
in scalar arithmetic (:func:`_newton_one`, also the one-design scorer's Newton).
"""

from __future__ import annotations

import numpy as np

from .constants import _TINY, _TWO_PI
from .curve import _N_CURVE, _Rows
from .kernel import KERNEL
from .samples import _dense, _grid

_newton_sums = KERNEL.newton_sums  # (r.p', p'.p' + r.p'', p'.p') at phases theta: the kernel's theta1 derivatives


def _newton_step(grad, hess, gn):
    """grad / h with h the Hessian, or the Gauss-Newton term where the Hessian is not positive (not at a
    minimum yet); also whether it was the Hessian (a pure Newton step)."""
    pure = hess > 1e-3 * gn
    h = np.where(pure, hess, gn)
    np.maximum(h, _TINY, out=h)
    return np.divide(grad, h, out=h), pure


_POLISH = 6  # extra Newton steps at most, only where the phase has not converged
_CONVERGED = 1e-12  # rad: a Newton step below this leaves a distance error of ~ |p'| 1e-12
_PREDICTED = 1e-15  # rad: a predicted next step below this (the round-off of theta, 2 pi eps) is not taken
_CONTRACTION = 1e-3  # |last step| / |step before| at most, for the prediction to be trusted


def _newton_update(c: _Rows, theta, cell):
    """One clipped Newton step: (new theta, |step|, pure) with pure = a Newton (not Gauss-Newton) step
    that the cell did not clip (only such steps converge quadratically)."""
    grad, hess, gn = _newton_sums(theta, c)
    new, pure = _newton_step(grad, hess, gn)
    np.subtract(theta, new, out=new)
    new -= c.start
    pure &= np.abs(new) < cell
    np.minimum(new, cell, out=new)
    np.maximum(new, -cell, out=new)
    new += c.start
    step = new - theta
    np.abs(step, out=step)
    return new, step, pure


def _moving(step, prev, pure):
    """Phases that need another step: the last step exceeded 1e-12 rad, and quadratic convergence
    does not predict the next one below 1e-15 rad. Two pure Newton steps with |d_k| <= 1e-3 |d_k-1|
    are in the quadratic regime, e_k+1 = M e_k^2 with M ~ d_k / d_k-1^2, so the next step is about
    d_k^3 / d_k-1^2 (measured at 4096 x 8 random phases: where this stops, the step it skips is
    <= 2e-14 rad, the round-off of evaluating the step; own-waypoint fits stay <= 1.3e-14)."""
    moving = step > _CONVERGED
    if prev is not None:
        s3 = step * step
        s3 *= step
        predicted = step <= _CONTRACTION * prev
        predicted &= s3 <= _PREDICTED * prev * prev
        predicted &= pure
        moving &= ~predicted
    return moving


_SCALAR_POLISH = 8  # phases still moving at most, to finish them in scalar arithmetic (:func:`_newton_one`)


def _newton(ph: _Rows, newton_steps: int, cell: float) -> np.ndarray:
    """Phases (M,) from ``ph.start``: ``newton_steps`` Newton steps on every phase, each phase kept within
    one sample cell of its start, then up to ``_POLISH`` more on the phases still moving (:func:`_moving`),
    gathered (all their rows in one call) each time some converge, and the last few finished one by one."""
    theta = ph.start
    cur, idx = ph, None
    step = prev = pure = pure_last = None
    for i in range(newton_steps + _POLISH):
        if i >= newton_steps:
            if step is None:  # newton_steps = 0: the dense result as it is
                break
            todo = _moving(step, prev, pure)
            count = np.count_nonzero(todo)
            if count == 0:
                break
            if count <= _SCALAR_POLISH:  # the last few one by one, in scalar arithmetic
                sel = np.flatnonzero(todo)
                at = (sel if idx is None else idx[sel]).tolist()
                rows = cur.rows[:, sel].T.tolist()
                th = theta[at].tolist()
                st, pu, pl = step[sel].tolist(), pure[sel].tolist(), pure_last[sel].tolist()
                pv = [None] * count if prev is None else prev[sel].tolist()
                left = newton_steps + _POLISH - i
                for j, r in enumerate(rows):
                    c, (y0, y1, y2, start) = r[:_N_CURVE], r[_N_CURVE:]
                    theta[at[j]] = _newton_one(c, y0, y1, y2, start, cell, th[j], st[j], pv[j], pu[j], pl[j], left, 0)
                break
            if count < todo.size:
                sel = np.flatnonzero(todo)
                idx = sel if idx is None else idx[sel]
                cur = cur.take(sel)
                step, pure_last = step[sel], pure_last[sel]
        th = cur.start if i == 0 else (theta if idx is None else theta[idx])
        new, new_step, new_pure = _newton_update(cur, th, cell)
        prev, step = step, new_step
        pure = new_pure if pure_last is None else new_pure & pure_last
        pure_last = new_pure
        if idx is None:
            theta = new
        else:
            theta[idx] = new
    return theta if theta is not ph.start else theta.copy()


def _free_phases(shape: _Rows, ph: _Rows, y4, n_samples: int, newton_steps: int, ordered: bool):
    """(theta (M,) in [0, 2 pi), the curve rows at theta (the kernel's ``curve``)) nearest each waypoint.

    Dense samples (:func:`_dense`), the vertex of the interpolant through the best sample and its neighbours,
    then Newton (:func:`_newton`). The sample wins where it is nearer.
    """
    k, off, lim = _dense(shape, y4, ph, n_samples, ordered)
    grid = _grid(n_samples)
    cell = _TWO_PI / n_samples
    np.multiply(off, cell, out=ph.start)
    ph.start += grid.theta[k]
    theta = _newton(ph, newton_steps, cell)
    pts = KERNEL.curve(theta, ph)
    r = pts[:3] - ph.rows[_N_CURVE : _N_CURVE + 3]
    r *= r
    dist = r.sum(axis=0)
    cand = dist > lim
    if cand.any():
        idx = np.flatnonzero(cand)
        kc = k[idx]
        sub = ph.take(idx)
        q = KERNEL.curve(None, sub, trig=(grid.c1[kc], grid.s1[kc], grid.ch[kc], grid.sh[kc]))
        worse = dist[idx] > (q[0] - sub.y0) ** 2 + (q[1] - sub.y1) ** 2 + (q[2] - sub.y2) ** 2
        if worse.any():
            j = idx[worse]
            theta[j] = grid.theta[kc[worse]]
            pts[:, j] = q[:, worse]
    return np.mod(theta, _TWO_PI), pts


def _timed_phases(shape: _Rows, ph: _Rows, y4, delta, n_samples, newton_steps):
    """(theta (M,) = phase + delta, phase (B,), the curve rows at theta), the phase minimizing the summed
    squared distance: dense samples of the phase, the parabola's vertex, then Newton on the phase."""
    grid = _grid(n_samples)
    b, n = delta.shape
    # the samples theta1 = theta_g + delta_j, (B, N, G), their half-angle cos and sin by the addition rule
    half = 0.5 * delta
    cd, sd = np.cos(half)[..., None], np.sin(half)[..., None]
    ch = grid.ch * cd
    ch -= grid.sh * sd
    sh = grid.sh * cd
    sh += grid.ch * sd
    dense = KERNEL.curve(None, shape.broadcast(2), trig=(ch, sh))  # (12, B, N, G)
    d = (dense[0] - y4[..., 0:1]) ** 2
    d += (dense[1] - y4[..., 1:2]) ** 2
    d += (dense[2] - y4[..., 2:3]) ** 2
    d = np.add.reduce(d, axis=1)  # (B, G)
    kbest = np.argmin(d, axis=1)
    cell = _TWO_PI / n_samples
    idx = kbest + np.arange(0, b * n_samples, n_samples)
    d = d.reshape(-1)
    d0 = d[idx]
    dm = d[idx + np.where(kbest == 0, n_samples - 1, -1)]
    dp = d[idx + np.where(kbest == n_samples - 1, 1 - n_samples, 1)]
    curv = dm - 2.0 * d0 + dp
    # the parabola's vertex, 0 where it opens downward
    offset = np.maximum(curv, 1e-30)
    np.divide(0.5 * (dm - dp), offset, out=offset)
    np.minimum(offset, 0.5, out=offset)
    np.maximum(offset, -0.5, out=offset)
    offset[curv <= 0.0] = 0.0
    start = offset * cell
    start += grid.theta[kbest]
    phase = start
    dflat = delta.reshape(-1)
    sums = np.empty((3, b * n))
    for i in range(newton_steps + _POLISH):  # the polish steps only while some phase still moves
        theta = phase.repeat(n)
        theta += dflat
        _newton_sums(theta, ph, out=sums)
        grad, hess, gn = np.add.reduce(sums.reshape(3, b, n), axis=2)
        step, _ = _newton_step(grad, hess, gn)
        new = phase - step
        new -= start
        np.minimum(new, cell, out=new)
        np.maximum(new, -cell, out=new)
        new += start
        moved = np.abs(new - phase).max()
        phase = new
        if i + 1 >= newton_steps and moved <= _CONVERGED:
            break
    theta = phase.repeat(n)
    theta += dflat
    pts = KERNEL.curve(theta, ph)
    r = pts[:3] - ph.rows[_N_CURVE : _N_CURVE + 3]
    r *= r
    worse = r.reshape(3, b, n).sum(axis=(0, 2)) > d0
    if worse.any():  # the sample's phase and points
        phase = np.where(worse, grid.theta[kbest], phase)
        rows_w = np.flatnonzero(worse)
        pts.reshape(-1, b, n)[:, rows_w] = dense[:, rows_w, :, kbest[rows_w]].transpose(1, 0, 2)
    phase = np.mod(phase, _TWO_PI)
    return np.mod(phase.repeat(n) + dflat, _TWO_PI), phase, pts


# -- one design, lean (the environment's hot path, and fit's for the smallest batches) ----------------


def _newton_one(c, y0, y1, y2, start, cell, th, step, prev, pure, pure_last, todo, must):
    """:func:`_newton` on one phase in scalar arithmetic (``c``: its constants, _SHAPE_ROWS[:_N_CURVE]),
    from the state (th, |last step|, |the one before|, pure, pure_last): up to ``todo`` more steps,
    the first ``must`` of them always, the others while :func:`_moving` holds. Returns theta."""
    sums = KERNEL.newton_sums_one
    for i in range(todo):
        if i >= must and not _moving_one(step, prev, pure):
            break
        grad, hess, gn = sums(c, th, y0, y1, y2)  # _newton_sums / _newton_update, one phase
        ok = hess > 1e-3 * gn
        hh = hess if ok else gn
        new = th - grad / (hh if hh > _TINY else _TINY) - start
        if new < -cell:
            new, ok = -cell, False
        elif new > cell:
            new, ok = cell, False
        elif new == -cell or new == cell:
            ok = False
        new += start
        prev, step = step, abs(new - th)
        pure, pure_last = ok and pure_last, ok
        th = new
    return th


def _moving_one(step, prev, pure) -> bool:
    """:func:`_moving` of one phase."""
    if step is None:
        return True
    if not step > _CONVERGED:
        return False
    return prev is None or not (pure and step <= _CONTRACTION * prev and step * step * step <= _PREDICTED * prev * prev)
