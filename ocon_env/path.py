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
On the small batches of a least-squares solver the cost is the count of numpy calls, not their size,
so :func:`fit` scores a batch with B (N + 10) <= 48 (free or ordered timing) design by design in that
scalar arithmetic, and larger ones with every per-phase quantity one flat array over the B N phases
(the per-design constants expanded to it once); the two agree to round-off (tests/test_path.py).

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


class _Rows:
    """Named rows of one array: ``r.d2`` is ``r.rows[0]`` and so on. Per-design constants and per-phase
    state live this way so that one fancy index expands or gathers all of them (:meth:`take`): on the
    small batches of a least-squares solver, the count of numpy calls, not their size, is the cost."""

    def __init__(self, names: tuple, rows: np.ndarray):
        self.names, self.rows = names, rows
        self.__dict__.update(zip(names, rows, strict=True))

    def take(self, idx) -> _Rows:
        """The same rows at columns ``idx`` (an index array, or a mask)."""
        return _Rows(self.names, self.rows[:, idx])

    def broadcast(self, extra: int) -> _Rows:
        """Views with ``extra`` unit axes appended, to broadcast against arrays of that many more dimensions."""
        return _Rows(self.names, self.rows[(...,) + (None,) * extra])


_SHAPE_ROWS = ("d2", "d", "omd2", "big_a", "u1", "a12", "ca", "sa", "k1", "k2", "nu2")  # what a curve point reads
_SHAPE_ROWS += ("cb", "sb", "u2", "a23", "k0", "kk")
_N_CURVE = 11  # the first rows: what a curve point and a Newton step read
_PHASE_ROWS = _SHAPE_ROWS[:_N_CURVE] + ("y0", "y1", "y2", "start")


def _shape(a12, alpha12, q) -> _Rows:
    """Per-design constants of the base-frame curve (module docstring), rows (17, B) from feasible a12,
    alpha12 (B,) and q (B, 3): m = k + M (cos theta2, sin theta2) with k = (a12, k1, k2) and the columns of M of
    squared length nu2; |m|^2 = k0 + 2 a12 m0, and kk bounds its round-off."""
    rows = np.empty((len(_SHAPE_ROWS), len(a12)))
    d2, d, omd2, big_a, u1, a12_, ca, sa, k1, k2, nu2, cb, sb, u2, a23, k0, kk = rows
    a12_[...] = a12
    np.subtract(1.0, a12, out=a23)
    np.cos(alpha12, out=ca)
    np.sin(alpha12, out=sa)
    beta = np.arcsin(a23 / a12 * sa)  # |.| <= 1: the designs are feasible
    np.cos(beta, out=cb)
    np.sin(beta, out=sb)
    np.subtract(a23 * ca, a12 * cb, out=d)
    q0, q1, q2 = q[:, 0], q[:, 1], q[:, 2]
    np.subtract(cb * q1, sb * q2, out=u1)
    np.add(sb * q1, cb * q2, out=u2)
    np.add(a23, q0, out=big_a)
    np.multiply(d, d, out=d2)
    np.subtract(1.0, d2, out=omd2)
    np.multiply(-sa, u2, out=k1)
    np.multiply(ca, u2, out=k2)
    np.add(big_a * big_a, u1 * u1, out=nu2)
    u22, a2 = u2 * u2, a12 * a12
    np.subtract(nu2 + u22, a2, out=k0)
    np.add(nu2 + u22, a2, out=kk)
    return _Rows(_SHAPE_ROWS, rows)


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


def _all_feasible(x: np.ndarray) -> bool:
    """Whether every flat design (B, 12) is feasible (:func:`feasibility`'s excess is 0 exactly when
    0 < a12 < 1 and |(a23/a12) sin alpha12| <= 1), in a few calls."""
    a12 = x[:, 0]
    if not ((a12 > 0.0) & (a12 < 1.0)).all():
        return False
    return bool((np.abs((1.0 - a12) / a12 * np.sin(x[:, 1])) <= 1.0).all())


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
    """rho (...): RMS distance of the waypoints (..., N, 3) to their centroid (its bits enter the
    generated problem sets, :mod:`ocon_env.path_data`, whose content hashes are recorded)."""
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
    x = designs if _ready(designs, 12) else as_vectors(designs)
    w = waypoints if _ready(waypoints, 3) else as_finite("waypoints", waypoints)
    last_dim("waypoints", w, 3)
    if w.ndim < 2:
        raise ValueError(f"waypoints must have shape (..., N, 3), got {w.shape}")
    n = w.shape[-2]
    if timing == "ordered" and n < 2:
        raise ValueError("ordered timing needs at least 2 waypoints")
    if (delta is not None) != (timing == "timed"):
        raise ValueError("delta (the prescribed theta1 offsets) is required for timing='timed' and only then")
    x_batch, w_batch = x.shape[:-1], w.shape[:-2]
    if x_batch == w_batch:
        batch = x_batch
    else:
        try:
            batch = np.broadcast_shapes(x_batch, w_batch)
        except ValueError:
            raise ValueError(f"designs {x.shape} and waypoints {w.shape} do not broadcast") from None
    rho = waypoint_radius(w)
    if not (rho > 0.0).all():
        raise ValueError("waypoints must not all coincide (rho = 0): the relative fit is undefined")
    xb = (x if x_batch == batch else np.broadcast_to(x, batch + (12,))).reshape(-1, 12)
    wb = (w if w_batch == batch else np.broadcast_to(w, batch + (n, 3))).reshape(-1, n, 3)
    rho = (rho if w_batch == batch else np.broadcast_to(rho, batch)).reshape(-1)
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


def _ready(value, size: int) -> bool:
    """Whether ``value`` is already a finite float64 array (..., size) (the solvers' case: no conversion)."""
    return (
        type(value) is np.ndarray
        and value.dtype == np.float64
        and value.ndim > 0
        and value.shape[-1] == size
        and bool(np.isfinite(value).all())
    )


_CHUNK = 256  # designs per block of the dense search: its (B, 64, N) temporaries stay in L2


