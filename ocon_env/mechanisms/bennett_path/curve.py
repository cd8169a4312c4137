"""Bennett's coupler curve in the base frame, in closed form (no 4 x 4 products), and its theta1 derivatives.

With u = Rx(alpha23) q, A = a23 + u0, B = u1, e = A cos theta2 - B sin theta2 and
f = A sin theta2 + B cos theta2::

    p = Rz(theta1) m,   m = (a12 + e, ca f - sa u2, sa f + ca u2)     (ca, sa of alpha12)

and theta2 from the half-angle form of :mod:`ocon_env.mechanisms.bennett` (K = 1 / D,
D = a23 cos alpha12 - a12 cos alpha23, g = D^2 sin^2(theta1/2) + cos^2(theta1/2)):
cos theta2 = (D^2 sin^2(theta1/2) - cos^2(theta1/2)) / g, sin theta2 = D sin(theta1) / g,
dtheta2/dtheta1 = -D / g.

:func:`shape` holds a design's constants of that form, :func:`curve` evaluates it (with the
intermediates the Newton steps and the Jacobian read), :func:`newton_sums` gives the terms of a Newton
step on theta1 toward a waypoint; the ``_one`` functions are their scalar twins (same formulas, same
order of operations).
"""

from __future__ import annotations

import math

import numpy as np

from ..rows import Rows

SHAPE_ROWS = ("d2", "d", "omd2", "big_a", "u1", "a12", "ca", "sa", "k1", "k2", "nu2")  # what a curve point reads
SHAPE_ROWS += ("cb", "sb", "u2", "a23", "k0", "kk")
N_CURVE = 11  # the first rows: what a curve point and a Newton step read
CURVE_OUT = ("p0", "p1", "p2", "c1", "s1", "c2", "s2", "inv", "e", "f", "m0", "m1")


def shape(a12, alpha12, q) -> Rows:
    """Per-design constants of the base-frame curve (module docstring), rows (17, B) from feasible a12,
    alpha12 (B,) and q (B, 3): m = k + M (cos theta2, sin theta2) with k = (a12, k1, k2) and the columns of M of
    squared length nu2; |m|^2 = k0 + 2 a12 m0, and kk bounds its round-off."""
    rows = np.empty((len(SHAPE_ROWS), len(a12)))
    d2, d, omd2, big_a, u1, a12_, ca, sa, k1, k2, nu2, cb, sb, u2, a23, k0, kk = rows
    a12_[...] = a12
    np.subtract(1.0, a12, out=a23)
    np.cos(alpha12, out=ca)
    np.sin(alpha12, out=sa)
    beta = np.arcsin(a23 / a12 * sa)  # |.| <= 1: the designs are feasible
    np.cos(beta, out=cb)
    np.sin(beta, out=sb)
    np.subtract(a23 * ca, a12 * cb, out=d)
    q0, q1, q2 = q[:, 0], q[:, 1], q[:, 2]
    np.subtract(cb * q1, sb * q2, out=u1)
    np.add(sb * q1, cb * q2, out=u2)
    np.add(a23, q0, out=big_a)
    np.multiply(d, d, out=d2)
    np.subtract(1.0, d2, out=omd2)
    np.multiply(-sa, u2, out=k1)
    np.multiply(ca, u2, out=k2)
    np.add(big_a * big_a, u1 * u1, out=nu2)
    u22, a2 = u2 * u2, a12 * a12
    np.subtract(nu2 + u22, a2, out=k0)
    np.add(nu2 + u22, a2, out=kk)
    return Rows(SHAPE_ROWS, rows)


def shape_one(a12: float, alpha12: float, q0: float, q1: float, q2: float) -> tuple:
    """:func:`shape` of one feasible design in scalar arithmetic: its 17 constants as floats, in the order of
    SHAPE_ROWS (the first N_CURVE are what :func:`point_one` and :func:`newton_sums_one` read)."""
    a23 = 1.0 - a12
    ca, sa = math.cos(alpha12), math.sin(alpha12)
    beta = math.asin(min(max(a23 / a12 * sa, -1.0), 1.0))
    cb, sb = math.cos(beta), math.sin(beta)
    d = a23 * ca - a12 * cb
    u1 = cb * q1 - sb * q2
    u2 = sb * q1 + cb * q2
    big_a = a23 + q0
    d2 = d * d
    omd2 = 1.0 - d2
    k1, k2 = -sa * u2, ca * u2
    nu2 = big_a * big_a + u1 * u1
    k0 = nu2 + u2 * u2 - a12 * a12
    kk = nu2 + u2 * u2 + a12 * a12
    return (d2, d, omd2, big_a, u1, a12, ca, sa, k1, k2, nu2, cb, sb, u2, a23, k0, kk)


