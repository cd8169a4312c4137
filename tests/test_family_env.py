"""Goldberg-v0 and GoldbergPath-v0 (ocon_env.family_env), their codecs and the family path scorer.

Checkers without warnings, determinism, the truth scoring ~0, a fuzz of random and extreme actions,
bad input, and the nearest-point path fit against a dense-grid brute force.
"""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest

import ocon_env  # noqa: F401  (registers the ids)
from ocon_env import family_data as FD
from ocon_env import family_path as FP
from ocon_env import path as P
from ocon_env import scoring as S
from ocon_env.family_codec import PlacedCodec, ShapeCodec
from ocon_env.family_env import FamilyEnv
from ocon_env.family_path_env import FamilyPathEnv, random_problem
from ocon_env.mechanisms import Mechanism, ShapeSpace, get
from ocon_env.protocol import INFEASIBLE_FIT

GOLDBERG = get("goldberg5r")

VARIANTS = [
    {},
    {"horizon": 3},
    {"n_waypoints": 2, "phase": "random"},
    {"phase": "free", "use_velocity": True, "horizon": 2},
    {"use_velocity": True, "noise_std": 0.01},
    {"reward": "neg_log10", "render_mode": "rgb_array"},
]
PATH_VARIANTS = [
    {},
    {"frame": "base", "horizon": 2},
    {"timing": "timed"},
    {"timing": "ordered", "noise_std": 0.01},
    {"arc": True, "reward": "neg_log10", "n_waypoints": 5},
]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> str:
    """A small Goldberg dataset file (grid 9 per axis: 385 shapes in ~0.3 s), loadable by path."""
    path = tmp_path_factory.mktemp("data") / "goldberg-tiny.npz"
    FD.generate(grid_size=9).save(path)
    return str(path)


def make(env_id: str, tiny: str, **kw):
    """The unwrapped env of ``gym.make(env_id)``, Goldberg-v0 on the tiny dataset."""
    extra = {"dataset": tiny} if env_id == "Goldberg-v0" else {}
    return gym.make(env_id, **extra, **kw).unwrapped


def _ids(kw):
    return ",".join(f"{k}={v}" for k, v in kw.items()) or "default"


def rollout(env, seed: int, n_episodes: int = 3) -> list:
    """(obs, reward, terminated, truncated, info) of a few episodes under seeded random actions."""
    rng = np.random.default_rng(seed)
    out = [env.reset(seed=seed)]
    for _ in range(n_episodes):
        done = False
        while not done:
            step = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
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
        assert a.dtype == b.dtype and np.array_equal(a, b)
    else:
        assert a == b


# -- registration, checkers, determinism ----------------------------------------------------------


def test_registered_under_both_ids(tiny):
    assert isinstance(gym.make("Goldberg-v0", dataset=tiny).unwrapped, FamilyEnv)
    assert isinstance(gym.make("ocon_env:Goldberg-v0", dataset=tiny).unwrapped, FamilyEnv)
    assert isinstance(gym.make("GoldbergPath-v0").unwrapped, FamilyPathEnv)
    assert isinstance(gym.make("ocon_env:GoldbergPath-v0").unwrapped, FamilyPathEnv)
    assert make("Goldberg-v0", tiny).action_space.shape == (6,)  # three angles, a (sin, cos) pair each
    assert gym.make("GoldbergPath-v0").action_space.shape == (19,)  # 6 + q 3 + scale 1 + rotation 6 + t 3


@pytest.mark.parametrize(
    "env_id, kw", [("Goldberg-v0", kw) for kw in VARIANTS] + [("GoldbergPath-v0", kw) for kw in PATH_VARIANTS],
    ids=lambda v: v if isinstance(v, str) else _ids(v),
)  # fmt: skip
def test_both_env_checkers_pass_without_warnings(tiny, env_id, kw):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(make(env_id, tiny, **kw))
        sb3_check_env(make(env_id, tiny, **kw), warn=True)


@pytest.mark.parametrize(
    "cls, kw",
    [(FamilyEnv, {}), (FamilyEnv, {"phase": "random", "noise_std": 0.01, "horizon": 3}),
     (FamilyPathEnv, {}), (FamilyPathEnv, {"timing": "timed", "horizon": 2, "noise_std": 0.01})],
)  # fmt: skip
def test_two_envs_one_seed_identical_rollouts(tiny, cls, kw):
    kw = {**kw, "dataset": tiny} if cls is FamilyEnv else kw
    a, b = rollout(cls(**kw), seed=11), rollout(cls(**kw), seed=11)
    assert_same(a, b)
    assert not np.array_equal(a[0][0], rollout(cls(**kw), seed=12)[0][0])


