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
    assert np.all(np.isfinite(a12n))
    assert np.all(np.isfinite(alpha12))
    assert np.all((a12n >= A12N_MIN * (1 - 1e-9)) & (a12n <= A12N_MAX * (1 + 1e-9)))
    assert np.all((alpha12 >= 0) & (alpha12 < 2 * np.pi))
    again = A.run_policy(kind, feats, c99)
    np.testing.assert_array_equal(again[0], a12n)  # deterministic
    one = A.run_policy(kind, feats[0], c99)  # a single (N, 7) problem
    # one row (GEMV) and 200 rows (GEMM) sum in another order: float32 actions differ by up to ~6e-7
    # (measured against float64 in test_recorded_test_metrics_reproduce), and the decoding
    # a12n = exp(c + u0 ln(2e4) / 2) turns du0 into a relative da12n of 4.95 du0: 3e-6, so 1e-5
    np.testing.assert_allclose(one[0], a12n[:1], rtol=1e-5)


@pytest.mark.parametrize("kind", SHIPPED)
def test_shipped_policy_beats_random_proposals(kind, targets):
    a, b, feats, c99 = targets
    fit = S.waypoint_fit(*A.run_policy(kind, feats, c99), feats[..., :3], c99)[0]
    rand = decode_action(np.random.default_rng(0).uniform(-1, 1, (len(a), 3)))
    fit_rand = S.waypoint_fit(*rand, feats[..., :3], c99)[0]
    assert np.median(fit) < 0.2 * np.median(fit_rand)


RECORDED_KEYS = ("fit_median", "frac_fit_lt_1e-3", "a12n_mae", "alpha12_mae_rad")


def _float64_actions(model, obs: np.ndarray) -> np.ndarray:
    """The deterministic action of ``model`` evaluated in float64 (a copy of its policy), clipped like the env.

    SB3 casts every Box observation to float32 in ``preprocess_obs``; the copy skips that cast, so the
    result is the float32 policy's exact value up to float64 round-off (the reference for its error).
    """
    import copy
    from unittest import mock

    import stable_baselines3.common.policies as sb3_policies

    policy = copy.deepcopy(model.policy).double()
    keep = lambda o, space, normalize_images=True: o  # noqa: E731
    with mock.patch.object(sb3_policies, "preprocess_obs", keep):
        u, _ = policy.predict(np.asarray(obs, dtype=np.float64), deterministic=True)  # float64 in, float64 out
    return np.clip(u, -1.0, 1.0)


def _metric_tolerances(model, a, b, feats, c99) -> tuple[dict, dict]:
    """The metrics of the float32 policy here and, per metric, the most another CPU's float32 can move it.

    Derivation: this CPU's float32 actions u32 sit at a distance e = u32 - u64 from the exact (float64)
    ones; another CPU's kernels sum in another order and land at a comparable distance, so two CPUs
    differ by at most about 2 |e| per action; 2x safety gives a band of 4 |e|.
    - medians and means aggregate thousands of independent round-off errors: perturb every action by
      +-4 RMS(e) per action channel (all +, all -, and random signs) and take the largest move;
    - the fraction under a threshold changes only through samples whose fit sits within its own float32
      band of the threshold: perturb by +-4 max(e) (a single sample may carry the largest error) and count
      the samples that cross.
    """
    from ocon_env.env import decode_action

    obs = feats.reshape(len(feats), -1).astype(np.float32)
    u32 = np.clip(np.asarray(model.predict(obs, deterministic=True)[0], dtype=np.float64), -1.0, 1.0)
    err = u32 - _float64_actions(model, obs)

    def figures(u):
        a12n, alpha12 = decode_action(np.clip(u, -1.0, 1.0))
        return A.quality(a12n, alpha12, a, b, feats[..., :3], c99), S.waypoint_fit(a12n, alpha12, feats[..., :3], c99)[
            0
        ]

    base, fit = figures(u32)
    gen = np.random.default_rng(0)
    signs = [np.ones_like(u32), -np.ones_like(u32)] + [gen.choice([-1.0, 1.0], size=u32.shape) for _ in range(4)]
    rms, worst = 4 * np.sqrt(np.mean(err**2, axis=0)), 4 * np.abs(err).max(axis=0)
    tol = dict.fromkeys(RECORDED_KEYS, 0.0)
    crossed = np.zeros(len(fit), dtype=bool)
    for sign in signs:
        moved = figures(u32 + sign * rms)[0]
        for key in ("fit_median", "a12n_mae", "alpha12_mae_rad"):
            tol[key] = max(tol[key], abs(moved[key] - base[key]))
        crossed |= (figures(u32 + sign * worst)[1] < 1e-3) != (fit < 1e-3)
    tol["frac_fit_lt_1e-3"] = crossed.sum() / len(fit)
    return base, tol


