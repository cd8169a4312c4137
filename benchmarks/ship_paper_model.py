"""Ship the paper-configuration O-ConNet (issue 24): fp16 against fp32, the card, the table, Fig. 3.

    python -m benchmarks.ship_paper_model --run runs/paper-e3 \
        --equal-epochs runs/compact-e3 runs/compact-raw-e3 [--out ocon_net/pretrained]

1. Exports the run's best checkpoint twice (float32 and float16 weights, no optimizer state) and
   evaluates both on the val and test splits; float16 ships when no metric moves by more than
   ``FP16_BAND`` of its float32 value (the band is written beside the constant).
2. Writes ``oconnet-paper.pt`` + its card (``ocon_net.load_pretrained("oconnet-paper")``), the full
   evaluation table with the reference rows of DESIGN.md section 4 measured in the same run, the
   equal-epoch runs (same recipe, same epochs) beside it, and the paper's Fig. 3 for test samples.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

FP16_BAND = 0.01  # relative: the table prints 3-4 significant digits and a second training seed moves
# these metrics by 10-20 % (Table I's seed spread at the compact scale), so 1 % is well inside the
# float32 model's own band while a real loss of precision (float16 over- or underflow) moves them more


def _metrics(model, ds) -> dict:
    from ocon_net.evaluate import evaluate_model

    return {split: evaluate_model(model, ds.split(split)) for split in ("val", "test")}


def _worst_change(a: dict, b: dict) -> float:
    worst = 0.0
    for split in a:
        for key, va in a[split].items():
            vb = b[split].get(key)
            if isinstance(va, float) and isinstance(vb, float) and va != 0.0:
                worst = max(worst, abs(vb - va) / abs(va))
    return worst


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--run", type=Path, required=True, help="the paper-configuration run folder (best.pt)")
    p.add_argument("--equal-epochs", type=Path, nargs="*", default=[], help="run folders trained the same epochs")
    p.add_argument("--out", type=Path, default=Path("ocon_net/pretrained"), help="the pretrained folder")
    p.add_argument("--name", default="oconnet-paper")
    p.add_argument("--ref-cache", default="runs/reference-mlp")
    a = p.parse_args(argv)

    import torch

    from ocon_net import checkpoint as C
    from ocon_net import evaluate as E
    from ocon_net.pretrained import export, load_pretrained
    from ocon_net.train import load_dataset

    torch.set_num_threads(1)
    ds = load_dataset("")
    best = a.run / "best.pt"
    with tempfile.TemporaryDirectory() as tmp:
        measured = {}
        for half in (False, True):
            pt = export(best, f"{a.name}-{'fp16' if half else 'fp32'}", directory=tmp, half=half)
            model, _ = C.load_model(pt)
            measured[half] = (_metrics(model, ds), pt.stat().st_size)
    change = _worst_change(measured[False][0], measured[True][0])
    half = change <= FP16_BAND
    ckpt = C.read(best)
    history = [json.loads(line) for line in (a.run / "metrics.jsonl").read_text().splitlines() if line.strip()]
    metrics = {
        **measured[half][0],
        "precision": "float16" if half else "float32",
        "fp16_worst_relative_change": change,
        "bytes": {"float32": measured[False][1], "float16": measured[True][1]},
        "budget": {
            "epochs": ckpt.get("train_config", {}).get("epochs"),
            "epoch_s": [h.get("epoch_s") for h in history],
            "machine": "2-core AMD EPYC (shared), 1 torch thread, no GPU",
        },
    }
    export(best, a.name, metrics=metrics, directory=a.out, half=half)
    model = load_pretrained(a.name, directory=a.out)
    result = E.run(a.out / f"{a.name}.pt", references=True, ref_cache=a.ref_cache)
    for run in a.equal_epochs:
        other, ck = C.load_model(run / "best.pt")
        overrides = (ck.get("train_config") or {}).get("overrides") or ""
        inputs = "raw inputs as the paper" if '"standardize": false' in overrides else "standardized inputs"
        label = f"{ck['model_name']}, {inputs}, same recipe (epoch {ck.get('epoch')}, {run.name})"
        for split in result["splits"]:
            rows = result["splits"][split]
            rows[label] = E.evaluate_model(other, ds.split(split))
    compact = load_pretrained("oconnet-compact")
    for split in result["splits"]:
        result["splits"][split]["oconnet-compact (shipped, 30 epochs at peak 1e-3)"] = E.evaluate_model(
            compact, ds.split(split)
        )
    text = E.report(result)
    text += (
        f"\n\nfloat16 weights: worst relative change of any metric {change:.2e} (band {FP16_BAND}); "
        f"{measured[True][1]:,} bytes against {measured[False][1]:,}; shipped: {'float16' if half else 'float32'}\n"
    )
    (a.out / f"evaluate_{a.name}.txt").write_text(text + "\n")
    (a.out / f"evaluate_{a.name}.json").write_text(json.dumps(result, indent=1, default=float))
    E.plot_fig3(model, ds.split("test"), a.out / f"fig3_{a.name}.png")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
