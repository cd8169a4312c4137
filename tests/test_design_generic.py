"""The placed linkage of any family (ocon_env.placed), its design files, views and MuJoCo export: Goldberg 5R
written, read back and checked independently; the generic type agrees with Bennett's path Design."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from dh_oracle import textbook_frames

from ocon_cli.main import main as ocon
from ocon_env import design_file, mechanisms
from ocon_env.path import Design, rotation_matrix
from ocon_env.placed import PlacedLinkage, as_placed

# DESIGN.md section 13's independent checker lives beside the repository (../shared), not in it
CHECKER = Path(__file__).resolve().parents[2] / "shared" / "tools" / "check_design_file.py"
SHAPE = np.radians([70.0, 30.0, 45.0])  # (beta, alpha, gamma): a = 0.53, c = 0.75, b = 1


def _goldberg(scale: float = 1.0, link: int | None = None) -> design_file.DesignFile:
    return design_file.family_design(
        "goldberg5r",
        SHAPE,
        scale=scale,
        point=[0.2, -0.1, 0.3],
        link=link,
        rotation=rotation_matrix([0.3, -0.5, 0.9]),
        translation=[0.5 * scale, 0.0, 0.1 * scale],
        units="mm",
    )


def _bennett() -> Design:
    return Design(
        a12=0.3,
        alpha12=np.radians(20.0),
        scale=120.0,
        point=[-0.2, 0.3, 0.1],
        rotation=rotation_matrix([0.3, -0.5, 0.9]),
        translation=[60.0, 0.0, 12.0],
    )


def _rho(p: PlacedLinkage) -> float:
    c = p.trace(np.linspace(0.0, 2.0 * np.pi, 64, endpoint=False))
    return float(np.sqrt(np.mean(np.sum((c - c.mean(0)) ** 2, -1))))


@pytest.fixture()
def goldberg_path(tmp_path):
    return design_file.write(tmp_path / "g.json", _goldberg(scale=100.0))


# -- the generic type -------------------------------------------------------------------------------------


def test_generic_type_agrees_with_bennetts_path_design():
    """Bennett's closed-form curve, velocity and joint points against the generic D-H product of the same
    linkage: float64 round-off of a four-transform product, ~1e-16 of the size (scale 120 here), so
    1e-12 relative; a wrong frame, sign or scale is off by O(1)."""
    d = _bennett()
    p = as_placed(d)
    theta = np.linspace(0.0, 2.0 * np.pi, 37)
    size = d.scale
    assert p.mechanism == "bennett" and p.link == 2 and p.input_joint == 0
    np.testing.assert_array_equal(p.dh(), np.asarray(d.dh_table()))  # the same product, element by element
    np.testing.assert_allclose(p.trace(theta), d.trace(theta), rtol=0, atol=1e-12 * size)
    np.testing.assert_allclose(p.velocity(theta), d.velocity(theta), rtol=0, atol=1e-12 * size)
    np.testing.assert_allclose(p.joint_points(theta), d.joints(theta), rtol=0, atol=1e-12 * size)
    frames = p.link_frames(theta)
    np.testing.assert_allclose(frames[:, -1], frames[:, 0], rtol=0, atol=1e-12 * size)  # the loop closes
    assert p.to_bennett() == d
    with pytest.raises(ValueError, match="only a Bennett linkage"):
        as_placed(_goldberg().design).to_bennett()


def test_world_frames_are_the_families_frames_placed():
    """link_frames / trace are base @ S(F_k): checked against the textbook D-H product of the world rows."""
    p = _goldberg(scale=100.0).placed
    theta = np.linspace(0.0, 2.0 * np.pi, 11)
    joints = p.joint_angles(theta)
    assert joints.shape == (11, 5)
    np.testing.assert_array_equal(joints[:, 1], theta)  # the input is joint 2
    for k, q in enumerate(joints):
        want = textbook_frames(q, p.dh(), p.base())
        # float64 products of five transforms at size ~100: ~1e-13 absolute; 1e-12 relative
        np.testing.assert_allclose(p.link_frames(theta[k]), np.stack(want), rtol=0, atol=1e-12 * 100.0)
        point = want[p.link] @ np.r_[p.scale * p.point, 1.0]
        np.testing.assert_allclose(p.trace(theta[k]), point[:3], rtol=0, atol=1e-12 * 100.0)


def test_nearest_phases_recover_the_input_angles():
    """A file without theta: each waypoint's nearest curve point is found again (Gauss-Newton to round-off;
    the curve's speed is >= ~0.2 of its size per radian, so 1e-9 rad is far above the ~1e-14 reached)."""
    f = _goldberg(scale=100.0)
    got = f.placed.phases(f.waypoints)
    assert np.abs(np.angle(np.exp(1j * (got - f.theta)))).max() <= 1e-9


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(shape=[1.0, 1.0, 0.5]), "not a feasible"),  # beta = alpha: Bennett A folds
        (dict(shape=[1.0, 0.5]), r"shape \(\.\.\., 3\)"),
        (dict(scale=0.0), "scale must be"),
        (dict(link=5), "link must be"),
        (dict(link=0), "link must be"),
        (dict(point=[0.0, 1.0]), "point must have shape"),
        (dict(rotation=np.diag([1.0, 1.0, -1.0])), "proper rotation"),
        (dict(mechanism="watt"), "unknown mechanism 'watt'"),
    ],
)
def test_bad_placed_linkages_are_refused(kwargs, message):
    args = dict(mechanism="goldberg5r", shape=SHAPE) | kwargs
    with pytest.raises(ValueError, match=message):
        PlacedLinkage(**args)


