"""``ocon bench``: every synthesis method on the same seeded held-out problems, in one run.

The problems. For each *case* (a protocol, a number of waypoints and, for ``noisy``, a noise level)
and seed, test-split rows are drawn in a seeded order; each problem is defined by its true parameters
and its waypoints are their exact FK features (:func:`ocon_env.scoring.features`), built exactly as the
matching ``Bennett-v0`` variant builds its targets, so every method (RL policies included) sees the
same inputs:

* ``paper``: fixed phase (the paper's driving angles), no noise;
* ``random-phase``: a per-problem phase offset phi ~ U[0, 2 pi), known (``Bennett-v0(phase="random")``;
  methods get ``theta = waypoint_angles + phi``);
* ``free-phase``: the same offsets, unknown (``phase="free"``: nearest-point scoring). Waypoint fit cannot
  tell the twins {alpha12, pi - alpha12} apart here, so parameters (and Kin-Traj) are scored up to the
  twin, and the tables say so;
* ``noisy``: the paper protocol with Gaussian noise on the waypoint positions, std = level x the
  problem's trajectory size (its circle radius a12n); velocities and speed ratios stay clean, as in
  ``Bennett-v0(noise_std=...)``. Success is measured by parameter error there.

Problem sets are nested: the first ``n`` rows of one seeded order, so a slow method's problems are a
subset of a fast method's.

The runs. A method with a vectorized batch form runs once on all its problems (``ms batched`` = wall /
problems, best of up to three repeats when short), and its first ``single_timing`` problems again one
call each (``ms single``). Every other method runs one call per problem, in shards of a few problems
that a process pool (``workers``) or Ray spreads out. Each shard is saved as JSON under
``<out>/shards/`` named by a hash of everything that determines it (method, case, seed, rows, budget,
options, data hash, code and checkpoint hashes), so an interrupted run resumes where it stopped and
a changed configuration never mixes with old results.

Scoring is the same for every method: the returned parameters are re-scored here by the shared
scorer (:func:`ocon_env.scoring.waypoint_fit`) against the problem's waypoints, and compared with the
true parameters.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import platform
import sys
import time
import traceback
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ocon_env import features, metrics, scoring
from ocon_env.files import write_bytes_atomic

from . import methods as methods_
from .methods import (
    DEFAULT_CHECKPOINT,
    QUICK_SECONDARY_SLOW,
    REFERENCES,
    VARIANTS,
    family,
    mlp_reference_shipped,
    registry_methods,
    shipped_checkpoints,
    shipped_variants,
    tier,
)
from .methods import base as _base

PROTOCOLS = ("paper", "random-phase", "free-phase", "noisy")

# The paper's Table I (validation set, mean +- std over 10 runs), reported, not measured here.
PAPER_ROWS = [
    # method, params, Param-MAE, a12-MAE, alpha12-MAE, Traj-MAE (decoder output), Vel-MAE
    ("O-ConNet (Full)", "5.00M", "0.276 ± 0.077", "0.0063 ± 0.0013", "0.316 ± 0.063", "0.145 ± 0.018", "0.017 ± 0.002"),
    ("MLP-Direct", "0.11M", "0.331 ± 0.047", "0.0141 ± 0.0025", "0.550 ± 0.043", "–", "–"),
    ("PointNet-Only", "0.48M", "0.554 ± 0.103", "0.0161 ± 0.0015", "0.719 ± 0.066", "–", "–"),
    ("LSTM-Seq2Seq", "3.25M", "0.790 ± 0.152", "0.0234 ± 0.0084", "0.875 ± 0.043", "1.230 ± 0.138", "0.181 ± 0.032"),
]

SOLVE_TOLS = (1e-6, 1e-9)
NOISY_RECOVERED = 1e-2
"""Noisy protocol: a problem counts as recovered when its parameter error is below this."""
WARMUP_BUDGET = 50


# --- configuration ----------------------------------------------------------------------------------


@dataclass
class BenchConfig:
    """Everything that determines a bench run (``ocon bench --help`` shows these)."""

    mode: str = "quick"
    """'quick' (the default: <= 5 minutes on 2 cores) or 'full' (whole test split, several seeds)."""
    protocols: tuple[str, ...] = PROTOCOLS
    """Protocols to run: paper, random-phase, free-phase, noisy."""
    n_waypoints: tuple[int, ...] = (2, 3, 5)
    """Waypoint counts. quick: the sweep runs on the paper protocol, the other protocols at 3 (or the first given); full: every protocol x every count."""
    noise_levels: tuple[float, ...] = (1e-4, 1e-3, 1e-2)
    """Noise std relative to each problem's trajectory size (noisy protocol)."""
    methods: tuple[str, ...] | None = None
    """Registry methods to run (default: all registered; unavailable ones become error rows)."""
    references: bool = True
    """Add the reference rows (median parameters, zero trajectory, plain MLP if shipped)."""
    seed: int = 0
    """Seed of the problem order, the phases, the noise and the stochastic methods."""
    seeds: int | None = None
    """Number of seeds (seed, seed+1, ...); default 1 (quick) or 3 (full)."""
    problems: int | None = None
    """Problems for fast (vectorized) methods in the main case; default 2000 (quick) or the whole test split (full)."""
    secondary_problems: int | None = None
    """Problems for fast methods in the other cases; default 300 (quick) or the whole split (full)."""
    medium_problems: int | None = None
    """Problems for per-problem methods that are not global searches (lm, nelder_mead, atlas_cvx, ...); default 100 (main case) / 25 (others) in quick, all in full."""
    slow_problems: int | None = None
    """Problems for global searches (de, dual_annealing, ...); default 10 (quick) or 200 per seed (full); 0 = all."""
    single_timing: int = 20
    """Problems timed one call each for the vectorized methods (ms single)."""
    budget: int | None = None
    """FK-evaluation budget per problem for every method (default: each method's own limits)."""
    workers: int = 1
    """Processes for the per-problem methods (1: in this process; timings are cleanest with 1)."""
    executor: str = "process"
    """'process' (a local process pool) or 'ray' (needs `pip install ray`; uses a running cluster or a local one)."""
    threads: int | None = 1
    """torch intra-op threads in every bench process (1: comparable timings, no oversubscription next to other jobs; none: torch's default)."""
    shard_size: int = 4
    """Problems per shard of a per-problem method (the unit of parallelism and of resuming)."""
    resume: bool = True
    """Reuse shards of an earlier run with the same configuration hash (False: recompute all)."""
    figures: bool = True
    """Write the PNG figures."""
    progress: bool = True
    """Show progress bars."""
    dataset: str | None = None
    """Dataset .npz (default: the cached default dataset)."""

    def __post_init__(self):
        if self.mode not in ("quick", "full"):
            raise ValueError(f"mode must be 'quick' or 'full', got {self.mode!r}")
        bad = sorted(set(self.protocols) - set(PROTOCOLS))
        if bad or not self.protocols:
            raise ValueError(f"protocols must be among {PROTOCOLS}, got {list(self.protocols)}")
        if not self.n_waypoints or any(int(n) < 2 for n in self.n_waypoints):
            raise ValueError(f"n_waypoints must be integers >= 2, got {list(self.n_waypoints)}")
        if any(not (np.isfinite(x) and x > 0) for x in self.noise_levels) or not self.noise_levels:
            raise ValueError(f"noise_levels must be positive, got {list(self.noise_levels)}")
        if self.workers < 1:
            raise ValueError(f"workers must be >= 1, got {self.workers}")
        if self.executor not in ("process", "ray"):
            raise ValueError(f"executor must be 'process' or 'ray', got {self.executor!r}")
        for name in ("problems", "secondary_problems", "medium_problems", "slow_problems", "seeds"):
            v = getattr(self, name)
            if v is not None and v < 0:
                raise ValueError(f"{name} must be >= 0, got {v}")
        if self.threads is not None and self.threads < 1:
            raise ValueError(f"threads must be >= 1, got {self.threads}")
        if self.shard_size < 1 or self.single_timing < 0:
            raise ValueError("shard_size must be >= 1 and single_timing >= 0")
        self.protocols = tuple(dict.fromkeys(self.protocols))
        self.n_waypoints = tuple(dict.fromkeys(int(n) for n in self.n_waypoints))
        self.noise_levels = tuple(float(x) for x in self.noise_levels)

    @property
    def n_seeds(self) -> int:
        return self.seeds if self.seeds else (1 if self.mode == "quick" else 3)


