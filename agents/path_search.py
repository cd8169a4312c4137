"""Search for path synthesis: ``multistart_lm``, ``de``, ``cma``, ``dual_annealing``, each polished by LM.

``multistart_lm`` runs ``lm`` from random designs until ``n_solutions`` distinct solutions are found or
the budget is spent. A start (:func:`random_start`) draws the shape (a12 uniform in (0.05, 0.95), v
uniform, either branch), a coupler point q ~ N(0, 0.5^2) per axis and a uniform rotation, then sets the
scale and translation so that the start's curve has the waypoints' centroid and RMS radius.

The global methods search one box (:class:`SearchBox`): the Gate-1-safe coordinates of
``agents.path_coordinates`` in the waypoints' canonical frame (centroid 0, rho 1, principal axes), plus the
branch of alpha12 as a 13th coordinate in [0, 1] (< 0.5: the principal arc):

    u in [-3, 3] (a12 in [0.047, 0.953]), v in [-pi, pi], log s in [log 0.2, log 20], q in [-1.5, 1.5]^3,
    rotation vector in [-pi, pi]^3, translation in [-5, 5]^3, branch in [0, 1]

(frame "base": scale 1, no pose, 5 + 1 coordinates). The shape's and the branch's ranges are the Bennett
member's (``path_kernel.coordinates.SEARCH_SHAPE_LOW`` / ``_HIGH`` / ``SEARCH_BRANCH``), as is a start's shape draw. Populations are scored in one batched
``ocon_env.path.fit`` call each (``de``, ``cma``); ``dual_annealing`` is scipy's, one design per call.
Every method then runs ``lm`` from its best point (``cma``: from each restart's best) and says so in
``polished``. ``budget`` counts every scorer evaluation of the search and of the polish, exactly.
"""

from __future__ import annotations

import math

import numpy as np

from ocon_env import path as P

from . import cmaes
from .budget import BudgetExhausted, Evaluations
from .multistart import multistart
from .output import PathSolverOutput
from .path_coordinates import _COORDS, coordinates, design_vectors
from .path_local import lm_one
from .path_solutions import PathSolution, add_distinct, make_solution, n_solved
from .result import SUCCESS_FIT

_DEFAULT_EVALS = 50_000  # the global searches' evaluation cap when no budget is given


def random_start(w: np.ndarray, rng: np.random.Generator, frame: str = "world") -> np.ndarray:
    """A random design vector whose curve has the waypoints' centroid and RMS radius (module docstring)."""
    z = np.zeros(12)
    z[0], z[1] = _COORDS.random_shape_coordinates(rng)
    z[3:6] = rng.normal(0.0, 0.5, 3)
    x = design_vectors(z, int(rng.integers(2)))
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
) -> PathSolverOutput:
    """LM from random starts (``starts`` at most, ``budget`` evaluations at most) until ``n_solutions``
    distinct solved designs are found (``agents.multistart``, one start a block); every start's end point
    is kept as a candidate.

    Each start runs ``max_nfev`` evaluations; one that ends below ``polish_below`` but above the success
    fit continues for up to ``polish_nfev`` (the problem is badly conditioned: a start inside the basin
    can need hundreds of evaluations to reach round-off, measured on generated N = 6 problems)."""
    gen = np.random.default_rng(rng)
    found: list[PathSolution] = []
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=starts, desc="multistart LM", unit="start")

    def draw(k: int, first: bool) -> np.ndarray:  # one start a block: x0 first when given
        return P.as_vectors(x0).reshape(12) if (first and x0 is not None) else random_start(w, gen, frame)

    def refine(x_start: np.ndarray, left: float) -> int:
        nonlocal found
        x, used = lm_one(w, x_start, timing, frame, delta, min(max_nfev, left))
        sol = make_solution(x, w, timing, frame, delta)
        if SUCCESS_FIT < sol.fit <= polish_below and used < left:
            x, more = lm_one(w, x, timing, frame, delta, min(polish_nfev, left - used))
            used += more
            sol = make_solution(x, w, timing, frame, delta)
        found = add_distinct(found, sol, w)
        if bar is not None:
            bar.update(1)
            bar.set_postfix(best=f"{found[0].fit:.1e}")
        return used

    try:
        k, nfev = multistart(
            draw, refine, starts=int(starts), block=1, budget=math.inf if budget is None else int(budget),
            enough=lambda: n_solved(found) >= n_solutions,
        )  # fmt: skip
    finally:
        if bar is not None:
            bar.close()
    return PathSolverOutput(found, nfev=nfev, starts=k)