# -- the truth scores ~0 ----------------------------------------------------------------------------

# Bound: the two sides run the same formulas on the same inputs except that the target features were
# computed batched over the split and the codec's sin/cos -> atan2 round trip moves each angle by a few
# ulp of 2 pi (~1e-15 rad); positions move by at most ~1e2 per rad in normalized units on the sampler's
# shapes (a, c <= 3, c99 ~ 5), so 1e-12 leaves three orders of headroom (measured: at most 1.3e-15 over
# 100 test rows of each variant). Free phase adds the nearest-point search, which converges
# quadratically on a curve point, so the same bound holds.
TRUTH_TOL = 1e-12


@pytest.mark.parametrize("kw", [{}, {"phase": "random"}, {"phase": "free"}, {"phase": "free", "use_velocity": True},
                                {"use_velocity": True, "horizon": 3}], ids=_ids)  # fmt: skip
def test_true_shape_scores_zero(tiny, kw):
    env = FamilyEnv(dataset=tiny, split="test", **kw)
    for seed in range(6):
        _, info = env.reset(seed=seed)
        _, reward, terminated, _, info = env.step(env.codec.encode(info["true_shape"], dtype=np.float64))
        assert info["fit"] < TRUTH_TOL and info["is_success"] and terminated
        assert info["shape_error"].max() < 1e-12  # the codec round trip, a few ulp of 2 pi
        assert reward == -info["fit"]


# GoldbergPath: 1e-9 is BennettPath-v0's solved threshold; the truth's fit is round-off of the placed
# trace and of the canonical frame's similarity (measured: at most 6e-15 over 60 problems per variant).
PATH_TRUTH_TOL = 1e-9


@pytest.mark.parametrize("kw", [*PATH_VARIANTS, {"link": 2}, {"link": 4, "frame": "base"}], ids=_ids)
def test_true_design_scores_zero(kw):
    env = FamilyPathEnv(**{k: v for k, v in kw.items() if k != "noise_std"})
    for seed in range(4):
        _, info = env.reset(seed=seed)
        _, _, _, _, info = env.step(env.codec.encode(info["true_x_canonical"], dtype=np.float64))
        assert info["fit"] < PATH_TRUTH_TOL and info["feasible"]
        w = FP.trace(GOLDBERG, info["design_world"], info["theta"], link=env.link)  # the world design meets them
        if env.frame == "world":
            world_wp = env._canon.centroid + env._canon.rho * env._wp @ env._canon.axes.T
            # each waypoint is within sqrt(N) x the RMS distance, fit x rho in world units
            assert (
                np.linalg.norm(w - world_wp, axis=-1).max()
                <= math.sqrt(env.n_waypoints) * PATH_TRUTH_TOL * env._canon.rho
            )


@pytest.mark.parametrize("phase", ["fixed", "free"])
def test_noise_moves_the_observed_waypoints_only(tiny, phase):
    env = FamilyEnv(dataset=tiny, phase=phase, noise_std=0.01)
    _, info = env.reset(seed=1)
    info = env.step(env.codec.encode(info["true_shape"], dtype=np.float64))[4]
    assert info["fit"] > 1e-4  # the noise, ~0.01 per coordinate
    assert info["fit_clean"] < TRUTH_TOL  # against the clean waypoints, at their own nearest angles


def test_on_bennett_it_scores_like_bennetts_closed_form():
    """One env class for every family: FamilyEnv on Bennett data gives Bennett-v0's scorer's fit."""
    env = FamilyEnv(mechanism="bennett", dataset=FD.generate(mechanism="bennett", grid_size=16), split="test")
    assert env.action_space.shape == (3,)  # a12 in [0, 1]: one linear channel; alpha12: a (sin, cos) pair
    rng = np.random.default_rng(0)
    feasible = 0
    for seed in range(30):
        env.reset(seed=seed)
        info = env.step(rng.uniform(-1, 1, 3))[4]
        if not info["feasible"]:
            continue  # Bennett-v0 grades those (10 + excess), the generic protocol does not (10)
        feasible += 1
        a12, alpha12 = info["shape"]
        want, _ = S.waypoint_fit(S.a12_to_norm(a12, env.c99), alpha12, env.target_waypoints, env.c99)
        # the generic protocol agrees with the closed form to 1e-12 (tests/test_protocol.py); measured 1.2e-15
        assert abs(info["fit"] - float(want)) <= 1e-12 * max(float(want), 1.0)
    assert feasible >= 15


