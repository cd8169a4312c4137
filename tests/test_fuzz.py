"""Fuzzing Bennett-v0 and synthesize() with random, extreme and malformed input.

Contract: only the documented exceptions (ValueError for bad input, RuntimeError for a call out of
order), never NaN or Inf in observations, rewards or returned parameters, and a usable object after
every documented error. The counters are written to ``$OCON_FUZZ_REPORT`` (JSON) if set, for
``benchmarks/reliability.py``.
"""

import json
import os
import warnings

import gymnasium as gym
import numpy as np
import pytest

import agents
import ocon_env  # noqa: F401  (registers Bennett-v0)
from ocon_env import scoring as S

VARIANTS = [
    dict(),
    dict(n_waypoints=2),
    dict(n_waypoints=5, phase="random"),
    dict(phase="free"),
    dict(noise_std=5.0),
    dict(use_velocity=True, reward="neg_log10"),
    dict(horizon=4),
    dict(horizon=3, phase="random", n_waypoints=2, noise_std=1e-3),
]

_REPORT: dict = {}


def _record(key, n=1):
    _REPORT[key] = _REPORT.get(key, 0) + n
    path = os.environ.get("OCON_FUZZ_REPORT")
    if path:
        with open(path, "w") as fh:
            json.dump(_REPORT, fh)


def _actions(rng, n):
    """Box edges, near-infeasible proposals (tiny a12n), random interior points, float64 actions."""
    edges = np.array(np.meshgrid([-1, 0, 1], [-1, 0, 1], [-1, 0, 1])).reshape(3, -1).T.astype(np.float32)
    tiny = np.column_stack([np.full(20, -1.0), rng.uniform(-1, 1, (20, 2))]).astype(np.float32)
    rand = rng.uniform(-1, 1, (n, 3)).astype(np.float32)
    doubles = rng.uniform(-1, 1, (10, 3))
    return [*edges, *tiny, *rand, *doubles]


def _bad_actions():
    """(action, the message it raises)."""
    return [
        (np.array([np.nan, 0, 0], np.float32), "action must be finite"),
        (np.array([2.0, 0, 0], np.float32), r"action must lie in the box \[-1, 1\]\^3"),
        (np.zeros(2, np.float32), r"action must have shape \(3,\), got \(2,\)"),
        ("left", r"action must be a numeric array of shape \(3,\), got str"),
        (np.full(3, np.inf), "action must be finite"),
    ]


def _bad_options(env):
    """(reset options, the message they raise)."""
    n = env.unwrapped.n_waypoints
    far = (
        r"use_velocity=True needs \(N, 7\) waypoints" if env.unwrapped.use_velocity else "beyond the observation bound"
    )
    return [
        ({"colour": 1}, r"unknown reset option\(s\) \['colour'\]"),
        ({"a12": np.nan, "alpha12": 1.0}, "option 'a12' must be finite"),
        ({"a12": 0.3, "alpha12": 1.0}, "is infeasible"),  # infeasible target
        ({"a12": 1.5, "alpha12": 1.0}, r"a12 must be raw, in the open interval \(0, 1\)"),
        ({"waypoints": np.zeros((n + 1, 7))}, rf"waypoints must have shape \({n}, 7\) or \({n}, 3\)"),
        ({"waypoints": np.full((n, 7), np.nan)}, "option 'waypoints' must be finite"),
        ({"waypoints": np.full((n, 3), 1e6)}, far),
        ({"a12": 0.7}, "options need both 'a12'"),
        ("not a dict", "options must be a dict, got str"),
    ]


@pytest.mark.parametrize("variant", VARIANTS, ids=[str(v) for v in VARIANTS])
def test_env_fuzz(variant):
    rng = np.random.default_rng(0)
    env = gym.make("Bennett-v0", split="test", **variant)
    n_actions = 1400 if variant.get("phase") != "free" else 300  # 10,556 actions over the variants
    obs, _ = env.reset(seed=1)
    with pytest.raises(RuntimeError, match=r"step\(\) called before reset\(\)"):
        gym.make("Bennett-v0", split="test", **variant).unwrapped.step(np.zeros(3, np.float32))
    tried = 0
    for i, action in enumerate(_actions(rng, n_actions)):
        obs, reward, terminated, truncated, info = env.step(action)
        tried += 1
        assert np.all(np.isfinite(obs)), (variant, action)
        assert np.isfinite(reward), (variant, action)
        assert np.isfinite(info["fit"])
        assert env.observation_space.contains(obs)
        if terminated or truncated:
            obs, _ = env.reset(seed=i)
        if i % 97 == 0:  # a documented error, then the env must still work
            bad, match = _bad_actions()[i % 5]
            with pytest.raises(ValueError, match=match):
                env.step(bad)
            _record("env_documented_errors")
            obs, reward, terminated, truncated, _ = env.step(env.action_space.sample())
            assert np.isfinite(reward)
            if terminated or truncated:
                obs, _ = env.reset()
        if i % 131 == 0:
            bad_opt, match = _bad_options(env)[i % 9]
            with pytest.raises(ValueError, match=match):
                env.reset(options=bad_opt)
            _record("env_documented_errors")
            obs, _ = env.reset()
            assert np.all(np.isfinite(obs))
    _record("env_actions", tried)


