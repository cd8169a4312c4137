"""Held-out evaluation: the paper's five metrics (eqs. 15-19) + Kin-Traj-MAE + waypoint fit, the
reference rows of DESIGN.md section 4 measured in the same run, the paper's reported Table I beside
them, the Fig. 3 plot and the batched inference speed.

The reference rows of the synthesis methods come from ``agents``, which sits above this package in the data
flow: the caller passes them in (``run(..., synthesis_rows=agents.references.synthesis_rows)``; the
``ocon evaluate`` command does), so nothing here imports ``agents``.

    ocon evaluate                                   # the shipped compact checkpoint, val and test
    ocon evaluate --checkpoint runs/compact/best.pt --split test --fig3 fig3.png
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from . import family

# Table I of the paper (validation split, mean over 10 runs, reported, not measured here):
# name -> (params M, Param-MAE, a12-MAE, alpha12-MAE, Traj-MAE, Vel-MAE)
PAPER_TABLE_I = {
    "oconnet-paper": (5.00, 0.276, 0.0063, 0.316, 0.145, 0.017),
    "maxpool-attnpool": (5.13, 0.260, 0.0065, 0.337, 0.149, 0.017),
    "maxpool": (4.97, 0.283, 0.0067, 0.339, 0.175, 0.018),
    "maxpool-avgpool": (5.10, 0.286, 0.0065, 0.336, 0.154, 0.018),
    "no-residual": (4.97, 0.391, 0.0088, 0.502, 0.199, 0.021),
    "no-aux": (5.00, 0.301, 0.0056, 0.345, 0.160, 0.018),
    "no-vel-loss": (5.00, 0.342, 0.0165, 0.399, 0.185, 1.859),
    "no-periodic": (5.00, 0.425, 0.0340, 0.781, 0.287, 0.031),
    "no-sincos": (5.00, 0.422, 0.0150, 0.539, 0.199, 0.023),
    "local-attn-bias": (5.14, 0.520, 0.0139, 0.650, 1.705, 0.183),
    "mlp-direct": (0.11, 0.331, 0.0141, 0.550, None, None),
    "pointnet-only": (0.48, 0.554, 0.0161, 0.719, None, None),
    "lstm-seq2seq": (3.25, 0.790, 0.0234, 0.875, 1.230, 0.181),
}

COLUMNS = ("param_mae", "a12_mae", "alpha12_mae", "traj_mae", "vel_mae", "kin_traj_mae", "waypoint_fit_median")
HEADERS = ("Param-MAE", "a12-MAE", "alpha12-MAE", "Traj-MAE", "Vel-MAE", "Kin-Traj-MAE", "fit (median)")


def paper_row(key: str) -> dict:
    p = PAPER_TABLE_I[key]
    return {
        "params_m": p[0],
        "param_mae": p[1],
        "a12_mae": p[2],
        "alpha12_mae": p[3],
        "traj_mae": p[4],
        "vel_mae": p[5],
    }


# --- reference rows (DESIGN.md section 4) -----------------------------------------------------------
def zero_trajectory(train, ds) -> dict:
    """All-zero trajectory (Traj-MAE only)."""
    from ocon_env.metrics import traj_mae

    return {"traj_mae": traj_mae(np.zeros_like(ds.trajectory), ds.trajectory)}


def mean_trajectory(train, ds) -> dict:
    """The training split's mean trajectory for every problem (Traj-MAE, Vel-MAE)."""
    from ocon_env.metrics import traj_mae

    return {
        "traj_mae": traj_mae(np.broadcast_to(train.trajectory.mean(0), ds.trajectory.shape), ds.trajectory),
        "vel_mae": traj_mae(np.broadcast_to(train.velocity.mean(0), ds.velocity.shape), ds.velocity),
    }


def median_parameters(train, ds) -> dict:
    """The training split's median a12n and alpha12 for every problem."""
    from ocon_env.metrics import summary

    n = len(ds)
    pred = {"a12n": np.full(n, np.median(train.a12n)), "alpha12": np.full(n, np.median(train.alpha12))}
    return summary(pred, ds)


