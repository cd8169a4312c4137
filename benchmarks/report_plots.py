"""The bench's figures, for both tasks (matplotlib imported inside each, through ``report_format.pyplot``).

The paper's task: accuracy against time on the main case, fraction solved against FK evaluations, Fig. 3
style trajectories, error against noise. Path synthesis: median fit against time and fraction solved
against design evaluations, one panel per case, and the path-shapes targets with their best designs.
Both tasks' accuracy-against-time figures are one function, :func:`plot_accuracy_time`, with a panel
per (case, accuracy measure).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from agents.result import SUCCESS_FIT

from . import methods, report_path
from .report_bennett import bennett_cases
from .report_format import FAMILY_COLOURS, pyplot

PANEL_METHODS = ("oconnet", "atlas", "atlas_cvx", "sb3_sac", "de", "oconnet+lm", "ref:median")


@dataclass
class Panel:
    """One panel of :func:`plot_accuracy_time`: rows (summary rows: ``method``, ``family``, ``ms`` and
    ``key``), the accuracy ``key`` they are drawn at, its axis label, the panel's title, and horizontal
    reference lines (y, label or "", line style, colour)."""

    rows: list
    key: str
    ylabel: str
    title: str = ""
    lines: tuple = ()


def plot_accuracy_time(panels: list[Panel], path: Path, *, title: str, xlabel: str, size=(5.2, 4.3), dpi: int = 100):
    """Accuracy against time per problem (log-log), one point per row coloured by family, one panel per
    :class:`Panel` (at most three a row); exact zeros at a floor of 1e-18."""
    plt = pyplot()
    from matplotlib.ticker import NullFormatter

    fig, axes = _axes(plt, len(panels), size)
    for ax, p in zip(axes, panels, strict=True):
        pts = [r for r in p.rows if not r.get("error") and r.get(p.key) is not None and r.get("ms")]
        pts.sort(key=lambda r: (r["ms"], r[p.key]))
        for k, r in enumerate(pts):
            x, y = max(r["ms"], 1e-6), max(r[p.key], 1e-18)
            ax.scatter(x, y, color=FAMILY_COLOURS.get(r["family"], "k"), s=40, zorder=3)
            dy = (4, -10, 12)[k % 3]  # stagger the labels of neighbouring points
            ax.annotate(r["method"].replace("ref:", ""), (x, y), fontsize=7, xytext=(3, dy), textcoords="offset points")
        for y, text, ls, colour in p.lines:
            ax.axhline(max(y, 1e-18), color=colour, lw=0.8 if ls == ":" else 1.0, ls=ls)
            if text:
                ax.annotate(text, (1.0, max(y, 1e-18)), xycoords=("axes fraction", "data"), fontsize=7, ha="right",
                            va="bottom", color=colour)  # fmt: skip
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.xaxis.set_minor_formatter(NullFormatter())  # a narrow log range labels its minor ticks, unreadably
        if p.title:
            ax.set_title(p.title, fontsize=9)
        ax.set_xlabel(xlabel, fontsize=8)
        ax.set_ylabel(p.ylabel, fontsize=8)
        ax.grid(True, which="major", alpha=0.3)
    for fam, col in FAMILY_COLOURS.items():
        axes[0].scatter([], [], color=col, label=fam)
    axes[0].legend(fontsize=7, loc="best")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def _axes(plt, n: int, size=(5.2, 4.3)):
    cols = min(3, n)
    rows = -(-n // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(size[0] * cols, size[1] * rows), squeeze=False)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    return fig, list(axes.flat[:n])


# -- the paper's task -----------------------------------------------------------------------------------


def bennett_figures(result, out: Path) -> list[Path]:
    """The paper task's figures of a run (none without its cases)."""
    paper = bennett_cases(result.config)
    if not paper:
        return []
    seed = result.config["seeds"][0]
    main = paper[0]["key"]
    rows = [r for r in result.summary if r["case"] == main]
    panels = [
        Panel(rows, "param_mae", "Param-MAE (normalized units)"),
        Panel(rows, "fit_median", "median waypoint fit"),
    ]
    files = [
        plot_accuracy_time(
            panels,
            out / "accuracy_vs_time.png",
            size=(6.0, 5.0),
            dpi=110,
            title="Accuracy against time per problem (paper protocol; floor 1e-18 for exact zeros)",
            xlabel="ms per problem (batched where the method has a batch form)",
        ),  # fmt: skip
        plot_solved_fk(result.per_problem, main, seed, out / "solved_vs_fk_evals.png"),
        plot_trajectories(result.per_problem, result.problem_sets[(main, seed)], out / "trajectories.png"),
    ]
    noisy = [r for r in result.summary if r["protocol"] == "noisy"]
    if noisy:
        files.append(plot_noise(noisy, out / "error_vs_noise.png"))
    return files


def plot_solved_fk(per_problem, case_key, seed, path: Path) -> Path:
    """COCO-style: fraction of problems solved (fit <= SUCCESS_FIT) within x FK evaluations (search, learned prior,
    exact)."""
    plt = pyplot()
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
        solved = np.sort(
            [max(r["nfev"], 1) for r in rs if r["fit"] is not None and r["feasible"] and r["fit"] <= SUCCESS_FIT]
        )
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

    plt = pyplot()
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
    plt = pyplot()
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


# -- path synthesis ----------------------------------------------------------------------------------------


def path_figures(result, out: Path) -> list[Path]:
    """The path figures of a run (none without its cases)."""
    cases = report_path.solved_cases(result.config)
    seed = result.config["seeds"][0]
    files = []
    if cases:
        files += [
            plot_path_accuracy_time(result.summary, cases, out / "path_accuracy_vs_time.png"),
            plot_solved_evals(result.per_problem, cases, seed, out / "path_solved_vs_evals.png"),
        ]
    if report_path.shape_cases(result.config):
        files.append(plot_shapes(result, out / "path_shapes.png"))
    return files


