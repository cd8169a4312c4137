"""How the path prior was chosen: its training alternatives, side by side, and the LM basin it lands in.

    python -m benchmarks.path_prior_study --run curve-K8=runs/alt-curve-k8 --run plain-K1=runs/alt-param-k1 ...

For each trained run (its ``last.pt``) or shipped checkpoint, on the same fixed held-out problems
(``ocon_net.path_prior.validation_set``: seed 77000, whole cycle, no noise; N = 6 and N = 8):

* prior alone: the median relative fit of its best-ranked hypothesis (``fit``, DESIGN.md section 8);
* LM basin: the fraction solved (fit <= 1e-9) by LM from the best-ranked hypothesis alone (``lm_batch``,
  1,500 evaluations): the fraction of problems whose first guess lies inside the LM basin;
* prior + LM: ``agents.synthesize_path(method="oconnet+lm")`` on the batch (all K hypotheses, successive
  halving), solved fraction and wall ms per problem (batched).

With ``--atlas SIZE``, nearest-neighbour rows (``agents.path_atlas``) on the same problems: the atlas alone
(the best of its 8 nearest entries), LM from its best-ranked neighbour, ``atlas+lm`` and ``oconnet+atlas+lm``.

Reference rows, measured in the same run on the same problems: LM from one random start (the design
notes' 2-7 % at N = 8), and the median fit of a random design (``agents.path_search.random_start``).
Writes ``study.json`` and ``study.md`` into ``--out``.

``--refinement`` measures instead the learned priors' refinement before and after its passes (issue 23
item 2), in one run on the same problems: ``oconnet+lm``, ``atlas+lm`` and ``oconnet+atlas+lm`` with their
starts ranked by fit and refined in passes ending on a noise floor (``agents.path_refine.refine_passes``,
the methods' defaults) against one pass over every start with no floor (the refinement before), on the
shipped held-out sets at N = 6 and 8 and on noisy generated sets (``--noise``); figures: solved at 1e-9,
median fit, evaluations (median, mean, and all evaluations over the problems solved), CPU and wall ms per
problem of one batched call, and the median wall and CPU ms of single calls. Writes ``refinement.json`` and
``refinement.md``.

    python -m benchmarks.path_prior_study --refinement --problems 40 --atlas 100000 --out benchmarks/results/path-passes
"""

from __future__ import annotations

import argparse
import functools
import json
import shlex
import sys
import time
from pathlib import Path

import numpy as np

LM_EVALS = 1500


def _row(label: str, n: int, **figures) -> dict:
    return {"model": label, "n_waypoints": n, **figures}


def study_checkpoint(label: str, path: str, problems, n: int) -> dict:
    from agents import path_prior as AP
    from agents.path_local import lm_batch
    from agents.path_synthesis import SUCCESS_FIT

    ckpt = str(Path(path) / "last.pt") if Path(path).is_dir() else str(path)
    w = problems.waypoints
    x, fits = AP.ranked_starts(w, "free", "world", ckpt)
    top1 = lm_batch(w, x[:, :1], max_nfev=LM_EVALS)
    t0 = time.perf_counter()
    outs = AP.solve_oconnet_lm(w, timing="free", frame="world", delta=None, rng=None, budget=None, x0=None,
                               checkpoint=ckpt)  # fmt: skip
    wall = (time.perf_counter() - t0) / len(w)
    solved = np.array([o["solutions"][0].fit <= SUCCESS_FIT for o in outs])
    return _row(
        label, n,
        prior_fit_median=float(np.median(fits[:, 0])),
        basin_top1=float(np.mean(top1.fit[:, 0] <= SUCCESS_FIT)),
        prior_lm_solved=float(solved.mean()),
        prior_lm_ms=1e3 * wall,
        prior_lm_nfev_median=float(np.median([o["nfev"] for o in outs])),
    )  # fmt: skip


