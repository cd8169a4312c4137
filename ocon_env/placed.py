"""A placed linkage of any family: mechanism + shape + scale + base pose + a point fixed on one link.

What every design file, viewer and exporter reads, for every family of :mod:`ocon_env.mechanisms`
(DESIGN.md section 13). The family's own normalized units are turned into world units by one scale,
and its frame 0 (z along axis 1, riding on the ground link n) is placed in the world by (R, t)::

    world frame j      = [[R, t], [0, 1]] @ S(F_j(joints)),   S: the translation of F_j times ``scale``
    traced point       = scale * R @ (F_k(joints) @ [point, 1])[:3] + t,   k = ``link``

Any link of a family may be the ground (DESIGN.md section 13): :func:`reground` relabels the loop so that
the family's link ``ground`` is last (its D-H rows and joint angles rotated by ``ground``: the family's
link ``ground + j`` (mod n) is link j of the relabeled loop, its joint ``ground + j`` joint j), and every
method of the interface then reads the relabeled loop, whose frame 0 rides on the chosen ground. A placed
linkage's ``link`` counts in the relabeled loop (link k is k links along the loop from the ground: the family's
link ``ground + k`` mod n), so the default coupler link keeps its distance from the ground.

Bennett's path synthesis keeps its own :class:`ocon_env.path.Design` (same fields, a closed-form curve
and its Jacobian); :func:`as_placed` turns one into this type, and the two agree to round-off
(tests/test_design_generic.py).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from . import mechanisms
from ._checks import as_finite
from .mechanisms.base import Mechanism, Symmetry
from .path import Design
from .path.rotations import _check_rotation  # the Design's own check (orthonormal to 1e-9, det +1)

_NEAREST_SAMPLES = 2048  # dense start of the nearest-phase search: 0.18 deg apart, well inside the Newton basin
_NEAREST_STEPS = 8  # Gauss-Newton steps on the input angle from there (quadratic: 3-4 reach round-off)


class Regrounded(Mechanism):
    """A family with another of its links as the ground: the loop relabeled so that link ``ground`` is last.

    Link j of this loop is the family's link ``ground + j`` (mod n, counted 1..n), joint j the family's joint
    ``ground + j``: the D-H rows and joint angles are the family's rolled by ``ground``, so frame j here is
    ``F_ground^-1 F_(ground + j)`` of the family's loop (the same motion seen from link ``ground``). Shape,
    feasibility, sampler and input angle are the family's (the input is still the family's input joint, now
    joint ``input_joint - ground`` mod n: a parameter of the one motion, not necessarily a ground joint).
    Built by :func:`reground`; the symmetry group is not carried over (identity only).
    """

    path_kernel = None

    def __init__(self, family: Mechanism, ground: int):
        self.family, self.ground = family, int(ground)
        self.name = f"{family.name}@ground{self.ground}"
        self.n_joints = family.n_joints
        self.shape_space = family.shape_space
        self.input_joint = (family.input_joint - self.ground) % family.n_joints
        self.coupler_link = family.coupler_link  # as many links from the ground as the family's own coupler
        self.protocol_point = family.protocol_point

    def feasible(self, x) -> np.ndarray:
        return self.family.feasible(x)

    def dh(self, x) -> np.ndarray:
        return np.roll(self.family.dh(x), -self.ground, axis=-2)

    def joint_angles(self, x, theta) -> np.ndarray:
        return np.roll(self.family.joint_angles(x, theta), -self.ground, axis=-1)

    def joint_rates(self, x, theta) -> np.ndarray:
        return np.roll(self.family.joint_rates(x, theta), -self.ground, axis=-1)

    def sample(self, rng, n: int) -> np.ndarray:
        return self.family.sample(rng, n)

    def unit_length(self, x) -> np.ndarray:
        return self.family.unit_length(x)

    def symmetries(self, x) -> list[Symmetry]:
        eye = np.eye(4)
        return [Symmetry("identity", np.asarray(x, dtype=np.float64), eye, eye, self.input_joint, 1.0)]


def check_ground(family: Mechanism, ground) -> int:
    """``ground`` (None: the family's own, link n) as a link number 1..n of ``family``; ``ValueError`` otherwise."""
    n = family.n_joints
    if ground is None:
        return n
    if isinstance(ground, bool) or not isinstance(ground, int | np.integer) or not 1 <= ground <= n:
        raise ValueError(f"ground must be a link number 1..{n} of {family.name} (its loop order), got {ground!r}")
    return int(ground)


@functools.lru_cache(maxsize=64)
def _regrounded(name: str, ground: int) -> Regrounded:
    return Regrounded(mechanisms.get(name), ground)


def reground(mechanism, ground=None) -> Mechanism:
    """The family ``mechanism`` (a name or a :class:`Mechanism`) with its link ``ground`` (1..n) as the ground.

    The family's own ground (link n, or None) returns the family itself, unchanged; any other a
    :class:`Regrounded` loop (one object per family and ground). A :class:`Regrounded` passed in is
    relabeled from its family's numbering (``ground`` counts the family's links)."""
    family = unground(mechanisms.get(mechanism))[0]
    g = check_ground(family, ground)
    return family if g == family.n_joints else _regrounded(family.name, g)


def unground(mechanism) -> tuple[Mechanism, int]:
    """(the registered family, the ground link in its numbering) of a family or a :class:`Regrounded` loop."""
    m = mechanisms.get(mechanism)
    return (m.family, m.ground) if isinstance(m, Regrounded) else (m, m.n_joints)


def _frozen(value) -> np.ndarray:
    a = np.array(value, dtype=np.float64)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class PlacedLinkage:
    """One linkage of a family, placed in the world, with the point it traces.

    Attributes:
        mechanism: the family's name (``ocon_env.mechanisms.names()``); a :class:`Mechanism` is taken by name.
        shape: x (k,), the family's shape vector (its ``shape_space`` names); must be feasible.
        scale: s > 0, world units per normalized unit of the family.
        point: q (3,), the traced point fixed in frame ``link``, normalized units.
        rotation: R (3, 3), a proper rotation: frame 0's axes in the world.
        translation: t (3,), frame 0's origin in the world (world units).
        link: k in 1..n-1, the frame carrying the point (default: the family's ``coupler_link``), counted in
            the loop relabeled so that ``ground`` is last (module docstring).
        ground: the family's link (1..n, its loop order) fixed in the world (default: n, the family's own).

    Raises:
        ValueError: naming the field, for an unknown family, a non-finite value, an infeasible
            shape, a scale <= 0, a wrong shape of array, a rotation that is not proper, a bad link.
    """

    mechanism: str
    shape: np.ndarray
    scale: float = 1.0
    point: np.ndarray = (0.0, 0.0, 0.0)
    rotation: np.ndarray = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    translation: np.ndarray = (0.0, 0.0, 0.0)
    link: int | None = None
    ground: int | None = None

    def __post_init__(self):
        family = mechanisms.get(self.mechanism)
        if isinstance(family, Regrounded):
            raise ValueError("mechanism must be a registered family; give a relabeled loop's ground as ground=")
        ground = check_ground(family, self.ground)
        x = family.check_shape(self.shape)
        if x.shape != (family.shape_space.size,):
            raise ValueError(f"{family.name} shape must have shape ({family.shape_space.size},), got {x.shape}")
        if not bool(family.feasible(x)):
            named = ", ".join(f"{n}={float(v):.6g}" for n, v in zip(family.shape_space.names, x, strict=True))
            raise ValueError(f"{family.name} shape ({named}) is not a feasible linkage of the family")
        scale = as_finite("scale", self.scale)
        if scale.shape != () or not float(scale) > 0.0:
            raise ValueError(f"scale must be a number > 0, got {self.scale!r}")
        point, translation = as_finite("point", self.point), as_finite("translation", self.translation)
        for name, v in (("point", point), ("translation", translation)):
            if v.shape != (3,):
                raise ValueError(f"{name} must have shape (3,), got {v.shape}")
        link = family.coupler_link if self.link is None else self.link
        if isinstance(link, bool) or not isinstance(link, int | np.integer) or not 1 <= link < family.n_joints:
            raise ValueError(
                f"link must be a moving link's frame index 1..{family.n_joints - 1} for {family.name}, got {link!r}"
            )
        for name, value in (
            ("mechanism", family.name),
            ("shape", _frozen(x)),
            ("scale", float(scale)),
            ("point", _frozen(point)),
            ("rotation", _frozen(_check_rotation("rotation", self.rotation))),
            ("translation", _frozen(translation)),
            ("link", int(link)),
            ("ground", ground),
        ):
            object.__setattr__(self, name, value)

    def __eq__(self, other) -> bool:
        if not isinstance(other, PlacedLinkage):
            return NotImplemented
        mine, theirs = (
            (self.mechanism, self.scale, self.link, self.ground),
            (other.mechanism, other.scale, other.link, other.ground),
        )
        return mine == theirs and all(
            np.array_equal(getattr(self, f), getattr(other, f)) for f in ("shape", "point", "rotation", "translation")
        )

    __hash__ = None  # mutable-looking arrays inside: compare, do not hash

    # -- the family ---------------------------------------------------------------------------------

    @property
    def family(self) -> Mechanism:
        """The loop this design reads: the family relabeled so that its link ``ground`` is last (:func:`reground`)."""
        return reground(self.mechanism, self.ground)

    @property
    def default_ground(self) -> bool:
        """Whether the ground is the family's own (its link n)."""
        return self.ground == self.n_joints

    def family_link(self, link: int | None = None) -> int:
        """The family's number (1..n) of relabeled link ``link`` (default: the point's link)."""
        k = self.link if link is None else int(link)
        return (self.ground + k - 1) % self.n_joints + 1

    @property
    def n_joints(self) -> int:
        return self.family.n_joints

    @property
    def input_joint(self) -> int:
        """The driven joint (0-based): ``joint_angles(t)[..., input_joint] == t``."""
        return self.family.input_joint

    def shape_dict(self) -> dict[str, float]:
        """The shape by its ``shape_space`` names."""
        return {n: float(v) for n, v in zip(self.family.shape_space.names, self.shape, strict=True)}

    # -- geometry in the world ------------------------------------------------------------------------

    def dh(self) -> np.ndarray:
        """D-H rows (n, 3) [a_j, alpha_j, d_j] in world units: the family's rows, lengths times the scale."""
        return self.family.dh(self.shape) * np.array([self.scale, 1.0, self.scale])

    def base(self) -> np.ndarray:
        """Frame 0 in the world (4, 4)."""
        out = np.eye(4)
        out[:3, :3], out[:3, 3] = self.rotation, self.translation
        return out

    def joint_angles(self, theta) -> np.ndarray:
        """Every joint angle (..., n) of the closed loop at input angle(s) theta."""
        return self.family.joint_angles(self.shape, as_finite("theta", theta))

    def link_frames(self, theta) -> np.ndarray:
        """World frames F_0 .. F_n (..., n + 1, 4, 4) at input angle(s) theta (F_n = F_0: the loop closes)."""
        f = self.family.link_frames(self.shape, as_finite("theta", theta))
        out = np.empty_like(f)
        out[..., :3, :3] = self.rotation @ f[..., :3, :3]
        out[..., :3, 3] = self.scale * f[..., :3, 3] @ self.rotation.T + self.translation
        out[..., 3, :] = (0.0, 0.0, 0.0, 1.0)
        return out

    def trace(self, theta) -> np.ndarray:
        """World positions (..., 3) of the traced point at input angle(s) theta."""
        p = self.family.trace(self.shape, as_finite("theta", theta), self.point, self.link)
        return self.scale * p @ self.rotation.T + self.translation

    def velocity(self, theta) -> np.ndarray:
        """d position / d theta (..., 3) of the traced point in the world, theta the input angle."""
        v = self.family.trace_velocity(self.shape, as_finite("theta", theta), self.point, self.link)
        return self.scale * v @ self.rotation.T

    def joint_points(self, theta) -> np.ndarray:
        """World positions (..., n, 3) of joints 1..n: joint j sits at the origin of frame j - 1, on axis j."""
        return self.link_frames(theta)[..., :-1, :3, 3]

    def link_lengths(self) -> np.ndarray:
        """(n,) world length of each link's offset path from axis j to axis j + 1 (|d_j| + |a_j|)."""
        rows = self.dh()
        return np.abs(rows[:, 0]) + np.abs(rows[:, 2])

    def phases(self, waypoints) -> np.ndarray:
        """(N,) the input angle of the curve point nearest each waypoint (dense start, then Gauss-Newton)."""
        w = as_finite("waypoints", waypoints)
        if w.ndim != 2 or w.shape[1] != 3:
            raise ValueError(f"waypoints must have shape (N, 3), got {w.shape}")
        grid = np.linspace(0.0, 2.0 * math.pi, _NEAREST_SAMPLES, endpoint=False)
        c = self.trace(grid)  # (S, 3)
        t = grid[np.argmin(((w[:, None, :] - c[None]) ** 2).sum(-1), axis=1)]
        for _ in range(_NEAREST_STEPS):  # minimize |p(t) - w|^2: dt = -v.(p - w) / |v|^2
            r, v = self.trace(t) - w, self.velocity(t)
            t = t - (v * r).sum(-1) / np.maximum((v * v).sum(-1), 1e-300)
        return np.mod(t, 2.0 * math.pi)

    def to_bennett(self) -> Design:
        """The same linkage as Bennett's path :class:`~ocon_env.path.Design` (Bennett, point on link 2 only)."""
        if (
            self.mechanism != "bennett"
            or self.link != mechanisms.get("bennett").coupler_link
            or not self.default_ground
        ):
            raise ValueError(f"only a Bennett linkage with its point on link 2 is a path Design, got {self!r}")
        a12, alpha12 = self.shape
        return Design(a12, alpha12, self.scale, self.point, self.rotation, self.translation)

    def __repr__(self) -> str:
        shape = ", ".join(f"{k}={v:.6g}" for k, v in self.shape_dict().items())
        ground = "" if self.default_ground else f", ground link {self.ground}"
        return f"PlacedLinkage({self.mechanism}: {shape}, scale={self.scale:.6g}, point on link {self.link}{ground})"


def as_placed(design: Design | PlacedLinkage) -> PlacedLinkage:
    """Any design as a :class:`PlacedLinkage`: one passes through, a Bennett path Design is converted."""
    if isinstance(design, PlacedLinkage):
        return design
    if isinstance(design, Design):
        bennett = mechanisms.get("bennett")
        return PlacedLinkage(
            bennett.name,
            [design.a12, design.alpha12],
            design.scale,
            design.point,
            design.rotation,
            design.translation,
            bennett.coupler_link,
        )
    raise ValueError(f"expected an ocon_env.path.Design or a PlacedLinkage, got {type(design).__name__}")
