"""MuJoCo model (MJCF) of a design's closed loop (DESIGN.md section 9).

A chain world -> base -> J1 -> J2 -> J3 -> J4 of hinge joints, each body's frame offset from its parent
by the D-H link (pos (a, 0, 0), quat Rx(alpha)) and turned by its hinge about its own z; the loop is
closed back onto the base. With our closed-form joint angles the chain's end frame is the base frame, so
the model is exact: ``mj_forward`` puts the coupler site on our FK curve (tests/test_viz.py).

Closures (``closure=``):
- ``"weld"``: the end frame welded to the base, ``relpose`` the identity (without it MuJoCo keeps the
  relative pose of qpos0 = all zeros, which is not an assembled configuration);
- ``"connect"``: two ball-joint ``connect`` constraints at two points of the J4 axis of the last link
  against the base's J4 axis (together a revolute), as MuJoCo's maintainers advise for four-bar loops;
  the model is written in an assembled pose (``qpos0`` = the closed-form angles at theta1 = 0), since
  a ``connect`` anchored in a body assumes that.
Both close the loop statically to round-off; ``benchmarks``-style measurements in the README say which
holds it better in a driven simulation (the default is the better one).

The coupler point belongs to the body J2 turns (link 23): its frame T1 T2 is that body's frame times
Tx(a23) Rx(alpha23). A site named ``coupler`` marks it; a position actuator ``drive`` turns J1.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ocon_env import kinematics
from ocon_env.files import write_bytes_atomic
from ocon_env.path import Design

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


def assembled_angles(design: Design, theta1: float = 0.0) -> np.ndarray:
    """(theta1, theta2, theta3, theta4): the closed-form joint angles, MuJoCo's qpos for that theta1."""
    return kinematics.joint_angles(np.array([theta1]), design.a12, design.alpha12)[0]


def _dynamics(design: Design) -> dict:
    """Drive and damping gains from the model's own inertia scale, so the drive behaves alike at any
    size: the links are capsules of density 1000 (SI, lengths read as metres), so their inertia about a
    joint grows as scale^5; a 10 Hz, critically damped position servo on J1 over that inertia."""
    s = design.scale
    r = 0.04 * min(design.a12, design.a23) * s
    lengths = s * np.array([design.a12, design.a23, design.a12, design.a23])
    inertia = float(np.sum(1000.0 * math.pi * r**2 * lengths * lengths**2 / 3.0))  # rods about an end
    omega = 2.0 * math.pi * 10.0
    return {"kp": inertia * omega**2, "kv": 2.0 * inertia * omega, "damping": 0.02 * inertia * omega}


