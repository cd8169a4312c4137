"""The speed benchmarks' output: an aligned table of (measure, figure, target) rows and the JSON record."""

from __future__ import annotations

import json


def report(rows: list[tuple[str, str, str]], figures: dict, json_path: str | None = None) -> None:
    """Print ``rows`` as an aligned table (measure, figure, target) and, with ``json_path``, write ``figures``."""
    width = max(len(r[0]) for r in rows)
    print(f"{'measure':<{width}}  {'figure':>24}  target")
    for name, value, target in rows:
        print(f"{name:<{width}}  {value:>24}  {target}")
    if json_path:
        with open(json_path, "w") as fh:
            json.dump(figures, fh, indent=1)
