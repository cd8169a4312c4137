"""Shipped Stable-Baselines3 policies for Bennett-v0, run as synthesis methods.

Public functions (all in the dataset's normalized frame, a12n = a12 / a23 / c99):

* ``run_policy(kind, waypoints (B, N, 7), c99, *, deterministic=True, mode="one-shot")
  -> (a12n (B,), alpha12 (B,))``: one forward pass of the shipped one-shot policy ``kind`` ("sac" or
  "ppo") on a batch of waypoint problems; the actions are decoded by ``ocon_env.env.decode_action``
  exactly as ``Bennett-v0`` decodes them. ``mode="refine"`` runs the refinement policy instead
  (H proposals per problem inside the env, the best one returned).
* ``propose(algo, problem, *, rng=None, budget=None, deterministic=True, mode="one-shot")
  -> (a12n, alpha12, info)``: the same for an ``agents.problem.Problem`` (the registry's entry point
  for the methods ``sb3_sac``, ``sb3_ppo`` and ``sb3_sac+lm``); ``info`` holds ``nfev`` (FK evaluations
  the policy itself used: 0 one-shot), ``nit`` (proposals: 1 one-shot) and ``policy`` (the zip file).
* ``load_policy(kind, mode="one-shot")``: the SB3 model (cached per process); it has SB3's
  ``predict(obs, state, episode_start, deterministic)``, so ``evaluate_policy`` scores it in
  ``gym.make("Bennett-v0", **policy_env_kwargs(kind))``.
* ``policy_env_kwargs(kind, mode)``, ``policy_meta(kind, mode)``: the env keywords the policy was
  trained for and its training record (budget, evaluation), read from the JSON next to the zip.
* ``available(kind, mode)``: whether that policy file is shipped.
* ``evaluate_split(kind, split="test", ...)``: batched quality on a dataset split (fit quantiles,
  fractions under 1e-3 / 1e-6, parameter errors), the figures in the training record.

Other families (``mechanism``, e.g. "goldberg5r"; ``Goldberg-v0``): ``policy_path``, ``available``,
``policy_meta``, ``load_policy`` take ``mechanism=`` (files ``<algo>-<mechanism>-<mode>.zip``);
``run_family_policy(kind, mechanism, waypoints, c99) -> x (B, k)`` decodes the one-shot action with the
family's :class:`ocon_env.family_codec.ShapeCodec` as the env does; ``evaluate_model`` scores a family's
model with :class:`ocon_env.protocol.Protocol` when its env keywords name a mechanism. Shipped for the
Goldberg 5R: ``ppo-goldberg5r-one-shot`` and ``sac-goldberg5r-one-shot`` (570 s of training each, one
thread): on the 1,461 test problems median fit 0.028 (PPO) and 0.022 (SAC), none below 1e-3, about 1 ms
a call; a coarse proposal, not a solution (the Bennett ones reach a median 9e-4 in 720 s).

Policies live in ``agents/policies/<algo>-<mode>.zip`` (written by ``agents.train_sb3``). Their
networks standardize the raw observation inside the policy (:class:`StandardizeExtractor`), so a
shipped zip acts on plain ``Bennett-v0`` observations with no wrapper or statistics file.
"""

from __future__ import annotations

import functools
import json
import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

from .local import solve_lm, solve_lm_batch
from .problem import make_problem

POLICY_DIR = Path(__file__).resolve().parent / "policies"
"""Where the shipped policies (``<algo>-<mode>.zip`` and ``.json``) live."""
KINDS = ("sac", "ppo")
MODES = ("one-shot", "refine")
_SYMLOG_SCALE = 1e-3  # asinh(x / 1e-3): the data's small coordinates (~1e-3..1) spread on a log scale


