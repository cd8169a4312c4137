"""The exact inverse: the circle through the waypoints (DESIGN.md section 2), batched.

In the normalized frame the joint-3 point of every Bennett linkage moves on a circle with a known
centre c = (-1/c99, 0, 0) (the joint-4 axis, at distance a23 = 1 from the base axis), radius a12n, in
the plane through the base x axis with normal (0, sin alpha23, cos alpha23):

    p(theta1) = c + a12n (-cos theta2, -cos(alpha23) sin theta2, sin(alpha23) sin theta2),
    tan(theta1 / 2) tan(theta2 / 2) = K = (1 + rho) / (cos(alpha12) - rho cos(alpha23)),  rho = a12n c99,
    sin(alpha12) = rho sin(alpha23)  (the Bennett ratio).

So, per problem, all in closed form:

1. plane: the total-least-squares line through the origin of the waypoints' (y, z) -> alpha23 in
   [-pi/2, pi/2] (one waypoint off the x axis suffices; more waypoints, or noise: least squares);
2. radius: the mean in-plane distance to the centre -> a12n, rho;
3. theta2 of each waypoint from its angle on the circle;
4. known phase (theta1 of each waypoint): the least-squares D in D s1 s2 = (1 + rho) c1 c2 (s, c: sines
   and cosines of the half angles) gives cos(alpha12) = D + rho cos(alpha23) and with the Bennett ratio
   alpha12 = atan2(rho sin alpha23, D + rho cos alpha23): the right twin directly, and well conditioned
   at alpha12 = pi/2 where the arcsin is not;
5. candidates (that one, the arcsin twins alpha12 and pi - alpha12, and the same with the plane's
   orientation flipped, which matters only at |alpha23| = pi/2) are scored by the shared FK scorer and
   the best one is returned.

Free phase: step 4 is impossible (theta1 unknown); the twins share the circle, so only the velocities
can tell them apart (step 5 compares each twin's central-difference velocities at its own theta1 of
each waypoint, in the dataset's stencil of 5- or 6-degree neighbours, with the targets'). Without
velocities, or where the twins' velocities differ by less than the stencil can resolve, the twin is
ambiguous and the result says so (``twin_ambiguous``).
"""

from __future__ import annotations

import numpy as np

from .output import SolverOutput
from .problem import TWO_PI, Problem

_EPS = np.finfo(float).eps


def solve(problem: Problem, *, rng=None, budget=None, x0=None, **options) -> SolverOutput:
    """Closed-form inverse of every problem in the batch. Options: none (``budget``/``x0`` ignored)."""
    if options:
        raise ValueError(f"analytic: unknown options {sorted(options)}")
    P, c99 = problem.positions, problem.c99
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

    theta = problem.theta
    phase_ok = np.zeros(problem.size, bool)
    s0 = _arcsin(rho, sb)
    if theta is not None:
        # the phase candidate for both orientations of the plane (they differ only at |b| = pi/2),
        # the first one's twin (so its fit is known) and the principal arcsin as a fallback
        cand = []
        for bb in (b, b - np.sign(b + (b == 0)) * np.pi):
            alpha, ok = _phase_alpha(w, theta, bb, rho)
            cand.append(alpha)
            phase_ok |= ok
        cand += [np.pi - cand[0], s0]
    else:
        s1 = _arcsin(rho, -sb)  # the flipped orientation
        cand = [s0, np.pi - s0, s1, np.pi - s1]
    cand = np.mod(np.stack(cand, -1), TWO_PI)  # (B, C)
    cand = np.where(np.isfinite(cand), cand, 0.5 * np.pi)
    a_c = np.broadcast_to(a12n[:, None], cand.shape)
    nfev = np.full(problem.size, cand.shape[1])
    if theta is not None:
        fit, _ = problem.fit(a_c, cand)
        score = fit
    else:
        fit, score = _free_scores(problem, a_c, cand)
    best = np.argmin(score, axis=-1)
    rows = np.arange(problem.size)
    alpha12 = cand[rows, best]
    best_fit = fit[rows, best]
    # the fit of the returned mechanism's twin pi - alpha12: equal means the phase cannot tell them apart
    twin = np.mod(np.pi - alpha12, TWO_PI)
    twin_fit = np.min(np.where(np.abs(_wrap(cand - twin[:, None])) < 1e-9, fit, np.inf), -1)
    if theta is not None and not np.all(np.isfinite(twin_fit)):
        twin_fit = np.where(np.isfinite(twin_fit), twin_fit, problem.fit(a12n[:, None], twin[:, None])[0][:, 0])
    twin_score = np.min(np.where(np.abs(_wrap(cand - twin[:, None])) < 1e-9, score, np.inf), -1)
    gap = np.abs(twin_score - score[rows, best])
    ambiguous = ~(gap > 1e-12 + 1e-9 * np.abs(score[rows, best]))  # inf gap (twin not scored): not ambiguous
    if theta is None and problem.velocity is not None:
        # velocities in the dataset's stencil match the right twin to round-off; for any other stencil,
        # gaps under 2.5 % of the speed are within the stencil's own error: call those ambiguous
        speed = np.sqrt(np.mean(np.sum(problem.velocity**2, -1), -1))
        exact = (score[rows, best] - best_fit) <= 1e-9 * speed
        ambiguous |= (gap <= 0.025 * speed) & ~(exact & (gap > 1e-6 * speed))
    ambiguous &= np.abs(_wrap(twin - alpha12)) > 1e-6  # a twin pair that has not collapsed

    messages = []
    for i in range(problem.size):
        if not plane_ok[i]:
            messages.append("waypoints lie on the base x axis: the circle's plane is undetermined")
        elif not radius_ok[i]:
            messages.append("waypoints coincide with the circle's centre: the radius is undetermined")
        elif ambiguous[i]:
            why = "no velocities" if theta is None else "the waypoint phases carry no twin information"
            messages.append(f"closed-form circle fit; twin ambiguous ({why}): returned the principal twin")
        else:
            messages.append("closed-form circle fit")
    converged = plane_ok & radius_ok
    return SolverOutput(
        a12n=a12n,
        alpha12=alpha12,
        nfev=nfev,
        nit=np.ones(problem.size, int),
        messages=messages,
        converged=converged,
        extras=dict(
            alpha23=b, twin_fit=twin_fit, twin_ambiguous=ambiguous, phase_used=phase_ok, candidate_fit=best_fit
        ),
    )


