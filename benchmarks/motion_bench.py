"""Motion synthesis (issue 22): solved % and time per call of each method on generated problems (Bennett,
and Goldberg 5R through the generic least squares).

    python -m benchmarks.motion_bench [--problems 100] [--seed 0] [--noise 1e-3] [--out benchmarks/results/motion]
    python -m benchmarks.motion_bench --prior [--problems 50]     # oconnet+lm against lm, N = 3..6 -> prior.md

``--prior`` runs the learned prior + LM (``oconnet+lm``) and ``lm`` from its default starts on the same
problems at N = 3, 4, 5, 6 (exact poses; torch on one thread), and writes ``prior.md`` / ``prior.json``.

A problem (``agents.motion_problems.make_problem``): a random linkage of the family placed at random, a body
frame fixed on its coupler link, poses at random input angles; noisy rows move each pose by ``noise`` (positions:
noise x RMS radius per axis, rotations: noise rad per axis). Solved: pose error <= 1e-9
(``agents.motion_poses.pose_error``). A noisy problem cannot be solved at 1e-9: its row reports the error
over the generating linkage's own error against the noisy poses (<= 1: the fit is at least as good as the
truth) and the share of problems where it is <= 1 + 1e-6. Times are wall seconds per call on this machine
(one call burned in first), median over the problems. The peer ``rational_linkages`` (GPL-3, its
``MotionInterpolation.interpolate`` with 3 poses) is timed on the same 3-pose problems when importable;
otherwise its row says so. Writes ``motion.md`` and ``motion.json`` under ``--out``.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import time
from pathlib import Path

import numpy as np

from agents.motion import synthesize_motion
from agents.motion_poses import pose_error
from agents.motion_problems import make_problem
from agents.result import SUCCESS_FIT

# (label, method, N poses, noisy, options); a label starting with a family's name runs that family
ROWS = (
    ("analytic (bare closed form)", "analytic", 3, False, {"polish": False}),
    ("analytic", "analytic", 3, False, {}),
    ("lm, random starts only", "lm", 3, False, {"n_triples": 0, "n_starts": 32}),
    ("lm", "lm", 4, False, {}),
    ("lm, random starts only", "lm", 4, False, {"n_triples": 0, "n_starts": 32}),
    ("lm", "lm", 5, False, {}),
    ("lm, noisy", "lm", 4, True, {}),
    ("lm, noisy", "lm", 5, True, {}),
    ("goldberg5r lm, 32 random starts", "lm", 4, False, {"mechanism": "goldberg5r"}),
    ("goldberg5r lm, 32 random starts", "lm", 5, False, {"mechanism": "goldberg5r"}),
)


PRIOR_ROWS = tuple((m, m, n, False, {}) for n in (3, 4, 5, 6) for m in ("lm", "oconnet+lm"))
"""--prior: both methods at each N on the same problems."""


def _problem_seed(seed: int, n: int, noisy: bool, k: int) -> list[int]:
    return [seed, n, int(noisy), k]  # one stream per (row kind, problem): rows of one kind share problems


def _run_row(method, n, noisy, options, problems, seed, noise):
    from tqdm import tqdm

    mech = options.get("mechanism", "bennett")
    errs, times, ratios, refused = [], [], [], 0
    warm = make_problem(_problem_seed(seed, n, noisy, 10**6), n, noise if noisy else 0.0, mech)
    synthesize_motion(warm.poses, method, **options)  # burn-in
    for k in tqdm(
        range(problems), desc=f"{mech} {method} N={n}{' noisy' if noisy else ''}", unit="problem", leave=False
    ):
        prob = make_problem(_problem_seed(seed, n, noisy, k), n, noise if noisy else 0.0, mech)
        opts = dict(options, rng=k) if method in ("lm", "oconnet+lm") else options
        t0 = time.perf_counter()
        try:
            r = synthesize_motion(prob.poses, method, **opts)
        except ValueError:  # a degenerate case named and refused
            times.append(time.perf_counter() - t0)
            errs.append(math.inf)
            refused += 1
            continue
        times.append(time.perf_counter() - t0)
        errs.append(r.fit)
        if noisy:
            truth = prob.design.link_frames(prob.theta)[:, prob.design.link] @ prob.frame
            ratios.append(r.fit / pose_error(prob.poses, truth))
    errs = np.array(errs)
    out = {
        "problems": problems,
        "solved_pct": 100.0 * float(np.mean(errs <= SUCCESS_FIT)),
        "median_error": float(np.median(errs)),
        "p90_error": float(np.percentile(errs, 90)),
        "refused": refused,
        "median_ms": 1e3 * float(np.median(times)),
        "mean_ms": 1e3 * float(np.mean(times)),
    }
    if noisy:
        ratios = np.array(ratios)
        out["median_error_over_truth"] = float(np.median(ratios))
        out["at_least_truth_pct"] = 100.0 * float(np.mean(ratios <= 1.0 + 1e-6))
    return out


def _european(pose: np.ndarray) -> np.ndarray:
    """rational_linkages' matrix convention: projective coordinate first, [[1, 0], [t, R]]."""
    out = np.zeros((4, 4))
    out[0, 0], out[1:, 0], out[1:, 1:] = 1.0, pose[:3, 3], pose[:3, :3]
    return out


