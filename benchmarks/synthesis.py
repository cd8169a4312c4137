"""``ocon bench``: every synthesis method on the same seeded problems, in one run, for both tasks.

The paper's task ("bennett": ``agents.synthesize`` on held-out rows of the paper's dataset, protocols
paper / random-phase / free-phase / noisy) and path synthesis ("path": ``agents.synthesize_path`` on
generated problems, protocols path / path-noisy / path-arc / path-base, DESIGN.md section 10) go through
the same runner, shards, executors and report; what differs per task lives in its protocol
(:mod:`benchmarks.suite.bennett`, :mod:`benchmarks.suite.path`). See :mod:`benchmarks.suite` for the
jobs and their one-way flow, and :mod:`benchmarks.report` for the files.

This module is the front door: :func:`run` runs the bench and writes its folder; the names the CLI and
the tests use are re-exported here. Another family's paper task (``ocon bench --mechanisms goldberg5r``)
runs through :func:`run_family`: the family's test problems, every registry method that serves it, and
the section of :mod:`benchmarks.report_family`.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from . import methods as bench_methods
from . import report, report_family
from .suite.bennett import cases as bennett_cases
from .suite.bennett import make_problems
from .suite.config import BENNETT_PROTOCOLS, PATH_PROTOCOLS, PROTOCOLS, BenchConfig, Case
from .suite.path import cases as path_cases
from .suite.path import make_path_problems
from .suite.plan import json_default
from .suite.run import RunResult
from .suite.run import run as run_shards

__all__ = [
    "BENNETT_PROTOCOLS",
    "PATH_PROTOCOLS",
    "PROTOCOLS",
    "BenchConfig",
    "Case",
    "RunResult",
    "cases",
    "make_path_problems",
    "make_problems",
    "run",
    "run_family",
    "run_mechanisms",
]


def cases(config: BenchConfig) -> list[Case]:
    """Every case of a run: the paper's task's (its main case first), then the path cases."""
    return bennett_cases(config) + path_cases(config)


def run(config: BenchConfig, out, *, argv: list[str] | None = None) -> RunResult:
    """Run the bench into folder ``out`` and write every output file; returns what it wrote."""
    t0 = time.perf_counter()
    result = run_shards(config, out, argv=argv)
    result.files = report.write_all(result, figures=config.figures)
    result.config["wall_s_with_report"] = time.perf_counter() - t0
    (result.out / "config.json").write_text(json.dumps(result.config, indent=2, default=json_default))
    return result


def run_mechanisms(config: BenchConfig, out, mechanisms=("bennett",), *, argv: list[str] | None = None) -> dict:
    """The bench for each family of ``mechanisms``: "bennett" runs :func:`run` (the paper's task and path
    synthesis, unchanged); another family runs :func:`run_family`, whose section goes into table.md after
    Bennett's (or alone). Returns {mechanism: what each wrote}."""
    out = Path(out)
    done: dict = {}
    if "bennett" in mechanisms:
        done["bennett"] = run(config, out, argv=argv)
    for mech in (m for m in mechanisms if m != "bennett"):
        t0 = time.perf_counter()
        summary = run_family(
            mech, mode=config.mode, seed=config.seed, only=config.methods, progress=config.progress,
            fast_problems=config.problems, slow_problems=config.slow_problems, single_timing=config.single_timing,
        )  # fmt: skip
        summary["wall_s"] = time.perf_counter() - t0
        files = report_family.write_family(summary, out)
        table = out / "table.md"
        head = table.read_text() + "\n" if "bennett" in done and table.is_file() else "# ocon bench\n\n"
        table.write_text(head + report_family.family_section(summary))
        done[mech] = dict(files=files, summary={k: v for k, v in summary.items() if k != "rows"})
        cfg = out / "config.json"
        meta = json.loads(cfg.read_text()) if cfg.is_file() else {"argv": argv}
        meta.setdefault("mechanisms", {})[mech] = {k: v for k, v in summary.items() if k not in ("rows", "methods")}
        cfg.write_text(json.dumps(meta, indent=2, default=json_default))
    return done


