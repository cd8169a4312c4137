"""Supervised training of O-ConNet, its ablations and baselines (paper Section V-A), CleanRL style.

One straight recipe: data -> model + loss -> AdamW + warm-up/cosine -> epochs of shuffled batches ->
per-epoch validation (``ocon_env.metrics.summary``) -> atomic checkpoint -> JSONL. A killed run resumes
exactly with ``resume=True`` (the checkpoint carries model, loss weights, optimizer, scheduler, step,
RNG states; batch order is a pure function of (seed, epoch)).

    ocon train --config compact --epochs 40 --out runs/compact
    ocon train --config paper --device cuda            # the paper's 100 epochs on a GPU
    python -m ocon_net.train --config compact --epochs 2 --train-subset 2048
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import random
import sys
import time
from pathlib import Path

import numpy as np
import torch

from . import checkpoint, family
from .config import OConNetConfig, get_config
from .losses import OConNetLoss
from .model import from_config, standardization_stats
from .train_config import TrainConfig


def seed_everything(seed: int) -> None:
    """Seed python, numpy and torch (CPU + CUDA) and ask torch for deterministic kernels."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)
    os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")
    torch.use_deterministic_algorithms(True, warn_only=True)


def model_name(cfg: TrainConfig) -> str:
    if cfg.model:
        return cfg.model
    if cfg.config not in ("paper", "compact"):
        raise ValueError(f"--config must be 'paper' or 'compact', got {cfg.config!r}")
    return f"oconnet-{cfg.config}"


def parse_overrides(text: str) -> dict:
    if not text:
        return {}
    try:
        d = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"--overrides must be a JSON object: {exc}") from None
    if not isinstance(d, dict):
        raise ValueError("--overrides must be a JSON object")
    return d


def load_dataset(path: str = "", mechanism: str = "bennett"):
    """The training data: Bennett's paper dataset, or another family's (``ocon_net.family.load_dataset``)."""
    if mechanism != "bennett":
        return family.load_dataset(mechanism, path)
    from ocon_env import dataset

    return dataset.load(path) if path else dataset.default()


def random_subset(ds, k: int):
    """A fixed random subset of k samples (0: all). Splits keep the a12-major grid order, so the *first*
    k samples would all have small a12; the subset is the same for every training seed."""
    if not k or k >= len(ds):
        return ds
    return family.subset(ds, np.sort(np.random.default_rng(12345).permutation(len(ds))[:k]))


def to_tensors(ds, device, mechanism: str = "bennett") -> dict:
    """The arrays a batch needs, as float32 tensors on ``device``; ``shape``: the model's targets (N, k)."""

    def t(a):
        return torch.as_tensor(np.asarray(a), dtype=torch.float32, device=device)

    out = {
        "x": t(ds.features),
        "shape": t(family.targets(ds, mechanism)),
        "traj": t(ds.trajectory),
        "vel": t(ds.velocity),
    }
    if mechanism == "bennett":  # the paper's names of the same two columns
        out["a12n"], out["alpha12"] = out["shape"][:, 0], out["shape"][:, 1]
    return out


def lr_lambda(warmup_steps: int, total_steps: int):
    """Linear warm-up from 0 to 1 over warmup_steps, then cosine to 0 at total_steps."""

    def f(step: int) -> float:
        if step < warmup_steps:
            return (step + 1) / max(warmup_steps, 1)
        progress = (step - warmup_steps) / max(total_steps - warmup_steps, 1)
        return 0.5 * (1.0 + math.cos(math.pi * min(progress, 1.0)))

    return f


def make_optimizer(model, criterion, cfg: TrainConfig) -> torch.optim.Optimizer:
    decay, no_decay = [], []
    for p in model.parameters():
        (decay if p.dim() >= 2 else no_decay).append(p)
    no_decay += list(criterion.parameters())
    groups = [{"params": decay, "weight_decay": cfg.weight_decay}, {"params": no_decay, "weight_decay": 0.0}]
    return torch.optim.AdamW(groups, lr=cfg.lr)


def batch_order(n: int, seed: int, epoch: int) -> torch.Tensor:
    """The permutation of epoch ``epoch``: a pure function of (seed, epoch), so resume needs no state."""
    g = torch.Generator().manual_seed(seed * 100_003 + epoch)
    return torch.randperm(n, generator=g)


def validate(model, ds, batch_size: int = 1024) -> dict:
    """Paper metrics + Kin-Traj-MAE + waypoint fit of ``model`` on a dataset split (another family's:
    ``ocon_net.family.summary``)."""
    pred = model.predict(ds.features, batch_size=batch_size)
    if model.cfg.mechanism != "bennett":
        return family.summary(pred, ds, model.cfg.mechanism)
    from ocon_env.metrics import summary

    return summary(pred, ds)


