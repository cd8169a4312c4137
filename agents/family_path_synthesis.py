"""Path synthesis for a family other than Bennett: ``agents.synthesize_path(W, method=..., mechanism=...)``.

A point fixed on a moving link (``link``, default the family's ``coupler_link``) must pass through N
waypoints in the user's frame and units; shape, scale, point, base pose and every waypoint's input angle
are unknown (the world + free problem). The ground is the family's link ``ground`` (default n, its last;
frame 0 = frame n): the loop is relabeled so that it is last (``ocon_env.placed.reground``) and ``link``
counts from it (link k is the family's link ground + k mod n). Methods:

* ``multistart_lm``: random candidates of the family (``agents.family_path_starts``), each placed on the
  waypoints by its principal frame in its best sign flip, refined by LM (``agents.family_path_lm``) in
  rounds of ``batch`` rows until ``n_solutions`` distinct designs are solved or ``starts`` are used (a row
  stops when its fit stops halving; if no round solves it, the best few rows are polished by a long LM);
* ``atlas+lm``: a table of ``atlas_size`` sampled candidates with their pose-free descriptors (the curve in
  its own canonical frame), built once per (family, link, size, seed) and kept in memory; a query ranks
  every entry x flip by the waypoints' RMS distance to its curve samples and refines the best by LM, in
  rounds, as above.

Both solve in the waypoints' canonical frame and map back; every returned solution is re-scored by the
family's independent nearest-point scorer (``ocon_env.family_path.fit``, free timing), and two are one
when their curves coincide (symmetric Hausdorff <= ``SAME_CURVE`` x rho). Only ``timing="free"`` and
``frame="world"`` are served (ValueError otherwise).

Degrees of freedom (measured by :func:`jacobian_rank`, ``benchmarks/family_path_bench.py``): for a point
on link 3 or 4 of the Goldberg 5R the solution set is never finite: alpha moves only frame 0 against Bennett
B's links (theta_3 .. theta_5 and the motion of links 3, 4 against the ground depend on beta, gamma and the
input alone), so (alpha, base pose) has a one-parameter gauge with the same curve; likewise gamma for a
point on links 1, 2. Modulo it, the count is 12 + N unknowns against 3N equations. Another ground has its own
gauge (measured, ``agents.family_path_lm.measured_gauge``: with link 1 as the ground, beta for a point on link 3;
link 3 as the ground, none for link 3). Bricard (k = 8 line, 7 plane): k + 10 + N unknowns against 3N equations,
measured nullity 2 (line) / 1 (plane) at N = 8 and 0 from N = 9 (line: 27 against 27; plane: 26 against 27):
finitely many solutions from N = 9.

A traced family (Bricard) solves with every waypoint's configuration unknown and the loop closure among the
residuals (``agents.family_path_lm.ClosureResiduals``: no continuation inside LM), its starts' shapes drawn from
the family's dataset (``agents.family_path_starts.shape_pool``); a converged row's shape is then traced once by
the family's scorer, which accepts it only where the input turns fully and the traced branch passes through
every waypoint (so an LM solution on another assembly branch is not counted).
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass

import numpy as np

from ocon_env import family_path as FP
from ocon_env import mechanisms
from ocon_env import path as P
from ocon_env.mechanisms.base import chain_frames
from ocon_env.placed import PlacedLinkage, reground, unground

from . import family_path_lm as L
from . import family_path_starts as S
from . import lm_engine as E
from .result import SUCCESS_FIT, PathResult, PathSolution

METHODS = ("multistart_lm", "atlas+lm")
SAME_CURVE = 1e-6  # two solutions are one when their curves' symmetric Hausdorff distance is <= this x rho
_HAUSDORFF_SAMPLES = 256
_OPTIONS = {"starts", "batch", "max_nfev", "atlas_size", "atlas_seed", "link", "ground", "progress", "polish",
            "polish_nfev"}  # fmt: skip
_TWO_PI = 2.0 * math.pi
STALL_WINDOW = 30
DEFAULT_STARTS = {"multistart_lm": 256, "atlas+lm": 256}
"""Starts refined at most by default. 512 for multistart_lm solved the same 45 of 50 generated N = 7 problems and
48 of 50 at N = 8 (benchmarks/family_path_bench.py) for 1.6x the evaluations, so 256 stays."""
_SCREEN = 1024  # atlas+lm: placements aligned by ICP before the best ``starts`` are refined


class FamilyPathResult(PathResult):
    """A :class:`PathResult` whose design is a :class:`~ocon_env.placed.PlacedLinkage` (its repr names the
    family's shape; ``PathResult``'s reads Bennett's a12)."""

    def __repr__(self) -> str:
        d = self.design
        shape = "none" if d is None else ", ".join(f"{k}={v:.6g}" for k, v in d.shape_dict().items())
        return (
            f"PathResult(method={self.method!r}, fit={self.fit:.3g}, success={self.success}, {shape}, "
            f"solutions={len(self.solutions)}, nfev={self.nfev}, wall_time={self.wall_time:.3g} s, "
            f"message={self.message!r})"
        )


def synthesize_family_path(
    waypoints,
    method: str = "multistart_lm",
    *,
    mechanism,
    timing: str = "free",
    frame: str = "world",
    delta=None,
    n_solutions: int = 1,
    rng=None,
    budget: int | None = None,
    x0=None,
    **options,
):
    """``agents.synthesize_path`` for a family other than Bennett (module docstring).

    Options: ``ground`` (the family's link fixed in the world, 1..n in its loop order; default n), ``link``
    (frame carrying the point, 1..n-1 counted from the ground; default the coupler link), ``starts`` (candidates
    refined at most, default :data:`DEFAULT_STARTS`), ``batch`` (LM rows per round, default 16), ``max_nfev``
    (evaluations per row, default 150), ``atlas_size`` / ``atlas_seed`` (``atlas+lm``: entries, default 8192, and their seed,
    default 0), ``polish`` / ``polish_nfev`` (when no round solved it, the best ``polish`` rows, default 4, run
    on for up to ``polish_nfev`` evaluations, default 1500, without the stall rule), ``progress`` (a tqdm bar
    over the rounds). ``budget`` caps the evaluations per problem (a round's rows
    share what is left; the engine may pass its cap by a step);
    ``x0`` a flat world design (k + 10,) tried first.
    """
    family, own_ground = unground(mechanism)
    m = reground(family, own_ground if options.get("ground") is None else options["ground"])
    if method not in METHODS:
        raise ValueError(f"unknown path method {method!r} for {m.name}; valid methods: {', '.join(METHODS)}")
    if timing != "free" or frame != "world" or delta is not None:
        raise ValueError(f"{m.name} path synthesis serves timing='free', frame='world' only, got {timing!r}, {frame!r}")
    unknown = set(options) - _OPTIONS
    if unknown:
        raise ValueError(f"unknown option(s) for {m.name} {method}: {', '.join(sorted(unknown))}")
    if int(n_solutions) < 1:
        raise ValueError(f"n_solutions must be >= 1, got {n_solutions}")
    if budget is not None and int(budget) < 1:
        raise ValueError(f"budget must be >= 1 design evaluation, got {budget}")
    link = m.coupler_link if options.get("link") is None else options["link"]
    if isinstance(link, bool) or not isinstance(link, int | np.integer) or not 1 <= int(link) < m.n_joints:
        raise ValueError(f"link must be a moving link's frame index 1..{m.n_joints - 1} for {m.name}, got {link!r}")
    w = np.asarray(waypoints, dtype=np.float64)
    problems = list(w) if w.ndim == 3 else [w]
    for wi in problems:
        _check_waypoints(wi)
    if x0 is not None:
        x0 = np.asarray(x0, dtype=np.float64)
        if x0.shape != (m.shape_space.size + 10,) or not bool(m.feasible(x0[: m.shape_space.size])):
            raise ValueError(f"x0 must be one feasible flat {m.name} design ({m.shape_space.size + 10},)")
    cfg = _Config(
        link=int(link), starts=int(options.get("starts", DEFAULT_STARTS[method])), batch=int(options.get("batch", 16)),
        max_nfev=int(options.get("max_nfev", 150)), atlas_size=int(options.get("atlas_size", 8192)),
        atlas_seed=int(options.get("atlas_seed", 0)), progress=bool(options.get("progress", False)),
        n_solutions=int(n_solutions), budget=None if budget is None else int(budget),
        polish=int(options.get("polish", 4)), polish_nfev=int(options.get("polish_nfev", 1500)),
    )  # fmt: skip
    if min(cfg.starts, cfg.batch, cfg.max_nfev, cfg.atlas_size, cfg.polish_nfev) < 1 or cfg.polish < 0:
        raise ValueError("starts, batch, max_nfev, atlas_size and polish_nfev must be >= 1, polish >= 0")
    gen = np.random.default_rng(rng)
    out = []
    for wi in problems:
        t0 = time.perf_counter()
        sols, nfev, starts = _solve(m, wi, method, cfg, gen, x0)
        out.append(_result(sols, nfev, starts, wi, time.perf_counter() - t0, method))
    return out if w.ndim == 3 else out[0]


@dataclass(frozen=True)
class _Config:
    link: int
    starts: int
    batch: int
    max_nfev: int
    atlas_size: int
    atlas_seed: int
    progress: bool
    n_solutions: int
    budget: int | None
    polish: int = 4
    polish_nfev: int = 1500


def _check_waypoints(w: np.ndarray) -> None:
    if w.ndim != 2 or w.shape[1] != 3 or not np.all(np.isfinite(w)):
        raise ValueError(f"waypoints must be a finite (N, 3) array (or (B, N, 3)), got shape {w.shape}")
    if len(w) < 3:
        raise ValueError(f"path synthesis needs at least 3 waypoints, got {len(w)}")
    if not float(P.waypoint_radius(w)) > 0.0:
        raise ValueError("waypoints must not all coincide (rho = 0)")


def _names(m) -> tuple[str, int]:
    family, ground = unground(m)
    return family.name, ground


@functools.lru_cache(maxsize=4)
def atlas(mechanism: str, ground: int, link: int, size: int, seed: int) -> tuple[np.ndarray, np.ndarray, dict]:
    """The atlas of ``atlas+lm``: ``size`` sampled (shapes, points, descriptors) (``agents.family_path_starts``)
    of the family with its link ``ground`` as the ground, drawn from ``seed`` and kept in memory (about 0.1 s
    per thousand entries; a traced family's candidates come from its shape pool, whose shapes are traced once)."""
    m = reground(mechanism, ground)
    shapes, qs = S.sample_candidates(m, np.random.default_rng(seed), size, link)
    return shapes, qs, S.descriptors(m, shapes, qs, link)


def _solve(m, w, method: str, cfg: _Config, gen, x0) -> tuple[list[PathSolution], int, int]:
    """(distinct solutions best first, evaluations, starts refined) of one problem."""
    canon = P.canonicalize(w)
    y = canon.points
    if method == "atlas+lm":
        shapes, qs, desc = atlas(*_names(m), cfg.link, cfg.atlas_size, cfg.atlas_seed)
        score, _ = S.rank(desc, y)
        # the best principal-frame placements, re-ranked after ICP (which moves them by a few tenths of rho)
        order = np.argsort(score, axis=None)[: max(cfg.starts, _SCREEN)]
        pick, flip = np.unravel_index(order, score.shape)
    else:
        shapes, qs = S.sample_candidates(m, gen, cfg.starts, cfg.link)
        desc = S.descriptors(m, shapes, qs, cfg.link)
        pick = np.repeat(np.arange(cfg.starts), 4)
        flip = np.tile(np.arange(4), cfg.starts)
    fitted = S.align(desc, y, pick, flip)
    if method == "atlas+lm":
        best = np.argsort(fitted["score"])[: cfg.starts]
    else:  # each random candidate in its best flip, in drawing order
        best = np.argmin(fitted["score"].reshape(cfg.starts, 4), axis=1) + 4 * np.arange(cfg.starts)
    rows = S.starts(m, shapes, qs, desc, pick[best], flip[best], {k: v[best] for k, v in fitted.items()})
    if x0 is not None:
        xc = FP.to_canonical(m, canon, x0)
        theta = FP.nearest_theta(m, xc[: m.shape_space.size], (y - xc[-3:]) @ P.rotation_matrix(xc[-6:-3])
                                 / math.exp(xc[m.shape_space.size]), point=xc[-9:-6], link=cfg.link)  # fmt: skip
        rows = np.concatenate([np.r_[xc, theta][None], rows])[: cfg.starts]
    kept: list[PathSolution] = []
    nfev = used = 0
    ends_z, ends_fit = [], []  # every row that stopped unsolved: the polish picks the best of them
    rounds = range(0, len(rows), cfg.batch)
    if cfg.progress:
        from tqdm import tqdm

        rounds = tqdm(rounds, desc=f"{m.name} {method}", unit="round")
    hold = L.gauge(m, cfg.link)
    for lo in rounds:
        if cfg.budget is not None and nfev >= cfg.budget:
            break
        z0 = rows[lo : lo + cfg.batch]
        cap = cfg.max_nfev if cfg.budget is None else max(1, min(cfg.max_nfev, (cfg.budget - nfev) // len(z0)))
        state = L.refine(m, y[None], z0, np.zeros(len(z0), dtype=int), link=cfg.link, max_nfev=cap,
                         stop_rules=_rules(len(z0), cfg.n_solutions, len(y)), hold=hold)  # fmt: skip
        nfev += int(state.nfev.sum())
        used += len(z0)
        kept = _collect(m, canon, state, w, cfg, kept)
        if sum(s.fit <= SUCCESS_FIT for s in kept) >= cfg.n_solutions:
            return _final(kept, cfg), nfev, used
        ends_z.append(state.z)
        ends_fit.append(np.sqrt(state.cost / len(y)))
    # polish: the rounds stop a row whose fit stops halving, and some of those crawl along a valley to a
    # solution (measured: from a 1e-4 end, about 1000 more evaluations); the best few run on without that rule
    if ends_z and cfg.polish and (cfg.budget is None or cfg.budget - nfev >= 10 * cfg.polish):
        fit = np.concatenate(ends_fit)
        order = np.argsort(np.where(np.isfinite(fit), fit, np.inf))[: cfg.polish]
        z0 = np.concatenate(ends_z)[order]
        cap = cfg.polish_nfev if cfg.budget is None else max(1, min(cfg.polish_nfev, (cfg.budget - nfev) // len(z0)))
        state = L.refine(m, y[None], z0, np.zeros(len(z0), dtype=int), link=cfg.link, max_nfev=cap,
                         stop_rules=_rules(len(z0), cfg.n_solutions, len(y))[:1], hold=hold)  # fmt: skip
        nfev += int(state.nfev.sum())
        kept = _collect(m, canon, state, w, cfg, kept)
    return _final(kept, cfg), nfev, used


def _collect(m, canon, state: E.LMState, w, cfg: _Config, kept: list[PathSolution]) -> list[PathSolution]:
    """``kept`` with a round's solved rows added (and its best rows while fewer than n_solutions are kept)."""
    fit = np.sqrt(state.cost / len(w))
    for i in np.argsort(fit):
        if np.isfinite(fit[i]) and (fit[i] <= SUCCESS_FIT or len(kept) < cfg.n_solutions):
            sol = _solution(m, canon, state.z[i], w, cfg.link)
            if sol is not None:
                kept = _add_distinct(kept, sol, w)
    return kept


def _final(kept: list[PathSolution], cfg: _Config) -> list[PathSolution]:
    """The solved ones, or (none solved) the best ``n_solutions``."""
    return kept[: max(cfg.n_solutions, 1) if not kept or kept[0].fit > SUCCESS_FIT else len(kept)]


def _rules(rows: int, count: int, n: int) -> tuple:
    """A round's stop rules: its other rows stop once ``count`` of them are solved (EnoughSolved, one group),
    and a row stops when its fit has not halved over ``STALL_WINDOW`` iterations (FitStalls: a row in a local
    minimum's basin, most of them; the evaluations go to the next round's starts). A row's fit is its
    canonical RMS residual over the n waypoints."""
    fit = lambda cost: np.sqrt(cost / n)  # noqa: E731
    return (E.EnoughSolved(np.zeros(rows, dtype=int), count, SUCCESS_FIT, fit=fit),
            E.FitStalls(fit, window=STALL_WINDOW, factor=2.0))  # fmt: skip


def _solution(m, canon, z, w, link: int) -> PathSolution | None:
    """The :class:`PathSolution` of an LM row (canonical frame) in the waypoints' frame, re-scored (None: a
    traced family's shape with no traced branch, or whose input does not turn fully: ``ocon_env.family_path.drivable``)."""
    k = m.shape_space.size
    shape = np.where(m.shape_space.is_angle, np.mod(z[:k], _TWO_PI), z[:k])  # angles to one period
    x = FP.to_world(m, canon, np.r_[shape, z[k : k + 10]])
    if L.traced(m) and not FP.drivable(m, shape):
        return None
    design = placed(m, x, link)
    res = FP.fit(m, x, w, "free", link=link)
    rho = float(P.waypoint_radius(w))
    return PathSolution(design=design, fit=float(res.fit), theta=np.asarray(res.theta, dtype=float),
                        compactness=float(design.link_lengths().max()) / rho)  # fmt: skip


def placed(mechanism, x, link: int | None = None) -> PlacedLinkage:
    """A flat world design (k + 10,) (``ocon_env.family_path``) of a family (or a relabeled loop,
    ``ocon_env.placed.reground``) as a :class:`PlacedLinkage`."""
    m = mechanisms.get(mechanism)
    family, ground = unground(m)
    shape, s, q, rot, t = FP.split_design(m, x)
    return PlacedLinkage(family.name, shape, s, q, rot, t, m.coupler_link if link is None else link, ground)


def curve_distance(a: PlacedLinkage, b: PlacedLinkage) -> float:
    """Symmetric Hausdorff distance between two placed designs' full curves (world units); inf where either
    cannot be scored against the other's points (a traced family's design that is not drivable)."""
    theta = np.linspace(0.0, _TWO_PI, _HAUSDORFF_SAMPLES, endpoint=False)
    worst = 0.0
    for one, other in ((a, b), (b, a)):
        pts = _curve_points(other, theta)
        if len(pts) == 0:
            return math.inf
        res = FP.fit(one.family, _flat(one), pts, "free", link=one.link)
        if not bool(res.feasible):
            return math.inf
        worst = max(worst, float(np.sqrt(np.max(np.sum(res.residuals**2, -1)))))
    return worst


def _curve_points(d: PlacedLinkage, theta) -> np.ndarray:
    """World points (M, 3) of d's curve at the angles where it has a configuration (a traced family's lookup
    may leave NaN joints at an angle; a D-H product of them would raise)."""
    q = d.family.joint_angles(d.shape, theta)
    q = q[np.all(np.isfinite(q), axis=-1)]
    f = chain_frames(d.family.dh(d.shape), q)[:, d.link]
    return d.scale * (f[:, :3, :3] @ d.point + f[:, :3, 3]) @ d.rotation.T + d.translation


def _flat(d: PlacedLinkage) -> np.ndarray:
    return np.r_[d.shape, math.log(d.scale), d.point, P.rotation_vector(d.rotation), d.translation]


def _add_distinct(kept: list[PathSolution], sol: PathSolution, w) -> list[PathSolution]:
    """``kept`` (distinct, best first) with ``sol`` added, or in place of the one whose curve it shares."""
    tol = SAME_CURVE * float(P.waypoint_radius(w))
    for i, k in enumerate(kept):
        if curve_distance(sol.design, k.design) <= tol:
            if sol.fit >= k.fit:
                return kept
            kept = kept[:i] + kept[i + 1 :]
            break
    return sorted([*kept, sol], key=lambda s: s.fit)


def _result(sols: list[PathSolution], nfev: int, starts: int, w, wall: float, method: str) -> FamilyPathResult:
    best = sols[0] if sols else None
    fit = math.inf if best is None else best.fit
    solved = sum(s.fit <= SUCCESS_FIT for s in sols)
    if fit <= SUCCESS_FIT:
        message = f"solved: {solved} distinct solution(s) with fit <= {SUCCESS_FIT:g} ({starts} start(s))"
    else:
        message = f"not solved: best fit {fit:.3g} after {starts} start(s) and {nfev} evaluations"
    return FamilyPathResult(
        design=None if best is None else best.design, fit=fit, success=fit <= SUCCESS_FIT,
        theta=None if best is None else best.theta, solutions=sols, nfev=int(nfev), wall_time=wall,
        message=message, method=method, timing="free", frame="world", extras={"starts": starts},
    )  # fmt: skip


def jacobian_rank(mechanism, x, theta, waypoints, link: int | None = None, rtol: float = L.RANK_RTOL) -> dict:
    """Rank and nullity of the world + free problem's Jacobian (3N x (k + 10 + N)) at design ``x`` (world,
    flat) with input angles ``theta`` (N,) against ``waypoints`` (N, 3), in the waypoints' canonical frame.

    The columns are scaled to unit norm and a singular value below ``rtol`` x the largest is zero
    (``agents.family_path_lm.RANK_RTOL``: where the measured null and genuine values fall). ``smallest`` is the
    smallest singular value counted in the rank, ``null`` the right singular vector of the smallest one (scaled
    columns). A traced family (Bricard) is measured on the Jacobian of its closure residuals
    (``agents.family_path_lm.ClosureResiduals``: (15N, k + 10 + nN), the same nullity); rank is then reported
    as unknowns - nullity of the k + 10 + N count."""
    m = mechanisms.get(mechanism)
    link = m.coupler_link if link is None else int(link)
    canon = P.canonicalize(waypoints)
    z = np.r_[FP.to_canonical(m, canon, x), np.asarray(theta, dtype=np.float64)]
    J = L.jacobian(m, canon.points, z, link)
    sv, vt = L.scaled_svd(J)
    kept = sv > rtol
    nullity = J.shape[1] - int(np.sum(kept))
    unknowns = len(z)  # k + 10 + N (a traced family's Jacobian has n joints per waypoint: the same nullity)
    return dict(rank=unknowns - nullity, unknowns=unknowns, equations=3 * len(canon.points), nullity=nullity,
                singular=sv, smallest=float(sv[kept][-1]), null=vt[-1])  # fmt: skip


__all__ = ["METHODS", "SAME_CURVE", "FamilyPathResult", "atlas", "curve_distance", "jacobian_rank", "placed",
           "synthesize_family_path"]  # fmt: skip
