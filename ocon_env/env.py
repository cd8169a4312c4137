"""Bennett-v0: propose a Bennett 4R linkage, get scored on how well it passes the target waypoints.

The environment class is :class:`BennettEnv`; the action map is exposed as :func:`encode_action` and
:func:`decode_action` so that agents (and O-ConNet used as a policy) produce actions the env decodes. The codec
lives in :mod:`ocon_env.action_codec` and the process-wide target cache in :mod:`ocon_env.env_targets`; their
names are re-exported here.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from . import features as F
from . import scoring
from ._checks import finite_option_array, finite_option_scalar
from .action_codec import A12N_MAX, A12N_MIN, action_channels, decode_action, decode_one, encode_action
from .env_targets import _DATASETS, _TARGETS, SplitTargets, split_targets  # noqa: F401  (the caches: old names)

LOG_EPS = 1e-9
"""eps of the ``reward="neg_log10"`` transform, -log10(fit + eps): a perfect fit earns 9."""
INFEASIBLE_FIT = scoring.INFEASIBLE_FIT
"""Base fit of a proposal that fails Gate 1 (plus its excess); above any feasible fit (< 5.3)."""
OBS_BOUND = 10.0
"""Bound on observed target coordinates (normalized; the data reach 1.22): larger targets are refused."""

_LOG_FIT_MAX = 3.0  # the log-fit channel is clipped here (infeasible fits reach ~253 for c99 = 41)
_TWO_PI = 2.0 * math.pi
_OPTION_KEYS = ("a12", "alpha12", "index", "waypoints", "phase", "x0")
_PHASES = ("fixed", "random", "free")
_REWARDS = ("neg_fit", "neg_log10")


class BennettEnv(gym.Env):
    """
    ## Description

    Inverse design of a Bennett 4R spatial linkage (O-ConNet, DESIGN.md). Each episode holds a target
    mechanism, shown as ``n_waypoints`` waypoints of its joint-3 point (the paper's 7-d features
    (p, v, r): position, central-difference velocity over the 64-frame trajectory, speed ratio), in
    the dataset's normalized frame (a23 = 1, divided by c99). The agent proposes structural parameters
    (a12n, alpha12), a12n = a12 / a23 / c99, and is scored by the shared batched FK scorer
    :func:`ocon_env.scoring.waypoint_fit`: the RMS distance between each target waypoint and the
    proposal's point at the same driving angle (``phase="fixed"`` / ``"random"``), or the nearest point
    of its whole cycle (``phase="free"``).

    Two modes. One-shot (``horizon=1``, the amortized setting): one proposal, then the episode ends.
    Refinement (``horizon=H > 1``): up to H proposals; the observation also holds the current proposal
    and its residuals, and the episode ends as soon as fit < ``tol``.

    ## Action Space

    ``Box(-1, 1, (3,), float32)`` (float64 actions are accepted too, for full precision), decoded in
    ``step`` by :func:`decode_action`:

    | Num | Action                                                   | Min | Max |
    |-----|----------------------------------------------------------|-----|-----|
    | 0   | u0: a12n = exp(ln 1e-4 + (u0 + 1)/2 ln(2 / 1e-4)), log-uniform in [1e-4, 2] | -1  | 1   |
    | 1   | u1: sine channel, alpha12 = atan2(u1, u2) mod 2 pi        | -1  | 1   |
    | 2   | u2: cosine channel                                        | -1  | 1   |

    :func:`encode_action` is the inverse map. A NaN, a wrong shape or a value outside [-1, 1] raises
    ``ValueError`` (SB3 clips its actions to the box before stepping).

    ## Observation Space

    ``Box(low, high, (D,), float32)``, the concatenation of (N = ``n_waypoints``, H = ``horizon``):

    | Num                  | Observation                                                | Min   | Max  |
    |----------------------|------------------------------------------------------------|-------|------|
    | 7i .. 7i+2, i < N    | target waypoint i position (px, py, pz)                    | -10   | 10   |
    | 7i+3 .. 7i+5         | its velocity (vx, vy, vz), central difference per frame     | -10   | 10   |
    | 7i+6                 | its speed ratio r = abs(v) / max abs(v)                     | 0     | 1    |
    | next 2 (if "random") | cos phi, sin phi of the episode's phase offset phi          | -1    | 1    |
    | next 3 (if H > 1)    | current proposal as an action (u0, u1, u2), encode_action  | -1    | 1    |
    | next 3N (if H > 1)   | residuals, proposal point - target position, per waypoint  | -13   | 13   |
    | next 1 (if H > 1)    | 1.0 if the current proposal is feasible, else 0.0          | 0     | 1    |
    | next 1 (if H > 1)    | log10(fit + 1e-9) of the current proposal, clipped at 3    | -9    | 3    |
    | last 1 (if H > 1)    | steps left / H                                             | 0     | 1    |

    so D = 7N (+2) (+3N + 6); ``env.obs_layout`` (:func:`observation_layout`) names each block's slice:
    "waypoints", "phase", "proposal", "residuals", "feasible", "log_fit", "steps_left". Targets built from
    parameters use the exact FK features (:func:`ocon_env.scoring.features`; for dataset targets, of the
    true parameters, not the stored low-passed ones). With ``noise_std > 0`` the positions carry Gaussian noise (drawn once per episode,
    clipped into the box; the velocity and ratio columns stay clean). A target beyond the bound 10 (the
    data reach 1.22) is refused with ``ValueError``. With ``phase="free"`` the residuals are taken at
    the proposal's nearest points.

    ## Rewards

    With fit the waypoint fit of the proposal (normalized units; ``use_velocity`` adds
    ``velocity_weight * mean(1 - cos)`` between the target's and the proposal's central-difference
    velocity directions, in the scorer's stencil, so the true mechanism scores 0):
    ``reward="neg_fit"`` gives -fit, ``reward="neg_log10"`` gives -log10(fit + 1e-9) (monotone
    decreasing in fit; at most 9). A proposal that fails Gate 1 (|sin alpha12| > a12n c99, no real
    alpha23) has the finite fit ``10 + excess``, excess = |sin alpha12| / (a12n c99) - 1 (at most
    1 / (1e-4 c99) - 1, 243 for c99 = 41), worse than any feasible fit on targets in the data's range
    (those stay below 3.3 + 2 velocity_weight), and ``info["feasible"] = False``; rewards are never NaN. With noise the fit is against the noisy
    waypoints the agent sees (``info["fit_clean"]`` against the clean ones).

    ## Starting State

    The target: a random sample of the dataset split (uniform, from ``self.np_random``), or
    ``options``: ``{"a12": raw a12 in (0, 1), "alpha12": rad}``, ``{"index": i}`` (row i of the split),
    or ``{"waypoints": (N, 7) or (N, 3) array}`` in normalized units (with (N, 3), velocity and ratio
    columns are zero and ``use_velocity`` is not allowed). ``"phase": phi`` fixes the offset for
    ``phase="random" | "free"`` (otherwise phi ~ U[0, 2 pi); ``phase="fixed"``: phi = 0, the paper's
    angles). In refinement mode the first proposal is a random feasible one, or ``"x0": (a12n, alpha12)``.
    Malformed options raise ``ValueError`` naming the problem.

    ## Episode End

    One-shot: terminated after the single step. Refinement: terminated when fit < ``tol``, truncated
    after ``horizon`` steps. The env owns its horizon because the horizon changes the observation (the
    steps-left channel), so ``Bennett-v0`` is registered without ``max_episode_steps``; pass
    ``max_episode_steps`` to ``gym.make`` for an extra external limit. ``info["is_success"]`` is
    fit < ``tol`` at every step (SB3 reads it at episode end).

    ``info`` holds: ``fit``, ``feasible``, ``a12n``, ``a12`` (raw, a12 + a23 = 1), ``alpha12`` (the
    decoded proposal), ``is_success``, ``phase_offset``; when the target has known parameters also
    ``true_a12n``, ``true_a12``, ``true_alpha12``, ``a12n_error`` (absolute), ``alpha12_error``
    (absolute, wrapped into [0, pi]) and, for ``phase="free"``, ``alpha12_twin_error`` (the error up
    to the twin {alpha12, pi - alpha12}: both trace the same circle in the same sense, so nearest-point
    scoring cannot tell them apart, and velocity directions barely do, the twin scoring ~1e-6 with
    ``use_velocity``); dataset targets add ``index``; ``fit_clean`` with noise. ``reset`` returns the
    target's part (one-shot) or, in refinement mode, the same keys for the first proposal.

    ## Arguments

    ```python
    >>> import gymnasium as gym
    >>> import numpy as np
    >>> import ocon_env
    >>> env = gym.make("Bennett-v0", split="test", n_waypoints=3, phase="fixed", horizon=1)
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape
    (21,)
    >>> action = ocon_env.env.encode_action(info["true_a12n"], info["true_alpha12"], dtype=np.float64)
    >>> obs, reward, terminated, truncated, info = env.step(action)
    >>> info["fit"] < 1e-12
    True

    ```

    * ``dataset``: a :class:`ocon_env.dataset.Dataset`, a path to a dataset file, or None (the default
      dataset, :func:`ocon_env.dataset.default`, loaded once per process). It gives c99 and the targets.
      For subprocess vector envs pass a path (or None), not a Dataset object, which would be pickled.
    * ``split``: "train" (default), "val", "test" or "ood".
    * ``n_waypoints``: N >= 2 (default 3, the paper's).
    * ``phase``: "fixed" (default), "random" (per-episode offset, observed, scored at known angles) or
      "free" (per-episode offset, not observed, nearest-point scoring).
    * ``noise_std``: standard deviation of the noise on observed waypoint positions (default 0).
    * ``use_velocity``: add the velocity-direction term to the fit (default False);
      ``velocity_weight`` its weight (default 0.1).
    * ``horizon``: 1 (one-shot, default) or H > 1 (refinement).
    * ``reward``: "neg_fit" (default) or "neg_log10".
    * ``tol``: success threshold on the fit (default 1e-3).
    * ``render_mode``: None or "rgb_array".

    ## Version History

    * v0: initial version.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(
        self,
        dataset=None,
        split: str = "train",
        n_waypoints: int = F.N_IN,
        phase: str = "fixed",
        noise_std: float = 0.0,
        use_velocity: bool = False,
        velocity_weight: float = 0.1,
        horizon: int = 1,
        reward: str = "neg_fit",
        tol: float = 1e-3,
        render_mode: str | None = None,
    ):
        if isinstance(n_waypoints, bool) or not isinstance(n_waypoints, (int, np.integer)) or n_waypoints < 2:
            raise ValueError(f"n_waypoints must be an integer >= 2, got {n_waypoints!r}")
        if phase not in _PHASES:
            raise ValueError(f"phase must be one of {_PHASES}, got {phase!r}")
        if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or horizon < 1:
            raise ValueError(f"horizon must be an integer >= 1, got {horizon!r}")
        if reward not in _REWARDS:
            raise ValueError(f"reward must be one of {_REWARDS}, got {reward!r}")
        for name, value in (("noise_std", noise_std), ("velocity_weight", velocity_weight), ("tol", tol)):
            if not (isinstance(value, (int, float, np.floating)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.n_waypoints = int(n_waypoints)
        self.phase = phase
        self.noise_std = float(noise_std)
        self.use_velocity = bool(use_velocity)
        self.velocity_weight = float(velocity_weight) if use_velocity else 0.0
        self.horizon = int(horizon)
        self.reward_mode = reward
        self.tol = float(tol)
        self.render_mode = render_mode
        self.split = split

        self._targets = split_targets(dataset, split, self.n_waypoints)
        self.c99 = self._targets.c99
        self._theta0 = F.waypoint_angles(self.n_waypoints)
        self._scorer_phase = "free" if phase == "free" else "fixed"
        self._twin = phase == "free"  # velocity directions do not separate the twins either
        self._log_reward = reward == "neg_log10"

        n = self.n_waypoints
        self.obs_layout = observation_layout(n, phase, self.horizon)
        dim = max(block.stop for block in self.obs_layout.values())
        self.action_space = spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)
        self.observation_space = _observation_space(n, phase == "random", self.horizon > 1)

        self._obs = np.zeros(dim, dtype=np.float32)
        self._fast_reset = phase == "fixed" and self.noise_std == 0.0 and not self.use_velocity and self.horizon == 1
        self._active = False  # an episode is running (reset done, not ended)
        self._t = 0
        self._info0: dict = {}
        self._last = None  # the last proposal (a12n, alpha12), for render
        self._wp = self._true = None
        self._phi = 0.0

    def step(self, action):
        if not self._active:
            raise RuntimeError("BennettEnv.step() called before reset() or after the episode ended; call reset() first")
        a12n, alpha12 = decode_one(*action_channels(action))
        fit, feasible = self._score(a12n, alpha12, self._wp)
        self._t += 1
        self._last = (a12n, alpha12)
        success = fit < self.tol
        if self.horizon == 1:
            terminated, truncated = True, False
            obs = self._obs.copy()
        else:
            terminated = success
            truncated = not success and self._t >= self.horizon
            obs = self._get_obs(a12n, alpha12, fit, feasible)
        self._active = not (terminated or truncated)
        reward = -math.log10(fit + LOG_EPS) if self._log_reward else -fit
        info = self._get_info(a12n, alpha12, fit, feasible, success)
        return obs, reward, terminated, truncated, info

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._active = False  # a failed reset leaves no episode running
        if not options and self._fast_reset:  # the common case, kept lean for one-shot throughput
            self._install_row(int(self.np_random.integers(len(self._targets.a12n))))
        else:
            self._install(self._draw_target(options or {}))
        self._t = 0
        if self.horizon == 1:
            self._last = None
            obs, info = self._obs.copy(), dict(self._info0)
        else:  # the first proposal is part of the observation; its fit and errors are in info
            a12n, alpha12 = self._last = self._x0
            fit, feasible = self._score(a12n, alpha12, self._wp)
            obs = self._get_obs(a12n, alpha12, fit, feasible)
            info = self._get_info(a12n, alpha12, fit, feasible, fit < self.tol)
        self._active = True
        return obs, info

    def _get_obs(self, a12n: float, alpha12: float, fit: float, feasible: bool) -> np.ndarray:
        """Refinement observation: target block, proposal, residuals, feasible, log fit, steps left."""
        layout = self.obs_layout
        obs = self._obs
        obs[layout["proposal"]] = encode_action(a12n, alpha12, dtype=np.float64)
        pa, pb = np.array([a12n]), np.array([alpha12])
        if self._scorer_phase == "free":
            theta = scoring.nearest_theta(pa, pb, self._wp, self.c99, 360)
        else:
            theta = self._theta
        obs[layout["residuals"]] = (scoring.joint3(pa, pb, theta, self.c99) - self._wp).ravel()
        obs[layout["feasible"]] = float(feasible)
        obs[layout["log_fit"]] = min(math.log10(fit + LOG_EPS), _LOG_FIT_MAX)
        obs[layout["steps_left"]] = (self.horizon - self._t) / self.horizon
        return np.clip(obs, self.observation_space.low, self.observation_space.high)

    def _get_info(self, a12n: float, alpha12: float, fit: float, feasible: bool, success: bool) -> dict:
        rho = a12n * self.c99
        info = dict(self._info0)
        info.update(fit=fit, feasible=feasible, a12n=a12n, a12=rho / (1.0 + rho), alpha12=alpha12, is_success=success)
        true_alpha = info.get("true_alpha12")
        if true_alpha is not None:
            info["a12n_error"] = abs(a12n - info["true_a12n"])
            info["alpha12_error"] = _abs_wrap(alpha12 - true_alpha)
            if self._twin:
                info["alpha12_twin_error"] = min(info["alpha12_error"], _abs_wrap(alpha12 - (math.pi - true_alpha)))
        if self.noise_std > 0.0:
            info["fit_clean"] = self._score(a12n, alpha12, self._wp_clean)[0]
        return info

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without render_mode; create the env with render_mode='rgb_array'")
            return None
        if self._wp is None:
            raise RuntimeError("BennettEnv.render() called before reset(); call reset() first")
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        theta = 2.0 * np.pi * F.traj_frame_indices() / F.N_FRAMES + self._phi
        theta = np.append(theta, theta[:1])
        fig = Figure(figsize=(4.8, 4.8), dpi=100)
        canvas = FigureCanvasAgg(fig)
        ax = fig.add_subplot(projection="3d")
        if self._true is not None:
            ax.plot(*scoring.joint3(*self._true, theta, self.c99).T, "-", color="tab:blue", lw=1.5, label="true")
        if self._last is not None:
            p = scoring.joint3(*self._last, theta, self.c99)
            ax.plot(*p.T, "--", color="tab:red", lw=1.5, label="proposal")
        ax.scatter(*self._wp.T, marker="*", s=120, color="tab:orange", depthshade=False, label="waypoints")
        ax.legend(loc="upper left", fontsize=7)
        ax.tick_params(labelsize=6)
        title = f"step {self._t}"
        if self._last is not None:
            fit = self._score(*self._last, self._wp)[0]
            title += f"  fit {fit:.3g}  a12n {self._last[0]:.4f}  alpha12 {math.degrees(self._last[1]):.1f} deg"
        ax.set_title(title, fontsize=8)
        canvas.draw()
        return np.asarray(canvas.buffer_rgba())[..., :3].copy()

    def close(self):
        self._active = False

    @property
    def targets(self) -> SplitTargets:
        """The split's targets (read-only arrays), shared by every env of this process on the same data, split
        and ``n_waypoints`` (:func:`ocon_env.env_targets.split_targets`)."""
        return self._targets

    @property
    def target_waypoints(self) -> np.ndarray | None:
        """The current episode's waypoint positions (N, 3), normalized units (a copy; None before reset)."""
        return None if self._wp is None else self._wp.copy()

    @property
    def target_theta(self) -> np.ndarray | None:
        """The current episode's waypoint driving angles (N,) for the fixed-phase scorer (a copy), else None."""
        theta = getattr(self, "_theta", None)
        return None if theta is None else np.array(theta, dtype=np.float64)

    # -- episode set-up -------------------------------------------------------------------------

    def _score(self, a12n: float, alpha12: float, targets: np.ndarray) -> tuple[float, bool]:
        if self._scorer_phase == "fixed" and self.velocity_weight == 0.0:  # the hot path: scalar scorer
            return scoring.fit_one(a12n, alpha12, targets, self.c99, theta=self._theta)
        fit, feasible = scoring.waypoint_fit(
            a12n,
            alpha12,
            targets,
            self.c99,
            theta=self._theta,
            phase=self._scorer_phase,
            target_velocity=self._tv,
            velocity_weight=self.velocity_weight,
        )
        return float(fit), bool(feasible)

    def _draw_target(self, options: dict) -> dict:
        """Validate ``options`` and choose this episode's target; mutates nothing but np_random."""
        if not isinstance(options, dict):
            raise ValueError(f"options must be a dict, got {type(options).__name__}")
        unknown = sorted(set(options) - set(_OPTION_KEYS))
        if unknown:
            raise ValueError(f"unknown reset option(s) {unknown}; valid keys are {list(_OPTION_KEYS)}")
        kinds = [k for k in (("a12", "alpha12"), ("index",), ("waypoints",)) if any(x in options for x in k)]
        if len(kinds) > 1:
            raise ValueError(f"give one target: a12 + alpha12, index, or waypoints; got {sorted(options)}")
        n = self.n_waypoints
        rng = self.np_random

        if "phase" in options:
            if self.phase == "fixed":
                raise ValueError("the 'phase' option needs phase='random' or 'free' (this env has phase='fixed')")
            phi = finite_option_scalar("phase", options["phase"])
        else:
            phi = float(rng.uniform(0.0, _TWO_PI)) if self.phase != "fixed" else 0.0

        true = index = None
        features = None
        if "waypoints" in options:
            wp = finite_option_array("waypoints", options["waypoints"])
            if wp.shape not in ((n, 7), (n, 3)):
                raise ValueError(f"waypoints must have shape ({n}, 7) or ({n}, 3) (n_waypoints={n}), got {wp.shape}")
            if wp.shape[1] == 3:
                if self.use_velocity:
                    raise ValueError("use_velocity=True needs (N, 7) waypoints (with velocities), got (N, 3)")
                wp = np.concatenate([wp, np.zeros((n, 4))], axis=1)
            features = wp
        elif "a12" in options or "alpha12" in options:
            if not ("a12" in options and "alpha12" in options):
                raise ValueError("options need both 'a12' (raw, in (0, 1)) and 'alpha12' (rad)")
            a12 = finite_option_scalar("a12", options["a12"])
            alpha12 = finite_option_scalar("alpha12", options["alpha12"])
            if not 0.0 < a12 < 1.0:
                raise ValueError(f"a12 must be raw, in the open interval (0, 1) (a12 + a23 = 1), got {a12}")
            a12n = float(scoring.a12_to_norm(a12, self.c99))
            _, ok, excess = scoring.alpha23(a12n, alpha12, self.c99)
            if not ok:
                ratio = float(excess) + 1.0
                raise ValueError(
                    f"target a12={a12}, alpha12={alpha12} is infeasible (Gate 1: |a23/a12 sin alpha12| = {ratio:.4g} > 1)"
                )
            true = (a12n, alpha12 % _TWO_PI)
        else:
            m = len(self._targets.a12n)
            if "index" in options:
                index = options["index"]
                if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or not 0 <= index < m:
                    raise ValueError(
                        f"index must be an integer in [0, {m}) (rows of split {self.split!r}), got {index!r}"
                    )
                index = int(index)
            else:
                index = int(rng.integers(m))
            true = (float(self._targets.a12n[index]), float(self._targets.alpha12[index]))
            if self.phase == "fixed":
                features = self._targets.features[index]

        if features is None:
            features = scoring.features(true[0], true[1], self.c99, n, phase=phi)
        if np.max(np.abs(features[:, :6])) > OBS_BOUND:
            raise ValueError(
                f"target waypoints reach {np.max(np.abs(features[:, :6])):.3g}, beyond the observation bound "
                f"{OBS_BOUND} (normalized units; the data reach 1.22): is the target normalized?"
            )
        noise = rng.normal(0.0, self.noise_std, size=(n, 3)) if self.noise_std > 0.0 else None

        x0 = None
        if "x0" in options:
            if self.horizon == 1:
                raise ValueError("the 'x0' option (first proposal) needs refinement mode (horizon > 1)")
            x0 = finite_option_array("x0", options["x0"])
            if x0.shape != (2,):
                raise ValueError(f"x0 must be (a12n, alpha12), shape (2,), got {x0.shape}")
            if not A12N_MIN <= x0[0] <= A12N_MAX:
                raise ValueError(f"x0's a12n must lie in [{A12N_MIN}, {A12N_MAX}] (the action's range), got {x0[0]}")
            x0 = (float(x0[0]), float(x0[1]) % _TWO_PI)
        elif self.horizon > 1:
            x0 = self._random_feasible()
        return dict(features=features, true=true, index=index, phi=phi, noise=noise, x0=x0)

    def _random_feasible(self) -> tuple[float, float]:
        """A proposal decoded from uniform actions, the first of 32 draws that passes Gate 1."""
        a12n, alpha12 = decode_action(self.np_random.uniform(-1.0, 1.0, size=(32, 3)))
        ok = scoring.alpha23(a12n, alpha12, self.c99)[1]
        i = int(np.argmax(ok)) if ok.any() else None
        if i is None:  # probability ~1e-11; a fixed mid-range mechanism
            return 0.05, 1.0
        return float(a12n[i]), float(alpha12[i])

    def _install_row(self, index: int) -> None:
        """:meth:`_install` for dataset row ``index`` at phase 0, no noise, one-shot, from cached arrays."""
        t = self._targets
        self._phi = 0.0
        self._true = (float(t.a12n[index]), float(t.alpha12[index]))
        self._wp = self._wp_clean = t.positions[index]
        self._theta = self._theta0
        self._tv = None
        self._obs[:] = t.obs[index]
        self._info0 = {
            "phase_offset": 0.0,
            "true_a12n": self._true[0],
            "true_a12": float(t.a12[index]),
            "true_alpha12": self._true[1],
            "index": index,
        }

    def _install(self, target: dict) -> None:
        """Per-episode constants, so step() only decodes and scores."""
        n = self.n_waypoints
        features = target["features"]
        phi = target["phi"]
        self._phi = phi
        self._true = target["true"]
        self._wp_clean = np.ascontiguousarray(features[:, :3], dtype=np.float64)
        if target["noise"] is None:
            self._wp = self._wp_clean
        else:  # clipped into the observation box (matters only for absurd noise_std)
            self._wp = np.clip(self._wp_clean + target["noise"], -OBS_BOUND, OBS_BOUND)
        self._x0 = target["x0"]
        self._theta = self._theta0 + phi if self._scorer_phase == "fixed" else None
        self._tv = None
        if self.use_velocity:  # the scorer's stencil, so that the true mechanism scores exactly 0
            if self.phase == "fixed":  # paper angles (theta=None): the dataset's stencil, as in the features
                self._theta = None
                self._tv = np.ascontiguousarray(features[:, 3:6], dtype=np.float64)
            elif self._true is not None:  # other angles: the uniform stencil 2 pi / 64
                th, h = self._theta0 + phi, 2.0 * np.pi / F.N_TRAJ
                self._tv = 0.5 * (
                    scoring.joint3(*self._true, th + h, self.c99) - scoring.joint3(*self._true, th - h, self.c99)
                )
            else:  # given waypoints at a shifted phase: their own velocities (dataset stencil)
                self._tv = np.ascontiguousarray(features[:, 3:6], dtype=np.float64)
        obs = self._obs
        obs[:] = 0.0
        waypoints = self.obs_layout["waypoints"]
        obs[waypoints] = features.ravel()
        obs[waypoints].reshape(n, 7)[:, :3] = self._wp
        if self.phase == "random":
            obs[self.obs_layout["phase"]] = (math.cos(phi), math.sin(phi))
        info = {"phase_offset": phi}
        if self._true is not None:
            rho = self._true[0] * self.c99
            info.update(true_a12n=self._true[0], true_a12=rho / (1.0 + rho), true_alpha12=self._true[1])
        if target["index"] is not None:
            info["index"] = target["index"]
        self._info0 = info


def observation_layout(n_waypoints: int, phase: str = "fixed", horizon: int = 1) -> dict[str, slice]:
    """Where each block of the observation lies (the table of :class:`BennettEnv`), name -> slice, in order.

    "waypoints": the (N, 7) target features (px, py, pz, vx, vy, vz, r per waypoint), flattened;
    "phase": cos phi, sin phi (``phase="random"`` only); in refinement mode (``horizon > 1``) "proposal"
    (the current proposal as an action, 3), "residuals" ((N, 3) proposal point - target, flattened),
    "feasible", "log_fit" and "steps_left" (1 each).
    """
    n = n_waypoints
    sizes = [("waypoints", 7 * n)] + ([("phase", 2)] if phase == "random" else [])
    if horizon > 1:
        sizes += [("proposal", 3), ("residuals", 3 * n), ("feasible", 1), ("log_fit", 1), ("steps_left", 1)]
    layout, start = {}, 0
    for name, size in sizes:
        layout[name] = slice(start, start + size)
        start += size
    return layout


def _observation_space(n: int, with_phase: bool, refine: bool) -> spaces.Box:
    """The bounds of the table in the class docstring."""
    wp = np.tile([OBS_BOUND] * 6 + [1.0], n)
    low, high = [np.where(np.arange(7 * n) % 7 == 6, 0.0, -wp)], [wp]
    if with_phase:
        low.append([-1.0, -1.0])
        high.append([1.0, 1.0])
    if refine:
        res = OBS_BOUND + A12N_MAX + 1.0  # |proposal point| <= A12N_MAX + 1 / c99
        low += [[-1.0] * 3, [-res] * (3 * n), [0.0, math.log10(LOG_EPS), 0.0]]
        high += [[1.0] * 3, [res] * (3 * n), [1.0, _LOG_FIT_MAX, 1.0]]
    return spaces.Box(np.concatenate(low).astype(np.float32), np.concatenate(high).astype(np.float32), dtype=np.float32)


# -- old names: the target cache moved to ocon_env.env_targets ----------------------------------------

_Targets = SplitTargets
_split_targets = split_targets


# -- helpers -----------------------------------------------------------------------------------------


def _abs_wrap(delta: float) -> float:
    """|delta| folded into [0, pi]."""
    return abs((delta + math.pi) % _TWO_PI - math.pi)