def test_observation_is_the_exact_protocol_features(tiny):
    env = FamilyEnv(dataset=tiny, split="val", n_waypoints=4)
    obs, info = env.reset(seed=3)
    want = env.protocol.features(info["true_shape"], 4).ravel()
    assert np.allclose(obs, want.astype(np.float32), rtol=0, atol=1e-6)  # float32 observation, |obs| < 2


def test_infeasible_proposal_gets_the_finite_penalty(tiny):
    env = FamilyEnv(dataset=tiny)
    env.reset(seed=0)
    beta0 = env.codec.encode(np.array([0.0, 1.0, 1.0]), dtype=np.float64)  # sin beta = 0: parallel axes
    _, reward, _, _, info = env.step(beta0)
    assert info["feasible"] is False and info["fit"] == INFEASIBLE_FIT and reward == -INFEASIBLE_FIT


def test_render_and_vector_envs(tiny):
    for env in (
        make("Goldberg-v0", tiny, render_mode="rgb_array", horizon=2),
        make("GoldbergPath-v0", tiny, render_mode="rgb_array"),
    ):
        env.reset(seed=0)
        env.step(np.zeros(env.action_space.shape))
        frame = env.render()
        assert frame.dtype == np.uint8 and frame.shape[2] == 3 and frame.std() > 0
    vec = gym.make_vec("Goldberg-v0", num_envs=2, vectorization_mode="sync", dataset=tiny)
    obs, _ = vec.reset(seed=0)
    assert obs.shape == (2, 21) and not np.array_equal(obs[0], obs[1])  # env i gets seed + i
    _, reward, terminated, _, _ = vec.step(np.zeros((2, 6), np.float32))
    assert np.all(np.isfinite(reward)) and terminated.all()
    vec.close()


# -- codecs -----------------------------------------------------------------------------------------


def test_shape_codec_from_the_shape_space():
    g = ShapeCodec("goldberg5r")
    assert g.size == 6 and [r[0] for r in g.rows()] == ["0, 1", "2, 3", "4, 5"]
    x = GOLDBERG.sample(0, 50)
    assert np.allclose(g.decode(g.encode(x, dtype=np.float64)), x, rtol=0, atol=1e-14)  # ulps of 2 pi
    b = ShapeCodec("bennett")  # a12 in [0, 1]: one linear channel; alpha12: a pair
    assert b.size == 3
    xb = np.array([[0.3, 1.0], [0.9, 5.0]])
    assert np.allclose(b.decode(b.encode(xb, dtype=np.float64)), xb, rtol=0, atol=1e-15)
    assert np.array_equal(b.decode(np.array([[-1.0, 0.0, 1.0], [1.0, 0.0, 1.0]]))[:, 0], [0.0, 1.0])


class _LengthFamily(Mechanism):
    """A shape space with a positive-bounded length (no registered family has one yet): codec only."""

    name, n_joints, coupler_link = "length-test", 4, 2
    shape_space = ShapeSpace(("a", "alpha"), (0.1, 0.0), (10.0, 2 * math.pi), (False, True), "test")
    feasible = dh = joint_angles = joint_rates = sample = None


def test_shape_codec_log_uniform_length():
    c = ShapeCodec(_LengthFamily())
    assert c.size == 3 and c.rows()[0] == ("0", "a in [0.1, 10], log-uniform")
    x = c.decode(np.array([[-1.0, 0.0, 1.0], [0.0, 1.0, 0.0], [1.0, 0.0, -1.0]]))
    assert np.allclose(x, [[0.1, 0.0], [1.0, math.pi / 2], [10.0, math.pi]], rtol=1e-15, atol=0)  # 1 = sqrt(0.1 x 10)
    y = np.array([[0.2, 3.0], [7.5, 6.0]])
    assert np.allclose(c.decode(c.encode(y, dtype=np.float64)), y, rtol=1e-14, atol=0)
    assert np.array_equal(c.encode(np.array([0.01, 0.0]), dtype=np.float64)[:1], [-1.0])  # clipped into the box


