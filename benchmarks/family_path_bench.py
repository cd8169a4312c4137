"""Path synthesis of a family other than Bennett (issue 20 item 7): solved fraction, time per call, DOF.

    python -m benchmarks.family_path_bench --problems 50 --out benchmarks/results/family-path
    OPENBLAS_NUM_THREADS=1 python -m benchmarks.family_path_bench --ground 1 3 --methods multistart_lm --problems 30
    OPENBLAS_NUM_THREADS=1 python -m benchmarks.family_path_bench --mechanism bricard-line --n 9 --problems 10

``--ground`` runs each listed ground of the family (``ocon_env.placed.reground``: the point on link 3 counted
from it); a run other than the family's own ground, or another family, writes
``family_path_<mechanism>_ground<g...>.{json,md}`` beside the default files. On a shared machine set
``OPENBLAS_NUM_THREADS=1``: the LM's batched SVDs took 200x longer with the default thread count on 2 busy
cores (measured: 10.6 s against 0.046 s for 16 SVDs of 135 x 72).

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


def _problems(mechanism, n: int, count: int, seed: int) -> list[dict]:
    from ocon_env.family_path_env import random_problem

    rng = np.random.default_rng(seed + n)
    return [random_problem(mechanism, rng, n) for _ in range(count)]


def dof_rows(mechanism, count: int, seed: int, ns=range(5, 10)) -> list[dict]:
    """Rank / nullity of the world + free Jacobian at true designs, N in ``ns`` (module docstring); ``mechanism``
    may be a relabeled loop (``ocon_env.placed.reground``)."""
    from agents import family_path_lm as L
    from agents.family_path_synthesis import jacobian_rank
    from ocon_env import mechanisms

    m = mechanisms.get(mechanism)
    hold = L.gauge(m, m.coupler_link)
    rows = []
    for n in ns:
        ranks, nulls, held, smallest = [], [], [], []
        for pr in _problems(m, n, count, seed + 1000):
            out = jacobian_rank(m, pr["x"], pr["theta"], pr["wp"])
            ranks.append(out["rank"])
            nulls.append(out["nullity"])
            smallest.append(out["smallest"])
            if hold is not None:  # nullity with the gauge column removed
                sv, _ = L.scaled_svd(np.delete(_jac(m, pr), hold, axis=1))
                held.append(_jac(m, pr).shape[1] - 1 - int(np.sum(sv > L.RANK_RTOL)))
        unknowns = m.shape_space.size + 10 + n
        rows.append(dict(n=n, equations=3 * n, unknowns=unknowns, rank=[min(ranks), max(ranks)],
                         nullity=[min(nulls), max(nulls)], smallest_singular=float(np.median(smallest)),
                         nullity_gauge_held=None if not held else [min(held), max(held)], problems=count))  # fmt: skip
    return rows


def _jac(m, pr) -> np.ndarray:
    from agents import family_path_lm as L
    from ocon_env import family_path as FP
    from ocon_env import path as P

    canon = P.canonicalize(pr["wp"])
    return L.jacobian(m, canon.points, np.r_[FP.to_canonical(m, canon, pr["x"]), pr["theta"]], m.coupler_link)


def solve_rows(mechanism, methods, ns, count: int, seed: int, options=None, on_row=None) -> tuple[list[dict], float]:
    """(one row per method x N, the atlas build time in s (0 when atlas+lm is not run)); ``mechanism`` may be
    a relabeled loop; ``options`` go to every call (e.g. ``starts``); ``on_row(rows)`` runs after each row (the
    report is written as it grows, so a run cut short keeps its finished rows)."""
    from tqdm import tqdm

    import agents
    from agents import family_path_synthesis as F
    from ocon_env import mechanisms
    from ocon_env.placed import unground

    m = mechanisms.get(mechanism)
    family, ground = unground(m)
    options = dict(options or {})
    build = 0.0
    if "atlas+lm" in methods:
        t0 = time.perf_counter()  # the default atlas, built before any timed call
        F.atlas(family.name, ground, m.coupler_link, options.get("atlas_size", 8192), 0)
        build = time.perf_counter() - t0
    rows = []
    for n in ns:
        problems = _problems(m, n, count, seed)
        for method in methods:
            fits, walls, nfev, starts = [], [], [], []
            for i, pr in enumerate(tqdm(problems, desc=f"{method} ground {ground} N={n}", file=sys.stderr)):
                res = agents.synthesize_path(pr["wp"], method, mechanism=family.name, ground=ground, rng=seed + i,
                                             **options)  # fmt: skip
                fits.append(res.fit)
                walls.append(res.wall_time)
                nfev.append(res.nfev)
                starts.append(res.extras["starts"])
            fits = np.array(fits)
            rows.append(dict(
                method=method, ground=ground, n=n, problems=count, solved=int(np.sum(fits <= F.SUCCESS_FIT)),
                solved_fraction=float(np.mean(fits <= F.SUCCESS_FIT)), median_fit=float(np.median(fits)),
                mean_s=float(np.mean(walls)), median_s=float(np.median(walls)), max_s=float(np.max(walls)),
                mean_nfev=float(np.mean(nfev)), mean_starts=float(np.mean(starts)),
            ))  # fmt: skip
            if on_row is not None:
                on_row(rows)
    return rows, build


def markdown(rows: list[dict], dof: dict, build: float, mechanism: str, command: str) -> str:
    """The report: the solve table (one row per method x ground x N) and a DOF table per ground."""
    lines = [
        f"# Path synthesis, {mechanism} (world frame, free timing)", "", f"`{command}`", "",
        "| method | ground | N | problems | solved at 1e-9 | median fit | s / call (mean) | median | max | evaluations "
        "| starts |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]  # fmt: skip
    for r in rows:
        lines.append(
            f"| {r['method']} | {r['ground']} | {r['n']} | {r['problems']} | {r['solved']} "
            f"({100 * r['solved_fraction']:.0f} %) | {r['median_fit']:.2g} | {r['mean_s']:.2f} | {r['median_s']:.2f} | "
            f"{r['max_s']:.2f} | {r['mean_nfev']:.0f} | {r['mean_starts']:.0f} |"
        )
    if build:
        lines += ["", f"atlas built once in {build:.1f} s, before the timed calls."]
    for ground, table in dof.items():
        lines += ["", f"## DOF: the world + free Jacobian at true designs, ground link {ground}, point on link 3", "",
                  "| N | equations 3N | unknowns k + 10 + N | rank | nullity | median smallest singular value | "
                  "nullity, gauge held |", "|---|---|---|---|---|---|---|"]  # fmt: skip
        for d in table:
            held = "-" if d["nullity_gauge_held"] is None else "..".join(map(str, sorted(set(d["nullity_gauge_held"]))))
            lines.append(
                f"| {d['n']} | {d['equations']} | {d['unknowns']} | {'..'.join(map(str, sorted(set(d['rank']))))} | "
                f"{'..'.join(map(str, sorted(set(d['nullity']))))} | {d['smallest_singular']:.1e} | {held} |"
            )
    lines += ["", "Rank: singular values of the column-scaled Jacobian above 1e-10 of the largest "
              "(agents.family_path_lm.RANK_RTOL: exact null directions read 2e-13 .. 1e-11). Goldberg 5R, own ground: "
              "the null direction at every N moves alpha and the base pose together and nothing else (a point on link "
              "3 moves against the ground as a link of Bennett B (beta, gamma), and alpha only re-places frame 0); "
              "another ground has its own gauge, measured (agents.family_path_lm.measured_gauge), or none. Bricard: "
              "the closure LM's Jacobian (15N x (k + 10 + 6N), the same nullity)."]  # fmt: skip
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--mechanism", default="goldberg5r")
    p.add_argument("--ground", type=int, nargs="+", default=None, help="ground links (default: the family's own, n)")
    p.add_argument("--problems", type=int, default=50, help="problems per N (default 50)")
    p.add_argument("--n", type=int, nargs="+", default=[7, 8], help="waypoint counts (default 7 8)")
    p.add_argument("--methods", nargs="+", default=None, help="default: every family path method")
    p.add_argument("--starts", type=int, default=None, help="starts per call (default: the method's)")
    p.add_argument("--dof-problems", type=int, default=10, help="problems per N of the DOF table (default 10)")
    p.add_argument("--dof-n", type=int, nargs="+", default=[5, 6, 7, 8, 9], help="N of the DOF table (default 5..9)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=Path("benchmarks/results/family-path"))
    p.add_argument("--stem", default=None, help="report file name without suffix (default: from mechanism and ground)")
    ns = p.parse_args(argv)
    from agents.family_path_synthesis import METHODS
    from ocon_env import mechanisms
    from ocon_env.placed import reground

    family = mechanisms.get(ns.mechanism)
    grounds = ns.ground or [family.n_joints]
    command = "python -m benchmarks.family_path_bench " + shlex.join(sys.argv[1:] if argv is None else argv)
    options = {} if ns.starts is None else {"starts": ns.starts}
    own = family.name == "goldberg5r" and grounds == [family.n_joints]
    stem = ns.stem or ("family_path" if own else f"family_path_{family.name}_ground{'-'.join(map(str, grounds))}")
    ns.out.mkdir(parents=True, exist_ok=True)
    dof, rows, build = {}, [], 0.0

    def report(done: list[dict]) -> str:
        text = markdown(rows + done, dof, build, family.name, command)
        doc = dict(command=command, mechanism=family.name, config=vars(ns) | {"out": str(ns.out)}, rows=rows + done,
                   dof={str(g): t for g, t in dof.items()}, atlas_build_s=build)  # fmt: skip
        (ns.out / f"{stem}.json").write_text(json.dumps(doc, indent=1) + "\n")
        (ns.out / f"{stem}.md").write_text(text)
        return text

    for g in grounds:
        m = reground(family, g)
        dof[g] = dof_rows(m, ns.dof_problems, ns.seed, ns.dof_n)
        r, b = solve_rows(m, ns.methods or list(METHODS), ns.n, ns.problems, ns.seed, options, on_row=report)
        rows += r
        build += b
    print(report([]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
