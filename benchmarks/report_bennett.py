"""The paper task's part of table.md: the main table, the paper's reported rows, the cross-case grids,
one table per case, and its lines of the targets section (the files and figures: :mod:`benchmarks.report`,
:mod:`benchmarks.report_plots`)."""

from __future__ import annotations

from .report_format import label, md_table, num, short, sorted_rows
from .suite.bennett.scoring import NOISY_RECOVERED

# The paper's Table I (validation set, mean +- std over 10 runs), reported, not measured here.
PAPER_ROWS = [
    # method, params, Param-MAE, a12-MAE, alpha12-MAE, Traj-MAE (decoder output), Vel-MAE
    ("O-ConNet (Full)", "5.00M", "0.276 ± 0.077", "0.0063 ± 0.0013", "0.316 ± 0.063", "0.145 ± 0.018", "0.017 ± 0.002"),
    ("MLP-Direct", "0.11M", "0.331 ± 0.047", "0.0141 ± 0.0025", "0.550 ± 0.043", "–", "–"),
    ("PointNet-Only", "0.48M", "0.554 ± 0.103", "0.0161 ± 0.0015", "0.719 ± 0.066", "–", "–"),
    ("LSTM-Seq2Seq", "3.25M", "0.790 ± 0.152", "0.0234 ± 0.0084", "0.875 ± 0.043", "1.230 ± 0.138", "0.181 ± 0.032"),
]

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


def bennett_cases(cfg: dict) -> list[dict]:
    """The run's cases of the paper's task (config.json entries), the main one first."""
    return [c for c in cfg["cases"] if c.get("task", "bennett") == "bennett"]


def main_row(r) -> list[str]:
    if r.get("error"):
        return [label(r), r["family"], str(r["n"]), f"error: {short(r['error'])}"] + [""] * (len(TABLE_COLUMNS) - 4)
    sd = lambda k: r.get(k + "_std")  # noqa: E731
    ratio = num(r.get("speed_ratio"), sd("speed_ratio"), "x")
    return [
        label(r),
        r["family"],
        str(r["n"]),
        num(r["a12_mae"], sd("a12_mae")),
        num(r["alpha12_mae"], sd("alpha12_mae")),
        num(r["param_mae"], sd("param_mae")),
        num(r["kin_traj_mae"], sd("kin_traj_mae")),
        num(r["fit_median"], sd("fit_median")),
        num(r["fit_p95"], sd("fit_p95")),
        num(r["solved_1e-06"], sd("solved_1e-06"), "pct"),
        num(r["solved_1e-09"], sd("solved_1e-09"), "pct"),
        num(r["nfev_median"], None, "int"),
        num(r["ms_single"], sd("ms_single"), "ms"),
        num(r["ms_batched"], sd("ms_batched"), "ms"),
        ratio,
    ]


