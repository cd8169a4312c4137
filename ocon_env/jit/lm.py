"""Levenberg-Marquardt over (problem, start) rows, compiled: ``agents.path_local.lm_batch``'s Nielsen solve.

Each row moves in Bennett's Gate-1-safe coordinates (:func:`.bennett.design_vector`) with the phases
projected out (``agents.path_coordinates.projected_jacobian``: each waypoint's tangent component
removed), residuals / rho. One iteration, as ``agents.lm_engine.solve``: every running row proposes
the Nielsen step from the SVD of its column-scaled Jacobian (y = V s c / (s^2 + lam), c = U^T (-r),
z moves by D^-1 y), scores it, accepts it when the cost drops with a gain ratio above ``min_gain``,
updates its damping (lam *= max(1/3, 1 - (2 gain - 1)^3) on acceptance, else lam *= nu, nu *= 2) and
takes the engine's stopping tests (fit, step, flat cost, stalled, budget; ``Status`` values); then
the stop rules (EnoughSolved over each problem's rows, FitStalls per row) and the fold crossing
(``agents.path_coordinates.FoldCrossing``) run, as the engine's rules and hook do. Rows are
independent inside an iteration, so the per-row work runs in parallel (``prange``); the iterations
stay in lock step so the rules see what the engine's see.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .bennett import design_vector
from .scorer import score

# agents.lm_engine.Status values (the engine owns the names; tests check the two agree)
RUNNING, FIT_STOP, XTOL, FTOL, STALLED, MAX_NFEV, NOT_FINITE, ENOUGH_SOLVED, FIT_STALLS = range(9)
LAM_MAX = 1e16  # agents.lm_engine._LAM_MAX
FOLD = 1e-2  # agents.path_coordinates.FOLD
FOLD_LOSS = 4.0  # agents.path_coordinates.FOLD_LOSS


@njit(cache=True)
def evaluate(consts_fn, point_fn, w, rho, z, branch, free, world, n_samples, newton_steps, r, jac):
    """Residuals / rho r (3N,) and the projected Jacobian jac (3N, len(free)) of one row at full coordinates
    z (12,) on ``branch``; returns the cost 0.5 |r|^2 (inf, r and jac 0, where anything is not finite)."""
    n = w.shape[0]
    x = np.empty(12)
    j2 = np.empty(4)
    design_vector(z, branch, x, j2)
    theta = np.empty(n)
    res = np.empty((n, 3))
    jx = np.empty((n, 3, 12))
    jt = np.empty((n, 3))
    score(consts_fn, point_fn, 2, x, w, rho, n_samples, newton_steps, world, True, theta, res, jx, jt)
    nf = free.shape[0]
    ok = True
    cost = 0.0
    col = np.empty(12)
    for j in range(n):
        t0, t1, t2 = jt[j, 0], jt[j, 1], jt[j, 2]
        norm = max(math.sqrt(t0 * t0 + t1 * t1 + t2 * t2), 1e-300)
        t0, t1, t2 = t0 / norm, t1 / norm, t2 / norm
        for c in range(12):
            col[c] = t0 * jx[j, 0, c] + t1 * jx[j, 1, c] + t2 * jx[j, 2, c]
        for i in range(3):
            ti = t0 if i == 0 else (t1 if i == 1 else t2)
            row = 3 * j + i
            ri = res[j, i] / rho
            r[row] = ri
            cost += ri * ri
            p0 = jx[j, i, 0] - ti * col[0]
            p1 = jx[j, i, 1] - ti * col[1]
            for f in range(nf):
                c = free[f]
                if c == 0:
                    v = p0 * j2[0] + p1 * j2[2]
                elif c == 1:
                    v = p0 * j2[1] + p1 * j2[3]
                else:
                    v = jx[j, i, c] - ti * col[c]
                v /= rho
                jac[row, f] = v
                if not math.isfinite(v):
                    ok = False
            if not math.isfinite(ri):
                ok = False
    if not (ok and math.isfinite(cost)):
        r[:] = 0.0
        jac[:] = 0.0
        return math.inf
    return 0.5 * cost


@njit(cache=True, inline="always")
def _fit(cost, n):
    return math.sqrt(2.0 * cost / n)


@njit(cache=True)
def _colnorms_max(jac, scale, first):
    m, nf = jac.shape
    for f in range(nf):
        s = 0.0
        for i in range(m):
            s += jac[i, f] * jac[i, f]
        s = math.sqrt(s)
        if first:
            scale[f] = s if s > 0.0 else 1.0
        elif s > scale[f]:
            scale[f] = s


@njit(cache=True)
def _qr_r(a, b, rr, qb):
    """Householder QR of a (m, n), m >= n: the triangle R into rr (n, n) and Q^T b into qb (n,)."""
    m, n = a.shape
    work = a.copy()
    bb = b.copy()
    hv = np.empty(m)
    for k in range(n):
        norm = 0.0
        for i in range(k, m):
            norm += work[i, k] * work[i, k]
        norm = math.sqrt(norm)
        if norm == 0.0:
            continue
        alpha = -norm if work[k, k] >= 0.0 else norm
        vn = 0.0
        for i in range(k, m):
            hv[i] = work[i, k]
        hv[k] -= alpha
        for i in range(k, m):
            vn += hv[i] * hv[i]
        if vn == 0.0:
            continue
        for j in range(k, n):
            d = 0.0
            for i in range(k, m):
                d += hv[i] * work[i, j]
            d *= 2.0 / vn
            for i in range(k, m):
                work[i, j] -= d * hv[i]
        d = 0.0
        for i in range(k, m):
            d += hv[i] * bb[i]
        d *= 2.0 / vn
        for i in range(k, m):
            bb[i] -= d * hv[i]
    for i in range(n):
        qb[i] = bb[i]
        for j in range(n):
            rr[i, j] = work[i, j] if j >= i else 0.0


@njit(cache=True)
def _jacobi_svd(a, wcols, v, warm):
    """One-sided Jacobi (Hestenes) SVD of a square a (n, n): wcols = a V with orthogonal columns (the
    singular values are their norms), V (n, n) orthogonal. ``warm``: start from the V passed in (the
    last accepted iterate's: LM's Jacobian moves little, so it needs fewer sweeps). The step needs
    only the singular values and (a V)^T b, which the triangle R of J = Q R gives with Q^T b: the SVD
    of R is that of J with U = Q U_R (LAPACK's gesdd took 48 us on an 18 x 12 matrix here)."""
    n = a.shape[0]
    if warm:
        for i in range(n):
            for j in range(n):
                acc = 0.0
                for k in range(n):
                    acc += a[i, k] * v[k, j]
                wcols[i, j] = acc
    else:
        wcols[:, :] = a
        v[:, :] = 0.0
        for i in range(n):
            v[i, i] = 1.0
    nrm = np.empty(n)
    for _ in range(60):
        for j in range(n):
            acc = 0.0
            for i in range(n):
                acc += wcols[i, j] * wcols[i, j]
            nrm[j] = acc
        rotated = False
        for p in range(n - 1):
            for q in range(p + 1, n):
                ga = 0.0
                for i in range(n):
                    ga += wcols[i, p] * wcols[i, q]
                al, be = nrm[p], nrm[q]
                if ga == 0.0 or not abs(ga) > _JACOBI_TOL * math.sqrt(al * be):
                    continue
                rotated = True
                zeta = (be - al) / (2.0 * ga)
                t = (1.0 if zeta >= 0.0 else -1.0) / (abs(zeta) + math.sqrt(1.0 + zeta * zeta))
                c = 1.0 / math.sqrt(1.0 + t * t)
                sn = c * t
                nrm[p], nrm[q] = al - t * ga, be + t * ga
                for i in range(n):
                    wp, wq = wcols[i, p], wcols[i, q]
                    wcols[i, p], wcols[i, q] = c * wp - sn * wq, sn * wp + c * wq
                    vp, vq = v[i, p], v[i, q]
                    v[i, p], v[i, q] = c * vp - sn * vq, sn * vp + c * vq
        if not rotated:
            break


_JACOBI_TOL = 1e-15  # columns count as orthogonal once |cos| between them is below this (round-off)


@njit(cache=True)
def _iterate(consts_fn, point_fn, w, rho, z, branch, free, world, n_samples, newton_steps, cost, jac, r, scale,
             lam, nu, nfev, nit, status, max_nfev, xtol, ftol, fit_stop, min_gain, wcols, v, qtr, fresh):  # fmt: skip
    """One iteration of one running row (step, trial, accept, damping, stopping tests). The SVD of the
    column-scaled Jacobian (wcols, v) is recomputed only where ``fresh[0]`` says the Jacobian moved (a
    rejected step keeps J and D: the engine's SVD of the same matrix)."""
    m, nf = jac.shape
    n = w.shape[0]
    js = np.empty((m, nf))
    for i in range(m):
        for f in range(nf):
            js[i, f] = jac[i, f] / scale[f]
    if fresh[0]:  # the SVD of R, J D^-1 = Q R, and Q^T (-r)
        rr = np.empty((nf, nf))
        _qr_r(js, -r, rr, qtr)
        _jacobi_svd(rr, wcols, v, nit[0] > 0)
        fresh[0] = False
    y = np.zeros(nf)
    for a in range(nf):
        s2, sc = 0.0, 0.0  # sigma^2 and sigma c = (R V)_a . Q^T (-r)
        for i in range(nf):
            s2 += wcols[i, a] * wcols[i, a]
            sc += wcols[i, a] * qtr[i]
        if s2 > 0.0:
            coef = sc / (s2 + lam[0])
            for f in range(nf):
                y[f] += v[f, a] * coef
    pred = 0.0
    for f in range(nf):
        gsf = 0.0
        for i in range(m):
            gsf += js[i, f] * r[i]
        pred += y[f] * (lam[0] * y[f] - gsf)
    pred *= 0.5
    zt = z.copy()
    finite = True
    for f in range(nf):
        zt[free[f]] = z[free[f]] + y[f] / scale[f]
        if not math.isfinite(zt[free[f]]):
            finite = False
    rt = np.zeros(m)
    jtr = np.zeros((m, nf))
    new_cost = math.inf
    if finite:
        new_cost = evaluate(consts_fn, point_fn, w, rho, zt, branch, free, world, n_samples, newton_steps, rt, jtr)
        nfev[0] += 1
    nit[0] += 1
    actual = cost[0] - new_cost
    gain = actual / pred if pred > 0.0 else -1.0
    accept = math.isfinite(new_cost) and actual > 0.0 and gain > min_gain
    if accept:
        for f in range(nf):
            z[free[f]] = zt[free[f]]
        cost[0] = new_cost
        jac[:, :] = jtr
        r[:] = rt
        _colnorms_max(jac, scale, False)
        fresh[0] = True
        lam[0] *= max(1.0 / 3.0, 1.0 - (2.0 * gain - 1.0) ** 3)
        lam[0] = max(lam[0], 1e-300)
        nu[0] = 2.0
    else:
        lam[0] *= nu[0]
        nu[0] *= 2.0
    stalled = lam[0] > LAM_MAX
    ynorm, size = 0.0, 0.0
    for f in range(nf):
        ynorm += y[f] * y[f]
        size += (scale[f] * z[free[f]]) ** 2
    small_step = accept and math.sqrt(ynorm) <= xtol * (math.sqrt(size) + xtol)
    c = cost[0]
    flat = accept and actual <= ftol * c and pred <= ftol * c
    if accept and _fit(c, n) <= fit_stop:
        st = FIT_STOP
    elif small_step:
        st = XTOL
    elif flat:
        st = FTOL
    else:
        st = RUNNING
    if st == RUNNING and stalled:
        st = STALLED
    if st == RUNNING and nfev[0] >= max_nfev:
        st = MAX_NFEV
    status[0] = st


@njit(cache=True)
def _fold(consts_fn, point_fn, w, rho, z, branch, free, world, n_samples, newton_steps, cost, jac, r, scale, nfev,
          status, tried, stuck, max_nfev, fresh):  # fmt: skip
    """The fold crossing (``FoldCrossing``) of one row that iterated."""
    st = status[0]
    if not (st == RUNNING or st == XTOL or st == FTOL or st == STALLED):
        return
    near, meet = abs(math.cos(z[1])), z[0] >= 0.0
    stopped = st != RUNNING
    again = (near < FOLD and stuck[0] < 2) if stopped else near < tried[0]
    if not (meet and again and nfev[0] < max_nfev):
        return
    if not stopped:
        tried[0] = 0.5 * near
    if stopped:
        stuck[0] += 1
    m, nf = jac.shape
    rf = np.zeros(m)
    jf = np.zeros((m, nf))
    flipped = 1 - branch[0]
    cf = evaluate(consts_fn, point_fn, w, rho, z, flipped, free, world, n_samples, newton_steps, rf, jf)
    nfev[0] += 1
    if cf < cost[0] or (stopped and cf <= FOLD_LOSS * cost[0]):
        branch[0] = flipped
        cost[0] = cf
        jac[:, :] = jf
        r[:] = rf
        _colnorms_max(jac, scale, False)
        fresh[0] = True
        status[0] = MAX_NFEV if nfev[0] >= max_nfev else RUNNING


@njit(cache=True, parallel=True)
def _iterate_par(idx, fns, w, rho, prob, z, branch, free, world, samples, steps, st, ints, opts):
    for a in prange(idx.size):
        _iterate_row(idx[a], fns, w, rho, prob, z, branch, free, world, samples, steps, st, ints, opts)


@njit(cache=True)
def _iterate_ser(idx, fns, w, rho, prob, z, branch, free, world, samples, steps, st, ints, opts):
    for a in range(idx.size):
        _iterate_row(idx[a], fns, w, rho, prob, z, branch, free, world, samples, steps, st, ints, opts)


@njit(cache=True, parallel=True)
def _fold_par(idx, fns, w, rho, prob, z, branch, free, world, samples, steps, st, ints, opts):
    for a in prange(idx.size):
        _fold_row(idx[a], fns, w, rho, prob, z, branch, free, world, samples, steps, st, ints, opts)


@njit(cache=True)
def _fold_ser(idx, fns, w, rho, prob, z, branch, free, world, samples, steps, st, ints, opts):
    for a in range(idx.size):
        _fold_row(idx[a], fns, w, rho, prob, z, branch, free, world, samples, steps, st, ints, opts)


@njit(cache=True)
def _iterate_row(i, fns, w, rho, prob, z, branch, free, world, samples, steps, st, ints, opts):
    cost, jac, r, scale, lam, nu, mark, tried, wcols, vmat, qtr = st
    nfev, nit, status, stuck, fresh = ints
    max_nfev, xtol, ftol, fit_stop, min_gain = opts[0], opts[1], opts[2], opts[3], opts[4]
    b = prob[i]
    _iterate(fns[0], fns[1], w[b], rho[b], z[i], branch[i : i + 1], free, world, samples, steps, cost[i : i + 1],
             jac[i], r[i], scale[i], lam[i : i + 1], nu[i : i + 1], nfev[i : i + 1], nit[i : i + 1],
             status[i : i + 1], int(max_nfev), xtol, ftol, fit_stop, min_gain, wcols[i], vmat[i], qtr[i],
             fresh[i : i + 1])  # fmt: skip


@njit(cache=True)
def _fold_row(i, fns, w, rho, prob, z, branch, free, world, samples, steps, st, ints, opts):
    cost, jac, r, scale, lam, nu, mark, tried, wcols, vmat, qtr = st
    nfev, nit, status, stuck, fresh = ints
    b = prob[i]
    _fold(fns[0], fns[1], w[b], rho[b], z[i], branch[i : i + 1], free, world, samples, steps, cost[i : i + 1],
          jac[i], r[i], scale[i], nfev[i : i + 1], status[i : i + 1], tried[i : i + 1], stuck[i : i + 1],
          int(opts[0]), fresh[i : i + 1])  # fmt: skip


@njit(cache=True)
def _rules(idx, rows, prob, n, st, ints, stop_after, solved_fit, window, factor):
    """The engine's stop rules after an iteration: EnoughSolved over ``rows`` (whole problems), FitStalls on
    the rows that iterated (``idx``)."""
    cost, mark = st[0], st[6]
    nit, status = ints[1], ints[2]
    if stop_after > 0:
        solved = np.zeros(prob.max() + 1, dtype=np.int64)
        for i in rows:
            if _fit(cost[i], n) <= solved_fit:
                solved[prob[i]] += 1
        for i in rows:
            if status[i] == RUNNING and solved[prob[i]] >= stop_after and not _fit(cost[i], n) <= solved_fit:
                status[i] = ENOUGH_SOLVED
    if window > 0:
        for i in idx:
            if nit[i] % window == 0 and status[i] == RUNNING:
                f = _fit(cost[i], n)
                if f * factor > mark[i]:
                    status[i] = FIT_STALLS
                mark[i] = f


@njit(cache=True)
def _lockstep(rows, parallel, fns, w, rho, prob, z, branch, free, world, samples, steps, st, ints, opts, stop_after,
              solved_fit, window, factor):  # fmt: skip
    """Iterations of ``rows`` in lock step until none runs (the engine's loop); the rows of an iteration in
    parallel while at least ``parallel`` of them run (0: never), else in this thread."""
    status = ints[2]
    n = w.shape[1]
    while True:
        count = 0
        for i in rows:
            if status[i] == RUNNING:
                count += 1
        if count == 0:
            break
        idx = np.empty(count, dtype=np.int64)
        count = 0
        for i in rows:
            if status[i] == RUNNING:
                idx[count] = i
                count += 1
        if parallel and count >= parallel:
            _iterate_par(idx, fns, w, rho, prob, z, branch, free, world, samples, steps, st, ints, opts)
        else:
            _iterate_ser(idx, fns, w, rho, prob, z, branch, free, world, samples, steps, st, ints, opts)
        _rules(idx, rows, prob, n, st, ints, stop_after, solved_fit, window, factor)
        if parallel and count >= parallel:
            _fold_par(idx, fns, w, rho, prob, z, branch, free, world, samples, steps, st, ints, opts)
        else:
            _fold_ser(idx, fns, w, rho, prob, z, branch, free, world, samples, steps, st, ints, opts)


@njit(cache=True, parallel=True)
def _start_par(fns, w, rho, prob, z, branch, free, world, samples, steps, st, ints, max_nfev, fit_stop):
    for i in prange(z.shape[0]):
        _start_row(i, fns, w, rho, prob, z, branch, free, world, samples, steps, st, ints, max_nfev, fit_stop)


@njit(cache=True)
def _start(fns, w, rho, prob, z, branch, free, world, samples, steps, st, ints, max_nfev, fit_stop, parallel):
    """Every row's first evaluation and the statuses a start can already have."""
    if parallel:
        _start_par(fns, w, rho, prob, z, branch, free, world, samples, steps, st, ints, max_nfev, fit_stop)
    else:
        for i in range(z.shape[0]):
            _start_row(i, fns, w, rho, prob, z, branch, free, world, samples, steps, st, ints, max_nfev, fit_stop)


@njit(cache=True)
def _start_row(i, fns, w, rho, prob, z, branch, free, world, samples, steps, st, ints, max_nfev, fit_stop):
    cost, jac, r, scale = st[0], st[1], st[2], st[3]
    nfev, nit, status = ints[0], ints[1], ints[2]
    n = w.shape[1]
    b = prob[i]
    cost[i] = evaluate(fns[0], fns[1], w[b], rho[b], z[i], branch[i], free, world, samples, steps, r[i], jac[i])
    _colnorms_max(jac[i], scale[i], True)
    nfev[i] = 1
    nit[i] = 0
    if not math.isfinite(cost[i]):
        status[i] = NOT_FINITE
    elif _fit(cost[i], n) <= fit_stop:
        status[i] = FIT_STOP
    elif nfev[i] >= max_nfev:
        status[i] = MAX_NFEV
    else:
        status[i] = RUNNING


@njit(cache=True, parallel=True)
def _by_problem(starts, fns, w, rho, prob, z, branch, free, world, samples, steps, st, ints, opts, stop_after,
                solved_fit, window, factor):  # fmt: skip
    """Each problem's rows (``starts``: the first row of each problem, rows grouped by problem) in lock
    step in one thread, the problems in parallel: nothing crosses problems, so this is the same solve."""
    for p in prange(starts.size - 1):
        rows = np.arange(starts[p], starts[p + 1])
        _lockstep(rows, 0, fns, w, rho, prob, z, branch, free, world, samples, steps, st, ints, opts, stop_after,
                  solved_fit, window, factor)  # fmt: skip


def solve(consts_fn, point_fn, w, rho, prob, z, branch, free, world, n_samples, newton_steps, max_nfev, lam0, xtol,
          ftol, fit_stop, min_gain, stop_after, solved_fit, window, factor, parallel_min, cost, nfev, nit,
          status):  # fmt: skip
    """Nielsen LM on rows z (R, 12) (full coordinates, updated in place, as ``branch`` (R,)) of problems
    ``prob`` (R,) (rows grouped by problem, in order) with waypoints w (B, N, 3) and radii rho (B,); fills
    cost, nfev, nit, status (R,). ``stop_after`` > 0: EnoughSolved at ``solved_fit``; ``window`` > 0:
    FitStalls (window, factor). Several problems run in parallel by problem, one problem by row while at
    least ``parallel_min`` of its rows run (fewer: in this thread)."""
    n_rows = z.shape[0]
    m, nf = 3 * w.shape[1], free.shape[0]
    fns = (consts_fn, point_fn)
    st = (cost, np.zeros((n_rows, m, nf)), np.zeros((n_rows, m)), np.ones((n_rows, nf)), np.full(n_rows, lam0),
          np.full(n_rows, 2.0), np.full(n_rows, np.inf), np.full(n_rows, FOLD), np.zeros((n_rows, nf, nf)),
          np.zeros((n_rows, nf, nf)), np.zeros((n_rows, nf)))  # fmt: skip
    ints = (nfev, nit, status, np.zeros(n_rows, dtype=np.int64), np.ones(n_rows, dtype=np.bool_))
    opts = np.array([max_nfev, xtol, ftol, fit_stop, min_gain], dtype=np.float64)
    _start(
        fns,
        w,
        rho,
        prob,
        z,
        branch,
        free,
        world,
        n_samples,
        newton_steps,
        st,
        ints,
        max_nfev,
        fit_stop,
        n_rows >= parallel_min,
    )
    starts = np.flatnonzero(np.r_[True, prob[1:] != prob[:-1], True])
    if starts.size > 2 and n_rows >= parallel_min:
        _by_problem(starts, fns, w, rho, prob, z, branch, free, world, n_samples, newton_steps, st, ints, opts,
                    stop_after, solved_fit, window, factor)  # fmt: skip
    else:
        _lockstep(np.arange(n_rows), parallel_min, fns, w, rho, prob, z, branch, free, world, n_samples, newton_steps, st,
                  ints, opts, stop_after, solved_fit, window, factor)  # fmt: skip
