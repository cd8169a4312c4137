"""Bricard 6R linkages (DESIGN.md section 11): line-symmetric and plane-symmetric, kinematics by continuation.

Neither type has a reliable closed form, so a shape's motion is traced once by arc-length continuation
(:mod:`.continuation`) and cached; every configuration returned is Newton-polished onto the loop.

Conditions, in the convention of section 11 (link j from axis j to axis j + 1):

- ``bricard-line`` (a half-turn about a line maps axis i to axis i + 3): a_i = a_{i+3}, alpha_i = alpha_{i+3},
  d_i = d_{i+3}. Shape x = (a2, a3, alpha1, alpha2, alpha3, d1, d2, d3), scale a1 + a2 + a3 = 1
  (a1 = 1 - a2 - a3).
- ``bricard-plane`` (a mirror plane holds axes 1 and 4, maps axis 2 to 6 and 3 to 5): rows
  (a1, alpha1, 0), (a2, alpha2, d2), (a3, alpha3, d3), (a3, -alpha3, 0), (a2, -alpha2, -d3), (a1, -alpha1, -d2).
  Shape x = (a2, a3, alpha1, alpha2, alpha3, d2, d3), scale a1 + a2 + a3 = 1.

Shapes are sampled by geometry (random lines and a half-turn, or a mirror), so each sample is assembled;
the D-H table is read off the axes (:func:`dh_from_axes`) and the conditions checked there.

The input is joint 1 (index 0), which need not turn fully. ``joint_angles(x, theta)`` is defined on
the traced cycle of the branch found from x alone (:meth:`Bricard.cycle`: the first of a fixed list
of symmetric guesses that Levenberg-Marquardt brings onto a one-dimensional branch): the cycle is started at its
minimum of the (unwrapped) input psi and oriented so that psi's net change over one cycle is
2 pi w >= 0 (w = 0: the input rocks; then oriented so that joint 2 increases leaving the minimum).
theta is taken as psi_min + ((theta - psi_min) mod 2 pi) and the configuration is the first point of
the cycle, after its start, where the input reaches it: cubic Hermite interpolation between traced
points on their tangents, then Newton with the input held (a configuration that does not close to 1e-12 after 12 steps is NaN:
none did in the tests). On a rocking input that is the ascending half of the cycle, and an
input beyond its range (``input_range``) gives NaN. An input that turns fully but turns back on the
way, or turns twice per cycle (measured on plane-symmetric samples), has several configurations at
some angles; the first-crossing rule picks one, and is discontinuous at psi_min (mod 2 pi) when the
winding is not 1. The sampler (``sample``) draws only shapes whose input is a crank (turns once per
cycle, never back: one configuration per angle, continuous; the paper's protocol drives the input
through one revolution); ``sample_with_counts(..., crank=False)`` draws every assembled, mobile shape
and counts the rest. Measured (seed 2, 24 kept): of the traced line-symmetric draws 21 % are cranks and
78 % rock; of the plane-symmetric ones 4.7 % are cranks, 78 % rock and 17 % turn back or twice.
``torch_trace`` is differentiable in x through one Gauss-Newton step of the closure in torch.
"""

from __future__ import annotations

from collections import OrderedDict
from itertools import product

import numpy as np

from .._checks import as_finite, positive_int
from .base import Mechanism, ShapeSpace
from .continuation import Cycle, closure, correct, find_start, tangent, trace_cycles

TWO_PI = 2.0 * np.pi
_PARALLEL = 1e-3  # |sin alpha| below this: two consecutive axes (nearly) parallel, the D-H table degenerates
_SAMPLE_PARALLEL = 0.05  # the sampler's stricter bound: keeps drawn linkages away from parallel axes
_SAMPLE_MIN_A = 0.05  # sampler: every link length >= 5 % of a1 + a2 + a3 (no nearly intersecting axes)
_SAMPLE_MAX_D = 2.0  # sampler: |d| <= 2 (a1 + a2 + a3): well-proportioned linkages
_NEAR_RIGID = (
    1e-3  # sigma_5 / sigma_1 of the closure Jacobian below this at the start: near-rigid or near a bifurcation
)
_CACHE = 4096  # traced cycles kept per family (a cycle is ~100 points)