def tables(result) -> list[str]:
    """The paper's task: main table, the paper's reported rows, the cross-case grids, one table per case."""
    summary = result.summary
    cases = bennett_cases(result.config)
    main_key = cases[0]["key"]
    lines = []
    main = [r for r in summary if r["case"] == main_key]
    lines += [f"## Main table: {cases[0]['label']} (the paper's protocol)", ""]
    lines += md_table(TABLE_COLUMNS, [main_row(r) for r in sorted_rows(main)])
    lines += [""] + _notes(result, main)
    lines += ["", "### Reported in the paper (Table I, validation set, mean ± std over 10 runs; not measured here)", ""]
    lines += md_table(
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
        lines += md_table(TABLE_COLUMNS, [main_row(r) for r in sorted_rows(rows)])
        lines.append("")
        if c["twin_aware"]:
            strict = [
                f"`{r['method']}` {num(r['alpha12_mae_strict'])}"
                for r in sorted_rows(rows)
                if r.get("alpha12_mae_strict") is not None
            ]
            lines += [
                "Twin-sensitive alpha12-MAE (against the true twin only; the waypoints' velocity columns can tell the"
                " twins apart, the fit cannot): " + ", ".join(strict) + ".",
                "",
            ]
    return lines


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
            f" success, {num(ref_solved, kind='pct')} solved at 1e-9) / ms per problem of the row (batched where the"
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


def targets(result) -> list[str]:
    """The paper task's lines of the targets section (DESIGN.md section 6): the analytic inverse's rate and
    the learned priors' success, error, speed ratio and times on the main case."""
    cfg = result.config
    paper = bennett_cases(cfg)
    main = {r["method"]: r for r in result.summary if paper and r["case"] == paper[0]["key"]}
    lines = []
    a = main.get("analytic")
    if a and not a.get("error") and a.get("ms_batched"):
        rate = 1e3 / a["ms_batched"]
        lines.append(
            f"- analytic inverse: {rate:,.0f} problems/s batched (target >= 100,000: {'met' if rate >= 1e5 else 'NOT met'});"
            f" solved at 1e-9: {num(a['solved_1e-09'], kind='pct')}, median parameter error {num(a['param_err_median'])}."
        )
    for name in ("oconnet+lm", "atlas+lm", "sb3_sac+lm"):
        r = main.get(name)
        if not r:
            continue
        if r.get("error"):
            lines.append(f"- `{name}`: not run ({short(r['error'], 100)}).")
            continue
        ok_n = r["n"] >= 2000
        s = r["solved_1e-09"] or 0.0
        med = r["param_err_median"]
        ratio = r.get("speed_ratio")
        checks = [
            f"{r['n']} problems{'' if ok_n else ' (target asks 2,000)'}",
            f"solved at 1e-9 {num(s, kind='pct')} ({'met' if s >= 0.999 else 'NOT met'}, >= 99.9 %)",
            f"median parameter error {num(med)} ({'met' if med is not None and med <= 1e-9 else 'NOT met'}, <= 1e-9)",
            f"speed ratio {num(ratio, kind='x')} vs `{r.get('ratio_ref')}` ({'met' if ratio and ratio >= 100 else 'NOT met'}, >= 100x)",
            f"{num(r['ms_single'], kind='ms')} ms single (<= 2), {num(r['ms_batched'], kind='ms')} ms batched (<= 0.1)",
        ]
        lines.append(f"- `{name}`: " + "; ".join(checks) + ".")
    return lines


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
    names = [r["method"] for r in sorted_rows([r for r in result.summary if r["case"] == cases[0]["key"]])]
    lines = []
    clean = [c for c in cases if c["protocol"] != "noisy"]
    if len(clean) > 1:
        head = ["method"] + [c["key"] + _case_flag(c) for c in clean]
        rows = _case_grid(
            names, clean, by, lambda r: f"{num(r['solved_1e-09'], kind='pct')} / {num(r['param_mae'])} (n={r['n']})"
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
        lines += md_table(head, rows) + [""]
    noisy = [c for c in cases if c["protocol"] == "noisy"]
    if noisy:
        head = ["method"] + [f"noise {c['noise']:g}" for c in noisy]
        rows = _case_grid(
            names,
            noisy,
            by,
            lambda r: f"{num(r['param_err_median'])} / {num(r['param_mae'])} / {num(r['recovered'], kind='pct')}",
        )
        lines += [
            f"## Error against noise (N = {noisy[0]['n_waypoints']}): median parameter error / Param-MAE / recovered (error <= {NOISY_RECOVERED:g})",
            "",
            "Noise: Gaussian, on the waypoint positions, std = level x the problem's trajectory size (its circle radius).",
            "",
        ]
        lines += md_table(head, rows) + [""]
    return lines


def _case_flag(c) -> str:
    if c["twin_aware"]:
        return " (twin-aware)"
    return " (alpha12 not fixed by positions)" if not c.get("positions_fix_alpha", True) else ""
