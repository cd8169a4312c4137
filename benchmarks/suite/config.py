"""What determines a bench run: :class:`BenchConfig` (every option, ``ocon bench --help``) and its cases.

A *case* is one protocol at one waypoint count (and noise level): the unit the tables are made of.
Protocols belong to a task: the paper's task ("bennett": ``agents.synthesize``, :data:`BENNETT_PROTOCOLS`)
or path synthesis ("path": ``agents.synthesize_path``, :data:`PATH_PROTOCOLS`, DESIGN.md section 10).
Each task's :mod:`benchmarks.suite.protocol` builds its own cases from the config.
"""

from __future__ import annotations

import dataclasses
import os
import zlib
from dataclasses import dataclass

import numpy as np

BENNETT_PROTOCOLS = ("paper", "random-phase", "free-phase", "noisy")
"""The paper's task: fixed phase, a known random phase, an unknown phase, noisy waypoints."""
PATH_PROTOCOLS = ("path", "path-noisy", "path-arc", "path-base", "path-wide", "path-shapes", "path-peer")
"""Path synthesis (DESIGN.md section 10): world frame and free timing at N = 6 and 8; noisy waypoints;
waypoints on an arc of the cycle; the base frame at N = 3; held-out problems of a separate generator
(stored, N = 6, 8, 12; issue 23); targets no Bennett traces exactly (letters and a helix arc, best fit at
equal wall time); N = 5 beside the rational-linkages peer (issue 11)."""
MOTION_PROTOCOLS = ("motion", "motion-noisy")
"""Motion synthesis (DESIGN.md section 12, issue 22): a Bennett link through N generated poses, N = 3 (exact:
the closed form's case), 4 and 5 (over-determined, exact poses); noisy poses at N = 4 and 5 (approximate)."""
PROTOCOLS = BENNETT_PROTOCOLS + PATH_PROTOCOLS + MOTION_PROTOCOLS
FULL_ONLY_PROTOCOLS = MOTION_PROTOCOLS
"""Opt-in in --quick, run by --full without ``--protocols``: motion's per-problem least squares and searches
take about 0.2-40 s a problem, minutes over its cases, more than --quick's 5 minutes can spare."""
OPT_IN_PROTOCOLS = ("path-shapes", "path-peer", *FULL_ONLY_PROTOCOLS)
"""Protocols run only when asked for (``--protocols``): they would push --quick past its 5 minutes
(:data:`FULL_ONLY_PROTOCOLS` are on in --full)."""
DEFAULT_PROTOCOLS = tuple(p for p in PROTOCOLS if p not in OPT_IN_PROTOCOLS)
"""What a --quick run without ``--protocols`` runs (--full adds :data:`FULL_ONLY_PROTOCOLS`)."""


def available_cores() -> int:
    """The cores this process may run on (its CPU affinity; ``os.cpu_count()`` where the OS has none): the
    default number of bench workers."""
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return max(1, os.cpu_count() or 1)


