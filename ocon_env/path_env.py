"""BennettPath-v0: propose a placed Bennett linkage whose coupler point passes through N waypoints.

The action map is public (:func:`encode_action`, :func:`decode_action`), so agents and amortized
models produce actions the env decodes; the score is :func:`ocon_env.path.fit`.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from . import path as P
from . import path_data as PD
from ._checks import finite_option_array
from .action_codec import check_action
from .env import LOG_EPS  # the reward transform's eps, one definition for both environments

A12_MIN, A12_MAX = 0.01, 0.99
"""a12 range of the action (channel 0, linear); the generator's a12 lies in [0.02, 0.98]."""
SCALE_MIN, SCALE_MAX = 1e-2, 1e2
"""Scale range in the canonical frame (channel 3, log-uniform); rho = 1 there."""
POINT_MAX = 3.0
"""|q_i| bound (channels 4-6, linear): the generator's q ~ N(midpoint of link 23, 0.5^2)."""
OFFSET_MAX = 4.0
"""|t_i| / s bound (channels 13-15): the base origin in units of the scale, canonical frame."""
BASE_BOUND = 10.0
"""Observation bound on base-frame waypoints (frame="base"); larger ones are refused."""
_TWO_PI = 2.0 * math.pi
_LOG_SCALE = (math.log(SCALE_MIN), math.log(SCALE_MAX / SCALE_MIN))
_RES_BOUND = 10.0
_OPTION_KEYS = ("waypoints", "delta", "design")
_BLOCK = 256  # problems drawn per generator call (one episode each): amortizes its numpy calls


def action_size(frame: str = "world") -> int:
    return 16 if frame == "world" else 6


def decode_action(action, frame: str = "world") -> np.ndarray:
    """Action(s) (..., 16) in [-1, 1] (``frame="base"``: (..., 6)) -> flat designs (..., 12).

    | channels | meaning                                                                     |
    |----------|-----------------------------------------------------------------------------|
    | 0        | a12 = 0.01 + (u0 + 1) / 2 * 0.98                                            |
    | 1, 2     | alpha12 = atan2(u1, u2) mod 2 pi                                            |
    | 3, 4, 5  | q = 3 u (coupler point)                                                     |
    | 6        | s = exp(ln 1e-2 + (u6 + 1) / 2 ln 1e4) (world only)                        |
    | 7 .. 12  | rotation: Gram-Schmidt of the columns (u7..u9), (u10..u12) (world only)    |
    | 13 .. 15 | t = 4 s u (world only)                                                      |

    A zero first column or parallel columns decode to the identity's columns (no NaN).
    """
    u = np.asarray(action, dtype=np.float64)
    n = action_size(frame)
    if u.shape[-1:] != (n,):
        raise ValueError(f"action must have shape (..., {n}) for frame={frame!r}, got {u.shape}")
    x = np.zeros(u.shape[:-1] + (12,))
    x[..., 0] = A12_MIN + 0.5 * (u[..., 0] + 1.0) * (A12_MAX - A12_MIN)
    x[..., 1] = np.mod(np.arctan2(u[..., 1], u[..., 2]), _TWO_PI)
    x[..., 1] = np.where(x[..., 1] >= _TWO_PI, 0.0, x[..., 1])
    x[..., 3:6] = POINT_MAX * u[..., 3:6]
    if frame == "world":
        log_s = _LOG_SCALE[0] + 0.5 * (u[..., 6] + 1.0) * _LOG_SCALE[1]
        x[..., 2] = log_s
        x[..., 6:9] = P.rotation_vector(_gram_schmidt(u[..., 7:10], u[..., 10:13]))
        x[..., 9:12] = OFFSET_MAX * np.exp(log_s)[..., None] * u[..., 13:16]
    return x


def _decode_one(u: np.ndarray, frame: str) -> np.ndarray:
    """:func:`decode_action` of one validated action (the step's hot path), in scalar arithmetic."""
    v = u.tolist()
    a12 = A12_MIN + 0.5 * (v[0] + 1.0) * (A12_MAX - A12_MIN)
    alpha = math.atan2(v[1], v[2]) % _TWO_PI
    if alpha >= _TWO_PI:
        alpha = 0.0
    q = [POINT_MAX * v[3], POINT_MAX * v[4], POINT_MAX * v[5]]
    if frame != "world":
        return np.array([a12, alpha, 0.0] + q + [0.0] * 6)
    rot = _gram_schmidt_one(v[7:10], v[10:13])
    if rot is None:  # a degenerate pair of columns: the array form's fallback
        return decode_action(u, frame)
    r = P._rotvec_one(rot)
    log_s = _LOG_SCALE[0] + 0.5 * (v[6] + 1.0) * _LOG_SCALE[1]
    ts = OFFSET_MAX * math.exp(log_s)
    return np.array([a12, alpha, log_s] + q + list(r) + [ts * v[13], ts * v[14], ts * v[15]])


