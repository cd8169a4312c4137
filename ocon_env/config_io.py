"""Config dataclasses to and from JSON dicts, one implementation for every config of the project.

The dataset's, the path problems' and the model's configs are stored in their files (dataset metadata,
problem sets, checkpoints) as plain JSON and rebuilt from there; JSON turns tuples into lists and an
unknown key means the file came from another version.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from typing import ClassVar


class DictConfig:
    """Mixin for config dataclasses: ``to_dict``, ``from_dict`` (lists back to tuples, unknown keys
    refused, naming ``KIND``) and ``key()`` (a short hash of the contents, for cache file names)."""

    KIND: ClassVar[str] = "config"

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict):
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"unknown {cls.KIND} field(s): {sorted(unknown)}")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})

    def key(self) -> str:
        """12 hex digits of the sha256 of the sorted JSON contents (the cache key of generated data)."""
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True).encode()).hexdigest()[:12]
