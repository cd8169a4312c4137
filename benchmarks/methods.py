"""The bench's rows, read from the registry: what each row runs, its family, cost tier and display order.

A bench row is a registry method (``agents.registry.REGISTRY``), a registry method with another shipped
checkpoint (``oconnet@NAME``) or with options (``sb3_ppo[refine]``, :data:`VARIANTS`), or a reference
row (``ref:...``, :data:`REFERENCES`, :data:`PATH_REFERENCES`). Every fact about a method comes from its
registry entry for the row's task ("bennett": ``agents.synthesize``; "path": ``agents.synthesize_path``,
whose registry names carry the ``path:`` prefix while the rows use the short names); this module only
adds the rows the registry does not know. ``agents`` is imported lazily, so a bench whose ``agents``
cannot be imported still writes a table that says why.
"""

from __future__ import annotations

import json
from pathlib import Path

REFERENCE_FAMILY = "reference"
PEER_FAMILY = "peer"

REFERENCES = {
    "ref:median": "median parameters (training split)",
    "ref:zero": "all-zero trajectory",
    "ref:mlp": "plain MLP on standardized features (pretrained 'mlp-reference')",
}
"""Reference rows (DESIGN.md section 4) that are not registry methods. Nearest neighbour, NN + LM and
the analytic inverse are the registry's ``atlas``, ``atlas+lm`` and ``analytic``, labelled as such."""
REFERENCE_LABELS = {"atlas": "nearest neighbour", "atlas+lm": "nearest neighbour + LM", "analytic": "analytic inverse"}

VARIANTS = {
    "sb3_ppo[refine]": ("sb3_ppo", {"mode": "refine"}, "agents/policies/ppo-refine.zip"),
    "sb3_sac[refine]": ("sb3_sac", {"mode": "refine"}, "agents/policies/sac-refine.zip"),
}
"""Rows that run a registry method with options: the shipped refinement-mode policies (H proposals in the env)."""

DEFAULT_CHECKPOINT = "oconnet-compact"
"""The checkpoint the ``oconnet`` methods load; other shipped checkpoints get rows ``oconnet@<name>``."""

PATH_REFERENCES = {
    "ref:truth": "the true design (its own fit)",
    "ref:random": "random design placed on the waypoints",
    "ref:lm-random": "LM from one random start (`multistart_lm`, starts = 1)",
}
"""Path reference rows (issue 11): the truth's own fit (on noisy waypoints: the noise floor), a random
design from the problems' own distribution placed on the waypoints' centroid, RMS radius and principal
axes (what a fit is worth before any search), and LM from random starts."""
FAMILY_REFERENCES = {
    "ref:median": "median shape of the training split",
    "ref:nn": "nearest training shape in the 21-d waypoint features",
    "ref:mlp": "plain MLP on standardized features (pretrained 'mlp-reference-<family>')",
    "ref:truth": "the true shape (its own fit)",
}
"""Another family's reference rows (DESIGN.md section 4), measured by ``benchmarks.synthesis.run_family``."""
PATH_REFERENCE_RUNS = {"ref:lm-random": ("multistart_lm", {"starts": 1})}
"""Path reference rows that run a registry method with options."""
QUICK_ATLAS_SIZE = 100_000
PATH_VARIANTS = {f"{m}[100k]": (m, {"size": QUICK_ATLAS_SIZE}) for m in ("atlas", "atlas+lm", "oconnet+atlas+lm")}
"""Path rows that run a registry method with options: --quick's atlas rows look up a 100,000-entry atlas
(built in about 20 s on first use; the default million takes about 3 minutes, once per machine). Measured
on 100 held-out problems: ``atlas+lm`` solves 92 % / 98 % (N = 6 / 8) with 100,000 entries, 90 % / 96 %
with a million; alone, the nearest of a million fits a little closer (median 0.039 against 0.045)."""
QUICK_PATH_ROWS = {base: row for row, (base, _) in PATH_VARIANTS.items()}
"""--quick's stand-ins: registry row -> its variant."""


def path_run(row: str) -> tuple[str, dict]:
    """(registry method, options) a path row runs: a reference run or variant's, else the row's base name."""
    if row in PATH_REFERENCE_RUNS:
        return PATH_REFERENCE_RUNS[row]
    if row in PATH_VARIANTS:
        return PATH_VARIANTS[row]
    return base(row), {}


