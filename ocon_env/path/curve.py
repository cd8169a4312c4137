"""The coupler curve in the base frame: the family's closed form, read from its path kernel.

The formulas (the per-design constants :func:`_shape`, the curve points :func:`_curve` with the
intermediates the Newton steps and the Jacobian read, and the scalar twins) live in the kernel,
:mod:`ocon_env.mechanisms.bennett_path`; the names here are the scorer's (and its callers') for them.
"""

from __future__ import annotations

import numpy as np

from ..mechanisms.rows import Rows
from .kernel import KERNEL

_Rows = Rows  # named rows of one array (per-design constants, per-phase state)
_SHAPE_ROWS = KERNEL.SHAPE_ROWS  # the names of the per-design constants
_N_CURVE = KERNEL.N_CURVE  # the first rows: what a curve point and a Newton step read
_CURVE_OUT = KERNEL.CURVE_OUT  # the names of the curve rows
_PHASE_ROWS = _SHAPE_ROWS[:_N_CURVE] + ("y0", "y1", "y2", "start")  # per phase: the constants, the waypoint, the start
_shape = KERNEL.shape
_shape_one = KERNEL.shape_one
_curve = KERNEL.curve
_point_one = KERNEL.point_one


def base_positions(x: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Base-frame curve points (B, N, 3) of feasible flat designs x (B, 12) at theta (B, N), vectorized
    over per-design coupler points (the kernel's closed form; no validation)."""
    theta = np.asarray(theta, dtype=np.float64)
    pts = KERNEL.curve(theta, KERNEL.shape(x[:, 0], x[:, 1], x[:, 3:6]).broadcast(theta.ndim - 1))
    return np.ascontiguousarray(np.moveaxis(pts[:3], 0, -1))
