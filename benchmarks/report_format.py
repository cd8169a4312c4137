"""Formatting shared by the report's tables and figures (both tasks): numbers, markdown tables, row
labels and order, family colours, matplotlib (imported on first use only)."""

from __future__ import annotations

import math

from . import methods

FAMILY_COLOURS = {
    "exact": "black",
    "learned prior": "tab:green",
    "amortized": "tab:blue",
    "RL": "tab:purple",
    "search": "tab:red",
    "peer": "tab:orange",
    "reference": "tab:gray",
}


def num(v, std=None, kind="g") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    if kind == "pct":
        s = f"{100 * v:.1f} %" if v < 0.9995 or v == 1 else f"{100 * v:.2f} %"
        if std:
            s += f" ± {100 * std:.1f}"
        return s
    if kind == "int":
        return f"{v:,.0f}"
    if kind == "ms":
        s = f"{v:,.0f}" if v >= 1000 else f"{v:.3g}" if v >= 0.01 else f"{v:.2e}"
    elif kind == "x":
        s = f"{v:,.0f}x" if v >= 10 else f"{v:.2g}x"
    else:
        s = f"{v:.3g}" if (v == 0 or 1e-3 <= abs(v) < 1e4) else f"{v:.2e}"
    if std:
        s += f" ± {std:.2g}"
    return s


def sorted_rows(rows, task: str = "bennett"):
    """Rows in the registry's display order (``benchmarks.methods.display_key``)."""
    return sorted(rows, key=lambda r: methods.display_key(r["method"], task))


def label(r, task: str = "bennett") -> str:
    name = f"`{r['method']}`"
    if task == "path":
        return methods.PATH_REFERENCES.get(r["method"], methods.PEER_ROWS.get(r["method"], name))
    if r["method"] in methods.REFERENCE_LABELS:
        name += f" ({methods.REFERENCE_LABELS[r['method']]})"
    if r["method"] in methods.REFERENCES:
        name = methods.REFERENCES[r["method"]]
    return name


def short(msg: str, n: int = 140) -> str:
    msg = " ".join(str(msg).split()).replace("|", "/")
    return msg if len(msg) <= n else msg[: n - 1] + "…"


def md_table(header, rows) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return lines


def pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt
