"""Path-synthesis problems: a seeded generator (so training never runs out of data) and fixed sets.

The distribution (:class:`ProblemConfig` holds every number; defaults in brackets):

* (a12, alpha12) uniform over the paper's Gate-1 domain: a12 in [0.02, 0.48] U [0.52, 0.98],
  alpha12 in [5, 178] U [185, 355] degrees, each uniform over its union, pairs failing Gate 1 redrawn;
* coupler point q ~ N(c, sigma^2 I) around the coupler link: c = (-a23 / 2, 0, 0) is the midpoint of
  link 23 in the coupler frame (joint 3 at the origin, joint 2 at (-a23, 0, 0)), sigma [0.5];
* scale log-uniform in [0.1, 10]; rotation uniform on SO(3) (normalized Gaussian quaternion);
  translation ~ N(0, (s tau)^2 I), tau [1];
* N [6] waypoints at theta1 uniform over the whole cycle, or (``arc_deg`` = (lo, hi)) over an arc of
  span ~ U[lo, hi] degrees (the issue's arc mode: 90-360) from a uniform start; stored sorted
  ascending, so their order is the driving order;
* optional Gaussian noise of standard deviation ``noise_std`` x rho per coordinate (rho: the RMS
  radius of the clean waypoints about their centroid); ``clean`` keeps the exact ones.

Wider problems (issue 23, item 3; every option off by default, so the default stream is the one above
draw for draw): each design independently takes a hard mode with the share its field gives, its extra
draws made after the block's usual ones:

* ``far_point_share``: the coupler point at a distance log-uniform in ``far_point_range`` [(1, 5)] from
  link 23's midpoint, in a uniform direction (the default sigma puts it 0.8 away, typically);
* ``fold_share``: alpha12 within ``fold_deg`` [5] degrees of +-90 degrees, a12 ~ U[0.5, 0.98] (from
  a12 >= a23 on every alpha12 passes Gate 1, and the LM's shape coordinates fold there);
* ``small_link_share``: a12 or a23 (half each) log-uniform in ``small_link_range`` [(0.005, 0.05)]; a small
  a12 takes alpha23 with |alpha23| ~ U[5, 89] degrees and alpha12 from the Bennett ratio on a random twin
  branch (alpha12 uniform would fail Gate 1 almost always);
* ``short_arc_share``: the waypoints on an arc of span ~ U[``short_arc_deg``] [(20, 90)] degrees;
* ``bunched_share`` (on the sets not on a short arc): between half and all but one of the waypoints
  within a window of ``bunch_deg`` [30] degrees of theta1, the others over the whole cycle.

Large and tiny scales are ``scale_range``. :func:`wide` is the config with all of them (scales 1e-3 to
1e3) and the exactness gate on; N is the config's (6 to 12 is the prior's training mix).

Gates, with the counts they reject in ``meta["gates"]``: ``near_circular`` rejects a design whose
curve (64 samples) lies within ``circle_tol`` [1e-2] (RMS, relative to its radius) of a circle (q on
the joint-2 or joint-3 axis traces one exactly: the paper's degenerate case, where 3 waypoints fix
everything); ``waypoints_too_close`` rejects a set whose closest two waypoints are nearer than
``min_separation`` [1e-2] x rho; with ``exact_tol`` set (off by default; :func:`wide`: 1e-12),
``truth_not_exact`` rejects a problem whose true design scores above it through the shared scorer
(:func:`ocon_env.path.fit`), so that every problem kept is exactly solvable by the scorer's own measure.

Fixed sets: :data:`SETS` (``val``, ``test``: 500 problems each, N = 6, fixed seeds), written by
:func:`save` (atomic, byte-identical for one config) and checked by :func:`load` (content hash).

Shipped sets. The generator's floats go through numpy's vectorized sin, cos, exp and arctan2, which
are within 1 ulp of the exact value on every CPU but not the same ulp on all (AVX-512 and AVX2
builds differ), so a set generated on two machines can differ in its last bits. The sets that
something evaluates on and records (:data:`SHIPPED`: ``val``, ``test``, the path prior's held-out
sets, its study's) are therefore data files in ``ocon_env/data/`` (:data:`DATA_DIR`), written once
from what :func:`generate` gave (``python -c "from ocon_env import path_data; path_data.write_shipped()"``)
and hashed once over their stored bytes (``path_sets.json``: each file's sha256 and config).
:func:`shipped` returns the stored set of a config (``None`` if none ships), :func:`problem_set` and
the prior's card load them; :func:`read_shipped_file` refuses a file whose bytes' sha256 is not the
manifest's, and never recomputes floats to check one.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import math
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import dataset as D
from . import kinematics as K
from . import mechanisms
from . import path as P
from .config_io import DictConfig

_BENNETT = mechanisms.get("bennett")

FORMAT_VERSION = 1
_ARRAYS = ("x", "theta", "waypoints", "clean")
_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class ProblemConfig(DictConfig):
    """Everything that determines a problem set's bytes (module docstring: the distribution)."""

    KIND = "problem config"  # names the config in from_dict's errors (a class attribute, not a field)

    n_problems: int = 500
    """Problems in the set."""
    n_waypoints: int = 6
    """Waypoints per problem (N = 6 determines finitely many solutions in world + free)."""
    seed: int = 0
    """Seed of the generator."""
    arc_deg: tuple[float, float] | None = None
    """Arc mode: waypoint span ~ U[lo, hi] degrees of theta1 (e.g. 90,360); none: the whole cycle."""
    noise_std: float = 0.0
    """Gaussian noise on the waypoints, per coordinate, relative to rho."""
    point_std: float = 0.5
    """sigma of the coupler point around the midpoint of link 23 (normalized units)."""
    scale_range: tuple[float, float] = (0.1, 10.0)
    """Scale, log-uniform in this range."""
    translation_std: float = 1.0
    """tau: translation ~ N(0, (scale tau)^2)."""
    circle_tol: float = 1e-2
    """near_circular gate: reject a curve within this relative RMS distance of a circle."""
    min_separation: float = 1e-2
    """waypoints_too_close gate: minimum pairwise waypoint distance / rho."""
    far_point_share: float = 0.0
    """Share of designs with the coupler point far from the links (distance ~ far_point_range)."""
    far_point_range: tuple[float, float] = (1.0, 5.0)
    """Far points: distance from link 23's midpoint, log-uniform in this range (normalized units)."""
    fold_share: float = 0.0
    """Share of designs with alpha12 within fold_deg of +-90 degrees and a12 in [0.5, 0.98]."""
    fold_deg: float = 5.0
    """Fold designs: the largest |alpha12 -+ 90 degrees|."""
    small_link_share: float = 0.0
    """Share of designs with a small a12 or a23 (half each), log-uniform in small_link_range."""
    small_link_range: tuple[float, float] = (0.005, 0.05)
    """Small links: the range of the small one of a12, a23."""
    short_arc_share: float = 0.0
    """Share of waypoint sets on a short arc of theta1 (span ~ U[short_arc_deg])."""
    short_arc_deg: tuple[float, float] = (20.0, 90.0)
    """Short arcs: the span's range in degrees."""
    bunched_share: float = 0.0
    """Share of the other waypoint sets with most points bunched within bunch_deg of theta1."""
    bunch_deg: float = 30.0
    """Bunched sets: the window's width in degrees."""
    exact_tol: float | None = None
    """truth_not_exact gate: reject a problem whose true design's fit (ocon_env.path.fit) exceeds this; none: off."""

    def __post_init__(self):
        if self.n_problems < 1 or self.n_waypoints < 2:
            raise ValueError(f"n_problems must be >= 1 and n_waypoints >= 2, got {self.n_problems}, {self.n_waypoints}")
        if self.arc_deg is not None:
            lo, hi = self.arc_deg
            if not 0.0 < lo <= hi <= 360.0:
                raise ValueError(f"arc_deg must satisfy 0 < lo <= hi <= 360, got {self.arc_deg}")
        lo, hi = self.scale_range
        if not 0.0 < lo <= hi:
            raise ValueError(f"scale_range must satisfy 0 < lo <= hi, got {self.scale_range}")
        for name in ("noise_std", "point_std", "translation_std", "circle_tol", "min_separation"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} must be a finite number >= 0, got {v}")
        for name in _SHARES:
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"{name} must be a share in [0, 1], got {v}")
        for name, top in (("far_point_range", math.inf), ("small_link_range", 0.5), ("short_arc_deg", 360.0)):
            lo, hi = getattr(self, name)
            if not 0.0 < lo <= hi <= top:
                raise ValueError(f"{name} must satisfy 0 < lo <= hi <= {top:g}, got {getattr(self, name)}")
        if not 0.0 < self.fold_deg < 90.0 or not 0.0 < self.bunch_deg <= 360.0:
            raise ValueError(f"need 0 < fold_deg < 90 and 0 < bunch_deg <= 360, got {self.fold_deg}, {self.bunch_deg}")
        if self.exact_tol is not None and not (math.isfinite(self.exact_tol) and self.exact_tol > 0.0):
            raise ValueError(f"exact_tol must be a positive number or None, got {self.exact_tol}")

    def to_dict(self) -> dict:
        """The fields as a dict, the wider options left out where they have their defaults: a config of the
        original distribution writes (and hashes, and matches a stored manifest entry) as it did before
        those options existed."""
        d = super().to_dict()
        for name, default in _WIDE_DEFAULTS.items():
            if d[name] == default:
                del d[name]
        return d

    @property
    def widened(self) -> bool:
        """Whether any design or waypoint set takes a hard mode (module docstring)."""
        return any(getattr(self, name) > 0.0 for name in _SHARES)