def _autocast(cfg: TrainConfig, device: torch.device):
    if device.type == "cuda" and cfg.amp:
        dtype = torch.bfloat16 if torch.cuda.is_bf16_supported() else torch.float16
        return torch.autocast("cuda", dtype=dtype), dtype == torch.float16
    if device.type == "cpu" and cfg.bf16_cpu:
        return torch.autocast("cpu", dtype=torch.bfloat16), False
    return torch.autocast(device.type, enabled=False), False


def _append_jsonl(path: Path, record: dict) -> None:
    """One line of the run's metrics log (opened and closed per record: a killed run loses nothing)."""
    with open(path, "a") as fh:
        fh.write(json.dumps(record) + "\n")


def train(cfg: TrainConfig, ds=None) -> dict:
    """Run (or resume) one training run; returns a summary with the best validation metrics.

    Args:
        cfg: the run's options.
        ds: a Dataset (default: ``cfg.data`` or the cached default dataset).
    """
    torch.set_num_threads(max(int(cfg.threads), 1))
    device = torch.device(cfg.device)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError("--device cuda requested but torch sees no CUDA device")
    name = model_name(cfg)
    out = Path(cfg.out or Path("runs") / name.replace("/", "_"))
    out.mkdir(parents=True, exist_ok=True)
    last_path, best_path = out / "last.pt", out / "best.pt"
    model_cfg = model_config(name, cfg)
    mechanism = model_cfg.mechanism

    # data
    ds = ds if ds is not None else load_dataset(cfg.data, mechanism)
    train_ds, val_ds = ds.split("train"), ds.split("val")
    train_ds, val_ds = random_subset(train_ds, cfg.train_subset), random_subset(val_ds, cfg.val_subset)
    bennett = mechanism == "bennett"
    data_hash = ds.content_hash if bennett else family.content_hash(ds)
    tensors = to_tensors(train_ds, device, mechanism)
    n_train = len(train_ds)
    steps_per_epoch = math.ceil(n_train / cfg.batch_size)
    total_steps = steps_per_epoch * cfg.epochs

    # model, loss, optimizer, schedule
    seed_everything(cfg.seed)
    stats = standardization_stats(ds.split("train"), mechanism)  # always the whole training split
    parts = _build_parts(model_cfg, cfg, stats, device, steps_per_epoch, total_steps)
    model, criterion, scheduler = parts["model"], parts["criterion"], parts["scheduler"]
    autocast, use_scaler = _autocast(cfg, device)
    scaler = torch.amp.GradScaler("cuda") if use_scaler else None
    run = {  # what every checkpoint of this run says about it
        "model_name": name,
        "model_config": model_cfg.to_dict(),
        "train_config": dataclasses.asdict(cfg),
        "c99": float(ds.c99),
        "data_hash": data_hash,
        "data_identity": checkpoint.data_identity(ds) if bennett else family.identity(ds, mechanism),
        "standardization": stats,
    }

    start_epoch, step, best = 0, 0, {"epoch": -1, "param_mae": float("inf")}
    if cfg.resume and last_path.is_file():
        start_epoch, step, best = _resume(last_path, parts, device, ds, run["model_config"])
    elif cfg.resume:
        print(f"--resume: no {last_path} yet, starting fresh", file=sys.stderr)
    _write_run_config(out / "config.json", run, model.num_params(), ds.c99, n_train, len(val_ds))
    log_path = out / "metrics.jsonl"
    log_path.touch()

    # epochs: shuffled batches, validation, checkpoint, log
    t_start = time.perf_counter()
    epochs_run = 0
    for epoch in range(start_epoch, cfg.epochs):
        t0 = time.perf_counter()
        order = batch_order(n_train, cfg.seed, epoch).to(device)
        bar = _progress(range(steps_per_epoch), cfg.progress and sys.stderr.isatty(), f"epoch {epoch + 1}/{cfg.epochs}")
        sums, step_losses = _train_epoch(parts, tensors, order, bar, cfg, autocast, scaler)
        step += len(step_losses)
        train_time = time.perf_counter() - t0
        val = validate(model, val_ds)
        record = {
            "epoch": epoch + 1,
            "step": step,
            "lr": scheduler.get_last_lr()[0],
            "train": {k: v / steps_per_epoch for k, v in sums.items()},
            "s": criterion.s.detach().cpu().tolist(),
            "val": val,
            "epoch_s": train_time,
            "val_s": time.perf_counter() - t0 - train_time,
        }
        if cfg.log_step_losses:
            record["step_losses"] = step_losses
        if val["param_mae"] < best["param_mae"]:
            best = {"epoch": epoch + 1, **val}
        ckpt = _checkpoint(run, parts, epoch + 1, step, val, best, device)
        checkpoint.save_atomic(ckpt, last_path)
        if best["epoch"] == epoch + 1:
            checkpoint.save_atomic(ckpt, best_path)
        _append_jsonl(log_path, record)
        print(_epoch_line(record, cfg.epochs), file=sys.stderr, flush=True)
        epochs_run += 1
        if cfg.stop_after and epochs_run >= cfg.stop_after:
            break
        if cfg.max_minutes and time.perf_counter() - t_start > 60.0 * cfg.max_minutes:
            print(f"stopping after {cfg.max_minutes} min budget; resume with --resume", file=sys.stderr)
            break
    return {"out": str(out), "best": best, "epochs_done": start_epoch + epochs_run, "model_name": name}


