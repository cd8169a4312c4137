"""``ocon synthesize``: run one synthesis method on waypoints, a known mechanism or dataset rows."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ocon_cli.args import CLIError

from .tables import read_table


def register(sub) -> None:
    p = sub.add_parser(
        "synthesize",
        help="find Bennett linkage parameters that pass given waypoints (any method)",
        description="Run one synthesis method (agents.synthesize) on waypoints. The target is one of: "
        "--waypoints FILE (.npy or .txt, (N, 7), (N, 6) or (N, 3), or a batch (B, N, k), normalized units), "
        "--a12/--alpha12 (the exact features of a known mechanism), or --index rows of a dataset split.",
    )
    p.add_argument("--method", default="analytic", help="method name (default: analytic; --list shows all)")
    p.add_argument("--list", action="store_true", help="list the methods (of --mechanism) and exit")
    p.add_argument(
        "--mechanism",
        default="bennett",
        help="the family (ocon_env.mechanisms.names(); default bennett). Another family: --waypoints or --index "
        "rows of its default dataset, the shape printed by its parameter names, --out its placed linkage",
    )
    src = p.add_mutually_exclusive_group()
    src.add_argument("--waypoints", type=Path, help="waypoint file (.npy, or whitespace text with one waypoint a row)")
    src.add_argument("--a12", type=float, help="raw a12 of a known mechanism (with --alpha12)")
    src.add_argument(
        "--index", type=int, nargs="+", help="row(s) of --split of the default dataset (exact FK features)"
    )
    p.add_argument("--alpha12", type=float, help="alpha12 in radians of the known mechanism (with --a12)")
    p.add_argument("--split", default="test", help="dataset split for --index (default: test)")
    p.add_argument("--n-waypoints", type=int, default=3, help="waypoints for --a12/--index targets (default: 3)")
    p.add_argument("--budget", type=int, default=None, help="FK evaluations per problem (default: the method's)")
    p.add_argument("--seed", type=int, default=0, help="rng seed of stochastic methods (default: 0)")
    p.add_argument("--x0", type=float, nargs=2, metavar=("A12", "ALPHA12"), help="raw starting point")
    p.add_argument("--phase", default="fixed", choices=("fixed", "free"), help="waypoint phase (default: fixed)")
    p.add_argument("--c99", type=float, default=None, help="frame divisor (default: the default dataset's)")
    p.add_argument("--fit-tol", type=float, default=1e-9, help="success threshold on the fit (default: 1e-9)")
    p.add_argument(
        "--option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a method option (repeatable; VALUE parsed as JSON, else a string)",
    )
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="also write the design file (.json; one problem only) for `ocon show` / `ocon export`: the linkage "
        "in the waypoints' normalized frame, the waypoints, their theta1 (known phase) and the fit",
    )
    p.set_defaults(handler=_synthesize)
    _register_path(sub)


def _register_path(sub) -> None:
    p = sub.add_parser(
        "synthesize-path",
        help="find a Bennett linkage whose coupler point passes through your points (your frame, your units)",
        description="Path synthesis (agents.synthesize_path): N >= 3 points in your own frame and units, one a row "
        "(x, y, z) of a .csv / .txt (comma or whitespace separated; a header line is skipped) or an (N, 3) .npy. "
        "The design (shape, scale, coupler point, base pose) and each point's theta1 are unknown. Prints the "
        "distinct solutions found (fit = RMS distance to the curve / RMS radius of the points) and writes the best "
        "as a design file for `ocon show` / `ocon export`. Six points determine finitely many designs; more are "
        "fitted in the least-squares sense; fewer leave a family.",
    )
    p.add_argument("--waypoints", type=Path, default=None, help="points file (.csv, .txt or .npy), (N, 3)")
    p.add_argument("--timing", default="free", choices=("free", "ordered"), help="free: any theta1 per point "
                   "(default); ordered: visited in the file's cyclic order")  # fmt: skip
    p.add_argument("--frame", default="world", choices=("world", "base"), help="world: scale and pose unknown "
                   "(default); base: points in the base frame, units a12 + a23 = 1")  # fmt: skip
    p.add_argument("--method", default="auto", help="path method (--list); default auto: the learned prior + LM "
                   "(oconnet+lm, a tenth of a second to a second), then, while fewer than --solutions designs are "
                   "solved and the fit still falls, the path atlas + LM (atlas+lm; its entries are built once, "
                   "about 20 s for the default 100,000, and cached) and multistart_lm from the best design so far "
                   "(agents.path_auto)")  # fmt: skip
    p.add_argument("--atlas-size", type=int, default=None, help="auto: entries of the path atlas (default 100,000; "
                   "a million take about 3 minutes to build)")  # fmt: skip
    p.add_argument("--list", action="store_true", help="list the path methods and exit")
    p.add_argument("--solutions", type=int, default=1, help="distinct solutions to look for (default 1)")
    p.add_argument("--starts", type=int, default=200, help="multistart_lm: random starts at most (default 200)")
    p.add_argument("--budget", type=int, default=None, help="design evaluations at most (default: none)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random starts (default 0)")
    p.add_argument("--units", default="", help="name of your unit, stored in the design file (e.g. mm)")
    p.add_argument("--out", type=Path, default=None, help="design file to write (.json)")
    p.add_argument("--mechanism", default="bennett", help="the family (default bennett); another (goldberg5r) runs "
                   "multistart_lm or atlas+lm (default for --method auto), free timing, world frame")  # fmt: skip
    p.add_argument("--link", type=int, default=None, help="a family other than Bennett, or with --ground: the moving "
                   "link carrying the point, counted along the loop from the ground (frame index; default: the "
                   "family's coupler link; Goldberg 5R and Bricard: 3)")  # fmt: skip
    p.add_argument("--ground", type=int, default=None, help="the family's link (1..n, its loop order) fixed in your "
                   "frame (default: n, the family's own; the design file's rows are relabeled so that it is last). "
                   "Bennett with another ground runs the family methods (multistart_lm, atlas+lm)")  # fmt: skip
    p.set_defaults(handler=_synthesize_path)


def read_points(path: Path):
    """(N, 3) finite points of a :func:`read_table` file (x, y, z a row)."""
    import numpy as np

    pts = np.asarray(read_table(path), dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"{path}: points must be (N, 3) (x, y, z a row), got shape {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise ValueError(f"{path}: points must be finite")
    return pts


def _synthesize_path(ns: argparse.Namespace) -> int:
    import sys

    import numpy as np

    import agents
    from ocon_env import design_file

    if ns.mechanism != "bennett" or ns.ground not in (None, 4):
        return _synthesize_family_path(ns)
    if ns.link is not None:
        raise ValueError("--link goes with --mechanism other than bennett or with --ground (Bennett's point rides on "
                         "its coupler, link 2)")  # fmt: skip
    if ns.list:
        from agents.registry import PATH_PREFIX

        for name in agents.path_methods():
            print(f"{name:<16} {agents.get_method(PATH_PREFIX + name, task='path').summary}")
        return 0
    if ns.waypoints is None:
        raise ValueError("--waypoints FILE is required (the points the coupler point must pass through)")
    _check_json_out(ns.out)
    pts = read_points(ns.waypoints)
    multistart = {"starts": ns.starts, "progress": sys.stderr.isatty()}
    kw = dict(timing=ns.timing, frame=ns.frame, n_solutions=ns.solutions, rng=ns.seed, budget=ns.budget)
    if ns.method == "auto":
        res = _auto_path(pts, kw, multistart, ns.atlas_size)
    else:
        opts = multistart if ns.method == "multistart_lm" else {}
        res = agents.synthesize_path(pts, ns.method, **kw, **opts)
        print(f"{res.method}: {res.message} ({res.nfev} design evaluations, {res.wall_time:.2f} s)")
    for k, sol in enumerate(res.solutions[: max(ns.solutions, 1)]):
        d = sol.design
        print(
            f"  [{k}] fit {sol.fit:.3e}  a12 {d.a12:.6g}  alpha12 {np.degrees(d.alpha12):.6g} deg  scale {d.scale:.6g}"
            f"  largest link / rho {sol.compactness:.3g}"
        )
    if ns.out is not None and res.design is not None:
        contents = design_file.DesignFile(
            design=res.design, task="path", waypoints=pts, theta=res.theta, fit=float(res.fit),
            method=res.method, units=ns.units or None,
        )  # fmt: skip
        design_file.write(ns.out, contents)
        print(f"wrote {ns.out}")
    return 0


def _synthesize_family_path(ns: argparse.Namespace) -> int:
    """``synthesize-path --mechanism NAME`` for a family other than Bennett: its methods, its shape printed by
    its shape_space names, a version-2 design file with the joints at every waypoint."""
    import sys

    import numpy as np

    from agents import family_path_synthesis as F
    from ocon_env import design_file, mechanisms

    family = mechanisms.get(ns.mechanism)
    if ns.list:
        for name in F.METHODS:
            print(name)
        return 0
    if ns.waypoints is None:
        raise ValueError("--waypoints FILE is required (the points the traced point must pass through)")
    _check_json_out(ns.out)
    pts = read_points(ns.waypoints)
    method = "atlas+lm" if ns.method == "auto" else ns.method
    opts = {"starts": ns.starts, "progress": sys.stderr.isatty(), "link": ns.link, "ground": ns.ground}
    if ns.atlas_size is not None:
        opts["atlas_size"] = ns.atlas_size
    res = F.synthesize_family_path(  # agents.synthesize_path's family branch (Bennett with --ground too)
        pts, method, mechanism=family.name, timing=ns.timing, frame=ns.frame, n_solutions=ns.solutions, rng=ns.seed,
        budget=ns.budget, **opts,
    )  # fmt: skip
    print(f"{family.name} {res.method}: {res.message} ({res.nfev} design evaluations, {res.wall_time:.2f} s)")
    for k, sol in enumerate(res.solutions[: max(ns.solutions, 1)]):
        d = sol.design
        angle = dict(zip(family.shape_space.names, family.shape_space.is_angle, strict=True))
        shape = "  ".join(
            f"{n} {np.degrees(v):.6g} deg" if angle[n] else f"{n} {v:.6g}" for n, v in d.shape_dict().items()
        )
        ground = "" if d.default_ground else f" (family link {d.family_link()}), ground link {d.ground}"
        print(f"  [{k}] fit {sol.fit:.3e}  {shape}  scale {d.scale:.6g}  point on link {d.link}{ground}  "
              f"largest link / rho {sol.compactness:.3g}")  # fmt: skip
    if ns.out is not None and res.design is not None:
        contents = design_file.DesignFile(
            design=res.design, task="path", waypoints=pts, theta=res.theta, fit=float(res.fit),
            method=res.method, units=ns.units or None,
        )  # fmt: skip
        design_file.write(ns.out, contents)
        print(f"wrote {ns.out}")
    return 0


def _auto_path(pts, kw: dict, multistart: dict, atlas_size: int | None = None):
    """The auto pipeline (``agents.path_auto``): oconnet+lm, then atlas+lm, when the path prior is shipped; then
    multistart_lm (its first start the best design so far); each stage only while fewer than n_solutions designs
    are solved and the fit still falls. Prints each stage and each stopping decision."""
    from agents import path_auto

    size = {} if atlas_size is None else {"atlas_size": atlas_size}
    return path_auto.synthesize_path_auto(pts, **kw, **multistart, **size)


def _check_json_out(out: Path | None) -> None:
    """``--out`` must name a .json design file; checked before any work is done."""
    if out is not None and out.suffix != ".json":
        raise ValueError(f"--out must end in .json, got {out.name}")


def _write_design(ns: argparse.Namespace, res, waypoints, c99) -> None:
    """The result as a design file (ocon_env.design_file): Bennett-v0 designs live in the normalized frame."""
    import numpy as np

    from agents.problem import default_c99
    from ocon_env import design_file
    from ocon_env.features import waypoint_angles

    if res.batched:
        raise CLIError("--out writes the design of one problem; this target is a batch")
    w = np.asarray(waypoints, dtype=np.float64).reshape(-1, np.shape(waypoints)[-1])
    theta = waypoint_angles(len(w)) if ns.phase == "fixed" else None
    c99 = float(default_c99() if c99 is None else c99)
    contents = design_file.DesignFile(
        design=design_file.bennett_design(res.a12, res.alpha12, c99),
        task="bennett",
        waypoints=w[:, :3],
        theta=theta,
        fit=float(res.fit),
        method=res.method,
        units=f"normalized (a23 c99 = 1, c99 = {c99:.6g})",
    )
    design_file.write(ns.out, contents)
    print(f"wrote {ns.out}")


def _options(items: list[str]) -> dict:
    out = {}
    for item in items:
        if "=" not in item:
            raise CLIError(f"--option needs KEY=VALUE, got {item!r}")
        k, v = item.split("=", 1)
        try:
            out[k.strip().replace("-", "_")] = json.loads(v)
        except json.JSONDecodeError:
            out[k.strip().replace("-", "_")] = v
    return out


def _target(ns):

    from ocon_env import scoring

    if ns.waypoints is not None:
        try:
            w = read_table(ns.waypoints)
        except (OSError, ValueError) as exc:
            raise CLIError(f"cannot read waypoints from {ns.waypoints}: {exc}") from None
        return w, None, ns.c99
    from agents.problem import default_dataset

    if ns.a12 is not None:
        if ns.alpha12 is None:
            raise CLIError("--a12 needs --alpha12")
        c99 = ns.c99 if ns.c99 is not None else float(default_dataset().c99)
        if not 0 < ns.a12 < 1:
            raise CLIError(f"--a12 must lie in (0, 1), got {ns.a12}")
        a12n = float(scoring.a12_to_norm(ns.a12, c99))
        if not scoring.alpha23(a12n, ns.alpha12, c99)[1]:
            raise CLIError(f"a12 = {ns.a12}, alpha12 = {ns.alpha12} fails Gate 1 (|sin alpha12| > a12/a23)")
        return scoring.features(a12n, ns.alpha12, c99, n_waypoints=ns.n_waypoints), (ns.a12, ns.alpha12), c99
    ds = default_dataset()
    split = ds.split(ns.split)
    idx = ns.index if ns.index is not None else [0]
    if min(idx) < 0 or max(idx) >= len(split):
        raise CLIError(f"--index must lie in [0, {len(split) - 1}] for split {ns.split!r}")
    a12n = scoring.a12_to_norm(split.a12[idx], ds.c99)
    w = scoring.features(a12n, split.alpha12[idx], ds.c99, n_waypoints=ns.n_waypoints)
    truth = (split.a12[idx], split.alpha12[idx])
    return (w[0], (float(truth[0][0]), float(truth[1][0])), ds.c99) if len(idx) == 1 else (w, truth, ds.c99)


def _synthesize(ns: argparse.Namespace) -> int:
    import numpy as np

    import agents

    if ns.mechanism != "bennett":
        return _synthesize_family(ns)
    if ns.list:
        for name in agents.methods():
            m = agents.get_method(name)
            print(f"{name:<16} {m.kind:<10} {m.summary}")
        return 0
    _check_json_out(ns.out)
    w, truth, c99 = _target(ns)
    res = agents.synthesize(
        w,
        ns.method,
        rng=ns.seed,
        budget=ns.budget,
        x0=ns.x0,
        c99=c99,
        phase=ns.phase,
        fit_tol=ns.fit_tol,
        **_options(ns.option),
    )
    if ns.out is not None:
        _write_design(ns, res, w, c99)
    if ns.json:
        out = {k: _plain(getattr(res, k)) for k in res.keys()}
        if truth is not None:
            out["true_a12"], out["true_alpha12"] = _plain(truth[0]), _plain(truth[1])
        print(json.dumps(out, indent=1))
        return 0
    if res.batched:
        print(
            f"{res.method}: {int(np.sum(res.success))} of {len(res)} solved (fit <= {ns.fit_tol:g}) in {res.wall_time * 1e3:.2f} ms"
        )
        for i in range(len(res)):
            r = res[i]
            print(f"  [{i}] a12 = {r.a12:.12g}  alpha12 = {r.alpha12:.12g}  fit = {r.fit:.3g}  {r.message}")
        return 0
    print(f"method     {res.method}")
    print(f"a12        {res.a12:.15g}   (raw, a12 + a23 = 1; normalized a12n = {res.a12n:.15g})")
    print(f"alpha12    {res.alpha12:.15g} rad  ({np.degrees(res.alpha12):.10g} deg)")
    if truth is not None:
        print(f"truth      a12 = {truth[0]:.15g}, alpha12 = {truth[1]:.15g}")
    print(f"fit        {res.fit:.3e}   success {res.success}")
    print(f"nfev       {res.nfev}   nit {res.nit}   wall {res.wall_time * 1e3:.3f} ms")
    print(f"message    {res.message}")
    return 0


def _family_target(ns, family):
    """(waypoints, true shape or None, c99) of ``synthesize --mechanism``: a file, or rows of the family's
    default dataset split (exact protocol features of the true shapes)."""
    if ns.a12 is not None or ns.alpha12 is not None or ns.x0 is not None:
        raise CLIError(
            f"--a12, --alpha12 and --x0 are Bennett's parameters; {family.name} takes --waypoints or --index"
        )
    if ns.waypoints is not None:
        try:
            return read_table(ns.waypoints), None, ns.c99
        except (OSError, ValueError) as exc:
            raise CLIError(f"cannot read waypoints from {ns.waypoints}: {exc}") from None
    from ocon_env import family_data
    from ocon_env.protocol import Protocol

    ds = family_data.default(family.name)
    split = ds.split(ns.split)
    idx = ns.index if ns.index is not None else [0]
    if min(idx) < 0 or max(idx) >= len(split):
        raise CLIError(f"--index must lie in [0, {len(split) - 1}] for split {ns.split!r} of {family.name}")
    shapes = split.shape[idx]
    w = Protocol(family, ds.c99).features(shapes, ns.n_waypoints)
    return (w[0], shapes[0], ds.c99) if len(idx) == 1 else (w, shapes, ds.c99)


def _shape_text(family, x) -> str:
    """A shape by its shape_space names (angles in rad and deg)."""
    import numpy as np

    s = family.shape_space
    return "  ".join(
        f"{n} = {v:.12g} rad ({np.degrees(v):.8g} deg)" if ang else f"{n} = {v:.12g}"
        for n, v, ang in zip(s.names, np.asarray(x, dtype=np.float64), s.is_angle, strict=True)
    )


def _write_family_design(ns: argparse.Namespace, res, family, waypoints, c99: float) -> None:
    """A family's paper-task result as a design file: the placed linkage whose protocol point, at the paper's
    input angles, lands in the waypoints' normalized frame (scale 1 / (unit length c99), base = world)."""
    import numpy as np

    from ocon_env import design_file
    from ocon_env.features import waypoint_angles
    from ocon_env.placed import PlacedLinkage

    if res.batched:
        raise CLIError("--out writes the design of one problem; this target is a batch")
    x = np.asarray(res.x, dtype=np.float64)
    w = np.asarray(waypoints, dtype=np.float64).reshape(-1, np.shape(waypoints)[-1])
    placed = PlacedLinkage(
        family.name,
        x,
        scale=1.0 / (float(family.unit_length(x)) * c99),
        point=family.protocol_point,
        link=family.coupler_link,
    )
    contents = design_file.DesignFile(
        design=placed,
        task="bennett",
        waypoints=w[:, :3],
        theta=waypoint_angles(len(w)),
        fit=float(res.fit),
        method=res.method,
        units=f"normalized (unit length c99 = 1, c99 = {c99:.6g})",
    )
    design_file.write(ns.out, contents)
    print(f"wrote {ns.out}")


