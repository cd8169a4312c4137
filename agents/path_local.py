"""Local refinement for path synthesis: ``lm`` (scipy, one start), ``lm_batch`` (the LM engine over many
problems and starts) and ``refine``, all on one objective: the residuals / rho in the Gate-1-safe
coordinates with the phases projected out (``agents.path_coordinates``).

* ``lm``: ``scipy.optimize.least_squares`` (MINPACK) from one start (:func:`lm_one`, :func:`solve_lm`);
  it keeps its start's alpha12 branch;
* ``lm_batch``: ``agents.lm_engine`` on many (problem, start) rows at once (:func:`lm_batch`): one
  batched scorer call per iteration for all active rows, damped steps from the SVD of each row's
  column-scaled Jacobian, per-row damping (Nielsen's update, or MINPACK's step bound), accept/reject on
  the gain ratio, per-row statuses, and the fold crossing to the twin branch as the engine's hook
  (``agents.path_coordinates.FoldCrossing``); where numba is present the same solve runs compiled
  (``ocon_env.jit``, rows in parallel; ``OCON_JIT=0`` or ``compiled=False``: the engine on numpy).

:func:`refine` refines one or several starts of one problem with either and returns the distinct
solutions, best first: the helper a prior calls (``agents.path_refine`` runs the priors' rounds).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from ocon_env import jit
from ocon_env import path as P

from . import lm_engine as E
from .budget import BudgetExhausted, Evaluations
from .output import PathSolverOutput
from .path_coordinates import (
    FREE_BASE,
    FREE_WORLD,
    FoldCrossing,
    PathResiduals,
    coordinates,
    design_vector_and_jacobian,
    design_vectors,
    fit_rows,
    free_coordinates,
    projected_jacobian,
    shape_terms,
)
from .path_solutions import PathSolution, make_solution, solutions_of
from .result import SUCCESS_FIT

# -- one start, scipy -------------------------------------------------------------------------------------


class _Objective(Evaluations):
    """Residuals / rho and their Jacobian in Gate-1-safe coordinates, with an exact evaluation count.

    One evaluation gives residuals and Jacobian together; the last point and the best point so far are
    cached (scipy's MINPACK driver asks for the Jacobian at its best point once more at the end, which
    may not be the last one scored), and a new point past ``cap`` evaluations raises
    :class:`agents.budget.BudgetExhausted`. ``best`` is the best point's full coordinate vector.
    """

    def __init__(self, waypoints, timing, frame, delta, z0, branch, free, cap: float = np.inf):
        super().__init__(cap)
        self.w, self.timing, self.frame, self.delta = waypoints, timing, frame, delta
        self.z_fixed = z0.copy()  # the coordinates outside ``free`` stay at the start's values
        self.branch, self.free = branch, free  # free: indices of z that move (base frame: shape and q)
        self.rho = float(P.waypoint_radius(waypoints))
        self._key, self._out = None, None
        self.best_key, self.best_out = None, None

    def _eval(self, zf: np.ndarray):
        key = zf.tobytes()
        if key == self._key:
            return self._out
        if key == self.best_key:
            return self.best_out
        self.take(1)
        z = self.z_fixed.copy()
        z[self.free] = zf
        x, dxdz = design_vector_and_jacobian(z, self.branch)
        delta = None if self.delta is None else np.asarray(self.delta, dtype=np.float64)[None]
        r, jx, jt, ok = fit_rows(x[None], self.w[None], self.timing, self.frame, delta)
        finite = bool(ok[0])
        if not finite:  # LM tried an absurd design: a residual it will reject
            r = np.full_like(r, 1e6 * self.rho)
        self._key, self._out = key, (r[0], jx[0], jt[0], dxdz)
        with np.errstate(over="ignore"):  # finite but huge residuals: an infinite cost, never the best
            cost = float(np.sum(r**2)) if finite else np.inf
        if cost < self.best_f:
            self.best_key, self.best_out = key, self._out
            self.offer(cost, z)
        return self._out

    def residuals(self, zf):
        return self._eval(zf)[0].reshape(-1) / self.rho

    def jacobian(self, zf):
        """The projected Jacobian in the Gate-1-safe coordinates that move, divided by rho."""
        _, jx, jt, dxdz = self._eval(zf)
        flat = projected_jacobian(jx, jt, self.timing)
        return (flat @ dxdz)[:, self.free] / self.rho


def lm_one(w, x0, timing, frame, delta, max_nfev: int) -> tuple[np.ndarray, int]:
    """One scipy LM run from design vector x0 (12,); returns (x (12,), evaluations <= max(max_nfev, 1)).

    The end point is MINPACK's, or the best point scored when the cap stops the run inside scipy."""
    from scipy.optimize import least_squares

    z0, branch = coordinates(np.asarray(x0, dtype=np.float64))
    branch = int(branch)
    free = free_coordinates(frame)
    cap = max(int(max_nfev), 1)
    obj = _Objective(w, timing, frame, delta, z0, branch, free, cap)
    m = 3 * len(w)
    method = "lm" if m >= len(free) else "trf"
    z = z0.copy()
    try:
        sol = least_squares(
            obj.residuals, z0[free], jac=obj.jacobian, method=method, xtol=1e-15, ftol=1e-15, gtol=1e-15,
            max_nfev=cap, x_scale="jac",
        )  # fmt: skip
        z[free] = sol.x
    except BudgetExhausted:
        z = obj.best.copy()
    except (ValueError, np.linalg.LinAlgError, FloatingPointError):
        if obj.best is not None:
            z = obj.best.copy()
    return design_vectors(z, branch), obj.nfev


