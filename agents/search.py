"""Global and derivative-free search over (a12, alpha12), scored by the shared batched FK scorer.

Each method minimizes the waypoint fit of one problem over the box a12 in [0.02, 0.98] (raw units,
the paper's domain; option ``bounds``) x alpha12 in [0, 2 pi]. The search runs in raw a12 (uniform
over the domain) and scores in normalized units. ``budget`` is the number of FK evaluations (one
proposal scored on all waypoints); when it runs out the search stops and returns the best proposal
seen so far, with ``success`` decided by its fit like every other method. ``differential_evolution``
evaluates whole populations in one call of the scorer (``vectorized=True``).
"""

from __future__ import annotations

import warnings

import numpy as np

from ocon_env import scoring

from . import cmaes
from .budget import BudgetExhausted, Evaluations
from .local import solve_lm_batch
from .multistart import multistart
from .output import SolverOutput
from .problem import A12_BOUNDS, ALPHA12_BOUNDS, TWO_PI, Problem, as_x0
from .result import SUCCESS_FIT


class Objective(Evaluations):
    """Waypoint fit of one problem as a function of raw x = (a12, alpha12), counting evaluations.

    Accepts x of shape (2,) or (2, S) (scipy's vectorized convention); remembers the best proposal
    (``best``); past ``budget`` evaluations it scores what still fits and raises
    :class:`agents.budget.BudgetExhausted`.
    """

    def __init__(self, problem: Problem, budget: int | None):
        super().__init__(budget)
        self.problem = problem
        self.budget = None if budget is None else int(budget)

    def __call__(self, x):
        x = np.asarray(x, dtype=np.float64)
        single = x.ndim == 1
        xs = x[:, None] if single else x
        count = self.take(xs.shape[1])
        xs = xs[:, :count]
        fit = self._fit(xs)
        fit = np.where(np.isfinite(fit), fit, 1e300)
        j = int(np.argmin(fit))
        self.offer(fit[j], xs[:, j])
        if count < (1 if single else x.shape[1]):
            raise BudgetExhausted
        return float(fit[0]) if single else fit

    def _fit(self, xs: np.ndarray) -> np.ndarray:
        """Fits (S,) of the proposals xs (k, S), one a column: the family's scorer (here Bennett's)."""
        a12 = np.clip(xs[0], 1e-12, 1 - 1e-12)
        fit, _ = self.problem.fit(scoring.a12_to_norm(a12, self.problem.c99)[None], xs[1][None])
        return fit[0]


def _bounds(bounds) -> np.ndarray:
    if bounds is None:
        return np.array([A12_BOUNDS, ALPHA12_BOUNDS], dtype=np.float64)
    try:
        b = np.asarray(bounds, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"bounds must be ((a12_lo, a12_hi), (alpha12_lo, alpha12_hi)), got {bounds!r}") from None
    if b.shape != (2, 2) or not np.all(np.isfinite(b)) or np.any(b[:, 0] >= b[:, 1]) or b[0, 0] <= 0 or b[0, 1] >= 1:
        raise ValueError(
            f"bounds must be ((a12_lo, a12_hi), (alpha12_lo, alpha12_hi)) with 0 < lo < hi < 1 for a12, got {bounds!r}"
        )
    return b


def _run_each(problem: Problem, rng, x0, runner, budget, options) -> SolverOutput:
    """Loop ``runner(obj, bounds, rng, x0_i, **options) -> (nit, message, converged)`` over problems."""
    box = _bounds(options.pop("bounds", None))
    xs = as_x0(x0, problem.size)
    gen = np.random.default_rng(rng)
    seeds = gen.integers(0, 2**63 - 1, size=problem.size)
    out = SolverOutput.empty(problem.size)
    for i in range(problem.size):
        obj = Objective(problem.take([i]), budget)
        x_i = None if xs is None else np.clip(xs[i], box[:, 0], box[:, 1])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                nit, msg, conv = runner(obj, box, np.random.default_rng(seeds[i]), x_i, **options)
            except BudgetExhausted:
                nit, msg, conv = -1, f"budget of {budget} FK evaluations exhausted", False
        if obj.best is None:  # not a single evaluation fitted in the budget
            x_best = x_i if x_i is not None else box.mean(axis=1)
            msg = f"budget of {budget} FK evaluations allows no evaluation"
        else:
            x_best = obj.best
        a12n = scoring.a12_to_norm(np.clip(x_best[0], 1e-12, 1 - 1e-12), problem.c99)
        out.set(i, a12n, x_best[1], obj.nfev, max(nit, 0), msg, conv)
    return out


def _random_start(box, rng) -> np.ndarray:
    return box[:, 0] + rng.random(2) * (box[:, 1] - box[:, 0])


# --- the scipy methods -----------------------------------------------------------------------------


