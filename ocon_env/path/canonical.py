"""The canonical frame of a waypoint set (DESIGN.md section 8): centroid 0, rho 1, principal axes, signs fixed.

Amortized models see waypoints in this frame and map their predicted design back
(:meth:`Canonical.design_to_world`, :meth:`Canonical.vector_to_world`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._checks import as_finite
from .constants import _TINY
from .design import Design
from .rotations import _rotation_one, _rotvec_one, rotation_matrix, rotation_vector

_GAP_TOL = 1e-6  # relative eigenvalue gap below which the principal axes are called degenerate
_SKEW_TOL = 1e-9  # |third moment| (rho = 1 units) below which an axis sign is called degenerate


@dataclass(frozen=True, eq=False)
class Canonical:
    """A waypoint set in its canonical frame: centroid 0, rho 1, principal axes, signs fixed.

    ``points = (waypoints - centroid) @ axes / rho``. The columns of ``axes`` are the principal
    directions (eigenvectors of the scatter matrix, by decreasing variance); the signs of the first
    two make the third moment sum((points @ e_k)^3) positive, the third is e1 x e2 (a proper rotation).

    Degenerate sets (``degenerate`` is True): two variances equal to a relative 1e-6 (a circle, a
    regular polygon, N <= 2), or a third moment below 1e-9 (a set symmetric about a plane). The frame
    is then still a similarity and every map here is still an exact inverse, but it is no longer
    unique: it depends on the input's orientation and order (``numpy.linalg.eigh``'s choice), so
    invariance under rotation of the input does not hold. A degenerate sign falls back to + for
    the first point with a non-zero coordinate on that axis.
    """

    points: np.ndarray
    centroid: np.ndarray
    rho: float
    axes: np.ndarray
    degenerate: bool

    def design_to_world(self, design: Design) -> Design:
        """A design in the canonical frame -> the same design in the waypoints' frame."""
        # design.transformed(axes, centroid, rho) without re-validating: a similarity of a valid design
        # with a proper rotation (axes) and rho > 0 is valid
        return Design._trusted(
            design.a12,
            design.alpha12,
            self.rho * design.scale,
            design.point,
            self.axes @ design.rotation,
            self.rho * self.axes @ design.translation + self.centroid,
        )

    def design_to_canonical(self, design: Design) -> Design:
        """A design in the waypoints' frame -> the canonical frame (inverse of design_to_world)."""
        return design.transformed(self.axes.T, -self.axes.T @ self.centroid / self.rho, 1.0 / self.rho)

    def vector_to_world(self, x) -> np.ndarray:
        """Flat designs (..., 12) in the canonical frame -> the waypoints' frame (no validation)."""
        x = np.array(x, dtype=np.float64)
        rot = self.axes @ rotation_matrix(x[..., 6:9])
        x[..., 9:12] = self.centroid + self.rho * x[..., 9:12] @ self.axes.T
        x[..., 2] += math.log(self.rho)
        x[..., 6:9] = rotation_vector(rot)
        return x

    def vector_to_canonical(self, x) -> np.ndarray:
        """Flat designs (..., 12) in the waypoints' frame -> the canonical frame (no validation)."""
        x = np.array(x, dtype=np.float64)
        if x.shape == (12,):  # one design: scalar rotations (the environment's reset)
            rot = self.axes.T @ np.array(_rotation_one(float(x[6]), float(x[7]), float(x[8]))).reshape(3, 3)
            x[9:12] = (x[9:12] - self.centroid) @ self.axes / self.rho
            x[2] -= math.log(self.rho)
            x[6:9] = _rotvec_one(rot)
            return x
        rot = self.axes.T @ rotation_matrix(x[..., 6:9])
        x[..., 9:12] = (x[..., 9:12] - self.centroid) @ self.axes / self.rho
        x[..., 2] -= math.log(self.rho)
        x[..., 6:9] = rotation_vector(rot)
        return x

    def points_to_world(self, y) -> np.ndarray:
        return self.centroid + self.rho * np.asarray(y, dtype=np.float64) @ self.axes.T

    def points_to_canonical(self, w) -> np.ndarray:
        return (np.asarray(w, dtype=np.float64) - self.centroid) @ self.axes / self.rho


def canonicalize(waypoints) -> Canonical:
    """The canonical frame of one waypoint set (N, 3); see :class:`Canonical`.

    Raises:
        ValueError: non-finite input, a wrong shape, or coincident waypoints (rho = 0).
    """
    w = as_finite("waypoints", waypoints)
    if w.ndim != 2 or w.shape[1] != 3:
        raise ValueError(f"waypoints must have shape (N, 3), got {w.shape}")
    return _canonicalize(w)


def _canonicalize(w: np.ndarray) -> Canonical:
    """:func:`canonicalize` of finite float64 waypoints (N, 3) (the environment's reset: no re-validation)."""
    n = len(w)
    c = w.sum(axis=0) / n
    x = w - c
    rho = math.sqrt(float(np.einsum("ij,ij->", x, x)) / n)
    if not rho > 0.0:
        raise ValueError("waypoints must not all coincide (rho = 0): no canonical frame")
    x /= rho
    evals, evecs = np.linalg.eigh((x.T @ x) / n)
    axes = evecs[:, ::-1].copy()
    e2, e1, e0 = evals.tolist()  # ascending from eigh: e0 >= e1 >= e2
    gap = _GAP_TOL * max(e0, _TINY)
    degenerate = e0 - e1 <= gap or e1 - e2 <= gap
    proj = x @ axes[:, :2]
    m3s = (np.einsum("ij,ij,ij->j", proj, proj, proj) / n).tolist()
    for k in range(2):
        m3 = m3s[k]
        if abs(m3) <= _SKEW_TOL:
            degenerate = True
            nz = np.flatnonzero(np.abs(proj[:, k]) > 1e-12)
            sign = 1.0 if not nz.size or proj[nz[0], k] > 0 else -1.0
        else:
            sign = 1.0 if m3 > 0 else -1.0
        if sign < 0:
            axes[:, k] *= -1.0
    (a0, a1, a2), (b0, b1, b2) = axes[:, 0].tolist(), axes[:, 1].tolist()
    axes[:, 2] = (a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0)  # e1 x e2
    return Canonical(points=x @ axes, centroid=c, rho=rho, axes=axes, degenerate=bool(degenerate))
