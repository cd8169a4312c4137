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
"""

from __future__ import annotations

import argparse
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
    a = ap.parse_args(argv)
    import torch

    from ocon_net.path_prior import validation_set

    torch.set_num_threads(a.threads)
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
    command = "python -m benchmarks.path_prior_study " + shlex.join(sys.argv[1:] if argv is None else argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "study.json").write_text(json.dumps({"command": command, "rows": rows}, indent=1) + "\n")
    (out / "study.md").write_text(markdown(rows, command, a.problems))
    print(markdown(rows, command, a.problems))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
