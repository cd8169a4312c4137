"""Bennett's compiled family functions (:mod:`.signatures`) and its Gate-1-safe coordinates.

The formulas are those of :mod:`ocon_env.mechanisms.bennett_path` (``excess_one``, ``shape_one``,
``point_one``, ``jacobian_constants_one``, ``columns_one``) in the same order of operations, plus the
second theta1 derivative of the point that the numpy kernel folds into ``newton_sums``: with
m = Rz(theta1)^T p = (a12 + e, ca f + k1, sa f + k2), m_2 = dm/dtheta2 = (-f, ca e, sa e),
dm_2/dtheta2 = (-e, -ca f, -sa f), t1 = dtheta2/dtheta1 = -D / g and t2 = its derivative,
p' = Rz (J m + t1 m_2) and p'' = Rz (J J m + 2 t1 J m_2 + t2 m_2 + t1^2 dm_2/dtheta2), J = Rz'(0).
Constants: out[0:17] the shape's (``SHAPE_ROWS``), out[17:35] the Jacobian's.
"""

from __future__ import annotations

import math

from numba import cfunc, njit

from ..mechanisms.bennett_path import coordinates as _coords
from ..mechanisms.bennett_path.design import EXCESS_CAP, OUT_OF_DOMAIN
from ..mechanisms.bennett_path.jacobian import COS_MIN
from .signatures import CONSTS_SIG, POINT_SIG

SHAPE_SIZE = 2
N_CONSTS = 35
GATE1_INSIDE = _coords.GATE1_INSIDE
A12_MIN = _coords.A12_MIN


@njit(cache=True)
def excess(a12, alpha12):
    """``excess_one``: 0.0 exactly on a feasible shape."""
    if not 0.0 < a12 < 1.0:
        return OUT_OF_DOMAIN + abs(a12 - min(max(a12, 0.0), 1.0))
    ratio = abs((1.0 - a12) / a12 * math.sin(alpha12))
    return min(max(ratio - 1.0, 0.0), EXCESS_CAP)


@cfunc(CONSTS_SIG, cache=True)
def consts(params, out):
    a12, alpha12, q0, q1, q2 = params[0], params[1], params[2], params[3], params[4]
    ex = excess(a12, alpha12)
    if ex != 0.0:
        return ex
    a23 = 1.0 - a12
    ca, sa = math.cos(alpha12), math.sin(alpha12)
    beta = math.asin(min(max(a23 / a12 * sa, -1.0), 1.0))
    cb, sb = math.cos(beta), math.sin(beta)
    d = a23 * ca - a12 * cb
    u1 = cb * q1 - sb * q2
    u2 = sb * q1 + cb * q2
    big_a = a23 + q0
    d2 = d * d
    k1, k2 = -sa * u2, ca * u2
    nu2 = big_a * big_a + u1 * u1
    vals = (d2, d, 1.0 - d2, big_a, u1, a12, ca, sa, k1, k2, nu2, cb, sb, u2, a23)
    for i in range(15):
        out[i] = vals[i]
    out[15] = nu2 + u2 * u2 - a12 * a12
    out[16] = nu2 + u2 * u2 + a12 * a12
    # jacobian_constants_one
    cbs = cb if cb > COS_MIN else COS_MIN
    dba = -(sa / (a12 * a12)) / cbs
    dbl = (a23 / a12) * ca / cbs
    a12sb = a12 * sb
    ndda = (ca + cb) - a12sb * dba
    nddl = a23 * sa - a12sb * dbl
    sau, cau = sa * u1, ca * u1
    jc = (ca, sa, cb, sb, u2, d, dba, dbl, ndda, nddl, sau * dba, cau * dba, sau * dbl, cau * dbl,
          ca * cb, sa * sb, sa * cb, ca * sb)  # fmt: skip
    for i in range(18):
        out[17 + i] = jc[i]
    return -1.0