def _de(obj, box, rng, x0, *, popsize=15, maxiter=1000, tol=1e-12, atol=0.0, polish=True, init="latinhypercube", **kw):
    from scipy.optimize import differential_evolution

    res = differential_evolution(
        obj,
        box,
        popsize=popsize,
        maxiter=maxiter,
        tol=tol,
        atol=atol,
        polish=polish,
        init=init,
        rng=rng,
        x0=x0,
        vectorized=True,
        updating="deferred",
        **kw,
    )
    return res.nit, res.message, bool(res.success)


def _dual_annealing(obj, box, rng, x0, *, maxiter=1000, **kw):
    from scipy.optimize import dual_annealing

    maxfun = obj.budget if obj.budget is not None else 1e7
    res = dual_annealing(obj, box, maxiter=maxiter, maxfun=maxfun, rng=rng, x0=x0, **kw)
    return res.nit, res.message[0] if isinstance(res.message, list) else res.message, bool(res.success)


def _basinhopping(obj, box, rng, x0, *, niter=10, stepsize=0.5, **kw):
    from scipy.optimize import basinhopping

    x0 = _random_start(box, rng) if x0 is None else x0
    mk = dict(method="L-BFGS-B", bounds=box)
    res = basinhopping(obj, x0, niter=niter, stepsize=stepsize, minimizer_kwargs=mk, rng=rng, **kw)
    msg = res.message[0] if isinstance(res.message, list) else res.message
    return res.nit, msg, bool(getattr(res, "success", True))


def _shgo(obj, box, rng, x0, *, n=256, iters=3, sampling_method="sobol", **kw):
    from scipy.optimize import shgo

    res = shgo(obj, box, n=n, iters=iters, sampling_method=sampling_method, **kw)
    return res.nit, res.message, bool(res.success)


def _direct(obj, box, rng, x0, *, eps=1e-4, maxiter=10000, locally_biased=True, vol_tol=1e-30, len_tol=1e-12, **kw):
    from scipy.optimize import direct

    maxfun = obj.budget if obj.budget is not None else 20000
    res = direct(
        obj,
        [tuple(r) for r in box],
        eps=eps,
        maxfun=maxfun,
        maxiter=maxiter,
        locally_biased=locally_biased,
        vol_tol=vol_tol,
        len_tol=len_tol,
        **kw,
    )
    return res.nit, res.message, bool(res.success)


def _nelder_mead(obj, box, rng, x0, *, xatol=1e-14, fatol=1e-16, maxiter=None, restarts=0, **kw):
    from scipy.optimize import minimize

    nit, msg, conv = 0, "", False
    for k in range(restarts + 1):
        start = x0 if (x0 is not None and k == 0) else _random_start(box, rng)
        res = minimize(
            obj,
            start,
            method="Nelder-Mead",
            bounds=box,
            options=dict(xatol=xatol, fatol=fatol, maxiter=maxiter, maxfev=obj.budget, **kw),
        )
        nit, msg, conv = nit + res.nit, res.message, bool(res.success)
    return nit, msg, conv


def _cma(
    obj,
    box,
    rng,
    x0,
    *,
    sigma0: float = 0.3,
    popsize: int | None = None,
    restarts: int = 9,
    incpopsize: float = 2.0,
    max_evals: int = 10_000,
    ftarget: float = 1e-13,
    tolfun: float = 1e-14,
    tolx: float = 1e-13,
    polish: bool = True,
):
    """CMA-ES (``agents.cmaes``, pycma ask/tell) over the box scaled to [0, 1]^2, IPOP restarts, then L-BFGS-B.

    Each generation is scored in one vectorized call. Restarts double the population (``incpopsize``) from
    a new uniform mean (the first from ``x0`` when given) until ``restarts``, a fit at ``ftarget``, or the
    budget (``max_evals`` without one); the best point is then polished by L-BFGS-B in the box, DE's
    ``polish`` step. ``sigma0``: initial step in box units.
    """
    from scipy.optimize import minimize

    lo, span = box[:, 0], box[:, 1] - box[:, 0]
    cap = obj.budget if obj.budget is not None else int(max_evals)
    runs, nit = cmaes.restarts(
        lambda ys: obj((lo + span * ys).T), 2, rng, room=lambda: cap - obj.nfev,
        after_run=lambda run: obj.best_f <= ftarget, first_mean=None if x0 is None else (x0 - lo) / span,
        sigma0=sigma0, popsize=6 if popsize is None else popsize, restarts=restarts, restart="ipop",
        incpopsize=incpopsize, tolfun=tolfun, tolx=tolx, ftarget=ftarget,
    )  # fmt: skip
    stops = [run.stop for run in runs]
    msg = f"CMA-ES: {len(stops)} run(s) ({'; '.join(stops)})"
    if polish and obj.best is not None and (obj.budget is None or obj.nfev < obj.budget):
        try:
            res = minimize(obj, obj.best, method="L-BFGS-B", bounds=box)
            msg += f"; polished by L-BFGS-B: {res.message}"
        except BudgetExhausted:
            msg += f"; L-BFGS-B polish stopped at the budget of {obj.budget} FK evaluations"
    return nit, msg, bool(obj.best_f <= ftarget or (stops and "budget" not in stops[-1]))


