"""Path synthesis of a family other than Bennett (issue 20 item 7): solved fraction, time per call, DOF.

    python -m benchmarks.family_path_bench --problems 50 --out benchmarks/results/family-path

Problems: ``ocon_env.family_path_env.random_problem`` (GoldbergPath-v0's distribution: a shape of the family's
sampler, a point q ~ N(midpoint of link 3, 0.5^2 I) that does not trace a circle, scale log-uniform in
[0.1, 10], a uniform rotation, t ~ N(0, s^2 I), N input angles uniform over the cycle, no noise), N = 7 and
8, ``problems`` each from seed ``seed + N``. Each method of ``agents.family_path_synthesis.METHODS`` runs
through ``agents.synthesize_path(w, method, mechanism=...)`` with its defaults; a problem is solved at a
fit <= 1e-9 (``agents.result.SUCCESS_FIT``, the family's nearest-point scorer). Time per call: wall
seconds of one call (one process; the machine is shared, so the median is printed beside the mean); the
atlas is built once before the timed calls and its build time printed on its own.

DOF: at the true design of ``dof_problems`` generated problems per N = 5..9 (a solution, fit ~1e-16), the
rank and nullity of the world + free Jacobian (3N equations, k + 10 + N unknowns;
``agents.family_path_synthesis.jacobian_rank``), and the nullity left with the family's gauge entry held
(``agents.family_path_lm.gauge``). Writes ``family_path.json`` and ``family_path.md`` into ``out``.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path

import numpy as np


def _problems(mechanism: str, n: int, count: int, seed: int) -> list[dict]:
    from ocon_env.family_path_env import random_problem

    rng = np.random.default_rng(seed + n)
    return [random_problem(mechanism, rng, n) for _ in range(count)]


def dof_rows(mechanism: str, count: int, seed: int) -> list[dict]:
    """Rank / nullity of the world + free Jacobian at true designs, N = 5..9 (module docstring)."""
    from agents import family_path_lm as L
    from agents.family_path_synthesis import jacobian_rank
    from ocon_env import mechanisms

    m = mechanisms.get(mechanism)
    hold = L.gauge(m, m.coupler_link)
    rows = []
    for n in range(5, 10):
        ranks, nulls, held = [], [], []
        for pr in _problems(m.name, n, count, seed + 1000):
            out = jacobian_rank(m, pr["x"], pr["theta"], pr["wp"])
            ranks.append(out["rank"])
            nulls.append(out["nullity"])
            if hold is not None:  # nullity with the gauge column removed
                sv = np.linalg.svd(np.delete(_jac(m, pr), hold, axis=1), compute_uv=False)
                held.append(out["unknowns"] - 1 - int(np.sum(sv > 1e-8 * sv[0])))
        unknowns = m.shape_space.size + 10 + n
        rows.append(dict(n=n, equations=3 * n, unknowns=unknowns, rank=[min(ranks), max(ranks)],
                         nullity=[min(nulls), max(nulls)],
                         nullity_gauge_held=None if not held else [min(held), max(held)], problems=count))  # fmt: skip
    return rows


def _jac(m, pr) -> np.ndarray:
    from agents import family_path_lm as L
    from ocon_env import family_path as FP
    from ocon_env import path as P

    canon = P.canonicalize(pr["wp"])
    return L.jacobian(m, canon.points, np.r_[FP.to_canonical(m, canon, pr["x"]), pr["theta"]], m.coupler_link)


def solve_rows(mechanism: str, methods, ns, count: int, seed: int) -> tuple[list[dict], float]:
    """(one row per method x N, the atlas build time in s)."""
    from tqdm import tqdm

    import agents
    from agents import family_path_synthesis as F
    from ocon_env import mechanisms

    m = mechanisms.get(mechanism)
    t0 = time.perf_counter()
    F.atlas(m.name, m.coupler_link, 8192, 0)  # the default atlas, built before any timed call
    build = time.perf_counter() - t0
    rows = []
    for n in ns:
        problems = _problems(m.name, n, count, seed)
        for method in methods:
            fits, walls, nfev, starts = [], [], [], []
            for i, pr in enumerate(tqdm(problems, desc=f"{method} N={n}", file=sys.stderr)):
                res = agents.synthesize_path(pr["wp"], method, mechanism=m.name, rng=seed + i)
                fits.append(res.fit)
                walls.append(res.wall_time)
                nfev.append(res.nfev)
                starts.append(res.extras["starts"])
            fits = np.array(fits)
            rows.append(dict(
                method=method, n=n, problems=count, solved=int(np.sum(fits <= F.SUCCESS_FIT)),
                solved_fraction=float(np.mean(fits <= F.SUCCESS_FIT)), median_fit=float(np.median(fits)),
                mean_s=float(np.mean(walls)), median_s=float(np.median(walls)), max_s=float(np.max(walls)),
                mean_nfev=float(np.mean(nfev)), mean_starts=float(np.mean(starts)),
            ))  # fmt: skip
    return rows, build


def markdown(rows: list[dict], dof: list[dict], build: float, mechanism: str, command: str) -> str:
    lines = [
        f"# Path synthesis, {mechanism} (world frame, free timing)", "", f"`{command}`", "",
        "| method | N | problems | solved at 1e-9 | median fit | s / call (mean) | median | max | evaluations | starts |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]  # fmt: skip
    for r in rows:
        lines.append(
            f"| {r['method']} | {r['n']} | {r['problems']} | {r['solved']} ({100 * r['solved_fraction']:.0f} %) | "
            f"{r['median_fit']:.2g} | {r['mean_s']:.2f} | {r['median_s']:.2f} | {r['max_s']:.2f} | "
            f"{r['mean_nfev']:.0f} | {r['mean_starts']:.0f} |"
        )
    lines += ["", f"atlas (8192 entries) built once in {build:.1f} s, before the timed calls.", "",
              "## DOF: the world + free Jacobian at true designs", "",
              "| N | equations 3N | unknowns 13 + N | rank | nullity | nullity, gauge (alpha) held |", "|---|---|---|---|---|---|"]  # fmt: skip
    for d in dof:
        held = "-" if d["nullity_gauge_held"] is None else "..".join(map(str, sorted(set(d["nullity_gauge_held"]))))
        lines.append(
            f"| {d['n']} | {d['equations']} | {d['unknowns']} | {'..'.join(map(str, sorted(set(d['rank']))))} | "
            f"{'..'.join(map(str, sorted(set(d['nullity']))))} | {held} |"
        )
    lines += ["", "Rank: singular values above 1e-8 of the largest (the Jacobian's finite-difference columns carry ~4e-11). "
              "The null direction at every N moves alpha and the base pose together and nothing else: a point on "
              "link 3 moves against the ground as a link of Bennett B (beta, gamma), and alpha only re-places frame 0, "
              "so the solution set is a curve through every solution; with alpha held (agents.family_path_lm.gauge) "
              "the rest is finite where the last column reads 0."]  # fmt: skip
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--mechanism", default="goldberg5r")
    p.add_argument("--problems", type=int, default=50, help="problems per N (default 50)")
    p.add_argument("--n", type=int, nargs="+", default=[7, 8], help="waypoint counts (default 7 8)")
    p.add_argument("--methods", nargs="+", default=None, help="default: every family path method")
    p.add_argument("--dof-problems", type=int, default=10, help="problems per N of the DOF table (default 10)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=Path("benchmarks/results/family-path"))
    ns = p.parse_args(argv)
    from agents.family_path_synthesis import METHODS

    command = "python -m benchmarks.family_path_bench " + shlex.join(sys.argv[1:] if argv is None else argv)
    dof = dof_rows(ns.mechanism, ns.dof_problems, ns.seed)
    rows, build = solve_rows(ns.mechanism, ns.methods or list(METHODS), ns.n, ns.problems, ns.seed)
    text = markdown(rows, dof, build, ns.mechanism, command)
    print(text)
    ns.out.mkdir(parents=True, exist_ok=True)
    doc = dict(command=command, mechanism=ns.mechanism, config=vars(ns) | {"out": str(ns.out)}, rows=rows, dof=dof,
               atlas_build_s=build)  # fmt: skip
    (ns.out / "family_path.json").write_text(json.dumps(doc, indent=1) + "\n")
    (ns.out / "family_path.md").write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
