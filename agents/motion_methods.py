"""The motion task's closed form and least squares: the registry's ``motion:analytic`` and ``motion:lm``.

Each solver takes the poses (N, 4, 4) in the user's frame and returns a :class:`MotionOutput`: candidate
designs ``(error, placed, frame, theta)`` (any order; :func:`agents.motion.synthesize_motion` keeps the
distinct linkages best first), the evaluations, iterations and a message.

* :func:`solve_analytic`: exactly three Bennett poses; the quadratic motion interpolation and its two
  factorizations (:mod:`agents.motion_dq`), optionally polished by a few LM steps.
* :func:`solve_lm`: N >= 3 Bennett poses; LM on the shared engine (:mod:`agents.motion_lm`) from the
  analytic designs of pose triples and random starts.
* :func:`solve_family_lm`: another family (:mod:`agents.motion_family`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from . import motion_lm
from .lm_engine import Status
from .motion_bennett import bennett_designs
from .motion_dq import DegenerateMotion, bennett_axes, dq_from_pose
from .motion_family import solve_family
from .result import SUCCESS_FIT


class MotionOutput(NamedTuple):
    """A motion solver's output, before the front door picks the distinct designs and scores the best."""

    cands: list
    nfev: int
    nit: int
    message: str


def closed_form(poses: np.ndarray) -> list:
    """The closed-form Bennett labelings of exactly three poses (best first)."""
    unit, centre, scale = motion_lm.normalize(poses)  # O(1) translations: DEGENERATE_TOL is relative to them
    lines = [(q * scale + centre, u) for q, u in bennett_axes(*[dq_from_pose(p) for p in unit])]
    return bennett_designs(lines, poses, poses)


def candidates_of(z, cost, target, poses, centre, scale, keep: int = 4) -> list:
    """The best ``keep`` of LM rows z (M, 15 + N) with costs (M,) as designs (user units): distinct minima,
    when there are several; rows far worse than the best, or not a feasible Bennett linkage, are left out."""
    fit = motion_lm.MotionResiduals(target).fit(cost)
    order = np.argsort(fit)
    cands = []
    for i in order[:keep]:
        if not np.isfinite(fit[i]) or fit[i] > 1e3 * max(fit[order[0]], SUCCESS_FIT):
            break
        try:
            cands.append(motion_lm.designs_of(z[i], poses, centre, scale)[0])
        except (DegenerateMotion, ValueError):
            continue
    return cands


def solve_analytic(
    poses: np.ndarray, *, rng=None, budget=None, polish: bool = True, polish_nfev: int = 20
) -> MotionOutput:
    """Bennett's closed form through exactly three poses; ``polish`` (default True): where its pose error
    is above 1e-13 (it loses digits near its degenerate cases), up to ``polish_nfev`` LM evaluations from it.
    ``rng`` and ``budget`` are not used (no search)."""
    if len(poses) != 3:
        raise ValueError(
            f"analytic takes exactly 3 poses (a Bennett linkage is fixed by 3); got {len(poses)}: use 'lm'"
        )
    cands = closed_form(poses)
    if not polish or cands[0][0] <= motion_lm.FIT_STOP:
        return MotionOutput(cands, 0, 0, "closed form: quadratic motion interpolation")
    # the closed form loses digits near its degenerate cases (close poses, nearly parallel axes: up to
    # ~1e-5 measured); a few Gauss-Newton steps from it restore round-off where the problem allows
    target, centre, scale = motion_lm.normalize(poses)
    _, placed, frame, theta = cands[0]
    state = motion_lm.solve_rows(target, motion_lm.start_of(placed, frame, theta, centre, scale)[None], polish_nfev)
    try:
        cands = cands + motion_lm.designs_of(state.z[0], poses, centre, scale)
    except DegenerateMotion:
        pass
    return MotionOutput(cands, int(state.nfev[0]), int(state.nit[0]), "closed form + Gauss-Newton polish")


def triple_starts(poses: np.ndarray, rng: np.random.Generator, n_triples: int) -> list:
    """LM rows from the analytic designs of up to ``n_triples`` pose triples (the first spans the poses:
    first, middle, last), the other poses' inputs set to their best grid angle; degenerate triples skipped."""
    target, centre, scale = motion_lm.normalize(poses)
    n = len(poses)
    triples = [(0, n // 2, n - 1)] if n > 3 else [(0, 1, 2)]
    while len(triples) < min(n_triples, math.comb(n, 3)):
        t = tuple(sorted(rng.choice(n, 3, replace=False).tolist()))
        if t not in triples:
            triples.append(t)
    starts = []
    for t in triples[:n_triples]:
        idx = list(t)
        try:
            _, placed, frame, th = closed_form(poses[idx])[0]
        except DegenerateMotion:
            continue
        z = np.zeros(motion_lm.N_FIXED + n)
        known = np.zeros(n, dtype=bool)
        known[idx] = True
        row = motion_lm.start_of(placed, frame, th, centre, scale)
        z[: motion_lm.N_FIXED], z[motion_lm.N_FIXED + np.array(idx)] = row[: motion_lm.N_FIXED], th
        starts.append(motion_lm.nearest_inputs(z, target, known))
    return starts


def solve_lm(poses: np.ndarray, *, rng=None, budget=None, n_starts: int = 8, n_triples: int = 4,
             max_nfev: int = 100) -> MotionOutput:  # fmt: skip
    """LM from the analytic designs of up to ``n_triples`` pose triples and ``n_starts`` random starts,
    ``max_nfev`` evaluations a start (``budget``: evaluations in all, shared evenly by the starts)."""
    rng = np.random.default_rng(rng)
    target, centre, scale = motion_lm.normalize(poses)
    starts = triple_starts(poses, rng, n_triples)
    if n_starts:
        starts.extend(motion_lm.random_starts(rng, n_starts, len(poses)))
    if not starts:
        raise ValueError("lm has no start: every triple is degenerate and n_starts = 0")
    if budget is not None:
        max_nfev = max(1, min(max_nfev, int(budget) // len(starts)))
    state = motion_lm.solve_rows(target, np.array(starts), max_nfev)
    cands = candidates_of(state.z, state.cost, target, poses, centre, scale)
    if not cands:
        raise DegenerateMotion("lm: no converged row is a feasible Bennett linkage of the project")
    best = int(np.argmin(motion_lm.MotionResiduals(target).fit(state.cost)))
    msg = f"lm: best of {len(starts)} starts {Status(int(state.status[best])).message}"
    return MotionOutput(cands, int(state.nfev.sum()), int(state.nit[best]), msg)


def solve_family_lm(family, poses: np.ndarray, *, rng=None, budget=None, n_starts: int = 32, max_nfev: int = 200,
                    link: int | None = None) -> MotionOutput:  # fmt: skip
    """Another family's least squares (:mod:`agents.motion_family`) from ``n_starts`` random starts, the
    body on ``link`` (default the family's coupler link); ``budget`` shares evaluations as in :func:`solve_lm`."""
    link = family.coupler_link if link is None else link
    if isinstance(link, bool) or not isinstance(link, int) or not 1 <= link < family.n_joints:
        raise ValueError(f"link must be a moving link's frame index 1..{family.n_joints - 1}, got {link!r}")
    if budget is not None:
        max_nfev = max(1, min(max_nfev, int(budget) // max(1, n_starts)))
    return MotionOutput(*solve_family(family, poses, link=link, rng=rng, n_starts=n_starts, max_nfev=max_nfev))


__all__ = ["MotionOutput", "candidates_of", "closed_form", "solve_analytic", "solve_family_lm", "solve_lm",
           "triple_starts"]  # fmt: skip
