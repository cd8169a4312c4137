"""Validated synthesis problems: waypoints, frame, phase and starting points, in normalized units.

``make_problem(waypoints, ...)`` checks what ``synthesize()`` was given and returns a :class:`Problem`, the
first argument of every solver (``agents.Problem``): ``solve(problem, *, rng, budget, x0, **options)
-> agents.SolverOutput``.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from ocon_env import features as F
from ocon_env import mechanisms, scoring
from ocon_env.mechanisms import bennett_protocol as _protocol

# The search box in raw units (a12 + a23 = 1): the paper's domain, both intervals joined (the Bennett member's).
A12_BOUNDS = _protocol.A12_BOUNDS
ALPHA12_BOUNDS = _protocol.ALPHA12_BOUNDS
TWO_PI = 2.0 * np.pi
_SPACE = mechanisms.get("bennett").shape_space
_A12_RANGE = (_SPACE.low[0], _SPACE.high[0])
"""Raw a12's open range, the mechanism's shape space (0, 1) (a12 + a23 = 1)."""
MAX_COORD = 1e6
"""Largest waypoint coordinate accepted (normalized units; the data reach 1.22): squares stay finite."""


@functools.lru_cache(maxsize=1)
def default_dataset():
    """The default paper dataset (cached on disk by ``ocon_env.dataset``, in memory here)."""
    from ocon_env.dataset import default

    return default()


@functools.lru_cache(maxsize=64)
def _angles(n: int) -> np.ndarray:
    out = F.waypoint_angles(n)
    out.flags.writeable = False
    return out


def default_c99() -> float:
    return float(default_dataset().c99)


@dataclass
class Problem:
    """B waypoint problems of N waypoints each (a single problem has B = 1, ``batched=False``).

    Attributes:
        positions: (B, N, 3) target positions.
        velocity: (B, N, 3) target velocities (central differences, dataset convention) or None.
        features: (B, N, k) the waypoints as given (k = 3, 6 or 7).
        theta: (B, N) driving angles of the waypoints (fixed phase) or None (free phase).
        phase: "fixed" or "free".
        c99: the stage-2 divisor of the frame.
        batched: whether the caller passed a batch.
    """

    positions: np.ndarray
    velocity: np.ndarray | None
    features: np.ndarray
    theta: np.ndarray | None
    phase: str
    c99: float
    batched: bool

    @property
    def size(self) -> int:
        return int(self.positions.shape[0])

    @property
    def n_waypoints(self) -> int:
        return int(self.positions.shape[1])

    def take(self, idx) -> Problem:
        """The sub-problem(s) at index/indices ``idx`` (always a batch)."""
        idx = np.atleast_1d(np.asarray(idx))
        return Problem(
            self.positions[idx],
            None if self.velocity is None else self.velocity[idx],
            self.features[idx],
            None if self.theta is None else self.theta[idx],
            self.phase,
            self.c99,
            True,
        )

    def fit(self, a12n, alpha12) -> tuple[np.ndarray, np.ndarray]:
        """Waypoint fit (B,) or (B, S) of proposals (B,) or (B, S) (the shared scorer)."""
        a12n = np.asarray(a12n, dtype=np.float64)
        extra = a12n.ndim - 1
        pos = self.positions.reshape(self.positions.shape[:1] + (1,) * extra + self.positions.shape[1:])
        if self.phase == "fixed":
            th = self.theta.reshape(self.theta.shape[:1] + (1,) * extra + self.theta.shape[1:])
            return scoring.waypoint_fit(a12n, alpha12, pos, self.c99, theta=th)
        kw = {}
        if self.velocity is not None:
            vel = self.velocity.reshape(pos.shape)
            kw = dict(target_velocity=vel, velocity_weight=0.0)
        return scoring.waypoint_fit(a12n, alpha12, pos, self.c99, phase="free", **kw)


def make_problem(waypoints, *, c99=None, phase: str = "fixed", theta=None) -> Problem:
    """Validate ``waypoints`` (N, k) or (B, N, k), k in {3, 6, 7}; ``ValueError`` on anything wrong."""
    try:
        w = np.asarray(waypoints, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"waypoints must be a numeric array, got {type(waypoints).__name__}: {exc}") from None
    if w.ndim not in (2, 3) or w.shape[-1] not in (3, 6, 7):
        raise ValueError(f"waypoints must have shape (N, 7), (N, 6) or (N, 3) (or a batch (B, N, k)), got {w.shape}")
    batched = w.ndim == 3
    w = w if batched else w[None]
    if w.shape[0] == 0:
        raise ValueError("waypoints: the batch is empty")
    if w.shape[1] < 2:
        raise ValueError(f"at least 2 waypoints are needed, got {w.shape[1]}")
    if not np.all(np.isfinite(w)):
        bad = int(np.sum(~np.isfinite(w).all(axis=(1, 2))))
        raise ValueError(f"waypoints must be finite; {bad} of {w.shape[0]} problems hold NaN or Inf")
    if np.max(np.abs(w)) > MAX_COORD:
        raise ValueError(
            f"waypoints must lie within {MAX_COORD:g} of the origin (normalized units; the data reach 1.22), "
            f"got a coordinate of {np.max(np.abs(w)):.3g}"
        )
    if c99 is None:
        c99 = default_c99()
    try:
        c99 = float(c99)
    except (TypeError, ValueError):
        raise ValueError(f"c99 must be a positive number, got {c99!r}") from None
    if not np.isfinite(c99) or c99 <= 0:
        raise ValueError(f"c99 must be a positive finite number, got {c99!r}")
    if phase not in ("fixed", "free"):
        raise ValueError(f"phase must be 'fixed' or 'free', got {phase!r}")
    n = w.shape[1]
    th = None
    if phase == "fixed":
        if theta is None:
            th = np.broadcast_to(_angles(n), (w.shape[0], n)).copy()
        else:
            try:
                th = np.asarray(theta, dtype=np.float64)
            except (TypeError, ValueError):
                raise ValueError(f"theta must be numeric, got {type(theta).__name__}") from None
            if th.shape not in ((n,), (w.shape[0], n)) or not np.all(np.isfinite(th)):
                raise ValueError(f"theta must be finite with shape ({n},) or ({w.shape[0]}, {n}), got {th.shape}")
            th = np.broadcast_to(th, (w.shape[0], n)).copy()
    elif theta is not None:
        raise ValueError("theta is only meaningful with phase='fixed'")
    vel = w[..., 3:6].copy() if w.shape[-1] >= 6 else None
    return Problem(w[..., :3].copy(), vel, w, th, phase, c99, batched)


def as_x0(x0, size: int) -> np.ndarray | None:
    """Validate a starting point: raw (a12, alpha12) of shape (2,) or (B, 2) -> (B, 2), or None."""
    if x0 is None:
        return None
    try:
        x = np.asarray(x0, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"x0 must be numeric (a12, alpha12), got {type(x0).__name__}") from None
    if x.shape == (2,):
        x = np.broadcast_to(x, (size, 2)).copy()
    if x.shape != (size, 2):
        raise ValueError(f"x0 must have shape (2,) or ({size}, 2) (raw a12, alpha12), got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("x0 must be finite")
    lo, hi = _A12_RANGE
    if np.any((x[:, 0] <= lo) | (x[:, 0] >= hi)):
        raise ValueError(
            f"x0: raw a12 must lie in (0, 1) (a12 + a23 = 1), got range [{x[:, 0].min()}, {x[:, 0].max()}]"
        )
    return x


feasible_projection = _protocol.gate1_projection
"""Raise a12n where Gate 1 fails (the Bennett member's :func:`~ocon_env.mechanisms.bennett_protocol.gate1_projection`)."""


def to_norm(x: np.ndarray, c99: float) -> tuple[np.ndarray, np.ndarray]:
    """Raw (..., 2) (a12, alpha12) -> (a12n, alpha12)."""
    return scoring.a12_to_norm(x[..., 0], c99), x[..., 1]
