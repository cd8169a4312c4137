"""Bennett-v0: checkers, determinism, vector envs, the action map, scoring, bad input, a PPO smoke run."""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest

import ocon_env
from ocon_env import dataset as D
from ocon_env import scoring as S
from ocon_env.env import (
    A12N_MAX,
    A12N_MIN,
    INFEASIBLE_FIT,
    BennettEnv,
    decode_action,
    encode_action,
    observation_layout,
)
from ocon_env.env_targets import split_targets

VARIANTS = [
    {},
    {"horizon": 4},
    {"n_waypoints": 2},
    {"n_waypoints": 5, "horizon": 3},
    {"phase": "random"},
    {"phase": "random", "horizon": 3, "noise_std": 0.01},
    {"phase": "free"},
    {"phase": "free", "use_velocity": True, "horizon": 3},
    {"use_velocity": True},
    {"noise_std": 0.02},
    {"reward": "neg_log10", "horizon": 2},
    {"render_mode": "rgb_array"},
]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> str:
    """A small dataset file (580 samples), loadable by path in worker processes."""
    path = tmp_path_factory.mktemp("data") / "tiny.npz"
    D.generate(grid_size=30).save(path)
    return str(path)


def make(tiny, **kw) -> BennettEnv:
    return gym.make("Bennett-v0", dataset=tiny, **kw).unwrapped


def rollout(env, seed: int, n_episodes: int = 3) -> list:
    """(obs, reward, terminated, truncated, info) of a few episodes under seeded random actions."""
    rng = np.random.default_rng(seed)
    out = []
    obs, info = env.reset(seed=seed)
    out.append((obs, info))
    for _ in range(n_episodes):
        done = False
        while not done:
            step = env.step(rng.uniform(-1, 1, 3).astype(np.float32))
            out.append(step)
            done = step[2] or step[3]
        out.append(env.reset())
    return out


def assert_same(a, b):
    assert type(a) is type(b)
    if isinstance(a, (tuple, list)):
        assert len(a) == len(b)
        for x, y in zip(a, b, strict=True):
            assert_same(x, y)
    elif isinstance(a, dict):
        assert a.keys() == b.keys()
        for k in a:
            assert_same(a[k], b[k])
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype
        assert np.array_equal(a, b)
    else:
        assert a == b


def truth_action(info) -> np.ndarray:
    return encode_action(info["true_a12n"], info["true_alpha12"], dtype=np.float64)


# -- registration, checkers, determinism ----------------------------------------------------------


def test_registered_under_both_ids(tiny):
    a = gym.make("Bennett-v0", dataset=tiny)
    b = gym.make("ocon_env:Bennett-v0", dataset=tiny)
    assert isinstance(a.unwrapped, BennettEnv)
    assert isinstance(b.unwrapped, BennettEnv)
    assert a.spec.entry_point == "ocon_env.env:BennettEnv"
    assert ocon_env.__version__ == "0.1.0"


@pytest.mark.parametrize("kw", VARIANTS, ids=lambda kw: ",".join(f"{k}={v}" for k, v in kw.items()) or "default")
def test_both_env_checkers_pass_without_warnings(tiny, kw):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(make(tiny, **kw))
        sb3_check_env(make(tiny, **kw), warn=True)


@pytest.mark.parametrize("kw", [{}, {"phase": "random", "noise_std": 0.01, "horizon": 4}, {"phase": "free"}])
def test_two_envs_one_seed_identical_rollouts(tiny, kw):
    a = rollout(make(tiny, **kw), seed=11)
    b = rollout(make(tiny, **kw), seed=11)
    assert_same(a, b)
    c = rollout(make(tiny, **kw), seed=12)
    assert not np.array_equal(a[0][0], c[0][0])


def test_split_data_loaded_once_per_process(tiny):
    assert make(tiny).targets is make(tiny, horizon=3).targets
    assert make(tiny).targets is not make(tiny, split="test").targets
    env = make(tiny, split="test")
    assert len(env.targets.a12n) == len(D.load(tiny).split("test"))
    assert env.targets is split_targets(tiny, "test", env.n_waypoints)  # the process-wide cache


