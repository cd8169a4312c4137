"""The bench's outputs: table.md, results.csv.gz, problems.csv.gz, results.json and the PNG figures.

Reads what :func:`benchmarks.suite.run.run` returns; nothing in the suite imports this module. The path
tables and figures are in :mod:`benchmarks.report_path`. matplotlib is imported inside the figure
functions only.
"""

from __future__ import annotations

import csv
import gzip
import io
import json
from pathlib import Path

import numpy as np

from ocon_env.files import write_bytes_atomic

from . import methods, report_path
from .report_format import FAMILY_COLOURS
from .report_format import label as _label
from .report_format import md_table as _md
from .report_format import num as _num
from .report_format import pyplot as _plt
from .report_format import short as _short
from .report_format import sorted_rows as _sorted
from .suite.bennett.scoring import NOISY_RECOVERED
from .suite.plan import json_default

# The paper's Table I (validation set, mean +- std over 10 runs), reported, not measured here.
PAPER_ROWS = [
    # method, params, Param-MAE, a12-MAE, alpha12-MAE, Traj-MAE (decoder output), Vel-MAE
    ("O-ConNet (Full)", "5.00M", "0.276 ± 0.077", "0.0063 ± 0.0013", "0.316 ± 0.063", "0.145 ± 0.018", "0.017 ± 0.002"),
    ("MLP-Direct", "0.11M", "0.331 ± 0.047", "0.0141 ± 0.0025", "0.550 ± 0.043", "–", "–"),
    ("PointNet-Only", "0.48M", "0.554 ± 0.103", "0.0161 ± 0.0015", "0.719 ± 0.066", "–", "–"),
    ("LSTM-Seq2Seq", "3.25M", "0.790 ± 0.152", "0.0234 ± 0.0084", "0.875 ± 0.043", "1.230 ± 0.138", "0.181 ± 0.032"),
]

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

TABLE_COLUMNS = (
    "method",
    "family",
    "n",
    "a12-MAE",
    "alpha12-MAE",
    "Param-MAE",
    "Kin-Traj-MAE",
    "fit median",
    "fit p95",
    "solved 1e-6",
    "solved 1e-9",
    "FK evals (median)",
    "ms/problem single",
    "ms/problem batched",
    "speed ratio",
)
"""The main table's columns, in order."""

PANEL_METHODS = ("oconnet", "atlas", "atlas_cvx", "sb3_sac", "de", "oconnet+lm", "ref:median")


def bennett_cases(cfg: dict) -> list[dict]:
    """The run's cases of the paper's task (config.json entries), the main one first."""
    return [c for c in cfg["cases"] if c.get("task", "bennett") == "bennett"]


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
        seed = result.config["seeds"][0]
        paper = bennett_cases(result.config)
        if paper:
            main = paper[0]["key"]
            rows = [r for r in result.summary if r["case"] == main]
            files.append(plot_accuracy_time(rows, out / "accuracy_vs_time.png"))
            files.append(plot_solved_fk(result.per_problem, main, seed, out / "solved_vs_fk_evals.png"))
            files.append(
                plot_trajectories(result.per_problem, result.problem_sets[(main, seed)], out / "trajectories.png")
            )
            noisy = [r for r in result.summary if r["protocol"] == "noisy"]
            if noisy:
                files.append(plot_noise(noisy, out / "error_vs_noise.png"))
        if has_path:
            files += report_path.figures(result, out)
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


def main_row(r) -> list[str]:
    if r.get("error"):
        return [_label(r), r["family"], str(r["n"]), f"error: {_short(r['error'])}"] + [""] * (len(TABLE_COLUMNS) - 4)
    sd = lambda k: r.get(k + "_std")  # noqa: E731
    ratio = _num(r.get("speed_ratio"), sd("speed_ratio"), "x")
    return [
        _label(r),
        r["family"],
        str(r["n"]),
        _num(r["a12_mae"], sd("a12_mae")),
        _num(r["alpha12_mae"], sd("alpha12_mae")),
        _num(r["param_mae"], sd("param_mae")),
        _num(r["kin_traj_mae"], sd("kin_traj_mae")),
        _num(r["fit_median"], sd("fit_median")),
        _num(r["fit_p95"], sd("fit_p95")),
        _num(r["solved_1e-06"], sd("solved_1e-06"), "pct"),
        _num(r["solved_1e-09"], sd("solved_1e-09"), "pct"),
        _num(r["nfev_median"], None, "int"),
        _num(r["ms_single"], sd("ms_single"), "ms"),
        _num(r["ms_batched"], sd("ms_batched"), "ms"),
        ratio,
    ]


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
        lines += _bennett_tables(result)
    lines += report_path.sections(result)
    lines += _problem_counts(result)
    write_bytes_atomic(path, ("\n".join(lines) + "\n").encode())
    return path


