"""Bennett-v0 throughput: env steps/s through ``gym.make`` and scorer proposals/s, measured in one run.

    python -m benchmarks.env_speed [--n-steps 20000] [--repeats 3] [--json out.json]

Targets (issue 3): >= 10,000 env steps/s one-shot through ``gym.make`` (wrappers included: the
passive env checker and order enforcing; a one-shot step costs a reset too, and both are timed), and
>= 1 M proposals/s through :func:`ocon_env.scoring.waypoint_fit` batched with known phase. Also
reported: the single-proposal scorer call timed in the same run (the floor of one env step), the
refinement mode and the other phase variants, and the family envs (issue 20): Goldberg-v0 beside
Bennett-v0 and GoldbergPath-v0 beside BennettPath-v0, each pair timed alternately in the same run. Best of
``repeats`` timed runs after a burn-in, since the machine is shared.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import ocon_env  # noqa: F401  (registers Bennett-v0)
from ocon_env import scoring
from ocon_env.env import decode_action

from .figure_table import report


def _best_rate(fn, count: int, repeats: int) -> float:
    """``count`` / best wall time of ``fn()`` over ``repeats`` runs after one burn-in run."""
    fn()
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return count / best


def one_shot_episodes(n_steps: int, env_id: str = "Bennett-v0", **kw):
    """(env, run): ``run()`` plays ``n_steps`` one-shot episodes (reset + step) of ``gym.make(env_id, **kw)``
    with fixed sampled actions (shared by this benchmark and ``benchmarks.bench_path``)."""
    env = gym.make(env_id, **kw)
    env.reset(seed=0)
    env.action_space.seed(0)
    actions = [env.action_space.sample() for _ in range(256)]

    def run():
        for i in range(n_steps):
            env.reset()
            env.step(actions[i & 255])

    return env, run


def _one_shot_rate(n_steps: int, repeats: int, **kw) -> float:
    env, run = one_shot_episodes(n_steps, **kw)
    rate = _best_rate(run, n_steps, repeats)
    env.close()
    return rate


def _refine_rate(n_steps: int, repeats: int, horizon: int = 20) -> float:
    env = gym.make("Bennett-v0", horizon=horizon, tol=0.0)  # tol 0: every episode runs the full horizon
    env.reset(seed=0)
    env.action_space.seed(0)
    actions = [env.action_space.sample() for _ in range(256)]

    def run():
        env.reset()
        for i in range(n_steps):
            _, _, terminated, truncated, _ = env.step(actions[i & 255])
            if terminated or truncated:
                env.reset()

    rate = _best_rate(run, n_steps, repeats)
    env.close()
    return rate


def _paired_rates(runs: dict, repeats: int) -> dict:
    """name -> steps/s for ``runs`` (name -> (run, steps)), timed alternately so all see the same load."""
    for run, _ in runs.values():
        run()  # burn-in
    best = dict.fromkeys(runs, np.inf)
    for _ in range(repeats):
        for name, (run, _) in runs.items():
            t0 = time.perf_counter()
            run()
            best[name] = min(best[name], time.perf_counter() - t0)
    return {name: steps / best[name] for name, (_, steps) in runs.items()}


def family_rates(n_steps: int, repeats: int) -> dict:
    """One-shot steps/s of Goldberg-v0 beside Bennett-v0 (fixed and free phase) and GoldbergPath-v0 beside
    BennettPath-v0."""
    n_path = max(n_steps // 20, 1)
    envs, runs = [], {}
    for name, env_id, count, kw in (
        ("bennett", "Bennett-v0", n_steps, {}),
        ("goldberg", "Goldberg-v0", n_steps, {}),
        ("bennett_free", "Bennett-v0", n_path, {"phase": "free"}),
        ("goldberg_free", "Goldberg-v0", n_path, {"phase": "free"}),
        ("bennett_path", "BennettPath-v0", n_path, {}),
        ("goldberg_path", "GoldbergPath-v0", n_path, {}),
    ):
        env, run = one_shot_episodes(count, env_id, **kw)
        envs.append(env)
        runs[name] = (run, count)
    rates = _paired_rates(runs, repeats)
    for env in envs:
        env.close()
    return rates


def measure(n_steps: int = 20_000, batch: int = 100_000, repeats: int = 3) -> dict:
    """Env steps/s (one-shot, refinement, phase variants) and batched scorer proposals/s.

    Args:
        n_steps: env steps per timed run of the default one-shot env (the variants use fewer).
        batch: proposals per batched scorer call.
        repeats: timed runs after the burn-in; the best is kept.
    """
    env = gym.make("Bennett-v0")
    env.reset(seed=0)
    base = env.unwrapped
    c99, wp, theta = base.c99, base.target_waypoints, base.target_theta
    env.close()

    # one proposal at a time: what every fixed-phase env step pays for scoring (the scalar scorer)
    a12n, alpha12 = 0.05, 1.0
    n_single = max(n_steps // 2, 1)

    def single():
        for _ in range(n_single):
            scoring.fit_one(a12n, alpha12, wp, c99, theta=theta)

    # timed alternately, so both see the same load on a shared machine
    env, episodes = one_shot_episodes(n_steps)

    episodes(), single()  # burn-in
    t_env = t_single = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        episodes()
        t1 = time.perf_counter()
        single()
        t2 = time.perf_counter()
        t_env, t_single = min(t_env, t1 - t0), min(t_single, t2 - t1)
    env.close()
    steps, single_rate = n_steps / t_env, n_single / t_single

    rng = np.random.default_rng(0)
    pa, pb = decode_action(rng.uniform(-1.0, 1.0, (batch, 3)))
    proposals = _best_rate(lambda: scoring.waypoint_fit(pa, pb, wp, c99, theta=theta), batch, repeats)

    small = max(n_steps // 10, 1)
    fam = family_rates(small, repeats)
    return {
        "family_bennett_v0_steps_per_s": fam["bennett"],
        "family_goldberg_v0_steps_per_s": fam["goldberg"],
        "family_bennett_v0_free_steps_per_s": fam["bennett_free"],
        "family_goldberg_v0_free_steps_per_s": fam["goldberg_free"],
        "family_bennettpath_v0_steps_per_s": fam["bennett_path"],
        "family_goldbergpath_v0_steps_per_s": fam["goldberg_path"],
        "env_steps_per_s": steps,
        "env_step_us": 1e6 / steps,
        "scorer_single_call_us": 1e6 / single_rate,
        "env_overhead_us": 1e6 / steps - 1e6 / single_rate,
        "env_steps_per_s_refine_h20": _refine_rate(n_steps // 2, repeats),
        "env_steps_per_s_phase_random": _one_shot_rate(small, repeats, phase="random"),
        "env_steps_per_s_phase_free": _one_shot_rate(small, repeats, phase="free"),
        "env_steps_per_s_velocity": _one_shot_rate(small, repeats, use_velocity=True),
        "proposals_per_s": proposals,
        "proposals_batch": batch,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n-steps", type=int, default=20_000, help="env steps per timed run (default: 20000)")
    ap.add_argument("--batch", type=int, default=100_000, help="proposals per batched scorer call (default: 100000)")
    ap.add_argument("--repeats", type=int, default=3, help="timed runs after burn-in; best is kept (default: 3)")
    ap.add_argument("--json", help="also write the figures to this JSON file")
    ns = ap.parse_args(argv)
    fig = measure(ns.n_steps, ns.batch, ns.repeats)
    rows = [
        ("Bennett-v0 one-shot via gym.make (reset + step)", f"{fig['env_steps_per_s']:12,.0f} steps/s", ">= 10,000"),
        ("  time per one-shot episode", f"{fig['env_step_us']:12.1f} us", ""),
        ("  of which one scorer call (scoring.fit_one)", f"{fig['scorer_single_call_us']:12.1f} us", ""),
        ("  env + wrappers overhead", f"{fig['env_overhead_us']:12.1f} us", ""),
        ("refinement, horizon 20", f"{fig['env_steps_per_s_refine_h20']:12,.0f} steps/s", ""),
        ("one-shot, phase='random'", f"{fig['env_steps_per_s_phase_random']:12,.0f} steps/s", ""),
        ("one-shot, phase='free'", f"{fig['env_steps_per_s_phase_free']:12,.0f} steps/s", ""),
        ("one-shot, use_velocity", f"{fig['env_steps_per_s_velocity']:12,.0f} steps/s", ""),
        (
            f"waypoint_fit batched ({fig['proposals_batch']:,}), known phase",
            f"{fig['proposals_per_s']:12,.0f} proposals/s",
            ">= 1,000,000",
        ),
        ("Goldberg-v0 one-shot via gym.make", f"{fig['family_goldberg_v0_steps_per_s']:12,.0f} steps/s", ""),
        ("  Bennett-v0, timed alternately with it", f"{fig['family_bennett_v0_steps_per_s']:12,.0f} steps/s", ""),
        ("Goldberg-v0 one-shot, phase='free'", f"{fig['family_goldberg_v0_free_steps_per_s']:12,.0f} steps/s", ""),
        (
            "  Bennett-v0, phase='free', timed alternately",
            f"{fig['family_bennett_v0_free_steps_per_s']:12,.0f} steps/s",
            "",
        ),
        ("GoldbergPath-v0 one-shot via gym.make", f"{fig['family_goldbergpath_v0_steps_per_s']:12,.0f} steps/s", ""),
        (
            "  BennettPath-v0, timed alternately with it",
            f"{fig['family_bennettpath_v0_steps_per_s']:12,.0f} steps/s",
            "",
        ),
    ]
    report(rows, fig, ns.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
