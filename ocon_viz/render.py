"""The same scene as the HTML page, rendered by matplotlib: one PNG frame, or one cycle as GIF (Pillow)
or MP4 (ffmpeg, where installed). Headless (Agg); a progress bar while frames render.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ocon_env.design_file import DesignFile
from ocon_env.files import write_atomic

from . import scene
from .html import link_colour


def _figure(contents: DesignFile, p: scene.Pose, size: float):
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    design = contents.placed
    targets = contents.waypoints if contents.poses is None else contents.poses[:, :3, 3]
    centre, half = scene.extent(design, p, targets)
    fig = plt.figure(figsize=(size, size))
    ax = fig.add_subplot(projection="3d")
    c = scene.curve(design)
    ax.plot(c[:, 0], c[:, 1], c[:, 2], color="black", lw=1.2, label="coupler curve")
    if contents.waypoints is not None:
        w = contents.waypoints
        ax.scatter(w[:, 0], w[:, 1], w[:, 2], color="#e377c2", marker="x", s=50, label="waypoints", depthshade=False)
    for k, lim in enumerate((ax.set_xlim, ax.set_ylim, ax.set_zlim)):
        lim(centre[k] - half, centre[k] + half)
    ax.set_box_aspect((1, 1, 1))
    ax.set_title(scene.describe(design, contents.fit, contents.units), fontsize=7, wrap=True)
    links = [
        ax.plot([], [], [], color=link_colour(j), lw=4, marker="o", mec="black", mfc="black", ms=3, markevery=[0, 2])[0]
        for j in range(1, p.n + 1)
    ]
    axes_lines = [ax.plot([], [], [], color="gray", lw=2)[0] for _ in range(p.n)]
    tri = ax.plot([], [], [], color=link_colour(p.link), lw=1.2, ls=":")[0]
    point = ax.plot([], [], [], color="#ff7f0e", marker="D", ms=6, ls="")[0]
    axis_len = scene.axis_length(design)
    body = scene.body_frames(contents, p.theta)
    triad = []
    if body is not None:  # a motion design: the target poses' frames, and the body's frame on its link
        for j, (seg, colour) in enumerate(zip(scene.triad_segments(contents.poses, 1.5 * axis_len),
                                               scene.TRIAD_COLOURS, strict=True)):  # fmt: skip
            for k, ab in enumerate(seg):
                ax.plot(*ab.T, color=colour, lw=1.2, label="target poses" if j == k == 0 else None)
        triad = [ax.plot([], [], [], color=c, lw=3)[0] for c in scene.TRIAD_COLOURS]
    ax.legend(loc="upper left", fontsize=7)

    def draw(i: int):
        for line, ab in zip(links, p.links(i), strict=True):
            line.set_data_3d(*ab.T)
        for line, ab in zip(axes_lines, p.axis_segments(i, axis_len), strict=True):
            line.set_data_3d(*ab.T)
        tri.set_data_3d(*p.coupler_triangle(i)[:3].T)  # open: J_k - q - J_k+1
        q = p.coupler[i]
        point.set_data_3d([q[0]], [q[1]], [q[2]])
        if body is not None:
            for line, seg in zip(triad, scene.triad_segments(body[i : i + 1], 1.5 * axis_len), strict=True):
                line.set_data_3d(*seg[0].T)
        ax.view_init(elev=22, azim=-60 + 360.0 * i / len(p.theta))  # the scene turns once per cycle
        return [*links, *axes_lines, tri, point, *triad]

    return fig, draw


def write_png(contents: DesignFile, path, theta: float = 0.6, size: float = 6.0, dpi: int = 100) -> Path:
    """One frame (the linkage at input angle ``theta``) as PNG."""
    import matplotlib.pyplot as plt

    fig, draw = _figure(contents, scene.pose(contents.placed, [theta]), size)
    draw(0)
    try:
        write_atomic(Path(path), lambda tmp: fig.savefig(tmp, format="png", dpi=dpi))
    finally:
        plt.close(fig)
    return Path(path)


def write_animation(
    contents: DesignFile,
    path,
    n_frames: int = 48,
    fps: int = 16,
    size: float = 5.0,
    dpi: int = 80,
    progress: bool = True,
) -> Path:
    """One cycle as ``.gif`` (Pillow) or ``.mp4`` (ffmpeg); a tqdm bar counts the frames."""
    import matplotlib.pyplot as plt
    from matplotlib import animation
    from tqdm.auto import tqdm

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".gif":
        writer = animation.PillowWriter(fps=fps)
    elif suffix == ".mp4":
        if not animation.FFMpegWriter.isAvailable():
            raise ValueError("writing .mp4 needs ffmpeg on PATH (e.g. `apt install ffmpeg`); .gif needs only Pillow")
        writer = animation.FFMpegWriter(fps=fps)
    else:
        raise ValueError(f"animations are .gif or .mp4, got {path.name}")
    theta = np.linspace(0.0, 2.0 * np.pi, n_frames, endpoint=False)
    fig, draw = _figure(contents, scene.pose(contents.placed, theta), size)
    anim = animation.FuncAnimation(fig, draw, frames=n_frames, blit=False)
    bar = tqdm(total=n_frames, desc=f"rendering {path.name}", unit="frame", disable=not progress)
    try:
        write_atomic(
            path,
            lambda tmp: anim.save(tmp, writer=writer, dpi=dpi, progress_callback=lambda i, n: bar.update(1)),
            keep_suffix=True,  # the writers pick the format from the suffix
        )
    finally:
        bar.close()
        plt.close(fig)
    return path
