"""Torch twin of :mod:`ocon_env.kinematics` (the formulas live in :mod:`ocon_env.mechanisms.bennett_torch`)."""

from __future__ import annotations

from .mechanisms.bennett_torch import TWO_PI, alpha23, coupler_at, driving_angles, joint3_at, trajectory

__all__ = ["TWO_PI", "alpha23", "coupler_at", "driving_angles", "joint3_at", "trajectory"]
