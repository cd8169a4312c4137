"""Path synthesis (DESIGN.md section 8): a Bennett coupler point in the world, and the one scorer.

A :class:`Design` is 12 numbers: the shape (a12 in (0, 1), alpha12; a12 + a23 = 1 as in
:mod:`ocon_env.kinematics`), a scale s > 0, a point q fixed in the coupler frame (link 23, the frame
of T1 T2, origin at joint 3, normalized units) and the base pose (R in SO(3), t). Its traced point is

    w(theta1) = s R p(theta1; a12, alpha12, q) + t,    p = kinematics.coupler_positions(...).

Flat form (what optimizers and :func:`fit` take), ``x`` of shape (..., 12)::

    x = [a12, alpha12, log s, q0, q1, q2, r0, r1, r2, t0, t1, t2]

with r the rotation vector of R (R = exp([r]x), Rodrigues); log s keeps the scale positive.

:func:`fit` is the batched scorer that every method and ``BennettPath-v0`` share: for each waypoint the
nearest point of the design's closed curve (64 uniform samples of theta1, then Newton steps on theta1,
each phase kept within one sample spacing of its sample and wrapped into [0, 2 pi)), the relative RMS
fit (RMS distance divided by the RMS radius rho of the waypoints about their centroid: scale-free),
the phases, the residual vectors and, on request, their analytic Jacobian.

The base-frame curve in closed form (no 4x4 products). With u = Rx(alpha23) q, A = a23 + u0,
B = u1, e = A cos theta2 - B sin theta2 and f = A sin theta2 + B cos theta2::

    p = Rz(theta1) m,   m = (a12 + e, ca f - sa u2, sa f + ca u2)     (ca, sa of alpha12)

and theta2 from the half-angle form of :mod:`ocon_env.kinematics` (K = 1 / D,
D = a23 cos alpha12 - a12 cos alpha23, g = D^2 sin^2(theta1/2) + cos^2(theta1/2)):
cos theta2 = (D^2 sin^2(theta1/2) - cos^2(theta1/2)) / g, sin theta2 = D sin(theta1) / g,
dtheta2/dtheta1 = -D / g.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np

from . import kinematics as K
from ._checks import as_finite, last_dim

INFEASIBLE_FIT = 10.0
"""Base fit of a design that fails Gate 1 or has a12 outside (0, 1) (plus a graded excess, see :func:`fit`)."""
N_SAMPLES = 64
"""Dense samples of theta1 per cycle in the nearest-point search."""
NEWTON_STEPS = 2
"""Newton steps on theta1 after the dense search."""
TIMINGS = ("free", "ordered", "timed")
FRAMES = ("world", "base")
SCHEMA = "ocon.design"
SCHEMA_VERSION = 1

_TWO_PI = 2.0 * math.pi
_OUT_OF_DOMAIN = 1e6  # excess of a design with a12 outside (0, 1), plus its distance to the interval
_EXCESS_CAP = 1e6  # |Bennett ratio| - 1 grows like 1 / a12: capped so the penalty stays finite
_TINY = 1e-300
_COS_MIN = 1e-12  # cos(alpha23) floor in the Jacobian: d alpha23 is infinite on the Gate-1 boundary
_ROT_TOL = 1e-9  # |R^T R - I| accepted in a Design (rotations built in float64 reach ~1e-15)
_DUMMY_SHAPE = (0.3, 0.3)  # evaluated in place of an infeasible design (finite, then overwritten)

# -- rotations -------------------------------------------------------------------------------------


def _skew(v: np.ndarray) -> np.ndarray:
    """[v]x, shape (..., 3, 3)."""
    z = np.zeros_like(v[..., 0])
    return np.stack(
        [
            np.stack([z, -v[..., 2], v[..., 1]], -1),
            np.stack([v[..., 2], z, -v[..., 0]], -1),
            np.stack([-v[..., 1], v[..., 0], z], -1),
        ],
        -2,
    )


def _rot_coeffs(r: np.ndarray):
    """(A, B, C) = (sin t / t, (1 - cos t) / t^2, (t - sin t) / t^3), t = |r|, without cancellation."""
    t2 = np.einsum("...i,...i->...", r, r)
    t = np.sqrt(t2)
    small = t < 0.1
    ts = np.where(small, 1.0, t)
    half = np.where(small, 1.0, 0.5 * ts)
    a = np.where(small, 1 - t2 / 6 * (1 - t2 / 20 * (1 - t2 / 42 * (1 - t2 / 72))), np.sin(ts) / ts)
    b = np.where(
        small, 0.5 * (1 - t2 / 12 * (1 - t2 / 30 * (1 - t2 / 56 * (1 - t2 / 90)))), 0.5 * (np.sin(half) / half) ** 2
    )
    # C series: 1/6 - t^2/120 + t^4/5040 - t^6/362880 + t^8/39916800 (truncation < 1e-19 at t = 0.1)
    c_series = (1 - t2 / 20 * (1 - t2 / 42 * (1 - t2 / 72 * (1 - t2 / 110)))) / 6
    c = np.where(small, c_series, (ts - np.sin(ts)) / ts**3)
    return a, b, c


def rotation_matrix(rotvec) -> np.ndarray:
    """Rodrigues: R = I + A [r]x + B [r]x^2, shape (..., 3, 3); exact to round-off at any |r|."""
    r = np.asarray(rotvec, dtype=np.float64)
    a, b, _ = _rot_coeffs(r)
    k = _skew(r)
    return np.eye(3) + a[..., None, None] * k + b[..., None, None] * (k @ k)


def _right_jacobian(r: np.ndarray) -> np.ndarray:
    """J_r(r) with exp([r + dr]x) = exp([r]x) exp([J_r dr]x) + O(dr^2), shape (..., 3, 3)."""
    _, b, c = _rot_coeffs(r)
    k = _skew(r)
    return np.eye(3) - b[..., None, None] * k + c[..., None, None] * (k @ k)


def rotation_vector(matrix) -> np.ndarray:
    """The rotation vector (..., 3) of proper rotation(s) (..., 3, 3), |r| <= pi.

    r = angle / (2 sin angle) vee(R - R^T) (a series below angle 1e-4); rotations within 1e-3 rad
    of a half turn, where that form loses digits, go through scipy.
    """
    m = np.asarray(matrix, dtype=np.float64)
    tr = np.trace(m, axis1=-2, axis2=-1)
    angle = np.arccos(np.clip(0.5 * (tr - 1.0), -1.0, 1.0))
    vee = np.stack([m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]], -1)
    small = angle < 1e-4
    sin = np.where(small, 1.0, np.sin(angle))
    factor = np.where(small, 0.5 * (1.0 + angle * angle / 6.0), 0.5 * angle / sin)
    r = factor[..., None] * vee
    near_pi = angle > np.pi - 1e-3
    if np.any(near_pi):
        from scipy.spatial.transform import Rotation

        r = np.array(r)
        r[near_pi] = Rotation.from_matrix(m[near_pi].reshape(-1, 3, 3)).as_rotvec()
    return r


def _check_rotation(name: str, rotation) -> np.ndarray:
    r = as_finite(name, rotation)
    if r.shape != (3, 3):
        raise ValueError(f"{name} must be a (3, 3) matrix, got shape {r.shape}")
    err = float(np.abs(r.T @ r - np.eye(3)).max())
    if err > _ROT_TOL:
        raise ValueError(f"{name} must be orthonormal (|R^T R - I| = {err:.3g} > {_ROT_TOL})")
    if np.linalg.det(r) < 0:
        raise ValueError(f"{name} must be a proper rotation (det = +1); det = {np.linalg.det(r):.6g} is a reflection")
    return r


# -- the design ------------------------------------------------------------------------------------


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=np.float64)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Design:
    """A Bennett linkage with a coupler point, placed in the world (DESIGN.md sections 8 and 10).

    Attributes:
        a12: link length in (0, 1), normalized units (a12 + a23 = 1).
        alpha12: twist in radians (any finite value; the pair must pass Gate 1).
        scale: s > 0, world units per normalized unit.
        point: q (3,), the traced point in the coupler frame (link 23, frame of T1 T2), normalized units.
        rotation: R (3, 3), a proper rotation: the base frame's axes in the world.
        translation: t (3,), the base frame's origin in the world.

    Raises:
        ValueError: naming the field, for a non-finite value, a12 outside (0, 1), a pair that fails
            Gate 1, a scale <= 0, a wrong shape, or a rotation that is not proper and orthonormal.
    """

    a12: float
    alpha12: float
    scale: float = 1.0
    point: np.ndarray = (0.0, 0.0, 0.0)
    rotation: np.ndarray = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    translation: np.ndarray = (0.0, 0.0, 0.0)

    def __post_init__(self):
        a12 = float(_scalar("a12", self.a12))
        alpha12 = float(_scalar("alpha12", self.alpha12))
        if not 0.0 < a12 < 1.0:
            raise ValueError(f"a12 must lie in the open interval (0, 1) (a12 + a23 = 1), got {a12}")
        if not bool(K.alpha23(a12, alpha12)[1]):
            raise ValueError(
                f"a12={a12}, alpha12={alpha12} fails Gate 1: |(a23/a12) sin alpha12| > 1 (no real alpha23)"
            )
        scale = float(_scalar("scale", self.scale))
        if not scale > 0.0:
            raise ValueError(f"scale must be > 0, got {scale}")
        point = as_finite("point", self.point)
        translation = as_finite("translation", self.translation)
        for name, v in (("point", point), ("translation", translation)):
            if v.shape != (3,):
                raise ValueError(f"{name} must have shape (3,), got {v.shape}")
        rotation = _check_rotation("rotation", self.rotation)
        for name, value in (
            ("a12", a12),
            ("alpha12", alpha12),
            ("scale", scale),
            ("point", _frozen(point)),
            ("rotation", _frozen(rotation)),
            ("translation", _frozen(translation)),
        ):
            object.__setattr__(self, name, value)

    # -- kinematics --------------------------------------------------------------------------------

    @property
    def a23(self) -> float:
        return 1.0 - self.a12

    @property
    def alpha23(self) -> float:
        return float(K.alpha23(self.a12, self.alpha12)[0])

    def trace(self, theta1) -> np.ndarray:
        """World positions (..., 3) of the traced point at driving angle(s) theta1 of any shape."""
        p = K.coupler_positions(theta1, self.a12, self.alpha12, self.point)
        return self.scale * p @ self.rotation.T + self.translation

    def velocity(self, theta1) -> np.ndarray:
        """Exact dw/dtheta1 (..., 3) in the world, from :func:`ocon_env.kinematics.velocity`."""
        v = K.velocity(theta1, self.a12, self.alpha12, self.point)
        return self.scale * v @ self.rotation.T

    def joints(self, theta1) -> np.ndarray:
        """World positions (..., 4, 3) of joints 1-4 (joints 1 and 4 are on the ground link)."""
        theta1 = as_finite("theta1", theta1)
        c, s = np.cos(theta1), np.sin(theta1)
        j1 = np.zeros(theta1.shape + (3,))
        j2 = self.a12 * np.stack([c, s, np.zeros_like(c)], -1)
        j3 = K.coupler_positions(theta1, self.a12, self.alpha12)
        j4 = np.broadcast_to([-self.a23, 0.0, 0.0], j1.shape)
        p = np.stack([j1, j2, j3, j4], -2)
        return self.scale * p @ self.rotation.T + self.translation

    # -- conversions -------------------------------------------------------------------------------

    def to_vector(self) -> np.ndarray:
        """The flat form (12,): [a12, alpha12, log s, q, rotation vector, t] (module docstring)."""
        return np.concatenate(
            [
                [self.a12, self.alpha12, math.log(self.scale)],
                self.point,
                rotation_vector(self.rotation),
                self.translation,
            ]
        )

    @classmethod
    def from_vector(cls, x) -> Design:
        """Inverse of :meth:`to_vector` (validated like the constructor)."""
        x = as_finite("x", x)
        if x.shape != (12,):
            raise ValueError(f"x must have shape (12,), got {x.shape}")
        return cls(x[0], x[1], math.exp(x[2]), x[3:6], rotation_matrix(x[6:9]), x[9:12])

    def replace(self, **changes) -> Design:
        fields = dict(
            a12=self.a12,
            alpha12=self.alpha12,
            scale=self.scale,
            point=self.point,
            rotation=self.rotation,
            translation=self.translation,
        )
        fields.update(changes)
        return Design(**fields)

    def transformed(self, rotation, translation=(0.0, 0.0, 0.0), scale: float = 1.0) -> Design:
        """The design moved by the similarity x -> scale * rotation @ x + translation of the world."""
        rot = _check_rotation("rotation", rotation)
        t = as_finite("translation", translation)
        return self.replace(
            scale=scale * self.scale, rotation=rot @ self.rotation, translation=scale * rot @ self.translation + t
        )

    def dh_table(self) -> list[list[float]]:
        """[a, alpha, d] of links 12, 23, 34, 41 in world units (d = 0)."""
        a23, b = self.a23 * self.scale, self.alpha23
        a12 = self.a12 * self.scale
        return [[a12, self.alpha12, 0.0], [a23, b, 0.0], [a12, self.alpha12, 0.0], [a23, b, 0.0]]

    def to_dict(self, **extra) -> dict:
        """A JSON-ready dict (schema ``ocon.design`` v1); ``extra`` (e.g. task, fit) is stored alongside."""
        d = {
            "schema": SCHEMA,
            "version": SCHEMA_VERSION,
            "a12": self.a12,
            "alpha12": self.alpha12,
            "scale": self.scale,
            "point": self.point.tolist(),
            "rotation": self.rotation.tolist(),
            "translation": self.translation.tolist(),
            "dh": self.dh_table(),
        }
        d.update(extra)
        return d

    def to_json(self, **extra) -> str:
        """JSON text; floats are written with ``repr``, so :meth:`from_json` returns identical values."""
        return json.dumps(self.to_dict(**extra), indent=1)

    @classmethod
    def from_json(cls, text) -> Design:
        """A design from :meth:`to_json` text, a dict, or a path to such a file."""
        from pathlib import Path

        if isinstance(text, dict):
            d = text
        else:
            if isinstance(text, Path) or (isinstance(text, str) and not text.lstrip().startswith("{")):
                text = Path(text).read_text()
            try:
                d = json.loads(text)
            except json.JSONDecodeError as exc:
                raise ValueError(f"not a design JSON document: {exc}") from None
        if not isinstance(d, dict) or d.get("schema") != SCHEMA:
            raise ValueError(
                f"not an {SCHEMA} document (schema field {d.get('schema') if isinstance(d, dict) else None!r})"
            )
        if d.get("version") != SCHEMA_VERSION:
            raise ValueError(f"{SCHEMA} version {d.get('version')!r}; this version reads {SCHEMA_VERSION}")
        missing = [k for k in ("a12", "alpha12", "scale", "point", "rotation", "translation") if k not in d]
        if missing:
            raise ValueError(f"design JSON lacks {missing}")
        return cls(d["a12"], d["alpha12"], d["scale"], d["point"], d["rotation"], d["translation"])

    def __eq__(self, other) -> bool:
        """Exact equality of all fields (designs with the same curve but other parameters differ)."""
        if not isinstance(other, Design):
            return NotImplemented
        return (
            self.a12 == other.a12
            and self.alpha12 == other.alpha12
            and self.scale == other.scale
            and all(np.array_equal(getattr(self, k), getattr(other, k)) for k in ("point", "rotation", "translation"))
        )

    __hash__ = None

    def __repr__(self) -> str:
        return (
            f"Design(a12={self.a12!r}, alpha12={self.alpha12!r}, scale={self.scale!r}, "
            f"point={self.point.tolist()!r}, rotation={self.rotation.tolist()!r}, translation={self.translation.tolist()!r})"
        )


def _scalar(name: str, value) -> float:
    v = as_finite(name, value)
    if v.shape != ():
        raise ValueError(f"{name} must be a scalar, got shape {v.shape}")
    return float(v)


def as_vectors(designs) -> np.ndarray:
    """Designs as flat vectors (..., 12): a :class:`Design`, a sequence of them, or an array (..., 12)."""
    if isinstance(designs, Design):
        return designs.to_vector()
    if isinstance(designs, (list, tuple)) and designs and all(isinstance(d, Design) for d in designs):
        return np.stack([d.to_vector() for d in designs])
    x = as_finite("designs", designs)
    last_dim("designs", x, 12)
    return x


# -- the curve in closed form ----------------------------------------------------------------------


class _Shape:
    """Per-design constants of the base-frame curve, as (B, 1) columns (module docstring)."""

    def __init__(self, a12, alpha12, q):
        self.a12 = a12
        self.a23 = 1.0 - a12
        self.ca, self.sa = np.cos(alpha12), np.sin(alpha12)
        ratio = self.a23 / a12 * self.sa
        b = np.arcsin(np.clip(ratio, -1.0, 1.0))
        self.cb, self.sb = np.cos(b), np.sin(b)
        self.d = self.a23 * self.ca - a12 * self.cb
        self.u0 = q[..., 0:1]
        self.u1 = self.cb * q[..., 1:2] - self.sb * q[..., 2:3]
        self.u2 = self.sb * q[..., 1:2] + self.cb * q[..., 2:3]
        self.big_a = self.a23 + self.u0
        self.d2 = self.d * self.d

    def _map(self, fn) -> _Shape:
        out = _Shape.__new__(_Shape)
        out.__dict__ = {k: fn(v) for k, v in self.__dict__.items()}
        return out

    def rows(self, sl, dtype=np.float64) -> _Shape:
        """The constants of some designs (a slice or an index array), in ``dtype``."""
        return self._map(lambda v: v[sl].astype(dtype, copy=False))

    def expanded(self) -> _Shape:
        """Constants (B, 1, 1), to broadcast against (B, G, N)."""
        return self._map(lambda v: v[:, :, None])

    def theta2(self, s1, ch, sh):
        """(cos theta2, sin theta2, 1 / g)."""
        dsh2 = self.d2 * sh * sh
        ch2 = ch * ch
        inv = 1.0 / np.maximum(dsh2 + ch2, _TINY)
        return (dsh2 - ch2) * inv, self.d * s1 * inv, inv

    def local(self, c2, s2):
        """(e, f, m0, m1, m2): m = Rz(theta1)^T p."""
        e = self.big_a * c2 - self.u1 * s2
        f = self.big_a * s2 + self.u1 * c2
        return e, f, self.a12 + e, self.ca * f - self.sa * self.u2, self.sa * f + self.ca * self.u2


def _split(x: np.ndarray):
    """Columns of flat designs (B, 12): a12, alpha12 (B, 1), s (B, 1), q (B, 3), R (B, 3, 3), t (B, 3)."""
    return x[:, 0:1], x[:, 1:2], np.exp(x[:, 2:3]), x[:, 3:6], rotation_matrix(x[:, 6:9]), x[:, 9:12]


def feasibility(x) -> tuple[np.ndarray, np.ndarray]:
    """(feasible, excess) of flat designs (..., 12); excess >= 0 is 0 exactly on feasible designs.

    excess = min(|(a23/a12) sin alpha12| - 1, 1e6) where 0 < a12 < 1 (Gate 1), and
    1e6 + the distance of a12 to [0, 1] otherwise, so the penalty ``INFEASIBLE_FIT + excess`` of
    :func:`fit` is finite and decreases toward the feasible set along a12 and alpha12.
    """
    x = np.asarray(x, dtype=np.float64)
    a12, alpha12 = x[..., 0], x[..., 1]
    inside = (a12 > 0.0) & (a12 < 1.0)
    safe = np.where(inside, a12, 0.5)
    ratio = np.abs((1.0 - safe) / safe * np.sin(alpha12))
    excess = np.where(
        inside, np.minimum(np.maximum(ratio - 1.0, 0.0), _EXCESS_CAP), _OUT_OF_DOMAIN + np.abs(a12 - np.clip(a12, 0, 1))
    )
    return excess == 0.0, excess


# -- the scorer ------------------------------------------------------------------------------------


@dataclass
class PathFit:
    """What :func:`fit` returns; leading shape (...) is the broadcast batch of designs and waypoint sets.

    Attributes:
        fit: relative RMS fit (...): RMS waypoint-to-curve distance / rho; ``INFEASIBLE_FIT + excess``
            where a design is infeasible.
        feasible: (...) bool.
        theta: (..., N) theta1 of each waypoint's curve point, in [0, 2 pi) (0 where infeasible).
        residuals: (..., N, 3) curve point - waypoint, in the waypoints' units (0 where infeasible).
        rho: (...) RMS radius of each waypoint set about its centroid.
        phase: (...) the unknown phase for ``timing="timed"`` (theta = phase + delta), else None.
        jacobian: with ``jacobian=True``, d residuals / d x, (..., N, 3, 12) (0 where infeasible).
        jacobian_theta: with ``jacobian=True``, d residual_j / d theta_j, (..., N, 3).
    """

    fit: np.ndarray
    feasible: np.ndarray
    theta: np.ndarray
    residuals: np.ndarray
    rho: np.ndarray
    phase: np.ndarray | None = None
    jacobian: np.ndarray | None = None
    jacobian_theta: np.ndarray | None = None


def waypoint_radius(waypoints) -> np.ndarray:
    """rho (...): RMS distance of the waypoints (..., N, 3) to their centroid."""
    w = np.asarray(waypoints, dtype=np.float64)
    c = w.mean(axis=-2, keepdims=True)
    return np.sqrt(np.mean(np.sum((w - c) ** 2, axis=-1), axis=-1))


def fit(
    designs,
    waypoints,
    timing: str = "free",
    frame: str = "world",
    *,
    delta=None,
    jacobian: bool = False,
    n_samples: int = N_SAMPLES,
    newton_steps: int = NEWTON_STEPS,
) -> PathFit:
    """Score design(s) against waypoint set(s): nearest curve points, relative fit, phases, residuals.

    Args:
        designs: a :class:`Design`, a list of them, or flat vectors (..., 12) (module docstring).
        waypoints: (..., N, 3), broadcast against the designs' batch shape.
        timing: "free" (each waypoint's theta1 unknown), "ordered" (theta1 visits the waypoints in
            their given cyclic order, within one turn, in either driving direction: found by dynamic
            programming on the samples, then each phase refined by Newton within its sample cell, which
            may reorder two waypoints that share a cell) or "timed" (theta1_j = phase + delta_j, one
            unknown phase).
        frame: "world" (the design's pose applies) or "base" (waypoints in the base frame, units
            a12 + a23 = 1: the pose entries of the designs are ignored, their Jacobian columns are 0).
        delta: (N,) or (..., N) prescribed theta1 offsets, for ``timing="timed"`` only.
        jacobian: also return d residuals / d x and d residuals / d theta (analytic).
        n_samples: dense samples of theta1 (default 64).
        newton_steps: Newton steps on theta1 per waypoint (timed: on the phase; default 2). A Newton
            result that is farther than its sample is replaced by the sample, so the fit never exceeds
            the dense-sampling fit.

    Returns:
        :class:`PathFit`. A design failing Gate 1 or with a12 outside (0, 1) has fit
        ``INFEASIBLE_FIT + excess`` (:func:`feasibility`): finite, decreasing toward feasibility, and
        above the fit of every feasible design whose curve passes within 10 rho of the waypoints (a
        feasible design placed far away can score more: fits are distances, not bounded).

    Raises:
        ValueError: bad shapes, non-finite input, an unknown mode, coincident waypoints (rho = 0),
            ``delta`` missing for timed (or given otherwise), ordered timing with N < 2.
    """
    if timing not in TIMINGS:
        raise ValueError(f"timing must be one of {TIMINGS}, got {timing!r}")
    if frame not in FRAMES:
        raise ValueError(f"frame must be one of {FRAMES}, got {frame!r}")
    n_samples = int(n_samples)
    if n_samples < 4 or newton_steps < 0:
        raise ValueError(f"n_samples must be >= 4 and newton_steps >= 0, got {n_samples}, {newton_steps}")
    x = as_vectors(designs)
    w = as_finite("waypoints", waypoints)
    last_dim("waypoints", w, 3)
    if w.ndim < 2:
        raise ValueError(f"waypoints must have shape (..., N, 3), got {w.shape}")
    n = w.shape[-2]
    if timing == "ordered" and n < 2:
        raise ValueError("ordered timing needs at least 2 waypoints")
    if (delta is not None) != (timing == "timed"):
        raise ValueError("delta (the prescribed theta1 offsets) is required for timing='timed' and only then")
    try:
        batch = np.broadcast_shapes(x.shape[:-1], w.shape[:-2])
    except ValueError:
        raise ValueError(f"designs {x.shape} and waypoints {w.shape} do not broadcast") from None
    rho = waypoint_radius(w)
    if np.any(rho <= 0.0):
        raise ValueError("waypoints must not all coincide (rho = 0): the relative fit is undefined")
    xb = np.broadcast_to(x, batch + (12,)).reshape(-1, 12)
    wb = np.broadcast_to(w, batch + (n, 3)).reshape(-1, n, 3)
    rho = np.broadcast_to(rho, batch).reshape(-1)
    if timing == "timed":
        delta = as_finite("delta", delta)
        if delta.shape[-1:] != (n,):
            raise ValueError(f"delta must have shape (..., {n}) (one offset per waypoint), got {delta.shape}")
        delta = np.broadcast_to(delta, batch + (n,)).reshape(-1, n)
    out = _fit_flat(xb, wb, rho, timing, frame, delta, jacobian, n_samples, int(newton_steps))
    return PathFit(
        fit=out["fit"].reshape(batch),
        feasible=out["feasible"].reshape(batch),
        theta=out["theta"].reshape(batch + (n,)),
        residuals=out["residuals"].reshape(batch + (n, 3)),
        rho=rho.reshape(batch),
        phase=None if out["phase"] is None else out["phase"].reshape(batch),
        jacobian=None if not jacobian else out["jacobian"].reshape(batch + (n, 3, 12)),
        jacobian_theta=None if not jacobian else out["jacobian_theta"].reshape(batch + (n, 3)),
    )


_CHUNK = 256  # designs per block of the dense search: its (B, 64, N) temporaries stay in L2


def _fit_flat(x, w, rho, timing, frame, delta, want_jac, n_samples, newton_steps) -> dict:
    """The scorer on flat inputs: x (B, 12), w (B, N, 3), rho (B,)."""
    feasible, excess = feasibility(x)
    if not feasible.all():  # evaluate a harmless shape in place of infeasible ones, overwritten below
        x = x.copy()
        x[~feasible, 0:2] = _DUMMY_SHAPE
    a12, alpha12, s, q, rot, t = _split(x)
    if frame == "base":
        s = np.ones_like(s)
        rot = np.broadcast_to(np.eye(3), rot.shape)
        t = np.zeros_like(t)
    # waypoints in the base frame, normalized units: y = R^T (w - t) / s; distances scale by s
    y = np.einsum("bji,bnj->bni", rot, w - t[:, None, :]) / s[:, :, None]
    shape = _Shape(a12, alpha12, q)
    phase = None
    if timing == "timed":
        theta, phase, p = _timed_phases(shape, y, delta, n_samples, newton_steps)
    else:
        theta, p = _free_phases(shape, y, n_samples, newton_steps, ordered=timing == "ordered")
    res_base = p - y
    residuals = s[:, :, None] * np.einsum("bij,bnj->bni", rot, res_base)
    d2 = np.sum(residuals * residuals, axis=-1)
    fit_value = np.sqrt(np.mean(d2, axis=-1)) / rho
    fit_value = np.where(feasible, fit_value, INFEASIBLE_FIT + excess)
    out = {"fit": fit_value, "feasible": feasible, "phase": phase}
    if not feasible.all():
        bad = ~feasible
        theta = np.where(bad[:, None], 0.0, theta)
        residuals = np.where(bad[:, None, None], 0.0, residuals)
        if phase is not None:
            out["phase"] = np.where(bad, 0.0, phase)
    out["theta"], out["residuals"] = theta, residuals
    if want_jac:
        jac, jac_theta = _jacobian(shape, theta, s, rot, x[:, 6:9], p, frame)
        if not feasible.all():
            jac[~feasible] = 0.0
            jac_theta[~feasible] = 0.0
        out["jacobian"], out["jacobian_theta"] = jac, jac_theta
    return out


def base_positions(x: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Base-frame curve points (B, N, 3) of feasible flat designs x (B, 12) at theta (B, N), vectorized
    over per-design coupler points (the closed form of the module docstring; no validation)."""
    return _positions(_Shape(x[:, 0:1], x[:, 1:2], x[:, 3:6]), theta)


