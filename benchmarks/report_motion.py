"""table.md's motion part (``ocon bench --protocols motion,motion-noisy``; on in --full): one table per case.

Reads the run's summary rows of the motion cases (:mod:`benchmarks.suite.motion`). Speed-ups are measured in
the same run: each row's median time per call against the fastest search (``multistart_lm``, ``de``, ``cma``)
at the best success among them (``speed_ratio``, None for a row that solves fewer), and on the 3-pose case
``analytic`` against the rational-linkages peer (issue 22's target: >= 10x).
"""

from __future__ import annotations

from . import report_format as fmt

ROW_ORDER = ("analytic", "oconnet+lm", "lm", "multistart_lm", "de", "cma", "peer:rational-linkages-motion", "ref:truth",
             "ref:random")  # fmt: skip
"""Table order (a method the registry adds later goes after the listed ones)."""
LABELS = {
    "ref:truth": "truth (the generating linkage)",
    "ref:random": "random design (a least-squares start, best inputs)",
    "peer:rational-linkages-motion": "rational-linkages (peer: interpolate + factorize)",
}
TARGET_PEER_SPEEDUP = 10.0
"""Issue 22: three generated poses solved to round-off by ``analytic`` at >= 10x the peer's speed."""


def motion_cases(cfg: dict) -> list[dict]:
    """The run's motion cases (config.json entries)."""
    return [c for c in cfg["cases"] if c.get("task") == "motion"]


def _order(name: str) -> tuple[int, str]:
    return (ROW_ORDER.index(name) if name in ROW_ORDER else len(ROW_ORDER), name)


def sections(result) -> list[str]:
    """The motion section of table.md (nothing when the run has no motion case)."""
    cfg = result.config
    cases = motion_cases(cfg)
    if not cases:
        return []
    info = cfg.get("motion") or {}
    budget = info.get("search_budget")
    lines = [
        "## Motion synthesis: a Bennett link through N poses (`agents.synthesize_motion`, issue 22)",
        "",
        "Generated problems (`agents.motion_problems.make_problem`: a random Bennett linkage placed at random, a body"
        " frame on its coupler link, poses at random inputs; motion-noisy moves each pose by"
        f" {info.get('noise', '?'):g} x its RMS radius and rad per axis). Every design is re-scored by the one pose error"
        " (RMS position error / the poses' RMS radius + RMS rotation angle) of the poses it reaches."
        " ms: median wall time of one call;"
        " x search: against the fastest search at the best success among the searches (– where a row solves fewer)."
        + (f" Searches (`de`, `cma`) run with a budget of {budget:,} evaluations per problem." if budget else ""),
        "",
    ]
    by_case: dict = {}
    for r in result.summary:
        by_case.setdefault(r["case"], []).append(r)
    header = ["method", "family", "problems", "solved", "median error", "p90 error", "median nfev", "ms / call",
              "x search", "note"]  # fmt: skip
    for c in cases:
        rows = sorted(by_case.get(c["key"], []), key=lambda r: _order(r["method"]))
        lines += [f"### {c['label']} (solved: {c['solved_rule']})", ""]
        table = []
        for r in rows:
            name = LABELS.get(r["method"], f"`{r['method']}`")
            if r.get("error"):
                table.append([name, r["family"], "0", "–", "–", "–", "–", "–", "–", fmt.short(r["error"], 90)])
                continue
            note = "its linkage read from its factorization, re-scored" if r["method"].startswith("peer:") else ""
            table.append([
                name, r["family"], fmt.num(r["n"], kind="int"), fmt.num(r.get("solved"), kind="pct"),
                fmt.num(r.get("error_median")), fmt.num(r.get("error_p90")), fmt.num(r.get("nfev_median"), kind="int"),
                fmt.num(r.get("ms_median"), kind="ms"), fmt.num(r.get("speed_ratio"), kind="x"), note,
            ])  # fmt: skip
        lines += fmt.md_table(header, table) + [""]
    lines += [_peer_target(by_case), ""]
    return lines


def _peer_target(by_case: dict) -> str:
    rows = {r["method"]: r for r in by_case.get("motion-n3", [])}
    a, p = rows.get("analytic"), rows.get("peer:rational-linkages-motion")
    if not a or a.get("error") or not a.get("ms_median"):
        return "Target (`analytic` solves 3 poses to round-off at >= 10x the peer's speed): not measured (no analytic row)."
    if not p or p.get("error") or not p.get("ms_median"):
        why = (p or {}).get("error") or "no peer row"
        return f"Target (`analytic` at >= 10x the peer's speed): peer not measured ({fmt.short(why, 90)})."
    x = p["ms_median"] / a["ms_median"]
    ok = x >= TARGET_PEER_SPEEDUP and (a.get("solved") or 0) >= 0.99
    return (
        f"Target (`analytic` solves 3 poses to round-off at >= 10x the peer's speed): {'met' if ok else 'missed'}"
        f" ({fmt.num(a.get('solved'), kind='pct')} solved, {fmt.num(a['ms_median'], kind='ms')} ms against the peer's"
        f" {fmt.num(p['ms_median'], kind='ms')} ms per call: {fmt.num(x, kind='x')})."
    )


__all__ = ["motion_cases", "sections"]