def plot_path_accuracy_time(summary, cases, path: Path) -> Path:
    """Median fit against median ms per problem, one panel per path case, one point per row; lines at the
    success fit, the true design's own fit and a random design's."""
    ref = FAMILY_COLOURS["reference"]
    panels = []
    for c in cases:
        rows = [r for r in summary if r["case"] == c["key"]]
        lines = [(SUCCESS_FIT, "", ":", "grey")]
        for name, ls in (("ref:truth", "--"), ("ref:random", "-.")):
            r = next((r for r in rows if r["method"] == name), None)
            if r is not None and r.get("fit_median") is not None:
                lines.append((r["fit_median"], name.replace("ref:", ""), ls, ref))
        panels.append(Panel(rows, "fit_median", "median fit (relative to rho)", c["label"], tuple(lines)))
    return plot_accuracy_time(
        panels, path, xlabel="ms per problem (median; batched where vectorized)",
        title=f"Path synthesis: median fit against time per problem (dotted: solved at {SUCCESS_FIT:g}; dashed: the"
        " true design's own fit; dash-dot: a random design; floor 1e-18)",
    )  # fmt: skip


def plot_solved_evals(per_problem, cases, seed, path: Path) -> Path:
    """Fraction of problems solved (the case's rule) within x design evaluations, one panel per path case."""
    plt = pyplot()
    fig, axes = _axes(plt, len(cases))
    cmap = plt.get_cmap("tab10")
    for ax, c in zip(axes, cases, strict=True):
        groups: dict = {}
        for r in per_problem:
            if r["case"] == c["key"] and r["seed"] == seed and r["method"] not in ("ref:truth", "ref:random"):
                groups.setdefault(r["method"], []).append(r)
        for k, (m, rs) in enumerate(sorted(groups.items(), key=lambda kv: methods.display_key(kv[0], "path"))):
            n = len(rs)
            solved = np.sort([max(r["nfev"], 1) for r in rs if r["solved"]])
            fam = methods.family(m, "path")
            ls = "-" if fam in ("learned prior", "amortized", "RL") else ":" if fam == "reference" else "--"
            top = max(max((r["nfev"] for r in rs), default=1), solved[-1] if len(solved) else 1, 1) * 2
            xs = np.concatenate([[1], solved, [top]])
            ys = np.concatenate([[0], np.arange(1, len(solved) + 1) / n, [len(solved) / n]])
            ax.step(xs, ys, where="post", label=f"{m} (n={n})", color=cmap(k % 10), ls=ls, lw=1.5)
        ax.set_xscale("log")
        ax.set_ylim(-0.02, 1.02)
        ax.set_title(c["label"], fontsize=9)
        ax.set_xlabel("design evaluations (the method's count)", fontsize=8)
        ax.set_ylabel(f"fraction solved ({c.get('solved_rule', '')})", fontsize=7)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=6, loc="upper left")
    fig.suptitle("Path synthesis: fraction solved against design evaluations (dashed: searches; dotted: reference)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def plot_shapes(result, path: Path) -> Path:
    """For each target, the best design found (lowest fit over rows and wall times) traced over the cycle,
    against the target points, in 3D (one panel per target)."""
    from ocon_env import path as P

    cfg = result.config
    targets = report_path.shape_targets(cfg)
    cases = report_path.shape_cases(cfg)
    seed = cfg["seeds"][0]
    keys = {c["key"]: c for c in cases}
    probs = result.problem_sets[(cases[0]["key"], seed)]
    plt = pyplot()
    fig = plt.figure(figsize=(4.2 * len(targets), 4.4))
    theta = np.linspace(0.0, 2.0 * np.pi, 721)
    for k, name in enumerate(targets):
        ax = fig.add_subplot(1, len(targets), k + 1, projection="3d")
        w = probs.waypoints[k]
        best = None
        for r in result.per_problem:
            if r["case"] in keys and r["seed"] == seed and int(r["problem"]) == k and r.get("fit") is not None:
                if r.get("design") and (best is None or r["fit"] < best["fit"]):
                    best = r
        ax.scatter(*w.T, color="black", s=14, label="target points", depthshade=False)
        if best is not None:
            d = P.Design.from_vector(np.array([float(v) for v in best["design"].split()]))
            curve = d.trace(theta)
            ax.plot(*curve.T, color="tab:green", lw=1.3, label="best design's curve")
            wall = "" if best.get("wall_ms") is None else f", {best['wall_ms'] / 1e3:.2g} s"
            ax.set_title(f"{name}: {best['method']}\nfit {best['fit']:.3g}{wall} ({best['case']})", fontsize=8)
            pts = np.vstack([w, curve])
        else:
            ax.set_title(f"{name}: no design", fontsize=9)
            pts = w
        centre, half = pts.mean(axis=0), 0.5 * np.ptp(w, axis=0).max() * 1.6
        ax.set_xlim(centre[0] - half, centre[0] + half)
        ax.set_ylim(centre[1] - half, centre[1] + half)
        ax.set_zlim(centre[2] - half, centre[2] + half)
        ax.tick_params(labelsize=6)
        if k == 0:
            ax.legend(fontsize=7, loc="upper left")
    fig.suptitle(
        "path-shapes: each target's best design (lowest fit over rows and wall times) against its points", y=0.99
    )
    fig.tight_layout(rect=(0.0, 0.0, 1.0, 0.9))  # the top tenth for the suptitle, above the panels' titles
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
