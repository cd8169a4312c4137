"""Path solutions: one design with its fit and phases, the curve test that tells two apart, and the set
of distinct solutions a path solver hands back (DESIGN.md section 8).

Two designs are one solution when their curves coincide: symmetric Hausdorff distance over the cycle
<= :data:`SAME_CURVE` x rho (:func:`curve_distance`, :func:`distinct_solutions`). Every path solver builds
its solutions here and returns them in a :class:`agents.output.PathSolverOutput`.
"""

from __future__ import annotations

import math

import numpy as np

from ocon_env import path as P

from .result import SUCCESS_FIT, PathSolution

SAME_CURVE = 1e-6
"""Two solutions are one when their curves' symmetric Hausdorff distance is <= this x rho."""
_HAUSDORFF_SAMPLES = 256
_ABSURD_LOG_SCALE = 300.0  # |log s| beyond this: LM walked off to an absurd scale, not a design to return


def curve_distance(a: P.Design, b: P.Design) -> float:
    """Symmetric Hausdorff distance between two designs' full curves (world units)."""
    theta = np.linspace(0.0, 2.0 * math.pi, _HAUSDORFF_SAMPLES, endpoint=False)
    worst = 0.0
    for one, other in ((a, b), (b, a)):
        res = P.fit(one, other.trace(theta), "free", "world")
        worst = max(worst, float(np.sqrt(np.max(np.sum(res.residuals**2, -1)))))
    return worst


def make_solution(x, w, timing: str = "free", frame: str = "world", delta=None) -> PathSolution:
    """The :class:`PathSolution` of design vector x (12,) for waypoints w (N, 3): the fit, phases and
    compactness of the Design object the user receives (frame "base": its pose entries zeroed)."""
    x = np.asarray(x, dtype=np.float64)
    if not np.all(np.isfinite(x)) or abs(x[2]) > _ABSURD_LOG_SCALE:
        x = np.r_[0.5, 0.5, 0.0, np.zeros(9)]
    d = P.Design.from_vector(x) if frame == "world" else P.Design.from_vector(np.r_[x[:2], 0.0, x[3:6], np.zeros(6)])
    res = P.fit(d, w, timing, frame, delta=delta)  # the fit of the design object the user receives
    rho = float(P.waypoint_radius(w))
    largest = d.scale * max(d.a12, d.a23)
    return PathSolution(
        design=d, fit=float(res.fit), theta=np.asarray(res.theta, dtype=float), compactness=largest / rho
    )


def distinct_solutions(solutions, w) -> list[PathSolution]:
    """``solutions`` best first, one per curve: a solution whose curve lies within ``SAME_CURVE`` x rho
    (symmetric Hausdorff, :func:`curve_distance`) of a better one's is dropped."""
    kept: list[PathSolution] = []
    for sol in sorted(solutions, key=lambda s: s.fit):
        kept = add_distinct(kept, sol, w)
    return kept


def add_distinct(kept: list[PathSolution], sol: PathSolution, w) -> list[PathSolution]:
    """``kept`` (distinct, best first) with ``sol`` added: appended in order when its curve is new, else
    in place of the one it duplicates if it fits better (one curve test per kept solution)."""
    tol = SAME_CURVE * float(P.waypoint_radius(w))
    for i, k in enumerate(kept):
        if curve_distance(sol.design, k.design) <= tol:
            if sol.fit >= k.fit:
                return kept
            kept = kept[:i] + kept[i + 1 :]
            break
    return sorted([*kept, sol], key=lambda s: s.fit)


def solutions_of(xs, w, timing: str = "free", frame: str = "world", delta=None) -> list[PathSolution]:
    """The distinct solutions of end design vectors xs (k, 12), best first."""
    return distinct_solutions([make_solution(x, w, timing, frame, delta) for x in xs], w)


def n_solved(solutions) -> int:
    """How many of ``solutions`` are solved (fit <= :data:`agents.result.SUCCESS_FIT`)."""
    return sum(s.fit <= SUCCESS_FIT for s in solutions)


__all__ = [
    "SAME_CURVE",
    "PathSolution",
    "add_distinct",
    "curve_distance",
    "distinct_solutions",
    "make_solution",
    "n_solved",
    "solutions_of",
]