def curve(theta, c, trig=None) -> np.ndarray:
    """Base-frame curve points and their intermediates at phases theta, rows (12, ...) named by CURVE_OUT
    (p = (p0, p1, p2); m2 = p2), the constants ``c`` broadcasting against theta; in place of theta,
    ``trig`` = (c1, s1, ch, sh) (the grid's tables) or (ch, sh) (cos and sin of theta1 / 2).
    g = D^2 sin^2(theta1/2) + cos^2(theta1/2) is at least cos^2(theta1/2) > 1e-33 for every double
    theta1 (cos is never 0 there): no floor is needed."""
    shape_ = np.broadcast_shapes(np.shape(trig[0]) if theta is None else theta.shape, np.shape(c.d))
    out = np.empty((len(CURVE_OUT),) + shape_)
    p0, p1, p2, c1, s1, c2, s2, inv, e, f, m0, m1 = out
    if trig is not None and len(trig) == 4:
        c1[...], s1[...] = trig[0], trig[1]
        ch, sh = trig[2], trig[3]
    else:
        if trig is None:
            half = 0.5 * theta
            ch, sh = np.cos(half), np.sin(half)
        else:
            ch, sh = trig
        np.subtract(ch * ch, sh * sh, out=c1)
        np.multiply(2.0 * sh, ch, out=s1)
    chh = ch * ch
    dsh2 = c.d2 * sh  # (D^2 sh) sh, as base_positions has always rounded it: path_data's bytes depend on it
    dsh2 *= sh
    np.add(dsh2, chh, out=inv)
    np.reciprocal(inv, out=inv)
    np.subtract(dsh2, chh, out=c2)
    c2 *= inv
    np.multiply(c.d, s1, out=s2)
    s2 *= inv
    np.multiply(c.big_a, c2, out=e)
    e -= c.u1 * s2
    np.multiply(c.big_a, s2, out=f)
    f += c.u1 * c2
    np.add(e, c.a12, out=m0)
    np.multiply(c.ca, f, out=m1)
    m1 += c.k1
    np.multiply(c.sa, f, out=p2)
    p2 += c.k2
    np.multiply(c1, m0, out=p0)
    p0 -= s1 * m1
    np.multiply(s1, m0, out=p1)
    p1 += c1 * m1
    return out


def point_one(th, c, trig=None) -> tuple:
    """:func:`curve` of one phase (or of the tables ``trig`` = (c1, s1, ch, sh)): the 12 values of CURVE_OUT."""
    d2, d, _, big_a, u1, a12, ca, sa, k1, k2, _ = c
    if trig is None:
        half = 0.5 * th
        ch, sn = math.cos(half), math.sin(half)
        c1, s1 = ch * ch - sn * sn, 2.0 * sn * ch
    else:
        c1, s1, ch, sn = trig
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
    return (c1 * m0 - s1 * m1, s1 * m0 + c1 * m1, m2, c1, s1, c2, s2, inv, e, f, m0, m1)


