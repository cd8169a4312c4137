"""Rotations: rotation vectors and matrices (Rodrigues), batched and one at a time in scalar arithmetic.

A design stores its base orientation as a rotation vector r (R = exp([r]x)). :func:`rotation_matrix`,
:func:`rotation_vector` and :func:`quaternion_rotation_vector` are the public conversions;
:func:`_rotations` is the scorer's batched R with the left Jacobian J_l, and the ``_one`` functions are
their scalar twins (the same formulas, products in the same order) for the one-design hot path.
"""

from __future__ import annotations

import math

import numpy as np

from .._checks import as_finite

_ROT_TOL = 1e-9  # |R^T R - I| accepted in a Design (rotations built in float64 reach ~1e-15)


def _rot_coeffs(r: np.ndarray):
    """(A, B, C) = (sin t / t, (1 - cos t) / t^2, (t - sin t) / t^3), t = |r|, without cancellation."""
    t2 = np.einsum("...i,...i->...", r, r)
    t = np.sqrt(t2)
    small = t < 0.1
    ts = np.where(small, 1.0, t)
    half = np.where(small, 1.0, 0.5 * ts)
    a = np.where(small, 1 - t2 / 6 * (1 - t2 / 20 * (1 - t2 / 42 * (1 - t2 / 72))), np.sin(ts) / ts)
    b = np.where(
        small, 0.5 * (1 - t2 / 12 * (1 - t2 / 30 * (1 - t2 / 56 * (1 - t2 / 90)))), 0.5 * (np.sin(half) / half) ** 2
    )
    # C series: 1/6 - t^2/120 + t^4/5040 - t^6/362880 + t^8/39916800 (truncation < 1e-19 at t = 0.1)
    c_series = (1 - t2 / 20 * (1 - t2 / 42 * (1 - t2 / 72 * (1 - t2 / 110)))) / 6
    c = np.where(small, c_series, (ts - np.sin(ts)) / ts**3)
    return a, b, c


def rotation_matrix(rotvec) -> np.ndarray:
    """Rodrigues: R = I + A [r]x + B [r]x^2, shape (..., 3, 3); exact to round-off at any |r|."""
    r = np.asarray(rotvec, dtype=np.float64)
    a, b, _ = _rot_coeffs(r)
    # [r]x^2 = r r^T - |r|^2 I, written out entry by entry (no batched 3 x 3 products)
    r0, r1, r2 = r[..., 0], r[..., 1], r[..., 2]
    diag = 1.0 - b * (r0 * r0 + r1 * r1 + r2 * r2)
    out = np.empty(r.shape[:-1] + (3, 3))
    br0, br1, br2 = b * r0, b * r1, b * r2
    ar0, ar1, ar2 = a * r0, a * r1, a * r2
    out[..., 0, 0], out[..., 1, 1], out[..., 2, 2] = diag + br0 * r0, diag + br1 * r1, diag + br2 * r2
    out[..., 0, 1], out[..., 1, 0] = br0 * r1 - ar2, br0 * r1 + ar2
    out[..., 0, 2], out[..., 2, 0] = br0 * r2 + ar1, br0 * r2 - ar1
    out[..., 1, 2], out[..., 2, 1] = br1 * r2 - ar0, br1 * r2 + ar0
    return out


def quaternion_rotation_vector(quat) -> np.ndarray:
    """Rotation vectors (..., 3) of quaternions (..., 4) (w, x, y, z; normalized here), angle in [0, pi].

    A normalized Gaussian 4-vector is a uniform rotation: the generator and random starts draw that way.
    """
    quat = np.asarray(quat, dtype=np.float64)
    quat = quat / np.linalg.norm(quat, axis=-1, keepdims=True)
    quat = quat * np.where(quat[..., :1] < 0, -1.0, 1.0)  # w >= 0: rotation angle in [0, pi]
    vnorm = np.linalg.norm(quat[..., 1:], axis=-1)
    angle = 2.0 * np.arctan2(vnorm, quat[..., 0])
    return quat[..., 1:] * np.where(vnorm > 0, angle / np.maximum(vnorm, 1e-300), 0.0)[..., None]


