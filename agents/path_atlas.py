"""The path atlas: nearest neighbours among a million generated designs, by the path prior's set embedding.

``atlas`` answers a waypoint set with the designs of its nearest atlas entries; ``atlas+lm`` refines them
with the same passes of successive-halving LM as ``oconnet+lm`` (:func:`agents.path_refine.refine_passes`).

An entry is a generated problem (``ocon_env.path_data``: N waypoints of a random design's curve): its
**design in the canonical frame of its own waypoints** (``ocon_env.path.canonicalize``) and its **key**,
the shipped path prior's pooled set embedding of those canonical waypoints (``PathPrior.encode``),
projected on its first :data:`KEY_DIMS` principal components. The key needs no order and no phases (the
encoder has no positions; its attention and pooling are order-free), so it is defined under free timing;
it is not a curve index, though: another sampling of the same curve has another canonical frame, so its
key (and its canonical design) differ. A query is canonicalized the same way, its key's nearest entries
(squared Euclidean, exact, brute force) are entries whose waypoints looked like the query's in their own
canonical frames; their designs are mapped from the canonical frame to the query's frame and ranked by the
shared scorer. How good that is, is measured by the bench (``atlas`` alone, ``atlas+lm``).

The entries mix what the prior was trained on: N = 6, 7, 8 in turn per chunk, a quarter of the chunks on
arcs of 90-180 degrees, no noise. The atlas is built on first use (about two minutes for a million entries
on two cores) and cached under ``$OCON_CACHE_DIR/path-atlas``, keyed by its size, seed and the prior's
weights; a file lock keeps concurrent bench workers from building it twice.
"""

from __future__ import annotations

import fcntl
import functools
import hashlib
import json
import math
import time
import warnings
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ocon_env import path as P
from ocon_env import path_data as PD
from ocon_env.dataset import cache_dir
from ocon_env.files import write_atomic

from .output import PathSolverOutput
from .path_local import delta_of
from .path_prior import DEFAULT_PRIOR, FIRST_ROUNDS, JITTER, prior_model, prior_starts, ranked_by_fit
from .path_refine import FLOOR, refine_passes, refine_rounds
from .path_solutions import n_solved, solutions_of

ATLAS_SIZE = 1_000_000
"""Entries of the default atlas."""
KEY_DIMS = 32
"""Principal components of the embedding kept in a key."""
CHUNK = 50_000
"""Entries generated and embedded at a time (one waypoint count and span per chunk)."""
FORMAT = 2
ATLAS_ROUNDS = ((64, 20), (8, 200), (2, 3000))
"""``atlas+lm``'s successive halving in one pass over its 64 neighbours (the refinement before :data:`ATLAS_PASSES`)."""
ATLAS_PASSES = ((12, FIRST_ROUNDS), (None, ATLAS_ROUNDS))
"""``atlas+lm``'s passes (:func:`agents.path_refine.refine_passes`): its 12 best-fitting neighbours by
:data:`agents.path_prior.FIRST_ROUNDS`, then, where that fails, all 64 anew by :data:`ATLAS_ROUNDS` (40 held-out
problems, 100,000 entries: solved 90.0 % -> 92.5 % at N = 6, 92.5 % both at N = 8; median evaluations 1,934 -> 936
and 1,540 -> 502; noisy N = 8 points 1,942 -> 2,523; benchmarks/results/path-passes)."""
COMBINED_ROUNDS = ((72, 20), (12, 200), (3, 3000))
"""``oconnet+atlas+lm``'s successive halving in one pass over every start of both sources (8 + 16 + 48)."""
COMBINED_PASSES = ((12, FIRST_ROUNDS), (None, COMBINED_ROUNDS))
"""``oconnet+atlas+lm``'s passes: the 12 best-fitting starts of both sources by
:data:`agents.path_prior.FIRST_ROUNDS`, then, where that fails, all 72 anew by :data:`COMBINED_ROUNDS` (40 held-out
problems, 100,000 entries: solved 97.5 % both at N = 6, 92.5 % both at N = 8; median evaluations 2,392 -> 824 and
1,822 -> 510; noisy N = 8 points (1e-3 rho), the second pass skipped on the floor: 7,382 -> 3,417, 1,224 -> 191 CPU
ms per problem batched; benchmarks/results/path-passes)."""
SECOND_PASS = 256
"""``oconnet+atlas+lm``: the last entry rank a problem left unsolved by the first passes gets to refine."""
SECOND_ROUNDS = ((208, 20), (8, 200), (2, 3000))
"""The second pass's successive halving in one pass (all 208 further entries get the short run)."""
SECOND_PASSES = ((48, ((48, 20), (4, 300), (1, 1000))), (None, SECOND_ROUNDS))
"""The second pass's passes: its 48 best-fitting entries (20, then 300 for 4, 1,000 for one), then, where
that fails, all 208 anew by :data:`SECOND_ROUNDS`."""


