"""Train an SB3 agent (SAC or PPO) on Bennett-v0 (or a family's Goldberg-v0) and ship it as
``agents/policies/<algo>-<mode>.zip`` (``<algo>-<mechanism>-<mode>.zip`` for another family).

One straight recipe (CleanRL style): config -> envs (``DummyVecEnv`` of ``Monitor``-wrapped
``Bennett-v0`` on the train split, env i seeded ``seed + i``; a separate ``Monitor``-wrapped eval env
on the val split) -> model (the observation is standardized inside the policy,
:class:`agents.sb3_agents.StandardizeExtractor`) -> ``learn`` with ``EvalCallback`` (its best model on
val is the one shipped), a tqdm progress bar and a wall-clock cap -> the zip plus a JSON record next to
it (config, command line, budget used, eval curve, env kwargs, c99, the held-out test figures).

    python -m agents.train_sb3 --algo sac --mode one-shot --timesteps 60000
    python -m agents.train_sb3 --algo ppo --mode one-shot --timesteps 300000 --n-envs 4
    python -m agents.train_sb3 --mechanism goldberg5r --algo ppo --timesteps 3000000 --n-envs 4

``--mechanism`` other than bennett trains on ``Goldberg-v0`` (:class:`ocon_env.family_env.FamilyEnv`, the
family's codec and :class:`ocon_env.protocol.Protocol`) on that family's default dataset splits.

Modes: ``one-shot`` (horizon 1: observation = the waypoints, action = the proposal, the amortized
setting) and ``refine`` (horizon H: the observation also holds the current proposal and residuals).
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np


@dataclass
class TrainConfig:
    algo: str = "sac"
    """ppo or sac"""
    mechanism: str = "bennett"
    """family: bennett (Bennett-v0) or another registered one (Goldberg-v0 with mechanism=<name>)"""
    mode: str = "one-shot"
    """one-shot (horizon 1) or refine (horizon --horizon)"""
    timesteps: int = 60_000
    """environment steps to train for (the run also stops at --max-minutes)"""
    seed: int = 0
    """seed of the model, the training envs (env i: seed + i) and the eval env (seed + 1000)"""
    n_envs: int = 1
    """parallel training envs (DummyVecEnv)"""
    eval_freq: int = 5_000
    """evaluate on the val split every this many environment steps (all envs together)"""
    n_eval_episodes: int = 500
    """episodes per evaluation"""
    reward: str = "neg_log10"
    """env reward: neg_log10 (-log10(fit + 1e-9), learns best) or neg_fit"""
    horizon: int = 8
    """proposals per episode in refine mode (ignored one-shot)"""
    tol: float = 1e-3
    """the env's success threshold on the fit (is_success, and refine-mode termination)"""
    learning_rate: float = 3e-4
    """Adam learning rate"""
    net_arch: tuple[int, ...] = (128, 128)
    """hidden layers of the actor and the critic"""
    batch_size: int = 256
    """minibatch size"""
    gamma: float = 0.9
    """discount (irrelevant one-shot: every episode ends after one step)"""
    buffer_size: int = 200_000
    """SAC replay buffer size"""
    learning_starts: int = 2_000
    """SAC: random steps before learning"""
    train_freq: int = 1
    """SAC: update every this many vec-env steps (each holds n_envs transitions)"""
    gradient_steps: int = 1
    """SAC: gradient steps per update"""
    n_steps: int = 512
    """PPO: steps per env per rollout"""
    n_epochs: int = 10
    """PPO: epochs per rollout"""
    log_std_init: float = -1.0
    """PPO: initial log std of the Gaussian policy (0 would clip most actions of the [-1, 1] box)"""
    ent_coef: str = "auto"
    """SAC entropy coefficient ("auto" or a number) / PPO's (a number; "auto" -> 0.0)"""
    max_minutes: float = 12.0
    """wall-clock cap on learning (0: none)"""
    threads: int = 1
    """torch CPU threads"""
    out_dir: str = "agents/policies"
    """where <algo>-<mode>.zip and .json are written"""
    run_dir: str = "runs/sb3"
    """EvalCallback's best model and evaluations.npz go to <run-dir>/<name> (not shipped)"""
    name: str = ""
    """file stem (default <algo>-<mode>)"""
    n_test: int = 0
    """held-out test targets for the final figures (0: the whole test split)"""
    progress_bar: bool = True
    """show a tqdm progress bar"""
    n_stat_obs: int = 20_000
    """observations sampled for the policy's fixed standardization statistics"""
    bc_source: str = ""
    """SAC one-shot warm start by behaviour cloning: "" (none), "oconnet" (ocon_net.load_pretrained()'s
    proposals), "oconnet:<checkpoint.pt>" (a training checkpoint's) or "labels" (the training split's true
    parameters, the targets O-ConNet is trained on)"""
    bc_epochs: int = 20
    """behaviour-cloning epochs over the training split"""
    bc_prefill: int = 20_000
    """warm start: transitions of the noisy cloned policy put in the replay buffer, then the critics
    are fitted to their rewards (one-shot: Q(s, a) = r) before SAC starts"""


