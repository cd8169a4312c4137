"""Aggregation shared by every task: joining a row's shards, the statistics, speed ratios, means over seeds."""

from __future__ import annotations

import numpy as np

EQUAL_SUCCESS = 0.005
"""A row is at equal success with the reference when its success fraction is at most this much lower."""


def merge_shards(shards: list[tuple], fields: dict) -> dict:
    """Join the shard results of one (case, seed, row); a failed shard gives its ``fields`` fill values.

    Args:
        shards: (task, result) pairs.
        fields: per-problem field -> value for the problems of a failed shard (``message`` gets the error).
    """
    m = {k: [] for k in ("idx", *fields)}
    m.update(ms_batched=None, errors=[])
    for t, res in shards:
        n = len(t.idx)
        m["idx"] += list(t.idx)
        if res.get("error"):
            m["errors"].append(res["error"])
            for k, fill in fields.items():
                m[k] += [f"error: {res['error']}"] * n if k == "message" else [fill] * n
            continue
        for k in fields:
            m[k] += list(res.get(k) or [])
        if res.get("ms_batched") is not None:
            m["ms_batched"] = res["ms_batched"]
    m["error"] = m["errors"][0] if m["errors"] and len(m["errors"]) == len(shards) else None
    return m


def row_header(case, method: str, family: str, n: int, res: dict, twin_aware: bool) -> dict:
    """The fields every table row starts with, for either task: what ran, on which case, how many
    problems, how many of them raised (messages starting "error:"), and a whole-method error."""
    msgs = res.get("message") or []
    return dict(
        method=method,
        family=family,
        case=case.key,
        protocol=case.protocol,
        n_waypoints=case.n_waypoints,
        noise=case.noise,
        twin_aware=twin_aware,
        n=n,
        n_errors=sum(1 for m in msgs if str(m).startswith("error:")),
        error=res.get("error"),
    )


def nanmean(x) -> float | None:
    """Mean over the finite values (all of them when all are finite); None when none is."""
    x = np.asarray(x, dtype=np.float64)
    if x.size and np.all(np.isfinite(x)):
        return float(np.mean(x))
    return float(np.nanmean(x)) if np.any(np.isfinite(x)) else None


def quantile(x, p: float) -> float | None:
    """The ``p`` quantile (numpy's linear rule), non-finite values counted as +inf (a failure is the worst
    result); None if empty.

    numpy interpolates inf - inf into NaN (``np.quantile([1, inf], 0.5)`` is nan), so: +inf when the
    quantile's bracket reaches an infinite value with a non-zero weight, else numpy's own figure (with the
    infinite values standing at the largest finite one, which the bracket does not touch)."""
    x = np.asarray(x, dtype=np.float64).ravel()
    if not x.size:
        return None
    bad = ~np.isfinite(x)
    if not bad.any():
        return float(np.quantile(x, p))
    n_ok = int(x.size - bad.sum())
    pos = p * (x.size - 1)  # numpy's virtual index: the sorted values at floor(pos) and ceil(pos)
    lo, hi = int(np.floor(pos)), int(np.ceil(pos))
    if lo >= n_ok or (hi >= n_ok and pos > lo):
        return float("inf")
    return float(np.quantile(np.where(bad, np.max(x[~bad]), x), p))


def finite(x) -> float | None:
    """A float, or None where it is not finite (the per-problem files write None as an empty cell)."""
    x = float(x)
    return x if np.isfinite(x) else None


def add_speed_ratios(rows: list[dict], references: tuple[str, ...], success_key: str) -> None:
    """Speed ratio against the fastest reference method, at equal success (in place).

    Per (case, seed), the reference G is the fastest (``ms`` per problem) of the ``references`` rows that
    reach the best ``success_key`` fraction among them. A row's ratio is ms(G) / ms(row) when the row
    succeeds at least as often (within :data:`EQUAL_SUCCESS`); a row that succeeds less often gets no ratio
    (it is not at equal success). ``ert_ratio`` (time per success, ERT) is kept alongside for every row.
    """
    by_case: dict = {}
    for r in rows:
        by_case.setdefault((r["case"], r.get("seed")), []).append(r)
    for group in by_case.values():
        glob = [r for r in group if r["method"] in references and r.get("ms") and r.get(success_key)]
        best = None
        if glob:
            top = max(r[success_key] for r in glob)
            best = min((r for r in glob if r[success_key] >= top - 1e-12), key=lambda r: r["ms"])
        best_ert = min((r["ert_ms"] for r in glob if r.get("ert_ms")), default=None)
        for r in group:
            r["ratio_ref"] = best["method"] if best else None
            r["ratio_ref_solved"] = best[success_key] if best else None
            equal = best is not None and r.get("ms") and (r.get(success_key) or 0) >= best[success_key] - EQUAL_SUCCESS
            r["speed_ratio"] = best["ms"] / r["ms"] if equal else None
            r["ert_ratio"] = (best_ert / r["ert_ms"]) if (best_ert and r.get("ert_ms")) else None


def over_seeds(rows: list[dict], numeric: tuple[str, ...]) -> list[dict]:
    """Mean and std over seeds of every ``numeric`` column (``<col>`` and ``<col>_std``), per (case, row)."""
    groups: dict = {}
    for r in rows:
        groups.setdefault((r["case"], r["method"]), []).append(r)
    out = []
    for rs in groups.values():
        row = {k: v for k, v in rs[0].items() if k not in numeric and k != "seed"}
        row["seeds"] = [r["seed"] for r in rs]
        row["n"] = int(np.mean([r["n"] for r in rs]))
        row["error"] = next((r["error"] for r in rs if r.get("error")), None)
        for k in numeric:
            vals = [r.get(k) for r in rs if r.get(k) is not None]
            row[k] = float(np.mean(vals)) if vals else None
            row[k + "_std"] = float(np.std(vals)) if len(vals) > 1 else None
        out.append(row)
    return out