# -- the global searches' box ---------------------------------------------------------------------------


class SearchBox(Evaluations):
    """The canonical-frame search box (module docstring), its batched scorer with an exact evaluation
    count (``cap``: past it, :class:`agents.budget.BudgetExhausted`) and a record of the best point, and
    the maps between box points and the user's frame."""

    def __init__(self, w: np.ndarray, timing: str, frame: str, delta, cap: float | None = None):
        super().__init__(cap)
        self.w, self.timing, self.frame, self.delta = w, timing, frame, delta
        # the shape coordinates' and the branch's ranges are the mechanism's (its path kernel's coordinates)
        shape_lo, shape_hi = _COORDS.SEARCH_SHAPE_LOW, _COORDS.SEARCH_SHAPE_HIGH
        branch_lo, branch_hi = _COORDS.SEARCH_BRANCH
        lo = np.r_[shape_lo, math.log(0.2), -1.5, -1.5, -1.5, -math.pi, -math.pi, -math.pi, -5.0, -5.0, -5.0, branch_lo]
        hi = np.r_[shape_hi, math.log(20.0), 1.5, 1.5, 1.5, math.pi, math.pi, math.pi, 5.0, 5.0, 5.0, branch_hi]
        if frame == "world":
            self.canon = P.canonicalize(w)
            self.points = self.canon.points
        else:  # no pose: scale 1, identity rotation, no shift (the scorer ignores them)
            self.canon, self.points = None, w
            lo[2:3], hi[2:3] = 0.0, 0.0
            lo[6:12], hi[6:12] = 0.0, 0.0
        self.lo_full = lo
        self.keep = hi > lo
        self.lo, self.hi = lo[self.keep], hi[self.keep]

    @property
    def dim(self) -> int:
        return int(self.keep.sum())

    def designs(self, zt: np.ndarray) -> np.ndarray:
        """Box points (M, dim) -> canonical-frame design vectors (M, 12)."""
        z = np.tile(self.lo_full, (len(zt), 1))
        z[:, self.keep] = zt
        return design_vectors(z[:, :12], (z[:, 12] >= 0.5).astype(np.int64))

    def score(self, zt) -> np.ndarray:
        """Fits (M,) of box points (M, dim), one batched scorer call; counted, best point kept."""
        zt = np.clip(np.atleast_2d(np.asarray(zt, dtype=np.float64)), self.lo, self.hi)
        zt = zt[: self.take(len(zt))]
        with np.errstate(all="ignore"):
            f = P.fit(self.designs(zt), self.points, self.timing, self.frame, delta=self.delta).fit
        f = np.where(np.isfinite(f), f, 1e6)
        j = int(np.argmin(f))
        self.offer(f[j], zt[j])
        return f

    def to_world(self, zt: np.ndarray) -> np.ndarray:
        """A box point (dim,) -> the design vector (12,) in the user's frame."""
        x = self.designs(np.asarray(zt, dtype=np.float64)[None])[0]
        return self.canon.vector_to_world(x) if self.canon is not None else x

    def from_world(self, x) -> np.ndarray:
        """A design vector (12,) (or Design) in the user's frame -> the box point (dim,) (clipped into the box)."""
        x = P.as_vectors(x).reshape(12)
        if self.canon is not None:
            x = self.canon.vector_to_canonical(x)
        z, branch = coordinates(x)
        full = np.r_[z, 0.25 if branch == 0 else 0.75]
        return np.clip(full[self.keep], self.lo, self.hi)

    def unit(self, zt) -> np.ndarray:
        return (np.asarray(zt) - self.lo) / (self.hi - self.lo)

    def from_unit(self, y) -> np.ndarray:
        return self.lo + np.asarray(y, dtype=np.float64) * (self.hi - self.lo)