def _trig(theta: np.ndarray):
    """(cos, sin) of theta and of theta / 2, from two transcendental calls."""
    ch, sh = np.cos(0.5 * theta), np.sin(0.5 * theta)
    return ch * ch - sh * sh, 2.0 * sh * ch, ch, sh


def _positions(shape: _Shape, theta: np.ndarray, trig=None) -> np.ndarray:
    """Base-frame curve points (..., 3) at phases theta (B, N) (or (B, G, N) with expanded constants)."""
    c1, s1, ch, sh = _trig(theta) if trig is None else trig
    c2, s2, _ = shape.theta2(s1, ch, sh)
    _, _, m0, m1, m2 = shape.local(c2, s2)
    return np.stack([c1 * m0 - s1 * m1, s1 * m0 + c1 * m1, m2], -1)


@dataclass(frozen=True)
class _Grid:
    """Sample angles (float64) and their trig tables in the dense search's dtype (float32)."""

    theta: np.ndarray
    c1: np.ndarray
    s1: np.ndarray
    ch: np.ndarray
    sh: np.ndarray


_GRIDS: dict = {}
_DENSE = np.float32  # the dense search only picks each waypoint's start: float32 halves its cost


def _grid(n: int) -> _Grid:
    if n not in _GRIDS:
        th = _TWO_PI * np.arange(n) / n
        tables = (np.cos(th), np.sin(th), np.cos(0.5 * th), np.sin(0.5 * th))
        _GRIDS[n] = _Grid(th, *(t.astype(_DENSE) for t in tables))
    return _GRIDS[n]