def test_placed_codec_round_trip():
    rng = np.random.default_rng(0)
    for frame, size in (("world", 19), ("base", 9)):
        c = PlacedCodec("goldberg5r", frame)
        assert c.size == size
        x = c.decode(rng.uniform(-1, 1, (20, size)))
        assert np.allclose(c.decode(c.encode(x, dtype=np.float64)), x, rtol=0, atol=1e-12)


# -- fuzz ---------------------------------------------------------------------------------------------


def _actions(rng, size: int, n: int) -> list:
    """Box corners (random ones), zeros, single-channel extremes, random interior points, float64."""
    corners = rng.choice([-1.0, 1.0], (16, size)).astype(np.float32)
    singles = np.concatenate([np.eye(size), -np.eye(size), np.zeros((1, size))]).astype(np.float32)
    return [*corners, *singles, *rng.uniform(-1, 1, (n, size)).astype(np.float32), *rng.uniform(-1, 1, (5, size))]


@pytest.mark.parametrize(
    "cls, kw", [(FamilyEnv, kw) for kw in VARIANTS[:5]] + [(FamilyPathEnv, kw) for kw in PATH_VARIANTS[:4]],
    ids=lambda v: v.__name__ if isinstance(v, type) else _ids(v),
)  # fmt: skip
def test_fuzz_random_and_extreme_actions_stay_finite(tiny, cls, kw):
    env = cls(**kw, dataset=tiny) if cls is FamilyEnv else cls(**kw)
    rng = np.random.default_rng(5)
    bad = 0
    obs, _ = env.reset(seed=0)
    for action in _actions(rng, env.action_space.shape[0], 20 if cls is FamilyEnv else 6):
        obs, reward, terminated, truncated, info = env.step(action)
        bad += int(not (np.all(np.isfinite(obs)) and math.isfinite(reward) and math.isfinite(info["fit"])))
        assert env.observation_space.contains(obs)
        if terminated or truncated:
            obs, _ = env.reset()
    assert bad == 0


@pytest.mark.parametrize(
    "action, match",
    [(np.full(6, np.nan), "action must be finite"), (np.full(6, 2.0), r"box \[-1, 1\]\^6"),
     (np.zeros(3), r"shape \(6,\)"), ("left", "numeric array")],
)  # fmt: skip
def test_bad_actions_raise_and_the_episode_goes_on(tiny, action, match):
    env = FamilyEnv(dataset=tiny)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        env.step(action)
    assert np.isfinite(env.step(np.zeros(6))[1])


@pytest.mark.parametrize(
    "options, match",
    [({"bogus": 1}, "unknown reset option"), ({"shape": [1.0, 2.0]}, r"shape \(3,\)"),
     ({"shape": [0.0, 1.0, 1.0]}, "infeasible"), ({"index": -1}, "index must be an integer"),
     ({"shape": [1.0, 0.5, 0.4], "index": 0}, "give one target"), ({"phase": 1.0}, "phase='random' or 'free'"),
     ({"waypoints": np.full((3, 7), 50.0)}, "beyond the observation bound"), ({"x0": [1.0, 0.5, 0.4]}, "refinement"),
     ({"waypoints": np.zeros((2, 3))}, r"shape \(3, 7\) or \(3, 3\)")],
)  # fmt: skip
def test_malformed_options_raise_and_the_env_stays_usable(tiny, options, match):
    env = FamilyEnv(dataset=tiny)
    with pytest.raises(ValueError, match=match):
        env.reset(seed=0, options=options)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(6))
    env.reset(seed=0, options={"shape": [1.0, 0.5, 0.4]})
    assert env.step(np.zeros(6))[4]["feasible"] in (True, False)


def test_bad_constructor_arguments(tiny, tmp_path):
    for kw, match in [({"mechanism": "nope"}, "unknown mechanism"), ({"phase": "x"}, "phase"), ({"n_waypoints": 1}, ">= 2"),
                      ({"split": "x"}, "split"), ({"horizon": 0}, "horizon"), ({"reward": "x"}, "reward"),
                      ({"split": "ood"}, "empty"), ({"mechanism": "bennett"}, "of family 'goldberg5r'")]:  # fmt: skip
        with pytest.raises(ValueError, match=match):
            FamilyEnv(dataset=tiny, **kw)
    with pytest.raises(ValueError, match="no dataset file"):
        FamilyEnv(dataset=tmp_path / "none.npz")
    with pytest.raises(ValueError, match="FamilyDataset"):
        FamilyEnv(dataset=3)
    for kw, match in [
        ({"timing": "x"}, "timing"),
        ({"frame": "x"}, "frame"),
        ({"link": 5}, "link"),
        ({"arc": (0, 10)}, "arc"),
    ]:
        with pytest.raises(ValueError, match=match):
            FamilyPathEnv(**kw)
    env = FamilyPathEnv(timing="timed")
    with pytest.raises(ValueError, match="needs the 'delta' option"):
        env.reset(options={"waypoints": np.eye(7, 3)})


