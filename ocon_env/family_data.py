"""The paper's dataset pipeline (Algorithms 1 and 2) for any family of :mod:`ocon_env.mechanisms`.

The same pipeline as Bennett's :mod:`ocon_env.dataset`, over a family's shape x (..., k) and its tracked
point (:mod:`ocon_env.protocol`): candidate grid over the shape box -> Gate 1 (feasible, in the family's
domain, one shape per feature vector) -> 360 frames of ``Protocol(mech, 1.0).positions`` (stage 1: divided by
``mech.unit_length``) -> Gate 2 (loop closure) -> DFT low-pass (harmonics <= 72) -> Gate 3 (Bennett's branch-
jump reading, :func:`ocon_env.dataset.jump_ratio`) -> 64 frames -> split -> c99 from the training split ->
stage 2 -> periodic velocities and 7-d features. The split rule, low-pass, jump test, archive format and
hashes are Bennett's functions; only the grid, the gates' family parts and the stored arrays are new.
Bennett's paper dataset stays :mod:`ocon_env.dataset` (its union domain, its LM option); ``mechanism=
"bennett"`` here runs the generic pipeline over Bennett's whole shape box, a check that it is generic.

Goldberg 5R (x = (beta, alpha, gamma), b = 1), measured on the default config (``ocon data generate
--mechanism goldberg5r``: generation 2.8-4.4 s, the whole command 5.9-8.1 s wall, 3.2 s user CPU and
236 MB peak RSS, measured twice with /usr/bin/time on this shared 2-core AMD EPYC):

- Grid: a, c > 0 needs sin(beta), sin(alpha), sin(gamma) of one sign, so the candidates are the midpoints
  of 33^3 cells in each of the two cubes (0, pi)^3 and (pi, 2 pi)^3: 71,874, about the paper's 69,169 (a
  41^3 grid over the whole [0, 2 pi)^3 box spends 79 % of its 68,921 candidates on the sign).
  The cubes map onto each other by x + pi, the same linkages with axes 1, 3, 5 flipped
  (``Goldberg5R.symmetries``): seen from a base frame turned by Rx(pi), so with other features; both are
  kept, as Bennett's dataset keeps both alpha12 intervals.
- Gate 1: ``mech.feasible`` (positive a, c; no two axes within 1e-3 of parallel; neither Bennett folded)
  rejects 10,370, the grid's points on the planes beta = +-alpha, beta = +-gamma (mod 2 pi) and
  alpha + gamma = pi; a, c in [0.1, 3] (``length_range``, the sampler's) rejects 16,756. Why the range:
  a = sin(alpha) / sin(beta) is unbounded near sin(beta) = 0 (up to 1000 at the feasibility margin), so
  without it c99 and every normalized coordinate would be set by a few near-degenerate linkages; with it
  the data, the environments' sampler and a learned model share one domain.
- Ambiguity (Gate 1, ``fundamental``): rejects 30,131. The tracked point (joint on axis 4) moves on a
  circle of radius b = 1 about ground axis 5, p = (-(a + c) - cos th5, sin th5 cos S, -sin th5 sin S),
  S = alpha + gamma, th5 = -phi(t), tan(phi / 2) = +K_B tan(t / 2) with t the input theta_2 (measured to
  3.5e-14): the features see only a + c and the pair (S, K_B) up to the flip (S + pi, -K_B) (which negates both sin th5 and (cos S, sin S)), so the
  inverse is finite-to-one. With u = tan(beta / 2) and r = tan(gamma / 2) / u (fixed by K_B; 1 / r on the
  flipped plane), a + c = A is the quartic
      -sin S r^2 u^4 + (2 r (1 - cos S) - 2 A r^2) u^3 + sin S (1 - r^2) u^2 + (2 r (1 - cos S) - 2 A) u
      + sin S = 0,
  whose real roots on both planes are every shape with the same positions at every input angle
  (:func:`goldberg_twins`; ``agents.goldberg_analytic`` solves the same quartics as the exact inverse).
  Of 300 sampler draws (seed 1), 15 have no twin in the sampler's domain, 89 one, 19 two, 142 three, 4 four, 31
  five (features equal to 2.5e-12 at worst over 4,520 pairs; a brute-force scan of both level curves in
  beta gives the same counts). No sign flip, swap of alpha and gamma or shift by multiples of pi relates
  a twin pair (0 of 4,520), so this is no symmetry group: a model trained on all of them has no single
  target and its Param-MAE is meaningless. The domain is therefore one fundamental region: a candidate
  is kept only if no twin inside the domain (feasible, a and c in range) has a smaller beta in [0, 2 pi)
  (:func:`in_fundamental_region`; 33 % of sampler draws lie in it). Measured by :func:`ambiguity`
  (nearest neighbour in feature space between shapes more than 2.5 grid steps apart): without the
  restriction 2,692 of 44,748 samples have such a neighbour closer than 1e-3 and the closest are exact
  twins (distance 0.0); with it, none of 14,617, the closest at 1.3e-3 (the median distance to the
  nearest neighbour is 0.014). The inverse is one-to-one on the region; it is not continuous across the
  region's seams (where two twins merge, or a smaller-beta twin crosses the length range, the kept branch
  switches), which no choice of one branch per feature vector avoids.
- Gate 2: the closed form closes every frame; every shape's loop residual at ``loop_check_frames`` = 8
  frames is checked against ``loop_tol`` = 1e-12: 0 rejected, worst 1.3e-14.
- Gate 3: Bennett's reading (a step over 3 times the smallest step within +-5 frames): 0 rejected; the
  low-pass moves a coordinate by at most 3.5e-4 (normalized).
- Kept 14,617 (train 11,694, val 1,462, test 1,461); c99 = 5.684 (b = 1 units); 98.98 %
  of normalized points inside the unit ball. A larger grid gives more (``grid_size``; the candidates
  grow as its cube).

Bricard 6R (``bricard-line``: 8 shape parameters, ``bricard-plane``: 7; a1 + a2 + a3 = 1; the tracked point
is the joint on axis 4, which every shape parameter moves: ``Bricard.coupler_link``'s comment). A grid is no
longer Algorithm 1 here (41^8 candidates, almost none assembled), so ``candidates="sampled"`` (Bricard's
default) draws ``n_candidates`` = 8,000 assembled shapes from the family's geometric sampler (lines and a
half-turn or a mirror, ``sample_with_counts(..., crank=False)``) and counts its rejections; Gate 1 keeps the
cranks (the input turns once per cycle, never back: one configuration per input angle, as the protocol
drives one revolution); Gate 2 also rejects a shape with a frame where the continuation has no
configuration closing to 1e-12. Measured on the defaults (``ocon data generate --mechanism bricard-line``
/ ``bricard-plane``, /usr/bin/time, this shared 2-core CPU with other jobs running):

- line: 16,064 geometric draws (5,298 out of proportion, 64 parallel, 4 not traced, 2,698 surplus); of
  the 8,000 assembled 6,242 rock and 18 turn back; Gate 2 0; Gate 3 171; kept 1,569 (1,255 / 157 / 157),
  c99 = 2.688, loop residual <= 2.8e-15, low-pass shift <= 3.1e-4 (normalized); 95-130 s wall, 73-75 s
  user, 0.86 GB peak RSS.
- plane: 16,064 draws (4,487 out of proportion, 61 parallel, 1 condition, 6 not traced, 3,509 surplus);
  of 8,000 assembled 6,212 rock and 1,514 turn back; Gate 2 0; Gate 3 54; kept 220 (176 / 22 / 22),
  c99 = 1.440, loop residual <= 2.1e-15, low-pass shift <= 2.3e-3; 67 s wall, 64 s user, 0.56 GB.
  (16,000 assembled kept 498 in 237 s wall: ``n_candidates`` grows it linearly.)
- The twin gate is Goldberg's only: no Bricard twin family is known. :func:`ambiguity` finds no
  nearest neighbour in feature space closer than 0.038 (line) / 0.065 (plane) between shapes 0.05 rad
  apart, but continuous draws never sample both members of a twin pair, so that does not rule twins out.

Generation is chunked (``chunk`` shapes at a time: the generic link frames of the 14.6k x 360 frames would
need 4 GB at once) with a tqdm bar when ``progress=True``.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import features as F
from . import mechanisms
from .config_io import DictConfig
from .dataset import (
    SPLITS,
    array_hash,
    cache_dir,
    fields_hash,
    jump_ratio,
    lowpass,
    read_archive,
    split_codes,
    write_archive,
)
from .protocol import Protocol

__all__ = [
    "FamilyDataConfig",
    "FamilyDataset",
    "config_hash",
    "default",
    "generate",
    "ambiguity",
    "goldberg_twins",
    "in_fundamental_region",
    "load",
    "save",
]

FORMAT_VERSION = 1
GENERATOR_VERSION = 2
"""Version of generate()'s algorithm; it enters :func:`config_hash`: bump it with any change that moves the
values one config gives. 1: the twin gate saw one plane orientation only (S, K_B), 24,422 kept by default;
2: both orientations (S + pi, -K_B too), 14,617 kept."""
_NOT_IDENTITY = ("chunk",)
"""Config fields that change how the data is computed, never its values: left out of the config hash."""
_ARRAYS = ("shape", "trajectory", "velocity", "features", "split_code")
"""The arrays of a family dataset file, by archive name (fixed: they enter the content hash)."""
TWO_PI = 2.0 * np.pi
TWIN_FEATURE_TOL = 1e-9
"""Two shapes are twins when their protocol features (stage-1 units) agree within this. Roots of the quartic
give features equal to 2.5e-12 at worst (measured, 4,520 pairs); distinct shapes of the default grid that
are not twins differ by >= 1.3e-3 (:func:`ambiguity`)."""
_SAME_SHAPE = 1e-6
"""Two roots closer than this (radians, per angle) are the same shape (a double root at a fold)."""


@dataclass(frozen=True)
class FamilyDataConfig(DictConfig):
    """Everything that determines a family dataset's values."""

    KIND = "family dataset config"

    mechanism: str = "goldberg5r"
    """The family (a name of ``ocon_env.mechanisms.names()``)."""
    candidates: str | None = None
    """Where Gate 1's candidates come from: "grid" (Algorithm 1: midpoints of a grid over the shape box) or
    "sampled" (``n_candidates`` assembled shapes drawn by the family's geometric sampler,
    ``mech.sample_with_counts(..., crank=False)``, seeded by ``seed``: a grid over Bricard's 8 or 7 shape
    axes is 41^8 candidates, almost none of them assembled); None: the family's default (sampled for
    Bricard, the grid otherwise)."""
    n_candidates: int | None = None
    """"sampled" only: assembled candidates drawn; None: the family's default (:data:`_DEFAULT_N_CANDIDATES`,
    sized to about 2 minutes of generation on a shared 2-core CPU)."""
    grid_size: tuple[int, ...] | int | None = None
    """Candidates per shape axis of each candidate box (an int: the same on every axis); None: the
    family's default (Goldberg 33^3 on each of its two boxes = 71,874, about the paper's 69,169; others
    round(69,169^(1/k)) per axis)."""
    length_range: tuple[float, float] = (0.1, 3.0)
    """Gate 1, Goldberg: a and c (b = 1) in this range (the sampler's); other families ignore it."""
    fundamental: bool = True
    """Gate 1: keep one shape per feature vector (the family's twins of identical features; Goldberg's
    smallest beta). False keeps every shape (ambiguous targets: for measuring the ambiguity only)."""
    n_frames: int = F.N_FRAMES
    """Input angles traced per sample, 2 pi k / n_frames."""
    n_traj: int = F.N_TRAJ
    """Frames kept as the dense target."""
    n_waypoints: int = F.N_IN
    """Waypoints in the features."""
    cutoff: int = 72
    """DFT low-pass: harmonics 0..cutoff of the n_frames signal are kept (Bennett's)."""
    jump_ratio: float = 3.0
    """Gate 3: reject if a step exceeds this multiple of the smallest step in its neighbourhood."""
    jump_window: int = 5
    """Gate 3: half-width, in frames, of that neighbourhood."""
    loop_tol: float = 1e-12
    """Gate 2: largest loop residual max |T_1 ... T_n - I| accepted (closed form: round-off, ~1e-14)."""
    loop_check_frames: int = 8
    """Gate 2: frames (evenly spaced of n_frames) at which every shape's loop residual is checked."""
    fractions: tuple[float, float, float] = (0.8, 0.1, 0.1)
    """train / val / test fractions (Bennett's)."""
    seed: int = 0
    """Seed of the split permutation."""
    chunk: int = 512
    """Shapes traced at a time (memory: at most about chunk x n_frames x 1.5 kB, generic link frames)."""

    def __post_init__(self):
        m = mechanisms.get(self.mechanism)  # unknown names fail here, listing the valid ones
        k = m.shape_space.size
        cand = _DEFAULT_CANDIDATES.get(m.name, "grid") if self.candidates is None else self.candidates
        if cand not in ("grid", "sampled"):
            raise ValueError(f"candidates must be 'grid' or 'sampled', got {self.candidates!r}")
        if cand == "sampled" and not hasattr(m, "sample_with_counts"):
            raise ValueError(f"candidates='sampled' needs a family with sample_with_counts; {m.name} has none")
        object.__setattr__(self, "candidates", cand)
        n_cand = self.n_candidates
        if n_cand is None:
            n_cand = _DEFAULT_N_CANDIDATES.get(m.name, 0) if cand == "sampled" else 0
        if isinstance(n_cand, bool) or not isinstance(n_cand, (int, np.integer)) or n_cand < 0:
            raise ValueError(f"n_candidates must be an integer >= 0, got {self.n_candidates!r}")
        if cand == "sampled" and n_cand < 1:
            raise ValueError(f"candidates='sampled' needs n_candidates >= 1, got {n_cand}")
        object.__setattr__(self, "n_candidates", int(n_cand))
        grid = self.grid_size
        if grid is None:
            grid = _DEFAULT_GRID.get(m.name, (int(round(69169 ** (1.0 / k))),) * k)
        elif isinstance(grid, (int, np.integer)):
            grid = (int(grid),) * k
        grid = tuple(int(g) for g in grid)
        if len(grid) != k or min(grid) < 2:
            raise ValueError(
                f"grid_size must be {k} integers >= 2 (one per {m.shape_space.names}), got {self.grid_size}"
            )
        object.__setattr__(self, "grid_size", grid)
        lo, hi = self.length_range
        if not 0 < lo < hi:
            raise ValueError(f"length_range must be 0 < lo < hi, got {self.length_range}")
        if abs(sum(self.fractions) - 1.0) > 1e-9 or min(self.fractions) < 0:
            raise ValueError(f"fractions must be non-negative and sum to 1, got {self.fractions}")
        if not 0 < self.cutoff < self.n_frames // 2:
            raise ValueError(f"cutoff must be in (0, n_frames/2), got {self.cutoff}")
        if not 1 <= self.n_waypoints <= self.n_traj <= self.n_frames:
            raise ValueError("need 1 <= n_waypoints <= n_traj <= n_frames")
        if self.chunk < 1 or self.loop_check_frames < 1:
            raise ValueError("chunk and loop_check_frames must be >= 1")