# -- many problems and starts: the engine -------------------------------------------------------------------

STATUS = E.STATUS
"""``lm_batch``'s status messages, indexed by :class:`agents.lm_engine.Status`."""


@dataclass
class LMBatch:
    """:func:`lm_batch`'s answer for B problems with k starts each.

    Attributes:
        x: (B, k, 12) the end design vectors (frame "base": the pose entries are the starts').
        fit: (B, k) their relative fit, from the last accepted evaluation (inf: the start did not score).
        nfev: (B, k) scorer evaluations per row (each returns residuals and Jacobian together).
        nit: (B, k) iterations (trial steps) per row.
        status: (B, k) :class:`agents.lm_engine.Status` values (``STATUS[s]`` is the message).
        best: (B,) index of each problem's best start.
    """

    x: np.ndarray
    fit: np.ndarray
    nfev: np.ndarray
    nit: np.ndarray
    status: np.ndarray
    best: np.ndarray
    STATUS = STATUS

    @property
    def best_x(self) -> np.ndarray:
        """(B, 12) each problem's best end design."""
        return self.x[np.arange(len(self.best)), self.best]

    @property
    def best_fit(self) -> np.ndarray:
        """(B,) each problem's best fit."""
        return self.fit[np.arange(len(self.best)), self.best]

    def messages(self) -> list[list[str]]:
        return [[STATUS[s] for s in row] for row in self.status]


_STRATEGIES = {"nielsen": E.Nielsen, "trust": E.TrustRegion}
_REFERENCE_FIT = P.fit  # the scorer the compiled solve reproduces


