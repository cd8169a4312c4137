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


# -- the protocol's exact inverse (``agents.analytic``): the circle through the waypoints (DESIGN.md section 2) --
#
# In the normalized frame the joint-3 point of every Bennett linkage moves on a circle with a known
# centre c = (-1/c99, 0, 0) (the joint-4 axis, at distance a23 = 1 from the base axis), radius a12n, in
# the plane through the base x axis with normal (0, sin alpha23, cos alpha23):
#
#     p(theta1) = c + a12n (-cos theta2, -cos(alpha23) sin theta2, sin(alpha23) sin theta2),
#     tan(theta1 / 2) tan(theta2 / 2) = K = (1 + rho) / (cos(alpha12) - rho cos(alpha23)),  rho = a12n c99,
#     sin(alpha12) = rho sin(alpha23)  (the Bennett ratio).
#
# So, per problem, all in closed form:
#
# 1. plane: the total-least-squares line through the origin of the waypoints' (y, z) -> alpha23 in
#    [-pi/2, pi/2] (one waypoint off the x axis suffices; more waypoints, or noise: least squares);
# 2. radius: the mean in-plane distance to the centre -> a12n, rho;
# 3. theta2 of each waypoint from its angle on the circle;
# 4. known phase (theta1 of each waypoint): the least-squares D in D s1 s2 = (1 + rho) c1 c2 (s, c: sines
#    and cosines of the half angles) gives cos(alpha12) = D + rho cos(alpha23) and with the Bennett ratio
#    alpha12 = atan2(rho sin alpha23, D + rho cos alpha23): the right twin directly, and well conditioned
#    at alpha12 = pi/2 where the arcsin is not;
# 5. candidates: that one, the arcsin twins alpha12 and pi - alpha12, and the same with the plane's
#    orientation flipped, which matters only at |alpha23| = pi/2 (:func:`circle_candidates`); the caller
#    scores them with the shared FK scorer. Free phase: :func:`circle_theta1` gives each candidate's own
#    theta1 of every waypoint.

_TWO_PI = 2.0 * np.pi


def circle_candidates(positions, c99: float, theta=None) -> dict:
    """The circle fit of steps 1-5 for a batch of waypoint sets ``positions`` (B, N, 3), batched.

    Returns a dict: ``w`` (positions relative to the circle's centre), ``alpha23`` (B,), ``a12n`` (B,),
    ``plane_ok``, ``radius_ok``, ``phase_ok`` (B,) and ``alpha12`` (B, C): the candidates, in [0, 2 pi),
    finite (with a known phase the first is the phase's alpha12 and the third its twin)."""
    P = positions
    w = P.copy()
    w[..., 0] += 1.0 / c99  # relative to the circle's centre (B, N, 3)
    y, z = w[..., 1], w[..., 2]
    syy, szz, syz = np.sum(y * y, -1), np.sum(z * z, -1), np.sum(y * z, -1)
    scale = np.sum(w * w, axis=(-1, -2))
    # 1. plane: major axis of the (y, z) scatter, direction (cos phi, sin phi) ~ (-cos b, sin b)
    phi = 0.5 * np.arctan2(2.0 * syz, syy - szz)
    b = np.mod(np.pi / 2 - phi, np.pi) - np.pi / 2  # (B,) in [-pi/2, pi/2)
    plane_ok = (syy + szz) > (1e-24 * scale)
    # 2. radius: in-plane distance to the centre
    cb, sb = np.cos(b), np.sin(b)
    normal = np.stack([np.zeros_like(b), sb, cb], -1)[:, None, :]
    w_in = w - np.sum(w * normal, -1, keepdims=True) * normal
    a12n = np.mean(np.linalg.norm(w_in, axis=-1), -1)
    radius_ok = a12n > 1e-12 * max(1.0 / c99, 1e-300)
    a12n = np.where(radius_ok, a12n, 1.0 / c99)
    rho = a12n * c99

    phase_ok = np.zeros(P.shape[0], bool)
    s0 = circle_arcsin(rho, sb)
    if theta is not None:
        # the phase candidate for both orientations of the plane (they differ only at |b| = pi/2),
        # the first one's twin (so its fit is known) and the principal arcsin as a fallback
        cand = []
        for bb in (b, b - np.sign(b + (b == 0)) * np.pi):
            alpha, ok = circle_phase_alpha(w, theta, bb, rho)
            cand.append(alpha)
            phase_ok |= ok
        cand += [np.pi - cand[0], s0]
    else:
        s1 = circle_arcsin(rho, -sb)  # the flipped orientation
        cand = [s0, np.pi - s0, s1, np.pi - s1]
    cand = np.mod(np.stack(cand, -1), _TWO_PI)  # (B, C)
    cand = np.where(np.isfinite(cand), cand, 0.5 * np.pi)
    return dict(w=w, alpha23=b, a12n=a12n, plane_ok=plane_ok, radius_ok=radius_ok, phase_ok=phase_ok, alpha12=cand)


