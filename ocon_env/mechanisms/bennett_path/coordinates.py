"""Bennett's Gate-1-safe path coordinates: the map that path synthesis's LM and searches work in.

A design vector x (12,) (``ocon_env.path.Design.as_vector``: a12, alpha12, log scale, coupler point,
rotation vector, translation) is reached from coordinates z (12,) that never leave Gate 1:

    a12 = sigmoid(u),  alpha12 = asin(c sin v)  or  pi - asin(c sin v),  c = min(1, a12 / a23),

which reaches every feasible (a12, alpha12) (|sin alpha12| <= a12 / a23, DESIGN.md section 2) on one of
the two branches (the twins). The other ten coordinates are the design vector's own. For a12 >= a23
(u >= 0) the two arcs meet at alpha12 = +-pi/2, where each branch folds back (alpha12 = asin(sin v)
turns round at v = +-pi/2, |cos v| = 0): :func:`fold_nearness` says how near a row is, and an LM hook
(``agents.path_coordinates.FoldCrossing``) lets it cross there to the twin branch.

``agents.path_coordinates`` reads these through ``mechanisms.get("bennett").path_kernel``.
"""

from __future__ import annotations

import math

import numpy as np

GATE1_INSIDE = 1.0 - 1e-9
"""Relative margin inside Gate 1 where it binds (a12 < a23): covers sin(pi - x)'s rounding at a12 >= 1e-6.
For a12 >= a23 every alpha12 is feasible and c = 1 (no margin), so the two arcs meet at +-pi/2."""
A12_MIN = 1e-6
"""a12 is kept in [A12_MIN, 1 - A12_MIN] (the logit's range in float64, and Gate 1's margin above)."""

SEARCH_SHAPE_LOW = (-3.0, -math.pi)
SEARCH_SHAPE_HIGH = (3.0, math.pi)
"""The global searches' box on the shape coordinates (u, v): u in [-3, 3] (a12 in [0.047, 0.953]),
v in [-pi, pi]."""
SEARCH_BRANCH = (0.0, 1.0)
"""The branch of alpha12 as a search coordinate in [0, 1] (< 0.5: the principal arc)."""


def gate1_factor(a12):
    """c(a12) of the module docstring: a12 / a23 x :data:`GATE1_INSIDE` below a23, 1 from a23 on."""
    a23 = 1.0 - a12
    return np.where(a12 < a23, a12 / a23 * GATE1_INSIDE, 1.0)


def torch_gate1_factor(a12, inside: float):
    """Torch twin of :func:`gate1_factor` in the form the path prior was trained with: min(1, a12 / a23) x
    ``inside``, the margin on both sides of a23 (``ocon_net.path_prior`` keeps its own margin)."""
    import torch

    a23 = 1.0 - a12
    return torch.minimum(a12 / a23, torch.ones_like(a12)) * inside


def torch_twist23(a12, sin_alpha12, clamp: float):
    """Torch alpha23 = asin(a23 / a12 sin alpha12) (the Bennett ratio, principal branch), the ratio clamped to
    +-``clamp`` so gradients stay finite at Gate 1's boundary."""
    import torch

    a23 = 1.0 - a12
    return torch.asin((a23 / a12 * sin_alpha12).clamp(-clamp, clamp))


def shape_terms(u, v) -> tuple:
    """(a12, c, dc/da12, g = c sin v) of the Gate-1-safe coordinates, for arrays: the one formula."""
    a12 = np.clip(1.0 / (1.0 + np.exp(-np.clip(u, -700.0, 700.0))), A12_MIN, 1.0 - A12_MIN)
    a23 = 1.0 - a12
    c = gate1_factor(a12)
    dc = np.where(a12 < a23, GATE1_INSIDE / a23**2, 0.0)
    return a12, c, dc, np.clip(c * np.sin(v), -1.0, 1.0)


def branch_alpha12(g, principal):
    """alpha12 on the principal arc (cos >= 0) or its twin pi - alpha12."""
    return np.where(principal, np.arcsin(g), np.pi - np.arcsin(g))


def design_vectors(z, branch, *, jacobian: bool = False):
    """Design vectors x (..., 12) of Gate-1-safe coordinates z (..., 12) on ``branch`` (...) (0: the
    principal arc of alpha12, 1: its twin); with ``jacobian``, also d(a12, alpha12)/d(u, v) (..., 2, 2)
    (the only block of dx/dz that differs from the identity)."""
    z = np.asarray(z, dtype=np.float64)
    principal = np.asarray(branch) == 0
    u, v = z[..., 0], z[..., 1]
    a12, c, dc, g = shape_terms(u, v)
    x = z.copy()
    x[..., 0], x[..., 1] = a12, branch_alpha12(g, principal)
    if not jacobian:
        return x
    da = a12 * (1.0 - a12)
    root = np.sqrt(np.maximum(1.0 - g * g, 1e-24))
    sign = np.where(principal, 1.0, -1.0)
    jac = np.zeros(z.shape[:-1] + (2, 2))
    jac[..., 0, 0] = da
    jac[..., 1, 0] = sign * np.sin(v) * dc * da / root
    jac[..., 1, 1] = sign * c * np.cos(v) / root
    return x, jac


def coordinates(x) -> tuple[np.ndarray, np.ndarray]:
    """Gate-1-safe coordinates z (..., 12) and branch (...) of design vectors x (..., 12) (inverse of
    :func:`design_vectors`; a start outside Gate 1 lands on the nearest feasible twist)."""
    x = np.asarray(x, dtype=np.float64)
    a12 = np.clip(x[..., 0], A12_MIN, 1.0 - A12_MIN)
    branch = (np.cos(x[..., 1]) < 0.0).astype(np.int64)
    z = x.copy()
    z[..., 0] = np.log(a12 / (1.0 - a12))
    z[..., 1] = np.arcsin(np.clip(np.sin(x[..., 1]) / gate1_factor(a12), -1.0, 1.0))
    return z, branch


def design_vector_and_jacobian(z: np.ndarray, branch: int) -> tuple[np.ndarray, np.ndarray]:
    """One coordinate vector (12,) -> (x (12,), dx/dz (12, 12))."""
    x, jac = design_vectors(z, branch, jacobian=True)
    dxdz = np.eye(12)
    dxdz[:2, :2] = jac
    return x, dxdz


def random_shape_coordinates(rng: np.random.Generator) -> tuple[float, float]:
    """A random start's shape coordinates (u, v): a12 uniform in (0.05, 0.95), v uniform (two draws, in
    that order)."""
    a12 = rng.uniform(0.05, 0.95)
    return math.log(a12 / (1 - a12)), rng.uniform(-math.pi, math.pi)


def fold_nearness(z) -> tuple[np.ndarray, np.ndarray]:
    """(|cos v|, whether the arcs meet: a12 >= a23, u >= 0) of coordinate rows z (..., >= 2): rows with
    both a small |cos v| and True sit at a fold of their alpha12 arc."""
    return np.abs(np.cos(z[..., 1])), z[..., 0] >= 0.0
