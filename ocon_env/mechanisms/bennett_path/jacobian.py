"""Bennett's shape derivatives: the columns of d p / d (a12, alpha12, log s, q, theta1) in the rotating frame.

Base-frame partials of p = Rz(theta1) m(theta2(theta1, D), a12, alpha12, alpha23, q), with
D = a23 cos alpha12 - a12 cos alpha23 and alpha23 = asin((a23/a12) sin alpha12) (:mod:`.curve`). The
columns are those of m, the frame turned by Rz(theta1) from the base frame; the scorer takes all seven
into the world in one 3 x 3 product per phase (G = s R Rz(theta1)). :func:`columns_one` is the scalar
twin for one curve point (rotated into the base frame there).
"""

from __future__ import annotations

import numpy as np

from ..rows import Rows
from .curve import SHAPE_ROWS

COS_MIN = 1e-12  # cos(alpha23) floor in the Jacobian: d alpha23 is infinite on the Gate-1 boundary
JAC_ROWS = ("ca", "sa", "cb", "sb", "u2", "d", "nsa", "nca", "ncb", "dba", "dbl", "ndda", "nddl")
JAC_ROWS += ("sua", "cua", "sul", "cul", "cacb", "sasb", "sacb", "casb")
_JAC_FROM_SHAPE = [SHAPE_ROWS.index(k) for k in JAC_ROWS[:6]]


def jacobian_rows(shape: Rows) -> np.ndarray:
    """The per-design constants of :func:`jacobian_local`, rows (len(JAC_ROWS), B) named by JAC_ROWS: the
    first six copied from :func:`.curve.shape`'s rows, then negations, d alpha23 / d (a12, alpha12), -dD / d
    (a12, alpha12) and the products the columns read."""
    ca, sa, cb, sb, a12, a23, u1 = shape.ca, shape.sa, shape.cb, shape.sb, shape.a12, shape.a23, shape.u1
    k = np.empty((len(JAC_ROWS), len(a12)))
    k[:6] = shape.rows[_JAC_FROM_SHAPE]
    _, _, _, _, _, _, nsa, nca, ncb, dba, dbl, ndda, nddl, sua, cua, sul, cul, cacb, sasb, sacb, casb = k
    np.negative(sa, out=nsa)
    np.negative(ca, out=nca)
    np.negative(cb, out=ncb)
    cbs = np.maximum(cb, COS_MIN)
    np.divide(-(sa / (a12 * a12)), cbs, out=dba)  # d alpha23 / d a12
    np.divide((a23 / a12) * ca, cbs, out=dbl)  # d alpha23 / d alpha12
    a12sb = a12 * sb
    np.subtract(ca + cb, a12sb * dba, out=ndda)  # -dD / d a12
    np.subtract(a23 * sa, a12sb * dbl, out=nddl)  # -dD / d alpha12
    sau, cau = sa * u1, ca * u1
    np.multiply(sau, dba, out=sua)
    np.multiply(cau, dba, out=cua)
    np.multiply(sau, dbl, out=sul)
    np.multiply(cau, dbl, out=cul)
    np.multiply(ca, cb, out=cacb)
    np.multiply(sa, sb, out=sasb)
    np.multiply(sa, cb, out=sacb)
    np.multiply(ca, sb, out=casb)
    return k


