"""MuJoCo model (MJCF) of a design's closed loop (DESIGN.md sections 9 and 13), for any family.

A chain world -> base -> J1 -> ... -> J_n of hinge joints, each body's frame offset from its parent
by the D-H link (pos (a, 0, d), quat Rx(alpha)) and turned by its hinge about its own z; the loop is
closed back onto the base. Lengths are metres: world units times ``unit_scale`` (``ocon export``
takes it from the design file's unit, so a design in millimetres is not an 842-metre model). With our
closed-form joint angles the chain's end frame is the base frame, so the model is exact: ``mj_forward``
puts the coupler site on our FK curve (tests/test_viz.py for Bennett, tests/test_design_generic.py for
Goldberg 5R).

Closures (``closure=``):
- ``"weld"``: the end frame welded to the base, ``relpose`` the identity (without it MuJoCo keeps the
  relative pose of qpos0 = all zeros, which is not an assembled configuration);
- ``"connect"``: two ball-joint ``connect`` constraints at two points of the J_n axis of link n - 1
  against the base's J_n axis (together a revolute), as MuJoCo's maintainers advise for four-bar loops;
  the model is written in an assembled pose (``qpos0`` = the closed-form angles at input angle 0),
  since a ``connect`` anchored in a body assumes that.
Both close the loop statically to round-off; ``benchmarks``-style measurements in the README say which
holds it better in a driven simulation (the default is the better one; measured on Bennett, and on
Goldberg 5R the connect closure also held it 1.4-1.5x tighter than the weld in a 3-s turn).

The coupler point of frame k belongs to the body L_k that J_k turns (link k): frame k is that body's
frame times Tz(d_k) Tx(a_k) Rx(alpha_k). A site named ``coupler`` marks it; a position actuator
``drive`` turns the family's input joint (J1 for Bennett, J2 for Goldberg 5R). A motion design (``body=``
its body frame in frame k, whose origin is the coupler point) adds a site ``body`` there with the body
frame's orientation: MuJoCo's ``site_xmat`` is the body's rotation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ocon_env.files import write_bytes_atomic
from ocon_env.mechanisms.base import dh_transform
from ocon_env.path import Design
from ocon_env.placed import PlacedLinkage, as_placed

CLOSURES = ("weld", "connect")
DEFAULT_CLOSURE = "connect"  # held the loop 1.1-8x tighter than the weld in driven runs (README)


def _quat_rx_rz(alpha: float, theta: float) -> str:
    """Quaternion of Rx(alpha) Rz(theta): a D-H twist, then the joint turned to its assembled angle."""
    ca, sa, ct, st = math.cos(alpha / 2), math.sin(alpha / 2), math.cos(theta / 2), math.sin(theta / 2)
    return f"{ca * ct:.17g} {sa * ct:.17g} {-sa * st:.17g} {ca * st:.17g}"


def _quat(rot: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation matrix (Shepperd's method: stable for every angle)."""
    m = rot
    tr = np.trace(m)
    if tr > 0:
        s = 2.0 * math.sqrt(1.0 + tr)
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    q = np.asarray(q)
    return q / np.linalg.norm(q)


def _v(x) -> str:
    return " ".join(f"{float(c):.17g}" for c in x)


def assembled_angles(design: Design | PlacedLinkage, theta: float = 0.0) -> np.ndarray:
    """Every joint angle (n,) at input angle ``theta`` (the family's closure): MuJoCo's qpos there."""
    return as_placed(design).joint_angles(np.array([theta]))[0]


@dataclass(frozen=True)
class Loop:
    """What the MJCF writer reads of any family's design: the closed chain, placed and assembled.

    Attributes:
        dh: (n, 3) rows [a_j, alpha_j, d_j] in metres (T_j = Rz(theta_j) Tz(d_j) Tx(a_j) Rx(alpha_j)).
        base: (4, 4) frame 0 in the world (metres).
        coupler_link: k, the frame that carries the coupler point.
        point: (3,) the coupler point in frame k (metres).
        joints: (n,) the assembled joint angles the model is written at (its qpos0 and refs).
        input_joint: the driven joint (0-based), the one the actuator ``drive`` turns.
    """

    dh: np.ndarray
    base: np.ndarray
    coupler_link: int
    point: np.ndarray
    joints: np.ndarray
    input_joint: int = 0

    @classmethod
    def of(cls, design: Design | PlacedLinkage, unit_scale: float = 1.0) -> Loop:
        """Any family's placed design as a loop, its world units times ``unit_scale`` (metres per unit)."""
        p = as_placed(design)
        dh = p.dh() * [unit_scale, 1.0, unit_scale]
        base = p.base()
        base[:3, 3] *= unit_scale
        return cls(dh, base, p.link, unit_scale * p.scale * p.point, assembled_angles(p, 0.0), p.input_joint)


