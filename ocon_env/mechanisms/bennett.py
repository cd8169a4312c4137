"""Bennett 4R, the first member of :mod:`ocon_env.mechanisms`: exact kinematics in closed form (numpy).

Conventions (DESIGN.md section 2, paper eq. 1):

* link transform ``T(theta, a, alpha) = Rz(theta) @ Tx(a) @ Rx(alpha)``, offsets d = 0;
* Bennett conditions a34 = a12, a41 = a23, alpha34 = alpha12, alpha41 = alpha23,
  sin(alpha12) / a12 = sin(alpha23) / a23 and the scale a12 + a23 = 1;
* alpha23 on the principal branch of arcsin (our convention; the paper names none);
* loop closure theta3 = -theta1, theta4 = -theta2, tan(theta1/2) tan(theta2/2) = K with
  K = sin((alpha23 + alpha12)/2) / sin((alpha23 - alpha12)/2) = 1 / (a23 cos alpha12 - a12 cos alpha23)
  (the second form is exact near alpha12 = 0, pi, 2 pi, where the first cancels; see closure_constant).

The traced point is fixed in the coupler's frame (link 23, the frame of ``T1 @ T2``); its default,
the frame origin, is joint 3, the paper's "third joint endpoint". All functions broadcast over any
batch shape of (a12, alpha12). Positions are in raw units (a12 + a23 = 1).

The hot path :func:`trajectory` is trig-free per frame: with t = tan(theta2/2) = N c / (D s)
(c, s the half-angle cosine and sine of theta1), cos(theta2) and sin(theta2) are rational in N c and
D s, so a frame costs a dozen multiply-adds and no transcendental calls.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._checks import as_finite, bennett_params, last_dim, positive_int
from .base import Mechanism, ShapeSpace, Symmetry, dh_transform

TWO_PI = 2.0 * np.pi
_CHUNK = 64  # mechanisms per block in trajectory(): keeps every temporary inside L2


@dataclass(frozen=True)
class Bennett:
    """One Bennett linkage: the two free parameters and the derived ones."""

    a12: float
    alpha12: float

    def __post_init__(self):
        _, ok = alpha23(self.a12, self.alpha12)
        if not bool(ok):
            raise ValueError(
                f"infeasible Bennett pair a12={self.a12}, alpha12={self.alpha12}: "
                "|(a23/a12) sin(alpha12)| > 1, so no real alpha23 exists (Gate 1)"
            )

    @property
    def a23(self) -> float:
        return 1.0 - self.a12

    @property
    def alpha23(self) -> float:
        return float(alpha23(self.a12, self.alpha12)[0])


def alpha23(a12, alpha12) -> tuple[np.ndarray, np.ndarray]:
    """alpha23 on the principal branch and the feasibility mask (the paper's Gate 1).

    Returns:
        (alpha23, feasible): alpha23 is arcsin of the clipped Bennett ratio, so it is finite even
        where ``feasible`` is False; never use it there.
    """
    a12, alpha12 = bennett_params(a12, alpha12)
    ratio = (1.0 - a12) / a12 * np.sin(alpha12)
    feasible = np.abs(ratio) <= 1.0
    return np.arcsin(np.clip(ratio, -1.0, 1.0)), feasible


def require_feasible(a12, alpha12) -> np.ndarray:
    """``ValueError`` if any pair fails Gate 1; returns alpha23 otherwise."""
    a23_twist, ok = alpha23(a12, alpha12)
    if not np.all(ok):
        bad = np.argwhere(~np.atleast_1d(ok))
        first = tuple(int(i) for i in bad[0])
        a12b, al12b = np.broadcast_arrays(np.atleast_1d(a12), np.atleast_1d(alpha12))
        raise ValueError(
            f"{len(bad)} infeasible (a12, alpha12) pair(s) (Gate 1: |(a23/a12) sin alpha12| > 1), "
            f"first at index {first}: a12={float(a12b[first])}, alpha12={float(al12b[first])}"
        )
    return a23_twist


def closure_constant(a12, alpha12) -> tuple[np.ndarray, np.ndarray]:
    """Numerator N and denominator D of K = N / D, scaled so that N = 1 and D = a23 cos a12 - a12 cos a23.

    sin((b + a)/2) / sin((b - a)/2) = (sin b + sin a) / sin(b - a) (b = alpha23, a = alpha12), and
    with sin b = (a23/a12) sin a the common factor sin(a) / a12 cancels. The half-angle form loses
    all digits near alpha12 = 0, pi, 2 pi (it subtracts nearly equal angles); this one loses none.
    D = 0 only at a12 = 1/2, kept apart so the caller can use atan2.
    """
    twist23 = require_feasible(a12, alpha12)
    return _closure_nd(np.asarray(a12, dtype=np.float64), np.asarray(alpha12, dtype=np.float64), twist23)


def _closure_nd(a12, alpha12, twist23):
    d = (1.0 - a12) * np.cos(alpha12) - a12 * np.cos(twist23)
    return np.ones_like(d), d


def driving_angles(n_frames: int = 360, phase: float = 0.0) -> np.ndarray:
    """theta1 at ``n_frames`` uniform samples of one turn, starting at ``phase``."""
    n_frames = positive_int("n_frames", n_frames)
    phase = float(as_finite("phase", phase))
    return phase + TWO_PI * np.arange(n_frames) / n_frames


def joint_angles(theta1, a12, alpha12) -> np.ndarray:
    """The closed-form loop closure: (theta1, theta2, theta3, theta4), shape (..., 4).

    theta2 = 2 atan2(N cos(theta1/2), D sin(theta1/2)) is continuous over the whole cycle and
    needs no division (an overall sign flip of N and D moves theta2 by 2 pi only).
    """
    theta1 = as_finite("theta1", theta1)
    return _joint_angles(theta1, *closure_constant(a12, alpha12))


def _theta2(theta1, n, d):
    return 2.0 * np.arctan2(n * np.cos(0.5 * theta1), d * np.sin(0.5 * theta1))


def _joint_angles(theta1, n, d) -> np.ndarray:
    theta1, theta2 = np.broadcast_arrays(theta1, _theta2(theta1, n, d))
    return np.stack([theta1, theta2, -theta1, -theta2], axis=-1)


def loop_transforms(theta1, a12, alpha12) -> np.ndarray:
    """T1..T4 at the closed-form joint angles, shape (..., 4, 4, 4) (link, row, col)."""
    a12, alpha12 = bennett_params(a12, alpha12)
    twist23 = require_feasible(a12, alpha12)
    q = _joint_angles(as_finite("theta1", theta1), *_closure_nd(a12, alpha12, twist23))
    a = np.stack(np.broadcast_arrays(a12, 1.0 - a12, a12, 1.0 - a12), -1)
    al = np.stack(np.broadcast_arrays(alpha12, twist23, alpha12, twist23), -1)
    return dh_transform(q, a, al)


def closure_residual(theta1, a12, alpha12) -> np.ndarray:
    """max |T1 T2 T3 T4 - I| over the 12 non-trivial entries, shape (...)."""
    t = loop_transforms(theta1, a12, alpha12)
    prod = t[..., 0, :, :] @ t[..., 1, :, :] @ t[..., 2, :, :] @ t[..., 3, :, :]
    return np.abs(prod - np.eye(4))[..., :3, :].max(axis=(-1, -2))


def _coupler_point(point) -> np.ndarray | None:
    if point is None:
        return None
    q = as_finite("point", point)
    if q.shape != (3,):
        raise ValueError(f"point must be a length-3 vector in the coupler frame, got shape {q.shape}")
    return None if not np.any(q) else q


def trajectory(a12, alpha12, n_frames: int = 360, phase: float = 0.0, point=None) -> np.ndarray:
    """Positions of the traced point over one turn of theta1, shape (..., n_frames, 3), raw units.

    Args:
        a12: link length(s) in (0, 1); a23 = 1 - a12.
        alpha12: twist angle(s) in radians (any finite value; the pair must pass Gate 1).
        n_frames: samples of theta1 over [phase, phase + 2 pi).
        phase: driving angle of frame 0.
        point: coordinates (3,) of the traced point in the coupler frame (link 23, the frame of
            T1 T2); None or zeros is joint 3.

    Raises:
        ValueError: on bad input or any pair that fails Gate 1 (use :func:`alpha23` for the mask).
    """
    q = _coupler_point(point)
    theta = driving_angles(n_frames, phase)
    if q is not None:
        a12, alpha12 = bennett_params(a12, alpha12)
        return coupler_positions(theta, a12[..., None], alpha12[..., None], q)
    a12, alpha12 = bennett_params(a12, alpha12)
    twist23 = require_feasible(a12, alpha12)
    n, d = _closure_nd(a12, alpha12, twist23)
    shape = a12.shape
    a12f, tw23f, nf, df = (x.reshape(-1) for x in (a12, twist23, n, d))
    out = np.empty((a12f.size, theta.size, 3))
    _joint3_block(theta, a12f, tw23f, nf, df, out)
    return out.reshape(shape + (theta.size, 3))


def _joint3_block(theta, a12, twist23, n, d, out) -> None:
    """Fill ``out`` (M, F, 3) with joint-3 positions, trig-free per frame, in cache-sized blocks.

    Joint 3 is the origin of (T3 T4)^-1, which gives the circle about the joint-4 axis directly:
    p = (-a23 - a12 cos theta2, -a12 cos(alpha23) sin theta2, a12 sin(alpha23) sin theta2), and with
    A = D sin(theta1/2), B = N cos(theta1/2): cos theta2 = (A^2 - B^2) / (A^2 + B^2),
    sin theta2 = 2 A B / (A^2 + B^2).
    """
    ch, sh = np.cos(0.5 * theta), np.sin(0.5 * theta)
    x0 = a12 - (1.0 - a12)  # -a23 - a12 cos theta2 = a12 - a23 - 2 a12 A^2 / (A^2 + B^2)
    cx, cy, cz = -2.0 * a12, -2.0 * a12 * np.cos(twist23), 2.0 * a12 * np.sin(twist23)
    for lo in range(0, a12.size, _CHUNK):
        sl = slice(lo, lo + _CHUNK)
        a = d[sl, None] * sh
        b = n[sl, None] * ch
        ab = a * b
        a *= a
        b *= b
        b += a
        np.reciprocal(b, out=b)  # 1 / (A^2 + B^2), never 0 on a feasible pair
        a *= b
        ab *= b
        o = out[sl]
        np.multiply(a, cx[sl, None], out=o[..., 0])
        o[..., 0] += x0[sl, None]
        np.multiply(ab, cy[sl, None], out=o[..., 1])
        np.multiply(ab, cz[sl, None], out=o[..., 2])


def _frames(theta1, a12, alpha12):
    """Joint origins o1, o2 (joint 2, joint 3), R2 and the joint-2 axis at theta1, for any point."""
    a12, alpha12 = bennett_params(a12, alpha12)
    theta1 = as_finite("theta1", theta1)
    twist23 = require_feasible(a12, alpha12)
    n, d = _closure_nd(a12, alpha12, twist23)
    theta2 = _theta2(theta1, n, d)
    r1 = _rot(theta1, alpha12)
    r12 = r1 @ _rot(theta2, twist23)
    c1, s1 = np.cos(theta1), np.sin(theta1)
    o1 = a12[..., None] * np.stack(np.broadcast_arrays(c1, s1, np.zeros_like(c1)), -1)
    o2 = o1 + (1.0 - a12)[..., None] * r12[..., :, 0]
    dtheta2 = -n * d / ((d * np.sin(0.5 * theta1)) ** 2 + (n * np.cos(0.5 * theta1)) ** 2)
    return o1, o2, r12, r1[..., :, 2], dtheta2


def _rot(theta, alpha) -> np.ndarray:
    """Rotation part of the D-H transform, (..., 3, 3)."""
    return dh_transform(theta, 0.0, alpha)[..., :3, :3]


def coupler_positions(theta1, a12, alpha12, point=None) -> np.ndarray:
    """Position (..., 3) of a point fixed in the coupler frame at driving angle(s) theta1.

    theta1 broadcasts against the parameters: pass theta1 of shape (F,) and parameters of shape
    (B, 1) for a (B, F, 3) result.
    """
    q = np.zeros(3) if point is None else as_finite("point", point)
    last_dim("point", q, 3)
    _, o2, r12, _, _ = _frames(theta1, a12, alpha12)
    return o2 + np.einsum("...ij,j->...i", r12, q)


def velocity(theta1, a12, alpha12, point=None) -> np.ndarray:
    """Exact dp/dtheta1 (..., 3) of the traced point (joint 3 by default).

    The base rotates the whole chain about z and joint 2 turns the coupler about its own axis, so
    dp/dtheta1 = z x p + (dtheta2/dtheta1) k2 x (p - o1) with dtheta2/dtheta1 = -N D / (D^2 s^2 + N^2 c^2).
    """
    q = np.zeros(3) if point is None else as_finite("point", point)
    last_dim("point", q, 3)
    o1, o2, r12, k2, dtheta2 = _frames(theta1, a12, alpha12)
    p = o2 + np.einsum("...ij,j->...i", r12, q)
    z_cross_p = np.stack([-p[..., 1], p[..., 0], np.zeros_like(p[..., 0])], -1)
    return z_cross_p + dtheta2[..., None] * np.cross(k2, p - o1)


def trajectory_velocity(a12, alpha12, n_frames: int = 360, phase: float = 0.0, point=None) -> np.ndarray:
    """Exact dp/dtheta1 over the same frames as :func:`trajectory`, shape (..., n_frames, 3)."""
    theta = driving_angles(n_frames, phase)
    a12, alpha12 = bennett_params(a12, alpha12)
    return velocity(theta, a12[..., None], alpha12[..., None], point)


# -- the Mechanism member --------------------------------------------------------------------------


def _rx_pi() -> np.ndarray:
    return np.diag([1.0, -1.0, -1.0, 1.0])


class BennettMechanism(Mechanism):
    """Bennett 4R: shape x = (a12, alpha12), links (a12, alpha12), (a23, alpha23), (a12, alpha12),
    (a23, alpha23) with a23 = 1 - a12 and alpha23 on the principal branch; joint angles
    (theta1, theta2, -theta1, -theta2). The paper's tracked point is joint 3, the origin of frame 2."""

    name = "bennett"
    n_joints = 4
    shape_space = ShapeSpace(
        names=("a12", "alpha12"),
        low=(0.0, 0.0),
        high=(1.0, TWO_PI),
        is_angle=(False, True),
        scale="a12 + a23 = 1",
    )
    coupler_link = 2
    protocol_point = (0.0, 0.0, 0.0)

    def feasible(self, x) -> np.ndarray:
        x = self.check_shape(x)
        a12, alpha12 = x[..., 0], x[..., 1]
        inside = (a12 > 0.0) & (a12 < 1.0)
        safe = np.where(inside, a12, 0.5)
        return inside & (np.abs((1.0 - safe) / safe * np.sin(alpha12)) <= 1.0)

    def dh(self, x) -> np.ndarray:
        x = self.check_shape(x)
        a12, alpha12 = x[..., 0], x[..., 1]
        twist23 = require_feasible(a12, alpha12)
        zero = np.zeros_like(a12)
        links = [(a12, alpha12), (1.0 - a12, twist23), (a12, alpha12), (1.0 - a12, twist23)]
        return np.stack([np.stack([a, al, zero], -1) for a, al in links], -2)

    def unit_length(self, x) -> np.ndarray:
        """a23 = 1 - a12: the paper's stage 1 puts a23 = 1 (DESIGN.md section 3)."""
        return 1.0 - self.check_shape(x)[..., 0]

    def joint_angles(self, x, theta) -> np.ndarray:
        x = self.check_shape(x)
        return joint_angles(theta, x[..., 0], x[..., 1])

    def joint_rates(self, x, theta) -> np.ndarray:
        x = self.check_shape(x)
        n, d = closure_constant(x[..., 0], x[..., 1])
        theta = as_finite("theta", theta)
        r = -n * d / ((d * np.sin(0.5 * theta)) ** 2 + (n * np.cos(0.5 * theta)) ** 2)
        one, r = np.broadcast_arrays(np.ones_like(theta), r)
        return np.stack([one, r, -one, -r], -1)

    def sample(self, rng, n: int) -> np.ndarray:
        """Uniform over the paper's candidate box (a12 in [0.02, 0.98], alpha12 in [0, 2 pi)), Gate 1 kept."""
        rng = np.random.default_rng(rng)
        n = positive_int("n", n)
        out = np.empty((0, 2))
        while len(out) < n:
            x = np.stack([rng.uniform(0.02, 0.98, 2 * n), rng.uniform(0.0, TWO_PI, 2 * n)], -1)
            out = np.concatenate([out, x[self.feasible(x)]])
        return out[:n]

    def symmetries(self, x) -> list[Symmetry]:
        """{identity, loop reversal J1..J4 -> J4..J1, all four axes flipped, both}: a Klein four-group.

        Reversal (derivation in ``ocon_env.path.Design.reversed``): the shape stays, the new frame 0
        sits at J4 = (-a23, 0, 0) with axes the columns of M = [[-1, 0, 0], [0, -c, s], [0, s, c]]
        (c, s of alpha23), the new coupler frame at J2 = (-a23, 0, 0) of frame 2 with the same M, and
        the new input is the old theta2. Flip: every frame turned by Rx(pi), every angle negated.
        """
        x = self.check_shape(x)
        if x.shape != (2,):
            raise ValueError(f"symmetries take one shape (2,), got {x.shape}")
        b = float(require_feasible(x[0], x[1]))
        c, s = np.cos(b), np.sin(b)
        rev = np.eye(4)
        rev[:3, :3] = [[-1.0, 0.0, 0.0], [0.0, -c, s], [0.0, s, c]]
        rev[0, 3] = -(1.0 - x[0])
        flip = _rx_pi()
        eye = np.eye(4)
        return [
            Symmetry("identity", x.copy(), eye, eye, 0, 1.0),
            Symmetry("reversed", x.copy(), rev, rev, 1, 1.0),
            Symmetry("axes_flipped", x.copy(), flip, flip, 0, -1.0),
            Symmetry("reversed+axes_flipped", x.copy(), rev @ flip, rev @ flip, 1, -1.0),
        ]

    def torch_trace(self, x, theta, point=None):
        """Differentiable twin of :meth:`trace`: x (..., 2) and theta (F,) torch tensors -> (..., F, 3)."""
        from . import bennett_torch

        a12, alpha12 = x[..., :1], x[..., 1:]
        twist23, _ = bennett_torch.alpha23(a12, alpha12)
        if point is None:
            return bennett_torch.joint3_at(theta, a12, alpha12, twist23)
        q = bennett_torch._as_tensor("point", point, like=a12)
        return bennett_torch.coupler_at(theta, a12, alpha12, twist23, q)

    # -- path synthesis: the kernel of the fast path scorer and the closed forms a placed design reads ----

    @property
    def path_kernel(self):
        """Bennett's path kernel, :mod:`ocon_env.mechanisms.bennett_path` (see :attr:`Mechanism.path_kernel`)."""
        from . import bennett_path  # the scorer's kernel, loaded when a path scorer first asks for it

        return bennett_path

    def coupler_trace(self, x, theta, point=None) -> np.ndarray:
        """Position (..., 3) in frame 0 of a point fixed in the coupler frame, in closed form: the numbers
        of :func:`coupler_positions` (theta broadcasts against ``x[..., 0]``; point None: joint 3)."""
        x = self.check_shape(x)
        return coupler_positions(theta, x[..., 0], x[..., 1], point)

    def coupler_velocity(self, x, theta, point=None) -> np.ndarray:
        """d position / d theta (..., 3) of :meth:`coupler_trace`'s point, in closed form (:func:`velocity`)."""
        x = self.check_shape(x)
        return velocity(theta, x[..., 0], x[..., 1], point)

    def joint_positions(self, x, theta) -> np.ndarray:
        """Positions (..., 4, 3) in frame 0 of joints 1-4 at input angle theta, in closed form: J1 at the
        origin, J2 = a12 (cos theta, sin theta, 0), J3 the coupler frame's origin, J4 = (-a23, 0, 0)
        (J1 and J4 on the ground link)."""
        x = self.check_shape(x)
        theta = as_finite("theta", theta)
        a12, alpha12 = x[..., 0], x[..., 1]
        j3 = coupler_positions(theta, a12, alpha12)
        c, s = np.cos(theta), np.sin(theta)
        out = np.zeros(j3.shape[:-1] + (4, 3))
        out[..., 1, :] = a12[..., None] * np.stack([c, s, np.zeros_like(c)], -1)
        out[..., 2, :] = j3
        out[..., 3, 0] = -(1.0 - a12)
        return out


BENNETT = BennettMechanism()
