"""Path synthesis: ``agents.synthesize_path`` and ``agents.path_methods()`` (DESIGN.md sections 8 and 10).

A point fixed on the coupler must pass through N points given in the user's own frame and units; the
design (shape, scale, coupler point, base pose: 12 numbers, ``ocon_env.path.Design``) and each point's
theta1 are unknown. Every method scores designs through the one path scorer (``ocon_env.path.fit``).

This module is the front door: it validates the problem, runs the registry's method and builds the
:class:`agents.result.PathResult` from the solver's :class:`agents.output.PathSolverOutput` in one place.
The methods live by job:

* ``agents.path_coordinates``: the Gate-1-safe coordinates and the LM's residuals with the phases
  projected out; ``agents.lm_engine``: the one vectorized LM;
* ``agents.path_local``: ``lm`` (scipy, one start), ``lm_batch`` (vectorized over many problems and
  starts) and ``refine``; ``agents.path_refine``: the priors' successive-halving refinement;
* ``agents.path_search``: ``multistart_lm``, ``de``, ``cma``, ``dual_annealing``, each polished by LM;
* ``agents.path_prior``, ``agents.path_atlas``, ``agents.sb3_path``: the learned starts.

Two designs are one solution when their curves coincide (``agents.path_solutions``).
"""

from __future__ import annotations

import math
import time

import numpy as np

from ocon_env import mechanisms
from ocon_env import path as P

from .family_path_synthesis import synthesize_family_path
from .output import PathSolverOutput
from .path_solutions import (
    SAME_CURVE,
    PathSolution,
    add_distinct,
    curve_distance,
    distinct_solutions,
    make_solution,
    n_solved,
)
from .registry import PATH_PREFIX, check_options, get_method, methods
from .result import SUCCESS_FIT, PathResult


def path_methods() -> list[str]:
    """The path-synthesis method names (``synthesize_path(method=...)``), from the shared registry."""
    return [n.removeprefix(PATH_PREFIX) for n in methods(task="path")]


def synthesize_path(
    waypoints,
    method: str = "multistart_lm",
    *,
    timing: str = "free",
    frame: str = "world",
    delta=None,
    n_solutions: int = 1,
    rng=None,
    budget: int | None = None,
    x0=None,
    mechanism: str = "bennett",
    **options,
):
    """Find Bennett designs whose coupler point passes through ``waypoints`` (N, 3), or a batch (B, N, 3).

    ``mechanism``: another family (``ocon_env.mechanisms.names()``) goes to
    :func:`agents.family_path_synthesis.synthesize_family_path` (methods ``multistart_lm`` and ``atlas+lm``,
    free timing, world frame, options ``ground`` and ``link``; its designs are ``ocon_env.placed.PlacedLinkage``),
    and so does Bennett with a ``ground`` or ``link`` option (DESIGN.md section 13's relabeled loop).

    Args:
        waypoints: world positions in the user's units.
        method: one of :func:`path_methods`.
        timing: "free" | "ordered" | "timed" (``delta``: the prescribed theta1 offsets (N,), or (B, N)).
        frame: "world" (scale and pose unknown) or "base" (waypoints in the base frame, a12 + a23 = 1).
        n_solutions: distinct solutions wanted (the curve test of the module docstring).
        rng: seed or Generator for random starts. budget: design evaluations per problem (counted exactly).
        x0: a starting Design or (12,) vector (``lm`` needs one; ``multistart_lm`` uses it first; ``lm_batch``
            takes (k, 12) starts). With a batch, a Design or (12,) vector is shared and an array (B, ...)
            gives each problem its own.
        options: the method's own (``starts``, ``max_nfev``, ``progress``, ...).

    Returns:
        :class:`PathResult` (a list of them for a batch): best design, its fit and theta, success
        (fit <= 1e-9), the distinct solutions best first, evaluations and wall time. A vectorized method
        (``lm_batch``) solves a batch in one call; each result then carries the batch's wall time / B and
        ``extras["batch"] = B``.
    """
    # Bennett with another ground or coupler link is a relabeled loop: the family path code serves it
    relabeled = "ground" in options or "link" in options
    if relabeled or (mechanism != "bennett" and mechanisms.get(mechanism).name != "bennett"):
        return synthesize_family_path(waypoints, method, mechanism=mechanism, timing=timing, frame=frame, delta=delta,
                                      n_solutions=n_solutions, rng=rng, budget=budget, x0=x0, **options)  # fmt: skip
    try:
        entry = get_method(PATH_PREFIX + str(method), task="path")
    except ValueError:
        raise ValueError(f"unknown path method {method!r}; valid methods: {', '.join(path_methods())}") from None
    if timing not in P.TIMINGS:
        raise ValueError(f"timing must be one of {P.TIMINGS}, got {timing!r}")
    if frame not in P.FRAMES:
        raise ValueError(f"frame must be one of {P.FRAMES}, got {frame!r}")
    if int(n_solutions) < 1:
        raise ValueError(f"n_solutions must be >= 1, got {n_solutions}")
    if budget is not None and int(budget) < 1:
        raise ValueError(f"budget must be >= 1 design evaluation, got {budget}")
    w = np.asarray(waypoints, dtype=np.float64)
    batch = w.ndim == 3
    problems = list(w) if batch else [w]
    deltas = [None if delta is None else (np.asarray(delta)[i] if np.ndim(delta) == 2 else delta)
              for i in range(len(problems))]  # fmt: skip
    for wi, di in zip(problems, deltas, strict=True):
        _check_waypoints(wi, timing, frame, di)
    check_options(entry, options)
    kw = dict(timing=timing, frame=frame, budget=budget, n_solutions=int(n_solutions), **options)
    if batch and entry.vectorized:
        t0 = time.perf_counter()
        outs = entry.solve(w, delta=delta, rng=rng, x0=x0, **kw)
        wall = (time.perf_counter() - t0) / len(w)
        return [_result(o, wi, wall, method, timing, frame, batch=len(w)) for o, wi in zip(outs, w, strict=True)]
    gen = np.random.default_rng(rng) if batch else rng
    starts = _per_problem(x0, len(problems)) if batch else [x0]
    results = []
    for wi, di, xi in zip(problems, deltas, starts, strict=True):
        t0 = time.perf_counter()
        out = entry.solve(wi, delta=di, rng=gen, x0=xi, **kw)
        results.append(_result(out, wi, time.perf_counter() - t0, method, timing, frame))
    return results if batch else results[0]