def _dynamics(loop: Loop) -> dict:
    """Drive and damping gains from the model's own inertia scale, so the drive behaves alike at any
    size: the links are capsules of density 1000 (SI, lengths in metres), so their inertia about a
    joint grows as size^5; a 10 Hz, critically damped position servo on J1 over that inertia."""
    lengths = np.hypot(loop.dh[:, 0], loop.dh[:, 2])
    r = 0.04 * lengths[lengths > 0].min()
    inertia = float(np.sum(1000.0 * math.pi * r**2 * lengths * lengths**2 / 3.0))  # rods about an end
    omega = 2.0 * math.pi * 10.0
    return {"kp": inertia * omega**2, "kv": 2.0 * inertia * omega, "damping": 0.02 * inertia * omega}


_COLOURS = (".12 .47 .71 1", ".84 .15 .16 1", ".17 .63 .17 1", ".58 .4 .74 1", ".55 .34 .29 1", ".89 .47 .76 1")


def to_mjcf(
    design: Design | PlacedLinkage | Loop,
    closure: str = DEFAULT_CLOSURE,
    name: str = "linkage",
    timestep: float = 0.0002,
    unit_scale: float = 1.0,
    body=None,
) -> str:
    """The MJCF text of ``design``, in metres: world units times ``unit_scale`` (see the module docstring).
    ``body``: a motion design's body frame (4 x 4, in the coupler link's frame k; its rotation is used,
    its origin is the design's point), written as the site ``body``.

    Any family: bodies L1 .. L(n-1) in a chain from the base (L_n too with a weld), each turned by its
    hinge J_j about its own z and offset from its parent by the parent's D-H link.
    """
    if closure not in CLOSURES:
        raise ValueError(f"closure must be one of {CLOSURES}, got {closure!r}")
    if not (math.isfinite(unit_scale) and unit_scale > 0):
        raise ValueError(f"unit_scale must be a positive number (metres per world unit), got {unit_scale!r}")
    loop = design if isinstance(design, Loop) else Loop.of(design, unit_scale)
    if body is not None:
        body = np.asarray(body, dtype=np.float64)
        if body.shape != (4, 4) or not np.all(np.isfinite(body)):
            raise ValueError(f"body must be a finite 4 x 4 frame, got shape {body.shape}")
    n, th, dh = len(loop.dh), loop.joints, loop.dh
    last = n - 1  # the connect closure: the chain stops at link n - 1, whose far axis is J_n
    if not 0 <= loop.input_joint < (n if closure == "weld" else last):
        raise ValueError(f"the input joint J{loop.input_joint + 1} is not a hinge of the {closure} model's chain")
    lengths = np.hypot(dh[:, 0], dh[:, 2])
    r_link = 0.04 * lengths[lengths > 0].min()  # link bar radius: thin against the shortest link
    r_axis, h_axis = 1.6 * r_link, 0.25 * lengths[lengths > 0].min()
    gains = _dynamics(loop)

    def hinge(k: int) -> str:
        return (
            f'<joint name="J{k}" type="hinge" axis="0 0 1" ref="{th[k - 1]:.17g}" damping="{gains["damping"]:.6g}"/>'
            f'<geom type="cylinder" fromto="0 0 {-h_axis:.17g} 0 0 {h_axis:.17g}" size="{r_axis:.17g}" rgba=".5 .5 .5 1"/>'
        )

    def bar(j: int) -> str:  # link j drawn in body L_j: along its offset d_j on z, then a_j on x
        a, d = dh[j - 1, 0], dh[j - 1, 2]
        return f'<geom type="capsule" fromto="0 0 0 {a:.17g} 0 {d:.17g}" size="{r_link:.17g}" rgba="{_COLOURS[(j - 1) % 6]}"/>'

    def child_pose(j: int, theta: float) -> str:  # body j+1 in body j: Tz(d_j) Tx(a_j) Rx(alpha_j) Rz(theta)
        a, alpha, d = dh[j - 1]
        return f'pos="{a:.17g} 0 {d:.17g}" quat="{_quat_rx_rz(alpha, theta)}"'

    def coupler(j: int) -> str:  # the coupler point of frame j, in body L_j: frame j = L_j Tz Tx Rx
        if j != loop.coupler_link:
            return ""
        a, alpha, d = dh[j - 1]
        q = np.array([a, 0.0, d]) + dh_transform(0.0, 0.0, alpha)[:3, :3] @ loop.point
        out = (
            f'<geom type="sphere" pos="{_v(q)}" size="{1.5 * r_link:.17g}" rgba="1 .5 .05 1"/>'
            f'<site name="coupler" pos="{_v(q)}" size="{r_link:.17g}"/>'
        )
        if body is not None:  # frame k = L_k Tz Tx Rx, so the body's rotation in L_k is Rx(alpha_k) R_body
            rot = dh_transform(0.0, 0.0, alpha)[:3, :3] @ body[:3, :3]
            out += (
                f'<site name="body" type="box" pos="{_v(q)}" quat="{_v(_quat(rot))}" '
                f'size="{3 * r_link:.17g} {2 * r_link:.17g} {r_link:.17g}" rgba="1 .5 .05 .6"/>'
            )
        return out

    if closure == "weld":  # J_n and link n in the chain too; the frame after link n is welded to the base
        last = n
        inner = f'<body name="end" {child_pose(n, 0.0)}><site name="end" size="0.001"/></body>'
        eq = '<weld name="loop" body1="end" body2="base" relpose="0 0 0 1 0 0 0"/>'
    else:
        a, alpha, d = dh[n - 2]
        foot = np.array([a, 0.0, d])
        axis = foot + h_axis * np.array([0.0, -math.sin(alpha), math.cos(alpha)])
        inner = f'<site name="J{n}" pos="{_v(foot)}" size="0.001"/>'
        eq = (
            f'<connect name="J{n}_a" body1="L{n - 1}" body2="base" anchor="{_v(foot)}"/>'
            f'<connect name="J{n}_b" body1="L{n - 1}" body2="base" anchor="{_v(axis)}"/>'
        )
    for j in range(last, 0, -1):  # innermost body first
        pose = f'quat="{_quat_rx_rz(0.0, th[0])}"' if j == 1 else child_pose(j - 1, th[j - 1])
        inner = f'<body name="L{j}" {pose}>{hinge(j)}{bar(j)}{coupler(j)}{inner}</body>'
    # the ground link n, drawn in the base frame: from its axis J_n (frame n-1 = inv(T_n)) to J1
    t_n = dh_transform(th[n - 1], dh[n - 1, 0], dh[n - 1, 1], dh[n - 1, 2])
    j_n = -t_n[:3, :3].T @ t_n[:3, 3]
    ground = f'<geom type="capsule" fromto="0 0 0 {_v(j_n)}" size="{r_link:.17g}" rgba=".3 .3 .3 1"/>'
    base = (
        f'<body name="base" pos="{_v(loop.base[:3, 3])}" quat="{_v(_quat(loop.base[:3, :3]))}">'
        f'<geom type="cylinder" fromto="0 0 {-h_axis:.17g} 0 0 {h_axis:.17g}" size="{r_axis:.17g}" rgba=".3 .3 .3 1"/>'
        f"{ground}{inner}</body>"
    )
    return (
        f'<mujoco model="{name}">\n'
        f'  <compiler angle="radian" autolimits="true"/>\n'
        f'  <option timestep="{timestep:.17g}" integrator="implicitfast"/>\n'
        f'  <default><geom contype="0" conaffinity="0" density="1000"/>'
        f'<equality solref="{2 * timestep:.6g} 1" solimp="0.999 0.9999 0.001"/></default>\n'
        f"  <worldbody>\n    {base}\n  </worldbody>\n"
        f"  <equality>{eq}</equality>\n"
        f'  <actuator><position name="drive" joint="J{loop.input_joint + 1}" kp="{gains["kp"]:.6g}" kv="{gains["kv"]:.6g}"/></actuator>\n'
        f"</mujoco>\n"
    )


def write_mjcf(
    design: Design | PlacedLinkage | Loop, path, closure: str = DEFAULT_CLOSURE, unit_scale: float = 1.0, body=None
) -> Path:
    """Write the model of ``design`` to ``path`` (.xml); ``unit_scale``: metres per world unit; ``body``: a
    motion design's body frame (:func:`to_mjcf`)."""
    path = Path(path)
    if path.suffix.lower() != ".xml":
        raise ValueError(f"MJCF files end in .xml, got {path.name}")
    text = to_mjcf(design, closure, name=path.stem or "linkage", unit_scale=unit_scale, body=body)
    return write_bytes_atomic(path, text.encode())