def _bennett_tables(result) -> list[str]:
    """The paper's task: main table, the paper's reported rows, the cross-case grids, one table per case."""
    summary = result.summary
    cases = bennett_cases(result.config)
    main_key = cases[0]["key"]
    lines = []
    main = [r for r in summary if r["case"] == main_key]
    lines += [f"## Main table: {cases[0]['label']} (the paper's protocol)", ""]
    lines += _md(TABLE_COLUMNS, [main_row(r) for r in _sorted(main)])
    lines += [""] + _notes(result, main)
    lines += ["", "### Reported in the paper (Table I, validation set, mean ± std over 10 runs; not measured here)", ""]
    lines += _md(
        (
            "method (reported in the paper)",
            "params",
            "Param-MAE",
            "a12-MAE",
            "alpha12-MAE",
            "Traj-MAE (decoder output)",
            "Vel-MAE",
        ),
        [list(r) for r in PAPER_ROWS],
    )
    lines += [
        "",
        "The paper's Traj-MAE is the decoder's own trajectory; the Kin-Traj-MAE column above is the FK trajectory of the"
        " predicted parameters (the paper's 'Kin' curve), a stricter measure.",
        "",
    ]
    lines += _cross_tables(result)
    for c in cases[1:]:
        rows = [r for r in summary if r["case"] == c["key"]]
        if not rows:
            continue
        title = c["label"] + (
            " (twin-aware: alpha12 and Kin-Traj scored up to the twin {alpha12, pi - alpha12})"
            if c["twin_aware"]
            else (
                " (alpha12 not fixed by positions: both waypoints lie on the base x axis, every alpha12 fits them)"
                if not c.get("positions_fix_alpha", True)
                else ""
            )
        )
        lines += [f"## {title}", ""]
        if c["protocol"] == "noisy":
            lines += [
                "Success here is parameter recovery (solved 1e-6 / 1e-9 = parameter error below that; 'recovered' ="
                f" parameter error <= {NOISY_RECOVERED:g}); 'fit' is against the noisy waypoints the method saw.",
                "",
            ]
        lines += _md(TABLE_COLUMNS, [main_row(r) for r in _sorted(rows)])
        lines.append("")
        if c["twin_aware"]:
            strict = [
                f"`{r['method']}` {_num(r['alpha12_mae_strict'])}"
                for r in _sorted(rows)
                if r.get("alpha12_mae_strict") is not None
            ]
            lines += [
                "Twin-sensitive alpha12-MAE (against the true twin only; the waypoints' velocity columns can tell the"
                " twins apart, the fit cannot): " + ", ".join(strict) + ".",
                "",
            ]
    return lines


def _load(cfg) -> str:
    la = cfg["machine"].get("load_avg_at_start")
    return f"{la[0]:.2f}" if la else "?"


def _notes(result, main) -> list[str]:
    ref = next((r.get("ratio_ref") for r in main if r.get("ratio_ref")), None)
    ref_solved = next((r.get("ratio_ref_solved") for r in main if r.get("ratio_ref")), None)
    notes = [
        "Columns: errors in the dataset's normalized units (a12 = a12n = a12/a23/c99, alpha12 in rad, wrapped);"
        " Param-MAE = mean of the two; Kin-Traj-MAE = mean |FK trajectory of the prediction - true trajectory| over"
        " 64 x 3; fit = RMS distance of the target waypoints to the prediction (the shared scorer, re-scored here for"
        " every method); solved = feasible and fit <= tol; FK evals = the method's own count (nfev); ms/problem"
        " single = one `synthesize` call per problem (mean), batched = one call for all n problems / n (best of up to 3).",
        (
            f"Speed ratio = ms per problem of `{ref}` (the fastest scipy global method among those with the best"
            f" success, {_num(ref_solved, kind='pct')} solved at 1e-9) / ms per problem of the row (batched where the"
            " method has a batch form), shown only where the row solves as many problems (within 0.5 points): equal"
            " success. results.json also has `ert_ratio` (ratio of times per solved problem) for every row."
            if ref
            else "Speed ratio: no scipy global method solved a problem at 1e-9 in this run, so there is no reference."
        ),
        "Problem counts differ by row (n): fast methods run on many problems, global searches on the first few of the"
        " same seeded order (nested sets); see the counts at the end.",
        "Reference rows (DESIGN.md section 4), measured in this run: median parameters, all-zero trajectory (its"
        " Kin-Traj-MAE is the Traj-MAE of predicting zeros), nearest neighbour (`atlas`), nearest neighbour + LM"
        " (`atlas+lm`), analytic inverse; the plain standardized MLP " + _mlp_note(result) + ".",
    ]
    return ["- " + n for n in notes]


