"""The design (DESIGN.md sections 8 and 10): a Bennett coupler point placed in the world, and its feasibility.

A :class:`Design` is 12 numbers: the shape (a12 in (0, 1), alpha12; a12 + a23 = 1, the mechanism's
normalization), a scale s > 0, a point q fixed in the coupler frame (link 23, the frame of T1 T2,
origin at joint 3, normalized units) and the base pose (R in SO(3), t). Its traced point is

    w(theta1) = s R p(theta1; a12, alpha12, q) + t,    p = MECHANISM.coupler_trace(...)

with every formula of the linkage read from the Bennett member (:mod:`.kernel`: the mechanism's
feasibility, D-H table and closed forms, and its path kernel).

Flat form (what optimizers and :func:`ocon_env.path.fit` take), ``x`` of shape (..., 12)::

    x = [a12, alpha12, log s, q0, q1, q2, r0, r1, r2, t0, t1, t2]

with r the rotation vector of R (R = exp([r]x), Rodrigues); log s keeps the scale positive.

Parameters are not comparable directly: :meth:`Design.reversed`, :meth:`Design.axes_flipped` and
:func:`equivalent_designs` give the other designs with the identical curve.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np

from .._checks import as_finite, last_dim
from .kernel import KERNEL, MECHANISM
from .rotations import _check_rotation, _rotation_one, rotation_matrix, rotation_vector

SCHEMA = "ocon.design"
SCHEMA_VERSION = 1
_OUT_OF_DOMAIN = KERNEL.OUT_OF_DOMAIN  # excess of a design with a12 outside (0, 1), plus its distance to the interval
_EXCESS_CAP = KERNEL.EXCESS_CAP  # the cap of a Gate-1 excess, so the penalty stays finite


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
        if not bool(MECHANISM.feasible(np.array([a12, alpha12]))):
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

    def _shape(self) -> np.ndarray:
        """The mechanism's shape vector (a12, alpha12)."""
        return np.array([self.a12, self.alpha12])

    def _dh(self) -> np.ndarray:
        """The mechanism's D-H rows (4, 3) [a, alpha, d] of links 12, 23, 34, 41, normalized units (read-only;
        computed once per design)."""
        rows = self.__dict__.get("_dh_rows")
        if rows is None:
            rows = MECHANISM.dh(self._shape())
            rows.setflags(write=False)
            object.__setattr__(self, "_dh_rows", rows)
        return rows

    @property
    def a23(self) -> float:
        return float(self._dh()[1, 0])

    @property
    def alpha23(self) -> float:
        return float(self._dh()[1, 1])

    def base_trace(self, theta1) -> np.ndarray:
        """Positions (..., 3) of the traced point in the base frame (normalized units, no pose) at theta1."""
        return MECHANISM.coupler_trace(self._shape(), theta1, self.point)

    def trace(self, theta1) -> np.ndarray:
        """World positions (..., 3) of the traced point at driving angle(s) theta1 of any shape."""
        return self.scale * self.base_trace(theta1) @ self.rotation.T + self.translation

    def velocity(self, theta1) -> np.ndarray:
        """Exact dw/dtheta1 (..., 3) in the world, from the mechanism's closed form (``coupler_velocity``)."""
        v = MECHANISM.coupler_velocity(self._shape(), theta1, self.point)
        return self.scale * v @ self.rotation.T

    def joints(self, theta1) -> np.ndarray:
        """World positions (..., 4, 3) of joints 1-4 (joints 1 and 4 are on the ground link)."""
        p = MECHANISM.joint_positions(self._shape(), as_finite("theta1", theta1))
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

        The element "reversed" of ``MECHANISM.symmetries``: the shape stays, the base frame moves to J4
        and the coupler point is re-expressed in the frame at J2 (derivation: the kernel's
        ``reversed_pose``); the new driving angle is the old joint-2 angle. An involution:
        ``d.reversed().reversed() == d`` to round-off.
        """
        return self._image("reversed")

    def axes_flipped(self) -> Design:
        """The same mechanism with all four joint axes reversed: the identical coupler curve.

        The element "axes_flipped" of ``MECHANISM.symmetries``: every frame turned by Rx(pi), so
        R' = R Rx(pi), q' = (q0, -q1, -q2), t' = t, theta1' = -theta1 (derivation, and why no other
        flip keeps the family: the kernel's ``axes_flipped_pose``).
        """
        return self._image("axes_flipped")

    def _image(self, name: str, done: dict | None = None) -> Design:
        """The design under the symmetry element ``name`` (names of ``MECHANISM.symmetries``; "a+b": a, then
        b); ``done`` holds the images already made, by name, and receives the new ones. The kernel's maps
        keep the shape, so its D-H rows are read once."""
        done = {} if done is None else done
        d, dh, key = self, self._dh(), ""
        for step in name.split("+"):
            if step == "identity":
                continue
            key = f"{key}+{step}" if key else step
            if key not in done:
                point, rotation, translation = KERNEL.SYMMETRY_POSES[step](
                    dh, d.scale, d.point, d.rotation, d.translation
                )
                done[key] = Design(d.a12, d.alpha12, d.scale, point, rotation, translation)
                object.__setattr__(done[key], "_dh_rows", dh)  # the same shape
            d = done[key]
        return d

    def dh_table(self) -> list[list[float]]:
        """[a, alpha, d] of links 12, 23, 34, 41 in world units (d = 0): the mechanism's D-H table times the scale."""
        return (self._dh() * np.array([self.scale, 1.0, 1.0])).tolist()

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

    One design per element of ``MECHANISM.symmetries``, in its order:
    ``[design, design.reversed(), design.axes_flipped(), design.reversed().axes_flipped()]``: the group is
    {identity, reversal of the loop labels, flip of all four joint axes, both} (a Klein four-group: each
    element is its own inverse and the two commute). Phases map as theta1' = theta2(theta1), -theta1
    and -theta2(theta1). alpha12 + 2 pi k is the same design up to the value stored and is not listed.
    Use it to compare parameters modulo the symmetry, or for a min over the group in a loss. Tested:
    every pair traces the same curve to 1e-12.
    """
    done: dict = {}
    return [design._image(sym.name, done) for sym in MECHANISM.symmetries(design._shape())]


def feasibility(x) -> tuple[np.ndarray, np.ndarray]:
    """(feasible, excess) of flat designs (..., 12); excess >= 0 is 0 exactly on feasible designs.

    excess = min(|(a23/a12) sin alpha12| - 1, 1e6) where 0 < a12 < 1 (Gate 1), and
    1e6 + the distance of a12 to [0, 1] otherwise (the kernel's ``excess``), so the penalty
    ``INFEASIBLE_FIT + excess`` of :func:`ocon_env.path.fit` is finite and decreases toward the feasible
    set along a12 and alpha12.
    """
    x = np.asarray(x, dtype=np.float64)
    excess = KERNEL.excess(x[..., 0], x[..., 1])
    return excess == 0.0, excess


def _all_feasible(x: np.ndarray) -> bool:
    """Whether every flat design (B, 12) is feasible (:func:`feasibility`'s excess is 0), in a few calls."""
    return KERNEL.all_feasible(x[:, 0], x[:, 1])


_penalty_one = KERNEL.excess_one  # feasibility's excess of one design (a12, alpha12) as floats