def _peer_row(problems, seed):
    """rational_linkages' 3-pose interpolation + factorization on the same problems, or why it did not run.
    Written from its documented examples and not run here (the package is absent): check on first use."""
    try:
        from rational_linkages import MotionInterpolation, RationalMechanism, TransfMatrix
    except ImportError:
        return {"status": "not installed (pip index lists rational-linkages 3.0.1; not installed here: offline)"}
    times, failed = [], 0
    for k in range(problems):
        prob = make_problem(_problem_seed(seed, 3, False, k), 3, 0.0)
        poses = [TransfMatrix(_european(p)) for p in prob.poses]
        t0 = time.perf_counter()
        try:
            RationalMechanism(MotionInterpolation.interpolate(poses).factorize())
        except Exception:  # noqa: BLE001 - the peer's own failures are counted, not raised
            failed += 1
        times.append(time.perf_counter() - t0)
    return {"status": "ran", "problems": problems, "failed": failed, "median_ms": 1e3 * float(np.median(times))}


def _table(rows, peer, noise) -> str:
    head = (
        "| method | N | poses | problems | solved % (<= 1e-9) | median error | p90 error | refused | "
        "error / truth's (median) | >= truth % | median ms/call | mean ms/call |\n"
        "|---|---|---|---|---|---|---|---|---|---|---|---|\n"
    )
    lines = []
    for r in rows:
        kind = f"noisy ({noise:g})" if r["noisy"] else "exact"
        extra = f"{r['median_error_over_truth']:.4f} | {r['at_least_truth_pct']:.0f}" if r["noisy"] else "- | -"
        lines.append(
            f"| {r['label']} | {r['n']} | {kind} | {r['problems']} | {r['solved_pct']:.1f} | {r['median_error']:.2e} | "
            f"{r['p90_error']:.2e} | {r['refused']} | {extra} | {r['median_ms']:.2f} | {r['mean_ms']:.2f} |"
        )
    peer_line = (
        f"| rational_linkages (peer) | 3 | exact | {peer['problems']} | - | - | - | - | - | - | {peer['median_ms']:.2f} | - |"
        if peer["status"] == "ran"
        else f"| rational_linkages (peer) | 3 | exact | - | {peer['status']} | | | | | | | |"
    )
    return head + "\n".join(lines + [peer_line]) + "\n"


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problems", type=int, default=100, help="problems per row")
    ap.add_argument("--seed", type=int, default=0, help="problem stream seed")
    ap.add_argument("--noise", type=float, default=1e-3, help="noisy rows: pose noise (see the module docstring)")
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/motion"), help="folder for motion.md/json")
    ap.add_argument("--prior", action="store_true", help="oconnet+lm against lm at N = 3..6 (prior.md/json)")
    args = ap.parse_args(argv)
    if args.prior:
        import torch

        torch.set_num_threads(1)  # one problem a call; a thread pool on a shared machine only adds waiting
    rows = []
    for label, method, n, noisy, options in PRIOR_ROWS if args.prior else ROWS:
        r = _run_row(method, n, noisy, options, args.problems, args.seed, args.noise)
        rows.append({"label": label, "method": method, "n": n, "noisy": noisy, "options": options, **r})
    peer = {"status": "not run (--prior)"} if args.prior else _peer_row(args.problems, args.seed)
    table = _table(rows, peer, args.noise)
    print(table)
    args.out.mkdir(parents=True, exist_ok=True)
    meta = {"command": " ".join(["python -m benchmarks.motion_bench", *(argv or sys.argv[1:])]),
            "machine": platform.platform(), "python": platform.python_version(), "seed": args.seed,
            "noise": args.noise}  # fmt: skip
    stem = "prior" if args.prior else "motion"
    (args.out / f"{stem}.md").write_text(f"Command: `{meta['command']}` on {meta['machine']}\n\n" + table)
    (args.out / f"{stem}.json").write_text(json.dumps({"meta": meta, "rows": rows, "peer": peer}, indent=2))
    return {"rows": rows, "peer": peer}


if __name__ == "__main__":
    main()