def _arcsin(rho, s):
    return np.arcsin(np.clip(rho * s, -1.0, 1.0))


def _wrap(x):
    return np.mod(x + np.pi, TWO_PI) - np.pi


def _half_angles_theta2(w, b):
    """cos and sin of theta2 / 2 of every waypoint on the circle of plane angle b (B,)."""
    cb, sb = np.cos(b)[:, None], np.sin(b)[:, None]
    along = -w[..., 1] * cb + w[..., 2] * sb  # component along (0, -cos b, sin b)
    th2 = np.arctan2(along, -w[..., 0])
    return np.cos(0.5 * th2), np.sin(0.5 * th2)


def _phase_alpha(w, theta, b, rho):
    """alpha12 from the known driving angles: least-squares D, then atan2 with the Bennett ratio."""
    c2, s2 = _half_angles_theta2(w, b)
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


def _free_scores(problem: Problem, a_c, cand):
    """Free phase: fit at each candidate's own theta1 of the waypoints, plus a velocity tie-break."""
    from ocon_env import scoring

    c99 = problem.c99
    rho = a_c * c99
    b, _, _ = scoring.alpha23(a_c, cand, c99)  # (B, C)
    w = problem.positions.copy()
    w[..., 0] += 1.0 / c99
    B, C = cand.shape
    wb = np.repeat(w[:, None], C, axis=1).reshape(B * C, -1, 3)
    c2, s2 = _half_angles_theta2(wb, b.reshape(-1))
    c2, s2 = c2.reshape(B, C, -1), s2.reshape(B, C, -1)
    D = (np.cos(cand) - rho * np.cos(b))[..., None]
    theta1 = 2.0 * np.arctan2((1.0 + rho)[..., None] * c2, D * s2)  # (B, C, N)
    pos = problem.positions[:, None]
    fit, _ = scoring.waypoint_fit(a_c, cand, pos, c99, theta=theta1)
    if problem.velocity is None:
        return fit, fit
    # the dataset's velocities are central differences over the neighbouring kept frames, which lie 5 or
    # 6 solver frames (degrees) away: try the four stencils per waypoint and keep the closest
    pa, pb = a_c[..., None], cand[..., None]
    tv = problem.velocity[:, None]
    deg = TWO_PI / 360
    ahead = {k: scoring.joint3(pa, pb, theta1 + k * deg, c99) for k in (5, 6)}
    behind = {k: scoring.joint3(pa, pb, theta1 - k * deg, c99) for k in (5, 6)}
    err = np.min([np.sum((0.5 * (ahead[f] - behind[r]) - tv) ** 2, -1) for f in (5, 6) for r in (5, 6)], axis=0)
    verr = np.sqrt(np.mean(err, -1))
    return fit, fit + verr
