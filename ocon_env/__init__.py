"""Exact Bennett 4R kinematics, the O-ConNet dataset pipeline, metrics and the Bennett-v0 environment."""

__version__ = "0.1.0"
