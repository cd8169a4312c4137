"""Plan and shards: the typed :class:`Task` a worker runs, how tasks are cut and named, and their files.

A task is one bench row (a registry method or a reference row) on one shard of one case's problems for
one seed. A vectorized method gets one task for all its problems; any other method gets shards of
``shard_size`` problems (the unit of parallelism and of resuming). Each shard's result is saved as JSON
under ``<out>/shards/`` named by a hash of everything that determines it (row, case, seed, problems,
budget, seeds of the stochastic methods, the data's hash, the code's and the shipped artefacts'
hashes), so an interrupted run resumes where it stopped and a changed configuration never mixes with
old results.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ocon_env.files import write_bytes_atomic

from .config import BenchConfig, Case, seed_sequence

_ROOT = Path(__file__).resolve().parents[2]


@dataclass(frozen=True, eq=False)
class Task:
    """One shard of work: what a worker process needs, and nothing it does not (picklable, JSON-free).

    Attributes:
        task: "bennett" or "path": which protocol runs it (:func:`benchmarks.suite.protocol.get`).
        method: the bench row (a registry name, a variant ``name@checkpoint`` / ``name[options]``, or
            ``ref:...``).
        case_key: the case (:attr:`Case.key`).
        seed: the run seed the problems were drawn with.
        idx: positions of the shard's problems in the case's problem set.
        rng: one seed per problem (a vectorized method uses the first for the whole batch).
        batched: one call for all problems (a vectorized method), else one call per problem.
        single_timing: problems timed again one call each (batched tasks).
        budget: evaluation budget per problem (None: the method's own limits).
        threads: torch intra-op threads in the worker (None: torch's default).
        inputs: the task's own inputs (``BennettInputs`` or ``PathInputs``: waypoints and keywords).
        key: the shard's configuration hash.
        shard: the shard file, relative to ``<out>/shards``.
        preset_error: set when the row cannot run at all (agents not importable): no work is done.
    """

    task: str
    method: str
    case_key: str
    seed: int
    idx: tuple[int, ...]
    rng: tuple[int, ...]
    batched: bool
    single_timing: int
    budget: int | None
    threads: int | None
    inputs: Any
    key: str
    shard: str
    preset_error: str | None = None

    def __len__(self) -> int:
        return len(self.idx)


def sha(obj) -> str:
    """sha256 of the JSON form of ``obj`` (keys sorted)."""
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()


SUITE_FILES = ("benchmarks/methods.py", "benchmarks/suite/*.py")
"""Sources of the bench itself that are part of every shard's code hash (with each task's own)."""


def code_hash(patterns: tuple[str, ...]) -> str:
    """Hash of the sources (glob patterns relative to the repository root) that determine results."""
    h = hashlib.sha256()
    files = sorted({f for p in patterns for f in _ROOT.glob(p) if f.is_file()})
    for f in files:
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()


def artefact_hashes() -> dict:
    """sha256 of the shipped checkpoints and policies (what the amortized methods load)."""
    out = {}
    for pattern in ("ocon_net/pretrained/*.pt", "agents/policies/*.zip"):
        for f in sorted(_ROOT.glob(pattern)):
            out[str(f.relative_to(_ROOT))] = hashlib.sha256(f.read_bytes()).hexdigest()
    return out


def _safe(method: str) -> str:
    return method.replace("+", "_plus_").replace(":", "_").replace("@", "_at_").replace("[", "_").replace("]", "")


def plan(config: BenchConfig, proto, case: Case, problems, rows: list[str], ctx: dict) -> list[Task]:
    """Tasks for one case and seed: one per vectorized row, shards of ``shard_size`` for the others.

    ``proto`` (the case's task protocol) says how many problems each row runs, whether it is batched,
    its budget, and the inputs and hash spec of a shard of ``problems``.
    """
    tasks = []
    for method in rows:
        n = proto.problem_count(config, case, method, ctx)
        if n <= 0:
            continue
        n = min(n, len(problems))
        batched = proto.batched(method)
        budget = proto.budget(config, method)
        single = proto.single_timing(config)
        base = seed_sequence(problems.seed, "method", case.key, method)
        rng_all = [int(x) for x in np.random.SeedSequence(base.entropy, spawn_key=(1,)).generate_state(n, np.uint32)]
        if batched:
            chunks = [np.arange(n)]
            rngs = [[int(base.generate_state(1, np.uint32)[0])]]
        else:
            chunks = [np.arange(i, min(i + config.shard_size, n)) for i in range(0, n, config.shard_size)]
            rngs = [[rng_all[j] for j in c] for c in chunks]
        for k, (idx, rng) in enumerate(zip(chunks, rngs, strict=True)):
            spec = dict(
                method=method,
                case=dataclasses.asdict(case) | {"main": None},
                seed=problems.seed,
                **proto.shard_spec(problems, idx),
                budget=budget,
                batched=batched,
                single_timing=single if batched else 0,
                rng=rng,
                data=ctx.get("data_hash"),
                code=ctx["code_hash"],
                artefacts=ctx["artefacts"],
            )
            key = sha(spec)[:16]
            tasks.append(
                Task(
                    task=proto.task,
                    method=method,
                    case_key=case.key,
                    seed=problems.seed,
                    idx=tuple(int(i) for i in idx),
                    rng=tuple(rng),
                    batched=batched,
                    single_timing=single,
                    budget=budget,
                    threads=config.threads,
                    inputs=proto.inputs(config, problems, idx),
                    key=key,
                    shard=f"{case.key}/s{problems.seed}/{_safe(method)}-{k:04d}-{key}.json",
                )
            )
    return tasks


def json_default(o):
    """``json.dumps`` fallback for numpy values (and str() for anything else)."""
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    return str(o)


def save_shard(path: Path, result: dict) -> None:
    write_bytes_atomic(path, json.dumps(result, default=json_default).encode())


def load_shard(path: Path, task: Task) -> dict | None:
    """A saved shard result for ``task``, or None (missing, unreadable, another hash, or an error: retried)."""
    try:
        res = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    if res.get("hash") != task.key or res.get("error"):
        return None  # errors are retried on resume
    return res
