"""One registry of synthesis methods and the ``synthesize()`` front door (like ``scipy.optimize.minimize``)."""

from __future__ import annotations

import functools
import inspect
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from . import analytic, atlas, local, prior, search
from ._problem import TWO_PI, make_problem
from .result import SynthesisResult

DEFAULT_FIT_TOL = 1e-9


@dataclass(frozen=True)
class Method:
    name: str
    solve: Callable
    kind: str  # "exact" | "search" | "local" | "amortized" | "prior"
    summary: str
    needs: str | None = None  # "oconnet" | "sb3" when it depends on an optional trained artefact


_M = [
    Method("analytic", analytic.solve, "exact", "closed-form circle fit (DESIGN.md section 2), batched"),
    Method("de", search.solve_de, "search", "scipy differential_evolution, vectorized population scoring"),
    Method("dual_annealing", search.solve_dual_annealing, "search", "scipy dual_annealing"),
    Method("basinhopping", search.solve_basinhopping, "search", "scipy basinhopping with L-BFGS-B"),
    Method("shgo", search.solve_shgo, "search", "scipy shgo (Sobol sampling)"),
    Method("direct", search.solve_direct, "search", "scipy direct (DIRECT-L)"),
    Method("multistart_lm", search.solve_multistart_lm, "search", "random restarts of the batched LM"),
    Method("nelder_mead", search.solve_nelder_mead, "search", "scipy Nelder-Mead from x0 (or a random start)"),
    Method("lm", local.solve_lm, "local", "scipy least_squares from x0, analytic Jacobian"),
    Method("lm_batch", local.solve_lm_batch, "local", "vectorized Levenberg-Marquardt over many problems"),
    Method("oconnet", prior.solve_oconnet, "amortized", "one forward pass of the pretrained O-ConNet", "oconnet"),
    Method("atlas", atlas.solve_atlas, "amortized", "nearest training mechanism (KD-tree, standardized features)"),
    Method("atlas_cvx", atlas.solve_atlas_cvx, "amortized", "cvxpy simplex combination of the k nearest entries"),
    Method("sb3_sac", prior.solve_sb3_sac, "amortized", "shipped SB3 SAC one-shot policy", "sb3"),
    Method("sb3_ppo", prior.solve_sb3_ppo, "amortized", "shipped SB3 PPO one-shot policy", "sb3"),
    Method("oconnet+lm", prior.then_local(prior.solve_oconnet_prior), "prior", "O-ConNet prior, then LM", "oconnet"),
    Method("atlas+lm", prior.then_local(atlas.solve_atlas), "prior", "atlas prior, then LM"),
    Method("oconnet+de", prior.then_de(prior.solve_oconnet_prior), "prior", "O-ConNet prior, then DE around it", "oconnet"),
    Method("atlas+de", prior.then_de(atlas.solve_atlas), "prior", "atlas prior, then DE around it"),
    Method("sb3_sac+lm", prior.then_local(prior.solve_sb3_sac), "prior", "SB3 SAC prior, then LM", "sb3"),
]
REGISTRY: dict[str, Method] = {m.name: m for m in _M}


def _sb3_available(algo: str) -> bool:
    try:
        from . import sb3_agents
    except ImportError:
        return False
    check = getattr(sb3_agents, "available", None)
    return bool(check(algo)) if callable(check) else hasattr(sb3_agents, "propose")


def methods(available: bool = False) -> list[str]:
    """The registered method names; with ``available=True`` only those whose trained artefacts exist."""
    names = list(REGISTRY)
    if not available:
        return names
    keep = []
    for n in names:
        need = REGISTRY[n].needs
        if need == "oconnet" and not prior.oconnet_available():
            continue
        if need == "sb3" and not _sb3_available("ppo" if n.startswith("sb3_ppo") else "sac"):
            continue
        keep.append(n)
    return keep


def get_method(name) -> Method:
    if not isinstance(name, str) or name not in REGISTRY:
        raise ValueError(f"unknown method {name!r}; valid methods: {', '.join(REGISTRY)}")
    return REGISTRY[name]


@functools.lru_cache(maxsize=64)
def _params(fn) -> dict:
    return dict(inspect.signature(fn).parameters)


def _check_options(m: Method, options: dict) -> None:
    if not options:
        return
    params = _params(m.solve)
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
        return  # forwarded; checked where they land
    allowed = {k for k, p in params.items() if p.kind is inspect.Parameter.KEYWORD_ONLY} - {
        "rng",
        "budget",
        "x0",
        "a0",
        "alpha0",
    }
    bad = sorted(set(options) - allowed)
    if bad:
        raise ValueError(f"method {m.name!r}: unknown option(s) {bad}; accepted: {sorted(allowed) or 'none'}")