def lm_batch(
    waypoints,
    x0,
    *,
    timing: str = "free",
    frame: str = "world",
    delta=None,
    max_nfev: int = 2000,
    damping: str = "nielsen",
    lam0: float = 1e-3,
    xtol: float = 1e-15,
    ftol: float = 1e-15,
    fit_stop: float = 1e-15,
    solved_fit: float = SUCCESS_FIT,
    stop_after: int | None = None,
    stop_rules=(),
    compiled: bool | None = None,
) -> LMBatch:
    """Levenberg-Marquardt on many (problem, start) rows at once, in the Gate-1-safe coordinates.

    Args:
        waypoints: (B, N, 3) (or (N, 3): one problem).
        x0: starting design vectors, (B, k, 12) (or (k, 12) / (12,) with one problem, (B, 12) with k = 1).
        timing, frame, delta: as ``ocon_env.path.fit``; delta (N,) or (B, N).
        max_nfev: evaluations per row (the first, at the start, included).
        damping: "nielsen" (default: :class:`agents.lm_engine.Nielsen`, a damping factor) or "trust"
            (:class:`agents.lm_engine.TrustRegion`, MINPACK's rule: a bound on the scaled step,
            Gauss-Newton steps whenever they fit inside it).
        lam0: initial damping relative to the scaled normal matrix (unit diagonal), for "nielsen".
            Measured (``python -m agents.path_measure lm``: 200 generated N = 6 problems from the truth +
            2 % / 10 % of each range, scipy's lm solving 179 / 118): "nielsen" solved 183 / 108 (median
            51 / 178 evaluations), "trust" 175 / 102 (median 15 / 122: faster where it converges, lost
            more in curved valleys, where bound-limited steps keep a gain near 0.6 for hundreds of steps).
        xtol: a row stops when its step bound ("trust") or its accepted scaled step ("nielsen") is below
            xtol |D z| (MINPACK's test).
        ftol: ... or when both the actual and predicted cost reductions are below ftol x cost.
        fit_stop: ... or when its fit is at or below this (round-off: 1e-15 of rho).
        stop_after: with a count n, a problem's other rows stop as soon as n of its rows reach a fit of
            ``solved_fit`` (:class:`agents.lm_engine.EnoughSolved`); the solved rows run on to their own stop.
        stop_rules: more of the engine's stop rules, each built from the rows' fit function
            (``rule(fit) -> rule``, e.g. ``functools.partial(agents.lm_engine.FitStalls, window=100)``).
        compiled: run the compiled solve (:mod:`ocon_env.jit`: the same iteration, statuses, stop rules
            and fold crossing, rows in parallel) or the engine on the numpy scorer; None (default): compiled
            where ``ocon_env.jit.enabled()`` (numba present, ``OCON_JIT`` not 0), ``ocon_env.path.fit`` is
            the reference scorer (not a wrapper patched over it) and the options allow it (damping
            "nielsen", timing "free", stop rules at most one ``FitStalls`` partial), else numpy.

    Returns:
        :class:`LMBatch` (end designs, fits, evaluations, statuses, the best start per problem).
    """
    w = np.asarray(waypoints, dtype=np.float64)
    single = w.ndim == 2
    w = w[None] if single else w
    if w.ndim != 3 or w.shape[-1] != 3:
        raise ValueError(f"waypoints must be (B, N, 3) or (N, 3), got {np.shape(waypoints)}")
    B, n_wp = w.shape[:2]
    x0 = P.as_vectors(x0)
    if x0.ndim == 1 or (x0.ndim == 2 and single):
        x0 = x0.reshape(1, -1, 12)
    elif x0.ndim == 2:
        x0 = x0[:, None]
    if x0.ndim != 3 or x0.shape[0] != B:
        raise ValueError(f"x0 must be (B, k, 12) for B = {B} problems, got {x0.shape}")
    if damping not in _STRATEGIES:
        raise ValueError(f"lm_batch: damping must be 'trust' or 'nielsen', got {damping!r}")
    k = x0.shape[1]
    prob = np.repeat(np.arange(B), k)
    z, branch = coordinates(x0.reshape(B * k, 12))
    if compiled and not jit.AVAILABLE:
        raise ValueError("lm_batch: compiled=True needs numba (ocon_env.jit.AVAILABLE)")
    stall = _compiled_stall(stop_rules)
    # a wrapped scorer (a counter, a profiler patched over ocon_env.path.fit) keeps the path that calls it
    use = compiled if compiled is not None else jit.enabled() and P.fit is _REFERENCE_FIT
    if (
        use
        and damping == "nielsen"
        and timing == "free"
        and stall is not False
        and (stop_after is None or stop_after > 0)
    ):
        from ocon_env.jit import api as J  # imports numba (optional): here only

        out = J.lm_solve(w, prob, z, branch, frame=frame, max_nfev=max_nfev, lam0=lam0, xtol=xtol, ftol=ftol,
                         fit_stop=fit_stop, stop_after=stop_after, solved_fit=solved_fit, stall=stall)  # fmt: skip
        fit = np.sqrt(2.0 * out["cost"] / n_wp).reshape(B, k)
        return LMBatch(
            x=design_vectors(out["z"], out["branch"]).reshape(B, k, 12), fit=fit, nfev=out["nfev"].reshape(B, k),
            nit=out["nit"].reshape(B, k), status=out["status"].reshape(B, k),
            best=np.argmin(np.where(np.isfinite(fit), fit, np.inf), axis=1),
        )  # fmt: skip
    d_rows = np.broadcast_to(np.asarray(delta, dtype=np.float64), (B, n_wp))[prob] if timing == "timed" else None
    residuals = PathResiduals(w, prob, z, branch, timing, frame, d_rows)
    strategy = E.Nielsen(lam0) if damping == "nielsen" else E.TrustRegion()
    rules = [rule(residuals.fit) for rule in stop_rules]
    if stop_after is not None:
        rules.insert(0, E.EnoughSolved(prob, int(stop_after), solved_fit, residuals.fit))
    state = E.solve(
        residuals, z[:, residuals.free], max_nfev=max_nfev, strategy=strategy, xtol=xtol, ftol=ftol,
        fit_stop=fit_stop, stop_rules=rules, hooks=[FoldCrossing(residuals)],
    )  # fmt: skip
    fit = residuals.fit(state.cost).reshape(B, k)
    return LMBatch(
        x=residuals.designs(state.z).reshape(B, k, 12),
        fit=fit,
        nfev=state.nfev.reshape(B, k),
        nit=state.nit.reshape(B, k),
        status=state.status.reshape(B, k),
        best=np.argmin(np.where(np.isfinite(fit), fit, np.inf), axis=1),
    )


