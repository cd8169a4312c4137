"""``ocon bench``: a tiny bench writes every output with the documented columns, is deterministic for
a seed, resumes from its shards, and turns failing methods into rows instead of crashes."""

from __future__ import annotations

import json

import numpy as np
import pytest

from benchmarks import methods as M
from benchmarks import report as R
from benchmarks import synthesis as B
from benchmarks.suite import executors, plan, worker
from benchmarks.suite.bennett import runner as bennett_runner

TINY = dict(
    protocols=("paper", "free-phase", "noisy"),
    n_waypoints=(3,),
    noise_levels=(1e-3,),
    methods=("analytic", "atlas", "lm_batch", "de"),
    problems=6,
    secondary_problems=4,
    medium_problems=3,
    slow_problems=2,
    single_timing=2,
    budget=150,
    workers=1,  # in this process (the default is every core: test_*_pool_matches_serial checks that path)
    progress=False,
)
ACCURACY = ("a12n", "alpha12", "a12_err", "alpha12_err", "param_err", "kin_traj_err", "fit", "feasible", "nfev")
OUTPUTS = (
    "table.md",
    "results.csv.gz",
    "problems.csv.gz",
    "results.json",
    "config.json",
    "accuracy_vs_time.png",
    "solved_vs_fk_evals.png",
    "trajectories.png",
    "error_vs_noise.png",
)


@pytest.fixture(scope="module")
def tiny_runs(tmp_path_factory):
    a = B.run(B.BenchConfig(**TINY), tmp_path_factory.mktemp("a"), argv=["--tiny"])
    b = B.run(B.BenchConfig(**TINY, figures=False), tmp_path_factory.mktemp("b"))
    return a, b


def _csv(path):
    return R.read_csv(path)


def test_tiny_bench_writes_every_output(tiny_runs):
    a, _ = tiny_runs
    for name in OUTPUTS:
        assert (a.out / name).is_file(), name
        assert (a.out / name).stat().st_size > 0, name
    rows = _csv(a.out / "results.csv.gz")
    assert tuple(rows[0]) == R.CSV_COLUMNS
    methods = {r["method"] for r in rows}
    assert set(TINY["methods"]) | {"ref:median", "ref:zero"} <= methods
    # one row per method x case x problem, with the documented counts
    main = [r for r in rows if r["case"] == "paper-n3"]
    assert sum(r["method"] == "analytic" for r in main) == 6
    assert sum(r["method"] == "de" for r in main) == 2
    # the exact inverse solves its problems to round-off
    ana = [r for r in main if r["method"] == "analytic"]
    assert all(float(r["fit"]) < 1e-12 for r in ana)
    assert all(float(r["param_err"]) < 1e-10 for r in ana)

    doc = json.loads((a.out / "results.json").read_text())
    assert doc["columns"] == list(R.TABLE_COLUMNS)
    agg = {(r["case"], r["method"]): r for r in doc["aggregates"]}
    for key in (
        "a12_mae",
        "alpha12_mae",
        "param_mae",
        "kin_traj_mae",
        "fit_median",
        "fit_p95",
        "solved_1e-06",
        "solved_1e-09",
        "nfev_median",
        "ms_single",
        "ms_batched",
        "speed_ratio",
    ):
        assert key in agg[("paper-n3", "analytic")], key
    assert agg[("paper-n3", "analytic")]["solved_1e-09"] == 1.0
    assert agg[("paper-n3", "analytic")]["ms_batched"] > 0
    assert agg[("paper-n3", "de")]["ms_batched"] is None
    assert agg[("free-phase-n3", "analytic")]["twin_aware"]
    assert not agg[("paper-n3", "analytic")]["twin_aware"]
    assert "problems" not in doc  # per-problem rows live in the compressed CSVs only
    truth = _csv(a.out / "problems.csv.gz")
    assert tuple(truth[0]) == R.PROBLEM_COLUMNS
    assert len(truth) == len({(r["case"], r["seed"], r["problem"]) for r in rows})

    table = (a.out / "table.md").read_text()
    header = "| " + " | ".join(R.TABLE_COLUMNS) + " |"
    assert header in table
    for text in (
        "reported in the paper",
        "0.276 ± 0.077",
        "up to the twin",
        "Error against noise",
        "median parameters",
        "all-zero trajectory",
    ):
        assert text in table, text
    assert "Path synthesis" not in table  # no path case in this run

    cfg = json.loads((a.out / "config.json").read_text())
    for key in ("command", "versions", "dataset", "artefacts", "machine", "code_hash", "problem_counts", "git"):
        assert key in cfg, key
    assert cfg["command"] == "ocon bench --tiny"
    assert cfg["dataset"]["content_hash"]