def _limits(budget, polish_nfev: int, max_evals: int) -> tuple[float, int, float]:
    """(total evaluations allowed, evaluations kept back for the final polish, the search's own cap)."""
    if budget is None:
        return math.inf, 0, float(max_evals)
    budget = int(budget)
    reserve = min(int(polish_nfev), budget // 10)
    return float(budget), reserve, float(budget - reserve)


def _polish(box: SearchBox, zt, spent: int, limit: float, polish_nfev: int) -> tuple[PathSolution | None, int]:
    """LM from box point zt in the user's frame, within what is left of the budget; (solution, evaluations)."""
    x = box.to_world(zt)
    cap = int(min(polish_nfev, limit - spent))
    if cap <= 0:
        return make_solution(x, box.w, box.timing, box.frame, box.delta), 0
    x, used = lm_one(box.w, x, box.timing, box.frame, box.delta, cap)
    return make_solution(x, box.w, box.timing, box.frame, box.delta), used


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
) -> PathSolverOutput:
    """scipy's differential evolution over the search box (module docstring), the population scored in one
    batched ``fit`` call per generation; the best member is then polished by ``lm`` (and says so in
    ``polished``). ``budget`` counts both."""
    from scipy.optimize import differential_evolution

    box = SearchBox(w, timing, frame, delta)
    pop = popsize * box.dim
    gens = maxiter if budget is None else max(1, min(maxiter, int(budget) // pop - 1))
    gen = np.random.default_rng(rng)
    res = differential_evolution(
        lambda zt: box.score(zt.T), list(zip(box.lo, box.hi, strict=True)), popsize=popsize, maxiter=gens,
        tol=1e-12, polish=False, vectorized=True, updating="deferred", seed=gen,
    )  # fmt: skip
    nfev = box.nfev
    rest = math.inf if budget is None else int(budget) - nfev
    x = box.to_world(res.x)
    if rest > 0:
        x, used = lm_one(w, x, timing, frame, delta, int(min(polish_nfev, rest)))
        nfev += used
    sol = make_solution(x, w, timing, frame, delta)
    return PathSolverOutput([sol], nfev=nfev, starts=1, extras={"polished": rest > 0})


def solve_cma(
    w,
    *,
    timing,
    frame,
    delta,
    rng,
    budget,
    x0,
    n_solutions=1,
    sigma0: float = 0.3,
    popsize: int | None = None,
    restarts: int = 100,
    restart: str = "bipop",
    incpopsize: float = 2.0,
    max_evals: int = _DEFAULT_EVALS,
    polish_nfev: int = 2000,
    tolfun: float = 1e-11,
    tolx: float = 1e-2,
) -> PathSolverOutput:
    """CMA-ES (the ``cma`` package, ask/tell) over the search box scaled to [0, 1]^d, with BIPOP or IPOP
    restarts, each run's best point polished by ``lm``.

    Each generation is scored in one batched ``fit`` call. A run ends on pycma's own stopping tests or when
    the budget cannot pay for another generation; its best point then goes to ``lm`` (``polish_nfev``
    evaluations at most) and the next run starts from a new uniform mean, until ``restarts`` runs after
    the first, ``n_solutions`` distinct solved designs, or the budget. ``restart="ipop"``: each run doubles
    the population (``incpopsize``). ``"bipop"`` (Hansen 2009): the run goes to whichever regime has spent
    fewer evaluations, the large one (the IPOP sequence) or the small one (population
    lam0 (lam_large / (2 lam0))^(U^2), step sigma0 10^(-2 U), U uniform). The first mean is ``x0`` mapped
    into the box when given.

    ``tolx`` (box units, pycma's test on the step sizes) is loose by default, 1e-2: the run only has to find
    a basin, LM finishes it; measured on 4 generated N = 6 problems at 20k evaluations, pycma's 1e-11
    solved 0 (one long run that never restarted), 1e-3 one, 1e-2 with fixed populations three.
    ``sigma0``: initial step size in box units. ``popsize``: the first population (default pycma's
    4 + 3 ln d). ``budget``: every evaluation, search and polish (a tenth, at most ``polish_nfev``, is kept
    back so the last run's best is polished); without one the search stops at ``max_evals``. Random
    numbers come from ``rng`` through pycma's ``randn`` option (its ``seed`` option would reseed numpy's
    global generator), and ``verb_log=0`` keeps it from writing ``outcmaes/``.
    """
    box = SearchBox(w, timing, frame, delta)
    gen = np.random.default_rng(rng)
    limit, reserve, search_cap = _limits(budget, polish_nfev, max_evals)
    found: list[PathSolution] = []
    spent = polished = 0  # polish evaluations; the search's are box.nfev

    def room() -> float:
        return min(limit - spent - reserve, search_cap) - box.nfev

    def after_run(run: cmaes.Run) -> bool:  # each run's best point polished by LM; enough solved: stop
        nonlocal found, spent, polished
        if run.best is None:
            return True
        sol, used = _polish(box, np.clip(box.from_unit(run.best), box.lo, box.hi), box.nfev + spent, limit, polish_nfev)
        spent += used
        polished += used > 0
        found = add_distinct(found, sol, w)
        return n_solved(found) >= n_solutions

    runs, generations = cmaes.restarts(
        lambda ys: box.score(box.from_unit(ys)), box.dim, gen, room=room, after_run=after_run,
        first_mean=None if x0 is None else box.unit(box.from_world(x0)), sigma0=sigma0, popsize=popsize,
        restarts=restarts, restart=restart, incpopsize=incpopsize, tolfun=tolfun, tolx=tolx,
    )  # fmt: skip
    if not found:  # not one generation fitted in the budget: the box's centre (or x0), polished if possible
        start = box.from_world(x0) if x0 is not None else 0.5 * (box.lo + box.hi)
        sol, used = _polish(box, start, box.nfev + spent, limit, polish_nfev)
        spent += used
        polished += used > 0
        found = [sol]
    stops = [f"{run.regime} {run.popsize}: {run.stop}" for run in runs]
    extras = {"polished": polished > 0, "polishes": polished, "generations": generations, "cma_runs": stops}
    return PathSolverOutput(found, nfev=box.nfev + spent, starts=len(stops), extras=extras)


def solve_dual_annealing(
    w,
    *,
    timing,
    frame,
    delta,
    rng,
    budget,
    x0,
    n_solutions=1,
    maxiter: int = 1000,
    max_evals: int = _DEFAULT_EVALS,
    polish_nfev: int = 2000,
    no_local_search: bool = False,
    initial_temp: float = 5230.0,
    restart_temp_ratio: float = 2e-5,
    visit: float = 2.62,
    accept: float = -5.0,
) -> PathSolverOutput:
    """scipy's dual annealing over the search box (one design per scorer call, scipy's own L-BFGS-B local
    search with finite differences unless ``no_local_search``), then ``lm`` from its best point.

    ``budget``: every evaluation, search and polish (a tenth, at most ``polish_nfev``, is kept for the
    polish; the search is stopped exactly at its share, scipy's ``maxfun`` being a soft limit); without one
    the search stops at ``max_evals``. ``x0`` (a design) is mapped into the box as the first point.
    The other options are scipy's."""
    from scipy.optimize import dual_annealing

    limit, reserve, search_cap = _limits(budget, polish_nfev, max_evals)
    cap = int(min(limit - reserve, search_cap))
    box = SearchBox(w, timing, frame, delta, cap=cap)
    gen = np.random.default_rng(rng)

    def objective(zt: np.ndarray) -> float:
        return float(box.score(zt[None])[0])

    message = "budget"
    if cap >= 1:
        try:
            res = dual_annealing(
                objective, list(zip(box.lo, box.hi, strict=True)), maxiter=maxiter, maxfun=cap,
                initial_temp=initial_temp, restart_temp_ratio=restart_temp_ratio, visit=visit, accept=accept,
                no_local_search=no_local_search, rng=gen, x0=None if x0 is None else box.from_world(x0),
            )  # fmt: skip
            message = res.message[0] if isinstance(res.message, list) else str(res.message)
        except BudgetExhausted:
            message = f"search stopped at its share of the budget ({cap} evaluations)"
    best = box.best if box.best is not None else (box.from_world(x0) if x0 is not None else 0.5 * (box.lo + box.hi))
    sol, used = _polish(box, best, box.nfev, limit, polish_nfev)
    return PathSolverOutput([sol], nfev=box.nfev + used, starts=1, extras={"polished": used > 0, "annealing": message})


__all__ = [
    "SearchBox",
    "random_start",
    "solve_cma",
    "solve_de",
    "solve_dual_annealing",
    "solve_multistart_lm",
]
