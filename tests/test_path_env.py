"""BennettPath-v0: checkers, determinism, the action map, errors, render, fuzzing and Design properties."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest

import ocon_env  # noqa: F401  (registers BennettPath-v0)
from ocon_env import path as P
from ocon_env import path_data as PD
from ocon_env.path_env import BennettPathEnv, decode_action, encode_action

VARIANTS = [
    {},
    {"timing": "ordered"},
    {"timing": "timed"},
    {"frame": "base"},
    {"frame": "base", "timing": "timed", "arc": True},
    {"horizon": 3, "noise_std": 0.01},
    {"n_waypoints": 8, "arc": (90.0, 180.0), "reward": "neg_log10"},
    {"render_mode": "rgb_array"},
]
IDS = [",".join(f"{k}={v}" for k, v in kw.items()) or "default" for kw in VARIANTS]


def make(**kw) -> BennettPathEnv:
    return gym.make("BennettPath-v0", **kw).unwrapped


@pytest.mark.parametrize("kw", VARIANTS, ids=IDS)
def test_both_env_checkers_pass_without_warnings(kw):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(make(**kw))
        sb3_check_env(make(**kw), warn=True)


@pytest.mark.parametrize("kw", VARIANTS[:6], ids=IDS[:6])
def test_the_true_design_solves_its_problem(kw):
    env = make(**kw)
    for seed in range(3):
        _, info = env.reset(seed=seed)
        u = encode_action(info["true_x_canonical"], env.frame, dtype=np.float64)
        _, reward, *_, info = env.step(u)
        if env.noise_std == 0:
            # float64 action channels: decode(encode(x)) to ~1e-15, then a fit at round-off
            assert info["fit"] <= 1e-9
            assert info["is_success"]
        else:
            assert info["fit_clean"] <= 1e-9
            assert info["fit"] > 1e-4  # scored against the noisy points
        assert info["feasible"]
        assert isinstance(info["design"], P.Design)
        assert info["theta"].shape == (env.n_waypoints,)
        assert np.isfinite(reward)


def test_design_world_reproduces_the_given_waypoints():
    env = make()
    probs = PD.generate(n_problems=1, seed=3)
    d = probs.design(0)
    _, info = env.reset(seed=0, options={"waypoints": probs.waypoints[0], "design": d})
    np.testing.assert_allclose(info["true_x"], d.to_vector())
    _, _, _, _, info = env.step(encode_action(info["true_x_canonical"], dtype=np.float64))
    assert float(P.fit(info["design_world"], probs.waypoints[0]).fit) <= 1e-9


def _rollout(env, seed):
    rng = np.random.default_rng(seed)
    out = [env.reset(seed=seed)]
    for _ in range(4):
        done = False
        while not done:
            step = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
            out.append(step)
            done = step[2] or step[3]
        out.append(env.reset())
    return out


def _same(a, b):
    if isinstance(a, (tuple, list)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, np.ndarray):
        return a.dtype == b.dtype and np.array_equal(a, b)
    return a == b


@pytest.mark.parametrize("kw", [{}, {"timing": "timed", "horizon": 3, "noise_std": 0.02}, {"frame": "base"}])
def test_determinism_under_seeds(kw):
    a, b = _rollout(make(**kw), 5), _rollout(make(**kw), 5)
    assert _same(a, b)
    c = _rollout(make(**kw), 6)
    assert not np.array_equal(a[0][0], c[0][0])


def test_free_timing_hides_the_order():
    env = make()
    probs = PD.generate(n_problems=1, seed=4)
    obs = [env.reset(seed=s, options={"waypoints": probs.waypoints[0]})[0].reshape(6, 3) for s in range(6)]
    assert any(not np.array_equal(obs[0], o) for o in obs[1:])  # shuffled
    rows = {tuple(np.round(r, 6)) for r in obs[0]}
    assert all({tuple(np.round(r, 6)) for r in o} == rows for o in obs)  # the same set each time


def test_vector_env():
    envs = gym.make_vec("BennettPath-v0", num_envs=3, vectorization_mode="sync")
    obs, _ = envs.reset(seed=0)
    assert obs.shape == (3, 18)
    assert len({o.tobytes() for o in obs}) == 3  # env i gets seed + i
    obs, reward, term, trunc, _ = envs.step(envs.action_space.sample())
    assert reward.shape == (3,)
    assert term.all()
    assert np.all(np.isfinite(reward))
    envs.close()


def test_encode_decode_are_inverses():
    rng = np.random.default_rng(0)
    probs = PD.generate(n_problems=200, seed=9)
    for frame in P.FRAMES:
        env = make(frame=frame)
        xs = []
        for i in range(200):
            _, info = env.reset(seed=i)
            xs.append(info["true_x_canonical"])
        x = np.array(xs)
        inside = np.all(np.abs(encode_action(x, frame, dtype=np.float64)) < 1, axis=1)
        assert inside.mean() > 0.95  # the box covers the generator's distribution
        back = decode_action(encode_action(x[inside], frame, dtype=np.float64), frame)
        cols = list(range(12)) if frame == "world" else [0, 3, 4, 5]
        # affine maps and a Gram-Schmidt of exact columns: round-off of values up to ~50
        np.testing.assert_allclose(back[:, cols], x[inside][:, cols], atol=1e-12)
        np.testing.assert_allclose(np.exp(1j * back[:, 1]), np.exp(1j * x[inside][:, 1]), atol=1e-14)
    u = rng.uniform(-1, 1, (500, 16))
    u[:, 1:3] /= np.linalg.norm(u[:, 1:3], axis=1, keepdims=True)  # unit angle channels
    x = decode_action(u)
    rot = P.rotation_matrix(x[:, 6:9])
    np.testing.assert_allclose(encode_action(x, dtype=np.float64)[:, :7], u[:, :7], atol=1e-12)
    np.testing.assert_allclose(rot[:, :, 0], u[:, 7:10] / np.linalg.norm(u[:, 7:10], axis=1, keepdims=True), atol=1e-12)
    del probs


@pytest.mark.parametrize(
    "action, message",
    [
        (np.full(16, np.nan), "finite"),
        (np.full(16, 2.0), "box"),
        (np.zeros(3), "shape"),
        ("left", "numeric"),
    ],
)
def test_bad_actions_are_clear_errors_and_the_env_survives(action, message):
    env = make()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=message):
        env.step(action)
    env.step(np.zeros(16, np.float32))  # still usable


@pytest.mark.parametrize(
    "kw, options, message",
    [
        ({}, {"colour": 1}, "unknown"),
        ({}, {"waypoints": np.zeros((5, 3))}, "shape"),
        ({}, {"waypoints": np.ones((6, 3))}, "coincide"),
        ({}, {"waypoints": np.full((6, 3), np.nan)}, "finite"),
        ({}, {"delta": np.zeros(6)}, "waypoints"),
        ({"timing": "timed"}, {"waypoints": np.eye(6, 3)}, "delta"),
        ({}, {"waypoints": np.eye(6, 3), "design": 3}, "Design"),
        ({"frame": "base"}, {"waypoints": np.eye(6, 3) * 100}, "within"),
        ({}, "no dict", "dict"),
    ],
)
def test_bad_options_are_clear_errors(kw, options, message):
    env = make(**kw)
    with pytest.raises(ValueError, match=message):
        env.reset(seed=0, options=options)
    env.reset(seed=0)


@pytest.mark.parametrize(
    "kw, message",
    [
        ({"n_waypoints": 2}, "n_waypoints"),
        ({"timing": "soon"}, "timing"),
        ({"frame": "moon"}, "frame"),
        ({"horizon": 0}, "horizon"),
        ({"noise_std": -1.0}, "noise_std"),
        ({"arc": (10.0, 500.0)}, "arc_deg"),
        ({"render_mode": "human"}, "render_mode"),
    ],
)
def test_bad_arguments_are_clear_errors(kw, message):
    with pytest.raises(ValueError, match=message):
        BennettPathEnv(**kw)


def test_step_order_is_enforced():
    env = make()
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(16, np.float32))
    env.reset(seed=0)
    env.step(np.zeros(16, np.float32))
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(16, np.float32))


def test_render_rgb_array():
    env = make(render_mode="rgb_array")
    _, info = env.reset(seed=0)
    env.step(encode_action(info["true_x_canonical"], dtype=np.float64))
    frame = env.render()
    assert frame.dtype == np.uint8
    assert frame.shape == (480, 480, 3)
    assert frame.std() > 0


# -- fuzzing ------------------------------------------------------------------------------------


def test_step_decodes_like_decode_action():
    """The step's scalar decoder against the public array one, on random and degenerate actions."""
    from ocon_env.path_env import _decode_one

    rng = np.random.default_rng(3)
    u = rng.uniform(-1, 1, (4000, 16))
    u[:50, 7:10] = 0.0  # a zero first column
    u[50:100, 10:13] = 2 * u[50:100, 7:10]  # parallel columns
    u[100:150, 1:3] = [[0.0, 1.0]] * 50  # alpha12 = 0 exactly
    for frame in P.FRAMES:
        m = 16 if frame == "world" else 6
        for a in u[:, :m]:
            x, y = decode_action(a, frame), _decode_one(a, frame)
            # the same formulas in another summation order; the rotation vector's factor
            # angle / (2 sin angle) reaches 1.6e3 1e-3 rad from a half turn: ~1e-13 there
            np.testing.assert_allclose(y, x, rtol=0, atol=1e-12 * max(1.0, np.abs(x).max()))


