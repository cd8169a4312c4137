"""``ocon synthesize-motion``: a linkage whose link carries a rigid body through your poses (agents.synthesize_motion).

Registration imports nothing heavy (not numpy): ``ocon synthesize-motion --help`` stays fast.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from .tables import read_table

HELP = "find a linkage one of whose links carries a body through your poses (your frame, your units)"


def register(sub) -> None:
    p = sub.add_parser(
        "synthesize-motion",
        help=HELP,
        description="Motion synthesis (agents.synthesize_motion): N >= 3 poses of a rigid body in your own frame "
        "and units, one a row of a .csv / .txt (comma or whitespace separated; a header line is skipped): "
        "either x, y, z, qw, qx, qy, qz (position and unit quaternion, scalar first) or 12 numbers, the 3 x 4 "
        "matrix [R | p] row-major. Prints the design (shape by its names, scale, the body's link), the pose "
        "error (rms position / the poses' rms radius + rms rotation angle in rad) and each pose's errors, and "
        "writes the design file (task motion) for `ocon show` / `ocon export`.",
    )
    p.add_argument("--poses", type=Path, required=True, help="poses file (.csv or .txt), (N, 7) or (N, 12)")
    # no argparse choices: the registry's motion names (agents.motion.MOTION_METHODS) would import numpy here
    p.add_argument("--method", default="analytic", help="analytic: Bennett's closed form, exactly 3 poses "
                   "(default); lm: least squares from several starts, any N >= 3; multistart_lm, de, cma: search "
                   "baselines polished by lm; oconnet+lm: the learned prior's hypotheses refined by lm (slower and "
                   "less reliable than lm: benchmarks/results/motion/prior.md)")  # fmt: skip
    p.add_argument("--mechanism", default="bennett", help="the family (ocon_env.mechanisms.names(); default "
                   "bennett); another family takes --method lm")  # fmt: skip
    p.add_argument("--seed", type=int, default=0, help="rng seed of lm's random starts (default: 0)")
    p.add_argument("--units", default=None, help="the poses' length unit (mm, m, in, ...), stored in the design file")
    p.add_argument("--out", type=Path, default=None, help="write the design file here (.json)")
    p.set_defaults(handler=_synthesize_motion)


def read_poses(path: Path):
    """(N, 4, 4) rigid poses from a poses file (the command's description); one-line ``ValueError``s."""
    import numpy as np

    from .motion_poses import as_poses

    if path.suffix.lower() not in (".csv", ".txt"):
        raise ValueError(f"{path}: poses must be a .csv or .txt file, got {path.suffix or 'no suffix'}")
    rows = read_table(path)
    if rows.size == 0:
        raise ValueError(f"{path}: no poses in the file")
    if rows.ndim != 2 or rows.shape[1] not in (7, 12):
        raise ValueError(
            f"{path}: a pose is a row of 7 numbers (x, y, z, qw, qx, qy, qz) or 12 (3 x 4 [R | p] row-major); "
            f"got {rows.shape[1]} a row"
        )
    if rows.shape[1] == 12:
        m = np.zeros((len(rows), 4, 4))
        m[:, :3, :] = rows.reshape(-1, 3, 4)
        m[:, 3, 3] = 1.0
        rows = m
    try:
        return as_poses(rows)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None


def pose_errors(target, got, scale: float):
    """Per pose: (position error / the poses' rms radius, rotation error in rad), each (N,)."""
    import numpy as np

    from .motion_poses import rotation_angles

    pos = np.linalg.norm(target[:, :3, 3] - got[:, :3, 3], axis=1) / scale
    return pos, rotation_angles(target[:, :3, :3], got[:, :3, :3])


def _synthesize_motion(ns: argparse.Namespace) -> int:
    import numpy as np

    from ocon_env import design_file

    from .motion import synthesize_motion
    from .motion_poses import length_scale

    if ns.out is not None and ns.out.suffix != ".json":
        raise ValueError(f"--out must end in .json, got {ns.out.name}")
    poses = read_poses(ns.poses)
    options = {"rng": ns.seed} if ns.method == "lm" else {}
    res = synthesize_motion(poses, method=ns.method, mechanism=ns.mechanism, **options)
    d = res.design
    unit = f" {ns.units}" if ns.units else ""
    print(f"{d.mechanism} {res.method}: {res.message} ({res.nfev} evaluations, {res.wall_time:.2f} s)")
    print("shape      " + "  ".join(f"{k} = {v:.12g}" for k, v in d.shape_dict().items()))
    print(f"scale      {d.scale:.12g}{unit} per normalized unit; the body rides on link {d.link}")
    print(f"pose error {res.error:.3e}   success {res.success}   ({len(res.solutions)} distinct solution(s))")
    theta = res.joints[:, d.input_joint]
    got = d.link_frames(theta)[:, d.link] @ res.frame
    pos, rot = pose_errors(poses, got, length_scale(poses))
    print("pose  theta (rad)     position / rms radius   rotation (rad)")
    for i, (t, e, r) in enumerate(zip(theta, pos, rot, strict=True)):
        print(f"{i:>4}  {float(np.mod(t, 2 * np.pi)):<15.12f} {e:<23.3e} {r:.3e}")
    if ns.out is not None:
        f = design_file.motion_design(d, res.frame, poses, theta, fit=res.error, method=res.method, units=ns.units)
        design_file.write(ns.out, f)
        print(f"wrote {ns.out}")
    return 0
