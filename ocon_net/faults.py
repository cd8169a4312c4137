"""Fault injection for training: SIGKILL a real run mid-epoch, resume it, compare with an uninterrupted run.

Used by ``python -m benchmarks.reliability``. Everything runs in subprocesses exactly as a user would
(``python -m ocon_net.train``), on a small model and subset so it takes a minute on this CPU.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

_TINY = [
    "--model",
    "oconnet-compact",
    "--overrides",
    '{"d_model": 16, "n_layers": 1, "d_ff": 32}',
    "--train-subset",
    "2048",
    "--val-subset",
    "512",
    "--batch-size",
    "128",
    "--epochs",
    "4",
    "--threads",
    "1",
    "--no-progress",
]


def _lines(path: Path) -> int:
    return path.read_text().count("\n") if path.exists() else 0


def _train(out: Path, *extra: str, kill_after_s: float | None = None) -> list[float]:
    """Run one training; returns the wall times at which each epoch's metrics line appeared.

    With ``kill_after_s``, SIGKILL the run that long after its first epoch was logged.
    """
    cmd = [sys.executable, "-m", "ocon_net.train", *_TINY, "--out", str(out), *extra]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    metrics, stamps = out / "metrics.jsonl", []
    while proc.poll() is None:
        while _lines(metrics) > len(stamps):
            stamps.append(time.perf_counter())
        if kill_after_s is not None and stamps and time.perf_counter() - stamps[0] >= kill_after_s:
            proc.send_signal(signal.SIGKILL)
            proc.wait()
            return stamps
        time.sleep(0.01)
    err = proc.stderr.read() if proc.stderr else ""
    if proc.returncode != 0:
        raise RuntimeError(f"training failed: {err[-500:]}")
    return stamps


def _final(out: Path) -> dict:
    rows = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines() if line.strip()]
    return rows[-1]


def kill_resume_check() -> dict:
    """Run once uninterrupted, once killed (SIGKILL) in the middle of epoch 2 then resumed; compare."""
    from .checkpoint import load_model

    with tempfile.TemporaryDirectory() as tmp:
        ref_dir, run_dir = Path(tmp) / "ref", Path(tmp) / "killed"
        stamps = _train(ref_dir)
        epoch_s = float(min(b - a for a, b in zip(stamps, stamps[1:], strict=False))) if len(stamps) > 1 else 1.0
        _train(run_dir, kill_after_s=0.5 * epoch_s)  # half-way through the second epoch
        rows_at_kill = _lines(run_dir / "metrics.jsonl")
        try:
            load_model(run_dir / "last.pt")  # the checkpoint left by the killed run must load
            ckpt_ok = True
        except Exception:  # noqa: BLE001 - any failure to load is the fault being measured
            ckpt_ok = False
        _train(run_dir, "--resume")
        ref, got = _final(ref_dir), _final(run_dir)
        same = ref["val"] == got["val"] and ref["epoch"] == got["epoch"]
        return {
            "train_kills_injected": 1,
            "train_epoch_seconds": round(epoch_s, 2),
            "train_epochs_completed_at_kill": rows_at_kill,
            "train_epochs_lost": 1 if rows_at_kill < ref["epoch"] else 0,  # the one in flight, at most
            "train_checkpoint_valid_after_kill": ckpt_ok,
            "train_resumed_same_final_metrics": same,
            "train_final_val_param_mae": got["val"].get("param_mae"),
            "train_bytes_lost": 0 if ckpt_ok else 1,
        }
