"""Bricard-v0 and BricardPath-v0: thin registrations of FamilyEnv / FamilyPathEnv on bricard-line / -plane.

Registration and kind mapping, both checkers without warnings, the truth scoring ~0, the finite penalty
for a proposal that does not assemble or whose input rocks, and a fuzz of extreme and random actions.
Small on purpose: every new Bricard shape is a continuation trace (tens of ms), so few actions are taken.
"""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest

import ocon_env  # noqa: F401  (registers the ids)
from ocon_env import family_data as FD
from ocon_env.family_env import BricardEnv, drivable
from ocon_env.family_path_env import BricardPathEnv
from ocon_env.mechanisms import get
from ocon_env.protocol import INFEASIBLE_FIT

# ~20 % (line) and ~5 % (plane) of assembled draws are cranks: a few dozen / about ten rows in ~1 s each
_N = {"line": 120, "plane": 300}


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> dict:
    """Tiny Bricard datasets, one file per kind, loadable by path."""
    out = {}
    for kind, n in _N.items():
        path = tmp_path_factory.mktemp("data") / f"bricard-{kind}.npz"
        FD.generate(mechanism=f"bricard-{kind}", n_candidates=n).save(path)
        out[kind] = str(path)
    return out


@pytest.fixture(scope="module")
def rocker() -> np.ndarray:
    """An assembled bricard-line shape whose input rocks (78 % of assembled draws do)."""
    m = get("bricard-line")
    x, _ = m.sample_with_counts(4, 8, crank=False)
    rocks = [r for r in x if not m.input_range(r)[2]]
    assert rocks
    return rocks[0]


def test_registered_with_kind(tiny):
    for kind, k in (("line", 8), ("plane", 7)):
        env = gym.make("Bricard-v0", kind=kind, dataset=tiny[kind]).unwrapped
        assert isinstance(env, BricardEnv) and env.mechanism.name == f"bricard-{kind}"
        # lengths a2, a3 one channel each, three twists a (sin, cos) pair each, the offsets one each
        assert env.action_space.shape == (k + 3,)
        path = gym.make("ocon_env:BricardPath-v0", kind=kind).unwrapped
        assert isinstance(path, BricardPathEnv) and path.mechanism.name == f"bricard-{kind}"
        assert path.action_space.shape == (k + 3 + 13,)  # + q 3, scale 1, rotation 6, t 3
    assert isinstance(gym.make("Bricard-v0", dataset=tiny["line"]).unwrapped, BricardEnv)  # kind="line"
    with pytest.raises(ValueError, match="kind must be"):
        gym.make("Bricard-v0", kind="trihedral")
    with pytest.raises(ValueError, match="not mechanism"):
        gym.make("BricardPath-v0", mechanism="goldberg5r")


@pytest.mark.parametrize(
    "env_id, kind, kw",
    [("Bricard-v0", "line", {}), ("Bricard-v0", "line", {"horizon": 2, "phase": "random"}),
     ("Bricard-v0", "plane", {"phase": "free", "use_velocity": True}),
     ("BricardPath-v0", "line", {})],
)  # fmt: skip
def test_both_env_checkers_pass_without_warnings(tiny, env_id, kind, kw):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    extra = {"dataset": tiny[kind]} if env_id == "Bricard-v0" else {}
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gym.make(env_id, kind=kind, **extra, **kw).unwrapped)
        sb3_check_env(gym.make(env_id, kind=kind, **extra, **kw).unwrapped, warn=True)


@pytest.mark.parametrize("kind", sorted(_N))
def test_true_shape_scores_zero(tiny, kind):
    env = gym.make("Bricard-v0", kind=kind, dataset=tiny[kind], horizon=2).unwrapped
    _, info = env.reset(seed=1, options={"index": 0})
    _, _, terminated, _, info = env.step(env.codec.encode(info["true_shape"], dtype=np.float64))
    # the decoded shape differs from the truth by round-off (atan2 of the twists), is traced afresh and
    # closes to the 1e-12 contract; positions move by that times the Jacobian's condition (<= 1e3 by the
    # sampler's near-rigid bound): 1e-9
    assert info["feasible"] and info["fit"] < 1e-9 and terminated


def test_path_truth_scores_zero():
    env = gym.make("BricardPath-v0", kind="line").unwrapped
    _, info = env.reset(seed=2)
    _, _, _, _, info = env.step(env.codec.encode(info["true_x_canonical"], dtype=np.float64))
    # as above, plus the pose's round trip through the canonical frame (~1e-15 relative)
    assert info["feasible"] and info["fit"] < 1e-9


def test_unassembled_and_rocking_proposals_get_the_finite_penalty(tiny, rocker):
    m = get("bricard-line")
    assert bool(m.feasible(rocker)) and not drivable(m, rocker)
    env = gym.make("Bricard-v0", kind="line", dataset=tiny["line"], horizon=2).unwrapped
    env.reset(seed=0)
    broken = env.codec.encode(rocker, dtype=np.float64)
    broken[:2] = 1.0  # a2 = a3 = 1: a1 = 1 - a2 - a3 < 0, no linkage
    for action in (broken, env.codec.encode(rocker, dtype=np.float64)):
        obs, reward, _, _, info = env.step(action)
        assert info["fit"] == INFEASIBLE_FIT and not info["feasible"] and reward == -INFEASIBLE_FIT
        assert np.isfinite(obs).all() and env.observation_space.contains(obs)
    path = gym.make("BricardPath-v0", kind="line", frame="base").unwrapped
    path.reset(seed=0)
    design = np.concatenate([rocker, [0.0, 0.1, 0.0, 0.0], np.zeros(6)])  # the rocker, scale 1, q, no pose
    _, reward, _, _, info = path.step(path.codec.encode(design, dtype=np.float64))
    assert info["fit"] == INFEASIBLE_FIT and not info["feasible"] and math.isfinite(reward)
    with pytest.raises(ValueError, match="does not turn fully"):
        env.reset(options={"shape": rocker})


@pytest.mark.parametrize(
    "env_id, kw",
    [("Bricard-v0", {"horizon": 3, "phase": "random", "noise_std": 0.01}),
     ("BricardPath-v0", {"timing": "ordered", "noise_std": 0.01, "horizon": 2})],
)  # fmt: skip
def test_fuzz_extreme_and_random_actions_stay_finite(tiny, env_id, kw):
    extra = {"dataset": tiny["line"]} if env_id == "Bricard-v0" else {}
    env = gym.make(env_id, kind="line", **extra, **kw).unwrapped
    size = env.action_space.shape[0]
    rng = np.random.default_rng(5)
    actions = [*rng.choice([-1.0, 1.0], (6, size)), np.zeros(size), *np.eye(size)[:4], *-np.eye(size)[:4],
               *rng.uniform(-1, 1, (6, size))]  # fmt: skip
    bad = 0
    obs, _ = env.reset(seed=0)
    for action in actions:
        obs, reward, terminated, truncated, info = env.step(np.asarray(action, dtype=np.float32))
        bad += int(not (np.all(np.isfinite(obs)) and math.isfinite(reward) and math.isfinite(info["fit"])))
        assert env.observation_space.contains(obs)
        if terminated or truncated:
            obs, _ = env.reset()
    assert bad == 0