def test_two_runs_one_seed_identical_accuracy(tiny_runs):
    a, b = tiny_runs
    # full precision in memory (the proposals' parameters included), then the written files
    for ra, rb in ((a.per_problem, b.per_problem), (_csv(a.out / "results.csv.gz"), _csv(b.out / "results.csv.gz"))):
        assert len(ra) > 0
        assert len(ra) == len(rb)
        for x, y in zip(ra, rb, strict=True):
            assert (x["method"], x["case"], x["problem"]) == (y["method"], y["case"], y["problem"])
            assert all(x[k] == y[k] for k in ACCURACY if k in x), (x["method"], x["case"])
    assert (a.out / "problems.csv.gz").read_bytes() == (b.out / "problems.csv.gz").read_bytes()
    keys = ("param_mae", "a12_mae", "alpha12_mae", "kin_traj_mae", "fit_median", "solved_1e-09", "nfev_median")
    sa = {(r["case"], r["method"]): r for r in a.summary}
    for r in b.summary:
        assert all(r[k] == sa[(r["case"], r["method"])][k] for k in keys), (r["case"], r["method"])


def test_resume_reuses_shards_and_config_change_does_not(monkeypatch, tmp_path):
    # the sources are part of the shard key; pin them so that edits elsewhere cannot interfere
    monkeypatch.setattr(plan, "code_hash", lambda patterns: "pinned")
    base = TINY | dict(methods=("analytic", "de"), protocols=("paper",), figures=False)
    first = B.run(B.BenchConfig(**base), tmp_path)
    again = B.run(B.BenchConfig(**base), tmp_path)
    assert again.config["shards"]["run"] == 0
    assert again.config["shards"]["reused"] == first.config["shards"]["total"]
    cols = ("method", "case", "problem", "a12n", "alpha12", "fit", "nfev", "wall_ms")
    assert [tuple(r[k] for k in cols) for r in again.per_problem] == [
        tuple(r[k] for k in cols) for r in first.per_problem
    ]
    # an interrupted run: drop one shard, only that one is recomputed
    victim = sorted((tmp_path / "shards").rglob("de-*.json"))[0]
    victim.unlink()
    resumed = B.run(B.BenchConfig(**base), tmp_path)
    assert resumed.config["shards"]["run"] == 1
    assert [tuple(r[k] for k in cols[:-1]) for r in resumed.per_problem] == [
        tuple(r[k] for k in cols[:-1]) for r in first.per_problem
    ]
    # a changed configuration (another budget) gets new shard keys: nothing old is mixed in
    changed = B.run(B.BenchConfig(**(base | dict(budget=120))), tmp_path)
    assert changed.config["shards"]["reused"] == 0
    assert changed.config["shards"]["run"] > 0
    de = [r for r in changed.rows if r["method"] == "de"]
    assert de
    assert all(r["nfev_median"] <= 120 for r in de)


def test_failing_and_unknown_methods_become_rows(monkeypatch, tmp_path):
    real = bennett_runner._synthesize()

    def fake(waypoints, method, **kw):
        if method == "boom":
            raise RuntimeError("kaboom")
        return real(waypoints, method, **kw)

    monkeypatch.setattr(bennett_runner, "_synthesize", lambda: fake)
    monkeypatch.setattr(M, "registry_methods", lambda task="bennett": (["analytic", "boom"], None))
    cfg = B.BenchConfig(**(TINY | dict(methods=("analytic", "boom"), protocols=("paper",))), figures=False)
    res = B.run(cfg, tmp_path)
    rows = {r["method"]: r for r in res.summary}
    assert "kaboom" in rows["boom"]["error"]
    assert rows["boom"]["param_mae"] is None
    assert rows["analytic"]["solved_1e-09"] == 1.0
    assert "error: RuntimeError: kaboom" in (tmp_path / "table.md").read_text()
    with pytest.raises(ValueError, match="unknown method"):
        B.run(B.BenchConfig(**(TINY | dict(methods=("nope",))), figures=False), tmp_path / "x")


