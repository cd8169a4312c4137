"""Searches for any family's paper task, on the shared engines: multistart LM (``agents.multistart`` +
``agents.family_local``, the one LM engine), scipy's differential evolution (the paper task's driver,
``agents.search``) and CMA-ES (``agents.cmaes``), each scoring proposals with the shared protocol.

The search space is the family's shape box (``shape_space.low`` .. ``high``; for Goldberg [0, 2 pi)^3);
infeasible shapes score :data:`ocon_env.protocol.INFEASIBLE_FIT` (a Bricard shape also when its input rocks:
``agents.family_problem.drivable``). On Bricard every scored proposal is a continuation trace of its whole
cycle (about 16 ms a shape in a batch of 20 on this shared CPU), so DE and CMA-ES cost seconds a generation
there; multistart LM draws its starts from the crank sampler (a fifth of line-symmetric and a twentieth of
plane-symmetric draws are cranks, each draw traced) and refines them warm (``family_local.WarmResiduals``). ``budget`` counts scored proposals (one
shape on all waypoints) per problem, through the shared counter (``agents.budget``).
"""

from __future__ import annotations

import warnings

import numpy as np

from . import cmaes
from .budget import BudgetExhausted
from .family_local import best_rows, refine, wrap_shapes
from .family_problem import ShapeProblem, as_shapes
from .multistart import multistart
from .output import SolverOutput
from .search import Objective, _de


class ShapeObjective(Objective):
    """:class:`agents.search.Objective` (evaluations counted, best kept, the budget enforced) on a family's raw
    shape x (k,) or (k, S), scored by the family's protocol."""

    def _fit(self, xs: np.ndarray) -> np.ndarray:
        return self.problem.fit(xs.T[None])[0][0]


def box(problem: ShapeProblem) -> np.ndarray:
    """The family's search box (k, 2)."""
    space = problem.mechanism.shape_space
    return np.stack([np.asarray(space.low, float), np.asarray(space.high, float)], 1)


def _each(problem: ShapeProblem, rng, x0, budget, runner, what: str) -> SolverOutput:
    """``runner(objective, box, rng, x0_i) -> (nit, message, converged)`` on each problem in turn."""
    b = box(problem)
    xs = as_shapes(x0, problem)
    seeds = np.random.default_rng(rng).integers(0, 2**63 - 1, size=problem.size)
    x, nfev, nit, msgs, conv = np.zeros((problem.size, problem.k)), [], [], [], []
    for i in range(problem.size):
        obj = ShapeObjective(problem.take([i]), budget)
        start = None if xs is None else xs[i]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                it, msg, ok = runner(obj, b, np.random.default_rng(seeds[i]), start)
            except BudgetExhausted:
                it, msg, ok = 0, f"budget of {budget} evaluations exhausted", False
        x[i] = obj.best if obj.best is not None else (start if start is not None else b.mean(1))
        nfev.append(obj.nfev), nit.append(it), msgs.append(f"{what}: {msg}"), conv.append(ok)
    return SolverOutput(
        a12n=None, alpha12=None, x=wrap_shapes(problem.mechanism, x), nfev=np.array(nfev), nit=np.array(nit),
        messages=msgs, converged=np.array(conv, bool),
    )  # fmt: skip


def solve_de(
    problem: ShapeProblem, *, rng=None, budget=None, x0=None, popsize: int = 15, maxiter: int = 1000,
    tol: float = 1e-12, polish: bool = True,
) -> SolverOutput:  # fmt: skip
    """scipy ``differential_evolution`` over the family's shape box, each population scored in one call
    (the paper task's driver ``agents.search._de``); ``polish``: L-BFGS-B from the best point."""
    return _each(
        problem, rng, x0, budget,
        lambda obj, b, g, s: _de(obj, b, g, s, popsize=popsize, maxiter=maxiter, tol=tol, polish=polish), "de",
    )  # fmt: skip


def solve_cma(
    problem: ShapeProblem, *, rng=None, budget=None, x0=None, sigma0: float = 0.3, restarts: int = 9,
    max_evals: int = 20_000, ftarget: float = 1e-13, polish: bool = True,
) -> SolverOutput:  # fmt: skip
    """CMA-ES (``agents.cmaes``, IPOP restarts) over the shape box scaled to [0, 1]^k, generations scored in
    one call, until a fit of ``ftarget``, ``restarts`` restarts or the budget (``max_evals`` without one);
    ``polish``: L-BFGS-B from the best point, as the paper task's ``cma`` does."""

    def run(obj, b, g, start):
        from scipy.optimize import minimize

        lo, span = b[:, 0], b[:, 1] - b[:, 0]
        cap = obj.budget if obj.budget is not None else int(max_evals)
        runs, nit = cmaes.restarts(
            lambda ys: obj((lo + span * np.asarray(ys)).T), len(lo), g, room=lambda: cap - obj.nfev,
            after_run=lambda r: obj.best_f <= ftarget, first_mean=None if start is None else (start - lo) / span,
            sigma0=sigma0, restarts=restarts, restart="ipop", tolfun=1e-14, tolx=1e-13, ftarget=ftarget,
        )  # fmt: skip
        msg = f"{len(runs)} CMA-ES run(s) ({'; '.join(r.stop for r in runs)})"
        if polish and obj.best is not None and obj.best_f > ftarget:
            try:
                minimize(obj, obj.best, method="L-BFGS-B", bounds=b)
                msg += "; polished by L-BFGS-B"
            except BudgetExhausted:
                msg += "; polish stopped at the budget"
        return nit, msg, bool(obj.best_f <= ftarget)

    return _each(problem, rng, x0, budget, run, "cma")


def solve_multistart_lm(
    problem: ShapeProblem, *, rng=None, budget=None, x0=None, starts: int = 16, max_iter: int = 100,
    strategy: str = "marquardt",
) -> SolverOutput:  # fmt: skip
    """``starts`` feasible starts per problem drawn from the family's sampler (plus ``x0`` when given), all
    refined in one batched LM (the engine of ``agents.family_local``); the best row per problem.

    ``budget``: evaluations per problem over all starts (each start gets ``budget // starts``)."""
    starts = int(starts)
    if starts < 1:
        raise ValueError(f"multistart_lm: starts must be >= 1, got {starts}")
    xs = as_shapes(x0, problem)
    gen = np.random.default_rng(rng)
    B, k, m = problem.size, problem.k, problem.mechanism
    K = starts + (xs is not None)
    per = int(max_iter) + 1 if budget is None else max(int(budget) // K, 1)
    out: dict = {}

    def draw(n: int, first: bool) -> np.ndarray:  # every start of every problem in one block, x0 first
        raw = m.sample(gen, B * starts).reshape(B, starts, k)
        return raw if xs is None else np.concatenate([xs[:, None], raw], axis=1)

    def run(block: np.ndarray, left: float) -> int:
        owner = np.repeat(np.arange(B), K)
        out["state"], out["owner"] = (
            refine(problem, block.reshape(-1, k), owner, max_nfev=per, strategy=strategy),
            owner,
        )
        return int(out["state"].nfev.sum())

    multistart(draw, run, starts=K, block=K)
    return best_rows(problem, out["state"], out["owner"], "multistart_lm")


__all__ = ["ShapeObjective", "box", "solve_cma", "solve_de", "solve_multistart_lm"]
