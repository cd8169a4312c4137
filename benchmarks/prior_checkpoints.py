"""``oconnet`` and ``oconnet+lm`` with each shipped O-ConNet as the prior, on the same held-out problems.

    python -m benchmarks.prior_checkpoints [--problems 2000] [--single 50] [--checkpoints oconnet-compact oconnet-paper]

Every checkpoint sees the same ``--problems`` test-split problems, a seeded random draw (the split is
stored in a12-major grid order, so its first rows are one band of a12: a12 <= 0.46), exact features of
the true parameters (not the dataset's low-passed ones) in the paper's protocol (3 waypoints, known phase), batched, then ``--single`` of them one
call at a time; ``de`` (scipy differential evolution, the fastest scipy global method at equal success
in the bench) runs on the first ``--de`` problems in the same run as the speed reference. Prints one
markdown table: solved at fit 1e-9, median Param-MAE against the truth (wrapped alpha12), median FK
evaluations, ms per problem batched and per call.
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def _row(res, a12, alpha12) -> dict:
    err_a = np.abs(np.asarray(res.a12) - a12)
    err_b = np.abs(np.angle(np.exp(1j * (np.asarray(res.alpha12) - alpha12))))
    return {
        "solved": float(np.mean(res.success)),
        "param_mae": float(np.median(0.5 * (err_a + err_b))),
        "nfev": float(np.median(res.nfev)),
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--problems", type=int, default=2000)
    p.add_argument("--single", type=int, default=50)
    p.add_argument("--de", type=int, default=5)
    p.add_argument("--seed", type=int, default=0, help="seed of the draw of test problems")
    p.add_argument("--checkpoints", nargs="+", default=["oconnet-compact", "oconnet-paper"])
    a = p.parse_args(argv)

    import torch

    import agents
    from ocon_env import dataset, scoring

    torch.set_num_threads(1)
    test = dataset.default().split("test")
    n = min(a.problems, len(test))
    pick = np.sort(np.random.default_rng(a.seed).choice(len(test), size=n, replace=False))
    a12, alpha12 = test.a12[pick], test.alpha12[pick]
    # exact FK features of the true parameters, as the bench's Bennett-v0 problems: the dataset's own
    # features went through Gate 3's low-pass (up to 1.6e-4 off the mechanism), which no fit below
    # 1e-9 can match
    feats = scoring.features(test.a12n[pick], alpha12, test.c99)
    rows = {}
    for name in a.checkpoints:
        for method in ("oconnet", "oconnet+lm"):
            agents.synthesize(feats[:8], method, checkpoint=name)  # load and warm up outside the clock
            t0 = time.perf_counter()
            res = agents.synthesize(feats, method, checkpoint=name)
            batched = (time.perf_counter() - t0) / n
            t0 = time.perf_counter()
            for i in range(a.single):
                agents.synthesize(feats[i], method, checkpoint=name)
            single = (time.perf_counter() - t0) / a.single
            rows[f"`{method}` with `{name}`"] = {
                **_row(res, a12, alpha12),
                "batched_ms": 1e3 * batched,
                "single_ms": 1e3 * single,
            }
    t0 = time.perf_counter()
    de = [agents.synthesize(feats[i], "de", rng=i) for i in range(a.de)]
    de_ms = 1e3 * (time.perf_counter() - t0) / a.de
    rows["`de` (scipy, reference)"] = {
        "solved": float(np.mean([r.success for r in de])),
        "param_mae": float(np.median([_row(r, a12[i], alpha12[i])["param_mae"] for i, r in enumerate(de)])),
        "nfev": float(np.median([r.nfev for r in de])),
        "batched_ms": None,
        "single_ms": de_ms,
    }
    print(f"{n} test problems (seeded draw {a.seed}) batched, {a.single} single calls, de on {a.de}; 1 torch thread")
    print(
        "| method | solved at 1e-9 | Param-MAE (median) | FK evals (median) | ms/problem batched | ms/call | vs `de` per call |"
    )
    print("|---|---|---|---|---|---|---|")
    for label, r in rows.items():
        b = "-" if r["batched_ms"] is None else f"{r['batched_ms']:.3g}"
        print(
            f"| {label} | {100 * r['solved']:.1f} % | {r['param_mae']:.2g} | {r['nfev']:.0f} | {b} | {r['single_ms']:.3g} "
            f"| {de_ms / r['single_ms']:,.0f}x |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
