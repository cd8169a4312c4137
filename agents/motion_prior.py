"""The learned motion prior + LM (``synthesize_motion(method="oconnet+lm")``) and its training recipe.

The shipped set encoder (:mod:`ocon_net.motion_prior`, ``ocon_net/pretrained/motion-prior.pt``) proposes K
Bennett designs for the normalized poses in one forward pass; each proposal's inputs are set to its best of
720 angles per pose (:func:`agents.motion_lm.profile_inputs`) and all K rows go to the motion LM in one
batched call (:func:`agents.motion_lm.solve_rows`, the first to reach round-off ends the others). The prior
is only a better start (STYLE.md): ``n_starts`` random starts may be added to its K.

Training (:func:`main`): ``python -m agents.motion_prior --out runs/motion-prior --cpu-minutes 11`` draws
fresh problems from :func:`agents.motion_problems.make_batch` (Bennett, N = 3..6, exact and noisy) each
step, on one thread, and writes the shipped checkpoint and its card (``--export``). torch is imported on
first use (an optional heavy dependency of this method only).
"""

from __future__ import annotations

import functools

import numpy as np

from . import motion_lm
from .motion_dq import DegenerateMotion
from .motion_methods import MotionOutput, candidates_of
from .prior import MethodUnavailable

DEFAULT = "motion-prior"
INPUT_GRID = 720  # input angles a proposal's poses are matched over before LM (0.5 degree: inside the basin)


def _path(name: str):
    """A shipped checkpoint's file (``ocon_net/pretrained/<name>.pt``), or ``name`` itself when it is a path."""
    from pathlib import Path

    import ocon_net

    p = Path(name)
    return p if p.suffix == ".pt" else Path(ocon_net.__file__).parent / "pretrained" / f"{name}.pt"


def available(name: str = DEFAULT) -> bool:
    """Whether the checkpoint (a shipped name or a .pt path) and torch are there (without importing torch)."""
    import importlib.util

    return importlib.util.find_spec("torch") is not None and _path(name).is_file()


@functools.lru_cache(maxsize=4)
def _model(name: str):
    if not available(name):
        raise MethodUnavailable(f"method 'oconnet+lm': no motion prior checkpoint {name!r} (or no torch)")
    from ocon_net import motion_prior

    return motion_prior.load(_path(name))


def prior_rows(poses_normalized: np.ndarray, name: str = DEFAULT) -> np.ndarray:
    """The prior's K LM rows (K, 15 + N) for normalized poses (N, 4, 4), inputs at their best grid angle."""
    from ocon_net.motion_prior import hypotheses

    fixed = hypotheses(_model(name), poses_normalized[None])[0]  # (K, 15)
    return np.concatenate([fixed, motion_lm.profile_inputs(fixed, poses_normalized, INPUT_GRID)[1]], 1)


def solve_oconnet_lm(poses: np.ndarray, *, rng=None, budget=None, max_nfev: int = 100, n_starts: int = 0,
                     checkpoint: str = DEFAULT) -> MotionOutput:  # fmt: skip
    """The prior's K designs (and ``n_starts`` random starts), then the motion LM from all of them at once
    (``max_nfev`` evaluations a start; ``budget``: evaluations in all, shared evenly)."""
    target, centre, scale = motion_lm.normalize(poses)
    rows = prior_rows(target, checkpoint)
    if n_starts:
        rows = np.concatenate([rows, motion_lm.random_starts(np.random.default_rng(rng), n_starts, len(poses))])
    if budget is not None:
        max_nfev = max(1, min(max_nfev, int(budget) // len(rows)))
    state = motion_lm.solve_rows(target, rows, max_nfev)
    cands = candidates_of(state.z, state.cost, target, poses, centre, scale)
    if not cands:
        raise DegenerateMotion("oconnet+lm: no refined row is a feasible Bennett linkage of the project")
    fit = motion_lm.MotionResiduals(target).fit(state.cost)
    best = int(np.argmin(fit))
    k = len(rows) - n_starts
    msg = f"oconnet+lm: {k} prior designs{f' + {n_starts} random starts' if n_starts else ''}, best row {best}"
    return MotionOutput(cands, int(state.nfev.sum()), int(state.nit[best]), msg)


def heldout(name: str = DEFAULT, problems: int = 256, seed: int = 9_000) -> dict:
    """The prior alone on held-out problems (their own seed stream): per N, the median over problems of the
    best hypothesis's profiled pose error (the training loss's quantity, 720 angles instead of its grid)."""
    from .motion_problems import make_batch

    out = {}
    for n in (3, 4, 5, 6):
        poses, _ = make_batch([seed, n], problems, n)
        best = []
        for p in poses:
            rows = prior_rows(p, name)
            r = motion_lm.pose_residual(motion_lm.chain_poses(rows), p)
            fit = motion_lm.MotionResiduals(p).fit(0.5 * (r * r).sum(1))
            best.append(float(fit.min()))
        out[f"n{n}"] = {"problems": problems, "seed": [seed, n], "best_fit_median": float(np.median(best)),
                        "best_fit_p90": float(np.percentile(best, 90))}  # fmt: skip
    return out


def main(argv=None) -> int:
    """Train the motion prior (module docstring) and, with ``--export``, ship it with its card."""
    import argparse
    import json
    import platform
    import sys
    from pathlib import Path

    import torch

    from ocon_net import motion_prior as MP

    from .motion_problems import make_batch

    ap = argparse.ArgumentParser(description="train the motion prior (agents.motion_prior)")
    ap.add_argument("--out", type=Path, default=Path("runs/motion-prior"), help="run folder")
    ap.add_argument("--cpu-minutes", type=float, default=11.0, help="CPU budget of the training loop")
    ap.add_argument("--export", action="store_true", help="write ocon_net/pretrained/motion-prior.pt + .json")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    cfg = MP.MotionPriorConfig()
    command = " ".join(["python -m agents.motion_prior", *(argv if argv is not None else sys.argv[1:])])
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "config.json").write_text(json.dumps({"config": cfg.to_dict(), "command": command}, indent=2))
    last = MP.train(cfg, lambda rng, size, n, noise: make_batch(rng, size, n, noise), args.out,
                    cpu_minutes=args.cpu_minutes)  # fmt: skip
    if args.export:
        ck = torch.load(last, weights_only=False)
        card = {
            "name": DEFAULT, "format": MP.FORMAT, "config": ck["config"],
            "parameters": MP.MotionPrior(cfg).num_params(),
            "generator": {"module": "agents.motion_problems.make_batch",
                          "mix": "per step: n_poses cycles over config.n_poses, noise over config.noise_levels"},
            "training": {"command": f"{command} (nice -n 10, one thread, shared 2-core CPU: {platform.processor() or platform.machine()})",
                         "cpu_seconds": round(ck["cpu_seconds"], 1), "steps": ck["step"], "samples": ck["samples"],
                         "cosine_steps": ck["cosine_steps"], "threads": 1},
            "history": ck["history"],
        }  # fmt: skip
        MP.export(args.out, DEFAULT, card=card)
        _model.cache_clear()
        card["heldout_prior_alone"] = heldout()
        MP.export(args.out, DEFAULT, card=card)
        print(json.dumps(card["heldout_prior_alone"], indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
