"""The design file: one versioned JSON document for a synthesized linkage, read and written here only.

Every synthesis can write one (``ocon synthesize --out``), every viewer and exporter reads one (``ocon
show``, ``ocon export``). Both tasks use the same document: a Bennett-v0 result is the design with the
traced point at joint 3, base frame = world frame, and the scale that puts it in the normalized units
its waypoints were given in (``scale = 1 / (a23 c99)``, DESIGN.md section 3).

Schema ``ocon.design-file``, version 2 (DESIGN.md section 13; a JSON object; unknown keys are kept in
``extra``). Anyone can check a version-2 file with a plain D-H product and nothing of this project
(``../shared/tools/check_design_file.py``)::

    schema      "ocon.design-file"
    version     2                      files of a newer version are refused, not guessed at
    mechanism   "bennett"              a name of ocon_env.mechanisms
    task        "bennett" | "path"
    design      dh: [[a_j, alpha_j, d_j], ...] one row per link in loop order, world units
                    (T_j = Rz(theta_j) Tz(d_j) Tx(a_j) Rx(alpha_j), T_1 ... T_n = I; the ground is link n)
                base: {rotation (3 x 3), translation (3,)}: frame 0 (z along axis 1) in the world
                coupler: {link: k, point: (3,)}: the traced point, fixed in frame k, world units
                shape: the family's own parameters (Bennett: a12, alpha12 (rad), scale, point (3,) in
                    normalized units), the source the design is rebuilt from; the fields above must agree
    joints      (N, n): every joint angle at each waypoint, or null without waypoints
    units       free text naming the world unit ("mm", "normalized (a23 c99 = 1)"), or null; a unit of
                UNITS (m, cm, mm, um, in, ft) lets ``ocon export`` write the model in metres
    waypoints   (N, 3) world positions the design was fitted to, or null
    theta       (N,) input angle theta1 of each waypoint on the design's curve (rad), or null
    fit         relative RMS fit (path: / rho; bennett: the scorer's normalized fit), or null
    method      the synthesis method's name, or null
    created_by  "ocon <version>"

Version 1 files (the Bennett design of ``ocon_env.path.Design.to_dict`` under ``design``, no
``mechanism`` and no ``joints``) still load.

Loading validates everything (the design through :class:`ocon_env.path.Design`, so an infeasible
linkage is refused) and raises ``ValueError`` with a one-line message naming what is wrong.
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
from .path import Design
from .path import fit as path_fit

SCHEMA = "ocon.design-file"
VERSION = 2
TASKS = ("bennett", "path")
UNITS = {"m": 1.0, "cm": 1e-2, "mm": 1e-3, "um": 1e-6, "in": 0.0254, "ft": 0.3048}  # metres per unit
_AGREE = 1e-9  # relative disagreement allowed between a v2 file's D-H rows / coupler point and its shape:
# both are written from the same float64 design (products of a few O(1) factors, ~1e-16 apart), so
# anything near 1e-9 is a hand edit or another writer's bug, not round-off
_KNOWN = (
    "schema", "version", "mechanism", "task", "design", "units", "waypoints", "theta", "joints", "fit", "method",
    "created_by",
)  # fmt: skip


@dataclass(frozen=True)
class DesignFile:
    """The contents of a design file (see the module docstring for the fields)."""

    design: Design
    task: str = "path"
    waypoints: np.ndarray | None = None
    theta: np.ndarray | None = None
    fit: float | None = None
    method: str | None = None
    units: str | None = None
    extra: dict = field(default_factory=dict)
    mechanism: str = "bennett"

    def __post_init__(self):
        if self.task not in TASKS:
            raise ValueError(f"task must be one of {TASKS}, got {self.task!r}")
        if not isinstance(self.design, Design):
            raise ValueError(f"design must be an ocon_env.path.Design, got {type(self.design).__name__}")
        w = _points("waypoints", self.waypoints)
        t = _vector("theta", self.theta)
        if t is not None and (w is None or len(t) != len(w)):
            raise ValueError("theta needs waypoints and one angle per waypoint")
        if self.fit is not None and not (isinstance(self.fit, int | float) and math.isfinite(self.fit)):
            raise ValueError(f"fit must be a finite number or null, got {self.fit!r}")
        mechanisms.get(self.mechanism)  # a known family, or ValueError listing them
        object.__setattr__(self, "waypoints", w)
        object.__setattr__(self, "theta", t)

    @property
    def metres_per_unit(self) -> float | None:
        """Metres per world unit when ``units`` names one of :data:`UNITS`, else None."""
        return UNITS.get((self.units or "").strip().lower())

    def phases(self) -> np.ndarray | None:
        """theta1 at each waypoint: the stored angles, else each waypoint's nearest point on the curve."""
        if self.theta is not None or self.waypoints is None:
            return self.theta
        return np.ravel(path_fit(self.design, self.waypoints).theta)

    def joints(self) -> np.ndarray | None:
        """(N, n): every joint angle at each waypoint (:meth:`phases`), or None without waypoints."""
        theta = self.phases()
        if theta is None:
            return None
        mech = mechanisms.get(self.mechanism)
        return mech.joint_angles(np.array([self.design.a12, self.design.alpha12]), theta[:, None])[:, 0, :]

    def to_dict(self) -> dict:
        from ._version import __version__

        d = self.design
        joints = self.joints()
        return {
            "schema": SCHEMA,
            "version": VERSION,
            "mechanism": self.mechanism,
            "task": self.task,
            "design": {
                "dh": d.dh_table(),
                "base": {"rotation": d.rotation.tolist(), "translation": d.translation.tolist()},
                "coupler": {"link": mechanisms.get(self.mechanism).coupler_link, "point": (d.scale * d.point).tolist()},
                "shape": {"a12": d.a12, "alpha12": d.alpha12, "scale": d.scale, "point": d.point.tolist()},
            },
            "units": self.units,
            "waypoints": None if self.waypoints is None else self.waypoints.tolist(),
            "theta": None if self.theta is None else self.theta.tolist(),
            "joints": None if joints is None else joints.tolist(),
            "fit": None if self.fit is None else float(self.fit),
            "method": self.method,
            "created_by": f"ocon {__version__}",
            **self.extra,
        }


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
        mechanism = doc.get("mechanism", "bennett") if version >= 2 else "bennett"
        design = _design_v2(doc["design"]) if version >= 2 else Design.from_json(doc["design"])
        return DesignFile(
            design=design,
            mechanism=mechanism,
            task=doc["task"],
            waypoints=doc.get("waypoints"),
            theta=doc.get("theta"),
            fit=doc.get("fit"),
            method=doc.get("method"),
            units=doc.get("units"),
            extra={k: v for k, v in doc.items() if k not in _KNOWN},
        )
    except (TypeError, KeyError, AttributeError) as exc:
        raise ValueError(f"{source}: malformed design: {exc}") from None
    except ValueError as exc:
        raise ValueError(f"{source}: {exc}") from None


