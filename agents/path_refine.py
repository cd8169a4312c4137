"""The learned priors' one refinement: starts of many problems refined by ``lm_batch`` in rounds of
successive halving (``oconnet+lm``, ``atlas+lm``, ``oconnet+atlas+lm``)."""

from __future__ import annotations

import functools

import numpy as np

from .lm_engine import FitStalls, Status
from .output import PathSolverOutput
from .path_local import delta_of, lm_batch
from .path_solutions import distinct_solutions, make_solution
from .result import SUCCESS_FIT


def refine_rounds(
    ws,
    x,
    fit,
    *,
    timing,
    frame,
    delta,
    budget,
    n_solutions,
    rounds,
    exhaustive=False,
    max_nfev=2000,
    scored=0,
    stall: tuple | None = None,
) -> list[PathSolverOutput]:
    """Starts (B, k, 12) of B problems refined by ``lm_batch`` in rounds of successive halving: the learned
    priors' (``oconnet+lm``, ``atlas+lm``) one refinement.

    Round r continues the ``rounds[r][0]`` best candidates of every problem not yet done (by ``fit`` (B, k)
    so far; -1 marks unscored starts, refined first) for ``rounds[r][1]`` evaluations each: cheap short runs
    sort the starts, the long run goes to the one or two that are in a basin. A problem is done when it
    holds ``n_solutions`` solved designs (fit <= ``SUCCESS_FIT``), and inside a round its other rows stop as soon as
    it does. ``exhaustive``: one round, every start ``max_nfev`` evaluations, all distinct end designs
    returned. ``budget`` per problem counts ``scored`` (the evaluations spent ranking the starts) and every LM
    evaluation (the last round is cut to fit). ``x`` and ``fit`` are overwritten by the refined candidates.
    ``stall`` (window, factor): a row also stops once its fit falls less than ``factor`` over ``window`` of
    its iterations (:class:`agents.lm_engine.FitStalls`); None (default): never.

    Returns, per problem, a :class:`PathSolverOutput`: the distinct solutions, best first, the evaluations,
    and as ``starts`` the most candidates refined; with ``stall``, also ``extras["stalled"]``: whether the
    best candidate's last LM run ended because its fit no longer fell.
    """
    n_rows = x.shape[1]
    plan = ((n_rows, int(max_nfev)),) if exhaustive else tuple((min(int(k), n_rows), int(n)) for k, n in rounds)
    nfev = np.full(len(ws), int(scored))
    refined = np.zeros(len(ws), dtype=int)
    cap = np.inf if budget is None else int(budget)
    done = np.zeros(len(ws), dtype=bool)
    status = np.full(fit.shape, -1)  # each candidate's last LM status (-1: not refined)
    for keep, each in plan:
        rows = np.flatnonzero(~done & (nfev + keep <= cap))
        if not rows.size:
            break
        if budget is not None:
            each = int(max(1, min(each, np.min((cap - nfev[rows]) // keep))))
        order = np.argsort(fit[rows], axis=1, kind="stable")[:, :keep]
        x_in = np.take_along_axis(x[rows], order[..., None], 1)
        res = lm_batch(ws[rows], x_in, timing=timing, frame=frame, delta=delta_of(delta, rows), max_nfev=each,
                       stop_after=None if exhaustive else n_solutions, stop_rules=stall_rules(stall))  # fmt: skip
        nfev[rows] += res.nfev.sum(axis=1)
        refined[rows] = np.maximum(refined[rows], keep)
        for j, b in enumerate(rows):  # the refined candidates replace their starts
            x[b, order[j]] = res.x[j]
            fit[b, order[j]] = res.fit[j]
            status[b, order[j]] = res.status[j]
        done |= np.sum(fit <= SUCCESS_FIT, axis=1) >= n_solutions  # solved candidates (distinct at the end)
    outs = []
    for b in range(len(ws)):
        top = np.argsort(fit[b], kind="stable")
        top = top if exhaustive or n_solutions > 1 else top[:2]
        sols = distinct_solutions(
            [make_solution(x[b, i], ws[b], timing, frame, delta_of(delta, b)) for i in top], ws[b]
        )
        extras = {} if stall is None else {"stalled": bool(status[b, top[0]] == Status.FIT_STALLS)}
        outs.append(PathSolverOutput(sols, nfev=int(nfev[b]), starts=int(refined[b]), extras=extras))
    return outs


def stall_rules(stall: tuple | None) -> tuple:
    """``lm_batch``'s stop rules for a ``stall`` option: (window, factor) -> one
    :class:`agents.lm_engine.FitStalls`; None -> none."""
    if stall is None:
        return ()
    window, factor = stall
    if int(window) < 1 or not float(factor) > 1.0:
        raise ValueError(f"stall must be (window >= 1 iterations, factor > 1), got {stall!r}")
    return (functools.partial(FitStalls, window=int(window), factor=float(factor)),)


__all__ = ["refine_rounds", "stall_rules"]
