"""``ocon show`` and ``ocon export``: look at a design file, or hand it to MuJoCo."""

from __future__ import annotations

import argparse
from pathlib import Path

SHOW_FORMATS = (".html", ".png", ".gif", ".mp4")


def register(sub) -> None:
    p = sub.add_parser(
        "show",
        help="view a design file: interactive HTML (default), PNG, GIF or MP4",
        description="Render a design file of any family (ocon synthesize ... --out design.json), or a linkage "
        "built from a family's shape (--mechanism NAME --shape V,V,...; the design file is written too, for "
        "`ocon export`). .html: a self-contained interactive page (plotly.js embedded, no server, no network): "
        "links, joint axes, the coupler point and its curve, the waypoints, an animation over the input angle "
        "with a slider and play button. .png: one frame; .gif / .mp4: one cycle (matplotlib; GIF through "
        "Pillow, MP4 through ffmpeg).",
    )
    p.add_argument("design", nargs="?", default=None, help="design file (.json); or give --mechanism and --shape")
    p.add_argument("--out", default="", help="output file (.html, .png, .gif, .mp4); default: the HTML beside DESIGN")
    p.add_argument("--frames", type=int, default=0, help="animation frames per cycle (default: 72 HTML, 48 GIF/MP4)")
    p.add_argument(
        "--theta", "--theta1", dest="theta", type=float, default=0.6,
        help="input angle (rad) of the PNG frame (default 0.6)",
    )  # fmt: skip
    g = p.add_argument_group("a linkage from a family's shape (instead of a design file)")
    g.add_argument("--mechanism", default=None, help="family name (ocon_env.mechanisms), e.g. goldberg5r")
    g.add_argument(
        "--shape", default=None, help="the family's shape parameters, comma-separated (goldberg5r: beta,alpha,gamma)"
    )
    g.add_argument("--degrees", action="store_true", help="the shape's angles are in degrees (default radians)")
    g.add_argument(
        "--point", default=None, help="traced point x,y,z in the coupler frame (default: the protocol's point)"
    )
    g.add_argument(
        "--link", type=int, default=None, help="frame index of the link carrying the point (default: the coupler)"
    )
    g.add_argument("--scale", type=float, default=1.0, help="world units per normalized unit (default 1)")
    g.add_argument("--units", default=None, help="the world unit's name (m, cm, mm, ...), stored in the design file")
    g.add_argument("--design-out", default="", help="where to write the design file (default: beside --out, .json)")
    p.set_defaults(handler=_show)

    e = sub.add_parser(
        "export",
        help="export a design file as a MuJoCo model (MJCF) of the closed loop",
        description="Write a MuJoCo model of the design's closed loop (any family): hinges J1..Jn in a chain from "
        "the base, the loop closed by two `connect` constraints on the last joint's axis (default) or a weld of "
        "the last body, a site `coupler` at the coupler point and a position actuator `drive` on the family's "
        "input joint (J1 for Bennett, J2 for Goldberg 5R); a motion design's body frame is the site `body`. The model is in "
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


def _numbers(option: str, text: str) -> list[float]:
    try:
        return [float(v) for v in text.split(",")]
    except ValueError:
        raise ValueError(f"{option} must be comma-separated numbers, got {text!r}") from None


def _constructed(ns: argparse.Namespace, out: Path):
    """The design of --mechanism / --shape, written to --design-out (default: beside the view, .json)."""
    import math

    from ocon_env import design_file, mechanisms

    if ns.mechanism is None or ns.shape is None:
        raise ValueError("give a design file, or both --mechanism NAME and --shape V,V,... to build one")
    family = mechanisms.get(ns.mechanism)
    shape = _numbers("--shape", ns.shape)
    if len(shape) != family.shape_space.size:
        names = ",".join(family.shape_space.names)
        raise ValueError(
            f"--shape of {family.name} takes {family.shape_space.size} numbers ({names}), got {len(shape)}"
        )
    if ns.degrees:
        shape = [math.radians(v) if a else v for v, a in zip(shape, family.shape_space.is_angle, strict=True)]
    point = None if ns.point is None else _numbers("--point", ns.point)
    contents = design_file.family_design(family, shape, scale=ns.scale, point=point, link=ns.link, units=ns.units)
    where = Path(ns.design_out) if ns.design_out else out.with_suffix(".json")
    if where.suffix != ".json":
        raise ValueError(f"--design-out must end in .json, got {where.name}")
    design_file.write(where, contents)
    print(f"wrote {where}")
    return contents


def _show(ns: argparse.Namespace) -> int:
    from ocon_env import design_file

    if ns.design is None:
        out = Path(ns.out) if ns.out else Path(f"{ns.mechanism or 'linkage'}.html")
    else:
        out = Path(ns.out) if ns.out else Path(ns.design).with_suffix(".html")
    suffix = out.suffix.lower()
    if suffix not in SHOW_FORMATS:
        raise ValueError(f"--out must end in one of {', '.join(SHOW_FORMATS)}, got {out.name}")
    if ns.frames < 0 or ns.frames == 1:
        raise ValueError(f"--frames must be >= 2 (or 0 for the default), got {ns.frames}")
    if ns.design is not None:
        if ns.mechanism is not None or ns.shape is not None:
            raise ValueError("give a design file or --mechanism / --shape, not both")
        contents = design_file.read(ns.design)
    else:
        contents = _constructed(ns, out)
    if suffix == ".html":
        from .html import write_html

        write_html(contents, out, n_frames=ns.frames or 72)
    elif suffix == ".png":
        from .render import write_png

        write_png(contents, out, theta=ns.theta)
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
    path = write_mjcf(contents.design, ns.mjcf, closure=ns.closure, unit_scale=scale, body=contents.frame)
    print(f"wrote {path} ({scale:g} m per world unit: {why}; open it: python -m mujoco.viewer --mjcf {path})")
    return 0
