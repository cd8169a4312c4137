"""The bench's section for another family's paper task (``ocon bench --mechanisms goldberg5r``, also
``bricard-line`` / ``bricard-plane``).

Reads the summary :func:`benchmarks.synthesis.run_family` returns and writes ``<family>/results.csv.gz``
(one row per method x problem x timing mode), ``<family>/summary.json`` and the markdown section that
table.md holds (after Bennett's when both ran). Speed ratios are measured in the same run: each method's
median time per call and batched time per problem against ``de``'s per call.
"""

from __future__ import annotations

import json
from pathlib import Path

from ocon_env.files import write_bytes_atomic

from . import report_format as fmt
from .report import write_csv
from .suite.plan import json_default

FAMILY_CSV_COLUMNS = ("mechanism", "method", "family", "timing", "problem", "fit", "success", "nfev", "wall_ms", "n_solutions", "message")  # fmt: skip
"""<family>/results.csv.gz: timing "batched" (one call for all of a method's problems; wall_ms is the
call's time / problems) or "single" (one call per problem)."""
TARGET_SOLVED = 0.99
TARGET_SPEEDUP = 50.0
"""Issues 20 and 21's targets for ``oconnet+lm``: >= 99 % solved at 1e-9, >= 50x faster than DE per call and
batched (on Bricard DE runs to a budget, so its time and these ratios are lower bounds)."""


def write_family(summary: dict, out: Path) -> list[Path]:
    """The family's files under ``out / <mechanism>``; returns them."""
    folder = Path(out) / summary["mechanism"]
    folder.mkdir(parents=True, exist_ok=True)
    files = [write_csv(summary["rows"], folder / "results.csv.gz", FAMILY_CSV_COLUMNS)]
    text = json.dumps({k: v for k, v in summary.items() if k != "rows"}, indent=2, default=json_default)
    files.append(write_bytes_atomic(folder / "summary.json", text.encode()))
    return files


def family_section(summary: dict) -> str:
    """The markdown section of one family's paper task."""
    mech, agg = summary["mechanism"], summary["methods"]
    de = agg.get("de", {}).get("single_ms")
    lines = [
        f"## {mech}: the paper's task (`agents.synthesize(..., mechanism={mech!r})`)",
        "",
        f"{summary['problems_note']} Solved: fit <= 1e-9 (`agents.result.SUCCESS_FIT`), scored by "
        f"`ocon_env.protocol.Protocol({mech!r}, c99)`. Per call: median wall time of one `synthesize` call on "
        "one problem; batched: one call on all of the method's problems, its time / problems. Speed-ups are "
        "against `de` per call, in this run.",
        "",
    ]
    header = ["method", "family", "problems", "solved", "median fit", "median nfev", "ms / call", "ms / problem batched", "x DE (call)", "x DE (batched)", "note"]  # fmt: skip
    rows = []
    for name, a in agg.items():
        if a.get("error"):
            rows.append([f"`{name}`", a["family"], "0", "–", "–", "–", "–", "–", "–", "–", fmt.short(a["error"], 90)])
            continue
        single, batched = a.get("single_ms"), a.get("batched_ms")
        rows.append([
            f"`{name}`", a["family"], fmt.num(a["problems"], kind="int"), fmt.num(a["solved"], kind="pct"),
            fmt.num(a["median_fit"]), fmt.num(a["median_nfev"], kind="int"), fmt.num(single, kind="ms"),
            fmt.num(batched, kind="ms"), fmt.num(de / single if de and single else None, kind="x"),
            fmt.num(de / batched if de and batched else None, kind="x"), fmt.short(a.get("note", ""), 90),
        ])  # fmt: skip
    lines += fmt.md_table(header, rows)
    lines += ["", _targets(agg, de)]
    if "analytic" in agg and agg["analytic"].get("solutions"):
        counts = agg["analytic"]["solutions"]
        text = ", ".join(f"{k}: {v}" for k, v in sorted(counts.items(), key=lambda kv: int(kv[0])))
        lines += ["", f"Exact solutions per problem (`analytic`'s `solutions`; the inverse is not unique): {text}."]
    return "\n".join(lines) + "\n"


def _targets(agg: dict, de) -> str:
    a = agg.get("oconnet+lm", {})
    if a.get("error") or not a:
        return f"Target (`oconnet+lm` >= 99 % solved, >= 50x DE): not measured ({a.get('error', 'no row')})."
    single, batched = a.get("single_ms"), a.get("batched_ms")
    ok = a["solved"] >= TARGET_SOLVED and all(de and t and de / t >= TARGET_SPEEDUP for t in (single, batched))
    return (
        f"Target (`oconnet+lm` >= 99 % solved, >= 50x DE per call and batched): {'met' if ok else 'missed'} "
        f"({fmt.num(a['solved'], kind='pct')}, {fmt.num(de / single if de and single else None, kind='x')} per call, "
        f"{fmt.num(de / batched if de and batched else None, kind='x')} batched)."
    )


__all__ = ["FAMILY_CSV_COLUMNS", "family_section", "write_family"]