def dh_from_axes(points: np.ndarray, dirs: np.ndarray):
    """The D-H table, configuration and base frame of a closed loop of joint axes, read off the lines.

    Args:
        points, dirs: (..., n, 3) a point and the direction of each axis, in loop order.

    Returns:
        (dh (..., n, 3) rows [a_j, alpha_j, d_j], joints (..., n), base (..., 4, 4)): with frame 0 = base,
        ``base @ F_j`` has its z on axis j + 1 and origin at the foot of common normal j there.
    """
    z1 = dirs / np.linalg.norm(dirs, axis=-1, keepdims=True)
    p2, z2 = np.roll(points, -1, -2), np.roll(z1, -1, -2)
    w = points - p2
    b, d, e = (z1 * z2).sum(-1), (z1 * w).sum(-1), (z2 * w).sum(-1)
    den = 1.0 - b * b  # sin^2 alpha > 0 off parallel axes
    foot_a = points + ((b * e - d) / den)[..., None] * z1  # common normal j on axis j
    foot_b = p2 + ((e - b * d) / den)[..., None] * z2  # ... and on axis j + 1
    a = np.linalg.norm(foot_b - foot_a, axis=-1)
    x = (foot_b - foot_a) / a[..., None]
    alpha = np.arctan2((np.cross(z1, z2) * x).sum(-1), b)
    x_prev, b_prev = np.roll(x, 1, -2), np.roll(foot_b, 1, -2)
    offset = ((foot_a - b_prev) * z1).sum(-1)
    joints = np.arctan2((np.cross(x_prev, x) * z1).sum(-1), (x_prev * x).sum(-1))
    base = np.zeros(points.shape[:-2] + (4, 4))
    base[..., :3, 0], base[..., :3, 2] = x_prev[..., 0, :], z1[..., 0, :]
    base[..., :3, 1] = np.cross(z1[..., 0, :], x_prev[..., 0, :])
    base[..., :3, 3], base[..., 3, 3] = b_prev[..., 0, :], 1.0
    return np.stack([a, alpha, offset], -1), joints, base


