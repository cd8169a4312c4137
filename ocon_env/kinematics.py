"""Bennett 4R kinematics under the names the paper's pipeline uses (DESIGN.md section 7).

The formulas live in :mod:`ocon_env.mechanisms.bennett`, the Bennett member of the
:class:`~ocon_env.mechanisms.Mechanism` interface; this module keeps their public names so that
``ocon_env.kinematics.trajectory`` and friends stay the paper task's entry points.
"""

from __future__ import annotations

from .mechanisms.base import dh_transform
from .mechanisms.bennett import (
    TWO_PI,
    Bennett,
    alpha23,
    closure_constant,
    closure_residual,
    coupler_positions,
    driving_angles,
    joint_angles,
    loop_transforms,
    require_feasible,
    trajectory,
    trajectory_velocity,
    velocity,
)

__all__ = [
    "TWO_PI",
    "Bennett",
    "alpha23",
    "closure_constant",
    "closure_residual",
    "coupler_positions",
    "dh_transform",
    "driving_angles",
    "joint_angles",
    "loop_transforms",
    "require_feasible",
    "trajectory",
    "trajectory_velocity",
    "velocity",
]