def nearest_neighbour(train, ds) -> dict:
    """Parameters and trajectory of the nearest training sample in the flattened 21-d features (cKDTree)."""
    from scipy.spatial import cKDTree

    from ocon_env.metrics import summary

    tree = cKDTree(train.features.reshape(len(train), -1))
    _, idx = tree.query(ds.features.reshape(len(ds), -1), k=1, workers=1)
    pred = {
        "a12n": train.a12n[idx],
        "alpha12": train.alpha12[idx],
        "trajectory": train.trajectory[idx],
        "velocity": train.velocity[idx],
    }
    return summary(pred, ds)


def reference_mlp(
    ds, *, cache: str | Path = "runs/reference-mlp", minutes: float = 4.0, epochs: int = 40, lr: float = 1e-3
) -> tuple:
    """The plain standardized MLP 21 -> 512 x 3 -> (a12, sin, cos), MSE loss: the shipped one, or the one in
    ``cache``/best.pt, if it was trained by this code on the same data (``checkpoint.check_data``: on data
    regenerated on another CPU too), else trained now (``epochs`` at peak ``lr``, batch 256, stopping early
    at ``minutes``; about 2 min on an idle core)."""
    from . import checkpoint as C
    from .pretrained import PRETRAINED_DIR, load_pretrained
    from .train import TrainConfig, train

    if (PRETRAINED_DIR / "mlp-reference.pt").is_file():  # the shipped reference (its card says how it was trained)
        model = load_pretrained("mlp-reference")
        if _same_data(model.data_record, ds, "the shipped reference MLP"):
            return model, {
                "trained": "shipped ocon_net/pretrained/mlp-reference.pt",
                **(model.card.get("train_config") or {}),
                "epoch": model.card.get("epoch"),
            }
    path = Path(cache) / "best.pt"
    if path.is_file():
        model, ckpt = C.load_model(path)
        if _same_data(C.data_record(ckpt), ds, f"the reference MLP in {path}"):
            return model, {"trained": "cached", **ckpt["train_config"], "epoch": ckpt["epoch"]}
    cfg = TrainConfig(model="mlp-reference", epochs=epochs, lr=lr, out=str(cache), max_minutes=minutes, progress=False)
    t0 = time.perf_counter()
    train(cfg, ds)
    model, ckpt = C.load_model(path)
    return model, {"trained": f"now, {time.perf_counter() - t0:.0f} s", **dataclasses.asdict(cfg)}


def _same_data(record: dict, ds, source: str) -> bool:
    """``checkpoint.check_data`` as a yes / no (a candidate that is not, is passed over); its one line on
    data regenerated on another CPU is printed."""
    from . import checkpoint as C

    try:
        note = C.check_data(record, ds, source)
    except ValueError:
        return False
    if note:
        print(f"{source}: {note}", file=sys.stderr)
    return True


def evaluate_model(model, ds, batch_size: int = 1024) -> dict:
    """Every metric of ``model`` on a dataset split (another family's model: ``ocon_net.family.summary``)."""
    pred = model.predict(ds.features, batch_size=batch_size)
    if model.cfg.mechanism != "bennett":
        return family.summary(pred, ds, model.cfg.mechanism)
    from ocon_env.metrics import summary

    return summary(pred, ds)


def throughput(model, features, *, batch_size: int = 1024, repeats: int = 3) -> float:
    """Problems per second of batched ``predict`` (best of ``repeats`` after one warm-up)."""
    model.predict(features[:batch_size], batch_size=batch_size)
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        model.predict(features, batch_size=batch_size)
        best = min(best, time.perf_counter() - t0)
    return len(features) / best


