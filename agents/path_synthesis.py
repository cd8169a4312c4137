"""Path synthesis: ``agents.synthesize_path`` and ``agents.path_methods()`` (DESIGN.md sections 8 and 10).

A point fixed on the coupler must pass through N points given in the user's own frame and units; the
design (shape, scale, coupler point, base pose: 12 numbers, ``ocon_env.path.Design``) and each point's
theta1 are unknown. Every method scores designs through the one path scorer (``ocon_env.path.fit``).

Local refinement (``lm``) is Levenberg-Marquardt on the scorer's residuals / rho in a parametrization that
never leaves Gate 1, so it never stalls at an infeasibility wall:

    a12 = sigmoid(u),  alpha12 = asin(c sin v)  or  pi - asin(c sin v),  c = min(1, a12 / a23),

which reaches every feasible (a12, alpha12) (|sin alpha12| <= a12 / a23, DESIGN.md section 2) on one of
the two branches (the twins). The phases are projected out: at each design the scorer puts every waypoint
at its nearest curve point, and the Jacobian is the scorer's d residuals / d design there (Kaufman's
variable projection: the phase terms vanish in the gradient at the nearest points).

``multistart_lm`` runs ``lm`` from random designs until ``n_solutions`` distinct solutions are found or
the budget is spent. A start draws the shape (a12 uniform in (0.05, 0.95), v uniform, either branch), a
coupler point q ~ N(0, 0.5^2) per axis and a uniform rotation, then sets the scale and translation so
that the start's curve has the waypoints' centroid and RMS radius.

Two designs are one solution when their curves coincide: symmetric Hausdorff distance over the cycle
<= 1e-6 rho (DESIGN.md section 8). ``de`` is scipy's differential evolution over the same coordinates,
then ``lm``. Not yet here (issue 11): CMA-ES and dual annealing for paths, the O-ConNet prior for paths,
SB3 agents and the atlas on BennettPath-v0, and the path protocols of the bench.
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
_INSIDE = 1.0 - 1e-9  # relative margin inside Gate 1: covers sin(pi - x)'s rounding at a12 >= 1e-6
_A12_MIN = 1e-6


# -- the Gate-1-safe parametrization ----------------------------------------------------------------------


def _shape_terms(u, v) -> tuple:
    """(a12, c, dc/da12, g = c sin v) of the Gate-1-safe coordinates, for arrays: the one formula."""
    a12 = np.clip(1.0 / (1.0 + np.exp(-np.clip(u, -700.0, 700.0))), _A12_MIN, 1.0 - _A12_MIN)
    a23 = 1.0 - a12
    below = a12 < a23
    c = np.where(below, a12 / a23, 1.0) * _INSIDE  # strictly inside Gate 1, whatever the rounding
    dc = np.where(below, 1.0 / a23**2, 0.0) * _INSIDE
    return a12, c, dc, np.clip(c * np.sin(v), -1.0, 1.0)


def _alpha12(g, principal):
    """alpha12 on the principal arc (cos >= 0) or its twin pi - alpha12."""
    return np.where(principal, np.arcsin(g), np.pi - np.arcsin(g))


def _shape(u: float, v: float, branch: int) -> tuple[float, float, np.ndarray]:
    """(a12, alpha12, d(a12, alpha12)/d(u, v) (2, 2)) of the Gate-1-safe coordinates."""
    a12, c, dc, g = (float(t) for t in _shape_terms(u, v))
    da = a12 * (1.0 - a12)
    root = math.sqrt(max(1.0 - g * g, 1e-24))
    sign = 1.0 if branch == 0 else -1.0
    jac = np.array([[da, 0.0], [sign * math.sin(v) * dc * da / root, sign * c * math.cos(v) / root]])
    return a12, float(_alpha12(g, branch == 0)), jac


def _coordinates(x: np.ndarray) -> tuple[np.ndarray, int]:
    """Gate-1-safe coordinates z (12,) and branch of a design vector x (12,) (inverse of :func:`_design_vector`)."""
    a12, alpha12 = float(x[0]), float(x[1])
    a12 = min(max(a12, 1e-9), 1.0 - 1e-9)
    c = min(1.0, a12 / (1.0 - a12)) * _INSIDE
    s = math.sin(alpha12)
    branch = 0 if math.cos(alpha12) >= 0.0 else 1
    v = math.asin(min(max(s / c, -1.0), 1.0))
    z = np.array(x, dtype=np.float64)
    z[0], z[1] = math.log(a12 / (1.0 - a12)), v
    return z, branch


def _design_vector(z: np.ndarray, branch: int) -> tuple[np.ndarray, np.ndarray]:
    """(x (12,), dx/dz (12, 12)): only the (a12, alpha12) block differs from the identity."""
    a12, alpha12, jac = _shape(float(z[0]), float(z[1]), branch)
    x = np.array(z, dtype=np.float64)
    x[0], x[1] = a12, alpha12
    dxdz = np.eye(12)
    dxdz[:2, :2] = jac
    return x, dxdz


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


class _Objective:
    """Residuals / rho and their Jacobian in Gate-1-safe coordinates, with an exact evaluation count."""

    def __init__(self, waypoints, timing, frame, delta, z0, branch, free):
        self.w, self.timing, self.frame, self.delta = waypoints, timing, frame, delta
        self.z_fixed = z0.copy()  # the coordinates outside ``free`` stay at the start's values
        self.branch, self.free = branch, free  # free: indices of z that move (base frame: shape and q)
        self.rho = float(P.waypoint_radius(waypoints))
        self.nfev = 0
        self._key, self._out = None, None

    def _eval(self, zf: np.ndarray):
        key = zf.tobytes()
        if key != self._key:
            z = self.z_fixed.copy()
            z[self.free] = zf
            x, dxdz = _design_vector(z, self.branch)
            with np.errstate(all="ignore"):  # LM may try absurd scales; the guard below keeps them finite
                res = P.fit(x, self.w, self.timing, self.frame, delta=self.delta, jacobian=True)
            if not (np.all(np.isfinite(res.residuals)) and np.all(np.isfinite(res.jacobian))):
                res.residuals = np.full_like(res.residuals, 1e6 * self.rho)  # a step LM will reject
                res.jacobian = np.zeros_like(res.jacobian)
                res.jacobian_theta = np.ones_like(res.jacobian_theta)
            self.nfev += 1
            self._key, self._out = key, (x, res, dxdz)
        return self._out

    def residuals(self, zf):
        _, res, _ = self._eval(zf)
        return res.residuals.reshape(-1) / self.rho

    def jacobian(self, zf):
        """Kaufman's variable-projection Jacobian: per waypoint, d residual / d design with the component
        along the curve's tangent removed (moving the design along the tangent is absorbed by the phase)."""
        _, res, dxdz = self._eval(zf)
        jx = res.jacobian  # (N, 3, 12)
        if self.timing == "timed":  # one shared phase: project out the single column d r / d phase
            jt = res.jacobian_theta.reshape(-1)
            jt = jt / max(np.linalg.norm(jt), 1e-300)
            flat = jx.reshape(-1, 12)
            flat = flat - np.outer(jt, jt @ flat)
        else:
            t = res.jacobian_theta  # (N, 3) tangents d r_j / d theta_j
            t = t / np.maximum(np.linalg.norm(t, axis=-1, keepdims=True), 1e-300)
            flat = (jx - t[:, :, None] * np.einsum("ni,nik->nk", t, jx)[:, None, :]).reshape(-1, 12)
        return (flat @ dxdz)[:, self.free] / self.rho


