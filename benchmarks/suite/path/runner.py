"""Path synthesis on the worker side: run one bench row on one shard through ``agents.synthesize_path``.

A row runs one ``synthesize_path`` call per problem after an untimed burn-in with a tiny budget (imports,
model loading); a vectorized registry entry runs once on the whole batch instead (``ms batched``, best of
up to three repeats when short), its first ``single_timing`` problems again one call each. What comes
back per problem: the best design as a flat vector (12,) at full precision (the main process re-scores
it), the method's own fit, evaluations, solutions found, message and wall time. Reference rows: the true
designs, and random designs placed on the waypoints (see :data:`benchmarks.methods.PATH_REFERENCES`).

path-shapes (a case with ``seconds``): each slow row (the searches and ``oconnet+cma``) gets, per target,
the budget :func:`sized_budget` measures for that wall time (:data:`SIZING_RULE`); the other rows run once.
Peer rows (:data:`benchmarks.methods.PEER_ROWS`) call :func:`benchmarks.peers.peer_rational_linkages`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ocon_env import path as P
from ocon_env import path_data

from ... import methods as methods_
from ..worker import run_each
from .scoring import SUCCESS_FIT

WARMUP_BUDGET = 50
"""Design evaluations of the burn-in call."""
CALIBRATION_BUDGETS = (200, 800)
"""path-shapes: the two budgets whose timed calls give a row's overhead and time per evaluation."""
MAX_SIZED_BUDGET = 5_000_000
"""path-shapes: a sized budget's ceiling (a method whose calibration calls stop early reads as free)."""
SIZING_RULE = (
    "budget sized from the row's own evaluation rate, measured in the same run on the same target: two timed"
    f" calls at {CALIBRATION_BUDGETS[0]} and {CALIBRATION_BUDGETS[1]} design evaluations give its overhead c and"
    " seconds per evaluation r (wall = c + r x nfev), and the row then runs once with budget (T - c) / r;"
    " the wall time reported is that run's own"
)
"""How path-shapes gives each search the same wall time (tables and config.json)."""


@dataclass(frozen=True, eq=False)
class PathInputs:
    """What a path shard's worker needs: waypoints (B, N, 3), the true designs (B, 12) (for the truth row),
    timing and frame."""

    waypoints: np.ndarray
    truth: np.ndarray
    timing: str
    frame: str
    seconds: float | None = None
    """path-shapes: the wall time per target the slow rows are sized to (None elsewhere)."""


FIELDS = dict(
    design=None,
    fit_own=np.nan,
    nfev=0,
    success=False,
    n_solutions=0,
    message="",
    wall_ms=np.nan,
    fit_default=np.nan,
    sized_budget=0,
)
"""Per-problem result fields of a shard and their value for the problems of a failed shard."""


def empty_result(n: int) -> dict:
    return dict(
        design=[None] * n,
        fit_own=[float("nan")] * n,
        nfev=[0] * n,
        success=[False] * n,
        n_solutions=[0] * n,
        message=[""] * n,
        wall_ms=[float("nan")] * n,
        fit_default=[float("nan")] * n,
        sized_budget=[0] * n,
    )


def is_sized(row: str) -> bool:
    """Whether a path-shapes row gets a budget sized to the wall time (the slow rows: searches, oconnet+cma)."""
    return methods_.tier(row, "path") == "slow"


def _synthesize_path():
    from agents import synthesize_path

    return synthesize_path


def run_shard(task, out: dict) -> None:
    """Fill ``out`` (from :func:`empty_result`) with the row's designs, counts and timings."""
    if task.method in ("ref:truth", "ref:random"):
        _run_design_reference(task, out)
        return
    if task.method in methods_.PEER_ROWS:
        _run_peer(task, out)
        return
    name, opts = methods_.path_run(task.method)
    _, _, ckpt = task.method.partition("@")
    if ckpt:
        opts = dict(opts, checkpoint=ckpt)
    if task.batched:
        _run_batched(task, out, name, opts)
    elif task.inputs.seconds is not None and is_sized(task.method):
        _run_sized(task, out, name, opts)
    else:
        _run_single(task, out, name, opts)


def _record(out: dict, j: int, r) -> None:
    out["design"][j] = None if r.design is None else [float(v) for v in r.design.to_vector()]
    out["fit_own"][j] = float(r.fit)
    out["nfev"][j] = int(r.nfev)
    out["success"][j] = bool(r.success)
    out["n_solutions"][j] = len(r.solutions)
    out["message"][j] = str(r.message)


def _call(task, name, opts, w, rng, budget):
    inp = task.inputs
    with np.errstate(all="ignore"):  # a search's overflow on a wild design is its business, not the log's
        return _synthesize_path()(w, method=name, timing=inp.timing, frame=inp.frame, rng=rng, budget=budget, **opts)


def _run_single(task, out, name, opts) -> None:
    W, budget = np.asarray(task.inputs.waypoints), task.budget
    warm = WARMUP_BUDGET if budget is None else min(budget, WARMUP_BUDGET)
    run_each(
        len(W), lambda j: _call(task, name, opts, W[j], int(task.rng[j]), budget), out, _record,
        warmup=lambda: _call(task, name, opts, W[0], 0, warm),
    )  # fmt: skip


