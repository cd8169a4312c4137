"""Three poses -> the four revolute axes of a Bennett linkage, by quadratic motion interpolation.

Brunnthaler, Schroecker & Husty (2005), DESIGN.md section 12. Dual quaternions ``sigma = p + eps d`` (8,)
(p the rotation's unit quaternion, scalar first, d = t p / 2 with t the translation as a pure quaternion),
so that ``sigma_A sigma_B`` is "B, then A" and x -> R x + t. The Study form ``B(x, y) = (x_p . y_d +
x_d . y_p) / 2`` vanishes on poses (B(x, x) = 0).

The quadratic motion polynomial ``C(t) = alpha p2 + (p1 - alpha p2 - omega p0) t + omega p0 t^2`` visits
p0 at t = infinity, p1 at t = 1 and p2 at t = 0; it is a motion (B(C(t), C(t)) = 0 for every t) iff
B(C_0, C_1) = B(C_1, C_2) = 0, which gives omega = B(p1, p2) / B(p0, p2) and alpha = B(p0, p1) / B(p0, p2).
Written ``C(t) = M(t) c`` with ``c = omega p0`` and M monic, ``M(t) = t^2 + m1 t + m0``, its norm polynomial
N(t) = M(t) M(t)~ is a real quartic, generically the product of two irreducible real quadratics N1 N2.
Dividing M by N1 leaves a linear remainder ``r1 t + r0`` whose zero h2 = -r1^-1 r0 gives ``M(t) = (t - h1)
(t - h2)``, h1 = -m1 - h2; N2 gives the other factorization (t - k1)(t - k2). Each linear factor (t - h)
is a rotation about one fixed line: its Plucker coordinates are h's vector parts. M(infinity) is the
identity, so at pose 0: the ground holds h1 and k1, the moving link (the body's) holds h2 and k2, and
the loop h1 - h2 - k2 - k1 is the Bennett linkage visiting the three poses.
"""

from __future__ import annotations

import numpy as np

DEGENERATE_TOL = 1e-9
"""A relative size below which a quantity is treated as zero (a Study form, a norm, a root gap): the inputs
are poses exact to about 1e-15, and quantities this small mean the configuration is degenerate to
within 6 orders of the round-off, where the construction loses every digit."""


class DegenerateMotion(ValueError):
    """Three poses for which the quadratic interpolation has no unique Bennett linkage (named in the message)."""


def qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Quaternion products (..., 4), scalar first."""
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        -1,
    )


def qconj(a: np.ndarray) -> np.ndarray:
    return a * np.array([1.0, -1.0, -1.0, -1.0])


def dq_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.concatenate(
        [qmul(a[..., :4], b[..., :4]), qmul(a[..., :4], b[..., 4:]) + qmul(a[..., 4:], b[..., :4])], -1
    )


def dq_inv(a: np.ndarray) -> np.ndarray:
    """(p + eps d)^-1 = p^-1 - eps p^-1 d p^-1 (any invertible primal part)."""
    p = a[..., :4]
    pinv = qconj(p) / (p * p).sum(-1, keepdims=True)
    return np.concatenate([pinv, -qmul(qmul(pinv, a[..., 4:]), pinv)], -1)


def matrix_to_quat(r: np.ndarray) -> np.ndarray:
    """Unit quaternion (4,) of a rotation matrix (Shepperd: the largest of the four squares is the pivot)."""
    tr = np.trace(r)
    cands = np.array([tr, r[0, 0], r[1, 1], r[2, 2]])
    k = int(np.argmax(cands))
    if k == 0:
        w = 0.5 * np.sqrt(1.0 + tr)
        q = [w, (r[2, 1] - r[1, 2]) / (4 * w), (r[0, 2] - r[2, 0]) / (4 * w), (r[1, 0] - r[0, 1]) / (4 * w)]
    else:
        i, j, m = (k - 1, k % 3, (k + 1) % 3)
        v = np.zeros(3)
        v[i] = 0.5 * np.sqrt(1.0 + 2.0 * r[i, i] - tr)
        v[j] = (r[j, i] + r[i, j]) / (4 * v[i])
        v[m] = (r[m, i] + r[i, m]) / (4 * v[i])
        q = [(r[m, j] - r[j, m]) / (4 * v[i]), *v]
    return np.array(q, dtype=np.float64)


def dq_from_pose(pose: np.ndarray) -> np.ndarray:
    """Dual quaternion (8,) of a rigid pose (4, 4)."""
    p = matrix_to_quat(pose[:3, :3])
    t = np.concatenate([[0.0], pose[:3, 3]])
    return np.concatenate([p, 0.5 * qmul(t, p)])


def study(x: np.ndarray, y: np.ndarray) -> float:
    """The Study form B(x, y) = (x_p . y_d + x_d . y_p) / 2."""
    return 0.5 * float(x[:4] @ y[4:] + x[4:] @ y[:4])


def _line(h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The fixed line of the rotation t - h: (point nearest the origin, unit direction)."""
    v, w = h[1:4], h[5:8]
    n = np.linalg.norm(v)
    u, m = v / n, w / n  # sigma = cos + sin (u + eps m) with m = q x u (DESIGN: derived in the docstring)
    return np.cross(u, m), u


