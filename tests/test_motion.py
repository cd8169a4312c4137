"""Motion synthesis (agents.motion): three generated Bennett poses solved to round-off by the closed form,
checked through an independent textbook D-H product; LM on four poses; bad inputs refused by name."""

import math

import numpy as np
import pytest

from agents.motion import MOTION_METHODS, synthesize_motion
from agents.motion_dq import DegenerateMotion, matrix_to_quat
from agents.motion_poses import pose_error
from agents.motion_problems import make_problem
from agents.result import SUCCESS_FIT
from tests.dh_oracle import textbook_frames

EPS = np.finfo(float).eps
# The closed form's pose error scales as eps / (gap^2 sin^2), gap the smallest input-angle gap between the
# poses and sin the smaller |sin| of the two twists (its degenerate cases: coincident poses, parallel axes).
# Measured over 400 generated problems: error x gap^2 x sin^2 / eps <= 1.1e5; the bound below is ten times it.
CONDITION_K = 1e6


def _oracle_error(design, frame, joints, poses):
    """Pose error recomputed with nothing of agents: textbook D-H frames, positions over the RMS radius plus
    the RMS rotation angle (arccos of the clipped trace; exact enough at the 1e-8 level this test needs)."""
    got = np.array([textbook_frames(j, design.dh(), design.base())[design.link] @ frame for j in joints])
    centre = poses[:, :3, 3].mean(0)
    scale = math.sqrt(((poses[:, :3, 3] - centre) ** 2).sum(1).mean())
    pos = math.sqrt(((got[:, :3, 3] - poses[:, :3, 3]) ** 2).sum(1).mean()) / scale
    rel = np.einsum("nji,njk->nik", poses[:, :3, :3], got[:, :3, :3])
    cos = np.clip((np.trace(rel, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    # arccos near 1 loses half the digits: use the skew part's norm (the sine) instead
    sin = np.linalg.norm(rel - np.swapaxes(rel, 1, 2), axis=(1, 2)) / (2.0 * math.sqrt(2.0))
    return pos + math.sqrt((np.arctan2(sin, cos) ** 2).mean())


def _conditioning(prob):
    th = np.sort(prob.theta)
    gap = float(np.diff(np.r_[th, th[0] + 2.0 * math.pi]).min())
    sin = float(np.abs(np.sin(prob.design.dh()[:2, 1])).min())
    return gap, sin


@pytest.mark.parametrize("seed", range(8))
def test_analytic_reproduces_three_poses_to_round_off(seed):
    prob = make_problem(seed, 3)
    gap, sin = _conditioning(prob)
    bound = CONDITION_K * EPS / (gap * sin) ** 2
    r = synthesize_motion(prob.poses, method="analytic", polish=False)
    err = _oracle_error(r.design, r.frame, r.joints, prob.poses)
    assert err <= max(bound, 4 * EPS), (err, bound)
    assert r.fit <= max(bound, 4 * EPS)
    assert r.success == (r.fit <= SUCCESS_FIT)
    # the generating linkage comes back: the same shape (Bennett's symmetries keep the shape) and scale. The
    # parameters are worse conditioned than the poses: measured <= 62 x the bound over 300 problems, so 1e3 x
    assert abs(r.design.scale - prob.design.scale) <= 1e3 * bound * prob.design.scale
    assert np.abs(r.design.shape - prob.design.shape).max() <= 1e3 * bound
    assert r.joints.shape == (3, 4) and len(r.solutions) == 1


def test_rows_and_matrices_agree():
    prob = make_problem(11, 3)
    rows = np.array([[*p[:3, 3], *matrix_to_quat(p[:3, :3])] for p in prob.poses])
    a = synthesize_motion(prob.poses, "analytic")
    b = synthesize_motion(rows, "analytic")
    assert a.success and b.success
    assert np.abs(a.design.shape - b.design.shape).max() <= 1e-9  # rows round the rotation through a quaternion


@pytest.mark.parametrize("seed", range(2))
def test_lm_solves_four_poses(seed):
    prob = make_problem(100 + seed, 4)
    r = synthesize_motion(prob.poses, method="lm", rng=seed)
    assert r.success, r.message
    assert _oracle_error(r.design, r.frame, r.joints, prob.poses) <= SUCCESS_FIT
    assert r.nfev > 0 and r.joints.shape == (4, 4)


def test_lm_agrees_with_analytic_at_three_poses():
    prob = make_problem(7, 3)
    a = synthesize_motion(prob.poses, "analytic")
    b = synthesize_motion(prob.poses, "lm", rng=0, n_triples=0, n_starts=32, max_nfev=200)
    assert a.success and b.success  # the random-start LM finds the unique linkage too
    assert np.abs(a.design.shape - b.design.shape).max() <= 1e-8  # both at pose error <= 1e-9: shape to ~1e-9


def _rigid():
    return make_problem(3, 3).poses.copy()


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: _rigid()[:2], "at least 3 poses"),
        (lambda: _rigid()[:, :3, :], r"shape \(N, 4, 4\)"),
        (lambda: np.where(np.eye(4, dtype=bool), _rigid() * 1.001, _rigid()), "rigid"),
        (lambda: _rigid() + np.array([0, 0, 0, 1e-6])[:, None] * np.array([1.0, 0, 0, 0]), "bottom row"),
        (lambda: np.concatenate([_rigid()[:1] @ np.diag([1.0, 1.0, -1.0, 1.0]), _rigid()[1:]]), "det"),
        (lambda: np.full((3, 7), 0.5) + np.array([0, 0, 0, 0.01, 0, 0, 0]), "unit quaternions"),
        (lambda: np.where(np.arange(16).reshape(4, 4) == 5, np.nan, _rigid()), "finite"),
    ],
)
def test_bad_poses_refused(make, match):
    with pytest.raises(ValueError, match=match):
        synthesize_motion(make(), "analytic")


