"""The scorer of one design in scalar arithmetic (the environment's hot path, and fit's for the smallest batches).

On one design the cost is the count of numpy calls, not their size, so :func:`_fit_one` runs the
algorithm of :func:`ocon_env.path.fit` (dense samples as one small matmul, the vertex of the quartic,
Newton per waypoint with the same stopping rule, the sample check, the Jacobian) with Python floats,
using the ``_one`` twins of the batched functions (same formulas, same order of operations).
"""

from __future__ import annotations

import math

import numpy as np

from .constants import _TWO_PI, INFEASIBLE_FIT, N_SAMPLES, NEWTON_STEPS
from .jacobian import _jacobian_one
from .kernel import KERNEL
from .nearest import _POLISH, _newton_one
from .rotations import _rotation_one
from .samples import _grid, _samples_one, _vertex_one


def _fit_one(x: np.ndarray, w: np.ndarray, rho: float, ordered: bool, frame: str, want_jac: bool) -> tuple:
    """The scorer of one flat design (12,) against waypoints (N, 3), timing free (or ordered), in scalar
    arithmetic, with the default samples and Newton steps: (fit, feasible, theta (N,), residuals (N, 3),
    and with ``want_jac`` the Jacobians (N, 3, 12) and (N, 3), else None)."""
    n = len(w)
    a12, alpha12 = float(x[0]), float(x[1])
    excess = KERNEL.excess_one(a12, alpha12)
    if excess != 0.0:
        jac = (np.zeros((n, 3, 12)), np.zeros((n, 3))) if want_jac else (None, None)
        return (INFEASIBLE_FIT + excess, False, np.zeros(n), np.zeros((n, 3))) + jac
    sh = KERNEL.shape_one(a12, alpha12, float(x[3]), float(x[4]), float(x[5]))
    consts = sh[: KERNEL.N_CURVE]  # what a curve point and a Newton step read
    if frame == "world":
        s = math.exp(float(x[2]))
        rv = (float(x[6]), float(x[7]), float(x[8]))
        rot = _rotation_one(*rv)
        rot_m = np.array(rot).reshape(3, 3)
        ys = ((w - x[9:12]) @ (rot_m / s)).tolist()  # y_i = sum_j (w - t)_j R_ji / s
        sr = [s * v for v in rot]
    else:
        ys, sr, rv = w.tolist(), None, None
    scl, ks, shift = _samples_one(consts, ys, ordered)
    grid = _grid(N_SAMPLES)
    g = N_SAMPLES
    mask = g - 1 if not g & (g - 1) else None
    thetas, tabs = grid.theta, (grid.c1, grid.s1, grid.ch, grid.sh)
    cell = _TWO_PI / g
    point_one, bound = KERNEL.point_one, KERNEL.sample_bound_one
    theta_out, res, sq, curve = [], [], 0.0, []
    for j in range(n):
        y0, y1, y2 = ys[j]
        kj = ks[j]
        f0, xo = _vertex_one(scl[j], kj, mask)
        start = float(thetas[kj]) + xo * cell
        th = _newton_one(
            consts, y0, y1, y2, start, cell, start, None, None, True, True, NEWTON_STEPS + _POLISH, NEWTON_STEPS
        )
        # the curve point (_curve) and the sample check of _free_phases
        pt = point_one(th, consts)
        p0, p1, p2 = pt[0], pt[1], pt[2]
        dd = (p0 - y0) ** 2 + (p1 - y1) ** 2 + (p2 - y2) ** 2
        yy = y0 * y0 + y1 * y1 + y2 * y2
        if dd > bound(sh, shift, f0, ys[j], yy):
            trig = tuple(float(tab[kj]) for tab in tabs)
            q = point_one(None, consts, trig)
            if dd > (q[0] - y0) ** 2 + (q[1] - y1) ** 2 + (q[2] - y2) ** 2:
                th, pt = float(thetas[kj]), q
                p0, p1, p2 = q[0], q[1], q[2]
        theta_out.append(th % _TWO_PI)
        r0, r1, r2 = p0 - y0, p1 - y1, p2 - y2
        if sr is None:
            e0, e1, e2 = r0, r1, r2
        else:  # the world residual s R (p - y), as _fit_flat sums it
            e0 = r0 * sr[0] + r1 * sr[1] + r2 * sr[2]
            e1 = r0 * sr[3] + r1 * sr[4] + r2 * sr[5]
            e2 = r0 * sr[6] + r1 * sr[7] + r2 * sr[8]
        res.append((e0, e1, e2))
        sq += e0 * e0 + e1 * e1 + e2 * e2
        curve.append(pt)
    out = (math.sqrt(sq / n) / rho, True, np.array(theta_out), np.array(res))
    if not want_jac:
        return out + (None, None)
    return out + _jacobian_one(sh, curve, sr, rv)
