"""Search baselines for motion synthesis (Bennett): ``multistart_lm``, ``de``, ``cma``, each ending in the
motion LM (:mod:`agents.motion_lm`), as the path task's searches end in theirs (:mod:`agents.path_search`).

The global searches work in the normalized problem (poses centred, over their RMS radius L) on a box of 16
coordinates, the LM row's 15 fixed unknowns with the link scale as a sign and a log (:class:`MotionBox`)::

    alpha in [0, 2 pi], beta in [-pi, pi], log|s| in [log 0.1, log 20], sign of s in [0, 1] (< 0.5: s < 0),
    base rotation vector in [-pi, pi]^3, base origin in [-4, 4]^3, body rotation vector in [-pi, pi]^3,
    body origin in [-4, 4]^3

(the origins' range holds 95 % of generated problems' truths per coordinate, measured on 300). Each pose's
input angle is not searched: a design is scored at its best of :data:`GRID` input angles for each pose
(the profiled fit, the RMS over poses of the per-pose residual norm of :func:`agents.motion_lm.pose_residual`
at that angle: the LM's own fit, up to the grid's step). A population is scored in one batched
:func:`agents.motion_lm.chain_poses` call. The search's best point then goes to the LM (its inputs from a
720-angle grid first), and ``nfev`` counts both: designs scored (each over the whole grid) and the LM's
evaluations (each with its finite-difference Jacobian). ``budget`` caps that count exactly.
"""

from __future__ import annotations

import math

import numpy as np

from . import cmaes, motion_lm
from .budget import Evaluations
from .motion_methods import MotionOutput, candidates_of
from .multistart import multistart
from .result import SUCCESS_FIT

GRID = 64  # input angles a design is profiled over: 5.6 degree steps, enough for LM to finish from the best
_DEFAULT_EVALS = 60_000  # the searches' design-evaluation cap without a budget (about 10 s a problem here)
_LOW = np.r_[0.0, -math.pi, math.log(0.1), 0.0, [-math.pi] * 3, [-4.0] * 3, [-math.pi] * 3, [-4.0] * 3]
_HIGH = np.r_[2.0 * math.pi, math.pi, math.log(20.0), 1.0, [math.pi] * 3, [4.0] * 3, [math.pi] * 3, [4.0] * 3]