# -- design files ---------------------------------------------------------------------------------------------


def test_goldberg_file_round_trip_is_exact(goldberg_path):
    back = design_file.read(goldberg_path)
    want = _goldberg(scale=100.0)
    assert back.mechanism == "goldberg5r"
    assert isinstance(back.design, PlacedLinkage) and back.design == want.design
    np.testing.assert_array_equal(back.waypoints, want.waypoints)
    np.testing.assert_array_equal(back.theta, want.theta)
    doc = json.loads(goldberg_path.read_text())
    assert doc["version"] == 2 and doc["mechanism"] == "goldberg5r"
    assert set(doc["design"]["shape"]) == {"beta", "alpha", "gamma", "scale", "point"}
    assert len(doc["design"]["dh"]) == 5 and doc["design"]["coupler"]["link"] == 3


def test_goldberg_file_passes_the_shared_checker(goldberg_path, tmp_path):
    """../shared/tools/check_design_file.py (numpy and a plain D-H product only) accepts what we write."""
    if not CHECKER.exists():
        pytest.skip(f"no ../shared beside this checkout ({CHECKER}); the plain D-H test below checks the same facts")
    other = design_file.write(tmp_path / "g_link2.json", _goldberg(scale=3.0, link=2))  # a point on another link
    d = _bennett()
    theta = np.radians([0.0, 50.0, 120.0, 190.0])
    bennett = design_file.write(
        tmp_path / "b.json", design_file.DesignFile(design=d, waypoints=d.trace(theta), theta=theta)
    )
    files = [str(goldberg_path), str(other), str(bennett)]
    run = subprocess.run([sys.executable, str(CHECKER), *files], capture_output=True, text=True)
    assert run.returncode == 0, run.stdout + run.stderr
    assert run.stdout.count(": ok:") == 3