def to_mjcf(design: Design, closure: str = DEFAULT_CLOSURE, name: str = "bennett", timestep: float = 0.0002) -> str:
    """The MJCF text of ``design`` (lengths in the design's world units; see the module docstring)."""
    if closure not in CLOSURES:
        raise ValueError(f"closure must be one of {CLOSURES}, got {closure!r}")
    s = design.scale
    a12, a23 = design.a12 * s, design.a23 * s
    al12, al23 = design.alpha12, design.alpha23
    q = np.array([a23, 0.0, 0.0]) + kinematics.dh_transform(0.0, 0.0, al23)[:3, :3] @ (s * design.point)
    r_link = 0.04 * min(a12, a23)  # link bar radius: thin against the shorter link
    r_axis, h_axis = 1.6 * r_link, 0.25 * min(a12, a23)
    gains = _dynamics(design)
    th = assembled_angles(design, 0.0)  # written assembled: the bodies at theta1 = 0, ref = those angles

    def hinge(k: int) -> str:
        return (
            f'<joint name="J{k}" type="hinge" axis="0 0 1" ref="{th[k - 1]:.17g}" damping="{gains["damping"]:.6g}"/>'
            f'<geom type="cylinder" fromto="0 0 {-h_axis:.17g} 0 0 {h_axis:.17g}" size="{r_axis:.17g}" rgba=".5 .5 .5 1"/>'
        )

    def bar(a: float, rgba: str) -> str:
        return f'<geom type="capsule" fromto="0 0 0 {a:.17g} 0 0" size="{r_link:.17g}" rgba="{rgba}"/>'

    # each body: its hinge about its own z, its link bar along its x, the child at the link's far end
    if closure == "weld":  # J4 and link 41 in the chain; the frame after link 41 is welded to the base
        end = f'<body name="end" pos="{a23:.17g} 0 0" quat="{_quat_rx_rz(al23, 0.0)}"><site name="end" size="0.001"/></body>'
        tail = (
            f'<body name="L4" pos="{a12:.17g} 0 0" quat="{_quat_rx_rz(al12, th[3])}">{hinge(4)}'
            f"{bar(a23, '.58 .4 .74 1')}{end}</body>"
        )
        eq = '<weld name="loop" body1="end" body2="base" relpose="0 0 0 1 0 0 0"/>'
    else:  # the chain stops at link 34; two points of its far joint axis (J4) are held on the base's J4 axis
        tail = f'<site name="J4" pos="{a12:.17g} 0 0" size="0.001"/>'
        axis4 = np.array([a12, 0.0, 0.0]) + h_axis * np.array([0.0, -math.sin(al12), math.cos(al12)])
        eq = (
            f'<connect name="J4_a" body1="L3" body2="base" anchor="{a12:.17g} 0 0"/>'
            f'<connect name="J4_b" body1="L3" body2="base" anchor="{_v(axis4)}"/>'
        )
    b3 = (
        f'<body name="L3" pos="{a23:.17g} 0 0" quat="{_quat_rx_rz(al23, th[2])}">{hinge(3)}'
        f"{bar(a12, '.17 .63 .17 1')}{tail}</body>"
    )
    b2 = (
        f'<body name="L2" pos="{a12:.17g} 0 0" quat="{_quat_rx_rz(al12, th[1])}">{hinge(2)}{bar(a23, ".84 .15 .16 1")}'
        f'<geom type="sphere" pos="{_v(q)}" size="{1.5 * r_link:.17g}" rgba="1 .5 .05 1"/>'
        f'<site name="coupler" pos="{_v(q)}" size="{r_link:.17g}"/>{b3}</body>'
    )
    b1 = f'<body name="L1" quat="{_quat_rx_rz(0.0, th[0])}">{hinge(1)}{bar(a12, ".12 .47 .71 1")}{b2}</body>'
    ground = f'<geom type="capsule" fromto="0 0 0 {-a23:.17g} 0 0" size="{r_link:.17g}" rgba=".3 .3 .3 1"/>'
    base = (
        f'<body name="base" pos="{_v(design.translation)}" quat="{_v(_quat(design.rotation))}">'
        f'<geom type="cylinder" fromto="0 0 {-h_axis:.17g} 0 0 {h_axis:.17g}" size="{r_axis:.17g}" rgba=".3 .3 .3 1"/>'
        f"{ground}{b1}</body>"
    )
    return (
        f'<mujoco model="{name}">\n'
        f'  <compiler angle="radian" autolimits="true"/>\n'
        f'  <option timestep="{timestep:.17g}" integrator="implicitfast"/>\n'
        f'  <default><geom contype="0" conaffinity="0" density="1000"/>'
        f'<equality solref="{2 * timestep:.6g} 1" solimp="0.999 0.9999 0.001"/></default>\n'
        f"  <worldbody>\n    {base}\n  </worldbody>\n"
        f"  <equality>{eq}</equality>\n"
        f'  <actuator><position name="drive" joint="J1" kp="{gains["kp"]:.6g}" kv="{gains["kv"]:.6g}"/></actuator>\n'
        f"</mujoco>\n"
    )


def write_mjcf(design: Design, path, closure: str = DEFAULT_CLOSURE) -> Path:
    path = Path(path)
    if path.suffix.lower() != ".xml":
        raise ValueError(f"MJCF files end in .xml, got {path.name}")
    return write_bytes_atomic(path, to_mjcf(design, closure, name=path.stem or "bennett").encode())