def twin_alpha12(alpha12) -> np.ndarray:
    """The twin pi - alpha12 (same a12n, same circle, mirrored phase), in [0, 2 pi)."""
    return np.mod(np.pi - alpha12, _TWO_PI)


def circle_arcsin(rho, s):
    """The principal alpha12 = arcsin(rho s) of the Bennett ratio, clipped."""
    return np.arcsin(np.clip(rho * s, -1.0, 1.0))


def circle_half_angles_theta2(w, b):
    """cos and sin of theta2 / 2 of every waypoint on the circle of plane angle b (B,)."""
    cb, sb = np.cos(b)[:, None], np.sin(b)[:, None]
    along = -w[..., 1] * cb + w[..., 2] * sb  # component along (0, -cos b, sin b)
    th2 = np.arctan2(along, -w[..., 0])
    return np.cos(0.5 * th2), np.sin(0.5 * th2)


def circle_phase_alpha(w, theta, b, rho):
    """alpha12 from the known driving angles: least-squares D, then atan2 with the Bennett ratio."""
    c2, s2 = circle_half_angles_theta2(w, b)
    c1, s1 = np.cos(0.5 * theta), np.sin(0.5 * theta)
    g, h = s1 * s2, c1 * c2  # D g = (1 + rho) h per waypoint
    den = np.sum(g * g, -1)
    ok = den > 1e-20
    D = (1.0 + rho) * np.sum(g * h, -1) / np.where(ok, den, 1.0)
    sin_a, cos_a = rho * np.sin(b), D + rho * np.cos(b)
    # noisy data can land outside Gate 1: move to the nearest feasible alpha12 (|sin| = rho)
    r = np.hypot(sin_a, cos_a)
    over = (np.abs(sin_a) > rho * r) & (rho < 1.0)
    sin_a = np.where(over, np.sign(sin_a) * rho, sin_a)
    cos_a = np.where(over, np.sign(cos_a + (cos_a == 0)) * np.sqrt(np.maximum(1.0 - rho * rho, 0.0)), cos_a)
    alpha = np.arctan2(sin_a, cos_a)
    return np.where(ok, alpha, np.arcsin(np.clip(rho * np.sin(b), -1, 1))), ok


def circle_theta1(positions, a_c, cand, c99: float):
    """Free phase: each candidate's own theta1 (B, C, N) of every waypoint, from its angle theta2 on the
    candidate's circle. ``a_c``, ``cand``: (B, C) normalized candidates; ``positions``: (B, N, 3)."""
    rho = a_c * c99
    b, _, _ = alpha23(a_c, cand, c99)  # (B, C)
    w = positions.copy()
    w[..., 0] += 1.0 / c99
    B, C = cand.shape
    wb = np.repeat(w[:, None], C, axis=1).reshape(B * C, -1, 3)
    c2, s2 = circle_half_angles_theta2(wb, b.reshape(-1))
    c2, s2 = c2.reshape(B, C, -1), s2.reshape(B, C, -1)
    D = (np.cos(cand) - rho * np.cos(b))[..., None]
    return 2.0 * np.arctan2((1.0 + rho)[..., None] * c2, D * s2)  # (B, C, N)