def _sample_distances(shape: _Shape, y: np.ndarray, grid: _Grid) -> np.ndarray:
    """Squared distances (B, N, G) from the waypoints y (B, N, 3) to the G curve samples."""
    c2, s2, _ = shape.theta2(grid.s1, grid.ch, grid.sh)  # (B, G)
    _, _, m0, m1, m2 = shape.local(c2, s2)
    p = np.stack([grid.c1 * m0 - grid.s1 * m1, grid.s1 * m0 + grid.c1 * m1, m2], -1)  # (B, G, 3)
    pp = m0 * m0 + m1 * m1 + m2 * m2  # |p|^2 = |m|^2
    yy = np.sum(y * y, axis=-1)  # (B, N)
    d2 = np.matmul(y, p.transpose(0, 2, 1))  # (B, N, G)
    d2 *= -2.0
    d2 += pp[:, None, :]
    d2 += yy[:, :, None]
    return d2


def _newton_terms(shape: _Shape, theta: np.ndarray, y: np.ndarray):
    """(r.p', p'.p' + r.p'', p'.p') at phases theta (B, N), r = p - y, derivatives in theta1.

    Works in the rotating frame: with m = Rz^T p and z = Rz^T y, r.p' = (m - z).L1 and
    r.p'' = (m - z).L2, where L1 = J m + m_theta2 theta2', L2 = J J m + 2 J m_theta2 theta2' +
    m_theta2theta2 theta2'^2 + m_theta2 theta2'' and J = Rz'(0).
    """
    c1, s1, ch, sh = _trig(theta)
    c2, s2, inv = shape.theta2(s1, ch, sh)
    e, f, m0, m1, m2 = shape.local(c2, s2)
    d = shape.d
    t1 = -d * inv  # dtheta2 / dtheta1
    t2 = d * (shape.d2 - 1.0) * sh * ch * inv * inv  # d2theta2 / dtheta1^2
    ca, sa = shape.ca, shape.sa
    y0, y1, y2 = y[..., 0], y[..., 1], y[..., 2]
    r0 = m0 - (c1 * y0 + s1 * y1)
    r1 = m1 - (c1 * y1 - s1 * y0)
    r2 = m2 - y2
    l10 = -m1 - f * t1
    l11 = m0 + ca * e * t1
    l12 = sa * e * t1
    tt = t1 * t1
    l20 = -m0 - 2.0 * ca * e * t1 - e * tt - f * t2
    l21 = -m1 - 2.0 * f * t1 - ca * f * tt + ca * e * t2
    l22 = sa * (e * t2 - f * tt)
    grad = r0 * l10 + r1 * l11 + r2 * l12
    hess = l10 * l10 + l11 * l11 + l12 * l12 + r0 * l20 + r1 * l21 + r2 * l22
    gn = l10 * l10 + l11 * l11 + l12 * l12
    return grad, hess, gn