_SHARES = ("far_point_share", "fold_share", "small_link_share", "short_arc_share", "bunched_share")
_WIDE_DEFAULTS = {
    f.name: f.default for f in dataclasses.fields(ProblemConfig) if f.name in _SHARES or f.name in (
        "far_point_range", "fold_deg", "small_link_range", "short_arc_deg", "bunch_deg", "exact_tol")
}  # fmt: skip

WIDE = {
    "far_point_share": 0.25,
    "fold_share": 0.15,
    "small_link_share": 0.15,
    "short_arc_share": 0.2,
    "bunched_share": 0.2,
    "scale_range": (1e-3, 1e3),
    "exact_tol": 1e-12,
}
"""The wider generator's options (:func:`wide`): about a third of the designs (0.75 x 0.85 x 0.85) and
64 % of the waypoint sets (0.8 x 0.8) keep the original distribution; scales span six decades."""


def wide(**overrides) -> ProblemConfig:
    """The wider generator's config (:data:`WIDE`, module docstring), with ``overrides`` on top."""
    return ProblemConfig(**{**WIDE, **overrides})


SETS = {
    "val": ProblemConfig(n_problems=500, n_waypoints=6, seed=10_001),
    "test": ProblemConfig(n_problems=500, n_waypoints=6, seed=20_002),
}
"""The fixed validation and test sets (world frame, whole cycle, no noise)."""