def model_config(name: str, cfg: TrainConfig) -> OConNetConfig:
    """The run's model config: ``name`` with ``cfg.overrides``, for the family ``cfg.mechanism``."""
    overrides = parse_overrides(cfg.overrides)
    if overrides.get("mechanism", cfg.mechanism) != cfg.mechanism:
        raise ValueError(f"--overrides mechanism {overrides['mechanism']!r} contradicts --mechanism {cfg.mechanism!r}")
    if cfg.mechanism != "bennett":
        overrides["mechanism"] = cfg.mechanism
    return get_config(name, **overrides)


def _build_parts(model_cfg, cfg: TrainConfig, stats: dict, device, steps_per_epoch: int, total_steps: int) -> dict:
    """The freshly initialized model (standardized, length biases at the data's medians), loss, optimizer and
    schedule."""
    model = from_config(model_cfg)
    model.set_standardization(stats)
    if model_cfg.init_a_bias:
        model.init_length_bias([stats["a12n_median"]] if "a12n_median" in stats else stats["length_medians"])
    model.to(device)
    criterion = OConNetLoss(model_cfg).to(device)
    optimizer = make_optimizer(model, criterion, cfg)
    warmup = int(round(cfg.warmup_epochs * steps_per_epoch))
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lr_lambda(warmup, total_steps))
    return {"model": model, "criterion": criterion, "optimizer": optimizer, "scheduler": scheduler}


def _write_run_config(path: Path, run: dict, num_params: int, c99, n_train: int, n_val: int) -> None:
    """The run's config.json: its options, the model, the data and the command line."""
    config = {
        "train": run["train_config"],
        "model_name": run["model_name"],
        "model": run["model_config"],
        "num_params": num_params,
        "data_hash": run["data_hash"],
        "c99": c99,
        "n_train": n_train,
        "n_val": n_val,
        "argv": sys.argv,
    }
    path.write_text(json.dumps(config, indent=1))


def _train_epoch(parts: dict, tensors: dict, order: torch.Tensor, bar, cfg: TrainConfig, autocast, scaler):
    """One epoch of optimizer steps over the batches of ``order``: (summed loss terms, every step's loss)."""
    model, criterion, optimizer, scheduler = parts["model"], parts["criterion"], parts["optimizer"], parts["scheduler"]
    model.train()
    sums: dict[str, float] = {}
    step_losses = []
    for i in bar:
        idx = order[i * cfg.batch_size : (i + 1) * cfg.batch_size]
        batch = {k: v[idx] for k, v in tensors.items()}
        with autocast:
            outputs = model(batch["x"])
        loss, terms = criterion(outputs, batch)
        optimizer.zero_grad(set_to_none=True)
        if scaler is not None:
            scaler.scale(loss).backward()
            scaler.unscale_(optimizer)
        else:
            loss.backward()
        if cfg.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(list(model.parameters()) + list(criterion.parameters()), cfg.grad_clip)
        if scaler is not None:
            scaler.step(optimizer)
            scaler.update()
        else:
            optimizer.step()
        scheduler.step()
        value = float(loss.detach())
        step_losses.append(value)
        for k, v in {"loss": value, **terms}.items():
            sums[k] = sums.get(k, 0.0) + v
        if hasattr(bar, "set_postfix") and i % 10 == 0:
            bar.set_postfix(loss=f"{value:.4f}")
    return sums, step_losses