def test_problems_match_the_env_variant():
    """The bench's problems are the Bennett-v0 variant's targets: same features for the same parameters."""
    import gymnasium as gym

    import ocon_env  # noqa: F401
    from ocon_env import dataset as D

    ds = D.default()
    case = B.Case("random-phase", 3)
    P = B.make_problems(case, 0, 5, ds)
    env = gym.make("Bennett-v0", **case.env_kwargs)
    for i in range(3):
        obs, info = env.reset(seed=0, options={"index": int(P.rows[i]), "phase": float(P.phi[i])})
        waypoints = obs[env.unwrapped.obs_layout["waypoints"]]
        assert np.allclose(waypoints, P.waypoints[i].ravel().astype(np.float32), rtol=0, atol=0)
        assert info["true_a12n"] == P.a12n[i]
        assert info["true_alpha12"] == P.alpha12[i]
    noisy = B.make_problems(B.Case("noisy", 3, 1e-2), 0, 5, ds)
    rel = np.linalg.norm(noisy.waypoints[..., :3] - noisy.clean, axis=-1) / noisy.a12n[:, None]
    assert np.median(rel) > 1e-4
    assert np.median(rel) < 0.1


def test_case_flags_match_what_the_fit_can_tell_apart():
    """twin_aware: the twin fits as well as the truth; positions_fix_alpha False: any alpha12 fits."""
    from ocon_env import features as F
    from ocon_env import scoring as S

    c99, a12n, alpha12 = 41.0, 0.05, 1.1
    for case in (
        B.Case("paper", 2),
        B.Case("paper", 3),
        B.Case("paper", 5),
        B.Case("random-phase", 2),
        B.Case("free-phase", 3),
    ):
        phase = "free" if case.protocol == "free-phase" else "fixed"
        phi = 0.7 if case.protocol != "paper" else 0.0
        w = S.features(a12n, alpha12, c99, case.n_waypoints, phase=phi)[:, :3]
        theta = None if phase == "free" else F.waypoint_angles(case.n_waypoints) + phi
        twin_fit, _ = S.waypoint_fit(a12n, np.pi - alpha12, w, c99, theta=theta, phase=phase)
        other_fit, _ = S.waypoint_fit(a12n, 0.3, w, c99, theta=theta, phase=phase)
        assert case.twin_aware == (phase == "free"), case.key
        if phase == "free":
            assert twin_fit < 1e-12, case.key
        assert case.positions_fix_alpha == bool(other_fit > 1e-9), case.key


def test_process_pool_matches_serial(tmp_path):
    cfg = dict(
        TINY, methods=("de",), protocols=("paper",), slow_problems=4, shard_size=2, references=False, figures=False
    )
    serial = B.run(B.BenchConfig(**cfg), tmp_path / "serial")
    pooled = B.run(B.BenchConfig(**(cfg | {"workers": 2})), tmp_path / "pool")
    cols = ("a12n", "alpha12", "fit", "nfev")
    assert [tuple(r[k] for k in cols) for r in serial.per_problem] == [
        tuple(r[k] for k in cols) for r in pooled.per_problem
    ]


def test_workers_default_to_the_cores_this_process_may_use():
    import os

    from benchmarks.suite.config import available_cores

    assert B.BenchConfig().workers == available_cores() == len(os.sched_getaffinity(0))


def test_path_process_pool_matches_serial(tmp_path):
    """The quick run's default (a pool over the cores) against one process, on path problems: the shards are
    seeded per problem, so every problem gets the same starts and budget in either, and the same verdict."""
    cfg = dict(PATH_TINY, protocols=("path",), methods=("multistart_lm", "oconnet+lm"), shard_size=1)
    cfg.update(references=False, figures=False, path_medium_problems=2)
    serial = B.run(B.BenchConfig(**cfg), tmp_path / "serial")
    pooled = B.run(B.BenchConfig(**(cfg | {"workers": 2})), tmp_path / "pool")
    keys = ("method", "case", "problem", "solved")
    assert len(serial.per_problem) >= 4
    assert [tuple(r[k] for k in keys) for r in serial.per_problem] == [
        tuple(r[k] for k in keys) for r in pooled.per_problem
    ]
    for a, b in zip(serial.per_problem, pooled.per_problem, strict=True):
        # another process may round BLAS results differently in the last bit (measured after the Ray tests in
        # this file: 7e-14 relative on a budget-capped multistart_lm fit); the LM's ill-conditioned steps (cond
        # up to 1e7, DESIGN.md section 8) amplify 1e-16 to at most ~1e-9 over its iterations, while a start or
        # budget that differed would move the fit by orders of magnitude
        assert a["fit"] == pytest.approx(b["fit"], rel=1e-6, abs=1e-15), (a["method"], a["problem"])


