"""The run: every task protocol's cases, problems and rows, planned into shards, executed (resuming from
saved shards), scored and aggregated. Writing the files is the report's job
(:func:`benchmarks.synthesis.run` does both)."""

from __future__ import annotations

import dataclasses
import os
import platform
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from . import executors, protocol
from .aggregate import add_speed_ratios, merge_shards, over_seeds
from .config import BenchConfig
from .plan import load_shard, plan, save_shard


@dataclass
class RunResult:
    """What a bench run produced (also written to its folder by the report)."""

    out: Path
    config: dict
    rows: list[dict]  # per (method, case, seed)
    summary: list[dict]  # per (method, case), over seeds
    per_problem: list[dict] = field(default_factory=list)
    files: list[Path] = field(default_factory=list)
    wall_s: float = 0.0
    problem_sets: dict = field(default_factory=dict, repr=False)  # (case key, seed) -> problems


def _check_methods(config: BenchConfig, protos) -> None:
    """Every name of ``config.methods`` must be a row of at least one task in the run (unless the registry
    could not be read: then every row becomes an error row that says why)."""
    valid = [n for p in protos for n in p.valid_names()]
    if config.methods is None or not valid:
        return
    unknown = [m for m in config.methods if not any(p.knows(m) for p in protos)]
    if unknown:
        raise ValueError(f"unknown method(s) {unknown}; valid: {', '.join(dict.fromkeys(valid))}")


def run(config: BenchConfig, out, *, argv: list[str] | None = None) -> RunResult:
    """Run the bench into folder ``out`` (shards only); returns the rows, aggregates and run facts."""
    t0 = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    protos = protocol.for_config(config)
    seeds = [config.seed + k for k in range(config.n_seeds)]
    parts = []  # per task: (proto, ctx, cases, rows, why)
    for proto in protos:
        ctx = proto.context(config)
        rows, why = proto.rows(config)
        parts.append((proto, ctx, proto.cases(config), rows, why))
    _check_methods(config, protos)

    problem_sets: dict = {}
    tasks = []
    for proto, ctx, cases, rows, why in parts:
        for seed in seeds:
            for case in cases:
                need = max((proto.problem_count(config, case, m, ctx) for m in rows), default=1)
                problems = proto.make_problems(config, case, seed, need, ctx)
                problem_sets[(case.key, seed)] = problems
                planned = plan(config, proto, case, problems, rows, ctx)
                if why:
                    planned = [
                        t if t.method.startswith("ref:") else dataclasses.replace(t, preset_error=why) for t in planned
                    ]
                tasks += planned

    results, todo, reused = _resume(tasks, out / "shards", config.resume)
    todo.sort(key=lambda t: (protocol.get(t.task).tier(t.method) != "fast", t.seed, t.case_key))
    bar = _bar(len(todo), config.progress, reused)
    for t, res in executors.execute(todo, config):
        res["hash"] = t.key
        results[t.shard] = res
        if not res.get("error"):
            save_shard(out / "shards" / t.shard, res)
        if bar is not None:
            bar.set_postfix_str(f"{t.case_key} {t.method}", refresh=False)
            bar.update(1)
    if bar is not None:
        bar.close()

    all_rows, summary, per_problem = [], [], []
    cases_by_key = {c.key: c for _, _, cases, _, _ in parts for c in cases}
    for proto, _, _, _, _ in parts:
        mine = [t for t in tasks if t.task == proto.task]
        rows, per = _collect(config, proto, mine, results, problem_sets, cases_by_key)
        add_speed_ratios(rows, proto.speed_references(), proto.success_key)
        all_rows += rows
        summary += over_seeds(rows, proto.numeric)
        per_problem += per
    wall = time.perf_counter() - t0
    info = _run_info(config, parts, all_rows, seeds, argv)
    info.update(shards=dict(total=len(tasks), reused=reused, run=len(todo)), wall_s=wall)
    for proto, ctx, cases, _, _ in parts:
        keys = {c.key for c in cases}
        info.update(proto.run_info(config, [r for r in all_rows if r["case"] in keys], ctx))
    return RunResult(out, info, all_rows, summary, per_problem, wall_s=wall, problem_sets=problem_sets)


