"""Goldberg-v0 and Bricard-v0: Bennett-v0 for any over-constrained family.

:class:`FamilyEnv` is the paper's task (Bennett-v0's variants, observation layout and rewards) scored by
the one generic protocol :class:`ocon_env.protocol.Protocol`; its actions are decoded by a codec derived
from the family's ``shape_space`` (:mod:`ocon_env.family_codec`), so a new family needs no env code. Path
synthesis for any family is :mod:`ocon_env.family_path_env` (GoldbergPath-v0, BricardPath-v0). The
Bennett ids keep their own classes (``ocon_env.env``, ``ocon_env.path_env``).
"""

from __future__ import annotations

import math
from pathlib import Path

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from . import dataset as D
from . import family_data as FD
from . import family_path as FP
from . import features as F
from ._checks import finite_option_array, finite_option_scalar
from .action_codec import check_action
from .env import LOG_EPS  # the one definition: -log10(fit + eps), a perfect fit earns 9
from .family_codec import ShapeCodec
from .mechanisms import get
from .protocol import INFEASIBLE_FIT, Protocol
from .scoring import _stencil

OBS_BOUND = 10.0
"""Bound on observed target coordinates (normalized units); larger targets are refused."""
FREE_GRID = 360
"""Grid of input angles of the free-phase nearest-point search (Bennett-v0's ``free_grid``)."""

_LOG_FIT_MAX = 3.0  # the log-fit channel is clipped here
_RES_BOUND = 2.0 * OBS_BOUND  # residual channels: a decoded proposal can reach far (a = sin alpha / sin beta)
_TWO_PI = 2.0 * math.pi
_OPTION_KEYS = ("shape", "index", "waypoints", "phase", "x0")
_PHASES = ("fixed", "random", "free")
_REWARDS = ("neg_fit", "neg_log10")


