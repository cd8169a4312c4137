"""Reading the tables users hand the commands (points, waypoints, poses): one set of rules for every file.

A .npy array, or a .csv / .txt text table with one row a line: comma or whitespace separated, ``#`` comment
lines and a non-numeric first line (a header) skipped, every row as long as the others. Errors are one-line
``ValueError``s naming the file (``FileNotFoundError`` where there is none).
"""

from __future__ import annotations

from pathlib import Path


def read_table(path: Path):
    """A 2-D float array (rows, columns) from ``path`` by the module's rules; (0, 0) for a table with no rows."""
    import numpy as np

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no file at {path}")
    if path.suffix == ".npy":
        try:
            return np.atleast_2d(np.load(path, allow_pickle=False))
        except (OSError, ValueError) as exc:
            raise ValueError(f"{path}: not a .npy array ({exc})") from None
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: cannot read it as text ({exc})") from None
    rows = [line.replace(",", " ").split() for line in text.splitlines()]
    rows = [r for r in rows if r and not r[0].startswith("#")]
    if rows and not all(_is_number(v) for v in rows[0]):
        rows = rows[1:]  # a header
    if not rows:
        return np.zeros((0, 0))
    widths = {len(r) for r in rows}
    if len(widths) > 1:
        raise ValueError(f"{path}: every row must hold as many numbers; got rows of {sorted(widths)}")
    try:
        return np.array([[float(v) for v in r] for r in rows], dtype=np.float64).reshape(len(rows), -1)
    except ValueError as exc:
        raise ValueError(f"{path}: not a table of numbers ({exc})") from None


def _is_number(v: str) -> bool:
    try:
        float(v)
    except ValueError:
        return False
    return True
