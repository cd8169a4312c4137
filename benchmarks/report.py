"""The bench's outputs: table.md, results.csv.gz, problems.csv.gz, results.json and the PNG figures.

Reads what :func:`benchmarks.suite.run.run` returns; nothing in the suite imports this module. This
module writes the files and assembles table.md; the sections are by task (:mod:`benchmarks.report_bennett`,
:mod:`benchmarks.report_path`) and the figures in :mod:`benchmarks.report_plots` (matplotlib imported
inside the figure functions only).
"""

from __future__ import annotations

import csv
import gzip
import io
import json
from pathlib import Path

from ocon_env.files import write_bytes_atomic

from . import report_bennett, report_motion, report_path, report_plots
from .report_bennett import PAPER_ROWS, TABLE_COLUMNS, bennett_cases, main_row
from .suite.plan import json_default

CSV_COLUMNS = (
    "method",
    "family",
    "case",
    "seed",
    "problem",
    "a12_err",
    "alpha12_err",
    "param_err",
    "kin_traj_err",
    "fit",
    "feasible",
    "nfev",
    "wall_ms",
    "message",
)
"""results.csv.gz: one row per method x case x seed x problem (errors in normalized units, alpha12 twin-aware
where the case is). The proposals' parameters are not written: the errors carry the accuracy to 5 digits,
and 2 x 17 digits of noise per row were most of the 11 MB the file used to take."""

PROBLEM_COLUMNS = ("case", "seed", "problem", "test_row", "phase", "true_a12n", "true_alpha12")
"""problems.csv.gz: one row per case x seed x problem, the problem's truth (full precision)."""
PATH_CSV_COLUMNS = ("solved", "fit_own", "fit_clean", "fit_default", "sized_budget", "target", "n_solutions", "design")
"""results.csv.gz columns added after :data:`CSV_COLUMNS` when a run has path cases (empty on the paper's
rows): success by the case's rule, the method's own fit (the ``fit`` column is the bench's re-score),
the fit against the clean waypoints (path-noisy), the shared scorer's fit where the row is scored otherwise
(peers), the budget sized to the wall time (path-shapes), the target's name (path-shapes), distinct solutions returned, and the best design as
12 space-separated numbers at full precision (``ocon_env.path`` flat form), so anyone can re-score it."""
PATH_PROBLEM_COLUMNS = ("set_seed", "set_index", "true_design", "truth_fit")
"""problems.csv.gz columns added when a run has path cases: the generated set (its seed) and position the
problem comes from, the true design (flat, full precision) and its own fit against the waypoints."""


def write_all(result, *, figures: bool = True) -> list[Path]:
    """Every output file of a run (config.json is written by :func:`benchmarks.synthesis.run`)."""
    out = result.out
    has_path = bool(report_path.path_cases(result.config))
    csv_cols = CSV_COLUMNS + (PATH_CSV_COLUMNS if has_path else ())
    problem_cols = PROBLEM_COLUMNS + (PATH_PROBLEM_COLUMNS if has_path else ())
    files = [write_csv(result.per_problem, out / "results.csv.gz", csv_cols)]
    files.append(write_csv(result.per_problem, out / "problems.csv.gz", problem_cols))
    files.append(write_json(result, out / "results.json", csv_cols, problem_cols))
    files.append(write_table(result, out / "table.md"))
    if figures:
        files += report_plots.bennett_figures(result, out)
        if has_path:
            files += report_plots.path_figures(result, out)
    return [f for f in files if f is not None]


# --- files -------------------------------------------------------------------------------------------


_SHORT = ("a12_err", "alpha12_err", "param_err", "kin_traj_err", "fit", "wall_ms")
"""Columns kept to 5 significant digits in the files (errors and times); parameters keep full precision."""
MESSAGE_CHARS = 90


def compact(r: dict) -> dict:
    """A per-problem row as written: errors and times to 5 significant digits, messages shortened."""
    out = dict(r)
    for k in _SHORT:
        v = out.get(k)
        if isinstance(v, float):
            out[k] = float(f"{v:.5g}")
    msg = str(out.get("message") or "")
    out["message"] = msg if len(msg) <= MESSAGE_CHARS else msg[: MESSAGE_CHARS - 3] + "..."
    return out