class FamilyEnv(gym.Env):
    """
    ## Description

    Inverse design of an over-constrained linkage of any registered family (``mechanism``; default the
    Goldberg 5R, ``Goldberg-v0``), the paper's task of Bennett-v0 (DESIGN.md sections 3, 11, 13) on
    another family. Each episode holds a target shape, shown as ``n_waypoints`` waypoints of the
    family's tracked point (``Mechanism.protocol_point`` on its ``coupler_link``; Goldberg: the joint on
    axis 4) as the paper's 7-d features (p, v, r) in the dataset's normalized frame (stage 1: the
    family's ``unit_length``; stage 2: c99). The agent proposes a raw shape x of the family's
    ``shape_space`` (Goldberg: beta, alpha, gamma; b = 1) and is scored by
    :class:`ocon_env.protocol.Protocol`: the RMS distance between each target waypoint and the proposal's
    point at the same input angle (``phase="fixed"`` / ``"random"``) or the nearest point of its cycle
    (``phase="free"``).

    Two modes, as Bennett-v0: one-shot (``horizon=1``) and refinement (``horizon=H > 1``, the
    observation also holds the current proposal and its residuals; the episode ends once fit < ``tol``).

    ## Action Space

    ``Box(-1, 1, (A,), float32)`` (float64 accepted), decoded by :class:`ocon_env.family_codec.ShapeCodec`
    of the family: each angle entry is a (sin, cos) pair decoded by atan2 into [0, 2 pi), each length
    one channel over its bounds. Goldberg (A = 6):

    | Num  | Action                                  | Min | Max |
    |------|-----------------------------------------|-----|-----|
    | 0, 1 | beta = atan2(u0, u1) mod 2 pi           | -1  | 1   |
    | 2, 3 | alpha = atan2(u2, u3) mod 2 pi          | -1  | 1   |
    | 4, 5 | gamma = atan2(u4, u5) mod 2 pi          | -1  | 1   |

    ``env.codec.encode(x)`` is the inverse map. A NaN, a wrong shape or a value outside [-1, 1] raises
    ``ValueError``.

    ## Observation Space

    ``Box(low, high, (D,), float32)``, Bennett-v0's layout (N = ``n_waypoints``, H = ``horizon``):

    | Num                  | Observation                                                | Min   | Max  |
    |----------------------|------------------------------------------------------------|-------|------|
    | 7i .. 7i+2, i < N    | target waypoint i position (px, py, pz)                    | -10   | 10   |
    | 7i+3 .. 7i+5         | its velocity, central difference over the 64-frame cycle   | -10   | 10   |
    | 7i+6                 | its speed ratio r = abs(v) / max abs(v)                    | 0     | 1    |
    | next 2 (if "random") | cos phi, sin phi of the episode's phase offset phi          | -1    | 1    |
    | next A (if H > 1)    | current proposal as an action (``codec.encode``)           | -1    | 1    |
    | next 3N (if H > 1)   | residuals, proposal point - target position (clipped)      | -20   | 20   |
    | next 1 (if H > 1)    | 1.0 if the current proposal is feasible, else 0.0          | 0     | 1    |
    | next 1 (if H > 1)    | log10(fit + 1e-9) of the current proposal, clipped at 3    | -9    | 3    |
    | last 1 (if H > 1)    | steps left / H                                             | 0     | 1    |

    ``env.obs_layout`` names each block's slice. Targets are the exact protocol features of the true
    shape (:meth:`Protocol.features`). With ``noise_std > 0`` the positions carry Gaussian noise (drawn
    once per episode, clipped into the box). A target beyond the bound 10 is refused with ``ValueError``.

    ## Rewards

    ``reward="neg_fit"``: -fit; ``"neg_log10"``: -log10(fit + 1e-9). fit is the waypoint fit
    (normalized units); ``use_velocity`` adds ``velocity_weight * mean(1 - cos)`` between the target's and
    the proposal's central-difference velocities (the same stencil, so the true shape scores 0). An
    infeasible proposal (``Mechanism.feasible`` false) scores the finite
    :data:`ocon_env.protocol.INFEASIBLE_FIT` = 10 and ``info["feasible"] = False``.

    ## Starting State

    A uniform row of the split (``self.np_random``), or ``options``: ``{"shape": x}`` (raw, feasible),
    ``{"index": i}``, or ``{"waypoints": (N, 7) or (N, 3)}`` (normalized; (N, 3) has zero velocities
    and excludes ``use_velocity``). ``"phase": phi`` fixes the offset of ``phase="random" | "free"``
    (otherwise phi ~ U[0, 2 pi); "fixed": 0). Refinement starts from a random feasible proposal or
    ``"x0"``: a feasible raw shape. Malformed options raise ``ValueError``.

    ## Episode End

    One-shot: terminated after its step. Refinement: terminated when fit < ``tol``, truncated after
    ``horizon`` steps (the env owns its horizon, as Bennett-v0). ``info``: ``fit``, ``feasible``,
    ``shape`` (the decoded proposal, raw), ``is_success`` (fit < ``tol``), ``phase_offset``; with a
    known target ``true_shape`` and ``shape_error`` (absolute per entry, angles wrapped into [0, pi]),
    ``index`` for dataset rows, ``fit_clean`` with noise. ``shape_error`` is against the dataset's
    representative: a Goldberg shape has up to three twins with identical features
    (:func:`ocon_env.family_data.goldberg_twins`), which score fit 0 with a large ``shape_error``, so the
    fit, not the shape error, says whether a proposal solves the task.

    ## Arguments

    ```python
    >>> import gymnasium as gym
    >>> import numpy as np
    >>> import ocon_env
    >>> env = gym.make("Goldberg-v0", split="test")
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape
    (21,)
    >>> action = env.unwrapped.codec.encode(info["true_shape"], dtype=np.float64)
    >>> obs, reward, terminated, truncated, info = env.step(action)
    >>> bool(info["fit"] < 1e-12)
    True

    ```

    * ``mechanism``: a registered family name (default "goldberg5r") or a :class:`Mechanism`.
    * ``dataset``: a :class:`ocon_env.family_data.FamilyDataset` of that family, a path to one, or None
      (``family_data.default(mechanism)``, loaded once per process). It gives c99 and the target shapes
      (their features are recomputed exactly, not the stored low-passed ones). For subprocess vector envs
      pass a path or None.
    * ``split``: "train" (default), "val" or "test" (Goldberg's default data have no "ood" rows).
    * ``n_waypoints`` (N >= 2, default 3), ``phase``, ``noise_std``, ``use_velocity`` (default False) and
      ``velocity_weight`` (0.1), ``horizon`` (1), ``reward``, ``tol`` (1e-3), ``render_mode``: as Bennett-v0.

    ## Version History

    * v0: initial version.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(
        self,
        mechanism="goldberg5r",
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
        _check_common(horizon, reward, noise_std, velocity_weight, tol, render_mode, self.metadata)
        self.mechanism = get(mechanism)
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

        self._targets = family_targets(self.mechanism, dataset, split, self.n_waypoints)
        self.c99 = self._targets.c99
        self.protocol = Protocol(self.mechanism, self.c99)
        self.codec = ShapeCodec(self.mechanism)
        self._theta0 = F.waypoint_angles(self.n_waypoints)
        self._stencil = _stencil(self.n_waypoints)  # the dataset's frame neighbours of each waypoint
        self._log_reward = reward == "neg_log10"

        n, a = self.n_waypoints, self.codec.size
        self.obs_layout = observation_layout(n, phase, self.horizon, a)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(a,), dtype=np.float32)
        self.observation_space = _observation_space(n, phase == "random", self.horizon > 1, a)
        self._obs = np.zeros(self.observation_space.shape, dtype=np.float32)
        self._active = False
        self._t = 0
        self._info0: dict = {}
        self._last = None
        self._wp = self._true = None
        self._phi = 0.0

    def step(self, action):
        if not self._active:
            raise RuntimeError("FamilyEnv.step() called before reset() or after the episode ended; call reset() first")
        x = self.codec.decode(check_action(action, self.codec.size))
        fit, feasible = self._score(x, self._wp)
        self._t += 1
        self._last = x
        success = fit < self.tol
        if self.horizon == 1:
            terminated, truncated = True, False
            obs = self._obs.copy()
        else:
            terminated = success
            truncated = not success and self._t >= self.horizon
            obs = self._get_obs(x, fit, feasible)
        self._active = not (terminated or truncated)
        reward = -math.log10(fit + LOG_EPS) if self._log_reward else -fit
        return obs, reward, terminated, truncated, self._get_info(x, fit, feasible, success)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._active = False  # a failed reset leaves no episode running
        self._install(self._draw_target(options or {}))
        self._t = 0
        self._last = None
        if self.horizon == 1:
            obs, info = self._obs.copy(), _fresh(self._info0)
        else:
            x = self._x0
            fit, feasible = self._score(x, self._wp)
            self._last = x
            obs = self._get_obs(x, fit, feasible)
            info = self._get_info(x, fit, feasible, fit < self.tol)
        self._active = True
        return obs, info

    def _get_obs(self, x: np.ndarray, fit: float, feasible: bool) -> np.ndarray:
        """Refinement observation: target block, proposal, residuals, feasible, log fit, steps left."""
        layout, obs = self.obs_layout, self._obs
        obs[layout["proposal"]] = self.codec.encode(x, dtype=np.float64)
        if feasible:
            obs[layout["residuals"]] = (self.protocol.positions(x, self._angles(x, self._wp)) - self._wp).ravel()
        else:
            obs[layout["residuals"]] = 0.0
        obs[layout["feasible"]] = float(feasible)
        obs[layout["log_fit"]] = min(math.log10(fit + LOG_EPS), _LOG_FIT_MAX)
        obs[layout["steps_left"]] = (self.horizon - self._t) / self.horizon
        return np.clip(obs, self.observation_space.low, self.observation_space.high)

    def _get_info(self, x: np.ndarray, fit: float, feasible: bool, success: bool) -> dict:
        info = _fresh(self._info0)
        info.update(fit=fit, feasible=feasible, shape=np.array(x), is_success=bool(success))
        if self._true is not None:
            info["shape_error"] = _entry_errors(self.mechanism, x, self._true)
        if self.noise_std > 0.0:
            info["fit_clean"] = self._score(x, self._wp_clean)[0]
        return info

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without render_mode; create the env with render_mode='rgb_array'")
            return None
        if self._wp is None:
            raise RuntimeError("FamilyEnv.render() called before reset(); call reset() first")
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        theta = 2.0 * np.pi * np.arange(65) / 64 + self._phi
        fig = Figure(figsize=(4.8, 4.8), dpi=100)
        canvas = FigureCanvasAgg(fig)
        ax = fig.add_subplot(projection="3d")
        if self._true is not None:
            ax.plot(*self.protocol.positions(self._true, theta).T, "-", color="tab:blue", lw=1.5, label="true")
        title = f"step {self._t}"
        if self._last is not None and drivable(self.mechanism, self._last):
            ax.plot(*self.protocol.positions(self._last, theta).T, "--", color="tab:red", lw=1.5, label="proposal")
            title += f"  fit {self._score(self._last, self._wp)[0]:.3g}"
        ax.scatter(*self._wp.T, marker="*", s=120, color="tab:orange", depthshade=False, label="waypoints")
        ax.legend(loc="upper left", fontsize=7)
        ax.tick_params(labelsize=6)
        ax.set_title(title, fontsize=8)
        canvas.draw()
        return np.asarray(canvas.buffer_rgba())[..., :3].copy()

    def close(self):
        self._active = False

    @property
    def targets(self) -> FamilyTargets:
        """The split's targets, shared by every env of this process on the same family, split and N."""
        return self._targets

    @property
    def target_waypoints(self) -> np.ndarray | None:
        """The current episode's waypoint positions (N, 3), normalized units (a copy; None before reset)."""
        return None if self._wp is None else self._wp.copy()

    # -- scoring ---------------------------------------------------------------------------------

    def _angles(self, x: np.ndarray, targets: np.ndarray) -> np.ndarray:
        """The input angles at which proposal x (feasible) meets the target positions (N, 3)."""
        if self.phase != "free":
            return self._theta
        y = targets * (float(self.mechanism.unit_length(x)) * self.c99)  # back to the family's units
        return FP.nearest_theta(self.mechanism, x, y, n_samples=FREE_GRID)

    def _score(self, x: np.ndarray, targets: np.ndarray) -> tuple[float, bool]:
        if not drivable(self.mechanism, x):
            return INFEASIBLE_FIT, False
        theta = self._angles(x, targets)
        r = self.protocol.positions(x, theta) - targets
        fit = math.sqrt(float(np.mean(np.sum(r * r, axis=-1))))
        if self.velocity_weight:
            v = self._velocity(x, theta, known=self.phase != "free")
            cos = np.sum(v * self._tv, -1) / np.maximum(
                np.linalg.norm(v, axis=-1) * np.linalg.norm(self._tv, axis=-1), 1e-300
            )
            fit += self.velocity_weight * float(np.mean(1.0 - cos))
        return fit, True

    def _velocity(self, x: np.ndarray, theta: np.ndarray, known: bool) -> np.ndarray:
        """Central difference of the protocol: the dataset's stencil at the waypoint angles, else 2 pi / 64."""
        prev, nxt = self._stencil if known else _stencil(None)
        return 0.5 * (self.protocol.positions(x, theta + nxt) - self.protocol.positions(x, theta + prev))

    # -- episode set-up --------------------------------------------------------------------------

    def _draw_target(self, options: dict) -> dict:
        """Validate ``options`` and choose this episode's target; mutates nothing but np_random."""
        if not isinstance(options, dict):
            raise ValueError(f"options must be a dict, got {type(options).__name__}")
        unknown = sorted(set(options) - set(_OPTION_KEYS))
        if unknown:
            raise ValueError(f"unknown reset option(s) {unknown}; valid keys are {list(_OPTION_KEYS)}")
        kinds = [k for k in ("shape", "index", "waypoints") if k in options]
        if len(kinds) > 1:
            raise ValueError(f"give one target: shape, index, or waypoints; got {sorted(options)}")
        n, rng = self.n_waypoints, self.np_random
        if "phase" in options:
            if self.phase == "fixed":
                raise ValueError("the 'phase' option needs phase='random' or 'free' (this env has phase='fixed')")
            phi = finite_option_scalar("phase", options["phase"])
        else:
            phi = float(rng.uniform(0.0, _TWO_PI)) if self.phase != "fixed" else 0.0

        true = index = features = None
        if "waypoints" in options:
            wp = finite_option_array("waypoints", options["waypoints"])
            if wp.shape not in ((n, 7), (n, 3)):
                raise ValueError(f"waypoints must have shape ({n}, 7) or ({n}, 3) (n_waypoints={n}), got {wp.shape}")
            if wp.shape[1] == 3:
                if self.use_velocity:
                    raise ValueError("use_velocity=True needs (N, 7) waypoints (with velocities), got (N, 3)")
                wp = np.concatenate([wp, np.zeros((n, 4))], axis=1)
            features = wp
        elif "shape" in options:
            true = self._feasible_option("shape", options["shape"])
        else:
            rows = len(self._targets.shapes)
            if "index" in options:
                index = options["index"]
                if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or not 0 <= index < rows:
                    raise ValueError(
                        f"index must be an integer in [0, {rows}) (rows of split {self.split!r}), got {index!r}"
                    )
                index = int(index)
            else:
                index = int(rng.integers(rows))
            true = self._targets.shapes[index]
            if self.phase == "fixed":
                features = self._targets.features[index]
        if features is None:
            features = self.protocol.features(true, n, phase=phi)
        if np.max(np.abs(features[:, :6])) > OBS_BOUND:
            raise ValueError(
                f"target waypoints reach {np.max(np.abs(features[:, :6])):.3g}, beyond the observation bound "
                f"{OBS_BOUND} (normalized units): is the target normalized?"
            )
        noise = rng.normal(0.0, self.noise_std, size=(n, 3)) if self.noise_std > 0.0 else None
        x0 = None
        if "x0" in options:
            if self.horizon == 1:
                raise ValueError("the 'x0' option (first proposal) needs refinement mode (horizon > 1)")
            x0 = self._feasible_option("x0", options["x0"])
        elif self.horizon > 1:
            x0 = self._random_feasible()
        return dict(features=features, true=true, index=index, phi=phi, noise=noise, x0=x0)

    def _feasible_option(self, name: str, value) -> np.ndarray:
        m, k = self.mechanism, self.codec.shape_size
        x = finite_option_array(name, value)
        if x.shape != (k,):
            raise ValueError(
                f"option {name!r} must be a raw {m.name} shape {m.shape_space.names}, shape ({k},), got {x.shape}"
            )
        if not drivable(m, x):
            raise ValueError(
                f"option {name!r}: {m.name} shape {tuple(float(v) for v in x)} is infeasible (or its input does "
                f"not turn fully)"
            )
        s = m.shape_space
        return np.where(s.is_angle, np.mod(x, _TWO_PI), x)

    def _random_feasible(self) -> np.ndarray:
        """A proposal decoded from uniform actions, the first of 64 draws that is feasible."""
        x = self.codec.decode(self.np_random.uniform(-1.0, 1.0, size=(64, self.codec.size)))
        ok = self.mechanism.feasible(x)
        for i in np.flatnonzero(ok):
            if drivable(self.mechanism, x[i]):
                return x[i]
        return self._targets.shapes[0]

    def _install(self, target: dict) -> None:
        """Per-episode constants, so step() only decodes and scores."""
        n, features, phi = self.n_waypoints, target["features"], target["phi"]
        self._phi, self._true, self._x0 = phi, target["true"], target["x0"]
        self._wp_clean = np.ascontiguousarray(features[:, :3], dtype=np.float64)
        if target["noise"] is None:
            self._wp = self._wp_clean
        else:  # clipped into the observation box (matters only for absurd noise_std)
            self._wp = np.clip(self._wp_clean + target["noise"], -OBS_BOUND, OBS_BOUND)
        self._theta = self._theta0 + phi
        self._tv = None
        if self.use_velocity:  # the scorer's stencil, so the true shape scores exactly 0
            if self.phase != "free" or self._true is None:
                self._tv = np.ascontiguousarray(features[:, 3:6], dtype=np.float64)
            else:  # nearest-point angles: the uniform stencil at the truth's angles
                self._tv = self._velocity(self._true, self._theta, known=False)
        obs = self._obs
        obs[:] = 0.0
        block = self.obs_layout["waypoints"]
        obs[block] = features.ravel()
        obs[block].reshape(n, 7)[:, :3] = self._wp
        if self.phase == "random":
            obs[self.obs_layout["phase"]] = (math.cos(phi), math.sin(phi))
        info = {"phase_offset": phi}
        if self._true is not None:
            info["true_shape"] = np.array(self._true)
        if target["index"] is not None:
            info["index"] = target["index"]
        self._info0 = info