def _resume(tasks, shard_dir: Path, resume: bool):
    results: dict = {}
    todo = []
    reused = 0
    for t in tasks:
        prev = load_shard(shard_dir / t.shard, t) if resume else None
        if prev is not None:
            results[t.shard] = prev
            reused += 1
        elif t.preset_error:
            results[t.shard] = dict(method=t.method, idx=list(t.idx), error=t.preset_error, hash=t.key)
        else:
            todo.append(t)
    return results, todo, reused


def _collect(config, proto, tasks, results, problem_sets, cases_by_key) -> tuple[list[dict], list[dict]]:
    groups: dict = {}
    for t in tasks:
        groups.setdefault((t.case_key, t.seed, t.method), []).append((t, results[t.shard]))
    rows, per_problem = [], []
    for (ckey, seed, method), shards in groups.items():
        problems, case = problem_sets[(ckey, seed)], cases_by_key[ckey]
        m = merge_shards(shards, proto.fields)
        per = proto.score(problems, method, m)
        row = proto.aggregate(config, case, method, per, m)
        row["seed"] = seed
        if m["errors"] and not m["error"]:
            row["partial_errors"] = m["errors"][:3]
        rows.append(row)
        per_problem += proto.per_problem(problems, method, per, m)
    return rows, per_problem


def _run_info(config: BenchConfig, parts, rows, seeds, argv) -> dict:
    """config.json's facts about the run (the report adds its own)."""
    by_task = {proto.task: (proto, ctx, cases, names, why) for proto, ctx, cases, names, why in parts}
    bennett = by_task.get("bennett")
    path = by_task.get("path")
    return dict(
        config=dataclasses.asdict(config),
        command=" ".join(["ocon", "bench"] + list(argv)) if argv is not None else None,
        argv=sys.argv,
        cases=[proto.case_info(c) for proto, _, cases, _, _ in parts for c in cases],
        seeds=seeds,
        methods=bennett[3] if bennett else [],
        path_methods=path[3] if path else [],
        agents_error=next((why for *_, why in parts if why), None),
        problem_counts={
            c.key: {m: proto.problem_count(config, c, m, ctx) for m in names}
            for proto, ctx, cases, names, _ in parts
            for c in cases
        },
        dataset=None,
        code_hash=bennett[1]["code_hash"] if bennett else None,
        path_code_hash=path[1]["code_hash"] if path else None,
        artefacts=parts[0][1]["artefacts"] if parts else {},
        versions=_versions(),
        git=_git(),
        machine=_machine(),
        date=time.strftime("%Y-%m-%d %H:%M:%S %Z"),
    )


def _machine() -> dict:
    cpu = platform.processor()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        load = os.getloadavg()
    except OSError:
        load = None
    return dict(
        platform=platform.platform(),
        cpu=cpu,
        cpu_count=os.cpu_count(),
        affinity=len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        load_avg_at_start=load,
        python=sys.version.split()[0],
    )


def _versions() -> dict:
    import importlib.metadata as md

    out = {}
    for pkg in (
        "ocon",
        "numpy",
        "scipy",
        "torch",
        "gymnasium",
        "stable-baselines3",
        "cvxpy",
        "matplotlib",
        "ray",
        "cma",
    ):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            out[pkg] = None
    return out


def _git() -> dict:
    import subprocess

    root = Path(__file__).resolve().parents[2]
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=10
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=root,
            capture_output=True,
            text=True,
            timeout=10,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return {}
    return dict(commit=commit or None, dirty=bool(dirty))


def _bar(total: int, enabled: bool, reused: int):
    if not enabled or total == 0:
        return None
    from tqdm.auto import tqdm

    return tqdm(
        total=total,
        desc=f"ocon bench ({reused} shards reused)" if reused else "ocon bench",
        unit="task",
        file=sys.stderr,
    )