class StandardizeExtractor(BaseFeaturesExtractor):
    """Fixed per-channel standardization, plus the same for asinh(x / 1e-3) of the target block.

    ``mean``/``std`` (and ``log_mean``/``log_std``) are the training split's statistics, given as
    lists so they are saved inside the policy zip. Constant channels (std 0) pass through as zeros.
    The asinh copy gives the MLP a log-scale view of the waypoints, whose a12n spans 3 decades.
    Output: (B, 2 D) for a (B, D) observation (only the first ``n_log`` channels get the log copy).
    """

    def __init__(self, observation_space: gym.spaces.Box, mean, std, log_mean, log_std):
        n_log = len(log_mean)
        super().__init__(observation_space, features_dim=int(observation_space.shape[0]) + n_log)
        self.n_log = n_log
        self.register_buffer("mean", torch.as_tensor(mean, dtype=torch.float32))
        self.register_buffer("inv_std", 1.0 / torch.as_tensor(std, dtype=torch.float32))
        self.register_buffer("log_mean", torch.as_tensor(log_mean, dtype=torch.float32))
        self.register_buffer("log_inv_std", 1.0 / torch.as_tensor(log_std, dtype=torch.float32))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:  # obs (B, D)
        z = (obs - self.mean) * self.inv_std
        lg = (torch.asinh(obs[:, : self.n_log] / _SYMLOG_SCALE) - self.log_mean) * self.log_inv_std
        return torch.cat([z, lg], dim=1)  # (B, D + n_log)


def extractor_kwargs(obs: np.ndarray, n_log: int) -> dict:
    """``features_extractor_kwargs`` of :class:`StandardizeExtractor` from sample observations (M, D)."""
    obs = np.asarray(obs, dtype=np.float64)

    def stats(x):
        s = x.std(axis=0)
        return x.mean(axis=0).tolist(), np.where(s > 1e-9, s, 1.0).tolist()

    mean, std = stats(obs)
    log_mean, log_std = stats(np.arcsinh(obs[:, :n_log] / _SYMLOG_SCALE))
    return dict(mean=mean, std=std, log_mean=log_mean, log_std=log_std)


def _check(kind: str, mode: str) -> None:
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")


def policy_path(kind: str, mode: str = "one-shot", mechanism: str = "bennett") -> Path:
    """``agents/policies/<kind>-<mode>.zip`` (Bennett) or ``<kind>-<mechanism>-<mode>.zip``."""
    _check(kind, mode)
    if not isinstance(mechanism, str) or not mechanism:
        raise ValueError(f"mechanism must be a family name, got {mechanism!r}")
    if mechanism == "bennett":
        return POLICY_DIR / f"{kind}-{mode}.zip"
    return POLICY_DIR / f"{kind}-{mechanism}-{mode}.zip"


def available(kind: str, mode: str = "one-shot", mechanism: str = "bennett") -> bool:
    """Whether the policy zip and its JSON record are shipped."""
    p = policy_path(kind, mode, mechanism)
    return p.is_file() and p.with_suffix(".json").is_file()


@functools.lru_cache(maxsize=8)
def policy_meta(kind: str, mode: str = "one-shot", mechanism: str = "bennett") -> dict:
    """The training record written next to the zip (config, budget, env kwargs, evaluation)."""
    path = policy_path(kind, mode, mechanism).with_suffix(".json")
    if not path.is_file():
        raise FileNotFoundError(f"no SB3 policy record at {path}; train one with `python -m agents.train_sb3`")
    return json.loads(path.read_text())


def policy_env_kwargs(kind: str, mode: str = "one-shot", mechanism: str = "bennett") -> dict:
    """The ``gym.make("Bennett-v0", **kwargs)`` keywords the policy was trained with (another family:
    ``Goldberg-v0``'s, ``mechanism`` among them)."""
    return dict(policy_meta(kind, mode, mechanism)["env_kwargs"])


@functools.lru_cache(maxsize=8)
def load_policy(kind: str, mode: str = "one-shot", mechanism: str = "bennett"):
    """The shipped SB3 model (``SAC`` or ``PPO``) on the CPU, loaded once per process.

    Raises:
        FileNotFoundError: the policy is not shipped.
    """
    path = policy_path(kind, mode, mechanism)
    if not path.is_file():
        raise FileNotFoundError(f"no SB3 policy at {path}; train one with `python -m agents.train_sb3`")
    from stable_baselines3 import PPO, SAC

    cls = SAC if kind == "sac" else PPO
    # the schedules are only needed to continue training; constants keep loading version-proof
    custom = {"learning_rate": 0.0, "lr_schedule": lambda _: 0.0, "clip_range": lambda _: 0.0}
    return cls.load(path, device="cpu", custom_objects=custom)