@dataclass
class BenchConfig:
    """Everything that determines a bench run (``ocon bench --help`` shows these)."""

    mode: str = "quick"
    """'quick' (the default: <= 5 minutes on 2 cores) or 'full' (whole test split, several seeds)."""
    protocols: tuple[str, ...] = DEFAULT_PROTOCOLS
    """Protocols to run: paper, random-phase, free-phase, noisy (the paper's task); path, path-noisy, path-arc, path-base (path synthesis); opt-in: path-shapes, path-peer; motion, motion-noisy (opt-in in quick, on in full)."""
    n_waypoints: tuple[int, ...] = (2, 3, 5)
    """Waypoint counts of the paper's task. quick: the sweep runs on the paper protocol, the other protocols at 3 (or the first given); full: every protocol x every count."""
    noise_levels: tuple[float, ...] = (1e-4, 1e-3, 1e-2)
    """Noise std relative to each problem's trajectory size (noisy protocol)."""
    methods: tuple[str, ...] | None = None
    """Registry methods to run (default: all registered; unavailable ones become error rows)."""
    references: bool = True
    """Add the reference rows (median parameters, zero trajectory, plain MLP if shipped; the path truth, random designs, LM from random starts)."""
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
    """FK-evaluation budget per problem for every method of the paper's task (default: each method's own limits)."""
    path_n_waypoints: tuple[int, ...] = (6, 8)
    """Waypoint counts of the path protocol (path-noisy and path-arc run at 8, path-base at 3)."""
    path_noise_levels: tuple[float, ...] = (1e-3, 1e-2)
    """path-noisy: Gaussian noise std per coordinate, relative to the waypoints' RMS radius rho."""
    path_arc_deg: tuple[float, float] = (90.0, 180.0)
    """path-arc: the waypoints' span of theta1 ~ U[lo, hi] degrees."""
    path_problems: int | None = None
    """Path problems for vectorized methods and the design references; default 50 (path N = 6, 8) / 10 (other path cases) in quick, 500 in full."""
    path_medium_problems: int | None = None
    """Path problems for per-problem methods that are not searches (priors, amortized, LM from one random start); default 10 (path N = 6, 8) / 4 (other path cases) in quick, 100 in full."""
    path_slow_problems: int | None = None
    """Path problems for searches (multistart_lm, de, cma, ...); default 3 (path N = 6, 8) / 2 (other path cases, multistart_lm only) in quick, 20 in full."""
    path_shapes: tuple[str, ...] = ("A", "C", "S", "L", "helix")
    """path-shapes: the targets (capital letters wrapped on a cylinder, "helix": a helix arc; ``ocon_env.path_shapes``)."""
    path_shapes_seconds: tuple[float, ...] | None = None
    """path-shapes: wall time per target each search is sized to; default 1 (quick) or 1 and 10 (full)."""
    path_budget: int | None = None
    """Design-evaluation budget per problem for the path searches; default 2500 (quick) or their own limits (full; 'none')."""
    workers: int = dataclasses.field(default_factory=available_cores)
    """Processes running the shards; default: the cores this process may use (os.sched_getaffinity). 1: in this process (timings are cleanest with 1 on an otherwise busy machine). Accuracy columns do not depend on it: every shard is seeded per problem."""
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
        if not self.path_n_waypoints or any(int(n) < 3 for n in self.path_n_waypoints):
            raise ValueError(f"path_n_waypoints must be integers >= 3, got {list(self.path_n_waypoints)}")
        if not self.path_noise_levels or any(not (np.isfinite(x) and x > 0) for x in self.path_noise_levels):
            raise ValueError(f"path_noise_levels must be positive, got {list(self.path_noise_levels)}")
        if len(self.path_arc_deg) != 2 or not 0.0 < self.path_arc_deg[0] <= self.path_arc_deg[1] <= 360.0:
            raise ValueError(f"path_arc_deg must be (lo, hi) with 0 < lo <= hi <= 360, got {list(self.path_arc_deg)}")
        if self.workers < 1:
            raise ValueError(f"workers must be >= 1, got {self.workers}")
        if self.executor not in ("process", "ray"):
            raise ValueError(f"executor must be 'process' or 'ray', got {self.executor!r}")
        for name in (
            "problems",
            "secondary_problems",
            "medium_problems",
            "slow_problems",
            "seeds",
            "path_problems",
            "path_medium_problems",
            "path_slow_problems",
        ):
            v = getattr(self, name)
            if v is not None and v < 0:
                raise ValueError(f"{name} must be >= 0, got {v}")
        if not self.path_shapes:
            raise ValueError("path_shapes must name at least one target")
        if self.path_shapes_seconds is not None and (
            not self.path_shapes_seconds or any(not (np.isfinite(x) and x > 0) for x in self.path_shapes_seconds)
        ):
            raise ValueError(f"path_shapes_seconds must be positive, got {list(self.path_shapes_seconds)}")
        if self.path_budget is not None and self.path_budget < 1:
            raise ValueError(f"path_budget must be >= 1 design evaluation, got {self.path_budget}")
        if self.threads is not None and self.threads < 1:
            raise ValueError(f"threads must be >= 1, got {self.threads}")
        if self.shard_size < 1 or self.single_timing < 0:
            raise ValueError("shard_size must be >= 1 and single_timing >= 0")
        if self.mode == "full" and tuple(self.protocols) == DEFAULT_PROTOCOLS:
            self.protocols = DEFAULT_PROTOCOLS + FULL_ONLY_PROTOCOLS
        self.protocols = tuple(dict.fromkeys(self.protocols))
        self.n_waypoints = tuple(dict.fromkeys(int(n) for n in self.n_waypoints))
        self.noise_levels = tuple(float(x) for x in self.noise_levels)
        self.path_n_waypoints = tuple(dict.fromkeys(int(n) for n in self.path_n_waypoints))
        self.path_noise_levels = tuple(float(x) for x in self.path_noise_levels)
        self.path_arc_deg = (float(self.path_arc_deg[0]), float(self.path_arc_deg[1]))
        self.path_shapes = tuple(dict.fromkeys(str(s) for s in self.path_shapes))
        if self.path_shapes_seconds is not None:
            self.path_shapes_seconds = tuple(dict.fromkeys(float(x) for x in self.path_shapes_seconds))

    @property
    def n_seeds(self) -> int:
        return self.seeds if self.seeds else (1 if self.mode == "quick" else 3)

    @property
    def quick(self) -> bool:
        return self.mode == "quick"

    @property
    def shapes_seconds(self) -> tuple[float, ...]:
        """path-shapes: the wall times per target of its cases."""
        if self.path_shapes_seconds is not None:
            return self.path_shapes_seconds
        return (1.0,) if self.quick else (1.0, 10.0)