def _mlp_note(result) -> str:
    if "ref:mlp" in result.config["methods"]:
        return "is the `ref:mlp` row (ocon_net's shipped 'mlp-reference' checkpoint)"
    return "is not in this table: ocon_net ships no 'mlp-reference' checkpoint (DESIGN.md measured Param-MAE 0.0004 for it)"


def _targets(result) -> list[str]:
    cfg = result.config
    paper = bennett_cases(cfg)
    main = {r["method"]: r for r in result.summary if paper and r["case"] == paper[0]["key"]}
    source = "DESIGN.md section 6" + ("; issue 11 for paths" if report_path.path_cases(cfg) else "")
    lines = [f"## Targets ({source}), measured in this run", ""]
    a = main.get("analytic")
    if a and not a.get("error") and a.get("ms_batched"):
        rate = 1e3 / a["ms_batched"]
        lines.append(
            f"- analytic inverse: {rate:,.0f} problems/s batched (target >= 100,000: {'met' if rate >= 1e5 else 'NOT met'});"
            f" solved at 1e-9: {_num(a['solved_1e-09'], kind='pct')}, median parameter error {_num(a['param_err_median'])}."
        )
    for name in ("oconnet+lm", "atlas+lm", "sb3_sac+lm"):
        r = main.get(name)
        if not r:
            continue
        if r.get("error"):
            lines.append(f"- `{name}`: not run ({_short(r['error'], 100)}).")
            continue
        ok_n = r["n"] >= 2000
        s = r["solved_1e-09"] or 0.0
        med = r["param_err_median"]
        ratio = r.get("speed_ratio")
        checks = [
            f"{r['n']} problems{'' if ok_n else ' (target asks 2,000)'}",
            f"solved at 1e-9 {_num(s, kind='pct')} ({'met' if s >= 0.999 else 'NOT met'}, >= 99.9 %)",
            f"median parameter error {_num(med)} ({'met' if med is not None and med <= 1e-9 else 'NOT met'}, <= 1e-9)",
            f"speed ratio {_num(ratio, kind='x')} vs `{r.get('ratio_ref')}` ({'met' if ratio and ratio >= 100 else 'NOT met'}, >= 100x)",
            f"{_num(r['ms_single'], kind='ms')} ms single (<= 2), {_num(r['ms_batched'], kind='ms')} ms batched (<= 0.1)",
        ]
        lines.append(f"- `{name}`: " + "; ".join(checks) + ".")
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


def _case_grid(names, cases, by, cell) -> list[list[str]]:
    """One row per method, one cell per case: ``cell(summary_row)``, '–' where absent, 'error' where it failed."""
    rows = []
    for m in names:
        cells = []
        for c in cases:
            r = by.get((c["key"], m))
            cells.append("–" if r is None else "error" if r.get("error") else cell(r))
        rows.append([f"`{m}`"] + cells)
    return rows


def _cross_tables(result) -> list[str]:
    """Compact views across cases: solved at 1e-9 and Param-MAE per protocol / waypoint count; error vs noise."""
    cases = bennett_cases(result.config)
    by = {(r["case"], r["method"]): r for r in result.summary}
    names = [r["method"] for r in _sorted([r for r in result.summary if r["case"] == cases[0]["key"]])]
    lines = []
    clean = [c for c in cases if c["protocol"] != "noisy"]
    if len(clean) > 1:
        head = ["method"] + [c["key"] + _case_flag(c) for c in clean]
        rows = _case_grid(
            names, clean, by, lambda r: f"{_num(r['solved_1e-09'], kind='pct')} / {_num(r['param_mae'])} (n={r['n']})"
        )
        lines += ["## Across protocols and waypoint counts: solved at 1e-9 / Param-MAE", ""]
        lines += [
            "random-phase: the phase offset is known (given to every method as theta); free-phase: unknown, fit to the"
            " whole cycle, so alpha12 is scored up to the twin {alpha12, pi - alpha12} (twin-aware), which no"
            " phase-free fit can tell apart. Cases marked 'alpha12 not fixed by positions' (the paper's angles for"
            " N = 2, theta1 = 0 and pi) put both waypoints on the base x axis: every alpha12 with the right a12 fits"
            " them exactly, so 'solved' there says nothing about alpha12, which only the velocity columns carry."
            " Amortized models and the atlas were trained on the paper's fixed phase and N = 3.",
            "",
        ]
        lines += _md(head, rows) + [""]
    noisy = [c for c in cases if c["protocol"] == "noisy"]
    if noisy:
        head = ["method"] + [f"noise {c['noise']:g}" for c in noisy]
        rows = _case_grid(
            names,
            noisy,
            by,
            lambda r: f"{_num(r['param_err_median'])} / {_num(r['param_mae'])} / {_num(r['recovered'], kind='pct')}",
        )
        lines += [
            f"## Error against noise (N = {noisy[0]['n_waypoints']}): median parameter error / Param-MAE / recovered (error <= {NOISY_RECOVERED:g})",
            "",
            "Noise: Gaussian, on the waypoint positions, std = level x the problem's trajectory size (its circle radius).",
            "",
        ]
        lines += _md(head, rows) + [""]
    return lines