def sized_budget(call, seconds: float) -> int:
    """The design-evaluation budget that makes ``call(budget)`` take about ``seconds`` (:data:`SIZING_RULE`).

    ``call(budget)`` runs the method and returns its result (``.nfev``); it is timed here twice."""
    walls, used = [], []
    for b in CALIBRATION_BUDGETS:
        t0 = time.perf_counter()
        r = call(b)
        walls.append(time.perf_counter() - t0)
        used.append(max(int(r.nfev), 1))
    if used[1] > used[0] and walls[1] > walls[0]:
        per = (walls[1] - walls[0]) / (used[1] - used[0])
        overhead = max(walls[0] - per * used[0], 0.0)
    else:  # stopped early or timing noise: the larger call's mean rate, no overhead
        per, overhead = walls[1] / used[1], 0.0
    budget = (seconds - overhead) / max(per, 1e-9)
    return int(min(max(budget, CALIBRATION_BUDGETS[0]), MAX_SIZED_BUDGET))


def _run_sized(task, out, name, opts) -> None:
    W, seconds = np.asarray(task.inputs.waypoints), float(task.inputs.seconds)
    _call(task, name, opts, W[0], 0, WARMUP_BUDGET)  # burn-in, not timed
    for j in range(len(W)):
        seed = int(task.rng[j])
        budget = sized_budget(lambda b, w=W[j], s=seed: _call(task, name, opts, w, s, b), seconds)
        t0 = time.perf_counter()
        r = _call(task, name, opts, W[j], seed, budget)
        out["wall_ms"][j] = 1e3 * (time.perf_counter() - t0)
        out["sized_budget"][j] = budget
        _record(out, j, r)


def _run_peer(task, out) -> None:
    from ... import peers

    if not peers.available():
        raise RuntimeError(methods_.PEER_NOT_INSTALLED)
    import rational_linkages  # noqa: F401 - the import (about 1 s: sympy) is not the peer's per-problem time

    for j, w in enumerate(np.asarray(task.inputs.waypoints)):
        r = peers.peer_rational_linkages(w)
        d = r["design"]
        out["design"][j] = None if d is None else [float(v) for v in d.to_vector()]
        out["fit_own"][j] = float(r["fit"])
        out["fit_default"][j] = float(r.get("fit_default", np.nan))
        out["wall_ms"][j] = 1e3 * float(r["wall_s"])
        out["success"][j] = bool(np.isfinite(r["fit"]) and r["fit"] <= SUCCESS_FIT)
        out["n_solutions"][j] = int(d is not None)
        out["message"][j] = r["message"] or "quadratic motion through the 5 points, factorized (fit: dense sampling)"


def _run_batched(task, out, name, opts) -> None:
    W, budget, rng = np.asarray(task.inputs.waypoints), task.budget, int(task.rng[0])
    _call(task, name, opts, W[:2], rng, budget)  # burn-in, not timed
    walls, res = [], None
    for rep in range(3):
        t0 = time.perf_counter()
        r = _call(task, name, opts, W, rng, budget)
        walls.append(time.perf_counter() - t0)
        res = r if res is None else res
        if rep == 0 and walls[0] > 0.5:
            break
    out["batched_repeats"] = walls
    out["ms_batched"] = 1e3 * min(walls) / len(W)
    for j in range(len(W)):
        _record(out, j, res[j])
    for j in range(min(int(task.single_timing), len(W))):
        t0 = time.perf_counter()
        _call(task, name, opts, W[j], rng, budget)
        out["wall_ms"][j] = 1e3 * (time.perf_counter() - t0)


def random_designs(waypoints: np.ndarray, frame: str, seed: int) -> np.ndarray:
    """One random design per waypoint set (B, 12): drawn from the problems' own distribution (the
    generator), then, in the world frame, moved so that its own waypoints' canonical frame (centroid,
    RMS radius, principal axes) lies on the target's (:func:`ocon_env.path.canonicalize`)."""
    B, N = waypoints.shape[:2]
    draw = path_data.generate(path_data.ProblemConfig(n_problems=B, n_waypoints=N, seed=seed))
    if frame == "base":
        return draw.x.copy()
    out = np.empty_like(draw.x)
    for j in range(B):
        own, target = P.canonicalize(draw.waypoints[j]), P.canonicalize(waypoints[j])
        out[j] = target.vector_to_world(own.vector_to_canonical(draw.x[j]))
    return out


def _run_design_reference(task, out) -> None:
    inp, B = task.inputs, len(task.idx)
    if task.method == "ref:truth":
        x = np.asarray(inp.truth, dtype=np.float64)
        msg = "the true design"
    else:
        x = random_designs(np.asarray(inp.waypoints), inp.frame, int(task.rng[0]))
        msg = "random design from the generator, placed on the waypoints' canonical frame"
    for j in range(B):
        out["design"][j] = [float(v) for v in x[j]]
        out["fit_own"][j] = float(P.fit(x[j], inp.waypoints[j], inp.timing, inp.frame).fit)
        out["message"][j] = msg