def study_atlas(size: int, problems, n: int) -> list[dict]:
    """The nearest-neighbour rows beside the priors: the path atlas of ``size`` entries alone (best of its 8
    nearest), LM from its best-ranked neighbour, ``atlas+lm``, and ``oconnet+atlas+lm`` (both sources)."""
    from agents import path_atlas as A
    from agents.path_local import lm_batch
    from agents.path_synthesis import SUCCESS_FIT

    w = problems.waypoints
    x, fits, _ = A.nearest_starts(w, 8, "free", "world", None, size, A.DEFAULT_PRIOR)
    top1 = lm_batch(w, x[:, :1], max_nfev=LM_EVALS)
    rows = [_row(f"nearest neighbour: path atlas, {size:,} entries", n, prior_fit_median=float(np.median(fits[:, 0])),
                 basin_top1=float(np.mean(top1.fit[:, 0] <= SUCCESS_FIT)))]  # fmt: skip
    for label, solve in (("atlas+lm", A.solve_atlas_lm), ("oconnet+atlas+lm", A.solve_oconnet_atlas_lm)):
        t0 = time.perf_counter()
        outs = solve(w, timing="free", frame="world", delta=None, rng=None, budget=None, x0=None, size=size)
        wall = (time.perf_counter() - t0) / len(w)
        rows.append(_row(f"`{label}`, {size:,} entries", n,
                         prior_lm_solved=float(np.mean([o["solutions"][0].fit <= SUCCESS_FIT for o in outs])),
                         prior_lm_ms=1e3 * wall, prior_lm_nfev_median=float(np.median([o["nfev"] for o in outs]))))  # fmt: skip
    return rows


REFINEMENTS = ("before: one pass, no floor", "after: ranked passes, floor")


def _before_options(method: str) -> dict:
    """The options that give a method the refinement before its passes: one pass over every start, no floor."""
    from agents import path_atlas as A
    from agents import path_prior as AP

    if method == "oconnet+lm":
        return dict(passes=((None, AP.ROUNDS),), floor=None)
    if method == "atlas+lm":
        return dict(passes=((None, A.ATLAS_ROUNDS),), floor=None)
    return dict(passes=((None, A.COMBINED_ROUNDS),), second_passes=((None, A.SECOND_ROUNDS),), floor=None)


def _timed(call):
    """(result, wall s, CPU s) of ``call()``: CPU time (this process, one thread) is what the solve costs on a
    machine other jobs share, where wall time also counts their turns."""
    t0, c0 = time.perf_counter(), time.process_time()
    out = call()
    return out, time.perf_counter() - t0, time.process_time() - c0


PRIOR_METHODS = ("oconnet+lm", "atlas+lm", "oconnet+atlas+lm")


def study_refinement(label: str, w: np.ndarray, size: int, single: int, methods=PRIOR_METHODS) -> list[dict]:
    """Rows for one problem set (waypoints (B, N, 3)): each learned-prior method, before and after."""
    from agents import synthesize_path
    from agents.path_synthesis import SUCCESS_FIT

    rows = []
    for method in methods:
        extra = {} if method == "oconnet+lm" else {"size": size}
        synthesize_path(w[:2], method=method, **extra)  # warm-up: model, atlas, any compiled kernel
        for variant in REFINEMENTS:
            opts = extra | (_before_options(method) if variant.startswith("before") else {})
            res, wall, cpu = _timed(functools.partial(synthesize_path, w, method=method, **opts))
            fits = np.array([r.fit for r in res])
            nfev = np.array([r.nfev for r in res])
            solved = fits <= SUCCESS_FIT
            singles = [_timed(functools.partial(synthesize_path, wi, method=method, **opts))[1:] for wi in w[:single]]
            rows.append(dict(
                set=label, n_waypoints=int(w.shape[1]), problems=len(w), method=method, refinement=variant,
                solved=float(solved.mean()), fit_median=float(np.median(fits)),
                nfev_median=float(np.median(nfev)), nfev_mean=float(nfev.mean()),
                nfev_per_solve=float(nfev.sum() / max(int(solved.sum()), 1)),
                floor=int(sum(bool(r.extras.get("floor")) for r in res)),
                batched_cpu_ms=1e3 * cpu / len(w), batched_wall_ms=1e3 * wall / len(w),
                single_wall_ms=float(np.median([s[0] for s in singles])) * 1e3 if singles else None,
                single_cpu_ms=float(np.median([s[1] for s in singles])) * 1e3 if singles else None,
            ))  # fmt: skip
            print(json.dumps(rows[-1]), flush=True)
    return rows