@pytest.mark.parametrize("kw", [{}, {"frame": "base"}, {"noise_std": 0.05}])
def test_step_scores_like_the_batched_scorer(kw):
    env = make(**kw)
    env.reset(seed=4)
    env.action_space.seed(4)
    for _ in range(200):
        env.reset()
        _, reward, *_, info = env.step(env.action_space.sample())
        x = info["x"] if env.frame == "world" else np.concatenate([info["x"][:2], [0.0], info["x"][3:6], np.zeros(6)])
        ref = P.fit(x, env._wp, "free", env.frame)
        # the lean single-design scorer: the batched numbers to round-off
        assert abs(info["fit"] - float(ref.fit)) <= 1e-12 * float(ref.fit)
        assert reward == -info["fit"]
        assert info["feasible"] == bool(ref.feasible)
        if info["feasible"]:
            d, dw = info["design"], info["design_world"]
            np.testing.assert_allclose(d.to_vector(), P.Design.from_vector(x).to_vector(), atol=1e-12)
            if env.frame == "world":
                c = env._canon  # the validated similarity, against the env's trusted one
                ref_w = P.Design.from_vector(x).transformed(c.axes, c.centroid, c.rho)
                np.testing.assert_allclose(
                    dw.trace(0.7), ref_w.trace(0.7), atol=1e-12 * max(1.0, abs(dw.translation).max())
                )