@pytest.mark.parametrize(
    "kw, want",
    [
        ({}, {"waypoints": (0, 21)}),
        ({"phase": "random", "n_waypoints": 2}, {"waypoints": (0, 14), "phase": (14, 16)}),
        (
            {"n_waypoints": 4, "horizon": 3},
            {"waypoints": (0, 28), "proposal": (28, 31), "residuals": (31, 43), "feasible": (43, 44),
             "log_fit": (44, 45), "steps_left": (45, 46)},
        ),
        (
            {"phase": "random", "horizon": 2},
            {"waypoints": (0, 21), "phase": (21, 23), "proposal": (23, 26), "residuals": (26, 35),
             "feasible": (35, 36), "log_fit": (36, 37), "steps_left": (37, 38)},
        ),
    ],
)  # fmt: skip
def test_observation_layout_is_the_documented_table(tiny, kw, want):
    """D = 7N (+2 with phase="random") (+3N + 6 with horizon > 1), blocks in the docstring table's order."""
    env = make(tiny, **kw)
    assert {k: (v.start, v.stop) for k, v in env.obs_layout.items()} == want
    assert list(env.obs_layout) == list(want)
    assert env.observation_space.shape == (max(stop for _, stop in want.values()),)


# -- the action map ------------------------------------------------------------------------------------


def test_encode_decode_are_inverses():
    rng = np.random.default_rng(0)
    a12n = np.exp(rng.uniform(math.log(A12N_MIN), math.log(A12N_MAX), 1000))
    alpha12 = rng.uniform(0, 2 * np.pi, 1000)
    u = encode_action(a12n, alpha12, dtype=np.float64)
    assert u.shape == (1000, 3)
    assert np.all(np.abs(u) <= 1)
    a2, b2 = decode_action(u)
    np.testing.assert_allclose(a2, a12n, rtol=1e-13)
    np.testing.assert_allclose(np.abs(np.angle(np.exp(1j * (b2 - alpha12)))), 0, atol=1e-13)
    assert np.all((b2 >= 0) & (b2 < 2 * np.pi))
    # float32: in the action space, a12n to ~3e-7 relative
    u32 = encode_action(a12n, alpha12)
    assert u32.dtype == np.float32
    assert all(gym.spaces.Box(-1, 1, (3,), np.float32).contains(x) for x in u32[:20])
    np.testing.assert_allclose(decode_action(u32)[0], a12n, rtol=1e-6)
    # the other way: actions whose angle channels lie on the unit circle
    v = rng.uniform(-1, 1, (1000, 3))
    v[:, 1:] /= np.linalg.norm(v[:, 1:], axis=1, keepdims=True)
    np.testing.assert_allclose(encode_action(*decode_action(v), dtype=np.float64), v, atol=1e-12)
    # the box's corners map to the documented range
    np.testing.assert_allclose(decode_action([[-1, 0, 1], [1, 1, 0]]), [[A12N_MIN, A12N_MAX], [0, np.pi / 2]])
    with pytest.raises(ValueError, match="finite"):
        encode_action(np.nan, 1.0)


def test_codec_module_and_its_scalar_twin():
    from ocon_env import action_codec
    from ocon_env import env as env_module

    for name in ("A12N_MIN", "A12N_MAX", "decode_action", "encode_action"):  # the env's names still work
        assert getattr(env_module, name) is getattr(action_codec, name), name
    u = np.concatenate([np.random.default_rng(2).uniform(-1, 1, (200, 3)), [[-1, 0, 1], [1, 1, 0], [0, 0, 0]]])
    a12n, alpha12 = action_codec.decode_action(u)
    for i, row in enumerate(u):
        one = action_codec.decode_one(*row.tolist())
        assert one[0] == pytest.approx(a12n[i], rel=1e-15), row
        assert one[1] == pytest.approx(alpha12[i], rel=1e-15, abs=1e-15), row
    assert action_codec.action_channels(np.array([0.5, -1.0, 1.0], np.float32)) == (0.5, -1.0, 1.0)
    assert action_codec.action_channels([0.5, -1, 1]) == (0.5, -1.0, 1.0)