@pytest.mark.parametrize("kind", SHIPPED)
def test_recorded_test_metrics_reproduce(kind):
    meta = A.policy_meta(kind, "one-shot")
    rec = meta["test_metrics"]
    n = meta["config"]["n_test"] or None
    assert meta["budget"]["timesteps_done"] > 0
    assert meta["env_kwargs"]["horizon"] == 1
    a, b, feats, c99 = A.split_targets("test", n, 3, meta["config"]["seed"])
    got, tol = _metric_tolerances(A.load_policy(kind), a, b, feats, c99)
    assert got["n"] == rec["n"]
    for key in RECORDED_KEYS:
        assert abs(got[key] - rec[key]) <= tol[key], (key, got[key], rec[key], tol[key])
    # the band is tight enough to catch a real change: the other shipped policy, or this one on waypoints
    # moved by 1e-4 relative (well above float32's 6e-8), is outside it
    other = A.quality(*A.run_policy("sac" if kind == "ppo" else "ppo", feats, c99), a, b, feats[..., :3], c99)
    assert abs(other["fit_median"] - rec["fit_median"]) > tol["fit_median"]
    nudged = A.quality(*A.run_policy(kind, feats * (1 + 1e-4), c99), a, b, feats[..., :3], c99)
    assert abs(nudged["fit_median"] - rec["fit_median"]) > tol["fit_median"]
    assert abs(nudged["alpha12_mae_rad"] - rec["alpha12_mae_rad"]) > tol["alpha12_mae_rad"]


@pytest.mark.parametrize("kind", SHIPPED)
def test_evaluate_policy_in_bennett(kind):
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.monitor import Monitor

    model = A.load_policy(kind)
    kw = A.policy_env_kwargs(kind)
    env = Monitor(gym.make("Bennett-v0", split="test", **kw))
    env.reset(seed=0)
    rewards, lengths = evaluate_policy(model, env, n_eval_episodes=20, return_episode_rewards=True)
    assert len(rewards) == 20
    assert all(n == 1 for n in lengths)
    assert np.all(np.isfinite(rewards))
    # the env's score of the policy's action is the batched pipeline's, target by target
    raw = gym.make("Bennett-v0", split="test", **kw)
    a, b, feats, c99 = A.split_targets("test")
    idx = [0, 7, 99]
    for i in idx:
        obs, info = raw.reset(options={"index": i})
        assert info["true_a12n"] == pytest.approx(a[i], rel=1e-12)
        action, _ = model.predict(obs, deterministic=True)
        # the batched scorer on the very action the env got, so policy round-off does not enter: the
        # env's scalar scorer and the batched one differ only in float64 libm last bits (test_scoring)
        fit_batch = S.waypoint_fit(*decode_action(np.clip(action[None], -1, 1)), feats[i : i + 1, :, :3], c99)[0]
        _, reward, term, _, info = raw.step(np.clip(action, -1, 1))
        assert term
        assert info["fit"] == pytest.approx(fit_batch[0], rel=1e-12, abs=1e-300)
        if kw["reward"] == "neg_log10":
            assert reward == pytest.approx(-np.log10(info["fit"] + LOG_EPS))


def test_propose_for_problems_and_bad_input(targets):
    from agents import make_problem

    kind = SHIPPED[0]
    a, b, feats, c99 = targets
    problem = make_problem(feats[:4], c99=c99)
    a12n, alpha12, info = A.propose(kind, problem)
    assert a12n.shape == (4,)
    assert info["nit"].tolist() == [1] * 4
    assert info["nfev"].tolist() == [0] * 4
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
    import agents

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
    assert on_disk["test_metrics"]["n"] == 20
    assert rec["eval_curve_val"]["timesteps"]
    from stable_baselines3 import PPO, SAC

    model = (SAC if algo == "sac" else PPO).load(zip_path, device="cpu")
    env = gym.make("Bennett-v0", split="val", **on_disk["env_kwargs"])
    obs, _ = env.reset(seed=0)
    action, _ = model.predict(obs, deterministic=True)
    assert env.action_space.contains(np.clip(action, -1, 1).astype(np.float32))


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
    assert np.all(np.isfinite(fit))
    assert np.all(fit <= fit0)
    assert np.median(fit) < 0.1 * np.median(fit0)
    env = Monitor(gym.make("Bennett-v0", split="test", **kw))
    env.reset(seed=0)
    rewards, lengths = evaluate_policy(
        A.load_policy("ppo", "refine"), env, n_eval_episodes=3, return_episode_rewards=True
    )
    assert np.all(np.isfinite(rewards))
    assert all(1 <= n <= kw["horizon"] for n in lengths)


def test_path_policy_proposes_and_lm_refines_within_budget():
    from agents import synthesize_path
    from ocon_env import path as P
    from ocon_env import path_data as PD

    w = PD.generate(n_problems=1, n_waypoints=6, seed=3).waypoints[0]
    alone = synthesize_path(w, method="sb3")
    assert alone.nfev == 1
    assert alone.fit == pytest.approx(float(P.fit(alone.design, w).fit), rel=1e-12)
    refined = synthesize_path(w, method="sb3+lm", budget=50)
    assert refined.nfev <= 50
    assert refined.fit <= alone.fit
