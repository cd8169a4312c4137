"""GoldbergPath-v0 and BricardPath-v0: BennettPath-v0 for any over-constrained family.

:class:`FamilyPathEnv` is path synthesis (BennettPath-v0's variants) scored by
:func:`ocon_env.family_path.fit`, its actions decoded by :class:`ocon_env.family_codec.PlacedCodec` (derived
from the family's ``shape_space``); :func:`random_problem` is its problem generator (also the family path
bench's). The paper's task for any family is :mod:`ocon_env.family_env`.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from . import family_path as FP
from . import path as P
from ._checks import finite_option_array
from .action_codec import check_action
from .env import LOG_EPS
from .family_codec import PlacedCodec
from .family_env import _LOG_FIT_MAX, _TWO_PI, OBS_BOUND, _check_common, _fresh, bricard_mechanism, drivable
from .mechanisms import get
from .path_env import render_path_frame
from .protocol import INFEASIBLE_FIT


class FamilyPathEnv(gym.Env):
    """
    ## Description

    Path synthesis of a linkage of any registered family (``mechanism``; default the Goldberg 5R,
    ``GoldbergPath-v0``), BennettPath-v0's task (DESIGN.md sections 8, 13) on another family. Each episode
    holds N waypoints that a point fixed on a moving link (frame ``link``, default the family's
    ``coupler_link``) must pass through, with no input angles given. The agent proposes a placed design:
    the shape, the point q in that frame and, in the world frame, the scale and the base pose; it is
    scored by :func:`ocon_env.family_path.fit` (nearest curve point per waypoint, RMS distance / rho).

    The observation is the waypoint set in its canonical frame (:func:`ocon_env.path.canonicalize`), in
    which the proposal is decoded; ``info["design_world"]`` maps it back. With ``frame="base"`` the
    waypoints are in the linkage's frame 0 (the family's units, Goldberg b = 1) and only shape and q are
    proposed.

    ## Action Space

    ``Box(-1, 1, (A,), float32)`` decoded by :class:`ocon_env.family_codec.PlacedCodec`: the shape's
    channels (Goldberg: 6, sin/cos of beta, alpha, gamma), q = 3 u (3), then in the world frame the scale
    s = exp(ln 1e-2 + (u + 1)/2 ln 1e4) (1), the rotation by Gram-Schmidt of two columns (6) and
    t = 4 s u (3): Goldberg A = 19 (world) or 9 (base).

    | Num        | Action (Goldberg)                              | Min | Max |
    |------------|------------------------------------------------|-----|-----|
    | 0 .. 5     | (sin, cos) of beta, alpha, gamma               | -1  | 1   |
    | 6 .. 8     | point q = 3 u, in frame ``link``               | -1  | 1   |
    | 9          | scale (canonical frame), log-uniform           | -1  | 1   |
    | 10 .. 15   | rotation, Gram-Schmidt of two columns          | -1  | 1   |
    | 16 .. 18   | translation t = 4 s u (canonical)              | -1  | 1   |

    ## Observation Space

    BennettPath-v0's: the waypoints (3N; canonical frame, bound sqrt(N); base frame, bound 10), for
    ``timing="timed"`` cos, sin of each prescribed input-angle offset (2N), and with ``horizon > 1`` the
    current proposal as an action (A), its residuals (3N, clipped to 10), feasible, log10(fit + 1e-9)
    clipped at 3, and steps left / H. Order: "free" and "timed" show the waypoints in a random order,
    "ordered" in their driving order from a random start and direction.

    ## Rewards

    ``-fit`` (``"neg_fit"``) or ``-log10(fit + 1e-9)`` (``"neg_log10"``) against the observed (noisy)
    waypoints; an infeasible shape scores :data:`ocon_env.protocol.INFEASIBLE_FIT` = 10 (finite,
    ``info["feasible"] = False``).

    ## Starting State

    A random problem drawn from ``self.np_random``: a shape of the family's sampler, q ~ N(midpoint of
    the link, 0.5^2 I) (a q whose curve is a circle to 1e-2 is redrawn: the degenerate case), scale
    log-uniform in [0.1, 10], a uniform rotation, t ~ N(0, s^2 I), N input angles uniform over the cycle
    (or an arc of span ~ U[lo, hi] degrees with ``arc``), noise ``noise_std`` x rho; or ``options``:
    ``{"waypoints": (N, 3)}`` (plus ``"delta"`` (N,) for timed). Malformed options raise ``ValueError``.

    ## Episode End

    One-shot: terminated after one step. Refinement: terminated when fit < ``tol``, truncated after
    ``horizon`` steps. ``info``: ``fit``, ``feasible``, ``x`` (the decoded flat design, canonical frame),
    ``design_world`` (the waypoints' frame), ``theta`` (N,), ``is_success``; ``true_x`` and
    ``true_x_canonical`` for generated problems; ``fit_clean`` with noise.

    ## Arguments

    ```python
    >>> import gymnasium as gym
    >>> import ocon_env
    >>> env = gym.make("GoldbergPath-v0")
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape
    (21,)
    >>> u = env.unwrapped.codec.encode(info["true_x_canonical"], dtype="float64")
    >>> obs, reward, terminated, truncated, info = env.step(u)
    >>> bool(info["fit"] < 1e-9)
    True

    ```

    * ``mechanism`` (default "goldberg5r"), ``link`` (the frame carrying q; default the coupler link).
    * ``n_waypoints``: N >= 3 (default 7: 13 + N unknowns against 3N equations for Goldberg, world + free).
    * ``timing``, ``frame``, ``noise_std``, ``horizon``, ``arc``, ``reward``, ``tol``, ``render_mode``:
      as BennettPath-v0.

    ## Version History

    * v0: initial version.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(
        self,
        mechanism="goldberg5r",
        n_waypoints: int = 7,
        timing: str = "free",
        frame: str = "world",
        noise_std: float = 0.0,
        horizon: int = 1,
        arc=None,
        reward: str = "neg_fit",
        tol: float = 1e-3,
        link: int | None = None,
        render_mode: str | None = None,
    ):
        if isinstance(n_waypoints, bool) or not isinstance(n_waypoints, (int, np.integer)) or n_waypoints < 3:
            raise ValueError(f"n_waypoints must be an integer >= 3, got {n_waypoints!r}")
        if timing not in P.TIMINGS:
            raise ValueError(f"timing must be one of {P.TIMINGS}, got {timing!r}")
        _check_common(horizon, reward, noise_std, 0.0, tol, render_mode, self.metadata)
        self.mechanism = get(mechanism)
        self.codec = PlacedCodec(self.mechanism, frame)  # checks frame
        m = self.mechanism
        if link is not None and (
            isinstance(link, bool) or not isinstance(link, (int, np.integer)) or not 1 <= link < m.n_joints
        ):
            raise ValueError(f"link must be a moving link's frame, an integer in [1, {m.n_joints - 1}], got {link!r}")
        if arc is True:
            arc = (90.0, 360.0)
        elif arc is False:
            arc = None
        if arc is not None:
            arc = tuple(float(a) for a in arc)
            if len(arc) != 2 or not 0.0 < arc[0] <= arc[1] <= 360.0:
                raise ValueError(f"arc must be None, True or (lo, hi) degrees with 0 < lo <= hi <= 360, got {arc!r}")
        self.link = m.coupler_link if link is None else int(link)
        self.n_waypoints, self.timing, self.frame, self.arc = int(n_waypoints), timing, frame, arc
        self.noise_std, self.horizon, self.tol = float(noise_std), int(horizon), float(tol)
        self.render_mode = render_mode
        self._log_reward = reward == "neg_log10"
        n, a = self.n_waypoints, self.codec.size
        self.action_space = spaces.Box(-1.0, 1.0, shape=(a,), dtype=np.float32)
        bound = OBS_BOUND if frame == "base" else math.sqrt(n)
        low, high = [np.full(3 * n, -bound)], [np.full(3 * n, bound)]
        if timing == "timed":
            low.append(np.full(2 * n, -1.0))
            high.append(np.full(2 * n, 1.0))
        self._n_target = sum(len(v) for v in low)
        if self.horizon > 1:
            low += [np.full(a, -1.0), np.full(3 * n, -OBS_BOUND), [0.0, math.log10(LOG_EPS), 0.0]]
            high += [np.full(a, 1.0), np.full(3 * n, OBS_BOUND), [1.0, _LOG_FIT_MAX, 1.0]]
        self.observation_space = spaces.Box(
            np.concatenate(low).astype(np.float32), np.concatenate(high).astype(np.float32), dtype=np.float32
        )
        self._active = False
        self._wp = None
        self._last = None

    def step(self, action):
        if not self._active:
            raise RuntimeError("FamilyPathEnv.step() called before reset() or after the episode ended; call reset()")
        x = self.codec.decode(check_action(action, self.codec.size))
        r = self._score(x, self._wp)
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
        self._active = False
        self._install(self._draw(options or {}))
        self._t = 0
        self._last = None
        info = _fresh(self._info0)
        if self.horizon > 1:  # the first proposal: the box centre, scored
            x = self.codec.decode(np.zeros(self.codec.size))
            r = self._score(x, self._wp)
            self._last = (x, r)
            info = self._get_info(x, r, bool(r.fit < self.tol))
        self._active = True
        return self._get_obs(), info

    def _get_obs(self) -> np.ndarray:
        obs = self._obs0.copy()
        if self.horizon > 1 and self._last is not None:
            x, r = self._last
            fit = float(r.fit)
            res = r.residuals.ravel() / (self._rho if self.frame == "base" else 1.0)
            extra = np.concatenate(
                [
                    self.codec.encode(x, dtype=np.float64),
                    np.clip(res, -OBS_BOUND, OBS_BOUND),
                    [
                        float(r.feasible),
                        min(math.log10(fit + LOG_EPS), _LOG_FIT_MAX),
                        (self.horizon - self._t) / self.horizon,
                    ],
                ]
            )
            obs[self._n_target : self._n_target + len(extra)] = extra
        return obs

    def _get_info(self, x: np.ndarray, r, success: bool) -> dict:
        info = _fresh(self._info0)
        world = None
        if bool(r.feasible):
            world = x if self._canon is None else FP.to_world(self.mechanism, self._canon, x)
        info.update(
            fit=float(r.fit),
            feasible=bool(r.feasible),
            x=x,
            design_world=world,
            theta=np.asarray(r.theta, dtype=np.float64),
            is_success=bool(success),
        )
        if self._clean is not None:
            info["fit_clean"] = float(self._score(x, self._clean).fit)
        return info

    def render(self):
        def proposal(x, r):
            curve = FP.trace(self.mechanism, x, np.linspace(0.0, _TWO_PI, 181), link=self.link)
            return [(curve, "-", dict(color="tab:red", lw=1.2, label="proposal"))]

        return render_path_frame(self, "FamilyPathEnv", proposal)

    def close(self):
        self._active = False

    # -- episodes ----------------------------------------------------------------------------------

    def _score(self, x, waypoints):
        if not drivable(self.mechanism, x[: self.mechanism.shape_space.size]):  # FP.fit would trace NaN angles
            n = len(waypoints)
            return P.PathFit(
                fit=np.float64(INFEASIBLE_FIT), feasible=np.bool_(False), theta=np.zeros(n), residuals=np.zeros((n, 3)),
                rho=np.float64(P.waypoint_radius(waypoints)), phase=np.float64(0.0) if self.timing == "timed" else None,
            )  # fmt: skip
        return FP.fit(self.mechanism, x, waypoints, self.timing, self.frame, delta=self._delta, link=self.link)

    def _draw(self, options: dict) -> dict:
        if not isinstance(options, dict):
            raise ValueError(f"options must be a dict, got {type(options).__name__}")
        unknown = sorted(set(options) - {"waypoints", "delta"})
        if unknown:
            raise ValueError(f"unknown reset option(s) {unknown}; valid keys are ['waypoints', 'delta']")
        n = self.n_waypoints
        if "waypoints" not in options:
            if "delta" in options:
                raise ValueError("the 'delta' option goes with 'waypoints'")
            return random_problem(
                self.mechanism, self.np_random, n, link=self.link, arc=self.arc, noise_std=self.noise_std,
                frame=self.frame,
            )  # fmt: skip
        wp = finite_option_array("waypoints", options["waypoints"])
        if wp.shape != (n, 3):
            raise ValueError(f"waypoints must have shape ({n}, 3) (n_waypoints={n}), got {wp.shape}")
        if not float(P.waypoint_radius(wp)) > 0.0:
            raise ValueError("waypoints must not all coincide")
        if self.frame == "base" and np.abs(wp).max() > OBS_BOUND:
            raise ValueError(f"base-frame waypoints must lie within {OBS_BOUND} (the family's units)")
        theta = None
        if self.timing == "timed":
            if "delta" not in options:
                raise ValueError("timing='timed' needs the 'delta' option (N prescribed input-angle offsets)")
            theta = finite_option_array("delta", options["delta"])
            if theta.shape != (n,):
                raise ValueError(f"delta must have shape ({n},), got {theta.shape}")
        elif "delta" in options:
            raise ValueError("the 'delta' option needs timing='timed'")
        return dict(wp=wp, clean=None, theta=theta, x=None)

    def _install(self, prob: dict) -> None:
        n, rng = self.n_waypoints, self.np_random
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
            self._canon = P.canonicalize(wp)
            self._wp = self._canon.points
            self._clean = None if clean is None else self._canon.points_to_canonical(clean)
            self._rho = 1.0
        else:
            self._canon = None
            self._wp, self._clean = wp, clean
            self._rho = float(P.waypoint_radius(wp))
        space = self.observation_space
        obs = np.zeros(space.shape, dtype=np.float32)
        obs[: 3 * n] = self._wp.ravel()
        if self.timing == "timed":
            obs[3 * n : 5 * n] = np.concatenate([np.cos(self._delta), np.sin(self._delta)])
        self._obs0 = np.clip(obs, space.low, space.high, out=obs)
        info = {}
        if prob["x"] is not None:
            info["true_x"] = prob["x"]
            info["true_x_canonical"] = (
                prob["x"] if self._canon is None else FP.to_canonical(self.mechanism, self._canon, prob["x"])
            )
        self._info0 = info


class BricardPathEnv(FamilyPathEnv):
    """``BricardPath-v0``: :class:`FamilyPathEnv` on ``bricard-line`` or ``bricard-plane`` (``kind``), as
    :class:`BricardEnv`."""

    def __init__(self, kind: str = "line", **kwargs):
        super().__init__(mechanism=bricard_mechanism(kind, kwargs), **kwargs)


def random_problem(mechanism, rng, n_waypoints: int, *, link=None, arc=None, noise_std=0.0, frame="world") -> dict:
    """One path problem of :class:`FamilyPathEnv`'s distribution (its Starting State), from ``rng``.

    Returns:
        dict: ``wp`` (N, 3) waypoints (noisy), ``clean`` (N, 3) or None without noise, ``theta`` (N,) input
        angles (sorted), ``x`` the true flat design (``frame="base"``: identity pose, scale 1).
    """
    m = get(mechanism)
    link = m.coupler_link if link is None else int(link)
    grid = _TWO_PI * np.arange(64) / 64
    while True:
        shape = m.sample(rng, 1)[0]
        mid = np.array([-0.5 * float(m.dh(shape)[link - 1, 0]), 0.0, 0.0])  # link j ends at (-a_j, 0, 0) in frame j
        q = mid + rng.normal(0.0, 0.5, 3)
        curve = m.trace(shape, grid, point=q, link=link)
        if not _near_circle(curve):
            break
    if frame == "world":
        log_s = float(rng.uniform(math.log(0.1), math.log(10.0)))
        quat = rng.normal(size=4)
        rotvec = P.quaternion_rotation_vector(quat / np.linalg.norm(quat))
        t = rng.normal(0.0, math.exp(log_s), 3)
    else:
        log_s, rotvec, t = 0.0, np.zeros(3), np.zeros(3)
    x = np.concatenate([shape, [log_s], q, rotvec, t])
    if arc is None:
        theta = np.sort(rng.uniform(0.0, _TWO_PI, n_waypoints))
    else:
        span = math.radians(float(rng.uniform(*arc)))
        theta = np.sort(np.mod(rng.uniform(0.0, _TWO_PI) + rng.uniform(0.0, span, n_waypoints), _TWO_PI))
    clean = FP.trace(m, x, theta, link=link)
    rho = float(P.waypoint_radius(clean))
    wp = clean + rng.normal(0.0, noise_std * rho, clean.shape) if noise_std > 0.0 else clean
    return dict(wp=wp, clean=clean if noise_std > 0.0 else None, theta=theta, x=x)


def _near_circle(curve: np.ndarray, tol: float = 1e-2) -> bool:
    """The sampled closed curve (G, 3) lies within ``tol`` (RMS, relative to its radius) of a circle: planar
    (smallest principal spread) and of constant radius in its plane (the degenerate case)."""
    c = curve - curve.mean(axis=0)
    radius = math.sqrt(float(np.mean(np.sum(c * c, -1))))
    if radius == 0.0:
        return True
    _, sv, vt = np.linalg.svd(c, full_matrices=False)
    planar = sv[-1] / math.sqrt(len(c)) / radius
    r_in = np.linalg.norm(c @ vt[:2].T, axis=-1)
    return planar < tol and float(np.std(r_in)) / radius < tol