def _gram_schmidt_one(a, b):
    """:func:`_gram_schmidt` of one pair of columns (lists) as a row-major 9-tuple, or None where it
    takes a fallback."""
    a0, a1, a2 = a
    na = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
    if not na > 1e-12:
        return None
    e0, e1, e2 = a0 / na, a1 / na, a2 / na
    dot = e0 * b[0] + e1 * b[1] + e2 * b[2]
    b0, b1, b2 = b[0] - dot * e0, b[1] - dot * e1, b[2] - dot * e2
    nb = math.sqrt(b0 * b0 + b1 * b1 + b2 * b2)
    if not nb > 1e-12:
        return None
    f0, f1, f2 = b0 / nb, b1 / nb, b2 / nb
    return (e0, f0, e1 * f2 - e2 * f1, e1, f1, e2 * f0 - e0 * f2, e2, f2, e0 * f1 - e1 * f0)


def encode_action(x, frame: str = "world", dtype=np.float32) -> np.ndarray:
    """Flat designs (..., 12) -> action(s), the inverse of :func:`decode_action`.

    ``decode_action(encode_action(x)) == x`` to round-off of ``dtype`` for designs inside the box
    (a12 in [0.01, 0.99], |q_i| <= 3, s in [1e-2, 1e2], |t_i| <= 4 s; alpha12 comes back mod 2 pi, the
    rotation vector as scipy returns it, |r| <= pi); outside, each channel is clipped into [-1, 1].
    Pass ``dtype=np.float64`` for full precision (the env accepts float64 actions).
    """
    x = np.asarray(x, dtype=np.float64)
    if x.shape[-1:] != (12,) or not np.all(np.isfinite(x)):
        raise ValueError(f"encode_action needs finite designs of shape (..., 12), got {x.shape}")
    parts = [
        2.0 * (x[..., 0:1] - A12_MIN) / (A12_MAX - A12_MIN) - 1.0,
        np.sin(x[..., 1:2]),
        np.cos(x[..., 1:2]),
        x[..., 3:6] / POINT_MAX,
    ]
    if frame == "world":
        rot = P.rotation_matrix(x[..., 6:9])
        parts += [
            2.0 * (x[..., 2:3] - _LOG_SCALE[0]) / _LOG_SCALE[1] - 1.0,
            rot[..., :, 0],
            rot[..., :, 1],
            x[..., 9:12] / (OFFSET_MAX * np.exp(x[..., 2:3])),
        ]
    return np.clip(np.concatenate(parts, -1), -1.0, 1.0).astype(dtype)