def _newton_step(grad, hess, gn):
    """Newton step, or Gauss-Newton where the Hessian is not positive (not at a minimum yet)."""
    h = np.where(hess > 1e-3 * gn, hess, gn)
    return -grad / np.maximum(h, _TINY)


def _free_phases(shape: _Shape, y: np.ndarray, n_samples: int, newton_steps: int, ordered: bool):
    """(theta (B, N), base-frame curve points (B, N, 3)) nearest each waypoint (ordered: in order)."""
    grid = _grid(n_samples)
    b, n = y.shape[:2]
    theta0 = np.empty((b, n))
    k_best = np.empty((b, n), dtype=np.intp)
    rows = np.arange(b)[:, None]
    for lo in range(0, b, _CHUNK):
        sl = slice(lo, lo + _CHUNK)
        d2 = _sample_distances(shape.rows(sl, _DENSE), y[sl].astype(_DENSE), grid)
        k = _ordered_indices(d2) if ordered else np.argmin(d2, axis=-1)
        r = rows[: len(k)]
        k_best[sl] = k
        theta0[sl] = grid.theta[k] + _parabola(d2, k, r) * (_TWO_PI / n_samples)
    return _refine(shape, y, theta0, k_best, n_samples, newton_steps)


def _parabola(d2, k, rows):
    """Offset (in sample cells, |.| <= 1/2) of the vertex of the parabola through samples k - 1, k, k + 1."""
    g = d2.shape[-1]
    cols = np.arange(d2.shape[1])
    dm = d2[rows, cols, (k - 1) % g]
    d0 = d2[rows, cols, k]
    dp = d2[rows, cols, (k + 1) % g]
    curv = dm - 2.0 * d0 + dp
    return np.where(curv > 0.0, np.clip(0.5 * (dm - dp) / np.maximum(curv, 1e-30), -0.5, 0.5), 0.0)


