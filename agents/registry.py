"""One registry of synthesis methods and the ``synthesize()`` front door (like ``scipy.optimize.minimize``)."""

from __future__ import annotations

import functools
import inspect
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ocon_env import mechanisms as _mechanisms

from . import (
    analytic,
    atlas,
    family_local,
    family_prior,
    family_search,
    goldberg_analytic,
    local,
    motion_methods,
    motion_prior,
    motion_search,
    path_atlas,
    path_local,
    path_prior,
    path_search,
    prior,
    sb3_path,
    search,
)
from .family_problem import ShapeProblem, make_shape_problem
from .output import FALLBACK_NOTE, SolverOutput, fallback
from .problem import TWO_PI, Problem, make_problem
from .result import SUCCESS_FIT, SynthesisResult

DEFAULT_FIT_TOL = SUCCESS_FIT
"""``synthesize``'s default success threshold: a fit <= this (:data:`agents.result.SUCCESS_FIT`)."""


TASKS = ("bennett", "path", "motion")
"""The problems a method can serve: "bennett" (``synthesize``: waypoints of a Bennett 4R joint-3 point),
"path" (``synthesize_path``: a coupler point through points in the user's frame, DESIGN.md section 8) and
"motion" (``synthesize_motion``: a link through poses of a rigid body, DESIGN.md section 12)."""
PATH_PREFIX = "path:"
"""Registry names of path methods carry this prefix (``synthesize_path(method="lm")`` runs ``path:lm``), so
the two tasks can share short names."""
MOTION_PREFIX = "motion:"
"""Registry names of motion methods carry this prefix (``synthesize_motion(method="lm")`` runs ``motion:lm``);
a motion solver is ``solve(poses (N, 4, 4), *, rng, budget, **options) -> agents.motion_methods.MotionOutput``."""
FAMILIES = ("exact", "learned prior", "amortized", "RL", "search")
"""The report's method families, in table order (the bench adds "reference" for its reference rows)."""
_FAMILY_OF_KIND = {
    "exact": "exact",
    "search": "search",
    "local": "search",
    "amortized": "amortized",
    "prior": "learned prior",
}


@dataclass(frozen=True)
class Method:
    """Every fact about one synthesis method; the bench, the report, the CLI and the tests read these.

    Attributes:
        name: the registry name (``synthesize(method=name)``).
        solve: ``solve(problem, *, rng, budget, x0, **options) -> SolverOutput``.
        kind: "exact" | "search" | "local" | "amortized" | "prior" (how it works).
        summary: one line for listings.
        needs: "oconnet" | "sb3" | "path-prior" | "sb3-path" | "motion-prior" when it depends on an optional
            trained artefact, else None.
        family: the report's family (default: from ``kind``; the SB3 policies are "RL").
        vectorized: one call solves a whole batch at array speed (the bench runs it once on all problems).
        slow: a global search (about 0.1-2 s per problem): the bench runs it on fewer problems.
        display: its row position within its family in the report's tables.
        tasks: the problems it serves (``TASKS``).
        others: the paper's task on families other than Bennett: (mechanism name, solver) pairs, each
            solver ``solve(shape_problem, *, rng, budget, x0, **options) -> SolverOutput`` proposing raw
            shapes (``agents.family_problem``); :attr:`mechanisms` lists the families it serves.
    """

    name: str
    solve: Callable
    kind: str
    summary: str
    needs: str | None = None
    family: str = ""
    vectorized: bool = False
    slow: bool = False
    display: int = 0
    tasks: tuple[str, ...] = ("bennett",)
    others: tuple[tuple[str, Callable], ...] = ()

    def __post_init__(self):
        if not self.family:
            object.__setattr__(self, "family", _FAMILY_OF_KIND[self.kind])
        if self.family not in FAMILIES:
            raise ValueError(f"method {self.name!r}: unknown family {self.family!r}")
        if self.vectorized and self.slow:
            raise ValueError(f"method {self.name!r}: a vectorized method is not a slow global search")
        if not set(self.tasks) <= set(TASKS):
            raise ValueError(f"method {self.name!r}: unknown task(s) {sorted(set(self.tasks) - set(TASKS))}")

    @property
    def mechanisms(self) -> tuple[str, ...]:
        """The families whose paper task this method serves ("bennett" first where it does)."""
        return (("bennett",) if "bennett" in self.tasks else ()) + tuple(name for name, _ in self.others)

    def solver(self, mechanism: str = "bennett") -> Callable:
        """The solver of the paper's task on family ``mechanism`` (:attr:`solve` for Bennett)."""
        if mechanism == "bennett":
            return self.solve
        return dict(self.others)[mechanism]

    @property
    def tier(self) -> str:
        """The bench's cost tier: "fast" (vectorized), "medium" (one call per problem) or "slow" (global search)."""
        return "fast" if self.vectorized else "slow" if self.slow else "medium"


