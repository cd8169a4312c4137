"""The learned prior for path synthesis: ``oconnet`` (amortized), ``oconnet+lm`` and ``oconnet+cma``.

``oconnet`` is one forward pass of the shipped path prior (``ocon_net.path_prior``): K candidate designs
from the waypoints' canonical frame, ranked by their fit to the waypoints (one batched scorer call, K
design evaluations). ``oconnet+lm`` ranks them, with perturbed copies of the best two, by their fit and
refines them by the vectorized ``lm_batch`` in passes of successive halving (:data:`PASSES`: the best
starts first), a problem stopping once it holds ``n_solutions`` solved designs or a pass no longer lowers
its fit (``exhaustive=True``: every hypothesis, to the end). The prior only
chooses starting points: the refinement is the ordinary LM, and every fit is the shared scorer's. ``oconnet+cma`` starts ``path:cma`` at the
best hypothesis with a small step.
"""

from __future__ import annotations

import functools
import math
import zlib

import numpy as np

from ocon_env import path as P

from .output import PathSolverOutput
from .path_coordinates import coordinates, design_vectors
from .path_local import delta_of
from .path_refine import FLOOR, refine_passes, refine_rounds
from .path_search import solve_cma
from .path_solutions import solutions_of
from .prior import MethodUnavailable

DEFAULT_PRIOR = "path-prior"


@functools.lru_cache(maxsize=4)
def prior_model(name: str = DEFAULT_PRIOR):
    """The shipped path prior ``name`` (loaded once per process; torch imported on first use)."""
    try:
        from ocon_net import path_prior
    except ImportError as exc:
        raise MethodUnavailable(f"path method 'oconnet' needs ocon_net and torch: {exc}") from None
    try:
        return path_prior.load(name)
    except (OSError, RuntimeError, KeyError, ValueError) as exc:
        raise MethodUnavailable(f"path method 'oconnet': no path prior could be loaded ({exc})") from None


def ranked_by_fit(x: np.ndarray, ws: np.ndarray, timing: str, frame: str, delta=None):
    """Candidate designs x (B, k, 12) of B problems (waypoints ws (B, N, 3)) sorted by their fit, best first:
    (designs (B, k, 12), fits (B, k)); one batched scorer call per problem (k evaluations), and a design
    that does not score reads as inf."""
    fits = np.empty(x.shape[:2])
    for b in range(len(ws)):
        with np.errstate(all="ignore"):
            fits[b] = P.fit(x[b], ws[b], timing, frame, delta=delta_of(delta, b)).fit
    fits = np.where(np.isfinite(fits), fits, math.inf)
    order = np.argsort(fits, axis=1, kind="stable")
    return np.take_along_axis(x, order[..., None], 1), np.take_along_axis(fits, order, 1)


def ranked_starts(w: np.ndarray, timing: str, frame: str, checkpoint: str = DEFAULT_PRIOR, delta=None):
    """The prior's K designs for waypoints (N, 3), best fit first: (designs (K, 12), fits (K,)); for a
    batch (B, N, 3): (B, K, 12), (B, K), from one forward pass.

    In the base frame the waypoints are already in base units: the shape and coupler point of each
    hypothesis are kept and the pose is dropped (scale 1, no rotation, no shift)."""
    from ocon_net import path_prior

    w = np.asarray(w, dtype=np.float64)
    ws = w if w.ndim == 3 else w[None]
    x = path_prior.hypotheses(prior_model(checkpoint), ws)
    if frame == "base":
        x[..., 2], x[..., 6:] = 0.0, 0.0
    x, fits = ranked_by_fit(x, ws, timing, frame, delta)
    return (x, fits) if w.ndim == 3 else (x[0], fits[0])


def solve_oconnet(
    w, *, timing, frame, delta, rng, budget, x0, n_solutions=1, checkpoint: str = DEFAULT_PRIOR
) -> PathSolverOutput:
    """The prior alone: its K hypotheses as solutions, best first (K design evaluations)."""
    x, _ = ranked_starts(w, timing, frame, checkpoint, delta)
    sols = solutions_of(x, w, timing, frame, delta)
    return PathSolverOutput(sols, nfev=len(x), starts=0, extras={"hypotheses": len(x)})