def test_env_decodes_like_decode_action(tiny):
    env = make(tiny, horizon=5)
    env.reset(seed=0)
    for u in np.random.default_rng(1).uniform(-1, 1, (4, 3)).astype(np.float32):
        info = env.step(u)[4]
        a12n, alpha12 = decode_action(u)
        assert info["a12n"] == pytest.approx(float(a12n), rel=1e-14)
        assert info["alpha12"] == pytest.approx(float(alpha12), abs=1e-14)
        assert info["a12"] == pytest.approx(float(S.a12_to_raw(a12n, env.c99)), rel=1e-14)


# -- scoring ------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kw",
    [
        {},
        {"phase": "random"},
        {"phase": "free"},
        {"use_velocity": True},
        {"phase": "random", "use_velocity": True},
        {"phase": "free", "use_velocity": True},
    ],
)
def test_true_mechanism_scores_zero(tiny, kw):
    env = make(tiny, **kw)
    for seed in range(3):
        _, info = env.reset(seed=seed)
        _, reward, terminated, truncated, info = env.step(truth_action(info))
        assert info["fit"] < 1e-9
        assert info["feasible"]
        assert info["is_success"]
        assert reward == -info["fit"]
        assert terminated
        assert not truncated
        assert info["a12n_error"] < 1e-12
        assert info["alpha12_error"] < 1e-12
    _, info = env.reset(seed=5)
    assert env.step(encode_action(info["true_a12n"] * 1.1, info["true_alpha12"]))[4]["fit"] > 1e-4