drivable = FP.drivable
"""Whether one raw shape x (k,) can be scored by the protocol: feasible (assembled) and its input turns
through a full revolution (``ocon_env.family_path.drivable``, any ground); a proposal that is not scores
:data:`INFEASIBLE_FIT` like one that does not assemble."""


class BricardEnv(FamilyEnv):
    """``Bricard-v0``: :class:`FamilyEnv` on ``bricard-line`` (``kind="line"``, default) or ``bricard-plane``
    (``kind="plane"``); every other argument as FamilyEnv's (no ``mechanism``). A proposal that does not
    assemble, or whose input rocks, scores the finite :data:`INFEASIBLE_FIT` with ``info["feasible"] =
    False`` (:func:`drivable`)."""

    def __init__(self, kind: str = "line", **kwargs):
        super().__init__(mechanism=bricard_mechanism(kind, kwargs), **kwargs)

    def _random_feasible(self) -> np.ndarray:
        """Refinement's first proposal: a uniform row of the split (a crank, traced once per process). Uniform
        actions decode to a Bricard crank rarely (each a new continuation trace of tens of ms), so the
        family default of 64 decoded draws would cost seconds a reset and still fall back to row 0."""
        shapes = self._targets.shapes
        return shapes[int(self.np_random.integers(len(shapes)))]


