"""A second, separate family of path problems: designs drawn in world geometry, phases by arc length.

The held-out evaluation ``path-wide`` (``benchmarks.suite.path``, issue 23) is drawn from here; nothing
trains on it and the atlas is not built from it (both use :mod:`ocon_env.path_data`). It samples the
design space another way than :mod:`ocon_env.path_data` at every step (:class:`WideConfig` holds every
number; defaults in brackets):

* **links in the designer's units**: the two link lengths L12, L23 each log-uniform in ``link_range``
  [(0.1, 10)], times a unit log-uniform in ``unit_range`` [(1e-2, 1e2)]; scale s = L12 + L23 and
  a12 = L12 / s (so a12 / a23 is log-uniform over four decades, where path_data draws a12 uniform);
* **the ground twist first**: |alpha23| ~ U[``twist_deg``] [(10, 85)] degrees with a random sign, and
  alpha12 from the Bennett ratio, sin alpha12 = (a12 / a23) sin alpha23, on a random twin branch (a
  ratio above 1 is a Gate-1 reject); path_data draws alpha12 uniform and derives alpha23;
* **the point on the coupler body**: q = J2 + u (J3 - J2) + v z2 + w z3 in the coupler frame (J3 the
  origin, J2 = (-a23, 0, 0), z3 and z2 the joint axes' directions), u ~ U[``along``] [(-0.5, 1.5)]
  (beyond either joint), v, w ~ U[-``offset``, ``offset``] [1] (normalized units); path_data draws a
  Gaussian about the link's midpoint. A point fixed on a link next to the ground (12 or 34) is not a
  candidate: it circles a fixed axis, so its path is a circle (the degenerate case the gates reject)
  and mostly not one a coupler point traces;
* **the pose of a mounted linkage**: joint axis 1 within ``tilt_deg`` [20] degrees of the world's
  vertical on ``mounted_share`` [0.5] of the designs, uniform on the sphere on the rest, a uniform
  turn about it; the curve's centroid uniform in a cube of half-side ``centre_box`` [3] x s;
* **phases by arc length**: waypoints at arc-length positions of the curve (4,096 samples of theta1, chord
  lengths), over the whole closed curve or (``portion_share`` [0.5]) over one contiguous portion of
  ``portion`` [(0.25, 0.9)] of its length; ``spread_share`` [0.5] of the sets are spread evenly (equal
  arc-length steps, each jittered by up to 0.3 of a step), the others independent and uniform; their
  theta1 is the interpolated inverse of the arc-length table and the waypoints are the curve at that
  theta1 (exact, whatever the interpolation). path_data draws theta1 itself uniform.

Gates, with the counts they reject in ``meta["gates"]``: ``gate1_rejected_no_real_alpha23``,
``near_circular`` and ``waypoints_too_close`` as in :mod:`ocon_env.path_data` (same tolerances), and
``truth_not_exact``: the true design's fit through the shared scorer (:func:`ocon_env.path.fit`) above
``exact_tol`` [1e-12]. Every problem kept is exactly solvable by the scorer's own measure. The result is a
:class:`ocon_env.path_data.Problems` (noise-free: ``clean`` is ``waypoints``) whose ``meta["config"]`` is
this module's config (``meta["generator"]`` names the module).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import path as P
from . import path_data as PD
from .config_io import DictConfig

GENERATOR = "ocon_env.path_wide"
"""``meta["generator"]`` of the sets drawn here."""
DENSE = 4096
"""theta1 samples of the arc-length table (chord lengths: the table's own error does not reach the points)."""
_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class WideConfig(DictConfig):
    """Everything that determines a path-wide set's bytes (module docstring: the distribution)."""

    KIND = "path-wide config"

    n_problems: int = 100
    """Problems in the set."""
    n_waypoints: int = 6
    """Waypoints per problem."""
    seed: int = 0
    """Seed of the generator."""
    link_range: tuple[float, float] = (0.1, 10.0)
    """L12 and L23, each log-uniform in this range (times the unit)."""
    unit_range: tuple[float, float] = (1e-2, 1e2)
    """The designer's unit, log-uniform in this range."""
    twist_deg: tuple[float, float] = (10.0, 85.0)
    """|alpha23| (the ground link's twist) ~ U[lo, hi] degrees, random sign."""
    along: tuple[float, float] = (-0.5, 1.5)
    """u: the point's position along the coupler link, 0 at joint 2, 1 at joint 3."""
    offset: float = 1.0
    """v, w ~ U[-offset, offset]: the point's offsets along the joint-2 and joint-3 axes (normalized units)."""
    mounted_share: float = 0.5
    """Share of designs whose joint axis 1 is near the world's vertical."""
    tilt_deg: float = 20.0
    """Mounted designs: the largest angle of axis 1 from the vertical."""
    centre_box: float = 3.0
    """The curve's centroid ~ U[-centre_box, centre_box]^3 x scale."""
    portion_share: float = 0.5
    """Share of sets on one contiguous portion of the curve (the rest: the whole closed curve)."""
    portion: tuple[float, float] = (0.25, 0.9)
    """Portion sets: the portion's share of the curve's length, uniform in this range."""
    spread_share: float = 0.5
    """Share of sets spread evenly along their portion (the rest: independent uniform positions)."""
    circle_tol: float = 1e-2
    """near_circular gate (as ocon_env.path_data)."""
    min_separation: float = 1e-2
    """waypoints_too_close gate (as ocon_env.path_data)."""
    exact_tol: float = 1e-12
    """truth_not_exact gate: the true design's fit must be at most this."""

    def __post_init__(self):
        if self.n_problems < 1 or self.n_waypoints < 3:
            raise ValueError(f"n_problems must be >= 1 and n_waypoints >= 3, got {self.n_problems}, {self.n_waypoints}")
        for name, top in (("link_range", math.inf), ("unit_range", math.inf), ("twist_deg", 90.0)):
            lo, hi = getattr(self, name)
            if not 0.0 < lo <= hi <= top:
                raise ValueError(f"{name} must satisfy 0 < lo <= hi <= {top:g}, got {getattr(self, name)}")
        lo, hi = self.portion
        if not 0.0 < lo <= hi <= 1.0:
            raise ValueError(f"portion must satisfy 0 < lo <= hi <= 1, got {self.portion}")
        if not self.along[0] <= self.along[1]:
            raise ValueError(f"along must satisfy lo <= hi, got {self.along}")
        for name in ("mounted_share", "portion_share", "spread_share"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be a share in [0, 1], got {getattr(self, name)}")
        for name in ("offset", "tilt_deg", "centre_box", "circle_tol", "min_separation", "exact_tol"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} must be a finite number >= 0, got {v}")


SETS = {n: WideConfig(n_problems=100, n_waypoints=n, seed=23_000 + n) for n in (6, 8, 12)}
"""The stored path-wide sets (``benchmarks/suite/path/data/``), by waypoint count."""


def generate(config: WideConfig | None = None, **overrides) -> PD.Problems:
    """Draw ``config.n_problems`` problems (module docstring)."""
    config = WideConfig(**{**(config or WideConfig()).to_dict(), **overrides})
    rng = np.random.default_rng(config.seed)
    gates = {"drawn": 0, "gate1_rejected_no_real_alpha23": 0, "near_circular": 0, "waypoints_too_close": 0}
    gates["truth_not_exact"] = 0
    xs, thetas, ws = [], [], []
    have, m = 0, config.n_problems
    while have < m:
        if gates["drawn"] > 1000 * m + 10_000:
            raise ValueError(f"the gates reject nearly everything ({gates}): loosen the config")
        x, th, w, counts = _draw_block(rng, max(16, 2 * (m - have)), config)
        for k, v in counts.items():
            gates[k] += v
        take = min(len(x), m - have)
        xs.append(x[:take])
        thetas.append(th[:take])
        ws.append(w[:take])
        have += take
    gates["kept"] = m
    x, theta, w = np.concatenate(xs), np.concatenate(thetas), np.concatenate(ws)
    meta = {
        "format_version": PD.FORMAT_VERSION,
        "task": "path",
        "generator": GENERATOR,
        "config": config.to_dict(),
        "gates": gates,
    }
    return PD.Problems(x=x, theta=theta, waypoints=w, clean=w.copy(), meta=meta)


def _rotation_to(axis: np.ndarray) -> np.ndarray:
    """Rotations (M, 3, 3) taking the z axis to the unit vectors ``axis`` (M, 3) (Rodrigues about z x axis)."""
    z = np.array([0.0, 0.0, 1.0])
    k = np.cross(z, axis)
    s = np.linalg.norm(k, axis=1)
    c = axis[:, 2]
    angle = np.arctan2(s, c)
    unit = np.where(s[:, None] > 1e-12, k / np.maximum(s, 1e-300)[:, None], [1.0, 0.0, 0.0])
    return P.rotation_matrix(unit * angle[:, None])


def _draw_block(rng, size: int, c: WideConfig):
    """One block of candidates through the gates, in a fixed order of draws (reproducible)."""
    n = c.n_waypoints
    unit = np.exp(rng.uniform(*np.log(c.unit_range), size))
    l12, l23 = (np.exp(rng.uniform(*np.log(c.link_range), size)) * unit for _ in range(2))
    sign = np.where(rng.uniform(size=size) < 0.5, -1.0, 1.0)
    alpha23 = sign * np.radians(rng.uniform(*c.twist_deg, size))
    twin = rng.uniform(size=size) < 0.5
    u = rng.uniform(*c.along, size)
    vw = rng.uniform(-c.offset, c.offset, (size, 2))
    mounted = rng.uniform(size=size) < c.mounted_share
    tilt = np.radians(c.tilt_deg) * np.sqrt(rng.uniform(size=size))  # uniform over the spherical cap (small)
    azimuth = rng.uniform(0.0, _TWO_PI, size)
    anywhere = rng.normal(size=(size, 3))
    yaw = rng.uniform(0.0, _TWO_PI, size)
    centre = rng.uniform(-c.centre_box, c.centre_box, (size, 3))
    on_portion = rng.uniform(size=size) < c.portion_share
    share = rng.uniform(*c.portion, size)
    start = rng.uniform(size=size)
    spread = rng.uniform(size=size) < c.spread_share
    jitter = rng.uniform(-0.3, 0.3, (size, n))
    uniform = np.sort(rng.uniform(size=(size, n)), axis=1)

    scale = l12 + l23
    a12, a23 = l12 / scale, l23 / scale
    ratio = a12 / a23 * np.sin(alpha23)  # sin alpha12 (the Bennett ratio)
    ok1 = np.abs(ratio) <= 1.0
    principal = np.arcsin(np.clip(ratio, -1.0, 1.0))
    alpha12 = np.mod(np.where(twin, math.pi - principal, principal), _TWO_PI)
    # the point in the coupler frame: joint 3 at the origin, joint 2 at (-a23, 0, 0), z3 = (0, 0, 1), and
    # z2 = Rx(alpha23)^T z = (0, sin alpha23, cos alpha23) (the coupler frame is frame 1 Rz Tx(a23) Rx(alpha23))
    q = np.stack([-(1.0 - u) * a23, vw[:, 0] * np.sin(alpha23), vw[:, 0] * np.cos(alpha23) + vw[:, 1]], -1)
    axis = np.where(
        mounted[:, None],
        np.stack([np.sin(tilt) * np.cos(azimuth), np.sin(tilt) * np.sin(azimuth), np.cos(tilt)], -1),
        anywhere / np.linalg.norm(anywhere, axis=1, keepdims=True),
    )
    rot = _rotation_to(axis) @ P.rotation_matrix(np.stack([0 * yaw, 0 * yaw, yaw], -1))
    x = np.zeros((size, 12))
    x[:, 0], x[:, 1], x[:, 2], x[:, 3:6], x[:, 6:9] = a12, alpha12, np.log(scale), q, P.rotation_vector(rot)
    counts = {"drawn": size, "gate1_rejected_no_real_alpha23": int(np.sum(~ok1))}
    keep = ok1 & (a12 > 0.0) & (a12 < 1.0)
    circ = np.zeros(size)
    circ[keep] = PD.circularity(x[keep])
    ok2 = circ > c.circle_tol
    counts["near_circular"] = int(np.sum(keep & ~ok2))
    keep &= ok2
    x, centre, scale, rot = x[keep], centre[keep], scale[keep], rot[keep]
    theta = _arc_length_phases(x, on_portion[keep], share[keep], start[keep], spread[keep], jitter[keep],
                               uniform[keep])  # fmt: skip
    # the curve's centroid (the dense table's mean) at centre x scale: t = centre s - s R mean(p)
    dense = P.base_positions(x, np.broadcast_to(_TWO_PI * np.arange(DENSE) / DENSE, (len(x), DENSE)))
    x[:, 9:12] = scale[:, None] * (centre - np.einsum("mij,mj->mi", rot, dense.mean(axis=1)))
    w = PD.trace_designs(x, theta)
    rho = P.waypoint_radius(w)
    pair = np.sum((w[:, :, None] - w[:, None]) ** 2, -1)
    sep = np.sqrt(np.min(np.where(np.eye(n, dtype=bool), np.inf, pair), axis=(1, 2)))
    ok3 = sep >= c.min_separation * rho
    counts["waypoints_too_close"] = int(np.sum(~ok3))
    x, theta, w = x[ok3], theta[ok3], w[ok3]
    with np.errstate(all="ignore"):
        truth = P.fit(x, w).fit
    ok4 = truth <= c.exact_tol  # nan (a scorer failure) is rejected too
    counts["truth_not_exact"] = int(np.sum(~ok4))
    return x[ok4], theta[ok4], w[ok4], counts


def _arc_length_phases(x, on_portion, share, start, spread, jitter, uniform) -> np.ndarray:
    """theta1 (M, N) of waypoints at arc-length positions (module docstring), in the order along the curve."""
    m, n = uniform.shape
    theta = _TWO_PI * np.arange(DENSE + 1) / DENSE
    pts = P.base_positions(x, np.broadcast_to(theta, (m, DENSE + 1)))
    cum = np.concatenate([np.zeros((m, 1)), np.cumsum(np.linalg.norm(np.diff(pts, axis=1), axis=-1), axis=1)], 1)
    length = cum[:, -1]
    frac = np.where(on_portion, share, 1.0)
    # positions in [0, 1) of the portion: evenly spread (a closed curve: n steps round; a portion: n - 1
    # steps from end to end) or the sorted uniform draws
    steps = np.where(on_portion, n - 1, n)[:, None]
    even = np.clip((np.arange(n)[None] + jitter * (steps > 0)) / steps, 0.0, 1.0)
    where = np.where(spread[:, None], even, uniform)
    s = np.mod(start[:, None] + frac[:, None] * where, 1.0) * length[:, None]
    return np.stack([np.interp(si, ci, theta) for si, ci in zip(s, cum, strict=True)]) % _TWO_PI