def _lm(w, x0, timing, frame, delta, max_nfev: int) -> tuple[np.ndarray, int]:
    """One LM run from design vector x0; returns (x, evaluations)."""
    from scipy.optimize import least_squares

    z0, branch = _coordinates(np.asarray(x0, dtype=np.float64))
    free = np.arange(12) if frame == "world" else np.array([0, 1, 3, 4, 5])
    obj = _Objective(w, timing, frame, delta, z0, branch, free)
    m = 3 * len(w)
    method = "lm" if m >= len(free) else "trf"
    try:
        sol = least_squares(
            obj.residuals, z0[free], jac=obj.jacobian, method=method, xtol=1e-15, ftol=1e-15, gtol=1e-15,
            max_nfev=max(int(max_nfev), 1), x_scale="jac",
        )  # fmt: skip
        zf = sol.x
    except (ValueError, np.linalg.LinAlgError, FloatingPointError):
        zf = z0[free]
    z = z0.copy()
    z[free] = zf
    x, _ = _design_vector(z, branch)
    return x, obj.nfev


def _random_start(w: np.ndarray, rng: np.random.Generator, frame: str) -> np.ndarray:
    """A random design vector whose curve has the waypoints' centroid and RMS radius (module docstring)."""
    a12 = rng.uniform(0.05, 0.95)
    z = np.zeros(12)
    z[0], z[1] = math.log(a12 / (1 - a12)), rng.uniform(-math.pi, math.pi)
    z[3:6] = rng.normal(0.0, 0.5, 3)
    x, _ = _design_vector(z, int(rng.integers(2)))
    if frame == "base":
        return x
    x[6:9] = P.quaternion_rotation_vector(rng.normal(size=4))
    base = x.copy()
    base[2], base[6:] = 0.0, 0.0
    curve = P.Design.from_vector(base).trace(np.linspace(0.0, 2.0 * math.pi, 64, endpoint=False))
    centre = curve.mean(0)
    spread = math.sqrt(float(np.mean(np.sum((curve - centre) ** 2, -1)))) or 1.0
    s = float(P.waypoint_radius(w)) / spread
    x[2] = math.log(s)
    x[9:12] = w.mean(0) - s * P.rotation_matrix(x[6:9]) @ centre
    return x