def _refine(shape, y, theta0, k, n_samples, newton_steps):
    """Newton on each phase within one sample cell of theta0; the sample k wins where it is nearer.

    ``newton_steps`` steps for every phase, then up to ``_POLISH`` more for the phases whose last
    step still exceeded 1e-12 rad (a minority: only those are recomputed). Returns (theta in
    [0, 2 pi), base-frame points (B, N, 3)).
    """
    cell = _TWO_PI / n_samples
    start = theta0
    theta = theta0
    step = None
    for _ in range(newton_steps):
        grad, hess, gn = _newton_terms(shape, theta, y)
        new = start + np.clip(theta + _newton_step(grad, hess, gn) - start, -cell, cell)
        step, theta = new - theta, new
    if step is not None:
        theta = _polish(shape, y, start, theta, step, cell)
    p = _positions(shape, theta)
    d = np.sum((p - y) ** 2, axis=-1)
    g = _grid64(n_samples)
    p0 = _positions(shape, None, (g[0][k], g[1][k], g[2][k], g[3][k]))  # the samples, in float64
    worse = d > np.sum((p0 - y) ** 2, axis=-1)
    if worse.any():
        theta = np.where(worse, _TWO_PI * k / n_samples, theta)
        p = np.where(worse[..., None], p0, p)
    return np.mod(theta, _TWO_PI), p


