"""O-ConNet transferred to Goldberg 5R and Bricard 6R (issues 20 and 21 item 5, the seed paper's future-work
question): one table with every family side by side.

    python -m benchmarks.family_transfer                   # rebuild the table from the shipped checkpoints
    python -m benchmarks.family_transfer --ship goldberg5r runs/oconnet-goldberg5r runs/mlp-reference-goldberg5r
    python -m benchmarks.family_transfer --ship bricard-line runs/oconnet-bricard-line runs/mlp-reference-bricard-line

Rows, each on its family's held-out test split, measured in this run with the same metrics: the O-ConNet
at oconnet-compact's config (the head sized by the family's shape space, nothing else changed), the plain
standardized MLP reference (``mlp-reference``), the nearest training sample in the 21-d features and the
training median. Bennett's rows come from the shipped oconnet-compact and mlp-reference on Bennett's
dataset; every other family's from its shipped ``oconnet-<family>`` and ``mlp-reference-<family>`` on
``ocon_env.family_data.default(family)`` (Goldberg 5R, both Bricard kinds). ``--ship FAMILY`` first exports
the two runs' best checkpoints (float32: 0.15 M and 0.54 M parameters) with their cards into
``ocon_net/pretrained``. A family model predicts its shape in target coordinates
(``ocon_net.family.to_targets``: Bricard's signed offsets moved into the sigmoid's range), which
``ocon_net.family.summary`` reads as such.

Metrics (``ocon_env.metrics.summary`` for Bennett, ``ocon_net.family.summary`` for another family):
per-entry MAE (lengths in normalized units, angles the periodic error in degrees, as the paper reports
alpha12), Param-MAE (the mean of the entries' MAE, angles in radians: Bennett's eq. 17), Traj-MAE /
Vel-MAE of the decoded curves, Kin-Traj-MAE of the predicted shape's protocol curve, the median waypoint
fit and the feasible fraction. Param-MAE mixes units differently per family, so the table also gives each
row's Param-MAE and fit as a fraction of its family's median row: the skill the method adds.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

RESULTS = Path("benchmarks/results/family-transfer")
GOLDBERG = "goldberg5r"
FAMILIES = (GOLDBERG, "bricard-line", "bricard-plane")
"""The families beside Bennett, in the table's order."""
NAMES = {
    "bennett": ("oconnet-compact", "mlp-reference"),
    **{f: (f"oconnet-{f}", f"mlp-reference-{f}") for f in FAMILIES},
}


def bennett_rows() -> dict:
    """Bennett's rows on its test split: shipped models, nearest neighbour, training median."""
    import numpy as np

    from ocon_net import evaluate as E
    from ocon_net.pretrained import load_pretrained
    from ocon_net.train import load_dataset

    ds = load_dataset("")
    train, test = ds.split("train"), ds.split("test")
    rows = {}
    for name in NAMES["bennett"]:
        model = load_pretrained(name)
        rows[name] = {"num_params": model.num_params(), **E.evaluate_model(model, test)}
    rows["nearest neighbour (21-d features)"] = E.nearest_neighbour(train, test)
    rows["training median"] = E.median_parameters(train, test)
    for r in rows.values():
        r["per_entry_mae"] = {"a12n": r["a12_mae"], "alpha12 (deg)": float(np.degrees(r["alpha12_mae"]))}
    return {"rows": rows, "n_test": len(test), "n_train": len(train), "data_hash": ds.content_hash}


def family_rows(mechanism: str = GOLDBERG, directory: Path | None = None) -> dict:
    """Another family's rows on its test split: shipped models (in ``directory``, default the package's),
    nearest neighbour, training median."""
    from ocon_env.mechanisms import get
    from ocon_net import family
    from ocon_net.pretrained import load_pretrained

    ds = family.load_dataset(mechanism)
    train, test = ds.split("train"), ds.split("test")
    rows = {}
    for name in NAMES[mechanism]:
        model = load_pretrained(name, directory=directory)
        note = _check(model, ds, name)
        rows[name] = {"num_params": model.num_params(), **family.summary(model.predict(test.features), test, mechanism)}
        if note:
            rows[name]["data_note"] = note
    rows["nearest neighbour (21-d features)"] = family.nearest_neighbour(train, test, mechanism)
    rows["training median"] = family.median_shape(train, test, mechanism)
    space = get(mechanism).shape_space
    for r in rows.values():
        r["per_entry_mae"] = {
            (f"{n} (deg)" if a else n): r[f"{n}_mae_deg" if a else f"{n}_mae"]
            for n, a in zip(space.names, space.is_angle, strict=True)
        }
    return {
        "rows": rows,
        "n_test": len(test),
        "n_train": len(train),
        "data_hash": ds.content_hash,
        "data_config_hash": ds.config_hash,
        "gates": ds.meta.get("gates"),
    }


