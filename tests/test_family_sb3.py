"""SB3 one-shot agents on Goldberg-v0: the shipped policies load, act and serve the registry; a tiny
training run of ``agents.train_sb3 --mechanism goldberg5r`` writes a policy and its record."""

import json

import gymnasium as gym
import numpy as np
import pytest
import torch

import agents
import ocon_env  # noqa: F401  (registers Goldberg-v0)
from agents import sb3_agents as A
from agents import train_sb3 as T
from ocon_env import family_data
from ocon_env.protocol import Protocol

torch.set_num_threads(1)
G = "goldberg5r"
ALGOS = ("ppo", "sac")


@pytest.fixture(scope="module")
def targets():
    return A.family_split_targets(G, "test", n=100, rng=1)


@pytest.mark.parametrize("algo", ALGOS)
def test_shipped_goldberg_policy_acts(algo, targets):
    assert A.available(algo, "one-shot", G)
    x, feats, c99 = targets
    shapes = A.run_family_policy(algo, G, feats, c99)
    assert shapes.shape == (len(x), 3)
    assert np.all((shapes >= 0.0) & (shapes < 2 * np.pi))
    np.testing.assert_array_equal(A.run_family_policy(algo, G, feats, c99), shapes)  # deterministic
    assert A.run_family_policy(algo, G, feats[0], c99).shape == (1, 3)  # one (N, 7) problem
    # the same decoded proposal as the env's own step: the policy acts on Goldberg-v0's observation
    env = gym.make("Goldberg-v0", split="test", **A.policy_env_kwargs(algo, "one-shot", G))
    obs, _ = env.reset(seed=0, options={"waypoints": feats[3]})
    action, _ = A.load_policy(algo, "one-shot", G).predict(obs, deterministic=True)
    _, _, _, _, info = env.step(np.clip(action, -1, 1))
    np.testing.assert_array_equal(info["shape"], A.run_family_policy(algo, G, feats[3], c99)[0])
    # a batch's float32 forward pass rounds differently from one row's (measured 2e-7 rad after atan2);
    # 1e-5 rad is 100x that, far below any fit this policy reaches (its median fit ~1e-2)
    np.testing.assert_allclose(info["shape"], shapes[3], rtol=0, atol=1e-5)
    with pytest.raises(ValueError, match="c99"):
        A.run_family_policy(algo, G, feats, c99 * 1.01)
    with pytest.raises(ValueError, match="waypoints"):
        A.run_family_policy(algo, G, feats[:, :2], c99)


@pytest.mark.parametrize("algo", ALGOS)
def test_shipped_goldberg_policy_matches_its_card(algo):
    """The record's val figures come back from the shipped zip (float32 forward passes may differ in the
    last bits between CPUs: a fit ~1e-2 moves by ~1e-7 of it, so 1e-4 relative is far outside round-off)."""
    card = A.policy_meta(algo, "one-shot", G)
    assert card["mechanism"] == G and card["env_id"] == "Goldberg-v0" and card["config"]["threads"] == 1
    assert card["budget"]["wall_seconds"] <= 600.0
    val = A.evaluate_split(algo, "val", n=card["val_metrics"]["n"], rng=card["config"]["seed"], mechanism=G)
    for key in ("fit_median", "fit_p10", "fit_p90"):
        assert val[key] == pytest.approx(card["val_metrics"][key], rel=1e-4)


@pytest.mark.parametrize("method", ["sb3_ppo", "sb3_sac"])
def test_synthesize_runs_the_goldberg_policy(method, targets):
    x, feats, c99 = targets
    assert method in agents.methods(available=True, mechanism=G)
    res = agents.synthesize(feats[:20], method, mechanism=G, c99=c99)
    assert res.x.shape == (20, 3) and np.all(res.nfev == 0)
    fit, ok = Protocol(G, c99).waypoint_fit(res.x, feats[:20, :, :3])
    np.testing.assert_allclose(res.fit, fit, rtol=1e-12, atol=0)  # the front door's own rescoring
    np.testing.assert_array_equal(res.x, A.run_family_policy(method[4:], G, feats[:20], c99))
    one = agents.synthesize(feats[0], method, mechanism=G, c99=c99)
    assert one.x.shape == (3,) and one.mechanism == G


def test_without_the_policy_file_the_method_is_unavailable(monkeypatch, tmp_path, targets):
    _, feats, c99 = targets
    monkeypatch.setattr(A, "POLICY_DIR", tmp_path)
    assert "sb3_ppo" not in agents.methods(available=True, mechanism=G)
    with pytest.raises(agents.MethodUnavailable, match="no shipped PPO policy"):
        agents.synthesize(feats[0], "sb3_ppo", mechanism=G, c99=c99)


def test_tiny_goldberg_training_run(tmp_path):
    cfg = T.TrainConfig(
        algo="ppo", mechanism=G, timesteps=128, n_envs=1, n_steps=64, batch_size=32, n_epochs=1, eval_freq=64,
        n_eval_episodes=4, n_test=20, n_stat_obs=64, out_dir=str(tmp_path / "pol"), run_dir=str(tmp_path / "runs"),
        progress_bar=False,
    )  # fmt: skip
    rec = T.train(cfg, ["--mechanism", G])
    path = tmp_path / "pol" / "ppo-goldberg5r-one-shot.zip"
    assert path.is_file()
    card = json.loads(path.with_suffix(".json").read_text())
    assert card["env_kwargs"]["mechanism"] == G and card["test_metrics"]["n"] == 20 == rec["test_metrics"]["n"]
    assert card["c99"] == pytest.approx(float(family_data.default(G).c99), rel=0, abs=0)
    assert card["test_metrics"]["shape_names"] == ["beta", "alpha", "gamma"]


def test_training_refuses_what_the_family_path_lacks(tmp_path):
    with pytest.raises(ValueError, match="mechanism"):
        T.train(T.TrainConfig(mechanism="nope", out_dir=str(tmp_path)))
    with pytest.raises(ValueError, match="warm start"):
        T.train(T.TrainConfig(mechanism=G, bc_source="labels", out_dir=str(tmp_path)))
