"""Path synthesis: ``agents.synthesize_path`` and ``agents.path_methods()`` (DESIGN.md sections 8 and 10).

A point fixed on the coupler must pass through N points given in the user's own frame and units; the
design (shape, scale, coupler point, base pose: 12 numbers, ``ocon_env.path.Design``) and each point's
theta1 are unknown. Every method scores designs through the one path scorer (``ocon_env.path.fit``).

This module is the front door and the result types; the methods live by job:

* ``agents.path_local``: the Gate-1-safe coordinates, the LM objective with the phases projected out,
  ``lm`` (scipy, one start), ``lm_batch`` (vectorized over many problems and starts) and ``refine``
  (LM from a prior's starts, distinct solutions back);
* ``agents.path_search``: ``multistart_lm``, ``de``, ``cma``, ``dual_annealing``, each polished by LM.

Two designs are one solution when their curves coincide: symmetric Hausdorff distance over the cycle
<= 1e-6 rho (DESIGN.md section 8, :func:`curve_distance`, :func:`distinct_solutions`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from ocon_env import path as P

SUCCESS_FIT = 1e-9
"""A noise-free problem is solved at relative fit <= this (DESIGN.md section 8)."""
SAME_CURVE = 1e-6
"""Two solutions are one when their curves' symmetric Hausdorff distance is <= this x rho."""
_HAUSDORFF_SAMPLES = 256


# -- results ------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PathSolution:
    """One distinct solution: the design, its relative fit, the theta1 of each waypoint, and its
    compactness (largest link length / rho: how big the linkage is against the task)."""

    design: P.Design
    fit: float
    theta: np.ndarray
    compactness: float


@dataclass
class PathResult:
    """``synthesize_path``'s answer for one waypoint set (the best solution first in ``solutions``)."""

    design: P.Design | None
    fit: float
    success: bool
    theta: np.ndarray | None
    solutions: list[PathSolution]
    nfev: int
    wall_time: float
    message: str
    method: str
    timing: str
    frame: str
    extras: dict = field(default_factory=dict)

    def __repr__(self) -> str:
        d = self.design
        shape = "none" if d is None else f"a12={d.a12:.6g}, alpha12={d.alpha12:.6g}, scale={d.scale:.6g}"
        return (
            f"PathResult(method={self.method!r}, fit={self.fit:.3g}, success={self.success}, {shape}, "
            f"solutions={len(self.solutions)}, nfev={self.nfev}, wall_time={self.wall_time:.3g} s, "
            f"message={self.message!r})"
        )


# -- scoring helpers ------------------------------------------------------------------------------------------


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
    if not np.all(np.isfinite(x)) or abs(x[2]) > 300.0:  # LM walked off to an absurd scale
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


def path_methods() -> list[str]:
    """The path-synthesis method names (``synthesize_path(method=...)``), from the shared registry."""
    from .registry import PATH_PREFIX, methods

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
    **options,
):
    """Find Bennett designs whose coupler point passes through ``waypoints`` (N, 3), or a batch (B, N, 3).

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
    from .registry import PATH_PREFIX, _check_options, get_method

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
    _check_options(entry, options)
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


def _result(out: dict, w: np.ndarray, wall: float, method: str, timing: str, frame: str, batch: int = 0) -> PathResult:
    """A solver's dict (solutions best first, nfev, starts, extras) -> :class:`PathResult`."""
    sols = out["solutions"]
    best = sols[0] if sols else None
    fit = math.inf if best is None else best.fit
    success = fit <= SUCCESS_FIT
    solved = sum(s.fit <= SUCCESS_FIT for s in sols)
    if success:
        message = f"solved: {solved} distinct solution(s) with fit <= {SUCCESS_FIT:g} ({out['starts']} start(s))"
    else:
        message = f"not solved: best fit {fit:.3g} after {out['starts']} start(s) and {out['nfev']} evaluations"
    if out.get("polished"):
        message += "; polished by lm"
    unknowns = (12 if frame == "world" else 5) + (len(w) if timing != "timed" else 1)
    if 3 * len(w) < unknowns:
        message += f"; {3 * len(w)} equations for {unknowns} unknowns: a family of solutions"
    extras = {k: v for k, v in out.items() if k not in ("solutions", "nfev")}  # starts, polished, ...
    if batch:
        extras["batch"] = batch
    return PathResult(
        design=None if best is None else best.design,
        fit=fit,
        success=success,
        theta=None if best is None else best.theta,
        solutions=sols,
        nfev=int(out["nfev"]),
        wall_time=wall,
        message=message,
        method=method,
        timing=timing,
        frame=frame,
        extras=extras,
    )


_solution = make_solution  # the name used before the split (agents.path_prior, agents.sb3_path)
_MOVED = {  # names that lived here before the split -> (module, name) now
    "_lm": ("path_local", "lm_one"),
    "_Objective": ("path_local", "_Objective"),
    "_coordinates": ("path_local", "_coordinates"),
    "_design_vector": ("path_local", "_design_vector"),
    "_shape_terms": ("path_local", "shape_terms"),
    "_random_start": ("path_search", "random_start"),
    "solve_lm": ("path_local", "solve_lm"),
    "solve_multistart_lm": ("path_search", "solve_multistart_lm"),
    "solve_de": ("path_search", "solve_de"),
}


def __getattr__(name: str):
    if name in _MOVED:  # imported lazily: path_local and path_search import this module
        import importlib

        module, attr = _MOVED[name]
        return getattr(importlib.import_module(f".{module}", __package__), attr)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
