"""Path-synthesis throughput, measured in one run (best of ``repeats`` after a burn-in; the machine is shared).

    python -m benchmarks.bench_path [--batch 4096] [--n-steps 3000] [--repeats 3]

Prints: design evaluations/s of :func:`ocon_env.path.fit` batched at N = 8 (64 samples + 2 Newton
steps, then Newton only on unconverged phases; issue 10 target >= 200,000/s), the Jacobian's cost as a
ratio to a fit (target <= 3x; both ``fit(jacobian=True)`` / ``fit()`` and the Jacobian alone at given
phases), the ordered and timed modes, one design at a time (:func:`ocon_env.path.fit_one`, the
environment's scorer, against :func:`ocon_env.path.fit`), and one-shot ``BennettPath-v0`` steps/s
through ``gym.make`` for N = 6 (target >= 5,000/s; a one-shot step costs a reset too, both timed).
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def _best(fn, repeats: int) -> float:
    fn()
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def measure(batch: int = 4096, n_steps: int = 3000, repeats: int = 3) -> dict:
    import ocon_env  # noqa: F401  (registers BennettPath-v0)
    from benchmarks.env_speed import one_shot_episodes
    from ocon_env import path as P
    from ocon_env import path_data as PD

    probs = PD.generate(n_problems=batch, n_waypoints=8, seed=0)
    rng = np.random.default_rng(0)
    x = probs.x + rng.normal(0, 0.02, probs.x.shape)  # near-miss proposals: residuals are not zero
    x[:, 0] = probs.x[:, 0]
    w = probs.waypoints
    t_fit = _best(lambda: P.fit(x, w), repeats)
    t_fit_jac = _best(lambda: P.fit(x, w, jacobian=True), repeats)
    r = P.fit(x, w)
    a12, alpha12, s, q, rot, _ = P._split(x)
    shape = P._Shape(a12, alpha12, q)
    pts = P.base_positions(x, r.theta)
    t_jac = _best(lambda: P._jacobian(shape, r.theta, s, rot, x[:, 6:9], pts, "world"), repeats)
    delta = probs.theta - probs.theta[:, :1]
    sub = slice(0, batch // 4)
    t_ord = _best(lambda: P.fit(x[sub], w[sub], "ordered"), repeats) * 4
    t_timed = _best(lambda: P.fit(x, w, "timed", delta=delta), repeats)

    one = PD.generate(n_problems=256, n_waypoints=6, seed=1)
    x1 = one.x + rng.normal(0, 0.02, one.x.shape)
    x1[:, 0] = one.x[:, 0]

    def singles(fn):
        return lambda: [fn(x1[i], one.waypoints[i]) for i in range(len(x1))]

    t_one = _best(singles(P.fit_one), repeats) / len(x1)
    t_one_batched = _best(singles(P.fit), repeats) / len(x1)

    env, run = one_shot_episodes(n_steps, "BennettPath-v0", n_waypoints=6)
    t_env = _best(run, repeats)
    return {
        "fit_per_s": batch / t_fit,
        "jacobian_ratio_with_fit": t_fit_jac / t_fit,
        "jacobian_alone_ratio": t_jac / t_fit,
        "ordered_per_s": batch / t_ord,
        "timed_per_s": batch / t_timed,
        "env_steps_per_s": n_steps / t_env,
        "fit_one_us": 1e6 * t_one,
        "fit_single_us": 1e6 * t_one_batched,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=4096)
    ap.add_argument("--n-steps", type=int, default=3000)
    ap.add_argument("--repeats", type=int, default=3)
    ns = ap.parse_args(argv)
    m = measure(ns.batch, ns.n_steps, ns.repeats)
    print(f"fit, world + free, N = 8, batch {ns.batch}: {m['fit_per_s']:,.0f} designs/s  (target >= 200,000)")
    print(
        f"  Jacobian: fit(jacobian=True) / fit() = {m['jacobian_ratio_with_fit']:.2f}x, "
        f"Jacobian alone at given phases / fit() = {m['jacobian_alone_ratio']:.2f}x  (target <= 3x)"
    )
    print(f"  ordered: {m['ordered_per_s']:,.0f} designs/s; timed: {m['timed_per_s']:,.0f} designs/s")
    print(
        f"  one design, N = 6: fit_one {m['fit_one_us']:.0f} us, fit {m['fit_single_us']:.0f} us "
        f"({m['fit_single_us'] / m['fit_one_us']:.1f}x)"
    )
    print(f"BennettPath-v0 one-shot, N = 6, via gym.make: {m['env_steps_per_s']:,.0f} steps/s  (target >= 5,000)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
