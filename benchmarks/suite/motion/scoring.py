"""Motion synthesis: scoring and aggregation. Every returned design is re-scored here: the body poses it
reaches (its forward kinematics, sent back by the worker) against the target poses, by the one pose error
(:func:`agents.motion_poses.pose_error`: RMS position error over the poses' RMS radius + RMS rotation angle).

Solved: error <= :data:`agents.result.SUCCESS_FIT` (1e-9) on exact poses; on noisy poses, error no worse than
the generating linkage's own error there, x (1 + :data:`NOISY_SLACK`) (the least-squares optimum lies below
it). The peer row is re-scored the same way: its linkage, read from its factorization as ours
(:func:`.runner.peer_motion`), driven to each pose.
"""

from __future__ import annotations

import numpy as np

from agents.result import SUCCESS_FIT

from ..aggregate import finite, quantile, row_header
from ..config import Case
from .problems import MotionProblems

NOISY_SLACK = 1e-6
"""motion-noisy: solved when error <= truth's error x (1 + this)."""
DESIGN_REFERENCES = ("ref:truth", "ref:random")
"""Reference rows that only place designs (no synthesis): no time, no speed ratio."""
NUMERIC = ("solved", "error_median", "error_p90", "truth_error_median", "nfev_median", "ms_median", "ms_p90", "ms", "speed_ratio", "ert_ratio",
           "n_solutions_median")  # fmt: skip
"""Aggregate columns averaged over seeds."""
_KEEP_ON_ERROR = ("method", "family", "case", "protocol", "n_waypoints", "noise", "twin_aware", "n", "error")


def solved_rule(case: Case) -> str:
    """The success criterion of a case, in words (tables and results.json)."""
    if case.protocol == "motion-noisy":
        return f"pose error <= truth's x (1 + {NOISY_SLACK:g})"
    return f"pose error <= {SUCCESS_FIT:g}"


def score(problems: MotionProblems, method: str, res: dict) -> dict:
    """Per-problem pose error and success (arrays over the row's problems) of the poses its designs reach."""
    from agents.motion_poses import pose_error

    idx = np.asarray(res["idx"], dtype=int)
    n = problems.case.n_waypoints
    err = np.full(len(idx), np.nan)
    for j, i in enumerate(idx):
        flat = res["reached"][j]
        if flat is None:
            continue
        reached = np.zeros((n, 4, 4))
        reached[:, :3, :] = np.asarray(flat, dtype=np.float64).reshape(n, 3, 4)
        reached[:, 3, 3] = 1.0
        if np.all(np.isfinite(reached)):
            err[j] = pose_error(problems.poses[i], reached)
    truth = problems.truth_error[idx]
    if problems.case.protocol == "motion-noisy":
        solved = np.isfinite(err) & (err <= truth * (1.0 + NOISY_SLACK))
    else:
        solved = np.isfinite(err) & (err <= SUCCESS_FIT)
    return dict(idx=idx, error=err, solved=solved, truth_error=truth)


def aggregate(case: Case, method: str, per: dict, res: dict, family: str, budget: int | None) -> dict:
    """One row of a motion table (one method, one case, one seed)."""
    n = len(per["idx"])
    err = per["error"]
    row = row_header(case, method, family, n, res, twin_aware=False)
    has = bool(np.any(np.isfinite(err)))
    row["error_median"] = quantile(err, 0.5) if has else None
    row["error_p90"] = quantile(err, 0.9) if has else None
    row["truth_error_median"] = quantile(per["truth_error"], 0.5) if n else None
    row["solved"] = float(np.mean(per["solved"])) if has and n else None
    row["solved_rule"] = solved_rule(case)
    nfev = np.asarray(res.get("nfev") or [0] * n)
    row["nfev_median"] = float(np.median(nfev)) if n else None
    walls = np.asarray(res.get("wall_ms") or [], dtype=np.float64)
    walls = walls[np.isfinite(walls)]
    row["ms_median"] = float(np.median(walls)) if walls.size else None
    row["ms_p90"] = float(np.quantile(walls, 0.9)) if walls.size else None
    row["ms"] = None if method in DESIGN_REFERENCES else row["ms_median"]
    sols = np.asarray(res.get("n_solutions") or [0] * n)
    row["n_solutions_median"] = float(np.median(sols)) if n else None
    row["budget"] = budget
    s = row["solved"]
    row["ert_ms"] = (row["ms"] / s) if (row["ms"] is not None and s) else None
    if row["error"]:
        for k in list(row):
            if k not in _KEEP_ON_ERROR:
                row[k] = None
    return row


def per_problem(problems: MotionProblems, method: str, per: dict, m: dict, family: str) -> list[dict]:
    """The per-problem rows of one (case, seed, method) for results.csv.gz."""
    out = []
    for j, i in enumerate(per["idx"]):
        out.append(dict(
            method=method, family=family, case=problems.case.key, seed=problems.seed, problem=int(i),
            fit=finite(per["error"][j]), solved=bool(per["solved"][j]), fit_own=finite(m["error_own"][j]),
            truth_fit=float(problems.truth_error[i]), n_solutions=int(m["n_solutions"][j]), nfev=int(m["nfev"][j]),
            wall_ms=finite(m["wall_ms"][j]), message=str(m["message"][j]),
        ))  # fmt: skip
    return out
