"""SB3 agents: the shipped policies load, act, and score in Bennett-v0; tiny training runs work."""

import json

import gymnasium as gym
import numpy as np
import pytest
import torch

import ocon_env  # noqa: F401  (registers Bennett-v0)
from agents import sb3_agents as A
from agents import train_sb3 as T
from ocon_env import scoring as S
from ocon_env.env import A12N_MAX, A12N_MIN, LOG_EPS, decode_action

torch.set_num_threads(1)
SHIPPED = [k for k in A.KINDS if A.available(k, "one-shot")]


def test_one_shot_policies_are_shipped():
    assert set(SHIPPED) == {"sac", "ppo"}


@pytest.fixture(scope="module")
def targets():
    return A.split_targets("test", n=200, rng=1)


@pytest.mark.parametrize("kind", SHIPPED)
def test_shipped_policy_acts(kind, targets):
    a, b, feats, c99 = targets
    a12n, alpha12 = A.run_policy(kind, feats, c99)
    assert a12n.shape == alpha12.shape == (len(a),)
    assert np.all(np.isfinite(a12n)) and np.all(np.isfinite(alpha12))
    assert np.all((a12n >= A12N_MIN * (1 - 1e-9)) & (a12n <= A12N_MAX * (1 + 1e-9)))
    assert np.all((alpha12 >= 0) & (alpha12 < 2 * np.pi))
    again = A.run_policy(kind, feats, c99)
    np.testing.assert_array_equal(again[0], a12n)  # deterministic
    one = A.run_policy(kind, feats[0], c99)  # a single (N, 7) problem
    np.testing.assert_allclose(one[0], a12n[:1], rtol=1e-6)


@pytest.mark.parametrize("kind", SHIPPED)
def test_shipped_policy_beats_random_proposals(kind, targets):
    a, b, feats, c99 = targets
    fit = S.waypoint_fit(*A.run_policy(kind, feats, c99), feats[..., :3], c99)[0]
    rand = decode_action(np.random.default_rng(0).uniform(-1, 1, (len(a), 3)))
    fit_rand = S.waypoint_fit(*rand, feats[..., :3], c99)[0]
    assert np.median(fit) < 0.2 * np.median(fit_rand)


@pytest.mark.parametrize("kind", SHIPPED)
def test_recorded_test_metrics_reproduce(kind):
    meta = A.policy_meta(kind, "one-shot")
    rec = meta["test_metrics"]
    n = meta["config"]["n_test"] or None
    got = A.evaluate_split(kind, "test", n=n, rng=meta["config"]["seed"])
    assert got["n"] == rec["n"]
    for key in ("fit_median", "frac_fit_lt_1e-3", "a12n_mae", "alpha12_mae_rad"):
        assert got[key] == pytest.approx(rec[key], rel=1e-5, abs=1e-9), key
    assert meta["budget"]["timesteps_done"] > 0 and meta["env_kwargs"]["horizon"] == 1


@pytest.mark.parametrize("kind", SHIPPED)
def test_evaluate_policy_in_bennett(kind):
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.monitor import Monitor

    model = A.load_policy(kind)
    kw = A.policy_env_kwargs(kind)
    env = Monitor(gym.make("Bennett-v0", split="test", **kw))
    env.reset(seed=0)
    rewards, lengths = evaluate_policy(model, env, n_eval_episodes=20, return_episode_rewards=True)
    assert len(rewards) == 20 and all(n == 1 for n in lengths)
    assert np.all(np.isfinite(rewards))
    # the env's score of the policy's action is the batched pipeline's, target by target
    raw = gym.make("Bennett-v0", split="test", **kw)
    a, b, feats, c99 = A.split_targets("test")
    idx = [0, 7, 99]
    a12n, alpha12 = A.run_policy(kind, feats[idx], c99)
    fit_batch = S.waypoint_fit(a12n, alpha12, feats[idx, :, :3], c99)[0]
    for j, i in enumerate(idx):
        obs, info = raw.reset(options={"index": i})
        assert info["true_a12n"] == pytest.approx(a[i], rel=1e-12)
        action, _ = model.predict(obs, deterministic=True)
        _, reward, term, _, info = raw.step(np.clip(action, -1, 1))
        assert term and info["fit"] == pytest.approx(fit_batch[j], rel=1e-5, abs=1e-9)
        if kw["reward"] == "neg_log10":
            assert reward == pytest.approx(-np.log10(info["fit"] + LOG_EPS))