def env_kwargs_for(cfg: TrainConfig) -> dict:
    """The env keywords of a run (saved with the policy; the split is set per use); a family other than
    Bennett adds ``mechanism``."""
    kw = dict(
        n_waypoints=3,
        phase="fixed",
        horizon=1 if cfg.mode == "one-shot" else int(cfg.horizon),
        reward=cfg.reward,
        tol=float(cfg.tol),
    )
    if cfg.mechanism != "bennett":
        kw["mechanism"] = cfg.mechanism
    return kw


def env_id_for(env_kwargs: dict) -> str:
    """``Bennett-v0``, or ``Goldberg-v0`` (the generic family env) when the keywords name a mechanism."""
    return "Goldberg-v0" if "mechanism" in env_kwargs else "Bennett-v0"


def _callbacks(cfg: TrainConfig, eval_env, run_dir: Path):
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList, EvalCallback

    class Progress(BaseCallback):
        """tqdm bar over the timesteps (SB3's own needs ``rich``, which this project does not ship)."""

        def _on_training_start(self):
            from tqdm.auto import tqdm

            self.bar = tqdm(total=cfg.timesteps, desc=f"{cfg.algo}-{cfg.mode}", unit="step", mininterval=2.0)

        def _on_step(self):
            self.bar.update(self.training_env.num_envs)
            return True

        def _on_training_end(self):
            self.bar.close()

    class WallClock(BaseCallback):
        """Stop learning after ``max_minutes`` (the budget is then the steps done, recorded)."""

        def _on_training_start(self):
            self.t0 = time.perf_counter()

        def _on_step(self):
            return cfg.max_minutes <= 0 or time.perf_counter() - self.t0 < 60.0 * cfg.max_minutes

    ev = EvalCallback(
        eval_env,
        n_eval_episodes=cfg.n_eval_episodes,
        eval_freq=max(cfg.eval_freq // cfg.n_envs, 1),
        best_model_save_path=str(run_dir),
        log_path=str(run_dir),
        deterministic=True,
        verbose=0,
    )
    cbs = [ev, WallClock()] + ([Progress()] if cfg.progress_bar else [])
    return CallbackList(cbs), ev


def _model(cfg: TrainConfig, vec_env, extractor: dict):
    from stable_baselines3 import PPO, SAC

    from .sb3_agents import StandardizeExtractor

    policy_kwargs = dict(
        features_extractor_class=StandardizeExtractor,
        features_extractor_kwargs=extractor,
        net_arch=list(cfg.net_arch),
    )
    common = dict(
        policy_kwargs=policy_kwargs, learning_rate=cfg.learning_rate, gamma=cfg.gamma, seed=cfg.seed, device="cpu"
    )
    if cfg.algo == "sac":
        ent = cfg.ent_coef if cfg.ent_coef == "auto" or cfg.ent_coef.startswith("auto") else float(cfg.ent_coef)
        return SAC(
            "MlpPolicy",
            vec_env,
            buffer_size=cfg.buffer_size,
            batch_size=cfg.batch_size,
            learning_starts=cfg.learning_starts,
            train_freq=cfg.train_freq,
            gradient_steps=cfg.gradient_steps,
            ent_coef=ent,
            **common,
        )
    ent = 0.0 if cfg.ent_coef.startswith("auto") else float(cfg.ent_coef)
    policy_kwargs["log_std_init"] = cfg.log_std_init
    return PPO(
        "MlpPolicy",
        vec_env,
        n_steps=cfg.n_steps,
        batch_size=cfg.batch_size,
        n_epochs=cfg.n_epochs,
        ent_coef=ent,
        **common,
    )


def _obs_sample(env_kwargs: dict, n: int, seed: int) -> np.ndarray:
    """Observations for the extractor's statistics: reset obs (one-shot), or a random-action rollout."""
    import gymnasium as gym

    import ocon_env  # noqa: F401  (registers Bennett-v0)

    env = gym.make(env_id_for(env_kwargs), split="train", **env_kwargs)
    out = []
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    n_act = int(env.action_space.shape[0])
    while len(out) < n:
        out.append(obs)
        if env_kwargs["horizon"] == 1:
            obs, _ = env.reset()
            continue
        obs, _, term, trunc, _ = env.step(rng.uniform(-1, 1, n_act).astype(np.float32))
        if term or trunc:
            obs, _ = env.reset()
    env.close()
    return np.asarray(out)


def _bc_targets(source: str, env_kwargs: dict):
    """(obs (M, 7N) float32, target actions (M, 3)) on the training split for behaviour cloning."""
    from ocon_env.env import encode_action

    from .sb3_agents import split_targets

    a, b, feats, c99 = split_targets("train", n_waypoints=int(env_kwargs["n_waypoints"]))
    if source == "oconnet" or source.startswith("oconnet:"):
        import ocon_net

        if source == "oconnet":
            net = ocon_net.load_pretrained()
        else:
            from ocon_net.checkpoint import load_model

            net = load_model(source.split(":", 1)[1])[0]
        out = net.predict(feats)
        a, b = (
            np.asarray(out["a12n"], dtype=np.float64).reshape(-1),
            np.asarray(out["alpha12"], dtype=np.float64).reshape(-1),
        )
    elif source != "labels":
        raise ValueError(f"bc_source must be '', 'labels', 'oconnet' or 'oconnet:<checkpoint>', got {source!r}")
    obs = feats.reshape(len(feats), -1).astype(np.float32)
    act = np.clip(encode_action(a, b, dtype=np.float64), -0.999, 0.999)  # tanh(mean) cannot reach +-1
    return obs, act


def _warm_start(cfg: TrainConfig, model, env_kwargs: dict) -> dict:
    """Behaviour-clone the SAC actor, prefill the replay buffer with its noisy actions, fit the critics.

    One-shot only: every episode ends after one step, so the critics' target is the reward itself.
    """
    import torch
    import torch.nn.functional as Fn

    from .sb3_agents import evaluate_model

    if cfg.algo != "sac" or cfg.mode != "one-shot" or cfg.mechanism != "bennett":
        raise ValueError("the behaviour-cloning warm start is implemented for SAC one-shot on Bennett")
    t0 = time.perf_counter()
    obs, act = _bc_targets(cfg.bc_source, env_kwargs)
    gen = torch.Generator().manual_seed(cfg.seed)
    o, y = torch.as_tensor(obs), torch.as_tensor(act, dtype=torch.float32)
    actor = model.actor
    opt = torch.optim.Adam(actor.parameters(), lr=1e-3)
    for _ in range(cfg.bc_epochs):
        perm = torch.randperm(len(o), generator=gen)
        for i in range(0, len(o), cfg.batch_size):
            j = perm[i : i + cfg.batch_size]
            loss = Fn.mse_loss(actor(o[j], deterministic=True), y[j])
            opt.zero_grad()
            loss.backward()
            opt.step()
    with torch.no_grad():
        bc_loss = float(Fn.mse_loss(actor(o, deterministic=True), y))
    # prefill: the cloned policy's actions with Gaussian noise (and 20 % uniform), scored by the env
    env = model.get_env()
    rng = np.random.default_rng(cfg.seed)
    last = env.reset()
    n = 0
    while n < cfg.bc_prefill:
        with torch.no_grad():
            a = actor(torch.as_tensor(last), deterministic=True).numpy()
        a = np.clip(a + rng.normal(0.0, 0.1, a.shape), -1, 1)
        uni = rng.random(len(a)) < 0.2
        a[uni] = rng.uniform(-1, 1, (int(uni.sum()), 3))
        nxt, r, done, infos = env.step(a.astype(np.float32))
        real_next = nxt.copy()
        for k, d in enumerate(done):
            if d and infos[k].get("terminal_observation") is not None:
                real_next[k] = infos[k]["terminal_observation"]
        model.replay_buffer.add(last, real_next, a, r, done, infos)
        last = nxt
        n += env.num_envs
    # critics: Q_i(s, a) -> r on the buffer (terminal transitions; no bootstrap)
    critic = model.critic
    copt = torch.optim.Adam(critic.parameters(), lr=1e-3)
    for _ in range(2_000):
        data = model.replay_buffer.sample(cfg.batch_size)
        qs = critic(data.observations, data.actions)
        loss = sum(Fn.mse_loss(q, data.rewards) for q in qs)
        copt.zero_grad()
        loss.backward()
        copt.step()
    model.critic_target.load_state_dict(critic.state_dict())
    model.learning_starts = 0
    return {
        "source": cfg.bc_source,
        "bc_epochs": cfg.bc_epochs,
        "bc_mse": bc_loss,
        "prefill": n,
        "critic_fit_steps": 2_000,
        "critic_mse": float(loss.detach()) / 2,
        "val_after_warm_start": evaluate_model(model, env_kwargs, "val", n=1000, rng=cfg.seed),
        "seconds": round(time.perf_counter() - t0, 1),
    }


def train(cfg: TrainConfig, argv: list[str] | None = None) -> dict:
    """Train, ship the best-on-val model and its JSON record; returns the record."""
    if cfg.algo not in ("sac", "ppo"):
        raise ValueError(f"algo must be 'sac' or 'ppo', got {cfg.algo!r}")
    if cfg.mode not in ("one-shot", "refine"):
        raise ValueError(f"mode must be 'one-shot' or 'refine', got {cfg.mode!r}")
    import torch
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv

    import ocon_env  # noqa: F401  (registers Bennett-v0)

    from . import sb3_agents

    if cfg.mechanism != "bennett":
        from ocon_env.mechanisms import names

        if cfg.mechanism not in names():
            raise ValueError(f"mechanism must be 'bennett' or one of {names()}, got {cfg.mechanism!r}")
        if cfg.bc_source:
            raise ValueError("the behaviour-cloning warm start is implemented for Bennett only")
    torch.set_num_threads(cfg.threads)
    out_dir = Path(cfg.out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    stem = cfg.name or sb3_agents.policy_path(cfg.algo, cfg.mode, cfg.mechanism).stem
    run_dir = Path(cfg.run_dir) / stem  # EvalCallback's best model and evaluations.npz (not shipped)
    run_dir.mkdir(parents=True, exist_ok=True)
    env_kwargs = env_kwargs_for(cfg)
    env_id = env_id_for(env_kwargs)

    # envs: training on the train split, evaluation (separate, Monitor-wrapped) on the val split
    vec_env = make_vec_env(
        env_id,
        n_envs=cfg.n_envs,
        seed=cfg.seed,
        env_kwargs=dict(split="train", **env_kwargs),
        vec_env_cls=DummyVecEnv,
    )
    eval_env = make_vec_env(env_id, n_envs=1, seed=cfg.seed + 1000, env_kwargs=dict(split="val", **env_kwargs))
    extractor = sb3_agents.extractor_kwargs(
        _obs_sample(env_kwargs, cfg.n_stat_obs, cfg.seed), n_log=vec_env.observation_space.shape[0]
    )
    model = _model(cfg, vec_env, extractor)
    callback, ev = _callbacks(cfg, eval_env, run_dir)

    t0 = time.perf_counter()
    warm = _warm_start(cfg, model, env_kwargs) if cfg.bc_source else None
    model.learn(total_timesteps=cfg.timesteps, callback=callback)
    wall = time.perf_counter() - t0
    steps_done = int(model.num_timesteps)

    # ship the best model on val (the final one if no evaluation ran)
    best = run_dir / "best_model.zip"
    cls = type(model)
    shipped = cls.load(best, device="cpu") if best.is_file() else model
    zip_path = out_dir / f"{stem}.zip"
    shipped.save(zip_path, exclude=["replay_buffer"])
    curve = {}
    npz = run_dir / "evaluations.npz"
    if npz.is_file():
        with np.load(npz) as d:
            curve = {
                "timesteps": d["timesteps"].tolist(),
                "mean_reward": d["results"].mean(axis=1).tolist(),
                "success_rate": d["successes"].mean(axis=1).tolist() if "successes" in d.files else [],
            }
    test = sb3_agents.evaluate_model(shipped, env_kwargs, "test", n=cfg.n_test or None, rng=cfg.seed)
    val = sb3_agents.evaluate_model(shipped, env_kwargs, "val", n=min(cfg.n_test or 1000, 1000), rng=cfg.seed)
    import stable_baselines3

    if cfg.mechanism == "bennett":
        from ocon_env.dataset import default

        ds = default()
    else:
        from ocon_env.family_data import default as family_default

        ds = family_default(cfg.mechanism)
    record = {
        "algo": cfg.algo,
        "mode": cfg.mode,
        "mechanism": cfg.mechanism,
        "env_id": env_id,
        "config": asdict(cfg),
        "command": "python -m agents.train_sb3 " + " ".join(argv if argv is not None else sys.argv[1:]),
        "budget": {
            "timesteps_requested": cfg.timesteps,
            "timesteps_done": steps_done,
            "wall_seconds": round(wall, 1),
            "cpu_threads": cfg.threads,
            "n_envs": cfg.n_envs,
            "stopped_by_wall_clock": steps_done < cfg.timesteps,
        },
        "warm_start": warm,
        "best_val_mean_reward": float(ev.best_mean_reward),
        "shipped": "best-on-val" if best.is_file() else "final",
        "env_kwargs": env_kwargs,
        "c99": float(ds.c99),
        "dataset_hash": getattr(ds, "content_hash", None),
        "eval_curve_val": curve,
        "val_metrics": val,
        "test_metrics": test,
        "versions": {"stable_baselines3": stable_baselines3.__version__, "torch": torch.__version__},
    }
    zip_path.with_suffix(".json").write_text(json.dumps(record, indent=1) + "\n")
    vec_env.close()
    eval_env.close()
    sb3_agents.load_policy.cache_clear()
    sb3_agents.policy_meta.cache_clear()
    return record


def main(argv: list[str] | None = None) -> int:
    import argparse

    from ocon_env.config_args import add_dataclass, build

    parser = argparse.ArgumentParser(prog="python -m agents.train_sb3", description=__doc__.split("\n\n")[0])
    add_dataclass(parser, TrainConfig)
    argv = sys.argv[1:] if argv is None else argv
    cfg = build(TrainConfig, parser.parse_args(argv))
    rec = train(cfg, argv)
    t = rec["test_metrics"]
    if rec["mechanism"] != "bennett":
        print(
            f"{rec['algo']}-{rec['mechanism']}-{rec['mode']}: {rec['budget']['timesteps_done']} steps in "
            f"{rec['budget']['wall_seconds']} s; test (n={t['n']}): median fit {t['fit_median']:.3g}, "
            f"fit<1e-3 {t['frac_fit_lt_1e-3']:.3f}, fit<1e-6 {t['frac_fit_lt_1e-6']:.3f}, "
            f"shape MAE {t['shape_mae']}"
        )
        return 0
    print(
        f"{rec['algo']}-{rec['mode']}: {rec['budget']['timesteps_done']} steps in {rec['budget']['wall_seconds']} s; "
        f"test (n={t['n']}): median fit {t['fit_median']:.3g}, fit<1e-3 {t['frac_fit_lt_1e-3']:.3f}, "
        f"fit<1e-6 {t['frac_fit_lt_1e-6']:.3f}, a12n MAE {t['a12n_mae']:.3g}, alpha12 MAE {t['alpha12_mae_rad']:.3g} rad"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
