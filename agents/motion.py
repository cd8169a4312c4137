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

Every design is named in the project's Bennett convention (:mod:`agents.motion_bennett`) and scored by
forward kinematics of the :class:`ocon_env.placed.PlacedLinkage`; the pose error is
:func:`agents.motion_poses.pose_error`. The body's pose at pose i is
``design.link_frames(theta_i)[link] @ frame`` (frame in the link's frame, the user's units).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ocon_env import mechanisms
from ocon_env.placed import PlacedLinkage

from . import motion_lm
from .lm_engine import Status
from .motion_bennett import bennett_designs
from .motion_dq import DegenerateMotion, bennett_axes, dq_from_pose
from .motion_family import solve_family
from .motion_poses import as_poses, length_scale
from .result import SUCCESS_FIT, Result

MOTION_METHODS = ("analytic", "lm")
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


def _closed_form(poses: np.ndarray):
    """The closed-form Bennett labelings of exactly three poses (best first)."""
    unit, centre, scale = motion_lm.normalize(poses)  # O(1) translations: DEGENERATE_TOL is relative to them
    lines = [(q * scale + centre, u) for q, u in bennett_axes(*[dq_from_pose(p) for p in unit])]
    return bennett_designs(lines, poses, poses)


def _analytic(poses: np.ndarray, *, polish: bool = True, polish_nfev: int = 20, **options):
    if options:
        raise ValueError(f"unknown analytic options {sorted(options)}; valid: polish, polish_nfev")
    if len(poses) != 3:
        raise ValueError(
            f"analytic takes exactly 3 poses (a Bennett linkage is fixed by 3); got {len(poses)}: use 'lm'"
        )
    cands = _closed_form(poses)
    if not polish or cands[0][0] <= motion_lm.FIT_STOP:
        return cands, 0, 0, "closed form: quadratic motion interpolation"
    # the closed form loses digits near its degenerate cases (close poses, nearly parallel axes: up to
    # ~1e-5 measured); a few Gauss-Newton steps from it restore round-off where the problem allows
    target, centre, scale = motion_lm.normalize(poses)
    _, placed, frame, theta = cands[0]
    state = motion_lm.solve_rows(target, motion_lm.start_of(placed, frame, theta, centre, scale)[None], polish_nfev)
    try:
        cands = cands + motion_lm.designs_of(state.z[0], poses, centre, scale)
    except DegenerateMotion:
        pass
    return cands, int(state.nfev[0]), int(state.nit[0]), "closed form + Gauss-Newton polish"


