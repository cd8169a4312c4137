"""Local refinement: Levenberg-Marquardt on the waypoint residuals, with an analytic Jacobian.

Residuals are the per-waypoint position differences p(theta_i; a12n, alpha12) - w_i (from the shared
``ocon_env.scoring.joint3``), parameters x = (a12n, alpha12). The Jacobian is analytic, the Bennett
member's (:func:`ocon_env.mechanisms.bennett_protocol.joint3_residual_jacobian`, where its formulas are).

Two solvers:

* ``lm``: ``scipy.optimize.least_squares`` (MINPACK ``method="lm"`` by default) from x0, one problem;
* ``lm_batch``: the same damped Gauss-Newton vectorized over many problems at once, on the one LM engine
  (``agents.lm_engine``, Marquardt's 2 x 2 normal equations in closed form); trial steps that leave
  Gate 1 are rejected, so iterates stay feasible.

Without ``x0`` both start from the domain's centre (a12 = 0.5, alpha12 = pi/2), which converges only
for easy targets: give a prior (``atlas+lm``, ``oconnet+lm``) or use ``multistart_lm``.
"""

from __future__ import annotations

import warnings

import numpy as np

from ocon_env import scoring
from ocon_env.mechanisms import bennett_protocol as _protocol

from . import lm_engine as E
from .output import SolverOutput, join_note
from .problem import TWO_PI, Problem, as_x0, feasible_projection, to_norm

DEFAULT_X0 = (0.5, 0.5 * np.pi)
_TINY = 1e-300


residual_jacobian = _protocol.joint3_residual_jacobian
"""Residuals and d residual / d(a12n, alpha12): the Bennett member's
:func:`~ocon_env.mechanisms.bennett_protocol.joint3_residual_jacobian`."""


def start_points(problem: Problem, x0) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """x0 (raw) -> feasible normalized starts (B,), (B,) and a note per problem."""
    x = as_x0(x0, problem.size)
    notes = [""] * problem.size
    if x is None:
        x = np.broadcast_to(np.asarray(DEFAULT_X0), (problem.size, 2)).copy()
        notes = ["no x0: started from the domain centre (a12 = 0.5, alpha12 = pi/2)"] * problem.size
    a, al = to_norm(x, problem.c99)
    a, projected = feasible_projection(a, al, problem.c99)
    for i in np.flatnonzero(projected):
        notes[i] = (
            f"x0 infeasible (Gate 1: |sin alpha12| > a12/a23); started from its feasible projection a12n = {a[i]:.6g}"
        )
    return a, np.mod(al, TWO_PI), notes


def _theta(problem: Problem) -> np.ndarray:
    if problem.theta is None:
        raise ValueError("local least squares needs the waypoints' phase: use phase='fixed' (or theta=)")
    return problem.theta


single_residual_jacobian = _protocol.joint3_residual_jacobian_one
"""One problem's residuals and Jacobian with Gate 1's penalty row: the Bennett member's
:func:`~ocon_env.mechanisms.bennett_protocol.joint3_residual_jacobian_one`."""


def solve_lm(
    problem: Problem,
    *,
    rng=None,
    budget=None,
    x0=None,
    scipy_method: str = "lm",
    xtol: float = 1e-15,
    ftol: float = 1e-15,
    gtol: float = 1e-15,
    a0=None,
    alpha0=None,
) -> SolverOutput:
    """``scipy.optimize.least_squares`` per problem with the analytic Jacobian.

    Options: ``scipy_method`` ("lm", MINPACK, the default, or "trf"/"dogbox"), ``xtol``, ``ftol``,
    ``gtol``. ``budget``: residual evaluations per problem (Jacobian evaluations come on top and are
    counted in ``nfev`` too). ``a0``/``alpha0``: normalized starts (internal, used by the priors).
    """
    from scipy.optimize import least_squares

    theta = _theta(problem)
    c99 = problem.c99
    a0, al0, notes = _starts(problem, x0, a0, alpha0)
    if scipy_method not in ("lm", "trf", "dogbox"):
        raise ValueError(f"lm: scipy_method must be 'lm', 'trf' or 'dogbox', got {scipy_method!r}")
    out = SolverOutput.empty(problem.size)
    for i in range(problem.size):
        th = theta[i]
        args = (th, np.sin(0.5 * th), np.cos(0.5 * th), np.sin(th), problem.positions[i], c99, 1e3)
        cache: dict = {}

        def rj(x, args=args, cache=cache):
            key = (float(x[0]), float(x[1]))
            if cache.get("key") != key:
                cache["key"], cache["rj"] = key, single_residual_jacobian(x, *args)
            return cache["rj"]

        x_start = np.array([a0[i], al0[i]])
        kw = dict(xtol=xtol, ftol=ftol, gtol=gtol, max_nfev=None if budget is None else int(budget))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            try:
                res = least_squares(lambda x: rj(x)[0], x_start, jac=lambda x: rj(x)[1], method=scipy_method, **kw)
            except ValueError as exc:  # e.g. MINPACK's "max_nfev must be >= number of parameters + 1"
                out.set(i, a0[i], al0[i], 0, 0, join_note(notes[i], f"least_squares refused: {exc}"), False)
                continue
        a, al = _finite_or(res.x, x_start)
        msg = res.message if res.status != 0 else f"budget of {budget} evaluations exhausted"
        out.set(i, a, al, res.nfev + (res.njev or 0), res.nfev, join_note(notes[i], msg), res.status > 0)
    return out