_DEFAULT_GRID = {"goldberg5r": (33, 33, 33), "bennett": (263, 263)}
_DEFAULT_CANDIDATES = {"bricard-line": "sampled", "bricard-plane": "sampled"}
_DEFAULT_N_CANDIDATES = {"bricard-line": 8000, "bricard-plane": 8000}
_SAMPLER_REJECTS = ("condition", "parallel", "proportions", "near_rigid", "not_traced")
"""The geometric sampler's rejection counts (``sample_with_counts``), reported as ``sampler_rejected_*``."""
_SAMPLE_BATCH = 1024
"""Sampled candidates are drawn and crank-gated this many at a time: below the family's trace cache (4096
cycles), so the crank gate reads the cycles the sampler just traced instead of tracing them again."""


@dataclass
class FamilyDataset:
    """Normalized samples of one family with their raw shapes.

    Attributes:
        mechanism: the family's name.
        shape: (N, k) raw shapes, float64 (Goldberg: beta, alpha, gamma).
        trajectory, velocity: (N, n_traj, 3), both normalization stages applied.
        features: (N, n_waypoints, 7) waypoint features (p, v, r).
        split_code: (N,) int8 index into ``ocon_env.dataset.SPLITS``.
        c99: the stage-2 divisor, from the training split.
        meta: gates with counts, config, config_hash, content_hash, versions.
    """

    mechanism: str
    shape: np.ndarray
    trajectory: np.ndarray
    velocity: np.ndarray
    features: np.ndarray
    split_code: np.ndarray
    c99: float
    meta: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.shape.shape[0])

    @property
    def config(self) -> FamilyDataConfig:
        return FamilyDataConfig.from_dict(self.meta["config"])

    @property
    def content_hash(self) -> str:
        """sha256 of the arrays, c99 and the family: the bytes of one generation (differs between CPUs)."""
        return _content_hash(_arrays(self), self.c99, self.mechanism)

    @property
    def config_hash(self) -> str:
        """sha256 of the generation config and generator version: the same on every CPU."""
        return config_hash(self.meta["config"], int(self.meta.get("generator_version", GENERATOR_VERSION)))

    def split(self, name: str) -> FamilyDataset:
        """The samples of one split ('train', 'val', 'test' or 'ood')."""
        if name not in SPLITS:
            raise ValueError(f"split must be one of {SPLITS}, got {name!r}")
        return self.subset(self.split_code == SPLITS.index(name))

    def subset(self, index) -> FamilyDataset:
        arrays = {k: v[index] for k, v in _arrays(self).items()}
        return FamilyDataset(mechanism=self.mechanism, **arrays, c99=self.c99, meta=self.meta)

    def save(self, path) -> Path:
        return save(self, path)

    def summary(self) -> str:
        names = mechanisms.get(self.mechanism).shape_space.names
        lines = [
            f"{self.mechanism}: {len(self)} samples (c99 = {self.c99:.4f}, hash {self.content_hash[:16]}, "
            f"config {self.config_hash[:16]})"
        ]
        for i, name in enumerate(SPLITS):
            n = int(np.sum(self.split_code == i))
            if n:
                lines.append(f"  {name:<5} {n}")
        lines.append("gates:")
        lines += [f"  {k:<32} {v}" for k, v in self.meta.get("gates", {}).items()]
        if len(self):
            for j, name in enumerate(names):
                lines.append(f"{name} in [{self.shape[:, j].min():.4f}, {self.shape[:, j].max():.4f}]")
            inside = np.mean(np.linalg.norm(self.trajectory, axis=-1) <= 1.0)
            lines.append(f"normalized points inside the unit ball: {100 * inside:.2f} %")
        return "\n".join(lines)


