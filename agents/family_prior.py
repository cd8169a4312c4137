"""The learned prior for any family's paper task: O-ConNet's shape hypotheses as LM starts.

A family's O-ConNet (``ocon_net.pretrained`` name ``oconnet-<family>``, e.g. ``oconnet-goldberg5r``) maps
(B, N, 7) waypoint features to ``predict(features)["shape"]``: raw shapes (B, k), or K hypotheses
(B, K, k). ``oconnet`` returns the first (best-ranked) hypothesis; ``oconnet+lm`` refines every hypothesis
with the one batched LM (``agents.family_local``) and keeps each problem's best, stopping a problem's
other rows once one reaches the success fit (``lm_engine.EnoughSolved``). A hypothesis that is not a
feasible shape is replaced by a draw from the family's sampler (noted in the message).

As for Bennett (``agents.prior.solve_oconnet_prior``), ``oconnet+lm`` reads the prior off the parameter-only
path (``ocon_net.fast``: set encoder and shortcut head in numpy, decoded by the model's own
``decode_shape``) where it covers the model: a forward pass on one problem is PyTorch's module dispatch,
and on a busy 2-core machine its two threads took 630 ms a call against 3 ms on the numpy path (measured
on the in-training ``oconnet-goldberg5r``). ``oconnet`` (the one-shot answer) runs the full forward pass.

Measured with the shipped ``oconnet-goldberg5r`` on the default dataset's 1,461 test problems (exact
features; loaded 2-core AMD EPYC): 99.8 % solved at 1e-9, 0.75 ms a problem batched (640x DE's time per
call in the same run); one call per problem, interleaved with DE's to share the load: median 10.2 ms
against DE's 535 ms (53x), 99.0 % of 200 solved. O-ConNet alone (``oconnet``, full forward pass) solves none (median
fit 0.009): the prior's value is the start it gives. ``agents.goldberg_analytic`` solves every problem
exactly in about 2 ms a call.

Bricard 6R (``oconnet-bricard-line`` / ``-plane``): the shipped priors sit at their median row (notes in
``benchmarks/results/family-transfer/``), so ``oconnet+lm`` starts far from the answer: 8.3 % of 24 line test
problems solved (``ocon bench --mechanisms bricard-line``; 16 sampler cranks per problem, ``multistart_lm``,
solved 41.7 %). A continuation family's starts are reached from their traced hypotheses
(``family_local.WarmResiduals``), so jittered starts cost no trace of their own.

Option ``model``: any object with that ``predict`` (and optionally ``c99``, the frame it was trained in):
a stand-in prior for tests, or a checkpoint loaded by hand; default the shipped ``oconnet-<family>``.
"""

from __future__ import annotations

import functools
import weakref

import numpy as np

from . import lm_engine as E
from .family_local import REACH, best_rows, refine, wrap_shapes
from .family_problem import ShapeProblem, continuation_family, drivable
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


_FAST: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _fast_shapes(model):
    """features (B, N, 7) float32 -> shapes (B, k) on ``model``'s parameter-only path, or None where
    ``ocon_net.fast`` does not cover it (stand-ins, other architectures). Built once per model object."""
    try:
        if model not in _FAST:
            from ocon_net.fast import param_predictor
            from ocon_net.model import head_layout

            fast = param_predictor(model)
            _FAST[model] = None if fast is None else (fast, head_layout(model.cfg))
    except (ImportError, AttributeError, TypeError):  # not an O-ConNet (a stand-in): no fast path
        return None
    if _FAST[model] is None:
        return None
    fast, layout = _FAST[model]

    return lambda feats: {"shape": decode_logits(fast.logits(feats).astype(np.float64), layout)}


def decode_logits(logits: np.ndarray, layout) -> np.ndarray:
    """The numpy twin of ``ocon_net.model.decode_shape`` (a torch call per problem cost 0.2 ms): logits
    (B, P) -> shapes (B, k), lengths sigmoid(m) * top, angles atan2(m_sin, m_cos) in [0, 2 pi)."""
    out, j = [], 0
    for kind, top in layout:
        if kind == "length":
            out.append(top / (1.0 + np.exp(-logits[:, j])))
            j += 1
        else:
            out.append(np.mod(np.arctan2(logits[:, j], logits[:, j + 1]), TWO_PI))
            j += 2
    return np.stack(out, -1)