def synthesize(
    waypoints,
    method: str = "analytic",
    *,
    rng=None,
    budget: int | None = None,
    x0=None,
    c99: float | None = None,
    phase: str = "fixed",
    theta=None,
    fit_tol: float = DEFAULT_FIT_TOL,
    **options,
) -> SynthesisResult:
    """Find Bennett linkage parameters whose joint-3 point passes through ``waypoints``.

    Args:
        waypoints: (N, 7) features (positions, velocities, speed ratios) in the dataset's normalized
            frame, or (N, 6) / (N, 3); (B, N, k) for a batch of B problems (array fields).
        method: a name from ``methods()``; an unknown name raises ``ValueError`` listing them.
        rng: Generator, int or None, for the stochastic methods.
        budget: maximum FK evaluations per problem (None: the method's default limits).
        x0: starting point, raw (a12, alpha12) of shape (2,) or (B, 2), for the methods that take one.
        c99: the frame's stage-2 divisor (default: the default dataset's).
        phase: "fixed" (the waypoints' driving angles are known: ``theta``, default the paper's
            ``ocon_env.features.waypoint_angles(N)``) or "free" (unknown; fit to the whole cycle).
        theta: driving angles (N,) or (B, N) for ``phase="fixed"``.
        fit_tol: ``success`` requires the returned mechanism's waypoint fit <= fit_tol.
        **options: per-method options (see each method's docstring, ``agents.describe(name)``).

    Returns:
        SynthesisResult; ``fit`` is recomputed from the returned parameters by the shared scorer.

    Raises:
        ValueError: bad waypoints, shapes, x0, budget, options or method name.
    """
    t0 = time.perf_counter()
    m = get_method(method)
    problem = make_problem(waypoints, c99=c99, phase=phase, theta=theta)
    if budget is not None and (isinstance(budget, bool) or not isinstance(budget, (int, np.integer)) or budget < 0):
        raise ValueError(f"budget must be a non-negative integer (FK evaluations) or None, got {budget!r}")
    try:
        fit_tol = float(fit_tol)
    except (TypeError, ValueError):
        raise ValueError(f"fit_tol must be a number, got {fit_tol!r}") from None
    if not fit_tol >= 0:
        raise ValueError(f"fit_tol must be >= 0, got {fit_tol}")
    _check_options(m, options)
    if rng is not None:
        try:
            np.random.default_rng(rng)
        except (TypeError, ValueError):
            raise ValueError(f"rng must be a numpy Generator, an int or None, got {rng!r}") from None
    B = problem.size
    failure = None
    with np.errstate(all="ignore"):
        try:
            raw = m.solve(problem, rng=rng, budget=budget, x0=x0, **options)
        except prior.MethodUnavailable:
            raise
        except ImportError as exc:
            raise prior.MethodUnavailable(f"method {method!r} cannot run: {exc}") from None
        except TypeError as exc:
            if "unexpected keyword argument" in str(exc):
                raise ValueError(f"method {method!r}: {exc}") from None
            failure = exc
        except (np.linalg.LinAlgError, ArithmeticError, RuntimeError, IndexError) as exc:
            failure = exc
        if failure is not None:
            raw = dict(
                a12n=np.full(B, 1.0 / problem.c99),
                alpha12=np.full(B, 0.5 * np.pi),
                nfev=np.zeros(B, int),
                nit=np.zeros(B, int),
                messages=[f"{method} failed: {type(failure).__name__}: {failure}"] * B,
                converged=np.zeros(B, bool),
                extras={},
            )
        a12n = np.asarray(raw["a12n"], dtype=np.float64).reshape(B)
        alpha12 = np.asarray(raw["alpha12"], dtype=np.float64).reshape(B)
        finite = np.isfinite(a12n) & np.isfinite(alpha12) & (a12n > 0)
        a12n = np.where(finite, a12n, 1.0 / problem.c99)
        alpha12 = np.where(finite, np.mod(alpha12, TWO_PI), 0.5 * np.pi)
        fit, feasible = problem.fit(a12n, alpha12)
    success = feasible & finite & (fit <= fit_tol)
    messages = []
    for i in range(B):
        msg = str(raw["messages"][i]) or "done"
        if not finite[i]:
            msg = f"{msg}; non-finite parameters replaced by a12 = 0.5, alpha12 = pi/2"
        elif not feasible[i]:
            msg = f"{msg}; the proposal is infeasible (Gate 1)"
        elif fit[i] > fit_tol:
            msg = f"{msg}; fit {fit[i]:.3g} > fit_tol {fit_tol:g}"
        messages.append(msg)
    extras = dict(raw.get("extras") or {})
    extras["feasible"] = feasible
    extras["converged"] = np.asarray(raw.get("converged", np.zeros(B, bool)), bool).reshape(B)
    from ocon_env.scoring import a12_to_raw

    res = SynthesisResult(
        a12=a12_to_raw(a12n, problem.c99),
        alpha12=alpha12,
        a12n=a12n,
        fit=fit,
        success=success,
        message=messages,
        nfev=np.asarray(raw.get("nfev", np.zeros(B, int))).reshape(B).astype(int),
        nit=np.asarray(raw.get("nit", np.zeros(B, int))).reshape(B).astype(int),
        wall_time=0.0,
        method=method,
        extras=extras,
    )
    if not problem.batched:
        res = res[0]
    res.wall_time = time.perf_counter() - t0
    return res


def describe(name: str) -> str:
    """The one-line summary and the options docstring of a method."""
    m = get_method(name)
    return f"{m.name} ({m.kind}): {m.summary}\n\n{inspect.getdoc(m.solve) or ''}"
