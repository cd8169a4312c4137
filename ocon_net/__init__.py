"""O-ConNet (the paper's network), its Table-I ablations and baselines, training, evaluation, checkpoints.

Importable with torch + numpy only (no gymnasium / cvxpy / stable-baselines3), so a bare GPU box can
train it; training and evaluation import ``ocon_env`` (dataset, metrics) where they use it. The model
module (torch) is imported on the first use of ``BennettNet``, ``build`` or ``from_config``: the configs
(``ocon_net.config``, ``ocon_net.train_config``) and ``ocon train --help`` need no torch.
"""

from .config import OConNetConfig, get_config, model_names

_MODEL_NAMES = ("BennettNet", "build", "from_config")  # names of ocon_net.model, imported on first use

__all__ = ["OConNetConfig", "BennettNet", "build", "from_config", "get_config", "model_names", "load_pretrained"]


def load_pretrained(name: str = "oconnet-compact", **kwargs):
    """The shipped checkpoint ``ocon_net/pretrained/<name>.pt`` (strict, hash-checked, no download)."""
    from .pretrained import load_pretrained as _load

    return _load(name, **kwargs)


def __getattr__(name: str):
    if name in _MODEL_NAMES:
        from . import model

        value = getattr(model, name)
        globals()[name] = value  # later lookups find it without this function
        return value
    raise AttributeError(f"module 'ocon_net' has no attribute {name!r}")
