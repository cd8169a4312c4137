"""Local least squares for any family's paper task: the one LM engine on the protocol's residuals.

The residuals are the tracked point's position differences at the waypoints' input angles (the shared
:class:`ocon_env.protocol.Protocol`), over the raw shape x (k entries, the family's shape space); the
Jacobian is by **central differences** of the same protocol, step h = 6e-6 rad (eps^(1/3): truncation
h^2 |p'''| / 6 and round-off eps |p| / h balance near 4e-11 relative, far below what LM needs to converge
to a fit of 1e-15). Why not analytic: the protocol reaches every family through its link frames, which
have no closed-form shape derivatives in the interface; a family's torch twin gives exact ones by
autograd, but a numpy central difference is one batched trace of 2k + 1 shapes and no torch call (on
these small arrays the cost is per call, not per shape; timings in ``ocon bench --mechanisms goldberg5r``).
One evaluation (the engine's count) is one residual and its Jacobian: 2k + 1 shapes traced at the waypoints.

Trial points that are not feasible shapes of the family (or whose difference stencil leaves the feasible
set) are not scored (cost inf: the engine rejects the step), so iterates stay feasible; the starts must be
feasible. The stencil is traced whole first and masked by ``Mechanism.feasible`` only when the protocol
refuses it (a feasibility test costs about as much as the trace on these small arrays). Angles move freely and are wrapped into [0, 2 pi) at the end.
"""

from __future__ import annotations

import numpy as np

from . import lm_engine as E
from .family_problem import ShapeProblem, as_shapes
from .output import SolverOutput

TWO_PI = 2.0 * np.pi
STEP = 6e-6  # central-difference step (rad), eps^(1/3) (module docstring)
FIT_STOP = 1e-13
"""A row stops at this fit: four orders below the success threshold 1e-9, so re-scoring's round-off cannot
cross it, and LM's quadratic convergence puts the last step at round-off anyway (oconnet+lm on 1,461 val
problems: median fit 2e-16 with it, 2e-17 at 1e-16, the same problems solved, 30 % less time per call)."""


class ShapeResiduals:
    """The engine's residuals (``agents.lm_engine.Residuals``) of a family's problems, one row per (problem,
    start): ``rows`` index the problems' waypoints through ``owner`` (R,), the problem of each row."""

    def __init__(self, problem: ShapeProblem, owner: np.ndarray):
        self.problem, self.owner = problem, np.asarray(owner)
        self.m = problem.mechanism
        self.k = problem.k

    def evaluate(self, rows, z):
        M, k = len(rows), self.k
        n = self.problem.n_waypoints
        stencil = z[:, None, :] + np.concatenate([np.zeros((1, k)), STEP * np.eye(k), -STEP * np.eye(k)])[None]
        cost, J, r = np.full(M, np.inf), np.zeros((M, 3 * n, k)), np.zeros((M, 3 * n))
        ok = np.ones(M, dtype=bool)
        # nearly every stencil is feasible: trace it whole, and mask only when the family refuses a shape
        # (Goldberg's trace raises on any infeasible one); a non-finite cost is rejected like a refusal
        try:
            p = self.problem.protocol.positions(stencil, self.problem.theta[self.owner[rows]][:, None, :])
        except ValueError:
            ok = np.all(self.m.feasible(stencil), axis=1)
            p = None
        if ok.any():
            own = self.owner[rows[ok]]
            if p is None:
                p = self.problem.protocol.positions(
                    stencil[ok], self.problem.theta[own][:, None, :]
                )  # (M', 2k + 1, N, 3)
            rk = (p[:, 0] - self.problem.positions[own]).reshape(len(own), -1)
            Jk = ((p[:, 1 : k + 1] - p[:, k + 1 :]) / (2.0 * STEP)).reshape(len(own), k, -1).transpose(0, 2, 1)
            cost[ok], J[ok], r[ok] = np.sum(rk * rk, axis=1), Jk, rk
        bad = ~np.isfinite(cost) | ~np.all(np.isfinite(J), axis=(1, 2))
        cost[bad], J[bad], r[bad] = np.inf, 0.0, 0.0
        return cost, J, r

    def fit(self, cost):
        """RMS waypoint distance of rows of cost |r|^2."""
        return np.sqrt(cost / self.problem.n_waypoints)


