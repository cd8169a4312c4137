"""Goldberg 5R's compiled family functions (:mod:`.signatures`): a point q of its coupler link 3.

Frame 3 closes the loop as (T4 T5)^-1 (``ocon_env.mechanisms.goldberg5r``: joint angles theta_4 =
-t - pi and theta_5 = -phi(t) at input t, phi = 2 atan2(nB sin(t/2), dB cos(t/2)), nB, dB =
sin((beta +- gamma) / 2); links 4 = (b = 1, beta), 5 = (L = a + c, S = alpha + gamma)), so with
T^-1 = Rx(-alpha) Tx(-a) Rz(-theta):

    p(t) = Rx(-S) (Rz(phi) v - L e1),   v = Rx(-beta) (Rz(t + pi) q - e1).

phi' = nB dB / R and phi'' = -nB dB (nB^2 - dB^2) sin(t/2) cos(t/2) / R^2 with R = X^2 + Y^2,
X = dB cos(t/2), Y = nB sin(t/2); the shape enters through Rx(-beta), Rx(-S), L and phi (nB, dB).
Feasibility is the member's (eight twists |sin| > 1e-3, sin alpha and sin gamma of sin beta's sign);
an infeasible shape scores the constant INFEASIBLE_FIT (no graded excess: ``ocon_env.family_path``).
Constants: (sb, cb, sS, cS, L, nB, dB, dL/dbeta, dL/dalpha, dL/dgamma, dnB, ddB, q0, q1, q2) with
dnB = d nB / d beta = d nB / d gamma and ddB = d dB / d beta = -d dB / d gamma.
"""

from __future__ import annotations

import math

from numba import cfunc

from ..mechanisms.goldberg5r import _PARALLEL
from .signatures import CONSTS_SIG, POINT_SIG

SHAPE_SIZE = 3
N_CONSTS = 15


@cfunc(CONSTS_SIG, cache=True)
def consts(params, out):
    beta, alpha, gamma = params[0], params[1], params[2]
    twists = (beta, alpha, gamma, alpha + gamma, beta - alpha, beta + alpha, beta - gamma, beta + gamma)
    s0 = math.sin(beta)
    for t in twists:
        if not abs(math.sin(t)) - _PARALLEL > 0.0:
            return 0.0
    if not (math.sin(alpha) * s0 > 0.0 and math.sin(gamma) * s0 > 0.0):
        return 0.0
    sa, sg = math.sin(alpha), math.sin(gamma)
    out[0], out[1] = s0, math.cos(beta)
    out[2], out[3] = math.sin(alpha + gamma), math.cos(alpha + gamma)
    out[4] = (sa + sg) / s0
    out[5], out[6] = math.sin(0.5 * (beta + gamma)), math.sin(0.5 * (beta - gamma))
    out[7] = -(sa + sg) * out[1] / (s0 * s0)
    out[8], out[9] = math.cos(alpha) / s0, math.cos(gamma) / s0
    out[10], out[11] = 0.5 * math.cos(0.5 * (beta + gamma)), 0.5 * math.cos(0.5 * (beta - gamma))
    out[12], out[13], out[14] = params[3], params[4], params[5]
    return -1.0


