"""A placed Bennett design: the graded Gate-1 excess, the symmetry group on poses, the torch twin's twist.

A path design is the shape (a12, alpha12), a scale s, a point q in the coupler frame (link 23, the frame
of T1 T2, origin at joint 3) and the base pose (R, t): w(theta1) = s R p(theta1; a12, alpha12, q) + t.
"""

from __future__ import annotations

import math

import numpy as np

FEASIBLE_SHAPE = (0.3, 0.3)  # (a12, alpha12) passing Gate 1: evaluated in place of an infeasible shape
OUT_OF_DOMAIN = 1e6  # excess of a design with a12 outside (0, 1), plus its distance to the interval
EXCESS_CAP = 1e6  # |Bennett ratio| - 1 grows like 1 / a12: capped so the penalty stays finite


def excess(a12, alpha12) -> np.ndarray:
    """The infeasibility (...) of shapes (a12, alpha12) (float64 arrays), >= 0 and 0 exactly on feasible ones.

    min(|(a23/a12) sin alpha12| - 1, 1e6) where 0 < a12 < 1 (Gate 1), and 1e6 + the distance of a12 to
    [0, 1] otherwise: finite, and decreasing toward the feasible set along a12 and alpha12.
    """
    inside = (a12 > 0.0) & (a12 < 1.0)
    safe = np.where(inside, a12, 0.5)
    ratio = np.abs((1.0 - safe) / safe * np.sin(alpha12))
    return np.where(
        inside, np.minimum(np.maximum(ratio - 1.0, 0.0), EXCESS_CAP), OUT_OF_DOMAIN + np.abs(a12 - np.clip(a12, 0, 1))
    )


def all_feasible(a12: np.ndarray, alpha12: np.ndarray) -> bool:
    """Whether every shape (B,) is feasible (:func:`excess` 0: 0 < a12 < 1 and |(a23/a12) sin alpha12| <= 1),
    in a few calls."""
    if not ((a12 > 0.0) & (a12 < 1.0)).all():
        return False
    return bool((np.abs((1.0 - a12) / a12 * np.sin(alpha12)) <= 1.0).all())


def excess_one(a12: float, alpha12: float) -> float:
    """:func:`excess` of one shape in scalar arithmetic (0.0 exactly when feasible)."""
    if not 0.0 < a12 < 1.0:
        return OUT_OF_DOMAIN + abs(a12 - min(max(a12, 0.0), 1.0))
    ratio = abs((1.0 - a12) / a12 * math.sin(alpha12))
    return min(max(ratio - 1.0, 0.0), EXCESS_CAP)


# -- the symmetry group on a placed design (the elements of BennettMechanism.symmetries) ---------------


def reversed_pose(dh, scale: float, point, rotation, translation) -> tuple:
    """(q', R', t') of the same mechanism with its loop labels reversed, J1..J4 -> J4..J1 (the element
    "reversed" of :meth:`BennettMechanism.symmetries`): the identical coupler curve, the shape kept.

    ``dh``: the D-H rows of the shape (:meth:`BennettMechanism.dh`), which give a23 and alpha23.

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
    same branch tan(theta1'/2) tan(theta2'/2) = K. An involution.
    """
    a23, b = float(dh[1][0]), float(dh[1][1])
    c, s = math.cos(b), math.sin(b)
    m = np.array([[-1.0, 0.0, 0.0], [0.0, -c, s], [0.0, s, c]])
    q = point + np.array([a23, 0.0, 0.0])
    return m.T @ q, rotation @ m, translation + scale * rotation @ np.array([-a23, 0.0, 0.0])


def axes_flipped_pose(dh, scale: float, point, rotation, translation) -> tuple:
    """(q', R', t') of the same mechanism with all four joint axes reversed (the element "axes_flipped"):
    the identical coupler curve, the shape kept (``dh`` and ``scale`` are not needed; they keep the
    signature of :func:`reversed_pose`).

    Flipping z_i at every joint (x_i kept) turns every frame by Rx(pi): each twist is the angle
    between two flipped axes, so it stays, and every joint angle changes sign (Rx(pi) Rz(theta)
    Rx(pi)^-1 = Rz(-theta)), still on the branch tan(theta1/2) tan(theta2/2) = K. So R' = R Rx(pi),
    q' = (q0, -q1, -q2), t' = t, theta1' = -theta1. Flipping only some axes shifts the twists of
    the links between a flipped and an unflipped axis by pi: keeping alpha34 = alpha12 and
    alpha41 = alpha23 then shifts both alpha12 and alpha23 by pi, which puts alpha23 on the other
    branch of arcsin (sin(alpha23 + pi) = sin(-alpha23)); the member takes the principal branch, so
    those mechanisms are not shapes of this family and this is the only flip in it.
    """
    flip = np.array([1.0, -1.0, -1.0])
    return point * flip, rotation * flip, translation  # R Rx(pi): the last two columns negated


SYMMETRY_POSES = {"reversed": reversed_pose, "axes_flipped": axes_flipped_pose}
"""The generators of :meth:`BennettMechanism.symmetries` on a placed design, by the names of its elements
(an element named "a+b" is a, then b)."""


# -- the torch twin (torch is optional and heavy: imported where used) -----------------------------------


def torch_twist(a12, alpha12, clamp_ratio: float | None = None):
    """alpha23 (torch) of shapes, differentiable; ``ValueError`` for a12 outside (0, 1) and, without
    ``clamp_ratio`` (the Bennett ratio clamped to [-c, c]), for a shape failing Gate 1."""
    from .. import bennett_torch

    twist, ok = bennett_torch.alpha23(a12, alpha12, clamp_ratio)
    if clamp_ratio is None and not bool(ok.all()):
        raise ValueError(f"{int((~ok).sum())} design(s) fail Gate 1")
    return twist


def torch_coupler(theta1, a12, alpha12, twist, point):
    """Base-frame positions (..., 3) of points ``point`` (..., 3) fixed in the coupler frame (torch, all
    arguments broadcast; ``twist`` from :func:`torch_twist`)."""
    from .. import bennett_torch

    return bennett_torch.coupler_at(theta1, a12, alpha12, twist, point)
