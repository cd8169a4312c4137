"""Peers measured side by side with our methods (issue 11): rational-linkages' 5-point Bennett synthesis.

    python -m benchmarks.peers --problems 10 --seed 0

Five points in space determine a quadratic rational motion whose moving-frame origin passes through
them (Zube 2018), and such a motion factorizes in two ways into rotations about two axes each: the two
factorizations are the two dyads of a Bennett linkage whose coupler (the moving frame) carries the
origin through the five points. ``rational-linkages`` (University of Innsbruck) implements both steps:
``MotionInterpolation.interpolate`` on five ``PointHomogeneous`` and ``RationalCurve.factorize``. Five
points leave a 2-parameter family of Bennett solutions (DESIGN.md section 8); the construction returns
one member of it, and N >= 6 has no such construction.

**Licence.** rational-linkages is GPL-3. Nothing in the package (``ocon_env``, ``ocon_net``, ``agents``)
imports it; this module imports it only inside :func:`peer_rational_linkages`, and only when it is
installed (``pip install -e .[peers]``); otherwise the peer's row says it is not installed.

**Conversion to our Design** (:func:`design_from_lines`). With C(t) = L (t - h1)(t - h2) = L (t - k1)(t - k2)
(L: the motion's leading coefficient, a constant pose of the base), the fixed axes are L h1 and L k1 and
the coupler axes at a parameter t0 are L (t0 - h1) h2 and L (t0 - k1) k2; each axis line is read from the
4 x 4 matrix (the library's ``dq2matrix``) of its factor at a half-turn: the rotation's eigenvector for 1
and the least-squares fixed point. In our labels J1 = L h1, J2, J3 = the coupler axes, J4 = L k1; the
common normals give a12 (J1-J2) and a23 (J4-J1, the base's x axis from J4's foot to J1's; a Bennett
linkage has zero offsets, so the feet on each axis coincide), the scale s = a12 + a23, the base pose
(origin at J1's foot, z along J1), theta1 (from x0 to the J1-J2 normal about z) and alpha12 (from J1 to J2
about that normal); the traced point q follows from the coupler frame of the Design at theta1. The axis
directions are signs we choose, and the loop can start at either fixed axis: of those 8 candidates the
one whose joint-3 axis (position and direction) lands on the peer's J3 is kept (``axis_mismatch``: round-off
for the right ones; the waypoints play no part in the conversion).

**Scoring.** ``fit`` is the relative fit of DESIGN.md section 8 (RMS over waypoints of the distance to the
nearest point of the design's curve, divided by the waypoints' RMS radius rho about their centroid),
computed by the shared scorer ``ocon_env.path.fit(design, waypoints, "free", "world")`` with dense sampling
(:data:`DENSE_SAMPLES`, each waypoint's distance the least over those sample counts: each is an upper
bound on the exact one). The peer's designs are often a tiny linkage with the coupler point hundreds of
link lengths away, where theta2 turns fast over part of the cycle and the default 64 samples start Newton
in the wrong cell (measured on 10 problems, seed 0: 6 of the 10 designs, each fitting to <= 4e-12 here,
score 1.7e-3 to 0.33 at 64 samples; one of them still 1.7e-3 at 8,192). ``fit_default`` is the scorer at its default 64. ``conversion_error`` checks that the
Design is the peer's linkage: the largest distance from 256 points of the peer's own curve (the moving
origin at t = tan(phi / 2)) to the Design's curve, divided by rho.
"""

from __future__ import annotations

import argparse
import importlib.util
import itertools
import json
import math
import sys
import time
import warnings

import numpy as np

NOT_INSTALLED = "not installed (pip install -e .[peers])"
"""The message of a peer that is not installed."""
DENSE_SAMPLES = (4096, 65536, 262144)
"""theta1 samples per cycle in the peer's fit, the last only where the others leave a point above 1e-12 rho
(module docstring: the default 64 misjudge its designs)."""
_CURVE_CHECK = 256  # points of the peer's own curve in the conversion check
_T_CONFIG = 0.37  # the motion parameter of the configuration the lines are read at (any regular value)


