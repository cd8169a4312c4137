"""BennettMotion-v0: both env checkers without warnings, the generating design scores ~0 (clean and noisy),
the normalized observation, the world mapping, refusals, and a fuzz of random and extreme actions."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest

import ocon_env  # noqa: F401  (registers the environments)
from agents.motion_problems import make_problem
from ocon_env.design_file import pose_error

SOLVED = 1e-9  # agents.result.SUCCESS_FIT; the truth decodes and scores to ~5e-15 (measured, 50 problems)


@pytest.mark.parametrize("kw", [{}, {"mechanism": "goldberg5r", "n_poses": 5}], ids=["bennett", "goldberg5r"])
def test_both_env_checkers_pass_without_warnings(kw):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gym.make("BennettMotion-v0", **kw).unwrapped)
        sb3_check_env(gym.make("BennettMotion-v0", **kw).unwrapped, warn=True)


@pytest.mark.parametrize("kw", [{}, {"mechanism": "goldberg5r"}, {"n_poses": 7}], ids=["bennett", "goldberg5r", "n7"])
def test_the_generating_design_solves_its_problem(kw):
    env = gym.make("BennettMotion-v0", **kw)
    n = env.unwrapped.n_poses
    assert env.action_space.shape == (env.unwrapped.codec.size + 6,)
    for seed in range(10):
        obs, info = env.reset(seed=seed)
        assert obs.shape == (9 * n,) and env.observation_space.contains(obs)
        u = env.unwrapped.encode(info["true_x"], dtype=np.float64)
        assert np.abs(u).max() <= 1.0  # every generated problem has an action in the box that solves it
        _, reward, terminated, truncated, info = env.step(u)
        assert terminated and not truncated and info["feasible"] and info["is_success"]
        assert info["fit"] <= SOLVED and reward == -info["fit"]


def test_noise_moves_the_poses_not_the_truth():
    env = gym.make("BennettMotion-v0", noise_std=1e-3, n_poses=6)
    for seed in range(5):
        _, info = env.reset(seed=seed)
        _, _, _, _, info = env.step(env.unwrapped.encode(info["true_x"], dtype=np.float64))
        assert info["fit_clean"] <= SOLVED  # the generating design against the poses before noise
        # noise 1e-3 of L per axis and 1e-3 rad per axis: the rms error is ~sqrt(3) 1e-3 of each kind
        assert 1e-4 < info["fit"] < 2e-2


def test_observation_is_normalized_and_the_design_maps_back_to_the_world():
    prob = make_problem(4, 5)
    env = gym.make("BennettMotion-v0", n_poses=5)
    obs, info = env.reset(seed=0, options={"poses": prob.poses})
    assert "true_x" not in info
    rows = obs.reshape(5, 9).astype(np.float64)
    # float32 observation: ~1e-7 relative
    np.testing.assert_allclose(rows[:, :3].mean(0), 0.0, atol=1e-6)
    np.testing.assert_allclose(np.sqrt((rows[:, :3] ** 2).sum(1).mean()), 1.0, rtol=1e-6)
    np.testing.assert_allclose(rows[:, 3:6], prob.poses[:, :3, 0], atol=1e-7)
    rng = np.random.default_rng(0)
    checked = 0
    for _ in range(20):
        env.reset(options={"poses": prob.poses})
        _, _, _, _, info = env.step(rng.uniform(-1.0, 1.0, env.action_space.shape).astype(np.float32))
        if not info["feasible"]:
            continue
        d, f = info["design_world"], info["frame_world"]
        body = d.link_frames(info["theta"])[:, d.link] @ f
        # the pose error is scale free: the world design scores what the normalized one did (round-off)
        assert abs(pose_error(prob.poses, body) - info["fit"]) <= 1e-9 * max(1.0, info["fit"])
        checked += 1
    assert checked >= 5


def test_refusals():
    with pytest.raises(ValueError, match="n_poses"):
        gym.make("BennettMotion-v0", n_poses=2)
    with pytest.raises(ValueError, match="link"):
        gym.make("BennettMotion-v0", link=4)
    env = gym.make("BennettMotion-v0").unwrapped
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(env.action_space.shape))
    with pytest.raises(ValueError, match="unknown reset options"):
        env.reset(options={"waypoints": np.zeros((4, 3))})
    with pytest.raises(ValueError, match="shape"):
        env.reset(options={"poses": np.tile(np.eye(4), (3, 1, 1))})
    bad = np.tile(np.eye(4), (4, 1, 1))
    bad[0, 0, 0] = 2.0
    with pytest.raises(ValueError, match="rigid"):
        env.reset(options={"poses": bad})
    with pytest.raises(ValueError, match="coincide"):
        env.reset(options={"poses": np.tile(np.eye(4), (4, 1, 1))})
    env.reset(seed=0)
    with pytest.raises(ValueError, match="box"):
        env.step(np.full(env.action_space.shape, 1.5))


def test_fuzz_random_and_extreme_actions_stay_finite():
    env = gym.make("BennettMotion-v0").unwrapped
    rng = np.random.default_rng(1)
    a = env.action_space.shape[0]
    actions = [rng.uniform(-1.0, 1.0, a) for _ in range(150)]
    actions += [np.zeros(a), np.ones(a), -np.ones(a)] + [rng.choice([-1.0, 0.0, 1.0], a) for _ in range(47)]
    bad = feasible = 0
    for i, u in enumerate(actions):
        obs, _ = env.reset(seed=i)
        obs, reward, _, _, info = env.step(np.asarray(u, dtype=np.float32))
        feasible += info["feasible"]
        bad += not (np.isfinite(reward) and np.all(np.isfinite(obs)) and np.isfinite(info["fit"]))
    assert bad == 0
    assert feasible > 50  # random actions reach the scorer, not only the infeasible branch (measured 62 %)
