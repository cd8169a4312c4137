"""The paper's task on the worker side: run one bench row on one shard through ``agents.synthesize``.

A vectorized method runs once on all its problems (``ms batched`` = wall / problems, best of up to three
repeats when short) after a burn-in, and its first ``single_timing`` problems again one call each (``ms
single``); any other method runs one call per problem after a burn-in with a tiny budget. Reference rows
(``ref:...``) are computed here too.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np

from ... import methods as methods_
from ..worker import run_each
from .problems import dataset

WARMUP_BUDGET = 50
"""FK evaluations of the burn-in call of a per-problem method (imports, model loading)."""


@dataclass(frozen=True, eq=False)
class BennettInputs:
    """What a Bennett shard's worker needs: the waypoints (B, N, 7), ``synthesize``'s phase / theta keywords,
    the frame's c99, the dataset path (for the reference rows) and extra options."""

    waypoints: np.ndarray
    synth_kwargs: dict
    c99: float
    dataset: str | None = None
    options: dict = field(default_factory=dict)


FIELDS = dict(a12n=np.nan, alpha12=np.nan, nfev=0, nit=0, success=False, message="", wall_ms=np.nan)
"""Per-problem result fields of a shard and their value for the problems of a failed shard."""


def empty_result(n: int) -> dict:
    return dict(
        a12n=[float("nan")] * n,
        alpha12=[float("nan")] * n,
        nfev=[0] * n,
        nit=[0] * n,
        success=[False] * n,
        message=[""] * n,
        wall_ms=[float("nan")] * n,
    )


def _synthesize():
    from agents.registry import synthesize

    return synthesize


def run_shard(task, out: dict) -> None:
    """Fill ``out`` (from :func:`empty_result`) with the row's predictions, counts and timings."""
    W, kw_all = np.asarray(task.inputs.waypoints), task.inputs.synth_kwargs
    if task.method.startswith("ref:"):
        _run_reference(task, out)
    elif task.batched:
        _run_batched(task, out, W, kw_all)
    else:
        _run_single(task, out, W, kw_all)


def _kw_for(kw_all: dict, sl) -> dict:
    return {k: (np.asarray(v)[sl] if k == "theta" else v) for k, v in kw_all.items()}


def _options(task) -> dict:
    opts = dict(task.inputs.options or {})
    if task.method in methods_.VARIANTS:
        opts.update(methods_.VARIANTS[task.method][1])
    _, _, ckpt = task.method.partition("@")
    if ckpt:
        opts["checkpoint"] = ckpt
    return opts


def _record(out: dict, j: int, r) -> None:
    out["a12n"][j] = float(r.a12n)
    out["alpha12"][j] = float(r.alpha12)
    out["nfev"][j] = int(r.nfev)
    out["nit"][j] = int(r.nit)
    out["success"][j] = bool(r.success)
    out["message"][j] = str(r.message)


def _run_batched(task, out, W, kw_all) -> None:
    synthesize = _synthesize()
    method, c99, budget = methods_.base(task.method), task.inputs.c99, task.budget
    opts = _options(task)
    rng = int(task.rng[0])
    # burn-in (model / atlas loading, imports), not timed
    synthesize(W[:2], method, rng=rng, budget=budget, c99=c99, **_kw_for(kw_all, slice(0, 2)), **opts)
    walls = []
    res = None
    for rep in range(3):
        t0 = time.perf_counter()
        r = synthesize(W, method, rng=rng, budget=budget, c99=c99, **kw_all, **opts)
        walls.append(time.perf_counter() - t0)
        if res is None:
            res = r
        if rep == 0 and walls[0] > 0.5:
            break
    out["batched_repeats"] = walls
    out["ms_batched"] = 1e3 * min(walls) / len(W)
    for j in range(len(W)):
        _record(out, j, res[j])
    # single-call timing on the first problems (accuracy columns come from the batched run)
    k = min(int(task.single_timing), len(W))
    for j in range(k):
        t0 = time.perf_counter()
        synthesize(W[j], method, rng=rng, budget=budget, c99=c99, **_kw_for(kw_all, j), **opts)
        out["wall_ms"][j] = 1e3 * (time.perf_counter() - t0)


def _run_single(task, out, W, kw_all) -> None:
    synthesize = _synthesize()
    method, c99, budget = methods_.base(task.method), task.inputs.c99, task.budget
    opts = _options(task)
    warm = WARMUP_BUDGET if budget is None else min(budget, WARMUP_BUDGET)
    run_each(
        len(W),
        lambda j: synthesize(W[j], method, rng=int(task.rng[j]), budget=budget, c99=c99, **_kw_for(kw_all, j), **opts),
        out, _record,
        warmup=lambda: synthesize(W[0], method, rng=0, budget=warm, c99=c99, **_kw_for(kw_all, 0), **opts),
    )  # fmt: skip


def _run_reference(task, out) -> None:
    method, B = task.method, len(task.idx)
    if method == "ref:mlp":  # ocon_net's plain standardized MLP, through the oconnet method
        mlp = dataclasses.replace(task, method="oconnet@mlp-reference")
        _run_batched(mlp, out, np.asarray(task.inputs.waypoints), task.inputs.synth_kwargs)
        return
    tr = dataset(task.inputs.dataset).split("train")
    t0 = time.perf_counter()
    if method == "ref:median":
        a, al = float(np.median(tr.a12n)), float(np.median(tr.alpha12))
        out["a12n"], out["alpha12"] = [a] * B, [al] * B
        out["message"] = ["median of the training split"] * B
    elif method == "ref:zero":
        out["message"] = ["all-zero trajectory (no parameters)"] * B
    else:
        raise ValueError(f"unknown reference {method!r}; known: {sorted(methods_.REFERENCES)}")
    out["ms_batched"] = 1e3 * (time.perf_counter() - t0) / B