def test_scorer_fuzz_ten_thousand_actions():
    rng = np.random.default_rng(0)
    edges = np.array(np.meshgrid(*[[-1.0, 0.0, 1.0]] * 3)).reshape(3, -1).T
    u = rng.uniform(-1, 1, (10_000, 16))
    u[: len(edges), :3] = edges  # the a12 / alpha12 box edges
    u[27:60, 7:13] = 0.0  # degenerate rotation columns
    u[60:100, 0] = -1.0  # a12 = 0.01: the largest Bennett ratios
    x = decode_action(u)
    probs = PD.generate(n_problems=4, seed=1)
    for timing in P.TIMINGS:
        for i in range(4):
            kw = {"delta": probs.theta[i] - probs.theta[i, 0]} if timing == "timed" else {}
            c = P.canonicalize(probs.waypoints[i])
            r = P.fit(x[i::4], c.points, timing, jacobian=timing == "free", **kw)
            for arr in (r.fit, r.theta, r.residuals) + ((r.jacobian, r.jacobian_theta) if timing == "free" else ()):
                assert np.all(np.isfinite(arr))
            assert np.all(r.fit[~r.feasible] > P.INFEASIBLE_FIT)
            assert r.feasible.any()
            assert not r.feasible.all()


@pytest.mark.parametrize("kw", [{}, {"timing": "timed", "horizon": 4}, {"frame": "base", "noise_std": 0.5}])
def test_env_fuzz(kw):
    env = make(**kw)
    rng = np.random.default_rng(1)
    env.reset(seed=2)
    for i in range(200):
        u = rng.uniform(-1, 1, env.action_space.shape)
        if i % 7 == 0:
            u = np.sign(u)  # box corners
        obs, reward, term, trunc, info = env.step(u.astype(np.float32))
        assert np.all(np.isfinite(obs))
        assert np.isfinite(reward)
        assert np.isfinite(info["fit"])
        assert env.observation_space.contains(obs)
        if term or trunc:
            env.reset()


# -- properties of Design -----------------------------------------------------------------------


def test_trace_of_a_transformed_design_is_the_transformed_trace():
    rng = np.random.default_rng(3)
    probs = PD.generate(n_problems=10, seed=3)
    theta = rng.uniform(0, 2 * np.pi, 9)
    for i in range(10):
        d = probs.design(i)
        rot, t, s = P.rotation_matrix(rng.normal(size=3)), rng.normal(size=3), np.exp(rng.normal())
        moved = d.transformed(rot, t, s)
        expect = s * d.trace(theta) @ rot.T + t
        # two orders of the same products: round-off of coordinates ~ s |w|
        np.testing.assert_allclose(moved.trace(theta), expect, atol=1e-12 * max(1, np.abs(expect).max()))


def test_fit_is_invariant_under_canonicalization():
    probs = PD.generate(n_problems=10, seed=4)
    rng = np.random.default_rng(4)
    x = probs.x + rng.normal(0, 0.05, probs.x.shape)  # perturbed designs: fits well above 0
    x[:, 0] = probs.x[:, 0]
    fits = P.fit(x, probs.waypoints).fit
    for i in range(10):
        c = P.canonicalize(probs.waypoints[i])
        f = P.fit(c.vector_to_canonical(x[i]), c.points).fit
        # a similarity of designs and points: the relative fit is unchanged up to round-off
        assert abs(float(f) - fits[i]) <= 1e-9 * fits[i]