def available() -> bool:
    """Whether rational-linkages can be imported (without importing it)."""
    try:
        return importlib.util.find_spec("rational_linkages") is not None
    except (ImportError, ValueError):  # blocked (sys.modules entry None) or a broken install
        return False


# -- lines and rigid maps (rotation R, translation d: x -> R x + d) ------------------------------------------


def _pose(dq_array) -> tuple[np.ndarray, np.ndarray]:
    """The rigid map of a dual quaternion (8,), through the library's own matrix form [[1, 0], [d, R]]."""
    from rational_linkages import DualQuaternion

    m = np.asarray(DualQuaternion(np.asarray(dq_array, dtype=np.float64)).dq2matrix(), dtype=np.float64)
    return m[1:4, 1:4], m[1:4, 0]


def _compose(a, b):
    return a[0] @ b[0], a[0] @ b[1] + a[1]


def _move(pose, line):
    (rot, d), (p, u) = pose, line
    return rot @ p + d, rot @ u


def _axis(h: np.ndarray):
    """The axis (point, unit direction) of the rotation factor t - h, read at its half-turn t = h0."""
    rot, d = _pose(np.r_[h[0], np.zeros(7)] - h)
    values, vectors = np.linalg.eig(rot)
    u = np.real(vectors[:, np.argmin(np.abs(values - 1.0))])
    p = np.linalg.lstsq(np.eye(3) - rot, d, rcond=None)[0]
    return p, u / np.linalg.norm(u)


def _feet(la, lb):
    """Feet of the common normal of two lines, on a and on b."""
    (pa, ua), (pb, ub) = la, lb
    c, r = ua @ ub, pb - pa
    den = 1.0 - c * c
    if den < 1e-12:
        raise ValueError("two joint axes are parallel: not a Bennett linkage")
    s = (r @ ua - c * (r @ ub)) / den
    t = (c * (r @ ua) - r @ ub) / den
    return pa + s * ua, pb + t * ub


def nearest_distances(design, points) -> np.ndarray:
    """Distance (M,) from each point (M, 3) to the design's curve: the shared scorer's nearest point at each of
    :data:`DENSE_SAMPLES` (the last only if needed), the least kept; in blocks of 16 points."""
    from ocon_env import path as P

    points = np.asarray(points, dtype=np.float64)
    rho = float(P.waypoint_radius(points)) if len(points) > 1 else 1.0
    best = np.full(len(points), np.inf)
    for k, n in enumerate(DENSE_SAMPLES):
        if k == len(DENSE_SAMPLES) - 1 and np.all(best <= 1e-12 * rho):
            break
        for i in range(0, len(points), 16):
            res = P.fit(design, points[i : i + 16], "free", "world", n_samples=n).residuals
            best[i : i + 16] = np.minimum(best[i : i + 16], np.linalg.norm(res, axis=-1))
    return best