def newton_sums(theta, c: Rows, out=None):
    """(r.p', p'.p' + r.p'', p'.p') at phases theta (M,), r = p - y, derivatives in theta1; ``c``: the
    constants (the first N_CURVE rows of :func:`shape`) and the waypoint y in the base frame (rows
    y0, y1, y2), per phase or broadcasting against theta.

    In the rotating frame m = Rz^T p, z = Rz^T y, r = m - z, with m = k + M (cos theta2, sin theta2)
    (:func:`shape`), m_theta2 = (-f, ca e, sa e), J = Rz'(0), t1 = theta2', t2 = theta2'' and
    w = ca r1 + sa r2: r.p' = r.Jm + t1 r.m_theta2,
    r.p'' = r.JJm + 2 t1 r.J m_theta2 + t1^2 r.m_theta2theta2 + t2 r.m_theta2,
    |p'|^2 = |m0, m1|^2 + 2 t1 (f m1 + ca e m0) + t1^2 (A^2 + u1^2) (e^2 + f^2 = A^2 + u1^2).
    ``out``: rows (3, M) to hold the three (timed: summed in one call).
    """
    y0, y1, y2 = c.y0, c.y1, c.y2
    half = 0.5 * theta
    ch, sn = np.cos(half), np.sin(half)
    chh = ch * ch
    shh = sn * sn
    sc = sn * ch
    c1 = chh - shh
    s1 = 2.0 * sc
    dsh2 = c.d2 * shh
    inv = dsh2 + chh  # >= cos^2(theta / 2) > 0 (see curve)
    np.reciprocal(inv, out=inv)
    c2 = dsh2 - chh
    c2 *= inv
    t1 = c.d * inv  # -theta2'
    s2 = t1 * s1
    np.negative(t1, out=t1)
    t2 = c.omd2 * sc
    t2 *= inv
    t2 *= t1  # theta2'' = d (d^2 - 1) sh ch / g^2
    e = c.big_a * c2
    e -= c.u1 * s2
    f = c.big_a * s2
    f += c.u1 * c2
    m0 = e + c.a12
    m1 = c.ca * f
    m1 += c.k1
    r2 = c.sa * f
    r2 += c.k2
    r2 -= y2
    r0 = c1 * y0
    r0 += s1 * y1
    np.subtract(m0, r0, out=r0)
    r1 = c1 * y1
    r1 -= s1 * y0
    np.subtract(m1, r1, out=r1)
    w = c.ca * r1
    w += c.sa * r2
    cae = c.ca * e
    b_ = e * w
    b_ -= f * r0  # r.m_theta2
    grad = np.multiply(r1, m0, out=None if out is None else out[0])
    grad -= r0 * m1
    grad += t1 * b_
    # r.p'' = -(r0 m0 + r1 m1) - 2 t1 (ca e r0 + f r1) - t1^2 (e r0 + f w) + t2 r.m_theta2
    tt = t1 * t1
    hess = np.multiply(t2, b_, out=None if out is None else out[1])
    hess -= r0 * m0
    hess -= r1 * m1
    x = cae * r0
    x += f * r1
    x *= 2.0 * t1
    hess -= x
    x = e * r0
    x += f * w
    x *= tt
    hess -= x
    gn = np.multiply(m0, m0, out=None if out is None else out[2])
    gn += m1 * m1
    x = f * m1
    x += cae * m0
    x *= 2.0 * t1
    gn += x
    gn += tt * c.nu2
    hess += gn
    return grad, hess, gn


def newton_sums_one(c, th: float, y0: float, y1: float, y2: float) -> tuple:
    """:func:`newton_sums` of one phase in scalar arithmetic (``c``: the first N_CURVE constants of
    :func:`shape_one`; y the waypoint in the base frame): (grad, hess, gn) as floats."""
    d2, d, omd2, big_a, u1, a12, ca, sa, k1, k2, nu2 = c
    half = 0.5 * th
    ch, sn = math.cos(half), math.sin(half)
    chh, shh, scs = ch * ch, sn * sn, sn * ch
    c1, s1 = chh - shh, 2.0 * scs
    dsh2 = d2 * shh
    ginv = 1.0 / (dsh2 + chh)  # >= cos^2(theta / 2) > 0 (no double makes it 0): the floor is moot
    c2 = (dsh2 - chh) * ginv
    t1 = d * ginv
    s2 = t1 * s1
    t1 = -t1
    t2 = omd2 * scs * ginv * t1
    e = big_a * c2 - u1 * s2
    f = big_a * s2 + u1 * c2
    m0 = e + a12
    m1 = ca * f + k1
    r2 = sa * f + k2 - y2
    r0 = m0 - (c1 * y0 + s1 * y1)
    r1 = m1 - (c1 * y1 - s1 * y0)
    wv = ca * r1 + sa * r2
    cae = ca * e
    bm = e * wv - f * r0
    grad = r1 * m0 - r0 * m1 + t1 * bm
    tt = t1 * t1
    t12 = 2.0 * t1
    hess = t2 * bm - r0 * m0 - r1 * m1 - (cae * r0 + f * r1) * t12 - (e * r0 + f * wv) * tt
    gn = m0 * m0 + m1 * m1 + (f * m1 + cae * m0) * t12 + tt * nu2
    hess += gn
    return grad, hess, gn
