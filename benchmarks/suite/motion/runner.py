"""Motion synthesis on the worker side: one bench row on one shard through ``agents.synthesize_motion``.

A registry row runs one call per problem after an untimed burn-in on the shard's first problem (imports,
model loading). What comes back per problem: the body poses the best design reaches (its forward
kinematics, ``design.link_frames(theta)[link] @ frame``, N x 12 numbers at full precision, which the main
process re-scores with the one pose error), the method's own error, evaluations, distinct solutions,
message and wall time. Reference rows: ``ref:truth`` (the generating linkage) and ``ref:random`` (a random
Bennett design of the least squares' start distribution, each pose at its best of 720 inputs). The peer row
times rational-linkages' 3-pose interpolation and factorization (:func:`peer_motion`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from ..worker import run_each

PEER = "peer:rational-linkages-motion"
"""The peer row: rational-linkages' ``MotionInterpolation.interpolate`` of 3 poses, factorized (GPL-3; run
only where it imports, on the 3-pose case)."""
PEER_NOT_INSTALLED = "rational-linkages is not installed here (pip install rational-linkages; GPL-3 peer)"


@dataclass(frozen=True, eq=False)
class MotionInputs:
    """What a motion shard's worker needs: target poses (B, N, 4, 4) and the truth's poses (B, N, 4, 4)."""

    poses: np.ndarray
    truth_poses: np.ndarray


FIELDS = dict(reached=None, error_own=np.nan, nfev=0, success=False, n_solutions=0, message="", wall_ms=np.nan)
"""Per-problem result fields of a shard and their value for the problems of a failed shard."""


def empty_result(n: int) -> dict:
    return {k: [v] * n for k, v in FIELDS.items()}


def _flat(poses: np.ndarray) -> list:
    return [float(v) for v in np.asarray(poses)[:, :3, :].ravel()]


def _record(out: dict, j: int, r) -> None:
    reached = r.design.link_frames(r.extras["theta"])[:, r.design.link] @ r.frame
    out["reached"][j] = _flat(reached)
    out["error_own"][j] = float(r.fit)
    out["nfev"][j] = int(r.nfev)
    out["success"][j] = bool(r.success)
    out["n_solutions"][j] = len(r.solutions)
    out["message"][j] = str(r.message)


def run_shard(task, out: dict) -> None:
    """Fill ``out`` (from :func:`empty_result`) with the row's reached poses, counts and timings."""
    poses = np.asarray(task.inputs.poses)
    if task.method in ("ref:truth", "ref:random"):
        _run_reference(task, out, poses)
        return
    if task.method == PEER:
        _run_peer(out, poses)
        return
    from agents.motion import synthesize_motion

    name = task.method

    def call(j, budget=task.budget):
        with np.errstate(all="ignore"):  # a search's overflow on a wild design is its business, not the log's
            return synthesize_motion(poses[j], name, rng=int(task.rng[j]), budget=budget)

    run_each(len(poses), call, out, _record, warmup=lambda: call(0))


def _run_reference(task, out: dict, poses: np.ndarray) -> None:
    from agents import motion_lm

    rng = np.random.default_rng(int(task.rng[0]))
    for j, p in enumerate(poses):
        if task.method == "ref:truth":
            reached, msg = np.asarray(task.inputs.truth_poses)[j], "the generating linkage"
        else:
            target, centre, scale = motion_lm.normalize(p)
            fixed = motion_lm.random_starts(rng, 1, len(p))[:, : motion_lm.N_FIXED]
            _, angles = motion_lm.profile_inputs(fixed, target, 720)
            reached = motion_lm.chain_poses(np.concatenate([fixed, angles], 1))[0]
            reached[:, :3, 3] = reached[:, :3, 3] * scale + centre
            msg = "a random start of the least squares, each pose at its best of 720 inputs"
        out["reached"][j] = _flat(reached)
        out["message"][j] = msg