# -- the paper's domain and Gate 1 in normalized units (``agents.problem``) -----------------------------------

A12_BOUNDS = (0.02, 0.98)
"""The paper's search box for raw a12 (a12 + a23 = 1), both intervals joined."""
ALPHA12_BOUNDS = (0.0, 2.0 * np.pi)
"""The paper's search box for alpha12 (one period)."""


def gate1_projection(a12n, alpha12, c99: float, margin: float = 1e-9) -> tuple[np.ndarray, np.ndarray]:
    """Raise a12n where Gate 1 fails so that |sin alpha12| <= a12n c99 (with a relative margin).

    Returns (a12n, projected mask). alpha12 is wrapped into [0, 2 pi).
    """
    a12n = np.asarray(a12n, dtype=np.float64)
    alpha12 = np.mod(np.asarray(alpha12, dtype=np.float64), _TWO_PI)
    need = np.abs(np.sin(alpha12)) / c99 * (1.0 + margin)
    projected = a12n < need
    return np.where(projected, np.maximum(need, 1e-300), a12n), projected


# -- the LM's residuals and analytic Jacobian on the waypoints (``agents.local``) -------------------------------
#
# Residuals are the per-waypoint position differences p(theta_i; a12n, alpha12) - w_i, parameters
# x = (a12n, alpha12). With rho = a12n c99, b = alpha23 = arcsin(sin(alpha12) / rho), N = 1 + rho,
# D = cos(alpha12) - rho cos(b), tan(theta2 / 2) = N cos(theta1 / 2) / (D sin(theta1 / 2)) and
# p = c + a12n (-cos theta2, -cos b sin theta2, sin b sin theta2):
#
#     db/da12n = -tan(b) / a12n,          db/dalpha12 = cos(alpha12) / (rho cos b)
#     dtheta2 = sin(theta1) (D dN - N dD) / (A^2 + C^2),   A = D sin(theta1/2), C = N cos(theta1/2)
#     dN = c99 da12n,  dD = -sin(alpha12) dalpha12 - c99 cos(b) da12n + rho sin(b) db

_TINY_LM = 1e-300


def joint3_residual_jacobian(a12n, alpha12, theta, targets, c99: float, *, jacobian: bool = True):
    """Residuals (..., N, 3) and, optionally, d residual / d(a12n, alpha12) (..., N, 3, 2).

    ``a12n``, ``alpha12``: (...); ``theta``: (..., N); ``targets``: (..., N, 3). Proposals must be
    feasible for the Jacobian to be meaningful (at Gate 1's boundary it is clipped, finite).
    """
    a = np.asarray(a12n, dtype=np.float64)[..., None]
    al = np.asarray(alpha12, dtype=np.float64)[..., None]
    p = joint3(a, al, theta, c99)
    r = p - targets
    if not jacobian:
        return r
    b, _, _ = alpha23(a, al, c99)
    rho = a * c99
    cb, sb = np.cos(b), np.sin(b)
    cb_safe = np.maximum(cb, 1e-12)
    db_da = -sb / (np.maximum(a, _TINY_LM) * cb_safe)
    db_dal = np.cos(al) / (np.maximum(rho, _TINY_LM) * cb_safe)
    n, d = 1.0 + rho, np.cos(al) - rho * cb
    s1, c1 = np.sin(0.5 * theta), np.cos(0.5 * theta)
    A, C = d * s1, n * c1
    inv = 1.0 / np.maximum(A * A + C * C, _TINY_LM)
    cos2, sin2 = (A * A - C * C) * inv, 2.0 * A * C * inv
    dd_da = -c99 * cb + rho * sb * db_da
    dd_dal = -np.sin(al) + rho * sb * db_dal
    k = np.sin(theta) * inv
    dth_da = k * (d * c99 - n * dd_da)
    dth_dal = k * (-n * dd_dal)
    dp_dth = np.stack([a * sin2, -a * cb * cos2, a * sb * cos2], -1)
    dp_db = np.stack([np.zeros_like(cos2), a * sb * sin2, a * cb * sin2], -1)
    dp_da = np.stack([-cos2, -cb * sin2, sb * sin2], -1)
    J_a = dp_da + dp_db * db_da[..., None] + dp_dth * dth_da[..., None]
    J_al = dp_db * db_dal[..., None] + dp_dth * dth_dal[..., None]
    return r, np.stack([J_a, J_al], -1)