def _compiled_stall(stop_rules):
    """The compiled solve's form of ``stop_rules``: None (no rule), (window, factor) for one
    ``functools.partial(FitStalls, window=..., factor=...)``, False for anything it does not run."""
    rules = tuple(stop_rules)
    if not rules:
        return None
    rule = rules[0]
    if len(rules) > 1 or not isinstance(rule, functools.partial) or rule.func is not E.FitStalls or rule.args:
        return False
    if set(rule.keywords) - {"window", "factor"}:
        return False
    return int(rule.keywords.get("window", E.FitStalls.window)), float(rule.keywords.get("factor", E.FitStalls.factor))


def refine(
    w,
    x0s,
    *,
    timing: str = "free",
    frame: str = "world",
    delta=None,
    max_nfev: int = 2000,
    batched: bool = True,
) -> tuple[list[PathSolution], int]:
    """Refine starting design vectors of one problem with LM; the distinct solutions, best first.

    Args:
        w: waypoints (N, 3) in the user's frame.
        x0s: starts, (k, 12) design vectors (or (12,), a Design, a list of Designs), in the same frame.
        timing, frame, delta: as :func:`ocon_env.path.fit`.
        max_nfev: evaluations per start.
        batched: all starts in one :func:`lm_batch` (default) or one scipy ``lm`` run each.

    Returns:
        (solutions, nfev): the end designs as :class:`PathSolution` (fit recomputed on the Design object
        the user receives), one per distinct curve (section 8's test), best first; and the evaluations.
    """
    w = np.asarray(w, dtype=np.float64)
    starts = P.as_vectors(x0s).reshape(-1, 12)
    if batched:
        res = lm_batch(w, starts, timing=timing, frame=frame, delta=delta, max_nfev=max_nfev)
        ends, nfev = res.x[0], int(res.nfev.sum())
    else:
        ends, nfev = [], 0
        for x0 in starts:
            x, used = lm_one(w, x0, timing, frame, delta, max_nfev)
            ends.append(x)
            nfev += used
    return solutions_of(ends, w, timing, frame, delta), nfev