SHIPPED = {
    "val": SETS["val"],
    "test": SETS["test"],
    # ocon_net.path_prior.validation_set(512, N): the held-out sets of the path prior's card
    "prior-heldout-n6": ProblemConfig(n_problems=512, n_waypoints=6, seed=77_000),
    "prior-heldout-n8": ProblemConfig(n_problems=512, n_waypoints=8, seed=77_000),
    # validation_set(100, N): benchmarks.path_prior_study --problems 100 (benchmarks/results/path_prior)
    "prior-study-n6": ProblemConfig(n_problems=100, n_waypoints=6, seed=77_000),
    "prior-study-n8": ProblemConfig(n_problems=100, n_waypoints=8, seed=77_000),
}
"""The sets that ship as data files (module docstring), by file stem."""
DATA_DIR = Path(__file__).resolve().parent / "data"
"""Where the shipped sets and their manifest live (package data)."""
MANIFEST = "path_sets.json"
"""The manifest's file name in :data:`DATA_DIR` (and in the bench's data folder)."""


@dataclass
class Problems:
    """A set of path-synthesis problems.

    Attributes:
        x: (M, 12) the true designs, flat (:mod:`ocon_env.path`).
        theta: (M, N) their driving angles at the waypoints, ascending.
        waypoints: (M, N, 3) what a solver sees (noisy if ``noise_std`` > 0).
        clean: (M, N, 3) the exact waypoints.
        meta: config, gate counts, format version, content hash.
    """

    x: np.ndarray
    theta: np.ndarray
    waypoints: np.ndarray
    clean: np.ndarray
    meta: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.x.shape[0])

    @property
    def config(self) -> ProblemConfig:
        return ProblemConfig.from_dict(self.meta["config"])

    @property
    def content_hash(self) -> str:
        return D.array_hash({k: getattr(self, k) for k in _ARRAYS}, json.dumps(self.meta["config"], sort_keys=True))

    def design(self, i: int) -> P.Design:
        return P.Design.from_vector(self.x[i])

    def save(self, path):
        return save(self, path)

    def summary(self) -> str:
        c = self.config
        lines = [f"problems: {len(self)} (N = {c.n_waypoints}, seed {c.seed}, hash {self.content_hash[:16]})"]
        lines.append("gates:")
        lines += [f"  {k:<28} {v}" for k, v in self.meta.get("gates", {}).items()]
        span = "whole cycle" if c.arc_deg is None else f"arc {c.arc_deg[0]:g}-{c.arc_deg[1]:g} deg"
        lines.append(f"waypoints over the {span}, noise {c.noise_std:g} rho")
        return "\n".join(lines)


