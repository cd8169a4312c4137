"""Goldberg 5R (classical, fusing angle pi; DESIGN.md section 11): two Bennett linkages sharing a link.

Bennett A has links (a, alpha), (b, beta) and Bennett B (c, gamma), (b, beta), with Bennett ratios
sin(alpha) / a = sin(beta) / b = sin(gamma) / c. Sharing the (b, beta) link, deleting it and fusing the
two links that meet at one shared axis gives five links in loop order

    (b, beta), (a, alpha), (c, gamma), (b, beta), (a + c, alpha + gamma),   all d_j = 0,

the fused link last, so it is the ground (frame 0 = frame 5 rides on it). One degree of freedom.

Shape (our normalization): x = (beta, alpha, gamma), three angles, with b = 1 the scale, so
a = sin(alpha) / sin(beta) and c = sin(gamma) / sin(beta). Both twist branches of each Bennett
(alpha or pi - alpha for the same a) are points of this box, so no branch bit is needed, and every
entry is an angle: the paper's sin/cos angle representation applies to all three.

Closed form with theta the shared Bennett's input and c, s = cos, sin(theta / 2):
theta_1 = 2 atan2(nA c, dA s), theta_2 = -theta, phi = 2 atan2(-nB s, dB c), theta_3 = phi - theta_1 - pi,
theta_4 = theta - pi, theta_5 = -phi, where K_A = nA / dA = sin((beta + alpha)/2) / sin((beta - alpha)/2)
and K_B = nB / dB likewise with gamma (section 11's tan-half form, written without a division so it is
continuous over the whole cycle; negating both atan2 arguments moves an angle by 2 pi only). The input
of this member is theta_2 itself (theta = -theta_2), so ``joint_angles(x, t)[..., 1] == t``.
"""

from __future__ import annotations

import numpy as np

from .._checks import as_finite, last_dim, positive_int
from .base import Mechanism, ShapeSpace, Symmetry

TWO_PI = 2.0 * np.pi
_BLOCK = 1 << 14  # output points per block in tracked_point: its six temporaries stay inside L2
_PARALLEL = 1e-3  # |sin| of a twist below this: two axes (nearly) parallel, the loop degenerates
_LENGTHS = (0.1, 3.0)  # the sampler's range of a and c (b = 1): keeps the drawn linkages well proportioned
# _TWISTS_T @ x = (beta, alpha, gamma, alpha + gamma, beta - alpha, beta + alpha, beta - gamma, beta + gamma): weights
# +-1 and 0 make every column the same IEEE sum as written out (products exact, adding 0 exact), one call
_TWISTS_T = np.ascontiguousarray(
    np.array([[1, 0, 0, 0, 1, 1, 1, 1], [0, 1, 0, 1, -1, 1, 0, 0], [0, 0, 1, 1, 0, 0, -1, 1]], dtype=np.float64).T
)