@dataclass(frozen=True)
class Case:
    """One protocol at one waypoint count (and noise level)."""

    protocol: str
    n_waypoints: int
    noise: float = 0.0
    main: bool = False

    @property
    def key(self) -> str:
        k = f"{self.protocol}-n{self.n_waypoints}"
        return k + (f"-{self.noise:.0e}" if self.protocol == "noisy" else "")

    @property
    def label(self) -> str:
        extra = f", noise {self.noise:g} x size" if self.protocol == "noisy" else ""
        return f"{self.protocol}, N = {self.n_waypoints}{extra}"

    @property
    def twin_aware(self) -> bool:
        """No phase (and no velocity term in the fit): fit cannot tell alpha12 from pi - alpha12, so
        parameters are scored up to the twin."""
        return self.protocol == "free-phase"

    @property
    def positions_fix_alpha(self) -> bool:
        """False when every waypoint sits at theta1 = 0 or pi (the paper's angles for N = 2): there theta2 = pi
        or 0 whatever K, both points lie on the base x axis, and every alpha12 of the right a12 fits them
        exactly. Only the velocity columns then carry alpha12."""
        if self.protocol in ("random-phase", "free-phase"):
            return True
        th = np.mod(features.waypoint_angles(self.n_waypoints), np.pi)
        return not bool(np.all(np.minimum(th, np.pi - th) < 1e-12))

    @property
    def env_kwargs(self) -> dict:
        """The Bennett-v0 variant whose targets these problems are."""
        phase = {"paper": "fixed", "noisy": "fixed", "random-phase": "random", "free-phase": "free"}[self.protocol]
        return dict(split="test", n_waypoints=self.n_waypoints, phase=phase)


def cases(config: BenchConfig) -> list[Case]:
    """The cases of a run; the first is the main one (the paper protocol at N = 3 when it is run)."""
    ns = config.n_waypoints
    base = 3 if 3 in ns else ns[0]
    out: list[Case] = []
    for proto in config.protocols:
        counts = ns if (config.mode == "full" or proto == "paper") else (base,)
        for n in counts:
            if proto == "noisy":
                out += [Case(proto, n, lvl) for lvl in config.noise_levels]
            else:
                out.append(Case(proto, n))
    main = next((c for c in out if c.protocol == "paper" and c.n_waypoints == base), out[0])
    out.remove(main)
    return [dataclasses.replace(main, main=True)] + out


# --- problems --------------------------------------------------------------------------------------