def rotation_vector(matrix) -> np.ndarray:
    """The rotation vector (..., 3) of proper rotation(s) (..., 3, 3), |r| <= pi, exact to round-off.

    angle = atan2(|vee| / 2, (tr R - 1) / 2) with vee = vee(R - R^T) = 2 sin(angle) n (well conditioned
    at every angle, unlike arccos near 0 and pi). Up to pi / 2, r = angle / (2 sin angle) vee (a
    series below 1e-4). Beyond, vee shrinks toward the half turn and its direction loses digits
    (the round trip lost 6e-10 at 1e-3 rad from pi), so the axis comes from the symmetric part,
    (R + R^T) / 2 - cos(angle) I = (1 - cos angle) n n^T (its largest diagonal column), signed by vee.
    """
    m = np.asarray(matrix, dtype=np.float64)
    tr = np.trace(m, axis1=-2, axis2=-1)
    vee = np.stack([m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]], -1)
    cos = 0.5 * (tr - 1.0)
    angle = np.arctan2(0.5 * np.sqrt(np.einsum("...i,...i->...", vee, vee)), cos)
    small = angle < 1e-4
    sin = np.where(small, 1.0, np.sin(angle))
    factor = np.where(small, 0.5 * (1.0 + angle * angle / 6.0), 0.5 * angle / sin)
    r = factor[..., None] * vee
    wide = angle > 0.5 * np.pi
    if np.any(wide):
        mw, cw = m[wide], cos[wide]
        b = 0.5 * (mw + np.swapaxes(mw, -1, -2)) - cw[:, None, None] * np.eye(3)
        diag = np.diagonal(b, axis1=-2, axis2=-1)
        j = np.argmax(diag, axis=-1)
        rows = np.arange(len(j))
        n = b[rows, :, j] / np.sqrt(diag[rows, j] * (1.0 - cw))[:, None]
        n *= np.where(np.einsum("ki,ki->k", n, vee[wide]) < 0.0, -1.0, 1.0)[:, None]
        r = np.array(r)
        r[wide] = angle[wide][:, None] * n
    return r


def _rotvec_one(m):
    """:func:`rotation_vector` of one rotation ((3, 3) array or row-major 9-tuple) in scalar arithmetic."""
    m00, m01, m02, m10, m11, m12, m20, m21, m22 = m.ravel().tolist() if isinstance(m, np.ndarray) else m
    v0, v1, v2 = m21 - m12, m02 - m20, m10 - m01
    cos = 0.5 * (m00 + m11 + m22 - 1.0)
    angle = math.atan2(0.5 * math.sqrt(v0 * v0 + v1 * v1 + v2 * v2), cos)
    if angle <= 0.5 * math.pi:
        factor = 0.5 * (1.0 + angle * angle / 6.0) if angle < 1e-4 else 0.5 * angle / math.sin(angle)
        return (factor * v0, factor * v1, factor * v2)
    d = (m00 - cos, m11 - cos, m22 - cos)  # the diagonal of (R + R^T) / 2 - cos I
    j = max(range(3), key=d.__getitem__)
    col = [(m00 - cos, 0.5 * (m10 + m01), 0.5 * (m20 + m02)),
           (0.5 * (m01 + m10), m11 - cos, 0.5 * (m21 + m12)),
           (0.5 * (m02 + m20), 0.5 * (m12 + m21), m22 - cos)][j]  # fmt: skip
    scale = angle / math.sqrt(d[j] * (1.0 - cos))
    if col[0] * v0 + col[1] * v1 + col[2] * v2 < 0.0:
        scale = -scale
    return (scale * col[0], scale * col[1], scale * col[2])


def _check_rotation(name: str, rotation) -> np.ndarray:
    r = as_finite(name, rotation)
    if r.shape != (3, 3):
        raise ValueError(f"{name} must be a (3, 3) matrix, got shape {r.shape}")
    err = float(np.abs(r.T @ r - np.eye(3)).max())
    if err > _ROT_TOL:
        raise ValueError(f"{name} must be orthonormal (|R^T R - I| = {err:.3g} > {_ROT_TOL})")
    if np.linalg.det(r) < 0:
        raise ValueError(f"{name} must be a proper rotation (det = +1); det = {np.linalg.det(r):.6g} is a reflection")
    return r


# -- the design ------------------------------------------------------------------------------------