def _case_flag(c) -> str:
    if c["twin_aware"]:
        return " (twin-aware)"
    return " (alpha12 not fixed by positions)" if not c.get("positions_fix_alpha", True) else ""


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


# --- figures -----------------------------------------------------------------------------------------


def plot_accuracy_time(rows, path: Path) -> Path:
    """Accuracy against time per problem (log-log), one point per method, coloured by family."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(12, 5))
    for ax, key, ylabel in (
        (axes[0], "param_mae", "Param-MAE (normalized units)"),
        (axes[1], "fit_median", "median waypoint fit"),
    ):
        pts = [r for r in rows if not r.get("error") and r.get(key) is not None and r.get("ms") is not None]
        pts.sort(key=lambda r: (r["ms"], r[key]))
        for k, r in enumerate(pts):
            y = max(r[key], 1e-18)
            x = max(r["ms"], 1e-6)
            ax.scatter(x, y, color=FAMILY_COLOURS.get(r["family"], "k"), s=40, zorder=3)
            dy = (4, -10, 12)[k % 3]  # stagger the labels of neighbouring points
            ax.annotate(r["method"].replace("ref:", ""), (x, y), fontsize=7, xytext=(3, dy), textcoords="offset points")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("ms per problem (batched where the method has a batch form)")
        ax.set_ylabel(ylabel)
        ax.grid(True, which="major", alpha=0.3)
    for fam, col in FAMILY_COLOURS.items():
        axes[0].scatter([], [], color=col, label=fam)
    axes[0].legend(fontsize=8, loc="best")
    fig.suptitle("Accuracy against time per problem (paper protocol; floor 1e-18 for exact zeros)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_solved_fk(per_problem, case_key, seed, path: Path) -> Path:
    """COCO-style: fraction of problems solved (fit <= 1e-9) within x FK evaluations (search, learned prior, exact)."""
    plt = _plt()
    groups: dict = {}
    for r in per_problem:
        if r["case"] == case_key and r["seed"] == seed and r["family"] in ("search", "learned prior", "exact"):
            groups.setdefault(r["method"], []).append(r)
    groups = {
        m: rs for m, rs in groups.items() if any(r["fit"] is not None for r in rs)
    }  # drop methods that did not run
    fig, ax = plt.subplots(figsize=(9, 5.5))
    search_c, prior_c = plt.get_cmap("tab10"), plt.get_cmap("Greens")
    n_prior = sum(methods.family(m) == "learned prior" for m in groups) or 1
    k_s = k_p = 0
    for m, rs in sorted(groups.items()):
        n = len(rs)
        solved = np.sort([max(r["nfev"], 1) for r in rs if r["fit"] is not None and r["feasible"] and r["fit"] <= 1e-9])
        fam = methods.family(m)
        if fam == "exact":
            colour, ls = "black", "-"
        elif fam == "learned prior":
            colour, ls = prior_c(0.45 + 0.5 * k_p / n_prior), "-"
            k_p += 1
        else:
            colour, ls = search_c(k_s % 10), "--"
            k_s += 1
        top = max(solved[-1] if len(solved) else 1, 1) * 3
        xs = np.concatenate([[1], solved, [top]])
        ys = np.concatenate([[0], np.arange(1, len(solved) + 1) / n, [len(solved) / n]])
        ax.step(xs, ys, where="post", label=f"{m} (n={n})", color=colour, ls=ls, lw=1.6)
    ax.set_xscale("log")
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel("FK evaluations (the method's count at termination)")
    ax.set_ylabel("fraction of problems solved (fit <= 1e-9)")
    ax.set_title(
        "Fraction solved against FK evaluations, paper protocol\n(solid green: learned prior, dashed: search, black: analytic)"
    )
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_trajectories(per_problem, problems, path: Path, n_samples: int = 3) -> Path:
    """Fig. 3 style: GT trajectory, the FK ('Kin') curves of several methods, the input waypoints, 3D + projections."""
    from ocon_env import features, scoring

    plt = _plt()
    theta = 2.0 * np.pi * features.traj_frame_indices() / features.N_FRAMES
    theta = np.append(theta, theta[:1])
    preds: dict = {}
    for r in per_problem:
        if r["case"] == problems.case.key and r["seed"] == problems.seed and r["problem"] < n_samples:
            if r["method"] in PANEL_METHODS and r["a12n"] is not None and r["alpha12"] is not None:
                preds.setdefault(r["problem"], {})[r["method"]] = (r["a12n"], r["alpha12"], r["fit"])
    k = min(n_samples, len(problems))
    fig = plt.figure(figsize=(16, 4 * k))
    cmap = plt.get_cmap("tab10")
    colours = {m: cmap(i + 1) for i, m in enumerate(PANEL_METHODS)}
    for i in range(k):
        gt = scoring.joint3(problems.a12n[i], problems.alpha12[i], theta, problems.c99)
        wp = problems.waypoints[i, :, :3]
        curves = [("GT", gt, "k", "-")]
        for m in PANEL_METHODS:
            if m in preds.get(i, {}):
                a, al, fit = preds[i][m]
                fit_s = "–" if fit is None else f"{fit:.1e}"
                curves.append((f"{m} (fit {fit_s})", scoring.joint3(a, al, theta, problems.c99), colours[m], "--"))
        ax = fig.add_subplot(k, 4, 4 * i + 1, projection="3d")
        for name, p, col, ls in curves:
            ax.plot(*p.T, ls, color=col, lw=1.6 if name == "GT" else 1.1, label=name)
        ax.scatter(*wp.T, marker="*", s=120, color="tab:orange", depthshade=False, label="input waypoints")
        ax.set_title(
            f"test row {problems.rows[i]}: a12n={problems.a12n[i]:.4f}, alpha12={np.degrees(problems.alpha12[i]):.1f} deg",
            fontsize=8,
        )
        ax.tick_params(labelsize=6)
        _equal_3d(ax, gt)
        for j, (u, v, name) in enumerate(((0, 1, "XY"), (0, 2, "XZ"), (1, 2, "YZ"))):
            ax2 = fig.add_subplot(k, 4, 4 * i + 2 + j)
            for cname, p, col, ls in curves:
                ax2.plot(p[:, u], p[:, v], ls, color=col, lw=1.6 if cname == "GT" else 1.1)
            ax2.scatter(wp[:, u], wp[:, v], marker="*", s=100, color="tab:orange", zorder=5)
            ax2.set_title(name, fontsize=8)
            if j == 0:
                ax2.legend([c[0] for c in curves], fontsize=6, loc="best")
            ax2.set_aspect("equal", adjustable="datalim")
            ax2.tick_params(labelsize=6)
    fig.suptitle("GT (black), FK trajectories of the predicted parameters ('Kin', dashed), input waypoints (stars)")
    fig.tight_layout()
    fig.savefig(path, dpi=80)  # four 3D + 12 planar panels: 80 dpi keeps it readable at ~250 KB
    plt.close(fig)
    return path


def _equal_3d(ax, points) -> None:
    centre = 0.5 * (points.max(0) + points.min(0))
    half = 0.5 * float(np.max(points.max(0) - points.min(0))) or 1.0
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)


def plot_noise(rows, path: Path) -> Path:
    """Median parameter error against noise level, one line per method."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 5))
    by: dict = {}
    for r in rows:
        if not r.get("error") and r.get("param_err_median") is not None:
            by.setdefault(r["method"], []).append((r["noise"], r["param_err_median"], r["family"]))
    for m, pts in sorted(by.items()):
        pts.sort()
        x, y = [p[0] for p in pts], [max(p[1], 1e-18) for p in pts]
        ax.plot(x, y, "o-", color=FAMILY_COLOURS.get(pts[0][2], "k"), alpha=0.8)
        ax.annotate(m.replace("ref:", ""), (x[-1], y[-1]), fontsize=7, xytext=(3, 0), textcoords="offset points")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("noise std / trajectory size")
    ax.set_ylabel("median parameter error")
    ax.set_title("Parameter error against waypoint noise (colour: family)")
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