def _family_sb3(algo: str) -> Callable:
    """The solver of ``sb3_<algo>`` on another family: ``agents.sb3_agents.solve_family`` (stable-baselines3
    and torch are imported on the first call), or :class:`agents.MethodUnavailable` without its policy file."""

    def solve(problem: ShapeProblem, *, rng=None, budget=None, x0=None, deterministic: bool = True) -> SolverOutput:
        mech = problem.mechanism.name
        if not _sb3_available(algo, mech):
            raise prior.MethodUnavailable(f"method 'sb3_{algo}': no shipped {algo.upper()} policy for {mech!r}")
        from . import sb3_agents

        return sb3_agents.solve_family(algo, problem, rng=rng, budget=budget, x0=x0, deterministic=deterministic)

    solve.__name__ = solve.__qualname__ = f"solve_sb3_{algo}_family"
    solve.__doc__ = f"The shipped SB3 {algo.upper()} one-shot policy of the family (agents.sb3_agents.solve_family)."
    return solve


_V = dict(vectorized=True)
_SLOW = dict(slow=True)
_G = "goldberg5r"
_BRICARD = ("bricard-line", "bricard-plane")


def _bricard(solver: Callable) -> tuple[tuple[str, Callable], ...]:
    """The same family solver on both Bricard kinds (the shape, scorer and engines are the family's)."""
    return tuple((name, solver) for name in _BRICARD)