@pytest.mark.parametrize("scale", [1.0, 250.0])
def test_goldberg_file_checks_with_a_plain_dh_product(tmp_path, scale):
    """The facts the shared checker checks, recomputed from the JSON alone with the tests' own textbook D-H
    oracle: five joints per waypoint close the loop, base @ F_k @ point lands on the waypoint, and the
    closure Jacobian has nullity 1. Bounds: float64 products of five transforms, relative to the size:
    ~1e-15; 1e-12 fails any wrong angle or row."""
    path = design_file.write(tmp_path / "g.json", _goldberg(scale))
    doc = json.loads(path.read_text())
    rows = np.asarray(doc["design"]["dh"])
    base = np.eye(4)
    base[:3, :3], base[:3, 3] = doc["design"]["base"]["rotation"], doc["design"]["base"]["translation"]
    link, point = doc["design"]["coupler"]["link"], np.r_[doc["design"]["coupler"]["point"], 1.0]
    joints, waypoints = np.asarray(doc["joints"]), np.asarray(doc["waypoints"])
    assert joints.shape == (len(waypoints), 5)
    for q, w in zip(joints, waypoints, strict=True):
        frames = textbook_frames(q, rows, base)
        assert np.abs(np.linalg.inv(base) @ frames[-1] - np.eye(4)).max() <= 1e-12 * max(1.0, scale)
        assert np.linalg.norm((frames[link] @ point)[:3] - w) <= 1e-12 * scale
    # mobility: the 12 x 5 closure Jacobian by central differences (h = 1e-6: error ~h^2 = 1e-12) has one
    # singular value at round-off / h (~1e-10) and four of O(size); 1e-6 of the largest separates them
    h, q0 = 1e-6, joints[0]
    cols = []
    for j in range(5):
        e = np.zeros(5)
        e[j] = h
        plus, minus = (
            textbook_frames(q0 + e, rows / [scale, 1, scale])[-1],
            textbook_frames(q0 - e, rows / [scale, 1, scale])[-1],
        )
        cols.append((plus[:3] - minus[:3]).ravel() / (2 * h))
    s = np.linalg.svd(np.stack(cols, 1), compute_uv=False)
    assert int(np.sum(s < 1e-6 * s[0])) == 1


def _edit(doc: dict, path: str, value) -> None:
    *keys, last = path.split(".")
    for k in keys:
        doc = doc[int(k)] if k.isdigit() else doc[k]
    doc[int(last) if last.isdigit() else last] = value