def _check(model, ds, name: str) -> str | None:
    from ocon_net import checkpoint as C

    return C.check_data(model.data_record, ds, f"the shipped {name}")  # other data: ValueError


def ship(mechanism: str, run: Path, mlp_run: Path, directory: Path) -> None:
    """Export a family's two runs' best checkpoints with their cards (validation metrics; test added below)."""
    from ocon_net.pretrained import export

    for folder, name in ((run, NAMES[mechanism][0]), (mlp_run, NAMES[mechanism][1])):
        pt = export(folder / "best.pt", name, directory=directory)
        print(f"wrote {pt} ({pt.stat().st_size / 1e6:.2f} MB)")


def relative(block: dict) -> None:
    """Each row's Param-MAE and fit as a fraction of its family's median row (the skill over knowing nothing)."""
    med = block["rows"]["training median"]
    for r in block["rows"].values():
        r["param_mae_vs_median"] = r["param_mae"] / med["param_mae"]
        r["fit_vs_median"] = r["waypoint_fit_median"] / med["waypoint_fit_median"]


def _cell(v, digits: int = 4) -> str:
    if v is None:
        return "-"
    return f"{v:.3g}" if 0 < abs(v) < 1e-3 else f"{v:.{digits}f}"


def markdown(result: dict) -> str:
    head = (
        "| family | method | params | Param-MAE | Param-MAE / median's | per-parameter MAE | Traj-MAE | Vel-MAE "
        "| Kin-Traj-MAE | fit (median) | fit / median's | feasible |"
    )
    lines = [head, "|" + "|".join(["---"] * 12) + "|"]
    for fam, block in result["families"].items():
        for name, r in block["rows"].items():
            per = ", ".join(f"{k} {_cell(v, 3)}" for k, v in r["per_entry_mae"].items())
            params = f"{r['num_params'] / 1e6:.2f} M" if "num_params" in r else "-"
            lines.append(
                f"| {fam} | {name} | {params} | {_cell(r['param_mae'])} | {_cell(r['param_mae_vs_median'], 3)} | {per} "
                f"| {_cell(r.get('traj_mae'))} | {_cell(r.get('vel_mae'))} | {_cell(r.get('kin_traj_mae'))} "
                f"| {_cell(r['waypoint_fit_median'])} | {_cell(r['fit_vs_median'], 3)} | {_cell(r.get('feasible_fraction'), 3)} |"
            )
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--ship", nargs=3, metavar=("FAMILY", "OCONNET_RUN", "MLP_RUN"), help="export a family's two runs first"
    )
    p.add_argument("--pretrained", type=Path, default=Path("ocon_net/pretrained"))
    p.add_argument("--out", type=Path, default=RESULTS)
    p.add_argument("--notes", type=Path, default=None, help="a markdown file of notes appended under the table")
    a = p.parse_args(argv)

    import torch

    torch.set_num_threads(1)
    if a.ship:
        if a.ship[0] not in FAMILIES:
            p.error(f"--ship FAMILY must be one of {', '.join(FAMILIES)}, got {a.ship[0]!r}")
        ship(a.ship[0], Path(a.ship[1]), Path(a.ship[2]), a.pretrained)
    shipped = [f for f in FAMILIES if all((a.pretrained / f"{n}.pt").is_file() for n in NAMES[f])]
    result = {"families": {"bennett": bennett_rows(), **{f: family_rows(f, a.pretrained) for f in shipped}}}
    for block in result["families"].values():
        relative(block)
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "table.json").write_text(json.dumps(result, indent=1))
    text = (
        "# O-ConNet transfer: Bennett, Goldberg 5R and Bricard 6R (line, plane), test splits\n\n"
        + markdown(result)
        + "\n"
    )
    if a.notes:
        text += "\n" + a.notes.read_text()
    (a.out / "table.md").write_text(text)
    if a.ship:
        from ocon_net.pretrained import update_card

        for name in NAMES[a.ship[0]]:
            card = json.loads((a.pretrained / f"{name}.json").read_text())
            metrics = {**card["metrics"], "test": result["families"][a.ship[0]]["rows"][name]}
            update_card(name, directory=a.pretrained, metrics=metrics, table=str(a.out / "table.md"))
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
