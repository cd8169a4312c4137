"""The design file: one versioned JSON document for a synthesized linkage, read and written here only.

Every synthesis can write one (``ocon synthesize --out``), every viewer and exporter reads one (``ocon
show``, ``ocon export``). Both tasks use the same document: a Bennett-v0 result is the design with the
traced point at joint 3, base frame = world frame, and the scale that puts it in the normalized units
its waypoints were given in (``scale = 1 / (a23 c99)``, DESIGN.md section 3).

Schema ``ocon.design-file``, version 1 (a JSON object; unknown keys are kept in ``extra``)::

    schema      "ocon.design-file"
    version     1                      files of a newer version are refused, not guessed at
    task        "bennett" | "path"
    design      ocon.design v1 object (ocon_env.path.Design.to_dict): a12, alpha12 (rad), scale,
                point (3,) in the coupler frame (normalized units), rotation (3 x 3), translation (3,),
                dh: [[a, alpha, d], ...] of links 12, 23, 34, 41 in world units (d = 0)
    units       free text naming the world unit ("mm", "normalized (a23 c99 = 1)"), or null
    waypoints   (N, 3) world positions the design was fitted to, or null
    theta       (N,) driving angle theta1 of each waypoint on the design's curve (rad), or null
    fit         relative RMS fit (path: / rho; bennett: the scorer's normalized fit), or null
    method      the synthesis method's name, or null
    created_by  "ocon <version>"

Loading validates everything (the design through :class:`ocon_env.path.Design`, so an infeasible
linkage is refused) and raises ``ValueError`` with a one-line message naming what is wrong.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ._checks import as_finite
from .files import write_bytes_atomic
from .path import Design

SCHEMA = "ocon.design-file"
VERSION = 1
TASKS = ("bennett", "path")
_KNOWN = ("schema", "version", "task", "design", "units", "waypoints", "theta", "fit", "method", "created_by")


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
        object.__setattr__(self, "waypoints", w)
        object.__setattr__(self, "theta", t)

    def to_dict(self) -> dict:
        from . import __version__

        return {
            "schema": SCHEMA,
            "version": VERSION,
            "task": self.task,
            "design": self.design.to_dict(),
            "units": self.units,
            "waypoints": None if self.waypoints is None else self.waypoints.tolist(),
            "theta": None if self.theta is None else self.theta.tolist(),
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
        design = Design.from_json(doc["design"])
        return DesignFile(
            design=design,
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