def test_observation_is_the_exact_features_of_the_truth(tiny):
    env = make(tiny, n_waypoints=4, phase="random")
    obs, info = env.reset(seed=3)
    phi = info["phase_offset"]
    want = S.features(info["true_a12n"], info["true_alpha12"], env.c99, 4, phase=phi)
    # the observation is the float64 features cast to float32: 6e-8 relative rounding, so rtol 1e-6;
    # atol 1e-7 for components near 0 (velocities ~1e-3 carry absolute rounding ~1e-10)
    layout = env.obs_layout
    np.testing.assert_allclose(obs[layout["waypoints"]], want.ravel(), rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(obs[layout["phase"]], [math.cos(phi), math.sin(phi)], atol=1e-7)
    assert layout["phase"].stop == obs.size  # nothing after the phase in one-shot mode
    ds = D.load(tiny).split("train")
    assert info["true_a12n"] == ds.a12n[info["index"]]
    assert info["true_alpha12"] == ds.alpha12[info["index"]]


def test_infeasible_proposal_gets_the_finite_penalty(tiny):
    for reward in ("neg_fit", "neg_log10"):
        env = make(tiny, reward=reward, horizon=2)
        env.reset(seed=0)
        u = encode_action(2e-4, np.pi / 2)  # |sin alpha12| = 1 > a12n c99
        obs, r, _, _, info = env.step(u)
        excess = 1.0 / (float(decode_action(u)[0]) * env.c99) - 1.0
        assert not info["feasible"]
        assert not info["is_success"]
        assert info["fit"] == pytest.approx(INFEASIBLE_FIT + excess)
        assert np.isfinite(r)
        assert np.all(np.isfinite(obs))
        assert env.observation_space.contains(obs)
        assert r == pytest.approx(-info["fit"] if reward == "neg_fit" else -math.log10(info["fit"] + 1e-9))


@pytest.mark.parametrize(
    "kw", [{"horizon": 50, "tol": 0.0}, {"horizon": 50, "tol": 0.0, "phase": "free", "use_velocity": True}]
)
def test_any_action_in_the_box_gives_finite_rewards_and_in_space_observations(tiny, kw):
    env = make(tiny, **kw)
    corners = np.array(np.meshgrid([-1, 0, 1], [-1, 0, 1], [-1, 0, 1])).reshape(3, -1).T.astype(np.float32)
    actions = np.concatenate([corners, np.random.default_rng(0).uniform(-1, 1, (40, 3)).astype(np.float32)])
    env.reset(seed=0)
    for u in actions:
        obs, reward, terminated, truncated, info = env.step(u)
        assert np.isfinite(reward)
        assert np.isfinite(info["fit"])
        assert env.observation_space.contains(obs)
        if terminated or truncated:
            env.reset()


def test_targets_from_options(tiny):
    env = make(tiny, n_waypoints=3)
    obs, info = env.reset(options={"a12": 0.6, "alpha12": 1.2})
    a12n = 0.6 / 0.4 / env.c99
    np.testing.assert_allclose(obs, S.features(a12n, 1.2, env.c99, 3).ravel(), rtol=1e-6, atol=1e-8)
    assert info["true_a12"] == pytest.approx(0.6)
    assert "index" not in info
    assert env.step(encode_action(a12n, 1.2, dtype=np.float64))[4]["fit"] < 1e-12
    for cols in (7, 3):
        wp = S.features(a12n, 1.2, env.c99, 3)[:, :cols]
        obs, info = env.reset(options={"waypoints": wp})
        assert "true_a12n" not in info
        assert obs[env.obs_layout["waypoints"]].reshape(3, 7)[0, :3] == pytest.approx(wp[0, :3])
        info = env.step(encode_action(a12n, 1.2, dtype=np.float64))[4]
        assert info["fit"] < 1e-12
        assert "a12n_error" not in info
    _, info = env.reset(options={"index": 7})
    assert info["index"] == 7


def test_free_phase_reports_the_twin_error(tiny):
    env = make(tiny, phase="free")
    _, info = env.reset(seed=0, options={"a12": 0.6, "alpha12": 1.0, "phase": 2.0})
    twin = encode_action(info["true_a12n"], np.pi - 1.0, dtype=np.float64)
    info = env.step(twin)[4]
    assert info["fit"] < 1e-9  # the twin traces the same circle
    assert info["alpha12_error"] == pytest.approx(np.pi - 2.0)
    assert info["alpha12_twin_error"] < 1e-12
    # velocity *directions* do not tell the twins apart either (same circle, same sense of motion):
    # the twin still fits to ~1e-6, so the twin error is reported with use_velocity too
    env = make(tiny, phase="free", use_velocity=True)
    env.reset(seed=0, options={"a12": 0.6, "alpha12": 1.0, "phase": 2.0})
    info = env.step(twin)[4]
    assert info["fit"] < 1e-4
    assert info["alpha12_twin_error"] < 1e-12
    assert "alpha12_twin_error" not in make(tiny, phase="random").reset(seed=0)[1]


def test_noise_moves_the_observed_waypoints_only(tiny):
    env = make(tiny, noise_std=0.01)
    obs, info = env.reset(seed=0)
    clean = S.features(info["true_a12n"], info["true_alpha12"], env.c99, 3)
    dev = obs[env.obs_layout["waypoints"]].reshape(3, 7) - clean
    assert 1e-4 < np.std(dev[:, :3]) < 0.05
    assert np.allclose(dev[:, 3:], 0, atol=1e-7)
    info = env.step(truth_action(info))[4]
    assert info["fit_clean"] < 1e-9
    assert info["fit"] > 1e-4


def test_refinement_mode(tiny):
    env = make(tiny, horizon=3, tol=1e-6)
    layout = env.obs_layout
    obs, info = env.reset(seed=0, options={"x0": (0.05, 1.0)})
    np.testing.assert_allclose(obs[layout["proposal"]], encode_action(0.05, 1.0), atol=1e-7)
    assert obs[layout["steps_left"]].item() == 1.0
    assert info["fit"] > 0
    obs, r, terminated, truncated, info = env.step(env.action_space.sample())
    assert not terminated
    assert not truncated
    assert obs[layout["steps_left"]].item() == pytest.approx(2 / 3)
    a = truth_action(info)
    obs, r, terminated, truncated, info = env.step(a)
    assert terminated
    assert not truncated
    assert info["is_success"]
    assert np.allclose(obs[layout["residuals"]], 0, atol=1e-7)
    assert obs[layout["feasible"]].item() == 1.0
    assert obs[layout["log_fit"]].item() == pytest.approx(math.log10(info["fit"] + 1e-9), abs=1e-5)
    env.reset(seed=1)
    flags = [env.step(env.action_space.sample())[2:4] for _ in range(3)]
    assert flags == [(False, False), (False, False), (False, True)]  # truncated at the horizon


def test_render_rgb_array(tiny):
    env = make(tiny, render_mode="rgb_array", horizon=2)
    env.reset(seed=0)
    before = env.render()
    env.step(env.action_space.sample())
    after = env.render()
    assert before.shape == after.shape
    assert before.dtype == np.uint8
    assert before.shape[2] == 3
    assert not np.array_equal(before, after)  # the proposal is drawn


# -- bad input ------------------------------------------------------------------------------------------


def test_step_before_reset_and_after_the_end(tiny):
    env = make(tiny)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(env.action_space.sample())
    env.reset(seed=0)
    env.step(env.action_space.sample())
    with pytest.raises(RuntimeError, match="reset"):
        env.step(env.action_space.sample())
    env.reset()
    assert env.step(env.action_space.sample())[2]


@pytest.mark.parametrize(
    "action, match",
    [
        (np.array([np.nan, 0, 0], np.float32), "finite"),
        (np.array([0, np.inf, 0]), "finite"),
        (np.array([1.5, 0, 0], np.float32), r"box \[-1, 1\]"),
        (np.zeros(2, np.float32), r"shape \(3,\)"),
        (np.zeros((1, 3)), r"shape \(3,\)"),
        ("abc", "numeric"),
    ],
)
def test_bad_actions_raise_and_the_episode_goes_on(tiny, action, match):
    env = make(tiny, horizon=2)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        env.step(action)
    _, _, terminated, truncated, info = env.step([0.0, 0.5, 0.5])  # lists are accepted
    assert not terminated
    assert not truncated
    assert np.isfinite(info["fit"])


@pytest.mark.parametrize(
    "options, match",
    [
        ({"target": 1}, "unknown reset option"),
        ({"a12": np.nan, "alpha12": 1.0}, "'a12' must be finite"),
        ({"a12": 0.5}, "both 'a12'"),
        ({"a12": 1.5, "alpha12": 1.0}, r"open interval \(0, 1\)"),
        ({"a12": 0.05, "alpha12": 1.5}, "infeasible"),
        ({"a12": [0.4, 0.5], "alpha12": 1.0}, "scalar"),
        ({"waypoints": np.zeros((4, 7))}, r"shape \(3, 7\) or \(3, 3\)"),
        ({"waypoints": np.full((3, 7), np.nan)}, "'waypoints' must be finite"),
        ({"waypoints": np.full((3, 3), 50.0)}, "observation bound"),
        ({"waypoints": np.zeros((3, 3)), "index": 0}, "give one target"),
        ({"index": 10**6}, "index must be an integer"),
        ({"phase": 1.0}, "phase='fixed'"),
        ({"x0": (0.1, 1.0)}, "horizon > 1"),
    ],
)
def test_malformed_options_raise_and_the_env_stays_usable(tiny, options, match):
    env = make(tiny)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        env.reset(options=options)
    with pytest.raises(RuntimeError, match="reset"):  # the failed reset started no episode
        env.step(env.action_space.sample())
    obs, _ = env.reset(seed=1)
    assert env.observation_space.contains(obs)
    assert env.step(env.action_space.sample())[2]


def test_more_bad_options(tiny):
    with pytest.raises(ValueError, match="needs"):
        make(tiny, use_velocity=True).reset(options={"waypoints": np.zeros((3, 3))})
    with pytest.raises(ValueError, match="shape"):
        make(tiny, horizon=3).reset(options={"x0": (0.1, 1.0, 2.0)})
    with pytest.raises(ValueError, match="x0's a12n"):
        make(tiny, horizon=3).reset(options={"x0": (-0.1, 1.0)})
    with pytest.raises(RuntimeError, match="before reset"):
        make(tiny, render_mode="rgb_array").render()
    with pytest.raises(ValueError, match="dict"):
        make(tiny).reset(options=[1, 2])


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"n_waypoints": 1}, "n_waypoints"),
        ({"phase": "loose"}, "phase must be one of"),
        ({"horizon": 0}, "horizon"),
        ({"reward": "fit"}, "reward must be one of"),
        ({"noise_std": -1.0}, "noise_std"),
        ({"tol": float("nan")}, "tol"),
        ({"split": "dev"}, "split must be one of"),
        ({"render_mode": "human"}, "render_mode"),
    ],
)
def test_bad_constructor_arguments(tiny, kw, match):
    with pytest.raises(ValueError, match=match):
        BennettEnv(dataset=tiny, **kw)