def peer_motion(poses: np.ndarray) -> dict:
    """rational-linkages through three poses: ``MotionInterpolation.interpolate`` (the quadratic motion) and
    ``factorize`` (its two factorizations), timed; then, untimed, its linkage re-read as ours and scored.

    The poses go in relative to the first (its documented setting). Its four axes are read at one regular
    configuration of the motion as :func:`benchmarks.peers.peer_rational_linkages` reads them (fixed axes L h1
    and L k1, moving ones L (t - h1) h2 and L (t - k1) k2, L the leading coefficient), named in the project's
    Bennett convention (:func:`agents.motion_bennett.bennett_designs`) and driven to each pose by the body's
    displacement; the reached poses come back in the user's frame. Its own failures are counted.

    Returns:
        dict(ok, wall_s, reached (3, 4, 4) or None, message).
    """
    from rational_linkages import MotionInterpolation, TransfMatrix

    from agents.motion_bennett import bennett_designs
    from agents.motion_poses import pose_error

    from ... import peers

    first = np.linalg.inv(poses[0])
    rel = first @ poses
    mats = []
    for p in rel:  # its convention: projective coordinate first, [[1, 0], [t, R]]
        m = np.zeros((4, 4))
        m[0, 0], m[1:, 0], m[1:, 1:] = 1.0, p[:3, 3], p[:3, :3]
        mats.append(TransfMatrix(m))
    t0 = time.perf_counter()
    try:
        motion = MotionInterpolation.interpolate(mats)
        one_way, other_way = motion.factorize()
    except Exception as exc:  # noqa: BLE001 - the peer's own failures are counted, not raised
        return dict(ok=False, wall_s=time.perf_counter() - t0, reached=None,
                    message=f"rational-linkages failed: {type(exc).__name__}: {exc}")  # fmt: skip
    wall = time.perf_counter() - t0
    coeffs = np.asarray(motion.coeffs, dtype=np.float64)  # (8, 3): the dual quaternion's polynomials
    t = peers._T_CONFIG
    base, one = peers._pose(coeffs[:, 0]), np.r_[t, np.zeros(7)]
    here = np.eye(4)
    here[:3, :3], here[:3, 3] = peers._pose([np.polyval(row, t) for row in coeffs])
    config = np.concatenate([here[None], rel])  # the body at the axes' configuration, then the poses
    best, reached = math.inf, None
    for fa, fb in ((one_way, other_way), (other_way, one_way)):
        h1, h2 = (np.asarray(a.array(), dtype=np.float64) for a in fa.dq_axes)
        k1, k2 = (np.asarray(a.array(), dtype=np.float64) for a in fb.dq_axes)
        lines = [
            peers._move(base, peers._axis(h1)),
            peers._move(peers._compose(base, peers._pose(one - h1)), peers._axis(h2)),
            peers._move(peers._compose(base, peers._pose(one - k1)), peers._axis(k2)),
            peers._move(base, peers._axis(k1)),
        ]
        try:
            cands = bennett_designs(lines, config, config)
        except ValueError:
            continue
        for _, placed, frame, theta in cands:
            got = placed.link_frames(theta[1:])[:, placed.link] @ frame
            err = pose_error(rel, got)
            if err < best:
                best, reached = err, poses[0] @ got
    msg = "quadratic motion through the 3 poses, factorized" + ("" if reached is not None else "; no Bennett read")
    return dict(ok=reached is not None, wall_s=wall, reached=reached, message=msg)


def _run_peer(out: dict, poses: np.ndarray) -> None:
    try:
        import rational_linkages  # noqa: F401 - the import (sympy, about 1 s) is not the peer's per-problem time
    except ImportError:
        raise RuntimeError(PEER_NOT_INSTALLED) from None
    for j, p in enumerate(poses):
        r = peer_motion(p)
        out["wall_ms"][j] = 1e3 * r["wall_s"]
        out["reached"][j] = None if r["reached"] is None else _flat(r["reached"])
        out["success"][j] = r["ok"]
        out["n_solutions"][j] = int(r["ok"])
        out["message"][j] = r["message"]
