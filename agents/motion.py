"""Motion synthesis: a link of a linkage through given poses of a rigid body (DESIGN.md section 12).

>>> import agents.motion as motion
>>> from agents.motion_problems import make_problem
>>> prob = make_problem(0, 3)                                   # three poses of a generated Bennett link
>>> r = motion.synthesize_motion(prob.poses, method="analytic")
>>> bool(r.success), r.design.mechanism, r.joints.shape
(True, 'bennett', (3, 4))

Methods (:data:`MOTION_METHODS`):

* ``analytic``: exactly three poses, Bennett; the quadratic motion interpolation and its two
  factorizations (:mod:`agents.motion_dq`); degenerate poses are refused with
  :class:`agents.motion_dq.DegenerateMotion` (a ``ValueError``) naming the case. Option ``polish``
  (default True): where the closed form's pose error is above 1e-13 (it loses digits near its degenerate
  cases), up to ``polish_nfev`` LM evaluations from it; ``polish=False`` is the bare closed form.
* ``lm``: any N >= 3 poses. Another family (``mechanism="goldberg5r"``, ...): the generic least squares
  of :mod:`agents.motion_family` from ``n_starts`` random starts, the body on ``link`` (default the
  family's coupler link). Bennett: Levenberg-Marquardt on the shared engine (:mod:`agents.motion_lm`)
  from multiple starts: the analytic design of up to ``n_triples`` triples of the poses (the other poses'
  inputs set to their best grid angle) and ``n_starts`` random starts.
* ``multistart_lm``, ``de``, ``cma``: the search baselines (:mod:`agents.motion_search`), Bennett, any
  N >= 3, each ending in the same LM.
* ``oconnet+lm``: the shipped motion prior's K = 8 designs (:mod:`agents.motion_prior`,
  :mod:`ocon_net.motion_prior`), then the same LM (optionally with ``n_starts`` random starts). Measured
  (``benchmarks/results/motion/prior.md``): it solves fewer problems than ``lm`` from its analytic triple
  starts (47-72 % against 100 % at N = 3..6) and is not faster.

The methods are the registry's ``motion:`` entries (:mod:`agents.registry`, ``agents.methods(task="motion")``);
their solvers live in :mod:`agents.motion_methods`, :mod:`agents.motion_search` and :mod:`agents.motion_prior`.

Every design is named in the project's Bennett convention (:mod:`agents.motion_bennett`) and scored by
forward kinematics of the :class:`ocon_env.placed.PlacedLinkage`; the pose error is
:func:`agents.motion_poses.pose_error`. The body's pose at pose i is
``design.link_frames(theta_i)[link] @ frame`` (frame in the link's frame, the user's units).
"""

from __future__ import annotations

import inspect
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ocon_env import mechanisms
from ocon_env.placed import PlacedLinkage

from .motion_methods import solve_family_lm
from .motion_poses import as_poses, length_scale
from .registry import MOTION_PREFIX, check_options, get_method, methods
from .result import SUCCESS_FIT, Result


def motion_methods() -> list[str]:
    """The motion-synthesis method names (``synthesize_motion(method=...)``), from the shared registry."""
    return [n.removeprefix(MOTION_PREFIX) for n in methods(task="motion")]


MOTION_METHODS = tuple(motion_methods())
SAME_LINKAGE = 1e-6  # two designs are one linkage when their axes agree to this x L (far above round-off,
# far below any difference a designer sees)


@dataclass(frozen=True)
class MotionSolution:
    """One linkage through the poses: design, body frame on link ``design.link``, each pose's joint angles
    (N, n) (the input joint's column is theta) and the pose error."""

    design: PlacedLinkage
    frame: np.ndarray
    joints: np.ndarray
    error: float


@dataclass
class MotionResult(Result):
    """What :func:`synthesize_motion` returns (the best solution's fields, and every distinct one).

    Attributes:
        design, frame, joints: the best :class:`MotionSolution`'s.
        fit: its pose error (:func:`agents.motion_poses.pose_error`); success: fit <= ``tol`` (1e-9).
        message, nfev (LM evaluations, each with its finite-difference Jacobian; 0 for analytic), nit,
        wall_time (s), method; solutions: the distinct linkages found, best first; extras.
    """

    design: PlacedLinkage
    frame: np.ndarray
    joints: np.ndarray
    fit: float
    success: bool
    message: str
    nfev: int
    nit: int
    wall_time: float
    method: str
    solutions: list = field(default_factory=list)
    extras: dict[str, Any] = field(default_factory=dict)

    @property
    def error(self) -> float:
        return self.fit


