"""Measure the synthesis targets of issue 5 on held-out test problems (not a test; prints figures).

    python -m agents._measure [--n 2000] [--n-alone 300] [--n-de 5] [--seed 0]

Problems: the test split's mechanisms, targets = their exact FK features (``scoring.features``).
Parameter error per problem = max(|a12n error|, |wrapped alpha12 error|) in normalized units.
Times are wall clock (time.perf_counter); on a shared, loaded machine also read the CPU seconds of
this process (time.process_time) printed next to them.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import agents
from agents.problem import default_dataset
from ocon_env import scoring
from ocon_env.metrics import wrap_angle


def _problems(n: int, seed: int):
    ds = default_dataset()
    te = ds.split("test")
    idx = np.random.default_rng(seed).permutation(len(te.a12))[:n]
    a12n = scoring.a12_to_norm(te.a12[idx], ds.c99)
    alpha12 = te.alpha12[idx]
    return a12n, alpha12, scoring.features(a12n, alpha12, ds.c99)


def _err(r, a12n, alpha12):
    return np.maximum(np.abs(np.asarray(r.a12n) - a12n), np.abs(wrap_angle(np.asarray(r.alpha12) - alpha12)))


def _report(name, r, a12n, alpha12, seconds, n, cpu=None):
    e = _err(r, a12n, alpha12)
    fit = np.asarray(r.fit)
    cpu_text = "" if cpu is None else f" (cpu {cpu / n * 1e3:.4f})"
    print(
        f"{name:<28} n={n:<5} solved(fit<1e-9)={np.mean(fit < 1e-9) * 100:7.3f} %  median err={np.median(e):.2e}  "
        f"max err={np.max(e):.2e}  median fit={np.median(fit):.1e}  {seconds / n * 1e3:8.4f} ms/problem{cpu_text}"
    )
    return seconds / n


def _single_loop(method, X, a12n, alpha12, **kw):
    out = []
    t0, c0 = time.perf_counter(), time.process_time()
    for i in range(len(X)):
        out.append(agents.synthesize(X[i], method, **kw))
    dt = time.perf_counter() - t0
    _single_loop.cpu = time.process_time() - c0

    class R:
        pass

    r = R()
    r.a12n = np.array([o.a12n for o in out])
    r.alpha12 = np.array([o.alpha12 for o in out])
    r.fit = np.array([o.fit for o in out])
    return r, dt


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=2000, help="held-out problems for the batched runs")
    ap.add_argument("--n-alone", type=int, default=300, help="problems for the one-at-a-time runs")
    ap.add_argument("--n-de", type=int, default=5, help="problems for DE")
    ap.add_argument("--seed", type=int, default=0)
    ns = ap.parse_args(argv)
    a12n, alpha12, X = _problems(ns.n, ns.seed)
    # burn-in: dataset, atlas, scipy imports
    agents.synthesize(X[:8], "atlas+lm")
    agents.synthesize(X[0], "atlas+lm")

    # analytic: the whole test split, tiled to 100k problems for the rate
    ds = default_dataset()
    te = ds.split("test")
    an, al = scoring.a12_to_norm(te.a12, ds.c99), te.alpha12
    XT = scoring.features(an, al, ds.c99)
    r = agents.synthesize(XT, "analytic")
    e = _err(r, an, al)
    big = np.tile(XT, (24, 1, 1))
    t0, c0 = time.perf_counter(), time.process_time()
    agents.synthesize(big, "analytic")
    dt, dc = time.perf_counter() - t0, time.process_time() - c0
    print(
        f"{'analytic (test split)':<28} n={len(an)}  max a12n err={np.max(np.abs(r.a12n - an)):.2e}  "
        f"max alpha12 err={np.max(np.abs(wrap_angle(r.alpha12 - al))):.2e}  solved={np.mean(r.success) * 100:.2f} %  "
        f"max err={e.max():.2e}"
    )
    print(
        f"{'analytic throughput':<28} {len(big)} problems in {dt:.3f} s = {len(big) / dt:,.0f} problems/s (cpu {len(big) / dc:,.0f}/s)"
    )
    rf = agents.synthesize(XT, "analytic", phase="free")
    right = np.abs(wrap_angle(rf.alpha12 - al)) <= 1e-9
    print(
        f"{'analytic, free phase + vel':<28} max a12n err={np.max(np.abs(rf.a12n - an)):.2e}  right twin "
        f"{right.mean() * 100:.2f} %  flagged ambiguous {np.mean(rf.twin_ambiguous) * 100:.2f} %  "
        f"wrong and unflagged {np.mean(~right & ~rf.twin_ambiguous) * 100:.2f} %"
    )

    for method in ["atlas+lm", "oconnet+lm"]:
        if method not in agents.methods(available=True):
            print(f"{method:<28} skipped (not available)")
            continue
        t0, c0 = time.perf_counter(), time.process_time()
        rb = agents.synthesize(X, method)  # batch: lm_batch from the prior
        dt, dc = time.perf_counter() - t0, time.process_time() - c0
        tb = _report(f"{method} batched (lm_batch)", rb, a12n, alpha12, dt, len(X), dc)
        k = min(ns.n_alone, len(X))
        ra, dt = _single_loop(method, X[:k], a12n[:k], alpha12[:k])
        _report(f"{method} alone (scipy lm)", ra, a12n[:k], alpha12[:k], dt, k, _single_loop.cpu)
        ra2, dt2 = _single_loop(method, X[:k], a12n[:k], alpha12[:k], local="lm_batch")
        _report(f"{method} alone (lm_batch)", ra2, a12n[:k], alpha12[:k], dt2, k, _single_loop.cpu)
    for method in ["atlas", "atlas_cvx", "oconnet"]:
        if method not in agents.methods(available=True):
            continue
        k = 200 if method == "atlas_cvx" else len(X)
        t0 = time.perf_counter()
        r = agents.synthesize(X[:k], method)
        _report(f"{method} batched", r, a12n[:k], alpha12[:k], time.perf_counter() - t0, k)
    k = ns.n_de
    rd, dt = _single_loop("de", X[:k], a12n[:k], alpha12[:k], rng=0)
    td = _report("de (scipy defaults + polish)", rd, a12n[:k], alpha12[:k], dt, k, _single_loop.cpu)
    print(f"ratio de / atlas+lm batched: {td / tb:,.0f} x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