def _family_c99(family, c99):
    if c99 is not None:
        return float(c99)
    from ocon_env import family_data

    return float(family_data.default(family.name).c99)


def _synthesize_family(ns: argparse.Namespace) -> int:
    """``synthesize --mechanism NAME`` for a family other than Bennett (the paper's task, fixed phase)."""
    import numpy as np

    import agents
    from ocon_env import mechanisms

    try:
        family = mechanisms.get(ns.mechanism)
    except ValueError as exc:
        raise CLIError(str(exc)) from None
    if ns.list:
        for name in agents.methods(mechanism=family.name):
            m = agents.get_method(name, mechanism=family.name)
            print(f"{name:<16} {m.kind:<10} {m.summary}")
        return 0
    _check_json_out(ns.out)
    w, truth, c99 = _family_target(ns, family)
    c99 = _family_c99(family, c99)
    res = agents.synthesize(
        w, ns.method, rng=ns.seed, budget=ns.budget, c99=c99, phase=ns.phase, fit_tol=ns.fit_tol,
        mechanism=family.name, **_options(ns.option),
    )  # fmt: skip
    if ns.out is not None:
        _write_family_design(ns, res, family, w, c99)
    if ns.json:
        out = {k: _plain(getattr(res, k)) for k in res.keys()}
        out["shape_names"] = list(family.shape_space.names)
        if truth is not None:
            out["true_x"] = _plain(truth)
        print(json.dumps(out, indent=1))
        return 0
    if res.batched:
        print(
            f"{family.name} {res.method}: {int(np.sum(res.success))} of {len(res)} solved (fit <= {ns.fit_tol:g}) "
            f"in {res.wall_time * 1e3:.2f} ms"
        )
        for i in range(len(res)):
            r = res[i]
            print(f"  [{i}] {_shape_text(family, r.x)}  fit = {r.fit:.3g}  {r.message}")
        return 0
    print(f"mechanism  {family.name}")
    print(f"method     {res.method}")
    print(f"shape      {_shape_text(family, res.x)}")
    if truth is not None:
        print(f"truth      {_shape_text(family, truth)}")
    print(f"fit        {res.fit:.3e}   success {res.success}")
    print(f"nfev       {res.nfev}   nit {res.nit}   wall {res.wall_time * 1e3:.3f} ms")
    print(f"message    {res.message}")
    return 0


def _plain(v):
    import numpy as np

    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    return v
