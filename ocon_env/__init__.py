"""Exact Bennett 4R kinematics, the O-ConNet dataset pipeline, metrics and the Bennett-v0 environment."""

from gymnasium.envs.registration import register, registry

__version__ = "0.1.0"

if "Bennett-v0" not in registry:
    # No max_episode_steps: a one-shot episode ends after its single step, and in refinement mode
    # the env truncates at its own ``horizon`` (which also sets the steps-left observation).
    register(id="Bennett-v0", entry_point="ocon_env.env:BennettEnv", max_episode_steps=None)