@dataclass(frozen=True, eq=False)
class PathAtlas:
    """Entries' canonical designs and keys, and the projection that makes a key of an embedding.

    Attributes:
        designs: (M, 12) float32, each entry's design in the canonical frame of its own waypoints.
        keys: (M, KEY_DIMS) float32, the projected embeddings.
        mean, basis: (E,), (E, KEY_DIMS): key = (embedding - mean) @ basis.
        meta: size, seed, mix, the prior's weights hash, build seconds.
    """

    designs: np.ndarray
    keys: np.ndarray
    mean: np.ndarray
    basis: np.ndarray
    meta: dict

    def __len__(self) -> int:
        return len(self.designs)

    def key_of(self, embeddings: np.ndarray) -> np.ndarray:
        return (np.asarray(embeddings, dtype=np.float32) - self.mean) @ self.basis

    def nearest(self, keys: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        """(indices (B, k), squared distances (B, k)) of each key's k nearest entries, nearest first."""
        keys = np.asarray(keys, dtype=np.float32)
        k = int(min(max(k, 1), len(self)))
        norms = np.einsum("md,md->m", self.keys, self.keys)
        idx = np.empty((len(keys), k), dtype=np.int64)
        d2 = np.empty((len(keys), k), dtype=np.float32)
        for s in range(0, len(keys), 16):  # 16 x M distances at a time (64 MB at a million entries)
            q = keys[s : s + 16]
            d = norms[None] - 2.0 * (q @ self.keys.T) + np.einsum("bd,bd->b", q, q)[:, None]
            part = np.argpartition(d, k - 1, axis=1)[:, :k]
            pd = np.take_along_axis(d, part, 1)
            order = np.argsort(pd, axis=1, kind="stable")
            idx[s : s + 16] = np.take_along_axis(part, order, 1)
            d2[s : s + 16] = np.take_along_axis(pd, order, 1)
        return idx, d2


def _mix(chunk: int) -> tuple[int, bool]:
    """(waypoints, on an arc) of chunk ``chunk``."""
    return (6, 7, 8)[chunk % 3], chunk % 4 == 3


def chunk_problems(chunk: int, size: int, seed: int):
    """The generated problems of entries ``chunk * CHUNK ...`` of an atlas of ``size`` (``ocon_env.path_data``)."""
    n, arc = _mix(chunk)
    m = min(CHUNK, size - chunk * CHUNK)
    cfg = PD.ProblemConfig(n_problems=m, n_waypoints=n, arc_deg=(90.0, 180.0) if arc else None)
    ss = np.random.SeedSequence([seed, 31_337, chunk])
    return PD.generate(cfg, rng=np.random.default_rng(ss))


def _canonical_designs(x: np.ndarray, frames: list) -> np.ndarray:
    """World designs (M, 12) -> each in its own waypoints' canonical frame (vectorized vector_to_canonical)."""
    axes = np.stack([f.axes for f in frames])
    centroid = np.stack([f.centroid for f in frames])
    rho = np.array([f.rho for f in frames])
    xc = x.copy()
    xc[:, 2] -= np.log(rho)
    xc[:, 6:9] = P.rotation_vector(np.einsum("mji,mjk->mik", axes, P.rotation_matrix(x[:, 6:9])))
    xc[:, 9:12] = np.einsum("mj,mjk->mk", x[:, 9:12] - centroid, axes) / rho[:, None]
    return xc


def build(size: int = ATLAS_SIZE, seed: int = 0, checkpoint: str = DEFAULT_PRIOR, progress: bool = True) -> PathAtlas:
    """Generate, canonicalize and embed ``size`` entries (module docstring); not cached (see :func:`get_atlas`)."""
    import torch

    from ocon_net import path_prior

    if size < KEY_DIMS:
        raise ValueError(f"an atlas needs at least {KEY_DIMS} entries, got {size}")
    t0 = time.perf_counter()
    model = prior_model(checkpoint)
    designs, embs = [], []
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=size, desc="path atlas", unit="entry", unit_scale=True, leave=False)
    with torch.inference_mode():
        for i in range(math.ceil(size / CHUNK)):
            probs = chunk_problems(i, size, seed)
            m = len(probs)
            emb, frames = path_prior.embeddings(model, probs.waypoints)
            designs.append(_canonical_designs(probs.x, frames).astype(np.float32))
            embs.append(emb)
            if bar is not None:
                bar.update(m)
    if bar is not None:
        bar.close()
    emb = np.concatenate(embs)
    sample = emb[np.random.default_rng(seed).choice(len(emb), min(len(emb), 100_000), replace=False)]
    mean = sample.mean(axis=0)
    _, sv, vt = np.linalg.svd(sample - mean, full_matrices=False)
    basis = np.ascontiguousarray(vt[:KEY_DIMS].T).astype(np.float32)
    keys = ((emb - mean) @ basis).astype(np.float32)
    kept = float(np.sum(sv[:KEY_DIMS] ** 2) / np.sum(sv**2))
    meta = {
        "format": FORMAT, "size": int(size), "seed": int(seed), "checkpoint": checkpoint,
        "prior_sha256": _prior_hash(checkpoint), "key_dims": KEY_DIMS, "variance_kept": kept,
        "mix": "N = 6, 7, 8 by turns per chunk of 50,000; every fourth chunk on arcs of 90-180 deg; no noise",
        "build_seconds": time.perf_counter() - t0,
    }  # fmt: skip
    return PathAtlas(np.concatenate(designs), keys, mean.astype(np.float32), basis, meta)


