"""A Table-I-style runner: every row (full model, nine ablations, three baselines, the standardization
switch) trained briefly for several seeds by the same training code, evaluated on val, mean +- std,
beside the reference rows measured in the same run and the paper's reported numbers.

On a 2-core CPU this is necessarily a *short-budget* table (state the budget with it): the defaults
train each row for ``epochs`` epochs on ``subset`` training samples. ``ocon table --help``;
``python -m ocon_net.table`` runs the same table without the synthesis methods' reference rows.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

TABLE_ROWS = (
    ("full", ""),
    ("MaxPool+AttnPool", "maxpool-attnpool"),
    ("MaxPool only", "maxpool"),
    ("MaxPool+AvgPool", "maxpool-avgpool"),
    ("w/o ResNet residual", "no-residual"),
    ("w/o aux loss", "no-aux"),
    ("w/o velocity loss", "no-vel-loss"),
    ("w/o periodic angle loss", "no-periodic"),
    ("w/o sin/cos supervision", "no-sincos"),
    ("w/ local attention bias", "local-attn-bias"),
    ("raw inputs (paper) vs standardized", "raw-inputs"),
    ("MLP-Direct", "mlp-direct"),
    ("PointNet-Only", "pointnet-only"),
    ("LSTM-Seq2Seq", "lstm-seq2seq"),
)


@dataclass
class TableConfig:
    """Options of ``ocon table``."""

    base: str = "oconnet-compact"
    """Base O-ConNet name the ablations apply to ('oconnet-compact' or 'oconnet-paper')."""
    epochs: int = 2
    """Epochs per row and seed."""
    seeds: int = 1
    """Seeds per row (0 .. seeds-1)."""
    subset: int = 4096
    """Training samples per run (0: the whole training split)."""
    val_subset: int = 0
    """Validation samples (0: all)."""
    rows: str = ""
    """Comma-separated subset of row keys (e.g. 'full,no-residual,mlp-direct'); empty: all."""
    baseline_overrides: str = '{"lstm-seq2seq": {"lstm_hidden": 128}}'
    """JSON {baseline: {field: value}}: shrinks baselines for a CPU budget (say so with the table)."""
    baselines_like_base: bool = True
    """Give the baselines the base config's standardization, a-bias init and dropout, so that only the
    architecture differs from the full row (off: the baselines exactly as the paper, raw inputs)."""
    out: str = "runs/table"
    """Folder for per-run checkpoints and table.json / table.md."""
    threads: int = 1
    """torch CPU threads."""


def _model_name(base: str, key: str) -> str:
    if key in ("", None):
        return base
    if key in ("mlp-direct", "pointnet-only", "lstm-seq2seq"):
        return key
    return f"{base}/{key}"


def run_table(cfg: TableConfig, ds=None, *, synthesis_rows: Callable[..., dict[str, dict]] | None = None) -> dict:
    """Train, evaluate and write every selected row; ``synthesis_rows(val) -> {label: metrics}`` adds the
    synthesis methods' reference rows (``agents.references.synthesis_rows``, passed in by ``ocon table``:
    ``agents`` sits above ``ocon_net``) after the nearest-neighbour row."""
    from . import checkpoint, evaluate
    from .config import get_config
    from .train import TrainConfig, load_dataset, random_subset, train

    ds = ds if ds is not None else load_dataset()
    val = ds.split("val")
    if cfg.val_subset:
        val = random_subset(val, cfg.val_subset)
    train_split = ds.split("train")
    base_overrides = json.loads(cfg.baseline_overrides) if cfg.baseline_overrides else {}
    wanted = {k.strip() for k in cfg.rows.split(",") if k.strip()}
    out = Path(cfg.out)
    rows: dict[str, dict] = {}
    t_all = time.perf_counter()
    for label, key in TABLE_ROWS:
        rkey = key or "full"
        if wanted and rkey not in wanted:
            continue
        name = _model_name(cfg.base, key)
        overrides = dict(base_overrides.get(key, {}))
        if cfg.baselines_like_base and key in ("mlp-direct", "pointnet-only", "lstm-seq2seq"):
            b = get_config(cfg.base)
            shared = ("standardize", "init_a_bias", "enc_dropout", "dec_dropout", "sc_dropout")
            overrides = {**{f: getattr(b, f) for f in shared}, **overrides}
        per_seed = []
        for seed in range(cfg.seeds):
            run_dir = out / f"{rkey}-s{seed}"
            tc = TrainConfig(
                model=name,
                overrides=json.dumps(overrides) if overrides else "",
                epochs=cfg.epochs,
                seed=seed,
                train_subset=cfg.subset,
                val_subset=cfg.val_subset,
                out=str(run_dir),
                resume=True,
                progress=False,
                threads=cfg.threads,
                warmup_epochs=min(1.0, 0.1 * cfg.epochs),
            )
            t0 = time.perf_counter()
            train(tc, ds)
            model, _ = checkpoint.load_model(run_dir / "last.pt")
            m = evaluate.evaluate_model(model, val)
            m["train_s"] = time.perf_counter() - t0
            per_seed.append(m)
        agg = {"name": name, "params_m": model.num_params() / 1e6}
        for k in per_seed[0]:
            vals = np.array([r[k] for r in per_seed], dtype=float)
            agg[k] = float(vals.mean())
            if len(vals) > 1:
                agg[k + "_std"] = float(vals.std(ddof=1))
        rows[f"{label} [{name}, {agg['params_m']:.2f} M]"] = agg
        if key in evaluate.PAPER_TABLE_I or key == "":
            pkey = "oconnet-paper" if key == "" else key
            rows[f"  {label}: reported in the paper"] = evaluate.paper_row(pkey)
        print(f"{label}: Param-MAE {agg['param_mae']:.4f}", file=sys.stderr, flush=True)
    # the reference rows of DESIGN.md section 4, measured in this run on the same validation samples
    rows["ref: all-zero trajectory"] = evaluate.zero_trajectory(train_split, val)
    rows["ref: mean trajectory"] = evaluate.mean_trajectory(train_split, val)
    rows["ref: median parameters"] = evaluate.median_parameters(train_split, val)
    rows["ref: nearest neighbour"] = evaluate.nearest_neighbour(train_split, val)
    if synthesis_rows is not None:
        rows.update(synthesis_rows(val))
    mlp, _ = evaluate.reference_mlp(ds)
    rows[f"ref: standardized MLP 21-512x3-3 ({mlp.num_params() / 1e6:.2f} M)"] = evaluate.evaluate_model(mlp, val)
    budget = (
        f"budget: {cfg.epochs} epochs on {cfg.subset or len(train_split)} training samples, {cfg.seeds} seed(s), "
        f"base {cfg.base}, baseline overrides {cfg.baseline_overrides}, baselines like base: {cfg.baselines_like_base}, "
        f"val split ({len(val)} samples); "
        f"{time.perf_counter() - t_all:.0f} s in all"
    )
    text = evaluate.format_table(rows, f"Table I (short budget, NOT the paper's 100 epochs): {budget}")
    out.mkdir(parents=True, exist_ok=True)
    (out / "table.md").write_text(text + "\n")
    (out / "table.json").write_text(json.dumps({"config": asdict(cfg), "budget": budget, "rows": rows}, indent=1))
    print(text)
    return {"rows": rows, "budget": budget}


def main(argv=None) -> int:
    """``python -m ocon_net.table``: the table without the synthesis methods' rows (``ocon table`` adds
    them: ``agents`` sits above ``ocon_net``)."""
    import argparse

    from ocon_env.config_args import add_dataclass, build

    parser = argparse.ArgumentParser(prog="python -m ocon_net.table", description=__doc__.splitlines()[0])
    add_dataclass(parser, TableConfig)
    run_table(build(TableConfig, parser.parse_args(argv)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