def _policy_c99(kind: str, mode: str) -> float | None:
    try:
        return policy_meta(kind, mode).get("c99")
    except FileNotFoundError:
        return None


def _validated(kind: str, waypoints, c99: float, mode: str) -> np.ndarray:
    _check(kind, mode)
    w = np.asarray(waypoints, dtype=np.float64)
    if w.ndim == 2:
        w = w[None]
    if w.ndim != 3 or w.shape[-1] != 7 or w.shape[1] < 2:
        raise ValueError(
            f"SB3 policies need waypoint features of shape (B, N, 7) (positions, velocities, speed ratios), got {w.shape}"
        )
    if not np.all(np.isfinite(w)):
        raise ValueError("SB3 policies: waypoints must be finite")
    trained = _policy_c99(kind, mode)
    if trained is not None and not math.isclose(float(c99), trained, rel_tol=1e-9):
        raise ValueError(
            f"the shipped {kind} policy was trained in the frame c99 = {trained:.10g}; got c99 = {float(c99):.10g}"
        )
    n = int(policy_env_kwargs(kind, mode).get("n_waypoints", 3))
    if w.shape[1] != n:
        raise ValueError(f"the shipped {kind} policy expects {n} waypoints, got {w.shape[1]}")
    return w


def run_policy(
    kind: str, waypoints_batch, c99: float, *, deterministic: bool = True, mode: str = "one-shot", x0=None, rng=None
) -> tuple[np.ndarray, np.ndarray]:
    """Proposals (a12n (B,), alpha12 (B,) in [0, 2 pi)) of a shipped policy for waypoint problems.

    Args:
        kind: "sac" or "ppo".
        waypoints_batch: (B, N, 7) (or one (N, 7)) normalized waypoint features, the paper's angles.
        c99: the frame's divisor; must be the one the policy was trained in.
        deterministic: the policy's mean action (True) or a sample (False).
        mode: "one-shot" (one forward pass) or "refine" (H env steps per problem; best proposal).
        x0: refinement only, optional (B, 2) first proposals (a12n, alpha12); default random feasible.
        rng: seed or Generator for the refinement episodes' random first proposals and for sampling.

    Raises:
        ValueError: wrong shape, non-finite waypoints, another c99 or waypoint count than trained.
        FileNotFoundError: the policy is not shipped.
    """
    w = _validated(kind, waypoints_batch, c99, mode)
    model = load_policy(kind, mode)
    if mode == "refine":
        return refine_params(model, policy_env_kwargs(kind, mode), w, x0=x0, deterministic=deterministic, rng=rng)
    return predict_params(model, w, deterministic=deterministic, rng=rng)


def predict_params(model, waypoints: np.ndarray, *, deterministic: bool = True, rng=None):
    """One-shot: (a12n, alpha12) of an SB3 model for (B, N, 7) waypoints (no validation)."""
    from ocon_env.env import decode_action

    w = np.asarray(waypoints, dtype=np.float64)
    obs = w.reshape(w.shape[0], -1).astype(np.float32)  # (B, 7N), waypoint-major like the env
    if not deterministic and rng is not None:  # SB3 samples with torch's global generator
        torch.manual_seed(int(np.random.default_rng(rng).integers(2**31)))
    with torch.no_grad():
        action, _ = model.predict(obs, deterministic=deterministic)
    return decode_action(np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0))