def _axes_key(design: PlacedLinkage, theta: float) -> np.ndarray:
    """The n axes at input theta as unordered, unoriented Plucker lines (n, 6), sorted: a linkage's name."""
    f = design.link_frames(theta)
    rows = []
    for j in range(design.n_joints):
        u, p = f[j, :3, 2], f[j, :3, 3]
        k = int(np.argmax(np.abs(u)))
        u = u if u[k] > 0 else -u
        rows.append(np.concatenate([u, np.cross(p, u) / design.scale]))
    return np.array(sorted(rows, key=lambda r: tuple(np.round(r, 4))))


def _solution(err, placed, frame, theta) -> MotionSolution:
    return MotionSolution(placed, frame, placed.joint_angles(theta), float(err))


def _distinct(cands) -> list[MotionSolution]:
    """Candidates (error, placed, frame, theta) best first, one per linkage (same axes at pose 0)."""
    out, keys = [], []
    for err, placed, frame, theta in sorted(cands, key=lambda c: c[0]):
        key = _axes_key(placed, theta[0])
        if any(np.abs(key - k).max() <= SAME_LINKAGE for k in keys):
            continue
        keys.append(key)
        out.append(_solution(err, placed, frame, theta))
    return out


def synthesize_motion(poses, method: str = "analytic", mechanism: str = "bennett", *, tol: float = SUCCESS_FIT,
                      rng=None, budget: int | None = None, **options) -> MotionResult:  # fmt: skip
    """A linkage of ``mechanism`` with one link taking the body through ``poses``.

    Args:
        poses: (N, 4, 4) rigid poses or (N, 7) rows ``x, y, z, qw, qx, qy, qz`` (user's frame and units), N >= 3.
        method: one of :data:`MOTION_METHODS` (the registry's ``motion:`` names; module docstring).
        mechanism: the family (``ocon_env.mechanisms.names()``); another than Bennett takes ``lm`` only
            (:mod:`agents.motion_family`: the family's link frames, random starts).
        tol: success threshold on the pose error.
        rng: seed or Generator of the methods with random starts. budget: evaluations (None: the method's
            own limits; each solver's docstring in :mod:`agents.motion_methods` / :mod:`agents.motion_search` says what it counts).
        **options: the method's (``analytic``: polish, polish_nfev; ``lm``: n_starts, n_triples, max_nfev;
            ``de``, ``cma``, ``multistart_lm``: :mod:`agents.motion_search`; ``oconnet+lm``: max_nfev,
            n_starts, checkpoint; another family's ``lm``:
            n_starts, max_nfev, link).

    Raises:
        ValueError: bad poses (:func:`agents.motion_poses.as_poses`), an unknown method, option or family, a
            wrong number of poses for ``analytic``, or degenerate poses (:class:`agents.motion_dq.DegenerateMotion`).
    """
    t0 = time.perf_counter()
    family = mechanisms.get(mechanism)  # ValueError listing the families for an unknown name
    try:
        entry = get_method(MOTION_PREFIX + str(method), task="motion")
    except ValueError:
        raise ValueError(f"unknown motion method {method!r}; valid: {', '.join(motion_methods())}") from None
    if family.name != "bennett" and method != "lm":
        what = "Bennett's closed form" if method == "analytic" else "a Bennett method"
        raise ValueError(f"{method!r} is {what}; {family.name} takes method 'lm'")
    if budget is not None and (isinstance(budget, bool) or not isinstance(budget, (int, np.integer)) or budget < 1):
        raise ValueError(f"budget must be a positive integer (evaluations) or None, got {budget!r}")
    p = as_poses(poses)
    length_scale(p)  # refuses coincident positions before any method runs
    if family.name == "bennett":
        try:
            check_options(entry, options)
        except ValueError:
            raise ValueError(f"unknown {method} options {sorted(options)}; valid: {_valid(entry.solve)}") from None
        out = entry.solve(p, rng=rng, budget=budget, **options)
    else:
        try:
            out = solve_family_lm(family, p, rng=rng, budget=budget, **options)
        except TypeError as exc:
            raise ValueError(f"{family.name} lm: {exc}; valid: {_valid(solve_family_lm)}") from None
    cands, nfev, nit, msg = out
    sols = _distinct(cands)
    best = sols[0]
    ok = bool(best.error <= tol)
    return MotionResult(
        design=best.design, frame=best.frame, joints=best.joints, fit=best.error, success=ok,
        message=f"{msg}; pose error {best.error:.3g} {'<=' if ok else '>'} tol {tol:g}", nfev=nfev, nit=nit,
        wall_time=time.perf_counter() - t0, method=method, solutions=sols,
        extras={"link": best.design.link, "theta": best.joints[:, best.design.input_joint]},
    )  # fmt: skip


def _valid(fn) -> str:
    """The options a solver takes (its keyword-only parameters other than rng and budget)."""
    params = inspect.signature(fn).parameters.values()
    return ", ".join(p.name for p in params if p.kind is p.KEYWORD_ONLY and p.name not in ("rng", "budget"))


__all__ = ["MOTION_METHODS", "MotionResult", "MotionSolution", "motion_methods", "synthesize_motion"]