def sampler_rejects(dh: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The sampler's geometric rejections of D-H tables (..., 6, 3): (parallel axes: some |sin alpha| < 0.05,
    out of proportion: some a_j < 0.05 or |d_j| > 2 in units of a1 + a2 + a3). Inside, the read-off is
    well conditioned: 1 / sin^2 alpha <= 400 bounds the growth of round-off in the common normals."""
    par = np.any(np.abs(np.sin(dh[..., 1])) < _SAMPLE_PARALLEL, -1)
    sc = dh[..., :, [0, 2]] / dh[..., :3, 0].sum(-1)[..., None, None]
    prop = np.any(sc[..., 0] < _SAMPLE_MIN_A, -1) | np.any(np.abs(sc[..., 1]) > _SAMPLE_MAX_D, -1)
    return par, prop


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _lines(rng, shape):
    return rng.uniform(-1.0, 1.0, shape + (3,)), _unit(rng.normal(size=shape + (3,)))


def line_symmetric_axes(rng, n: int):
    """Three random lines and their images under a half-turn about a random line: (points, dirs) (n, 6, 3)."""
    p, z = _lines(rng, (n, 3))
    c, u = _lines(rng, (n, 1))
    rot = 2.0 * u[..., :, None] * u[..., None, :] - np.eye(3)  # the half-turn about u
    return (np.concatenate([p, c + np.einsum("bkij,bkj->bki", rot, p - c)], 1),
            np.concatenate([z, np.einsum("bkij,bkj->bki", rot, z)], 1))  # fmt: skip


def plane_symmetric_axes(rng, n: int):
    """Axes 1 and 4 random lines in a random plane, 2 and 3 random, 6 and 5 their mirror images."""
    c, nu = _lines(rng, (n, 1))
    mirror = np.eye(3) - 2.0 * nu[..., :, None] * nu[..., None, :]

    def in_plane():
        p, z = _lines(rng, (n, 1))
        return p - ((p - c) * nu).sum(-1, keepdims=True) * nu, _unit(z - (z * nu).sum(-1, keepdims=True) * nu)

    (p1, z1), (p4, z4), (p23, z23) = in_plane(), in_plane(), _lines(rng, (n, 2))
    pm, zm = c + np.einsum("bkij,bkj->bki", mirror, p23 - c), np.einsum("bkij,bkj->bki", mirror, z23)
    return np.concatenate([p1, p23, p4, pm[:, ::-1]], 1), np.concatenate([z1, z23, z4, zm[:, ::-1]], 1)


class Bricard(Mechanism):
    """A Bricard 6R type (``kind`` "line" or "plane"); see the module docstring for x and the cycle convention."""

    n_joints = 6
    input_joint = 0
    # The tracked point (the data's and envs' protocol): the joint on axis 4 (origin of frame 3), opposite
    # the input's axis 1 in the loop, three links from the ground either way. Links 1-3 place it and the
    # closure through links 4-6 sets theta_2, theta_3, so every shape parameter moves it (measured: a 1e-3
    # change of any one moves the features by > 1e-6, tests/test_bricard_data.py). Axis 2's joint (frame 1)
    # would see only the input, a1 and d1.
    coupler_link = 3
    protocol_point = (0.0, 0.0, 0.0)

    def __init__(self, kind: str):
        if kind not in ("line", "plane"):
            raise ValueError(f"Bricard kind must be 'line' or 'plane', got {kind!r}")
        self.kind = kind
        self.name = f"bricard-{kind}"
        ds = ("d1", "d2", "d3") if kind == "line" else ("d2", "d3")
        names = ("a2", "a3", "alpha1", "alpha2", "alpha3", *ds)
        self.shape_space = ShapeSpace(
            names=names,
            low=(0.0, 0.0, -np.pi, -np.pi, -np.pi) + (-_SAMPLE_MAX_D,) * len(ds),
            high=(1.0, 1.0, np.pi, np.pi, np.pi) + (_SAMPLE_MAX_D,) * len(ds),
            is_angle=(False, False, True, True, True) + (False,) * len(ds),
            scale="a1 + a2 + a3 = 1",
        )
        self._cycles: OrderedDict[bytes, Cycle | None] = OrderedDict()
        if kind == "line":  # symmetric guesses (u, v, w, u, v, w): the mobile branch is the symmetric one
            self._guesses = np.array([(u, v, w, u, v, w) for u, v, w in product((0.5, 2.5, -0.5, -2.5), repeat=3)])
        else:  # (t1, u, v, t4, v, u)
            self._guesses = np.array([(t, u, v, s, v, u) for t, u, v, s in product((0.5, 2.5, -0.5, -2.5), repeat=4)])

    # -- shape and table --------------------------------------------------------------------------

    def _a1(self, x):
        return 1.0 - x[..., 0] - x[..., 1]

    def _cheap_ok(self, x) -> np.ndarray:
        ok = (x[..., 0] > 0) & (x[..., 1] > 0) & (self._a1(x) > 0)
        for k in (2, 3, 4):
            ok &= np.abs(np.sin(x[..., k])) > _PARALLEL
        return ok

    def _require(self, x) -> np.ndarray:
        x = self.check_shape(x)
        ok = self._cheap_ok(x)
        if not np.all(ok):
            bad = np.atleast_2d(x)[~np.atleast_1d(ok)][0]
            raise ValueError(
                f"{int(np.size(ok) - np.count_nonzero(ok))} infeasible {self.name} shape(s), first "
                f"{tuple(float(v) for v in bad)}: a2, a3 and a1 = 1 - a2 - a3 must be positive and no two "
                f"consecutive axes parallel"
            )
        return x

    def dh(self, x) -> np.ndarray:
        x = self._require(x)
        a1, a2, a3 = self._a1(x), x[..., 0], x[..., 1]
        al1, al2, al3 = x[..., 2], x[..., 3], x[..., 4]
        if self.kind == "line":
            d1, d2, d3 = x[..., 5], x[..., 6], x[..., 7]
            rows = [(a1, al1, d1), (a2, al2, d2), (a3, al3, d3)] * 2
        else:
            d2, d3 = x[..., 5], x[..., 6]
            zero = np.zeros_like(a1)
            rows = [(a1, al1, zero), (a2, al2, d2), (a3, al3, d3), (a3, -al3, zero), (a2, -al2, -d3), (a1, -al1, -d2)]
        return np.stack([np.stack(r, -1) for r in rows], -2)

    def shape_of_dh(self, dh: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(x (..., k), condition error (...)) from a D-H table read off geometry, scaled to a1 + a2 + a3 = 1:
        the error is max |dh - self.dh(x)| (0 up to round-off when the table meets the type's condition)."""
        dh = np.asarray(dh, dtype=np.float64)
        scale = dh[..., :3, 0].sum(-1)
        sc = dh * np.array([1.0, 0.0, 1.0]) / scale[..., None, None] + dh * np.array([0.0, 1.0, 0.0])
        if self.kind == "line":
            x = np.concatenate([sc[..., 1:3, 0], sc[..., :3, 1], sc[..., :3, 2]], -1)
        else:
            x = np.concatenate([sc[..., 1:3, 0], sc[..., :3, 1], sc[..., 1:3, 2]], -1)
        ok = self._cheap_ok(x)
        err = np.full(x.shape[:-1], np.inf)
        if ok.any():
            diff = np.angle(np.exp(1j * (sc[ok] - self.dh(x[ok]))))  # twists compared mod 2 pi
            diff[..., [0, 2]] = (sc[ok] - self.dh(x[ok]))[..., [0, 2]]
            err[ok] = np.abs(diff).max(axis=(-1, -2))
        return x, err

    def feasible(self, x) -> np.ndarray:
        """A positive, non-parallel table whose loop assembles on a traced, closed one-dimensional branch."""
        x = self.check_shape(x)
        ok = self._cheap_ok(x)
        flat, okf = x.reshape(-1, x.shape[-1]), ok.reshape(-1)
        if okf.any():
            cycles = self.cycles(flat[okf])
            okf = okf.copy()
            okf[okf] = [c is not None for c in cycles]
        return okf.reshape(ok.shape)

    # -- the traced motion --------------------------------------------------------------------------

    def cycles(self, x, *, progress: bool = False) -> list[Cycle | None]:
        """The traced cycle of each shape (n, k) in the convention of the module docstring (None: no
        mobile branch was found or the trace did not close), traced in one batch for the uncached ones."""
        x = self._require(np.atleast_2d(x))
        keys = [row.tobytes() for row in x]
        todo = {}
        for i, key in enumerate(keys):
            if key not in self._cycles and key not in todo:
                todo[key] = i
        if todo:
            rows = x[list(todo.values())]
            dh = self.dh(rows)
            q0, found = find_start(dh, self._guesses)
            traced: list[Cycle | None] = [None] * len(rows)
            if found.any():
                idx = np.flatnonzero(found)
                for k, c in zip(idx, trace_cycles(dh[found], q0[found], progress=progress), strict=True):
                    traced[k] = _oriented(c, self.input_joint) if c.ok else None
            for key, c in zip(todo, traced, strict=True):
                self._cycles[key] = c
        out = [self._cycles[k] for k in keys]  # read before evicting: a cached key of this call may be the oldest
        while len(self._cycles) > _CACHE:
            self._cycles.popitem(last=False)
        return out

    def cycle(self, x) -> Cycle:
        """The traced cycle of one shape (k,): ``q`` (K + 1, 6) unwrapped from the input's minimum, ``s``
        its arc length, ``winding`` the joints' turns; ``ValueError`` if the shape has no traced branch."""
        c = self.cycles(np.asarray(x, dtype=np.float64).reshape(1, -1))[0]
        if c is None:
            raise ValueError(f"{self.name} shape {tuple(np.ravel(x))} has no traced mobile branch (see feasible)")
        return c

    def input_range(self, x) -> tuple[float, float, bool]:
        """(psi_min, psi_max, turns_fully) of the input over the cycle of one shape (unwrapped angles)."""
        c = self.cycle(x)
        psi = c.q[:, self.input_joint]
        return float(psi[0]), float(psi[:-1].max()), bool(c.winding[self.input_joint] != 0)

    def joint_angles(self, x, theta) -> np.ndarray:
        x = self._require(x)
        t = as_finite("theta", theta)
        shape = np.broadcast_shapes(x.shape[:-1], t.shape)
        xb = np.broadcast_to(x, shape + (x.shape[-1],)).reshape(-1, x.shape[-1])
        tb = np.broadcast_to(t, shape).reshape(-1)
        uniq, inv = np.unique(xb, axis=0, return_inverse=True)
        cycles = self.cycles(uniq)
        j0 = self.input_joint
        q = np.full((len(tb), self.n_joints), np.nan)
        for u, c in enumerate(cycles):
            if c is None:
                raise ValueError(f"{self.name} shape {tuple(uniq[u])} has no traced mobile branch (see feasible)")
            sel = np.flatnonzero(inv.reshape(-1) == u)
            psi = c.q[:, j0]
            rep = psi[0] + np.mod(tb[sel] - psi[0], TWO_PI)
            reach = np.maximum.accumulate(psi)
            i = np.searchsorted(reach, rep, side="left")
            inside = i < len(psi)
            i, sel, rep = np.maximum(i[inside], 1), sel[inside], rep[inside]
            lo, hi = c.q[i - 1], c.q[i]
            f = ((rep - psi[i - 1]) / np.where(psi[i] > psi[i - 1], psi[i] - psi[i - 1], 1.0))[:, None]
            f = np.clip(f, 0.0, 1.0)
            ds = (c.s[i] - c.s[i - 1])[:, None]  # cubic Hermite on the tangents: the polish starts ~1e-5 off
            start = ((2 * f**3 - 3 * f**2 + 1) * lo + (f**3 - 2 * f**2 + f) * ds * c.tangent[i - 1]
                     + (-2 * f**3 + 3 * f**2) * hi + (f**3 - f**2) * ds * c.tangent[i])  # fmt: skip
            start[:, j0] = rep
            q[sel] = start
        live = np.isfinite(q[:, 0])
        if live.any():
            dh = self.dh(uniq)[inv.reshape(-1)[live]]
            polished, res, _ = correct(dh, q[live], None, iters=12, fixed=j0, want_jacobian=False)
            polished[res > 1e-12] = np.nan  # the contract: every configuration returned closes to 1e-12
            q[live] = polished
            live = np.isfinite(q[:, 0])
        q = np.angle(np.exp(1j * q))
        q[:, j0] = np.where(live, tb, np.nan)
        return q.reshape(shape + (self.n_joints,))

    def joint_rates(self, x, theta) -> np.ndarray:
        """The closure Jacobian's null vector scaled to the input's entry 1 (infinite at a turning point)."""
        q = self.joint_angles(x, theta)
        flat = q.reshape(-1, self.n_joints)
        out = np.full_like(flat, np.nan)
        live = np.isfinite(flat[:, 0])
        if live.any():
            x = self._require(x)
            shape = q.shape[:-1]
            xb = np.broadcast_to(x, shape + (x.shape[-1],)).reshape(-1, x.shape[-1])[live]
            t, _ = tangent(closure(self.dh(xb), flat[live])[1])
            out[live] = t / t[:, self.input_joint, None]
        return out.reshape(q.shape)

    def torch_trace(self, x, theta, point=None):
        """Differentiable twin of :meth:`trace` at the coupler link: torch x (..., k), theta (F,) -> (..., F, 3).

        The joint angles come from the numpy continuation (no gradient); one Gauss-Newton step of the
        closure, taken in torch with the shape differentiable, then moves them by the residual's ~1e-15 in
        value while giving them the implicit-function derivative d q / d x = -J^+ d r / d x exactly (the
        step's Jacobian at a solution), with J the closure Jacobian in the five other joints.
        """
        import torch

        from .torch_chain import dh_transform, trace

        xn = x.detach().cpu().numpy()
        tn = theta.detach().cpu().numpy()
        q = self.joint_angles(xn[..., None, :], tn)  # (..., F, 6)
        dh = np.broadcast_to(self.dh(xn)[..., None, :, :], q.shape[:-1] + (6, 3))
        _, jac = closure(dh, q)
        others = [j for j in range(self.n_joints) if j != self.input_joint]
        jr = jac[..., others]  # (..., F, 12, 5)
        jrt = np.swapaxes(jr, -1, -2)
        pinv = np.linalg.solve(jrt @ jr, jrt)  # (..., F, 5, 12): rank 5 off the input's turning points
        dh_t = self._torch_dh(x).unsqueeze(-3)  # (..., 1, 6, 3)
        q_t = torch.as_tensor(q, dtype=x.dtype)
        q_t = torch.cat([q_t[..., : self.input_joint], theta.expand(q_t.shape[:-1])[..., None],
                         q_t[..., self.input_joint + 1 :]], -1)  # fmt: skip
        t = dh_transform(q_t, dh_t[..., 0], dh_t[..., 1], dh_t[..., 2])  # (..., F, 6, 4, 4)
        end = t[..., 0, :, :]
        for j in range(1, self.n_joints):
            end = end @ t[..., j, :, :]
        r = (end[..., :3, :] - torch.eye(4, dtype=x.dtype)[:3]).reshape(end.shape[:-2] + (12,))
        step = (torch.as_tensor(pinv, dtype=x.dtype) @ r.unsqueeze(-1)).squeeze(-1)  # (..., F, 5)
        moved = q_t.clone()
        moved[..., others] = q_t[..., others] - step
        point = torch.zeros(3, dtype=x.dtype) if point is None else torch.as_tensor(point, dtype=x.dtype)
        return trace(dh_t, moved, point, self.coupler_link)

    def _torch_dh(self, x):
        """Torch twin of :meth:`dh` (the same rows, differentiable in x)."""
        import torch

        a1, a2, a3 = 1.0 - x[..., 0] - x[..., 1], x[..., 0], x[..., 1]
        al1, al2, al3 = x[..., 2], x[..., 3], x[..., 4]
        if self.kind == "line":
            d1, d2, d3 = x[..., 5], x[..., 6], x[..., 7]
            rows = [(a1, al1, d1), (a2, al2, d2), (a3, al3, d3)] * 2
        else:
            d2, d3 = x[..., 5], x[..., 6]
            zero = torch.zeros_like(a1)
            rows = [(a1, al1, zero), (a2, al2, d2), (a3, al3, d3), (a3, -al3, zero), (a2, -al2, -d3), (a1, -al1, -d2)]
        return torch.stack([torch.stack(r, -1) for r in rows], -2)

    # -- sampling -----------------------------------------------------------------------------------

    def sample_with_counts(self, rng, n: int, *, crank: bool = True, progress: bool = False):
        """``n`` shapes drawn by geometry, with the count of every rejection: (x (n, k), counts dict).

        Each round draws axes (:func:`line_symmetric_axes` / :func:`plane_symmetric_axes`), reads the
        D-H table off them, checks the type's condition (``condition`` counts violations beyond 1e-9:
        round-off in the read-off is ~1e-15 of the O(1) geometry), and rejects parallel axes
        (|sin alpha| < 0.05), short links (a_j < 0.05), long offsets (|d| > 2), near-rigid starts
        (sigma_5 / sigma_1 < 1e-3 at the drawn configuration), traces that do not close and, with
        ``crank``, inputs that are not a crank (:func:`is_crank`): those that rock (``rocking_input``) and
        those that turn fully but turn back on the way or turn more than once per cycle (``input_turns_back``).
        """
        rng = np.random.default_rng(rng)
        n = positive_int("n", n)
        draw = line_symmetric_axes if self.kind == "line" else plane_symmetric_axes
        counts = dict(
            drawn=0,
            condition=0,
            parallel=0,
            proportions=0,
            near_rigid=0,
            not_traced=0,
            rocking_input=0,
            input_turns_back=0,
        )
        out = np.empty((0, self.shape_space.size))
        while len(out) < n:
            m = 2 * (n - len(out)) + 8
            counts["drawn"] += m
            dh, q, _ = dh_from_axes(*draw(rng, m))
            x, err = self.shape_of_dh(dh)
            keep = err <= 1e-9
            counts["condition"] += int(np.count_nonzero(~keep & np.isfinite(err)))
            par, prop = sampler_rejects(dh)
            counts["parallel"] += int(np.count_nonzero(keep & par))
            keep &= ~par
            counts["proportions"] += int(np.count_nonzero(keep & prop))
            keep &= ~prop
            if keep.any():
                _, s = tangent(closure(dh[keep], q[keep])[1])
                rigid = s[:, -2] < _NEAR_RIGID * s[:, 0]
                counts["near_rigid"] += int(np.count_nonzero(rigid))
                keep[np.flatnonzero(keep)[rigid]] = False
            xs = x[keep]
            if len(xs):
                cycles = self.cycles(xs, progress=progress)
                traced = np.array([c is not None for c in cycles])
                counts["not_traced"] += int(np.count_nonzero(~traced))
                if crank:
                    j0 = self.input_joint
                    turns = np.array([c is not None and c.winding[j0] != 0 for c in cycles])
                    cranks = np.array([c is not None and is_crank(c, j0) for c in cycles])
                    counts["rocking_input"] += int(np.count_nonzero(traced & ~turns))
                    counts["input_turns_back"] += int(np.count_nonzero(traced & turns & ~cranks))
                    traced &= cranks
                out = np.concatenate([out, xs[traced]])
        counts["kept"] = n
        return out[:n], counts

    def sample(self, rng, n: int) -> np.ndarray:
        """``n`` shapes by geometry whose input is a crank (:meth:`sample_with_counts`)."""
        return self.sample_with_counts(rng, n)[0]