NOT_APPLICABLE = {
    **{("analytic", b): "it inverts a closed form, and Bricard 6R has none (DESIGN.md section 11: its motion "
       "is traced by continuation)" for b in _BRICARD},
    **{(f"sb3_{a}", b): "no SB3 policy is trained on Bricard-v0 (only Bennett's and Goldberg's are shipped)"
       for a in ("sac", "ppo") for b in _BRICARD},
}  # fmt: skip
"""Why a method of the paper's task does not serve a family: (method, mechanism) -> the reason, named in
the error that ``get_method`` raises."""
_M = [
    Method("analytic", analytic.solve, "exact", "closed-form circle fit (DESIGN.md section 2), batched", **_V, display=0,
           others=((_G, goldberg_analytic.solve),)),
    Method("de", search.solve_de, "search", "scipy differential_evolution, vectorized population scoring", **_SLOW, display=11,
           others=((_G, family_search.solve_de), *_bricard(family_search.solve_de))),
    Method("dual_annealing", search.solve_dual_annealing, "search", "scipy dual_annealing", **_SLOW, display=12),
    Method("basinhopping", search.solve_basinhopping, "search", "scipy basinhopping with L-BFGS-B", **_SLOW, display=13),
    Method("shgo", search.solve_shgo, "search", "scipy shgo (Sobol sampling)", **_SLOW, display=14),
    Method("direct", search.solve_direct, "search", "scipy direct (DIRECT-L)", **_SLOW, display=15),
    Method("multistart_lm", search.solve_multistart_lm, "search", "random restarts of the batched LM", **_V, display=16,
           others=((_G, family_search.solve_multistart_lm), *_bricard(family_search.solve_multistart_lm))),
    Method("nelder_mead", search.solve_nelder_mead, "search", "scipy Nelder-Mead from x0 (or a random start)", display=17),
    Method("lm", local.solve_lm, "local", "scipy least_squares from x0, analytic Jacobian", display=18),
    Method("lm_batch", local.solve_lm_batch, "local", "vectorized Levenberg-Marquardt over many problems", **_V, display=19,
           others=((_G, family_local.solve_lm_batch), *_bricard(family_local.solve_lm_batch))),
    Method("oconnet", prior.solve_oconnet, "amortized", "one forward pass of the pretrained O-ConNet", "oconnet", **_V, display=6,
           others=((_G, family_prior.solve_oconnet), *_bricard(family_prior.solve_oconnet))),
    Method("atlas", atlas.solve_atlas, "amortized", "nearest training mechanism (KD-tree, standardized features)", **_V, display=7),
    Method("atlas_cvx", atlas.solve_atlas_cvx, "amortized", "cvxpy simplex combination of the k nearest entries", display=8),
    Method("sb3_sac", prior.solve_sb3_sac, "amortized", "shipped SB3 SAC one-shot policy", "sb3", family="RL", **_V, display=9,
           others=((_G, _family_sb3("sac")),)),
    Method("sb3_ppo", prior.solve_sb3_ppo, "amortized", "shipped SB3 PPO one-shot policy", "sb3", family="RL", **_V, display=10,
           others=((_G, _family_sb3("ppo")),)),
    Method("oconnet+lm", prior.then_local(prior.solve_oconnet_prior), "prior", "O-ConNet prior, then LM", "oconnet", **_V, display=1,
           others=((_G, family_prior.solve_oconnet_lm), *_bricard(family_prior.solve_oconnet_lm))),
    Method("atlas+lm", prior.then_local(atlas.solve_atlas), "prior", "atlas prior, then LM", **_V, display=2),
    Method("oconnet+de", prior.then_de(prior.solve_oconnet_prior), "prior", "O-ConNet prior, then DE around it", "oconnet", **_SLOW, display=4),
    Method("atlas+de", prior.then_de(atlas.solve_atlas), "prior", "atlas prior, then DE around it", **_SLOW, display=5),
    Method("sb3_sac+lm", prior.then_local(prior.solve_sb3_sac), "prior", "SB3 SAC prior, then LM", "sb3", **_V, display=3),
    Method("cma", search.solve_cma, "search", "CMA-ES (pycma, IPOP restarts), vectorized population scoring, L-BFGS-B polish", **_SLOW, display=20,
           others=((_G, family_search.solve_cma), *_bricard(family_search.solve_cma))),
    Method("path:lm", path_local.solve_lm, "local", "LM from x0 in Gate-1-safe coordinates, phases projected out", tasks=("path",), display=0),
    Method("path:multistart_lm", path_search.solve_multistart_lm, "search", "LM from random starts until n_solutions distinct solutions", tasks=("path",), display=1),
    Method("path:de", path_search.solve_de, "search", "scipy DE on the batched scorer (canonical frame), then LM polish", tasks=("path",), display=2),
    Method("path:cma", path_search.solve_cma, "search", "CMA-ES (pycma, IPOP) on the batched scorer (canonical frame), LM polish per restart", tasks=("path",), display=3),
    Method("path:dual_annealing", path_search.solve_dual_annealing, "search", "scipy dual_annealing (canonical frame), then LM polish", tasks=("path",), display=4),
    Method("path:lm_batch", path_local.solve_lm_batch, "local", "vectorized LM over many problems and starts at once", tasks=("path",), vectorized=True, display=5),
    Method("path:oconnet", path_prior.solve_oconnet, "amortized", "one forward pass of the path prior: K designs ranked by fit", "path-prior", tasks=("path",), display=6),
    Method("path:oconnet+lm", path_prior.solve_oconnet_lm, "prior", "path prior's K designs, then vectorized LM with successive halving", "path-prior", tasks=("path",), vectorized=True, display=7),
    Method("path:atlas", path_atlas.solve_atlas, "amortized", "nearest of 1 M generated designs by the path prior's set embedding", "path-prior", tasks=("path",), vectorized=True, display=11),
    Method("path:atlas+lm", path_atlas.solve_atlas_lm, "prior", "path atlas's nearest designs, then vectorized LM with successive halving", "path-prior", tasks=("path",), vectorized=True, display=12),
    Method("path:oconnet+atlas+lm", path_atlas.solve_oconnet_atlas_lm, "prior", "path prior's designs and the atlas's nearest together, then vectorized LM", "path-prior", tasks=("path",), vectorized=True, display=13),
    Method("path:oconnet+cma", path_prior.solve_oconnet_cma, "prior", "CMA-ES started at the path prior's best design, LM polish", "path-prior", tasks=("path",), slow=True, display=10),
    Method("path:sb3", sb3_path.solve_sb3, "amortized", "shipped SAC one-shot policy on BennettPath-v0", "sb3-path", family="RL", tasks=("path",), display=8),
    Method("path:sb3+lm", sb3_path.solve_sb3_lm, "prior", "SAC path policy's design, then LM", "sb3-path", tasks=("path",), display=9),
    Method("motion:analytic", motion_methods.solve_analytic, "exact", "3 Bennett poses: quadratic motion interpolation, two factorizations", tasks=("motion",), display=0),
    Method("motion:lm", motion_methods.solve_lm, "local", "LM from the analytic designs of pose triples and random starts", tasks=("motion",), display=1),
    Method("motion:multistart_lm", motion_search.solve_multistart_lm, "search", "LM from random starts in batched blocks until solved", tasks=("motion",), display=2),
    Method("motion:de", motion_search.solve_de, "search", "scipy DE on the profiled pose fit (normalized box), then LM", tasks=("motion",), slow=True, display=3),
    Method("motion:oconnet+lm", motion_prior.solve_oconnet_lm, "prior", "motion prior's K designs (set encoder over the poses), then the motion LM", "motion-prior", tasks=("motion",), display=0),
    Method("motion:cma", motion_search.solve_cma, "search", "CMA-ES (pycma, BIPOP) on the profiled pose fit, LM per restart", tasks=("motion",), slow=True, display=4),
]  # fmt: skip
REGISTRY: dict[str, Method] = {m.name: m for m in _M}