# -- the registry's entries ------------------------------------------------------------------------------


def delta_of(delta, rows):
    """The prescribed offsets of problem(s) ``rows``: ``delta`` itself when shared (None or (N,)), else its rows."""
    return delta if delta is None or np.ndim(delta) == 1 else np.asarray(delta)[rows]


def _starts_of(x0, name: str) -> np.ndarray:
    if x0 is None:
        raise ValueError(f"path method {name!r} refines a start: give x0 (a Design or a (12,) design vector)")
    return P.as_vectors(x0)


def solve_lm(w, *, timing, frame, delta, rng, budget, x0, n_solutions=1, max_nfev: int = 2000) -> PathSolverOutput:
    """LM from ``x0`` (a Design or a (12,) vector) to convergence or ``max_nfev``; ``budget`` caps the evaluations."""
    x0 = _starts_of(x0, "lm").reshape(-1, 12)[0]
    cap = max_nfev if budget is None else min(max_nfev, int(budget))
    x, nfev = lm_one(w, x0, timing, frame, delta, cap)
    return PathSolverOutput([make_solution(x, w, timing, frame, delta)], nfev=nfev, starts=1)


def solve_lm_batch(w, *, timing, frame, delta, rng, budget, x0, n_solutions=1, max_nfev: int = 2000):
    """The vectorized LM (:func:`lm_batch`) from every start in ``x0`` ((k, 12), a Design or a list of them;
    with waypoints (B, N, 3): (B, k, 12) or (B, 12), one set per problem, solved in one batch).

    ``max_nfev``: evaluations per start; ``budget``: evaluations per problem over all its starts (each start
    gets ``budget // k``, at least 1; with ``budget < k`` only the first ``budget`` starts run). The distinct
    end designs come back best first, with each start's status message in ``status``."""
    w = np.asarray(w, dtype=np.float64)
    batch = w.ndim == 3
    starts = _starts_of(x0, "lm_batch")
    if batch:
        starts = starts.reshape(len(w), -1, 12) if starts.ndim >= 2 else np.broadcast_to(starts, (len(w), 1, 12))
        if starts.shape[0] != len(w):
            raise ValueError(
                f"lm_batch: x0 must be (B, k, 12) or (B, 12) for B = {len(w)} problems, got {starts.shape}"
            )
    else:
        starts = starts.reshape(1, -1, 12)
    k = starts.shape[1]
    cap = int(max_nfev)
    if budget is not None:
        k = min(k, int(budget))
        cap = min(cap, int(budget) // k)
    res = lm_batch(w if batch else w[None], starts[:, :k], timing=timing, frame=frame, delta=delta, max_nfev=cap)
    outs = []
    for b in range(res.x.shape[0]):
        wb = w[b] if batch else w
        sols = solutions_of(res.x[b], wb, timing, frame, delta_of(delta, b))
        status = [STATUS[s] for s in res.status[b]]
        outs.append(PathSolverOutput(sols, nfev=int(res.nfev[b].sum()), starts=k, extras={"status": status}))
    return outs if batch else outs[0]


__all__ = [
    "FREE_BASE",
    "FREE_WORLD",
    "STATUS",
    "LMBatch",
    "coordinates",
    "delta_of",
    "design_vectors",
    "free_coordinates",
    "lm_batch",
    "lm_one",
    "refine",
    "shape_terms",
    "solve_lm",
    "solve_lm_batch",
]