def run(
    checkpoint=None,
    splits=("val", "test"),
    *,
    data: str = "",
    references: bool = True,
    ref_cache: str = "runs/reference-mlp",
    ref_minutes: float = 4.0,
    speed: bool = True,
    synthesis_rows: Callable[..., dict[str, dict]] | None = None,
) -> dict:
    """Every row of the evaluation table, per split; ``checkpoint`` None: the shipped pretrained model.

    ``synthesis_rows(split) -> {label: metrics}`` adds reference rows from the synthesis methods (with
    ``references``; ``agents.references.synthesis_rows``, passed in by ``ocon evaluate``), placed after the
    nearest-neighbour row.
    """
    import torch

    from . import checkpoint as C
    from .pretrained import load_pretrained
    from .train import load_dataset

    torch.set_num_threads(1)
    ds = load_dataset(data)
    if checkpoint is None:
        model = load_pretrained()
        label = "oconnet-compact (shipped checkpoint)"
        record = model.data_record
    else:
        model, ckpt = C.load_model(checkpoint)
        label = f"{ckpt['model_name']} ({checkpoint}, epoch {ckpt.get('epoch')})"
        record = C.data_record(ckpt)
    if model.cfg.mechanism != "bennett":  # this table's references and paper rows are Bennett's
        raise ValueError(
            f"the checkpoint is a {model.cfg.mechanism} model: benchmarks/family_transfer.py evaluates another family"
        )
    note = C.check_data(record, ds, "the checkpoint")  # another dataset: ValueError, one line
    train = ds.split("train")
    result = {
        "model": label,
        "num_params": model.num_params(),
        "data_hash": ds.content_hash,
        "data_config_hash": ds.config_hash,
        "splits": {},
    }
    if note:  # data regenerated on another CPU: one line of the report
        result["data_note"] = note
    ref_model = ref_info = None
    if references:
        ref_model, ref_info = reference_mlp(ds, cache=ref_cache, minutes=ref_minutes)
        result["reference_mlp"] = {k: v for k, v in ref_info.items() if k in ("trained", "epochs", "epoch", "lr")}
    for split in splits:
        part = ds.split(split)
        rows = {label: evaluate_model(model, part)}
        if references:
            rows["ref: all-zero trajectory"] = zero_trajectory(train, part)
            rows["ref: mean trajectory"] = mean_trajectory(train, part)
            rows["ref: median parameters"] = median_parameters(train, part)
            rows["ref: nearest neighbour (cKDTree, 21-d features)"] = nearest_neighbour(train, part)
            if synthesis_rows is not None:
                rows.update(synthesis_rows(part))
            rows[f"ref: standardized MLP 21-512x3-3 ({ref_model.num_params() / 1e6:.2f} M)"] = evaluate_model(
                ref_model, part
            )
        rows["paper O-ConNet (reported in the paper, val)"] = paper_row("oconnet-paper")
        rows["paper MLP-Direct (reported in the paper, val)"] = paper_row("mlp-direct")
        result["splits"][split] = rows
    if speed:
        result["problems_per_s"] = throughput(model, ds.split("test").features)
        result["speed_note"] = "batched predict, batch 1024, 1 torch thread, best of 3 over the 4,251 test problems"
    return result