def curve_distance(a: P.Design, b: P.Design) -> float:
    """Symmetric Hausdorff distance between two designs' full curves (world units)."""
    theta = np.linspace(0.0, 2.0 * math.pi, _HAUSDORFF_SAMPLES, endpoint=False)
    worst = 0.0
    for one, other in ((a, b), (b, a)):
        res = P.fit(one, other.trace(theta), "free", "world")
        worst = max(worst, float(np.sqrt(np.max(np.sum(res.residuals**2, -1)))))
    return worst


def _solution(x, w, timing, frame, delta) -> PathSolution:
    if not np.all(np.isfinite(x)) or abs(x[2]) > 300.0:  # LM walked off to an absurd scale
        x = np.r_[0.5, 0.5, 0.0, np.zeros(9)]
    d = P.Design.from_vector(x) if frame == "world" else P.Design.from_vector(np.r_[x[:2], 0.0, x[3:6], np.zeros(6)])
    res = P.fit(d, w, timing, frame, delta=delta)  # the fit of the design object the user receives
    rho = float(P.waypoint_radius(w))
    largest = d.scale * max(d.a12, d.a23)
    return PathSolution(
        design=d, fit=float(res.fit), theta=np.asarray(res.theta, dtype=float), compactness=largest / rho
    )


# -- methods ------------------------------------------------------------------------------------------------


def solve_lm(w, *, timing, frame, delta, rng, budget, x0, n_solutions=1, max_nfev: int = 2000) -> dict:
    """LM from ``x0`` (a Design or a (12,) vector) to convergence or ``max_nfev``; ``budget`` caps the evaluations."""
    if x0 is None:
        raise ValueError("path method 'lm' refines a start: give x0 (a Design or a (12,) design vector)")
    x0 = P.as_vectors(x0).reshape(-1, 12)[0]
    cap = max_nfev if budget is None else min(max_nfev, int(budget))
    x, nfev = _lm(w, x0, timing, frame, delta, cap)
    return {"solutions": [_solution(x, w, timing, frame, delta)], "nfev": nfev, "starts": 1}