_GRIDS64: dict = {}


def _grid64(n: int):
    if n not in _GRIDS64:
        th = _TWO_PI * np.arange(n) / n
        _GRIDS64[n] = (np.cos(th), np.sin(th), np.cos(0.5 * th), np.sin(0.5 * th))
    return _GRIDS64[n]


_POLISH = 6  # extra Newton steps at most, only where the phase has not converged
_CONVERGED = 1e-12  # rad: a Newton step below this leaves a distance error of ~ |p'| 1e-12


def _polish(shape, y, start, theta, step, cell):
    for _ in range(_POLISH):
        todo = np.abs(step) > _CONVERGED
        if not todo.any():
            break
        rows, cols = np.nonzero(todo)
        sub = shape.rows(rows)
        th = theta[rows, cols][:, None]
        grad, hess, gn = _newton_terms(sub, th, y[rows, cols][:, None])
        st = start[rows, cols][:, None]
        new = st + np.clip(th + _newton_step(grad, hess, gn) - st, -cell, cell)
        step = np.zeros_like(theta)
        step[rows, cols] = (new - th)[:, 0]
        theta = theta.copy()
        theta[rows, cols] = new[:, 0]
    return theta


def _ordered_indices(d2: np.ndarray) -> np.ndarray:
    """Sample indices (B, N) minimizing sum_j d2[j, k_j] over cyclically monotone k (either direction).

    Forward: unwrapped k_0 <= k_1 <= ... <= k_{N-1} < k_0 + G; backward: the same on the reversed
    waypoint order. Dynamic programming over (start, offset) with prefix minima, O(N G^2) per design.
    """
    b, n, g = d2.shape
    best_cost, best_k = None, None
    for direction in (1, -1):
        order = np.arange(n) if direction == 1 else np.arange(n)[::-1]
        idx = (np.arange(g)[:, None] + np.arange(g)[None, :]) % g  # (start, offset) -> sample index
        costs = []
        c = np.full((b, g, g), np.inf)
        c[:, :, 0] = d2[:, order[0], :]
        costs.append(c)
        for j in order[1:]:
            c = d2[:, j, :][:, idx] + np.minimum.accumulate(c, axis=2)
            costs.append(c)
        flat = c.reshape(b, -1)
        arg = np.argmin(flat, axis=1)
        cost = flat[np.arange(b), arg]
        start, off = np.divmod(arg, g)
        ks = np.empty((b, n), dtype=np.intp)
        for pos in range(n - 1, -1, -1):
            ks[:, order[pos]] = (start + off) % g
            if pos:
                prev = costs[pos - 1][np.arange(b), start]  # (b, g)
                prev = np.where(np.arange(g)[None, :] <= off[:, None], prev, np.inf)
                off = np.argmin(prev, axis=1)
        if best_cost is None:
            best_cost, best_k = cost, ks
        else:
            better = cost < best_cost
            best_cost = np.where(better, cost, best_cost)
            best_k = np.where(better[:, None], ks, best_k)
    return best_k