def _arrays(ds: FamilyDataset) -> dict:
    return {name: getattr(ds, name) for name in _ARRAYS}


def _content_hash(arrays: dict, c99: float, mechanism: str) -> str:
    return array_hash({name: arrays[name] for name in _ARRAYS}, f"{float(c99)!r} {mechanism}")


def config_hash(config: FamilyDataConfig | dict, generator_version: int = GENERATOR_VERSION) -> str:
    """sha256 of a config (every field but ``chunk``) and the generator version (Bennett's rule). The fields
    of the other candidate source are left out (a grid config hashes without ``candidates`` and
    ``n_candidates``, so the grid families' hashes predate them; a sampled one without ``grid_size``)."""
    if not isinstance(config, FamilyDataConfig):
        config = FamilyDataConfig.from_dict(config)
    unused = ("candidates", "n_candidates") if config.candidates == "grid" else ("grid_size",)
    fields = {k: v for k, v in config.to_dict().items() if k not in _NOT_IDENTITY + unused}
    return fields_hash(fields, generator_version)


# -- the family parts of Gate 1 ---------------------------------------------------------------------


def candidate_grid(config: FamilyDataConfig) -> np.ndarray:
    """Candidate shapes (M, k), first axis slowest, over the family's boxes (:data:`_BOXES`; default the
    shape-space box): on each box axis the midpoints of ``grid_size`` equal cells."""
    space = mechanisms.get(config.mechanism).shape_space
    boxes = _BOXES.get(config.mechanism, [tuple(zip(space.low, space.high, strict=True))])
    out = []
    for box in boxes:
        axes = [lo + (hi - lo) * (np.arange(n) + 0.5) / n for n, (lo, hi) in zip(config.grid_size, box, strict=True)]
        out.append(np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, space.size))
    return np.concatenate(out)