def _design_v2(block) -> Design:
    """The Bennett design of a version-2 ``design`` block, rebuilt from its ``shape`` and checked
    against its D-H rows, base and coupler point (a file that disagrees with itself is refused)."""
    if not isinstance(block, dict):
        raise ValueError(f"design must be an object, got {type(block).__name__}")
    shape, base, coupler = block["shape"], block["base"], block["coupler"]
    design = Design(
        a12=shape["a12"],
        alpha12=shape["alpha12"],
        scale=shape["scale"],
        point=shape["point"],
        rotation=base["rotation"],
        translation=base["translation"],
    )
    size = design.scale
    dh = as_finite("design.dh", block["dh"])
    if dh.shape != (4, 3):
        raise ValueError(f"design.dh must hold 4 rows [a, alpha, d] for a Bennett linkage, got shape {dh.shape}")
    want = np.asarray(design.dh_table())
    lengths = np.abs(dh[:, [0, 2]] - want[:, [0, 2]]).max() / size
    twists = np.abs(np.angle(np.exp(1j * (dh[:, 1] - want[:, 1])))).max()
    if max(lengths, twists) > _AGREE:
        raise ValueError(f"design.dh disagrees with design.shape (by {max(lengths, twists):.2e}): edit one, not both")
    if coupler.get("link") != mechanisms.get("bennett").coupler_link:
        raise ValueError(f"design.coupler.link must be 2 (the Bennett coupler, link 23), got {coupler.get('link')!r}")
    point = as_finite("design.coupler.point", coupler["point"])
    if point.shape != (3,) or np.abs(point - design.scale * design.point).max() / size > _AGREE:
        raise ValueError("design.coupler.point disagrees with design.shape's point times its scale")
    return design
