"""Goldberg5R.feasible (one stacked sine, about 10 numpy calls) gives the same mask as the written-out
rule it replaced, on 100,000 shapes, most of them at the rule's edges."""

import numpy as np
import pytest

from ocon_env.mechanisms.goldberg5r import _PARALLEL, GOLDBERG5R


def _reference(x: np.ndarray) -> np.ndarray:
    """The mask as first written: one sine per twist, the lengths a, c = sin / sin beta by division."""
    beta, alpha, gamma = x[..., 0], x[..., 1], x[..., 2]
    ok = np.abs(np.sin(beta)) > _PARALLEL
    safe = np.where(ok[..., None], x, 1.0)
    a, c = np.sin(safe[..., 1]) / np.sin(safe[..., 0]), np.sin(safe[..., 2]) / np.sin(safe[..., 0])
    for twist in (alpha, gamma, alpha + gamma, beta - alpha, beta + alpha, beta - gamma, beta + gamma):
        ok &= np.abs(np.sin(twist)) > _PARALLEL
    return ok & (a > 0) & (c > 0)


def _shapes(n: int, rng) -> np.ndarray:
    """Uniform angles, and shapes placed on each edge of the rule: one of the eight twists (beta, alpha,
    gamma, alpha + gamma, beta -+ alpha, beta -+ gamma) at k pi + d, |d| = asin(1e-3) to a few ulps (where
    a twist summed with another rounding would flip the mask), within 1e-9 of it, or up to 3x it; exact
    multiples of pi / 2 and angles far outside [0, 2 pi). Signs of sin alpha, sin gamma against sin beta
    vary throughout (the a, c > 0 part)."""
    x = rng.uniform(0.0, 2.0 * np.pi, (n, 3))
    edge = np.arcsin(_PARALLEL)
    k = np.pi * rng.integers(-3, 4, n)
    u = rng.random(n)
    ulps = edge + rng.integers(-4, 5, n) * np.spacing(edge)  # sin of it is the bound to a few ulps
    d = rng.choice([-1.0, 1.0], n) * np.where(
        u < 0.25, ulps, np.where(u < 0.5, edge + rng.uniform(-1e-9, 1e-9, n), rng.uniform(0.0, 3.0 * edge, n))
    )
    which = rng.integers(0, 9, n)
    b, a, g = x[:, 0].copy(), x[:, 1].copy(), x[:, 2].copy()
    t = k + d
    b = np.where(which == 0, t, b)
    a = np.where(which == 1, t, a)
    g = np.where(which == 2, t, g)
    g = np.where(which == 3, t - a, g)  # alpha + gamma at the edge
    a = np.where(which == 4, b - t, a)  # beta - alpha
    a = np.where(which == 5, t - b, a)  # beta + alpha
    g = np.where(which == 6, b - t, g)  # beta - gamma
    g = np.where(which == 7, t - b, g)  # beta + gamma
    out = np.stack([b, a, g], -1)
    # a tenth: exact multiples of pi / 2 in some entries, a tenth far outside the box
    m = rng.random(n) < 0.1
    out[m, rng.integers(0, 3, int(m.sum()))] = 0.5 * np.pi * rng.integers(-4, 5, int(m.sum()))
    f = rng.random(n) < 0.1
    out[f] += 2.0 * np.pi * rng.integers(-200, 200, (int(f.sum()), 1))
    return out


def test_feasible_equals_the_written_out_rule():
    x = _shapes(100_000, np.random.default_rng(7))
    new, ref = GOLDBERG5R.feasible(x), _reference(x)
    assert new.shape == ref.shape == (100_000,)
    assert np.array_equal(new, ref)
    # the draw reaches both sides of every edge (the comparison is not vacuous)
    assert 0.05 < ref.mean() < 0.95  # 15 % of this draw: a, c > 0 alone keep a quarter of uniform shapes
    # batch layouts give the same answer as the flat rows
    assert np.array_equal(GOLDBERG5R.feasible(x.reshape(100, 1000, 3)), ref.reshape(100, 1000))
    assert all(bool(GOLDBERG5R.feasible(x[i])) == bool(ref[i]) for i in range(200))


def test_feasible_refuses_bad_shapes():
    for bad in ([np.nan, 1.0, 1.0], [np.inf, 1.0, 1.0], [[1.0, 2.0, 3.0], [1.0, -np.inf, 2.0]], [1.0, 2.0]):
        with pytest.raises(ValueError, match="goldberg5r shape"):
            GOLDBERG5R.feasible(bad)
    assert GOLDBERG5R.feasible(np.empty((0, 3))).shape == (0,)
