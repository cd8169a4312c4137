"""The linkage's geometry at given driving angles, in the design's world frame: what every view draws.

The four joints sit at the origins of the D-H frames F1 = I, F2 = T1, F3 = T1 T2, F4 = T1 T2 T3 (d = 0,
so consecutive joint points are joined by the links' common normals), each joint axis is its frame's
z axis, and the coupler point is fixed in the frame T1 T2 (link 23, the coupler).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ocon_env import kinematics
from ocon_env.path import Design


@dataclass(frozen=True)
class Pose:
    """The linkage at F driving angles (world frame)."""

    theta1: np.ndarray  # (F,)
    joints: np.ndarray  # (F, 4, 3) joint points J1..J4
    axes: np.ndarray  # (F, 4, 3) unit joint-axis directions
    coupler: np.ndarray  # (F, 3) the traced point

    def links(self, i: int) -> np.ndarray:
        """(4, 2, 3) end points of links 12, 23, 34, 41 at pose i."""
        j = self.joints[i]
        return np.stack([j, np.roll(j, -1, axis=0)], axis=1)

    def axis_segments(self, i: int, length: float) -> np.ndarray:
        """(4, 2, 3) joint-axis segments of ``length`` centred on the joints at pose i."""
        half = 0.5 * length * self.axes[i]
        return np.stack([self.joints[i] - half, self.joints[i] + half], axis=1)

    def coupler_triangle(self, i: int) -> np.ndarray:
        """(4, 3) closed triangle J2 - coupler point - J3: the coupler link the point is fixed to."""
        j = self.joints[i]
        return np.stack([j[1], self.coupler[i], j[2], j[1]])


def pose(design: Design, theta1) -> Pose:
    """Joint points, joint axes and coupler point at each theta1 (any 1-d array of angles)."""
    theta1 = np.atleast_1d(np.asarray(theta1, dtype=np.float64))
    t = kinematics.loop_transforms(theta1, design.a12, design.alpha12)  # (F, 4, 4, 4)
    frames = np.empty((len(theta1), 4, 4, 4))
    frames[:, 0] = np.eye(4)
    for k in range(1, 4):
        frames[:, k] = frames[:, k - 1] @ t[:, k - 1]
    rot, s, shift = design.rotation, design.scale, design.translation
    joints = s * frames[:, :, :3, 3] @ rot.T + shift
    axes = frames[:, :, :3, 2] @ rot.T
    return Pose(theta1=theta1, joints=joints, axes=axes, coupler=design.trace(theta1))


def curve(design: Design, n: int = 360) -> np.ndarray:
    """(n + 1, 3) closed world curve of the coupler point over one turn (first point repeated)."""
    theta = np.linspace(0.0, 2.0 * np.pi, n + 1)
    return design.trace(theta)


def extent(design: Design, poses: Pose, waypoints=None) -> tuple[np.ndarray, float]:
    """(centre (3,), half-width) of a cube holding the curve, every pose's joints and the waypoints."""
    pts = [curve(design, 180), poses.joints.reshape(-1, 3), poses.coupler]
    if waypoints is not None:
        pts.append(np.asarray(waypoints, dtype=np.float64))
    allp = np.concatenate(pts)
    lo, hi = allp.min(0), allp.max(0)
    half = 0.5 * float(np.max(hi - lo)) or 1.0
    return 0.5 * (lo + hi), 1.1 * half


def axis_length(design: Design) -> float:
    """Drawn length of a joint axis: 40 % of the shorter link, in world units."""
    return 0.4 * design.scale * min(design.a12, design.a23)


def describe(design: Design, fit: float | None = None, units: str | None = None) -> str:
    """A one-paragraph text of the parameters (and fit) for titles and captions."""
    u = f" {units}" if units else ""
    parts = [
        f"a12 = {design.a12:.6g}, alpha12 = {np.degrees(design.alpha12):.4g} deg",
        f"a23 = {design.a23:.6g}, alpha23 = {np.degrees(design.alpha23):.4g} deg",
        f"scale = {design.scale:.6g}{u}",
        "coupler point q = (" + ", ".join(f"{v:.4g}" for v in design.point) + ")",
    ]
    if fit is not None:
        parts.append(f"fit = {fit:.3g}")
    return "; ".join(parts)