def refine_params(model, env_kwargs: dict, waypoints: np.ndarray, *, x0=None, deterministic: bool = True, rng=None):
    """Refinement: roll ``model`` in ``Bennett-v0(**env_kwargs)`` once per problem; the best proposal."""
    env = gym.make("Bennett-v0", **env_kwargs)
    gen = np.random.default_rng(rng)
    w = np.asarray(waypoints, dtype=np.float64)
    out_a, out_b = np.empty(len(w)), np.empty(len(w))
    try:
        for i in range(len(w)):
            options = {"waypoints": w[i]}
            if x0 is not None:
                options["x0"] = np.asarray(x0, dtype=np.float64).reshape(-1, 2)[i]
            obs, info = env.reset(seed=int(gen.integers(2**31)), options=options)
            best = (info["fit"], info["a12n"], info["alpha12"])
            done = False
            while not done:
                action, _ = model.predict(obs, deterministic=deterministic)
                obs, _, term, trunc, info = env.step(np.clip(action, -1.0, 1.0))
                if info["fit"] < best[0]:
                    best = (info["fit"], info["a12n"], info["alpha12"])
                done = term or trunc
            out_a[i], out_b[i] = best[1], best[2]
    finally:
        env.close()
    return out_a, out_b


def propose(
    algo: str, problem, *, rng=None, budget=None, deterministic: bool = True, mode: str = "one-shot", **options
) -> tuple[np.ndarray, np.ndarray, dict]:
    """Registry entry point: proposals for an ``agents.problem.Problem`` (see the module docstring).

    ``budget`` is not used (a one-shot policy makes one proposal and no FK evaluation).

    Raises:
        ValueError: unknown options, free phase, non-paper angles, features without velocities.
        FileNotFoundError: the policy is not shipped.
    """
    if options:
        raise ValueError(f"sb3_{algo}: unknown options {sorted(options)}; valid: deterministic, mode")
    if problem.phase != "fixed":
        raise ValueError(
            f"sb3_{algo}: the shipped policies are trained with the paper's fixed phase, got phase={problem.phase!r}"
        )
    from ocon_env import features

    th = problem.theta
    if th is not None and not np.allclose(th, features.waypoint_angles(problem.n_waypoints)[None], atol=1e-12):
        raise ValueError(f"sb3_{algo}: the shipped policies know only the paper's waypoint angles")
    a12n, alpha12 = run_policy(algo, problem.features, problem.c99, deterministic=deterministic, mode=mode, rng=rng)
    n = len(a12n)
    steps = 1 if mode == "one-shot" else int(policy_env_kwargs(algo, mode).get("horizon", 1))
    info = dict(
        nfev=np.zeros(n, dtype=int) if mode == "one-shot" else np.full(n, steps + 1),
        nit=np.full(n, steps),
        policy=policy_path(algo, mode).name,
    )
    return a12n, alpha12, info


def _wrap(d: np.ndarray) -> np.ndarray:
    return np.abs(np.mod(d + np.pi, 2.0 * np.pi) - np.pi)


def quality(a12n, alpha12, true_a12n, true_alpha12, positions, c99: float) -> dict:
    """Fit and parameter-error figures (floats) of proposals against known targets, paper angles."""
    from ocon_env import scoring

    fit, feasible = scoring.waypoint_fit(a12n, alpha12, positions, c99)
    fit = np.asarray(fit, dtype=np.float64)
    a_err = np.abs(np.asarray(a12n) - true_a12n)
    b_err = _wrap(np.asarray(alpha12) - true_alpha12)
    return {
        "n": int(len(fit)),
        "fit_median": float(np.median(fit)),
        "fit_p10": float(np.quantile(fit, 0.1)),
        "fit_p90": float(np.quantile(fit, 0.9)),
        "frac_fit_lt_1e-2": float(np.mean(fit < 1e-2)),
        "frac_fit_lt_1e-3": float(np.mean(fit < 1e-3)),
        "frac_fit_lt_1e-6": float(np.mean(fit < 1e-6)),
        "frac_feasible": float(np.mean(feasible)),
        "a12n_mae": float(np.mean(a_err)),
        "a12n_median_rel_err": float(np.median(a_err / true_a12n)),
        "alpha12_mae_rad": float(np.mean(b_err)),
        "alpha12_median_err_rad": float(np.median(b_err)),
    }


