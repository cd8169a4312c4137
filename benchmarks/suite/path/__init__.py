"""Path synthesis ("path", DESIGN.md sections 8 and 10): ``agents.synthesize_path`` on generated problems.

:data:`PROTOCOL` is what the bench runner reads (:class:`benchmarks.suite.protocol.TaskProtocol`); the
problems, the worker side and the scoring are in :mod:`.problems`, :mod:`.runner` and :mod:`.scoring`.

Rows: every path method of the registry (``agents.path_methods()``) except local refinements, which need
a start (``x0``; the LM-from-random-starts reference row measures LM), plus the references of
:data:`benchmarks.methods.PATH_REFERENCES`. How many problems a row runs depends on its cost tier
(registry facts): vectorized methods and the design references run on ``path_problems``; per-problem
methods that are not searches (priors, amortized ones, LM from one random start) on
``path_medium_problems``; searches on ``path_slow_problems``, with a design-evaluation budget in quick mode
(``path_budget``). The tables print the counts and the budget.

``path-wide`` (issue 23) runs every row on the stored sets of the separate generator family
:mod:`ocon_env.path_wide` at N = 6, 8, 12 (:func:`.problems.wide_problems`), at most their 100 problems.

Opt-in protocols (not in a run without ``--protocols``): ``path-shapes`` runs :data:`SHAPES_ROWS` on
targets no Bennett linkage traces exactly, one case per wall time of ``BenchConfig.shapes_seconds``; its
searches get a design-evaluation budget sized in the worker from their own evaluation rate measured
there, so that each call takes about that time (:func:`.runner.sized_budget`), and the rest run once.
``path-peer`` runs, at N = 5, the fast rows, the references and the peer rows of
:data:`benchmarks.methods.PEER_ROWS` (where their library is installed).
"""

from __future__ import annotations

import dataclasses

from ... import methods as methods_
from .. import plan
from ..config import PATH_PROTOCOLS, BenchConfig, Case
from . import runner, scoring
from .problems import CASE_N, WIDE_N, WIDE_SIZE, PathProblems, make_path_problems

__all__ = ["PROTOCOL", "PathProblems", "PathProtocol", "cases", "make_path_problems"]

CODE_FILES = (
    "agents/*.py",
    "ocon_env/path/*.py",
    "ocon_env/mechanisms/**/*.py",
    "ocon_env/path_data.py",
    "ocon_env/kinematics.py",
)
"""Sources outside the bench that determine this task's results (part of its shards' code hash)."""
QUICK_COUNTS = {"fast": (50, 10), "medium": (10, 4), "slow": (3, 2)}
"""--quick problem counts per tier: (path at each N, the other path cases)."""
FULL_COUNTS = {"fast": 500, "medium": 100, "slow": 20}
QUICK_BUDGET = 2500
"""--quick: design evaluations per problem for the path searches."""
QUICK_SECONDARY_SEARCH = ("multistart_lm",)
"""In --quick, the only slow rows run outside the main path cases (``path`` at each N): the search
representative (the strongest search here, and the one issue 11 compares the prior with on arcs)."""
QUICK_SINGLE_TIMING = 5
"""In --quick, vectorized path rows time this many problems one call each (at most ``single_timing``)."""
SHAPES_ROWS = (
    "oconnet+atlas+lm",
    "oconnet+lm",
    "multistart_lm",
    "cma",
    "de",
    "dual_annealing",
    "oconnet+cma",
    "ref:random",
    "ref:lm-random",
)
"""path-shapes rows (issue 11): the learned priors (with and without the atlas) and every search, a random
design placed on the points, LM from one random start. No true design, so no ``ref:truth``."""
PEER_COUNTS = (10, 50)
"""path-peer problems per row: (--quick, --full); ``path_problems`` overrides both."""