def run_family(
    mechanism: str, *, mode: str = "quick", seed: int = 0, only=None, progress: bool = True,
    fast_problems: int | None = None, slow_problems: int | None = None, single_timing: int = 20,
) -> dict:  # fmt: skip
    """Another family's paper task: the test split of its default dataset (``ocon_env.family_data``), exact
    features recomputed from each test shape by the shared protocol (the dataset's own are low-passed),
    every registry method that serves the family on the same problems.

    Vectorized methods run once on ``fast_problems`` problems (batched time / problem) and one call each on
    ``single_timing`` of them (median time per call); the others one call per problem on ``slow_problems``
    (global searches) problems, whose median is their time per call. Defaults: quick 300 / 8, full the whole
    split / 200; a continuation family (Bricard) its own :data:`benchmarks.methods.FAMILY_PROBLEMS` in both
    modes, and its global searches a budget (:data:`benchmarks.methods.FAMILY_OPTIONS`) (``ocon bench``'s
    --problems, --slow-problems (0: all) and --single-timing set them). Returns the summary (per-method
    aggregates, ``rows`` per problem).
    """
    import agents
    from ocon_env import family_data
    from ocon_env.protocol import Protocol

    ds = family_data.default(mechanism).split("test")
    rng = np.random.default_rng(seed)
    order = rng.permutation(len(ds))
    full = mode == "full"
    small = bench_methods.FAMILY_PROBLEMS.get(mechanism)  # a continuation family: its own counts
    if small is not None:
        fast_problems = fast_problems or small[0]
        slow_problems = small[1] if slow_problems is None else slow_problems
        single_timing = small[2] if single_timing == 20 else single_timing  # 20: the CLI's default
    n_fast = len(ds) if (fast_problems is None and full) else min(fast_problems or 300, len(ds))
    n_slow = (
        len(ds)
        if slow_problems == 0
        else min(slow_problems or (200 if full else bench_methods.FAMILY_SLOW_QUICK), len(ds))
    )
    shapes = ds.shape[order[:n_fast]]
    feats = Protocol(mechanism, ds.c99).features(shapes)
    names, why = bench_methods.family_rows(mechanism)
    if only is not None:
        names = [n for n in names if n in set(only)]
    rows, agg = [], {}
    try:
        from tqdm.auto import tqdm
    except ImportError:  # pragma: no cover - tqdm is a dependency
        tqdm = None
    bar = tqdm(names, desc=f"bench {mechanism}", disable=not progress) if tqdm else names
    for name in bar:
        m = agents.get_method(name, mechanism=mechanism)
        fam = bench_methods.family(name)
        kw = dict(mechanism=mechanism, c99=ds.c99, **bench_methods.family_options(name, mechanism))
        try:
            agents.synthesize(feats[:1], name, rng=seed, **kw)  # burn-in (imports, caches), not timed
        except (agents.MethodUnavailable, ValueError) as exc:
            agg[name] = dict(family=fam, error=str(exc))
            continue
        if m.vectorized:
            res = agents.synthesize(feats, name, rng=seed, **kw)
            rows += _rows(mechanism, name, fam, "batched", res, res.wall_time / n_fast)
            solved, fits, nfev = res.success, res.fit, res.nfev
            n_sol = res.extras.get("n_solutions")
            timed = [agents.synthesize(feats[i], name, rng=seed + i, **kw) for i in range(min(single_timing, n_fast))]
            for i, r in enumerate(timed):
                rows += _rows(mechanism, name, fam, "single", r, r.wall_time, problem=i)
            single = float(np.median([r.wall_time for r in timed])) * 1e3
            batched, count = res.wall_time / n_fast * 1e3, n_fast
        else:
            timed = [agents.synthesize(feats[i], name, rng=seed + i, **kw) for i in range(n_slow)]
            for i, r in enumerate(timed):
                rows += _rows(mechanism, name, fam, "single", r, r.wall_time, problem=i)
            solved = np.array([r.success for r in timed])
            fits, nfev = np.array([r.fit for r in timed]), np.array([r.nfev for r in timed])
            single, batched, count, n_sol = float(np.median([r.wall_time for r in timed])) * 1e3, None, n_slow, None
        agg[name] = dict(
            family=fam, problems=int(count), solved=float(np.mean(solved)), median_fit=float(np.median(fits)),
            median_nfev=float(np.median(nfev)), single_ms=single, batched_ms=batched,
            note="nfev: LM evaluations (residual + central-difference Jacobian)" if "lm" in name else "",
        )  # fmt: skip
        if "budget" in kw:
            agg[name]["note"] = f"budget {kw['budget']} scored shapes a call: its time is a lower bound"
        if n_sol is not None:
            agg[name]["solutions"] = {str(k): int(v) for k, v in enumerate(np.bincount(n_sol)) if v}
    agg.update(_family_references(mechanism, shapes, feats, ds.c99))
    note = (
        f"{n_fast} test problems of the `{mechanism}` dataset (c99 = {ds.c99:.4g}, {len(ds)} in its test split; "
        f"seed {seed}) for the vectorized methods, {n_slow} for the others (one call each), paper's "
        "3 waypoints, fixed phase."
    )
    return dict(
        mechanism=mechanism, mode=mode, seed=seed, c99=ds.c99, data_config_hash=ds.config_hash,
        problems_note=note, fast_problems=n_fast, slow_problems=n_slow, methods=agg, rows=rows, why=why,
    )  # fmt: skip


