"""Path synthesis: scoring and aggregation. Every returned design is re-scored here by the shared scorer
(:func:`ocon_env.path.fit`, the call every method makes) against the waypoints the method saw.

Solved: fit <= :data:`SUCCESS_FIT` on noise-free waypoints (DESIGN.md section 8); on noisy waypoints,
fit no worse than the true design's own fit there: fit <= truth fit x (1 + :data:`NOISY_SLACK`) (issue 11's
target; the least-squares optimum usually lies below the truth's fit).

Peer rows are scored with their own dense-sampling fit (:func:`benchmarks.peers.dense_fit`): the shared
scorer's 64 samples misjudge some peer designs (a tiny linkage whose traced point is far from its links,
:mod:`benchmarks.peers`); the shared scorer's fit is kept beside it (``fit_default``). path-shapes has no
true design: ``solved`` means nothing there, the fit is the measure.
"""

from __future__ import annotations

import numpy as np

from agents.result import SUCCESS_FIT

from ... import methods as methods_
from ..aggregate import finite, quantile, row_header
from ..bennett.scoring import NUMERIC as BENNETT_NUMERIC
from ..config import Case
from .problems import PathProblems

# SUCCESS_FIT (agents.result): a noise-free problem is solved at relative fit <= this
NOISY_SLACK = 1e-6
"""path-noisy: solved when fit <= truth's fit x (1 + this) (the truth's fit is the noise floor)."""
SOLVE_TOLS = (1e-6, 1e-9)
DESIGN_REFERENCES = ("ref:truth", "ref:random")
"""Reference rows that only draw designs (no synthesis): no time, no speed ratio; the figures draw them as lines."""

PATH_NUMERIC = (
    "solved",
    "fit_p90",
    "truth_fit_median",
    "ms_median",
    "ms_p90",
    "n_solutions_median",
    "fit_default_median",
    "sized_budget_median",
)
NUMERIC = BENNETT_NUMERIC + PATH_NUMERIC
"""Aggregate columns averaged over seeds: the paper's task's (None where they do not apply) and the path ones."""

_KEEP_ON_ERROR = ("method", "family", "case", "protocol", "n_waypoints", "noise", "twin_aware", "n", "error")


def solved_rule(case: Case) -> str:
    """The success criterion of a case, in words (tables and results.json)."""
    if case.protocol == "path-noisy":
        return f"fit <= truth's fit x (1 + {NOISY_SLACK:g})"
    return f"fit <= {SUCCESS_FIT:g}"


def score(problems: PathProblems, method: str, res: dict) -> dict:
    """Per-problem fit, feasibility and success (arrays over the row's problems) of its returned designs."""
    idx = np.asarray(res["idx"], dtype=int)
    noisy = problems.case.protocol == "path-noisy"
    fit = np.full(len(idx), np.nan)
    fit_clean = np.full(len(idx), np.nan)
    feasible = np.zeros(len(idx), bool)
    shared = np.full(len(idx), np.nan)
    for j, i in enumerate(idx):
        d = res["design"][j]
        if d is None or not np.all(np.isfinite(d)):
            continue
        shared[j], feasible[j] = problems.fit(d, i)
        if noisy:
            fit_clean[j] = problems.fit(d, i, clean=True)[0]
    if method in methods_.PEER_ROWS:  # its own dense-sampling fit (module docstring)
        fit = np.asarray(res["fit_own"], dtype=np.float64).copy()
        fit[~feasible] = np.nan
    else:
        fit = shared
    truth = problems.truth_fit[idx]
    ok = feasible & np.isfinite(fit)
    if noisy:
        solved = ok & (fit <= truth * (1.0 + NOISY_SLACK))
    else:
        solved = ok & (fit <= SUCCESS_FIT)
    return dict(
        idx=idx, fit=fit, fit_clean=fit_clean, fit_default=shared, feasible=feasible, solved=solved, truth_fit=truth
    )