def bricard_mechanism(kind, kwargs: dict) -> str:
    """The family name of a Bricard env's ``kind`` ("line" or "plane"); a ``mechanism`` argument is refused."""
    if "mechanism" in kwargs:
        raise ValueError("Bricard envs take kind='line' or 'plane', not mechanism=")
    if kind not in ("line", "plane"):
        raise ValueError(f"kind must be 'line' or 'plane', got {kind!r}")
    return f"bricard-{kind}"


class FamilyTargets:
    """One split's target shapes and their exact phase-0 features, shared by every env of a process.

    Attributes:
        c99: the dataset's stage-2 divisor.
        shapes: (M, k) raw shapes of the split.
        features: (M, N, 7) exact protocol features at phase 0 (:meth:`Protocol.features`).
    """

    def __init__(self, mechanism, shapes: np.ndarray, c99: float, n_waypoints: int):
        self.c99 = float(c99)
        self.shapes = np.ascontiguousarray(shapes, dtype=np.float64)
        self.features = Protocol(mechanism, self.c99).features(self.shapes, n_waypoints)
        for arr in (self.shapes, self.features):
            arr.setflags(write=False)


_DATASETS: dict = {}
_TARGETS: dict = {}


def family_targets(mechanism, dataset, split: str, n_waypoints: int) -> FamilyTargets:
    """The shared targets of ``split`` of a family dataset (None: ``family_data.default(mechanism)``, a path,
    or a :class:`ocon_env.family_data.FamilyDataset`), cached per dataset, split and N.

    Raises:
        ValueError: no file at the path, a dataset of another family, an unknown or empty split, or a
            ``dataset`` of another type.
    """
    m = get(mechanism)
    if split not in D.SPLITS:
        raise ValueError(f"split must be one of {D.SPLITS}, got {split!r}")
    if dataset is None:
        key = ("default", m.name)
        if key not in _DATASETS:
            _DATASETS[key] = FD.default(m.name)
    elif isinstance(dataset, (str, Path)):
        path = Path(dataset).expanduser().resolve()
        if not path.is_file():
            raise ValueError(f"dataset: no dataset file at {path}")
        key = ("path", str(path), path.stat().st_mtime_ns)
        if key not in _DATASETS:
            _DATASETS[key] = FD.load(path)
    elif isinstance(dataset, FD.FamilyDataset):
        key = ("object", id(dataset))
        _DATASETS[key] = dataset  # keeps a reference, so the id is not reused
    else:
        raise ValueError(
            f"dataset must be None, a path or an ocon_env.family_data.FamilyDataset, got {type(dataset).__name__}"
        )
    ds = _DATASETS[key]
    if ds.mechanism != m.name:
        raise ValueError(f"dataset is of family {ds.mechanism!r}, not {m.name!r}")
    tkey = (key, split, n_waypoints)
    if tkey not in _TARGETS:
        shapes = ds.shape[ds.split_code == D.SPLITS.index(split)]
        if len(shapes) == 0:
            raise ValueError(f"split {split!r} of this {m.name} dataset is empty")
        _TARGETS[tkey] = FamilyTargets(m, shapes, ds.c99, n_waypoints)
    return _TARGETS[tkey]