def _prior_hash(checkpoint: str) -> str:
    from ocon_net import path_prior

    path = Path(checkpoint) if Path(checkpoint).suffix else path_prior.PRETRAINED / f"{checkpoint}.pt"
    return hashlib.sha256(path.read_bytes()).hexdigest()[:16]


def cache_path(size: int, seed: int, checkpoint: str) -> Path:
    return cache_dir() / "path-atlas" / f"atlas-{size}-{seed}-{_prior_hash(checkpoint)}.npz"


@functools.lru_cache(maxsize=2)
def get_atlas(size: int = ATLAS_SIZE, seed: int = 0, checkpoint: str = DEFAULT_PRIOR) -> PathAtlas:
    """The atlas of ``size`` entries: from the cache, else built (under a lock) and cached."""
    path = cache_path(int(size), int(seed), checkpoint)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path.with_suffix(".lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # a second process waits here, then loads what the first wrote
        if path.is_file():
            try:
                with np.load(path) as z:
                    meta = json.loads(str(z["meta"]))
                    if meta.get("format") == FORMAT:
                        return PathAtlas(z["designs"], z["keys"], z["mean"], z["basis"], meta)
            except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:  # damaged: build it again
                warnings.warn(
                    f"path atlas cache {path} is unreadable ({type(exc).__name__}); rebuilding it", stacklevel=2
                )
        atlas = build(int(size), int(seed), checkpoint)
        arrays = dict(designs=atlas.designs, keys=atlas.keys, mean=atlas.mean, basis=atlas.basis)
        write_atomic(path, lambda tmp: np.savez(tmp, meta=json.dumps(atlas.meta), **arrays), keep_suffix=True)
        return atlas


def neighbour_designs(atlas: PathAtlas, ws: np.ndarray, k: int, frame: str, checkpoint: str = DEFAULT_PRIOR):
    """The designs (B, k, 12) of each waypoint set's k nearest entries, in the waypoints' frame, nearest first,
    and the squared key distances (B, k)."""
    from ocon_net import path_prior

    emb, frames = path_prior.embeddings(prior_model(checkpoint), ws)
    idx, d2 = atlas.nearest(atlas.key_of(emb), k)
    x = np.stack([f.vector_to_world(atlas.designs[i].astype(np.float64)) for f, i in zip(frames, idx, strict=True)])
    if frame == "base":  # base units already: the entry's shape and coupler point, no pose
        x[..., 2], x[..., 6:] = 0.0, 0.0
    return x, d2


def _within(neighbours: int, budget) -> int:
    """Neighbours to look up: ``neighbours``, at most the budget (each is one scorer evaluation), at least one."""
    k = int(neighbours) if budget is None else min(int(neighbours), int(budget))
    return max(k, 1)


def nearest_starts(ws, k: int, timing, frame, delta, size: int, checkpoint: str, spare: int = 0):
    """Each problem's ``k`` nearest entries' designs ranked by fit (x (B, k, 12), fits (B, k): k
    evaluations), and the next ``spare`` entries' designs by key distance, unscored (B, spare, 12): one
    embedding and one neighbour search for both."""
    x, _ = neighbour_designs(get_atlas(size, checkpoint=checkpoint), ws, k + spare, frame, checkpoint)
    ranked, fits = ranked_by_fit(x[:, :k], ws, timing, frame, delta)
    return ranked, fits, x[:, k:]


def solve_atlas(
    w, *, timing, frame, delta, rng, budget, x0, n_solutions=1, neighbours: int = 8, size: int = ATLAS_SIZE,
    checkpoint: str = DEFAULT_PRIOR,
):  # fmt: skip
    """The ``neighbours`` nearest entries' designs as solutions, best fit first (``neighbours`` evaluations)."""
    w = np.asarray(w, dtype=np.float64)
    ws = w if w.ndim == 3 else w[None]
    x, _, _ = nearest_starts(ws, _within(neighbours, budget), timing, frame, delta, size, checkpoint)
    outs = [
        PathSolverOutput(solutions_of(x[b], ws[b], timing, frame, delta_of(delta, b)), nfev=x.shape[1], starts=0,
                         extras={"neighbours": x.shape[1]})
        for b in range(len(ws))
    ]  # fmt: skip
    return outs if w.ndim == 3 else outs[0]


def solve_atlas_lm(
    w, *, timing, frame, delta, rng, budget, x0, n_solutions=1, neighbours: int = 64, passes: tuple = ATLAS_PASSES,
    floor: float | None = FLOOR, size: int = ATLAS_SIZE, checkpoint: str = DEFAULT_PRIOR, exhaustive: bool = False,
    max_nfev: int = 2000, stall: tuple | None = None,
):  # fmt: skip
    """The ``neighbours`` nearest entries' designs, ranked by fit, refined as ``oconnet+lm`` refines its
    hypotheses (:func:`agents.path_refine.refine_passes`, ``passes`` and ``floor``; ``passes=((None,
    ATLAS_ROUNDS),)``, ``floor=None``: the one pass before them; ``exhaustive``: every neighbour ``max_nfev``
    evaluations, every distinct end design returned); ``budget`` counts the rankings; ``stall`` as
    ``oconnet+lm``'s."""
    w = np.asarray(w, dtype=np.float64)
    ws = w if w.ndim == 3 else w[None]
    x, fit, _ = nearest_starts(ws, _within(neighbours, budget), timing, frame, delta, size, checkpoint)
    outs = _refine(ws, x, fit, passes, floor, timing=timing, frame=frame, delta=delta, budget=budget,
                   n_solutions=n_solutions, exhaustive=exhaustive, max_nfev=max_nfev, scored=x.shape[1], stall=stall)  # fmt: skip
    for o in outs:
        o.extras["neighbours"] = x.shape[1]
    return outs if w.ndim == 3 else outs[0]


def solve_oconnet_atlas_lm(
    w, *, timing, frame, delta, rng, budget, x0, n_solutions=1, neighbours: int = 48, passes: tuple = COMBINED_PASSES,
    floor: float | None = FLOOR, second_pass: int = SECOND_PASS, second_passes: tuple = SECOND_PASSES,
    size: int = ATLAS_SIZE, checkpoint: str = DEFAULT_PRIOR, exhaustive: bool = False, max_nfev: int = 2000,
    stall: tuple | None = None,
):  # fmt: skip
    """Both learned starts in one refinement: ``oconnet+lm``'s (the prior's K hypotheses and the jittered
    copies of its best two) and ``atlas+lm``'s ``neighbours`` nearest entries, all ranked by fit and refined
    together by :func:`agents.path_refine.refine_passes` (``passes``, ``floor``; ``exhaustive``: the
    hypotheses and neighbours, no jittered copies, each ``max_nfev`` evaluations, every distinct end design
    returned). A problem still short of ``n_solutions`` solved designs, and not on a noise floor, then gets a
    second pass (:func:`_second_pass`, ``second_passes``) over the next nearest entries, up to rank
    ``second_pass`` (0: none). ``passes=((None, COMBINED_ROUNDS),)``, ``second_passes=((None, SECOND_ROUNDS),)``,
    ``floor=None``: the refinement before the passes. ``budget`` counts every ranking and evaluation of both
    passes; ``stall`` as ``oconnet+lm``'s."""
    w = np.asarray(w, dtype=np.float64)
    ws = w if w.ndim == 3 else w[None]
    xp, fp, n_hyp = prior_starts(ws, timing, frame, delta, rng, None if exhaustive else JITTER, checkpoint)
    k = _within(neighbours, None if budget is None else int(budget) - xp.shape[1])
    spare = 0 if exhaustive else max(int(second_pass) - k, 0)
    xa, fa, later = nearest_starts(ws, k, timing, frame, delta, size, checkpoint, spare)
    x, fit = np.concatenate([xp, xa], axis=1), np.concatenate([fp, fa], axis=1)
    outs = _refine(ws, x, fit, passes, floor, timing=timing, frame=frame, delta=delta, budget=budget,
                   n_solutions=n_solutions, exhaustive=exhaustive, max_nfev=max_nfev, scored=x.shape[1], stall=stall)  # fmt: skip
    for b, o in enumerate(outs):
        o.extras.update(hypotheses=n_hyp, neighbours=xa.shape[1], second_pass=0)
        if spare:
            _second_pass(
                o, later[b], ws[b], timing, frame, delta_of(delta, b), budget, n_solutions, stall, second_passes
            )
    return outs if w.ndim == 3 else outs[0]


def _refine(ws, x, fit, passes, floor, *, exhaustive, max_nfev, **common):
    """The atlas methods' refinement: :func:`agents.path_refine.refine_passes`, or with ``exhaustive`` one
    round of ``max_nfev`` evaluations for every start (:func:`agents.path_refine.refine_rounds`)."""
    if exhaustive:
        return refine_rounds(ws, x, fit, rounds=(), exhaustive=True, max_nfev=max_nfev, **common)
    return refine_passes(ws, x, fit, passes=passes, floor=floor, **common)


def _second_pass(out, later, w, timing, frame, delta, budget, n_solutions, stall=None, passes=SECOND_PASSES) -> None:
    """One problem's second pass (``out`` updated in place): when fewer than ``n_solutions`` of its
    solutions are solved and the first passes did not end on a noise floor, the further entries ``later``
    (S, 12) (by key distance, after those of the first pass) are ranked by fit and refined by ``passes``
    (:data:`SECOND_PASSES`, without a floor test), as many as what is left of ``budget`` pays for
    (a ranking and a first short run each); the solutions of both are merged (distinct, best first).
    Measured on 100 held-out problems per N (seed 77000), in one pass of :data:`SECOND_ROUNDS`: with a
    million entries, 90 % -> 94 % solved at N = 6 and 98 % -> 99 % at N = 8 (100,000 entries: 93 % -> 95
    %, 100 % stays), at about 2 s per problem that gets the pass (the median problem is solved before it)."""
    if n_solved(out.solutions) >= n_solutions or out.extras.get("floor"):
        return
    left = None if budget is None else int(budget) - out.nfev
    short = 1 + passes[0][1][0][1]  # an entry's ranking and its first short run
    count = len(later) if left is None else min(len(later), left // short)
    if count < 1:  # no room left to rank the entries and give each a short run
        return
    x, fit = ranked_by_fit(later[None, :count], w[None], timing, frame, delta)
    # no floor inside: its short first pass may leave a slow valley the wide one solves (measured: one of 40 N = 6)
    refine_passes(w[None], x, fit, passes=passes, timing=timing, frame=frame, delta=delta, budget=budget,
                  n_solutions=n_solutions, scored=count, stall=stall, floor=None, outs=[out])  # fmt: skip
    out.extras["second_pass"] = count
