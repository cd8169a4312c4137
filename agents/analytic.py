"""The exact inverse: the circle through the waypoints (DESIGN.md section 2), batched.

The closed forms (plane -> alpha23, radius -> a12n, the phase's alpha12 through the Bennett ratio, the
twins and the flipped plane as candidates, each candidate's own theta1 for a free phase) are the Bennett
member's: :func:`ocon_env.mechanisms.bennett_protocol.circle_candidates` and its neighbours. This module
scores the candidates with the shared FK scorer and returns the best one.

Free phase: theta1 is unknown; the twins share the circle, so only the velocities can tell them apart
(each twin's central-difference velocities at its own theta1 of each waypoint, in the dataset's stencil of
5- or 6-degree neighbours, are compared with the targets'). Without velocities, or where the twins'
velocities differ by less than the stencil can resolve, the twin is ambiguous and the result says so
(``twin_ambiguous``).
"""

from __future__ import annotations

import numpy as np

from ocon_env.mechanisms import bennett_protocol as _protocol

from .output import SolverOutput
from .problem import TWO_PI, Problem

_EPS = np.finfo(float).eps


def solve(problem: Problem, *, rng=None, budget=None, x0=None, **options) -> SolverOutput:
    """Closed-form inverse of every problem in the batch. Options: none (``budget``/``x0`` ignored)."""
    if options:
        raise ValueError(f"analytic: unknown options {sorted(options)}")
    c99 = problem.c99
    theta = problem.theta
    circle = _protocol.circle_candidates(problem.positions, c99, theta)
    b, a12n, cand = circle["alpha23"], circle["a12n"], circle["alpha12"]
    plane_ok, radius_ok, phase_ok = circle["plane_ok"], circle["radius_ok"], circle["phase_ok"]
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
    twin = _protocol.twin_alpha12(alpha12)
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


_arcsin = _protocol.circle_arcsin
_half_angles_theta2 = _protocol.circle_half_angles_theta2
_phase_alpha = _protocol.circle_phase_alpha


def _wrap(x):
    return np.mod(x + np.pi, TWO_PI) - np.pi


def _free_scores(problem: Problem, a_c, cand):
    """Free phase: fit at each candidate's own theta1 of the waypoints, plus a velocity tie-break."""
    from ocon_env import scoring

    c99 = problem.c99
    theta1 = _protocol.circle_theta1(problem.positions, a_c, cand, c99)  # (B, C, N)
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
