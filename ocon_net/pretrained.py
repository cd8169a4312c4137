"""Shipped checkpoints: ``ocon_net/pretrained/<name>.pt`` + ``<name>.json`` (config, data hash, c99,
metrics, the file's sha256). No download: a missing, corrupted or mismatched file is a clear ValueError.
"""

from __future__ import annotations

import json
from pathlib import Path

import torch

from . import checkpoint as C

PRETRAINED_DIR = Path(__file__).resolve().parent / "pretrained"
KEEP = (
    "format",
    "model_name",
    "model_config",
    "model",
    "epoch",
    "step",
    "c99",
    "data_hash",
    "data_identity",
    "standardization",
)


def available() -> list[str]:
    return sorted(p.stem for p in PRETRAINED_DIR.glob("*.pt"))


def load_pretrained(name: str = "oconnet-compact", *, directory=None, map_location="cpu"):
    """The shipped model ``name`` in eval mode, loaded strictly after a sha256 check against its JSON.

    The returned model carries ``.name``, ``.c99``, ``.data_hash``, ``.card`` (the JSON) and ``.data_record``
    (``checkpoint.data_record``: what :func:`ocon_net.checkpoint.check_data` compares with a dataset; the
    card's train config says which dataset a checkpoint without ``data_identity`` was trained on).
    """
    directory = Path(directory) if directory is not None else PRETRAINED_DIR
    pt, card_path = directory / f"{name}.pt", directory / f"{name}.json"
    if not pt.is_file():
        have = ", ".join(sorted(p.stem for p in directory.glob("*.pt"))) or "none"
        raise ValueError(f"no pretrained checkpoint {name!r} in {directory} (available: {have})")
    if not card_path.is_file():
        raise ValueError(f"{pt} has no model card {card_path.name}: cannot verify it")
    try:
        card = json.loads(card_path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{card_path} is not valid JSON: {exc}") from None
    digest = C.file_sha256(pt)
    if digest != card.get("sha256"):
        raise ValueError(
            f"{pt} failed its sha256 check (file {digest[:12]}, card {str(card.get('sha256'))[:12]}): corrupted or replaced"
        )
    ckpt = C.read(pt, map_location=map_location)
    if (
        _plain(ckpt["model_config"]) != card.get("model_config")
        or ckpt.get("data_hash") != card.get("data_hash")
        or (ckpt.get("data_identity") or {}).get("config_hash") != card.get("data_config_hash")
    ):
        raise ValueError(f"{pt} does not match its card {card_path.name} (config or data hash differ)")
    model = C.model_from_checkpoint(ckpt, pt)
    model.eval()
    model.c99, model.data_hash, model.card = ckpt["c99"], ckpt["data_hash"], card
    model.data_record = C.data_record(ckpt, ckpt.get("train_config", card.get("train_config")))
    return model


def load(name: str = "oconnet-compact", **kwargs):
    """:func:`load_pretrained` by its short name: ``load("oconnet-goldberg5r")``."""
    return load_pretrained(name, **kwargs)


def _plain(obj):
    """As JSON would store it (tuples -> lists)."""
    return json.loads(json.dumps(obj))


def export(checkpoint, name: str, *, metrics: dict | None = None, directory=None, half: bool = False) -> Path:
    """Write a training checkpoint's model (no optimizer state) + its card into the pretrained folder."""
    directory = Path(directory) if directory is not None else PRETRAINED_DIR
    ckpt = C.read(checkpoint)
    slim = {k: ckpt[k] for k in KEEP if k in ckpt}
    if half:
        slim["model"] = {k: v.half() if v.is_floating_point() else v for k, v in slim["model"].items()}
    pt = C.save_atomic(slim, directory / f"{name}.pt")
    model = C.model_from_checkpoint(ckpt, checkpoint)
    card = {
        "name": name,
        "model_name": ckpt["model_name"],
        "num_params": model.num_params(),
        "epoch": ckpt.get("epoch"),
        "train_config": ckpt.get("train_config"),
        "c99": ckpt["c99"],
        "data_hash": ckpt["data_hash"],
        **({"data_config_hash": ckpt["data_identity"]["config_hash"]} if ckpt.get("data_identity") else {}),
        "model_config": ckpt["model_config"],
        "standardization": ckpt.get("standardization"),
        "metrics": metrics or {"val": ckpt.get("val")},
        "sha256": C.file_sha256(pt),
        "torch": torch.__version__,
    }
    (directory / f"{name}.json").write_text(json.dumps(card, indent=1))
    return pt


def update_card(name: str, *, directory=None, **fields) -> Path:
    """Add or replace fields (e.g. measured metrics) of a shipped model card; the .pt is not touched."""
    directory = Path(directory) if directory is not None else PRETRAINED_DIR
    path = directory / f"{name}.json"
    card = json.loads(path.read_text())
    card.update(_plain(fields))
    path.write_text(json.dumps(card, indent=1))
    return path
