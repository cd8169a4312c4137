"""Checkpoint files: written atomically, loaded strictly, every failure a clear ``ValueError``; and the
rule that decides whether a checkpoint's training data is the data at hand (:func:`check_data`).
"""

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


# --- the data a checkpoint was trained on -----------------------------------------------------------


def data_identity(ds) -> dict:
    """What a checkpoint records about its training data (``ocon_env.dataset.identity``): content hash,
    config hash, config and fingerprint."""
    from ocon_env import dataset as D

    return D.identity(ds)


def data_record(ckpt: dict, train_config: dict | None = None) -> dict:
    """What a checkpoint says about its data, in one shape for every checkpoint version: ``content_hash``,
    ``config_hash`` (None: unknown), ``config`` (None: unknown), ``values`` and how to measure them
    (``kind``: "fingerprint", or "standardization" for older checkpoints).

    Checkpoints that predate ``data_identity`` (the shipped ones among them) record the content hash,
    c99 and the standardization statistics of the training split. Their config is known when their train
    config (``train_config``, from the checkpoint or a pretrained card) says ``data: ""``: the default
    dataset, whose config hash at generator version 1 is ``ocon_env.dataset.LEGACY_DEFAULT_CONFIG_HASH``;
    their values are c99 and those statistics. Trained on a file, their config is unknown and only the
    identical file (the same content hash) is their data. Another family's checkpoint (``kind`` "family")
    records its data's content and config hashes and c99 (``ocon_net.family.identity``).
    """
    from ocon_env import dataset as D

    ident = ckpt.get("data_identity")
    if ident and ident.get("mechanism", "bennett") != "bennett":  # another family (ocon_net.family.identity)
        return {
            "content_hash": ident["content_hash"],
            "config_hash": ident.get("config_hash"),
            "config": None,
            "kind": "family",
            "values": {"c99": ident["c99"]},
        }
    if ident:
        return {
            "content_hash": ident["content_hash"],
            "config_hash": ident["config_hash"],
            "config": ident.get("config"),
            "kind": "fingerprint",
            "values": ident["fingerprint"],
        }
    tc = train_config if train_config is not None else ckpt.get("train_config")
    default = isinstance(tc, dict) and tc.get("data") == ""
    values = {"c99": ckpt.get("c99")}
    if ckpt.get("standardization") is not None:
        values["standardization"] = ckpt["standardization"]
    return {
        "content_hash": ckpt.get("data_hash"),
        "config_hash": D.LEGACY_DEFAULT_CONFIG_HASH if default else None,
        "config": None,
        "kind": "standardization",
        "values": values,
    }


def _measure(record: dict, ds):
    from ocon_env import dataset as D

    if record["kind"] == "fingerprint":
        return D.fingerprint(ds)
    if record["kind"] == "family":  # another family's data: its config hash matched, c99 is the value left
        return {"c99": float(ds.c99)}
    from .model import standardization_stats

    measured = {"c99": float(ds.c99)}
    if "standardization" in record["values"]:
        measured["standardization"] = standardization_stats(ds.split("train"))
    return measured


def check_data(record: dict, ds, source: str = "the checkpoint") -> str | None:
    """Whether ``ds`` is the data a checkpoint was trained on (``record``: :func:`data_record`).

    The rule: the same content hash is the same data (None returned). Otherwise the config hashes must
    be equal (another config: ``ValueError``, one line naming the fields that differ where they are
    known), and the recorded values must agree with the same values measured on ``ds`` within
    ``ocon_env.dataset.VALUE_RTOL`` (derived there): the data were regenerated on another CPU, whose
    sin/cos differ in the last bit; the one line returned says so, for the caller to print. Values that
    disagree beyond it, or an unknown config, are a ``ValueError``.
    """
    from ocon_env import dataset as D

    have, want = ds.content_hash, record.get("content_hash")
    if want == have:
        return None
    if want is None and record.get("config_hash") is None:
        return None  # a checkpoint that records nothing about its data (none of this project's)
    ours = ds.config_hash
    theirs = record.get("config_hash")
    if theirs is None:
        raise ValueError(
            f"{source} was trained on data {str(want)[:12]} and records no dataset config (an older checkpoint "
            f"trained on a file); this dataset is {have[:12]}: only that file can be used with it"
        )
    if theirs != ours:
        why = ""
        if record.get("config"):
            diff = D.config_differences(record["config"], ds.meta["config"])
            why = (
                f": {', '.join(diff[:4])}{', ...' if len(diff) > 4 else ''}" if diff else ": another generator version"
            )
        elif theirs == D.LEGACY_DEFAULT_CONFIG_HASH:
            why = ": it was trained on the default dataset"
        raise ValueError(
            f"{source} was trained on another dataset (config {theirs[:12]}, data {str(want)[:12]}), this one has "
            f"config {ours[:12]} (data {have[:12]}){why}; use the data it was trained on (--data FILE) or retrain"
        )
    worst, where, count = D.compare_values(record["values"], _measure(record, ds))
    if not worst <= 1.0:
        raise ValueError(
            f"{source} was trained on data {str(want)[:12]}, this dataset is {have[:12]}: the same config "
            f"{ours[:12]}, but the values differ beyond round-off (tolerance {D.VALUE_RTOL:.1e}; {where}); regenerate it"
        )
    return (
        f"data {have[:12]} is {str(want)[:12]} regenerated on another CPU: the same config {ours[:12]}, "
        f"{count} recorded values agree to {worst * D.VALUE_RTOL:.1e} (tolerance {D.VALUE_RTOL:.1e})"
    )
