"""Motion synthesis problems (DESIGN.md section 12, issue 22): generated Bennett links through N poses.

Problem ``i`` of a case is ``agents.motion_problems.make_problem(seed_sequence(run seed, "motion", N, i), N,
noise)``: a random Bennett linkage placed at random, a body frame fixed on its coupler link, the body's
poses at N random inputs, moved by ``noise`` (positions: noise x the poses' RMS radius per axis, rotations:
a rotation vector of noise rad per axis). So problem sets are nested (a slow row's problems are the first of
a fast row's), and ``motion-noisy`` at N perturbs exactly the linkages and inputs of ``motion`` at N.

* ``motion``: exact poses, N = 3 (one Bennett linkage in general: the closed form's case, the main case),
  N = 4 and 5 (over-determined: least squares, with an exact solution, the generating linkage);
* ``motion-noisy``: N = 4 and 5, noise :data:`NOISE` (approximate: no linkage reaches the poses).

The sets are generated at bench time, not shipped: their last bits follow the CPU's sin and cos, which
moves no figure the tables print (solved at 1e-9, errors to 3 digits).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import Case, seed_sequence

CASE_N = {"motion": (3, 4, 5), "motion-noisy": (4, 5)}
"""Pose counts of each motion protocol."""
NOISE = 1e-3
"""motion-noisy: pose noise (``make_problem``'s ``noise``)."""


@dataclass(frozen=True, eq=False)
class MotionProblems:
    """One case's problems: target poses (B, N, 4, 4), the generating linkage's poses before noise and its
    pose error against the targets (0 for exact poses; the noise floor otherwise)."""

    case: Case
    seed: int
    poses: np.ndarray
    truth_poses: np.ndarray
    truth_error: np.ndarray

    def __len__(self) -> int:
        return len(self.poses)


def problem_seed(seed: int, n_poses: int, i: int) -> np.random.SeedSequence:
    return seed_sequence(seed, "motion", n_poses, i)


def make_motion_problems(case: Case, seed: int, n: int) -> MotionProblems:
    """The first ``n`` problems of a case (module docstring)."""
    from agents.motion_poses import pose_error
    from agents.motion_problems import make_problem

    poses, truth, err = [], [], []
    for i in range(n):
        prob = make_problem(np.random.default_rng(problem_seed(seed, case.n_waypoints, i)), case.n_waypoints,
                            case.noise)  # fmt: skip
        reached = prob.design.link_frames(prob.theta)[:, prob.design.link] @ prob.frame
        poses.append(prob.poses)
        truth.append(reached)
        err.append(pose_error(prob.poses, reached))
    shape = (n, case.n_waypoints, 4, 4)
    return MotionProblems(case, seed, np.array(poses).reshape(shape), np.array(truth).reshape(shape), np.array(err))
