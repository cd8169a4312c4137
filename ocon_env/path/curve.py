"""The coupler curve in the base frame, in closed form (no 4x4 products), batched and one phase at a time.

With u = Rx(alpha23) q, A = a23 + u0, B = u1, e = A cos theta2 - B sin theta2 and
f = A sin theta2 + B cos theta2::

    p = Rz(theta1) m,   m = (a12 + e, ca f - sa u2, sa f + ca u2)     (ca, sa of alpha12)

and theta2 from the half-angle form of :mod:`ocon_env.kinematics` (K = 1 / D,
D = a23 cos alpha12 - a12 cos alpha23, g = D^2 sin^2(theta1/2) + cos^2(theta1/2)):
cos theta2 = (D^2 sin^2(theta1/2) - cos^2(theta1/2)) / g, sin theta2 = D sin(theta1) / g,
dtheta2/dtheta1 = -D / g.

:func:`_shape` holds a design's constants of that form, :func:`_curve` evaluates it (with the
intermediates the Newton steps and the Jacobian read); :func:`_point_one` is its scalar twin.
"""

from __future__ import annotations

import math

import numpy as np


class _Rows:
    """Named rows of one array: ``r.d2`` is ``r.rows[0]`` and so on. Per-design constants and per-phase
    state live this way so that one fancy index expands or gathers all of them (:meth:`take`): on the
    small batches of a least-squares solver, the count of numpy calls, not their size, is the cost."""

    def __init__(self, names: tuple, rows: np.ndarray):
        self.names, self.rows = names, rows
        self.__dict__.update(zip(names, rows, strict=True))

    def take(self, idx) -> _Rows:
        """The same rows at columns ``idx`` (an index array, or a mask)."""
        return _Rows(self.names, self.rows[:, idx])

    def broadcast(self, extra: int) -> _Rows:
        """Views with ``extra`` unit axes appended, to broadcast against arrays of that many more dimensions."""
        return _Rows(self.names, self.rows[(...,) + (None,) * extra])


_SHAPE_ROWS = ("d2", "d", "omd2", "big_a", "u1", "a12", "ca", "sa", "k1", "k2", "nu2")  # what a curve point reads
_SHAPE_ROWS += ("cb", "sb", "u2", "a23", "k0", "kk")
_N_CURVE = 11  # the first rows: what a curve point and a Newton step read
_PHASE_ROWS = _SHAPE_ROWS[:_N_CURVE] + ("y0", "y1", "y2", "start")


def _shape(a12, alpha12, q) -> _Rows:
    """Per-design constants of the base-frame curve (module docstring), rows (17, B) from feasible a12,
    alpha12 (B,) and q (B, 3): m = k + M (cos theta2, sin theta2) with k = (a12, k1, k2) and the columns of M of
    squared length nu2; |m|^2 = k0 + 2 a12 m0, and kk bounds its round-off."""
    rows = np.empty((len(_SHAPE_ROWS), len(a12)))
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
    return _Rows(_SHAPE_ROWS, rows)


def _shape_one(a12: float, alpha12: float, q0: float, q1: float, q2: float) -> tuple:
    """:func:`_shape` of one feasible design in scalar arithmetic: its 17 constants as floats, in the order of
    _SHAPE_ROWS (the first _N_CURVE are what :func:`_point_one` and :func:`_newton_one` read)."""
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


def base_positions(x: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Base-frame curve points (B, N, 3) of feasible flat designs x (B, 12) at theta (B, N), vectorized
    over per-design coupler points (the closed form of the module docstring; no validation)."""
    theta = np.asarray(theta, dtype=np.float64)
    pts = _curve(theta, _shape(x[:, 0], x[:, 1], x[:, 3:6]).broadcast(theta.ndim - 1))
    return np.ascontiguousarray(np.moveaxis(pts[:3], 0, -1))


_CURVE_OUT = ("p0", "p1", "p2", "c1", "s1", "c2", "s2", "inv", "e", "f", "m0", "m1")


def _curve(theta, c, trig=None) -> np.ndarray:
    """Base-frame curve points and their intermediates at phases theta, rows (12, ...) named by _CURVE_OUT
    (p = (p0, p1, p2); m2 = p2), the constants ``c`` broadcasting against theta; in place of theta,
    ``trig`` = (c1, s1, ch, sh) (the grid's tables) or (ch, sh) (cos and sin of theta1 / 2).
    g = D^2 sin^2(theta1/2) + cos^2(theta1/2) is at least cos^2(theta1/2) > 1e-33 for every double
    theta1 (cos is never 0 there): no floor is needed."""
    shape = np.broadcast_shapes(np.shape(trig[0]) if theta is None else theta.shape, np.shape(c.d))
    out = np.empty((len(_CURVE_OUT),) + shape)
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


def _point_one(th, c, trig=None) -> tuple:
    """:func:`_curve` of one phase (or of the tables ``trig`` = (c1, s1, ch, sh)): the 12 values of _CURVE_OUT."""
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