PEER_ROWS = {
    "peer:rational-linkages": "rational-linkages' 5-point interpolation (quadratic motion, factorized; GPL-3 peer)",
}
"""Peer rows (issue 11): another library's method, run by the bench where it is installed
(:mod:`benchmarks.peers`; the optional extra ``peers``), never imported by the package."""
PEER_NOT_INSTALLED = "GPL-3 peer, optional extra `peers`, not installed"
"""A peer row's message when its library is missing."""

QUICK_SECONDARY_SLOW = ("de",)
"""In --quick, the only global search run outside the main case (the fastest one, as the search representative)."""


def _registry() -> dict:
    try:
        from agents.registry import REGISTRY
    except ImportError:
        return {}
    return REGISTRY


def _path_prefix() -> str:
    try:
        from agents.registry import PATH_PREFIX
    except ImportError:
        return "path:"
    return PATH_PREFIX


def entry(row: str, task: str = "bennett"):
    """The registry entry (``agents.registry.Method``) a row runs for ``task``, or None (reference rows,
    unknown names). Path rows use the short names (``de`` runs ``path:de``)."""
    if row.startswith("ref:"):
        row = PATH_REFERENCE_RUNS.get(row, (row, {}))[0] if task == "path" else row
        if row.startswith("ref:"):
            return None
    reg = _registry()
    if task == "bennett":
        return reg.get(base(row))
    name = base(row)
    for key in (_path_prefix() + name, name):
        m = reg.get(key)
        if m is not None and task in getattr(m, "tasks", ("bennett",)):
            return m
    return None


def families() -> tuple[str, ...]:
    """The report's families in table order: the registry's, then the reference rows."""
    try:
        from agents.registry import FAMILIES
    except ImportError:
        return (PEER_FAMILY, REFERENCE_FAMILY)
    return (*FAMILIES, PEER_FAMILY, REFERENCE_FAMILY)


def base(row: str) -> str:
    """The registry name a row runs (``oconnet@NAME`` -> ``oconnet``, ``sb3_ppo[refine]`` -> ``sb3_ppo``)."""
    if row in VARIANTS:
        return VARIANTS[row][0]
    try:
        from agents.registry import base_name
    except ImportError:
        return row.partition("@")[0].partition("[")[0]
    return base_name(row)


def family(row: str, task: str = "bennett") -> str:
    """The row's family (the registry's; "reference" for reference rows, "peer" for peer rows; "amortized"
    for unknown names)."""
    if row in PEER_ROWS:
        return PEER_FAMILY
    if row.startswith("ref:"):
        return REFERENCE_FAMILY
    m = entry(row, task)
    return m.family if m is not None else "amortized"


def tier(row: str, task: str = "bennett") -> str:
    """The row's cost tier: "fast" (vectorized: one call for all problems), "medium" or "slow" (global search).

    Path rows: a registry entry that is a search (kind "search") or marked slow is "slow" whatever its
    flags say otherwise (a path search takes seconds per problem); the path references that draw designs
    are "fast", LM from random starts "medium".
    """
    if row in VARIANTS:
        return "medium"  # the refinement policies step an env per problem: one call per problem
    if task == "path" and row in PATH_REFERENCE_RUNS:
        return "medium"
    if row.startswith("ref:"):
        return "fast"
    m = entry(row, task)
    if m is None:
        return "medium"
    if task == "path" and not m.vectorized and (m.slow or m.kind == "search"):
        return "slow"
    return m.tier


def needs_start(row: str, task: str = "bennett") -> bool:
    """A local refinement (registry kind "local"): it needs a start ``x0``. The path bench does not run
    those from nothing (its LM-from-random-starts reference row is that measurement)."""
    m = entry(row, task)
    return m is not None and m.kind == "local"


def display_key(row: str, task: str = "bennett") -> tuple[int, int, str]:
    """Sort key of a row in the report: family, then the registry's display position, then the name."""
    order = families()
    fam = family(row, task)
    m = entry(row, task) if not row.startswith("ref:") else None
    pos = m.display if m is not None else len(_registry())
    return (order.index(fam) if fam in order else 9, pos, row)


def scipy_global() -> tuple[str, ...]:
    """The scipy global searches (slow "search" methods) the speed-ratio column is measured against."""
    return tuple(n for n, m in _registry().items() if m.slow and m.kind == "search" and "bennett" in m.tasks)


def path_searches() -> tuple[str, ...]:
    """The path rows that are searches (registry kind "search"): the path speed ratio's references."""
    names, _ = registry_methods(task="path")
    return tuple(n for n in names if (m := entry(n, "path")) is not None and m.kind == "search")