# -- the family path scorer against a dense-grid brute force ------------------------------------------


def _problems(n_problems: int, noise: float, seed: int) -> list:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n_problems):
        p = random_problem(GOLDBERG, rng, 7)
        w = p["wp"] if noise == 0 else p["wp"] + rng.normal(0, noise * P.waypoint_radius(p["wp"]), (7, 3))
        out.append((p["x"], w, p["theta"]))
    return out


def test_path_fit_on_curve_waypoints_is_round_off():
    for x, w, theta in _problems(8, 0.0, 1):
        r = FP.fit(GOLDBERG, x, w)
        assert r.fit < 1e-12 and r.feasible  # Gauss-Newton converges quadratically on a curve point
        delta = theta - theta[0]
        rt = FP.fit(GOLDBERG, x, w, timing="timed", delta=delta)
        assert rt.fit < 1e-12 and abs((rt.phase - theta[0] + math.pi) % (2 * math.pi) - math.pi) < 1e-9


def test_path_fit_batches_like_one_design_at_a_time():
    probs = _problems(3, 0.05, 4)
    x, w = np.stack([p[0] for p in probs]), np.stack([p[1] for p in probs])
    r = FP.fit(GOLDBERG, x, w)
    assert r.fit.shape == (3,) and r.theta.shape == (3, 7) and r.residuals.shape == (3, 7, 3)
    for i, (xi, wi, _) in enumerate(probs):  # the same computation, design by design
        assert r.fit[i] == FP.fit(GOLDBERG, xi, wi).fit
    both = FP.fit(GOLDBERG, x[:1], w)  # one design against three waypoint sets broadcasts
    assert both.fit.shape == (3,) and both.fit[0] == r.fit[0]
    bad = x[0].copy()
    bad[0] = 0.0  # sin beta = 0: parallel axes
    assert FP.fit(GOLDBERG, bad, w[0]).fit == INFEASIBLE_FIT


def test_path_fit_against_a_dense_grid_brute_force():
    g = 20_000
    dense = 2 * np.pi * np.arange(g) / g
    for x, w, _ in _problems(6, 0.05, 2):
        r = FP.fit(GOLDBERG, x, w)
        curve = FP.trace(GOLDBERG, x, dense)
        d = np.sqrt(np.min(np.sum((w[:, None, :] - curve[None]) ** 2, -1), axis=1))
        rho = float(P.waypoint_radius(w))
        brute = math.sqrt(np.mean(d * d)) / rho
        # the brute force overestimates: the distance to the curve is |v|-Lipschitz in theta, so each
        # waypoint's sampled distance is at most vmax h / 2 above the true one, and so is the RMS (triangle
        # inequality in R^N); v in world units is s |trace_velocity|
        shape, s, q, _, _ = FP.split_design(GOLDBERG, x)
        vmax = s * np.linalg.norm(GOLDBERG.trace_velocity(shape, dense, point=q), axis=-1).max()
        slack = vmax * (2 * np.pi / g) / 2 / rho
        assert brute - slack - 1e-12 <= r.fit <= brute + 1e-12
        assert r.fit <= brute * (1 + 1e-9)  # and Gauss-Newton's point is at least as near as every sample


def test_ppo_smoke_run(tiny, tmp_path):
    from stable_baselines3 import PPO
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.monitor import Monitor

    env = Monitor(gym.make("Goldberg-v0", dataset=tiny, horizon=4, reward="neg_log10"))
    model = PPO("MlpPolicy", env, n_steps=64, batch_size=32, n_epochs=2, seed=0, device="cpu")
    model.learn(total_timesteps=128)
    model.save(tmp_path / "ppo")
    mean, _ = evaluate_policy(PPO.load(tmp_path / "ppo", device="cpu"), env, n_eval_episodes=3)
    assert np.isfinite(mean) and model.num_timesteps >= 128


def test_docstring_examples_run():
    import doctest

    from ocon_env import family_env

    # the examples load the default Goldberg dataset (generated on first use in about 4 s, then cached)
    assert doctest.testmod(family_env, raise_on_error=False).failed == 0
