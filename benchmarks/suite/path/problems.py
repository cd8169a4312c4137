"""Path synthesis problems (DESIGN.md section 8): seeded sets from the shared generator.

Every problem comes from :func:`ocon_env.path_data.generate`: problem ``i`` of a case is problem
``i % CHUNK`` of ``generate(ProblemConfig(n_problems=CHUNK, n_waypoints=N, seed=S_k, arc_deg=..., noise_std=...))``
with ``k = i // CHUNK`` and ``S_k`` derived from the run seed, the waypoint count and whether the
waypoints span the whole cycle or an arc (the seeds are in problems.csv.gz). So problem sets are nested
(a slow method's problems are the first of a fast method's), do not depend on how many a run asks for,
and the noisy cases share the clean designs of ``path`` at the same N (only the noise differs; the same
Gaussian draws scaled by each level).

* ``path``: world frame (scale, rotation and translation unknown), free timing (each waypoint's theta1
  unknown), N = 6 (finitely many solutions) and N = 8 (least squares with an exact solution);
* ``path-noisy``: N = 8 with Gaussian noise of std level x rho per coordinate; ``clean`` keeps the exact
  waypoints;
* ``path-arc``: N = 8 waypoints on an arc of theta1 spanning 90-180 degrees (a designer's points rarely
  go round the whole cycle);
* ``path-base``: N = 3 waypoints in the base frame (units a12 + a23 = 1; only shape and coupler point
  unknown): the generated designs' base-frame positions at their own theta1;
* ``path-peer``: N = 5 (the rational-linkages peer's 5-point interpolation beside our methods);
* ``path-shapes``: not generated: problem i is the i-th target of ``BenchConfig.path_shapes``
  (:func:`ocon_env.path_shapes.shape_targets`, 20 points each: capital letters wrapped on a cylinder, a
  helix arc). No Bennett linkage traces them exactly and there is no true design (``x`` is nan).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ocon_env import path as P
from ocon_env import path_data

from ..config import BenchConfig, Case, seed_sequence

CHUNK = 50
"""Problems per generated set (problem i is in set i // CHUNK)."""
TIMING = "free"
"""Every path protocol leaves each waypoint's theta1 unknown (DESIGN.md section 10)."""
CASE_N = {"path-noisy": 8, "path-arc": 8, "path-base": 3, "path-peer": 5, "path-shapes": 20}
"""Waypoint counts of the path protocols other than ``path`` (``BenchConfig.path_n_waypoints``)."""


@dataclass
class PathProblems:
    """The seeded path problems of one case.

    Attributes:
        x: (B, 12) the true designs (flat, :mod:`ocon_env.path`).
        theta: (B, N) their theta1 at the waypoints.
        waypoints: (B, N, 3) what every method sees (noisy in path-noisy; base frame in path-base).
        clean: (B, N, 3) the exact waypoints.
        truth_fit: (B,) the true design's fit against ``waypoints`` (the noise floor in path-noisy).
        set_seed, set_index: (B,) the generated set each problem comes from and its position there.
    """

    case: Case
    seed: int
    x: np.ndarray
    theta: np.ndarray
    waypoints: np.ndarray
    clean: np.ndarray
    truth_fit: np.ndarray
    set_seed: np.ndarray
    set_index: np.ndarray
    names: tuple[str, ...] = ()
    """path-shapes: each problem's target name (empty for generated problems)."""

    def __len__(self) -> int:
        return len(self.x)

    @property
    def timing(self) -> str:
        return TIMING

    @property
    def frame(self) -> str:
        return self.case.frame

    def fit(self, design, i: int, clean: bool = False) -> tuple[float, bool]:
        """(fit, feasible) of one design (flat (12,)) on problem ``i``: the shared scorer, as the methods call it."""
        target = self.clean[i] if clean else self.waypoints[i]
        res = P.fit(np.asarray(design, dtype=np.float64), target, self.timing, self.frame)
        return float(res.fit), bool(res.feasible)


def generator_config(config: BenchConfig, case: Case, seed: int) -> path_data.ProblemConfig:
    """The generator's config of one set of a case (``seed``: that set's seed)."""
    noise = case.noise if case.protocol == "path-noisy" else 0.0
    arc = config.path_arc_deg if case.protocol == "path-arc" else None
    return path_data.ProblemConfig(
        n_problems=CHUNK, n_waypoints=case.n_waypoints, seed=seed, arc_deg=arc, noise_std=noise
    )


def set_seed(seed: int, case: Case, k: int) -> int:
    """Seed of the case's k-th generated set: shared by cases with the same N and span (path / path-noisy)."""
    span = "arc" if case.protocol == "path-arc" else "cycle"
    return int(seed_sequence(seed, "path-problems", span, case.n_waypoints, k).generate_state(1, np.uint32)[0])


def make_path_problems(config: BenchConfig, case: Case, seed: int, n: int) -> PathProblems:
    """The first ``n`` problems of ``case`` for run seed ``seed`` (module docstring)."""
    n = max(int(n), 1)
    if case.protocol == "path-shapes":
        return shape_problems(config, case, seed)
    parts = []
    for k in range(-(-n // CHUNK)):
        s = set_seed(seed, case, k)
        parts.append((s, path_data.generate(generator_config(config, case, s))))
    x = np.concatenate([p.x for _, p in parts])[:n]
    theta = np.concatenate([p.theta for _, p in parts])[:n]
    waypoints = np.concatenate([p.waypoints for _, p in parts])[:n]
    clean = np.concatenate([p.clean for _, p in parts])[:n]
    seeds = np.concatenate([np.full(CHUNK, s, dtype=np.int64) for s, _ in parts])[:n]
    index = np.tile(np.arange(CHUNK), len(parts))[:n]
    if case.frame == "base":  # the same designs' points in their base frame (units a12 + a23 = 1)
        clean = P.base_positions(x, theta)
        waypoints = clean.copy()
    probs = PathProblems(case, seed, x, theta, waypoints, clean, np.zeros(n), seeds, index)
    probs.truth_fit = np.array([probs.fit(x[i], i)[0] for i in range(n)])
    return probs


def shape_problems(config: BenchConfig, case: Case, seed: int) -> PathProblems:
    """path-shapes: the targets of ``config.path_shapes``, one problem each, no true design."""
    from ocon_env.path_shapes import shape_targets

    targets = shape_targets(names=config.path_shapes, n_points=case.n_waypoints)
    w = np.stack([targets[k] for k in config.path_shapes]).astype(np.float64)
    n = len(w)
    nan = np.full((n, 12), np.nan)
    return PathProblems(
        case,
        seed,
        nan,
        np.full(w.shape[:2], np.nan),
        w,
        w.copy(),
        np.full(n, np.nan),
        np.zeros(n, dtype=np.int64),
        np.arange(n),
        names=tuple(config.path_shapes),
    )
