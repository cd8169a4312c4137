"""The motion task in the registry and its search baselines (agents.motion_search): listing, the profiled
scorer against the truth, exact budgets, and one solve from random starts."""

from __future__ import annotations

import math

import numpy as np
import pytest

import agents
from agents import motion_lm
from agents.motion import synthesize_motion
from agents.motion_problems import make_batch, make_problem
from agents.motion_search import GRID, MotionBox
from agents.result import SUCCESS_FIT


def test_registry_lists_the_motion_task():
    names = agents.methods(task="motion")
    assert {"motion:analytic", "motion:lm", "motion:multistart_lm", "motion:de", "motion:cma"} <= set(names)
    assert all(agents.get_method(n, task="motion").tasks == ("motion",) for n in names)
    assert not set(names) & set(agents.methods(task="path")) and not set(names) & set(agents.methods())
    with pytest.raises(ValueError, match="unknown motion method"):
        synthesize_motion(make_problem(0, 3).poses, "path:lm")


def test_make_batch_matches_the_chain_and_is_normalized():
    poses, z = make_batch(3, 16, 5)
    # the truth rows reach the poses to round-off (positions O(1) after normalization: 1e-13 is 500 ulps)
    assert np.abs(motion_lm.chain_poses(z) - poses).max() <= 1e-13
    pos = poses[..., :3, 3]
    assert np.abs(pos.mean(1)).max() <= 1e-13
    np.testing.assert_allclose(np.sqrt((pos**2).sum(-1).mean(-1)), 1.0, atol=1e-13)


def test_profiled_fit_is_zero_at_the_truth_on_the_grid():
    # inputs put on grid angles: the profile at the truth's fixed unknowns must find them (fit at round-off,
    # O(1) coordinates: 1e-12), and a wrong shape must not
    poses, z = make_batch(5, 4, 4)
    grid = np.linspace(0.0, 2.0 * math.pi, GRID, endpoint=False)
    z[:, motion_lm.N_FIXED :] = grid[[[3, 17, 40, 55]] * 4]
    target = motion_lm.chain_poses(z)
    for b in range(4):
        box = MotionBox(target[b])
        u = np.r_[z[b, :2], math.log(abs(z[b, 2])), 0.75 if z[b, 2] > 0 else 0.25, z[b, 3:15]]
        fit, angles = box.profile(u[None])
        assert fit[0] <= 1e-12
        np.testing.assert_allclose(angles[0], z[b, motion_lm.N_FIXED :])
        u[0] += 0.5
        assert box.profile(u[None])[0][0] > 1e-3


@pytest.mark.parametrize("method", ["de", "cma", "multistart_lm"])
def test_budget_is_counted_exactly(method):
    prob = make_problem(2, 4)
    r = synthesize_motion(prob.poses, method, rng=0, budget=3000)
    assert 0 < r.nfev <= 3000
    assert np.isfinite(r.fit) and r.method == method


def test_multistart_lm_solves_from_random_starts():
    prob = make_problem(0, 4)
    r = synthesize_motion(prob.poses, "multistart_lm", rng=0)
    assert r.success, r.message
    got = r.design.link_frames(r.extras["theta"])[:, r.design.link] @ r.frame
    assert agents.motion_poses.pose_error(prob.poses, got) <= SUCCESS_FIT


def test_search_options_checked():
    poses = make_problem(0, 3).poses
    with pytest.raises(ValueError, match="unknown de options"):
        synthesize_motion(poses, "de", n_triples=2)
    with pytest.raises(ValueError, match="budget"):
        synthesize_motion(poses, "cma", budget=0)