def _check_waypoints(w: np.ndarray, timing: str, frame: str, delta) -> None:
    if w.ndim != 2 or w.shape[1] != 3 or not np.all(np.isfinite(w)):
        raise ValueError(f"waypoints must be a finite (N, 3) array (or (B, N, 3)), got shape {w.shape}")
    if len(w) < 3:
        raise ValueError(f"path synthesis needs at least 3 waypoints, got {len(w)}")
    P.fit(np.r_[0.3, 0.3, np.zeros(10)], w, timing, frame, delta=delta)  # validates w, timing, delta, rho


def _per_problem(x0, n: int) -> list:
    """x0 for each of n problems: a Design or (12,) vector is shared, an array (n, ...) split."""
    if x0 is None or isinstance(x0, P.Design):
        return [x0] * n
    arr = P.as_vectors(x0)
    if arr.ndim == 1:
        return [arr] * n
    if arr.shape[0] != n:
        raise ValueError(f"x0 for a batch of {n} problems must be one start (12,) or (B, ...), got {arr.shape}")
    return list(arr)


def _result(
    out: PathSolverOutput, w: np.ndarray, wall: float, method: str, timing: str, frame: str, batch: int = 0
) -> PathResult:
    """A solver's :class:`PathSolverOutput` -> :class:`PathResult` (the one place a path result is built)."""
    sols = out.solutions
    best = sols[0] if sols else None
    fit = math.inf if best is None else best.fit
    success = fit <= SUCCESS_FIT
    if success:
        message = f"solved: {n_solved(sols)} distinct solution(s) with fit <= {SUCCESS_FIT:g} ({out.starts} start(s))"
    else:
        message = f"not solved: best fit {fit:.3g} after {out.starts} start(s) and {out.nfev} evaluations"
    if out.extras.get("polished"):
        message += "; polished by lm"
    unknowns = (12 if frame == "world" else 5) + (len(w) if timing != "timed" else 1)
    if 3 * len(w) < unknowns:
        message += f"; {3 * len(w)} equations for {unknowns} unknowns: a family of solutions"
    extras = {"starts": out.starts, **out.extras}
    if batch:
        extras["batch"] = batch
    return PathResult(
        design=None if best is None else best.design,
        fit=fit,
        success=success,
        theta=None if best is None else best.theta,
        solutions=sols,
        nfev=int(out.nfev),
        wall_time=wall,
        message=message,
        method=method,
        timing=timing,
        frame=frame,
        extras=extras,
    )


__all__ = [
    "SAME_CURVE",
    "SUCCESS_FIT",
    "PathResult",
    "PathSolution",
    "add_distinct",
    "curve_distance",
    "distinct_solutions",
    "make_solution",
    "path_methods",
    "synthesize_path",
]