def _norm_quartic(m1: np.ndarray, m0: np.ndarray) -> np.ndarray:
    """Coefficients (highest first) of N(t) = P(t) conj(P(t)), P = t^2 + m1_p t + m0_p (primal parts)."""
    a, b = m1[:4], m0[:4]
    return np.array([1.0, 2.0 * a[0], a @ a + 2.0 * b[0], 2.0 * (a @ b), b @ b])


def bennett_axes(p0: np.ndarray, p1: np.ndarray, p2: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """The four axes (point, unit direction) h1, h2, k2, k1 in loop order, at pose 0 (module docstring).

    Args:
        p0, p1, p2: the three poses' dual quaternions (8,).

    Raises:
        DegenerateMotion: naming the case: two poses coincide or differ by a pure rotation or a pure
            translation (their Study form B vanishes: the weights omega = B(p1, p2) / B(p0, p2) and
            alpha = B(p0, p1) / B(p0, p2) are zero or infinite), a norm polynomial with a real root or a
            repeated factor (a planar, spherical or translational motion: infinitely many or no Bennett
            factorizations), or a linear remainder with no invertible primal part.
    """
    for (i, x), (j, y) in ((0, p0), (1, p1)), ((0, p0), (2, p2)), ((1, p1), (2, p2)):
        if abs(study(x, y)) <= DEGENERATE_TOL * np.linalg.norm(x) * np.linalg.norm(y):
            raise DegenerateMotion(
                f"degenerate poses: the Study form of poses {i} and {j} vanishes (they coincide, or differ by a pure "
                "rotation or a pure translation: no slide along their screw axis); the quadratic interpolant "
                "through them has no finite weights, no unique Bennett linkage"
            )
    b02 = study(p0, p2)
    omega, alpha = study(p1, p2) / b02, study(p0, p1) / b02
    c = omega * p0
    cinv = dq_inv(c)
    m1 = dq_mul(p1 - alpha * p2 - omega * p0, cinv)
    m0 = dq_mul(alpha * p2, cinv)
    roots = np.roots(_norm_quartic(m1, m0))
    size = max(1.0, float(np.abs(roots).max()))
    if np.any(np.abs(roots.imag) <= DEGENERATE_TOL * size):
        raise DegenerateMotion(
            "degenerate poses: the motion's norm polynomial has a real root (the rotations pass through a "
            "half-turn relation that no revolute pair factors); no Bennett linkage"
        )
    upper = np.sort_complex(roots[roots.imag > 0])
    if len(upper) != 2 or abs(upper[0] - upper[1]) <= DEGENERATE_TOL * size:
        raise DegenerateMotion(
            "degenerate poses: the norm polynomial is a square (a planar or spherical motion, or a rotation "
            "about one axis): infinitely many factorizations, no unique Bennett linkage"
        )
    factors = []
    for root in upper:
        mu1, mu0 = -2.0 * root.real, abs(root) ** 2  # N_i = t^2 + mu1 t + mu0
        r1, r0 = m1.copy(), m0.copy()
        r1[0] -= mu1
        r0[0] -= mu0
        if np.linalg.norm(r1[:4]) <= DEGENERATE_TOL * max(1.0, np.linalg.norm(m1[:4])):
            raise DegenerateMotion("degenerate poses: the remainder has no invertible leading coefficient")
        second = -dq_mul(dq_inv(r1), r0)
        first = -m1 - second
        for h in (first, second):
            if np.linalg.norm(h[1:4]) <= DEGENERATE_TOL * max(1.0, np.linalg.norm(h[:4])):
                raise DegenerateMotion("degenerate poses: a factor is a translation, not a rotation")
        factors.append((_line(first), _line(second)))
    (h1, h2), (k1, k2) = factors
    return [h1, h2, k2, k1]


__all__ = ["DEGENERATE_TOL", "DegenerateMotion", "bennett_axes", "dq_from_pose", "dq_inv", "dq_mul", "qmul", "study"]