def split_targets(split: str = "test", n: int | None = None, n_waypoints: int = 3, rng=0):
    """(a12n, alpha12, features (M, N, 7), c99) of a split's mechanisms, exact FK features like the env.

    ``n`` caps the count (a seeded random subset, in index order).
    """
    from ocon_env import scoring
    from ocon_env.dataset import default

    ds = default()
    sub = ds.split(split)
    a = np.asarray(sub.a12n, dtype=np.float64)
    b = np.mod(np.asarray(sub.alpha12, dtype=np.float64), 2.0 * np.pi)
    if n is not None and n < len(a):
        idx = np.sort(np.random.default_rng(rng).choice(len(a), size=n, replace=False))
        a, b = a[idx], b[idx]
    return a, b, scoring.features(a, b, ds.c99, n_waypoints), float(ds.c99)


def evaluate_model(model, env_kwargs: dict, split: str = "test", *, n: int | None = None, rng=0) -> dict:
    """Quality of an SB3 model (one-shot or refinement, from ``env_kwargs["horizon"]``) on a split; a
    family's one-shot model (``env_kwargs["mechanism"]``) by :func:`family_quality`."""
    if "mechanism" in env_kwargs:
        return evaluate_family_model(model, env_kwargs, split, n=n, rng=rng)
    a, b, feats, c99 = split_targets(split, n, int(env_kwargs.get("n_waypoints", 3)), rng)
    if int(env_kwargs.get("horizon", 1)) > 1:
        a12n, alpha12 = refine_params(model, env_kwargs, feats, rng=rng)
    else:
        a12n, alpha12 = predict_params(model, feats)
    return quality(a12n, alpha12, a, b, feats[..., :3], c99)


def evaluate_split(
    kind: str, split: str = "test", *, mode: str = "one-shot", n: int | None = None, rng=0, mechanism: str = "bennett"
) -> dict:
    """:func:`evaluate_model` of the shipped policy ``kind``/``mode`` (of family ``mechanism``)."""
    model = load_policy(kind, mode, mechanism)
    return evaluate_model(model, policy_env_kwargs(kind, mode, mechanism), split, n=n, rng=rng)


def evaluate_with_lm(kind: str, split: str = "test", *, n: int | None = 2000, local: str = "lm", rng=0) -> dict:
    """The shipped one-shot policy, then the paper task's ``lm`` / ``lm_batch`` from its proposal (the solvers
    ``agents.synthesize(..., method=local, x0=proposal)`` runs, called directly).

    ``local="lm"`` (scipy least squares, one problem at a time, as ``sb3_sac+lm`` does for a single
    problem) or ``"lm_batch"`` (the vectorized LM over the whole batch). Returns the policy's own
    figures (``policy``) and those after refinement (``refined``: :func:`quality` plus ``frac_fit_lt_1e-9``,
    the median LM evaluations and the wall time per problem).
    """
    import time

    from ocon_env import scoring

    a, b, feats, c99 = split_targets(split, n, 3, rng)
    a12n, alpha12 = run_policy(kind, feats, c99)
    out = {"policy": quality(a12n, alpha12, a, b, feats[..., :3], c99)}
    x0 = np.stack([scoring.a12_to_raw(a12n, c99), alpha12], axis=-1)
    t0 = time.perf_counter()
    if local == "lm_batch":
        res = solve_lm_batch(make_problem(feats, c99=c99), x0=x0)
        ra, rb, nfev = np.asarray(res.a12n), np.asarray(res.alpha12), np.asarray(res.nfev)
    else:
        rs = [solve_lm(make_problem(feats[i], c99=c99), x0=x0[i]) for i in range(len(feats))]
        ra = np.array([r.a12n[0] for r in rs], dtype=float)
        rb = np.array([r.alpha12[0] for r in rs], dtype=float)
        nfev = np.array([r.nfev[0] for r in rs])
    wall = time.perf_counter() - t0
    q = quality(ra, rb, a, b, feats[..., :3], c99)
    fit = scoring.waypoint_fit(ra, rb, feats[..., :3], c99)[0]
    q.update(
        {
            "frac_fit_lt_1e-9": float(np.mean(fit < 1e-9)),
            "nfev_median": float(np.median(nfev)),
            "ms_per_problem": 1e3 * wall / len(feats),
            "local": local,
        }
    )
    out["refined"] = q
    return out