@cfunc(POINT_SIG, cache=True)
def point(c, th, level, out):
    sb, cb, ss, cs, big_l, nb, db = c[0], c[1], c[2], c[3], c[4], c[5], c[6]
    q0, q1, q2 = c[12], c[13], c[14]
    half = 0.5 * th
    ch, sh = math.cos(half), math.sin(half)
    ct, st = ch * ch - sh * sh, 2.0 * sh * ch
    xx, yy = db * ch, nb * sh
    rr = xx * xx + yy * yy
    cph, sph = (xx * xx - yy * yy) / rr, 2.0 * xx * yy / rr  # phi = 2 atan2(Y, X)
    # u = Rz(t + pi) q, then v = Rx(-beta) (u - e1)
    u0, u1, u2 = -(ct * q0 - st * q1), -(st * q0 + ct * q1), q2
    ux = u0 - 1.0
    v0, v1, v2 = ux, cb * u1 + sb * u2, -sb * u1 + cb * u2
    w0, w1, w2 = cph * v0 - sph * v1, sph * v0 + cph * v1, v2  # Rz(phi) v
    g0 = w0 - big_l
    out[0], out[1], out[2] = g0, cs * w1 + ss * w2, -ss * w1 + cs * w2
    if level < 1:
        return
    dphi = nb * db / rr
    ddphi = -nb * db * (nb * nb - db * db) * sh * ch / (rr * rr)
    # v_t = Rx(-beta) J u, v_tt = Rx(-beta) J J u
    vt0, vt1, vt2 = -u1, cb * u0, -sb * u0
    vtt0, vtt1, vtt2 = -u0, -cb * u1, sb * u1
    rt0, rt1, rt2 = cph * vt0 - sph * vt1, sph * vt0 + cph * vt1, vt2  # Rz(phi) v_t
    rtt0, rtt1, rtt2 = cph * vtt0 - sph * vtt1, sph * vtt0 + cph * vtt1, vtt2
    # w_t = phi' J w + Rz v_t;  w_tt = phi'' J w + phi'^2 J J w + 2 phi' J Rz v_t + Rz v_tt
    wt0 = -dphi * w1 + rt0
    wt1 = dphi * w0 + rt1
    wt2 = rt2
    wtt0 = -ddphi * w1 - dphi * dphi * w0 - 2.0 * dphi * rt1 + rtt0
    wtt1 = ddphi * w0 - dphi * dphi * w1 + 2.0 * dphi * rt0 + rtt1
    wtt2 = rtt2
    out[3], out[4], out[5] = wt0, cs * wt1 + ss * wt2, -ss * wt1 + cs * wt2
    out[6], out[7], out[8] = wtt0, cs * wtt1 + ss * wtt2, -ss * wtt1 + cs * wtt2
    if level < 2:
        return
    dl_b, dl_a, dl_g, dnb, ddb = c[7], c[8], c[9], c[10], c[11]
    phi_nb = 2.0 * xx * sh / rr
    phi_db = -2.0 * yy * ch / rr
    phi_b = phi_nb * dnb + phi_db * ddb
    phi_g = phi_nb * dnb - phi_db * ddb
    # d/dbeta: phi_b J w + Rz(phi) dRx(-beta)/dbeta (u - e1) - L_b e1, then Rx(-S)
    dv1, dv2 = -sb * u1 + cb * u2, -cb * u1 - sb * u2
    b0 = -phi_b * w1 - sph * dv1 - dl_b
    b1 = phi_b * w0 + cph * dv1
    b2 = dv2
    out[9], out[10], out[11] = b0, cs * b1 + ss * b2, -ss * b1 + cs * b2
    # dRx(-S)/dS applied to (w - L e1): (0, -sS y + cS z, -cS y - sS z)
    ds1, ds2 = -ss * w1 + cs * w2, -cs * w1 - ss * w2
    out[12], out[13], out[14] = -dl_a, ds1, ds2
    g0_ = -phi_g * w1 - dl_g
    g1_ = phi_g * w0
    out[15], out[16], out[17] = g0_, ds1 + cs * g1_, ds2 - ss * g1_
    # d/dq_i: Rx(-S) Rz(phi) Rx(-beta) Rz(t + pi) e_i
    cols = ((-ct, -st, 0.0), (st, -ct, 0.0), (0.0, 0.0, 1.0))
    for i in range(3):
        e0, e1, e2 = cols[i]
        a0, a1, a2 = e0, cb * e1 + sb * e2, -sb * e1 + cb * e2
        r0, r1 = cph * a0 - sph * a1, sph * a0 + cph * a1
        out[18 + 3 * i], out[19 + 3 * i], out[20 + 3 * i] = r0, cs * r1 + ss * a2, -ss * r1 + cs * a2