def generate(config: ProblemConfig | None = None, *, rng=None, **overrides) -> Problems:
    """Draw ``config.n_problems`` problems (module docstring). ``rng`` (a Generator) replaces the seed."""
    config = dataclasses.replace(config or ProblemConfig(), **overrides)
    rng = np.random.default_rng(config.seed) if rng is None else rng
    m = config.n_problems
    gates = {"drawn": 0, "gate1_rejected_no_real_alpha23": 0, "near_circular": 0, "waypoints_too_close": 0}
    if config.exact_tol is not None:  # the key only where the gate runs: earlier sets' metadata unchanged
        gates["truth_not_exact"] = 0
    xs, thetas, clean = [], [], []
    have = 0
    while have < m:
        if gates["drawn"] > 1000 * m + 10_000:
            raise ValueError(f"the gates reject nearly everything ({gates}): loosen circle_tol / min_separation")
        block = max(16, 2 * (m - have))
        x, th, w, counts = _draw_block(rng, block, config)
        for k, v in counts.items():
            gates[k] += v
        take = min(len(x), m - have)
        xs.append(x[:take])
        thetas.append(th[:take])
        clean.append(w[:take])
        have += take
    x, theta, clean = np.concatenate(xs), np.concatenate(thetas), np.concatenate(clean)
    gates["kept"] = m
    if config.noise_std > 0.0:
        rho = P.waypoint_radius(clean)
        waypoints = clean + rng.normal(0.0, 1.0, clean.shape) * (config.noise_std * rho)[:, None, None]
    else:
        waypoints = clean.copy()
    from ._version import __version__

    meta = {
        "format_version": FORMAT_VERSION,
        "task": "path",
        "package_version": __version__,
        "config": config.to_dict(),
        "gates": gates,
    }
    probs = Problems(x=x, theta=theta, waypoints=waypoints, clean=clean, meta=meta)
    probs.meta["content_hash"] = probs.content_hash
    return probs


def _union(rng, bounds, size):
    lo1, hi1, lo2, hi2 = bounds
    len1, len2 = hi1 - lo1, hi2 - lo2
    u = rng.uniform(0.0, len1 + len2, size)
    return np.where(u < len1, lo1 + u, lo2 + (u - len1))


