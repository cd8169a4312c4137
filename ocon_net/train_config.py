"""The options of a training run (``ocon train``, ``ocon_net.train.train``), one typed field each.

Apart from the training code, which needs torch, so that ``ocon train --help`` can list them without it.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class TrainConfig:
    """Every option of a training run (``ocon train --help``)."""

    config: str = "compact"
    """O-ConNet base config, 'paper' or 'compact' (used when --model is empty)."""
    model: str = ""
    """Any name of ocon_net.model_names() (e.g. 'oconnet-compact/no-residual', 'mlp-direct'); overrides --config."""
    mechanism: str = "bennett"
    """The over-constrained family (ocon_env.mechanisms.names()): 'bennett' trains on the paper's dataset,
    another family on its ocon_env.family_data dataset with the head sized by its shape space."""
    overrides: str = ""
    """Model config overrides as JSON, e.g. '{"n_layers": 1, "standardize": false}'."""
    epochs: int = 100
    """Epochs (paper: 100); the cosine schedule spans all of them."""
    batch_size: int = 256
    """Batch size (paper: 256)."""
    lr: float = 3e-4
    """Peak AdamW learning rate (paper: 3e-4)."""
    weight_decay: float = 0.01
    """AdamW weight decay on weight matrices (biases, norms, loss weights s_i: none); the paper gives none."""
    warmup_epochs: float = 1.0
    """Linear warm-up length in epochs ('a short linear warm-up'), then cosine annealing to 0."""
    grad_clip: float = 1.0
    """Clip the global gradient norm (0: off). Not in the paper; guards the early uncertainty-weighted steps."""
    seed: int = 0
    """Seed of weights, dropout and batch order."""
    device: str = "cpu"
    """'cpu', 'cuda' or 'cuda:N'."""
    amp: bool = True
    """Mixed precision on CUDA (bf16 autocast where supported, else fp16 with a grad scaler)."""
    bf16_cpu: bool = False
    """bf16 autocast on CPU (faster on some CPUs, less precise)."""
    threads: int = 1
    """torch CPU threads (the CPU here is shared: 1)."""
    data: str = ""
    """Dataset .npz (ocon data generate); empty: the cached default dataset of --mechanism."""
    train_subset: int = 0
    """Train on a fixed random K-sample subset of the training split (0: all)."""
    val_subset: int = 0
    """Validate on a fixed random K-sample subset of the validation split (0: all)."""
    out: str = ""
    """Run folder for config.json, metrics.jsonl, last.pt, best.pt (default: runs/<model name>)."""
    resume: bool = False
    """Continue from OUT/last.pt (same config and data required)."""
    stop_after: int = 0
    """Stop after this many epochs in this invocation (0: run to the end); the schedule still spans --epochs."""
    max_minutes: float = 0.0
    """Stop after the first epoch that ends past this wall budget (0: none); resume later."""
    progress: bool = True
    """tqdm progress bar."""
    log_step_losses: bool = False
    """Store every step's loss in metrics.jsonl (tests use it)."""