def write_csv(per_problem: list[dict], path: Path, columns: tuple = CSV_COLUMNS) -> Path:
    """Rows (their ``columns``; duplicates dropped) as gzip-compressed CSV, written atomically.

    The gzip header's time stamp is 0, so equal rows give equal bytes.
    """
    buf = io.StringIO(newline="")
    w = csv.DictWriter(buf, fieldnames=columns, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    seen = set()
    for r in per_problem:
        c = compact(r)
        row = tuple(_csv(c.get(k)) for k in columns)
        if row not in seen:
            seen.add(row)
            w.writerow(dict(zip(columns, row, strict=True)))
    return write_bytes_atomic(path, gzip.compress(buf.getvalue().encode(), compresslevel=9, mtime=0))


def read_csv(path: Path) -> list[dict]:
    """The rows of a bench ``.csv.gz`` file, as strings (the inverse of :func:`write_csv`)."""
    with gzip.open(path, "rt", newline="") as fh:
        return list(csv.DictReader(fh))


def _csv(v):
    if isinstance(v, float):
        return repr(v)
    if v is None:
        return ""
    return v


def write_json(result, path: Path, csv_columns=CSV_COLUMNS, problem_columns=PROBLEM_COLUMNS) -> Path:
    """results.json: aggregates over seeds and per seed (per-problem rows: results.csv.gz, problems.csv.gz).

    Path rows carry the same fields as the paper's (None where they do not apply) plus their own
    (``solved``, ``solved_rule``, ``fit_p90``, ``ms_median``, ``ms_p90``, ...); ``path_columns`` lists
    the path tables' columns when the run has path cases."""
    doc = dict(
        schema="ocon-bench-v2",
        columns=list(TABLE_COLUMNS),
        csv_columns=list(csv_columns),
        problem_columns=list(problem_columns),
        aggregates=result.summary,
        per_seed=result.rows,
    )
    if report_path.path_cases(result.config):
        doc["path_columns"] = list(report_path.PATH_TABLE_COLUMNS)
    text = (
        json.dumps(doc, default=json_default, allow_nan=False, separators=(",", ":"))
        if _finite(doc)
        else json.dumps(doc, default=json_default)
    )
    return write_bytes_atomic(path, text.encode())


def _finite(doc) -> bool:
    try:
        json.dumps(doc, default=json_default, allow_nan=False)
    except ValueError:
        return False
    return True


# --- table.md ---------------------------------------------------------------------------------------


def write_table(result, path: Path) -> Path:
    cfg = result.config
    seeds = cfg["seeds"]
    lines = [
        "# `ocon bench`: amortized against search synthesis on the same held-out problems",
        "",
        f"- command: `{cfg.get('command') or 'ocon bench'}`",
        f"- date: {cfg['date']}; machine: {cfg['machine']['cpu']} ({cfg['machine']['affinity'] or cfg['machine']['cpu_count']} cores usable,"
        f" load average at start {_load(cfg)}); workers: {cfg['config']['workers']} ({cfg['config']['executor']});"
        f" torch threads: {cfg['config'].get('threads') or 'default'}",
        f"- wall time: {cfg['wall_s']:.1f} s (shards: {cfg['shards']['run']} run, {cfg['shards']['reused']} reused)",
    ]
    if cfg.get("dataset"):
        lines.append(
            f"- data: test split of the default dataset ({cfg['dataset']['test_size']} problems), hash `{cfg['dataset']['content_hash'][:12]}`,"
            f" c99 = {cfg['dataset']['c99']:.4f}; seeds: {', '.join(map(str, seeds))}"
            + (" (mean ± std over seeds)" if len(seeds) > 1 else "")
        )
    if report_path.path_cases(cfg):
        lines.append(report_path.data_line(cfg))
    lines += [
        f"- git: `{(cfg.get('git') or {}).get('commit', '?')}`{' (dirty)' if (cfg.get('git') or {}).get('dirty') else ''}",
        "",
    ]
    if cfg.get("agents_error"):
        lines += [f"**The agents package could not be used: {cfg['agents_error']}**", ""]
    lines += _targets(result)
    if bennett_cases(cfg):
        lines += report_bennett.tables(result)
    lines += report_path.sections(result)
    lines += report_motion.sections(result)
    lines += _problem_counts(result)
    write_bytes_atomic(path, ("\n".join(lines) + "\n").encode())
    return path


def _load(cfg) -> str:
    la = cfg["machine"].get("load_avg_at_start")
    return f"{la[0]:.2f}" if la else "?"


def _targets(result) -> list[str]:
    """The targets section: both tasks' lines, the full run's estimate, the wall time."""
    cfg = result.config
    source = "DESIGN.md section 6" + ("; issue 11 for paths" if report_path.path_cases(cfg) else "")
    lines = [f"## Targets ({source}), measured in this run", ""]
    lines += report_bennett.targets(result)
    quick = cfg["config"]["mode"] == "quick"
    lines += report_path.targets(result)
    est = cfg.get("full_run_estimate_s")
    if quick and est:
        lines.append(
            f"- `ocon bench --full` (whole test split, 3 seeds, every protocol x N, global searches on 200 problems):"
            f" about {est / 3600:.1f} h of compute at this run's per-problem times (divide by --workers)."
        )
    lines.append(
        f"- wall time {cfg['wall_s']:.0f} s"
        + (f" (quick target <= 300 s: {'met' if cfg['wall_s'] <= 300 else 'NOT met'})" if quick else "")
        + "."
    )
    return lines + [""]


def _problem_counts(result) -> list[str]:
    cfg = result.config
    counts = cfg["problem_counts"]
    lines = ["## Problems per row", ""]
    quick = cfg["config"]["mode"] == "quick"
    lines.append(
        "Vectorized methods (one call for the whole batch) run on many problems; per-problem methods on fewer, global"
        " searches on the fewest."
        + (
            " In --quick, global searches other than `de` run on the main case only."
            if quick and bennett_cases(cfg)
            else ""
        )
        + report_path.counts_note(cfg)
    )
    lines.append("")
    by_n: dict = {}
    for ck, per in counts.items():
        for m, n in per.items():
            by_n.setdefault(ck, {}).setdefault(n, []).append(m)
    for ck, groups in by_n.items():
        parts = [f"{n}: {', '.join(sorted(ms))}" for n, ms in sorted(groups.items(), reverse=True) if n > 0]
        lines.append(f"- {ck}: " + "; ".join(parts))
    return lines + [""]


__all__ = [
    "CSV_COLUMNS",
    "PAPER_ROWS",
    "PATH_CSV_COLUMNS",
    "PATH_PROBLEM_COLUMNS",
    "PROBLEM_COLUMNS",
    "TABLE_COLUMNS",
    "bennett_cases",
    "compact",
    "main_row",
    "read_csv",
    "write_all",
    "write_csv",
    "write_json",
    "write_table",
]
