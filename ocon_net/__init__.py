"""O-ConNet (the paper's network), its Table-I ablations and baselines, training, evaluation, checkpoints.

Importable with torch + numpy only (no gymnasium / cvxpy / stable-baselines3), so a bare GPU box can
train it; training and evaluation import ``ocon_env`` (dataset, metrics) where they use it.
"""

from .config import OConNetConfig, get_config, model_names
from .model import BennettNet, build, from_config

__all__ = ["OConNetConfig", "BennettNet", "build", "from_config", "get_config", "model_names", "load_pretrained"]


def load_pretrained(name: str = "oconnet-compact", **kwargs):
    """The shipped checkpoint ``ocon_net/pretrained/<name>.pt`` (strict, hash-checked, no download)."""
    from .pretrained import load_pretrained as _load

    return _load(name, **kwargs)
