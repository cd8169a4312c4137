"""An SB3 agent on BennettPath-v0: a one-shot SAC policy proposing a placed design (``path:sb3``), and
that proposal refined by the path LM (``path:sb3+lm``).

The policy sees six waypoints in their canonical frame (the env's observation, in a random order: free
timing) and outputs one action, decoded by ``ocon_env.path_env.decode_action`` and mapped back to the
user's frame. Problems with more waypoints give it six of them, evenly spaced in the given order (the
refinement then uses all of them); fewer than six: the method is unavailable.

    python -m agents.sb3_path --minutes 15      # trains and ships agents/policies/sac-path.zip + .json
"""

from __future__ import annotations

import functools
import json
import sys
import time
from pathlib import Path

import numpy as np

from ocon_env import path as P
from ocon_env import path_data as PD

from .output import PathSolverOutput
from .path_local import solve_lm
from .path_solutions import make_solution
from .prior import MethodUnavailable

POLICY = Path(__file__).parent / "policies" / "sac-path.zip"
N_POLICY = 6
"""Waypoints the policy observes."""
ENV_KWARGS = {"n_waypoints": N_POLICY, "timing": "free", "frame": "world", "reward": "neg_log10", "tol": 1e-3}
"""The BennettPath-v0 variant the policy is trained on (saved in its record)."""


@functools.lru_cache(maxsize=2)
def load_policy(path: str = str(POLICY)):
    """The shipped SAC policy (loaded once per process); MethodUnavailable when missing."""
    if not Path(path).is_file():
        raise MethodUnavailable(f"no path policy at {path}; train one with `python -m agents.sb3_path`")
    try:
        from stable_baselines3 import SAC
    except ImportError as exc:
        raise MethodUnavailable(f"path method 'sb3' needs stable-baselines3: {exc}") from None
    return SAC.load(path, device="cpu", custom_objects={"learning_rate": 0.0, "lr_schedule": lambda _: 0.0})


def available() -> bool:
    """Whether the policy is shipped and stable-baselines3 imports."""
    try:
        load_policy()
    except MethodUnavailable:
        return False
    return True


def propose(model, waypoints: np.ndarray) -> np.ndarray:
    """The policy's design (12,) in the waypoints' frame (deterministic action)."""
    from ocon_env.path_env import decode_action

    w = np.asarray(waypoints, dtype=np.float64)
    if len(w) < N_POLICY:
        raise MethodUnavailable(f"path method 'sb3' observes {N_POLICY} waypoints; this problem has {len(w)}")
    pick = np.unique(np.round(np.linspace(0, len(w) - 1, N_POLICY)).astype(int))
    canon = P.canonicalize(w[pick])
    obs = np.clip(canon.points.ravel(), -np.sqrt(N_POLICY), np.sqrt(N_POLICY)).astype(np.float32)
    action, _ = model.predict(obs, deterministic=True)
    return canon.vector_to_world(decode_action(np.asarray(action, dtype=np.float64)))


def solve_sb3(w, *, timing, frame, delta, rng, budget, x0, n_solutions=1) -> PathSolverOutput:
    """The policy's proposal alone (one design evaluation: its fit)."""
    if frame != "world":
        raise MethodUnavailable("path method 'sb3' was trained in the world frame")
    x = propose(load_policy(), w)
    return PathSolverOutput([make_solution(x, w, timing, frame, delta)], nfev=1, starts=0)


def solve_sb3_lm(w, *, timing, frame, delta, rng, budget, x0, n_solutions=1, max_nfev: int = 2000) -> PathSolverOutput:
    """The policy's proposal refined by the path ``lm`` (``max_nfev`` evaluations at most, within ``budget``;
    LM's first evaluation scores the proposal, so nothing else is counted)."""
    if frame != "world":
        raise MethodUnavailable("path method 'sb3+lm' was trained in the world frame")
    x = propose(load_policy(), w)
    return solve_lm(w, timing=timing, frame=frame, delta=delta, rng=rng, budget=budget, x0=x, max_nfev=max_nfev)


def evaluate(model, n: int = 200) -> dict:
    """The policy alone on the first ``n`` problems of the fixed val set: fit median and fractions."""
    probs = PD.problem_set("val")
    fits = np.array([float(P.fit(propose(model, w), w).fit) for w in probs.waypoints[:n]])
    return {
        "n": int(n),
        "fit_median": float(np.median(fits)),
        "frac_fit_lt_1e-1": float(np.mean(fits < 1e-1)),
        "frac_fit_lt_1e-2": float(np.mean(fits < 1e-2)),
    }


def train(minutes: float = 15.0, timesteps: int = 400_000, seed: int = 0, threads: int = 1, out=POLICY) -> dict:
    """SAC one-shot on BennettPath-v0 for ``minutes`` of wall clock (or ``timesteps``); ships the zip and
    its JSON record (config, budget, val figures)."""
    import gymnasium as gym
    import torch
    from stable_baselines3 import SAC
    from stable_baselines3.common.callbacks import BaseCallback

    import ocon_env  # noqa: F401  (registers BennettPath-v0)

    torch.set_num_threads(threads)
    env = gym.make("BennettPath-v0", **ENV_KWARGS)
    env.reset(seed=seed)
    model = SAC(
        "MlpPolicy", env, learning_rate=3e-4, buffer_size=200_000, batch_size=256, learning_starts=2_000,
        gamma=0.0, policy_kwargs={"net_arch": [256, 256]}, seed=seed, device="cpu",
    )  # fmt: skip

    class WallClock(BaseCallback):
        def _on_training_start(self):
            from tqdm.auto import tqdm

            self.t0 = time.perf_counter()
            self.bar = tqdm(total=round(60 * minutes), desc="sac-path (wall s)", unit="s", mininterval=10.0)

        def _on_step(self):
            self.bar.n = min(round(time.perf_counter() - self.t0), self.bar.total)
            self.bar.refresh() if self.n_calls % 2000 == 0 else None
            return time.perf_counter() - self.t0 < 60.0 * minutes

        def _on_training_end(self):
            self.bar.close()

    t0 = time.perf_counter()
    model.learn(total_timesteps=timesteps, callback=WallClock())
    wall = time.perf_counter() - t0
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    model.save(out, exclude=["replay_buffer"])
    import stable_baselines3

    record = {
        "algo": "sac",
        "mode": "one-shot",
        "env_id": "BennettPath-v0",
        "env_kwargs": ENV_KWARGS,
        "command": "python -m agents.sb3_path " + " ".join(sys.argv[1:]),
        "budget": {"timesteps_done": int(model.num_timesteps), "wall_seconds": round(wall, 1), "threads": threads},
        "val_metrics": evaluate(model),
        "versions": {"stable_baselines3": stable_baselines3.__version__, "torch": torch.__version__},
    }
    out.with_suffix(".json").write_text(json.dumps(record, indent=1) + "\n")
    load_policy.cache_clear()
    return record


def main(argv: list[str] | None = None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="python -m agents.sb3_path", description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=15.0, help="wall-clock budget of learning")
    ap.add_argument("--timesteps", type=int, default=400_000, help="step cap")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", default=str(POLICY))
    a = ap.parse_args(argv)
    rec = train(a.minutes, a.timesteps, a.seed, a.threads, a.out)
    print(json.dumps(rec["budget"]), json.dumps(rec["val_metrics"]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