class Goldberg5R(Mechanism):
    """The classical Goldberg 5R; shape x = (beta, alpha, gamma), b = 1 (see the module docstring)."""

    name = "goldberg5r"
    n_joints = 5
    input_joint = 1
    shape_space = ShapeSpace(
        names=("beta", "alpha", "gamma"),
        low=(0.0, 0.0, 0.0),
        high=(TWO_PI, TWO_PI, TWO_PI),
        is_angle=(True, True, True),
        scale="b = 1",
    )
    # The paper's tracked point: the joint on axis 4 (origin of frame 3), between the coupler link 3 and
    # link 4, which turns about the ground axis 5: the analogue of Bennett's joint 3 (coupler / output
    # link joint). Not the joint on axis 3: frame 2 = T_1 T_2 holds only Bennett A's angles, so its
    # path is blind to gamma (measured: moving gamma by 0.05 moves it by 0.0); axis 4's path sees all
    # three shape angles. It is a circle of radius b = 1 about axis 5.
    coupler_link = 3
    protocol_point = (0.0, 0.0, 0.0)

    def trace(self, x, theta, point=None, link: int | None = None) -> np.ndarray:
        """:meth:`Mechanism.trace`; the protocol's point (the joint on axis 4) in closed form
        (:meth:`tracked_point`), any other point or link through the D-H product of the link frames."""
        link_index, q = self._where(link, point)
        if link_index == self.coupler_link and np.array_equal(q, self.protocol_point):
            return self.tracked_point(x, theta)
        return super().trace(x, theta, point, link)

    def tracked_point(self, x, theta) -> np.ndarray:
        """The joint on axis 4 (origin of frame 3) in frame 0, shape (..., 3), in closed form.

        It is the origin of (T_4 T_5)^-1 (the loop closes: F_3 = T_5^-1 T_4^-1), a circle of radius
        b = 1 about the ground axis 5: p = (-(a + c) - cos theta_5, sin theta_5 cos S, -sin theta_5 sin S)
        with S = alpha + gamma. With theta_5 = -phi, phi = 2 atan2(Y, X), X = dB cos(theta / 2) and
        Y = nB sin(theta / 2) (module docstring; theta = -theta_2 and both atan2 arguments negated):
        cos theta_5 = 1 - 2 Y^2 / R and sin theta_5 = -2 X Y / R, R = X^2 + Y^2 >= min(nB, dB)^2 > 0 on a
        feasible shape. Trig-free per frame, in blocks of the output (as Bennett's ``trajectory``).
        """
        x = self._require(x)
        t = as_finite("theta", theta)
        beta, alpha, gamma = x[..., 0], x[..., 1], x[..., 2]
        x0 = -(np.sin(alpha) + np.sin(gamma)) / np.sin(beta) - 1.0  # -(a + c) - 1: the x at theta_5 = 0
        twist = alpha + gamma
        shape = np.broadcast_shapes(beta.shape, t.shape)
        work = shape or (1,)
        parts = [
            np.broadcast_to(v, work)
            for v in (np.sin(0.5 * (beta - gamma)), np.sin(0.5 * (beta + gamma)), x0, -np.cos(twist), np.sin(twist),
                      np.cos(0.5 * t), np.sin(0.5 * t))
        ]  # fmt: skip
        out = np.empty(work + (3,))
        rows = max(1, _BLOCK // max(1, int(np.prod(work[1:]))))
        for lo in range(0, work[0], rows):
            db, nb, x0b, ncs, ss, ch, sh = (v[lo : lo + rows] for v in parts)
            xy = db * ch  # X
            yy = nb * sh  # Y
            r = xy * xy
            r += yy * yy
            np.reciprocal(r, out=r)  # 1 / R
            xy *= yy
            xy *= r
            xy *= 2.0  # 2 X Y / R = -sin theta_5
            yy *= yy
            yy *= r
            yy *= 2.0  # 2 Y^2 / R = 1 - cos theta_5
            o = out[lo : lo + rows]
            np.add(yy, x0b, out=o[..., 0])
            np.multiply(xy, ncs, out=o[..., 1])
            np.multiply(xy, ss, out=o[..., 2])
        return out.reshape(shape + (3,))

    def torch_trace(self, x, theta, point=None):
        """Differentiable twin of :meth:`trace`: x (..., 3) and theta (F,) torch tensors -> (..., F, 3)."""
        return torch_trace(x, theta, point)

    @staticmethod
    def lengths(x) -> tuple[np.ndarray, np.ndarray]:
        """(a, c) = (sin alpha, sin gamma) / sin beta: the Bennett ratios with b = 1."""
        sb = np.sin(x[..., 0])
        return np.sin(x[..., 1]) / sb, np.sin(x[..., 2]) / sb

    def feasible(self, x) -> np.ndarray:
        """Positive lengths a, c (so both Bennett twists exist), no parallel axes, neither Bennett folded
        (beta = +-alpha or +-gamma makes K infinite or zero) and a mobile fused link.

        Run on every trace: about 10 numpy calls (the per-twist loop it replaces took 2.5x as long on a
        (1, 3) shape, 2.2x on (16, 7, 3), 1.5x on (100, 7, 3); measured on a 2-core AMD EPYC). The mask is ``|sin t| > 1e-3`` for the eight twists t and sign(sin alpha) =
        sign(sin gamma) = sign(sin beta) (a, c > 0): ``|s| - P > 0`` iff ``|s| > P`` (a correctly rounded
        difference of finite floats is 0 only when they are equal), and with every ``|sin| > 1e-3`` a
        product of two sines cannot underflow, so its sign is the quotient's. A NaN or Inf entry makes
        its row False here, so only a mask with a False entry pays for the finiteness check (which raises).
        """
        x = np.asarray(x, dtype=np.float64)
        last_dim(f"{self.name} shape", x, 3)
        with np.errstate(invalid="ignore"):  # an Inf entry: NaN here, refused below
            s = np.sin(_TWISTS_T @ x.reshape(-1, 3).T)  # (8, M): a twist per row, so the min runs across rows
        v = np.concatenate([np.abs(s) - _PARALLEL, s[1:3] * s[0]])
        ok = (v.min(axis=0) > 0.0).reshape(x.shape[:-1])
        if not ok.all():
            self.check_shape(x)  # ValueError on NaN / Inf, as the mask's callers expect
        return ok

    def _require(self, x) -> np.ndarray:
        ok = self.feasible(x)  # it validates x (last dimension; finiteness wherever a row is refused)
        x = np.asarray(x, dtype=np.float64)
        if not ok.all():
            bad = np.atleast_2d(x)[~np.atleast_1d(ok)][0]
            raise ValueError(
                f"{int(np.size(ok) - np.count_nonzero(ok))} infeasible Goldberg shape(s) (beta, alpha, gamma), first "
                f"{tuple(float(v) for v in bad)}: lengths must be positive and no two axes parallel"
            )
        return x

    def dh(self, x) -> np.ndarray:
        x = self._require(x)
        beta, alpha, gamma = x[..., 0], x[..., 1], x[..., 2]
        a, c = self.lengths(x)
        one, zero = np.ones_like(a), np.zeros_like(a)
        links = [(one, beta), (a, alpha), (c, gamma), (one, beta), (a + c, alpha + gamma)]
        return np.stack([np.stack([ln, tw, zero], -1) for ln, tw in links], -2)

    @staticmethod
    def _constants(x):
        beta, alpha, gamma = x[..., 0], x[..., 1], x[..., 2]
        return (np.sin(0.5 * (beta + alpha)), np.sin(0.5 * (beta - alpha)), np.sin(0.5 * (beta + gamma)),
                np.sin(0.5 * (beta - gamma)))  # fmt: skip

    def joint_angles(self, x, theta) -> np.ndarray:
        x = self._require(x)
        t = as_finite("theta", theta)
        na, da, nb, db = self._constants(x)
        c, s = np.cos(-0.5 * t), np.sin(-0.5 * t)  # theta = -theta_2
        th1 = 2.0 * np.arctan2(na * c, da * s)
        phi = 2.0 * np.arctan2(-nb * s, db * c)
        th1, phi, t = np.broadcast_arrays(th1, phi, t)
        return np.stack([th1, t, phi - th1 - np.pi, -t - np.pi, -phi], -1)

    def joint_rates(self, x, theta) -> np.ndarray:
        """d theta_j / d theta_2: the two Bennett half-angle derivatives, times d theta / d theta_2 = -1."""
        x = self._require(x)
        t = as_finite("theta", theta)
        na, da, nb, db = self._constants(x)
        c2, s2 = np.cos(0.5 * t) ** 2, np.sin(0.5 * t) ** 2
        r1 = na * da / (da * da * s2 + na * na * c2)  # -(d theta_1 / d theta)
        rp = nb * db / (db * db * c2 + nb * nb * s2)  # -(d phi / d theta)
        r1, rp, one = np.broadcast_arrays(r1, rp, np.ones_like(t))
        return np.stack([r1, one, rp - r1, -one, -rp], -1)

    def symmetries(self, x) -> list[Symmetry]:
        """{identity, every axis flipped, axes 2 and 4 flipped, axes 1, 3 and 5 flipped}: a Klein four-group.

        Flipping the direction of axis k turns frame k - 1 by Rx(pi): it negates theta_k and adds pi to
        the twists of links k - 1 and k, lengths kept. The family's form (links 1 and 4 alike, link 5's
        twist alpha + gamma) with a = sin(alpha) / sin(beta), c = sin(gamma) / sin(beta) unchanged allows
        exactly four sets of axes: none; all five (the shape stays, every angle negated, as Bennett's
        flip); axes 2 and 4, or axes 1, 3 and 5 (the shape (beta, alpha, gamma) + pi: the box holds every
        Goldberg linkage twice). ``base`` / ``coupler`` are Rx(pi) where axis 1 / axis 4 (the z of frames
        0 and 3) is flipped; the input joint 2 negates where axis 2 is.

        Not elements: the loop reversal, which is also the swap of the two Bennett halves (shape
        (beta, gamma, alpha), frame 0 on axis 5), maps the family into itself but the coupler link 3 to
        link 2 (tests/test_mechanisms.py checks it), and a :class:`Symmetry` keeps the coupler's link.
        """
        x = self._require(x)
        if x.shape != (3,):
            raise ValueError(f"symmetries take one shape (3,), got {x.shape}")
        eye, flip = np.eye(4), np.diag([1.0, -1.0, -1.0, 1.0])  # Rx(pi)
        turned = np.mod(x + np.pi, TWO_PI)
        return [
            Symmetry("identity", x.copy(), eye, eye, self.input_joint, 1.0),
            Symmetry("axes_flipped", x.copy(), flip, flip, self.input_joint, -1.0),
            Symmetry("axes_2_4_flipped", turned, eye, flip, self.input_joint, -1.0),
            Symmetry("axes_1_3_5_flipped", turned.copy(), flip, eye, self.input_joint, 1.0),
        ]

    def sample(self, rng, n: int) -> np.ndarray:
        """Uniform angles in [0, 2 pi)^3, kept where feasible with a and c in [0.1, 3] (b = 1)."""
        rng = np.random.default_rng(rng)
        n = positive_int("n", n)
        out = np.empty((0, 3))
        while len(out) < n:
            x = rng.uniform(0.0, TWO_PI, (4 * n, 3))
            ok = self.feasible(x)
            a, c = self.lengths(np.where(ok[:, None], x, 1.0))
            ok &= (a >= _LENGTHS[0]) & (a <= _LENGTHS[1]) & (c >= _LENGTHS[0]) & (c <= _LENGTHS[1])
            out = np.concatenate([out, x[ok]])
        return out[:n]


GOLDBERG5R = Goldberg5R()


def _torch_joint_angles(x, theta):
    """Torch twin of :meth:`Goldberg5R.joint_angles` (same formulas, differentiable in x)."""
    import torch

    beta, alpha, gamma = x[..., 0], x[..., 1], x[..., 2]
    na, da = torch.sin(0.5 * (beta + alpha)), torch.sin(0.5 * (beta - alpha))
    nb, db = torch.sin(0.5 * (beta + gamma)), torch.sin(0.5 * (beta - gamma))
    c, s = torch.cos(-0.5 * theta), torch.sin(-0.5 * theta)
    th1 = 2.0 * torch.atan2(na * c, da * s)
    phi = 2.0 * torch.atan2(-nb * s, db * c)
    th1, phi, t = torch.broadcast_tensors(th1, phi, theta)
    return torch.stack([th1, t, phi - th1 - torch.pi, -t - torch.pi, -phi], -1)


def _torch_dh(x):
    import torch

    beta, alpha, gamma = x[..., 0], x[..., 1], x[..., 2]
    a, c = torch.sin(alpha) / torch.sin(beta), torch.sin(gamma) / torch.sin(beta)
    one, zero = torch.ones_like(a), torch.zeros_like(a)
    links = [(one, beta), (a, alpha), (c, gamma), (one, beta), (a + c, alpha + gamma)]
    return torch.stack([torch.stack([ln, tw, zero], -1) for ln, tw in links], -2)


def torch_trace(x, theta, point=None):
    """Differentiable twin of ``GOLDBERG5R.trace`` (the coupler link, protocol point by default)."""
    import torch

    from .torch_chain import trace

    point = torch.zeros(3, dtype=x.dtype) if point is None else torch.as_tensor(point, dtype=x.dtype)
    return trace(
        _torch_dh(x).unsqueeze(-3), _torch_joint_angles(x.unsqueeze(-2), theta), point, Goldberg5R.coupler_link
    )