def _fit_flat(x, w, rho, timing, frame, delta, want_jac, n_samples, newton_steps) -> dict:
    """The scorer on flat inputs: x (B, 12), w (B, N, 3), rho (B,).

    Every per-phase array is flat (M = B N,) and the per-design constants are expanded to it once
    (:class:`_Rows`): elementwise calls on equal shapes cost a third of broadcast ones on small arrays.
    """
    b, n = w.shape[:2]
    if timing != "timed" and n_samples == N_SAMPLES and newton_steps == NEWTON_STEPS and b * (n + 10) <= _SCALAR_SIZE:
        return _fit_small(x, w, rho, timing == "ordered", frame, want_jac)
    feasible = excess = None
    if not _all_feasible(x):  # evaluate a harmless shape in place of infeasible ones, overwritten below
        feasible, excess = feasibility(x)
        x = x.copy()
        x[~feasible, 0:2] = _DUMMY_SHAPE
    shape = _shape(x[:, 0], x[:, 1], x[:, 3:6])
    world = frame == "world"
    # waypoints in the base frame, normalized units, y = R^T (w - t) / s, with a 1 appended (the dense search's input)
    y4 = np.empty((b, n, 4))
    y4[..., 3] = 1.0
    if world:
        s = np.exp(x[:, 2])
        rot, jl = _rotations(x[:, 6:9], want_jac)
        np.matmul(w - x[:, None, 9:12], rot / s[:, None, None], out=y4[..., :3])
        sr = rot * s[:, None, None]
    else:
        y4[..., :3] = w
        sr = jl = None
    ph = np.empty((len(_PHASE_ROWS), b * n))
    ph[:_N_CURVE].reshape(_N_CURVE, b, n)[...] = shape.rows[:_N_CURVE, :, None]  # each design's, per phase
    ph[_N_CURVE : _N_CURVE + 3] = y4[..., :3].reshape(-1, 3).T
    ph = _Rows(_PHASE_ROWS, ph)
    phase = None
    if timing == "timed":
        theta, phase, pts = _timed_phases(shape, ph, y4, delta, n_samples, newton_steps)
    else:
        theta, pts = _free_phases(shape, ph, y4, n_samples, newton_steps, ordered=timing == "ordered")
    # residuals in the world: s R (p - y); distances scale by s
    r = (pts[:3] - ph.rows[_N_CURVE : _N_CURVE + 3]).T.reshape(b, n, 3)
    residuals = np.matmul(r, sr.transpose(0, 2, 1)) if world else np.ascontiguousarray(r)
    sq = residuals * residuals
    fit_value = np.sqrt(sq.reshape(b, -1).sum(axis=1) / n) / rho
    theta = theta.reshape(b, n)
    if feasible is None:
        feasible = np.ones(b, dtype=bool)
    else:
        bad = ~feasible
        fit_value = np.where(feasible, fit_value, INFEASIBLE_FIT + excess)
        theta = np.where(bad[:, None], 0.0, theta)
        residuals = np.where(bad[:, None, None], 0.0, residuals)
        if phase is not None:
            phase = np.where(bad, 0.0, phase)
    out = {"fit": fit_value, "feasible": feasible, "phase": phase, "theta": theta, "residuals": residuals}
    if want_jac:
        jac, jac_theta = _jacobian(shape, n, pts, sr, jl)
        jac, jac_theta = jac.reshape(b, n, 3, 12), jac_theta.reshape(b, n, 3)
        if not feasible.all():
            jac[~feasible] = 0.0
            jac_theta[~feasible] = 0.0
        out["jacobian"], out["jacobian_theta"] = jac, jac_theta
    return out


_SCALAR_SIZE = 48
"""Batches with B (N + 10) at most this (free or ordered timing, the default samples and steps) are scored
one design at a time in scalar arithmetic (:func:`_fit_one`), where that beats numpy's per-call cost
(measured: up to 3 designs at N = 3 or 6, 2 at N = 12, 1 at N = 20, with or without the Jacobian)."""


def _fit_small(x, w, rho, ordered, frame, want_jac) -> dict:
    """:func:`_fit_flat` by :func:`_fit_one` per design."""
    outs = [_fit_one(x[i], w[i], float(rho[i]), ordered, frame, want_jac) for i in range(len(x))]
    if len(outs) == 1:
        value, feasible, theta, residuals, jac, jac_theta = outs[0]
        out = {"fit": np.array([value]), "feasible": np.array([feasible]), "theta": theta[None]}
        out.update(residuals=residuals[None], jacobian=None if jac is None else jac[None])
        out["jacobian_theta"] = None if jac is None else jac_theta[None]
    else:
        cols = list(zip(*outs, strict=True))
        out = {"fit": np.array(cols[0]), "feasible": np.array(cols[1]), "theta": np.stack(cols[2])}
        out["residuals"] = np.stack(cols[3])
        out["jacobian"] = np.stack(cols[4]) if want_jac else None
        out["jacobian_theta"] = np.stack(cols[5]) if want_jac else None
    out["phase"] = None
    return out


_SKEW_AT = np.array([1, 2, 3, 5, 6, 7])  # the off-diagonal entries of a row-major 3 x 3 matrix
_SKEW_OF = np.array([2, 1, 2, 0, 1, 0])  # [r]x there is sign * r[_SKEW_OF]
_SKEW_SIGN = np.array([-1.0, 1.0, 1.0, -1.0, -1.0, 1.0])


def _rotations(r: np.ndarray, want_jl: bool):
    """(R, J_l) of rotation vectors r (B, 3): R = I + A [r]x + B [r]x^2 (:func:`rotation_matrix`'s
    formula) and, when asked, the left Jacobian J_l = R J_r = I + B [r]x + C [r]x^2 (else None), with
    [r]x^2 = r r^T - |r|^2 I. The coefficients are :func:`_rot_coeffs`' (its series only if some |r| < 0.1)."""
    t2 = (r * r).sum(axis=1)
    t = np.sqrt(t2)
    if (t < 0.1).any():
        a, b, c = _rot_coeffs(r)
    else:
        sin = np.sin(t)
        a = sin / t
        half = 0.5 * t
        b = np.sin(half)
        b /= half
        b *= b
        b *= 0.5
        c = (t - sin) / (t2 * t) if want_jl else None
    br = b[:, None] * r
    rot = br[:, :, None] * r[:, None, :]
    flat = rot.reshape(-1, 9)
    flat[:, ::4] += (1.0 - b * t2)[:, None]
    flat[:, _SKEW_AT] += (a[:, None] * r)[:, _SKEW_OF] * _SKEW_SIGN
    if not want_jl:
        return rot, None
    jl = (c[:, None] * r)[:, :, None] * r[:, None, :]
    flat = jl.reshape(-1, 9)
    flat[:, ::4] += (1.0 - c * t2)[:, None]
    flat[:, _SKEW_AT] += br[:, _SKEW_OF] * _SKEW_SIGN
    return rot, jl