def _draw_block(rng, size: int, c: ProblemConfig):
    """One block of candidates through the gates, in a fixed order of draws (reproducible)."""
    n = c.n_waypoints
    a12 = _union(rng, (0.02, 0.48, 0.52, 0.98), size)
    alpha12 = np.radians(_union(rng, (5.0, 178.0, 185.0, 355.0), size))
    q = rng.normal(0.0, c.point_std, (size, 3))
    q[:, 0] -= 0.5 * _BENNETT.unit_length(np.stack([a12, alpha12], -1))  # about link 23's midpoint
    log_s = rng.uniform(math.log(c.scale_range[0]), math.log(c.scale_range[1]), size)
    quat = rng.normal(size=(size, 4))
    t = rng.normal(0.0, c.translation_std, (size, 3)) * np.exp(log_s)[:, None]
    if c.arc_deg is None:
        theta = np.sort(rng.uniform(0.0, _TWO_PI, (size, n)), axis=1)
    else:
        span = np.radians(rng.uniform(c.arc_deg[0], c.arc_deg[1], size))
        start = rng.uniform(0.0, _TWO_PI, size)
        theta = np.mod(start[:, None] + span[:, None] * np.sort(rng.uniform(0.0, 1.0, (size, n)), axis=1), _TWO_PI)
    if c.widened:  # after every usual draw of the block: the default stream stays draw for draw
        a12, alpha12, q, theta = _widen(rng, c, a12, alpha12, q, theta)
    ok1 = K.alpha23(a12, alpha12)[1]
    counts = {"drawn": size, "gate1_rejected_no_real_alpha23": int(np.sum(~ok1))}
    rotvec = P.quaternion_rotation_vector(quat)
    x = np.column_stack([a12, alpha12, log_s, q, rotvec, t])[ok1]
    theta = theta[ok1]
    circ = circularity(x)
    ok2 = circ > c.circle_tol
    counts["near_circular"] = int(np.sum(~ok2))
    x, theta = x[ok2], theta[ok2]
    w = trace_designs(x, theta)
    rho = P.waypoint_radius(w)
    pair = np.sum((w[:, :, None] - w[:, None]) ** 2, -1)
    sep = np.sqrt(np.min(np.where(np.eye(n, dtype=bool), np.inf, pair), axis=(1, 2)))
    ok3 = sep >= c.min_separation * rho
    counts["waypoints_too_close"] = int(np.sum(~ok3))
    x, theta, w = x[ok3], theta[ok3], w[ok3]
    if c.exact_tol is not None:
        with np.errstate(all="ignore"):
            truth = P.fit(x, w).fit
        ok4 = truth <= c.exact_tol  # nan (a scorer failure) is rejected too
        counts["truth_not_exact"] = int(np.sum(~ok4))
        x, theta, w = x[ok4], theta[ok4], w[ok4]
    return x, theta, w, counts