def _family_references(mechanism: str, shapes, feats, c99: float) -> dict:
    """DESIGN.md section 4's reference rows on the family's problems, measured in the same run: the training
    split's median shape, its nearest neighbour in the flattened waypoint features, the shipped plain MLP
    (``mlp-reference-<family>``, where shipped) and the truth, each shape scored by the shared protocol."""
    from scipy.spatial import cKDTree

    from agents.result import SUCCESS_FIT
    from ocon_env import family_data
    from ocon_net.family import waypoint_fit  # a shape the protocol cannot drive scores INFEASIBLE_FIT

    train = family_data.default(mechanism).split("train")
    proposals = {"ref:median": np.broadcast_to(np.median(train.shape, axis=0), shapes.shape)}
    tree = cKDTree(train.features.reshape(len(train), -1))
    proposals["ref:nn"] = train.shape[tree.query(feats.reshape(len(feats), -1), k=1, workers=1)[1]]
    if f"mlp-reference-{mechanism}" in bench_methods.shipped_checkpoints(mechanism):
        from ocon_net import pretrained
        from ocon_net.family import shapes_of_targets

        mlp = pretrained.load(f"mlp-reference-{mechanism}")
        proposals["ref:mlp"] = shapes_of_targets(mlp.predict(feats)["shape"], mechanism)  # the model's targets
    proposals["ref:truth"] = shapes
    out = {}
    for name, x in proposals.items():
        fit = waypoint_fit(x, feats[..., :3], mechanism, c99)
        out[name] = dict(
            family="reference", problems=len(fit), solved=float(np.mean(fit <= SUCCESS_FIT)), median_fit=float(np.median(fit)),
            median_nfev=0.0, single_ms=None, batched_ms=None, note=bench_methods.FAMILY_REFERENCES[name],
        )  # fmt: skip
    return out


def _rows(mechanism, name, fam, timing, res, wall_s, problem=None) -> list[dict]:
    """Per-problem rows of a (batched or single) result; wall_ms: the call's time (batched: / problems)."""
    fit, ok, nfev = np.atleast_1d(res.fit), np.atleast_1d(res.success), np.atleast_1d(res.nfev)
    msgs = res.message if isinstance(res.message, list) else [res.message]
    n_sol = np.atleast_1d(res.extras.get("n_solutions", np.full(len(fit), -1)))
    first = 0 if problem is None else problem
    return [
        dict(mechanism=mechanism, method=name, family=fam, timing=timing, problem=first + i, fit=float(fit[i]),
             success=bool(ok[i]), nfev=int(nfev[i]), wall_ms=1e3 * wall_s, n_solutions=int(n_sol[i]) if n_sol[i] >= 0 else "",
             message=msgs[i])
        for i in range(len(fit))
    ]  # fmt: skip