def _runner(fn):
    def solve(problem: Problem, *, rng=None, budget=None, x0=None, **options) -> SolverOutput:
        return _run_each(problem, rng, x0, fn, budget, options)

    solve.__doc__ = fn.__doc__
    return solve


solve_de = _runner(_de)
solve_dual_annealing = _runner(_dual_annealing)
solve_cma = _runner(_cma)
solve_basinhopping = _runner(_basinhopping)
solve_shgo = _runner(_shgo)
solve_direct = _runner(_direct)
solve_nelder_mead = _runner(_nelder_mead)


def solve_de_prior(
    problem: Problem, a12n, alpha12, *, rng=None, budget=None, spread=(0.05, 0.1), popsize=15, **options
):
    """DE whose initial population is drawn around a prior (normalized a12n, alpha12 per problem).

    ``spread``: standard deviations of the population around the prior, (raw a12, alpha12 radians).
    The prior itself is the population's first member.
    """
    box = _bounds(options.pop("bounds", None))
    gen = np.random.default_rng(rng)
    out = SolverOutput.empty(problem.size)
    sd = np.asarray(spread, dtype=np.float64)
    pop_n = max(int(popsize) * 2, 5)
    for i in range(problem.size):
        prior = np.array([float(scoring.a12_to_raw(a12n[i], problem.c99)), float(np.mod(alpha12[i], TWO_PI))])
        pop = prior + sd * gen.standard_normal((pop_n, 2))
        pop[0] = prior
        pop = np.clip(pop, box[:, 0], box[:, 1])
        obj = Objective(problem.take([i]), budget)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                nit, msg, conv = _de(
                    obj, box, np.random.default_rng(gen.integers(2**63 - 1)), None, init=pop, **options
                )
            except BudgetExhausted:
                nit, msg, conv = 0, f"budget of {budget} FK evaluations exhausted", False
        x_best = obj.best if obj.best is not None else prior
        out.set(
            i,
            scoring.a12_to_norm(np.clip(x_best[0], 1e-12, 1 - 1e-12), problem.c99),
            x_best[1],
            obj.nfev,
            nit,
            msg,
            conv,
        )
    return out


def solve_multistart_lm(
    problem: Problem, *, rng=None, budget=None, x0=None, starts: int = 32, **options
) -> SolverOutput:
    """Random restarts of the batched LM: ``starts`` uniform starts per problem, all solved at once (one block
    of ``agents.multistart``).

    ``budget``: FK evaluations per problem over all starts (each start gets ``budget // starts``).
    ``x0`` (optional) is added as one more start.
    """
    box = _bounds(options.pop("bounds", None))
    starts = int(starts)
    if starts < 1:
        raise ValueError(f"multistart_lm: starts must be >= 1, got {starts}")
    xs = as_x0(x0, problem.size)
    gen = np.random.default_rng(rng)
    B = problem.size
    if budget is not None:  # every start costs at least one evaluation
        starts = max(min(starts, int(budget) - (xs is not None)), 1)
    K = starts + (xs is not None)
    big = problem.take(np.repeat(np.arange(B), K))
    out: dict = {}

    def draw(k: int, first: bool) -> np.ndarray:  # every start of every problem in one block, x0 first
        raw = box[:, 0] + gen.random((B, starts, 2)) * (box[:, 1] - box[:, 0])
        return raw if xs is None else np.concatenate([xs[:, None], raw], axis=1)

    def refine(raw: np.ndarray, left: float) -> int:  # one batched LM over all of them
        per = None if budget is None else max(int(budget) // K, 1)
        a0 = scoring.a12_to_norm(raw[..., 0].ravel(), problem.c99)
        out["res"] = solve_lm_batch(big, budget=per, a0=a0, alpha0=raw[..., 1].ravel(), **options)
        return int(out["res"].nfev.sum())

    multistart(draw, refine, starts=K, block=K)
    res = out["res"]
    fit, _ = big.fit(res.a12n, res.alpha12)
    fit = fit.reshape(B, K)
    best = np.argmin(fit, axis=1)
    flat = np.arange(B) * K + best
    msgs = [f"best of {K} starts: {res.messages[j]}" for j in flat]
    return SolverOutput(
        a12n=res.a12n[flat],
        alpha12=res.alpha12[flat],
        nfev=res.nfev.reshape(B, K).sum(1),
        nit=res.nit.reshape(B, K).sum(1),
        messages=msgs,
        converged=res.converged[flat],
        extras=dict(starts_solved=np.sum(fit < SUCCESS_FIT, axis=1)),
    )


__all__ = [
    "Objective",
    "solve_cma",
    "solve_de",
    "solve_de_prior",
    "solve_dual_annealing",
    "solve_basinhopping",
    "solve_shgo",
    "solve_direct",
    "solve_nelder_mead",
    "solve_multistart_lm",
]
