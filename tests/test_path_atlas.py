"""agents.path_atlas: the exact neighbour search, the canonical designs, an entry found from its own
waypoints, the cache, and the three atlas methods through ``synthesize_path`` (on a small atlas)."""

from __future__ import annotations

import numpy as np
import pytest

import agents
from agents import path_atlas as A
from agents import path_synthesis as S
from ocon_env import path as P

SIZE = 6_000  # two chunks (N = 6, then N = 7): a second build of it costs about a second


@pytest.fixture(scope="module")
def atlas():
    A.get_atlas.cache_clear()
    return A.get_atlas(SIZE)


def test_nearest_is_the_exact_brute_force_answer():
    """Against a full argsort on random keys; 40 queries cross the 16-query chunks."""
    gen = np.random.default_rng(0)
    keys = gen.normal(size=(500, A.KEY_DIMS)).astype(np.float32)
    at = A.PathAtlas(np.zeros((500, 12), np.float32), keys, np.zeros(4, np.float32), np.zeros((4, A.KEY_DIMS)), {})
    q = gen.normal(size=(40, A.KEY_DIMS)).astype(np.float32)
    idx, d2 = at.nearest(q, 7)
    full = ((q[:, None, :].astype(np.float64) - keys[None]) ** 2).sum(-1)
    np.testing.assert_array_equal(idx, np.argsort(full, axis=1)[:, :7])
    # float32 distances of O(64): the expanded |a|^2 - 2ab + |b|^2 loses ~64 x 1e-7 absolute
    np.testing.assert_allclose(d2, np.sort(full, axis=1)[:, :7], rtol=0, atol=1e-4)


def test_canonical_designs_equal_each_frames_own_map():
    probs = A.chunk_problems(0, 40, seed=3)
    frames = [P.canonicalize(w) for w in probs.waypoints]
    xc = A._canonical_designs(probs.x, frames)
    for f, x, c in zip(frames, probs.x, xc, strict=True):
        np.testing.assert_allclose(c, f.vector_to_canonical(x), rtol=0, atol=1e-12)  # float64 round-off


def test_an_entry_is_found_from_its_own_waypoints_and_solved(atlas):
    """Entry j's own waypoints key exactly to entry j (distance ~0, nearest); its stored design (float32)
    mapped back to their frame fits them to float32 round-off, and atlas+lm solves them."""
    probs = A.chunk_problems(0, SIZE, seed=0)
    j = [3, 11, 100]
    w = probs.waypoints[j]
    x, d2 = A.neighbour_designs(atlas, w, 4, "world")
    # the same float32 forward pass on the same points: distance 0 up to the matmul's rounding
    assert np.all(d2[:, 0] <= 1e-6 * max(1.0, float(np.max(d2[:, 1]))))
    # float32 storage of a design: relative 6e-8 per number, amplified by the curve's sensitivity (~100)
    fits = [float(P.fit(x[b, 0], w[b]).fit) for b in range(len(j))]
    assert max(fits) <= 1e-4, fits
    rs = agents.synthesize_path(w, method="atlas+lm", size=SIZE)
    assert all(r.fit <= S.SUCCESS_FIT for r in rs), [r.fit for r in rs]


def test_cache_round_trip_and_keys(atlas, tmp_path, monkeypatch):
    path = A.cache_path(SIZE, 0, A.DEFAULT_PRIOR)
    assert path.is_file()
    A.get_atlas.cache_clear()
    again = A.get_atlas(SIZE)
    for name in ("designs", "keys", "mean", "basis"):
        np.testing.assert_array_equal(getattr(again, name), getattr(atlas, name))
    assert again.meta["size"] == SIZE
    assert len(again) == SIZE
    assert A.cache_path(SIZE + 1, 0, A.DEFAULT_PRIOR) != path
    assert A.cache_path(SIZE, 1, A.DEFAULT_PRIOR) != path
    with pytest.raises(ValueError, match="at least"):
        A.build(8)


def test_a_damaged_cache_file_is_rebuilt(atlas, tmp_path, monkeypatch):
    monkeypatch.setenv("OCON_CACHE_DIR", str(tmp_path))
    path = A.cache_path(SIZE, 0, A.DEFAULT_PRIOR)
    path.parent.mkdir(parents=True)
    path.write_bytes(b"PK\x03\x04 not an npz")  # a truncated or foreign file under the atlas's name
    A.get_atlas.cache_clear()
    with pytest.warns(UserWarning, match="unreadable"):
        again = A.get_atlas(SIZE)
    np.testing.assert_array_equal(again.designs, atlas.designs)  # the same seeded build
    assert path.stat().st_size > 1000  # and written back
    A.get_atlas.cache_clear()