# -- other families (Goldberg-v0) ------------------------------------------------------------------


def family_split_targets(mechanism: str, split: str = "test", n: int | None = None, n_waypoints: int = 3, rng=0):
    """(shapes (M, k), features (M, N, 7), c99) of a family's default-dataset split: the env's targets
    (exact protocol features at phase 0); ``n`` caps the count (a seeded random subset, in index order)."""
    from ocon_env.family_env import family_targets

    t = family_targets(mechanism, None, split, int(n_waypoints))
    x, f = np.asarray(t.shapes), np.asarray(t.features)
    if n is not None and n < len(x):
        idx = np.sort(np.random.default_rng(rng).choice(len(x), size=n, replace=False))
        x, f = x[idx], f[idx]
    return x, f, float(t.c99)


def predict_shapes(model, mechanism: str, waypoints: np.ndarray, *, deterministic: bool = True) -> np.ndarray:
    """One-shot: raw shapes (B, k) of a family's SB3 model for (B, N, 7) waypoints (no validation)."""
    from ocon_env.family_codec import ShapeCodec

    w = np.asarray(waypoints, dtype=np.float64)
    obs = w.reshape(w.shape[0], -1).astype(np.float32)  # (B, 7N), waypoint-major like the env
    with torch.no_grad():
        action, _ = model.predict(obs, deterministic=deterministic)
    return ShapeCodec(mechanism).decode(np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0))


def run_family_policy(kind: str, mechanism: str, waypoints_batch, c99: float, *, deterministic: bool = True):
    """Raw shapes (B, k) proposed by the shipped one-shot policy ``kind`` of ``mechanism`` for (B, N, 7)
    (or one (N, 7)) normalized waypoint features at the paper's angles.

    Raises:
        ValueError: wrong shape, non-finite waypoints, another c99 or waypoint count than trained.
        FileNotFoundError: the policy is not shipped.
    """
    _check(kind, "one-shot")
    w = np.asarray(waypoints_batch, dtype=np.float64)
    if w.ndim == 2:
        w = w[None]
    if w.ndim != 3 or w.shape[-1] != 7 or w.shape[1] < 2:
        raise ValueError(f"SB3 policies need waypoint features of shape (B, N, 7), got {w.shape}")
    if not np.all(np.isfinite(w)):
        raise ValueError("SB3 policies: waypoints must be finite")
    meta = policy_meta(kind, "one-shot", mechanism)
    if not math.isclose(float(c99), float(meta["c99"]), rel_tol=1e-9):
        raise ValueError(
            f"the shipped {kind} {mechanism} policy was trained in the frame c99 = {meta['c99']:.10g}; "
            f"got c99 = {float(c99):.10g}"
        )
    n = int(meta["env_kwargs"].get("n_waypoints", 3))
    if w.shape[1] != n:
        raise ValueError(f"the shipped {kind} {mechanism} policy expects {n} waypoints, got {w.shape[1]}")
    return predict_shapes(load_policy(kind, "one-shot", mechanism), mechanism, w, deterministic=deterministic)


def solve_family(algo: str, problem, *, rng=None, budget=None, x0=None, deterministic: bool = True):
    """Registry solver of ``sb3_<algo>`` on a family's paper task (``agents.family_problem.ShapeProblem``):
    the shipped one-shot policy's proposal per problem, one batched forward pass; no FK evaluation.

    ``budget`` and ``x0`` are not used (one proposal, no start).

    Raises:
        ValueError: waypoints without velocities, non-paper angles, another frame or waypoint count.
        FileNotFoundError: no shipped policy for the family.
    """
    from ocon_env import features

    from .output import SolverOutput

    if problem.features.shape[-1] != 7:
        raise ValueError(f"sb3_{algo}: the policy needs waypoint features (N, 7), got k = {problem.features.shape[-1]}")
    if not np.allclose(problem.theta, features.waypoint_angles(problem.n_waypoints)[None], atol=1e-12):
        raise ValueError(f"sb3_{algo}: the shipped policies know only the paper's waypoint angles")
    mech = problem.mechanism.name
    x = run_family_policy(algo, mech, problem.features, problem.c99, deterministic=deterministic)
    ok = problem.mechanism.feasible(x)
    B = problem.size
    name = policy_path(algo, "one-shot", mech).name
    msgs = [f"SB3 {algo.upper()} policy {name}" + ("" if f else "; infeasible proposal") for f in ok]
    return SolverOutput(
        a12n=None, alpha12=None, x=x, nfev=np.zeros(B, int), nit=np.ones(B, int), messages=msgs, converged=ok
    )