@cfunc(POINT_SIG, cache=True)
def point(c, th, level, out):
    d2, d, omd2, big_a, u1, a12, ca, sa, k1, k2 = c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7], c[8], c[9]
    half = 0.5 * th
    ch, sn = math.cos(half), math.sin(half)
    c1, s1 = ch * ch - sn * sn, 2.0 * sn * ch
    chh = ch * ch
    dsh2 = d2 * (sn * sn)
    inv = 1.0 / (dsh2 + chh)
    c2 = (dsh2 - chh) * inv
    s2 = d * s1 * inv
    e = big_a * c2 - u1 * s2
    f = big_a * s2 + u1 * c2
    m0 = e + a12
    m1 = ca * f + k1
    m2 = sa * f + k2
    out[0], out[1], out[2] = c1 * m0 - s1 * m1, s1 * m0 + c1 * m1, m2
    if level < 1:
        return
    t1 = -d * inv
    t2 = omd2 * (sn * ch) * inv * t1
    n0, n1, n2 = -f, ca * e, sa * e  # dm / dtheta2
    mp0, mp1, mp2 = t1 * n0, t1 * n1, t1 * n2
    tt = t1 * t1
    mpp0 = t2 * n0 - tt * e
    mpp1 = t2 * n1 - tt * ca * f
    mpp2 = t2 * n2 - tt * sa * f
    a0, a1 = mp0 - m1, m0 + mp1  # J m + m', rotating frame
    b0, b1 = mpp0 - m0 - 2.0 * mp1, mpp1 - m1 + 2.0 * mp0  # J J m + 2 J m' + m''
    out[3], out[4], out[5] = c1 * a0 - s1 * a1, s1 * a0 + c1 * a1, mp2
    out[6], out[7], out[8] = c1 * b0 - s1 * b1, s1 * b0 + c1 * b1, mpp2
    if level < 2:
        return
    # columns_one: a12, alpha12, q0, q1, q2 in the base frame
    cb, sb, u2 = c[19], c[20], c[21]
    dba, dbl, ndda, nddl, sua, cua, sul, cul = c[23], c[24], c[25], c[26], c[27], c[28], c[29], c[30]
    cacb, sasb, sacb, casb = c[31], c[32], c[33], c[34]
    si = s1 * inv
    u2s2, u2c2 = u2 * s2, u2 * c2
    ga, gl = si * ndda, si * nddl
    pa = e * ga - s2 - u2c2 * dba
    pl = e * gl - u2c2 * dbl
    c2cb, c2sb = c2 * cb, c2 * sb
    xa, ya = 1.0 - c2 - f * ga + u2s2 * dba, ca * pa - sua
    xl, yl = u2s2 * dbl - f * gl, ca * pl - m2 - sul
    x1, y1 = -s2 * cb, ca * c2cb - sasb
    x2, y2 = s2 * sb, -ca * c2sb - sacb
    y0 = ca * s2
    out[9], out[10], out[11] = c1 * xa - s1 * ya, s1 * xa + c1 * ya, sa * pa + cua
    out[12], out[13], out[14] = c1 * xl - s1 * yl, s1 * xl + c1 * yl, sa * pl + m1 + cul
    out[15], out[16], out[17] = c1 * c2 - s1 * y0, s1 * c2 + c1 * y0, sa * s2
    out[18], out[19], out[20] = c1 * x1 - s1 * y1, s1 * x1 + c1 * y1, sa * c2cb + casb
    out[21], out[22], out[23] = c1 * x2 - s1 * y2, s1 * x2 + c1 * y2, cacb - sa * c2sb


@njit(cache=True)
def design_vector(z, branch, x, j2):
    """``design_vectors`` of one full coordinate row z (12,) on ``branch`` -> x (12,), and d(a12, alpha12) /
    d(u, v) into j2 (4,), row-major (``agents.path_coordinates``, the kernel's coordinates)."""
    u, v = z[0], z[1]
    a12 = 1.0 / (1.0 + math.exp(-min(max(u, -700.0), 700.0)))
    a12 = min(max(a12, A12_MIN), 1.0 - A12_MIN)
    a23 = 1.0 - a12
    if a12 < a23:
        cfac, dc = a12 / a23 * GATE1_INSIDE, GATE1_INSIDE / a23**2
    else:
        cfac, dc = 1.0, 0.0
    sv = math.sin(v)
    g = min(max(cfac * sv, -1.0), 1.0)
    for i in range(12):
        x[i] = z[i]
    x[0] = a12
    x[1] = math.asin(g) if branch == 0 else math.pi - math.asin(g)
    da = a12 * (1.0 - a12)
    root = math.sqrt(max(1.0 - g * g, 1e-24))
    sign = 1.0 if branch == 0 else -1.0
    j2[0], j2[1] = da, 0.0
    j2[2] = sign * sv * dc * da / root
    j2[3] = sign * cfac * math.cos(v) / root