@pytest.mark.parametrize("method", ["atlas", "atlas+lm", "oconnet+atlas+lm"])
def test_atlas_methods_batched_equal_single_calls_and_keep_the_budget(method, atlas):
    from ocon_env import path_data

    w = path_data.generate(n_problems=3, n_waypoints=6, seed=12).waypoints
    batch = agents.synthesize_path(w, method=method, size=SIZE)
    for b in range(3):
        one = agents.synthesize_path(w[b], method=method, size=SIZE)
        assert one.success == batch[b].success
        # the lookup is per query and lm_batch's rows are independent, so a problem computes the same in a
        # batch as alone up to round-off (BLAS blocking, the scorer's one-design path): both end at the same
        # basin's bottom, or at the same unrefined neighbour for ``atlas``
        assert one.fit == pytest.approx(batch[b].fit, rel=1e-6, abs=1e-12)
    capped = agents.synthesize_path(w[0], method=method, size=SIZE, budget=60)
    assert capped.nfev <= 60
    assert [s.fit for s in batch[0].solutions] == sorted(s.fit for s in batch[0].solutions)


def test_second_pass_runs_only_for_unsolved_problems_and_keeps_the_budget(atlas):
    """oconnet+atlas+lm's second pass: skipped for a problem the first pass solved; for one it left unsolved
    (here forced: a first pass of one start and one evaluation), the next entries (ranks 1-30 of 31 here) are ranked and
    refined, the evaluations add up, and a budget caps both passes together."""
    from ocon_env import path_data

    w = path_data.generate(n_problems=1, n_waypoints=6, seed=12).waypoints[0]
    solved = agents.synthesize_path(w, method="oconnet+atlas+lm", size=SIZE, neighbours=1, second_pass=31)
    if solved.success:
        assert solved.extras["second_pass"] == 0
    starved = dict(size=SIZE, neighbours=1, passes=((1, ((1, 1),)),), second_pass=31)
    first_only = agents.synthesize_path(w, method="oconnet+atlas+lm", **(starved | {"second_pass": 0}))
    assert not first_only.success
    assert first_only.extras["second_pass"] == 0
    both = agents.synthesize_path(w, method="oconnet+atlas+lm", **starved)
    assert both.extras["second_pass"] == 30  # ranks 1..30: the first pass took rank 0
    assert both.nfev > first_only.nfev + 30  # the 30 rankings and their refinement
    assert both.fit <= first_only.fit
    assert [s.fit for s in both.solutions] == sorted(s.fit for s in both.solutions)
    capped = agents.synthesize_path(w, method="oconnet+atlas+lm", **starved, budget=first_only.nfev + 5 * 21)
    assert capped.extras["second_pass"] == 5  # what is left pays for 5 rankings and their short runs
    assert capped.nfev <= first_only.nfev + 5 * 21


def test_a_noise_floor_skips_the_second_pass(atlas):
    """Noisy N = 8 waypoints (1e-2 rho) no design fits below the noise: when the wide first pass does not
    lower the fit of the short one by FLOOR, the atlas's second pass is skipped (floor=None: it runs)."""
    from ocon_env import path_data

    cfg = path_data.ProblemConfig(n_problems=1, n_waypoints=8, noise_std=1e-2, seed=31)
    w = path_data.generate(cfg).waypoints[0]
    opts = dict(size=SIZE, neighbours=8, passes=((4, ((4, 20), (1, 200))), (8, ((8, 20), (1, 200)))), second_pass=40)
    stopped = agents.synthesize_path(w, method="oconnet+atlas+lm", **opts)
    first, second = stopped.extras["pass_fits"][:2]
    assert stopped.fit > 1e-6  # on the noise, not solved
    if second * 2.0 >= first:  # the floor test of agents.path_refine (FLOOR = 2)
        assert stopped.extras["floor"] and stopped.extras["second_pass"] == 0
    else:
        assert stopped.extras["second_pass"] > 0
    always = agents.synthesize_path(w, method="oconnet+atlas+lm", **opts, floor=None)
    assert always.extras["second_pass"] > 0 and not always.extras["floor"]
    assert always.fit <= stopped.fit * (1 + 1e-9)  # more starts never worsen the best (round-off slack)