def dense_fit(design, waypoints) -> float:
    """The relative fit (DESIGN.md section 8) with :func:`nearest_distances`."""
    from ocon_env import path as P

    d = nearest_distances(design, waypoints)
    return float(np.sqrt(np.mean(d**2)) / P.waypoint_radius(waypoints))


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def design_from_lines(j1, j2, j3, j4, point):
    """Our Design from the four joint axes of a Bennett linkage in one configuration and the traced point there.

    Args:
        j1, j2, j3, j4: (point, unit direction) of the joint axes in loop order, in world coordinates: 1 and 4
            fixed (the ground link joins them), 2 and 3 on the coupler.
        point: (3,) the traced point in that configuration.

    Returns:
        (design, mismatch): of the 4 choices of the signs of the axes 1 and 2 (module docstring), the Design
        whose joint-3 axis at that configuration lies closest to ``j3`` (position / scale plus direction,
        ``mismatch``: round-off for the right one), or (None, inf) if none passes Gate 1.
    """
    from ocon_env import kinematics as K
    from ocon_env import path as P

    origin, foot4 = _feet(j1, j4)
    foot1, foot2 = _feet(j1, j2)
    a23, a12 = float(np.linalg.norm(origin - foot4)), float(np.linalg.norm(foot2 - foot1))
    scale = a12 + a23
    a12n = a12 / scale
    x1 = _unit(foot2 - foot1)
    best, best_mismatch = None, math.inf
    for sign1, sign2 in itertools.product((1.0, -1.0), repeat=2):
        z0 = sign1 * j1[1]
        x0 = _unit(origin - foot4 - ((origin - foot4) @ z0) * z0)
        rot = np.stack([x0, np.cross(z0, x0), z0], 1)
        theta1 = math.atan2(rot[:, 1] @ x1, x0 @ x1)
        z1 = sign2 * j2[1]
        alpha12 = math.atan2(np.cross(z0, z1) @ x1, z0 @ z1)
        try:
            P.Design(a12n, alpha12)  # Gate 1 (a pair on its boundary can miss it by round-off)
        except ValueError:
            continue
        o2 = K.coupler_positions(theta1, a12n, alpha12)  # joint 3, base frame, normalized units
        frame = np.stack([K.coupler_positions(theta1, a12n, alpha12, e) - o2 for e in np.eye(3)], 1)
        joint3, axis3 = scale * rot @ o2 + origin, rot @ frame[:, 2]
        mismatch = float(
            np.linalg.norm(np.cross(joint3 - j3[0], j3[1])) / scale + np.linalg.norm(np.cross(axis3, j3[1]))
        )
        if mismatch < best_mismatch:
            q = frame.T @ (rot.T @ (point - origin) / scale - o2)
            best, best_mismatch = P.Design(a12n, alpha12, scale, q, rot, origin), mismatch
    return best, best_mismatch


def _curve(coeffs: np.ndarray, t) -> np.ndarray:
    """The motion's moving-frame origin at parameter(s) t, (..., 3)."""
    return np.array([_pose([np.polyval(row, ti) for row in coeffs])[1] for ti in np.atleast_1d(t)])


def peer_rational_linkages(waypoints) -> dict:
    """rational-linkages' 5-point interpolation, factorized into a Bennett linkage, as our Design, scored.

    Args:
        waypoints: (5, 3) world points.

    Returns:
        dict with ``fit`` (relative, :func:`dense_fit`; nan on failure), ``wall_s`` (interpolation,
        factorization and conversion; not the import, not the scoring), ``design`` (an
        ``ocon_env.path.Design`` or None), ``message`` ("" on success; the reason otherwise, e.g.
        :data:`NOT_INSTALLED`), and ``peer_s`` (the library's two steps alone), ``fit_default`` (the shared
        scorer at its 64 samples), ``conversion_error`` and ``compactness`` (largest link / rho) when a
        design came out.

    Raises:
        ValueError: waypoints not a finite (5, 3) array.
    """
    w = np.asarray(waypoints, dtype=np.float64)
    if w.shape != (5, 3) or not np.all(np.isfinite(w)):
        raise ValueError(f"the 5-point peer takes a finite (5, 3) array of waypoints, got shape {w.shape}")
    out = {"fit": math.nan, "wall_s": math.nan, "design": None, "message": ""}
    if not available():
        out["message"] = NOT_INSTALLED
        return out
    from rational_linkages import MotionInterpolation, PointHomogeneous

    from ocon_env import path as P

    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            motion = MotionInterpolation.interpolate([PointHomogeneous(np.r_[1.0, p]) for p in w])
            first, second = motion.factorize()
        out["peer_s"] = time.perf_counter() - t0
        coeffs = np.asarray(motion.coeffs, dtype=np.float64)  # (8, 3): the dual quaternion's polynomials
        base = _pose(coeffs[:, 0])
        one = np.r_[_T_CONFIG, np.zeros(7)]
        point = _curve(coeffs, _T_CONFIG)[0]
        best, best_mismatch = None, math.inf
        for fa, fb in ((first, second), (second, first)):  # the loop from either fixed axis
            h1, h2 = (np.asarray(a.array(), dtype=np.float64) for a in fa.dq_axes)
            k1, k2 = (np.asarray(a.array(), dtype=np.float64) for a in fb.dq_axes)
            j1, j4 = _move(base, _axis(h1)), _move(base, _axis(k1))
            j2 = _move(_compose(base, _pose(one - h1)), _axis(h2))
            j3 = _move(_compose(base, _pose(one - k1)), _axis(k2))
            design, mismatch = design_from_lines(j1, j2, j3, j4, point)
            if mismatch < best_mismatch:
                best, best_mismatch = design, mismatch
        out["wall_s"] = time.perf_counter() - t0
    except Exception as err:  # a third-party failure is the peer's result, not ours
        out["wall_s"] = time.perf_counter() - t0
        out["message"] = f"rational-linkages failed: {type(err).__name__}: {err}"
        return out
    if best is None:
        out["message"] = "no valid Design from the factorization (Gate 1 failed on every sign choice)"
        return out
    rho = float(P.waypoint_radius(w))
    phi = np.linspace(-math.pi, math.pi, _CURVE_CHECK, endpoint=False) + math.pi / _CURVE_CHECK
    own = _curve(coeffs, np.tan(0.5 * phi))
    out.update(
        fit=dense_fit(best, w),
        design=best,
        fit_default=float(P.fit(best, w, "free", "world").fit),
        conversion_error=float(np.max(nearest_distances(best, own)) / rho),
        axis_mismatch=best_mismatch,
        compactness=best.scale * max(best.a12, best.a23) / rho,
    )
    return out


