"""The linkage's geometry at given input angles, in the design's world frame: what every view draws.

Any family (a :class:`ocon_env.placed.PlacedLinkage`; a Bennett path Design is converted). Joint j sits
at the origin of the D-H frame F_{j-1} (F_0 = the base), its axis that frame's z; link j runs from
axis j along it by d_j (the foot), then along the common normal by a_j to joint j + 1, so each link is
drawn as the polyline J_j - foot_j - J_{j+1} (foot = J_j when d_j = 0); the ground is link n, from J_n
back to J_1. The coupler point is fixed in frame k, on link k, between joints k and k + 1.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ocon_env.path import Design
from ocon_env.placed import PlacedLinkage, as_placed


@dataclass(frozen=True)
class Pose:
    """The linkage at F input angles (world frame)."""

    theta: np.ndarray  # (F,) input angles
    joints: np.ndarray  # (F, n, 3) joint points J1..Jn
    feet: np.ndarray  # (F, n, 3) foot of each link's offset d_j on its first axis
    axes: np.ndarray  # (F, n, 3) unit joint-axis directions
    coupler: np.ndarray  # (F, 3) the traced point
    link: int  # the link k carrying the traced point

    @property
    def n(self) -> int:
        return self.joints.shape[1]

    def links(self, i: int) -> np.ndarray:
        """(n, 3, 3) polylines J_j - foot_j - J_{j+1} of links 1..n at pose i (link n, the ground, ends at J1)."""
        j = self.joints[i]
        return np.stack([j, self.feet[i], np.roll(j, -1, axis=0)], axis=1)

    def axis_segments(self, i: int, length: float) -> np.ndarray:
        """(n, 2, 3) joint-axis segments of ``length`` centred on the joints at pose i."""
        half = 0.5 * length * self.axes[i]
        return np.stack([self.joints[i] - half, self.joints[i] + half], axis=1)

    def coupler_triangle(self, i: int) -> np.ndarray:
        """(4, 3) closed triangle J_k - coupler point - J_{k+1}: the link the point is fixed to."""
        j, k = self.joints[i], self.link
        return np.stack([j[k - 1], self.coupler[i], j[k % self.n], j[k - 1]])


def pose(design: Design | PlacedLinkage, theta) -> Pose:
    """Joint points, feet, joint axes and coupler point at each input angle (any 1-d array of angles)."""
    p = as_placed(design)
    theta = np.atleast_1d(np.asarray(theta, dtype=np.float64))
    f = p.link_frames(theta)[:, :-1]  # (F, n, 4, 4): frame j - 1 holds axis j
    d = p.dh()[:, 2]
    joints, axes = f[..., :3, 3], f[..., :3, 2]
    return Pose(
        theta=theta, joints=joints, feet=joints + d[:, None] * axes, axes=axes, coupler=p.trace(theta), link=p.link
    )


def curve(design: Design | PlacedLinkage, n: int = 360) -> np.ndarray:
    """(n + 1, 3) closed world curve of the coupler point over one turn of the input (first point repeated)."""
    theta = np.linspace(0.0, 2.0 * np.pi, n + 1)
    return as_placed(design).trace(theta)


def extent(design: Design | PlacedLinkage, poses: Pose, waypoints=None) -> tuple[np.ndarray, float]:
    """(centre (3,), half-width) of a cube holding the curve, every pose's joints and the waypoints."""
    pts = [curve(design, 180), poses.joints.reshape(-1, 3), poses.feet.reshape(-1, 3), poses.coupler]
    if waypoints is not None:
        pts.append(np.asarray(waypoints, dtype=np.float64))
    allp = np.concatenate(pts)
    lo, hi = allp.min(0), allp.max(0)
    half = 0.5 * float(np.max(hi - lo)) or 1.0
    return 0.5 * (lo + hi), 1.1 * half


def axis_length(design: Design | PlacedLinkage) -> float:
    """Drawn length of a joint axis: 40 % of the shortest link, in world units."""
    lengths = as_placed(design).link_lengths()
    return 0.4 * float(lengths[lengths > 0].min())


def title(design: Design | PlacedLinkage) -> str:
    """The family's name for titles ("Bennett", "Goldberg 5R"; another family: its registry name)."""
    name = as_placed(design).mechanism
    return {"bennett": "Bennett", "goldberg5r": "Goldberg 5R"}.get(name, name)


def input_name(design: Design | PlacedLinkage) -> str:
    """The input angle's name: theta_j of the driven joint ("theta1" for Bennett, "theta2" for Goldberg 5R)."""
    return f"theta{as_placed(design).input_joint + 1}"


def link_name(n: int, j: int) -> str:
    """Link j of an n-link loop by its two axes: "link 12", ..., "link 41" (Bennett), "link 51" (Goldberg 5R)."""
    return f"link {j}{j % n + 1}" if n < 10 else f"link {j}-{j % n + 1}"


def describe(design: Design | PlacedLinkage, fit: float | None = None, units: str | None = None) -> str:
    """A one-paragraph text of the parameters (and fit) for titles and captions."""
    p = as_placed(design)
    space = p.family.shape_space
    u = f" {units}" if units else ""
    shape = ", ".join(
        f"{n} = {np.degrees(v):.4g} deg" if angle else f"{n} = {v:.6g}"
        for n, v, angle in zip(space.names, p.shape, space.is_angle, strict=True)
    )
    rows = p.family.dh(p.shape)
    parts = [
        shape,
        "links a = (" + ", ".join(f"{v:.4g}" for v in rows[:, 0]) + "), alpha = ("
        + ", ".join(f"{np.degrees(v):.4g}" for v in rows[:, 1]) + ") deg"
        + ("" if not np.any(rows[:, 2]) else ", d = (" + ", ".join(f"{v:.4g}" for v in rows[:, 2]) + ")"),
        f"scale = {p.scale:.6g}{u}",
        "coupler point q = (" + ", ".join(f"{v:.4g}" for v in p.point) + f") on {link_name(p.n_joints, p.link)}",
    ]  # fmt: skip
    if fit is not None:
        parts.append(f"fit = {fit:.3g}")
    return "; ".join(parts)


TRIAD_COLOURS = ("#d62728", "#2ca02c", "#1f77b4")  # a frame's x, y, z axes: red, green, blue


def body_frames(contents, theta) -> np.ndarray | None:
    """A motion design file's body frames (F, 4, 4) at input angles ``theta``: ``F_k(theta) @ frame``; None
    for the other tasks."""
    if getattr(contents, "frame", None) is None:
        return None
    p = contents.placed
    return p.link_frames(np.atleast_1d(np.asarray(theta, dtype=np.float64)))[:, p.link] @ contents.frame


def triad_segments(frames: np.ndarray, length: float) -> list[np.ndarray]:
    """For the x, y and z axes of frames (K, 4, 4): the segments (K, 2, 3) from each origin along that axis."""
    o = frames[:, :3, 3]
    return [np.stack([o, o + length * frames[:, :3, j]], axis=1) for j in range(3)]
