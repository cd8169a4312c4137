"""The design file: one versioned JSON document for a synthesized linkage, read and written here only.

Every synthesis can write one (``ocon synthesize --out``), every viewer and exporter reads one (``ocon
show``, ``ocon export``), for every family of :mod:`ocon_env.mechanisms`: the file is written from, and
read back into, the generic placed linkage (:class:`ocon_env.placed.PlacedLinkage`: family, shape, scale,
base pose, a point fixed on one link). Both tasks use the same document: a Bennett-v0 result is the
design with the traced point at joint 3, base frame = world frame, and the scale that puts it in the
normalized units its waypoints were given in (``scale = 1 / (a23 c99)``, DESIGN.md section 3). A
Bennett file's design is read back as Bennett's path :class:`ocon_env.path.Design` (what its path
synthesis uses); any other family's as a :class:`~ocon_env.placed.PlacedLinkage`.
:func:`family_design` builds a file for any family from a shape, a placement and a point.

Schema ``ocon.design-file``, version 2 (DESIGN.md section 13; a JSON object; unknown keys are kept in
``extra``). Anyone can check a version-2 file with a plain D-H product and nothing of this project
(``../shared/tools/check_design_file.py``)::

    schema      "ocon.design-file"
    version     2                      files of a newer version are refused, not guessed at
    mechanism   "bennett", "goldberg5r", ... a name of ocon_env.mechanisms
    task        "bennett" | "path" | "motion"
    design      dh: [[a_j, alpha_j, d_j], ...] one row per link in loop order, world units
                    (T_j = Rz(theta_j) Tz(d_j) Tx(a_j) Rx(alpha_j), T_1 ... T_n = I; the ground is link n)
                ground: the family's link (1..n, its own loop order) that is the ground; the rows of dh
                    (and the joints) are the family's rotated so that it is last: row j is the family's
                    link ground + j (mod n). Written only when it is not the family's own ground n (absent: n)
                base: {rotation (3 x 3), translation (3,)}: frame 0 (z along axis 1) in the world
                coupler: {link: k, point: (3,)}: the traced point, fixed in frame k, world units;
                    motion task: {link: k, frame: 4 x 4}: the body frame fixed in frame k (world units)
                shape: the family's own parameters by its shape_space names (Bennett: a12, alpha12 (rad);
                    Goldberg 5R: beta, alpha, gamma (rad)), plus scale (world units per normalized unit)
                    and point (3,) in normalized units: the source the design is rebuilt from; the
                    fields above must agree with it (relative 1e-9); motion task: point is the body
                    frame's origin (so every viewer's traced point is the body's origin)
    joints      (N, n): every joint angle at each waypoint, or null without waypoints; on reading they
                must close the loop and, where theta is given, be the family's angles at theta
    units       free text naming the world unit ("mm", "normalized (a23 c99 = 1)"), or null; a unit of
                UNITS (m, cm, mm, um, in, ft) lets ``ocon export`` write the model in metres
    waypoints   (N, 3) world positions the design was fitted to, or null
    theta       (N,) input angle of each waypoint on the design's curve (rad; the family's input joint:
                theta1 for Bennett, theta2 for Goldberg 5R), or null
    poses       motion task only, instead of waypoints: (N, 4, 4) the body's target poses in the world;
                the body's pose i is base @ F_k(joints_i) @ frame; theta is then required
    fit         relative RMS fit (path: / rho; bennett: the scorer's normalized fit; motion: the pose
                error of agents.motion_poses, rms position / rho + rms rotation angle), or null; on
                reading, a motion file's poses recomputed from its joints must be within it (+ 1e-9)
    method      the synthesis method's name, or null
    created_by  "ocon <version>"

Version 1 files (the Bennett design of ``ocon_env.path.Design.to_dict`` under ``design``, no
``mechanism`` and no ``joints``) still load.

Loading validates everything (the design through :class:`ocon_env.path.Design` for Bennett and
:class:`~ocon_env.placed.PlacedLinkage` for every family, so an infeasible linkage is refused) and raises
``ValueError`` with a one-line message naming what is wrong.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import mechanisms
from ._checks import as_finite
from .files import write_bytes_atomic
from .mechanisms.base import chain_frames, loop_residual_of
from .path import Design
from .path import fit as path_fit
from .placed import PlacedLinkage, as_placed
from .pose_error import pose_error

SCHEMA = "ocon.design-file"
VERSION = 2
TASKS = ("bennett", "path", "motion")
UNITS = {"m": 1.0, "cm": 1e-2, "mm": 1e-3, "um": 1e-6, "in": 0.0254, "ft": 0.3048}  # metres per unit
_AGREE = 1e-9  # relative disagreement allowed between a v2 file's D-H rows / coupler point / joints and its
# shape: all are written from the same float64 design (products of a few O(1) factors, ~1e-16 apart; the
# joints' loop product of n transforms ~1e-15), so anything near 1e-9 is a hand edit or another writer's bug
_KNOWN = (
    "schema", "version", "mechanism", "task", "design", "units", "waypoints", "poses", "theta", "joints", "fit",
    "method", "created_by",
)  # fmt: skip


@dataclass(frozen=True)
class DesignFile:
    """The contents of a design file (see the module docstring for the fields).

    ``design`` is Bennett's path :class:`~ocon_env.path.Design` or any family's
    :class:`~ocon_env.placed.PlacedLinkage`; ``mechanism`` defaults to the design's family (a name that
    disagrees with it is refused). :attr:`placed` is the generic view every writer and viewer reads.
    The motion task (:func:`motion_design` builds one) holds ``poses`` (N, 4, 4), ``frame`` (4, 4, the body
    in the design's link frame, world units) and ``theta`` instead of waypoints; the design's point is the
    frame's origin.
    """

    design: Design | PlacedLinkage
    task: str = "path"
    waypoints: np.ndarray | None = None
    theta: np.ndarray | None = None
    fit: float | None = None
    method: str | None = None
    units: str | None = None
    extra: dict = field(default_factory=dict)
    mechanism: str | None = None
    poses: np.ndarray | None = None
    frame: np.ndarray | None = None

    def __post_init__(self):
        if self.task not in TASKS:
            raise ValueError(f"task must be one of {TASKS}, got {self.task!r}")
        if not isinstance(self.design, Design | PlacedLinkage):
            raise ValueError(
                f"design must be an ocon_env.path.Design or an ocon_env.placed.PlacedLinkage, got "
                f"{type(self.design).__name__}"
            )
        own = as_placed(self.design).mechanism
        name = own if self.mechanism is None else mechanisms.get(self.mechanism).name  # ValueError listing them
        if name != own:
            raise ValueError(f"mechanism {name!r} disagrees with the design's family {own!r}")
        w = _points("waypoints", self.waypoints)
        t = _vector("theta", self.theta)
        if t is not None and self.task != "motion" and (w is None or len(t) != len(w)):
            raise ValueError("theta needs waypoints and one angle per waypoint")
        if self.fit is not None and not (isinstance(self.fit, int | float) and math.isfinite(self.fit)):
            raise ValueError(f"fit must be a finite number or null, got {self.fit!r}")
        poses, frame = _motion_fields(self, w, t)
        object.__setattr__(self, "poses", poses)
        object.__setattr__(self, "frame", frame)
        object.__setattr__(self, "mechanism", name)
        object.__setattr__(self, "waypoints", w)
        object.__setattr__(self, "theta", t)

    @property
    def placed(self) -> PlacedLinkage:
        """The design as the generic placed linkage (a Bennett path Design converted)."""
        return as_placed(self.design)

    @property
    def metres_per_unit(self) -> float | None:
        """Metres per world unit when ``units`` names one of :data:`UNITS`, else None."""
        return UNITS.get((self.units or "").strip().lower())

    def phases(self) -> np.ndarray | None:
        """The input angle at each waypoint: the stored angles, else each waypoint's nearest point on the
        curve (Bennett: its path scorer's; other families: :meth:`PlacedLinkage.phases`)."""
        if self.theta is not None or self.waypoints is None:
            return self.theta
        if isinstance(self.design, Design):
            return np.ravel(path_fit(self.design, self.waypoints).theta)
        return self.design.phases(self.waypoints)

    def joints(self) -> np.ndarray | None:
        """(N, n): every joint angle at each waypoint (:meth:`phases`) or pose, or None without either."""
        theta = self.phases()
        return None if theta is None else self.placed.joint_angles(theta)

    def body_poses(self) -> np.ndarray | None:
        """Motion task: (N, 4, 4) the body's poses on the design, ``F_k(theta_i) @ frame``; else None."""
        if self.task != "motion":
            return None
        p = self.placed
        return p.link_frames(self.theta)[:, p.link] @ self.frame

    def pose_error(self) -> float | None:
        """Motion task: the pose error of :meth:`body_poses` against ``poses`` (module docstring); else None."""
        return None if self.task != "motion" else pose_error(self.poses, self.body_poses())

    def to_dict(self) -> dict:
        from ._version import __version__

        p = self.placed
        joints = self.joints()
        coupler = {"link": p.link, "point": (p.scale * p.point).tolist()}
        if self.task == "motion":
            coupler = {"link": p.link, "frame": self.frame.tolist()}
        return {
            "schema": SCHEMA,
            "version": VERSION,
            "mechanism": self.mechanism,
            "task": self.task,
            "design": {
                "dh": p.dh().tolist(),
                "base": {"rotation": p.rotation.tolist(), "translation": p.translation.tolist()},
                **({} if p.default_ground else {"ground": p.ground}),
                "coupler": coupler,
                "shape": {**p.shape_dict(), "scale": p.scale, "point": p.point.tolist()},
            },
            "units": self.units,
            "waypoints": None if self.waypoints is None else self.waypoints.tolist(),
            **({"poses": self.poses.tolist()} if self.task == "motion" else {}),
            "theta": None if self.theta is None else self.theta.tolist(),
            "joints": None if joints is None else joints.tolist(),
            "fit": None if self.fit is None else float(self.fit),
            "method": self.method,
            "created_by": f"ocon {__version__}",
            **self.extra,
        }


_RIGID = 1e-9  # |R^T R - I|, |det R - 1| and the bottom row's deviation allowed in a stored pose or body frame:
# agents.motion_poses.RIGID_TOL, the same bound the synthesis accepted its poses under


def _rigid(name: str, value) -> np.ndarray:
    """(..., 4, 4) homogeneous rigid transforms, or a one-line ValueError naming the first bad one."""
    m = as_finite(name, value)
    if m.ndim < 2 or m.shape[-2:] != (4, 4):
        raise ValueError(f"{name} must hold 4 x 4 matrices, got shape {m.shape}")
    r = m[..., :3, :3]
    bottom = np.abs(m[..., 3, :] - (0.0, 0.0, 0.0, 1.0)).max(-1)
    ortho = np.abs(np.swapaxes(r, -1, -2) @ r - np.eye(3)).max((-1, -2))
    det = np.abs(np.linalg.det(r) - 1.0)
    worst = np.maximum(np.maximum(bottom, ortho), det)
    if (worst > _RIGID).any():
        where = "" if m.ndim == 2 else f" (pose {int(np.argmax(np.ravel(worst)))})"
        raise ValueError(f"{name} must be rigid: [[R, p], [0, 0, 0, 1]] with R a proper rotation{where}")
    return m


def _motion_fields(contents: DesignFile, waypoints, theta):
    """The motion task's poses and body frame (checked), or (None, None) for the other tasks."""
    if contents.task != "motion":
        if contents.poses is not None or contents.frame is not None:
            raise ValueError(f"poses and a body frame belong to the motion task, not {contents.task!r}")
        return None, None
    if waypoints is not None:
        raise ValueError("the motion task stores poses, not waypoints")
    if contents.poses is None or contents.frame is None or theta is None:
        raise ValueError("the motion task needs poses (N, 4, 4), the body frame (4, 4) and theta (N,)")
    poses, frame = _rigid("poses", contents.poses), _rigid("the body frame", contents.frame)
    if poses.ndim != 3 or len(poses) == 0 or frame.shape != (4, 4):
        raise ValueError(f"poses must have shape (N, 4, 4) and the frame (4, 4), got {poses.shape}, {frame.shape}")
    if len(theta) != len(poses):
        raise ValueError(f"theta needs one angle per pose ({len(poses)}), got {len(theta)}")
    p = as_placed(contents.design)
    if np.abs(p.scale * p.point - frame[:3, 3]).max() / p.scale > _AGREE:
        raise ValueError("the design's point must be the body frame's origin (design.shape.point x scale)")
    return poses, frame


def motion_design(design: PlacedLinkage, frame, poses, theta, *, fit=None, method=None, units=None) -> DesignFile:
    """A motion-task design file: ``design`` (its link carries the body), the body ``frame`` (4 x 4 in that
    link's frame, world units), the target ``poses`` (N, 4, 4) and each pose's input angle ``theta``.
    The design's point is set to the frame's origin (what viewers trace)."""
    p = as_placed(design)
    f = _rigid("the body frame", frame)
    if f.shape != (4, 4):
        raise ValueError(f"the body frame must be a 4 x 4 matrix, got shape {f.shape}")
    placed = PlacedLinkage(p.mechanism, p.shape, p.scale, f[:3, 3] / p.scale, p.rotation, p.translation, p.link)
    return DesignFile(
        design=placed, task="motion", poses=poses, frame=f, theta=theta, fit=fit, method=method, units=units
    )


def _points(name: str, value) -> np.ndarray | None:
    if value is None:
        return None
    w = as_finite(name, value)
    if w.ndim != 2 or w.shape[1] != 3 or len(w) == 0:
        raise ValueError(f"{name} must have shape (N, 3), got {w.shape}")
    return w


def _vector(name: str, value) -> np.ndarray | None:
    if value is None:
        return None
    v = as_finite(name, value)
    if v.ndim != 1:
        raise ValueError(f"{name} must be a finite (N,) list, got shape {v.shape}")
    return v


def bennett_design(a12: float, alpha12: float, c99: float | None = None) -> Design:
    """A Bennett-v0 result as a Design: joint 3 traced, base = world, in normalized units if ``c99``.

    ``a12`` is raw (a12 + a23 = 1). The normalized frame divides by a23, then by c99 (DESIGN.md
    section 3), which is the scale 1 / (a23 c99); without ``c99`` the design stays in raw units.
    """
    scale = 1.0 if c99 is None else 1.0 / ((1.0 - float(a12)) * float(c99))
    return Design(a12=a12, alpha12=alpha12, scale=scale)


def family_design(
    mechanism,
    shape,
    *,
    scale: float = 1.0,
    point=None,
    link: int | None = None,
    rotation=None,
    translation=None,
    n_waypoints: int = 6,
    units: str | None = None,
    ground: int | None = None,
) -> DesignFile:
    """A constructed design file of any family: the linkage placed, and ``n_waypoints`` points of its curve.

    Not a synthesis result: the waypoints are traced at equally spaced input angles (theta stored), so
    the file passes through them to round-off and any viewer or exporter can show it. ``point`` (frame
    ``link``, normalized units) defaults to the family's protocol point on its coupler link; ``ground`` (the
    family's link fixed in the world, default n) relabels the loop (:func:`ocon_env.placed.reground`).

        >>> f = family_design("goldberg5r", [1.2, 0.5, 0.7], scale=100.0, units="mm")
        >>> write("goldberg.json", f)   # then: ocon show goldberg.json ; ocon export goldberg.json --mjcf g.xml
    """
    family = mechanisms.get(mechanism)
    n = int(n_waypoints) if isinstance(n_waypoints, int | np.integer) and not isinstance(n_waypoints, bool) else 0
    if n < 1:
        raise ValueError(f"n_waypoints must be an integer >= 1, got {n_waypoints!r}")
    placed = PlacedLinkage(
        family.name,
        shape,
        scale,
        family.protocol_point if point is None else point,
        np.eye(3) if rotation is None else rotation,
        (0.0, 0.0, 0.0) if translation is None else translation,
        link,
        ground,
    )
    theta = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    return DesignFile(
        design=placed,
        task="path",
        waypoints=placed.trace(theta),
        theta=theta,
        fit=None,  # not fitted: the waypoints are the design's own curve points
        method="constructed (ocon_env.design_file.family_design)",
        units=units,
    )


def write(path, contents: DesignFile) -> Path:
    """Write ``contents`` to ``path`` (JSON, atomically). Floats keep full precision (repr)."""
    text = json.dumps(contents.to_dict(), indent=1, allow_nan=False)
    return write_bytes_atomic(path, (text + "\n").encode())


def read(path) -> DesignFile:
    """Read and validate a design file; every problem is a one-line ``ValueError``."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise ValueError(f"no design file at {path}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"cannot read {path}: {exc}") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path} is not JSON: {exc}") from None
    return from_dict(doc, source=str(path))


def from_dict(doc, source: str = "design file") -> DesignFile:
    """A :class:`DesignFile` from a parsed document (the checks of :func:`read`)."""
    if not isinstance(doc, dict):
        raise ValueError(f"{source}: expected a JSON object, got {type(doc).__name__}")
    if doc.get("schema") != SCHEMA:
        raise ValueError(f"{source}: not an {SCHEMA} document (schema {doc.get('schema')!r})")
    version = doc.get("version")
    if not isinstance(version, int) or isinstance(version, bool):
        raise ValueError(f"{source}: version must be an integer, got {version!r}")
    if version > VERSION:
        raise ValueError(f"{source}: version {version} was written by a newer ocon (this one reads {VERSION})")
    if version < 1:
        raise ValueError(f"{source}: unknown version {version}")
    for key in ("task", "design"):
        if key not in doc:
            raise ValueError(f"{source}: missing field {key!r}")
    try:
        mechanism = mechanisms.get(doc.get("mechanism", "bennett") if version >= 2 else "bennett").name
        motion = doc["task"] == "motion"
        if motion and version < 2:
            raise ValueError("the motion task needs version 2")
        design = _design_v2(doc["design"], mechanism, motion) if version >= 2 else Design.from_json(doc["design"])
        frame = doc["design"]["coupler"]["frame"] if motion else None
        contents = DesignFile(
            design=design,
            mechanism=mechanism,
            task=doc["task"],
            waypoints=doc.get("waypoints"),
            theta=doc.get("theta"),
            fit=doc.get("fit"),
            method=doc.get("method"),
            units=doc.get("units"),
            extra={k: v for k, v in doc.items() if k not in _KNOWN},
            poses=doc.get("poses") if motion else None,
            frame=frame,
        )
        if version >= 2 and doc.get("joints") is not None:
            _check_joints(contents, doc["joints"])
        if motion:
            _check_poses(contents)
        return contents
    except (TypeError, KeyError, AttributeError) as exc:
        raise ValueError(f"{source}: malformed design: {exc}") from None
    except ValueError as exc:
        raise ValueError(f"{source}: {exc}") from None


def _design_v2(block, mechanism: str, motion: bool = False) -> Design | PlacedLinkage:
    """The design of a version-2 ``design`` block, rebuilt from its ``shape`` and checked against its D-H
    rows, base and coupler point (a file that disagrees with itself is refused). Bennett's path design is
    read as its path Design (its point on link 2, the coupler link 23); any other family's, and every
    motion design (the body frame's origin checked against the point), as a PlacedLinkage."""
    if not isinstance(block, dict):
        raise ValueError(f"design must be an object, got {type(block).__name__}")
    family = mechanisms.get(mechanism)
    shape, base, coupler = block["shape"], block["base"], block["coupler"]
    if not isinstance(shape, dict):
        raise ValueError(f"design.shape must be an object, got {type(shape).__name__}")
    missing = [k for k in (*family.shape_space.names, "scale", "point") if k not in shape]
    if missing:
        raise ValueError(
            f"design.shape of a {family.name} linkage must hold {', '.join(family.shape_space.names)}, scale and "
            f"point; missing {', '.join(missing)}"
        )
    ground = block.get("ground")
    if family.name == "bennett" and not motion and ground in (None, family.n_joints):
        if coupler.get("link") != family.coupler_link:
            raise ValueError(
                f"design.coupler.link must be 2 (the Bennett coupler, link 23), got {coupler.get('link')!r}"
            )
        design = Design(
            a12=shape["a12"],
            alpha12=shape["alpha12"],
            scale=shape["scale"],
            point=shape["point"],
            rotation=base["rotation"],
            translation=base["translation"],
        )
    else:
        design = PlacedLinkage(
            family.name,
            [shape[k] for k in family.shape_space.names],
            shape["scale"],
            shape["point"],
            base["rotation"],
            base["translation"],
            coupler["link"],
            ground,
        )
    p = as_placed(design)
    dh = as_finite("design.dh", block["dh"])
    n = family.n_joints
    if dh.shape != (n, 3):
        raise ValueError(
            f"design.dh must hold {n} rows [a, alpha, d] for a {family.name} linkage, got shape {dh.shape}"
        )
    want = p.dh()
    lengths = np.abs(dh[:, [0, 2]] - want[:, [0, 2]]).max() / p.scale
    twists = np.abs(np.angle(np.exp(1j * (dh[:, 1] - want[:, 1])))).max()
    if max(lengths, twists) > _AGREE:
        raise ValueError(f"design.dh disagrees with design.shape (by {max(lengths, twists):.2e}): edit one, not both")
    if motion:
        frame = as_finite("design.coupler.frame", coupler["frame"])
        if frame.shape != (4, 4):
            raise ValueError(f"design.coupler.frame must be a 4 x 4 matrix, got shape {frame.shape}")
        point = frame[:3, 3]
    else:
        point = as_finite("design.coupler.point", coupler["point"])
    if point.shape != (3,) or np.abs(point - p.scale * p.point).max() / p.scale > _AGREE:
        raise ValueError("design.coupler.point disagrees with design.shape's point times its scale")
    return design


def _check_joints(contents: DesignFile, joints) -> None:
    """A version-2 file's ``joints``: one row of n angles per waypoint that closes the loop of its D-H rows
    (relative 1e-9) and, where theta is stored, the family's own angles at theta (1e-9 rad)."""
    p = contents.placed
    q = as_finite("joints", joints)
    rows = contents.poses if contents.task == "motion" else contents.waypoints
    n_wp = 0 if rows is None else len(rows)
    if q.shape != (n_wp, p.n_joints):
        what = "pose" if contents.task == "motion" else "waypoint"
        raise ValueError(f"joints must hold one row of {p.n_joints} angles per {what} ({n_wp}), got shape {q.shape}")
    if len(q) == 0:
        return
    # normalized rows (lengths / scale), so the residual is relative to the linkage's size
    worst = float(loop_residual_of(chain_frames(p.family.dh(p.shape), q)).max())
    if worst > _AGREE:
        raise ValueError(f"joints do not close the loop of design.dh (residual {worst:.2e} of the size)")
    if contents.theta is not None:
        gap = float(np.abs(np.angle(np.exp(1j * (q - p.joint_angles(contents.theta))))).max())
        if gap > _AGREE:
            raise ValueError(f"joints disagree with the family's joint angles at theta (by {gap:.2e} rad)")


def _check_poses(contents: DesignFile) -> None:
    """A motion file's body poses, recomputed from its design at theta, against its stored poses: within the
    stored fit (the pose error the writer measured on the same float64 design; a re-evaluation differs by
    round-off, ~1e-15, so 1e-9 over it is a hand edit), or within 1e-9 without a fit."""
    got = contents.pose_error()
    bound = (contents.fit or 0.0) + _AGREE
    if not got <= bound:
        raise ValueError(f"the body's poses miss the stored poses by a pose error of {got:.3e} (> {bound:.3e})")