def _resume(path: Path, parts: dict, device: torch.device, ds, model_config: dict) -> tuple[int, int, dict]:
    """Load ``path`` (last.pt) into the run's model, loss, optimizer and scheduler and restore the RNG states;
    returns (epochs done, optimizer steps done, best validation so far).

    Raises:
        ValueError: the checkpoint was trained on other data or with another model config.
    """
    ckpt = checkpoint.read(path, map_location=device)
    if OConNetConfig.from_dict(ckpt["model_config"]) != OConNetConfig.from_dict(model_config):
        raise ValueError(f"{path} has another model config; use a fresh --out or the same options")
    mechanism = OConNetConfig.from_dict(model_config).mechanism
    if mechanism == "bennett":
        note = checkpoint.check_data(checkpoint.data_record(ckpt), ds, str(path))  # other data: ValueError
        if note:
            print(f"{path}: {note}", file=sys.stderr)
    elif ckpt["data_hash"] != family.content_hash(ds):
        raise ValueError(f"{path} was trained on other {mechanism} data; use a fresh --out or the same data")
    parts["model"].load_state_dict(ckpt["model"], strict=True)
    parts["criterion"].load_state_dict(ckpt["criterion"], strict=True)
    parts["optimizer"].load_state_dict(ckpt["optimizer"])
    parts["scheduler"].load_state_dict(ckpt["scheduler"])
    torch.set_rng_state(ckpt["rng"]["torch"].cpu())
    if device.type == "cuda" and ckpt["rng"].get("cuda") is not None:
        torch.cuda.set_rng_state(ckpt["rng"]["cuda"].cpu())
    random.setstate(_py_state(ckpt["rng"]["python"]))
    print(f"resumed {path} at epoch {ckpt['epoch']} (step {ckpt['step']})", file=sys.stderr)
    return ckpt["epoch"], ckpt["step"], ckpt["best"]


def _checkpoint(run: dict, parts: dict, epoch: int, step: int, val: dict, best: dict, device: torch.device) -> dict:
    """Everything to rebuild and resume the run after ``epoch`` epochs (``checkpoint.FORMAT``): the run's facts
    (``run``: names, configs, data), the state of its ``parts``, the RNG states, this epoch's and the best
    validation."""
    return {
        "format": checkpoint.FORMAT,
        "model_name": run["model_name"],
        "model_config": run["model_config"],
        "model": parts["model"].state_dict(),
        "criterion": parts["criterion"].state_dict(),
        "optimizer": parts["optimizer"].state_dict(),
        "scheduler": parts["scheduler"].state_dict(),
        "epoch": epoch,
        "step": step,
        "rng": {
            "torch": torch.get_rng_state(),
            "cuda": torch.cuda.get_rng_state() if device.type == "cuda" else None,
            "python": _py_state_list(random.getstate()),
        },
        "train_config": run["train_config"],
        "c99": run["c99"],
        "data_hash": run["data_hash"],
        "data_identity": run["data_identity"],
        "standardization": run["standardization"],
        "val": val,
        "best": best,
    }


def _epoch_line(record: dict, epochs: int) -> str:
    """The one progress line per epoch on stderr."""
    val = record["val"]
    entries = "".join(f"  {k[:-4]} {v:.5f}" for k, v in val.items() if k.endswith("_mae") and k[:-4] not in _CURVES)
    return (
        f"epoch {record['epoch']}/{epochs}  loss {record['train']['loss']:.4f}  val Param-MAE {val['param_mae']:.5f}"
        + entries
        + (f"  Traj {val['traj_mae']:.5f}" if "traj_mae" in val else "")
        + f"  Kin {val['kin_traj_mae']:.5f}  ({record['epoch_s']:.1f} s)"
    )


_CURVES = ("param", "traj", "vel", "kin_traj")  # the _mae keys that are not a shape entry


def _py_state_list(state):
    """random.getstate() as nested lists (loadable with torch.load(weights_only=True))."""
    return [state[0], list(state[1]), state[2]]


def _py_state(state):
    return (state[0], tuple(state[1]), state[2])


def _progress(it, enabled: bool, desc: str):
    if not enabled:
        return it
    from tqdm.auto import tqdm

    return tqdm(it, desc=desc, leave=False, dynamic_ncols=True)


def main(argv=None) -> int:
    import argparse

    from ocon_env.config_args import add_dataclass, build

    parser = argparse.ArgumentParser(prog="python -m ocon_net.train", description=__doc__.splitlines()[0])
    add_dataclass(parser, TrainConfig)
    ns = parser.parse_args(argv)
    res = train(build(TrainConfig, ns))
    print(json.dumps(res["best"], indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