def solve_multistart_lm(
    w,
    *,
    timing,
    frame,
    delta,
    rng,
    budget,
    x0,
    n_solutions=1,
    starts: int = 200,
    max_nfev: int = 200,
    polish_below: float = 1e-3,
    polish_nfev: int = 2000,
    progress=False,
) -> dict:
    """LM from random starts (``starts`` at most, ``budget`` evaluations at most) until ``n_solutions``
    distinct solved designs are found; every start's end point is kept as a candidate.

    Each start runs ``max_nfev`` evaluations; one that ends below ``polish_below`` but above the success
    fit continues for up to ``polish_nfev`` (the problem is badly conditioned: a start inside the basin
    can need hundreds of evaluations to reach round-off, measured on generated N = 6 problems)."""
    gen = np.random.default_rng(rng)
    budget = math.inf if budget is None else int(budget)
    rho = float(P.waypoint_radius(w))
    found: list[PathSolution] = []
    nfev = k = 0
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=starts, desc="multistart LM", unit="start")
    try:
        for k in range(1, int(starts) + 1):
            if nfev >= budget:
                break
            x_start = _random_start(w, gen, frame) if (k > 1 or x0 is None) else P.as_vectors(x0).reshape(12)
            x, used = _lm(w, x_start, timing, frame, delta, min(max_nfev, budget - nfev))
            nfev += used
            sol = _solution(x, w, timing, frame, delta)
            if SUCCESS_FIT < sol.fit <= polish_below and nfev < budget:
                x, used = _lm(w, x, timing, frame, delta, min(polish_nfev, budget - nfev))
                nfev += used
                sol = _solution(x, w, timing, frame, delta)
            if not any(curve_distance(sol.design, f.design) <= SAME_CURVE * rho for f in found):
                found.append(sol)
            if bar is not None:
                bar.update(1)
                bar.set_postfix(best=f"{min(f.fit for f in found):.1e}")
            if sum(f.fit <= SUCCESS_FIT for f in found) >= n_solutions:
                break
    finally:
        if bar is not None:
            bar.close()
    found.sort(key=lambda f: f.fit)
    return {"solutions": found, "nfev": nfev, "starts": k}


def _design_vectors(z: np.ndarray) -> np.ndarray:
    """Vectorized :func:`_design_vector` (values only) for DE populations z (M, 13): column 12 is the
    branch as a number in [0, 1] (< 0.5: the principal arc)."""
    a12, _, _, g = _shape_terms(z[:, 0], z[:, 1])
    x = z[:, :12].copy()
    x[:, 0], x[:, 1] = a12, _alpha12(g, z[:, 12] < 0.5)
    return x