def _sb3_available(algo: str, mechanism: str = "bennett") -> bool:
    try:
        from . import sb3_agents
    except ImportError:
        return False
    check = getattr(sb3_agents, "available", None)
    if mechanism != "bennett":
        return bool(check(algo, "one-shot", mechanism)) if callable(check) else False
    return bool(check(algo)) if callable(check) else hasattr(sb3_agents, "propose")


def _sb3_algo(name: str) -> str:
    return "ppo" if name.startswith("sb3_ppo") else "sac"


def methods(available: bool = False, task: str | None = "bennett", mechanism: str = "bennett") -> list[str]:
    """The registered method names of ``task`` (registry order; default the paper's task, ``synthesize``'s;
    None: every task); with ``available=True`` only those whose trained artefacts exist. ``mechanism``:
    the family of the paper's task (another family than Bennett: its methods, ``Method.mechanisms``)."""
    if task is not None and task not in TASKS:
        raise ValueError(f"unknown task {task!r}; valid tasks: {', '.join(TASKS)}")
    mechanism = _mechanism_name(mechanism)
    if mechanism != "bennett":
        if task != "bennett":
            raise ValueError(f"mechanism {mechanism!r} is served by the paper's task only (task='bennett')")
        names = [n for n, m in REGISTRY.items() if mechanism in m.mechanisms]
        if available:
            names = [n for n in names if REGISTRY[n].needs != "oconnet" or family_prior.prior_available(mechanism)]
            names = [n for n in names if REGISTRY[n].needs != "sb3" or _sb3_available(_sb3_algo(n), mechanism)]
        return names
    names = [n for n, m in REGISTRY.items() if task is None or task in m.tasks]
    if not available:
        return names
    keep = []
    for n in names:
        need = REGISTRY[n].needs
        if need == "oconnet" and not prior.oconnet_available():
            continue
        if need == "sb3" and not _sb3_available(_sb3_algo(n)):
            continue
        if need == "path-prior" and not path_prior.path_prior_available():
            continue
        if need == "sb3-path" and not sb3_path.available():
            continue
        if need == "motion-prior" and not motion_prior.available():
            continue
        keep.append(n)
    return keep


def base_name(name: str) -> str:
    """The registry name behind a bench row name: ``oconnet@CHECKPOINT`` (another shipped checkpoint)
    and ``sb3_ppo[refine]`` (the method with options) run ``oconnet`` and ``sb3_ppo``."""
    return name.partition("@")[0].partition("[")[0]


