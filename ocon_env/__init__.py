"""Exact Bennett 4R kinematics, the O-ConNet dataset pipeline, metrics and the Bennett-v0 environment.

Importing the package is cheap (no numpy, no gymnasium): the command line's ``ocon COMMAND --help`` reads
its config dataclasses through it. Its submodules load on first use (PEP 562), and the environments are
registered with Gymnasium as soon as both this package and gymnasium are imported, in either order, so
``import ocon_env; gym.make("Bennett-v0")`` and ``gym.make("ocon_env:Bennett-v0")`` work as before.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys

from ._version import __version__

_SUBMODULES = ("dataset", "features", "kinematics", "metrics", "scoring")

# (id, entry point, max_episode_steps). No max_episode_steps: a one-shot episode ends after its single step,
# and in refinement mode each env truncates at its own ``horizon`` (which also sets the steps-left observation).
_ENVS = (
    ("Bennett-v0", "ocon_env.env:BennettEnv", None),
    ("BennettPath-v0", "ocon_env.path_env:BennettPathEnv", None),  # path synthesis (DESIGN.md section 8)
    ("Goldberg-v0", "ocon_env.family_env:FamilyEnv", None),  # any family (DESIGN.md section 13), default Goldberg
    ("GoldbergPath-v0", "ocon_env.family_path_env:FamilyPathEnv", None),
    ("BennettMotion-v0", "ocon_env.motion_env:BennettMotionEnv", None),  # motion synthesis (issue 22)
    ("Bricard-v0", "ocon_env.family_env:BricardEnv", None),  # kind="line" | "plane" (bricard-line / -plane)
    ("BricardPath-v0", "ocon_env.family_path_env:BricardPathEnv", None),
)


def register_envs() -> None:
    """Register this package's environments with Gymnasium (idempotent; gymnasium must be importable)."""
    from gymnasium.envs.registration import register, registry

    for env_id, entry_point, steps in _ENVS:
        if env_id not in registry:
            register(id=env_id, entry_point=entry_point, max_episode_steps=steps)


class _AfterGymnasium(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Registers the environments right after the first import of gymnasium, then takes itself off.

    Gymnasium 1.x loads no entry-point plugins (its ``envs/__init__.py`` registers only its own ids), so a
    package registers from its own import; doing so eagerly would import gymnasium (and numpy) with any
    submodule, ``ocon_env.config_args`` for ``ocon --help`` included. This wraps the loader of the top-level
    ``gymnasium`` package: once it has run (``gymnasium.envs.registration`` included), register."""

    def find_spec(self, name, path=None, target=None):
        if name != "gymnasium":
            return None
        sys.meta_path.remove(self)  # one shot; also keeps the lookup below from finding this finder again
        spec = importlib.util.find_spec(name)
        if spec is None or spec.loader is None:
            return spec
        self._loader = spec.loader
        spec.loader = self
        return spec

    def create_module(self, spec):
        return self._loader.create_module(spec)

    def exec_module(self, module):
        module.__loader__ = module.__spec__.loader = self._loader  # gymnasium's own loader from here on
        self._loader.exec_module(module)
        register_envs()


if "gymnasium" in sys.modules:
    register_envs()
elif importlib.util.find_spec("gymnasium") is not None:  # without gymnasium: kinematics and training only
    sys.meta_path.insert(0, _AfterGymnasium())


def __getattr__(name: str):
    if name in _SUBMODULES:
        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted([*globals(), *_SUBMODULES])


__all__ = ["dataset", "features", "kinematics", "metrics", "scoring", "__version__"]