_SKEW_AT = np.array([1, 2, 3, 5, 6, 7])  # the off-diagonal entries of a row-major 3 x 3 matrix
_SKEW_OF = np.array([2, 1, 2, 0, 1, 0])  # [r]x there is sign * r[_SKEW_OF]
_SKEW_SIGN = np.array([-1.0, 1.0, 1.0, -1.0, -1.0, 1.0])


def _rotations(r: np.ndarray, want_jl: bool):
    """(R, J_l) of rotation vectors r (B, 3): R = I + A [r]x + B [r]x^2 (:func:`rotation_matrix`'s
    formula) and, when asked, the left Jacobian J_l = R J_r = I + B [r]x + C [r]x^2 (else None), with
    [r]x^2 = r r^T - |r|^2 I. The coefficients are :func:`_rot_coeffs`' (its series only if some |r| < 0.1)."""
    t2 = (r * r).sum(axis=1)
    t = np.sqrt(t2)
    if (t < 0.1).any():
        a, b, c = _rot_coeffs(r)
    else:
        sin = np.sin(t)
        a = sin / t
        half = 0.5 * t
        b = np.sin(half)
        b /= half
        b *= b
        b *= 0.5
        c = (t - sin) / (t2 * t) if want_jl else None
    br = b[:, None] * r
    rot = br[:, :, None] * r[:, None, :]
    flat = rot.reshape(-1, 9)
    flat[:, ::4] += (1.0 - b * t2)[:, None]
    flat[:, _SKEW_AT] += (a[:, None] * r)[:, _SKEW_OF] * _SKEW_SIGN
    if not want_jl:
        return rot, None
    jl = (c[:, None] * r)[:, :, None] * r[:, None, :]
    flat = jl.reshape(-1, 9)
    flat[:, ::4] += (1.0 - c * t2)[:, None]
    flat[:, _SKEW_AT] += br[:, _SKEW_OF] * _SKEW_SIGN
    return rot, jl


def _skew_series_one(r0: float, r1: float, r2: float, t2: float, p: float, q: float) -> tuple:
    """I + p [r]x + q [r]x^2 of one rotation vector r (|r|^2 = t2) as a row-major 9-tuple, with
    [r]x^2 = r r^T - t2 I; each product in :func:`_rotations`' order ((q r_i) r_j)."""
    diag = 1.0 - q * t2
    qr0, qr1, qr2 = q * r0, q * r1, q * r2
    pr0, pr1, pr2 = p * r0, p * r1, p * r2
    return (
        diag + qr0 * r0,
        qr0 * r1 - pr2,
        qr0 * r2 + pr1,
        qr1 * r0 + pr2,
        diag + qr1 * r1,
        qr1 * r2 - pr0,
        qr2 * r0 - pr1,
        qr2 * r1 + pr0,
        diag + qr2 * r2,
    )


def _rotation_one(r0: float, r1: float, r2: float) -> tuple:
    """:func:`rotation_matrix` of one rotation vector, as a row-major 9-tuple of floats (same formulas)."""
    t2 = r0 * r0 + r1 * r1 + r2 * r2
    t = math.sqrt(t2)
    if t < 0.1:
        a = 1 - t2 / 6 * (1 - t2 / 20 * (1 - t2 / 42 * (1 - t2 / 72)))
        b = 0.5 * (1 - t2 / 12 * (1 - t2 / 30 * (1 - t2 / 56 * (1 - t2 / 90))))
    else:
        half = 0.5 * t
        a = math.sin(t) / t
        b = 0.5 * (math.sin(half) / half) ** 2
    return _skew_series_one(r0, r1, r2, t2, a, b)


def _left_jacobian_one(r0: float, r1: float, r2: float) -> tuple:
    """J_l = I + B [r]x + C [r]x^2 of one rotation vector (:func:`_rotations`), a row-major 9-tuple."""
    t2 = r0 * r0 + r1 * r1 + r2 * r2
    t = math.sqrt(t2)
    if t < 0.1:
        b = 0.5 * (1 - t2 / 12 * (1 - t2 / 30 * (1 - t2 / 56 * (1 - t2 / 90))))
        c = (1 - t2 / 20 * (1 - t2 / 42 * (1 - t2 / 72 * (1 - t2 / 110)))) / 6
    else:
        half = 0.5 * t
        b = 0.5 * (math.sin(half) / half) ** 2
        c = (t - math.sin(t)) / (t2 * t)
    return _skew_series_one(r0, r1, r2, t2, b, c)