def _gram_schmidt(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation (..., 3, 3) with first column a / |a| and second the part of b orthogonal to it."""
    na = np.linalg.norm(a, axis=-1, keepdims=True)
    e1 = np.where(na > 1e-12, a / np.maximum(na, 1e-300), [1.0, 0.0, 0.0])
    b = b - np.sum(e1 * b, -1, keepdims=True) * e1
    nb = np.linalg.norm(b, axis=-1, keepdims=True)
    helper = np.where(np.abs(e1[..., :1]) < 0.9, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    fallback = helper - np.sum(e1 * helper, -1, keepdims=True) * e1
    b = np.where(nb > 1e-12, b, fallback)
    e2 = b / np.linalg.norm(b, axis=-1, keepdims=True)
    return np.stack([e1, e2, np.cross(e1, e2)], -1)


class BennettPathEnv(gym.Env):
    """
    ## Description

    Path synthesis of a Bennett 4R linkage (DESIGN.md section 8). Each episode holds N waypoints that
    a point fixed on the coupler link must pass through, with no joint angles given. The agent
    proposes a whole design: shape (a12, alpha12), coupler point q and, in the world frame, the scale
    and the base pose; it is scored by :func:`ocon_env.path.fit` (nearest curve point per waypoint,
    RMS distance / rho). Problems come from the seeded generator :mod:`ocon_env.path_data` (a fresh
    one per episode) or from ``options``.

    The observation is the waypoint set in its canonical frame (:func:`ocon_env.path.canonicalize`:
    centroid 0, rho 1, principal axes, signs by third moments), and the proposal is decoded in that
    frame; ``info["design_world"]`` maps it back. With ``frame="base"`` the waypoints are in the
    linkage's base frame (units a12 + a23 = 1) as given, and only the shape and q are proposed.

    ## Action Space

    ``Box(-1, 1, (16,), float32)`` (``frame="base"``: (6,)), decoded by :func:`decode_action`
    (float64 actions are accepted):

    | Num     | Action                                                  | Min | Max |
    |---------|---------------------------------------------------------|-----|-----|
    | 0       | a12 = 0.01 + (u0 + 1)/2 * 0.98                          | -1  | 1   |
    | 1, 2    | alpha12 = atan2(u1, u2) mod 2 pi                        | -1  | 1   |
    | 3 .. 5  | coupler point q = 3 u                                   | -1  | 1   |
    | 6       | scale s = exp(ln 1e-2 + (u6 + 1)/2 ln 1e4) (canonical)  | -1  | 1   |
    | 7 .. 12 | rotation, Gram-Schmidt of two columns                   | -1  | 1   |
    | 13 .. 15| translation t = 4 s u (canonical)                       | -1  | 1   |

    A NaN, a wrong shape or a value outside [-1, 1] raises ``ValueError`` (the env stays usable).

    ## Observation Space

    ``Box(low, high, (D,), float32)``:

    | Num               | Observation                                              | Min      | Max     |
    |-------------------|----------------------------------------------------------|----------|---------|
    | 3i .. 3i+2, i < N | waypoint i, canonical frame (base: base frame)           | -sqrt(N) | sqrt(N) |
    | next 2N (timed)   | cos, sin of the prescribed theta1 offset of waypoint i   | -1       | 1       |
    | next A (H > 1)    | current proposal as an action (A = 16 or 6)              | -1       | 1       |
    | next 3N (H > 1)   | residuals, curve point - waypoint (canonical units)      | -10      | 10      |
    | next 1 (H > 1)    | 1.0 if the current proposal is feasible                  | 0        | 1       |
    | next 1 (H > 1)    | log10(fit + 1e-9), clipped at 3                          | -9       | 3       |
    | last 1 (H > 1)    | steps left / H                                           | 0        | 1       |

    (base frame: the waypoint bound is 10). Order: ``timing="free"`` shows the waypoints in a random
    order (nothing can be read from it); ``"ordered"`` in their driving order, from a random start and
    in a random direction; ``"timed"`` in a random order with their offsets (relative to the first shown).

    ## Rewards

    ``-fit`` (``reward="neg_fit"``) or ``-log10(fit + 1e-9)`` (``"neg_log10"``), fit the relative
    RMS fit of :func:`ocon_env.path.fit` against the observed (noisy) waypoints. A design failing
    Gate 1 scores fit = 10 + excess (finite, graded; ``info["feasible"] = False``).

    ## Starting State

    A problem of :func:`ocon_env.path_data.generate` (its documented distribution, ``arc`` and
    ``noise_std``) drawn from ``self.np_random``, or ``options``: ``{"waypoints": (N, 3)}`` in any
    frame and units (plus ``"delta"`` (N,) for timed; optionally ``"design"``, the true
    :class:`ocon_env.path.Design`, reported in info). Malformed options raise ``ValueError``.

    ## Episode End

    One-shot (``horizon=1``): terminated after one step. Refinement: terminated when fit < ``tol``,
    truncated after ``horizon`` steps. ``info["is_success"]`` is fit < ``tol``.

    ``info``: ``fit``, ``feasible``, ``x`` (the decoded design, flat, canonical frame), ``design`` and
    ``design_world`` (:class:`ocon_env.path.Design` in the canonical and the waypoints' frame; None if
    infeasible), ``theta`` (N,) of the nearest curve points, in the observed order, ``is_success``;
    ``true_x`` (the waypoints' frame) when the true design is known; ``fit_clean`` with noise.

    ## Arguments

    ```python
    >>> import gymnasium as gym
    >>> import ocon_env
    >>> env = gym.make("BennettPath-v0", n_waypoints=6, timing="free", frame="world")
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape
    (18,)
    >>> u = ocon_env.path_env.encode_action(info["true_x_canonical"], dtype="float64")
    >>> obs, reward, terminated, truncated, info = env.step(u)
    >>> bool(info["fit"] < 1e-9)
    True

    ```

    * ``n_waypoints``: N >= 3 (default 6). ``timing``: "free" (default), "ordered" or "timed".
    * ``frame``: "world" (default) or "base". ``noise_std``: waypoint noise relative to rho (default 0).
    * ``horizon``: 1 (one-shot, default) or H > 1. ``arc``: None (whole cycle), True (90-360 degrees) or
      (lo, hi) degrees. ``reward``: "neg_fit" (default) or "neg_log10". ``tol``: success threshold
      (default 1e-3). ``render_mode``: None or "rgb_array".

    ## Version History

    * v0: initial version.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(
        self,
        n_waypoints: int = 6,
        timing: str = "free",
        frame: str = "world",
        noise_std: float = 0.0,
        horizon: int = 1,
        arc=None,
        reward: str = "neg_fit",
        tol: float = 1e-3,
        render_mode: str | None = None,
    ):
        if isinstance(n_waypoints, bool) or not isinstance(n_waypoints, (int, np.integer)) or n_waypoints < 3:
            raise ValueError(f"n_waypoints must be an integer >= 3, got {n_waypoints!r}")
        if timing not in P.TIMINGS:
            raise ValueError(f"timing must be one of {P.TIMINGS}, got {timing!r}")
        if frame not in P.FRAMES:
            raise ValueError(f"frame must be one of {P.FRAMES}, got {frame!r}")
        if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or horizon < 1:
            raise ValueError(f"horizon must be an integer >= 1, got {horizon!r}")
        if reward not in ("neg_fit", "neg_log10"):
            raise ValueError(f"reward must be 'neg_fit' or 'neg_log10', got {reward!r}")
        for name, value in (("noise_std", noise_std), ("tol", tol)):
            if not (isinstance(value, (int, float, np.floating)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        if arc is True:
            arc = (90.0, 360.0)
        elif arc is False:
            arc = None
        self.n_waypoints, self.timing, self.frame = int(n_waypoints), timing, frame
        self.noise_std, self.horizon, self.tol = float(noise_std), int(horizon), float(tol)
        self.render_mode = render_mode
        self._log_reward = reward == "neg_log10"
        self._config = PD.ProblemConfig(
            n_problems=_BLOCK,
            n_waypoints=self.n_waypoints,
            arc_deg=None if arc is None else tuple(float(a) for a in arc),
            noise_std=self.noise_std,
        )
        n = self.n_waypoints
        self._n_act = action_size(frame)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(self._n_act,), dtype=np.float32)
        bound = BASE_BOUND if frame == "base" else math.sqrt(n)
        low, high = [np.full(3 * n, -bound)], [np.full(3 * n, bound)]
        if timing == "timed":
            low.append(np.full(2 * n, -1.0))
            high.append(np.full(2 * n, 1.0))
        self._n_target = sum(len(a) for a in low)
        if self.horizon > 1:
            low += [np.full(self._n_act, -1.0), np.full(3 * n, -_RES_BOUND), [0.0, math.log10(LOG_EPS), 0.0]]
            high += [np.full(self._n_act, 1.0), np.full(3 * n, _RES_BOUND), [1.0, 3.0, 1.0]]
        self.observation_space = spaces.Box(
            np.concatenate(low).astype(np.float32), np.concatenate(high).astype(np.float32), dtype=np.float32
        )
        self._buffer: list = []
        self._active = False
        self._wp = None  # observed waypoints, in the scoring frame (canonical or base), (N, 3)
        self._last = None

    def step(self, action):
        if not self._active:
            raise RuntimeError("BennettPathEnv.step() called before reset() or after the episode ended; call reset()")
        u = check_action(action, self._n_act)
        x = _decode_one(u, self.frame)
        r = self._score(x, self._wp, self._rho_wp)
        fit = float(r.fit)
        self._t += 1
        self._last = (x, r)
        success = fit < self.tol
        if self.horizon == 1:
            terminated, truncated = True, False
        else:
            terminated = success
            truncated = not success and self._t >= self.horizon
        self._active = not (terminated or truncated)
        reward = -math.log10(fit + LOG_EPS) if self._log_reward else -fit
        return self._get_obs(), reward, terminated, truncated, self._get_info(x, r, success)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self._buffer = []  # problems already drawn came from the old stream
        self._active = False
        self._install(self._draw(options or {}))
        self._t = 0
        self._last = None
        info = self._info_start()
        if self.horizon > 1:  # the first proposal: the box centre, scored
            x = decode_action(np.zeros(self._n_act), self.frame)
            r = self._score(x, self._wp, self._rho_wp)
            self._last = (x, r)
            info = self._get_info(x, r, bool(r.fit < self.tol))
        self._active = True
        return self._get_obs(), info

    def _get_obs(self) -> np.ndarray:
        obs = self._obs0.copy()
        if self.horizon > 1 and self._last is not None:
            x, r = self._last
            k = self._n_target
            fit = float(r.fit)
            extra = np.concatenate(
                [
                    encode_action(x, self.frame, dtype=np.float64),
                    np.clip(
                        r.residuals.ravel() / (self._rho if self.frame == "base" else 1.0), -_RES_BOUND, _RES_BOUND
                    ),
                    [float(r.feasible), min(math.log10(fit + LOG_EPS), 3.0), (self.horizon - self._t) / self.horizon],
                ]
            )
            obs[k : k + len(extra)] = extra
        return obs

    def _get_info(self, x: np.ndarray, r, success: bool) -> dict:
        info = self._info_start()
        design = design_world = None
        if bool(r.feasible):
            try:  # the scorer found it feasible: built without re-running Design's checks
                design = P.Design._from_feasible_vector(x)
                design_world = design if self._canon is None else self._canon.design_to_world(design)
            except ValueError:  # a design exactly on an edge the vector form allows but Design refuses
                design = design_world = None
        info.update(
            fit=float(r.fit),
            feasible=bool(r.feasible),
            x=x,
            design=design,
            design_world=design_world,
            theta=np.asarray(r.theta, dtype=np.float64),
            is_success=bool(success),
        )
        if self._clean is not None:
            info["fit_clean"] = float(self._score(x, self._clean, self._rho_clean).fit)
        return info

    def _info_start(self) -> dict:
        """The episode's constant info entries, as fresh copies (callers may keep and modify them)."""
        return {k: v.copy() for k, v in self._info0.items()}

    def render(self):
        def proposal(x, r):
            d = P.Design.from_vector(_posed(x, self.frame))
            j = d.joints(float(r.theta[0]))
            pt = d.trace(float(r.theta[0]))
            return [
                (d.trace(np.linspace(0.0, _TWO_PI, 181)), "-", dict(color="tab:red", lw=1.2, label="proposal")),
                (np.vstack([j, j[:1]]), "-o", dict(color="0.3", lw=2, ms=3, label="linkage")),
                (np.stack([j[1], pt, j[2]]), "-", dict(color="tab:green", lw=1.5, label="coupler")),
            ]

        return render_path_frame(self, "BennettPathEnv", proposal)

    def close(self):
        self._active = False

    # -- episodes ----------------------------------------------------------------------------------

    def _score(self, x, waypoints, rho=None):
        if self.timing == "free":  # the lean single-design scorer: the same numbers as P.fit
            return P.fit_one(_posed(x, self.frame), waypoints, "free", self.frame, rho=rho)
        kw = {"delta": self._delta} if self.timing == "timed" else {}
        return P.fit(_posed(x, self.frame), waypoints, self.timing, self.frame, **kw)

    def _draw(self, options: dict) -> dict:
        if not isinstance(options, dict):
            raise ValueError(f"options must be a dict, got {type(options).__name__}")
        unknown = sorted(set(options) - set(_OPTION_KEYS))
        if unknown:
            raise ValueError(f"unknown reset option(s) {unknown}; valid keys are {list(_OPTION_KEYS)}")
        n = self.n_waypoints
        if "waypoints" not in options:
            if "delta" in options or "design" in options:
                raise ValueError("'delta' and 'design' options go with 'waypoints'")
            if not self._buffer:
                probs = PD.generate(self._config, rng=self.np_random)
                self._buffer = [
                    (probs.x[i], probs.theta[i], probs.waypoints[i], probs.clean[i]) for i in range(len(probs))
                ][::-1]
            x, theta, wp, clean = self._buffer.pop()
            if self.frame == "base":
                d = P.Design.from_vector(x)
                base = d.replace(scale=1.0, rotation=np.eye(3), translation=np.zeros(3))
                clean_b = d.base_trace(theta)
                wp = clean_b + (wp - clean) @ d.rotation / d.scale  # the same noise, in base units
                clean, x = clean_b, base.to_vector()
            return dict(wp=wp, clean=clean if self.noise_std > 0 else None, theta=theta, x=x)
        wp = finite_option_array("waypoints", options["waypoints"])
        if wp.shape != (n, 3):
            raise ValueError(f"waypoints must have shape ({n}, 3) (n_waypoints={n}), got {wp.shape}")
        if P.waypoint_radius(wp) <= 0:
            raise ValueError("waypoints must not all coincide")
        if self.frame == "base" and np.abs(wp).max() > BASE_BOUND:
            raise ValueError(f"base-frame waypoints must lie within {BASE_BOUND} (units a12 + a23 = 1)")
        theta = None
        if self.timing == "timed":
            if "delta" not in options:
                raise ValueError("timing='timed' needs the 'delta' option (N prescribed theta1 offsets)")
            theta = finite_option_array("delta", options["delta"])
            if theta.shape != (n,):
                raise ValueError(f"delta must have shape ({n},), got {theta.shape}")
        elif "delta" in options:
            raise ValueError("the 'delta' option needs timing='timed'")
        x = None
        if "design" in options:
            if not isinstance(options["design"], P.Design):
                raise ValueError("the 'design' option must be an ocon_env.path.Design")
            x = options["design"].to_vector()
        return dict(wp=wp, clean=None, theta=theta, x=x)

    def _install(self, prob: dict) -> None:
        n = self.n_waypoints
        rng = self.np_random
        if self.timing == "ordered":
            order = np.roll(np.arange(n), int(rng.integers(n)))
            if rng.random() < 0.5:
                order = order[::-1]
        else:
            order = rng.permutation(n)
        wp = prob["wp"][order]
        clean = None if prob["clean"] is None else prob["clean"][order]
        self._delta = None
        if self.timing == "timed":
            th = prob["theta"][order]
            self._delta = np.mod(th - th[0], _TWO_PI)
        if self.frame == "world":
            self._canon = P._canonicalize(wp)  # generator or validated option waypoints: finite (N, 3)
            self._wp = self._canon.points
            self._clean = None if clean is None else self._canon.points_to_canonical(clean)
            self._rho = 1.0
        else:
            self._canon = None
            self._wp = wp
            self._clean = clean
            self._rho = float(P.waypoint_radius(wp))
        self._rho_wp = float(P.waypoint_radius(self._wp))  # what the scorer computes, once per episode
        self._rho_clean = None if self._clean is None else float(P.waypoint_radius(self._clean))
        space = self.observation_space
        obs = np.zeros(space.shape, dtype=np.float32)
        obs[: 3 * n] = self._wp.ravel()
        if self.timing == "timed":
            obs[3 * n : 5 * n] = np.concatenate([np.cos(self._delta), np.sin(self._delta)])
        self._obs0 = np.clip(obs, space.low, space.high, out=obs)
        info = {}
        if prob["x"] is not None:
            info["true_x"] = prob["x"]
            if self._canon is not None:
                info["true_x_canonical"] = self._canon.vector_to_canonical(prob["x"])
            else:
                info["true_x_canonical"] = prob["x"]
        self._info0 = info


def render_path_frame(env, name: str, proposal):
    """The rgb_array frame of a path environment (``BennettPathEnv``, ``FamilyPathEnv``): the episode's
    waypoints (``env._wp``) and, when the last proposal ``env._last = (x, fit result)`` was feasible, the
    lines ``proposal(x, r)`` returns, each (points (M, 3), matplotlib format, style), with its fit in the title.
    None (and a warning) without a render mode; a ``RuntimeError`` before the first reset."""
    if env.render_mode is None:
        gym.logger.warn("render() called without render_mode; create the env with render_mode='rgb_array'")
        return None
    if env._wp is None:
        raise RuntimeError(f"{name}.render() called before reset(); call reset() first")
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(4.8, 4.8), dpi=100)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_subplot(projection="3d")
    ax.scatter(*env._wp.T, marker="*", s=120, color="tab:orange", depthshade=False, label="waypoints")
    title = f"step {env._t}"
    if env._last is not None and bool(env._last[1].feasible):
        x, r = env._last
        for pts, fmt, style in proposal(x, r):
            ax.plot(*np.asarray(pts).T, fmt, **style)
        title += f"  fit {float(r.fit):.3g}"
    ax.legend(loc="upper left", fontsize=7)
    ax.tick_params(labelsize=6)
    ax.set_title(title, fontsize=8)
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()


def _posed(x: np.ndarray, frame: str) -> np.ndarray:
    """The decoded design as scored: the base frame has the identity pose."""
    if frame == "world":
        return x
    y = np.array(x, dtype=np.float64)
    y[..., 2], y[..., 6:] = 0.0, 0.0
    return y
