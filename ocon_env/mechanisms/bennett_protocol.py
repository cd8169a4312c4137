"""The Bennett member in the paper protocol's normalized units (DESIGN.md section 3): the scorer's kernel.

A proposal is (a12n, alpha12) with a12n = a12 / a23 / c99, and the normalized joint-3 position is
p = (-1/c99 - a12n cos theta2, -a12n cos(alpha23) sin theta2, a12n sin(alpha23) sin theta2),
the circle of :mod:`ocon_env.mechanisms.bennett` divided by a23 c99. Gate 1 reads |sin alpha12| <= a12n c99.
``ocon_env.scoring`` (the one batched scorer every method shares) reads Bennett only through here.
"""

from __future__ import annotations

import math

import numpy as np

_TINY = np.finfo(float).tiny


def a12_to_norm(a12, c99: float) -> np.ndarray:
    """Raw a12 (a12 + a23 = 1) -> normalized a12n = a12 / a23 / c99."""
    a12 = np.asarray(a12, dtype=np.float64)
    return a12 / (1.0 - a12) / c99


def a12_to_raw(a12n, c99: float) -> np.ndarray:
    """Normalized a12n -> raw a12 = rho / (1 + rho), rho = a12n c99."""
    rho = np.asarray(a12n, dtype=np.float64) * c99
    return rho / (1.0 + rho)


def alpha23(a12n, alpha12, c99: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(alpha23, feasible, excess) for normalized proposals; alpha23 is finite everywhere.

    The normalized-units twin of ``ocon_env.kinematics.alpha23`` (raw a12), plus Gate 1's excess.
    """
    rho = np.maximum(np.asarray(a12n, dtype=np.float64) * c99, _TINY)
    ratio = np.sin(alpha12) / rho
    excess = np.maximum(np.abs(ratio) - 1.0, 0.0)
    feasible = (excess == 0.0) & (np.asarray(a12n) > 0)
    return np.arcsin(np.clip(ratio, -1.0, 1.0)), feasible, excess


def joint3(a12n, alpha12, theta, c99: float, *, derivative: bool = False):
    """Normalized joint-3 positions (..., 3) at driving angles ``theta`` (all broadcast).

    With ``derivative=True`` also returns dp/dtheta1 (..., 3), exact.
    Where a proposal is infeasible the values are those of the clipped ratio (finite, meaningless).
    """
    a12n = np.asarray(a12n, dtype=np.float64)
    alpha12 = np.asarray(alpha12, dtype=np.float64)
    b, _, _ = alpha23(a12n, alpha12, c99)
    # K = N / D, here divided by a23 c99: N = 1 + rho, D = cos(alpha12) - rho cos(alpha23), rho = a12n c99
    rho = a12n * c99
    n = 1.0 + rho
    d = np.cos(alpha12) - rho * np.cos(b)
    a = d * np.sin(0.5 * theta)
    c = n * np.cos(0.5 * theta)
    inv = 1.0 / np.maximum(a * a + c * c, _TINY)
    cos2 = (a * a - c * c) * inv
    sin2 = 2.0 * a * c * inv
    cb, sb = np.cos(b), np.sin(b)
    p = np.stack([-1.0 / c99 - a12n * cos2, -a12n * cb * sin2, a12n * sb * sin2], axis=-1)
    if not derivative:
        return p
    dtheta2 = -n * d * inv  # d theta2 / d theta1
    dp = np.stack([a12n * sin2, -a12n * cb * cos2, a12n * sb * cos2], axis=-1) * dtheta2[..., None]
    return p, dp


def joint3_sum_sq_one(a12n: float, alpha12: float, targets: list, c99: float, half_angles: tuple):
    """Scalar kernel of the fixed-phase fit: (sum over waypoints of |p - target|^2, 0.0), or
    (None, excess) for an infeasible proposal. ``half_angles``: (sin, cos) of theta1 / 2 per waypoint."""
    rho = a12n * c99
    sa = math.sin(alpha12)
    ratio = sa / rho if rho > _TINY else math.copysign(math.inf, sa) if sa else 0.0
    excess = abs(ratio) - 1.0
    if excess > 0.0 or not a12n > 0:
        return None, excess
    b = math.asin(ratio)
    cb, sb = math.cos(b), math.sin(b)
    n = 1.0 + rho
    d = math.cos(alpha12) - rho * cb
    x0 = -1.0 / c99
    total = 0.0
    for (sh, ch), (tx, ty, tz) in zip(half_angles, targets, strict=True):
        a = d * sh
        c = n * ch
        inv = 1.0 / max(a * a + c * c, _TINY)
        cos2 = (a * a - c * c) * inv
        sin2 = 2.0 * a * c * inv
        dx = x0 - a12n * cos2 - tx
        dy = -a12n * cb * sin2 - ty
        dz = a12n * sb * sin2 - tz
        total += dx * dx + dy * dy + dz * dz
    return total, 0.0