ROUNDS = ((24, 20), (8, 200), (2, 3000))
"""Successive halving of one pass over every start: (candidates kept, LM evaluations each) per round (see
:func:`agents.path_refine.refine_rounds`). Measured on 100 held-out problems (seed 77000) after the fold
crossing of ``lm_batch``: 78 % / 83 % solved at N = 6 / 8 in 95 / 84 ms per problem batched, against
76 % / 76 % in 64 / 61 ms for ((24, 40), (2, 1500)). The refinement before :data:`PASSES` (one pass)."""
FIRST_ROUNDS = ((12, 20), (3, 300), (1, 1000))
"""The learned priors' first pass: the best-ranked starts (8 or 12) 20 evaluations each, the best 3 of
them 300 more, the best one 1,000 more (a start in the basin is solved in a median of about 150 LM
evaluations; measured on 40 held-out N = 6 problems, 12 ranked starts of ``oconnet+atlas+lm``: 33 solved
by this pass alone)."""
PASSES = ((8, FIRST_ROUNDS), (None, ROUNDS))
"""``oconnet+lm``'s passes over its starts ranked by fit (:func:`agents.path_refine.refine_passes`): the best 8
by :data:`FIRST_ROUNDS`, then, for a problem that pass left unsolved, all 24 anew by :data:`ROUNDS`
(``python -m benchmarks.path_prior_study --refinement`` measures them against ``((None, ROUNDS),)``: on 40
held-out problems, solved 85.0 % -> 85.0 % at N = 6 and 85.0 % -> 87.5 % at N = 8, median evaluations
1,324 -> 764 and 1,012 -> 484; on noisy N = 8 points, where nothing is solved, 1,576 -> 2,154: the first
pass comes on top; benchmarks/results/path-passes)."""
JITTER = (2, 8, 2.0)
"""(best hypotheses, copies of each, step scale): perturbed copies of the best hypotheses join the starts
(measured on 40 held-out N = 6 problems with the shipped prior: 70 % solved from the 8 hypotheses alone,
whatever the LM budget (8 x 2,000 evaluations: also 70 %); 75-85 % with 8-16 copies at scales 1-3)."""
_JITTER_STEP = np.array([0.3, 0.3, 0.1, 0.15, 0.15, 0.15, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1])
"""Per-coordinate std of one jitter step in the Gate-1-safe coordinates (logit a12, v, log s, q, rotation
angle (rad, applied in the world frame), translation in units of the scale) at scale 1."""


def jittered(x: np.ndarray, copies: int, scale: float, gen: np.random.Generator) -> np.ndarray:
    """``copies`` perturbed copies (B, h * copies, 12) of designs x (B, h, 12), each inside Gate 1: the
    shape moves in the Gate-1-safe coordinates on its own branch, the rotation by a small random turn."""
    base = np.repeat(x, copies, axis=1)
    z, branch = coordinates(base)
    step = _JITTER_STEP * scale
    z = z + gen.normal(size=z.shape) * step
    out = design_vectors(z, branch)
    out[..., 9:12] = base[..., 9:12] + gen.normal(size=base[..., 9:12].shape) * step[9:12] * np.exp(base[..., 2:3])
    turn = P.rotation_matrix(gen.normal(size=base[..., 6:9].shape) * step[6])
    out[..., 6:9] = P.rotation_vector(turn @ P.rotation_matrix(base[..., 6:9]))
    return out


def prior_starts(ws, timing, frame, delta, rng, jitter=JITTER, checkpoint: str = DEFAULT_PRIOR):
    """``oconnet+lm``'s starts for a batch (B, N, 3): the K hypotheses ranked by fit, then ``jitter``'s perturbed
    copies of the best of them, ranked by fit too (one batched scorer call each, k evaluations in all);
    (x (B, k, 12), fit (B, k), K)."""
    x, fit = ranked_starts(ws, timing, frame, checkpoint, delta)  # (B, K, 12), (B, K): one forward pass
    n_hyp = x.shape[1]
    if jitter:
        best, copies, scale = jitter
        seed = _seed_of(rng)
        extra = np.concatenate([
            jittered(x[b : b + 1, : int(best)], int(copies), float(scale), _problem_rng(seed, ws[b]))
            for b in range(len(ws))
        ])  # fmt: skip
        extra, extra_fit = ranked_by_fit(extra, ws, timing, frame, delta)
        x = np.concatenate([x, extra], axis=1)
        fit = np.concatenate([fit, extra_fit], axis=1)
    return x, fit, n_hyp


