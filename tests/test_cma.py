"""cma on the paper's task (Bennett-v0's synthesize): solves an easy mechanism, seeded, inside its budget,
no files, numpy's global generator untouched."""

import numpy as np

import agents
from ocon_env import scoring as S

C99 = 41.0
A12, ALPHA12 = 0.6, 1.0  # the easy mechanism of tests/test_agents.py
W = S.features(float(S.a12_to_norm(A12, C99)), ALPHA12, C99)


def test_cma_recovers_an_easy_mechanism():
    r = agents.synthesize(W, "cma", c99=C99, rng=0)
    assert r.success, r.message
    assert abs(r.a12 - A12) < 1e-6
    assert abs(r.alpha12 - ALPHA12) < 1e-6
    assert "polished by L-BFGS-B" in r.message


def test_cma_is_seeded_and_inside_its_budget():
    a, b = (agents.synthesize(W, "cma", c99=C99, rng=3, budget=150) for _ in range(2))
    assert a.nfev <= 150
    assert a.nfev == b.nfev
    assert (a.a12, a.alpha12) == (b.a12, b.alpha12)


def test_cma_writes_no_files_and_keeps_numpy_global_state(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    state = np.random.get_state()
    agents.synthesize(W, "cma", c99=C99, rng=0, budget=300)
    assert list(tmp_path.iterdir()) == []
    np.testing.assert_array_equal(np.random.get_state()[1], state[1])