def test_propose_for_problems_and_bad_input(targets):
    from agents._problem import make_problem

    kind = SHIPPED[0]
    a, b, feats, c99 = targets
    problem = make_problem(feats[:4], c99=c99)
    a12n, alpha12, info = A.propose(kind, problem)
    assert a12n.shape == (4,) and info["nit"].tolist() == [1] * 4 and info["nfev"].tolist() == [0] * 4
    with pytest.raises(ValueError, match="unknown options"):
        A.propose(kind, problem, bogus=1)
    with pytest.raises(ValueError, match="fixed phase"):
        A.propose(kind, make_problem(feats[:4], c99=c99, phase="free"))
    with pytest.raises(ValueError, match=r"\(B, N, 7\)"):
        A.run_policy(kind, feats[:4, :, :3], c99)
    with pytest.raises(ValueError, match="c99"):
        A.run_policy(kind, feats[:4], c99 * 1.1)
    with pytest.raises(ValueError, match="finite"):
        A.run_policy(kind, np.full((1, 3, 7), np.nan), c99)
    with pytest.raises(ValueError, match="kind"):
        A.run_policy("dqn", feats[:4], c99)


def test_synthesize_registry_runs_sb3_methods(targets):
    agents = pytest.importorskip("agents")
    if not hasattr(agents, "synthesize") or "sb3_sac" not in agents.methods():
        pytest.skip("the agents registry is not installed")
    a, b, feats, c99 = targets
    res = agents.synthesize(feats[:3], method="sb3_sac")
    fit = S.waypoint_fit(res.a12n, res.alpha12, feats[:3, :, :3], c99)[0]
    np.testing.assert_allclose(res.fit, fit, rtol=1e-9)
    direct = A.run_policy("sac", feats[:3], c99)
    np.testing.assert_allclose(res.a12n, direct[0], rtol=1e-12)


@pytest.mark.parametrize(
    "algo,mode,extra",
    [
        ("sac", "one-shot", dict(timesteps=300, learning_starts=100, buffer_size=1000, batch_size=32)),
        ("ppo", "one-shot", dict(timesteps=128, n_steps=64, batch_size=32, n_epochs=2)),
        ("sac", "refine", dict(timesteps=120, learning_starts=40, buffer_size=500, batch_size=16, horizon=4)),
    ],
)
def test_tiny_training_run(tmp_path, algo, mode, extra):
    cfg = T.TrainConfig(
        algo=algo,
        mode=mode,
        seed=3,
        eval_freq=60,
        n_eval_episodes=3,
        net_arch=(16, 16),
        out_dir=str(tmp_path),
        run_dir=str(tmp_path / "runs"),
        n_test=20,
        n_stat_obs=200,
        progress_bar=False,
        **extra,
    )
    rec = T.train(cfg, argv=["--tiny"])
    zip_path = tmp_path / f"{algo}-{mode}.zip"
    assert zip_path.is_file()
    on_disk = json.loads(zip_path.with_suffix(".json").read_text())
    assert on_disk["budget"]["timesteps_done"] >= cfg.timesteps
    assert on_disk["env_kwargs"]["horizon"] == (1 if mode == "one-shot" else 4)
    assert on_disk["test_metrics"]["n"] == 20 and rec["eval_curve_val"]["timesteps"]
    from stable_baselines3 import PPO, SAC

    model = (SAC if algo == "sac" else PPO).load(zip_path, device="cpu")
    env = gym.make("Bennett-v0", split="val", **on_disk["env_kwargs"])
    obs, _ = env.reset(seed=0)
    action, _ = model.predict(obs, deterministic=True)
    assert env.action_space.contains(np.clip(action, -1, 1).astype(np.float32))


@pytest.mark.skipif(not A.available("ppo", "refine"), reason="no shipped refinement policy")
def test_shipped_refinement_policy(targets):
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.monitor import Monitor

    a, b, feats, c99 = targets
    kw = A.policy_env_kwargs("ppo", "refine")
    assert kw["horizon"] > 1
    x0 = np.stack([np.full(20, 0.5), np.full(20, 1.0)], axis=1)  # (a12n, alpha12), a poor start
    a12n, alpha12 = A.run_policy("ppo", feats[:20], c99, mode="refine", x0=x0, rng=0)
    fit = S.waypoint_fit(a12n, alpha12, feats[:20, :, :3], c99)[0]
    fit0 = S.waypoint_fit(x0[:, 0], x0[:, 1], feats[:20, :, :3], c99)[0]
    assert np.all(np.isfinite(fit)) and np.all(fit <= fit0) and np.median(fit) < 0.1 * np.median(fit0)
    env = Monitor(gym.make("Bennett-v0", split="test", **kw))
    env.reset(seed=0)
    rewards, lengths = evaluate_policy(
        A.load_policy("ppo", "refine"), env, n_eval_episodes=3, return_episode_rewards=True
    )
    assert np.all(np.isfinite(rewards)) and all(1 <= n <= kw["horizon"] for n in lengths)
