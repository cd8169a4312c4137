"""The paper's protocol for any family: the tracked point at the waypoint input angles, in a dataset's units.

The paper's task on Bennett (DESIGN.md section 3) generalizes to every :class:`~ocon_env.mechanisms.Mechanism`:
the family's ``protocol_point`` on its ``coupler_link`` is traced at input angles theta (of its
``input_joint``); positions are divided by the stage-1 unit length (``Mechanism.unit_length``: a23 for
Bennett, b = 1 for Goldberg) and by the dataset's stage-2 divisor c99. Waypoints are the dataset's (3 of 64
frames of a 360-frame cycle), velocities the dataset's central difference over the 64-frame neighbours, so
a family's dataset, its environment and every method score a proposal the same way.

Proposals are raw shapes x (..., k) of the family's shape space. An infeasible proposal scores
:data:`INFEASIBLE_FIT` (constant: no family but Bennett has a distance to its feasible set in closed form).

Bennett keeps its own closed-form scorer (:mod:`ocon_env.scoring`, about 10x faster per call); this one
agrees with it to round-off on Bennett shapes (``tests/test_protocol.py``), which is the check that the
generic path is the paper's protocol.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from . import features as F
from ._checks import as_finite, last_dim
from .mechanisms import Mechanism, get
from .scoring import INFEASIBLE_FIT, _stencil

__all__ = ["INFEASIBLE_FIT", "Protocol"]


@dataclass(frozen=True)
class Protocol:
    """One family's protocol in one dataset's normalized frame.

    Attributes:
        mechanism: the family (a :class:`Mechanism` or its registered name).
        c99: the dataset's stage-2 divisor (1.0: the stage-1 units).
    """

    mechanism: Mechanism | str
    c99: float = 1.0

    def __post_init__(self):
        object.__setattr__(self, "mechanism", get(self.mechanism))
        c99 = float(self.c99)
        if not (np.isfinite(c99) and c99 > 0.0):
            raise ValueError(f"c99 must be a positive finite number, got {self.c99!r}")
        object.__setattr__(self, "c99", c99)

    @property
    def size(self) -> int:
        return self.mechanism.shape_space.size

    def positions(self, x, theta) -> np.ndarray:
        """Normalized tracked-point positions (..., F, 3) of feasible shapes x (..., k) at input angles
        theta (F,) or (..., F)."""
        m = self.mechanism
        x = m.check_shape(x)
        theta = as_finite("theta", theta)
        p = m.trace(x[..., None, :], theta)
        return p / (m.unit_length(x)[..., None, None] * self.c99)

    def features(self, x, n_waypoints: int = F.N_IN, phase=0.0) -> np.ndarray:
        """Exact waypoint features (..., n_waypoints, 7) in the dataset's convention (positions, central
        velocities over the 64-frame neighbours, speed ratio); ``phase`` (scalar or (...,)) shifts every
        input angle. Infeasible shapes raise ``ValueError``."""
        x = self.mechanism.check_shape(x)
        th = F.waypoint_angles(n_waypoints) + np.asarray(phase, dtype=np.float64)[..., None]
        prev, nxt = _stencil(n_waypoints)
        p = self.positions(x, th)
        v = 0.5 * (self.positions(x, th + nxt) - self.positions(x, th + prev))
        return np.concatenate([p, v, F.speed_ratio(v)[..., None]], axis=-1)

    def residuals(self, x, targets, theta=None) -> tuple[np.ndarray, np.ndarray]:
        """(proposal point - target) (..., N, 3) at fixed phase and the feasibility mask (...); infeasible
        rows hold NaN. ``theta``: the targets' input angles (N,) or (..., N), default the paper's."""
        x = self.mechanism.check_shape(x)
        targets = as_finite("targets", targets)
        last_dim("targets", targets, 3)
        th = F.waypoint_angles(targets.shape[-2]) if theta is None else as_finite("theta", theta)
        ok = self.mechanism.feasible(x)
        safe = np.where(ok[..., None], x, self._anchor)
        r = self.positions(safe, th) - targets
        return np.where(ok[..., None, None], r, np.nan), ok

    def waypoint_fit(self, x, targets, theta=None) -> tuple[np.ndarray, np.ndarray]:
        """RMS distance (...) between each target waypoint (..., N, 3) and the proposal's point at the same
        input angle, and the feasibility mask; infeasible proposals score :data:`INFEASIBLE_FIT`."""
        r, ok = self.residuals(x, targets, theta)
        fit = np.sqrt(np.mean(np.sum(r * r, axis=-1), axis=-1))
        return np.where(ok, fit, INFEASIBLE_FIT), ok

    @cached_property
    def _anchor(self) -> np.ndarray:
        """One feasible shape, standing in for infeasible rows so a batch evaluates without raising."""
        return self.mechanism.sample(0, 1)[0]
