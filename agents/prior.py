"""Amortized proposals from trained models, and the learned-prior compositions.

* ``oconnet``: one forward pass of ``ocon_net.load_pretrained()`` (imported on first use);
* ``sb3_sac`` / ``sb3_ppo``: the shipped SB3 one-shot policies, through ``agents.sb3_agents.propose``;
* ``<amortized>+lm``: the amortized proposal is the starting point of the local least squares
  (``lm_batch`` for a batch, scipy ``lm`` for a single problem; option ``local``);
* ``oconnet+de``: differential evolution whose initial population is drawn around the proposal.

The prior is only a better x0 (or initial population): the search is the ordinary one.
"""

from __future__ import annotations

import functools
import weakref

import numpy as np

from .local import solve_lm, solve_lm_batch
from .output import SolverOutput, fallback
from .problem import TWO_PI, Problem
from .search import solve_de_prior


class MethodUnavailable(ValueError):
    """A registered method whose package, checkpoint or policy file is not installed."""


@functools.lru_cache(maxsize=2)
def _oconnet_model(name: str | None):
    try:
        import ocon_net
    except ImportError as exc:
        raise MethodUnavailable(f"method 'oconnet' needs the ocon_net package: {exc}") from None
    if not hasattr(ocon_net, "load_pretrained"):
        raise MethodUnavailable("method 'oconnet' needs ocon_net.load_pretrained(), which this ocon_net lacks")
    try:
        return ocon_net.load_pretrained() if name is None else ocon_net.load_pretrained(name)
    except (ImportError, AttributeError, FileNotFoundError, OSError, KeyError, RuntimeError, ValueError) as exc:
        raise MethodUnavailable(f"method 'oconnet': no pretrained checkpoint could be loaded ({exc})") from None


def oconnet_available() -> bool:
    try:
        _oconnet_model(None)
    except MethodUnavailable:
        return False
    return True


def _to_numpy(x) -> np.ndarray:
    if hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    return np.asarray(x, dtype=np.float64).reshape(-1)


_PARAM_PATHS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _oconnet_params(model):
    """The numpy parameter-only path of a loaded checkpoint, built once per model object (None where
    ``ocon_net.fast`` does not cover the model). Shipped checkpoints are never trained further in place."""
    if model not in _PARAM_PATHS:
        from ocon_net.fast import param_predictor

        _PARAM_PATHS[model] = param_predictor(model)
    return _PARAM_PATHS[model]


def _oconnet_proposals(problem: Problem, checkpoint: str | None, parameter_only: bool) -> SolverOutput:
    if problem.features.shape[-1] != 7:
        raise ValueError(
            "oconnet needs waypoint features (N, 7) (positions, velocities, speed ratios), "
            f"got k = {problem.features.shape[-1]}"
        )
    model = _oconnet_model(checkpoint)
    c_model = float(getattr(model, "c99", problem.c99) or problem.c99)
    scale = problem.c99 / c_model
    feats = problem.features.copy()
    feats[..., :6] *= scale
    fast = _oconnet_params(model) if parameter_only else None
    try:
        if fast is not None:
            a12n, alpha12 = fast.predict(feats.reshape(-1, *feats.shape[-2:]))
        else:
            out = model.predict(feats.astype(np.float32))
            a12n, alpha12 = out["a12n"], out["alpha12"]
    except (ValueError, RuntimeError) as exc:
        raise ValueError(f"oconnet cannot take these waypoints: {exc}") from None
    a12n = _to_numpy(a12n) / scale
    alpha12 = np.mod(_to_numpy(alpha12), TWO_PI)
    ok = np.isfinite(a12n) & np.isfinite(alpha12)
    a12n, alpha12 = fallback(np.maximum(a12n, 1e-9), alpha12, ok, problem.c99)
    n = problem.size
    what = "O-ConNet encoder + shortcut head" if fast is not None else "O-ConNet forward pass"
    return SolverOutput(
        a12n=a12n,
        alpha12=alpha12,
        nfev=np.zeros(n, int),
        nit=np.ones(n, int),
        messages=[what if o else "O-ConNet returned non-finite parameters" for o in ok],
        converged=ok,
        extras={},
    )


def solve_oconnet(problem: Problem, *, rng=None, budget=None, x0=None, checkpoint: str | None = None) -> SolverOutput:
    """One forward pass of the pretrained O-ConNet on (B, N, 7) features. Option ``checkpoint`` (name).

    The checkpoint carries the c99 of its training data; a problem in another frame is rescaled into
    the model's frame (positions and velocities scale with 1 / c99, speed ratios do not) and the
    predicted a12n back.
    """
    return _oconnet_proposals(problem, checkpoint, parameter_only=False)


