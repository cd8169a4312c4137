"""Atomic file writes shared by every writer in the project (datasets, checkpoints, bench shards and reports).

A writer puts its bytes in ``.NAME.PID.tmp`` beside the target and renames it over the target, so a kill
never leaves half a file. A writer killed before the rename leaves its temporary file behind; the next
write to the same target sweeps such leftovers whose process is gone (a live writer's file is kept).
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable
from pathlib import Path


def temp_path(path: Path, keep_suffix: bool = False) -> Path:
    """The temporary name this process writes ``path`` under; ``keep_suffix`` repeats the target's suffix
    at the end, for writers that choose the format from it (matplotlib's animation writers)."""
    return path.with_name(f".{path.name}.{os.getpid()}.tmp{path.suffix if keep_suffix else ''}")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's live process
        return True
    return True


def sweep_stale(path: Path) -> list[Path]:
    """Remove ``.NAME.PID.tmp`` (or ``.NAME.PID.tmp.SUFFIX``) leftovers of ``path`` whose writer process no
    longer runs; returns them."""
    pattern = re.compile(rf"^\.{re.escape(path.name)}\.(\d+)\.tmp({re.escape(path.suffix)})?$")
    removed = []
    if not path.parent.is_dir():
        return removed
    for stray in path.parent.iterdir():
        m = pattern.match(stray.name)
        if m and int(m.group(1)) != os.getpid() and not _alive(int(m.group(1))):
            stray.unlink(missing_ok=True)
            removed.append(stray)
    return removed


def write_atomic(path, write: Callable[[Path], None], keep_suffix: bool = False) -> Path:
    """Call ``write(tmp)`` to fill a temporary file, then rename it over ``path``; sweep stale leftovers first.
    ``keep_suffix``: the temporary name ends in ``path``'s suffix (:func:`temp_path`)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    sweep_stale(path)
    tmp = temp_path(path, keep_suffix)
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def write_bytes_atomic(path, data: bytes) -> Path:
    """:func:`write_atomic` of a bytes payload."""
    return write_atomic(path, lambda tmp: tmp.write_bytes(data))
