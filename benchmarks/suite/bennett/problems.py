"""The paper's task: seeded held-out problems, built exactly as the matching ``Bennett-v0`` variant builds
its targets, so every method (RL policies included) sees the same inputs.

For each case and seed, test-split rows are drawn in a seeded order; each problem is defined by its true
parameters and its waypoints are their exact FK features (:func:`ocon_env.scoring.features`):

* ``paper``: fixed phase (the paper's driving angles), no noise;
* ``random-phase``: a per-problem phase offset phi ~ U[0, 2 pi), known (``Bennett-v0(phase="random")``;
  methods get ``theta = waypoint_angles + phi``);
* ``free-phase``: the same offsets, unknown (``phase="free"``: nearest-point scoring). Waypoint fit cannot
  tell the twins {alpha12, pi - alpha12} apart here, so parameters (and Kin-Traj) are scored up to the
  twin, and the tables say so;
* ``noisy``: the paper protocol with Gaussian noise on the waypoint positions, std = level x the
  problem's trajectory size (its circle radius a12n); velocities and speed ratios stay clean, as in
  ``Bennett-v0(noise_std=...)``. Success is measured by parameter error there.

Problem sets are nested: the first ``n`` rows of one seeded order, so a slow method's problems are a
subset of a fast method's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ocon_env import features, scoring

from ..config import Case, seed_sequence


@dataclass
class Problems:
    """The seeded problems of one case: true parameters, waypoints and the scorer's view of them."""

    case: Case
    seed: int
    rows: np.ndarray  # (B,) rows of the test split
    a12n: np.ndarray  # (B,) true normalized a12
    alpha12: np.ndarray  # (B,) true alpha12
    phi: np.ndarray  # (B,) phase offsets (0 for fixed-phase protocols)
    waypoints: np.ndarray  # (B, N, 7) what every method sees
    clean: np.ndarray  # (B, N, 3) noise-free positions
    c99: float

    def __len__(self) -> int:
        return len(self.rows)

    @property
    def theta(self) -> np.ndarray | None:
        """Driving angles (B, N) for fixed-phase scoring, None for free phase."""
        if self.case.protocol == "free-phase":
            return None
        return features.waypoint_angles(self.case.n_waypoints)[None, :] + self.phi[:, None]

    def synth_kwargs(self, idx) -> dict:
        """``synthesize`` keywords (phase / theta) for the problems ``idx``."""
        if self.case.protocol == "free-phase":
            return dict(phase="free")
        if self.case.protocol == "random-phase":
            return dict(theta=self.theta[idx])
        return {}

    def fit(self, a12n, alpha12, clean: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Waypoint fit (B,) of predictions, the protocol's scorer (free phase: nearest points)."""
        targets = self.clean if clean else self.waypoints[..., :3]
        if self.case.protocol == "free-phase":
            return scoring.waypoint_fit(a12n, alpha12, targets, self.c99, phase="free")
        return scoring.waypoint_fit(a12n, alpha12, targets, self.c99, theta=self.theta)

    def subset(self, idx) -> Problems:
        """The problems ``idx`` (same case and seed)."""
        return Problems(
            self.case,
            self.seed,
            self.rows[idx],
            self.a12n[idx],
            self.alpha12[idx],
            self.phi[idx],
            self.waypoints[idx],
            self.clean[idx],
            self.c99,
        )


def make_problems(case: Case, seed: int, n: int, dataset) -> Problems:
    """The first ``n`` problems of the seeded order for ``case`` (n = 0: the whole test split)."""
    test = dataset.split("test")
    m = len(test.a12)
    gen = np.random.default_rng(seed_sequence(seed, "problems", case.protocol, case.n_waypoints, case.noise))
    order = gen.permutation(m)
    phi_all = gen.uniform(0.0, 2.0 * np.pi, m) if case.protocol in ("random-phase", "free-phase") else np.zeros(m)
    noise_all = gen.standard_normal((m, case.n_waypoints, 3)) if case.protocol == "noisy" else None
    rows = order[: (n or m)]
    a12n = np.asarray(test.a12n, dtype=np.float64)[rows]
    alpha12 = np.asarray(test.alpha12, dtype=np.float64)[rows]
    phi = phi_all[rows]
    w = scoring.features(a12n, alpha12, dataset.c99, case.n_waypoints, phase=phi)
    clean = w[..., :3].copy()
    if noise_all is not None:
        w[..., :3] = w[..., :3] + case.noise * a12n[:, None, None] * noise_all[rows]
    return Problems(case, seed, rows, a12n, alpha12, phi, w, clean, float(dataset.c99))


_DATASETS: dict = {}


def dataset(path: str | None):
    """The dataset at ``path`` (None: the cached default), loaded once per process."""
    from ocon_env import dataset as D

    if path not in _DATASETS:
        _DATASETS[path] = D.default() if path is None else D.load(path)
    return _DATASETS[path]