def display_key(name: str) -> tuple[int, int]:
    """Sort key of a (bench row) name in the report: its family's position, then its row within it;
    names the registry does not know (reference rows) come after every method."""
    m = REGISTRY.get(base_name(name))
    if m is None:
        return (len(FAMILIES), len(REGISTRY))
    return (FAMILIES.index(m.family), m.display)


def _mechanism_name(mechanism) -> str:
    """A family's registered name (a :class:`~ocon_env.mechanisms.Mechanism` or its name); ``ValueError``
    listing the names otherwise."""
    return _mechanisms.get(mechanism).name


def get_method(name, task: str = "bennett", mechanism: str = "bennett") -> Method:
    """The registry entry of a ``task``'s method; an unknown name lists that task's valid ones, and a method
    that does not serve family ``mechanism`` lists the methods that do."""
    mechanism = _mechanism_name(mechanism)
    m = REGISTRY.get(name) if isinstance(name, str) else None
    if mechanism != "bennett":
        if m is None or mechanism not in m.mechanisms:
            valid = methods(task="bennett", mechanism=mechanism)
            what = "unknown method" if m is None else "method"
            why = NOT_APPLICABLE.get((name, mechanism))
            because = f" ({why})" if why else ""
            raise ValueError(
                f"{what} {name!r} does not apply to {mechanism!r}{because}; methods that do: {', '.join(valid)}"
            )
        return m
    if m is None or task not in m.tasks:
        valid = [n.removeprefix(PATH_PREFIX) for n in methods(task=task)]
        raise ValueError(f"unknown method {name!r}; valid methods: {', '.join(valid)}")
    return m


@functools.lru_cache(maxsize=64)
def _params(fn) -> dict:
    return dict(inspect.signature(fn).parameters)


def check_options(m: Method, options: dict, mechanism: str = "bennett") -> None:
    """``ValueError`` unless every one of ``options`` is a keyword-only parameter of ``m``'s solver for family
    ``mechanism`` (other than the front door's own rng, budget, x0, a0, alpha0); a solver taking
    ``**options`` checks them itself."""
    if not options:
        return
    params = _params(m.solver(mechanism))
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
    mechanism: str = "bennett",
    **options,
) -> SynthesisResult:
    """Find linkage parameters whose tracked point passes through ``waypoints`` (Bennett: joint 3).

    Args:
        waypoints: (N, 7) features (positions, velocities, speed ratios) in the dataset's normalized
            frame, or (N, 6) / (N, 3); (B, N, k) for a batch of B problems (array fields).
        method: a name from ``methods()``; an unknown name raises ``ValueError`` listing them.
        rng: Generator, int or None, for the stochastic methods.
        budget: maximum FK evaluations per problem (None: the method's default limits).
        x0: starting point, raw (a12, alpha12) of shape (2,) or (B, 2), for the methods that take one
            (another family: a raw shape (k,) or (B, k) of its shape space).
        c99: the frame's stage-2 divisor (default: the default dataset's; another family: its default
            dataset's, ``ocon_env.family_data.default(mechanism).c99``).
        phase: "fixed" (the waypoints' driving angles are known: ``theta``, default the paper's
            ``ocon_env.features.waypoint_angles(N)``) or "free" (unknown; fit to the whole cycle).
        theta: driving angles (N,) or (B, N) for ``phase="fixed"``.
        fit_tol: ``success`` requires the returned mechanism's waypoint fit <= fit_tol.
        mechanism: the family (``ocon_env.mechanisms.names()``; default "bennett", whose code path and
            results are the paper's). Another family: the methods of ``methods(mechanism=...)``, proposals
            raw shapes (``result.x``), scored by ``ocon_env.protocol.Protocol(mechanism, c99)``, fixed
            phase only; the family's tracked point is its ``protocol_point`` (Goldberg: the joint on axis 4).
        **options: per-method options (see each method's docstring, ``agents.describe(name)``).

    Returns:
        SynthesisResult; ``fit`` is recomputed from the returned parameters by the shared scorer; ``x`` is
        the raw shape and ``mechanism`` the family.

    Raises:
        ValueError: bad waypoints, shapes, x0, budget, options or method name.
    """
    t0 = time.perf_counter()
    mechanism = _mechanism_name(mechanism)
    if mechanism != "bennett":
        return _synthesize_shape(method, waypoints, mechanism, rng, budget, x0, c99, phase, theta, fit_tol, options, t0)
    m, problem, fit_tol = _validate(method, waypoints, rng, budget, c99, phase, theta, fit_tol, options)
    raw = _run(m, problem, rng=rng, budget=budget, x0=x0, options=options)
    res = _finalize(m, problem, raw, fit_tol)
    res.wall_time = time.perf_counter() - t0
    return res


