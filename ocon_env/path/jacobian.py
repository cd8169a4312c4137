"""The analytic Jacobian of the scorer's residuals: d residual / d x and d residual / d theta1.

The family's partials of the curve point (shape, coupler point and theta1 columns) come from its path
kernel (``jacobian_local``, in the rotating frame; ``columns_one``, its scalar twin); :func:`_jacobian`
takes them into the world in one 3 x 3 product per phase and adds the pose columns, and
:func:`_jacobian_one` does the same for one design.
"""

from __future__ import annotations

import numpy as np

from .curve import _Rows
from .kernel import KERNEL
from .rotations import _left_jacobian_one

_DIAG3 = [0, 1, 2]
_EYE3 = np.eye(3)
_EYES = np.broadcast_to(_EYE3, (1 << 40, 3, 3))  # s R of the base frame, for any count of phases


def _jacobian(shape: _Rows, n: int, pts: np.ndarray, sr, jl):
    """d residual / d x (M, 3, 12) and d residual_j / d theta_j (M, 3), world frame, from the curve rows
    at the phases (the kernel's ``curve``) of N = ``n`` per design; sr = s R and jl = J_l = R J_r (B, 3, 3),
    None in the base frame.

    With the base-frame point p = Rz(theta1) m and w = s R p + t: the kernel gives the columns of m (shape,
    coupler point, theta1; and m itself) in the rotating frame, dw/dlog s = s R p = v,
    dw/dr = -s R [p]x J_r(r) = -[v]x J_l (R [p]x = [R p]x R), dw/dt = I. One 3 x 3 product per phase
    with G = s R Rz(theta1) takes all seven (five design columns, v and d/dtheta1) into the world.
    """
    loc = KERNEL.jacobian_local(shape, n, pts)  # (xyz, column, phase) in the rotating frame
    c1, s1 = pts[3], pts[4]  # cos and sin of theta1
    world = _to_world(loc, c1, s1, sr, n)
    return _assemble(world, None if jl is None else np.repeat(jl, n, axis=0))


def _to_world(loc: np.ndarray, c1: np.ndarray, s1: np.ndarray, sr, n: int) -> np.ndarray:
    """The columns (3, 7, M) of :func:`_jacobian` in the rotating frame -> the world (M, 3, 7), by
    G = s R Rz(theta1) per phase (c1, s1: cos and sin of theta1; sr = s R (B, 3, 3), None in the base frame)."""
    m = loc.shape[2]
    srr = _EYES[:m] if sr is None else np.repeat(sr, n, axis=0)
    g = np.empty((m, 3, 3))  # G = s R Rz(theta1)
    c1e, s1e = c1[:, None], s1[:, None]
    np.multiply(srr[:, :, 0], c1e, out=g[:, :, 0])
    g[:, :, 0] += srr[:, :, 1] * s1e
    np.multiply(srr[:, :, 1], c1e, out=g[:, :, 1])
    g[:, :, 1] -= srr[:, :, 0] * s1e
    g[:, :, 2] = srr[:, :, 2]
    world = np.matmul(g, loc.transpose(2, 0, 1))  # (M, 3, 7)
    return world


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


def _jacobian_one(sh: tuple, curve: list, sr, rv) -> tuple:
    """:func:`_jacobian` of one design in scalar arithmetic (``sh``: its constants, the kernel's ``shape_one``) at
    the curve points ``curve`` (N tuples of its ``point_one``); ``sr`` = s R as a row-major 9-sequence and ``rv``
    its rotation vector, both None in the base frame. Returns (jacobian (N, 3, 12), jacobian_theta (N, 3))."""
    n = len(curve)
    # the columns in the base frame per waypoint, then s R once
    jc = KERNEL.jacobian_constants_one(sh)
    columns = KERNEL.columns_one
    world = np.array([columns(pt, jc) for pt in curve]).reshape(n, 3, 7)
    if sr is None:
        return _assemble(world, None)
    world = np.matmul(np.array(sr).reshape(3, 3), world)
    return _assemble(world, np.array(_left_jacobian_one(*rv)).reshape(3, 3))