def task_of(protocol: str) -> str:
    """The task ("bennett", "path" or "motion") a protocol belongs to."""
    if protocol in PATH_PROTOCOLS:
        return "path"
    if protocol in MOTION_PROTOCOLS:
        return "motion"
    if protocol in BENNETT_PROTOCOLS:
        return "bennett"
    raise ValueError(f"unknown protocol {protocol!r}; valid: {', '.join(PROTOCOLS)}")


@dataclass(frozen=True)
class Case:
    """One protocol at one waypoint count (and noise level).

    ``main`` marks the case a task's headline table is about (the paper's protocol at N = 3; the path
    protocol at each of its waypoint counts). ``seconds``: path-shapes only, the wall time per target the
    searches are sized to.
    """

    protocol: str
    n_waypoints: int
    noise: float = 0.0
    main: bool = False
    seconds: float | None = None

    @property
    def task(self) -> str:
        return task_of(self.protocol)

    @property
    def key(self) -> str:
        k = f"{self.protocol}-n{self.n_waypoints}"
        if self.seconds is not None:
            k += f"-{self.seconds:g}s"
        return k + (f"-{self.noise:.0e}" if self.protocol in ("noisy", "path-noisy") else "")

    @property
    def label(self) -> str:
        if self.protocol == "noisy":
            extra = f", noise {self.noise:g} x size"
        elif self.protocol == "path-noisy":
            extra = f", noise {self.noise:g} rho"
        elif self.seconds is not None:
            extra = f", {self.seconds:g} s per target"
        else:
            extra = ""
        return f"{self.protocol}, N = {self.n_waypoints}{extra}"

    @property
    def twin_aware(self) -> bool:
        """No phase (and no velocity term in the fit): fit cannot tell alpha12 from pi - alpha12, so
        parameters are scored up to the twin (the paper's task; path designs are scored on fit)."""
        return self.protocol == "free-phase"

    @property
    def positions_fix_alpha(self) -> bool:
        """False when every waypoint sits at theta1 = 0 or pi (the paper's angles for N = 2): there theta2 = pi
        or 0 whatever K, both points lie on the base x axis, and every alpha12 of the right a12 fits them
        exactly. Only the velocity columns then carry alpha12."""
        if self.protocol != "paper" and self.protocol != "noisy":
            return True
        from ocon_env import features

        th = np.mod(features.waypoint_angles(self.n_waypoints), np.pi)
        return not bool(np.all(np.minimum(th, np.pi - th) < 1e-12))

    @property
    def env_kwargs(self) -> dict:
        """The environment variant whose targets these problems are (Bennett-v0 keywords), or, for a path
        case, the BennettPath-v0 keywords of the same task (that env draws its own problems)."""
        if self.task == "path":
            return dict(n_waypoints=self.n_waypoints, timing="free", frame=self.frame)
        phase = {"paper": "fixed", "noisy": "fixed", "random-phase": "random", "free-phase": "free"}[self.protocol]
        return dict(split="test", n_waypoints=self.n_waypoints, phase=phase)

    @property
    def frame(self) -> str:
        """Path cases: the frame the waypoints are given in ("base" for path-base, else "world")."""
        return "base" if self.protocol == "path-base" else "world"


def seed_sequence(*parts) -> np.random.SeedSequence:
    """A SeedSequence from ints and strings (strings through crc32): the bench's one way to derive seeds."""
    return np.random.SeedSequence(
        [int(p) if isinstance(p, (int, np.integer)) else zlib.crc32(str(p).encode()) for p in parts]
    )
