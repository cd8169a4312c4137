"""Checkpoint files: written atomically, loaded strictly, every failure a clear ``ValueError``."""

from __future__ import annotations

import hashlib
from pathlib import Path

import torch

from .config import OConNetConfig
from .model import BennettNet, from_config

FORMAT = "ocon_net-checkpoint-v1"


def save_atomic(obj: dict, path) -> Path:
    """torch.save to a temporary name in the same folder, then os.replace (a kill never leaves half a file)."""
    from ocon_env.files import write_atomic

    return write_atomic(path, lambda tmp: torch.save(obj, tmp))


def file_sha256(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def read(path, map_location="cpu") -> dict:
    """The raw checkpoint dict; a missing, truncated, foreign or corrupted file raises ValueError."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"no checkpoint file at {path}")
    with open(path, "rb") as fh:
        if fh.read(4) != b"PK\x03\x04":  # torch.save writes a zip archive
            raise ValueError(f"{path} is not a checkpoint file (not a torch archive; wrong file?)")
    try:
        ckpt = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as exc:  # torch raises RuntimeError / pickle / zip errors for damaged files
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise ValueError(f"{path} is not a readable checkpoint (truncated or corrupted?): {first}") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        raise ValueError(f"{path} is not an ocon_net checkpoint (format {FORMAT!r} expected)")
    for key in ("model", "model_config", "model_name"):
        if key not in ckpt:
            raise ValueError(f"{path} lacks {key!r}")
    return ckpt


def model_from_checkpoint(ckpt: dict, path="checkpoint") -> BennettNet:
    """Rebuild the model from its stored config and load the weights with strict=True."""
    try:
        cfg = OConNetConfig.from_dict(ckpt["model_config"])
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{path}: its model config does not match this version of ocon_net: {exc}") from None
    model = from_config(cfg)
    try:
        model.load_state_dict(ckpt["model"], strict=True)
    except RuntimeError as exc:
        first = str(exc).splitlines()[0]
        raise ValueError(f"{path}: weights do not match the model config ({first})") from None
    model.name = ckpt["model_name"]
    return model


def load_model(path, map_location="cpu") -> tuple[BennettNet, dict]:
    """(model in eval mode, checkpoint dict) from a training or pretrained checkpoint file."""
    ckpt = read(path, map_location)
    model = model_from_checkpoint(ckpt, path)
    model.eval()
    return model, ckpt
