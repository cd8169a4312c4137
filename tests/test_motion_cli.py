"""The motion task's design file (round trip, refusals, the shared checker, an independent D-H check) and
``ocon synthesize-motion`` end to end on small pose files (good and bad)."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from agents.motion import synthesize_motion
from agents.motion_poses import pose_error, rotation_angles
from agents.motion_problems import make_problem
from ocon_cli.main import main
from ocon_env import design_file

CHECKER = Path(__file__).resolve().parents[2] / "shared" / "tools" / "check_design_file.py"
SOLVED = 1e-9  # agents.result.SUCCESS_FIT: every exact problem below is solved to ~1e-13 (measured), 4 digits under
# The shared checker measures rotations by arccos((tr - 1) / 2): one ulp of the trace near 3 (4.4e-16) is an
# angle of sqrt(4.4e-16) = 2.1e-8, so a rotation exact to round-off reads up to ~5e-8 there (measured 3e-8 to
# 4.7e-8 on solved files) against its 1e-8 bar; 1e-7 allows ~50 ulps of trace round-off and nothing more.
ARCCOS_FLOOR = 1e-7


def _solved(seed: int, n: int, mechanism: str = "bennett", method: str = "analytic"):
    prob = make_problem(seed, n, mechanism=mechanism)
    res = synthesize_motion(prob.poses, method=method, mechanism=mechanism, **({"rng": 0} if method == "lm" else {}))
    assert res.success, res.message
    return prob, res


def _file(prob, res, units="mm"):
    theta = res.joints[:, res.design.input_joint]
    return design_file.motion_design(
        res.design, res.frame, prob.poses, theta, fit=res.error, method=res.method, units=units
    )


def _dh(theta, d, a, alpha):
    ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
    return np.array([[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st], [0, sa, ca, d], [0, 0, 0, 1.0]])


def independent_check(doc: dict) -> tuple[float, float, float]:
    """(loop residual / size, worst position error / rms radius, worst rotation angle): the file's own D-H
    rows, base, joints and body frame multiplied out here, nothing of ocon_env's kinematics."""
    rows = np.asarray(doc["design"]["dh"], float)
    a, alpha, d = rows.T
    base = np.eye(4)
    base[:3, :3], base[:3, 3] = doc["design"]["base"]["rotation"], doc["design"]["base"]["translation"]
    link, body = doc["design"]["coupler"]["link"], np.asarray(doc["design"]["coupler"]["frame"])
    poses = np.asarray(doc["poses"])
    size = max(np.abs(a).max(), np.abs(d).max())
    loop, got = 0.0, []
    for q in np.asarray(doc["joints"]):
        frames = [np.eye(4)]
        for j in range(len(q)):
            frames.append(frames[-1] @ _dh(q[j], d[j], a[j], alpha[j]))
        loop = max(loop, np.abs(frames[-1] - np.eye(4)).max() / size)
        got.append(base @ frames[link] @ body)
    got = np.array(got)
    p = poses[:, :3, 3]
    rho = np.sqrt(((p - p.mean(0)) ** 2).sum(1).mean())
    pos = np.linalg.norm(got[:, :3, 3] - p, axis=1).max() / rho
    return loop, pos, float(rotation_angles(poses[:, :3, :3], got[:, :3, :3]).max())


def run_checker(path) -> tuple[int, dict]:
    proc = subprocess.run([sys.executable, str(CHECKER), str(path)], capture_output=True, text=True, timeout=60)
    figures = dict(re.findall(r"(loop|mobility|position|rotation) ([-+.0-9e]+)", proc.stdout))
    assert set(figures) == {"loop", "mobility", "position", "rotation"}, proc.stdout + proc.stderr
    return proc.returncode, {k: float(v) for k, v in figures.items()}


def assert_checker_accepts(path) -> None:
    """The shared checker's verdict: exit 0, or a failure that is its arccos floor alone (see ARCCOS_FLOOR).

    The checker lives beside the checkout (../shared/tools), not in it: where a clone has no ../shared the
    test skips at this point, after the project's own plain D-H check above it has passed (the same facts)."""
    if not CHECKER.exists():
        pytest.skip(f"no ../shared beside this checkout ({CHECKER}); the test's own D-H check passed")
    code, fig = run_checker(path)
    assert fig["mobility"] == 1 and fig["loop"] <= 1e-8 and fig["position"] <= 1e-8, fig
    assert code == 0 or fig["rotation"] <= ARCCOS_FLOOR, fig