def _timed_phases(shape, y, delta, n_samples, newton_steps):
    """(theta (B, N) = phase + delta, phase (B,), points (B, N, 3)), the phase minimizing the summed distance."""
    grid = _grid(n_samples)
    b = len(y)
    th = grid.theta[None, :, None] + delta[:, None, :]  # (B, G, N)
    p = _positions(shape.expanded(), th)  # (B, G, N, 3)
    d = np.sum((p - y[:, None]) ** 2, axis=-1).sum(-1)  # (B, G)
    kbest = np.argmin(d, axis=1)
    rows = np.arange(b)
    cell = _TWO_PI / n_samples
    k3 = np.stack([(kbest - 1) % n_samples, kbest, (kbest + 1) % n_samples], -1)
    dm, d0, dp = d[rows[:, None], k3].T
    curv = dm - 2.0 * d0 + dp
    offset = np.where(curv > 0.0, np.clip(0.5 * (dm - dp) / np.maximum(curv, 1e-30), -0.5, 0.5), 0.0)
    start = grid.theta[kbest] + offset * cell
    phase = start
    for i in range(newton_steps + _POLISH):  # the polish steps only while some phase still moves
        grad, hess, gn = _newton_terms(shape, phase[:, None] + delta, y)
        new = start + np.clip(phase + _newton_step(grad.sum(1), hess.sum(1), gn.sum(1)) - start, -cell, cell)
        moved = np.abs(new - phase).max()
        phase = new
        if i + 1 >= newton_steps and moved <= _CONVERGED:
            break
    pts = _positions(shape, phase[:, None] + delta)
    worse = np.sum((pts - y) ** 2, axis=(-1, -2)) > d0
    if worse.any():
        phase = np.where(worse, grid.theta[kbest], phase)
        pts = np.where(worse[:, None, None], p[rows, kbest], pts)
    phase = np.mod(phase, _TWO_PI)
    return np.mod(phase[:, None] + delta, _TWO_PI), phase, pts


