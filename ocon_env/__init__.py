"""Exact Bennett 4R kinematics, the O-ConNet dataset pipeline, metrics and the Bennett-v0 environment."""

from . import dataset, features, kinematics, metrics, scoring  # noqa: E402  (numpy only: cheap)
from ._version import __version__  # noqa: E402

try:  # the environment needs gymnasium; training and kinematics must import without it (GPU boxes)
    from gymnasium.envs.registration import register, registry
except ImportError:  # pragma: no cover - exercised only where gymnasium is absent
    register = registry = None

if registry is not None and "Bennett-v0" not in registry:
    # No max_episode_steps: a one-shot episode ends after its single step, and in refinement mode
    # the env truncates at its own ``horizon`` (which also sets the steps-left observation).
    register(id="Bennett-v0", entry_point="ocon_env.env:BennettEnv", max_episode_steps=None)
if registry is not None and "BennettPath-v0" not in registry:
    # path synthesis (DESIGN.md section 8); like Bennett-v0 the env owns its horizon
    register(id="BennettPath-v0", entry_point="ocon_env.path_env:BennettPathEnv", max_episode_steps=None)

__all__ = ["dataset", "features", "kinematics", "metrics", "scoring", "__version__"]
