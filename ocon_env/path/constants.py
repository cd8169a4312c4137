"""Constants of path synthesis that several of its modules read (the public ones: :mod:`ocon_env.path`)."""

from __future__ import annotations

import math

# INFEASIBLE_FIT, one definition for both tasks (in ocon_env.scoring): here the base fit of a design that fails
# Gate 1 or has a12 outside (0, 1), plus a graded excess (see :func:`ocon_env.path.fit`)
from ..scoring import INFEASIBLE_FIT as INFEASIBLE_FIT  # re-exported

N_SAMPLES = 64
"""Dense samples of theta1 per cycle in the nearest-point search."""
NEWTON_STEPS = 2
"""Newton steps on theta1 after the dense search."""
TIMINGS = ("free", "ordered", "timed")
FRAMES = ("world", "base")

_TWO_PI = 2.0 * math.pi
_TINY = 1e-300  # a floor that keeps a division finite
