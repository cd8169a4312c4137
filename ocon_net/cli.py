"""``ocon train``, ``ocon evaluate``, ``ocon table``: O-ConNet's sub-commands."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ocon_env.config_args import add_dataclass, build


def register(sub) -> None:
    from .table import TableConfig
    from .train_config import TrainConfig

    tr = sub.add_parser(
        "train",
        help="train O-ConNet, an ablation or a baseline (supervised, paper Sec. V-A)",
        description="Train O-ConNet (or any name of ocon_net.model_names()) with AdamW, warm-up + cosine, "
        "a checkpoint every epoch (OUT/last.pt, OUT/best.pt) and metrics.jsonl. "
        "The paper's run on a GPU: `ocon train --config paper --device cuda --out runs/paper`.",
    )
    add_dataclass(tr, TrainConfig)
    tr.set_defaults(handler=_train)

    ev = sub.add_parser(
        "evaluate",
        help="metrics of a checkpoint on val/test, with the reference rows and the paper's numbers",
        description="The five metrics of the paper's eqs. 15-19, Kin-Traj-MAE and waypoint fit on the val and "
        "test splits, beside the reference rows of DESIGN.md section 4 (all-zero and mean trajectory, median "
        "parameters, nearest neighbour, a standardized MLP trained by the same code) measured in the same run, "
        "and the paper's reported rows.",
    )
    ev.add_argument("--checkpoint", type=Path, default=None, help="checkpoint .pt (default: the shipped compact model)")
    ev.add_argument("--split", choices=("val", "test", "both"), default="both", help="split(s) (default: both)")
    ev.add_argument("--data", default="", help="dataset .npz (default: the cached default dataset)")
    ev.add_argument("--no-references", action="store_true", help="skip the reference rows")
    ev.add_argument(
        "--ref-cache",
        default="runs/reference-mlp",
        help="where the reference MLP is cached / trained (default: runs/reference-mlp)",
    )
    ev.add_argument(
        "--ref-minutes", type=float, default=4.0, help="wall cap on training the reference MLP (default: 4)"
    )
    ev.add_argument("--no-speed", action="store_true", help="skip the inference-speed measurement")
    ev.add_argument("--fig3", type=Path, default=None, help="also write the paper's Fig. 3 for test samples (PNG)")
    ev.add_argument("--json", type=Path, default=None, help="also write all numbers as JSON")
    ev.set_defaults(handler=_evaluate)

    tb = sub.add_parser(
        "table",
        help="Table I: short multi-seed runs of the full model, the ablations and the baselines",
        description="Train each Table-I row briefly for several seeds (state what was run!), evaluate on val, "
        "and print mean +- std beside the reference rows and the paper's reported numbers.",
    )
    add_dataclass(tb, TableConfig)
    tb.set_defaults(handler=_table)


def _train(ns: argparse.Namespace) -> int:
    from .train import TrainConfig, train

    res = train(build(TrainConfig, ns))
    print(json.dumps(res, indent=1))
    return 0


def _evaluate(ns: argparse.Namespace) -> int:
    from . import evaluate

    splits = ("val", "test") if ns.split == "both" else (ns.split,)
    result = evaluate.run(
        ns.checkpoint,
        splits,
        data=ns.data,
        references=not ns.no_references,
        ref_cache=ns.ref_cache,
        ref_minutes=ns.ref_minutes,
        speed=not ns.no_speed,
        synthesis_rows=synthesis_rows(),
    )
    print(evaluate.report(result))
    if ns.json:
        ns.json.parent.mkdir(parents=True, exist_ok=True)
        ns.json.write_text(json.dumps(result, indent=1))
    if ns.fig3:
        from . import checkpoint
        from .pretrained import load_pretrained
        from .train import load_dataset

        model = load_pretrained() if ns.checkpoint is None else checkpoint.load_model(ns.checkpoint)[0]
        test = load_dataset(ns.data).split("test")
        print(f"wrote {evaluate.plot_fig3(model, test, ns.fig3)}")
    return 0


def _table(ns: argparse.Namespace) -> int:
    from .table import TableConfig, run_table

    run_table(build(TableConfig, ns), synthesis_rows=synthesis_rows())
    return 0


def synthesis_rows():
    """``agents.references.synthesis_rows``, the synthesis methods' reference rows of ``ocon evaluate`` and
    ``ocon table``. The command line wires the layers: ``ocon_net``'s library modules never import ``agents``
    (it sits above them); without it the rows are one note."""
    try:
        from agents.references import synthesis_rows as rows
    except ImportError as exc:  # pragma: no cover - agents ships with ocon_net
        note = f"agents not importable: {exc}"
        return lambda ds: {"ref: agents synthesis": {"note": note}}
    return rows
