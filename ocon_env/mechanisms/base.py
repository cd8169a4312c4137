"""The interface every over-constrained family implements, and the D-H machinery they share.

Convention for any closed nR loop (DESIGN.md section 11): link transform
``T_j = Rz(theta_j) Tz(d_j) Tx(a_j) Rx(alpha_j)``, loop closure ``T_1 ... T_n = I``; link j runs from
axis j to axis j + 1 and frame j = T_1 ... T_j rides on link j (z along axis j + 1, x along common
normal j). Frame 0 = frame n rides on the ground, the last link. The input angle is that of one joint
(``input_joint``; theta_1 for Bennett).

A family supplies only what is particular to it: its shape parameters, feasibility, D-H table, joint
angles and their rates against the input, a sampler and its symmetry group. Link frames, traced
points of any link, their velocities and the loop residual follow here from those, once for all
families, so a point fixed on any link can be traced and every family is checked the same way.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from .._checks import as_finite, last_dim


def dh_transform(theta, a, alpha, d=0.0) -> np.ndarray:
    """Link transform ``Rz(theta) Tz(d) Tx(a) Rx(alpha)``, shape (..., 4, 4); all arguments broadcast."""
    theta, a, alpha, d = np.broadcast_arrays(
        as_finite("theta", theta), as_finite("a", a), as_finite("alpha", alpha), as_finite("d", d)
    )
    ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
    out = np.zeros(theta.shape + (4, 4))
    out[..., 0, :] = np.stack([ct, -st * ca, st * sa, a * ct], -1)
    out[..., 1, :] = np.stack([st, ct * ca, -ct * sa, a * st], -1)
    out[..., 2, 1], out[..., 2, 2], out[..., 2, 3], out[..., 3, 3] = sa, ca, d, 1.0
    return out


def chain_frames(dh: np.ndarray, joints: np.ndarray) -> np.ndarray:
    """Frames F_0 = I, F_j = T_1 ... T_j of a chain, shape (..., n + 1, 4, 4).

    Args:
        dh: (..., n, 3) rows [a_j, alpha_j, d_j].
        joints: (..., n) joint angles; broadcasts against ``dh[..., 0]``.
    """
    dh = np.asarray(dh, dtype=np.float64)
    joints = np.asarray(joints, dtype=np.float64)
    t = dh_transform(joints, dh[..., 0], dh[..., 1], dh[..., 2])  # (..., n, 4, 4)
    out = np.empty(t.shape[:-3] + (t.shape[-3] + 1, 4, 4))
    out[..., 0, :, :] = np.eye(4)
    for j in range(t.shape[-3]):
        out[..., j + 1, :, :] = out[..., j, :, :] @ t[..., j, :, :]
    return out


def loop_residual_of(frames: np.ndarray) -> np.ndarray:
    """max |F_n - I| over its 12 non-trivial entries, shape (...): zero on a closed loop."""
    return np.abs(frames[..., -1, :3, :] - np.eye(4)[:3, :]).max(axis=(-1, -2))


@dataclass(frozen=True)
class ShapeSpace:
    """A family's shape parameters: the vector x (..., k) every method of the family works on.

    Attributes:
        names: one name per entry of x.
        low, high: the sampling box (angles: one period).
        is_angle: which entries are angles (periodic; an angle-aware model represents them by sin, cos).
        scale: the normalization that removes the overall size ("a12 + a23 = 1").
    """

    names: tuple[str, ...]
    low: tuple[float, ...]
    high: tuple[float, ...]
    is_angle: tuple[bool, ...]
    scale: str

    def __post_init__(self):
        k = len(self.names)
        if not (len(self.low) == len(self.high) == len(self.is_angle) == k):
            raise ValueError("ShapeSpace fields must have one entry per shape parameter")

    @property
    def size(self) -> int:
        return len(self.names)


@dataclass(frozen=True)
class Symmetry:
    """One element of a family's symmetry group: a relabeling with the identical set of link motions.

    The relabeled linkage has shape ``shape``; its frame 0 is ``base`` (4 x 4, in the old frame 0)
    and its coupler frame is ``coupler`` (4 x 4, in the old coupler frame), so a point q of the old
    coupler frame is ``inv(coupler) q`` in the new one and both trace the same curve. Its input angle
    is ``input_sign * joints[input_joint]`` of the old configuration (0-based joint index).
    """

    name: str
    shape: np.ndarray
    base: np.ndarray
    coupler: np.ndarray
    input_joint: int
    input_sign: float


class Mechanism(ABC):
    """One over-constrained family (see the module docstring for the convention).

    Subclasses set the class attributes and implement the abstract methods; shapes are arrays
    (..., k) with k = ``shape_space.size`` and every method broadcasts theta against ``x[..., 0]``.
    """

    name: str
    n_joints: int
    shape_space: ShapeSpace
    input_joint: int = 0  # the driven joint (0-based): joint_angles(x, t)[..., input_joint] == t
    coupler_link: int  # the link whose frame carries the traced point (frame index, 1..n-1)
    protocol_point: tuple[float, float, float] = (0.0, 0.0, 0.0)  # the paper's tracked point, in that frame
    # Optional: a kernel for a fast path scorer, the family's coupler curve in closed form with its theta and
    # shape derivatives and scalar twins (Bennett's: ocon_env.mechanisms.bennett_path, whose docstring lists
    # what a kernel supplies). None: path synthesis traces the family through its link frames (trace).
    path_kernel = None

    # -- what a family supplies --------------------------------------------------------------------

    @abstractmethod
    def feasible(self, x) -> np.ndarray:
        """Boolean mask (...): which shapes are real linkages of this family."""

    @abstractmethod
    def dh(self, x) -> np.ndarray:
        """D-H rows (..., n, 3) [a_j, alpha_j, d_j] in loop order, in the family's normalized units."""

    @abstractmethod
    def joint_angles(self, x, theta) -> np.ndarray:
        """Every joint angle (..., n) of the closed loop at input angle theta (of joint ``input_joint``)."""

    @abstractmethod
    def joint_rates(self, x, theta) -> np.ndarray:
        """d theta_j / d theta (..., n) along the motion, theta the input angle (its own entry is 1)."""

    @abstractmethod
    def sample(self, rng, n: int) -> np.ndarray:
        """``n`` feasible shapes (n, k) drawn from the family's sampling distribution."""

    def symmetries(self, x) -> list[Symmetry]:
        """The group of relabelings with identical curves, identity first (default: identity only)."""
        eye = np.eye(4)
        return [Symmetry("identity", np.asarray(x, dtype=np.float64), eye, eye, self.input_joint, 1.0)]

    def unit_length(self, x) -> np.ndarray:
        """The length (...) the paper's stage-1 normalization divides positions by (default: the shape's
        own scale, 1). Bennett's dataset divides by a23, not by its scale a12 + a23."""
        return np.ones(np.shape(self.check_shape(x))[:-1])

    def torch_trace(self, x, theta, point=None):
        """Differentiable twin of :meth:`trace` at the coupler link: torch x (..., k), theta (F,) -> (..., F, 3)."""
        raise NotImplementedError(f"{self.name} has no torch twin yet")

    # -- what follows for every family -------------------------------------------------------------

    def check_shape(self, x) -> np.ndarray:
        """``x`` as a finite float array (..., k); ``ValueError`` naming the family otherwise."""
        x = as_finite(f"{self.name} shape", x)
        last_dim(f"{self.name} shape", x, self.shape_space.size)
        return x

    def link_frames(self, x, theta) -> np.ndarray:
        """Frames F_0 .. F_n (..., n + 1, 4, 4) at input angle theta, by a plain D-H product."""
        x = self.check_shape(x)
        return chain_frames(self.dh(x), self.joint_angles(x, theta))

    def loop_residual(self, x, theta) -> np.ndarray:
        """max |T_1 ... T_n - I| (...) at input angle theta: round-off on every feasible shape."""
        return loop_residual_of(self.link_frames(x, theta))

    def trace(self, x, theta, point=None, link: int | None = None) -> np.ndarray:
        """Position (..., 3) in frame 0 of a point fixed in frame ``link`` (default: the coupler and the
        protocol's point)."""
        link, q = self._where(link, point)
        f = self.link_frames(x, theta)[..., link, :, :]
        return f[..., :3, :3] @ q + f[..., :3, 3]

    def trace_velocity(self, x, theta, point=None, link: int | None = None) -> np.ndarray:
        """d position / d theta (..., 3) of the point of :meth:`trace`, theta the input angle.

        Joint j turns everything from frame j on about axis j (the z of frame j - 1, through its
        origin), so v = sum_{j <= link} rate_j z_{j-1} x (p - o_{j-1}).
        """
        link, q = self._where(link, point)
        f = self.link_frames(x, theta)
        rates = self.joint_rates(x, theta)
        p = f[..., link, :3, :3] @ q + f[..., link, :3, 3]
        v = np.zeros_like(p)
        for j in range(link):
            v += rates[..., j, None] * np.cross(f[..., j, :3, 2], p - f[..., j, :3, 3])
        return v

    def _where(self, link, point) -> tuple[int, np.ndarray]:
        link = self.coupler_link if link is None else int(link)
        if not 0 <= link <= self.n_joints:
            raise ValueError(f"link must be a frame index in 0..{self.n_joints} for {self.name}, got {link}")
        q = np.asarray(self.protocol_point if point is None else as_finite("point", point), dtype=np.float64)
        if q.shape != (3,):
            raise ValueError(f"point must be a length-3 vector in frame {link}, got shape {q.shape}")
        return link, q

    def __repr__(self) -> str:
        return f"<Mechanism {self.name}: {self.n_joints}R, shape {self.shape_space.names}>"