def solve_oconnet_prior(
    problem: Problem, *, rng=None, budget=None, x0=None, checkpoint: str | None = None
) -> SolverOutput:
    """O-ConNet as a prior: the parameter-only path (set encoder + shortcut head, numpy; ``ocon_net.fast``).

    The prior needs no trajectory, and the decoder's residual correction does not change what least
    squares solves from it; models the fast path does not cover fall back to the full forward pass.
    """
    return _oconnet_proposals(problem, checkpoint, parameter_only=True)


def _sb3(algo: str):
    def solve(problem: Problem, *, rng=None, budget=None, x0=None, **options) -> SolverOutput:
        try:
            from . import sb3_agents
        except ImportError as exc:
            raise MethodUnavailable(f"method 'sb3_{algo}' needs agents.sb3_agents: {exc}") from None
        if not hasattr(sb3_agents, "propose"):
            raise MethodUnavailable(f"method 'sb3_{algo}': agents.sb3_agents has no propose()")
        check = getattr(sb3_agents, "available", None)
        if callable(check) and not check(algo):
            raise MethodUnavailable(f"method 'sb3_{algo}': no shipped {algo.upper()} policy file")
        a12n, alpha12, info = sb3_agents.propose(algo, problem, rng=rng, budget=budget, **options)
        a12n, alpha12 = _to_numpy(a12n), np.mod(_to_numpy(alpha12), TWO_PI)
        ok = np.isfinite(a12n) & np.isfinite(alpha12)
        a12n, alpha12 = fallback(a12n, alpha12, ok, problem.c99)
        n = problem.size
        return SolverOutput(
            a12n=a12n,
            alpha12=alpha12,
            nfev=np.asarray(info.get("nfev", np.zeros(n, int))),
            nit=np.asarray(info.get("nit", np.ones(n, int))),
            messages=[f"SB3 {algo.upper()} policy" if o else f"SB3 {algo} returned non-finite parameters" for o in ok],
            converged=ok,
            extras={k: v for k, v in info.items() if k not in ("nfev", "nit")},
        )

    solve.__doc__ = f"The shipped SB3 {algo.upper()} policy (agents.sb3_agents.propose)."
    return solve


solve_sb3_sac = _sb3("sac")
solve_sb3_ppo = _sb3("ppo")


@functools.lru_cache(maxsize=32)
def _prior_option_names(first) -> frozenset:
    """The keyword-only options of a prior function (read once: inspect.signature costs ~0.1 ms a call)."""
    import inspect

    kinds = inspect.signature(first).parameters.items()
    names = {k for k, p in kinds if p.kind is inspect.Parameter.KEYWORD_ONLY}
    return frozenset(names - {"rng", "budget", "x0"})


def _split_options(first, options: dict, prior_options) -> tuple[dict, dict]:
    """Options the prior method accepts (e.g. ``checkpoint``) go to it; the rest to the search."""
    names = _prior_option_names(first)
    mine = dict(prior_options or {})
    mine.update({k: options[k] for k in list(options) if k in names})
    return mine, {k: v for k, v in options.items() if k not in names}


def then_local(first):
    """``first`` (an amortized method) then local least squares from its proposal."""

    def solve(
        problem: Problem, *, rng=None, budget=None, x0=None, local: str | None = None, prior_options=None, **options
    ) -> SolverOutput:
        popts, options = _split_options(first, options, prior_options)
        prior = first(problem, rng=rng, **popts)
        local = local or ("lm_batch" if problem.batched else "lm")
        if local not in ("lm", "lm_batch"):
            raise ValueError(f"local must be 'lm' or 'lm_batch', got {local!r}")
        fn = solve_lm_batch if local == "lm_batch" else solve_lm
        rest = None if budget is None else max(int(budget) - int(np.max(prior.nfev)), 0)
        res = fn(problem, budget=rest, a0=prior.a12n, alpha0=prior.alpha12, **options)
        res.nfev = res.nfev + prior.nfev
        res.extras = dict(prior.extras, prior_a12n=prior.a12n, prior_alpha12=prior.alpha12, local=local)
        return res

    solve.__doc__ = f"Prior then local least squares (prior: {first.__name__})."
    return solve


def then_de(first):
    """``first`` then differential evolution with its initial population around the proposal."""

    def solve(problem: Problem, *, rng=None, budget=None, x0=None, prior_options=None, **options) -> SolverOutput:
        popts, options = _split_options(first, options, prior_options)
        prior = first(problem, rng=rng, **popts)
        res = solve_de_prior(problem, prior.a12n, prior.alpha12, rng=rng, budget=budget, **options)
        res.nfev = res.nfev + prior.nfev
        res.extras = dict(prior_a12n=prior.a12n, prior_alpha12=prior.alpha12)
        return res

    solve.__doc__ = f"Prior then DE around it (prior: {first.__name__})."
    return solve
