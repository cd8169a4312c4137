"""Synthesis methods as SB3-style policies for Bennett-v0 (so ``evaluate_policy`` scores them like PPO/SAC).

>>> import gymnasium as gym, ocon_env
>>> from stable_baselines3.common.evaluation import evaluate_policy
>>> from agents.policy import MethodPolicy
>>> env = gym.make("Bennett-v0", split="test")
>>> policy = MethodPolicy.for_env(env, "analytic")
>>> mean_reward, _ = evaluate_policy(policy, env, n_eval_episodes=5)

The policy reads the target features, the first 7 N entries of the observation (and, for
``phase="random"``, the observed offset cos/sin phi that follows them), calls ``agents.synthesize``
and returns ``ocon_env.env.encode_action(a12n, alpha12)``. In refinement mode (horizon > 1) it makes
the same proposal at every step. :class:`OConNetPolicy` is the one-pass O-ConNet.
"""

from __future__ import annotations

import numpy as np

from .registry import get_method, synthesize


class MethodPolicy:
    """Any registered synthesis method behind SB3's ``predict`` contract.

    Args:
        method: a registry name ("oconnet", "analytic", "atlas", "oconnet+lm", ...).
        n_waypoints: N of the env's targets.
        c99: the env's frame (``env.unwrapped.c99``); default the default dataset's.
        phase: the env's phase mode, "fixed" or "random" ("free" envs: the method runs with
            ``phase="free"``).
        dtype: the action dtype (float32 is the action space's; float64 keeps full precision).
        **options: passed to ``synthesize`` (``budget``, ``rng``, method options).
    """

    def __init__(
        self,
        method: str,
        n_waypoints: int = 3,
        c99: float | None = None,
        phase: str = "fixed",
        dtype=np.float32,
        **options,
    ):
        get_method(method)  # ValueError listing the valid names
        if phase not in ("fixed", "random", "free"):
            raise ValueError(f"phase must be 'fixed', 'random' or 'free', got {phase!r}")
        if isinstance(n_waypoints, bool) or not isinstance(n_waypoints, (int, np.integer)) or n_waypoints < 2:
            raise ValueError(f"n_waypoints must be an integer >= 2, got {n_waypoints!r}")
        self.method, self.n_waypoints, self.c99, self.phase = method, int(n_waypoints), c99, phase
        self.dtype, self.options = dtype, options
        self.last_result = None

    @classmethod
    def for_env(cls, env, method: str, **options) -> MethodPolicy:
        """A policy matching an env's waypoint count, frame and phase mode."""
        base = getattr(env, "unwrapped", env)
        return cls(method, n_waypoints=base.n_waypoints, c99=base.c99, phase=base.phase, **options)

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        """(actions, state): actions (3,) for one observation, (n_envs, 3) for a batch."""
        from ocon_env.env import encode_action

        obs = np.asarray(observation, dtype=np.float64)
        single = obs.ndim == 1
        obs = obs[None] if single else obs
        n = self.n_waypoints
        need = 7 * n + (2 if self.phase == "random" else 0)
        if obs.ndim != 2 or obs.shape[1] < need:
            raise ValueError(
                f"observation must have shape ({need}+,) or (n_envs, {need}+), got {np.shape(observation)}"
            )
        feats = obs[:, : 7 * n].reshape(-1, n, 7)
        kw = dict(self.options)
        if self.phase == "random":
            from ocon_env.features import waypoint_angles

            phi = np.arctan2(obs[:, 7 * n + 1], obs[:, 7 * n])
            kw["theta"] = waypoint_angles(n)[None] + phi[:, None]
        elif self.phase == "free":
            kw["phase"] = "free"
        res = synthesize(feats, self.method, c99=self.c99, **kw)
        self.last_result = res
        actions = encode_action(res.a12n, res.alpha12, dtype=self.dtype)
        return (actions[0] if single else actions), state


class OConNetPolicy(MethodPolicy):
    """O-ConNet (one forward pass of the pretrained checkpoint) as a Bennett-v0 policy."""

    def __init__(
        self, n_waypoints: int = 3, c99: float | None = None, phase: str = "fixed", dtype=np.float32, **options
    ):
        super().__init__("oconnet", n_waypoints=n_waypoints, c99=c99, phase=phase, dtype=dtype, **options)

    @classmethod
    def for_env(cls, env, method: str = "oconnet", **options) -> OConNetPolicy:
        base = getattr(env, "unwrapped", env)
        return cls(n_waypoints=base.n_waypoints, c99=base.c99, phase=base.phase, **options)