def observation_layout(
    n_waypoints: int, phase: str = "fixed", horizon: int = 1, action_size: int = 6
) -> dict[str, slice]:
    """Where each block of :class:`FamilyEnv`'s observation lies, name -> slice, in order (Bennett-v0's
    names; "proposal" has ``action_size`` channels)."""
    n = n_waypoints
    sizes = [("waypoints", 7 * n)] + ([("phase", 2)] if phase == "random" else [])
    if horizon > 1:
        sizes += [("proposal", action_size), ("residuals", 3 * n), ("feasible", 1), ("log_fit", 1), ("steps_left", 1)]
    layout, start = {}, 0
    for name, size in sizes:
        layout[name] = slice(start, start + size)
        start += size
    return layout


def _observation_space(n: int, with_phase: bool, refine: bool, action_size: int) -> spaces.Box:
    wp = np.tile([OBS_BOUND] * 6 + [1.0], n)
    low, high = [np.where(np.arange(7 * n) % 7 == 6, 0.0, -wp)], [wp]
    if with_phase:
        low.append([-1.0, -1.0])
        high.append([1.0, 1.0])
    if refine:
        low += [[-1.0] * action_size, [-_RES_BOUND] * (3 * n), [0.0, math.log10(LOG_EPS), 0.0]]
        high += [[1.0] * action_size, [_RES_BOUND] * (3 * n), [1.0, _LOG_FIT_MAX, 1.0]]
    return spaces.Box(np.concatenate(low).astype(np.float32), np.concatenate(high).astype(np.float32), dtype=np.float32)