RAY_CFG = dict(TINY, methods=("analytic", "de"), protocols=("paper",), slow_problems=4, shard_size=2)
RAY_CFG.update(references=False, figures=False)
RAY_COLUMNS = ("method", "problem", "a12n", "alpha12", "fit", "nfev")


@pytest.fixture(scope="module")
def local_ray():
    """A real local Ray runtime on loopback with 2 CPUs, shared by the Ray tests, shut down after them."""
    ray = pytest.importorskip("ray")
    if ray.is_initialized():
        ray.shutdown()
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, _node_ip_address="127.0.0.1")
    yield ray
    ray.shutdown()


@pytest.fixture(scope="module")
def in_process_run(tmp_path_factory):
    """RAY_CFG in this process: test_process_pool_matches_serial ties the process executor to it."""
    return B.run(B.BenchConfig(**RAY_CFG), tmp_path_factory.mktemp("serial"))


def _accuracy(run) -> list[tuple]:
    return [tuple(r[k] for k in RAY_COLUMNS) for r in run.per_problem]


def test_ray_matches_the_process_executor(local_ray, in_process_run, tmp_path):
    on_ray = B.run(B.BenchConfig(**(RAY_CFG | {"workers": 2}), executor="ray"), tmp_path)
    assert local_ray.is_initialized()  # the bench used the runtime it found and left it running
    assert _accuracy(on_ray) == _accuracy(in_process_run)
    assert {r["method"]: r["solved_1e-09"] for r in on_ray.summary}["analytic"] == 1.0


def test_ray_worker_killed_mid_run_is_retried(local_ray, in_process_run, tmp_path, monkeypatch):
    """The first DE shard's worker process is SIGKILLed; Ray re-runs the shard and nothing is lost."""
    marker = tmp_path / "killed-once"
    real = worker.run_task

    def dies_once(task):  # a closure: Ray ships it by value to its workers
        import os
        import signal

        if task.method == "de":
            try:
                os.close(os.open(marker, os.O_CREAT | os.O_EXCL))  # exactly one process wins
            except FileExistsError:
                pass
            else:
                os.kill(os.getpid(), signal.SIGKILL)
        return real(task)

    monkeypatch.setattr(worker, "run_task", dies_once)
    res = B.run(B.BenchConfig(**(RAY_CFG | {"workers": 2}), executor="ray"), tmp_path / "out")
    assert marker.exists()  # a worker really died
    assert _accuracy(res) == _accuracy(in_process_run)
    assert all(r.get("error") is None for r in res.summary)
    assert {r["method"]: r["n"] for r in res.summary}["de"] == RAY_CFG["slow_problems"]


def test_ray_executor_path_with_a_stand_in(monkeypatch, tmp_path):
    """The Ray code path (init, remote, wait, get, shutdown) on a synchronous stand-in for the ray module."""
    import sys
    import types

    calls = []

    class Ref:
        def __init__(self, value):
            self.value = value

    fake = types.ModuleType("ray")
    fake.is_initialized = lambda: False
    fake.init = lambda **kw: calls.append(("init", kw))
    fake.shutdown = lambda: calls.append(("shutdown",))

    def remote(fn=None, **options):  # ray.remote(fn) and ray.remote(**options)(fn)
        calls.append(("remote", options))
        wrap = lambda f: types.SimpleNamespace(remote=lambda *a: Ref(f(*a)))  # noqa: E731
        return wrap if fn is None else wrap(fn)

    fake.remote = remote
    fake.wait = lambda refs, num_returns=1: (refs[:num_returns], refs[num_returns:])
    fake.get = lambda ref: ref.value
    monkeypatch.setitem(sys.modules, "ray", fake)
    cfg = dict(TINY, methods=("analytic", "de"), protocols=("paper",), references=False, figures=False)
    res = B.run(B.BenchConfig(**(cfg | {"workers": 2}), executor="ray"), tmp_path)
    assert calls[0][0] == "init"
    assert calls[0][1]["num_cpus"] == 2
    assert calls[-1] == ("shutdown",)
    assert ("remote", {"max_retries": executors.RAY_MAX_RETRIES, "retry_exceptions": False}) in calls
    rows = {r["method"]: r for r in res.summary}
    assert rows["analytic"]["solved_1e-09"] == 1.0
    assert rows["de"]["n"] == 2