def _widen(rng, c: ProblemConfig, a12, alpha12, q, theta):
    """The hard modes of the wider generator (module docstring) applied to one block's draws, in place of
    the usual values where a design or set takes one; new arrays (a12, alpha12, q, theta)."""
    size, n = theta.shape
    a12, alpha12, theta = a12.copy(), alpha12.copy(), theta.copy()
    off = q - np.stack([-0.5 * _BENNETT.unit_length(np.stack([a12, alpha12], -1)), 0 * a12, 0 * a12], -1)
    # every mode's flags and values are drawn for the whole block, used or not: a fixed number of draws
    far, fold, small, arc = (rng.uniform(size=size) < s for s in (c.far_point_share, c.fold_share,
                                                                 c.small_link_share, c.short_arc_share))  # fmt: skip
    bunch = (rng.uniform(size=size) < c.bunched_share) & ~arc
    direction = rng.normal(size=(size, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    radius = np.exp(rng.uniform(*np.log(c.far_point_range), size))
    off = np.where(far[:, None], direction * radius[:, None], off)
    sign = np.where(rng.uniform(size=size) < 0.5, -1.0, 1.0)
    fold_a12 = rng.uniform(0.5, 0.98, size)
    fold_alpha = sign * math.pi / 2 + np.radians(rng.uniform(-c.fold_deg, c.fold_deg, size))
    a12 = np.where(fold, fold_a12, a12)
    alpha12 = np.where(fold, fold_alpha, alpha12)
    tiny = np.exp(rng.uniform(*np.log(c.small_link_range), size))
    small_a12 = small & (rng.uniform(size=size) < 0.5)  # else a23 is the small one
    alpha23 = sign * np.radians(rng.uniform(5.0, 89.0, size))
    twin = rng.uniform(size=size) < 0.5
    principal = np.arcsin(tiny / (1.0 - tiny) * np.sin(alpha23))  # sin alpha12 = (a12 / a23) sin alpha23
    a12 = np.where(small, np.where(small_a12, tiny, 1.0 - tiny), a12)
    alpha12 = np.where(small_a12, np.where(twin, math.pi - principal, principal), alpha12)
    span = np.radians(rng.uniform(*c.short_arc_deg, size))
    start = rng.uniform(0.0, _TWO_PI, size)
    arc_theta = start[:, None] + span[:, None] * np.sort(rng.uniform(0.0, 1.0, (size, n)), axis=1)
    inside = np.arange(n)[None] < rng.integers((n + 1) // 2, n, size)[:, None]  # ceil(n/2) .. n - 1 points
    centre = rng.uniform(0.0, _TWO_PI, size)
    near = centre[:, None] + np.radians(c.bunch_deg) * (rng.uniform(size=(size, n)) - 0.5)
    bunch_theta = np.sort(np.where(inside, near, rng.uniform(0.0, _TWO_PI, (size, n))) % _TWO_PI, axis=1)
    theta = np.where(arc[:, None], np.mod(arc_theta, _TWO_PI), theta)
    theta = np.where(bunch[:, None], bunch_theta, theta)
    alpha12 = np.mod(alpha12, _TWO_PI)
    centred = np.stack([-0.5 * _BENNETT.unit_length(np.stack([a12, alpha12], -1)), 0 * a12, 0 * a12], -1)
    return a12, alpha12, centred + off, theta


def trace_designs(x: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """World positions (M, N, 3) of flat designs x (M, 12) at theta (M, N), through Design's formulas."""
    p = P.base_positions(x, theta)
    rot = P.rotation_matrix(x[:, 6:9])
    return np.exp(x[:, 2])[:, None, None] * np.einsum("bij,bnj->bni", rot, p) + x[:, None, 9:12]


def circularity(x: np.ndarray, n_samples: int = 64) -> np.ndarray:
    """RMS distance of each base-frame curve (64 samples) from its best circle, over that circle's radius.

    The plane from the scatter matrix (smallest eigenvector), then an algebraic (Kasa) circle fit in
    it; out-of-plane offsets count in the residual. 0 for the exact circles of q on a joint axis.
    """
    theta = _TWO_PI * np.arange(n_samples) / n_samples
    th = np.broadcast_to(theta, (len(x), n_samples))
    # the curve in the base frame (scale 1, no rotation, no shift): _trace of the unposed design, whose
    # pose is exactly the identity, is bit for bit these points
    p = P.base_positions(x, th)
    p = p - p.mean(axis=1, keepdims=True)
    # batched matmuls in place of einsum (the same sums; only the gate's decision uses them)
    _, vecs = np.linalg.eigh(np.matmul(p.transpose(0, 2, 1), p))
    uv = np.matmul(p, vecs[:, :, 1:])  # in-plane coordinates
    h = np.matmul(p, vecs[:, :, :1])[..., 0]  # out of plane
    a = np.concatenate([uv, np.ones_like(uv[..., :1])], axis=-1)
    rhs = np.sum(uv * uv, -1)
    sol = np.linalg.solve(np.matmul(a.transpose(0, 2, 1), a), np.matmul(a.transpose(0, 2, 1), rhs[..., None]))[..., 0]
    center = 0.5 * sol[:, :2]
    radius = np.sqrt(np.maximum(sol[:, 2] + np.sum(center**2, -1), 1e-300))
    r_in = np.linalg.norm(uv - center[:, None], axis=-1)
    res = np.sqrt(np.mean((r_in - radius[:, None]) ** 2 + h**2, axis=1))
    return res / radius


# -- files -----------------------------------------------------------------------------------------


def save(probs: Problems, path):
    """Write one ``.npz`` atomically; the same config gives the same bytes."""
    meta = dict(probs.meta, content_hash=probs.content_hash)
    return D.write_archive(path, {k: getattr(probs, k) for k in _ARRAYS}, meta)


def load(path) -> Problems:
    """Read a problem set; a missing array, another format or a content-hash mismatch is a ``ValueError``."""
    arrays, meta = D.read_archive(path, _ARRAYS)
    if meta.get("format_version") != FORMAT_VERSION or meta.get("task") != "path":
        raise ValueError(
            f"{path} is not a path problem set of format {FORMAT_VERSION} (format {meta.get('format_version')!r}, "
            f"task {meta.get('task')!r}): regenerate it with `ocon data generate --task path`"
        )
    for key in ("config", "gates", "content_hash"):
        if key not in meta:
            raise ValueError(f"{path} metadata lacks {key!r}")
    ProblemConfig.from_dict(meta["config"])
    probs = Problems(**arrays, meta=meta)
    if probs.content_hash != meta["content_hash"]:
        raise ValueError(f"{path} failed its content-hash check: the file is corrupted or was edited")
    return probs


def problem_set(split: str = "val", **overrides) -> Problems:
    """A fixed set of :data:`SETS`: the shipped file; a variant by overrides is generated and cached on
    first use."""
    if split not in SETS:
        raise ValueError(f"split must be one of {sorted(SETS)}, got {split!r}")
    config = dataclasses.replace(SETS[split], **overrides)
    stored = shipped(config)
    if stored is not None:
        return stored
    path = D.cache_dir() / f"path-{split}-v{FORMAT_VERSION}-{config.key()}.npz"
    if path.is_file():
        try:
            return load(path)
        except ValueError:
            pass  # stale or corrupted cache: regenerate
    probs = generate(config)
    try:
        save(probs, path)
    except OSError:
        pass
    return probs


# -- shipped sets ----------------------------------------------------------------------------------

_ZIP_STAMP = (1980, 1, 1, 0, 0, 0)


def shipped(config: ProblemConfig, directory=None) -> Problems | None:
    """The shipped set generated from ``config`` (:data:`SHIPPED`), read from its file after a sha256
    check of the stored bytes; ``None`` when no shipped set has this config. A shipped file that is
    missing or fails its check is a ``ValueError`` (never silently regenerated)."""
    directory = Path(directory) if directory is not None else DATA_DIR
    want = config_json(config)
    for name, entry in read_manifest(directory).items():
        if entry.get("config") == want:
            return problems_from_file(directory / name, entry["sha256"])
    return None


def config_json(config: ProblemConfig) -> dict:
    """``config.to_dict()`` as a manifest stores it (JSON: tuples become lists), for comparing with one."""
    return json.loads(json.dumps(config.to_dict()))


def problems_from_file(path, sha256: str) -> Problems:
    """A :class:`Problems` from a shipped file (:func:`write_problems_file`) whose bytes hash to ``sha256``;
    ``meta`` gains ``file`` and ``sha256`` (the stored bytes' hash: what a card or a result records)."""
    arrays, meta = read_shipped_file(path, sha256, ("x", "theta", "waypoints"), optional=("clean",))
    if meta.get("format_version") != FORMAT_VERSION or meta.get("task") != "path":
        raise ValueError(f"{path} is not a shipped path problem set of format {FORMAT_VERSION}")
    ProblemConfig.from_dict(meta["config"])
    if "clean" not in arrays:  # noise-free: stored once (module docstring)
        arrays["clean"] = arrays["waypoints"].copy()
    meta = dict(meta, file=Path(path).name, sha256=sha256)
    return Problems(**arrays, meta=meta)


def write_problems_file(probs: Problems, path, **extra_meta) -> str:
    """Write ``probs`` as a shipped file (``clean`` only where it differs from ``waypoints``); its sha256."""
    arrays = {"x": probs.x, "theta": probs.theta, "waypoints": probs.waypoints}
    if not np.array_equal(probs.clean, probs.waypoints):
        arrays["clean"] = probs.clean
    meta = {k: v for k, v in probs.meta.items() if k in ("format_version", "task", "config", "gates")}
    return write_shipped_file(path, arrays, dict(meta, **extra_meta))


def write_shipped_file(path, arrays: dict, meta: dict) -> str:
    """Arrays + ``meta.json`` as one compressed ``.npz`` (fixed timestamps: the same content gives the same
    bytes), written atomically; returns the sha256 of the bytes written."""
    from .files import write_bytes_atomic

    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for name, arr in arrays.items():
            npy = io.BytesIO()
            np.lib.format.write_array(npy, np.ascontiguousarray(arr), allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_STAMP)
            zf.writestr(info, npy.getvalue(), compress_type=zipfile.ZIP_DEFLATED, compresslevel=9)
        info = zipfile.ZipInfo("meta.json", date_time=_ZIP_STAMP)
        text = json.dumps(meta, sort_keys=True, indent=1)
        zf.writestr(info, text, compress_type=zipfile.ZIP_DEFLATED, compresslevel=9)
    data = buf.getvalue()
    write_bytes_atomic(path, data)
    return hashlib.sha256(data).hexdigest()


def read_shipped_file(path, sha256: str, names, optional=()) -> tuple[dict, dict]:
    """(arrays, meta) of a :func:`write_shipped_file` file, parsed from the very bytes whose sha256 must be
    ``sha256`` (a ``ValueError`` otherwise, or when it is missing or lacks one of ``names``)."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"shipped data file {path} is missing (a broken checkout or install?)")
    data = path.read_bytes()
    digest = hashlib.sha256(data).hexdigest()
    if digest != sha256:
        raise ValueError(
            f"{path} failed its sha256 check (file {digest[:16]}, manifest {sha256[:16]}): corrupted or replaced"
        )
    with zipfile.ZipFile(io.BytesIO(data)) as zf:
        present = set(zf.namelist())
        missing = [n for n in (*[f"{a}.npy" for a in names], "meta.json") if n not in present]
        if missing:
            raise ValueError(f"{path} lacks {missing}")
        meta = json.loads(zf.read("meta.json"))
        arrays = {
            a: np.lib.format.read_array(io.BytesIO(zf.read(f"{a}.npy")), allow_pickle=False)
            for a in (*names, *optional)
            if f"{a}.npy" in present
        }
    return arrays, meta


def read_manifest(directory) -> dict:
    """``{file name: entry}`` of a data folder's manifest (entries hold ``sha256``, ``config``, ...); empty
    when the folder has none."""
    path = Path(directory) / MANIFEST
    if not path.is_file():
        return {}
    return json.loads(path.read_text())["files"]


def write_manifest(directory, files: dict, note: str) -> Path:
    """Write a data folder's manifest: ``files`` (name -> entry with ``sha256``), a note, and the machine
    that wrote the files (their last bits are that machine's, module docstring)."""
    import platform

    from .files import write_bytes_atomic

    doc = {
        "note": note,
        "written_on": {"cpu": _cpu_name() or platform.processor(), "numpy": np.__version__},
        "files": files,
    }
    return write_bytes_atomic(Path(directory) / MANIFEST, (json.dumps(doc, indent=1, sort_keys=True) + "\n").encode())


def write_shipped(directory=None) -> dict:
    """(Re)write every set of :data:`SHIPPED` from :func:`generate` and the manifest; ``{file: sha256}``.

    Only for a deliberate change of the shipped sets: their sha256 is recorded by the path prior's card
    and by committed results."""
    directory = Path(directory) if directory is not None else DATA_DIR
    files = {}
    for stem, config in SHIPPED.items():
        name = f"{stem}.npz"
        digest = write_problems_file(generate(config), directory / name)
        files[name] = {"sha256": digest, "config": config_json(config), "bytes": (directory / name).stat().st_size}
    write_manifest(directory, files, "path problem sets: ocon_env.path_data.SHIPPED, written by write_shipped()")
    return {k: v["sha256"] for k, v in files.items()}


def _cpu_name() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return ""