def _check_common(horizon, reward, noise_std, velocity_weight, tol, render_mode, metadata) -> None:
    if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or horizon < 1:
        raise ValueError(f"horizon must be an integer >= 1, got {horizon!r}")
    if reward not in _REWARDS:
        raise ValueError(f"reward must be one of {_REWARDS}, got {reward!r}")
    for name, value in (("noise_std", noise_std), ("velocity_weight", velocity_weight), ("tol", tol)):
        if not (isinstance(value, (int, float, np.floating)) and math.isfinite(value) and value >= 0):
            raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
    if render_mode is not None and render_mode not in metadata["render_modes"]:
        raise ValueError(f"render_mode must be None or one of {metadata['render_modes']}, got {render_mode!r}")


def _fresh(info: dict) -> dict:
    """A copy of an episode's constant info entries (arrays copied: callers may keep and modify them)."""
    return {k: v.copy() if isinstance(v, np.ndarray) else v for k, v in info.items()}


def _entry_errors(m, x: np.ndarray, true: np.ndarray) -> np.ndarray:
    """|x - true| per shape entry, angle entries wrapped into [0, pi]."""
    d = np.abs(np.asarray(x, dtype=np.float64) - true)
    wrapped = np.abs((d + np.pi) % _TWO_PI - np.pi)
    return np.where(m.shape_space.is_angle, wrapped, d)
