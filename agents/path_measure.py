"""Measure the path solvers on generated problems (not a test; prints figures).

    python -m agents.path_measure lm [--n 50] [--n-waypoints 6] [--seed 11] [--perturb 0.02 0.10]
    python -m agents.path_measure search [--n 4] [--n-waypoints 6 8] [--budget 20000] [--methods ...]

``lm``: LM (scipy, one problem and one start per call) against ``lm_batch`` (all problems in one call) from
the same starts: each problem's truth moved by ``perturb`` x each variable's range, uniformly in
[-1, 1] per variable. Ranges: a12 0.96 (the generator's [0.02, 0.98]), alpha12 2 pi, log scale ln 100
(its [0.1, 10]), each coupler-point coordinate 2 (4 sigma of its N(c, 0.5^2)), each rotation-vector
component 2 pi, each translation coordinate 4 rho. Solved: fit <= 1e-9 (DESIGN.md section 8).

``search``: each global method (and multistart LM) on a handful of problems at one budget: success, fit,
evaluations and wall time per problem. Wall clock (time.perf_counter) and this process's CPU seconds
(time.process_time), since the machine may be shared.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

import agents
from agents.path_local import lm_batch, lm_one
from agents.result import SUCCESS_FIT
from ocon_env import path as P
from ocon_env import path_data


def perturbed_starts(problems, frac: float, rng) -> np.ndarray:
    """The truths (B, 12) moved by ``frac`` x each variable's range (module docstring), uniformly in [-1, 1]."""
    x = np.array(problems.x, dtype=np.float64)
    rho = P.waypoint_radius(problems.waypoints)
    span = np.r_[0.96, 2 * math.pi, math.log(100.0), 2.0, 2.0, 2.0, [2 * math.pi] * 3, 0.0, 0.0, 0.0]
    span = np.broadcast_to(span, x.shape).copy()
    span[:, 9:12] = 4.0 * rho[:, None]
    x = x + frac * span * rng.uniform(-1.0, 1.0, x.shape)
    x[:, 0] = np.clip(x[:, 0], 0.01, 0.99)
    return x


def _lm(ns) -> None:
    gen = np.random.default_rng(ns.seed)
    probs = path_data.generate(n_problems=ns.n, n_waypoints=ns.n_waypoints, seed=ns.seed)
    w = probs.waypoints
    print(f"{ns.n} generated problems, N = {ns.n_waypoints}, seed {ns.seed}; max_nfev {ns.max_nfev} per start")
    for frac in ns.perturb:
        x0 = perturbed_starts(probs, frac, gen)
        t0, c0 = time.perf_counter(), time.process_time()
        single = [lm_one(w[i], x0[i], "free", "world", None, ns.max_nfev) for i in range(ns.n)]
        t_single, c_single = time.perf_counter() - t0, time.process_time() - c0
        fit_single = np.array([float(P.fit(x, w[i]).fit) for i, (x, _) in enumerate(single)])
        nfev_single = np.array([n for _, n in single])
        ok_s = fit_single <= SUCCESS_FIT
        print(f"\nstarts: truth + {frac:.0%} of each range")
        print(f"  lm                  solved {ok_s.sum():3d}/{ns.n}  {t_single / ns.n * 1e3:8.2f} ms/problem wall "
              f"({c_single / ns.n * 1e3:8.2f} cpu)  nfev median {np.median(nfev_single):.0f} mean {nfev_single.mean():.0f}")  # fmt: skip
        for damping in ns.damping:
            t0, c0 = time.perf_counter(), time.process_time()
            res = lm_batch(w, x0[:, None], max_nfev=ns.max_nfev, damping=damping, lam0=ns.lam0)
            t_batch, c_batch = time.perf_counter() - t0, time.process_time() - c0
            fit_batch = np.array([float(P.fit(res.x[i, 0], w[i]).fit) for i in range(ns.n)])
            ok_b = fit_batch <= SUCCESS_FIT
            print(f"  lm_batch ({damping:7s}) solved {ok_b.sum():3d}/{ns.n}  {t_batch / ns.n * 1e3:8.2f} ms/problem wall "
                  f"({c_batch / ns.n * 1e3:8.2f} cpu)  nfev median {np.median(res.nfev):.0f} mean {res.nfev.mean():.0f}; "
                  f"both {np.sum(ok_s & ok_b)}, lm only {np.sum(ok_s & ~ok_b)}, lm_batch only {np.sum(ok_b & ~ok_s)}; "
                  f"lm / lm_batch: wall {t_single / t_batch:.1f}x, cpu {c_single / c_batch:.1f}x")  # fmt: skip


def _search(ns) -> None:
    rows = []
    for n_wp in ns.n_waypoints:
        probs = path_data.generate(n_problems=ns.n, n_waypoints=n_wp, seed=ns.seed)
        for method in ns.methods:
            opts = dict(rng=ns.seed, budget=ns.budget)
            if method == "multistart_lm":
                opts["starts"] = 10**6  # stop on the budget, not on the start count
            solved, fits, nfev, walls, cpus = 0, [], [], [], []
            for i in range(ns.n):
                t0, c0 = time.perf_counter(), time.process_time()
                r = agents.synthesize_path(probs.waypoints[i], method, **opts)
                walls.append(time.perf_counter() - t0)
                cpus.append(time.process_time() - c0)
                solved += r.success
                fits.append(r.fit)
                nfev.append(r.nfev)
                assert r.nfev <= ns.budget, (method, r.nfev)
            rows.append((n_wp, method, solved, fits, nfev, walls, cpus))
            print(f"N = {n_wp}  {method:15s} solved {solved}/{ns.n}  fit median {np.median(fits):.2e}  "
                  f"nfev median {np.median(nfev):.0f} (max {max(nfev)})  wall {np.median(walls):.2f} s/problem "
                  f"median ({sum(walls):.1f} s all, cpu {sum(cpus):.1f} s)", flush=True)  # fmt: skip


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(prog="python -m agents.path_measure", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    a = sub.add_parser("lm", help="lm against lm_batch from the same perturbed starts")
    a.add_argument("--n", type=int, default=50)
    a.add_argument("--n-waypoints", type=int, default=6)
    a.add_argument("--seed", type=int, default=11)
    a.add_argument("--perturb", type=float, nargs="+", default=[0.02, 0.10])
    a.add_argument("--max-nfev", type=int, default=2000)
    a.add_argument("--damping", nargs="+", default=["trust", "nielsen"])
    a.add_argument("--lam0", type=float, default=1e-3)
    b = sub.add_parser("search", help="the global methods at one budget")
    b.add_argument("--n", type=int, default=4)
    b.add_argument("--n-waypoints", type=int, nargs="+", default=[6, 8])
    b.add_argument("--seed", type=int, default=5)
    b.add_argument("--budget", type=int, default=20_000)
    b.add_argument("--methods", nargs="+", default=["cma", "dual_annealing", "de", "multistart_lm"])
    ns = ap.parse_args(argv)
    _lm(ns) if ns.cmd == "lm" else _search(ns)


if __name__ == "__main__":
    main()
