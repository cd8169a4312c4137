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

    Degenerate sets (``degenerate`` is True) have a frame that the data do not fix. Every map here is
    still an exact inverse, and the frame is always finite, orthonormal and right-handed:

    - Two principal moments equal to a relative 1e-6 of the largest (``equal_moments``): their axes
      can turn freely in their plane, so they are set from the world axes instead of the eigensolver's
      round-off. With u the axis of the unique moment (the line of collinear waypoints; the normal of
      a regular polygon or a circle), the first free axis is the world z axis projected across u, or
      the world x axis where u is within 26 degrees of z (|u_z| > 0.9). Moments 2 and 3 equal: u is
      axis 1 (its sign from its third moment as usual), axis 2 is that projection, axis 3 = e1 x e2.
      Moments 1 and 2 equal: u is axis 3, signed by its third moment, or where that is 0 (a planar
      set) so that its first component of magnitude above 0.1 among z, x, y is positive; axis 1 is
      the projection and axis 2 = e3 x e1. All three equal: the world axes.
    - A third moment below 1e-9 on axis 1 or 2 (a set symmetric about a plane; ``free_signs``): that
      sign falls back to + for the first point with a non-zero coordinate on that axis.

    Such a frame is deterministic and does not move with round-off in the waypoints, but it is no
    longer invariant under rotations (equal moments) or reorderings (a free sign) of the input.

    Attributes:
        points: (N, 3) the waypoints in the frame.
        centroid: (3,) the waypoints' centroid (world).
        rho: their RMS radius about it.
        axes: (3, 3) the frame's axes as columns (world), a proper rotation.
        degenerate: the frame is not fixed by the data alone (``equal_moments`` or ``free_signs``).
        moments: (3,) the principal moments (variances of ``points`` along the axes; they sum to 1),
            decreasing.
        equal_moments: the pairs (k, k + 1) of moments found equal, indices into ``moments``: () for
            a generic set, ((1, 2),) for collinear waypoints (N = 2 included; see :attr:`collinear`) or a
            set symmetric about its first axis, ((0, 1),) for a regular polygon or a circle,
            ((0, 1), (1, 2)) for an isotropic set (the vertices of a regular tetrahedron, for example).
        free_signs: the axes (0 or 1) whose sign no third moment fixed (the fallback above).
    """

    points: np.ndarray
    centroid: np.ndarray
    rho: float
    axes: np.ndarray
    degenerate: bool
    moments: np.ndarray
    equal_moments: tuple[tuple[int, int], ...]
    free_signs: tuple[int, ...]

    @property
    def collinear(self) -> bool:
        """Whether the waypoints lie on one line (the second and third moments 0 to a relative 1e-6)."""
        return bool(self.moments[1] <= _GAP_TOL * self.moments[0])

    @property
    def degeneracy(self) -> str:
        """One line on why the frame is not fixed by the waypoints ("" where it is), for a caller to print."""
        if self.equal_moments == ((1, 2),):
            if self.collinear:
                return (
                    "the waypoints are collinear (principal moments 2 and 3 are 0): the canonical axes across "
                    "the line are set from the world axes"
                )
            return (
                "principal moments 2 and 3 are equal (the waypoints are symmetric about their first principal "
                "axis): the canonical axes across it are set from the world axes"
            )
        if self.equal_moments == ((0, 1),):
            return (
                "principal moments 1 and 2 are equal (a regular polygon or a circle, for example): the canonical "
                "axes in that plane are set from the world axes"
            )
        if self.equal_moments:
            return "the three principal moments are equal: the canonical axes are the world axes"
        if self.free_signs:
            axes = " and ".join(str(k + 1) for k in self.free_signs)
            return (
                f"a third moment is 0 (the waypoints are symmetric about a plane): the sign of principal axis {axes} "
                "is set by the order of the waypoints"
            )
        return ""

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
    equal = tuple(pair for pair, diff in (((0, 1), e0 - e1), ((1, 2), e1 - e2)) if diff <= gap)
    signed = (0, 1)  # the axes whose sign the third moments set
    if equal:
        axes, signed = _free_axes(axes, equal, x)
    proj = x @ axes[:, :2]
    m3s = (np.einsum("ij,ij,ij->j", proj, proj, proj) / n).tolist()
    free_signs = []
    for k in signed:
        m3 = m3s[k]
        if abs(m3) <= _SKEW_TOL:
            free_signs.append(k)
            nz = np.flatnonzero(np.abs(proj[:, k]) > 1e-12)
            sign = 1.0 if not nz.size or proj[nz[0], k] > 0 else -1.0
        else:
            sign = 1.0 if m3 > 0 else -1.0
        if sign < 0:
            axes[:, k] *= -1.0
    (a0, a1, a2), (b0, b1, b2) = axes[:, 0].tolist(), axes[:, 1].tolist()
    axes[:, 2] = (a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0)  # e1 x e2
    return Canonical(
        points=x @ axes,
        centroid=c,
        rho=rho,
        axes=axes,
        degenerate=bool(equal or free_signs),
        moments=np.array([e0, max(e1, 0.0), max(e2, 0.0)]),  # eigh may return -1e-17 for a zero moment
        equal_moments=equal,
        free_signs=tuple(free_signs),
    )


_REFERENCE_SWITCH = 0.9  # |u_z| above which the free axes come from the world x axis, not z (u within 26 deg of z)
_SIGN_MIN = 0.1  # |component| of a normal below which that component does not set its sign


def _free_axes(axes: np.ndarray, equal: tuple, x: np.ndarray) -> tuple[np.ndarray, tuple[int, ...]]:
    """(axes, the axes still to be signed by their third moment) with the free axes of equal moments set
    from the world axes (see :class:`Canonical`); ``axes`` are eigh's, by decreasing moment; x the points."""
    if len(equal) == 2:  # isotropic: nothing in the data picks a direction
        return np.eye(3), ()
    if equal == ((1, 2),):  # a line, or a set symmetric about axis 1: axes 2 and 3 free across it
        axes[:, 1] = _across(axes[:, 0])
        return axes, (0,)
    normal = axes[:, 2]  # moments 1 and 2 equal: axes 1 and 2 free in the plane across axis 3
    m3 = float(np.mean((x @ normal) ** 3))
    if abs(m3) > _SKEW_TOL:
        normal = normal if m3 > 0 else -normal
    else:  # a planar set: the normal's sign from the world axes
        k = next(k for k in (2, 0, 1) if abs(normal[k]) > _SIGN_MIN)  # a unit vector has one >= 1 / sqrt(3)
        normal = normal if normal[k] > 0 else -normal
    first = _across(normal)
    return np.column_stack([first, np.cross(normal, first), normal]), ()


def _across(u: np.ndarray) -> np.ndarray:
    """The unit vector across the unit vector u given by a world axis: z projected off u, or x where
    |u_z| > 0.9 (so that the projection keeps a length of at least 0.43)."""
    ref = np.array([1.0, 0.0, 0.0]) if abs(u[2]) > _REFERENCE_SWITCH else np.array([0.0, 0.0, 1.0])
    v = ref - (ref @ u) * u
    return v / np.linalg.norm(v)
