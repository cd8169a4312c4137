"""O-ConNet (the paper's network), its Table-I ablations and baselines, training, evaluation, checkpoints.

Importable with torch + numpy only (no gymnasium / cvxpy / stable-baselines3), so a bare GPU box can
train it; training and evaluation import ``ocon_env`` (dataset, metrics) where they use it. The model
module (torch) is imported on the first use of ``BennettNet``, ``build`` or ``from_config``: the configs
(``ocon_net.config``, ``ocon_net.train_config``) and ``ocon train --help`` need no torch. The configs load
on first use too (PEP 562): ``ocon_net.config`` reads the mechanism registry (numpy), and importing the
command module ``ocon_net.cli`` must not.
"""

import importlib
import importlib.util

# public name -> the submodule that defines it, imported on first use
_LAZY = {
    "OConNetConfig": "config",
    "get_config": "config",
    "model_names": "config",
    "BennettNet": "model",  # torch
    "build": "model",
    "from_config": "model",
}

__all__ = ["OConNetConfig", "BennettNet", "build", "from_config", "get_config", "model_names", "load_pretrained"]


def load_pretrained(name: str = "oconnet-compact", **kwargs):
    """The shipped checkpoint ``ocon_net/pretrained/<name>.pt`` (strict, hash-checked, no download)."""
    from .pretrained import load_pretrained as _load

    return _load(name, **kwargs)


def __getattr__(name: str):
    if name in _LAZY:
        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value  # later lookups find it without this function
        return value
    if not name.startswith("_") and importlib.util.find_spec(f"{__name__}.{name}") is not None:
        return importlib.import_module(f".{name}", __name__)  # a submodule, e.g. ocon_net.config
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted({*globals(), *__all__})