@pytest.mark.parametrize(
    "seed, n, mechanism, method",
    [(1, 3, "bennett", "analytic"), (2, 5, "bennett", "lm"), (1, 4, "goldberg5r", "lm")],
    ids=["bennett-analytic", "bennett-lm", "goldberg5r-lm"],
)
def test_motion_design_file_round_trip(tmp_path, seed, n, mechanism, method):
    prob, res = _solved(seed, n, mechanism, method)
    path = design_file.write(tmp_path / "m.json", _file(prob, res))
    back = design_file.read(path)
    assert back.task == "motion" and back.mechanism == mechanism and back.units == "mm"
    assert back.design == res.design.__class__(
        res.design.mechanism, res.design.shape, res.design.scale, res.frame[:3, 3] / res.design.scale,
        res.design.rotation, res.design.translation, res.design.link,
    )  # fmt: skip
    np.testing.assert_array_equal(back.poses, prob.poses)  # JSON keeps every float's repr
    np.testing.assert_array_equal(back.frame, res.frame)
    # the body's poses recomputed from the file: the synthesis's error up to round-off (~1e-15)
    assert abs(back.pose_error() - res.error) <= 1e-12
    assert back.pose_error() <= SOLVED
    doc = json.loads(path.read_text())
    assert "waypoints" in doc and doc["waypoints"] is None and "point" not in doc["design"]["coupler"]
    loop, pos, rot = independent_check(doc)
    assert loop <= 1e-12 and pos <= SOLVED and rot <= SOLVED, (loop, pos, rot)  # round-off: ~1e-15 .. 1e-13
    assert_checker_accepts(path)


def test_motion_design_file_refuses_what_disagrees(tmp_path):
    prob, res = _solved(1, 3)
    good = _file(prob, res).to_dict()

    def refused(doc, match):
        path = tmp_path / "bad.json"
        path.write_text(json.dumps(doc))
        with pytest.raises(ValueError, match=match):
            design_file.read(path)

    moved = json.loads(json.dumps(good))
    moved["poses"][1][0][3] += 1e-3 * prob.design.scale  # one pose moved: its error is far above the stored fit
    refused(moved, "miss the stored poses")
    skew = json.loads(json.dumps(good))
    skew["design"]["coupler"]["frame"][0][0] = 2.0
    refused(skew, "rigid")
    wrong = json.loads(json.dumps(good))
    wrong["joints"][0][2] += 1e-3
    refused(wrong, "close the loop|disagree")
    short = json.loads(json.dumps(good))
    short["theta"] = short["theta"][:2]
    refused(short, "one angle per pose")
    with pytest.raises(ValueError, match="poses, not waypoints"):
        design_file.DesignFile(
            design=res.design, task="motion", poses=prob.poses, frame=res.frame, waypoints=np.zeros((3, 3)),
            theta=np.zeros(3),
        )  # fmt: skip
    with pytest.raises(ValueError, match="belong to the motion task"):
        design_file.DesignFile(design=res.design, task="path", poses=prob.poses)


def test_existing_design_files_still_read(tmp_path):
    f = design_file.family_design("goldberg5r", [1.2, 0.5, 0.7], scale=100.0, units="mm")
    back = design_file.read(design_file.write(tmp_path / "g.json", f))
    assert back.task == "path" and back.poses is None and back.frame is None and back.pose_error() is None
    np.testing.assert_allclose(back.waypoints, f.waypoints, rtol=0, atol=0)


def _write_quaternions(path, poses, header=True):
    from scipy.spatial.transform import Rotation

    q = Rotation.from_matrix(poses[:, :3, :3]).as_quat(scalar_first=True)
    np.savetxt(path, np.c_[poses[:, :3, 3], q], delimiter=",", header="x,y,z,qw,qx,qy,qz" if header else "",
               comments="")  # fmt: skip