def _synthesize_shape(method, waypoints, mechanism, rng, budget, x0, c99, phase, theta, fit_tol, options, t0):
    """``synthesize`` for a family other than Bennett: the same checks, run and one-place result."""
    m = get_method(method, mechanism=mechanism)
    problem = make_shape_problem(waypoints, mechanism, c99=c99, phase=phase, theta=theta)
    fit_tol = _check_run(m, budget, fit_tol, rng, options, mechanism)
    raw = _run(m, problem, rng=rng, budget=budget, x0=x0, options=options, solve=m.solver(mechanism))
    res = _finalize_shapes(m, problem, raw, fit_tol)
    res.wall_time = time.perf_counter() - t0
    return res


def _validate(method, waypoints, rng, budget, c99, phase, theta, fit_tol, options) -> tuple[Method, Problem, float]:
    """``synthesize``'s arguments checked before any solver runs: (method entry, problem, fit_tol as a float)."""
    m = get_method(method)
    problem = make_problem(waypoints, c99=c99, phase=phase, theta=theta)
    fit_tol = _check_run(m, budget, fit_tol, rng, options)
    return m, problem, fit_tol


def _check_run(m: Method, budget, fit_tol, rng, options, mechanism: str = "bennett") -> float:
    """The budget, fit_tol (returned as a float), options and rng of a call, checked in that order."""
    if budget is not None and (isinstance(budget, bool) or not isinstance(budget, (int, np.integer)) or budget < 0):
        raise ValueError(f"budget must be a non-negative integer (FK evaluations) or None, got {budget!r}")
    try:
        fit_tol = float(fit_tol)
    except (TypeError, ValueError):
        raise ValueError(f"fit_tol must be a number, got {fit_tol!r}") from None
    if not fit_tol >= 0:
        raise ValueError(f"fit_tol must be >= 0, got {fit_tol}")
    check_options(m, options, mechanism)
    if rng is not None:
        try:
            np.random.default_rng(rng)
        except (TypeError, ValueError):
            raise ValueError(f"rng must be a numpy Generator, an int or None, got {rng!r}") from None
    return fit_tol


def _run(m: Method, problem, *, rng, budget, x0, options: dict, solve=None) -> SolverOutput:
    """The solver's output (``solve``, default ``m.solve``); a numerical failure becomes a failed output
    (the fallback), not an exception.

    Raises:
        MethodUnavailable: the method's optional artefact or package is missing.
        ValueError: an option the solver does not take.
    """
    failure = None
    with np.errstate(all="ignore"):
        try:
            return (m.solve if solve is None else solve)(problem, rng=rng, budget=budget, x0=x0, **options)
        except prior.MethodUnavailable:
            raise
        except ImportError as exc:
            raise prior.MethodUnavailable(f"method {m.name!r} cannot run: {exc}") from None
        except TypeError as exc:
            if "unexpected keyword argument" in str(exc):
                raise ValueError(f"method {m.name!r}: {exc}") from None
            failure = exc
        except (np.linalg.LinAlgError, ArithmeticError, RuntimeError, IndexError) as exc:
            failure = exc
    msg = f"{m.name} failed: {type(failure).__name__}: {failure}"
    if isinstance(problem, ShapeProblem):
        out = SolverOutput.failed(problem.size, problem.c99, msg)
        out.a12n = out.alpha12 = None
        out.x = np.full((problem.size, problem.k), np.nan)  # replaced by the fallback shape
        return out
    return SolverOutput.failed(problem.size, problem.c99, msg)