def measure(n_problems: int = 10, seed: int = 0) -> dict:
    """The peer on ``n_problems`` generated N = 5 problems (``ocon_env.path_data.generate``): per-problem rows
    and the summary (solved at fit <= 1e-9 and <= 1e-6, median fit, median time)."""
    from ocon_env import path_data as PD

    if available():  # the import (about 1 s: sympy) is not the peer's per-problem time
        import rational_linkages  # noqa: F401

    probs = PD.generate(n_problems=n_problems, n_waypoints=5, seed=seed)
    rows = []
    for i in range(n_problems):
        r = peer_rational_linkages(probs.waypoints[i])
        rows.append({k: v for k, v in r.items() if k != "design"})
        rows[-1]["problem"] = i
    fits = np.array([r["fit"] for r in rows])
    ok = np.isfinite(fits)
    summary = {
        "problems": n_problems,
        "seed": seed,
        "solved_1e-9": int(np.sum(fits[ok] <= 1e-9)),
        "solved_1e-6": int(np.sum(fits[ok] <= 1e-6)),
        "median_fit": float(np.median(fits)) if ok.all() else math.nan,
        "median_wall_s": float(np.median([r["wall_s"] for r in rows])),
        "median_peer_s": float(np.median([r.get("peer_s", math.nan) for r in rows])),
        "max_conversion_error": max((r.get("conversion_error", math.nan) for r in rows), default=math.nan),
        "median_compactness": float(np.median([r.get("compactness", math.nan) for r in rows])),
        "messages": sorted({r["message"] for r in rows if r["message"]}),
    }
    return {"summary": summary, "rows": rows}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problems", type=int, default=10, help="generated N = 5 problems (default: 10)")
    ap.add_argument("--seed", type=int, default=0, help="generator seed (default: 0)")
    ap.add_argument("--json", default=None, help="also write the rows and summary to this JSON file")
    ns = ap.parse_args(argv)
    if not available():
        print(f"rational-linkages: {NOT_INSTALLED}")
        return 0
    record = measure(ns.problems, ns.seed)
    for r in record["rows"]:
        extra = f"  {r['message']}" if r["message"] else ""
        print(
            f"problem {r['problem']}: fit {r['fit']:.2e} (64 samples: {r.get('fit_default', math.nan):.2e}), "
            f"{r['wall_s']:.2f} s, conversion {r.get('conversion_error', math.nan):.1e}, "
            f"compactness {r.get('compactness', math.nan):.3g}{extra}"
        )
    print(json.dumps(record["summary"], indent=1))
    if ns.json:
        with open(ns.json, "w") as fh:
            json.dump(record, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
