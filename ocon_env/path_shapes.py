"""Path targets that no Bennett linkage traces exactly (issue 11's ``path-shapes`` protocol).

A generated problem has a design that passes through its waypoints; a designer's curve usually has none.
These targets are the spatial counterpart of LInK's alphabet benchmark for planar linkages: there is no
ground truth, so a method is measured by the best fit it reaches (``ocon_env.path.fit``) in a given time.

* :func:`letter`: the outer contour of a capital letter in DejaVu Sans (the copy that ships with
  matplotlib, through ``matplotlib.textpath.TextPath``), resampled uniformly by arc length and wrapped
  onto a cylinder so that the points are spatial;
* :func:`helix_arc`: points evenly spaced along an open arc of a circular helix;
* :func:`shape_targets`: a dict of named targets, each (N, 3).

Everything is deterministic (no randomness, no system fonts) and the units are arbitrary: the path
scorer is scale-free, so only the shapes matter.
"""

from __future__ import annotations

import math
import string

import numpy as np

LETTERS = string.ascii_uppercase
"""The characters :func:`letter` accepts."""
DEFAULT_SHAPES = ("A", "C", "S", "L", "helix")
"""The targets of :func:`shape_targets` by default."""
WRAP_ANGLE = 0.5 * math.pi
"""The angle (radians) around the cylinder that a letter's full width covers in :func:`letter`."""


def outline(char: str) -> np.ndarray:
    """The outer contour (M, 2) of capital ``char`` in DejaVu Sans, in font units, as the font orders it.

    The glyph comes from ``TextPath((0, 0), char, prop=FontProperties(fname=<matplotlib's DejaVuSans.ttf>))``
    (matplotlib's bundled copy, so the system's fonts cannot change it); its Bezier segments are flattened
    by ``to_polygons()`` and the closed polygon with the longest perimeter is the outer contour (letters
    such as A and B also have inner ones). The repeated closing vertex is dropped.

    Raises:
        ValueError: ``char`` is not one of :data:`LETTERS`.
    """
    if not (isinstance(char, str) and len(char) == 1 and char in LETTERS):
        raise ValueError(f"letter must be one capital letter A-Z, got {char!r}")
    from pathlib import Path

    import matplotlib
    from matplotlib.font_manager import FontProperties
    from matplotlib.textpath import TextPath

    font = FontProperties(fname=Path(matplotlib.get_data_path()) / "fonts" / "ttf" / "DejaVuSans.ttf")
    polygons = [np.asarray(p, dtype=np.float64) for p in TextPath((0.0, 0.0), char, prop=font).to_polygons()]
    contour = max(polygons, key=_perimeter)
    if np.allclose(contour[0], contour[-1]):
        contour = contour[:-1]
    return contour


def _perimeter(polygon: np.ndarray) -> float:
    closed = np.vstack([polygon, polygon[:1]])
    return float(np.sum(np.linalg.norm(np.diff(closed, axis=0), axis=1)))


def resample_closed(polygon: np.ndarray, n_points: int) -> np.ndarray:
    """``n_points`` points (n_points, D) evenly spaced by arc length around a closed polygon (M, D),
    the first at its first vertex, in its order."""
    closed = np.vstack([polygon, polygon[:1]])
    seg = np.linalg.norm(np.diff(closed, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    s = cum[-1] * np.arange(n_points) / n_points
    return np.stack([np.interp(s, cum, closed[:, k]) for k in range(closed.shape[1])], -1)


def letter(char: str, n_points: int = 20) -> np.ndarray:
    """``n_points`` spatial points (n_points, 3) on the outline of capital ``char``, wrapped onto a cylinder.

    The outer contour (:func:`outline`) is resampled uniformly by arc length (the first point at the
    font's first vertex), scaled so that the contour's height is 1 and centred on the contour's bounding
    box (both independent of ``n_points``), giving (u, v) with u across and v up. With w the letter's width and r = w / :data:`WRAP_ANGLE` (the width covers a quarter
    turn, so r is about 0.64 w), the point is

        (x, y, z) = (r sin(u / r), v, r (cos(u / r) - 1)),

    the letter laid on a cylinder of radius r whose axis is parallel to y through (0, 0, -r): lengths
    along the surface are kept, the letter's centre sits at the origin and its sides bend back in z.

    Raises:
        ValueError: ``char`` is not one of :data:`LETTERS`, or ``n_points`` < 3.
    """
    n_points = _count(n_points)
    contour = outline(char)
    lo, hi = contour.min(0), contour.max(0)
    pts = resample_closed(contour, n_points)
    uv = (pts - 0.5 * (lo + hi)) / (hi[1] - lo[1])
    r = (hi[0] - lo[0]) / (hi[1] - lo[1]) / WRAP_ANGLE
    phi = uv[:, 0] / r
    return np.stack([r * np.sin(phi), uv[:, 1], r * (np.cos(phi) - 1.0)], -1)


def helix_arc(n_points: int = 20, turns: float = 0.75, radius: float = 1.0, pitch: float = 2.0) -> np.ndarray:
    """``n_points`` points (n_points, 3) evenly spaced along an open arc of a circular helix.

    With t = 2 pi turns k / (n_points - 1), k = 0 .. n_points - 1 (both ends included: an arc, not a
    closed curve), the point is (radius cos t, radius sin t, pitch t / (2 pi)): ``pitch`` is the rise per
    full turn. Even steps in t are even steps in arc length. A Bennett coupler curve is closed, so it
    can pass near such an arc but not along it.

    Raises:
        ValueError: ``n_points`` < 3, or ``turns``, ``radius``, ``pitch`` not finite and > 0.
    """
    n_points = _count(n_points)
    for name, v in (("turns", turns), ("radius", radius), ("pitch", pitch)):
        if not (math.isfinite(v) and v > 0.0):
            raise ValueError(f"{name} must be a finite number > 0, got {v}")
    t = 2.0 * math.pi * turns * np.arange(n_points) / (n_points - 1)
    return np.stack([radius * np.cos(t), radius * np.sin(t), pitch * t / (2.0 * math.pi)], -1)


def shape_targets(names=DEFAULT_SHAPES, n_points: int = 20) -> dict[str, np.ndarray]:
    """The named targets, each (n_points, 3): a capital letter (:func:`letter`) or ``"helix"``
    (:func:`helix_arc` with its defaults), in the order given.

    Raises:
        ValueError: an unknown name (neither A-Z nor "helix"), or ``n_points`` < 3.
    """
    out = {}
    for name in names:
        if name == "helix":
            out[name] = helix_arc(n_points)
        elif isinstance(name, str) and len(name) == 1 and name in LETTERS:
            out[name] = letter(name, n_points)
        else:
            raise ValueError(f"unknown shape {name!r}: use a capital letter A-Z or 'helix'")
    return out


def _count(n_points) -> int:
    if isinstance(n_points, bool) or int(n_points) != n_points or n_points < 3:
        raise ValueError(f"n_points must be an integer >= 3, got {n_points!r}")
    return int(n_points)
