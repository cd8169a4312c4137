"""BennettMotion-v0: motion synthesis as a one-shot environment (DESIGN.md section 12, issue 22).

The agent sees N poses of a rigid body and proposes a placed linkage with the body frame fixed on one of
its links; it is scored by the motion task's pose error (:func:`ocon_env.pose_error.pose_error`), each
pose's input angle chosen by the environment (the proposal's best angle per pose, as the path tasks pick
each waypoint's nearest curve point).
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from . import path as P
from .action_codec import check_action
from .env import LOG_EPS
from .family_codec import PlacedCodec
from .family_env import _check_common, _fresh
from .mechanisms import get
from .path_env import _gram_schmidt
from .placed import PlacedLinkage
from .pose_error import pose_error
from .protocol import INFEASIBLE_FIT

ANGLE_GRID = 256  # dense start of each pose's input angle: 1.4 deg apart, inside the Gauss-Newton basin
ANGLE_STEPS = 8  # Gauss-Newton steps on each pose's input angle from there (3-4 reach round-off)
_FD_STEP = 1e-6  # central difference of the pose residual in theta: truncation ~h^2 = 1e-12, round-off ~eps/h
_TWO_PI = 2.0 * math.pi
_OPTION_KEYS = ("poses",)
_SOLVED = 1e-9  # agents.result.SUCCESS_FIT: an in-box generating design decodes to ~1e-14 (float64 round trip)
_REDRAWS = 100  # generated problems whose generating action leaves the box are redrawn (a few percent)


class BennettMotionEnv(gym.Env):
    """
    ## Description

    Motion synthesis of a Bennett linkage (or another family, ``mechanism``): each episode holds N poses
    (4 x 4) of a rigid body that one moving link (frame ``link``, default the family's coupler link) must
    carry it through, input angles unknown. The agent proposes a placed design and the body frame on that
    link; it is scored by the pose error (rms position error / the poses' rms radius + rms rotation angle),
    each pose at the input angle that fits it best (dense grid, then Gauss-Newton).

    The poses are observed in their normalized frame: positions relative to their centroid over their rms
    radius L; rotations as their first two columns (6-d). The proposal is decoded in that frame;
    ``info["design_world"]`` (a :class:`~ocon_env.placed.PlacedLinkage`) and ``info["frame_world"]`` map it
    back to the poses' own frame and units.

    ## Action Space

    ``Box(-1, 1, (A,), float32)``: :class:`ocon_env.family_codec.PlacedCodec`'s channels (the shape's,
    the point q = 3 u in frame ``link``, the scale, the base rotation, the base translation; q is the
    body frame's origin in normalized units), then the body frame's rotation in frame ``link``, Gram-Schmidt
    of two columns (6). Bennett: A = 3 + 3 + 1 + 6 + 3 + 6 = 22.

    ## Observation Space

    ``Box(float32, (9N,))``: per pose, its normalized position (3, bound sqrt(N)) and its rotation's first
    two columns (6, in [-1, 1]).

    ## Rewards

    ``-fit`` (``"neg_fit"``) or ``-log10(fit + 1e-9)`` (``"neg_log10"``); an infeasible shape scores
    :data:`ocon_env.protocol.INFEASIBLE_FIT` = 10 (finite, ``info["feasible"] = False``).

    ## Starting State

    A random problem from ``self.np_random``: a shape of the family's sampler, scale log-uniform in
    [0.5, 5], a uniform base rotation, base origin N(0, 3^2 I), the body's origin q ~ N(0, I) in frame
    ``link`` (normalized units) and a uniform body rotation, N input angles uniform over the cycle; poses
    perturbed by ``noise_std`` (position N(0, (noise L)^2) per axis, rotation vector N(0, noise^2) per
    axis). A problem whose generating design lies outside the action box is redrawn, so every generated
    problem has an action that solves it. Or ``options={"poses": (N, 4, 4)}``. Malformed options raise
    ``ValueError``.

    ## Episode End

    One-shot: terminated after one step. ``info``: ``fit``, ``feasible``, ``x`` (the decoded flat design
    ``[shape, log s, q, base rotation vector, t, body rotation vector]``, normalized frame), ``theta`` (N,),
    ``is_success`` (fit < ``tol``), ``design_world``, ``frame_world``; generated problems: ``true_x``
    (normalized frame) and, with noise, ``fit_clean`` (against the poses before noise).

    ## Arguments

    ```python
    >>> import gymnasium as gym
    >>> import ocon_env
    >>> env = gym.make("BennettMotion-v0")
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape
    (36,)
    >>> u = env.unwrapped.encode(info["true_x"], dtype="float64")
    >>> obs, reward, terminated, truncated, info = env.step(u)
    >>> bool(info["fit"] < 1e-9)
    True

    ```

    * ``mechanism`` (default "bennett"), ``link`` (the frame carrying the body; default the coupler link).
    * ``n_poses``: N >= 3 (default 4).
    * ``noise_std`` (default 0), ``reward`` ("neg_fit"), ``tol`` (1e-3: ``is_success``).

    ## Version History

    * v0: initial version (one-shot only).
    """

    metadata = {"render_modes": [], "render_fps": 4}

    def __init__(self, mechanism="bennett", n_poses: int = 4, noise_std: float = 0.0, reward: str = "neg_fit",
                 tol: float = 1e-3, link: int | None = None, render_mode: str | None = None):  # fmt: skip
        if isinstance(n_poses, bool) or not isinstance(n_poses, (int, np.integer)) or n_poses < 3:
            raise ValueError(f"n_poses must be an integer >= 3, got {n_poses!r}")
        _check_common(1, reward, noise_std, 0.0, tol, render_mode, self.metadata)
        self.mechanism = m = get(mechanism)
        if link is not None and (
            isinstance(link, bool) or not isinstance(link, (int, np.integer)) or not 1 <= link < m.n_joints
        ):
            raise ValueError(f"link must be a moving link's frame, an integer in [1, {m.n_joints - 1}], got {link!r}")
        self.link = m.coupler_link if link is None else int(link)
        self.codec = PlacedCodec(m, "world")
        self.n_poses, self.noise_std, self.tol = int(n_poses), float(noise_std), float(tol)
        self.render_mode = render_mode
        self._log_reward = reward == "neg_log10"
        n = self.n_poses
        self.action_space = spaces.Box(-1.0, 1.0, shape=(self.codec.size + 6,), dtype=np.float32)
        bound = np.tile(np.r_[np.full(3, math.sqrt(n)), np.ones(6)], n)
        self.observation_space = spaces.Box(-bound.astype(np.float32), bound.astype(np.float32), dtype=np.float32)
        self._active = False

    # -- the codec: PlacedCodec's channels + the body rotation ---------------------------------------

    @property
    def design_size(self) -> int:
        """Flat design length: PlacedCodec's k + 10, then the body rotation vector (3)."""
        return self.codec.design_size + 3

    def decode(self, action) -> np.ndarray:
        """Action(s) (..., A) -> flat designs (..., k + 13) (class docstring)."""
        u = np.asarray(action, dtype=np.float64)
        a = self.codec.size
        body = P.rotation_vector(_gram_schmidt(u[..., a : a + 3], u[..., a + 3 : a + 6]))
        return np.concatenate([self.codec.decode(u[..., :a]), body], -1)

    def encode(self, x, dtype=np.float32) -> np.ndarray:
        """Flat designs (..., k + 13) -> actions (..., A), the inverse of :meth:`decode` inside the box."""
        x = np.asarray(x, dtype=np.float64)
        if x.shape[-1:] != (self.design_size,) or not np.all(np.isfinite(x)):
            raise ValueError(f"encode needs finite designs of shape (..., {self.design_size}), got {x.shape}")
        r = P.rotation_matrix(x[..., -3:])
        u = np.concatenate([self.codec.encode(x[..., :-3], dtype=np.float64), r[..., :, 0], r[..., :, 1]], -1)
        return u.astype(dtype)

    # -- gymnasium -----------------------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._active = False
        options = options or {}
        unknown = sorted(set(options) - set(_OPTION_KEYS))
        if unknown:
            raise ValueError(f"unknown reset options {unknown}; valid: {list(_OPTION_KEYS)}")
        info = {}
        if "poses" in options:
            poses, clean, true = _as_poses(options["poses"], self.n_poses), None, None
        else:
            poses, clean, true = self._draw()
        self._centre = poses[:, :3, 3].mean(0)
        self._L = float(np.sqrt(((poses[:, :3, 3] - self._centre) ** 2).sum(1).mean()))
        if not self._L > 1e-12 * max(1.0, float(np.abs(poses[:, :3, 3]).max())):
            raise ValueError("options['poses']: the positions all coincide (no length scale)")
        self._poses, self._clean = self._normalized(poses), None if clean is None else self._normalized(clean)
        if true is not None:
            info["true_x"] = true
        self._info0 = info
        obs = np.concatenate(
            [self._poses[:, :3, 3], self._poses[:, :3, 0], self._poses[:, :3, 1]], 1
        )  # (N, 9): position, first two columns
        self._obs = np.clip(obs, self.observation_space.low.reshape(-1, 9), self.observation_space.high.reshape(-1, 9))
        self._obs = self._obs.ravel().astype(np.float32)
        self._active = True
        return self._obs.copy(), _fresh(info)

    def step(self, action):
        if not self._active:
            raise RuntimeError("BennettMotionEnv.step() called before reset() or after the episode ended; call reset()")
        x = self.decode(check_action(action, self.action_space.shape[0]))
        fit, theta, placed, frame = self.score(x, self._poses)
        self._active = False
        info = _fresh(self._info0)
        info.update(fit=fit, feasible=placed is not None, x=x, theta=theta, is_success=bool(fit < self.tol))
        if placed is not None:
            info["design_world"], info["frame_world"] = self._to_world(placed, frame)
            if self._clean is not None:
                info["fit_clean"] = self.score(x, self._clean)[0]
        reward = -math.log10(fit + LOG_EPS) if self._log_reward else -fit
        return self._obs.copy(), float(reward), True, False, info

    # -- scoring -------------------------------------------------------------------------------------

    def placed(self, x) -> tuple[PlacedLinkage, np.ndarray] | None:
        """The flat design as (PlacedLinkage with its point at the body origin, body frame 4 x 4) in the
        normalized frame, or None where the shape is not a feasible linkage of the family."""
        x = np.asarray(x, dtype=np.float64)
        k = self.codec.shape.shape_size
        if not bool(self.mechanism.feasible(x[:k])):
            return None
        s, q = math.exp(x[k]), x[k + 1 : k + 4]
        placed = PlacedLinkage(self.mechanism.name, x[:k], s, q, P.rotation_matrix(x[k + 4 : k + 7]), x[k + 7 : k + 10],
                               self.link)  # fmt: skip
        frame = np.eye(4)
        frame[:3, :3], frame[:3, 3] = P.rotation_matrix(x[-3:]), s * q
        return placed, frame

    def score(self, x, poses) -> tuple[float, np.ndarray, PlacedLinkage | None, np.ndarray | None]:
        """(pose error, each pose's input angle (N,), placed, frame) of flat design ``x`` on normalized
        ``poses``; an infeasible shape: (INFEASIBLE_FIT, zero angles, None, None) (finite: infos compare)."""
        got = self.placed(x)
        if got is None:
            return INFEASIBLE_FIT, np.zeros(len(poses)), None, None
        placed, frame = got
        theta = best_inputs(placed, frame, poses)
        body = placed.link_frames(theta)[:, placed.link] @ frame
        fit = pose_error(poses, body)
        if not math.isfinite(fit):
            return INFEASIBLE_FIT, np.zeros(len(poses)), None, None
        return float(fit), theta, placed, frame

    # -- problems ------------------------------------------------------------------------------------

    def _normalized(self, poses: np.ndarray) -> np.ndarray:
        out = poses.copy()
        out[:, :3, 3] = (poses[:, :3, 3] - self._centre) / self._L
        return out

    def _to_world(self, placed: PlacedLinkage, frame: np.ndarray):
        """A normalized-frame design and body frame in the poses' own frame and units."""
        world = PlacedLinkage(placed.mechanism, placed.shape, placed.scale * self._L, placed.point, placed.rotation,
                              placed.translation * self._L + self._centre, placed.link)  # fmt: skip
        f = frame.copy()
        f[:3, 3] *= self._L
        return world, f

    def _draw(self):
        """(noisy poses, clean poses, true flat design in the normalized frame) of a random problem."""
        rng, m, n = self.np_random, self.mechanism, self.n_poses
        for _ in range(_REDRAWS):
            shape = m.sample(rng, 1)[0]
            s = float(np.exp(rng.uniform(math.log(0.5), math.log(5.0))))
            rot, t = _random_rotation(rng), rng.normal(0.0, 3.0, 3)
            q, body = rng.normal(0.0, 1.0, 3), _random_rotation(rng)
            placed = PlacedLinkage(m.name, shape, s, q, rot, t, self.link)
            frame = np.eye(4)
            frame[:3, :3], frame[:3, 3] = body, s * q
            clean = placed.link_frames(rng.uniform(0.0, _TWO_PI, n))[:, self.link] @ frame
            poses = clean.copy()
            if self.noise_std > 0.0:
                rms = float(np.sqrt(((clean[:, :3, 3] - clean[:, :3, 3].mean(0)) ** 2).sum(1).mean()))
                poses[:, :3, 3] += rng.normal(0.0, self.noise_std * rms, (n, 3))
                poses[:, :3, :3] = poses[:, :3, :3] @ P.rotation_matrix(rng.normal(0.0, self.noise_std, (n, 3)))
            # the normalized frame is the observed (noisy) poses': the truth is expressed in it
            centre = poses[:, :3, 3].mean(0)
            L = float(np.sqrt(((poses[:, :3, 3] - centre) ** 2).sum(1).mean()))
            true = np.concatenate([shape, [math.log(s / L)], q, P.rotation_vector(rot), (t - centre) / L,
                                   P.rotation_vector(body)])  # fmt: skip
            normalized = clean.copy()
            normalized[:, :3, 3] = (clean[:, :3, 3] - centre) / L
            # encode clips into the box: where the generating design lies outside, its decode misses the poses
            if self.score(self.decode(self.encode(true, dtype=np.float64)), normalized)[0] <= _SOLVED:
                break
        else:  # pragma: no cover - a few percent are redrawn; 100 in a row means a broken sampler
            raise RuntimeError(f"no problem inside the action box in {_REDRAWS} draws")
        return poses, clean, true


def best_inputs(placed: PlacedLinkage, frame: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """(N,) each pose's input angle that fits it best: the grid's best, then Gauss-Newton on the 6-vector
    (position error / L, sin-vector of the rotation error), L the poses' rms radius."""
    p = poses[:, :3, 3]
    L = max(float(np.sqrt(((p - p.mean(0)) ** 2).sum(1).mean())), 1e-300)
    grid = np.linspace(0.0, _TWO_PI, ANGLE_GRID, endpoint=False)
    body = placed.link_frames(grid)[:, placed.link] @ frame  # (G, 4, 4)
    r = _residual(poses[:, None], body[None], L)  # (N, G, 6)
    theta = grid[np.argmin((r * r).sum(-1), axis=1)]
    for _ in range(ANGLE_STEPS):
        f = placed.link_frames(np.stack([theta, theta + _FD_STEP, theta - _FD_STEP]))[..., placed.link, :, :] @ frame
        r0 = _residual(poses, f[0], L)
        j = (_residual(poses, f[1], L) - _residual(poses, f[2], L)) / (2.0 * _FD_STEP)
        theta = theta - (j * r0).sum(-1) / np.maximum((j * j).sum(-1), 1e-300)
    return np.mod(theta, _TWO_PI)


def _residual(target: np.ndarray, got: np.ndarray, L: float) -> np.ndarray:
    rel = np.swapaxes(target[..., :3, :3], -1, -2) @ got[..., :3, :3]
    vee = 0.5 * np.stack([rel[..., 2, 1] - rel[..., 1, 2], rel[..., 0, 2] - rel[..., 2, 0],
                          rel[..., 1, 0] - rel[..., 0, 1]], -1)  # fmt: skip
    return np.concatenate([(got[..., :3, 3] - target[..., :3, 3]) / L, vee], -1)


def _random_rotation(rng) -> np.ndarray:
    q = rng.normal(size=4)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])  # fmt: skip


def _as_poses(value, n: int) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError("options['poses'] must be a numeric (N, 4, 4) array") from None
    if a.shape != (n, 4, 4) or not np.all(np.isfinite(a)):
        raise ValueError(f"options['poses'] must be finite with shape ({n}, 4, 4), got {a.shape}")
    r = a[:, :3, :3]
    if (
        np.abs(np.swapaxes(r, 1, 2) @ r - np.eye(3)).max() > 1e-9  # agents.motion_poses.RIGID_TOL
        or np.abs(np.linalg.det(r) - 1.0).max() > 1e-9
        or np.abs(a[:, 3] - (0.0, 0.0, 0.0, 1.0)).max() > 1e-9
    ):
        raise ValueError("options['poses'] must be rigid poses [[R, p], [0, 0, 0, 1]], R a proper rotation")
    return a


__all__ = ["BennettMotionEnv", "best_inputs"]