def format_table(rows: dict, title: str = "") -> str:
    """A markdown table of metric rows (missing metrics: '-')."""
    width = max([len("method"), *(len(k) for k in rows)])
    lines = [title] if title else []
    lines.append(f"| {'method':<{width}} | " + " | ".join(f"{h:>{max(len(h), 8)}}" for h in HEADERS) + " |")
    lines.append(f"|{'-' * (width + 2)}|" + "|".join("-" * (max(len(h), 8) + 2) for h in HEADERS) + "|")
    for name, r in rows.items():
        cells = []
        for c, h in zip(COLUMNS, HEADERS, strict=True):
            v = r.get(c)
            cells.append(f"{_fmt(v, r.get(c + '_std')):>{max(len(h), 8)}}")
        lines.append(f"| {name:<{width}} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _fmt(v, std=None) -> str:
    if v is None:
        return "-"
    text = f"{v:.3g}" if abs(v) < 1e-3 and v != 0 else f"{v:.4f}"
    if std is not None:
        text += f" ± {std:.2g}"
    return text


def report(result: dict) -> str:
    out = [
        f"model: {result['model']}  ({result['num_params'] / 1e6:.3f} M parameters), data {result['data_hash'][:12]}"
        + (f" (config {result['data_config_hash'][:12]})" if "data_config_hash" in result else "")
    ]
    if "data_note" in result:
        out.append(f"note: {result['data_note']}")
    if "reference_mlp" in result:
        out.append(f"reference MLP: {json.dumps(result['reference_mlp'])}")
    for split, rows in result["splits"].items():
        out.append("")
        out.append(
            format_table(
                rows,
                f"split: {split} ({'held out, never used for model selection' if split == 'test' else 'model selection'})",
            )
        )
    if "problems_per_s" in result:
        out.append(f"\ninference: {result['problems_per_s']:,.0f} problems/s ({result['speed_note']})")
    return "\n".join(out)


# --- Fig. 3 ---------------------------------------------------------------------------------------------
def plot_fig3(model, ds, out, indices=None, n: int = 3, seed: int = 0) -> Path:
    """The paper's Fig. 3: per sample, 3D and XY/XZ/YZ views of GT (blue solid), Pred (red dashed),
    Kin = FK of the predicted parameters (green dotted) and the input waypoints (orange stars)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ocon_env.metrics import kin_trajectory

    out = Path(out)
    if out.suffix.lower() != ".png":
        raise ValueError(f"the figure is written as PNG, got {out}")
    if indices is None:
        indices = np.random.default_rng(seed).choice(len(ds), size=min(n, len(ds)), replace=False)
    indices = np.asarray(indices)
    pred = model.predict(ds.features[indices])
    kin, _ = kin_trajectory(pred["a12n"], pred["alpha12"], ds.c99)
    fig = plt.figure(figsize=(16, 3.8 * len(indices)))
    views = ((0, 1, "XY"), (0, 2, "XZ"), (1, 2, "YZ"))
    for r, i in enumerate(indices):
        curves = [(ds.trajectory[i], "tab:blue", "-", "GT")]
        if pred["trajectory"] is not None:
            curves.append((pred["trajectory"][r], "tab:red", "--", "Pred"))
        curves.append((kin[r], "tab:green", ":", "Kin"))
        stars = ds.features[i, :, :3]
        ax = fig.add_subplot(len(indices), 4, 4 * r + 1, projection="3d")
        for c, color, ls, lab in curves:
            cc = np.vstack([c, c[:1]])
            ax.plot(*cc.T, color=color, ls=ls, lw=1.8, label=lab)
        ax.scatter(*stars.T, marker="*", s=120, color="tab:orange", depthshade=False, label="input")
        ax.set_title(
            f"test #{i}: a12n {ds.a12n[i]:.4f} -> {pred['a12n'][r]:.4f}, "
            f"alpha12 {np.degrees(ds.alpha12[i]):.1f} -> {np.degrees(pred['alpha12'][r]):.1f} deg",
            fontsize=8,
        )
        ax.tick_params(labelsize=6)
        if r == 0:
            ax.legend(fontsize=7, loc="upper left")
        for k, (a, b, name) in enumerate(views):
            ax2 = fig.add_subplot(len(indices), 4, 4 * r + 2 + k)
            for c, color, ls, _ in curves:
                cc = np.vstack([c, c[:1]])
                ax2.plot(cc[:, a], cc[:, b], color=color, ls=ls, lw=1.8)
            ax2.scatter(stars[:, a], stars[:, b], marker="*", s=120, color="tab:orange", zorder=5)
            ax2.set_title(name, fontsize=9)
            ax2.set_aspect("equal", adjustable="datalim")
            ax2.tick_params(labelsize=6)
    fig.suptitle("GT (blue), Pred (red dashed), Kin = FK of predicted parameters (green dotted), inputs (stars)")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out