def test_env_extreme_but_valid_options():
    env = gym.make("Bennett-v0", split="test", horizon=2)
    for a12, alpha12 in [(0.98, 1e-6), (0.5 + 1e-9, 1.0), (0.02, np.pi - 1e-4), (0.98, 2 * np.pi - 1e-9), (0.51, 0.2)]:
        if not ocon_env.kinematics.alpha23(a12, alpha12)[1]:
            continue
        obs, _ = env.reset(options={"a12": a12, "alpha12": alpha12})
        assert np.all(np.isfinite(obs))
        for action in (np.array([1, 0, 1], np.float32), np.array([-1, 1, 0], np.float32)):
            obs, r, term, trunc, info = env.step(action)
            assert np.all(np.isfinite(obs))
            assert np.isfinite(r)
            if term or trunc:
                break
        _record("env_extreme_targets")
    # far outside the paper's domain the normalized waypoints leave the observation box: documented refusal
    with pytest.raises(ValueError, match="observation bound"):
        env.reset(options={"a12": 0.999, "alpha12": 2 * np.pi - 1e-9})
    assert np.all(np.isfinite(env.reset()[0]))


def _problem(rng, c99, n=3):
    a12 = rng.uniform(0.55, 0.95)
    alpha12 = rng.uniform(0.2, 2.9)
    return S.features(np.array([S.a12_to_norm(a12, c99)]), np.array([alpha12]), c99, n)[0]


_BAD_SHAPE = r"waypoints must have shape \(N, 7\), \(N, 6\) or \(N, 3\)"
MALFORMED = [  # (name, make, the message synthesize raises)
    ("nan", lambda w: np.where(np.arange(w.size).reshape(w.shape) == 4, np.nan, w), "waypoints must be finite"),
    ("inf", lambda w: np.where(np.arange(w.size).reshape(w.shape) == 2, np.inf, w), "waypoints must be finite"),
    ("one waypoint", lambda w: w[:1], "at least 2 waypoints are needed, got 1"),
    ("wrong width", lambda w: w[:, :5], _BAD_SHAPE),
    ("scalar", lambda w: np.float64(1.0), _BAD_SHAPE),
    ("4-d", lambda w: w[None, None], _BAD_SHAPE),
    ("strings", lambda w: np.array([["a"] * 7] * 3), "waypoints must be a numeric array"),
]
DEGENERATE = [
    ("duplicate points", lambda w: np.repeat(w[:1], 3, axis=0)),
    ("collinear points", lambda w: np.stack([w[0], 0.5 * (w[0] + w[1]), w[1]])),
    ("all zeros", lambda w: np.zeros_like(w)),
    ("huge", lambda w: w * 1e3),
    ("tiny", lambda w: w * 1e-12),
]


def _fast_methods():
    """Every registered method but the slow global searches (registry: kind "search", slow), except DE, whose
    vectorized population spends the 400-evaluation budget in a few generations. Not only the available
    ones: every method's artefact ships (tests/test_shipped_artifacts.py), so one that cannot load fails."""

    def skip(name):
        m = agents.get_method(name)
        return m.kind == "search" and m.slow and name != "de"

    return [m for m in agents.methods() if not skip(m)]


@pytest.mark.parametrize("method", _fast_methods())
def test_synthesize_fuzz(method):
    rng = np.random.default_rng(5)
    c99 = ocon_env.dataset.default().c99
    base = _problem(rng, c99)
    budget = 400
    for _name, make, match in MALFORMED:
        with pytest.raises(ValueError, match=match):
            agents.synthesize(make(base), method=method, rng=0, budget=budget)
        _record("synthesize_malformed_rejected")
    for name, make in DEGENERATE:
        with warnings.catch_warnings():
            warnings.simplefilter("error", RuntimeWarning)  # numpy warnings must not leak either
            try:
                res = agents.synthesize(make(base), method=method, rng=0, budget=budget)
            except ValueError:
                _record("synthesize_degenerate_rejected")
                continue
        assert np.isfinite(res.a12), (method, name)
        assert np.isfinite(res.alpha12), (method, name)
        assert 0 < res.a12 < 1, (method, name)
        assert np.isfinite(res.fit), (method, name)
        assert isinstance(res.message, str)
        assert res.message
        _record("synthesize_degenerate_handled")
    # and it still works on a good problem afterwards
    res = agents.synthesize(base, method=method, rng=0, budget=budget)
    assert np.isfinite(res.fit)
    _record("synthesize_inputs", len(MALFORMED) + len(DEGENERATE) + 1)


def test_synthesize_unknown_method_and_bad_budget():
    w = _problem(np.random.default_rng(0), ocon_env.dataset.default().c99)
    with pytest.raises(ValueError, match="analytic"):
        agents.synthesize(w, method="gradient-descent-please")
    for budget in (-3, 1.5, np.nan, "many"):
        with pytest.raises(ValueError, match="budget must be a non-negative integer"):
            agents.synthesize(w, method="de", budget=budget)
    res = agents.synthesize(w, method="de", budget=0, rng=0)
    assert not res.success
    assert np.isfinite(res.a12)
    assert res.message
    res = agents.synthesize(w, method="de", budget=20, rng=0)  # a budget that runs out
    assert res.nfev <= 20 + 64  # at most one vectorized population over
    assert np.isfinite(res.a12)
    _record("synthesize_inputs", 5)