def hypotheses(problem: ShapeProblem, model=None, rng=None, fast: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """The prior's shapes (B, K, k), made drivable (:func:`agents.family_problem.drivable`), and which were
    replaced by sampler draws (B, K); ``fast``: the parameter-only path where it covers the model.

    The model's ``"shape"`` is in the family's target coordinates (``ocon_net.family.to_targets``: signed
    lengths moved into the sigmoid's range; the identity for Goldberg); angles are wrapped into the shape
    box's period."""
    if problem.features.shape[-1] != 7:
        raise ValueError(f"the prior needs waypoint features (N, 7), got k = {problem.features.shape[-1]}")
    model = load_prior(problem.mechanism.name) if model is None else model
    c_model = float(getattr(model, "c99", None) or problem.c99)
    feats = problem.features.copy()
    feats[..., :6] *= problem.c99 / c_model  # into the model's frame (speed ratios do not scale)
    run = _fast_shapes(model) if fast else None
    out = (run or model.predict)(feats.astype(np.float32))
    shape = out["shape"]
    shape = np.asarray(shape.detach().cpu().numpy() if hasattr(shape, "detach") else shape, dtype=np.float64)
    B, k = problem.size, problem.k
    if shape.shape == (B, k):
        shape = shape[:, None]
    if shape.ndim != 3 or shape.shape[0] != B or shape.shape[2] != k:
        raise ValueError(f"the prior's 'shape' must be ({B}, {k}) or ({B}, K, {k}), got {shape.shape}")
    m = problem.mechanism
    finite = np.all(np.isfinite(shape), -1)
    x = wrap_shapes(m, _raw_shapes(np.where(finite[..., None], shape, 0.0), m.name))
    bad = ~(finite & drivable(m, x))
    if bad.any():
        x[bad] = m.sample(np.random.default_rng(rng), int(bad.sum()))
    return x, bad


def _raw_shapes(t: np.ndarray, mechanism: str) -> np.ndarray:
    """A family model's target coordinates -> raw shapes (``ocon_net.family.shapes_of_targets``)."""
    from ocon_net.family import shapes_of_targets  # ocon_net is optional for agents

    return shapes_of_targets(t, mechanism)


def _in_table(m, x: np.ndarray) -> np.ndarray:
    """Mask (...) of shapes with a valid D-H table (``Mechanism.dh`` accepts them; no trace)."""
    flat = x.reshape(-1, x.shape[-1])
    try:
        m.dh(flat)
        return np.ones(x.shape[:-1], dtype=bool)
    except ValueError:
        pass
    ok = np.zeros(len(flat), dtype=bool)
    for i, row in enumerate(flat):
        try:
            m.dh(row)
            ok[i] = True
        except ValueError:
            pass
    return ok.reshape(x.shape[:-1])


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
    strategy: str = "marquardt", around: int | None = None, spread: float = 0.3, lam0: float = 1e-5,
) -> SolverOutput:  # fmt: skip
    """Every hypothesis of the prior refined by one batched LM; each problem's best row.

    ``budget``: LM evaluations per problem (split over its rows); ``max_iter`` without one. ``around``:
    that many more starts per hypothesis, drawn N(0, ``spread``^2) rad around it (feasible draws only,
    else the hypothesis itself), all in the same batched LM: a problem's rows stop once one is solved.
    Measured with an early ``oconnet-goldberg5r`` (epoch 2 of training, shortcut-head MAE 0.33 rad) on the
    1,461 val problems: around = 0 solves 92.0 %, (15, 0.3) 97.7 %, (15, 0.5) 98.2 %, (31, 0.3) 98.5 %, at
    about the same median time per call (a near start finishes sooner and stops its siblings; on a small
    batch the cost is per iteration, not per row); the default (None) is (15, 0.3). A continuation family's
    default is around = 0: there every row's LM costs its homotopies (``family_local.WarmResiduals``), and
    with ``oconnet-bricard-line`` on 24 test problems (15, 0.3) solved the same 8.3 % as 0 in 9.3x the
    time (9.1 s against 0.98 s a problem batched). ``lam0``: Marquardt's first
    damping, small because a prior's start takes the Gauss-Newton step (1e-3 decays by 3 per accepted
    step; measured on the same val problems with a later checkpoint: 1e-5 cuts the median call from 8.0
    to 5.8 ms, the same 99.6 % solved)."""
    x, bad = hypotheses(problem, model, rng, fast=True)
    m = problem.mechanism
    around = (0 if continuation_family(m) else 15) if around is None else int(around)
    anchor = x
    if int(around) > 0:
        gen = np.random.default_rng(rng)
        jit = x[:, :, None] + float(spread) * gen.standard_normal(x.shape[:2] + (int(around), x.shape[2]))
        if continuation_family(m):  # no trace per jitter: each is reached from its hypothesis (WarmResiduals),
            # which follows no farther than REACH per entry
            jit = x[:, :, None] + np.clip(jit - x[:, :, None], -REACH, REACH)
            jit = np.where(_in_table(m, jit)[..., None], jit, x[:, :, None])
        else:
            jit = np.where(m.feasible(jit)[..., None], jit, x[:, :, None])
        anchor = np.concatenate([x, np.repeat(x, int(around), axis=1)], axis=1)
        x = np.concatenate([x, jit.reshape(x.shape[0], -1, x.shape[2])], axis=1)
        bad = np.concatenate([bad, np.zeros((bad.shape[0], x.shape[1] - bad.shape[1]), bool)], axis=1)
    B, K, k = x.shape
    owner = np.repeat(np.arange(B), K)
    per = int(max_iter) + 1 if budget is None else max(int(budget) // K, 1)
    fit_of = lambda cost: np.sqrt(cost / problem.n_waypoints)  # noqa: E731 (the rows' fit, as the residuals')
    stop = E.EnoughSolved(groups=owner, count=1, solved_fit=SUCCESS_FIT, fit=fit_of)
    state = refine(
        problem, x.reshape(-1, k), owner, max_nfev=per, strategy=strategy, lam0=lam0, stop_rules=(stop,),
        anchor=anchor.reshape(-1, k),
    )  # fmt: skip
    out = best_rows(problem, state, owner, "oconnet+lm")
    out.extras.update(prior_x=x, prior_replaced=bad.sum(1))
    return out


__all__ = ["hypotheses", "load_prior", "prior_available", "solve_oconnet", "solve_oconnet_lm"]