def aggregate(case: Case, method: str, per: dict, res: dict, family: str, budget: int | None) -> dict:
    """One row of a path table (one method, one case, one seed), with the paper task's fields (None where
    they do not apply: parameters are not comparable across the symmetry group) and the path ones."""
    n = len(per["idx"])
    fit = per["fit"]
    row = row_header(case, method, family, n, res, twin_aware=False)
    row.update(a12_mae=None, alpha12_mae=None, param_mae=None, param_err_median=None, kin_traj_mae=None)
    has_fit = bool(np.any(np.isfinite(fit)))
    row["fit_median"] = quantile(fit, 0.5) if has_fit else None
    row["fit_p95"] = quantile(fit, 0.95) if has_fit else None
    for tol in SOLVE_TOLS:
        row[f"solved_{tol:.0e}"] = (
            float(np.mean(per["feasible"] & (np.nan_to_num(fit, nan=np.inf) <= tol))) if has_fit else None
        )
    if case.protocol == "path-noisy":
        row["fit_clean_median"] = quantile(per["fit_clean"], 0.5) if has_fit else None
    nfev = np.asarray(res.get("nfev") or [0] * n)
    row["nfev_median"] = float(np.median(nfev)) if n else None
    walls = np.asarray(res.get("wall_ms") or [], dtype=np.float64)
    walls = walls[np.isfinite(walls)]
    row["ms_single"] = float(np.mean(walls)) if walls.size else None
    row["n_single"] = int(walls.size)
    row["ms_batched"] = res.get("ms_batched")
    row["solved"] = float(np.mean(per["solved"])) if has_fit else None
    row["solved_rule"] = solved_rule(case)
    row["fit_p90"] = quantile(fit, 0.9) if has_fit else None
    has_truth = bool(np.any(np.isfinite(per["truth_fit"])))  # path-shapes: no true design
    row["truth_fit_median"] = quantile(per["truth_fit"], 0.5) if has_truth else None
    row["ms_median"] = float(np.median(walls)) if walls.size else None
    row["ms_p90"] = float(np.quantile(walls, 0.9)) if walls.size else None
    sols = np.asarray(res.get("n_solutions") or [0] * n)
    row["n_solutions_median"] = float(np.median(sols)) if n else None
    row["budget"] = budget
    row["seconds"] = case.seconds
    sized = np.asarray(res.get("sized_budget") or [0] * n, dtype=np.float64)
    row["sized_budget_median"] = float(np.median(sized)) if n and np.any(sized > 0) else None
    row["fit_default_median"] = quantile(per["fit_default"], 0.5) if method in methods_.PEER_ROWS and n else None
    t = row["ms_batched"] if row["ms_batched"] is not None else row["ms_median"]
    if method in DESIGN_REFERENCES:  # no synthesis happened: no time per problem to compare
        row["ms_batched"] = t = None
    row["ms"] = t
    s = row["solved"]
    row["ert_ms"] = (t / s) if (t is not None and s) else None
    if row["error"]:
        for k in list(row):
            if k not in _KEEP_ON_ERROR:
                row[k] = None
    return row


def _vector(x) -> str:
    return "" if x is None else " ".join(repr(float(v)) for v in x)


def per_problem(problems: PathProblems, method: str, per: dict, m: dict, family: str) -> list[dict]:
    """The per-problem rows of one (case, seed, method) for results.csv.gz and problems.csv.gz."""
    out = []
    names = problems.names
    for j, i in enumerate(per["idx"]):
        out.append(
            dict(
                method=method,
                family=family,
                case=problems.case.key,
                seed=problems.seed,
                problem=int(i),
                set_seed=int(problems.set_seed[i]),
                set_index=int(problems.set_index[i]),
                true_design=_vector(problems.x[i]),
                truth_fit=float(problems.truth_fit[i]),
                fit=finite(per["fit"][j]),
                feasible=bool(per["feasible"][j]),
                solved=bool(per["solved"][j]),
                fit_own=finite(m["fit_own"][j]),
                fit_clean=finite(per["fit_clean"][j]),
                fit_default=finite(per["fit_default"][j]),
                sized_budget=int(m["sized_budget"][j]),
                target=names[i] if names else "",
                n_solutions=int(m["n_solutions"][j]),
                design=_vector(m["design"][j]),
                nfev=int(m["nfev"][j]),
                wall_ms=finite(m["wall_ms"][j]),
                message=str(m["message"][j]),
            )
        )
    return out