def cases(config: BenchConfig) -> list[Case]:
    """The path cases of a run, in protocol order; ``path`` at each of its waypoint counts is a main case."""
    out: list[Case] = []
    for proto in config.protocols:
        if proto == "path":
            out += [Case(proto, n, main=True) for n in config.path_n_waypoints]
        elif proto == "path-noisy":
            out += [Case(proto, CASE_N[proto], lvl) for lvl in config.path_noise_levels]
        elif proto == "path-shapes":
            out += [Case(proto, CASE_N[proto], seconds=t) for t in config.shapes_seconds]
        elif proto == "path-wide":
            out += [Case(proto, n) for n in WIDE_N]
        elif proto in PATH_PROTOCOLS:
            out.append(Case(proto, CASE_N[proto]))
    return out


class PathProtocol:
    """Path synthesis for the bench runner (see :class:`benchmarks.suite.protocol.TaskProtocol`)."""

    task = "path"
    protocols = PATH_PROTOCOLS
    fields = runner.FIELDS
    numeric = scoring.NUMERIC
    success_key = "solved"

    def cases(self, config: BenchConfig) -> list[Case]:
        return cases(config)

    def context(self, config: BenchConfig) -> dict:
        return dict(
            code_hash=plan.code_hash(plan.SUITE_FILES + ("benchmarks/suite/path/*.py",) + CODE_FILES),
            artefacts=plan.artefact_hashes(),
        )

    def knows(self, name: str) -> bool:
        """Whether ``name`` is a row of this task (a registry path method or a path reference)."""
        registered, _ = methods_.registry_methods(task="path")
        return name in methods_.PATH_REFERENCES or name in methods_.PEER_ROWS or methods_.base(name) in registered

    def valid_names(self) -> list[str]:
        registered, _ = methods_.registry_methods(task="path")
        return registered + list(methods_.PATH_REFERENCES) + list(methods_.PEER_ROWS)

    def rows(self, config: BenchConfig) -> tuple[list[str], str | None]:
        """Registry path methods (or those of ``config.methods`` that are path rows), minus local
        refinements, then the references (and the peers when path-peer runs); with the reason when ``agents``
        cannot be imported."""
        registered, why = methods_.registry_methods(task="path")
        wanted = list(registered) if config.methods is None else [m for m in config.methods if self.knows(m)]
        wanted = [m for m in wanted if not methods_.needs_start(m, "path") and m not in methods_.PEER_ROWS]
        if config.quick:  # the atlas rows on a 100,000-entry atlas (methods_.PATH_VARIANTS)
            wanted = [methods_.QUICK_PATH_ROWS.get(m, m) for m in wanted]
        if config.references:
            wanted += [r for r in methods_.PATH_REFERENCES if r not in wanted]
        if "path-peer" in config.protocols:
            wanted += [p for p in methods_.PEER_ROWS if config.methods is None or p in config.methods]
        return wanted, why

    def skipped(self, config: BenchConfig) -> list[str]:
        """Registry path methods not run because they refine a given start."""
        registered, _ = methods_.registry_methods(task="path")
        return [m for m in registered if methods_.needs_start(m, "path")]

    def make_problems(self, config: BenchConfig, case: Case, seed: int, n: int, ctx: dict) -> PathProblems:
        return make_path_problems(config, case, seed, n)

    def problem_count(self, config: BenchConfig, case: Case, row: str, ctx: dict) -> int:
        if case.protocol == "path-shapes":
            return len(config.path_shapes) if row in SHAPES_ROWS or methods_.base(row) in SHAPES_ROWS else 0
        peer = row in methods_.PEER_ROWS
        if case.protocol == "path-peer":
            if not (peer or row.startswith("ref:") or self.tier(row) == "fast"):
                return 0
            own = config.path_problems
            return max(int(own), 1) if own is not None else PEER_COUNTS[0 if config.quick else 1]
        if peer:
            return 0
        t = self.tier(row)
        if t == "slow" and config.quick and not case.main and methods_.base(row) not in QUICK_SECONDARY_SEARCH:
            return 0
        own = {"fast": config.path_problems, "medium": config.path_medium_problems, "slow": config.path_slow_problems}[
            t
        ]
        if own is not None:
            count = max(int(own), 1)
        elif config.quick:
            count = QUICK_COUNTS[t][0 if case.main else 1]
        else:
            count = FULL_COUNTS[t]
        return min(count, WIDE_SIZE) if case.protocol == "path-wide" else count  # its stored sets' size

    def single_timing(self, config: BenchConfig) -> int:
        return min(config.single_timing, QUICK_SINGLE_TIMING) if config.quick else config.single_timing

    def batched(self, row: str) -> bool:
        return self.tier(row) == "fast"

    def budget(self, config: BenchConfig, row: str) -> int | None:
        if self.tier(row) != "slow":
            return None
        if config.path_budget is not None:
            return config.path_budget
        return QUICK_BUDGET if config.quick else None

    def family(self, row: str) -> str:
        return methods_.family(row, "path")

    def tier(self, row: str) -> str:
        return methods_.tier(row, "path")

    def shard_spec(self, problems: PathProblems, idx) -> dict:
        return dict(
            problems=plan.sha([problems.waypoints[idx].tolist(), problems.x[idx].tolist()]),
            timing=problems.timing,
            frame=problems.frame,
        )

    def inputs(self, config: BenchConfig, problems: PathProblems, idx) -> runner.PathInputs:
        return runner.PathInputs(
            waypoints=problems.waypoints[idx],
            truth=problems.x[idx],
            timing=problems.timing,
            frame=problems.frame,
            seconds=problems.case.seconds,
        )

    def empty_result(self, n: int) -> dict:
        return runner.empty_result(n)

    def run_shard(self, task, out: dict) -> None:
        runner.run_shard(task, out)

    def score(self, problems: PathProblems, row: str, merged: dict) -> dict:
        return scoring.score(problems, row, merged)

    def aggregate(self, config: BenchConfig, case: Case, row: str, per: dict, merged: dict) -> dict:
        return scoring.aggregate(case, row, per, merged, self.family(row), self.budget(config, row))

    def per_problem(self, problems: PathProblems, row: str, per: dict, merged: dict) -> list[dict]:
        return scoring.per_problem(problems, row, per, merged, self.family(row))

    def speed_references(self) -> tuple[str, ...]:
        return methods_.path_searches()

    def case_info(self, case: Case) -> dict:
        return dataclasses.asdict(case) | {
            "key": case.key,
            "label": case.label,
            "env_kwargs": case.env_kwargs,
            "twin_aware": False,
            "positions_fix_alpha": True,
            "task": self.task,
            "timing": "free",
            "frame": case.frame,
            "solved_rule": scoring.solved_rule(case),
        }

    def run_info(self, config: BenchConfig, rows: list[dict], ctx: dict) -> dict:
        """Entries of config.json that only this task has."""
        from ... import peers
        from .problems import CHUNK, generator_config

        generated = [c for c in cases(config) if c.protocol not in ("path-shapes", "path-wide")]
        extra = {}
        if "path-shapes" in config.protocols:
            extra["shapes"] = dict(
                targets=list(config.path_shapes),
                source="ocon_env.path_shapes.shape_targets",
                seconds=list(config.shapes_seconds),
                rows=list(SHAPES_ROWS),
                sized_rows=[m for m in SHAPES_ROWS if runner.is_sized(m)],
                sizing=runner.SIZING_RULE,
            )
        if "path-wide" in config.protocols:
            from .problems import WIDE_CARD, read_wide_card

            card = read_wide_card()
            extra["wide"] = dict(
                generator=card["generator"],
                card=WIDE_CARD,
                files={k: dict(sha256=v["sha256"][:16], config=v["config"]) for k, v in card["files"].items()},
            )
        if "path-peer" in config.protocols:
            extra["peers"] = {p: dict(installed=peers.available()) for p in methods_.PEER_ROWS}
        return dict(
            path=dict(
                generator="ocon_env.path_data.generate",
                set_size=CHUNK,
                generator_configs={
                    c.key: generator_config(config, c, 0).to_dict() | {"seed": "per set (problems.csv.gz)"}
                    for c in generated
                },
                skipped=self.skipped(config),
                search_budget=config.path_budget or (QUICK_BUDGET if config.quick else None),
                counts=QUICK_COUNTS if config.quick else FULL_COUNTS,
                **extra,
            )
        )


PROTOCOL = PathProtocol()
