"""Four revolute axes of a Bennett linkage -> the project's Bennett: shape, placement, body frame, inputs.

The axes come in loop order, at the configuration of pose 0: two on the ground (first and last), two
on the body's link (second and third); any direction along each, either loop direction. The project's
Bennett (``ocon_env.mechanisms.bennett``) names one labeling: frame 0 with z along axis 1 and x along the
common normal from axis 4 to axis 1, every a_j > 0, alpha23 on the principal branch of arcsin. Of the 32
labelings (2 loop directions x 16 axis directions) the first that is such a Bennett in each loop direction
is kept and scored by forward kinematics (``PlacedLinkage``) against the poses, best first.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from ocon_env.mechanisms.base import dh_transform
from ocon_env.placed import PlacedLinkage

from .motion_dq import DegenerateMotion
from .motion_poses import pose_error

BODY_LINK = 2  # the Bennett's link opposite the ground (axes 2 and 3)
_PARALLEL_TOL = 1e-9  # |z_j x z_j+1| below this: parallel axes (a planar four-bar, not a Bennett)


def _normal(p1, u1, p2, u2):
    """Common normal of two skew lines: (foot on line 1, foot on line 2, unit x from 1 to 2, distance)."""
    n = _cross(u1, u2)
    sn = np.linalg.norm(n)
    if sn <= _PARALLEL_TOL:
        raise DegenerateMotion("degenerate linkage: two neighbouring axes are parallel (a planar four-bar)")
    n = n / sn
    dist = float((p2 - p1) @ n)
    x = n if dist >= 0.0 else -n
    # feet p1 + s1 u1 and p2 + s2 u2 (unit u1, u2): the closest points, 1 - (u1 . u2)^2 = |u1 x u2|^2 > 0
    w = p1 - p2
    b, d, e = float(u1 @ u2), float(u1 @ w), float(u2 @ w)
    s1, s2 = (b * e - d) / (sn * sn), (e - b * d) / (sn * sn)
    return p1 + s1 * u1, p2 + s2 * u2, x, abs(dist)


def _cross(a, b) -> np.ndarray:
    """a x b of two 3-vectors (np.cross costs ten times more on vectors this small)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _angle(frm, to, about):
    return math.atan2(float(_cross(frm, to) @ about), float(frm @ to))


def _normals(lines):
    """The four common normals of one loop order (independent of the axes' directions): feet (4, 2, 3),
    unit x from axis j to axis j + 1 (4, 3), lengths a (4,)."""
    feet, xs, a = np.empty((4, 2, 3)), np.empty((4, 3)), np.empty(4)
    for j in range(4):
        (p1, u1), (p2, u2) = lines[j], lines[(j + 1) % 4]
        f1, f2, xs[j], a[j] = _normal(p1, u1, p2, u2)
        feet[j] = f1, f2
    return feet, xs, a


def _input_angle(base, line0, moved_axis2):
    """theta1: about axis 1 from frame 0's x to the common normal from axis 1 to axis 2 (moved)."""
    _, _, x, _ = _normal(line0[0], line0[1], *moved_axis2)
    return _angle(base[:3, 0], x, base[:3, 2])


def _principal_twist23(a, alpha0):
    """alpha23 of the project's Bennett with a12 = a0 / (a0 + a1), alpha12 = alpha0; None if infeasible."""
    r = a[1] / a[0] * math.sin(alpha0)
    return math.asin(r) if abs(r) <= 1.0 else None


def bennett_designs(lines, reached: np.ndarray, target: np.ndarray):
    """The project's Bennett labelings of four axes, best first: list of (error, placed, frame, theta (N,)).

    Args:
        lines: four (point, unit direction) in loop order at pose 0 (ground, body, body, ground).
        reached: (N, 4, 4) the poses this linkage gives the body (the target itself for an exact design):
            they fix each pose's input angle; pose 0 is the axes' configuration.
        target: (N, 4, 4) the poses to score against (:func:`agents.motion_poses.pose_error`).

    Raises:
        DegenerateMotion: parallel neighbouring axes, or no labeling is a feasible Bennett of the project.
    """
    out = []
    inv0 = np.linalg.inv(reached[0])
    moves = reached @ inv0  # the body link's displacement from pose 0, pose by pose
    for order in (list(lines), list(lines)[::-1]):
        feet, xs, a = _normals(order)
        scale = a[0] + a[1]
        twists = np.array([_angle(order[j][1], order[(j + 1) % 4][1], xs[j]) for j in range(4)])
        for signs in itertools.product((1.0, -1.0), repeat=4):
            lab = [(p, s * u) for (p, u), s in zip(order, signs, strict=True)]
            # turning one of a link's two axes over adds pi to its twist
            alpha = twists + math.pi * (np.array(signs) != np.roll(signs, -1))
            twist23 = _principal_twist23(a, alpha[0])
            # a labeling is the project's Bennett when its second twist is the principal arcsin (to 1e-6 rad:
            # far above the round-off of a few 1e-13 seen here, far below the pi gap to the other branch)
            if twist23 is None or abs(math.remainder(twist23 - alpha[1], 2.0 * math.pi)) > 1e-6:
                continue
            base = np.eye(4)
            base[:3, 0], base[:3, 2], base[:3, 3] = xs[3], lab[0][1], feet[3][1]
            base[:3, 1] = _cross(lab[0][1], xs[3])
            x = np.array([a[0] / scale, alpha[0] % (2.0 * math.pi)])
            try:
                placed = PlacedLinkage("bennett", x, scale, rotation=base[:3, :3], translation=base[:3, 3])
            except ValueError:  # infeasible (a12 at the edge of (0, 1), or Gate 1 at round-off)
                continue
            p, u = lab[1]
            theta = np.array([_input_angle(base, lab[0], (m[:3, :3] @ p + m[:3, 3], m[:3, :3] @ u)) for m in moves])
            links = placed.link_frames(theta)[:, BODY_LINK]
            frame = np.linalg.inv(links[0]) @ reached[0]
            out.append((pose_error(target, links @ frame), placed, frame, np.mod(theta, 2.0 * math.pi)))
            break  # the order's other labelings are the same linkage with its axes turned over (a symmetry)
    if not out:
        raise DegenerateMotion("degenerate linkage: no labeling of the axes is a feasible Bennett linkage")
    out.sort(key=lambda s: s[0])
    return out


def chain_lines(shape_ab, scale, base, theta1):
    """Axes (point, direction) of a general Bennett chain at input theta1: links (A, alpha), (B, beta),
    (A, alpha), (B, beta) with A = scale sin(alpha), B = scale sin(beta), placed by ``base`` (4, 4)."""
    al, be = shape_ab
    k = math.sin(0.5 * (be + al)) / math.sin(0.5 * (be - al))
    t2 = 2.0 * math.atan2(k * math.cos(0.5 * theta1), math.sin(0.5 * theta1))
    rows = [(theta1, al), (t2, be), (-theta1, al)]
    f = base.copy()
    out = [(f[:3, 3].copy(), f[:3, 2].copy())]
    for th, tw in rows:
        f = f @ dh_transform(th, scale * math.sin(tw), tw)
        out.append((f[:3, 3].copy(), f[:3, 2].copy()))
    return out


__all__ = ["BODY_LINK", "bennett_designs", "chain_lines"]
