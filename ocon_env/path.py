"""Path synthesis (DESIGN.md section 8): a Bennett coupler point in the world, and the one scorer.

A :class:`Design` is 12 numbers: the shape (a12 in (0, 1), alpha12; a12 + a23 = 1 as in
:mod:`ocon_env.kinematics`), a scale s > 0, a point q fixed in the coupler frame (link 23, the frame
of T1 T2, origin at joint 3, normalized units) and the base pose (R in SO(3), t). Its traced point is

    w(theta1) = s R p(theta1; a12, alpha12, q) + t,    p = kinematics.coupler_positions(...).

Flat form (what optimizers and :func:`fit` take), ``x`` of shape (..., 12)::

    x = [a12, alpha12, log s, q0, q1, q2, r0, r1, r2, t0, t1, t2]

with r the rotation vector of R (R = exp([r]x), Rodrigues); log s keeps the scale positive.

:func:`fit` is the batched scorer that every method and ``BennettPath-v0`` share: for each waypoint the
nearest point of the design's closed curve (64 uniform samples of theta1, trig-free, as one matmul per
design block; the minimum of the quartic through the best sample and its four neighbours; then Newton
steps on theta1, each phase kept within one sample spacing of that start and wrapped into [0, 2 pi)),
the relative RMS fit (RMS distance divided by the RMS radius rho of the waypoints about their
centroid: scale-free), the phases, the residual vectors and, on request, their analytic Jacobian.
:func:`fit_one` is the same algorithm for one design in scalar arithmetic (the environment's step).

Parameters are not comparable directly: :meth:`Design.reversed`, :meth:`Design.axes_flipped` and
:func:`equivalent_designs` give the other designs with the identical curve.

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
    # [r]x^2 = r r^T - |r|^2 I, written out entry by entry (no batched 3 x 3 products)
    r0, r1, r2 = r[..., 0], r[..., 1], r[..., 2]
    diag = 1.0 - b * (r0 * r0 + r1 * r1 + r2 * r2)
    out = np.empty(r.shape[:-1] + (3, 3))
    br0, br1, br2 = b * r0, b * r1, b * r2
    ar0, ar1, ar2 = a * r0, a * r1, a * r2
    out[..., 0, 0], out[..., 1, 1], out[..., 2, 2] = diag + br0 * r0, diag + br1 * r1, diag + br2 * r2
    out[..., 0, 1], out[..., 1, 0] = br0 * r1 - ar2, br0 * r1 + ar2
    out[..., 0, 2], out[..., 2, 0] = br0 * r2 + ar1, br0 * r2 - ar1
    out[..., 1, 2], out[..., 2, 1] = br1 * r2 - ar0, br1 * r2 + ar0
    return out


def _right_jacobian(r: np.ndarray) -> np.ndarray:
    """J_r(r) with exp([r + dr]x) = exp([r]x) exp([J_r dr]x) + O(dr^2), shape (..., 3, 3)."""
    _, b, c = _rot_coeffs(r)
    k = _skew(r)
    return np.eye(3) - b[..., None, None] * k + c[..., None, None] * (k @ k)


def quaternion_rotation_vector(quat) -> np.ndarray:
    """Rotation vectors (..., 3) of quaternions (..., 4) (w, x, y, z; normalized here), angle in [0, pi].

    A normalized Gaussian 4-vector is a uniform rotation: the generator and random starts draw that way.
    """
    quat = np.asarray(quat, dtype=np.float64)
    quat = quat / np.linalg.norm(quat, axis=-1, keepdims=True)
    quat = quat * np.where(quat[..., :1] < 0, -1.0, 1.0)  # w >= 0: rotation angle in [0, pi]
    vnorm = np.linalg.norm(quat[..., 1:], axis=-1)
    angle = 2.0 * np.arctan2(vnorm, quat[..., 0])
    return quat[..., 1:] * np.where(vnorm > 0, angle / np.maximum(vnorm, 1e-300), 0.0)[..., None]


def rotation_vector(matrix) -> np.ndarray:
    """The rotation vector (..., 3) of proper rotation(s) (..., 3, 3), |r| <= pi, exact to round-off.

    angle = atan2(|vee| / 2, (tr R - 1) / 2) with vee = vee(R - R^T) = 2 sin(angle) n (well conditioned
    at every angle, unlike arccos near 0 and pi). Up to pi / 2, r = angle / (2 sin angle) vee (a
    series below 1e-4). Beyond, vee shrinks toward the half turn and its direction loses digits
    (the round trip lost 6e-10 at 1e-3 rad from pi), so the axis comes from the symmetric part,
    (R + R^T) / 2 - cos(angle) I = (1 - cos angle) n n^T (its largest diagonal column), signed by vee.
    """
    m = np.asarray(matrix, dtype=np.float64)
    tr = np.trace(m, axis1=-2, axis2=-1)
    vee = np.stack([m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]], -1)
    cos = 0.5 * (tr - 1.0)
    angle = np.arctan2(0.5 * np.sqrt(np.einsum("...i,...i->...", vee, vee)), cos)
    small = angle < 1e-4
    sin = np.where(small, 1.0, np.sin(angle))
    factor = np.where(small, 0.5 * (1.0 + angle * angle / 6.0), 0.5 * angle / sin)
    r = factor[..., None] * vee
    wide = angle > 0.5 * np.pi
    if np.any(wide):
        mw, cw = m[wide], cos[wide]
        b = 0.5 * (mw + np.swapaxes(mw, -1, -2)) - cw[:, None, None] * np.eye(3)
        diag = np.diagonal(b, axis1=-2, axis2=-1)
        j = np.argmax(diag, axis=-1)
        rows = np.arange(len(j))
        n = b[rows, :, j] / np.sqrt(diag[rows, j] * (1.0 - cw))[:, None]
        n *= np.where(np.einsum("ki,ki->k", n, vee[wide]) < 0.0, -1.0, 1.0)[:, None]
        r = np.array(r)
        r[wide] = angle[wide][:, None] * n
    return r


def _rotvec_one(m):
    """:func:`rotation_vector` of one rotation ((3, 3) array or row-major 9-tuple) in scalar arithmetic."""
    m00, m01, m02, m10, m11, m12, m20, m21, m22 = m.ravel().tolist() if isinstance(m, np.ndarray) else m
    v0, v1, v2 = m21 - m12, m02 - m20, m10 - m01
    cos = 0.5 * (m00 + m11 + m22 - 1.0)
    angle = math.atan2(0.5 * math.sqrt(v0 * v0 + v1 * v1 + v2 * v2), cos)
    if angle <= 0.5 * math.pi:
        factor = 0.5 * (1.0 + angle * angle / 6.0) if angle < 1e-4 else 0.5 * angle / math.sin(angle)
        return (factor * v0, factor * v1, factor * v2)
    d = (m00 - cos, m11 - cos, m22 - cos)  # the diagonal of (R + R^T) / 2 - cos I
    j = max(range(3), key=d.__getitem__)
    col = [(m00 - cos, 0.5 * (m10 + m01), 0.5 * (m20 + m02)),
           (0.5 * (m01 + m10), m11 - cos, 0.5 * (m21 + m12)),
           (0.5 * (m02 + m20), 0.5 * (m12 + m21), m22 - cos)][j]  # fmt: skip
    scale = angle / math.sqrt(d[j] * (1.0 - cos))
    if col[0] * v0 + col[1] * v1 + col[2] * v2 < 0.0:
        scale = -scale
    return (scale * col[0], scale * col[1], scale * col[2])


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

    @classmethod
    def _trusted(cls, a12, alpha12, scale, point, rotation, translation) -> Design:
        """A design from values already known valid (the hot paths: a feasible scored vector, or a
        similarity of a valid design), without re-running the constructor's checks."""
        d = object.__new__(cls)
        setattr_ = object.__setattr__
        setattr_(d, "a12", float(a12))
        setattr_(d, "alpha12", float(alpha12))
        setattr_(d, "scale", float(scale))
        setattr_(d, "point", _frozen(point))
        setattr_(d, "rotation", _frozen(rotation))
        setattr_(d, "translation", _frozen(translation))
        return d

    @classmethod
    def _from_feasible_vector(cls, x) -> Design:
        """:meth:`from_vector` of a flat design the scorer found feasible (Gate 1 holds, 0 < a12 < 1;
        R from the rotation vector is orthonormal to round-off): validated only where it could fail."""
        scale = math.exp(float(x[2]))
        if not (0.0 < scale < math.inf):
            return cls.from_vector(x)  # raises the constructor's error
        v = x.tolist()
        rot = np.array(_rotation_one(v[6], v[7], v[8])).reshape(3, 3)
        return cls._trusted(v[0], v[1], scale, v[3:6], rot, v[9:12])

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

    # -- the symmetry group: other parameters, the identical curve (DESIGN.md section 8) -------------

    def reversed(self) -> Design:
        """The same mechanism with its loop labels reversed, J1..J4 -> J4..J1: the identical coupler curve.

        Derivation (D-H frames F0 = base at J1, F1 at J2, F2 = T1 T2 the coupler frame at J3, F3 at J4;
        x_i along the common normal into joint i + 1, z_i its axis; d = 0, so each joint is one point).
        Relabelled, the ground link is still link 41 and the coupler still link 23, with the same
        (a, alpha) per link, so the shape (a12, alpha12) and alpha23 stay. Keeping every axis
        direction and reversing every common normal keeps each twist (the angle from z_i+1 back to
        z_i about -x is alpha again). The new base frame sits at J4 = (-a23, 0, 0) with x' = -x0 and
        z' = the J4 axis = (0, sin alpha23, cos alpha23) in F0 (F3 = T4^-1, rotation Rx(-alpha41) Rz(-theta4)),
        so with c, s = cos, sin alpha23 its axes in F0 are the columns of

            M = [[-1, 0, 0], [0, -c, s], [0, s, c]]       (a half turn: M^2 = I, det M = 1)

        and the new pose is R' = R M, t' = t + s R (-a23, 0, 0). The new coupler frame sits at J2, which
        is (-a23, 0, 0) in F2, with x' = -x2 and z' = the J2 axis = (0, sin alpha23, cos alpha23) in F2:
        the same M, so the point becomes q' = M^T (q + (a23, 0, 0)) =
        (-(q0 + a23), -c q1 + s q2, s q1 + c q2). The new driving angle is the old joint-2 angle,
        theta1' = theta2(theta1) (at J4 the angle from -x0 to -x3 about z3 is -theta4 = theta2), on the
        same branch tan(theta1'/2) tan(theta2'/2) = K. An involution: ``d.reversed().reversed() == d``
        to round-off.
        """
        b = self.alpha23
        c, s = math.cos(b), math.sin(b)
        m = np.array([[-1.0, 0.0, 0.0], [0.0, -c, s], [0.0, s, c]])
        q = self.point + np.array([self.a23, 0.0, 0.0])
        return Design(
            self.a12,
            self.alpha12,
            self.scale,
            m.T @ q,
            self.rotation @ m,
            self.translation + self.scale * self.rotation @ np.array([-self.a23, 0.0, 0.0]),
        )

    def axes_flipped(self) -> Design:
        """The same mechanism with all four joint axes reversed: the identical coupler curve.

        Flipping z_i at every joint (x_i kept) turns every frame by Rx(pi): each twist is the angle
        between two flipped axes, so it stays, and every joint angle changes sign (Rx(pi) Rz(theta)
        Rx(pi)^-1 = Rz(-theta)), still on the branch tan(theta1/2) tan(theta2/2) = K. So R' = R Rx(pi),
        q' = (q0, -q1, -q2), t' = t, theta1' = -theta1. Flipping only some axes shifts the twists of
        the links between a flipped and an unflipped axis by pi: keeping alpha34 = alpha12 and
        alpha41 = alpha23 then shifts both alpha12 and alpha23 by pi, which puts alpha23 on the other
        branch of arcsin (sin(alpha23 + pi) = sin(-alpha23)); a :class:`Design` takes the principal
        branch, so those mechanisms are not designs of this family and this is the only flip in it.
        """
        return Design(
            self.a12,
            self.alpha12,
            self.scale,
            self.point * np.array([1.0, -1.0, -1.0]),
            self.rotation * np.array([1.0, -1.0, -1.0]),  # R Rx(pi): the last two columns negated
            self.translation,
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


def equivalent_designs(design: Design) -> list[Design]:
    """The orbit of a design under the parametrization's symmetry group: every design with the
    identical coupler curve that differs only in labels and axis directions.

    Returns ``[design, design.reversed(), design.axes_flipped(), design.reversed().axes_flipped()]``:
    the group is {identity, reversal of the loop labels, flip of all four joint axes, both} (a Klein
    four-group: each element is its own inverse and the two commute). Phases map as theta1' =
    theta2(theta1), -theta1 and -theta2(theta1). alpha12 + 2 pi k is the same design up to the value
    stored and is not listed. Use it to compare parameters modulo the symmetry, or for a min over
    the group in a loss. Tested: every pair traces the same curve to 1e-12.
    """
    rev = design.reversed()
    return [design, rev, design.axes_flipped(), rev.axes_flipped()]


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
        self.omd2 = 1.0 - self.d2
        self.k1 = -self.sa * self.u2  # m = k + M (cos theta2, sin theta2), k = (a12, k1, k2)
        self.k2 = self.ca * self.u2
        self.nu2 = self.big_a * self.big_a + self.u1 * self.u1  # |each column of M|^2 (they are orthogonal)
        u22, a2 = self.u2 * self.u2, a12 * a12
        self.k0 = self.nu2 + u22 - a2  # |m|^2 = k0 + 2 a12 m0
        self.kk = self.nu2 + u22 + a2  # scale of |m|^2, for round-off bounds

    def _map(self, fn) -> _Shape:
        out = _Shape.__new__(_Shape)
        out.__dict__ = {k: fn(v) for k, v in self.__dict__.items()}
        return out

    def rows(self, sl, dtype=np.float64) -> _Shape:
        """The constants of some designs (a slice or an index array), in ``dtype``."""
        return self._map(lambda v: v[sl].astype(dtype, copy=False))

    def take(self, rows) -> _Shape:
        """The constants of designs ``rows`` as flat (M,) arrays (to broadcast against (M,) phases)."""
        return self._map(lambda v: v[rows, 0])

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
    d = w - w.mean(axis=-2, keepdims=True)
    return np.sqrt(np.einsum("...ni,...ni->...", d, d) / w.shape[-2])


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
    # waypoints in the base frame, normalized units: y = R^T (w - t) / s (components (B, N), contiguous)
    rs = rot / s[:, :, None]
    dw = [w[..., j] - t[:, j : j + 1] for j in range(3)]
    y = tuple(dw[0] * rs[:, 0, i : i + 1] + dw[1] * rs[:, 1, i : i + 1] + dw[2] * rs[:, 2, i : i + 1] for i in range(3))
    shape = _Shape(a12, alpha12, q)
    phase = None
    if timing == "timed":
        theta, phase, p = _timed_phases(shape, np.stack(y, -1), delta, n_samples, newton_steps)
        p = (p[..., 0], p[..., 1], p[..., 2])
    else:
        theta, p = _free_phases(shape, y, n_samples, newton_steps, ordered=timing == "ordered")
    # residuals in the world: s R (p - y); distances scale by s
    r = [p[j] - y[j] for j in range(3)]
    sr = s[:, :, None] * rot
    residuals = np.empty(theta.shape + (3,))
    for i in range(3):
        np.multiply(r[0], sr[:, i, 0:1], out=residuals[..., i])
        residuals[..., i] += r[1] * sr[:, i, 1:2]
        residuals[..., i] += r[2] * sr[:, i, 2:3]
    d2 = np.einsum("bni,bni->bn", residuals, residuals)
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
        jac, jac_theta = _jacobian(shape, theta, s, rot, x[:, 6:9], np.stack(p, -1), frame)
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
    """Sample angles and their trig tables (float64): cos, sin of theta and squares of the half-angle ones."""

    theta: np.ndarray
    c1: np.ndarray
    s1: np.ndarray
    ch: np.ndarray
    sh: np.ndarray
    ch2: np.ndarray
    sh2: np.ndarray


_GRIDS: dict = {}


def _grid(n: int) -> _Grid:
    if n not in _GRIDS:
        th = _TWO_PI * np.arange(n) / n
        ch, sh = np.cos(0.5 * th), np.sin(0.5 * th)
        _GRIDS[n] = _Grid(th, np.cos(th), np.sin(th), ch, sh, ch * ch, sh * sh)
    return _GRIDS[n]


def _grid_features(grid: _Grid) -> tuple[np.ndarray, np.ndarray]:
    """The design-independent factors of the 8 sample features of :func:`_dense`: [c1, s1] (2, G) and
    h = [ch2, ch2 c1, ch2 s1, s1, s1 c1, s1 s1] (6, G); the features are [c1, s1, inv * h] with
    inv = 1 / g, g = D^2 sin^2(theta1/2) + cos^2(theta1/2), b1 = inv ch2 and b2 = inv s1 (so
    cos theta2 = 1 - 2 b1 and sin theta2 = D b2: trig-free, from the grid's tables)."""
    if grid.theta.size not in _GRID_FEATURES:
        cs = np.stack([grid.c1, grid.s1])
        h = np.stack([grid.ch2, grid.ch2 * grid.c1, grid.ch2 * grid.s1, grid.s1, grid.s1 * grid.c1, grid.s1 * grid.s1])
        _GRID_FEATURES[grid.theta.size] = (cs, h)
    return _GRID_FEATURES[grid.theta.size]


_GRID_FEATURES: dict = {}


def _sample_coefficients(shape: _Shape, y: tuple):
    """Coefficients (B, 4, 8) of the per-waypoint feature weights, weights = [y0, y1, y2, 1] @ coef,
    and the constant C (B, N) of :func:`_dense`.

    The curve point is m = alpha + beta b1 + gamma b2 in the rotating frame (cos theta2 = 1 - 2 b1,
    sin theta2 = D b2 in m = k + M (cos theta2, sin theta2)), p = Rz(theta1) m, and
    |p - y|^2 - |y|^2 - K0 = 2 (-y.p + a12 m0) = 2 (C + weights . features) with
    -y.p + a12 m0 = (a12 - y0 c1 - y1 s1) m0 + (y0 s1 - y1 c1) m1 - y2 m2.
    """
    y0, y1, y2 = y
    a12, ca, sa, big_a, u1, d = shape.a12, shape.ca, shape.sa, shape.big_a, shape.u1, shape.d
    al = (a12 + big_a, ca * u1 + shape.k1, sa * u1 + shape.k2)
    be = (-2.0 * big_a, -2.0 * ca * u1, -2.0 * sa * u1)
    ga = (-u1 * d, ca * big_a * d, sa * big_a * d)
    # columns: [R1, R2] of the features
    # c1, s1 (from alpha), [P0, P1, P2] (beta), [Q0, Q1, Q2] (gamma), then the constant C
    coef = np.zeros((len(a12), 4, 8))
    for lo, v in ((0, al), (2, be), (5, ga)):
        if lo:
            coef[:, 2, lo], coef[:, 3, lo] = -v[2][:, 0], (v[0] * a12)[:, 0]
            lo += 1
        coef[:, 0, lo], coef[:, 1, lo] = -v[0][:, 0], -v[1][:, 0]
        coef[:, 0, lo + 1], coef[:, 1, lo + 1] = v[1][:, 0], -v[0][:, 0]
    return coef, al[0] * a12 - al[2] * y2


def _dense(shape: _Shape, y: tuple, n_samples: int, ordered: bool):
    """Sample index k (B, N), offset (cells) of the interpolated minimum and the estimated squared distance at k.

    The G sample distances of every waypoint are batched matmuls of [y, 1] with the design's
    coefficients and its 8 sample features (:func:`_sample_coefficients`, :func:`_sample_features`), in blocks of
    _CHUNK designs; argmin (or the ordered dynamic program), then :func:`_sample_vertex` on k - 2 .. k + 2.
    """
    grid = _grid(n_samples)
    b, n = y[0].shape
    coef, const = _sample_coefficients(shape, y)
    y4 = np.empty((b, n, 4))
    y4[..., 0], y4[..., 1], y4[..., 2], y4[..., 3] = y[0], y[1], y[2], 1.0
    k_best = np.empty((b, n), dtype=np.intp)
    near = np.empty((b, n, 5))
    cs, h = _grid_features(grid)
    # the design's 4 x G sample matrix coef @ features = coef[:2] @ cs + inv * (coef[2:] @ h), two
    # 2-D products per block (blocks keep them small: a whole-batch product is 15x slower here, as
    # BLAS threads it on a busy machine), then [y, 1] @ it: the shifted distances (m, N, G)
    coef_h = np.ascontiguousarray(coef[:, :, 2:])
    coef_cs = np.ascontiguousarray(coef[:, :, :2])
    base = (np.arange(min(b, _CHUNK) * n) * n_samples)[:, None]
    shifts = np.arange(-2, 3)
    for lo in range(0, b, _CHUNK):
        sl = slice(lo, lo + _CHUNK)
        d2 = shape.d2[sl]
        m = len(d2)
        inv = d2 * grid.sh2  # (m, G)
        inv += grid.ch2
        np.maximum(inv, _TINY, out=inv)
        np.reciprocal(inv, out=inv)
        mat = np.matmul(coef_h[sl].reshape(4 * m, 6), h).reshape(m, 4, n_samples)
        mat *= inv[:, None, :]
        mat += np.matmul(coef_cs[sl].reshape(4 * m, 2), cs).reshape(m, 4, n_samples)
        sc = np.matmul(y4[sl], mat)
        k = _ordered_indices(sc) if ordered else np.argmin(sc, axis=-1)
        k_best[sl] = k
        idx = k.reshape(-1, 1) + shifts
        if n_samples & (n_samples - 1):
            idx %= n_samples
        else:  # a power of two: the wrap is a mask
            idx &= n_samples - 1
        idx += base[: m * n]
        near[sl] = np.take(sc, idx).reshape(m, n, 5)
    fm2, fm1, f0, fp1, fp2 = np.moveaxis(near, -1, 0)
    off = _sample_vertex(fm2, fm1, f0, fp1, fp2)
    y0, y1, y2 = y
    d_sample = 2.0 * (f0 + const) + (y0 * y0 + y1 * y1 + y2 * y2) + shape.k0
    return k_best, off, d_sample


def _sample_vertex(fm2, fm1, f0, fp1, fp2):
    """Offset (in sample cells, |.| <= 1/2) of the minimum near sample k, from the samples k - 2 .. k + 2.

    The vertex of the parabola through k - 1, k, k + 1 (0 where it opens downward), then one
    Newton step on the quartic through all five (where it is convex): the start then lies about
    5e-6 rad from the nearest point instead of 7e-4 (medians, 4096 x 8 random phases), so the two
    Newton steps on theta1 end in the quadratic regime and 4 % of the phases need a third, not 48 %
    (a second step on the quartic gains nothing measurable).
    """
    curv = fm1 - 2.0 * f0 + fp1
    x = 0.5 * (fm1 - fp1) / np.maximum(curv, 1e-30)
    np.clip(x, -0.5, 0.5, out=x)
    x = np.where(curv > 0.0, x, 0.0)
    # q(x) = f0 + a x + b x^2 / 2 + c x^3 / 6 + d x^4 / 24 interpolates the five samples
    a = (fm2 - fp2 + 8.0 * (fp1 - fm1)) / 12.0
    b = (16.0 * (fm1 + fp1) - 30.0 * f0 - fm2 - fp2) / 12.0
    c = 0.5 * (fp2 - fm2) + (fm1 - fp1)
    d = fm2 + fp2 - 4.0 * (fm1 + fp1) + 6.0 * f0
    qpp = b + x * (c + 0.5 * d * x)
    qp = a + x * (b + x * (0.5 * c + d * x / 6.0))
    convex = qpp > 0.0
    step = qp / np.where(convex, qpp, 1.0)
    return np.where(convex, np.clip(x - step, -0.5, 0.5), x)


def _newton_sums(sh: _Shape, theta, y0, y1, y2):
    """(r.p', p'.p' + r.p'', p'.p') at phases theta, r = p - y, derivatives in theta1 (:func:`_newton_terms`).

    The same quantities in fewer passes: in the rotating frame m = Rz^T p, z = Rz^T y, r = m - z,
    with m = k + M (cos theta2, sin theta2) (:class:`_Shape`), m_theta2 = (-f, ca e, sa e),
    J = Rz'(0), t1 = theta2', t2 = theta2'' and w = ca r1 + sa r2:
    r.p' = r.Jm + t1 r.m_theta2, r.p'' = r.JJm + 2 t1 r.J m_theta2 + t1^2 r.m_theta2theta2 + t2 r.m_theta2,
    |p'|^2 = |m0, m1|^2 + 2 t1 (f m1 + ca e m0) + t1^2 (A^2 + u1^2) (e^2 + f^2 = A^2 + u1^2).
    Constants broadcast against theta: (B, 1) columns with (B, N) phases, or (M,) rows with (M,).
    """
    half = 0.5 * theta
    ch, sn = np.cos(half), np.sin(half)
    chh = ch * ch
    shh = sn * sn
    sc = sn * ch
    c1 = chh - shh
    s1 = 2.0 * sc
    dsh2 = sh.d2 * shh
    inv = dsh2 + chh
    np.maximum(inv, _TINY, out=inv)
    np.reciprocal(inv, out=inv)
    c2 = dsh2 - chh
    c2 *= inv
    t1 = sh.d * inv  # -theta2'
    s2 = t1 * s1
    np.negative(t1, out=t1)
    t2 = sh.omd2 * sc
    t2 *= inv
    t2 *= t1  # theta2'' = d (d^2 - 1) sh ch / g^2
    e = sh.big_a * c2
    e -= sh.u1 * s2
    f = sh.big_a * s2
    f += sh.u1 * c2
    m0 = e + sh.a12
    m1 = sh.ca * f
    m1 += sh.k1
    r2 = sh.sa * f
    r2 += sh.k2
    r2 -= y2
    r0 = c1 * y0
    r0 += s1 * y1
    np.subtract(m0, r0, out=r0)
    r1 = c1 * y1
    r1 -= s1 * y0
    np.subtract(m1, r1, out=r1)
    w = sh.ca * r1
    w += sh.sa * r2
    cae = sh.ca * e
    b_ = e * w
    b_ -= f * r0  # r.m_theta2
    grad = r1 * m0
    grad -= r0 * m1
    grad += t1 * b_
    # r.p'' = -(r0 m0 + r1 m1) - 2 t1 (ca e r0 + f r1) - t1^2 (e r0 + f w) + t2 r.m_theta2
    tt = t1 * t1
    hess = t2 * b_
    hess -= r0 * m0
    hess -= r1 * m1
    x = cae * r0
    x += f * r1
    x *= 2.0 * t1
    hess -= x
    x = e * r0
    x += f * w
    x *= tt
    hess -= x
    gn = m0 * m0
    gn += m1 * m1
    x = f * m1
    x += cae * m0
    x *= 2.0 * t1
    gn += x
    gn += tt * sh.nu2
    hess += gn
    return grad, hess, gn


def _points(sh: _Shape, theta):
    """Base-frame curve points (p0, p1, p2) at phases theta (constants broadcast as in :func:`_newton_sums`)."""
    half = 0.5 * theta
    ch, sn = np.cos(half), np.sin(half)
    return _points_trig(sh, ch * ch - sn * sn, 2.0 * sn * ch, ch, sn)


def _points_trig(sh: _Shape, c1, s1, ch, sn):
    chh = ch * ch
    dsh2 = sh.d2 * (sn * sn)
    inv = dsh2 + chh
    np.maximum(inv, _TINY, out=inv)
    np.reciprocal(inv, out=inv)
    c2 = dsh2 - chh
    c2 *= inv
    s2 = sh.d * s1
    s2 *= inv
    e = sh.big_a * c2
    e -= sh.u1 * s2
    f = sh.big_a * s2
    f += sh.u1 * c2
    m0 = e + sh.a12
    m1 = sh.ca * f
    m1 += sh.k1
    m2 = sh.sa * f
    m2 += sh.k2
    p0 = c1 * m0
    p0 -= s1 * m1
    p1 = s1 * m0
    p1 += c1 * m1
    return p0, p1, m2


def _newton_step(grad, hess, gn):
    """Newton step, or Gauss-Newton where the Hessian is not positive (not at a minimum yet)."""
    h = np.where(hess > 1e-3 * gn, hess, gn)
    np.maximum(h, _TINY, out=h)
    step = np.divide(grad, h, out=h)
    return np.negative(step, out=step)


_POLISH = 6  # extra Newton steps at most, only where the phase has not converged
_CONVERGED = 1e-12  # rad: a Newton step below this leaves a distance error of ~ |p'| 1e-12
_PREDICTED = 1e-15  # rad: a predicted next step below this (the round-off of theta, 2 pi eps) is not taken
_CONTRACTION = 1e-3  # |last step| / |step before| at most, for the prediction to be trusted
_GATHER = 0.5  # step the whole batch while more phases than this fraction still move


def _newton_update(shape, theta, y0, y1, y2, start, cell):
    """One clipped Newton step: (new theta, |step|, pure) with pure = a Newton (not Gauss-Newton) step
    that the cell did not clip (only such steps converge quadratically)."""
    grad, hess, gn = _newton_sums(shape, theta, y0, y1, y2)
    pure = hess > 1e-3 * gn
    new = theta + _newton_step(grad, hess, gn)
    new -= start
    pure &= np.abs(new) < cell
    np.clip(new, -cell, cell, out=new)
    new += start
    step = np.abs(new - theta)
    return new, step, pure


def _moving(step, prev, pure):
    """Phases that need another step: the last step exceeded 1e-12 rad, and quadratic convergence
    does not predict the next one below 1e-15 rad. Two pure Newton steps with |d_k| <= 1e-3 |d_k-1|
    are in the quadratic regime, e_k+1 = M e_k^2 with M ~ d_k / d_k-1^2, so the next step is about
    d_k^3 / d_k-1^2 (measured at 4096 x 8 random phases: where this stops, the step it skips is
    <= 2e-14 rad, the round-off of evaluating the step; own-waypoint fits stay <= 1.3e-14)."""
    moving = step > _CONVERGED
    if prev is not None:
        s3 = step * step * step
        moving &= ~(pure & (step <= _CONTRACTION * prev) & (s3 <= _PREDICTED * prev * prev))
    return moving


def _free_phases(shape: _Shape, y: tuple, n_samples: int, newton_steps: int, ordered: bool):
    """(theta (B, N) in [0, 2 pi), base-frame points (p0, p1, p2), each (B, N)) nearest each waypoint.

    Dense samples (:func:`_dense`), the vertex of the interpolant through the best sample and its neighbours,
    then ``newton_steps`` Newton steps on every phase, each phase kept within one sample cell of its
    start, then up to ``_POLISH`` more for the phases still moving (:func:`_moving`; the whole batch
    while they are many, gathered once they are few). The sample wins where it is nearer.
    """
    y0, y1, y2 = y
    k, off, d_sample = _dense(shape, y, n_samples, ordered)
    grid = _grid(n_samples)
    cell = _TWO_PI / n_samples
    start = grid.theta[k] + off * cell
    theta, step, prev, pure, pure_last = start, None, None, None, None
    for _ in range(newton_steps):
        theta, new_step, new_pure = _newton_update(shape, theta, y0, y1, y2, start, cell)
        prev, step = step, new_step
        pure = new_pure if pure_last is None else new_pure & pure_last
        pure_last = new_pure
    if step is not None:
        theta = _polish(shape, y, start, theta, step, prev, pure, pure_last, cell)
    p0, p1, p2 = _points(shape, theta)
    d = (p0 - y0) ** 2 + (p1 - y1) ** 2 + (p2 - y2) ** 2
    # the sample's distance from the matmul is exact to a few ulps of |y|^2 + |p|^2 (a sum of
    # terms of that size); only where Newton is not nearer by far more is the sample recomputed exactly
    cand = d > d_sample - 1e-12 * (1.0 + y0 * y0 + y1 * y1 + y2 * y2 + shape.kk)
    if cand.any():
        rows, cols = np.nonzero(cand)
        kc = k[rows, cols]
        sub = shape.take(rows)
        q0, q1, q2 = _points_trig(sub, grid.c1[kc], grid.s1[kc], grid.ch[kc], grid.sh[kc])
        yc0, yc1, yc2 = y0[rows, cols], y1[rows, cols], y2[rows, cols]
        worse = d[rows, cols] > (q0 - yc0) ** 2 + (q1 - yc1) ** 2 + (q2 - yc2) ** 2
        if worse.any():
            r, c = rows[worse], cols[worse]
            theta = theta.copy()
            theta[r, c] = grid.theta[kc[worse]]
            p0[r, c], p1[r, c], p2[r, c] = q0[worse], q1[worse], q2[worse]
    return np.mod(theta, _TWO_PI), (p0, p1, p2)


def _polish(shape, y, start, theta, step, prev, pure, pure_last, cell):
    """Up to ``_POLISH`` more steps on the phases still moving; ``pure``: the last two steps were pure.

    While most phases move, the whole batch steps (the converged ones keep their value); then the
    moving ones are gathered once into flat arrays that shrink as phases converge, and scattered back.
    """
    y0, y1, y2 = y
    theta = theta.copy()
    todo, done = None, 0
    for done in range(_POLISH):  # noqa: B007  (the count carries on below)
        todo = _moving(step, prev, pure)
        if np.count_nonzero(todo) <= _GATHER * todo.size:
            break
        new, new_step, new_pure = _newton_update(shape, theta, y0, y1, y2, start, cell)
        np.copyto(theta, new, where=todo)
        prev = np.where(todo, step, 0.0)
        step = np.where(todo, new_step, 0.0)
        pure = np.where(todo, new_pure & pure_last, pure)
        pure_last = np.where(todo, new_pure, pure_last)
    else:
        return theta
    rows, cols = np.nonzero(todo)
    if not len(rows):
        return theta
    sub = shape.take(rows)
    th, st = theta[rows, cols], start[rows, cols]
    z0, z1, z2 = y0[rows, cols], y1[rows, cols], y2[rows, cols]
    last, pl = step[rows, cols], pure_last[rows, cols]
    active = np.arange(len(rows))  # positions in the gathered arrays that still move
    for _ in range(done, _POLISH):
        new, new_step, new_pure = _newton_update(sub, th[active], z0, z1, z2, st[active], cell)
        th[active] = new
        keep = _moving(new_step, last, new_pure & pl)
        if not keep.any():
            break
        active, last, pl = active[keep], new_step[keep], new_pure[keep]
        sub = sub._map(lambda v, keep=keep: v[keep])
        z0, z1, z2 = z0[keep], z1[keep], z2[keep]
    theta[rows, cols] = th
    return theta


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


# -- one design, lean (the environment's hot path) ---------------------------------------------------


def _rotation_one(r0: float, r1: float, r2: float) -> tuple:
    """:func:`rotation_matrix` of one rotation vector, as a row-major 9-tuple of floats (same formulas)."""
    t2 = r0 * r0 + r1 * r1 + r2 * r2
    t = math.sqrt(t2)
    if t < 0.1:
        a = 1 - t2 / 6 * (1 - t2 / 20 * (1 - t2 / 42 * (1 - t2 / 72)))
        b = 0.5 * (1 - t2 / 12 * (1 - t2 / 30 * (1 - t2 / 56 * (1 - t2 / 90))))
    else:
        half = 0.5 * t
        a = math.sin(t) / t
        b = 0.5 * (math.sin(half) / half) ** 2
    diag = 1.0 - b * (r0 * r0 + r1 * r1 + r2 * r2)
    br0, br1, br2 = b * r0, b * r1, b * r2
    ar0, ar1, ar2 = a * r0, a * r1, a * r2
    return (
        diag + br0 * r0,
        br0 * r1 - ar2,
        br0 * r2 + ar1,
        br0 * r1 + ar2,
        diag + br1 * r1,
        br1 * r2 - ar0,
        br0 * r2 - ar1,
        br1 * r2 + ar0,
        diag + br2 * r2,
    )


def _penalty_one(a12: float, alpha12: float) -> float:
    """:func:`feasibility`'s excess of one design (0.0 exactly when feasible)."""
    if not 0.0 < a12 < 1.0:
        return _OUT_OF_DOMAIN + abs(a12 - min(max(a12, 0.0), 1.0))
    ratio = abs((1.0 - a12) / a12 * math.sin(alpha12))
    return min(max(ratio - 1.0, 0.0), _EXCESS_CAP)


def fit_one(x, waypoints, timing: str = "free", frame: str = "world", *, delta=None, rho=None) -> PathFit:
    """:func:`fit` of one flat design (12,) against one waypoint set (N, 3): the same numbers, faster.

    ``timing="free"`` runs a lean single-design path (the dense samples as one small matmul, the Newton
    steps and the stopping rule of :func:`fit` per waypoint in scalar arithmetic, no re-validation of
    the design); the other timings call :func:`fit`. Fits agree with :func:`fit` to round-off
    (tests/test_path.py checks 1e-12 relative over random designs). ``rho`` (the waypoints' RMS
    radius, :func:`waypoint_radius`) may be passed to skip recomputing it. Inputs are trusted to be
    finite and of the right shapes (this is the hot path; :func:`fit` validates).
    """
    if timing != "free" or frame not in FRAMES:
        kw = {} if delta is None else {"delta": delta}
        return fit(x, waypoints, timing, frame, **kw)
    x = np.asarray(x, dtype=np.float64)
    w = np.asarray(waypoints, dtype=np.float64)
    n = len(w)
    rho = float(waypoint_radius(w)) if rho is None else float(rho)
    if not rho > 0.0:
        raise ValueError("waypoints must not all coincide (rho = 0): the relative fit is undefined")
    a12, alpha12 = float(x[0]), float(x[1])
    excess = _penalty_one(a12, alpha12)
    if excess != 0.0:
        return PathFit(
            fit=np.float64(INFEASIBLE_FIT + excess),
            feasible=np.bool_(False),
            theta=np.zeros(n),
            residuals=np.zeros((n, 3)),
            rho=np.float64(rho),
        )
    # the constants of _Shape, as floats
    a23 = 1.0 - a12
    ca, sa = math.cos(alpha12), math.sin(alpha12)
    beta = math.asin(min(max(a23 / a12 * sa, -1.0), 1.0))
    cb, sb = math.cos(beta), math.sin(beta)
    d = a23 * ca - a12 * cb
    q0, q1, q2 = float(x[3]), float(x[4]), float(x[5])
    u1 = cb * q1 - sb * q2
    u2 = sb * q1 + cb * q2
    big_a = a23 + q0
    d2 = d * d
    omd2 = 1.0 - d2
    k1, k2 = -sa * u2, ca * u2
    nu2 = big_a * big_a + u1 * u1
    k0 = nu2 + u2 * u2 - a12 * a12
    kk = nu2 + u2 * u2 + a12 * a12
    if frame == "world":
        s = math.exp(float(x[2]))
        rot = _rotation_one(float(x[6]), float(x[7]), float(x[8]))
        t = x[9:12]
    else:
        s, rot, t = 1.0, (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0), np.zeros(3)
    rot_m = np.array(rot).reshape(3, 3)
    ys = ((w - t) @ (rot_m / s)).tolist()  # y_i = sum_j (w - t)_j R_ji / s
    sr = [s * v for v in rot]
    # dense samples: the 4 x G sample matrix of _dense, then [y, 1] @ it
    grid = _grid(N_SAMPLES)
    cs, h = _grid_features(grid)
    al0, al1, al2 = a12 + big_a, ca * u1 + k1, sa * u1 + k2
    be0, be1, be2 = -2.0 * big_a, -2.0 * ca * u1, -2.0 * sa * u1
    ga0, ga1, ga2 = -u1 * d, ca * big_a * d, sa * big_a * d
    coef_cs = np.array([[-al0, al1], [-al1, -al0], [0.0, 0.0], [0.0, 0.0]])
    coef_h = np.array(
        [
            [0.0, -be0, be1, 0.0, -ga0, ga1],
            [0.0, -be1, -be0, 0.0, -ga1, -ga0],
            [-be2, 0.0, 0.0, -ga2, 0.0, 0.0],
            [be0 * a12, 0.0, 0.0, ga0 * a12, 0.0, 0.0],
        ]
    )
    inv = 1.0 / (d2 * grid.sh2 + grid.ch2)  # >= cos^2(theta1 / 2) > 1e-33 on the grid: no floor needed
    mat = coef_h @ h
    mat *= inv
    mat += coef_cs @ cs
    sc = np.array(ys) @ mat[:3]
    sc += mat[3]
    ks = np.argmin(sc, axis=1).tolist()
    scl = sc.tolist()
    g = N_SAMPLES
    mask = g - 1 if not g & (g - 1) else None
    thetas, tabs = grid.theta, (grid.c1, grid.s1, grid.ch, grid.sh)
    cell = _TWO_PI / g
    cos, sin = math.cos, math.sin
    theta_out, res, sq = [], [], 0.0
    for j in range(n):
        y0, y1, y2 = ys[j]
        kj = ks[j]
        row = scl[j]
        if mask is None:
            fm2, fm1, f0, fp1, fp2 = (row[(kj + i) % g] for i in (-2, -1, 0, 1, 2))
        else:
            fm2, fm1, f0, fp1, fp2 = (
                row[(kj - 2) & mask],
                row[(kj - 1) & mask],
                row[kj],
                row[(kj + 1) & mask],
                row[(kj + 2) & mask],
            )
        # _sample_vertex
        curv = fm1 - 2.0 * f0 + fp1
        xo = 0.0
        if curv > 0.0:
            xo = 0.5 * (fm1 - fp1) / (curv if curv > 1e-30 else 1e-30)
            xo = -0.5 if xo < -0.5 else (0.5 if xo > 0.5 else xo)
        qb = (16.0 * (fm1 + fp1) - 30.0 * f0 - fm2 - fp2) / 12.0
        qc = 0.5 * (fp2 - fm2) + (fm1 - fp1)
        qd = fm2 + fp2 - 4.0 * (fm1 + fp1) + 6.0 * f0
        qpp = qb + xo * (qc + 0.5 * qd * xo)
        if qpp > 0.0:
            qa = (fm2 - fp2 + 8.0 * (fp1 - fm1)) / 12.0
            qp = qa + xo * (qb + xo * (0.5 * qc + qd * xo / 6.0))
            xo -= qp / qpp
            xo = -0.5 if xo < -0.5 else (0.5 if xo > 0.5 else xo)
        start = float(thetas[kj]) + xo * cell
        th = start
        step = prev = None
        pure = pure_last = True
        for i in range(NEWTON_STEPS + _POLISH):
            if i >= NEWTON_STEPS and not _moving_one(step, prev, pure):
                break
            # _newton_sums / _newton_update, one phase
            half = 0.5 * th
            ch, sn = cos(half), sin(half)
            chh, shh, scs = ch * ch, sn * sn, sn * ch
            c1, s1 = chh - shh, 2.0 * scs
            dsh2 = d2 * shh
            ginv = 1.0 / (dsh2 + chh)  # >= cos^2(theta / 2) > 0 (no double makes it 0): the floor is moot
            c2 = (dsh2 - chh) * ginv
            t1 = d * ginv
            s2 = t1 * s1
            t1 = -t1
            t2 = omd2 * scs * ginv * t1
            e = big_a * c2 - u1 * s2
            f = big_a * s2 + u1 * c2
            m0 = e + a12
            m1 = ca * f + k1
            r2 = sa * f + k2 - y2
            r0 = m0 - (c1 * y0 + s1 * y1)
            r1 = m1 - (c1 * y1 - s1 * y0)
            wv = ca * r1 + sa * r2
            cae = ca * e
            bm = e * wv - f * r0
            grad = r1 * m0 - r0 * m1 + t1 * bm
            tt = t1 * t1
            t12 = 2.0 * t1
            hess = t2 * bm - r0 * m0 - r1 * m1 - (cae * r0 + f * r1) * t12 - (e * r0 + f * wv) * tt
            gn = m0 * m0 + m1 * m1 + (f * m1 + cae * m0) * t12 + tt * nu2
            hess += gn
            ok = hess > 1e-3 * gn
            hh = hess if ok else gn
            new = th + -(grad / (hh if hh > _TINY else _TINY)) - start
            if new < -cell:
                new, ok = -cell, False
            elif new > cell:
                new, ok = cell, False
            elif new == -cell or new == cell:
                ok = False
            new += start
            prev, step = step, abs(new - th)
            pure, pure_last = ok and pure_last, ok
            th = new
        # the curve point (_points_trig) and the sample check of _free_phases
        p0, p1, p2 = _point_one(th, a12, big_a, u1, ca, sa, k1, k2, d, d2)
        dd = (p0 - y0) ** 2 + (p1 - y1) ** 2 + (p2 - y2) ** 2
        yy = y0 * y0 + y1 * y1 + y2 * y2
        if dd > 2.0 * (f0 + (al0 * a12 - al2 * y2)) + yy + k0 - 1e-12 * (1.0 + yy + kk):
            trig = tuple(float(tab[kj]) for tab in tabs)
            q = _point_one(None, a12, big_a, u1, ca, sa, k1, k2, d, d2, trig)
            if dd > (q[0] - y0) ** 2 + (q[1] - y1) ** 2 + (q[2] - y2) ** 2:
                th, (p0, p1, p2) = float(thetas[kj]), q
        theta_out.append(th % _TWO_PI)
        # the world residual s R (p - y), as _fit_flat sums it
        r0, r1, r2 = p0 - y0, p1 - y1, p2 - y2
        e0 = r0 * sr[0] + r1 * sr[1] + r2 * sr[2]
        e1 = r0 * sr[3] + r1 * sr[4] + r2 * sr[5]
        e2 = r0 * sr[6] + r1 * sr[7] + r2 * sr[8]
        res.append((e0, e1, e2))
        sq += e0 * e0 + e1 * e1 + e2 * e2
    return PathFit(
        fit=np.float64(math.sqrt(sq / n) / rho),
        feasible=np.bool_(True),
        theta=np.array(theta_out),
        residuals=np.array(res),
        rho=np.float64(rho),
    )


_SHIFTS5 = np.arange(-2, 3)


def _moving_one(step, prev, pure) -> bool:
    """:func:`_moving` of one phase."""
    if step is None:
        return True
    if not step > _CONVERGED:
        return False
    return prev is None or not (pure and step <= _CONTRACTION * prev and step * step * step <= _PREDICTED * prev * prev)


def _point_one(th, a12, big_a, u1, ca, sa, k1, k2, d, d2, trig=None):
    """:func:`_points_trig` of one phase (or of the tables ``trig`` = (c1, s1, ch, sh))."""
    if trig is None:
        half = 0.5 * th
        ch, sn = math.cos(half), math.sin(half)
        c1, s1 = ch * ch - sn * sn, 2.0 * sn * ch
    else:
        c1, s1, ch, sn = trig
    chh = ch * ch
    dsh2 = d2 * (sn * sn)
    inv = 1.0 / max(dsh2 + chh, _TINY)
    c2 = (dsh2 - chh) * inv
    s2 = d * s1 * inv
    e = big_a * c2 - u1 * s2
    f = big_a * s2 + u1 * c2
    m0 = e + a12
    m1 = ca * f + k1
    return (c1 * m0 - s1 * m1, s1 * m0 + c1 * m1, sa * f + k2)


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
    b, n = theta.shape
    loc = np.empty((b, 3, 6, n))  # (design, xyz, column, waypoint) in the rotating frame
    for c, col in enumerate(cols[:3]):
        for i in range(3):
            loc[:, i, c] = col[i]
    # d m / d q = (d m / d u) Rx(alpha23): u = Rx(alpha23) q
    du0, du1, du2 = cols[3:]
    for i in range(3):
        loc[:, i, 3] = du0[i]
        loc[:, i, 4] = du1[i] * cb + du2[i] * sb
        loc[:, i, 5] = du2[i] * cb - du1[i] * sb
    # rotate by Rz(theta1) into the base frame, then by s R into the world: one matmul per design
    c1e, s1e = c1[:, None], s1[:, None]
    lx, ly = loc[:, 0], loc[:, 1]
    base = np.empty_like(loc)
    np.multiply(c1e, lx, out=base[:, 0])
    base[:, 0] -= s1e * ly
    np.multiply(s1e, lx, out=base[:, 1])
    base[:, 1] += c1e * ly
    base[:, 2] = loc[:, 2]
    sr = s[:, :, None] * rot  # (B, 3, 3)
    world = np.matmul(sr, base.reshape(b, 3, 6 * n)).reshape(b, 3, 6, n)
    jac = np.empty((b, n, 3, 12)) if frame == "world" else np.zeros((b, n, 3, 12))  # world: every entry written
    jt = jac.transpose(0, 2, 3, 1)  # (design, xyz, column, waypoint) view
    jt[:, :, 0:2] = world[:, :, 1:3]
    jt[:, :, 3:6] = world[:, :, 3:6]
    if frame == "world":
        # dw/dlog s = v = s R p; dw/dr = -s R [p]x J_r = -[v]x Q with Q = R J_r (R [p]x = [R p]x R)
        v = np.matmul(p, sr.transpose(0, 2, 1))  # (B, N, 3)
        jac[..., 2] = v
        qm = np.matmul(rot, _right_jacobian(rotvec))
        v0, v1, v2 = v[..., 0], v[..., 1], v[..., 2]
        for j in range(3):
            q0, q1, q2 = qm[:, 0, j : j + 1], qm[:, 1, j : j + 1], qm[:, 2, j : j + 1]
            jac[..., 0, 6 + j] = q1 * v2 - q2 * v1  # (Q_j x v)
            jac[..., 1, 6 + j] = q2 * v0 - q0 * v2
            jac[..., 2, 6 + j] = q0 * v1 - q1 * v0
        jac[..., 9:12] = np.eye(3)
    return jac, np.ascontiguousarray(world[:, :, 0].transpose(0, 2, 1))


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