def _lm(poses: np.ndarray, *, rng=None, n_starts: int = 8, n_triples: int = 4, max_nfev: int = 100, **options):
    if options:
        raise ValueError(f"unknown lm options {sorted(options)}; valid: rng, n_starts, n_triples, max_nfev")
    rng = np.random.default_rng(rng)
    target, centre, scale = motion_lm.normalize(poses)
    n = len(poses)
    triples = [(0, n // 2, n - 1)] if n > 3 else [(0, 1, 2)]
    while len(triples) < min(n_triples, math.comb(n, 3)):
        t = tuple(sorted(rng.choice(n, 3, replace=False).tolist()))
        if t not in triples:
            triples.append(t)
    starts = []
    for t in triples[:n_triples]:
        idx = list(t)
        try:
            _, placed, frame, th = _closed_form(poses[idx])[0]
        except DegenerateMotion:
            continue
        z = np.zeros(motion_lm.N_FIXED + n)
        known = np.zeros(n, dtype=bool)
        known[idx] = True
        row = motion_lm.start_of(placed, frame, th, centre, scale)
        z[: motion_lm.N_FIXED], z[motion_lm.N_FIXED + np.array(idx)] = row[: motion_lm.N_FIXED], th
        starts.append(motion_lm.nearest_inputs(z, target, known))
    if n_starts:
        starts.extend(motion_lm.random_starts(rng, n_starts, n))
    if not starts:
        raise ValueError("lm has no start: every triple is degenerate and n_starts = 0")
    state = motion_lm.solve_rows(target, np.array(starts), max_nfev)
    fit = motion_lm.MotionResiduals(target).fit(state.cost)
    order = np.argsort(fit)
    cands = []
    for i in order[:4]:  # the best few rows: distinct minima, when there are several
        if not np.isfinite(fit[i]) or fit[i] > 1e3 * max(fit[order[0]], SUCCESS_FIT):
            break
        try:
            cands.append(motion_lm.designs_of(state.z[i], poses, centre, scale)[0])
        except (DegenerateMotion, ValueError):
            continue
    if not cands:
        raise DegenerateMotion("lm: no converged row is a feasible Bennett linkage of the project")
    best = int(order[0])
    msg = f"lm: best of {len(starts)} starts {Status(int(state.status[best])).message}"
    return cands, int(state.nfev.sum()), int(state.nit[best]), msg


def _family_lm(family, poses, *, rng=None, n_starts: int = 32, max_nfev: int = 200, link: int | None = None, **options):
    if options:
        raise ValueError(
            f"unknown lm options {sorted(options)} for {family.name}; valid: rng, n_starts, max_nfev, link"
        )
    link = family.coupler_link if link is None else link
    if isinstance(link, bool) or not isinstance(link, int) or not 1 <= link < family.n_joints:
        raise ValueError(f"link must be a moving link's frame index 1..{family.n_joints - 1}, got {link!r}")
    return solve_family(family, poses, link=link, rng=rng, n_starts=n_starts, max_nfev=max_nfev)


_METHODS = {"analytic": _analytic, "lm": _lm}


def synthesize_motion(poses, method: str = "analytic", mechanism: str = "bennett", *, tol: float = SUCCESS_FIT,
                      **options) -> MotionResult:  # fmt: skip
    """A linkage of ``mechanism`` with one link taking the body through ``poses``.

    Args:
        poses: (N, 4, 4) rigid poses or (N, 7) rows ``x, y, z, qw, qx, qy, qz`` (user's frame and units), N >= 3.
        method: one of :data:`MOTION_METHODS` (module docstring).
        mechanism: the family (``ocon_env.mechanisms.names()``); another than Bennett takes ``lm`` only
            (:mod:`agents.motion_family`: the family's link frames, random starts).
        tol: success threshold on the pose error.
        **options: the method's (``analytic``: polish, polish_nfev; ``lm``: rng, n_starts, n_triples,
            max_nfev; another family's ``lm``: rng, n_starts, max_nfev, link).

    Raises:
        ValueError: bad poses (:func:`agents.motion_poses.as_poses`), an unknown method or family, a wrong
            number of poses for ``analytic``, or degenerate poses (:class:`agents.motion_dq.DegenerateMotion`).
    """
    t0 = time.perf_counter()
    family = mechanisms.get(mechanism)  # ValueError listing the families for an unknown name
    if method not in _METHODS:
        raise ValueError(f"unknown motion method {method!r}; valid: {', '.join(MOTION_METHODS)}")
    if family.name != "bennett" and method != "lm":
        raise ValueError(f"{method!r} is Bennett's closed form; {family.name} takes method 'lm'")
    p = as_poses(poses)
    length_scale(p)  # refuses coincident positions before any method runs
    if family.name == "bennett":
        cands, nfev, nit, msg = _METHODS[method](p, **options)
    else:
        cands, nfev, nit, msg = _family_lm(family, p, **options)
    sols = _distinct(cands)
    best = sols[0]
    ok = bool(best.error <= tol)
    return MotionResult(
        design=best.design, frame=best.frame, joints=best.joints, fit=best.error, success=ok,
        message=f"{msg}; pose error {best.error:.3g} {'<=' if ok else '>'} tol {tol:g}", nfev=nfev, nit=nit,
        wall_time=time.perf_counter() - t0, method=method, solutions=sols,
        extras={"link": best.design.link, "theta": best.joints[:, best.design.input_joint]},
    )  # fmt: skip


__all__ = ["MOTION_METHODS", "MotionResult", "MotionSolution", "synthesize_motion"]