# -- the Jacobian ----------------------------------------------------------------------------------


def _jacobian(shape: _Shape, theta, s, rot, rotvec, p, frame):
    """d residual / d x (B, N, 3, 12) and d residual_j / d theta_j (B, N, 3), world frame.

    Base-frame partials of p = Rz(theta1) m(theta2(theta1, D), a12, alpha12, alpha23, q), with
    D = a23 cos alpha12 - a12 cos alpha23 and alpha23 = asin((a23/a12) sin alpha12), then
    w = s R p + t: dw/dlog s = s R p, dw/dr = -s R [p]x J_r(r), dw/dt = I.
    """
    c1, s1, ch, sh = _trig(theta)
    c2, s2, inv = shape.theta2(s1, ch, sh)
    e, f, m0, m1, m2 = shape.local(c2, s2)
    ca, sa, cb, sb = shape.ca, shape.sa, shape.cb, shape.sb
    a12, a23, u1, u2 = shape.a12, shape.a23, shape.u1, shape.u2
    cbs = np.maximum(cb, _COS_MIN)
    db_da = -(sa / (a12 * a12)) / cbs  # d alpha23 / d a12
    db_dal = (a23 / a12) * ca / cbs  # d alpha23 / d alpha12
    dd_da = -ca - cb + a12 * sb * db_da
    dd_dal = -a23 * sa + a12 * sb * db_dal
    dth2_dd = -s1 * inv  # d theta2 / d D
    zero = np.zeros_like(m0)
    m_t2 = (-f, ca * e, sa * e)
    m_a = (1.0 - c2, -ca * s2, -sa * s2)
    m_al = (zero, -m2, m1)
    m_b = (u2 * s2, -ca * u2 * c2 - sa * u1, -sa * u2 * c2 + ca * u1)
    dth = -shape.d * inv
    cols = [
        (-m1 + m_t2[0] * dth, m0 + m_t2[1] * dth, m_t2[2] * dth),  # d/dtheta1 (J m + m_theta2 theta2')
        tuple(m_a[i] + m_t2[i] * dth2_dd * dd_da + m_b[i] * db_da for i in range(3)),
        tuple(m_al[i] + m_t2[i] * dth2_dd * dd_dal + m_b[i] * db_dal for i in range(3)),
        (c2, ca * s2, sa * s2),  # d m / d u0, then d u / d q = Rx(alpha23)
        (-s2, ca * c2, sa * c2),
        (zero, -sa + zero, ca + zero),
    ]
    loc = np.stack([np.stack(col, -1) for col in cols], -1)  # (B, N, 3, 6) in the rotating frame
    du = loc[..., 3:6]
    dq = du.copy()
    dq[..., 1] = du[..., 1] * cb[..., None] + du[..., 2] * sb[..., None]
    dq[..., 2] = -du[..., 1] * sb[..., None] + du[..., 2] * cb[..., None]
    loc[..., 3:6] = dq
    # rotate by Rz(theta1): base frame
    lx, ly = loc[..., 0, :], loc[..., 1, :]
    base = np.stack(
        [c1[..., None] * lx - s1[..., None] * ly, s1[..., None] * lx + c1[..., None] * ly, loc[..., 2, :]], -2
    )
    world = s[:, :, None, None] * np.einsum("bij,bnjk->bnik", rot, base)  # (B, N, 3, 6)
    b, n = theta.shape
    jac = np.zeros((b, n, 3, 12))
    jac[..., 0:2] = world[..., 1:3]
    jac[..., 3:6] = world[..., 3:6]
    if frame == "world":
        sr = s[:, :, None] * rot  # (B, 3, 3)
        jac[..., 2] = np.einsum("bij,bnj->bni", sr, p)
        jac[..., 6:9] = -np.einsum("bij,bnjk,bkl->bnil", sr, _skew(p), _right_jacobian(rotvec))
        jac[..., 9:12] = np.eye(3)
    return jac, world[..., 0]


# -- canonical frame -------------------------------------------------------------------------------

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
        return design.transformed(self.axes, self.centroid, self.rho)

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
    c = w.mean(axis=0)
    x = w - c
    rho = float(np.sqrt(np.mean(np.sum(x * x, axis=1))))
    if not rho > 0.0:
        raise ValueError("waypoints must not all coincide (rho = 0): no canonical frame")
    x = x / rho
    evals, evecs = np.linalg.eigh(x.T @ x / len(x))
    evals, axes = evals[::-1], evecs[:, ::-1].copy()
    degenerate = bool(np.any(np.diff(-evals) <= _GAP_TOL * max(evals[0], _TINY)))
    for k in range(2):
        proj = x @ axes[:, k]
        m3 = float(np.mean(proj**3))
        if abs(m3) <= _SKEW_TOL:
            degenerate = True
            nz = np.flatnonzero(np.abs(proj) > 1e-12)
            sign = 1.0 if not nz.size or proj[nz[0]] > 0 else -1.0
        else:
            sign = 1.0 if m3 > 0 else -1.0
        axes[:, k] *= sign
    axes[:, 2] = np.cross(axes[:, 0], axes[:, 1])
    return Canonical(points=x @ axes, centroid=c, rho=rho, axes=axes, degenerate=degenerate)