def test_ray_missing_is_a_clear_error(monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_ray(name, *args, **kw):
        if name == "ray":
            raise ImportError("No module named 'ray'")
        return real_import(name, *args, **kw)

    monkeypatch.setattr(builtins, "__import__", no_ray)
    with pytest.raises(ValueError, match="pip install ray"):
        executors.ray_module()


def test_cli_help_and_bad_options(capsys):
    from ocon_cli.main import main

    with pytest.raises(SystemExit, match="^0$") as exc:
        main(["bench", "--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    for flag in (
        "--quick",
        "--full",
        "--out",
        "--protocol",
        "--n-waypoints",
        "--workers",
        "--seed",
        "--methods",
        "--executor",
        "--protocols",
        "--path-budget",
    ):
        assert flag in text, flag
    assert main(["bench", "--n-waypoints", "1", "--no-progress", "--out", "/nonexistent/x"]) == 2
    assert "n_waypoints" in capsys.readouterr().err


# --- path protocols ------------------------------------------------------------------------------------

PATH_TINY = dict(
    protocols=("path", "path-noisy", "path-base"),
    path_n_waypoints=(6,),
    path_noise_levels=(1e-2,),
    methods=("multistart_lm", "de"),
    path_problems=4,
    path_medium_problems=1,
    path_slow_problems=2,
    path_budget=300,
    workers=1,
    progress=False,
)
PATH_CASES = ("path-n6", "path-noisy-n8-1e-02", "path-base-n3")


@pytest.fixture(scope="module")
def path_runs(tmp_path_factory):
    """A tiny path bench (one fast search, the references), then the same config again into the same folder."""
    out = tmp_path_factory.mktemp("path")
    first = B.run(B.BenchConfig(**PATH_TINY), out)
    again = B.run(B.BenchConfig(**PATH_TINY, figures=False), out)
    return first, again


PATH_ACCURACY = ("method", "case", "problem", "fit", "fit_own", "design", "nfev", "solved", "truth_fit")


def test_path_bench_writes_its_files_and_rows(path_runs, tiny_runs):
    run, _ = path_runs
    for name in ("table.md", "results.csv.gz", "problems.csv.gz", "results.json", "config.json"):
        assert (run.out / name).stat().st_size > 0, name
    for name in ("path_accuracy_vs_time.png", "path_solved_vs_evals.png"):
        assert (run.out / name).stat().st_size > 0, name
    assert not (run.out / "trajectories.png").exists()  # no case of the paper's task in this run
    rows = R.read_csv(run.out / "results.csv.gz")
    assert tuple(rows[0]) == R.CSV_COLUMNS + R.PATH_CSV_COLUMNS
    assert {r["case"] for r in rows} == set(PATH_CASES)
    for case in PATH_CASES:
        counts = {m: sum(r["method"] == m and r["case"] == case for r in rows) for m in ("multistart_lm", "ref:truth")}
        assert counts == {"multistart_lm": 2, "ref:truth": 4}, case
    # --quick: outside the main path cases the only search is the representative (multistart_lm)
    assert {r["case"] for r in rows if r["method"] == "de"} == {"path-n6"}
    assert not any(r["method"] == "lm" for r in rows)  # a local refinement needs x0: not run from nothing
    truth = R.read_csv(run.out / "problems.csv.gz")
    assert tuple(truth[0]) == R.PROBLEM_COLUMNS + R.PATH_PROBLEM_COLUMNS

    agg = {(r["case"], r["method"]): r for r in json.loads((run.out / "results.json").read_text())["aggregates"]}
    bennett_fields = set(tiny_runs[0].summary[0])
    for case in PATH_CASES:
        assert bennett_fields <= set(agg[(case, "multistart_lm")]), case  # the same fields as the paper's rows
        assert agg[(case, "ref:truth")]["solved"] == 1.0, case
        assert agg[(case, "multistart_lm")]["budget"] == PATH_TINY["path_budget"], case
        assert agg[(case, "multistart_lm")]["nfev_median"] <= PATH_TINY["path_budget"], case
    assert agg[("path-noisy-n8-1e-02", "ref:truth")]["truth_fit_median"] > 1e-4  # the noise floor
    assert agg[("path-n6", "ref:truth")]["fit_median"] < 1e-12
    assert agg[("path-base-n3", "ref:truth")]["fit_median"] < 1e-12
    assert agg[("path-n6", "ref:random")]["fit_median"] > 1e-3

    table = (run.out / "table.md").read_text()
    for text in ("## Path synthesis", "### Across path cases", "### path-base, N = 3 (base frame", "budget of 300"):
        assert text in table, text
    assert "## Main table" not in table


def test_path_rescored_fit_equals_the_methods_own(path_runs):
    from benchmarks.suite.path import problems as path_problems
    from ocon_env import path as P

    run, _ = path_runs
    searched = [r for r in run.per_problem if r["method"] in ("multistart_lm", "de", "ref:lm-random")]
    assert len(searched) == 3 * (2 + 1) + 2
    for r in searched:
        assert r["fit"] == r["fit_own"], (r["method"], r["case"], r["problem"])
    # from the files alone: the problem's set from its set seed (the shipped file, else the generator, as
    # the bench reads it), re-score the written design
    config = B.BenchConfig(**PATH_TINY)
    case = next(c for c in B.cases(config) if c.key == "path-n6")
    truth = {(t["case"], t["problem"]): t for t in R.read_csv(run.out / "problems.csv.gz")}
    for r in R.read_csv(run.out / "results.csv.gz"):
        if r["case"] != "path-n6" or r["method"] != "de":
            continue
        t = truth[(r["case"], r["problem"])]
        probs = path_problems.case_set(config, case, int(t["set_seed"]))
        w = probs.waypoints[int(t["set_index"])]
        assert np.array_equal(probs.x[int(t["set_index"])], np.array(t["true_design"].split(), dtype=float))
        design = np.array(r["design"].split(), dtype=float)
        assert float(P.fit(design, w, "free", "world").fit) == pytest.approx(float(r["fit"]), rel=1e-4)


def test_path_resume_reuses_every_shard(path_runs):
    first, again = path_runs
    assert again.config["shards"]["run"] == 0
    assert again.config["shards"]["reused"] == first.config["shards"]["total"]
    rows = [tuple(r[k] for k in PATH_ACCURACY) for r in again.per_problem]
    assert rows == [tuple(r[k] for k in PATH_ACCURACY) for r in first.per_problem]


def test_path_two_runs_one_seed_identical(path_runs, tmp_path):
    first, _ = path_runs
    fresh = B.run(B.BenchConfig(**PATH_TINY, figures=False), tmp_path)
    assert fresh.config["shards"]["reused"] == 0
    exact = ("method", "case", "problem", "nfev", "solved")
    assert [tuple(r[k] for k in exact) for r in fresh.per_problem] == [
        tuple(r[k] for k in exact) for r in first.per_problem
    ]
    # Fits and designs agree to round-off, not bit for bit (likely cause: numpy SIMD reductions depend on where an
    # array sits in memory; measured: 4 runs in 7 differ in the 13th digit of a fit), and an unsolved LM
    # run on these problems (conditioning 1e-5..1e-7, DESIGN.md section 8) amplifies a last-bit change
    # up to ~1e7: 1e-16 x 1e7 = 1e-9 relative. A changed seed or method moves these fits by percent.
    for a, b in zip(fresh.per_problem, first.per_problem, strict=True):
        for k in ("fit", "fit_own", "truth_fit"):
            assert a[k] == pytest.approx(b[k], rel=1e-9, abs=1e-15), (a["method"], a["problem"], k)
        da = np.array(a["design"].split(), dtype=float)
        db = np.array(b["design"].split(), dtype=float)
        np.testing.assert_allclose(da, db, rtol=1e-9, atol=1e-12)


def test_path_cases_and_problem_sets_are_seeded_and_nested():
    cfg = B.BenchConfig(protocols=("path", "path-noisy", "path-arc", "path-base"))
    keys = [c.key for c in B.cases(cfg)]
    assert keys == ["path-n6", "path-n8", "path-noisy-n8-1e-03", "path-noisy-n8-1e-02", "path-arc-n8", "path-base-n3"]
    path8, noisy, arc = (c for c in B.cases(cfg) if c.key in ("path-n8", "path-noisy-n8-1e-02", "path-arc-n8"))
    few = B.make_path_problems(cfg, path8, 0, 3)
    many = B.make_path_problems(cfg, path8, 0, 60)  # two generated sets
    assert np.array_equal(few.waypoints, many.waypoints[:3])
    assert np.array_equal(B.make_path_problems(cfg, noisy, 0, 3).clean, few.clean)  # the same designs, noisy
    assert not np.array_equal(B.make_path_problems(cfg, arc, 0, 3).x, few.x)
    assert not np.array_equal(B.make_path_problems(cfg, path8, 1, 3).x, few.x)  # another seed


def test_path_options_are_checked(tmp_path, capsys):
    from ocon_cli.main import main

    with pytest.raises(ValueError, match="path_n_waypoints"):
        B.BenchConfig(path_n_waypoints=(2,))
    with pytest.raises(ValueError, match="path_budget"):
        B.BenchConfig(path_budget=0)
    with pytest.raises(ValueError, match="unknown method"):
        B.run(B.BenchConfig(**(PATH_TINY | dict(methods=("nope",)))), tmp_path)
    assert main(["bench", "--protocols", "path,nope", "--no-progress", "--out", str(tmp_path)]) == 2
    assert "unknown protocol(s) ['nope']" in capsys.readouterr().err


# --- path-shapes and the path-peer row (opt-in protocols) -----------------------------------------------

SHAPES_TINY = dict(
    protocols=("path-shapes",),
    path_shapes=("L",),
    path_shapes_seconds=(0.05,),
    methods=("de",),
    references=False,
    workers=1,
    progress=False,
)
PEER_TINY = dict(
    protocols=("path-peer",),
    methods=("peer:rational-linkages",),
    references=False,
    path_problems=1,
    workers=1,
    progress=False,
    figures=False,
)


def test_opt_in_protocols_are_not_in_the_default_run():
    assert not {"path-shapes", "path-peer"} & set(B.BenchConfig().protocols)
    assert {"path-shapes", "path-peer"} <= set(B.PROTOCOLS)


def test_path_shapes_run_writes_its_rows_and_figure(tmp_path):
    from benchmarks.suite.path import runner as path_runner

    B.run(B.BenchConfig(**SHAPES_TINY), tmp_path)
    assert (tmp_path / "path_shapes.png").stat().st_size > 0
    rows = R.read_csv(tmp_path / "results.csv.gz")
    assert [(r["method"], r["case"], r["target"]) for r in rows] == [("de", "path-shapes-n20-0.05s", "L")]
    assert int(rows[0]["sized_budget"]) >= path_runner.CALIBRATION_BUDGETS[0]  # sized from its measured rate
    assert 0.0 < float(rows[0]["fit"]) < 10.0  # no Bennett linkage traces a letter exactly
    table = (tmp_path / "table.md").read_text()
    for text in (
        "## path-shapes",
        "### path-shapes, N = 20, 0.05 s per target",
        "| `de` | search |",
        "sized to 0.05 s",
    ):
        assert text in table, text
    assert "### Across path cases" not in table  # no case with a true design in this run


def test_peer_row_says_so_when_rational_linkages_is_missing(monkeypatch, tmp_path):
    from benchmarks import peers

    monkeypatch.setattr(peers, "available", lambda: False)
    run = B.run(B.BenchConfig(**PEER_TINY), tmp_path)
    (row,) = run.summary
    assert M.PEER_NOT_INSTALLED in row["error"]
    assert M.PEER_NOT_INSTALLED in (tmp_path / "table.md").read_text()


def test_peer_row_scores_a_problem(tmp_path):
    pytest.importorskip("rational_linkages", reason="rational-linkages (GPL-3, optional extra `peers`) not installed")
    run = B.run(B.BenchConfig(**PEER_TINY), tmp_path)
    (row,) = run.summary
    assert row["error"] is None
    assert (row["method"], row["case"], row["n"], row["family"]) == (
        "peer:rational-linkages",
        "path-peer-n5",
        1,
        "peer",
    )
    assert row["fit_median"] < 1e-9  # its own dense-sampling fit
    assert row["fit_default_median"] is not None  # the shared scorer's, shown beside it
    assert "misjudges" in (tmp_path / "table.md").read_text()


def test_quick_path_rows_use_the_small_atlas():
    """--quick swaps the atlas rows for their 100,000-entry variants (named so in every table); --full runs
    the registry's rows (a million entries); both resolve to the registry's method and family."""
    from benchmarks.suite.path import PROTOCOL as PATH

    cfg = dict(protocols=("path",), methods=("atlas", "atlas+lm", "oconnet+atlas+lm", "oconnet+lm"), progress=False)
    quick, _ = PATH.rows(B.BenchConfig(**cfg))
    full, _ = PATH.rows(B.BenchConfig(**cfg, mode="full"))
    assert quick[:4] == ["atlas[100k]", "atlas+lm[100k]", "oconnet+atlas+lm[100k]", "oconnet+lm"]
    assert full[:4] == ["atlas", "atlas+lm", "oconnet+atlas+lm", "oconnet+lm"]
    assert M.path_run("atlas+lm[100k]") == ("atlas+lm", {"size": M.QUICK_ATLAS_SIZE})
    assert M.path_run("atlas+lm") == ("atlas+lm", {})
    assert M.tier("atlas+lm[100k]", "path") == M.tier("atlas+lm", "path") == "fast"
    assert M.family("atlas+lm[100k]", "path") == M.family("atlas+lm", "path") == "learned prior"


def test_quantile_counts_failures_as_infinite_not_nan():
    """A failed problem (nan or inf) is the worst result: a quantile whose bracket reaches it is +inf (numpy
    alone interpolates inf - inf into nan, with a RuntimeWarning); elsewhere it is numpy's own figure."""
    import warnings

    from benchmarks.suite.aggregate import quantile

    inf, nan = float("inf"), float("nan")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert quantile([1.0, inf], 0.5) == inf
        assert quantile([1.0, 2.0, nan], 0.9) == inf
        assert quantile([nan, nan], 0.5) == inf
        assert quantile([1.0, 2.0, inf], 0.5) == 2.0  # the bracket [2, 2] does not reach the failure
        assert quantile([1.0, 2.0, 3.0, nan], 0.5) == 2.5  # the bracket [2, 3] is finite
        assert quantile([3.0, 1.0, 2.0], 0.9) == float(np.quantile([3.0, 1.0, 2.0], 0.9))  # all finite: numpy's
        assert quantile([1.0, inf], 0.0) == 1.0
    assert quantile([], 0.5) is None


# --- another family's paper task (ocon bench --mechanisms) ---------------------------------------------


def test_family_bench_writes_its_section_and_rows(tmp_path, capsys):
    from ocon_cli.main import main

    summary = B.run_family("goldberg5r", only=("analytic", "de"), fast_problems=5, slow_problems=1, single_timing=2,
                           progress=False)  # fmt: skip
    refs = {"ref:median", "ref:nn", "ref:mlp", "ref:truth"}  # DESIGN.md section 4's rows, in the same run
    assert set(summary["methods"]) == {"analytic", "de"} | refs
    assert summary["methods"]["ref:truth"]["solved"] == 1.0  # exact features of the true shapes: fit 0
    assert summary["methods"]["ref:median"]["solved"] == 0.0  # one shape for every problem fits none
    a = summary["methods"]["analytic"]
    assert a["problems"] == 5 and a["solved"] == 1.0 and a["single_ms"] > 0 and a["batched_ms"] > 0
    assert sum(a["solutions"].values()) == 5  # every problem's count of exact solutions
    rows = [r for r in summary["rows"] if r["method"] == "analytic"]
    assert {r["timing"] for r in rows} == {"batched", "single"} and len(rows) == 5 + 2
    # the CLI: a Goldberg-only run writes table.md with the section, the family's files and config.json
    out = tmp_path / "g"
    argv = ["bench", "--mechanisms", "goldberg5r", "--methods", "analytic", "--no-progress", "--out", str(out)]
    assert main(argv) == 0
    assert "goldberg5r: the paper's task" in (out / "table.md").read_text()
    assert {r["method"] for r in R.read_csv(out / "goldberg5r" / "results.csv.gz")} == {"analytic"}
    assert json.loads((out / "config.json").read_text())["mechanisms"]["goldberg5r"]["fast_problems"] == 300
    assert main(["bench", "--mechanisms", "bricard-9r", "--no-progress", "--out", str(out)]) == 2
    assert "unknown mechanism" in capsys.readouterr().err
    assert "cma" in M.family_rows("goldberg5r")[0] and "lm_batch" not in M.family_rows("goldberg5r")[0]


def test_checkpoint_rows_are_the_familys_own():
    """The bench's extra ``oconnet@NAME`` rows on Bennett's problems come from Bennett's checkpoints only: a
    Goldberg model (6 logits, a shape (beta, alpha, gamma)) cannot answer a Bennett problem."""
    from benchmarks import methods as bm

    bennett, goldberg = bm.shipped_checkpoints(), bm.shipped_checkpoints("goldberg5r")
    assert "oconnet-compact" in bennett and "oconnet-goldberg5r" in goldberg
    assert not set(bennett) & set(goldberg)


def test_pool_workers_start_with_a_one_thread_blas(monkeypatch):
    """Workers are spawned with one BLAS thread each (executors._one_blas_thread); a value the user set is
    kept, and this process's environment is restored after."""
    import os

    from benchmarks.suite import executors

    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    monkeypatch.setenv("OMP_NUM_THREADS", "3")
    with executors._one_blas_thread():
        assert os.environ["OPENBLAS_NUM_THREADS"] == "1" and os.environ["OMP_NUM_THREADS"] == "3"
    assert "OPENBLAS_NUM_THREADS" not in os.environ and os.environ["OMP_NUM_THREADS"] == "3"
