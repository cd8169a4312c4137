"""``ocon show`` and ``ocon export``: look at a design file, or hand it to MuJoCo."""

from __future__ import annotations

import argparse
from pathlib import Path

SHOW_FORMATS = (".html", ".png", ".gif", ".mp4")


def register(sub) -> None:
    p = sub.add_parser(
        "show",
        help="view a design file: interactive HTML (default), PNG, GIF or MP4",
        description="Render a design file (ocon synthesize ... --out design.json). .html: a self-contained "
        "interactive page (plotly.js embedded, no server, no network): links, joint axes, the coupler point and "
        "its curve, the waypoints, an animation over theta1 with a slider and play button. .png: one frame; "
        ".gif / .mp4: one cycle (matplotlib; GIF through Pillow, MP4 through ffmpeg).",
    )
    p.add_argument("design", help="design file (.json)")
    p.add_argument("--out", default="", help="output file (.html, .png, .gif, .mp4); default: the HTML beside DESIGN")
    p.add_argument("--frames", type=int, default=0, help="animation frames per cycle (default: 72 HTML, 48 GIF/MP4)")
    p.add_argument("--theta1", type=float, default=0.6, help="driving angle (rad) of the PNG frame (default 0.6)")
    p.set_defaults(handler=_show)

    e = sub.add_parser(
        "export",
        help="export a design file as a MuJoCo model (MJCF) of the closed loop",
        description="Write a MuJoCo model of the design's closed loop: hinges J1..Jn in a chain from the base, "
        "the loop closed by two `connect` constraints on the last joint's axis (default) or a weld of the last "
        "body, a site `coupler` at the coupler point and a position actuator `drive` on J1. The model is in "
        "metres: the design's world units times the file's unit when it names one (m, cm, mm, um, in, ft), or "
        "--unit-scale. Open it with `python -m mujoco.viewer --mjcf FILE.xml`.",
    )
    e.add_argument("design", help="design file (.json)")
    e.add_argument("--mjcf", required=True, help="output MJCF file (.xml)")
    e.add_argument("--closure", choices=("connect", "weld"), default="connect", help="how the loop is closed")
    e.add_argument(
        "--unit-scale",
        type=float,
        default=0.0,
        help="metres per world unit (default: from the design file's units; 1 when they name none)",
    )
    e.set_defaults(handler=_export)


def _show(ns: argparse.Namespace) -> int:
    from ocon_env import design_file

    contents = design_file.read(ns.design)
    out = Path(ns.out) if ns.out else Path(ns.design).with_suffix(".html")
    suffix = out.suffix.lower()
    if suffix not in SHOW_FORMATS:
        raise ValueError(f"--out must end in one of {', '.join(SHOW_FORMATS)}, got {out.name}")
    if ns.frames < 0 or ns.frames == 1:
        raise ValueError(f"--frames must be >= 2 (or 0 for the default), got {ns.frames}")
    if suffix == ".html":
        from .html import write_html

        write_html(contents, out, n_frames=ns.frames or 72)
    elif suffix == ".png":
        from .render import write_png

        write_png(contents, out, theta1=ns.theta1)
    else:
        from .render import write_animation

        write_animation(contents, out, n_frames=ns.frames or 48)
    print(f"wrote {out}")
    return 0


def _export(ns: argparse.Namespace) -> int:
    from ocon_env import design_file

    from .mjcf import write_mjcf

    contents = design_file.read(ns.design)
    if not ns.unit_scale >= 0.0:  # negative or NaN; 0 means "from the file"
        raise ValueError(f"--unit-scale must be > 0 (metres per world unit), got {ns.unit_scale}")
    scale, why = ns.unit_scale, "--unit-scale"
    if scale == 0.0:
        per_unit = contents.metres_per_unit
        scale, why = (per_unit, f"units {contents.units!r}") if per_unit else (1.0, "no known unit in the file")
    path = write_mjcf(contents.design, ns.mjcf, closure=ns.closure, unit_scale=scale)
    print(f"wrote {path} ({scale:g} m per world unit: {why}; open it: python -m mujoco.viewer --mjcf {path})")
    return 0
