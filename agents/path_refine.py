"""The learned priors' one refinement: starts of many problems refined by ``lm_batch`` in rounds of
successive halving (``oconnet+lm``, ``atlas+lm``, ``oconnet+atlas+lm``), in passes over the starts ranked by
their fit (the best few first, the rest only for a problem the first pass left unsolved), ending a
problem whose best fit a further pass no longer lowers (a noise floor)."""

from __future__ import annotations

import functools

import numpy as np

from .lm_engine import FitStalls, Status
from .output import PathSolverOutput
from .path_local import delta_of, lm_batch
from .path_solutions import distinct_solutions, make_solution, n_solved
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
    returned. ``budget`` per problem counts ``scored`` (the evaluations spent so far, ranking the starts; an
    int or one per problem) and every LM evaluation (the last round is cut to fit). ``x`` and ``fit`` are overwritten by the refined candidates.
    ``stall`` (window, factor): a row also stops once its fit falls less than ``factor`` over ``window`` of
    its iterations (:class:`agents.lm_engine.FitStalls`); None (default): never.

    Returns, per problem, a :class:`PathSolverOutput`: the distinct solutions, best first, the evaluations,
    and as ``starts`` the most candidates refined; with ``stall``, also ``extras["stalled"]``: whether the
    best candidate's last LM run ended because its fit no longer fell.
    """
    n_rows = x.shape[1]
    plan = ((n_rows, int(max_nfev)),) if exhaustive else tuple((min(int(k), n_rows), int(n)) for k, n in rounds)
    nfev = np.broadcast_to(np.asarray(scored, dtype=int), (len(ws),)).copy()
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


FLOOR = 2.0
""":func:`refine_passes`: a pass that lowers a problem's best fit by less than this factor ends its search (the
fit sits on a floor, of noise or of a shape no design traces, that further starts do not lower; on an
exact problem a pass that reaches the basin lowers the fit by orders of magnitude)."""


def refine_passes(
    ws,
    x,
    fit,
    *,
    passes,
    timing,
    frame,
    delta,
    budget,
    n_solutions,
    scored=0,
    stall: tuple | None = None,
    floor: float | None = FLOOR,
    outs: list[PathSolverOutput] | None = None,
) -> list[PathSolverOutput]:
    """Scored starts (B, k, 12) of B problems (``fit`` (B, k), every one scored) refined pass by pass, best
    fit first: pass p refines the best ``passes[p][0]`` starts of the ranking (None: all) anew, from where they
    started, by :func:`refine_rounds` with rounds ``passes[p][1]``, for the problems not yet done: a short
    first pass on the best-ranked few, the wide pass only where it fails. Anew, because a start an earlier
    pass refined for hundreds of evaluations would outrank in the wide pass's halving fresh starts that had
    twenty; so a problem the first pass leaves unsolved gets exactly the wide pass it got without one, at the
    first pass's cost on top. A problem is done when it holds ``n_solutions`` solved designs, when its budget
    (which counts ``scored`` and every pass) is spent, or, from its second pass on, when a pass lowered its
    best fit by less than ``floor`` x (None: never): then ``extras["floor"]`` is True. The solutions of all
    passes are merged (distinct, best first); ``starts`` counts the most starts a pass refined,
    ``extras["passes"]`` the passes run and ``extras["pass_fits"]`` the best fit after each. ``outs``: the problems' results
    so far, continued (updated in place; ``scored`` is added to their evaluations), so that a later source of
    starts (the atlas's further entries) passes the same floor test against what came before.
    """
    ws = np.asarray(ws, dtype=np.float64)
    if not passes:
        raise ValueError("passes must hold at least one (starts, rounds) pass")
    if floor is not None and not float(floor) > 1.0:
        raise ValueError(f"floor must be a factor > 1 (or None), got {floor!r}")
    n_prob, k = fit.shape
    order = np.argsort(fit, axis=1, kind="stable")
    x = np.take_along_axis(x, order[..., None], 1)
    fit = np.take_along_axis(fit, order, 1)
    spent = np.broadcast_to(np.asarray(scored, dtype=int), (n_prob,))
    if outs is None:
        outs = [PathSolverOutput([], nfev=0, starts=0) for _ in range(n_prob)]
    if len(outs) != n_prob:
        raise ValueError(f"outs must hold one result per problem ({n_prob}), got {len(outs)}")
    for o, s in zip(outs, spent, strict=True):
        o.nfev += int(s)
        o.extras.setdefault("passes", 0)
        o.extras.setdefault("floor", False)
    cap = np.inf if budget is None else int(budget)
    for count, rounds in passes:
        hi = k if count is None else min(k, int(count))
        first = min(int(rounds[0][0]), hi)  # the pass's first round refines this many, one evaluation each
        rows = np.array([b for b, o in enumerate(outs) if not _done(o, n_solutions) and o.nfev + first <= cap], int)
        if hi < 1 or not rows.size:
            break
        spent = np.array([outs[b].nfev for b in rows])
        # x[rows, :hi] is a copy: refine_rounds overwrites it, and every pass starts anew from the ranked starts
        more = refine_rounds(
            ws[rows],
            x[rows, :hi],
            fit[rows, :hi],
            timing=timing,
            frame=frame,
            delta=delta_of(delta, rows),
            budget=budget,
            n_solutions=n_solutions,
            rounds=rounds,
            scored=spent,
            stall=stall,
        )
        for b, m in zip(rows, more, strict=True):
            _merge(outs[b], m, ws[b], floor)
    return outs


def _done(out: PathSolverOutput, n_solutions: int) -> bool:
    return out.extras["floor"] or n_solved(out.solutions) >= n_solutions


def _merge(out: PathSolverOutput, more: PathSolverOutput, w, floor) -> None:
    """One problem's pass ``more`` merged into ``out`` (in place): solutions, evaluations, the floor test."""
    before = out.solutions[0].fit if out.solutions else np.inf
    if "stalled" in more.extras and more.solutions and more.solutions[0].fit < before:
        out.extras["stalled"] = more.extras["stalled"]  # the best candidate is this pass's
    out.solutions = distinct_solutions(out.solutions + more.solutions, w)
    out.nfev = more.nfev  # refine_rounds counted from this problem's evaluations so far
    out.starts = max(out.starts, more.starts)
    out.extras["passes"] += 1
    after = out.solutions[0].fit if out.solutions else np.inf
    out.extras.setdefault("pass_fits", []).append(float(after))
    if floor is not None and out.extras["passes"] >= 2 and not after * float(floor) < before:
        out.extras["floor"] = after > SUCCESS_FIT  # a solved problem is done anyway


__all__ = ["FLOOR", "refine_passes", "refine_rounds", "stall_rules"]