def family_quality(mechanism: str, x, true_x, positions, c99: float) -> dict:
    """Fit and shape-error figures (floats) of raw shape proposals against known targets, paper angles."""
    from ocon_env.mechanisms import get
    from ocon_env.protocol import Protocol

    m = get(mechanism)
    fit, ok = Protocol(m, c99).waypoint_fit(x, positions)
    fit = np.asarray(fit, dtype=np.float64)
    d = np.abs(np.asarray(x, dtype=np.float64) - true_x)
    err = np.where(m.shape_space.is_angle, np.abs(np.mod(d + np.pi, 2.0 * np.pi) - np.pi), d)
    return {
        "n": int(len(fit)),
        "fit_median": float(np.median(fit)),
        "fit_p10": float(np.quantile(fit, 0.1)),
        "fit_p90": float(np.quantile(fit, 0.9)),
        "frac_fit_lt_1e-2": float(np.mean(fit < 1e-2)),
        "frac_fit_lt_1e-3": float(np.mean(fit < 1e-3)),
        "frac_fit_lt_1e-6": float(np.mean(fit < 1e-6)),
        "frac_fit_lt_1e-9": float(np.mean(fit < 1e-9)),
        "frac_feasible": float(np.mean(ok)),
        "shape_names": list(m.shape_space.names),
        "shape_mae": [float(v) for v in err.mean(axis=0)],
        "shape_median_err": [float(v) for v in np.median(err, axis=0)],
    }


def evaluate_family_model(model, env_kwargs: dict, split: str = "test", *, n: int | None = None, rng=0) -> dict:
    """Quality of a family's one-shot SB3 model on its default dataset's split (:func:`family_quality`)."""
    if int(env_kwargs.get("horizon", 1)) != 1:
        raise ValueError("family SB3 evaluation is implemented for one-shot models (horizon 1)")
    mech = env_kwargs["mechanism"]
    x, f, c99 = family_split_targets(mech, split, n, int(env_kwargs.get("n_waypoints", 3)), rng)
    return family_quality(mech, predict_shapes(model, mech, f), x, f[..., :3], c99)


def main(argv: list[str] | None = None) -> int:
    """``python -m agents.sb3_agents [--n N] [--split S]``: the shipped policies' figures as JSON."""
    import argparse

    parser = argparse.ArgumentParser(prog="python -m agents.sb3_agents", description=main.__doc__)
    parser.add_argument("--split", default="test", help="dataset split of the targets (default: test)")
    parser.add_argument("--n", type=int, default=2000, help="targets for the +lm figures (default: 2000)")
    parser.add_argument("--local", default="lm", choices=("lm", "lm_batch"), help="refiner (default: lm)")
    ns = parser.parse_args(argv)
    torch.set_num_threads(1)
    report = {}
    for kind in KINDS:
        for mode in MODES:
            if available(kind, mode):
                report[f"{kind}-{mode}"] = {
                    "alone": evaluate_split(
                        kind, ns.split, mode=mode, n=None if mode == "one-shot" else min(ns.n, 1000)
                    )
                }
        if available(kind, "one-shot"):
            report[f"{kind}-one-shot"]["then_" + ns.local] = evaluate_with_lm(kind, ns.split, n=ns.n, local=ns.local)[
                "refined"
            ]
    print(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
