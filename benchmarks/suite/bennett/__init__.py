"""The paper's task ("bennett"): ``agents.synthesize`` on held-out rows of the paper's dataset.

:data:`PROTOCOL` is what the bench runner reads (:class:`benchmarks.suite.protocol.TaskProtocol`); the
problems, the worker side and the scoring are in :mod:`.problems`, :mod:`.runner` and :mod:`.scoring`.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ... import methods as methods_
from .. import plan
from ..config import BENNETT_PROTOCOLS, BenchConfig, Case
from . import runner, scoring
from .problems import Problems, dataset, make_problems

__all__ = ["PROTOCOL", "BennettProtocol", "Problems", "cases", "make_problems", "problem_counts"]

CODE_FILES = ("agents/*.py", "ocon_env/scoring.py", "ocon_env/features.py", "ocon_env/kinematics.py")
"""Sources outside the bench that determine this task's results (part of its shards' code hash)."""


def cases(config: BenchConfig) -> list[Case]:
    """The paper's cases of a run; the first is the main one (the paper protocol at N = 3 when it is run)."""
    ns = config.n_waypoints
    base = 3 if 3 in ns else ns[0]
    out: list[Case] = []
    for proto in config.protocols:
        if proto not in BENNETT_PROTOCOLS:
            continue
        counts = ns if (config.mode == "full" or proto == "paper") else (base,)
        for n in counts:
            if proto == "noisy":
                out += [Case(proto, n, lvl) for lvl in config.noise_levels]
            else:
                out.append(Case(proto, n))
    if not out:
        return []
    main = next((c for c in out if c.protocol == "paper" and c.n_waypoints == base), out[0])
    out.remove(main)
    return [dataclasses.replace(main, main=True)] + out


def problem_counts(config: BenchConfig, case: Case, method: str, m_test: int) -> int:
    """How many problems ``method`` runs in ``case`` (0 = none)."""
    quick = config.mode == "quick"
    t = methods_.tier(method)
    if t == "fast":
        n = config.problems if case.main else config.secondary_problems
        n = n if n is not None else ((2000 if case.main else 300) if quick else 0)
    elif t == "medium":
        n = (
            config.medium_problems
            if config.medium_problems is not None
            else ((100 if case.main else 25) if quick else 0)
        )
    else:
        if quick and not case.main and method not in methods_.QUICK_SECONDARY_SLOW:
            return 0
        n = config.slow_problems if config.slow_problems is not None else (10 if quick else 200)
    n = m_test if n == 0 else min(n, m_test)
    return max(n, 1)


def estimate_full_seconds(
    rows: list[dict], m_test: int, n_waypoints=(2, 3, 5), noise_levels=3, seeds: int = 3
) -> float:
    """Rough wall time of ``--full`` from this run's per-problem times (method's mean ms over its cases)."""
    per: dict = {}
    for r in rows:
        t = r.get("ms")
        if t is not None and not r.get("error"):
            per.setdefault(r["method"], []).append(t)
    n_cases = len(n_waypoints) * (3 + noise_levels)
    total_ms = 0.0
    for m, ts in per.items():
        n = 200 if methods_.tier(m) == "slow" else m_test
        total_ms += float(np.mean(ts)) * n * n_cases * seeds
    return total_ms / 1e3


