"""Figures of the dataset (the paper's Fig. 2). matplotlib is imported here only."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def plot_samples(ds, out, n: int = 6, seed: int = 0) -> Path:
    """3D trajectories of ``n`` random samples, coloured by speed (plasma), written as PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    out = Path(out)
    if out.suffix.lower() != ".png":
        raise ValueError(f"the figure is written as PNG: --out must end in .png, got {out}")
    idx = np.random.default_rng(seed).choice(len(ds), size=min(n, len(ds)), replace=False)
    cols = min(3, len(idx))
    rows = int(np.ceil(len(idx) / cols))
    fig = plt.figure(figsize=(4.2 * cols, 3.8 * rows))
    for k, i in enumerate(idx):
        ax = fig.add_subplot(rows, cols, k + 1, projection="3d")
        p = ds.trajectory[i]
        speed = np.linalg.norm(ds.velocity[i], axis=-1)
        closed = np.vstack([p, p[:1]])
        for j in range(len(p)):
            ax.plot(*closed[j : j + 2].T, color=plt.cm.plasma(speed[j] / max(speed.max(), 1e-300)), lw=2)
        wp = ds.features[i, :, :3]
        ax.scatter(*wp.T, marker="*", s=90, color="tab:orange", depthshade=False)
        _equal_axes(ax, p)
        ax.set_title(f"a12={ds.a12[i]:.3f}  alpha12={np.degrees(ds.alpha12[i]):.1f} deg", fontsize=9)
        ax.tick_params(labelsize=6)
    fig.suptitle("Joint-3 trajectories (normalized), colour = speed, stars = waypoints")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def _equal_axes(ax, points: np.ndarray) -> None:
    """Same scale on x, y, z so circles look like circles."""
    centre = 0.5 * (points.max(0) + points.min(0))
    half = 0.5 * float(np.max(points.max(0) - points.min(0))) or 1.0
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