def test_bad_dataset_argument(tmp_path):
    with pytest.raises(ValueError, match="no dataset file"):
        BennettEnv(dataset=tmp_path / "missing.npz")
    with pytest.raises(ValueError, match="dataset must be"):
        BennettEnv(dataset=3)


# -- vector envs and SB3 ---------------------------------------------------------------------------------


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_gymnasium_make_vec(tiny, mode):
    envs = gym.make_vec("Bennett-v0", num_envs=2, vectorization_mode=mode, dataset=tiny, horizon=2)
    try:
        obs, info = envs.reset(seed=3)
        assert obs.shape == (2, envs.single_observation_space.shape[0])
        assert obs.dtype == np.float32
        assert not np.array_equal(obs[0], obs[1])  # env i is seeded with seed + i
        for _ in range(3):
            obs, reward, terminated, truncated, info = envs.step(envs.action_space.sample())
            assert reward.shape == (2,)
            assert np.all(np.isfinite(reward))
            assert "fit" in info
    finally:
        envs.close()
    single = make(tiny, horizon=2)
    envs = gym.make_vec("Bennett-v0", 2, vectorization_mode="sync", dataset=tiny, horizon=2)
    np.testing.assert_array_equal(single.reset(seed=4)[0], envs.reset(seed=3)[0][1])  # env i gets seed + i
    envs.close()


