"""Rotation vector -> R and the left Jacobian J_l, compiled: the scalar formulas of ocon_env.path.rotations
(``_rotation_one``, ``_left_jacobian_one``: series below |r| = 0.1), row-major into out[0:9]."""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True, inline="always")
def _skew_series(r0, r1, r2, t2, p, q, out):
    diag = 1.0 - q * t2
    qr0, qr1, qr2 = q * r0, q * r1, q * r2
    pr0, pr1, pr2 = p * r0, p * r1, p * r2
    out[0], out[1], out[2] = diag + qr0 * r0, qr0 * r1 - pr2, qr0 * r2 + pr1
    out[3], out[4], out[5] = qr1 * r0 + pr2, diag + qr1 * r1, qr1 * r2 - pr0
    out[6], out[7], out[8] = qr2 * r0 - pr1, qr2 * r1 + pr0, diag + qr2 * r2


@njit(cache=True)
def rotation(r0, r1, r2, rot, jl, want_jl):
    """R (and, with ``want_jl``, J_l = I + B [r]x + C [r]x^2) of one rotation vector."""
    t2 = r0 * r0 + r1 * r1 + r2 * r2
    t = math.sqrt(t2)
    if t < 0.1:
        a = 1 - t2 / 6 * (1 - t2 / 20 * (1 - t2 / 42 * (1 - t2 / 72)))
        b = 0.5 * (1 - t2 / 12 * (1 - t2 / 30 * (1 - t2 / 56 * (1 - t2 / 90))))
        c = (1 - t2 / 20 * (1 - t2 / 42 * (1 - t2 / 72 * (1 - t2 / 110)))) / 6
    else:
        half = 0.5 * t
        sn = math.sin(t)
        a = sn / t
        b = 0.5 * (math.sin(half) / half) ** 2
        c = (t - sn) / (t2 * t)
    _skew_series(r0, r1, r2, t2, a, b, rot)
    if want_jl:
        _skew_series(r0, r1, r2, t2, b, c, jl)