def base_positions(x: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Base-frame curve points (B, N, 3) of feasible flat designs x (B, 12) at theta (B, N), vectorized
    over per-design coupler points (the closed form of the module docstring; no validation)."""
    theta = np.asarray(theta, dtype=np.float64)
    pts = _curve(theta, _shape(x[:, 0], x[:, 1], x[:, 3:6]).broadcast(theta.ndim - 1))
    return np.ascontiguousarray(np.moveaxis(pts[:3], 0, -1))


_CURVE_OUT = ("p0", "p1", "p2", "c1", "s1", "c2", "s2", "inv", "e", "f", "m0", "m1")


def _curve(theta, c, trig=None) -> np.ndarray:
    """Base-frame curve points and their intermediates at phases theta, rows (12, ...) named by _CURVE_OUT
    (p = (p0, p1, p2); m2 = p2), the constants ``c`` broadcasting against theta; in place of theta,
    ``trig`` = (c1, s1, ch, sh) (the grid's tables) or (ch, sh) (cos and sin of theta1 / 2).
    g = D^2 sin^2(theta1/2) + cos^2(theta1/2) is at least cos^2(theta1/2) > 1e-33 for every double
    theta1 (cos is never 0 there): no floor is needed."""
    shape = np.broadcast_shapes(np.shape(trig[0]) if theta is None else theta.shape, np.shape(c.d))
    out = np.empty((len(_CURVE_OUT),) + shape)
    p0, p1, p2, c1, s1, c2, s2, inv, e, f, m0, m1 = out
    if trig is not None and len(trig) == 4:
        c1[...], s1[...] = trig[0], trig[1]
        ch, sh = trig[2], trig[3]
    else:
        if trig is None:
            half = 0.5 * theta
            ch, sh = np.cos(half), np.sin(half)
        else:
            ch, sh = trig
        np.subtract(ch * ch, sh * sh, out=c1)
        np.multiply(2.0 * sh, ch, out=s1)
    chh = ch * ch
    dsh2 = c.d2 * sh  # (D^2 sh) sh, as base_positions has always rounded it: path_data's bytes depend on it
    dsh2 *= sh
    np.add(dsh2, chh, out=inv)
    np.reciprocal(inv, out=inv)
    np.subtract(dsh2, chh, out=c2)
    c2 *= inv
    np.multiply(c.d, s1, out=s2)
    s2 *= inv
    np.multiply(c.big_a, c2, out=e)
    e -= c.u1 * s2
    np.multiply(c.big_a, s2, out=f)
    f += c.u1 * c2
    np.add(e, c.a12, out=m0)
    np.multiply(c.ca, f, out=m1)
    m1 += c.k1
    np.multiply(c.sa, f, out=p2)
    p2 += c.k2
    np.multiply(c1, m0, out=p0)
    p0 -= s1 * m1
    np.multiply(s1, m0, out=p1)
    p1 += c1 * m1
    return out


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

# The sample matrix of a design (:func:`_dense`) from its 12 coefficient numbers
# v = [al0, al1, al2, al0 a12 | A, ca u1, sa u1, A a12, u1 D, ca A D, sa A D, u1 D a12]: entries
# (v index, row, feature, factor), rows [y0, y1, y2, 1], features [c1, s1, 1 | inv h] (the 1 adds the
# constant C = al0 a12 - al2 y2). One nonzero entry per (v, row), so the tables below are exact.
_WEIGHTS = (
    (0, 0, 0, -1.0), (0, 1, 1, -1.0), (1, 1, 0, -1.0), (1, 0, 1, 1.0), (2, 2, 2, -1.0), (3, 3, 2, 1.0),
    (4, 0, 4, 2.0), (4, 1, 5, 2.0), (5, 1, 4, 2.0), (5, 0, 5, -2.0), (6, 2, 3, 2.0), (7, 3, 3, -2.0),
    (8, 0, 7, 1.0), (8, 1, 8, 1.0), (9, 1, 7, -1.0), (9, 0, 8, 1.0), (10, 2, 6, -1.0), (11, 3, 6, -1.0),
)  # fmt: skip
_TABLES: dict = {}


def _sample_tables(grid: _Grid) -> tuple[np.ndarray, np.ndarray]:
    """(T_cs (4, 4 G), T_h (8, 4 G)): the design's 4 x G sample matrix is v[:4] @ T_cs + inv * (v[4:] @ T_h)."""
    g = grid.theta.size
    if g not in _TABLES:
        cs, h = _grid_features(grid)
        feats = np.concatenate([cs, np.ones((1, g)), h])
        tab = np.zeros((12, 4, g))
        for v, row, k, factor in _WEIGHTS:
            tab[v, row] += factor * feats[k]
        _TABLES[g] = (tab[:4].reshape(4, 4 * g), tab[4:].reshape(8, 4 * g))
    return _TABLES[g]


_GATHER: dict = {}


def _gather_offsets(m: int, g: int) -> tuple[np.ndarray, np.ndarray]:
    """(flat offsets of rows (m, 1), shifts -2 .. 2): the samples k - 2 .. k + 2 of m rows of G samples."""
    key = (m, g)
    if key not in _GATHER:
        if len(_GATHER) > 256:
            _GATHER.clear()
        _GATHER[key] = ((np.arange(m) * g)[:, None], np.arange(-2, 3))
    return _GATHER[key]


# The samples k - 2 .. k + 2 -> the curvature, half the slope, and the derivatives q', q'', q''' of the
# quartic through them, q''''/2, q'''/2 and q''''/6, at k (the interpolant of :func:`_vertex`): one matmul
_VERTEX = np.array(
    [
        [0.0, 1.0, -2.0, 1.0, 0.0],
        [0.0, 0.5, 0.0, -0.5, 0.0],
        [1.0 / 12.0, -8.0 / 12.0, 0.0, 8.0 / 12.0, -1.0 / 12.0],
        [-1.0 / 12.0, 16.0 / 12.0, -30.0 / 12.0, 16.0 / 12.0, -1.0 / 12.0],
        [-0.5, 1.0, 0.0, -1.0, 0.5],
        [0.5, -2.0, 3.0, -2.0, 0.5],
        [-0.25, 0.5, 0.0, -0.5, 0.25],
        [1.0 / 6.0, -4.0 / 6.0, 1.0, -4.0 / 6.0, 1.0 / 6.0],
    ]
).T


def _dense(shape: _Rows, y4: np.ndarray, ph: _Rows, n_samples: int, ordered: bool):
    """Sample index k (M,), offset (cells) of the interpolated minimum, and the bound above which a
    Newton phase's squared distance is checked against its sample's (M,).

    The curve point is m = alpha + beta b1 + gamma b2 in the rotating frame (cos theta2 = 1 - 2 b1,
    sin theta2 = D b2 in m = k + M (cos theta2, sin theta2)), p = Rz(theta1) m, and
    |p - y|^2 - |y|^2 - K0 = 2 (-y.p + a12 m0) = 2 (C + weights . features) with
    -y.p + a12 m0 = (a12 - y0 c1 - y1 s1) m0 + (y0 s1 - y1 c1) m1 - y2 m2 and C = al0 a12 - al2 y2.
    C and the weights are linear in [y, 1], so the G shifted distances of every waypoint are
    [y, 1] @ (the design's 4 x G sample matrix), itself two 2-D products with exact tables
    (:func:`_sample_tables`) in blocks of _CHUNK designs (blocks keep them small: a whole-batch product is
    15x slower, as BLAS threads it on a busy machine); argmin (or the ordered dynamic program), then the
    vertex of the interpolant through k - 2 .. k + 2 (:func:`_vertex`).
    """
    grid = _grid(n_samples)
    t_cs, t_h = _sample_tables(grid)
    b, n = y4.shape[:2]
    a12, big_a, u1, d, ca, sa = shape.a12, shape.big_a, shape.u1, shape.d, shape.ca, shape.sa
    v = np.empty((12, b))
    al0, al1, al2, al0a, big_a_, cu, su, aa, ud, cad, sad, uda = v
    np.add(a12, big_a, out=al0)
    np.multiply(ca, u1, out=cu)
    np.add(cu, shape.k1, out=al1)
    np.multiply(sa, u1, out=su)
    np.add(su, shape.k2, out=al2)
    np.multiply(al0, a12, out=al0a)
    big_a_[...] = big_a
    np.multiply(big_a, a12, out=aa)
    np.multiply(u1, d, out=ud)
    np.multiply(ca * big_a, d, out=cad)
    np.multiply(sa * big_a, d, out=sad)
    np.multiply(ud, a12, out=uda)
    vt = v.T
    base, shifts = _gather_offsets(min(b, _CHUNK) * n, n_samples)
    parts = []
    for lo in range(0, b, _CHUNK):
        sl = slice(lo, lo + _CHUNK)
        inv = np.multiply.outer(shape.d2[sl], grid.sh2)  # (m, G)
        inv += grid.ch2  # >= cos^2(theta1 / 2) > 1e-33 on the grid
        np.reciprocal(inv, out=inv)
        m = len(inv)
        mat = np.matmul(vt[sl, 4:], t_h).reshape(m, 4, n_samples)
        mat *= inv[:, None, :]
        mat += np.matmul(vt[sl, :4], t_cs).reshape(m, 4, n_samples)
        sc = np.matmul(y4[sl], mat)  # (m, N, G): the shifted distances plus C
        k = _ordered_indices(sc) if ordered else np.argmin(sc, axis=-1)
        idx = k.reshape(-1, 1) + shifts
        if n_samples & (n_samples - 1):
            idx %= n_samples
        else:  # a power of two: the wrap is a mask
            idx &= n_samples - 1
        idx += base[: m * n]
        near = sc.reshape(-1)[idx]
        parts.append((k.reshape(-1), near[:, 2], _vertex(near)))  # per block: no matmul big enough to thread
    k, f0, off = parts[0] if len(parts) == 1 else (np.concatenate(p) for p in zip(*parts, strict=True))
    # the sample's squared distance 2 (f0 + C) + |y|^2 + K0 is exact to a few ulps of |y|^2 + |p|^2 (a
    # sum of terms of that size): a Newton phase is checked against its sample only where it is not
    # nearer by far more, lim = that - 1e-12 (1 + |y|^2 + kk)
    lim = ph.y0 * ph.y0
    lim += ph.y1 * ph.y1
    lim += ph.y2 * ph.y2
    lim *= 1.0 - 1e-12
    lim += 2.0 * f0
    kc = shape.k0 - 1e-12 * (1.0 + shape.kk)
    lim += kc if b == 1 else np.repeat(kc, n)
    return k, off, lim


def _vertex(near: np.ndarray) -> np.ndarray:
    """Offset (in sample cells, |.| <= 1/2) of the minimum near sample k, from the samples (M, 5) at k - 2 .. k + 2.

    The vertex of the parabola through k - 1, k, k + 1 (0 where it opens downward), then one
    Newton step on the quartic through all five (where it is convex): the start then lies about
    5e-6 rad from the nearest point instead of 7e-4 (medians, 4096 x 8 random phases), so the two
    Newton steps on theta1 end in the quadratic regime and 4 % of the phases need a third, not 48 %
    (a second step on the quartic gains nothing measurable).
    """
    # q(x) = f0 + a x + b x^2 / 2 + c x^3 / 6 + d x^4 / 24 interpolates the five samples
    curv, half_slope, qa, qb, qc, qd2, qc2, qd6 = np.matmul(_VERTEX.T, near.T)  # (8, M): contiguous rows
    x = np.maximum(curv, 1e-30)
    np.divide(half_slope, x, out=x)
    np.minimum(x, 0.5, out=x)
    np.maximum(x, -0.5, out=x)
    x[curv <= 0.0] = 0.0
    qpp = qd2 * x
    qpp += qc
    qpp *= x
    qpp += qb
    qp = qd6 * x
    qp += qc2
    qp *= x
    qp += qb
    qp *= x
    qp += qa
    convex = qpp > 0.0
    qpp[~convex] = 1.0
    np.divide(qp, qpp, out=qp)
    np.subtract(x, qp, out=qp)
    np.minimum(qp, 0.5, out=qp)
    np.maximum(qp, -0.5, out=qp)
    return np.where(convex, qp, x)


def _newton_sums(theta, c: _Rows, out=None):
    """(r.p', p'.p' + r.p'', p'.p') at phases theta (M,), r = p - y, derivatives in theta1; ``c``: the
    per-phase rows (_PHASE_ROWS) or constants that broadcast against theta.

    In the rotating frame m = Rz^T p, z = Rz^T y, r = m - z, with m = k + M (cos theta2, sin theta2)
    (:func:`_shape`), m_theta2 = (-f, ca e, sa e), J = Rz'(0), t1 = theta2', t2 = theta2'' and
    w = ca r1 + sa r2: r.p' = r.Jm + t1 r.m_theta2,
    r.p'' = r.JJm + 2 t1 r.J m_theta2 + t1^2 r.m_theta2theta2 + t2 r.m_theta2,
    |p'|^2 = |m0, m1|^2 + 2 t1 (f m1 + ca e m0) + t1^2 (A^2 + u1^2) (e^2 + f^2 = A^2 + u1^2).
    ``out``: rows (3, M) to hold the three (timed: summed in one call).
    """
    y0, y1, y2 = c.y0, c.y1, c.y2
    half = 0.5 * theta
    ch, sn = np.cos(half), np.sin(half)
    chh = ch * ch
    shh = sn * sn
    sc = sn * ch
    c1 = chh - shh
    s1 = 2.0 * sc
    dsh2 = c.d2 * shh
    inv = dsh2 + chh  # >= cos^2(theta / 2) > 0 (see _curve)
    np.reciprocal(inv, out=inv)
    c2 = dsh2 - chh
    c2 *= inv
    t1 = c.d * inv  # -theta2'
    s2 = t1 * s1
    np.negative(t1, out=t1)
    t2 = c.omd2 * sc
    t2 *= inv
    t2 *= t1  # theta2'' = d (d^2 - 1) sh ch / g^2
    e = c.big_a * c2
    e -= c.u1 * s2
    f = c.big_a * s2
    f += c.u1 * c2
    m0 = e + c.a12
    m1 = c.ca * f
    m1 += c.k1
    r2 = c.sa * f
    r2 += c.k2
    r2 -= y2
    r0 = c1 * y0
    r0 += s1 * y1
    np.subtract(m0, r0, out=r0)
    r1 = c1 * y1
    r1 -= s1 * y0
    np.subtract(m1, r1, out=r1)
    w = c.ca * r1
    w += c.sa * r2
    cae = c.ca * e
    b_ = e * w
    b_ -= f * r0  # r.m_theta2
    grad = np.multiply(r1, m0, out=None if out is None else out[0])
    grad -= r0 * m1
    grad += t1 * b_
    # r.p'' = -(r0 m0 + r1 m1) - 2 t1 (ca e r0 + f r1) - t1^2 (e r0 + f w) + t2 r.m_theta2
    tt = t1 * t1
    hess = np.multiply(t2, b_, out=None if out is None else out[1])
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
    gn = np.multiply(m0, m0, out=None if out is None else out[2])
    gn += m1 * m1
    x = f * m1
    x += cae * m0
    x *= 2.0 * t1
    gn += x
    gn += tt * c.nu2
    hess += gn
    return grad, hess, gn


def _newton_step(grad, hess, gn):
    """grad / h with h the Hessian, or the Gauss-Newton term where the Hessian is not positive (not at a
    minimum yet); also whether it was the Hessian (a pure Newton step)."""
    pure = hess > 1e-3 * gn
    h = np.where(pure, hess, gn)
    np.maximum(h, _TINY, out=h)
    return np.divide(grad, h, out=h), pure


_POLISH = 6  # extra Newton steps at most, only where the phase has not converged
_CONVERGED = 1e-12  # rad: a Newton step below this leaves a distance error of ~ |p'| 1e-12
_PREDICTED = 1e-15  # rad: a predicted next step below this (the round-off of theta, 2 pi eps) is not taken
_CONTRACTION = 1e-3  # |last step| / |step before| at most, for the prediction to be trusted


def _newton_update(c: _Rows, theta, cell):
    """One clipped Newton step: (new theta, |step|, pure) with pure = a Newton (not Gauss-Newton) step
    that the cell did not clip (only such steps converge quadratically)."""
    grad, hess, gn = _newton_sums(theta, c)
    new, pure = _newton_step(grad, hess, gn)
    np.subtract(theta, new, out=new)
    new -= c.start
    pure &= np.abs(new) < cell
    np.minimum(new, cell, out=new)
    np.maximum(new, -cell, out=new)
    new += c.start
    step = new - theta
    np.abs(step, out=step)
    return new, step, pure


def _moving(step, prev, pure):
    """Phases that need another step: the last step exceeded 1e-12 rad, and quadratic convergence
    does not predict the next one below 1e-15 rad. Two pure Newton steps with |d_k| <= 1e-3 |d_k-1|
    are in the quadratic regime, e_k+1 = M e_k^2 with M ~ d_k / d_k-1^2, so the next step is about
    d_k^3 / d_k-1^2 (measured at 4096 x 8 random phases: where this stops, the step it skips is
    <= 2e-14 rad, the round-off of evaluating the step; own-waypoint fits stay <= 1.3e-14)."""
    moving = step > _CONVERGED
    if prev is not None:
        s3 = step * step
        s3 *= step
        predicted = step <= _CONTRACTION * prev
        predicted &= s3 <= _PREDICTED * prev * prev
        predicted &= pure
        moving &= ~predicted
    return moving


_SCALAR_POLISH = 8  # phases still moving at most, to finish them in scalar arithmetic (:func:`_newton_one`)


def _newton(ph: _Rows, newton_steps: int, cell: float) -> np.ndarray:
    """Phases (M,) from ``ph.start``: ``newton_steps`` Newton steps on every phase, each phase kept within
    one sample cell of its start, then up to ``_POLISH`` more on the phases still moving (:func:`_moving`),
    gathered (all their rows in one call) each time some converge, and the last few finished one by one."""
    theta = ph.start
    cur, idx = ph, None
    step = prev = pure = pure_last = None
    for i in range(newton_steps + _POLISH):
        if i >= newton_steps:
            if step is None:  # newton_steps = 0: the dense result as it is
                break
            todo = _moving(step, prev, pure)
            count = np.count_nonzero(todo)
            if count == 0:
                break
            if count <= _SCALAR_POLISH:  # the last few one by one, in scalar arithmetic
                sel = np.flatnonzero(todo)
                at = (sel if idx is None else idx[sel]).tolist()
                rows = cur.rows[:, sel].T.tolist()
                th = theta[at].tolist()
                st, pu, pl = step[sel].tolist(), pure[sel].tolist(), pure_last[sel].tolist()
                pv = [None] * count if prev is None else prev[sel].tolist()
                left = newton_steps + _POLISH - i
                for j, r in enumerate(rows):
                    c, (y0, y1, y2, start) = r[:_N_CURVE], r[_N_CURVE:]
                    theta[at[j]] = _newton_one(c, y0, y1, y2, start, cell, th[j], st[j], pv[j], pu[j], pl[j], left, 0)
                break
            if count < todo.size:
                sel = np.flatnonzero(todo)
                idx = sel if idx is None else idx[sel]
                cur = cur.take(sel)
                step, pure_last = step[sel], pure_last[sel]
        th = cur.start if i == 0 else (theta if idx is None else theta[idx])
        new, new_step, new_pure = _newton_update(cur, th, cell)
        prev, step = step, new_step
        pure = new_pure if pure_last is None else new_pure & pure_last
        pure_last = new_pure
        if idx is None:
            theta = new
        else:
            theta[idx] = new
    return theta if theta is not ph.start else theta.copy()


def _free_phases(shape: _Rows, ph: _Rows, y4, n_samples: int, newton_steps: int, ordered: bool):
    """(theta (M,) in [0, 2 pi), the curve rows at theta (:func:`_curve`)) nearest each waypoint.

    Dense samples (:func:`_dense`), the vertex of the interpolant through the best sample and its neighbours,
    then Newton (:func:`_newton`). The sample wins where it is nearer.
    """
    k, off, lim = _dense(shape, y4, ph, n_samples, ordered)
    grid = _grid(n_samples)
    cell = _TWO_PI / n_samples
    np.multiply(off, cell, out=ph.start)
    ph.start += grid.theta[k]
    theta = _newton(ph, newton_steps, cell)
    pts = _curve(theta, ph)
    r = pts[:3] - ph.rows[_N_CURVE : _N_CURVE + 3]
    r *= r
    dist = r.sum(axis=0)
    cand = dist > lim
    if cand.any():
        idx = np.flatnonzero(cand)
        kc = k[idx]
        sub = ph.take(idx)
        q = _curve(None, sub, trig=(grid.c1[kc], grid.s1[kc], grid.ch[kc], grid.sh[kc]))
        worse = dist[idx] > (q[0] - sub.y0) ** 2 + (q[1] - sub.y1) ** 2 + (q[2] - sub.y2) ** 2
        if worse.any():
            j = idx[worse]
            theta[j] = grid.theta[kc[worse]]
            pts[:, j] = q[:, worse]
    return np.mod(theta, _TWO_PI), pts


def _ordered_indices(d2: np.ndarray) -> np.ndarray:
    """Sample indices (B, N) minimizing sum_j d2[:, j, k_j] over cyclically monotone k (either direction).

    Forward: unwrapped k_0 <= k_1 <= ... <= k_{N-1} < k_0 + G. Equivalently some rotation of the
    waypoint order, r, r + 1, ..., N - 1, 0, ..., r - 1, has non-decreasing k, strictly increasing
    from waypoint N - 1 to waypoint 0 (the wrap of the unwrapped sequence falls before waypoint r).
    Backward: the same on the reversed waypoint order. Dynamic programming with prefix minima over
    all N rotations and both directions at once, O(N^2 G) per design.
    """
    b, n, g = d2.shape
    pos = (np.arange(n)[:, None] + np.arange(n)) % n  # (rotation, step) -> position in the visiting order
    dd = np.concatenate([d2, d2[:, ::-1]])  # (2B, N, G): forward, then backward, in visiting order
    rows = np.arange(2 * b)
    c = dd[:, pos[:, 0]]  # (2B, rotation, G)
    costs = [c]
    for t in range(1, n):
        pm = np.minimum.accumulate(c, axis=-1)
        r = n - t  # the rotation whose step t reaches position 0 again: strictly after the last one
        pm[:, r, 1:] = pm[:, r, :-1].copy()
        pm[:, r, 0] = np.inf
        c = dd[:, pos[:, t]] + pm
        costs.append(c)
    flat = c.reshape(2 * b, -1)
    arg = np.argmin(flat, axis=1)
    cost = flat[rows, arg]
    rot, k = np.divmod(arg, g)
    visit = np.empty((2 * b, n), dtype=np.intp)  # the sample of each position in the visiting order
    samples = np.arange(g)
    for t in range(n - 1, -1, -1):
        visit[rows, pos[rot, t]] = k
        if t:
            last = k - (rot == n - t)  # the predecessor's sample is at most this
            prev = np.where(samples <= last[:, None], costs[t - 1][rows, rot], np.inf)
            k = np.argmin(prev, axis=1)
    better = cost[b:] < cost[:b]  # the backward direction where strictly cheaper
    return np.where(better[:, None], visit[b:, ::-1], visit[:b])


def _timed_phases(shape: _Rows, ph: _Rows, y4, delta, n_samples, newton_steps):
    """(theta (M,) = phase + delta, phase (B,), the curve rows at theta), the phase minimizing the summed
    squared distance: dense samples of the phase, the parabola's vertex, then Newton on the phase."""
    grid = _grid(n_samples)
    b, n = delta.shape
    # the samples theta1 = theta_g + delta_j, (B, N, G), their half-angle cos and sin by the addition rule
    half = 0.5 * delta
    cd, sd = np.cos(half)[..., None], np.sin(half)[..., None]
    ch = grid.ch * cd
    ch -= grid.sh * sd
    sh = grid.sh * cd
    sh += grid.ch * sd
    dense = _curve(None, shape.broadcast(2), trig=(ch, sh))  # (12, B, N, G)
    d = (dense[0] - y4[..., 0:1]) ** 2
    d += (dense[1] - y4[..., 1:2]) ** 2
    d += (dense[2] - y4[..., 2:3]) ** 2
    d = np.add.reduce(d, axis=1)  # (B, G)
    kbest = np.argmin(d, axis=1)
    cell = _TWO_PI / n_samples
    idx = kbest + np.arange(0, b * n_samples, n_samples)
    d = d.reshape(-1)
    d0 = d[idx]
    dm = d[idx + np.where(kbest == 0, n_samples - 1, -1)]
    dp = d[idx + np.where(kbest == n_samples - 1, 1 - n_samples, 1)]
    curv = dm - 2.0 * d0 + dp
    # the parabola's vertex, 0 where it opens downward
    offset = np.maximum(curv, 1e-30)
    np.divide(0.5 * (dm - dp), offset, out=offset)
    np.minimum(offset, 0.5, out=offset)
    np.maximum(offset, -0.5, out=offset)
    offset[curv <= 0.0] = 0.0
    start = offset * cell
    start += grid.theta[kbest]
    phase = start
    dflat = delta.reshape(-1)
    sums = np.empty((3, b * n))
    for i in range(newton_steps + _POLISH):  # the polish steps only while some phase still moves
        theta = phase.repeat(n)
        theta += dflat
        _newton_sums(theta, ph, out=sums)
        grad, hess, gn = np.add.reduce(sums.reshape(3, b, n), axis=2)
        step, _ = _newton_step(grad, hess, gn)
        new = phase - step
        new -= start
        np.minimum(new, cell, out=new)
        np.maximum(new, -cell, out=new)
        new += start
        moved = np.abs(new - phase).max()
        phase = new
        if i + 1 >= newton_steps and moved <= _CONVERGED:
            break
    theta = phase.repeat(n)
    theta += dflat
    pts = _curve(theta, ph)
    r = pts[:3] - ph.rows[_N_CURVE : _N_CURVE + 3]
    r *= r
    worse = r.reshape(3, b, n).sum(axis=(0, 2)) > d0
    if worse.any():  # the sample's phase and points
        phase = np.where(worse, grid.theta[kbest], phase)
        rows_w = np.flatnonzero(worse)
        pts.reshape(-1, b, n)[:, rows_w] = dense[:, rows_w, :, kbest[rows_w]].transpose(1, 0, 2)
    phase = np.mod(phase, _TWO_PI)
    return np.mod(phase.repeat(n) + dflat, _TWO_PI), phase, pts


# -- one design, lean (the environment's hot path, and fit's for the smallest batches) ----------------


def _skew_series_one(r0: float, r1: float, r2: float, t2: float, p: float, q: float) -> tuple:
    """I + p [r]x + q [r]x^2 of one rotation vector r (|r|^2 = t2) as a row-major 9-tuple, with
    [r]x^2 = r r^T - t2 I; each product in :func:`_rotations`' order ((q r_i) r_j)."""
    diag = 1.0 - q * t2
    qr0, qr1, qr2 = q * r0, q * r1, q * r2
    pr0, pr1, pr2 = p * r0, p * r1, p * r2
    return (
        diag + qr0 * r0,
        qr0 * r1 - pr2,
        qr0 * r2 + pr1,
        qr1 * r0 + pr2,
        diag + qr1 * r1,
        qr1 * r2 - pr0,
        qr2 * r0 - pr1,
        qr2 * r1 + pr0,
        diag + qr2 * r2,
    )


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
    return _skew_series_one(r0, r1, r2, t2, a, b)


def _penalty_one(a12: float, alpha12: float) -> float:
    """:func:`feasibility`'s excess of one design (0.0 exactly when feasible)."""
    if not 0.0 < a12 < 1.0:
        return _OUT_OF_DOMAIN + abs(a12 - min(max(a12, 0.0), 1.0))
    ratio = abs((1.0 - a12) / a12 * math.sin(alpha12))
    return min(max(ratio - 1.0, 0.0), _EXCESS_CAP)


def _left_jacobian_one(r0: float, r1: float, r2: float) -> tuple:
    """J_l = I + B [r]x + C [r]x^2 of one rotation vector (:func:`_rotations`), a row-major 9-tuple."""
    t2 = r0 * r0 + r1 * r1 + r2 * r2
    t = math.sqrt(t2)
    if t < 0.1:
        b = 0.5 * (1 - t2 / 12 * (1 - t2 / 30 * (1 - t2 / 56 * (1 - t2 / 90))))
        c = (1 - t2 / 20 * (1 - t2 / 42 * (1 - t2 / 72 * (1 - t2 / 110)))) / 6
    else:
        half = 0.5 * t
        b = 0.5 * (math.sin(half) / half) ** 2
        c = (t - math.sin(t)) / (t2 * t)
    return _skew_series_one(r0, r1, r2, t2, b, c)


def fit_one(x, waypoints, timing: str = "free", frame: str = "world", *, delta=None, rho=None) -> PathFit:
    """:func:`fit` of one flat design (12,) against one waypoint set (N, 3): the same numbers, faster.

    ``timing="free"`` and ``"ordered"`` run a lean single-design path (the dense samples as one small
    matmul, the Newton steps and the stopping rule of :func:`fit` per waypoint in scalar arithmetic, no
    re-validation of the design; :func:`fit` itself takes it for the smallest batches); ``"timed"`` calls
    :func:`fit`.
    Fits agree with :func:`fit`'s vectorized path to round-off (tests/test_path.py checks 1e-12
    relative over random designs). ``rho`` (the waypoints' RMS radius, :func:`waypoint_radius`) may be
    passed to skip recomputing it. Inputs are trusted to be finite and of the right shapes (this is
    the hot path; :func:`fit` validates).
    """
    w = np.asarray(waypoints, dtype=np.float64)
    if timing not in ("free", "ordered") or frame not in FRAMES or len(w) < 2:
        kw = {} if delta is None else {"delta": delta}
        return fit(x, waypoints, timing, frame, **kw)
    x = np.asarray(x, dtype=np.float64)
    rho = float(waypoint_radius(w)) if rho is None else float(rho)
    if not rho > 0.0:
        raise ValueError("waypoints must not all coincide (rho = 0): the relative fit is undefined")
    value, feasible, theta, residuals, _, _ = _fit_one(x, w, rho, timing == "ordered", frame, False)
    return PathFit(
        fit=np.float64(value), feasible=np.bool_(feasible), theta=theta, residuals=residuals, rho=np.float64(rho)
    )


def _fit_one(x: np.ndarray, w: np.ndarray, rho: float, ordered: bool, frame: str, want_jac: bool) -> tuple:
    """The scorer of one flat design (12,) against waypoints (N, 3), timing free (or ordered), in scalar
    arithmetic, with the default samples and Newton steps: (fit, feasible, theta (N,), residuals (N, 3),
    and with ``want_jac`` the Jacobians (N, 3, 12) and (N, 3), else None)."""
    n = len(w)
    a12, alpha12 = float(x[0]), float(x[1])
    excess = _penalty_one(a12, alpha12)
    if excess != 0.0:
        jac = (np.zeros((n, 3, 12)), np.zeros((n, 3))) if want_jac else (None, None)
        return (INFEASIBLE_FIT + excess, False, np.zeros(n), np.zeros((n, 3))) + jac
    # the constants of _shape, as floats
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
    consts = (d2, d, omd2, big_a, u1, a12, ca, sa, k1, k2, nu2)  # _SHAPE_ROWS[:_N_CURVE]
    if frame == "world":
        s = math.exp(float(x[2]))
        rv = (float(x[6]), float(x[7]), float(x[8]))
        rot = _rotation_one(*rv)
        rot_m = np.array(rot).reshape(3, 3)
        ys = ((w - x[9:12]) @ (rot_m / s)).tolist()  # y_i = sum_j (w - t)_j R_ji / s
        sr = [s * v for v in rot]
    else:
        ys, sr = w.tolist(), None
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
    ks = (_ordered_indices(sc[None])[0] if ordered else np.argmin(sc, axis=1)).tolist()
    scl = sc.tolist()
    g = N_SAMPLES
    mask = g - 1 if not g & (g - 1) else None
    thetas, tabs = grid.theta, (grid.c1, grid.s1, grid.ch, grid.sh)
    cell = _TWO_PI / g
    theta_out, res, sq, curve = [], [], 0.0, []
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
        # _vertex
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
        th = _newton_one(
            consts, y0, y1, y2, start, cell, start, None, None, True, True, NEWTON_STEPS + _POLISH, NEWTON_STEPS
        )
        # the curve point (_curve) and the sample check of _free_phases
        pt = _point_one(th, consts)
        p0, p1, p2 = pt[0], pt[1], pt[2]
        dd = (p0 - y0) ** 2 + (p1 - y1) ** 2 + (p2 - y2) ** 2
        yy = y0 * y0 + y1 * y1 + y2 * y2
        if dd > 2.0 * (f0 + (al0 * a12 - al2 * y2)) + yy + k0 - 1e-12 * (1.0 + yy + kk):
            trig = tuple(float(tab[kj]) for tab in tabs)
            q = _point_one(None, consts, trig)
            if dd > (q[0] - y0) ** 2 + (q[1] - y1) ** 2 + (q[2] - y2) ** 2:
                th, pt = float(thetas[kj]), q
                p0, p1, p2 = q[0], q[1], q[2]
        theta_out.append(th % _TWO_PI)
        r0, r1, r2 = p0 - y0, p1 - y1, p2 - y2
        if sr is None:
            e0, e1, e2 = r0, r1, r2
        else:  # the world residual s R (p - y), as _fit_flat sums it
            e0 = r0 * sr[0] + r1 * sr[1] + r2 * sr[2]
            e1 = r0 * sr[3] + r1 * sr[4] + r2 * sr[5]
            e2 = r0 * sr[6] + r1 * sr[7] + r2 * sr[8]
        res.append((e0, e1, e2))
        sq += e0 * e0 + e1 * e1 + e2 * e2
        curve.append(pt)
    out = (math.sqrt(sq / n) / rho, True, np.array(theta_out), np.array(res))
    if not want_jac:
        return out + (None, None)
    # the Jacobian (_jacobian's formulas): the columns in the base frame per waypoint, then s R once
    cbs = cb if cb > _COS_MIN else _COS_MIN
    dba = -(sa / (a12 * a12)) / cbs
    dbl = (a23 / a12) * ca / cbs
    a12sb = a12 * sb
    ndda = (ca + cb) - a12sb * dba
    nddl = a23 * sa - a12sb * dbl
    sau, cau = sa * u1, ca * u1
    jc = (ca, sa, cb, sb, u2, d, dba, dbl, ndda, nddl, sau * dba, cau * dba, sau * dbl, cau * dbl)
    jc += (ca * cb, sa * sb, sa * cb, ca * sb)
    world = np.array([_columns_one(pt, jc) for pt in curve]).reshape(n, 3, 7)
    if sr is None:
        return out + _assemble(world, None)
    world = np.matmul(np.array(sr).reshape(3, 3), world)
    return out + _assemble(world, np.array(_left_jacobian_one(*rv)).reshape(3, 3))


def _newton_one(c, y0, y1, y2, start, cell, th, step, prev, pure, pure_last, todo, must):
    """:func:`_newton` on one phase in scalar arithmetic (``c``: its constants, _SHAPE_ROWS[:_N_CURVE]),
    from the state (th, |last step|, |the one before|, pure, pure_last): up to ``todo`` more steps,
    the first ``must`` of them always, the others while :func:`_moving` holds. Returns theta."""
    d2, d, omd2, big_a, u1, a12, ca, sa, k1, k2, nu2 = c
    cos, sin = math.cos, math.sin
    for i in range(todo):
        if i >= must and not _moving_one(step, prev, pure):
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
        new = th - grad / (hh if hh > _TINY else _TINY) - start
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
    return th


def _moving_one(step, prev, pure) -> bool:
    """:func:`_moving` of one phase."""
    if step is None:
        return True
    if not step > _CONVERGED:
        return False
    return prev is None or not (pure and step <= _CONTRACTION * prev and step * step * step <= _PREDICTED * prev * prev)


def _point_one(th, c, trig=None) -> tuple:
    """:func:`_curve` of one phase (or of the tables ``trig`` = (c1, s1, ch, sh)): the 12 values of _CURVE_OUT."""
    d2, d, _, big_a, u1, a12, ca, sa, k1, k2, _ = c
    if trig is None:
        half = 0.5 * th
        ch, sn = math.cos(half), math.sin(half)
        c1, s1 = ch * ch - sn * sn, 2.0 * sn * ch
    else:
        c1, s1, ch, sn = trig
    chh = ch * ch
    dsh2 = d2 * (sn * sn)
    inv = 1.0 / (dsh2 + chh)
    c2 = (dsh2 - chh) * inv
    s2 = d * s1 * inv
    e = big_a * c2 - u1 * s2
    f = big_a * s2 + u1 * c2
    m0 = e + a12
    m1 = ca * f + k1
    m2 = sa * f + k2
    return (c1 * m0 - s1 * m1, s1 * m0 + c1 * m1, m2, c1, s1, c2, s2, inv, e, f, m0, m1)


def _columns_one(pt: tuple, jc: tuple) -> tuple:
    """The seven columns of :func:`_jacobian` (a12, alpha12, log s, q0, q1, q2, theta1) at one curve point
    ``pt`` (:func:`_point_one`), rotated into the base frame: (x of each, y of each, z of each)."""
    _, _, m2, c1, s1, c2, s2, inv, e, f, m0, m1 = pt
    ca, sa, cb, sb, u2, d, dba, dbl, ndda, nddl, sua, cua, sul, cul, cacb, sasb, sacb, casb = jc
    ndth = d * inv
    en = e * ndth
    si = s1 * inv
    u2s2, u2c2 = u2 * s2, u2 * c2
    ga, gl = si * ndda, si * nddl
    pa = e * ga - s2 - u2c2 * dba
    pl = e * gl - u2c2 * dbl
    c2cb, c2sb = c2 * cb, c2 * sb
    xa, ya = 1.0 - c2 - f * ga + u2s2 * dba, ca * pa - sua
    xl, yl = u2s2 * dbl - f * gl, ca * pl - m2 - sul
    x1, y1 = -s2 * cb, ca * c2cb - sasb
    x2, y2 = s2 * sb, -ca * c2sb - sacb
    xt, yt = f * ndth - m1, m0 - ca * en
    y0 = ca * s2
    return (
        c1 * xa - s1 * ya, c1 * xl - s1 * yl, c1 * m0 - s1 * m1, c1 * c2 - s1 * y0,
        c1 * x1 - s1 * y1, c1 * x2 - s1 * y2, c1 * xt - s1 * yt,
        s1 * xa + c1 * ya, s1 * xl + c1 * yl, s1 * m0 + c1 * m1, s1 * c2 + c1 * y0,
        s1 * x1 + c1 * y1, s1 * x2 + c1 * y2, s1 * xt + c1 * yt,
        sa * pa + cua, sa * pl + m1 + cul, m2, sa * s2, sa * c2cb + casb, cacb - sa * c2sb, -sa * en,
    )  # fmt: skip


# -- the Jacobian ----------------------------------------------------------------------------------

_JAC_ROWS = ("ca", "sa", "cb", "sb", "u2", "d", "nsa", "nca", "ncb", "dba", "dbl", "ndda", "nddl")
_JAC_ROWS += ("sua", "cua", "sul", "cul", "cacb", "sasb", "sacb", "casb")
_JAC_FROM_SHAPE = [_SHAPE_ROWS.index(k) for k in _JAC_ROWS[:6]]
_DIAG3 = [0, 1, 2]
_EYE3 = np.eye(3)
_EYES = np.broadcast_to(_EYE3, (1 << 40, 3, 3))  # s R of the base frame, for any count of phases


def _jacobian(shape: _Rows, n: int, pts: np.ndarray, sr, jl):
    """d residual / d x (M, 3, 12) and d residual_j / d theta_j (M, 3), world frame, from the curve rows
    at the phases (:func:`_curve`) of N = ``n`` per design; sr = s R and jl = J_l = R J_r (B, 3, 3), None
    in the base frame.

    Base-frame partials of p = Rz(theta1) m(theta2(theta1, D), a12, alpha12, alpha23, q), with
    D = a23 cos alpha12 - a12 cos alpha23 and alpha23 = asin((a23/a12) sin alpha12), then
    w = s R p + t: dw/dlog s = s R p = v, dw/dr = -s R [p]x J_r(r) = -[v]x J_l (R [p]x = [R p]x R),
    dw/dt = I. The columns are formed in the rotating frame, then one 3 x 3 product per phase with
    G = s R Rz(theta1) takes all seven (five design columns, v and d/dtheta1) into the world.
    """
    ca, sa, cb, sb, a12, a23, u1 = shape.ca, shape.sa, shape.cb, shape.sb, shape.a12, shape.a23, shape.u1
    k = np.empty((len(_JAC_ROWS), len(a12)))
    k[:6] = shape.rows[_JAC_FROM_SHAPE]
    _, _, _, _, _, _, nsa, nca, ncb, dba, dbl, ndda, nddl, sua, cua, sul, cul, cacb, sasb, sacb, casb = k
    np.negative(sa, out=nsa)
    np.negative(ca, out=nca)
    np.negative(cb, out=ncb)
    cbs = np.maximum(cb, _COS_MIN)
    np.divide(-(sa / (a12 * a12)), cbs, out=dba)  # d alpha23 / d a12
    np.divide((a23 / a12) * ca, cbs, out=dbl)  # d alpha23 / d alpha12
    a12sb = a12 * sb
    np.subtract(ca + cb, a12sb * dba, out=ndda)  # -dD / d a12
    np.subtract(a23 * sa, a12sb * dbl, out=nddl)  # -dD / d alpha12
    sau, cau = sa * u1, ca * u1
    np.multiply(sau, dba, out=sua)
    np.multiply(cau, dba, out=cua)
    np.multiply(sau, dbl, out=sul)
    np.multiply(cau, dbl, out=cul)
    np.multiply(ca, cb, out=cacb)
    np.multiply(sa, sb, out=sasb)
    np.multiply(sa, cb, out=sacb)
    np.multiply(ca, sb, out=casb)
    b = len(a12)
    m = b * n
    ke = np.empty((len(_JAC_ROWS), m))
    ke.reshape(len(_JAC_ROWS), b, n)[...] = k[:, :, None]
    c = _Rows(_JAC_ROWS, ke)
    _, _, m2, c1, s1, c2, s2, inv, e, f, m0, m1 = pts
    # (xyz, column, phase) in the rotating frame; columns a12, alpha12, log s, q0, q1, q2, theta1
    loc = np.empty((3, 7, m))
    (xa, xl, _, x0, x1, x2, xt), (ya, yl, _, y0, y1, y2, yt), (za, zl, _, z0, z1, z2, zt) = loc
    # d/dtheta1 = J m + m_theta2 theta2', m_theta2 = (-f, ca e, sa e), theta2' = -D inv
    ndth = c.d * inv
    np.multiply(f, ndth, out=xt)
    xt -= m1
    en = e * ndth
    np.multiply(c.ca, en, out=yt)
    np.subtract(m0, yt, out=yt)
    np.multiply(c.nsa, en, out=zt)
    # d/da12 = m_a + m_theta2 (dtheta2/dD) (dD/da12) + m_b dalpha23/da12, dtheta2/dD = -s1 inv, with
    # m_a = (1 - c2, -ca s2, -sa s2) and m_b = (u2 s2, -ca u2 c2 - sa u1, -sa u2 c2 + ca u1); d/dalpha12
    # the same with m_al = (0, -m2, m1) for m_a
    si = s1 * inv
    u2s2 = c.u2 * s2
    u2c2 = c.u2 * c2
    ga = si * c.ndda
    np.subtract(1.0, c2, out=xa)
    xa -= f * ga
    xa += u2s2 * c.dba
    pa = e * ga
    pa -= s2
    pa -= u2c2 * c.dba
    np.multiply(c.ca, pa, out=ya)
    ya -= c.sua
    np.multiply(c.sa, pa, out=za)
    za += c.cua
    gl = si * c.nddl
    np.multiply(u2s2, c.dbl, out=xl)
    xl -= f * gl
    pl = e * gl
    pl -= u2c2 * c.dbl
    np.multiply(c.ca, pl, out=yl)
    yl -= m2
    yl -= c.sul
    np.multiply(c.sa, pl, out=zl)
    zl += m1
    zl += c.cul
    # d/dq = (d m / d u) Rx(alpha23) (u = Rx(alpha23) q): d m / d u0 = (c2, ca s2, sa s2),
    # d m / d u1 = (-s2, ca c2, sa c2), d m / d u2 = (0, -sa, ca)
    x0[...] = c2
    np.multiply(c.ca, s2, out=y0)
    np.multiply(c.sa, s2, out=z0)
    c2cb = c2 * c.cb
    np.multiply(s2, c.ncb, out=x1)
    np.multiply(c.ca, c2cb, out=y1)
    y1 -= c.sasb
    np.multiply(c.sa, c2cb, out=z1)
    z1 += c.casb
    c2sb = c2 * c.sb
    np.multiply(s2, c.sb, out=x2)
    np.multiply(c.nca, c2sb, out=y2)
    y2 -= c.sacb
    np.multiply(c.sa, c2sb, out=z2)
    np.subtract(c.cacb, z2, out=z2)
    # d/dlog s: the point m itself (G m = s R p; dropped in the base frame)
    loc[0, 2], loc[1, 2], loc[2, 2] = m0, m1, m2
    srr = _EYES[:m] if sr is None else np.repeat(sr, n, axis=0)
    g = np.empty((m, 3, 3))  # G = s R Rz(theta1)
    c1e, s1e = c1[:, None], s1[:, None]
    np.multiply(srr[:, :, 0], c1e, out=g[:, :, 0])
    g[:, :, 0] += srr[:, :, 1] * s1e
    np.multiply(srr[:, :, 1], c1e, out=g[:, :, 1])
    g[:, :, 1] -= srr[:, :, 0] * s1e
    g[:, :, 2] = srr[:, :, 2]
    world = np.matmul(g, loc.transpose(2, 0, 1))  # (M, 3, 7)
    return _assemble(world, None if jl is None else np.repeat(jl, n, axis=0))


def _assemble(world: np.ndarray, jl):
    """(jacobian (M, 3, 12), jacobian_theta (M, 3)) from the world columns (M, 3, 7) of :func:`_jacobian`
    (a12, alpha12, v = s R p, q0, q1, q2, theta1) and J_l ((M, 3, 3) or (3, 3); None in the base frame:
    no pose columns)."""
    m = len(world)
    if jl is None:
        jac = np.zeros((m, 3, 12))
        jac[:, :, :2] = world[:, :, :2]
        jac[:, :, 3:6] = world[:, :, 3:6]
    else:
        jac = np.empty((m, 3, 12))
        jac[:, :, :6] = world[:, :, :6]
        v0, v1, v2 = world[:, 0, 2], world[:, 1, 2], world[:, 2, 2]
        vx = np.empty((m, 3, 3))  # -[v]x
        vx[:, _DIAG3, _DIAG3] = 0.0
        vx[:, 0, 1], vx[:, 1, 2], vx[:, 2, 0] = v2, v0, v1
        np.negative(v2, out=vx[:, 1, 0])
        np.negative(v0, out=vx[:, 2, 1])
        np.negative(v1, out=vx[:, 0, 2])
        np.matmul(vx, jl, out=jac[:, :, 6:9])
        jac[:, :, 9:12] = _EYE3
    return jac, world[:, :, 6].copy()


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