_BOXES = {"goldberg5r": [((0.0, np.pi),) * 3, ((np.pi, TWO_PI),) * 3]}
"""Candidate boxes per family. Goldberg: a, c > 0 needs sin(beta), sin(alpha), sin(gamma) of one sign, so
the grid covers the two cubes where they are (the full [0, 2 pi)^3 box at 41^3 wastes 79 % on the sign)."""


def sampled_candidates(config: FamilyDataConfig, *, progress: bool = False) -> tuple[np.ndarray, dict]:
    """Gate 1's candidates of ``candidates="sampled"`` and their gates with counts: (x (M, k), gates).

    ``config.n_candidates`` assembled shapes are drawn by the family's geometric sampler
    (``sample_with_counts(rng, n, crank=False)``, rng seeded by ``config.seed``), whose rejections are
    counted as ``sampler_rejected_*`` (``candidates`` = every geometric draw); then the crank gate keeps the
    shapes whose input turns once per cycle and never back (:func:`ocon_env.mechanisms.bricard.is_crank`:
    one configuration per input angle, continuous, as the paper's protocol drives the input through one
    revolution), counting ``gate1_rejected_rocking_input`` and ``gate1_rejected_input_turns_back``."""
    from .mechanisms.bricard import is_crank

    m = mechanisms.get(config.mechanism)
    rng = np.random.default_rng(config.seed)
    j0 = m.input_joint
    kept, counts = [], {}
    rocking = turns_back = 0
    sizes = [_SAMPLE_BATCH] * (config.n_candidates // _SAMPLE_BATCH)
    sizes += [config.n_candidates % _SAMPLE_BATCH] if config.n_candidates % _SAMPLE_BATCH else []
    if progress:
        from tqdm.auto import tqdm

        sizes = tqdm(sizes, desc=f"{m.name} candidates", unit="batch")
    for n in sizes:
        x, c = m.sample_with_counts(rng, n, crank=False)
        for k, v in c.items():
            counts[k] = counts.get(k, 0) + int(v)
        cycles = m.cycles(x)  # cached by the sampler's trace: the batch is below the cache size
        turns = np.array([cy.winding[j0] != 0 for cy in cycles])
        crank = np.array([is_crank(cy, j0) for cy in cycles])
        rocking += int(np.sum(~turns))
        turns_back += int(np.sum(turns & ~crank))
        kept.append(x[crank])
    gates = {"candidates": counts["drawn"]}
    for k in _SAMPLER_REJECTS:
        gates[f"sampler_rejected_{k}"] = counts[k]
    # the sampler draws in rounds and drops a round's surplus beyond n: drawn, never gated
    rejected = sum(counts[k] for k in _SAMPLER_REJECTS)
    gates["sampler_surplus_unused"] = counts["drawn"] - counts["kept"] - rejected
    gates["sampled_assembled"] = counts["kept"]
    gates["gate1_rejected_rocking_input"] = rocking
    gates["gate1_rejected_input_turns_back"] = turns_back
    return np.concatenate(kept), gates


def _in_domain(m, x: np.ndarray, config: FamilyDataConfig) -> np.ndarray:
    """Gate 1's family range on feasible shapes (Goldberg: a, c in ``length_range``)."""
    if m.name == "goldberg5r":
        a, c = m.lengths(x)
        lo, hi = config.length_range
        return (a >= lo) & (a <= hi) & (c >= lo) & (c <= hi)
    return np.ones(x.shape[:-1], dtype=bool)


def goldberg_twins(x) -> np.ndarray:
    """The eight roots (..., 8, 3) of Goldberg's two protocol quartics: shapes (beta, alpha, gamma) in
    [0, 2 pi)^3 whose tracked point may have the same positions at every input angle as x (..., 3).

    The first four solve the quartic of (a + c, S, K_B), the last four that of the flipped plane
    (a + c, S + pi, -K_B) (module docstring). x itself is among the first four. Roots from complex pairs
    come back as their real part: :func:`_twin_mask` keeps a root only if it is feasible and its features
    equal x's."""
    m = mechanisms.get("goldberg5r")
    x = m.check_shape(x)
    beta, gamma = x[..., 0], x[..., 2]
    a, c = m.lengths(x)
    big_a, s = a + c, x[..., 1] + gamma
    r = np.tan(0.5 * gamma) / np.tan(0.5 * beta)  # tan(gamma/2) = r tan(beta/2) on K_B's level set
    return np.concatenate([_quartic_roots(big_a, s, r), _quartic_roots(big_a, s + np.pi, 1.0 / r)], axis=-2)


def _quartic_roots(big_a, s, r) -> np.ndarray:
    """Shapes (..., 4, 3) from the real parts of the quartic's roots u = tan(beta / 2) (module docstring)."""
    ss, cs = np.sin(s), np.cos(s)
    # u^4 .. u^0; the leading -sin S r^2 is nonzero on feasible shapes (sin S, sin gamma, cos(gamma/2) != 0).
    coef = np.stack(
        [-ss * r * r, 2 * r * (1 - cs) - 2 * big_a * r * r, ss * (1 - r * r), 2 * r * (1 - cs) - 2 * big_a, ss], -1
    )
    comp = np.zeros(np.shape(big_a) + (4, 4))
    comp[..., 0, :] = -coef[..., 1:] / coef[..., :1]
    comp[..., 1, 0] = comp[..., 2, 1] = comp[..., 3, 2] = 1.0
    u = np.linalg.eigvals(comp).real  # (..., 4)
    b2 = np.mod(2.0 * np.arctan(u), TWO_PI)
    g2 = np.mod(2.0 * np.arctan(r[..., None] * u), TWO_PI)
    return np.stack([b2, np.mod(s[..., None] - g2, TWO_PI), g2], -1)


def _twin_mask(m, x: np.ndarray, config: FamilyDataConfig) -> np.ndarray:
    """True where a *different* shape of the domain gives the same features and a smaller first angle: the
    candidate is outside the fundamental region. Only Goldberg has twins among the families here."""
    if m.name != "goldberg5r" or not len(x):
        return np.zeros(x.shape[:-1], dtype=bool)
    roots = goldberg_twins(x)  # (M, 8, 3)
    n_roots = roots.shape[-2]
    flat = roots.reshape(-1, 3)
    ok = m.feasible(flat)
    safe = np.where(ok[:, None], flat, x.repeat(n_roots, axis=0))
    ok &= _in_domain(m, safe, config)
    proto = Protocol(m, 1.0)
    same = np.abs(proto.features(safe).reshape(roots.shape[:-1] + (-1,)) - proto.features(x).reshape(len(x), 1, -1))
    ok = ok.reshape(roots.shape[:-1]) & (same.max(axis=-1) <= TWIN_FEATURE_TOL)
    diff = np.abs(roots - x[:, None, :])
    other = np.minimum(diff, TWO_PI - diff).max(axis=-1) > _SAME_SHAPE
    return np.any(ok & other & (roots[..., 0] < x[:, None, 0]), axis=-1)


def in_fundamental_region(x, mechanism="goldberg5r", length_range=(0.1, 3.0)) -> np.ndarray:
    """Mask (...): shapes x (..., k) that the default dataset's Gate 1 keeps (feasible, in the family's
    range, no twin of identical features with a smaller first angle). Use it to draw targets whose shape is
    the unique answer (``mech.sample`` draws land in Goldberg's region 33 % of the time, measured)."""
    m = mechanisms.get(mechanism)
    x = m.check_shape(x)
    config = FamilyDataConfig(mechanism=m.name, grid_size=2, length_range=tuple(length_range))
    flat = x.reshape(-1, m.shape_space.size)
    ok = m.feasible(flat)
    ok[ok] = _in_domain(m, flat[ok], config)
    ok[ok] = ~_twin_mask(m, flat[ok], config)
    return ok.reshape(x.shape[:-1])


def ambiguity(ds: FamilyDataset, far: float | None = None) -> dict:
    """Nearest neighbours in feature space (waypoint positions and velocities) between stored shapes:
    how many samples' nearest neighbour is another shape more than ``far`` radians away on some entry
    (default 2.5 grid steps of the first axis: not a grid neighbour), and how close such pairs come. On
    ambiguous data the closest far pair is an exact twin (feature distance ~1e-16)."""
    from scipy.spatial import cKDTree

    if far is None:  # sampled candidates have no grid step: 0.05 rad, about a 41-step grid's 2.5 steps / 8
        far = 2.5 * np.pi / ds.config.grid_size[0] if ds.config.candidates == "grid" else 0.05
    far = float(far)
    f = ds.features[..., :6].reshape(len(ds), -1)
    dist, idx = cKDTree(f).query(f, k=2)
    dist, idx = dist[:, 1], idx[:, 1]
    diff = np.abs(ds.shape - ds.shape[idx])
    space = mechanisms.get(ds.mechanism).shape_space
    diff = np.where(space.is_angle, np.minimum(diff, TWO_PI - diff), diff).max(axis=-1)
    apart = diff > far
    return {
        "n": len(ds),
        "median_nn_feature_distance": float(np.median(dist)),
        "far_rad": far,
        "nn_far_in_shape": int(apart.sum()),
        "min_feature_distance_of_far_nn": float(dist[apart].min()) if apart.any() else float("inf"),
        "far_nn_below_1e-3": int(np.sum(apart & (dist < 1e-3))),
    }


# -- the pipeline ------------------------------------------------------------------------------------


def generate(config: FamilyDataConfig | None = None, *, progress: bool = False, **overrides) -> FamilyDataset:
    """Run Algorithms 1 and 2 for ``config.mechanism``; per-gate counts in ``meta["gates"]``."""
    # no config: the overrides build one (so a family's defaults resolve for it, not Goldberg's)
    config = FamilyDataConfig(**overrides) if config is None else dataclasses.replace(config, **overrides)
    m = mechanisms.get(config.mechanism)
    if config.candidates == "sampled":
        x, gates = sampled_candidates(config, progress=progress)
    else:
        x = candidate_grid(config)
        gates = {"candidates": int(len(x))}

    ok = m.feasible(x)
    gates["gate1_rejected_infeasible"] = int(np.sum(~ok))
    x = x[ok]
    ok = _in_domain(m, x, config)
    gates["gate1_rejected_length_range"] = int(np.sum(~ok))
    x = x[ok]
    if config.fundamental:
        ok = ~_twin_mask(m, x, config)
        gates["gate1_rejected_twin"] = int(np.sum(~ok))
        x = x[ok]
    if not len(x):
        raise ValueError(f"no {m.name} candidate passes Gate 1 on grid {config.grid_size}: enlarge grid_size")

    proto = Protocol(m, 1.0)
    theta = TWO_PI * np.arange(config.n_frames) / config.n_frames
    check = theta[
        np.round(np.arange(config.loop_check_frames) * config.n_frames / config.loop_check_frames).astype(int)
    ]
    keep_frames = F.traj_frame_indices(config.n_frames, config.n_traj)
    full_ok = np.empty(len(x), dtype=bool)
    loop_ok = np.empty(len(x), dtype=bool)
    jump_ok = np.empty(len(x), dtype=bool)
    traj = np.empty((len(x), config.n_traj, 3))
    worst_loop, worst_shift = 0.0, 0.0
    starts = range(0, len(x), config.chunk)
    if progress:
        from tqdm.auto import tqdm

        starts = tqdm(starts, desc=f"{m.name} data", unit="chunk")
    for i in starts:
        xs = x[i : i + config.chunk]
        # a full cycle: every frame's configuration exists (continuation families return NaN where the
        # input cannot reach or the polish does not close to 1e-12; closed forms are finite everywhere)
        full = np.isfinite(m.joint_angles(xs[:, None, :], theta)).all(axis=(-1, -2))
        full_ok[i : i + len(xs)] = full
        sl = np.flatnonzero(full) + i
        loop_ok[i : i + len(xs)] = False
        jump_ok[i : i + len(xs)] = False
        traj[i : i + len(xs)] = 0.0
        if not len(sl):
            continue
        xs = x[sl]
        res = m.loop_residual(xs[:, None, :], check).max(axis=-1)
        loop_ok[sl] = res <= config.loop_tol
        worst_loop = max(worst_loop, float(res.max()))
        raw = proto.positions(xs, theta)  # (n, n_frames, 3), stage 1 (unit_length) applied
        smooth = lowpass(raw, config.cutoff)
        jumps = jump_ratio(smooth, config.jump_window) <= config.jump_ratio
        jump_ok[sl] = jumps
        if jumps.any():  # the shift of the kept shapes (a branch-jump reject's spectrum is not band-limited)
            worst_shift = max(worst_shift, float(np.abs(smooth[jumps] - raw[jumps]).max()))
        traj[sl] = smooth[:, keep_frames]
    gates["gate2_rejected_not_full_cycle"] = int(np.sum(~full_ok))
    gates["gate2_rejected_loop_residual"] = int(np.sum(full_ok & ~loop_ok))
    gates["gate3_rejected_branch_jump"] = int(np.sum(loop_ok & ~jump_ok))
    ok = loop_ok & jump_ok
    x, traj = x[ok], traj[ok]
    gates["kept"] = int(len(x))

    split_code = split_codes(len(x), config.fractions, config.seed)
    train = split_code == SPLITS.index("train")
    if not np.any(train):
        raise ValueError("the training split is empty: enlarge grid_size or change fractions")
    c99 = float(np.percentile(np.linalg.norm(traj[train], axis=-1), 99))
    traj /= c99  # stage 2: 99 % of training points inside the unit ball
    vel = F.periodic_velocity(traj)
    feats = F.waypoint_features(traj, vel, config.n_waypoints)
    meta = {
        "task": "family",
        "format_version": FORMAT_VERSION,
        "generator_version": GENERATOR_VERSION,
        "versions": _versions(),
        "config": config.to_dict(),
        "config_hash": config_hash(config),
        "gates": gates,
        "gate2_max_loop_residual": worst_loop,
        "lowpass_max_shift": worst_shift / c99,  # in the normalized units
    }
    ds = FamilyDataset(m.name, x, traj, vel, feats, split_code, c99, meta)
    ds.meta["content_hash"] = ds.content_hash
    return ds


def _versions() -> dict:
    import scipy

    from ._version import __version__

    return {"ocon_env": __version__, "numpy": np.__version__, "scipy": scipy.__version__}


# -- files -------------------------------------------------------------------------------------------


def save(ds: FamilyDataset, path) -> Path:
    """Write ``ds`` to one ``.npz`` atomically (Bennett's archive rules: same content, same bytes)."""
    meta = dict(ds.meta, mechanism=ds.mechanism, c99=ds.c99, content_hash=ds.content_hash, config_hash=ds.config_hash)
    return write_archive(path, _arrays(ds), meta)


def load(path) -> FamilyDataset:
    """Read a family dataset file; another format, a missing field or a hash mismatch fails clearly."""
    arrays, meta = read_archive(path, _ARRAYS, kind="family dataset")
    if meta.get("task") != "family" or meta.get("format_version") != FORMAT_VERSION:
        raise ValueError(
            f"{path} is not a family dataset of format {FORMAT_VERSION} (task {meta.get('task')!r}, format "
            f"{meta.get('format_version')!r}): regenerate it with `ocon data generate --mechanism NAME`"
        )
    for key in ("mechanism", "c99", "content_hash", "config", "gates"):
        if key not in meta:
            raise ValueError(f"{path} metadata lacks {key!r}")
    c99, mech = float(meta.pop("c99")), meta.pop("mechanism")
    if _content_hash(arrays, c99, mech) != meta["content_hash"]:
        raise ValueError(f"{path} failed its content-hash check: the file is corrupted or was edited")
    ds = FamilyDataset(mech, **arrays, c99=c99, meta=meta)
    if meta.get("config_hash") != ds.config_hash:
        raise ValueError(f"{path} failed its config-hash check: its metadata was edited or is inconsistent")
    return ds


def default(mechanism: str = "goldberg5r", **overrides) -> FamilyDataset:
    """The family's default dataset (or a variant), generated on first use and cached on disk under
    ``ocon_env.dataset.cache_dir()``, keyed by the config hash."""
    config = FamilyDataConfig(mechanism=mechanism, **overrides)
    path = cache_dir() / f"{config.mechanism}-v{FORMAT_VERSION}-{config_hash(config)[:16]}.npz"
    if path.is_file():
        try:
            cached = load(path)
            if cached.meta.get("generator_version") == GENERATOR_VERSION:
                return cached
        except ValueError:
            pass  # stale or corrupted cache: regenerate below
    ds = generate(config, progress=bool(os.environ.get("OCON_PROGRESS")))
    try:
        save(ds, path)
    except OSError:
        pass  # a read-only cache still gives a usable dataset
    return ds