def refinement_markdown(rows: list[dict], command: str) -> str:
    head = ["set", "method", "refinement", "solved 1e-9", "fit median", "evaluations median", "mean",
            "per solve", "floor stops", "batched CPU ms / problem", "wall", "single call wall ms (median)", "CPU"]  # fmt: skip
    lines = [
        "# The learned priors' refinement: ranked passes and a noise floor (issue 23 item 2)",
        "",
        f"`{command}`",
        "",
        "Before: one pass of successive halving over every start, no floor (the refinement until this change; its",
        "jittered copies are now scored too, 16 evaluations). After (the defaults): every start ranked by its fit,",
        "the best 8 (`oconnet+lm`) or 12 refined first (`agents.path_prior.FIRST_ROUNDS`), every start anew by the",
        "old rounds only where that fails; floor: problems whose wide pass lowered the best fit less than 2x, for",
        "which `oconnet+atlas+lm` skips its second pass over the atlas's further entries.",
        "Solved: fit <= 1e-9. Per solve: all evaluations over the set / the problems solved. CPU ms: this process's",
        "CPU time (one thread), the cost on a machine other jobs share; wall ms counts their turns too.",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    for r in rows:

        def num(v, fmt="{:.3g}"):
            return "-" if v is None else fmt.format(v)

        lines.append("| " + " | ".join([
            r["set"], f"`{r['method']}`", r["refinement"], f"{100 * r['solved']:.1f} %", num(r["fit_median"]),
            num(r["nfev_median"], "{:.0f}"), num(r["nfev_mean"], "{:.0f}"), num(r["nfev_per_solve"], "{:.0f}"),
            str(r["floor"]), num(r["batched_cpu_ms"], "{:.0f}"), num(r["batched_wall_ms"], "{:.0f}"),
            num(r["single_wall_ms"], "{:.0f}"), num(r["single_cpu_ms"], "{:.0f}"),
        ]) + " |")  # fmt: skip
    return "\n".join(lines) + "\n"


def refinement_sets(problems: int, noisy: int, noise: tuple[float, ...], ns: tuple[int, ...]):
    """(label, waypoints) of the refinement study: the shipped held-out sets at each N (their first
    ``problems``), and generated noisy sets (seed 4242, ``noisy`` problems) at N = 8 for each noise level."""
    from ocon_env import path_data as PD
    from ocon_net.path_prior import validation_set

    for n in ns:
        _, probs = validation_set(problems, n_waypoints=n)
        yield f"held-out N = {n}", probs.waypoints
    for sigma in noise:
        cfg = PD.ProblemConfig(n_problems=noisy, n_waypoints=8, noise_std=sigma, seed=4242)
        yield f"noisy N = 8, {sigma:g} rho", PD.generate(cfg).waypoints


def references(problems, n: int, seed: int = 0) -> list[dict]:
    from agents.path_local import lm_batch
    from agents.path_search import random_start
    from agents.path_synthesis import SUCCESS_FIT
    from ocon_env import path as P

    gen = np.random.default_rng(seed)
    w = problems.waypoints
    x0 = np.stack([random_start(wi, gen) for wi in w])
    rand_fit = np.array([float(P.fit(xi, wi).fit) for xi, wi in zip(x0, w, strict=True)])
    res = lm_batch(w, x0[:, None], max_nfev=LM_EVALS)
    return [
        _row("ref: random design", n, prior_fit_median=float(np.median(rand_fit))),
        _row("ref: LM from one random start", n, basin_top1=float(np.mean(res.fit[:, 0] <= SUCCESS_FIT))),
    ]


def markdown(rows: list[dict], command: str, n_problems: int) -> str:
    cols = ("prior_fit_median", "basin_top1", "prior_lm_solved", "prior_lm_ms", "prior_lm_nfev_median")
    head = ["model", "N", "prior alone: fit (median)", "LM from top-1: solved", "prior + LM: solved",
            "prior + LM: ms / problem (batched)", "prior + LM: evaluations (median)"]  # fmt: skip
    lines = [
        "# The path prior: training alternatives and the LM basin",
        "",
        f"`{command}`",
        "",
        f"{n_problems} held-out problems per N (seed 77000, whole cycle, no noise); solved: fit <= 1e-9.",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    for r in rows:
        cells = [r["model"], str(r["n_waypoints"])]
        for c in cols:
            v = r.get(c)
            cells.append("-" if v is None else (f"{v:.3g}" if c != "prior_lm_ms" else f"{v:.0f}"))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.path_prior_study", description=__doc__.split("\n\n")[0])
    ap.add_argument("--run", action="append", default=[], metavar="LABEL=PATH",
                    help="a run folder (its last.pt) or a checkpoint file; repeat")  # fmt: skip
    ap.add_argument("--problems", type=int, default=40, help="held-out problems per N")
    ap.add_argument("--n-waypoints", default="6,8")
    ap.add_argument("--out", default="benchmarks/results/path_prior")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--atlas", type=int, action="append", default=[], metavar="SIZE",
                    help="add the nearest-neighbour rows for a path atlas of SIZE entries; repeat")  # fmt: skip
    ap.add_argument("--refinement", action="store_true",
                    help="the learned priors' refinement before and after its passes (module docstring)")  # fmt: skip
    ap.add_argument("--noisy", type=int, default=20, help="--refinement: problems per noisy set")
    ap.add_argument("--noise", default="1e-3,1e-2", help="--refinement: noise levels of the noisy sets (x rho)")
    ap.add_argument("--single", type=int, default=10, help="--refinement: problems timed one call each")
    ap.add_argument("--methods", default=",".join(PRIOR_METHODS), help="--refinement: the methods (comma separated)")
    a = ap.parse_args(argv)
    import torch

    from ocon_net.path_prior import validation_set

    torch.set_num_threads(a.threads)
    command = "python -m benchmarks.path_prior_study " + shlex.join(sys.argv[1:] if argv is None else argv)
    out = Path(a.out)
    if a.refinement:
        size = a.atlas[0] if a.atlas else 1_000_000
        ns = tuple(int(v) for v in a.n_waypoints.split(",") if v)
        noise = tuple(float(v) for v in a.noise.split(",") if v)
        rows = []
        for label, w in refinement_sets(a.problems, a.noisy, noise, ns):
            rows += study_refinement(label, w, size, a.single, tuple(a.methods.split(",")))
        out.mkdir(parents=True, exist_ok=True)
        (out / "refinement.json").write_text(
            json.dumps({"command": command, "atlas": size, "rows": rows}, indent=1) + "\n"
        )
        (out / "refinement.md").write_text(refinement_markdown(rows, command))
        print(refinement_markdown(rows, command))
        return 0
    rows = []
    for n in (int(v) for v in a.n_waypoints.split(",")):
        _, probs = validation_set(a.problems, n_waypoints=n)
        for spec in a.run:
            label, _, path = spec.rpartition("=")
            rows.append(study_checkpoint(label, path, probs, n))
            print(json.dumps(rows[-1]), flush=True)
        for size in a.atlas:
            rows += study_atlas(size, probs, n)
        rows += references(probs, n)
    out.mkdir(parents=True, exist_ok=True)
    (out / "study.json").write_text(json.dumps({"command": command, "rows": rows}, indent=1) + "\n")
    (out / "study.md").write_text(markdown(rows, command, a.problems))
    print(markdown(rows, command, a.problems))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
