"""The learned prior for any family's paper task: O-ConNet's shape hypotheses as LM starts.

A family's O-ConNet (``ocon_net.pretrained`` name ``oconnet-<family>``, e.g. ``oconnet-goldberg5r``) maps
(B, N, 7) waypoint features to ``predict(features)["shape"]``: raw shapes (B, k), or K hypotheses
(B, K, k). ``oconnet`` returns the first (best-ranked) hypothesis; ``oconnet+lm`` refines every hypothesis
with the one batched LM (``agents.family_local``) and keeps each problem's best, stopping a problem's
other rows once one reaches the success fit (``lm_engine.EnoughSolved``). A hypothesis that is not a
feasible shape is replaced by a draw from the family's sampler (noted in the message).

Option ``model``: any object with that ``predict`` (and optionally ``c99``, the frame it was trained in):
a stand-in prior for tests, or a checkpoint loaded by hand; default the shipped ``oconnet-<family>``.
"""

from __future__ import annotations

import functools

import numpy as np

from . import lm_engine as E
from .family_local import best_rows, refine
from .family_problem import ShapeProblem
from .output import SolverOutput
from .prior import MethodUnavailable
from .result import SUCCESS_FIT

TWO_PI = 2.0 * np.pi


@functools.lru_cache(maxsize=4)
def load_prior(mechanism: str):
    """The shipped ``oconnet-<mechanism>`` checkpoint, or :class:`agents.MethodUnavailable`."""
    name = f"oconnet-{mechanism}"
    try:
        from ocon_net import pretrained
    except ImportError as exc:
        raise MethodUnavailable(f"a {mechanism} prior needs the ocon_net package: {exc}") from None
    load = getattr(pretrained, "load", None) or pretrained.load_pretrained
    try:
        return load(name)
    except (FileNotFoundError, OSError, KeyError, RuntimeError, ValueError) as exc:
        raise MethodUnavailable(f"no shipped checkpoint {name!r} could be loaded ({exc})") from None


def prior_available(mechanism: str) -> bool:
    try:
        load_prior(mechanism)
    except MethodUnavailable:
        return False
    return True


def hypotheses(problem: ShapeProblem, model=None, rng=None) -> tuple[np.ndarray, np.ndarray]:
    """The prior's shapes (B, K, k), made feasible, and which were replaced by sampler draws (B, K)."""
    if problem.features.shape[-1] != 7:
        raise ValueError(f"the prior needs waypoint features (N, 7), got k = {problem.features.shape[-1]}")
    model = load_prior(problem.mechanism.name) if model is None else model
    c_model = float(getattr(model, "c99", None) or problem.c99)
    feats = problem.features.copy()
    feats[..., :6] *= problem.c99 / c_model  # into the model's frame (speed ratios do not scale)
    out = model.predict(feats.astype(np.float32))
    shape = out["shape"]
    shape = np.asarray(shape.detach().cpu().numpy() if hasattr(shape, "detach") else shape, dtype=np.float64)
    B, k = problem.size, problem.k
    if shape.shape == (B, k):
        shape = shape[:, None]
    if shape.ndim != 3 or shape.shape[0] != B or shape.shape[2] != k:
        raise ValueError(f"the prior's 'shape' must be ({B}, {k}) or ({B}, K, {k}), got {shape.shape}")
    m = problem.mechanism
    x = np.where(np.isfinite(shape), np.mod(shape, TWO_PI), 0.0)
    bad = ~(np.all(np.isfinite(shape), -1) & m.feasible(x))
    if bad.any():
        x[bad] = m.sample(np.random.default_rng(rng), int(bad.sum()))
    return x, bad


def solve_oconnet(problem: ShapeProblem, *, rng=None, budget=None, x0=None, model=None) -> SolverOutput:
    """One forward pass of the family's O-ConNet: its first hypothesis per problem."""
    x, bad = hypotheses(problem, model, rng)
    B = problem.size
    msgs = ["O-ConNet prior" + ("; infeasible hypothesis replaced by a sampler draw" if b else "") for b in bad[:, 0]]
    return SolverOutput(
        a12n=None, alpha12=None, x=x[:, 0], nfev=np.zeros(B, int), nit=np.ones(B, int), messages=msgs,
        converged=~bad[:, 0],
    )  # fmt: skip


def solve_oconnet_lm(
    problem: ShapeProblem, *, rng=None, budget=None, x0=None, model=None, max_iter: int = 100,
    strategy: str = "marquardt",
) -> SolverOutput:  # fmt: skip
    """Every hypothesis of the prior refined by one batched LM; each problem's best row.

    ``budget``: LM evaluations per problem (split over its K hypotheses); ``max_iter`` without one."""
    x, bad = hypotheses(problem, model, rng)
    B, K, k = x.shape
    owner = np.repeat(np.arange(B), K)
    per = int(max_iter) + 1 if budget is None else max(int(budget) // K, 1)
    fit_of = lambda cost: np.sqrt(cost / problem.n_waypoints)  # noqa: E731 (the rows' fit, as the residuals')
    stop = E.EnoughSolved(groups=owner, count=1, solved_fit=SUCCESS_FIT, fit=fit_of)
    state = refine(problem, x.reshape(-1, k), owner, max_nfev=per, strategy=strategy, stop_rules=(stop,))
    out = best_rows(problem, state, owner, "oconnet+lm")
    out.extras.update(prior_x=x, prior_replaced=bad.sum(1))
    return out


__all__ = ["hypotheses", "load_prior", "prior_available", "solve_oconnet", "solve_oconnet_lm"]
