"""The generic path scorer, compiled: one placed design of any family against N waypoints, free timing.

The algorithm of :func:`ocon_env.path.fit` (its one-design twin ``ocon_env.path.scalar._fit_one``): the
curve at ``n_samples`` uniform input angles, per waypoint the nearest sample and the vertex of the
quartic through it and its four neighbours (``samples._vertex_one``), then Newton steps on the angle
kept within one cell of that start, ``newton_steps`` always and up to ``_POLISH`` more while
``nearest._moving_one`` holds, the sample kept where it is nearer; residuals s R (p - y) in the world,
the relative RMS fit, and the analytic Jacobian (``jacobian._jacobian_one``'s assembly: shape and point
columns s R dp/d., log s: v = s R p, rotation: -[v]x J_l, translation: I; d/dtheta: s R p').

The family enters through its two compiled functions (:mod:`.signatures`), so the one kernel serves
Bennett and Goldberg 5R. A design is x = [shape (k), log s, q (3), r (3), t (3)]. Where the family's
numpy scorer differs from this algorithm (``ocon_env.family_path``: Gauss-Newton / secant steps, no
quartic), both converge to the same nearest point (tests/test_path_jit.py).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ..path.constants import _TINY, _TWO_PI, INFEASIBLE_FIT
from ..path.nearest import _CONTRACTION, _CONVERGED, _POLISH, _PREDICTED
from .rotation import rotation
from .signatures import MAX_CONSTS, POINT_SIZE


@njit(cache=True, inline="always")
def _moving(step, prev, pure, have_prev):
    if not step > _CONVERGED:
        return False
    if not have_prev:
        return True
    return not (pure and step <= _CONTRACTION * prev and step * step * step <= _PREDICTED * prev * prev)


@njit(cache=True)
def _vertex(dist, k, g):
    """Offset (cells) of the minimum near sample k from the distances at k - 2 .. k + 2 (``_vertex_one``)."""
    fm2, fm1, f0 = dist[(k - 2) % g], dist[(k - 1) % g], dist[k]
    fp1, fp2 = dist[(k + 1) % g], dist[(k + 2) % g]
    curv = fm1 - 2.0 * f0 + fp1
    xo = 0.0
    if curv > 0.0:
        xo = 0.5 * (fm1 - fp1) / (curv if curv > 1e-30 else 1e-30)
        xo = -0.5 if xo < -0.5 else (0.5 if xo > 0.5 else xo)
    qb = (16.0 * (fm1 + fp1) - 30.0 * f0 - fm2 - fp2) / 12.0
    qc = 0.5 * (fp2 - fm2) + (fm1 - fp1)
    qd = fm2 + fp2 - 4.0 * (fm1 + fp1) + 6.0 * f0
    qpp = qb + xo * (qc + 0.5 * qd * xo)
    if qpp > 0.0:
        qa = (fm2 - fp2 + 8.0 * (fp1 - fm1)) / 12.0
        qp = qa + xo * (qb + xo * (0.5 * qc + qd * xo / 6.0))
        xo -= qp / qpp
        xo = -0.5 if xo < -0.5 else (0.5 if xo > 0.5 else xo)
    return xo


@njit(cache=True)
def _newton(point_fn, cp, pp, y0, y1, y2, start, cell, newton_steps):
    """Newton on the angle from ``start``, kept within one cell (``nearest._newton_one``)."""
    th = start
    step, prev, pure, pure_last, have_step, have_prev = 0.0, 0.0, True, True, False, False
    for i in range(newton_steps + _POLISH):
        if i >= newton_steps and have_step and not _moving(step, prev, pure, have_prev):
            break
        if i >= newton_steps and not have_step:
            break
        point_fn(cp, th, 1, pp.ctypes)
        r0, r1, r2 = pp[0] - y0, pp[1] - y1, pp[2] - y2
        gn = pp[3] * pp[3] + pp[4] * pp[4] + pp[5] * pp[5]
        grad = r0 * pp[3] + r1 * pp[4] + r2 * pp[5]
        hess = gn + r0 * pp[6] + r1 * pp[7] + r2 * pp[8]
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
        have_prev = have_step
        prev, step = step, abs(new - th)
        have_step = True
        pure, pure_last = ok and pure_last, ok
        th = new
    return th


@njit(cache=True)
def score(consts_fn, point_fn, k, x, w, rho, n_samples, newton_steps, world, want_jac, theta, res, jac, jt):
    """One design x (k + 10,) against waypoints w (N, 3) of RMS radius rho: returns (fit, feasible) and
    fills theta (N,), res (N, 3) and, with ``want_jac``, jac (N, 3, k + 10) and jt (N, 3)
    (zeros where infeasible, as :func:`ocon_env.path.fit`)."""
    n = w.shape[0]
    nx = k + 10
    params = np.empty(k + 3)
    for i in range(k):
        params[i] = x[i]
    for i in range(3):
        params[k + i] = x[k + 1 + i]
    cbuf = np.empty(MAX_CONSTS)
    pp = np.empty(POINT_SIZE)
    ex = consts_fn(params.ctypes, cbuf.ctypes)
    s = math.exp(x[k]) if world else 1.0
    if ex >= 0.0 or not (s > 0.0 and s < math.inf):
        theta[:] = 0.0
        res[:] = 0.0
        if want_jac:
            jac[:] = 0.0
            jt[:] = 0.0
        return INFEASIBLE_FIT + max(ex, 0.0), False
    cp = cbuf.ctypes
    rot = np.empty(9)
    jl = np.empty(9)
    sr = np.empty(9)
    if world:
        rotation(x[k + 4], x[k + 5], x[k + 6], rot, jl, want_jac)
        for i in range(9):
            sr[i] = s * rot[i]
    else:
        for i in range(9):
            sr[i] = 1.0 if i % 4 == 0 else 0.0
    # the waypoints in the base frame, y = R^T (w - t) / s
    ys = np.empty((n, 3))
    for j in range(n):
        if world:
            d0, d1, d2 = w[j, 0] - x[k + 7], w[j, 1] - x[k + 8], w[j, 2] - x[k + 9]
            for i in range(3):
                ys[j, i] = (d0 * rot[i] + d1 * rot[3 + i] + d2 * rot[6 + i]) / s
        else:
            for i in range(3):
                ys[j, i] = w[j, i]
    g = n_samples
    cell = _TWO_PI / g
    dense = np.empty((g, 3))
    for i in range(g):
        point_fn(cp, _TWO_PI * i / g, 0, pp.ctypes)
        dense[i, 0], dense[i, 1], dense[i, 2] = pp[0], pp[1], pp[2]
    dist = np.empty(g)
    level = 2 if want_jac else 1
    sq = 0.0
    for j in range(n):
        y0, y1, y2 = ys[j, 0], ys[j, 1], ys[j, 2]
        kb = 0
        for i in range(g):
            e0, e1, e2 = dense[i, 0] - y0, dense[i, 1] - y1, dense[i, 2] - y2
            dist[i] = e0 * e0 + e1 * e1 + e2 * e2
            if dist[i] < dist[kb]:
                kb = i
        th_k = _TWO_PI * kb / g
        start = th_k + _vertex(dist, kb, g) * cell
        th = _newton(point_fn, cp, pp, y0, y1, y2, start, cell, newton_steps)
        point_fn(cp, th, level, pp.ctypes)
        dd = (pp[0] - y0) ** 2 + (pp[1] - y1) ** 2 + (pp[2] - y2) ** 2
        if dd > dist[kb]:  # the sample is nearer: keep it
            th = th_k
            point_fn(cp, th, level, pp.ctypes)
        theta[j] = th % _TWO_PI
        r0, r1, r2 = pp[0] - y0, pp[1] - y1, pp[2] - y2
        e0 = r0 * sr[0] + r1 * sr[1] + r2 * sr[2]
        e1 = r0 * sr[3] + r1 * sr[4] + r2 * sr[5]
        e2 = r0 * sr[6] + r1 * sr[7] + r2 * sr[8]
        res[j, 0], res[j, 1], res[j, 2] = e0, e1, e2
        sq += e0 * e0 + e1 * e1 + e2 * e2
        if want_jac:
            _jacobian_rows(k, pp, sr, jl, world, jac[j], jt[j], nx)
    return math.sqrt(sq / n) / rho, True


@njit(cache=True, inline="always")
def _mul(sr, a0, a1, a2, out, row_stride, col, m):
    """out[:, col] = s R (a0, a1, a2) for a (3, m) row block."""
    out[0, col] = sr[0] * a0 + sr[1] * a1 + sr[2] * a2
    out[1, col] = sr[3] * a0 + sr[4] * a1 + sr[5] * a2
    out[2, col] = sr[6] * a0 + sr[7] * a1 + sr[8] * a2


@njit(cache=True)
def _jacobian_rows(k, pp, sr, jl, world, jrow, jtrow, nx):
    """One waypoint's rows (3, k + 10) of d residual / d x and d residual / d theta (3,)."""
    jrow[:] = 0.0
    for c in range(k):
        _mul(sr, pp[9 + 3 * c], pp[10 + 3 * c], pp[11 + 3 * c], jrow, 0, c, nx)
    for c in range(3):
        o = 9 + 3 * k + 3 * c
        _mul(sr, pp[o], pp[o + 1], pp[o + 2], jrow, 0, k + 1 + c, nx)
    jtrow[0] = sr[0] * pp[3] + sr[1] * pp[4] + sr[2] * pp[5]
    jtrow[1] = sr[3] * pp[3] + sr[4] * pp[4] + sr[5] * pp[5]
    jtrow[2] = sr[6] * pp[3] + sr[7] * pp[4] + sr[8] * pp[5]
    if not world:
        return
    _mul(sr, pp[0], pp[1], pp[2], jrow, 0, k, nx)  # v = s R p
    v0, v1, v2 = jrow[0, k], jrow[1, k], jrow[2, k]
    # -[v]x J_l
    for c in range(3):
        l0, l1, l2 = jl[c], jl[3 + c], jl[6 + c]
        jrow[0, k + 4 + c] = v2 * l1 - v1 * l2
        jrow[1, k + 4 + c] = v0 * l2 - v2 * l0
        jrow[2, k + 4 + c] = v1 * l0 - v0 * l1
    for c in range(3):
        jrow[c, k + 7 + c] = 1.0


@njit(cache=True)
def score_serial(consts_fn, point_fn, k, x, w, rho, n_samples, newton_steps, world, want_jac, fit, ok, theta, res,
                 jac, jt):  # fmt: skip
    """:func:`score_batch` in this thread (small batches: a parallel region's start costs more than they do)."""
    for b in range(x.shape[0]):
        f, feasible = score(consts_fn, point_fn, k, x[b], w[b], rho[b], n_samples, newton_steps, world, want_jac,
                            theta[b], res[b], jac[b], jt[b])  # fmt: skip
        fit[b] = f
        ok[b] = feasible


@njit(cache=True, parallel=True)
def score_batch(consts_fn, point_fn, k, x, w, rho, n_samples, newton_steps, world, want_jac, fit, ok, theta, res,
                jac, jt):  # fmt: skip
    """:func:`score` over designs x (B, k + 10) and waypoints w (B, N, 3), parallel over designs."""
    for b in prange(x.shape[0]):
        f, feasible = score(consts_fn, point_fn, k, x[b], w[b], rho[b], n_samples, newton_steps, world, want_jac,
                            theta[b], res[b], jac[b], jt[b])  # fmt: skip
        fit[b] = f
        ok[b] = feasible