def test_bad_calls_refused():
    poses = _rigid()
    with pytest.raises(ValueError, match="unknown motion method"):
        synthesize_motion(poses, "nope")
    with pytest.raises(ValueError, match="exactly 3 poses"):
        synthesize_motion(make_problem(0, 4).poses, "analytic")
    with pytest.raises(ValueError, match="mechanism|family|unknown"):
        synthesize_motion(poses, "analytic", mechanism="no-such-family")
    with pytest.raises(ValueError, match="unknown analytic options"):
        synthesize_motion(poses, "analytic", n_starts=3)
    same = np.repeat(poses[:1], 3, axis=0)
    with pytest.raises(ValueError, match="coincide"):
        synthesize_motion(same, "analytic")
    assert {"analytic", "lm", "multistart_lm", "de", "cma"} <= set(MOTION_METHODS)


def test_degenerate_poses_named():
    poses = _rigid()
    twice = np.stack([poses[0], poses[1], poses[0]])  # pose 2 = pose 0
    with pytest.raises(DegenerateMotion, match="degenerate poses"):
        synthesize_motion(twice, "analytic")
    planar = np.tile(np.eye(4), (3, 1, 1))  # rotations about one fixed z direction: a planar motion
    for i, (ang, x, y) in enumerate([(0.0, 0.0, 0.0), (0.7, 1.0, 0.3), (1.9, -0.4, 1.2)]):
        c, s = math.cos(ang), math.sin(ang)
        planar[i, :2, :2], planar[i, :2, 3] = [[c, -s], [s, c]], (x, y)
    with pytest.raises(DegenerateMotion, match="degenerate"):
        synthesize_motion(planar, "analytic")


def test_goldberg_through_the_generic_least_squares():
    # a smoke test of the generic path (any family's link frames); its solve rate from 32 random starts is
    # measured by benchmarks/motion_bench.py, not here. This problem's shape, placement and seed are fixed.
    prob = make_problem(1, 4, mechanism="goldberg5r")
    r = synthesize_motion(prob.poses, method="lm", mechanism="goldberg5r", rng=1)
    assert r.design.mechanism == "goldberg5r" and r.joints.shape == (4, 5)
    assert r.success, r.message
    assert _oracle_error(r.design, r.frame, r.joints, prob.poses) <= SUCCESS_FIT
    with pytest.raises(ValueError, match="closed form"):
        synthesize_motion(prob.poses[:3], method="analytic", mechanism="goldberg5r")


def test_lm_on_noisy_poses_fits_at_least_as_well_as_the_truth():
    # least squares over the design: its pose error cannot exceed the generating linkage's own error
    # against the noisy poses when it starts near it (the triple starts); 99 of 100 in the bench
    prob = make_problem(5, 5, noise=1e-3)
    truth = prob.design.link_frames(prob.theta)[:, prob.design.link] @ prob.frame
    r = synthesize_motion(prob.poses, method="lm", rng=0)
    assert not r.success  # noise 1e-3 is far above 1e-9
    assert r.fit <= pose_error(prob.poses, truth)
