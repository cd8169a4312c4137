"""Single-problem latency: one ``agents.synthesize`` call per problem, as a designer makes them.

    python -m benchmarks.latency [--problems 200] [--de-problems 20] [--json out.json]

Targets (issue 14): ``oconnet+lm`` <= 1 ms per call and >= 50x ``de`` per call; ``analytic`` <= 0.1 ms;
batched figures no worse than the committed bench run. Every method runs on the same held-out test
problems (exact FK features, paper protocol) in one run, interleaved problem by problem so that load
from other jobs on a shared machine falls on all of them alike; medians over problems, plus the
batched ms/problem of the same methods for comparison. torch runs on one thread.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

SINGLE = ("analytic", "oconnet+lm", "atlas+lm", "lm", "oconnet", "de")
BATCHED = ("analytic", "oconnet+lm", "atlas+lm", "oconnet")


def _problems(n: int):
    from ocon_env import dataset, scoring

    ds = dataset.default()
    test = ds.split("test")
    return scoring.features(test.a12n[:n], test.alpha12[:n], ds.c99)


def measure(n_problems: int = 200, n_de: int = 20) -> dict:
    import torch

    import agents

    torch.set_num_threads(1)
    feats = _problems(n_problems)
    methods = [m for m in SINGLE if m in agents.methods()]
    for m in methods:  # burn-in: loads checkpoints, builds the atlas, warms caches
        agents.synthesize(feats[0], method=m, rng=0)
    times: dict[str, list[float]] = {m: [] for m in methods}
    solved: dict[str, list[bool]] = {m: [] for m in methods}
    for i in range(n_problems):
        for m in methods:
            if m == "de" and i >= n_de:
                continue
            t0 = time.perf_counter()
            r = agents.synthesize(feats[i], method=m, rng=i)
            times[m].append(time.perf_counter() - t0)
            solved[m].append(bool(r.fit < 1e-9))
    single = {m: 1e3 * float(np.median(t)) for m, t in times.items()}
    batched = {}
    for m in BATCHED:
        if m in methods:
            agents.synthesize(feats, method=m)
            t0 = time.perf_counter()
            agents.synthesize(feats, method=m)
            batched[m] = 1e3 * (time.perf_counter() - t0) / n_problems
    return {
        "problems": n_problems,
        "de_problems": min(n_de, n_problems),
        "ms_single_median": single,
        "solved_1e-9": {m: float(np.mean(s)) for m, s in solved.items()},
        "ms_batched": batched,
    }


def report(res: dict) -> list[tuple[str, str, str]]:
    s, b = res["ms_single_median"], res["ms_batched"]
    rows = []
    for m, ms in s.items():
        target = {"oconnet+lm": "<= 1 ms", "analytic": "<= 0.1 ms"}.get(m, "")
        if target:
            limit = 1.0 if m == "oconnet+lm" else 0.1
            target += " (met)" if ms <= limit else " (MISSED)"
        rows.append((f"{m}: ms per call (median)", f"{ms:.3f}", target))
    if "de" in s:
        for m in ("oconnet+lm", "analytic", "atlas+lm"):
            if m in s:
                ratio = s["de"] / s[m]
                target = (">= 50x (met)" if ratio >= 50 else ">= 50x (MISSED)") if m == "oconnet+lm" else ""
                rows.append((f"de / {m}, per call", f"{ratio:,.0f}x", target))
    for m, ms in b.items():
        rows.append((f"{m}: ms/problem batched ({res['problems']})", f"{ms:.4f}", ""))
    for m, frac in res["solved_1e-9"].items():
        rows.append((f"{m}: solved at fit 1e-9", f"{100 * frac:.0f} %", ""))
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.latency", description=__doc__.splitlines()[0])
    p.add_argument("--problems", type=int, default=200, help="test problems per method (one call each)")
    p.add_argument("--de-problems", type=int, default=20, help="of those, how many DE solves (about 50 ms each)")
    p.add_argument("--json", default="", help="also write the figures to this JSON file")
    ns = p.parse_args(argv)
    if ns.problems < 1 or ns.de_problems < 1:
        p.error("--problems and --de-problems must be >= 1")
    res = measure(ns.problems, ns.de_problems)
    rows = report(res)
    width = max(len(r[0]) for r in rows)
    print(f"{'measure':<{width}}  {'figure':>12}  target")
    for name, value, target in rows:
        print(f"{name:<{width}}  {value:>12}  {target}")
    if ns.json:
        with open(ns.json, "w") as fh:
            json.dump(res, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