@pytest.mark.parametrize("layout", ["quaternion-csv", "matrix-txt"])
def test_cli_end_to_end(tmp_path, capsys, layout):
    prob = make_problem(3, 3)
    if layout == "quaternion-csv":
        src = tmp_path / "poses.csv"
        _write_quaternions(src, prob.poses)
    else:
        src = tmp_path / "poses.txt"
        np.savetxt(src, prob.poses[:, :3, :].reshape(3, 12))
    out = tmp_path / "d.json"
    assert main(["synthesize-motion", "--poses", str(src), "--units", "mm", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "a12 = " in text and "alpha12 = " in text and "success True" in text and f"wrote {out}" in text
    assert len(re.findall(r"^\s+\d\s+[.0-9]+\s+[.0-9e+-]+\s+[.0-9e+-]+$", text, re.M)) == 3  # one row per pose
    back = design_file.read(out)
    assert back.units == "mm" and back.method == "analytic"
    # the quaternion file holds ~16 digits per entry: the poses differ from the generator's by ~1e-16
    assert pose_error(prob.poses, back.body_poses()) <= SOLVED
    assert_checker_accepts(out)


def test_cli_lm_goldberg(tmp_path, capsys):
    prob = make_problem(1, 4, mechanism="goldberg5r")
    src = tmp_path / "poses.csv"
    _write_quaternions(src, prob.poses, header=False)
    out = tmp_path / "g.json"
    args = ["synthesize-motion", "--poses", str(src), "--method", "lm", "--mechanism", "goldberg5r", "--out", str(out)]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert all(f"{k} = " in text for k in ("beta", "alpha", "gamma")) and "success True" in text
    assert design_file.read(out).mechanism == "goldberg5r"


@pytest.mark.parametrize(
    "content, match",
    [
        ("1,2,3\n4,5,6\n7,8,9\n", "7 numbers .* or 12"),
        ("x,y,z,qw,qx,qy,qz\n", "no poses"),
        ("0,0,0,1,0,0,0\n1,0,0,1,0,0,0\n", "at least 3 poses"),
        ("0,0,0,1,0,0,0\n1,0,0,2,0,0,0\n0,1,0,1,0,0,0\n", "unit quaternions"),
        ("0,0,0,1,0,0,0\n1,0,0,1,0,0,zero\n0,1,0,1,0,0,0\n", "not a table of numbers"),
        ("1 0 0 0 0 1 0 0 0 0 2 0\n" * 3, "rigid"),
        ("0,0,0,1,0,0,0\n1,0,0,1,0,0\n0,1,0,1,0,0,0\n", "as many numbers"),
    ],
    ids=["three-columns", "header-only", "two-poses", "bad-quaternion", "not-a-number", "not-rigid", "ragged"],
)
def test_cli_bad_files(tmp_path, capsys, content, match):
    src = tmp_path / "bad.csv"
    src.write_text(content)
    assert main(["synthesize-motion", "--poses", str(src)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and re.search(match, err), err
    assert "bad.csv" in err


def test_cli_missing_file_and_bad_out(tmp_path, capsys):
    assert main(["synthesize-motion", "--poses", str(tmp_path / "none.csv")]) == 2
    assert "no file" in capsys.readouterr().err
    src = tmp_path / "p.npy"
    src.write_bytes(b"")
    assert main(["synthesize-motion", "--poses", str(src)]) == 2
    assert ".csv or .txt" in capsys.readouterr().err
    assert main(["synthesize-motion", "--poses", str(src), "--out", str(tmp_path / "d.txt")]) == 2
    assert "--out must end in .json" in capsys.readouterr().err


def test_show_and_export_a_motion_design(tmp_path, capsys):
    """ocon show draws the target poses' frames and the moving body frame; ocon export writes the body as the
    site ``body``, which MuJoCo's forward kinematics puts on our body pose (same D-H product twice in float64,
    a few ulps of the design's size: 1e-12 relative)."""
    prob, res = _solved(1, 4, "goldberg5r", "lm")
    path = design_file.write(tmp_path / "g.json", _file(prob, res, units=None))
    pytest.importorskip("plotly")
    from ocon_viz.html import figure

    contents = design_file.read(path)
    fig = figure(contents, n_frames=4)
    names = [t.name for t in fig.data]
    assert {"target pose x", "target pose y", "target pose z", "body x", "body y", "body z"} <= set(names)
    assert all(len(f.data) == len(fig.frames[0].data) for f in fig.frames)  # the body moves in every frame
    assert main(["show", str(path), "--out", str(tmp_path / "g.png")]) == 0
    assert (tmp_path / "g.png").stat().st_size > 0
    mujoco = pytest.importorskip("mujoco")
    out = tmp_path / "g.xml"
    assert main(["export", str(path), "--mjcf", str(out)]) == 0
    capsys.readouterr()
    model = mujoco.MjModel.from_xml_path(str(out))
    data = mujoco.MjData(model)
    site = model.site("body").id
    p = contents.placed
    size = float(np.abs(p.dh()[:, [0, 2]]).max())
    for t in np.linspace(0.0, 2.0 * np.pi, 7):
        data.qpos[:] = p.joint_angles(t)[: model.nq]
        mujoco.mj_forward(model, data)
        want = p.link_frames(t)[p.link] @ contents.frame
        assert np.abs(data.site_xpos[site] - want[:3, 3]).max() <= 1e-12 * size
        assert np.abs(data.site_xmat[site].reshape(3, 3) - want[:3, :3]).max() <= 1e-12