@pytest.mark.parametrize("cls", ["DummyVecEnv", "SubprocVecEnv"])
def test_sb3_vec_envs(tiny, cls):
    from stable_baselines3.common import vec_env

    # "ocon_env:" imports the package in worker processes (forkserver) that never imported it
    venv = getattr(vec_env, cls)([lambda: gym.make("ocon_env:Bennett-v0", dataset=tiny, phase="random")] * 2)
    try:
        venv.seed(0)
        obs = venv.reset()
        assert obs.shape == (2, observation_layout(3, "random")["phase"].stop)
        for _ in range(3):
            obs, reward, done, infos = venv.step(np.stack([venv.action_space.sample() for _ in range(2)]))
            assert np.all(done)
            assert "terminal_observation" in infos[0]
            assert np.all(reward <= 0)
    finally:
        venv.close()


def test_ppo_smoke_run(tiny, tmp_path):
    from stable_baselines3 import PPO
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.monitor import Monitor

    env = Monitor(gym.make("Bennett-v0", dataset=tiny, horizon=4, reward="neg_log10"))
    model = PPO("MlpPolicy", env, n_steps=64, batch_size=32, n_epochs=2, seed=0, device="cpu")
    model.learn(total_timesteps=256)
    model.save(tmp_path / "ppo")
    mean, _ = evaluate_policy(PPO.load(tmp_path / "ppo", device="cpu"), env, n_eval_episodes=3)
    assert np.isfinite(mean)
    assert model.num_timesteps >= 256


def test_docstring_example_runs():
    import doctest

    import ocon_env.env

    result = doctest.testmod(ocon_env.env, optionflags=doctest.ELLIPSIS)
    assert result.attempted >= 5
    assert result.failed == 0


def test_target_accessors_are_copies(tiny):
    env = make(tiny)
    assert env.unwrapped.target_waypoints is None
    env.reset(seed=0)
    wp = env.unwrapped.target_waypoints
    assert wp.shape == (env.unwrapped.n_waypoints, 3)
    wp[:] = 0.0  # a copy: the episode's target is untouched
    assert np.abs(env.unwrapped.target_waypoints).max() > 0
    np.testing.assert_array_equal(env.unwrapped.target_theta, ocon_env.features.waypoint_angles(3))