def jacobian_local(shape: Rows, n: int, pts: np.ndarray) -> np.ndarray:
    """The columns (3, 7, M) (xyz, column, phase) in the rotating frame: a12, alpha12, log s (the point m
    itself), q0, q1, q2, theta1, at the curve rows ``pts`` (:func:`.curve.curve`) of N = ``n`` phases per
    design (M = B N)."""
    k = jacobian_rows(shape)
    b = k.shape[1]
    m = b * n
    ke = np.empty((len(JAC_ROWS), m))
    ke.reshape(len(JAC_ROWS), b, n)[...] = k[:, :, None]
    c = Rows(JAC_ROWS, ke)
    _, _, m2, c1, s1, c2, s2, inv, e, f, m0, m1 = pts
    loc = np.empty((3, 7, m))
    (xa, xl, _, x0, x1, x2, xt), (ya, yl, _, y0, y1, y2, yt), (za, zl, _, z0, z1, z2, zt) = loc
    # d/dtheta1 = J m + m_theta2 theta2', m_theta2 = (-f, ca e, sa e), theta2' = -D inv
    ndth = c.d * inv
    np.multiply(f, ndth, out=xt)
    xt -= m1
    en = e * ndth
    np.multiply(c.ca, en, out=yt)
    np.subtract(m0, yt, out=yt)
    np.multiply(c.nsa, en, out=zt)
    # d/da12 = m_a + m_theta2 (dtheta2/dD) (dD/da12) + m_b dalpha23/da12, dtheta2/dD = -s1 inv, with
    # m_a = (1 - c2, -ca s2, -sa s2) and m_b = (u2 s2, -ca u2 c2 - sa u1, -sa u2 c2 + ca u1); d/dalpha12
    # the same with m_al = (0, -m2, m1) for m_a
    si = s1 * inv
    u2s2 = c.u2 * s2
    u2c2 = c.u2 * c2
    ga = si * c.ndda
    np.subtract(1.0, c2, out=xa)
    xa -= f * ga
    xa += u2s2 * c.dba
    pa = e * ga
    pa -= s2
    pa -= u2c2 * c.dba
    np.multiply(c.ca, pa, out=ya)
    ya -= c.sua
    np.multiply(c.sa, pa, out=za)
    za += c.cua
    gl = si * c.nddl
    np.multiply(u2s2, c.dbl, out=xl)
    xl -= f * gl
    pl = e * gl
    pl -= u2c2 * c.dbl
    np.multiply(c.ca, pl, out=yl)
    yl -= m2
    yl -= c.sul
    np.multiply(c.sa, pl, out=zl)
    zl += m1
    zl += c.cul
    # d/dq = (d m / d u) Rx(alpha23) (u = Rx(alpha23) q): d m / d u0 = (c2, ca s2, sa s2),
    # d m / d u1 = (-s2, ca c2, sa c2), d m / d u2 = (0, -sa, ca)
    x0[...] = c2
    np.multiply(c.ca, s2, out=y0)
    np.multiply(c.sa, s2, out=z0)
    c2cb = c2 * c.cb
    np.multiply(s2, c.ncb, out=x1)
    np.multiply(c.ca, c2cb, out=y1)
    y1 -= c.sasb
    np.multiply(c.sa, c2cb, out=z1)
    z1 += c.casb
    c2sb = c2 * c.sb
    np.multiply(s2, c.sb, out=x2)
    np.multiply(c.nca, c2sb, out=y2)
    y2 -= c.sacb
    np.multiply(c.sa, c2sb, out=z2)
    np.subtract(c.cacb, z2, out=z2)
    # d/dlog s: the point m itself (G m = s R p; dropped in the base frame)
    loc[0, 2], loc[1, 2], loc[2, 2] = m0, m1, m2
    return loc


def jacobian_constants_one(sh: tuple) -> tuple:
    """:func:`jacobian_rows` of one design in scalar arithmetic (``sh``: all of :func:`.curve.shape_one`):
    the constants :func:`columns_one` reads."""
    _, d, _, _, u1, a12, ca, sa, _, _, _, cb, sb, u2, a23, _, _ = sh
    cbs = cb if cb > COS_MIN else COS_MIN
    dba = -(sa / (a12 * a12)) / cbs
    dbl = (a23 / a12) * ca / cbs
    a12sb = a12 * sb
    ndda = (ca + cb) - a12sb * dba
    nddl = a23 * sa - a12sb * dbl
    sau, cau = sa * u1, ca * u1
    jc = (ca, sa, cb, sb, u2, d, dba, dbl, ndda, nddl, sau * dba, cau * dba, sau * dbl, cau * dbl)
    return jc + (ca * cb, sa * sb, sa * cb, ca * sb)


def columns_one(pt: tuple, jc: tuple) -> tuple:
    """The seven columns of :func:`jacobian_local` (a12, alpha12, log s, q0, q1, q2, theta1) at one curve point
    ``pt`` (:func:`.curve.point_one`), rotated into the base frame: (x of each, y of each, z of each)."""
    _, _, m2, c1, s1, c2, s2, inv, e, f, m0, m1 = pt
    ca, sa, cb, sb, u2, d, dba, dbl, ndda, nddl, sua, cua, sul, cul, cacb, sasb, sacb, casb = jc
    ndth = d * inv
    en = e * ndth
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
    xt, yt = f * ndth - m1, m0 - ca * en
    y0 = ca * s2
    return (
        c1 * xa - s1 * ya, c1 * xl - s1 * yl, c1 * m0 - s1 * m1, c1 * c2 - s1 * y0,
        c1 * x1 - s1 * y1, c1 * x2 - s1 * y2, c1 * xt - s1 * yt,
        s1 * xa + c1 * ya, s1 * xl + c1 * yl, s1 * m0 + c1 * m1, s1 * c2 + c1 * y0,
        s1 * x1 + c1 * y1, s1 * x2 + c1 * y2, s1 * xt + c1 * yt,
        sa * pa + cua, sa * pl + m1 + cul, m2, sa * s2, sa * c2cb + casb, cacb - sa * c2sb, -sa * en,
    )  # fmt: skip