def refine(
    problem: ShapeProblem,
    x0: np.ndarray,
    owner: np.ndarray,
    *,
    max_nfev: int = 101,
    strategy: str = "marquardt",
    lam0: float | None = None,
    fit_stop: float = FIT_STOP,
    xtol: float = 1e-15,
    stop_rules=(),
) -> E.LMState:
    """The LM engine on rows x0 (R, k) (feasible starts), row r solving problem ``owner[r]``; ``lam0``: the
    damping strategy's first damping (None: its default)."""
    strategies = {"marquardt": E.Marquardt, "nielsen": E.Nielsen, "trust": E.TrustRegion}
    if strategy not in strategies:
        raise ValueError(f"lm: strategy must be one of {sorted(strategies)}, got {strategy!r}")
    damping = strategies[strategy]() if lam0 is None or strategy == "trust" else strategies[strategy](float(lam0))
    res = ShapeResiduals(problem, owner)
    return E.solve(
        res, x0, max_nfev=max_nfev, strategy=damping, xtol=xtol, ftol=0.0, fit_stop=fit_stop,
        min_gain=None if strategy == "marquardt" else 1e-4, stop_rules=stop_rules,
    )  # fmt: skip


def best_rows(problem: ShapeProblem, state: E.LMState, owner: np.ndarray, what: str) -> SolverOutput:
    """Each problem's best row of an LM run (its lowest fit), with the run's counts summed per problem."""
    B = problem.size
    fit = np.where(np.isfinite(state.cost), state.cost, np.inf)
    order = np.lexsort((fit, owner))  # by problem, then by cost
    first = order[np.searchsorted(owner[order], np.arange(B))]
    x = np.mod(state.z[first], TWO_PI)
    nfev = np.bincount(owner, weights=state.nfev, minlength=B).astype(int)
    nit = np.bincount(owner, weights=state.nit, minlength=B).astype(int)
    starts = np.bincount(owner, minlength=B)
    solved = np.bincount(owner, weights=np.sqrt(fit / problem.n_waypoints) <= 1e-9, minlength=B).astype(int)
    conv = np.isin(state.status[first], np.array(E.CONVERGED + (E.Status.STALLED,), dtype=np.int64))
    msgs = [f"{what}: best of {starts[i]} start(s): {E.Status(state.status[j]).message}" for i, j in enumerate(first)]
    return SolverOutput(
        a12n=None, alpha12=None, x=x, nfev=nfev, nit=nit, messages=msgs, converged=conv,
        extras=dict(starts_solved=solved),
    )  # fmt: skip


def solve_lm_batch(
    problem: ShapeProblem, *, rng=None, budget=None, x0=None, max_iter: int = 100, strategy: str = "marquardt"
) -> SolverOutput:
    """LM from ``x0`` (a feasible raw shape (k,) or (B, k); required) for every problem at once.

    ``budget``: evaluations per problem (one residual + central-difference Jacobian each); ``max_iter``
    without one; ``strategy``: the engine's damping ("marquardt", "nielsen", "trust")."""
    xs = as_shapes(x0, problem)
    if xs is None:
        raise ValueError("lm_batch on a family other than Bennett needs a start x0 (a feasible shape)")
    cap = int(max_iter) + 1 if budget is None else max(int(budget), 1)
    owner = np.arange(problem.size)
    return best_rows(problem, refine(problem, xs, owner, max_nfev=cap, strategy=strategy), owner, "lm_batch")


__all__ = ["STEP", "ShapeResiduals", "best_rows", "refine", "solve_lm_batch"]
