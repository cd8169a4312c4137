"""The paper's task: scoring and aggregation. Every method is scored the same way: its returned
parameters are re-scored by the shared scorer (:func:`ocon_env.scoring.waypoint_fit`) against the problem's
waypoints, and compared with the true parameters."""

from __future__ import annotations

import numpy as np

from ocon_env import features, metrics, scoring

from ..aggregate import finite, nanmean, quantile, row_header
from ..config import Case
from .problems import Problems

SOLVE_TOLS = (1e-6, 1e-9)
NOISY_RECOVERED = 1e-2
"""Noisy protocol: a problem counts as recovered when its parameter error is below this."""

NUMERIC = (
    "a12_mae",
    "alpha12_mae",
    "alpha12_mae_strict",
    "param_mae",
    "param_err_median",
    "kin_traj_mae",
    "fit_median",
    "fit_p95",
    "solved_1e-06",
    "solved_1e-09",
    "recovered",
    "fit_clean_median",
    "nfev_median",
    "ms_single",
    "ms_batched",
    "ms",
    "ert_ms",
    "speed_ratio",
    "ert_ratio",
)
"""Aggregate columns averaged over seeds."""

_KEEP_ON_ERROR = ("method", "family", "case", "protocol", "n_waypoints", "noise", "twin_aware", "n", "error")


def score(problems: Problems, method: str, res: dict) -> dict:
    """Per-problem metrics (arrays over the method's problems) from its predictions."""
    idx = np.asarray(res["idx"], dtype=int)
    case = problems.case
    a_t, al_t = problems.a12n[idx], problems.alpha12[idx]
    a_p = np.asarray(res["a12n"], dtype=np.float64)
    al_p = np.asarray(res["alpha12"], dtype=np.float64)
    frames = features.traj_frame_indices()
    theta = 2.0 * np.pi * frames / features.N_FRAMES
    traj_t = scoring.joint3(a_t[:, None], al_t[:, None], theta, problems.c99)
    out = dict(idx=idx, row=problems.rows[idx])
    if method == "ref:zero":
        out["kin_err"] = np.mean(np.abs(traj_t), axis=(-1, -2))
        nan = np.full(len(idx), np.nan)
        out.update(a12_err=nan, alpha_err=nan, param_err=nan, fit=nan, feasible=np.zeros(len(idx), bool))
        return out
    ok = np.isfinite(a_p) & np.isfinite(al_p) & (a_p > 0)
    a_s, al_s = np.where(ok, a_p, 1.0), np.where(ok, al_p, 0.0)
    a12_err = np.abs(a_s - a_t)
    strict = np.abs(metrics.wrap_angle(al_s - al_t))
    alpha_err = metrics.alpha12_twin_error(al_s, al_t) if case.twin_aware else strict
    traj_p, _ = metrics.kin_trajectory(a_s, al_s, problems.c99)
    kin = np.mean(np.abs(traj_p - traj_t), axis=(-1, -2))
    if case.twin_aware:
        traj_twin = scoring.joint3(a_t[:, None], (np.pi - al_t)[:, None], theta, problems.c99)
        kin = np.minimum(kin, np.mean(np.abs(traj_p - traj_twin), axis=(-1, -2)))
    sub = problems.subset(idx)
    fit, feasible = sub.fit(a_s, al_s)
    nan = np.where(ok, 1.0, np.nan)
    out.update(
        a12_err=a12_err * nan,
        alpha_err=alpha_err * nan,
        alpha_err_strict=strict * nan,
        param_err=0.5 * (a12_err + alpha_err) * nan,
        kin_err=kin * nan,
        fit=np.where(ok, fit, np.nan),
        feasible=feasible & ok,
    )
    if case.protocol == "noisy":
        out["fit_clean"] = np.where(ok, sub.fit(a_s, al_s, clean=True)[0], np.nan)
    return out


def aggregate(case: Case, method: str, per: dict, res: dict, family: str) -> dict:
    """One row of the table (one method, one case, one seed)."""
    n = len(per["idx"])
    fit = per["fit"]
    row = row_header(case, method, family, n, res, case.twin_aware)
    row["a12_mae"] = nanmean(per["a12_err"])
    row["alpha12_mae"] = nanmean(per["alpha_err"])
    if case.twin_aware and "alpha_err_strict" in per:
        row["alpha12_mae_strict"] = nanmean(per["alpha_err_strict"])
    row["param_mae"] = None if row["a12_mae"] is None else 0.5 * (row["a12_mae"] + row["alpha12_mae"])
    row["param_err_median"] = quantile(per["param_err"], 0.5) if np.any(np.isfinite(per["param_err"])) else None
    row["kin_traj_mae"] = nanmean(per["kin_err"])
    has_fit = np.any(np.isfinite(fit))
    row["fit_median"] = quantile(fit, 0.5) if has_fit else None
    row["fit_p95"] = quantile(fit, 0.95) if has_fit else None
    if case.protocol == "noisy":
        pe = np.where(np.isfinite(per["param_err"]), per["param_err"], np.inf)
        for tol in SOLVE_TOLS:
            row[f"solved_{tol:.0e}"] = float(np.mean(pe <= tol)) if has_fit else None
        row["recovered"] = float(np.mean(pe <= NOISY_RECOVERED)) if has_fit else None
        row["fit_clean_median"] = quantile(per["fit_clean"], 0.5) if has_fit else None
    else:
        for tol in SOLVE_TOLS:
            row[f"solved_{tol:.0e}"] = (
                float(np.mean(per["feasible"] & (np.nan_to_num(fit, nan=np.inf) <= tol))) if has_fit else None
            )
    nfev = np.asarray(res.get("nfev") or [0] * n)
    row["nfev_median"] = float(np.median(nfev)) if n else None
    walls = np.asarray(res.get("wall_ms") or [], dtype=np.float64)
    walls = walls[np.isfinite(walls)]
    row["ms_single"] = float(np.mean(walls)) if walls.size else None
    row["n_single"] = int(walls.size)
    row["ms_batched"] = res.get("ms_batched")
    t = row["ms_batched"] if row["ms_batched"] is not None else row["ms_single"]
    row["ms"] = t
    s = row["solved_1e-09"]
    row["ert_ms"] = (t / s) if (t is not None and s) else None
    if row["error"]:
        for k in list(row):
            if k not in _KEEP_ON_ERROR:
                row[k] = None
    return row


def per_problem(problems: Problems, method: str, per: dict, m: dict, family: str) -> list[dict]:
    """The per-problem rows of one (case, seed, method) for results.csv.gz and problems.csv.gz."""
    out = []
    for j, i in enumerate(per["idx"]):
        out.append(
            dict(
                method=method,
                family=family,
                case=problems.case.key,
                seed=problems.seed,
                problem=int(i),
                test_row=int(per["row"][j]),
                phase=float(problems.phi[i]),
                true_a12n=float(problems.a12n[i]),
                true_alpha12=float(problems.alpha12[i]),
                a12n=finite(m["a12n"][j]),
                alpha12=finite(m["alpha12"][j]),
                a12_err=finite(per["a12_err"][j]),
                alpha12_err=finite(per["alpha_err"][j]),
                param_err=finite(per["param_err"][j]),
                kin_traj_err=finite(per["kin_err"][j]),
                fit=finite(per["fit"][j]),
                feasible=bool(per["feasible"][j]),
                nfev=int(m["nfev"][j]),
                wall_ms=finite(m["wall_ms"][j]),
                message=str(m["message"][j]),
            )
        )
    return out