class MotionBox(Evaluations):
    """The normalized problem's search box (module docstring): its profiled, batched, counted scorer (best
    point kept) and the map from box points to LM rows."""

    def __init__(self, target: np.ndarray, cap: float | None = None):
        super().__init__(cap)
        self.target = target
        self.lo, self.hi = _LOW, _HIGH

    @property
    def dim(self) -> int:
        return len(self.lo)

    def fixed(self, u: np.ndarray) -> np.ndarray:
        """Box points (M, 16) -> the LM rows' 15 fixed unknowns (M, 15)."""
        u = np.atleast_2d(u)
        s = np.where(u[:, 3] < 0.5, -1.0, 1.0) * np.exp(u[:, 2])
        return np.concatenate([u[:, :2], s[:, None], u[:, 4:]], 1)

    def profile(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(profiled fits (M,), best grid angle per pose (M, N)) of box points (M, 16); not counted."""
        fit, angles = motion_lm.profile_inputs(self.fixed(u), self.target, GRID)
        return np.where(np.isfinite(fit), fit, 1e6), angles

    def score(self, u) -> np.ndarray:
        """Profiled fits (M,) of box points (M, 16) in one batched call; counted, best point kept."""
        u = np.clip(np.atleast_2d(np.asarray(u, dtype=np.float64)), self.lo, self.hi)
        u = u[: self.take(len(u))]
        f = self.profile(u)[0]
        j = int(np.argmin(f))
        self.offer(f[j], u[j])
        return f

    def row(self, u: np.ndarray) -> np.ndarray:
        """The LM row (15 + N,) of box point u (16,): its inputs the best of 720 angles per pose."""
        fixed = self.fixed(np.asarray(u, dtype=np.float64)[None])
        return np.concatenate([fixed[0], motion_lm.profile_inputs(fixed, self.target, 720)[1][0]])


def _limits(budget, polish_nfev: int, max_evals: int) -> tuple[float, int, float]:
    """(evaluations allowed, evaluations kept back for the LM, the search's own cap)."""
    if budget is None:
        return math.inf, 0, float(max_evals)
    budget = int(budget)
    reserve = min(int(polish_nfev), budget // 10)
    return float(budget), reserve, float(budget - reserve)


def _polish(box: MotionBox, points: list, poses, centre, scale, left: float, polish_nfev: int):
    """LM from box points within ``left`` evaluations: (candidates, evaluations, LM state or None)."""
    cap = int(min(polish_nfev, left))
    rows = np.array([box.row(u) for u in points])
    if cap <= 0:  # no evaluation left: the points as they are
        r = motion_lm.pose_residual(motion_lm.chain_poses(rows), box.target)
        return candidates_of(rows, 0.5 * (r * r).sum(1), box.target, poses, centre, scale), 0, None
    state = motion_lm.solve_rows(box.target, rows, cap)
    return candidates_of(state.z, state.cost, box.target, poses, centre, scale), int(state.nfev.sum()), state


def solve_de(poses: np.ndarray, *, rng=None, budget=None, popsize: int = 15, maxiter: int = 250,
             polish_nfev: int = 200) -> MotionOutput:  # fmt: skip
    """scipy's differential evolution over the box (module docstring), a generation scored in one batched
    call; its best point is polished by LM (``polish_nfev`` evaluations). ``budget`` counts both."""
    from scipy.optimize import differential_evolution

    target, centre, scale = motion_lm.normalize(poses)
    limit, reserve, search_cap = _limits(budget, polish_nfev, _DEFAULT_EVALS)
    box = MotionBox(target)
    pop = popsize * box.dim
    gens = max(1, min(maxiter, int(search_cap) // pop - 1))
    res = differential_evolution(
        lambda u: box.score(u.T), list(zip(box.lo, box.hi, strict=True)), popsize=popsize, maxiter=gens,
        tol=1e-12, polish=False, vectorized=True, updating="deferred", seed=np.random.default_rng(rng),
    )  # fmt: skip
    cands, used, _ = _polish(box, [res.x], poses, centre, scale, limit - box.nfev, polish_nfev)
    if not cands:
        raise ValueError("de: the polished design is not a feasible Bennett linkage of the project")
    msg = f"de: {res.nit} generations of {pop}, best profiled fit {box.best_f:.3g}, then LM"
    return MotionOutput(cands, box.nfev + used, int(res.nit), msg)


def solve_cma(poses: np.ndarray, *, rng=None, budget=None, sigma0: float = 0.3, popsize: int | None = None,
              restarts: int = 20, restart: str = "bipop", max_evals: int = _DEFAULT_EVALS, polish_nfev: int = 200,
              tolfun: float = 1e-11, tolx: float = 1e-2) -> MotionOutput:  # fmt: skip
    """CMA-ES (pycma, ask/tell, :func:`agents.cmaes.restarts`) over the box scaled to [0, 1]^16 with BIPOP or
    IPOP restarts; each run's best point is polished by LM, until a polished design solves the poses
    (pose-residual fit <= 1e-9), ``restarts`` runs after the first, or the budget. ``tolx`` is loose as in
    ``agents.path_search.solve_cma``: a run only has to find the basin, LM finishes it."""
    target, centre, scale = motion_lm.normalize(poses)
    limit, reserve, search_cap = _limits(budget, polish_nfev, max_evals)
    box = MotionBox(target)
    cands: list = []
    spent = 0

    def room() -> float:
        return min(limit - spent - reserve, search_cap) - box.nfev

    def after_run(run: cmaes.Run) -> bool:
        nonlocal spent
        if run.best is None:
            return True
        u = box.lo + np.clip(run.best, 0.0, 1.0) * (box.hi - box.lo)
        found, used, state = _polish(box, [u], poses, centre, scale, limit - box.nfev - spent, polish_nfev)
        spent += used
        cands.extend(found)
        return state is not None and bool(motion_lm.MotionResiduals(target).fit(state.cost).min() <= SUCCESS_FIT)

    runs, generations = cmaes.restarts(
        lambda ys: box.score(box.lo + ys * (box.hi - box.lo)), box.dim, np.random.default_rng(rng), room=room,
        after_run=after_run, sigma0=sigma0, popsize=popsize, restarts=restarts, restart=restart, tolfun=tolfun,
        tolx=tolx,
    )  # fmt: skip
    if not cands:
        u = box.best if box.best is not None else 0.5 * (box.lo + box.hi)
        found, used, _ = _polish(box, [u], poses, centre, scale, limit - box.nfev - spent, polish_nfev)
        spent += used
        cands.extend(found)
    if not cands:
        raise ValueError("cma: no polished design is a feasible Bennett linkage of the project")
    return MotionOutput(
        cands, box.nfev + spent, generations, f"cma: {len(runs)} runs, {generations} generations, LM per run"
    )


def solve_multistart_lm(poses: np.ndarray, *, rng=None, budget=None, starts: int = 64, block: int = 8,
                        max_nfev: int = 100) -> MotionOutput:  # fmt: skip
    """LM from random starts (:func:`agents.motion_lm.random_starts`) in blocks of ``block`` (one batched LM
    call each, ``max_nfev`` evaluations a start) until one solves the poses, ``starts`` are spent or the
    budget is (:func:`agents.multistart.multistart`): the ``lm`` method without its analytic triple starts."""
    gen = np.random.default_rng(rng)
    target, centre, scale = motion_lm.normalize(poses)
    cands: list = []
    best = [math.inf, 0]

    def draw(k: int, first: bool) -> np.ndarray:
        return motion_lm.random_starts(gen, k, len(poses))

    def refine(rows: np.ndarray, left: float) -> int:
        cap = int(min(max_nfev, max(1.0, left / len(rows))))  # left may be inf (no budget)
        state = motion_lm.solve_rows(target, rows, cap)
        cands.extend(candidates_of(state.z, state.cost, target, poses, centre, scale))
        fit = motion_lm.MotionResiduals(target).fit(state.cost)
        i = int(np.argmin(fit))
        if fit[i] < best[0]:
            best[0], best[1] = float(fit[i]), int(state.nit[i])
        return int(state.nfev.sum())

    k, nfev = multistart(
        draw, refine, starts=int(starts), block=int(block), budget=math.inf if budget is None else int(budget),
        enough=lambda: best[0] <= SUCCESS_FIT,
    )  # fmt: skip
    if not cands:
        raise ValueError("multistart_lm: no start reached a feasible Bennett linkage of the project")
    return MotionOutput(cands, nfev, best[1], f"multistart_lm: {k} random starts, best fit {best[0]:.3g}")


__all__ = ["GRID", "MotionBox", "solve_cma", "solve_de", "solve_multistart_lm"]
