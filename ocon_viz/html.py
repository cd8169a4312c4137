"""A self-contained interactive HTML page of a design: plotly with plotly.js embedded (works offline,
no network request, no server), an animation over the input angle with a slider and a play button.

Any family: the page draws its n links as bars between the joint points (their common normals, and
the offsets d along the axes), the joint axes, the coupler link's triangle J_k-q-J_{k+1} with the
coupler point q, q's full curve and the waypoints (a motion design: the target poses' frames, and the
body's frame moving with its link); the parameters and the fit are the title. Axis ranges are fixed (one cube for every frame), so the scene
does not rescale while it plays; ``scatter3d`` draws with WebGL.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ocon_env.design_file import DesignFile
from ocon_env.files import write_bytes_atomic

from . import scene

# link j's colour is LINK_COLOURS[(j - 1) % 6]: Bennett's links 12, 23 (coupler), 34, 41 (ground) keep the first four
LINK_COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#8c564b", "#17becf")


def link_colour(j: int) -> str:
    """Colour of link j (1-based)."""
    return LINK_COLOURS[(j - 1) % len(LINK_COLOURS)]


def _plotly():
    try:
        import plotly.graph_objects as go
    except ImportError:
        raise ValueError(
            "the HTML viewer needs plotly, which is not installed: `pip install plotly` (the extra 'viz')"
        ) from None
    return go


def _segments(segments: np.ndarray) -> tuple[list, list, list]:
    """x, y, z lists of separate segments (K, 2, 3), None between them: one trace, many bars."""
    xs, ys, zs = [], [], []
    for a, b in segments:
        xs += [a[0], b[0], None]
        ys += [a[1], b[1], None]
        zs += [a[2], b[2], None]
    return xs, ys, zs


def _triad_traces(go, frames: np.ndarray, length: float, name: str, width: int) -> list:
    """Three traces (x, y, z axes, red / green / blue) of frames (K, 4, 4)."""
    out = []
    for axis, seg, colour in zip("xyz", scene.triad_segments(frames, length), scene.TRIAD_COLOURS, strict=True):
        x, y, z = _segments(seg)
        out.append(
            go.Scatter3d(x=x, y=y, z=z, mode="lines", line=dict(color=colour, width=width), name=f"{name} {axis}")
        )
    return out


def _moving_traces(go, p: scene.Pose, i: int, axis_len: float, body=None) -> list:
    """The traces that move with the input: links, joint axes, coupler triangle and point, at pose i (and a
    motion design's body frame, ``body`` (F, 4, 4))."""
    traces = [
        go.Scatter3d(
            x=ab[:, 0],
            y=ab[:, 1],
            z=ab[:, 2],
            mode="lines+markers",
            line=dict(color=link_colour(k + 1), width=10),
            marker=dict(size=4, color="black"),
            name=scene.link_name(p.n, k + 1),
        )
        for k, ab in enumerate(p.links(i))
    ]
    x, y, z = _segments(p.axis_segments(i, axis_len))
    traces.append(go.Scatter3d(x=x, y=y, z=z, mode="lines", line=dict(color="gray", width=5), name="joint axes"))
    tri = p.coupler_triangle(i)
    traces.append(
        go.Scatter3d(
            x=tri[:, 0],
            y=tri[:, 1],
            z=tri[:, 2],
            mode="lines",
            line=dict(color=link_colour(p.link), width=3, dash="dot"),
            name=f"coupler ({scene.link_name(p.n, p.link)})",
        )
    )
    q = p.coupler[i]
    traces.append(
        go.Scatter3d(
            x=[q[0]],
            y=[q[1]],
            z=[q[2]],
            mode="markers",
            marker=dict(size=7, color="#ff7f0e", symbol="diamond"),
            name="coupler point" if body is None else "body origin",
        )
    )
    if body is not None:
        traces += _triad_traces(go, body[i : i + 1], 1.5 * axis_len, "body", 8)
    return traces


def figure(contents: DesignFile, n_frames: int = 72):
    """The plotly Figure (static traces, then the moving ones; one animation frame per input-angle step)."""
    go = _plotly()
    design = contents.placed
    theta = np.linspace(0.0, 2.0 * np.pi, n_frames, endpoint=False)
    p = scene.pose(design, theta)
    body = scene.body_frames(contents, theta)
    targets = contents.waypoints if contents.poses is None else contents.poses[:, :3, 3]
    centre, half = scene.extent(design, p, targets)
    axis_len = scene.axis_length(design)
    c = scene.curve(design)
    static = [
        go.Scatter3d(
            x=c[:, 0], y=c[:, 1], z=c[:, 2], mode="lines", line=dict(color="black", width=3), name="coupler curve"
        ),
    ]
    if contents.waypoints is not None:
        w = contents.waypoints
        static.append(
            go.Scatter3d(
                x=w[:, 0],
                y=w[:, 1],
                z=w[:, 2],
                mode="markers",
                marker=dict(size=5, color="#e377c2", line=dict(color="black", width=1)),
                name="waypoints",
            )
        )
    if contents.poses is not None:
        static += _triad_traces(go, contents.poses, 1.5 * axis_len, "target pose", 4)
    n_static = len(static)
    start = n_frames // 8  # open on a spread-out pose (at input 0 the links may lie folded)
    moving = _moving_traces(go, p, start, axis_len, body)
    frames = [
        go.Frame(
            data=_moving_traces(go, p, i, axis_len, body),
            traces=list(range(n_static, n_static + len(moving))),
            name=f"{i}",
        )
        for i in range(n_frames)
    ]
    steps = [
        dict(
            method="animate",
            label=f"{np.degrees(t):.0f}",
            args=[[f"{i}"], dict(mode="immediate", frame=dict(duration=0, redraw=True), transition=dict(duration=0))],
        )
        for i, t in enumerate(theta)
    ]
    rng = [[centre[k] - half, centre[k] + half] for k in range(3)]
    units = f" ({contents.units})" if contents.units else ""
    fig = go.Figure(data=static + moving, frames=frames)
    fig.update_layout(
        title=dict(
            text=f"{scene.title(design)} linkage, {contents.task} task{units}<br><sub>"
            f"{scene.describe(design, contents.fit, contents.units)}</sub>",
            font=dict(size=14),
        ),
        scene=dict(
            xaxis=dict(range=rng[0], title="x"),
            yaxis=dict(range=rng[1], title="y"),
            zaxis=dict(range=rng[2], title="z"),
            aspectmode="cube",
        ),
        updatemenus=[
            dict(
                type="buttons",
                showactive=False,
                x=0.05,
                y=0.05,
                xanchor="left",
                yanchor="bottom",
                buttons=[
                    dict(
                        label="play",
                        method="animate",
                        args=[
                            None,
                            dict(
                                frame=dict(duration=60, redraw=True),
                                fromcurrent=True,
                                transition=dict(duration=0),
                                mode="immediate",
                            ),
                        ],
                    ),
                    dict(
                        label="pause",
                        method="animate",
                        args=[[None], dict(frame=dict(duration=0, redraw=False), mode="immediate")],
                    ),
                ],
            )
        ],
        sliders=[
            dict(
                active=start,
                currentvalue=dict(prefix=f"{scene.input_name(design)} = ", suffix=" deg"),
                pad=dict(t=40),
                steps=steps,
            )
        ],
        legend=dict(x=0.0, y=1.0),
        margin=dict(l=0, r=0, t=80, b=0),
    )
    return fig


def write_html(contents: DesignFile, path, n_frames: int = 72) -> Path:
    """The page, plotly.js embedded (about 5 MB), written atomically; opening it needs no server."""
    html = figure(contents, n_frames).to_html(include_plotlyjs=True, full_html=True, auto_play=False)
    return write_bytes_atomic(path, html.encode())
