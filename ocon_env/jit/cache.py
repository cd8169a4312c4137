"""numba's on-disk cache of the kernels, kept consistent with the sources it was compiled from.

numba keys a cached function by its own file's timestamp only: a kernel that calls one in another file
(lm.py calls scorer.py) or that reads a constant from another module (the Newton stop of
ocon_env.path.nearest, Bennett's excess cap) would keep running its old machine code after that file
changed. :func:`check` hashes every file the kernels read and, when the hash differs from the one
stamped beside the cache, deletes the package's cached kernels before they load (they then compile
once, about two minutes on a busy 2-core machine, and are cached again).
"""

from __future__ import annotations

import hashlib
from pathlib import Path

_HERE = Path(__file__).resolve().parent
_SOURCES = (
    *(_HERE / f"{name}.py" for name in ("signatures", "rotation", "bennett", "goldberg5r", "scorer", "lm")),
    _HERE.parent / "path" / "constants.py",
    _HERE.parent / "path" / "nearest.py",
    _HERE.parent / "scoring.py",
    _HERE.parent / "mechanisms" / "goldberg5r.py",
    *sorted((_HERE.parent / "mechanisms" / "bennett_path").glob("*.py")),
)
_STAMP = "ocon-jit-sources.sha256"


def sources_hash() -> str:
    h = hashlib.sha256()
    for path in _SOURCES:
        h.update(path.name.encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def check() -> bool:
    """Drop the cached kernels of ``ocon_env/jit/__pycache__`` if the sources changed since they were
    cached; returns whether it did. Silent where the directory is not writable (numba then caches
    elsewhere, and the same caveat applies there)."""
    cache = _HERE / "__pycache__"
    stamp = cache / _STAMP
    digest = sources_hash()
    try:
        if stamp.is_file() and stamp.read_text().strip() == digest:
            return False
        dropped = False
        for f in (*cache.glob("*.nbi"), *cache.glob("*.nbc")) if cache.is_dir() else ():
            f.unlink(missing_ok=True)
            dropped = True
        cache.mkdir(exist_ok=True)
        stamp.write_text(digest + "\n")
        return dropped
    except OSError:
        return False
