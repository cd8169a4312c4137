"""The bench's motion protocol (benchmarks.suite.motion): its config, cases, scoring rule and one small run
through the shared runner and report."""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks.suite import protocol
from benchmarks.suite.config import DEFAULT_PROTOCOLS, MOTION_PROTOCOLS, BenchConfig, Case, task_of
from benchmarks.suite.motion import PROTOCOL, cases
from benchmarks.suite.motion.problems import make_motion_problems
from benchmarks.suite.motion.scoring import score


def test_motion_is_opt_in_in_quick_and_on_in_full():
    assert all(task_of(p) == "motion" for p in MOTION_PROTOCOLS)
    assert not set(MOTION_PROTOCOLS) & set(BenchConfig().protocols)
    assert set(MOTION_PROTOCOLS) <= set(BenchConfig(mode="full").protocols)
    assert BenchConfig(mode="full", protocols=("paper",)).protocols == ("paper",)  # asked for: kept
    assert protocol.get("motion") is PROTOCOL
    assert DEFAULT_PROTOCOLS == BenchConfig().protocols


def test_cases_and_counts():
    cfg = BenchConfig(protocols=MOTION_PROTOCOLS)
    got = [(c.protocol, c.n_waypoints, c.noise > 0, c.main) for c in cases(cfg)]
    assert got == [("motion", 3, False, True), ("motion", 4, False, False), ("motion", 5, False, False),
                   ("motion-noisy", 4, True, False), ("motion-noisy", 5, True, False)]  # fmt: skip
    n4 = Case("motion", 4)
    assert PROTOCOL.problem_count(cfg, n4, "analytic", {}) == 0  # exact for three poses only
    assert PROTOCOL.problem_count(cfg, n4, "de", {}) == 0  # --quick: searches on the main case only
    assert PROTOCOL.budget(cfg, "cma") and PROTOCOL.budget(cfg, "lm") is None


def test_noisy_rule_is_the_truths_own_error():
    case = Case("motion-noisy", 4, 1e-3)
    probs = make_motion_problems(case, 0, 3)
    assert np.all(probs.truth_error > 0)
    flat = [list(p[:, :3, :].ravel()) for p in probs.truth_poses]
    res = dict(idx=[0, 1, 2], reached=flat, success=[False] * 3)
    per = score(probs, "lm", res)
    np.testing.assert_allclose(per["error"], probs.truth_error, rtol=1e-12)  # the same poses: the same error
    assert per["solved"].all()
    worse = [list((p @ _turn(0.1))[:, :3, :].ravel()) for p in probs.truth_poses]  # 0.1 rad >> the 3e-3 noise
    assert not score(probs, "lm", dict(res, reached=worse))["solved"].any()


def _turn(angle: float) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = [[np.cos(angle), -np.sin(angle), 0.0], [np.sin(angle), np.cos(angle), 0.0], [0.0, 0.0, 1.0]]
    return t


def test_the_clean_cases_share_the_noisy_cases_linkages():
    a = make_motion_problems(Case("motion", 4), 0, 2)
    b = make_motion_problems(Case("motion-noisy", 4, 1e-3), 0, 2)
    np.testing.assert_array_equal(a.truth_poses, b.truth_poses)
    assert np.all(a.truth_error == 0.0)


@pytest.mark.filterwarnings("ignore")
def test_a_small_run_through_the_runner_and_report(tmp_path):
    from benchmarks.synthesis import run

    cfg = BenchConfig(protocols=("motion",), methods=("analytic", "ref:truth", "ref:random"), figures=False,
                      progress=False)  # fmt: skip
    r = run(cfg, tmp_path)
    by = {(s["case"], s["method"]): s for s in r.summary}
    assert by[("motion-n3", "analytic")]["solved"] == 1.0
    assert by[("motion-n3", "ref:truth")]["error_median"] <= 1e-13  # the same FK: round-off
    assert by[("motion-n4", "ref:random")]["solved"] == 0.0
    assert ("motion-n4", "analytic") not in by
    table = (tmp_path / "table.md").read_text()
    assert "## Motion synthesis" in table and "### motion, N = 5" in table