def _starts(problem: Problem, x0, a0, alpha0) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Normalized feasible starts and a note per problem: a prior (a0, alpha0) if given, else ``x0`` (raw)."""
    if a0 is None:
        return start_points(problem, x0)
    a0, proj = feasible_projection(a0, alpha0, problem.c99)
    notes = ["prior infeasible: started from its feasible projection" if p else "" for p in proj]
    return a0, np.mod(alpha0, TWO_PI), notes


class _Residuals:
    """The engine's residuals (``agents.lm_engine.Residuals``) of B paper-task problems, one row each:
    waypoint position differences at x = (a12n, alpha12), cost |r|^2. The starts (feasible projections
    already) are scored as given; a trial point outside Gate 1 (or at a12n <= 0) is not scored (cost inf:
    the step is rejected, so iterates stay feasible)."""

    def __init__(self, theta, positions, c99: float):
        self.theta, self.positions, self.c99 = theta, positions, c99
        self.started = False

    def evaluate(self, rows, z):
        a, al = z[:, 0], z[:, 1]
        if self.started:
            _, ok, _ = scoring.alpha23(a, al, self.c99)
            ok &= np.isfinite(a) & np.isfinite(al) & (a > 0)
        else:  # the engine's first call: the starts
            ok, self.started = np.ones(len(rows), dtype=bool), True
        m = self.positions.shape[1] * self.positions.shape[2]
        cost, J, r = np.full(len(rows), np.inf), np.zeros((len(rows), m, 2)), np.zeros((len(rows), m))
        if ok.any():
            k = rows[ok]
            rk, Jk = residual_jacobian(a[ok], al[ok], self.theta[k], self.positions[k], self.c99)
            cost[ok] = np.sum(rk * rk, axis=(-1, -2))
            J[ok], r[ok] = Jk.reshape(len(k), -1, 2), rk.reshape(len(k), -1)
        return cost, J, r

    def fit(self, cost):
        """RMS waypoint distance of rows of cost |r|^2."""
        return np.sqrt(cost / self.positions.shape[1])


_CONVERGED = (E.Status.FIT_STOP, E.Status.XTOL, E.Status.STALLED)  # this solver's "converged" (its old rule)
_STRATEGIES = {"marquardt": E.Marquardt, "nielsen": E.Nielsen, "trust": E.TrustRegion}


def solve_lm_batch(
    problem: Problem,
    *,
    rng=None,
    budget=None,
    x0=None,
    max_iter: int = 100,
    lam0: float = 1e-3,
    xtol: float = 1e-15,
    fit_stop: float = 1e-16,
    damping: str = "marquardt",
    a0=None,
    alpha0=None,
) -> SolverOutput:
    """Vectorized damped Gauss-Newton (Levenberg-Marquardt with diagonal scaling) over all problems: the
    LM engine (``agents.lm_engine``), by default with Marquardt's normal equations.

    Options: ``max_iter``, ``lam0`` (initial damping), ``xtol`` (relative step), ``fit_stop`` (stop
    when the RMS fit is below). ``budget``: evaluations (one residual + Jacobian each) per problem.
    ``a0``/``alpha0``: normalized starts (internal, used by the prior methods); else ``x0`` (raw).
    Trial points outside Gate 1 are rejected. ``damping``: "marquardt" (default,
    :class:`agents.lm_engine.Marquardt`: a step is kept whenever the fit drops) or the path task's SVD
    strategies "nielsen" / "trust" (a gain-ratio test). Measured on 200 test problems (N = 3, seed 123),
    solved / median evaluations for marquardt, nielsen, trust: ``lm_batch`` from the domain's centre
    185 / 9, 106 / 56, 184 / 9; ``oconnet+lm`` 200 / 5, 200 / 5, 200 / 4; ``multistart_lm`` 200 / 556,
    200 / 634, 200 / 353. Marquardt stays the default: its figures are the committed benchmark's.
    """
    theta = _theta(problem)
    a0, alpha0, notes = _starts(problem, x0, a0, alpha0)
    iters = max_iter if budget is None else max(int(budget) - 1, 0)
    residuals = _Residuals(theta, problem.positions, problem.c99)
    if damping not in _STRATEGIES:
        raise ValueError(f"lm_batch: damping must be one of {sorted(_STRATEGIES)}, got {damping!r}")
    strategy = _STRATEGIES[damping](lam0) if damping != "trust" else E.TrustRegion()
    state = E.solve(
        residuals, np.stack([a0, alpha0], -1), max_nfev=iters + 1, strategy=strategy, xtol=xtol, ftol=0.0,
        fit_stop=fit_stop, min_gain=None if damping == "marquardt" else 1e-4,
    )  # fmt: skip
    converged = np.isin(state.status, np.array(_CONVERGED, dtype=np.int64))
    messages = []
    for i in range(len(state.z)):
        if converged[i]:
            m = "converged"
        elif budget is not None and state.nfev[i] >= int(budget):
            m = f"budget of {budget} evaluations exhausted"
        else:
            m = f"iteration limit {max_iter} reached"
        messages.append(join_note(notes[i], m))
    return SolverOutput(
        a12n=state.z[:, 0].copy(),
        alpha12=np.mod(state.z[:, 1], TWO_PI),
        nfev=state.nfev,
        nit=state.nit,
        messages=messages,
        converged=converged,
        extras={},
    )


def _finite_or(x, fallback):
    x = np.asarray(x, dtype=np.float64)
    return (x[0], x[1]) if np.all(np.isfinite(x)) else (fallback[0], fallback[1])