def _finalize(m: Method, problem: Problem, raw: SolverOutput, fit_tol: float) -> SynthesisResult:
    """The result built in one place: non-finite parameters replaced by the fallback, the fit recomputed by the
    shared scorer, success and a message per problem (a single problem unbatched; ``wall_time`` left at 0)."""
    from ocon_env.scoring import a12_to_raw

    B = problem.size
    with np.errstate(all="ignore"):
        a12n = np.asarray(raw.a12n, dtype=np.float64).reshape(B)
        alpha12 = np.asarray(raw.alpha12, dtype=np.float64).reshape(B)
        finite = np.isfinite(a12n) & np.isfinite(alpha12) & (a12n > 0)
        a12n, alpha12 = fallback(a12n, np.mod(alpha12, TWO_PI), finite, problem.c99)
        fit, feasible = problem.fit(a12n, alpha12)
    success, messages, extras = _verdicts(raw, fit, feasible, finite, fit_tol, FALLBACK_NOTE, "infeasible (Gate 1)")
    a12 = a12_to_raw(a12n, problem.c99)
    res = SynthesisResult(
        a12=a12,
        alpha12=alpha12,
        a12n=a12n,
        fit=fit,
        success=success,
        message=messages,
        nfev=np.asarray(raw.nfev).reshape(B).astype(int),
        nit=np.asarray(raw.nit).reshape(B).astype(int),
        wall_time=0.0,
        method=m.name,
        extras=extras,
        x=np.stack([a12, alpha12], -1),
    )
    return res if problem.batched else res[0]


SHAPE_FALLBACK_NOTE = "non-finite shape replaced by the family's anchor shape"


def _verdicts(raw: SolverOutput, fit, feasible, finite, fit_tol: float, fallback: str, infeasible: str):
    """(success, one message per problem, extras) of a batch of B results, for both finalizers: the solver's
    message plus why a problem is not solved (its fallback, infeasibility or the fit above fit_tol)."""
    B = fit.shape[0]
    success = feasible & finite & (fit <= fit_tol)
    messages = []
    for i in range(B):
        msg = str(raw.messages[i]) or "done"
        if not finite[i]:
            msg = f"{msg}; {fallback}"
        elif not feasible[i]:
            msg = f"{msg}; the proposal is {infeasible}"
        elif fit[i] > fit_tol:
            msg = f"{msg}; fit {fit[i]:.3g} > fit_tol {fit_tol:g}"
        messages.append(msg)
    extras = dict(raw.extras or {})
    extras["feasible"] = feasible
    extras["converged"] = np.asarray(raw.converged, bool).reshape(B)
    return success, messages, extras


def _finalize_shapes(m: Method, problem: ShapeProblem, raw: SolverOutput, fit_tol: float) -> SynthesisResult:
    """A family's result built in one place: angles wrapped, non-finite shapes replaced by the protocol's
    anchor (one feasible shape), the fit recomputed by the shared protocol, success and a message each."""
    B, k = problem.size, problem.k
    space = problem.mechanism.shape_space
    with np.errstate(all="ignore"):
        x = np.asarray(raw.x, dtype=np.float64).reshape(B, k)
        finite = np.all(np.isfinite(x), -1)
        x = np.where(finite[:, None], x, problem.protocol._anchor)
        x = np.where(np.asarray(space.is_angle), np.mod(x, TWO_PI), x)
        fit, feasible = problem.fit(x)
    why = f"not a feasible {problem.mechanism.name} shape"
    success, messages, extras = _verdicts(raw, fit, feasible, finite, fit_tol, SHAPE_FALLBACK_NOTE, why)
    res = SynthesisResult(
        a12=None, alpha12=None, a12n=None, fit=fit, success=success, message=messages,
        nfev=np.asarray(raw.nfev).reshape(B).astype(int), nit=np.asarray(raw.nit).reshape(B).astype(int),
        wall_time=0.0, method=m.name, extras=extras, x=x, mechanism=problem.mechanism.name,
    )  # fmt: skip
    return res if problem.batched else res[0]


def describe(name: str, mechanism: str = "bennett") -> str:
    """The one-line summary and the options docstring of a method (its solver for family ``mechanism``); the
    name's prefix picks the task (``path:``, ``motion:``; none: the paper's task)."""
    task = "path" if name.startswith(PATH_PREFIX) else "motion" if name.startswith(MOTION_PREFIX) else "bennett"
    m = get_method(name, task=task, mechanism=mechanism)
    return f"{m.name} ({m.kind}): {m.summary}\n\n{inspect.getdoc(m.solver(_mechanism_name(mechanism))) or ''}"