def solve_de(
    w,
    *,
    timing,
    frame,
    delta,
    rng,
    budget,
    x0,
    n_solutions=1,
    popsize: int = 15,
    maxiter: int = 400,
    polish_nfev: int = 2000,
) -> dict:
    """scipy's differential evolution over Gate-1-safe coordinates in the waypoints' canonical frame
    (centroid 0, rho 1), the population scored in one batched ``fit`` call per generation; the best
    member is then polished by ``lm`` (and says so in ``polished``). ``budget`` counts both."""
    from scipy.optimize import differential_evolution

    canon = P.canonicalize(w)
    wc = canon.points
    lo = np.r_[-3.0, -math.pi, math.log(0.2), -1.5, -1.5, -1.5, -math.pi, -math.pi, -math.pi, -5.0, -5.0, -5.0, 0.0]
    hi = np.r_[3.0, math.pi, math.log(20.0), 1.5, 1.5, 1.5, math.pi, math.pi, math.pi, 5.0, 5.0, 5.0, 1.0]
    if frame == "base":  # no pose: scale 1, identity rotation, no shift (the scorer ignores them)
        wc = w
        lo[2:3], hi[2:3] = 0.0, 0.0
        lo[6:12], hi[6:12] = 0.0, 0.0
    keep = hi > lo
    evals = [0]

    def score(zt: np.ndarray) -> np.ndarray:  # (k, M) -> (M,), DE's vectorized call
        z = np.tile(lo, (zt.shape[1], 1))
        z[:, keep] = zt.T
        evals[0] += z.shape[0]
        with np.errstate(all="ignore"):
            f = P.fit(_design_vectors(z), wc, timing, frame, delta=delta).fit
        return np.where(np.isfinite(f), f, 1e6)

    pop = popsize * int(keep.sum())
    gens = maxiter if budget is None else max(1, min(maxiter, int(budget) // pop - 1))
    gen = np.random.default_rng(rng)
    res = differential_evolution(
        score, list(zip(lo[keep], hi[keep], strict=True)), popsize=popsize, maxiter=gens, tol=1e-12,
        polish=False, vectorized=True, updating="deferred", seed=gen,
    )  # fmt: skip
    z = np.tile(lo, (1, 1))
    z[:, keep] = res.x
    x = _design_vectors(z)[0]
    if frame == "world":
        x = canon.vector_to_world(x)
    nfev = evals[0]
    rest = math.inf if budget is None else int(budget) - nfev
    if rest > 0:
        x, used = _lm(w, x, timing, frame, delta, int(min(polish_nfev, rest)))
        nfev += used
    return {"solutions": [_solution(x, w, timing, frame, delta)], "nfev": nfev, "starts": 1, "polished": rest > 0}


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
        timing: "free" | "ordered" | "timed" (``delta``: the prescribed theta1 offsets (N,)).
        frame: "world" (scale and pose unknown) or "base" (waypoints in the base frame, a12 + a23 = 1).
        n_solutions: distinct solutions wanted (the curve test of the module docstring).
        rng: seed or Generator for random starts. budget: design evaluations (counted exactly).
        x0: a starting Design or (12,) vector (``lm`` needs one; ``multistart_lm`` uses it first).
        options: the method's own (``starts``, ``max_nfev``, ``progress``).

    Returns:
        :class:`PathResult` (a list of them for a batch): best design, its fit and theta, success
        (fit <= 1e-9), the distinct solutions best first, evaluations and wall time.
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
    if w.ndim == 3:
        gen = np.random.default_rng(rng)
        return [
            synthesize_path(wi, method, timing=timing, frame=frame, delta=delta, n_solutions=n_solutions,
                            rng=gen, budget=budget, x0=x0, **options)
            for wi in w
        ]  # fmt: skip
    if w.ndim != 2 or w.shape[1] != 3 or not np.all(np.isfinite(w)):
        raise ValueError(f"waypoints must be a finite (N, 3) array (or (B, N, 3)), got shape {w.shape}")
    unknowns = (12 if frame == "world" else 5) + (len(w) if timing != "timed" else 1)
    if len(w) < 3:
        raise ValueError(f"path synthesis needs at least 3 waypoints, got {len(w)}")
    _check_options(entry, options)
    fn = entry.solve
    P.fit(np.r_[0.3, 0.3, np.zeros(10)], w, timing, frame, delta=delta)  # validates w, timing, delta, rho
    t0 = time.perf_counter()
    out = fn(w, timing=timing, frame=frame, delta=delta, rng=rng, budget=budget, x0=x0,
             n_solutions=int(n_solutions), **options)  # fmt: skip
    wall = time.perf_counter() - t0
    sols = out["solutions"]
    best = sols[0] if sols else None
    fit = math.inf if best is None else best.fit
    success = fit <= SUCCESS_FIT
    solved = sum(s.fit <= SUCCESS_FIT for s in sols)
    if success:
        message = f"solved: {solved} distinct solution(s) with fit <= {SUCCESS_FIT:g} ({out['starts']} start(s))"
    else:
        message = f"not solved: best fit {fit:.3g} after {out['starts']} start(s) and {out['nfev']} evaluations"
    if 3 * len(w) < unknowns:
        message += f"; {3 * len(w)} equations for {unknowns} unknowns: a family of solutions"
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
        extras={k: v for k, v in out.items() if k not in ("solutions", "nfev")},  # starts, polished, ...
    )