@pytest.mark.parametrize(
    "path, value, message",
    [
        ("design.dh.2.0", 0.5, "disagrees with design.shape"),
        ("design.dh", [[1.0, 0.1, 0.0]] * 4, "must hold 5 rows"),
        ("design.coupler.point", [0.0, 0.0, 0.0], "coupler.point disagrees"),
        ("design.coupler.link", 5, "link must be"),
        ("design.shape.beta", 0.5235987755982988, "not a feasible"),  # beta = alpha: Bennett A folds
        ("design.shape", {"beta": 1.2, "alpha": 0.5, "scale": 1.0, "point": [0, 0, 0]}, "missing gamma"),
        ("joints.1.2", 0.3, "do not close the loop"),
        ("joints", [[0.0] * 5], "one row of 5 angles per waypoint"),
        ("mechanism", "bennett", "design.shape of a bennett linkage must hold a12, alpha12"),
    ],
)
def test_bad_goldberg_files_are_one_line_errors(goldberg_path, capsys, path, value, message):
    doc = json.loads(goldberg_path.read_text())
    _edit(doc, path, value)
    goldberg_path.write_text(json.dumps(doc))
    with pytest.raises(ValueError, match=message):
        design_file.read(goldberg_path)
    assert ocon(["export", str(goldberg_path), "--mjcf", str(goldberg_path.with_suffix(".xml"))]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("ocon export: error:")


def test_joints_that_disagree_with_theta_are_refused(goldberg_path):
    """Joints of another input angle close the loop but are not the family's angles at the stored theta."""
    doc = json.loads(goldberg_path.read_text())
    doc["joints"][0] = as_placed(design_file.read(goldberg_path).design).joint_angles(0.5).tolist()
    goldberg_path.write_text(json.dumps(doc))
    with pytest.raises(ValueError, match="disagree with the family's joint angles at theta"):
        design_file.read(goldberg_path)


def test_bennett_files_go_through_the_generic_writer_unchanged(tmp_path):
    """A Bennett design written from a path Design or from the generic type is the same document, and
    reads back as the path Design; its joints are checked like any family's."""
    d = _bennett()
    w = d.trace(np.radians([0.0, 50.0, 120.0, 190.0]))
    theta = np.radians([0.0, 50.0, 120.0, 190.0])
    a = design_file.DesignFile(design=d, waypoints=w, theta=theta, units="mm").to_dict()
    b = design_file.DesignFile(design=as_placed(d), waypoints=w, theta=theta, units="mm").to_dict()
    assert a == b
    path = tmp_path / "b.json"
    path.write_text(json.dumps(a))
    assert design_file.read(path).design == d
    a["joints"][2][1] += 1e-6  # one joint moved: the loop opens by ~1e-6 of the size
    path.write_text(json.dumps(a))
    with pytest.raises(ValueError, match="do not close the loop"):
        design_file.read(path)
    with pytest.raises(ValueError, match="disagrees with the design's family"):
        design_file.DesignFile(design=d, mechanism="goldberg5r")


def test_the_shipped_bennett_example_still_loads_and_checks():
    """examples/example_design.json (version 2, written before the generic type) loads, joints and all."""
    root = Path(__file__).resolve().parents[1]
    contents = design_file.read(root / "examples" / "example_design.json")
    assert isinstance(contents.design, Design) and contents.mechanism == "bennett"


# -- views ------------------------------------------------------------------------------------------------------


def test_show_builds_a_goldberg_design_from_a_shape(tmp_path, capsys):
    """`ocon show --mechanism goldberg5r --shape ...`: the design file beside the page, five links drawn,
    the slider named after the input joint theta2; `ocon export` takes the file (millimetres -> metres)."""
    pytest.importorskip("plotly")
    page = tmp_path / "g.html"
    args = ["show", "--mechanism", "goldberg5r", "--shape", "70,30,45", "--degrees", "--scale", "100"]
    assert ocon([*args, "--units", "mm", "--out", str(page)]) == 0
    contents = design_file.read(tmp_path / "g.json")
    np.testing.assert_allclose(contents.design.shape, SHAPE, rtol=1e-15)  # degrees -> radians, one rounding
    html = page.read_text()
    for name in ("link 12", "link 23", "link 34", "link 45", "link 51", "coupler (link 34)", "Goldberg 5R"):
        assert name in html
    assert "theta2 = " in html and html.count('"name":"71"') == 1
    capsys.readouterr()
    assert ocon(["export", str(tmp_path / "g.json"), "--mjcf", str(tmp_path / "g.xml")]) == 0
    assert "0.001 m per world unit" in capsys.readouterr().out
    assert ocon(["show", "--mechanism", "goldberg5r", "--shape", "1,2"]) == 2
    assert "takes 3 numbers (beta,alpha,gamma)" in capsys.readouterr().err
    assert ocon(["show", str(tmp_path / "g.json"), "--shape", "1,2,3"]) == 2
    assert ocon(["show", "--shape", "1,2,3"]) == 2


def test_goldberg_png_and_gif(goldberg_path, tmp_path):
    from PIL import Image

    png, gif = tmp_path / "g.png", tmp_path / "g.gif"
    assert ocon(["show", str(goldberg_path), "--out", str(png), "--theta", "1.0"]) == 0
    assert ocon(["show", str(goldberg_path), "--out", str(gif), "--frames", "3"]) == 0
    assert Image.open(png).size[0] > 100
    with Image.open(gif) as im:
        assert im.n_frames == 3


def test_goldberg_page_draws_in_headless_chromium_offline(goldberg_path, tmp_path):
    """As Bennett's viewer test: no console errors, no request beyond the file, the WebGL scene drawn."""
    pytest.importorskip("plotly")
    pytest.importorskip("playwright.sync_api", reason="playwright is in the dev extra")
    from PIL import Image

    from ocon_viz import browser

    if browser.chromium() is None:
        pytest.skip("no Chromium on PATH (Debian package 'chromium'; .ci/run installs it where it can)")
    page_file = tmp_path / "g.html"
    assert ocon(["show", str(goldberg_path), "--out", str(page_file)]) == 0
    load = browser.screenshot(page_file, tmp_path / "shot.png")
    assert load.errors == []
    assert load.remote_requests == []
    pixels = np.asarray(Image.open(load.screenshot).convert("L"), dtype=float)
    scene = pixels[200:650, 250:750]  # the 3-D scene's area in the 1000 x 800 page
    assert np.mean(scene < 100) > 0.002  # dark curve, links and axes on plotly's light background


# -- MuJoCo -------------------------------------------------------------------------------------------------------


def _loop_residual(mujoco, data) -> float:
    eq = data.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY
    return float(np.abs(data.efc_pos[eq]).max())


@pytest.mark.parametrize("closure", ["connect", "weld"])
@pytest.mark.parametrize("unit_scale", [1.0, 1e-3])
def test_goldberg_mjcf_closes_under_mj_forward(tmp_path, closure, unit_scale):
    """With our joint angles MuJoCo's forward kinematics is ours: the coupler site on our trace and the loop
    closed (the constraint residual). Both are the same five-transform D-H product in float64 (MuJoCo's
    quaternions against our matrices): a few ulps of the size (scale 120), so 1e-12 relative, well inside
    the issue's 1e-9."""
    mujoco = pytest.importorskip("mujoco")
    from ocon_viz.mjcf import write_mjcf

    p = _goldberg(scale=120.0).placed
    model = mujoco.MjModel.from_xml_path(str(write_mjcf(p, tmp_path / "m.xml", closure, unit_scale)))
    assert model.nq == (4 if closure == "connect" else 5)  # L1..L4 closed on the J5 axis, or L1..L5 welded
    assert model.actuator("drive").trnid[0] == model.joint("J2").id  # the family's input joint
    data = mujoco.MjData(model)
    site = model.site("coupler").id
    theta = np.linspace(0.0, 2.0 * np.pi, 37)
    q = p.joint_angles(theta)
    size = 120.0 * unit_scale
    for i, t in enumerate(theta):
        data.qpos[:] = q[i, : model.nq]
        mujoco.mj_forward(model, data)
        assert np.abs(data.site_xpos[site] - unit_scale * p.trace(t)).max() <= 1e-12 * size
        assert _loop_residual(mujoco, data) <= 1e-12 * size


def test_goldberg_driven_simulation_follows_the_closed_form(tmp_path):
    """J2 (the input) driven through one turn, gravity on, the default closure: the loop stays closed and the
    site on our curve at the simulated J2 angle, within the bounds of Bennett's test (issue 12: residual
    <= 1e-6 rho, site within 1e-3 rho).

    The turn takes 6 s, not Bennett's 3 s: the residual is the soft constraint's answer to the loop's
    dynamic load and grows as the speed squared. Measured with these settings: one turn in 6 s 1.9e-7 rho
    (site 1.2e-5 rho); in 3 s 1.3e-6 rho, over the issue's bound (Bennett's design in 3 s: 8.1e-7).
    """
    mujoco = pytest.importorskip("mujoco")
    from ocon_viz.mjcf import DEFAULT_CLOSURE, write_mjcf

    p = design_file.family_design(
        "goldberg5r", [1.2, 0.5, 0.7], point=[0.2, -0.1, 0.3], rotation=rotation_matrix([0.3, -0.5, 0.9]),
        translation=[0.5, 0.0, 0.1],
    ).placed  # fmt: skip
    rho = _rho(p)
    model = mujoco.MjModel.from_xml_path(str(write_mjcf(p, tmp_path / "m.xml")))
    assert model.neq == (2 if DEFAULT_CLOSURE == "connect" else 1)
    data = mujoco.MjData(model)
    site, drive = model.site("coupler").id, model.joint("J2").qposadr[0]
    steps = int(6.0 / model.opt.timestep)
    worst_loop = worst_site = 0.0
    for k in range(steps):
        data.ctrl[0] = 2.0 * np.pi * min(1.0, k / (0.9 * steps))
        before = float(data.qpos[drive])
        mujoco.mj_step(model, data)  # positions, sites and constraints of the step are those of `before`
        worst_loop = max(worst_loop, _loop_residual(mujoco, data))
        worst_site = max(worst_site, float(np.linalg.norm(data.site_xpos[site] - p.trace(before))))
    assert data.qpos[drive] > 2.0 * np.pi - 0.05  # it did turn once
    assert worst_loop <= 1e-6 * rho
    assert worst_site <= 1e-3 * rho


def test_every_family_exports_with_its_input_joint_driven():
    """Loop.of reads any family's design: n rows, the drive on the input joint, qpos0 assembled (closed)."""
    from ocon_viz.mjcf import Loop, to_mjcf

    for name in mechanisms.names():
        m = mechanisms.get(name)
        p = PlacedLinkage(name, m.sample(3, 1)[0], 2.0)
        loop = Loop.of(p, unit_scale=0.5)
        assert loop.dh.shape == (m.n_joints, 3) and loop.input_joint == m.input_joint
        np.testing.assert_array_equal(loop.dh, p.dh() * [0.5, 1.0, 0.5])
        assert f'joint="J{m.input_joint + 1}"' in to_mjcf(loop)


# -- any link as the ground ------------------------------------------------------------------------------------


@pytest.mark.parametrize(("name", "ground"), [("goldberg5r", 2), ("bennett", 1), ("bricard-plane", 4)])
def test_a_regrounded_design_file_round_trips_and_checks(tmp_path, name, ground):
    """A family's design with another link as the ground: the file names it, its rows are the family's rotated
    so that link is last, and its traced point is base @ F_k(joints) @ [point, 1] under a plain D-H product
    of those rows (the tests' textbook oracle; the shared checker too). Bounds: float64 products of n O(1)
    transforms (~1e-15 of the size); 1e-12 leaves the continuation's closure contract (1e-12) as the margin."""
    m = mechanisms.get(name)
    shape = SHAPE if name == "goldberg5r" else m.sample(np.random.default_rng(1), 1)[0]
    contents = design_file.family_design(name, shape, scale=20.0, point=[0.2, -0.1, 0.3], link=2, ground=ground,
                                         rotation=rotation_matrix([0.3, -0.5, 0.9]), units="mm")  # fmt: skip
    path = design_file.write(tmp_path / "r.json", contents)
    doc = json.loads(path.read_text())
    assert doc["design"]["ground"] == ground
    rows = np.asarray(doc["design"]["dh"])
    np.testing.assert_array_equal(rows, np.roll(m.dh(shape), -ground, axis=0) * [20.0, 1.0, 20.0])
    back = design_file.read(path)
    assert back.design == contents.design and back.design.ground == ground
    base = np.eye(4)
    base[:3, :3] = doc["design"]["base"]["rotation"]
    base[:3, 3] = doc["design"]["base"]["translation"]
    point = np.r_[doc["design"]["coupler"]["point"], 1.0]
    for joints, w in zip(np.asarray(doc["joints"]), np.asarray(doc["waypoints"]), strict=True):
        f = textbook_frames(joints, rows, base)
        assert np.abs(np.linalg.inv(base) @ f[-1] - np.eye(4)).max() <= 1e-12 * 20.0
        assert np.linalg.norm((f[2] @ point)[:3] - w) <= 1e-12 * 20.0
    if CHECKER.exists():
        run = subprocess.run([sys.executable, str(CHECKER), str(path)], capture_output=True, text=True)
        assert run.returncode == 0, run.stdout + run.stderr
    doc["design"]["ground"] = m.n_joints + 1
    path.write_text(json.dumps(doc))
    with pytest.raises(ValueError, match="ground must be"):
        design_file.read(path)