def _oriented(c: Cycle, j0: int) -> Cycle:
    """The cycle restarted at its input minimum and oriented as the module docstring says."""
    k = len(c.q) - 1
    shift = TWO_PI * c.winding
    m = int(np.argmin(c.q[:k, j0]))
    q = np.concatenate([c.q[m:k], c.q[: m + 1] + shift])
    t = np.concatenate([c.tangent[m:k], c.tangent[: m + 1]])
    wind = c.winding.copy()
    rising = c.winding[j0] > 0 or (c.winding[j0] == 0 and q[1, (j0 + 1) % q.shape[1]] >= q[0, (j0 + 1) % q.shape[1]])
    if not rising:
        q, t = q[::-1] - q[-1] + q[0], -t[::-1]
        wind = -wind
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(q, axis=0), axis=-1))])
    return Cycle(q, s, wind, True, t)


def is_crank(c: Cycle, j0: int) -> bool:
    """Whether joint j0 is a crank on the cycle: it turns once (winding 1) and never turns back (its tangent
    entry keeps its sign at every traced point), so each input angle has exactly one configuration."""
    return bool(abs(c.winding[j0]) == 1 and np.all(c.tangent[:, j0] * c.winding[j0] > 0))


BRICARD_LINE = Bricard("line")
BRICARD_PLANE = Bricard("plane")

__all__ = [
    "BRICARD_LINE",
    "BRICARD_PLANE",
    "Bricard",
    "dh_from_axes",
    "is_crank",
    "sampler_rejects",
    "line_symmetric_axes",
    "plane_symmetric_axes",
]