def solve_oconnet_lm(
    w,
    *,
    timing,
    frame,
    delta,
    rng,
    budget,
    x0,
    n_solutions=1,
    passes: tuple = PASSES,
    floor: float | None = FLOOR,
    jitter: tuple | None = JITTER,
    exhaustive: bool = False,
    max_nfev: int = 2000,
    checkpoint: str = DEFAULT_PRIOR,
    stall: tuple | None = None,
):
    """The prior's hypotheses (and ``jitter``'s perturbed copies of the best of them), all ranked by fit,
    refined by the vectorized LM in ``passes`` of successive halving, the best starts first, a problem
    ending on a noise ``floor`` (:func:`agents.path_refine.refine_passes`; ``passes=((None, ROUNDS),)``,
    ``floor=None``: every start in one pass, as before the passes); ``rng`` (default 0) seeds the copies, per
    problem (keyed by its waypoints, so a problem gets the same result alone or in a batch). ``exhaustive``:
    every hypothesis gets ``max_nfev`` evaluations and all distinct end designs are returned (the
    distinct-solutions study). Waypoints (N, 3) or a batch (B, N, 3): one forward pass and one ``lm_batch``
    call per round and pass for the batch. ``budget`` per problem counts the starts' scorings and every LM
    evaluation. ``stall`` (window, factor): a row stops once its fit falls less than
    ``factor`` over ``window`` iterations (``ocon synthesize-path``'s auto pipeline; None: never)."""
    w = np.asarray(w, dtype=np.float64)
    batch = w.ndim == 3
    ws = w if batch else w[None]
    x, fit, n_hyp = prior_starts(ws, timing, frame, delta, rng, None if exhaustive else jitter, checkpoint)
    if exhaustive:
        outs = refine_rounds(ws, x, fit, timing=timing, frame=frame, delta=delta, budget=budget, n_solutions=n_solutions,
                             rounds=(), exhaustive=True, max_nfev=max_nfev, scored=n_hyp, stall=stall)  # fmt: skip
    else:
        outs = refine_passes(ws, x, fit, passes=passes, timing=timing, frame=frame, delta=delta, budget=budget,
                             n_solutions=n_solutions, scored=x.shape[1], stall=stall, floor=floor)  # fmt: skip
    for o in outs:
        o.extras["hypotheses"] = n_hyp
    return outs if batch else outs[0]


def solve_oconnet_cma(
    w, *, timing, frame, delta, rng, budget, x0, n_solutions=1, sigma0: float = 0.05,
    checkpoint: str = DEFAULT_PRIOR, **cma_options,
) -> PathSolverOutput:  # fmt: skip
    """CMA-ES (``path:cma``, LM-polished) whose first mean is the prior's best-ranked hypothesis, with a
    small first step (``sigma0`` in box units); restarts as ``path:cma``'s. ``budget`` counts the K scorings."""
    x, _ = ranked_starts(w, timing, frame, checkpoint, delta)
    k = len(x)
    rest = None if budget is None else max(1, int(budget) - k)
    out = solve_cma(w, timing=timing, frame=frame, delta=delta, rng=rng, budget=rest, x0=x[0],
                    n_solutions=n_solutions, sigma0=sigma0, **cma_options)  # fmt: skip
    out.nfev += k
    out.extras["hypotheses"] = k
    return out


def _seed_of(rng) -> int:
    """The jitter's base seed: ``rng`` itself (an int), 0 for None (a deterministic default), or one draw
    from a Generator."""
    if rng is None:
        return 0
    if isinstance(rng, np.random.Generator):
        return int(rng.integers(2**32))
    return int(rng)


def _problem_rng(seed: int, w: np.ndarray) -> np.random.Generator:
    """One problem's generator, keyed by its waypoints: a problem draws the same copies alone or in a batch."""
    return np.random.default_rng([seed, zlib.crc32(np.ascontiguousarray(w).tobytes())])


def path_prior_available(checkpoint: str = DEFAULT_PRIOR) -> bool:
    try:
        prior_model(checkpoint)
    except MethodUnavailable:
        return False
    return True