def joint3_residual_jacobian_one(x, th, s1, c1, sin_t, tgt, c99: float, penalty: float):
    """Residuals (3N + 1,) and Jacobian (3N + 1, 2) of one problem; scalar math, numpy over N only.

    The same formulas as :func:`joint3_residual_jacobian` (checked against it in the tests); the last row pulls
    proposals outside Gate 1 back inside. The positions are recomputed by ````joint3```` at the
    end of the solve (the returned fit), so a slip here could not pass unseen.
    """
    a, al = float(x[0]), float(x[1])
    sal, cal = math.sin(al), math.cos(al)
    rho = a * c99
    ratio = sal / rho if rho > 0 else math.copysign(2.0, sal)
    excess = max(abs(ratio) - 1.0, 0.0)
    b = math.asin(min(max(ratio, -1.0), 1.0))
    cb, sb = math.cos(b), math.sin(b)
    cbs = max(cb, 1e-12)
    n, d = 1.0 + rho, cal - rho * cb
    A, C = d * s1, n * c1
    inv = 1.0 / np.maximum(A * A + C * C, _TINY_LM)
    cos2, sin2 = (A * A - C * C) * inv, 2.0 * A * C * inv
    m = len(th)
    r = np.empty(3 * m + 1)
    r[0 : 3 * m : 3] = -1.0 / c99 - a * cos2 - tgt[:, 0]
    r[1 : 3 * m : 3] = -a * cb * sin2 - tgt[:, 1]
    r[2 : 3 * m : 3] = a * sb * sin2 - tgt[:, 2]
    r[-1] = penalty * excess + (0.0 if a > 0 else penalty * (1e-9 - a))
    db_da = -sb / (max(a, _TINY_LM) * cbs) if excess == 0 else 0.0
    db_dal = cal / (max(rho, _TINY_LM) * cbs) if excess == 0 else 0.0
    dd_da = -c99 * cb + rho * sb * db_da
    dd_dal = -sal + rho * sb * db_dal
    k = sin_t * inv
    dth_da = k * (d * c99 - n * dd_da)
    dth_dal = k * (-n * dd_dal)
    J = np.zeros((3 * m + 1, 2))
    J[0 : 3 * m : 3, 0] = -cos2 + a * sin2 * dth_da
    J[1 : 3 * m : 3, 0] = -cb * sin2 + a * sb * sin2 * db_da - a * cb * cos2 * dth_da
    J[2 : 3 * m : 3, 0] = sb * sin2 + a * cb * sin2 * db_da + a * sb * cos2 * dth_da
    J[0 : 3 * m : 3, 1] = a * sin2 * dth_dal
    J[1 : 3 * m : 3, 1] = a * sb * sin2 * db_dal - a * cb * cos2 * dth_dal
    J[2 : 3 * m : 3, 1] = a * cb * sin2 * db_dal + a * sb * cos2 * dth_dal
    if excess > 0 and a > 0:
        J[-1] = penalty * np.array([-abs(ratio) / a, math.copysign(1.0, sal) * cal / rho])
    return r, J