class BennettProtocol:
    """The paper's task for the bench runner (see :class:`benchmarks.suite.protocol.TaskProtocol`)."""

    task = "bennett"
    protocols = BENNETT_PROTOCOLS
    fields = runner.FIELDS
    numeric = scoring.NUMERIC
    success_key = "solved_1e-09"

    def cases(self, config: BenchConfig) -> list[Case]:
        return cases(config)

    def context(self, config: BenchConfig) -> dict:
        ds = dataset(config.dataset)
        return dict(
            dataset=ds,
            m_test=len(ds.split("test").a12),
            data_hash=ds.content_hash,
            code_hash=plan.code_hash(plan.SUITE_FILES + ("benchmarks/suite/bennett/*.py",) + CODE_FILES),
            artefacts=plan.artefact_hashes(),
        )

    def knows(self, name: str) -> bool:
        """Whether ``name`` is a row of this task (a registry method, a checkpoint or option variant, a reference)."""
        registered, _ = methods_.registry_methods()
        if name in methods_.REFERENCES:
            return True
        return methods_.base(name) in registered and ("[" not in name or name in methods_.VARIANTS)

    def valid_names(self) -> list[str]:
        registered, _ = methods_.registry_methods()
        return registered + list(methods_.REFERENCES)

    def rows(self, config: BenchConfig) -> tuple[list[str], str | None]:
        """The rows to run: registry methods (or those of ``config.methods`` this task knows), other shipped
        checkpoints and variants, then the reference rows; with the reason when ``agents`` cannot be imported."""
        registered, why = methods_.registry_methods()
        base = methods_.base
        if config.methods is not None:
            wanted = [m for m in config.methods if not registered or self.knows(m)]
        else:
            wanted = registered or ["analytic"]
        if config.methods is None and "oconnet" in registered:
            default = (methods_.DEFAULT_CHECKPOINT, "mlp-reference")
            wanted += [f"oconnet@{c}" for c in methods_.shipped_checkpoints() if c not in default]
        if config.methods is None:
            wanted += [v for v in methods_.shipped_variants() if base(v) in registered]
        if config.references:
            refs = [r for r in methods_.REFERENCES if r != "ref:mlp" or methods_.mlp_reference_shipped()]
            wanted = wanted + [r for r in refs if r not in wanted]
        return wanted, why

    def make_problems(self, config: BenchConfig, case: Case, seed: int, n: int, ctx: dict) -> Problems:
        return make_problems(case, seed, n, ctx["dataset"])

    def problem_count(self, config: BenchConfig, case: Case, row: str, ctx: dict) -> int:
        return problem_counts(config, case, row, ctx["m_test"])

    def batched(self, row: str) -> bool:
        return methods_.tier(row) == "fast"

    def budget(self, config: BenchConfig, row: str) -> int | None:
        return config.budget

    def single_timing(self, config: BenchConfig) -> int:
        return config.single_timing

    def family(self, row: str) -> str:
        return methods_.family(row)

    def tier(self, row: str) -> str:
        return methods_.tier(row)

    def shard_spec(self, problems: Problems, idx) -> dict:
        return dict(rows=problems.rows[idx].tolist())

    def inputs(self, config: BenchConfig, problems: Problems, idx) -> runner.BennettInputs:
        return runner.BennettInputs(
            waypoints=problems.waypoints[idx],
            synth_kwargs=problems.synth_kwargs(idx),
            c99=problems.c99,
            dataset=config.dataset,
        )

    def empty_result(self, n: int) -> dict:
        return runner.empty_result(n)

    def run_shard(self, task, out: dict) -> None:
        runner.run_shard(task, out)

    def score(self, problems: Problems, row: str, merged: dict) -> dict:
        return scoring.score(problems, row, merged)

    def aggregate(self, config: BenchConfig, case: Case, row: str, per: dict, merged: dict) -> dict:
        return scoring.aggregate(case, row, per, merged, self.family(row))

    def per_problem(self, problems: Problems, row: str, per: dict, merged: dict) -> list[dict]:
        return scoring.per_problem(problems, row, per, merged, self.family(row))

    def speed_references(self) -> tuple[str, ...]:
        return methods_.scipy_global()

    def case_info(self, case: Case) -> dict:
        return dataclasses.asdict(case) | {
            "key": case.key,
            "label": case.label,
            "env_kwargs": case.env_kwargs,
            "twin_aware": case.twin_aware,
            "positions_fix_alpha": case.positions_fix_alpha,
            "task": self.task,
        }

    def run_info(self, config: BenchConfig, rows: list[dict], ctx: dict) -> dict:
        """Entries of config.json that only this task has."""
        ds = ctx["dataset"]
        return dict(
            dataset=dict(
                content_hash=ds.content_hash,
                c99=float(ds.c99),
                test_size=ctx["m_test"],
                path=config.dataset or "default",
            ),
            full_run_estimate_s=estimate_full_seconds(
                rows, ctx["m_test"], config.n_waypoints, len(config.noise_levels)
            ),
        )


PROTOCOL = BennettProtocol()
