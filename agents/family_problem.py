"""The paper's task for any family: validated waypoint problems whose proposals are raw shapes x (B, k).

``synthesize(targets, method=..., mechanism=NAME)`` with a family other than Bennett builds a
:class:`ShapeProblem`: the waypoints are validated by the same rules as Bennett's (``agents.problem
.make_problem``), and every proposal is scored by the one protocol every family shares,
:class:`ocon_env.protocol.Protocol` (the family's tracked point at the waypoints' input angles, in the
dataset's normalized units). Bennett keeps its own :class:`agents.problem.Problem` and closed-form scorer.

A continuation family (Bricard 6R, ``Mechanism.cycles``) scores a shape whose input rocks as infeasible
(:func:`drivable`): the protocol drives its input through a full revolution.

Only the fixed phase is served (the waypoints' input angles known, by default the paper's): a family's
free-phase task needs each candidate's own input angle per waypoint, which only Bennett has in closed form.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from ocon_env import mechanisms
from ocon_env.family_path import drivable as env_drivable  # not family_env: it imports gymnasium
from ocon_env.protocol import INFEASIBLE_FIT, Protocol

from .problem import make_problem


@functools.lru_cache(maxsize=16)
def default_c99(mechanism: str) -> float:
    """The stage-2 divisor of the family's default dataset (``ocon_env.family_data.default(name).c99``), read
    once per process: loading and hash-checking the dataset takes about 1.5 s, far more than a solve."""
    from ocon_env import family_data

    return float(family_data.default(mechanism).c99)


@functools.lru_cache(maxsize=16)
def protocol_for(mechanism: str, c99: float) -> Protocol:
    """One :class:`Protocol` per (family, frame), kept: its anchor shape is drawn once, not per call."""
    return Protocol(mechanism, c99)


def continuation_family(m) -> bool:
    """Whether the family's motion is traced by continuation (``Mechanism.cycles``: Bricard), not in closed form."""
    return callable(getattr(m, "cycles", None))


def drivable(m, x: np.ndarray) -> np.ndarray:
    """Mask (...) of shapes x (..., k) the protocol can score (``ocon_env.family_path.drivable``, batched):
    feasible and, for a continuation family, an input that turns through a full revolution (a rocking input
    has no configuration at some angles; the dataset's protocol drives one revolution). ``feasible`` runs
    on the whole batch first: it traces the uncached shapes together (16 ms a shape in a batch of 20,
    125 ms alone), so the per-shape test reads cached cycles."""
    flat = np.asarray(x, dtype=np.float64).reshape(-1, m.shape_space.size)
    ok = m.feasible(flat)
    if continuation_family(m) and ok.any():
        ok[ok] = [env_drivable(m, row) for row in flat[ok]]
    return ok.reshape(np.shape(x)[:-1])


@dataclass
class ShapeProblem:
    """B waypoint problems of one family (a single problem has B = 1, ``batched=False``).

    Attributes:
        protocol: the family and the frame (``Protocol(mechanism, c99)``), the one scorer.
        positions: (B, N, 3) target positions (normalized units).
        velocity: (B, N, 3) target velocities or None; features: (B, N, k) the waypoints as given.
        theta: (B, N) input angles of the waypoints (the family's input joint).
        batched: whether the caller passed a batch.
    """

    protocol: Protocol
    positions: np.ndarray
    velocity: np.ndarray | None
    features: np.ndarray
    theta: np.ndarray
    batched: bool

    @property
    def mechanism(self) -> mechanisms.Mechanism:
        return self.protocol.mechanism

    @property
    def c99(self) -> float:
        return self.protocol.c99

    @property
    def size(self) -> int:
        return int(self.positions.shape[0])

    @property
    def n_waypoints(self) -> int:
        return int(self.positions.shape[1])

    @property
    def k(self) -> int:
        """Shape parameters per proposal."""
        return self.mechanism.shape_space.size

    def take(self, idx) -> ShapeProblem:
        """The sub-problem(s) at index/indices ``idx`` (always a batch)."""
        idx = np.atleast_1d(np.asarray(idx))
        vel = None if self.velocity is None else self.velocity[idx]
        return ShapeProblem(self.protocol, self.positions[idx], vel, self.features[idx], self.theta[idx], True)

    def fit(self, x) -> tuple[np.ndarray, np.ndarray]:
        """Waypoint fit and feasibility (B,) or (B, S) of raw shapes x (B, k) or (B, S, k), by the shared
        protocol; infeasible proposals (for a continuation family also those whose input rocks:
        :func:`drivable`) score ``INFEASIBLE_FIT``."""
        x = np.asarray(x, dtype=np.float64)
        extra = x.ndim - 2
        pos = self.positions.reshape(self.positions.shape[:1] + (1,) * extra + self.positions.shape[1:])
        th = self.theta.reshape(self.theta.shape[:1] + (1,) * extra + self.theta.shape[1:])
        if not continuation_family(self.mechanism):
            return self.protocol.waypoint_fit(x, pos, th)
        x = self.mechanism.check_shape(x)
        ok = drivable(self.mechanism, x)
        fit = np.full(x.shape[:-1], INFEASIBLE_FIT)
        if ok.any():
            pos = np.broadcast_to(pos, x.shape[:-1] + pos.shape[-2:])
            th = np.broadcast_to(th, x.shape[:-1] + th.shape[-1:])
            fit[ok] = self.protocol.waypoint_fit(x[ok], pos[ok], th[ok])[0]
        return fit, ok


def make_shape_problem(waypoints, mechanism, *, c99=None, phase: str = "fixed", theta=None) -> ShapeProblem:
    """Validate ``waypoints`` (N, k) or (B, N, k), k in {3, 6, 7}, for family ``mechanism``; ``ValueError`` on
    anything wrong (Bennett's rules, plus: the fixed phase only)."""
    m = mechanisms.get(mechanism)
    if phase != "fixed":
        raise ValueError(
            f"mechanism {m.name!r} serves phase='fixed' only (a free phase needs each candidate's own input "
            f"angles, in closed form for Bennett alone), got phase={phase!r}"
        )
    p = make_problem(waypoints, c99=default_c99(m.name) if c99 is None else c99, phase="fixed", theta=theta)
    return ShapeProblem(protocol_for(m.name, p.c99), p.positions, p.velocity, p.features, p.theta, p.batched)


def as_shapes(x0, problem: ShapeProblem, name: str = "x0") -> np.ndarray | None:
    """A starting shape (k,) or (B, k) (raw, the family's shape space) -> (B, k), or None; feasible or
    ``ValueError``."""
    if x0 is None:
        return None
    m, B, k = problem.mechanism, problem.size, problem.k
    try:
        x = np.asarray(x0, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be numeric, a {m.name} shape {m.shape_space.names}") from None
    if x.shape == (k,):
        x = np.broadcast_to(x, (B, k)).copy()
    if x.shape != (B, k) or not np.all(np.isfinite(x)):
        raise ValueError(f"{name} must be finite with shape ({k},) or ({B}, {k}) {m.shape_space.names}, got {x.shape}")
    bad = ~m.feasible(x)
    if bad.any():
        raise ValueError(f"{name}: {int(bad.sum())} of {B} starting shapes are infeasible {m.name} shapes")
    return x


__all__ = ["ShapeProblem", "as_shapes", "continuation_family", "default_c99", "drivable", "make_shape_problem"]