@dataclass
class Problems:
    """The seeded problems of one case: true parameters, waypoints and the scorer's view of them."""

    case: Case
    seed: int
    rows: np.ndarray  # (B,) rows of the test split
    a12n: np.ndarray  # (B,) true normalized a12
    alpha12: np.ndarray  # (B,) true alpha12
    phi: np.ndarray  # (B,) phase offsets (0 for fixed-phase protocols)
    waypoints: np.ndarray  # (B, N, 7) what every method sees
    clean: np.ndarray  # (B, N, 3) noise-free positions
    c99: float

    def __len__(self) -> int:
        return len(self.rows)

    @property
    def theta(self) -> np.ndarray | None:
        """Driving angles (B, N) for fixed-phase scoring, None for free phase."""
        if self.case.protocol == "free-phase":
            return None
        return features.waypoint_angles(self.case.n_waypoints)[None, :] + self.phi[:, None]

    def synth_kwargs(self, idx) -> dict:
        """``synthesize`` keywords (phase / theta) for the problems ``idx``."""
        if self.case.protocol == "free-phase":
            return dict(phase="free")
        if self.case.protocol == "random-phase":
            return dict(theta=self.theta[idx])
        return {}

    def fit(self, a12n, alpha12, clean: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Waypoint fit (B,) of predictions, the protocol's scorer (free phase: nearest points)."""
        targets = self.clean if clean else self.waypoints[..., :3]
        if self.case.protocol == "free-phase":
            return scoring.waypoint_fit(a12n, alpha12, targets, self.c99, phase="free")
        return scoring.waypoint_fit(a12n, alpha12, targets, self.c99, theta=self.theta)


def _seq(*parts) -> np.random.SeedSequence:
    return np.random.SeedSequence(
        [int(p) if isinstance(p, (int, np.integer)) else zlib.crc32(str(p).encode()) for p in parts]
    )


def make_problems(case: Case, seed: int, n: int, dataset) -> Problems:
    """The first ``n`` problems of the seeded order for ``case`` (n = 0: the whole test split)."""
    test = dataset.split("test")
    m = len(test.a12)
    gen = np.random.default_rng(_seq(seed, "problems", case.protocol, case.n_waypoints, case.noise))
    order = gen.permutation(m)
    phi_all = gen.uniform(0.0, 2.0 * np.pi, m) if case.protocol in ("random-phase", "free-phase") else np.zeros(m)
    noise_all = gen.standard_normal((m, case.n_waypoints, 3)) if case.protocol == "noisy" else None
    rows = order[: (n or m)]
    a12n = np.asarray(test.a12n, dtype=np.float64)[rows]
    alpha12 = np.asarray(test.alpha12, dtype=np.float64)[rows]
    phi = phi_all[rows]
    w = scoring.features(a12n, alpha12, dataset.c99, case.n_waypoints, phase=phi)
    clean = w[..., :3].copy()
    if noise_all is not None:
        w[..., :3] = w[..., :3] + case.noise * a12n[:, None, None] * noise_all[rows]
    return Problems(case, seed, rows, a12n, alpha12, phi, w, clean, float(dataset.c99))


# --- methods ---------------------------------------------------------------------------------------


def _synthesize():
    from agents.registry import synthesize

    return synthesize


# --- tasks (run in any process) ---------------------------------------------------------------------


def run_task(task: dict) -> dict:
    """Run one method on one shard of problems; returns predictions, counts and timings (JSON-able).

    Never raises: a failure becomes ``error`` (for the whole shard) or a per-problem message.
    """
    t_start = time.perf_counter()
    if task.get("threads"):
        import torch

        torch.set_num_threads(int(task["threads"]))
    method, idx = task["method"], np.asarray(task["idx"], dtype=int)
    W, kw_all = np.asarray(task["waypoints"]), task["synth_kwargs"]
    B = len(idx)
    out = dict(
        method=method,
        idx=idx.tolist(),
        a12n=[float("nan")] * B,
        alpha12=[float("nan")] * B,
        nfev=[0] * B,
        nit=[0] * B,
        success=[False] * B,
        message=[""] * B,
        wall_ms=[float("nan")] * B,
        ms_batched=None,
        batched_repeats=[],
        error=None,
        pid=os.getpid(),
    )
    try:
        if method.startswith("ref:"):
            _run_reference(task, out)
        elif task["batched"]:
            _run_batched(task, out, W, kw_all)
        else:
            _run_single(task, out, W, kw_all)
    except Exception as exc:  # noqa: BLE001 - recorded, the bench goes on
        out["error"] = f"{type(exc).__name__}: {exc}"
        out["traceback"] = traceback.format_exc(limit=6)
    out["task_seconds"] = time.perf_counter() - t_start
    return out


def _kw_for(kw_all: dict, sl) -> dict:
    return {k: (np.asarray(v)[sl] if k == "theta" else v) for k, v in kw_all.items()}


def _options(task: dict) -> dict:
    opts = dict(task.get("options") or {})
    if task["method"] in VARIANTS:
        opts.update(VARIANTS[task["method"]][1])
    _, _, ckpt = task["method"].partition("@")
    if ckpt:
        opts["checkpoint"] = ckpt
    return opts


def _record(out: dict, j: int, r) -> None:
    out["a12n"][j] = float(r.a12n)
    out["alpha12"][j] = float(r.alpha12)
    out["nfev"][j] = int(r.nfev)
    out["nit"][j] = int(r.nit)
    out["success"][j] = bool(r.success)
    out["message"][j] = str(r.message)


def _run_batched(task, out, W, kw_all) -> None:
    synthesize = _synthesize()
    method, c99, budget = _base(task["method"]), task["c99"], task["budget"]
    opts = _options(task)
    rng = int(task["rng"][0])
    # burn-in (model / atlas loading, imports), not timed
    synthesize(W[:2], method, rng=rng, budget=budget, c99=c99, **_kw_for(kw_all, slice(0, 2)), **opts)
    walls = []
    res = None
    for rep in range(3):
        t0 = time.perf_counter()
        r = synthesize(W, method, rng=rng, budget=budget, c99=c99, **kw_all, **opts)
        walls.append(time.perf_counter() - t0)
        if res is None:
            res = r
        if rep == 0 and walls[0] > 0.5:
            break
    out["batched_repeats"] = walls
    out["ms_batched"] = 1e3 * min(walls) / len(W)
    for j in range(len(W)):
        _record(out, j, res[j])
    # single-call timing on the first problems (accuracy columns come from the batched run)
    k = min(int(task["single_timing"]), len(W))
    for j in range(k):
        t0 = time.perf_counter()
        synthesize(W[j], method, rng=rng, budget=budget, c99=c99, **_kw_for(kw_all, j), **opts)
        out["wall_ms"][j] = 1e3 * (time.perf_counter() - t0)


def _run_single(task, out, W, kw_all) -> None:
    synthesize = _synthesize()
    method, c99, budget = _base(task["method"]), task["c99"], task["budget"]
    opts = _options(task)
    warm = WARMUP_BUDGET if budget is None else min(budget, WARMUP_BUDGET)
    try:  # burn-in with a tiny budget: imports, model loading
        synthesize(W[0], method, rng=0, budget=warm, c99=c99, **_kw_for(kw_all, 0), **opts)
    except Exception as exc:  # noqa: BLE001 - a problem-level failure is reported by the real call below
        if _is_method_error(exc):
            raise
    failures = []
    for j in range(len(W)):
        t0 = time.perf_counter()
        try:
            r = synthesize(W[j], method, rng=int(task["rng"][j]), budget=budget, c99=c99, **_kw_for(kw_all, j), **opts)
        except Exception as exc:  # noqa: BLE001 - one problem failed: recorded as unsolved
            if _is_method_error(exc):
                raise
            out["message"][j] = f"error: {type(exc).__name__}: {exc}"
            failures.append(out["message"][j])
            continue
        out["wall_ms"][j] = 1e3 * (time.perf_counter() - t0)
        _record(out, j, r)
    if len(failures) == len(W):
        raise RuntimeError(f"every problem of the shard failed; first: {failures[0]}")


def _is_method_error(exc: Exception) -> bool:
    """The method cannot run at all (missing artefact, unknown name or option), as opposed to one bad problem."""
    try:
        from agents.prior import MethodUnavailable
    except ImportError:
        MethodUnavailable = ()  # noqa: N806
    return (
        (MethodUnavailable and isinstance(exc, MethodUnavailable))
        or "unknown method" in str(exc)
        or "unknown option" in str(exc)
    )


def _run_reference(task, out) -> None:
    method, B = task["method"], len(task["idx"])
    if method == "ref:mlp":  # ocon_net's plain standardized MLP, through the oconnet method
        _run_batched(
            dict(task, method="oconnet@mlp-reference"), out, np.asarray(task["waypoints"]), task["synth_kwargs"]
        )
        return
    ds = _dataset(task.get("dataset"))
    tr = ds.split("train")
    t0 = time.perf_counter()
    if method == "ref:median":
        a, al = float(np.median(tr.a12n)), float(np.median(tr.alpha12))
        out["a12n"], out["alpha12"] = [a] * B, [al] * B
        out["message"] = ["median of the training split"] * B
    elif method == "ref:zero":
        out["message"] = ["all-zero trajectory (no parameters)"] * B
    else:
        raise ValueError(f"unknown reference {method!r}; known: {sorted(REFERENCES)}")
    out["ms_batched"] = 1e3 * (time.perf_counter() - t0) / B


_DATASETS: dict = {}


def _dataset(path):
    from ocon_env import dataset as D

    if path not in _DATASETS:
        _DATASETS[path] = D.default() if path is None else D.load(path)
    return _DATASETS[path]


# --- planning, hashing, shards ---------------------------------------------------------------------


def _sha(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()


def code_hash() -> str:
    """Hash of the sources that determine results (agents, the scorer, the env's features, this module)."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    files = sorted((root / "agents").glob("*.py")) + [
        root / "ocon_env" / n for n in ("scoring.py", "features.py", "kinematics.py")
    ]
    files.append(Path(__file__).resolve())
    for f in files:
        if f.is_file():
            h.update(f.name.encode())
            h.update(f.read_bytes())
    return h.hexdigest()


def artefact_hashes() -> dict:
    """sha256 of the shipped checkpoints and policies (what the amortized methods load)."""
    root = Path(__file__).resolve().parents[1]
    out = {}
    for pattern in ("ocon_net/pretrained/*.pt", "agents/policies/*.zip"):
        for f in sorted(root.glob(pattern)):
            out[str(f.relative_to(root))] = hashlib.sha256(f.read_bytes()).hexdigest()
    return out


def problem_counts(config: BenchConfig, case: Case, method: str, m_test: int) -> int:
    """How many problems ``method`` runs in ``case`` (0 = none)."""
    quick = config.mode == "quick"
    t = tier(method)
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
        if quick and not case.main and method not in QUICK_SECONDARY_SLOW:
            return 0
        n = config.slow_problems if config.slow_problems is not None else (10 if quick else 200)
    n = m_test if n == 0 else min(n, m_test)
    return max(n, 1)


def plan(config: BenchConfig, case: Case, problems: Problems, methods: list[str], ctx: dict) -> list[dict]:
    """Tasks for one case and seed: one per vectorized method, shards for the per-problem ones."""
    tasks = []
    for method in methods:
        n = problem_counts(config, case, method, ctx["m_test"])
        if n <= 0:
            continue
        n = min(n, len(problems))
        batched = tier(method) == "fast"
        base = _seq(problems.seed, "method", case.key, method)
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
                rows=problems.rows[idx].tolist(),
                budget=config.budget,
                batched=batched,
                single_timing=config.single_timing if batched else 0,
                rng=rng,
                data=ctx["data_hash"],
                code=ctx["code_hash"],
                artefacts=ctx["artefacts"],
            )
            key = _sha(spec)[:16]
            safe = (
                method.replace("+", "_plus_").replace(":", "_").replace("@", "_at_").replace("[", "_").replace("]", "")
            )
            tasks.append(
                dict(
                    method=method,
                    case_key=case.key,
                    seed=problems.seed,
                    idx=idx.tolist(),
                    waypoints=problems.waypoints[idx],
                    synth_kwargs=problems.synth_kwargs(idx),
                    c99=problems.c99,
                    budget=config.budget,
                    options={},
                    batched=batched,
                    single_timing=config.single_timing,
                    threads=config.threads,
                    rng=rng,
                    dataset=config.dataset,
                    hash=key,
                    shard=f"{case.key}/s{problems.seed}/{safe}-{k:04d}-{key}.json",
                )
            )
    return tasks


def _save_shard(path: Path, result: dict) -> None:
    write_bytes_atomic(path, json.dumps(result, default=_json_default).encode())


def _load_shard(path: Path, task: dict) -> dict | None:
    try:
        res = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    if res.get("hash") != task["hash"] or res.get("error"):
        return None  # errors are retried on resume
    return res


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    return str(o)


# --- executors ---------------------------------------------------------------------------------------


def execute(tasks: list[dict], config: BenchConfig, desc: str = "bench"):
    """Yield (task, result) as tasks finish: in-process, a process pool, or Ray."""
    if not tasks:
        return
    if config.executor == "ray":
        yield from _execute_ray(tasks, config)
        return
    if config.workers <= 1:
        for t in tasks:
            yield t, run_task(t)
        return
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    pool = ProcessPoolExecutor(max_workers=config.workers, mp_context=mp.get_context("spawn"))
    try:
        futures = {pool.submit(run_task, t): t for t in tasks}
        for fut in as_completed(futures):
            t = futures[fut]
            try:
                res = fut.result()
            except Exception as exc:  # noqa: BLE001 - a dead worker: record, go on
                res = dict(method=t["method"], idx=t["idx"], error=f"worker failed: {type(exc).__name__}: {exc}")
            yield t, res
    finally:  # on Ctrl-C (or any error) drop the queued shards at once; finished ones are saved already
        pool.shutdown(wait=False, cancel_futures=True)


def _ray():
    try:
        import ray
    except ImportError:
        raise ValueError(
            "--executor ray needs Ray, which is not installed: `pip install ray` (the optional extra 'ray')"
        ) from None
    return ray


RAY_MAX_RETRIES = 3
"""Re-runs of a shard whose Ray worker process died (Ray's system-failure retries)."""


def _execute_ray(tasks, config):
    ray = _ray()
    started = False
    if not ray.is_initialized():
        address = os.environ.get("RAY_ADDRESS")
        ray.init(
            address=address, num_cpus=None if address else config.workers, include_dashboard=False, log_to_driver=False
        )
        started = True
    try:
        # a worker that dies (killed, out of memory, node lost) has its shard re-run elsewhere by Ray;
        # exceptions raised by the shard itself are results (recorded, retried on resume), not retried here
        remote = ray.remote(max_retries=RAY_MAX_RETRIES, retry_exceptions=False)(run_task)
        refs = {remote.remote(t): t for t in tasks}
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                t = refs[ref]
                try:
                    res = ray.get(ref)
                except Exception as exc:  # noqa: BLE001
                    res = dict(method=t["method"], idx=t["idx"], error=f"ray task failed: {type(exc).__name__}: {exc}")
                yield t, res
    finally:
        if started:
            ray.shutdown()


# --- scoring -----------------------------------------------------------------------------------------


def score(problems: Problems, method: str, res: dict) -> dict:
    """Per-problem metrics (arrays over the method's problems) from its predictions."""
    idx = np.asarray(res["idx"], dtype=int)
    case = problems.case
    a_t, al_t = problems.a12n[idx], problems.alpha12[idx]
    a_p = np.asarray(res["a12n"], dtype=np.float64)
    al_p = np.asarray(res["alpha12"], dtype=np.float64)
    frames = features.traj_frame_indices()
    theta = 2.0 * np.pi * frames / features.N_FRAMES
    traj_t = scoring.joint3(a_t[:, None], al_t[:, None], theta, problems.c99)
    out = dict(idx=idx, row=problems.rows[idx])
    if method == "ref:zero":
        out["kin_err"] = np.mean(np.abs(traj_t), axis=(-1, -2))
        nan = np.full(len(idx), np.nan)
        out.update(a12_err=nan, alpha_err=nan, param_err=nan, fit=nan, feasible=np.zeros(len(idx), bool))
        return out
    ok = np.isfinite(a_p) & np.isfinite(al_p) & (a_p > 0)
    a_s, al_s = np.where(ok, a_p, 1.0), np.where(ok, al_p, 0.0)
    a12_err = np.abs(a_s - a_t)
    strict = np.abs(metrics.wrap_angle(al_s - al_t))
    alpha_err = metrics.alpha12_twin_error(al_s, al_t) if case.twin_aware else strict
    traj_p, _ = metrics.kin_trajectory(a_s, al_s, problems.c99)
    kin = np.mean(np.abs(traj_p - traj_t), axis=(-1, -2))
    if case.twin_aware:
        traj_twin = scoring.joint3(a_t[:, None], (np.pi - al_t)[:, None], theta, problems.c99)
        kin = np.minimum(kin, np.mean(np.abs(traj_p - traj_twin), axis=(-1, -2)))
    sub = _subset(problems, idx)
    fit, feasible = sub.fit(a_s, al_s)
    nan = np.where(ok, 1.0, np.nan)
    out.update(
        a12_err=a12_err * nan,
        alpha_err=alpha_err * nan,
        alpha_err_strict=strict * nan,
        param_err=0.5 * (a12_err + alpha_err) * nan,
        kin_err=kin * nan,
        fit=np.where(ok, fit, np.nan),
        feasible=feasible & ok,
    )
    if case.protocol == "noisy":
        out["fit_clean"] = np.where(ok, sub.fit(a_s, al_s, clean=True)[0], np.nan)
    return out


def _subset(problems: Problems, idx) -> Problems:
    return Problems(
        problems.case,
        problems.seed,
        problems.rows[idx],
        problems.a12n[idx],
        problems.alpha12[idx],
        problems.phi[idx],
        problems.waypoints[idx],
        problems.clean[idx],
        problems.c99,
    )


def aggregate(case: Case, method: str, per: dict, res: dict) -> dict:
    """One row of the table (one method, one case, one seed)."""
    n = len(per["idx"])
    msgs = res.get("message") or []
    n_err = sum(1 for m in msgs if str(m).startswith("error:"))
    fit = per["fit"]
    row = dict(
        method=method,
        family=family(method),
        case=case.key,
        protocol=case.protocol,
        n_waypoints=case.n_waypoints,
        noise=case.noise,
        twin_aware=case.twin_aware,
        n=n,
        n_errors=n_err,
        error=res.get("error"),
    )

    def nanmean(x):
        x = np.asarray(x, dtype=np.float64)
        return (
            float(np.mean(x))
            if x.size and np.all(np.isfinite(x))
            else (float(np.nanmean(x)) if np.any(np.isfinite(x)) else None)
        )

    def q(x, p):
        x = np.asarray(x, dtype=np.float64)
        x = np.where(np.isfinite(x), x, np.inf)
        return float(np.quantile(x, p)) if x.size else None

    row["a12_mae"] = nanmean(per["a12_err"])
    row["alpha12_mae"] = nanmean(per["alpha_err"])
    if case.twin_aware and "alpha_err_strict" in per:
        row["alpha12_mae_strict"] = nanmean(per["alpha_err_strict"])
    row["param_mae"] = None if row["a12_mae"] is None else 0.5 * (row["a12_mae"] + row["alpha12_mae"])
    row["param_err_median"] = q(per["param_err"], 0.5) if np.any(np.isfinite(per["param_err"])) else None
    row["kin_traj_mae"] = nanmean(per["kin_err"])
    has_fit = np.any(np.isfinite(fit))
    row["fit_median"] = q(fit, 0.5) if has_fit else None
    row["fit_p95"] = q(fit, 0.95) if has_fit else None
    if case.protocol == "noisy":
        pe = np.where(np.isfinite(per["param_err"]), per["param_err"], np.inf)
        for tol in SOLVE_TOLS:
            row[f"solved_{tol:.0e}"] = float(np.mean(pe <= tol)) if has_fit else None
        row["recovered"] = float(np.mean(pe <= NOISY_RECOVERED)) if has_fit else None
        row["fit_clean_median"] = q(per["fit_clean"], 0.5) if has_fit else None
    else:
        for tol in SOLVE_TOLS:
            row[f"solved_{tol:.0e}"] = (
                float(np.mean(per["feasible"] & (np.nan_to_num(fit, nan=np.inf) <= tol))) if has_fit else None
            )
    nfev = np.asarray(res.get("nfev") or [0] * n)
    row["nfev_median"] = float(np.median(nfev)) if n else None
    walls = np.asarray(res.get("wall_ms") or [], dtype=np.float64)
    walls = walls[np.isfinite(walls)]
    row["ms_single"] = float(np.mean(walls)) if walls.size else None
    row["n_single"] = int(walls.size)
    row["ms_batched"] = res.get("ms_batched")
    t = row["ms_batched"] if row["ms_batched"] is not None else row["ms_single"]
    row["ms"] = t
    s = row["solved_1e-09"]
    row["ert_ms"] = (t / s) if (t is not None and s) else None
    if row["error"]:
        for k in list(row):
            if k not in ("method", "family", "case", "protocol", "n_waypoints", "noise", "twin_aware", "n", "error"):
                row[k] = None
    return row


EQUAL_SUCCESS = 0.005
"""A row is at equal success with the reference when its solved-at-1e-9 fraction is at most this much lower."""


def add_speed_ratios(rows: list[dict]) -> None:
    """Speed ratio against the fastest scipy global method, at equal success.

    The reference G is the fastest (ms per problem) of the scipy global methods that reach the best
    solved-at-1e-9 fraction among them. A row's ratio is ms(G) / ms(row) when the row solves at least as
    many problems (within :data:`EQUAL_SUCCESS`); a row that solves fewer gets no ratio (it is not at
    equal success). ``ert_ratio`` (time per solved problem, ERT) is kept alongside for every row.
    """
    scipy_global = methods_.scipy_global()
    by_case: dict = {}
    for r in rows:
        by_case.setdefault((r["case"], r.get("seed")), []).append(r)
    for group in by_case.values():
        glob = [r for r in group if r["method"] in scipy_global and r.get("ms") and r.get("solved_1e-09")]
        best = None
        if glob:
            top = max(r["solved_1e-09"] for r in glob)
            best = min((r for r in glob if r["solved_1e-09"] >= top - 1e-12), key=lambda r: r["ms"])
        best_ert = min((r["ert_ms"] for r in glob if r.get("ert_ms")), default=None)
        for r in group:
            r["ratio_ref"] = best["method"] if best else None
            r["ratio_ref_solved"] = best["solved_1e-09"] if best else None
            equal = (
                best is not None
                and r.get("ms")
                and (r.get("solved_1e-09") or 0) >= best["solved_1e-09"] - EQUAL_SUCCESS
            )
            r["speed_ratio"] = best["ms"] / r["ms"] if equal else None
            r["ert_ratio"] = (best_ert / r["ert_ms"]) if (best_ert and r.get("ert_ms")) else None


NUMERIC = (
    "a12_mae",
    "alpha12_mae",
    "alpha12_mae_strict",
    "param_mae",
    "param_err_median",
    "kin_traj_mae",
    "fit_median",
    "fit_p95",
    "solved_1e-06",
    "solved_1e-09",
    "recovered",
    "fit_clean_median",
    "nfev_median",
    "ms_single",
    "ms_batched",
    "ms",
    "ert_ms",
    "speed_ratio",
    "ert_ratio",
)


def over_seeds(rows: list[dict]) -> list[dict]:
    """Mean and std over seeds of every numeric column (``<col>`` and ``<col>_std``)."""
    groups: dict = {}
    for r in rows:
        groups.setdefault((r["case"], r["method"]), []).append(r)
    out = []
    for (_, _), rs in groups.items():
        row = {k: v for k, v in rs[0].items() if k not in NUMERIC and k != "seed"}
        row["seeds"] = [r["seed"] for r in rs]
        row["n"] = int(np.mean([r["n"] for r in rs]))
        row["error"] = next((r["error"] for r in rs if r.get("error")), None)
        for k in NUMERIC:
            vals = [r.get(k) for r in rs if r.get(k) is not None]
            row[k] = float(np.mean(vals)) if vals else None
            row[k + "_std"] = float(np.std(vals)) if len(vals) > 1 else None
        out.append(row)
    return out


# --- the run -----------------------------------------------------------------------------------------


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
    for pkg in ("ocon", "numpy", "scipy", "torch", "gymnasium", "stable-baselines3", "cvxpy", "matplotlib", "ray"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            out[pkg] = None
    return out


def _git() -> dict:
    import subprocess

    root = Path(__file__).resolve().parents[1]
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


@dataclass
class RunResult:
    """What a bench run produced (also written to its folder)."""

    out: Path
    config: dict
    rows: list[dict]  # per (method, case, seed)
    summary: list[dict]  # per (method, case), over seeds
    per_problem: list[dict] = field(default_factory=list)
    files: list[Path] = field(default_factory=list)
    wall_s: float = 0.0


def run(config: BenchConfig, out, *, argv: list[str] | None = None) -> RunResult:
    """Run the bench into folder ``out`` and write every output file; returns what it wrote."""
    t0 = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    ds = _dataset(config.dataset)
    m_test = len(ds.split("test").a12)
    registered, why = registry_methods()
    if config.methods is not None:
        unknown = [
            m
            for m in config.methods
            if (_base(m) not in registered or ("[" in m and m not in VARIANTS)) and m not in REFERENCES
        ]
        if unknown and registered:
            raise ValueError(f"unknown method(s) {unknown}; valid: {', '.join(registered + list(REFERENCES))}")
        wanted = list(config.methods)
    else:
        wanted = registered or ["analytic"]
    if config.methods is None and "oconnet" in registered:
        others = [c for c in shipped_checkpoints() if c not in (DEFAULT_CHECKPOINT, "mlp-reference")]
        wanted += [f"oconnet@{c}" for c in others]
    if config.methods is None:
        wanted += [v for v in shipped_variants() if _base(v) in registered]
    if config.references:
        refs = [r for r in REFERENCES if r != "ref:mlp" or mlp_reference_shipped()]
        wanted = wanted + [r for r in refs if r not in wanted]
    ctx = dict(m_test=m_test, data_hash=ds.content_hash, code_hash=code_hash(), artefacts=artefact_hashes())
    all_cases = cases(config)
    seeds = [config.seed + k for k in range(config.n_seeds)]

    problem_sets: dict = {}
    tasks: list[dict] = []
    for seed in seeds:
        for case in all_cases:
            need = max((problem_counts(config, case, m, m_test) for m in wanted), default=1)
            P = make_problems(case, seed, need, ds)
            problem_sets[(case.key, seed)] = P
            tasks += plan(config, case, P, wanted, ctx)
    for t in tasks:
        if why and not t["method"].startswith("ref:"):
            t["preset_error"] = why

    shard_dir = out / "shards"
    results: dict = {}
    todo = []
    reused = 0
    for t in tasks:
        path = shard_dir / t["shard"]
        prev = _load_shard(path, t) if config.resume else None
        if prev is not None:
            results[t["shard"]] = prev
            reused += 1
        elif t.get("preset_error"):
            results[t["shard"]] = dict(method=t["method"], idx=t["idx"], error=t["preset_error"], hash=t["hash"])
        else:
            todo.append(t)
    todo.sort(key=lambda t: (tier(t["method"]) != "fast", t["seed"], t["case_key"]))
    bar = _bar(len(todo), config.progress, reused)
    for t, res in execute(todo, config):
        res["hash"] = t["hash"]
        results[t["shard"]] = res
        if not res.get("error"):
            _save_shard(shard_dir / t["shard"], res)
        if bar is not None:
            bar.set_postfix_str(f"{t['case_key']} {t['method']}", refresh=False)
            bar.update(1)
    if bar is not None:
        bar.close()

    rows, per_problem = _collect(tasks, results, problem_sets, {c.key: c for c in all_cases})
    add_speed_ratios(rows)
    summary = over_seeds(rows)
    wall = time.perf_counter() - t0
    full_est = estimate_full_seconds(rows, m_test, config.n_waypoints, len(config.noise_levels))
    cfg = dict(
        config=dataclasses.asdict(config),
        command=" ".join(["ocon", "bench"] + list(argv)) if argv is not None else None,
        argv=sys.argv,
        cases=[
            dataclasses.asdict(c)
            | {
                "key": c.key,
                "label": c.label,
                "env_kwargs": c.env_kwargs,
                "twin_aware": c.twin_aware,
                "positions_fix_alpha": c.positions_fix_alpha,
            }
            for c in all_cases
        ],
        seeds=seeds,
        methods=wanted,
        agents_error=why,
        problem_counts={c.key: {m: problem_counts(config, c, m, m_test) for m in wanted} for c in all_cases},
        dataset=dict(
            content_hash=ds.content_hash, c99=float(ds.c99), test_size=m_test, path=config.dataset or "default"
        ),
        code_hash=ctx["code_hash"],
        artefacts=ctx["artefacts"],
        versions=_versions(),
        git=_git(),
        machine=_machine(),
        date=time.strftime("%Y-%m-%d %H:%M:%S %Z"),
        shards=dict(total=len(tasks), reused=reused, run=len(todo)),
        wall_s=wall,
        full_run_estimate_s=full_est,
    )
    result = RunResult(out, cfg, rows, summary, per_problem, wall_s=wall)
    from . import report

    result.files = report.write_all(result, problem_sets, figures=config.figures)
    result.config["wall_s_with_report"] = time.perf_counter() - t0
    (out / "config.json").write_text(json.dumps(result.config, indent=2, default=_json_default))
    return result


_FIELDS = ("a12n", "alpha12", "nfev", "nit", "success", "message", "wall_ms")


def merge_shards(shards: list[tuple[dict, dict]]) -> dict:
    """Join the shard results of one (case, seed, method); failed shards give NaN predictions."""
    m = {k: [] for k in ("idx",) + _FIELDS}
    m.update(ms_batched=None, errors=[])
    for t, res in shards:
        n = len(t["idx"])
        m["idx"] += list(t["idx"])
        if res.get("error"):
            m["errors"].append(res["error"])
            fill = dict(a12n=np.nan, alpha12=np.nan, nfev=0, nit=0, success=False, wall_ms=np.nan)
            for k in _FIELDS:
                m[k] += [f"error: {res['error']}"] * n if k == "message" else [fill[k]] * n
            continue
        for k in _FIELDS:
            m[k] += list(res.get(k) or [])
        if res.get("ms_batched") is not None:
            m["ms_batched"] = res["ms_batched"]
    m["error"] = m["errors"][0] if m["errors"] and len(m["errors"]) == len(shards) else None
    return m


def _collect(tasks, results, problem_sets, case_by_key) -> tuple[list[dict], list[dict]]:
    groups: dict = {}
    for t in tasks:
        groups.setdefault((t["case_key"], t["seed"], t["method"]), []).append((t, results[t["shard"]]))
    rows, per_problem = [], []
    for (ckey, seed, method), shards in groups.items():
        P, case = problem_sets[(ckey, seed)], case_by_key[ckey]
        m = merge_shards(shards)
        per = score(P, method, m)
        row = aggregate(case, method, per, m)
        row["seed"] = seed
        if m["errors"] and not m["error"]:
            row["partial_errors"] = m["errors"][:3]
        rows.append(row)
        for j, i in enumerate(per["idx"]):
            per_problem.append(
                dict(
                    method=method,
                    family=row["family"],
                    case=ckey,
                    seed=seed,
                    problem=int(i),
                    test_row=int(per["row"][j]),
                    phase=float(P.phi[i]),
                    true_a12n=float(P.a12n[i]),
                    true_alpha12=float(P.alpha12[i]),
                    a12n=_f(m["a12n"][j]),
                    alpha12=_f(m["alpha12"][j]),
                    a12_err=_f(per["a12_err"][j]),
                    alpha12_err=_f(per["alpha_err"][j]),
                    param_err=_f(per["param_err"][j]),
                    kin_traj_err=_f(per["kin_err"][j]),
                    fit=_f(per["fit"][j]),
                    feasible=bool(per["feasible"][j]),
                    nfev=int(m["nfev"][j]),
                    wall_ms=_f(m["wall_ms"][j]),
                    message=str(m["message"][j]),
                )
            )
    return rows, per_problem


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
        n = 200 if tier(m) == "slow" else m_test
        total_ms += float(np.mean(ts)) * n * n_cases * seeds
    return total_ms / 1e3


def _f(x):
    x = float(x)
    return x if np.isfinite(x) else None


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