def registry_methods(task: str = "bennett") -> tuple[list[str], str | None]:
    """The registry's method names of ``task`` (path: the short names of ``agents.path_methods()``),
    or ([], why) when ``agents`` cannot be imported."""
    try:
        if task == "path":
            from agents import path_methods

            return list(path_methods()), None
        from agents.registry import methods
    except Exception as exc:  # noqa: BLE001 - any import failure becomes a message in the table
        return [], f"agents could not be imported: {type(exc).__name__}: {exc}"
    return list(methods()), None


def _root() -> Path:
    return Path(__file__).resolve().parents[1]


def _is_prior(pt: Path) -> bool:
    """A shipped path or motion prior (``ocon_net.path_prior``, ``ocon_net.motion_prior``: named ``path-*`` or
    ``motion-*``, card format ``ocon_net-path-...`` / ``ocon_net-motion-...``), which the paper's ``oconnet``
    method cannot load."""
    if pt.stem.startswith(("path-", "motion-")):
        return True
    try:
        card = json.loads(pt.with_suffix(".json").read_text())
    except (OSError, ValueError):
        return False
    return isinstance(card, dict) and str(card.get("format", "")).startswith(("ocon_net-path", "ocon_net-motion"))


def _card_mechanism(pt: Path) -> str:
    """The family a shipped checkpoint was trained for (its card's model config; cards before families: bennett)."""
    try:
        card = json.loads(pt.with_suffix(".json").read_text())
    except (OSError, ValueError):
        return "bennett"
    return str(((card or {}).get("model_config") or {}).get("mechanism") or "bennett")


def shipped_checkpoints(mechanism: str = "bennett") -> list[str]:
    """Names of the paper-task checkpoints ocon_net ships for ``mechanism`` (``ocon_net/pretrained/<name>.pt``;
    path and motion priors and other families' models excluded: a Goldberg model cannot answer a Bennett problem)."""
    pts = (_root() / "ocon_net" / "pretrained").glob("*.pt")
    return sorted(f.stem for f in pts if not _is_prior(f) and _card_mechanism(f) == mechanism)


def mlp_reference_shipped() -> bool:
    """Whether ocon_net ships the plain standardized MLP of DESIGN.md section 4 ('mlp-reference')."""
    return "mlp-reference" in shipped_checkpoints()


def shipped_variants() -> list[str]:
    """The :data:`VARIANTS` whose policy file is shipped."""
    return [v for v, (_, _, f) in VARIANTS.items() if (_root() / f).is_file()]


FAMILY_SLOW_QUICK = 8
"""--quick: problems per global search (de, cma) of another family's paper task (about 0.7 s / 2 s each on
Goldberg); --full runs 200."""
FAMILY_PROBLEMS = {"bricard-line": (24, 3, 4), "bricard-plane": (22, 3, 4)}
"""A continuation family's problem counts (vectorized methods' batch, global searches' calls, single-call
timings) in both modes, where each scored shape is a traced cycle (16 ms a shape in a batch of 20, 125 ms
alone on a shared 2-core CPU): the quick defaults (300 / 8 / 20) would take most of an hour there. The
bench's --problems / --slow-problems / --single-timing still override them."""
FAMILY_OPTIONS = {(name, mech): {"budget": 600} for name in ("de", "cma") for mech in ("bricard-line", "bricard-plane")}
"""Options of a family's rows: Bricard's global searches run to 600 scored shapes (each a traced cycle,
about 10-20 s a call); their time per call is then a lower bound on what solving would cost, and the
speed-ups against ``de`` lower bounds too."""


def family_options(name: str, mechanism: str) -> dict:
    """The options a family's row passes to ``agents.synthesize`` (:data:`FAMILY_OPTIONS`)."""
    return dict(FAMILY_OPTIONS.get((name, mechanism), {}))


def family_rows(mechanism: str) -> tuple[list[str], str | None]:
    """The bench's rows of family ``mechanism``'s paper task: the registry's methods that serve it
    (``agents.methods(mechanism=...)``) but the local ones, which need a start, in display order; or
    ([], why) when ``agents`` cannot be imported."""
    try:
        from agents.registry import methods as registry_names
    except Exception as exc:  # noqa: BLE001 - any import failure becomes a message in the table
        return [], f"agents could not be imported: {type(exc).__name__}: {exc}"
    names = [n for n in registry_names(mechanism=mechanism) if not needs_start(n)]
    return sorted(names, key=display_key), None
