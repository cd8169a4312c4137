"""Design files, the HTML / PNG / GIF views, the MuJoCo export (static and driven), and the page in a browser."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from dh_oracle import textbook_frames

from ocon_cli.main import main as ocon
from ocon_env import design_file, kinematics
from ocon_env.path import Design, fit, rotation_matrix

THETA_WP = np.radians([0.0, 50.0, 120.0, 190.0, 250.0, 310.0])


def _design(scale: float = 1.0) -> Design:
    return Design(
        a12=0.3,
        alpha12=np.radians(20.0),
        scale=scale,
        point=[-0.2, 0.3, 0.1],
        rotation=rotation_matrix([0.3, -0.5, 0.9]),
        translation=[0.5 * scale, 0.0, 0.1 * scale],
    )


def _contents(scale: float = 1.0) -> design_file.DesignFile:
    d = _design(scale)
    w = d.trace(THETA_WP)
    r = fit(d, w)
    return design_file.DesignFile(
        design=d, task="path", waypoints=w, theta=np.ravel(r.theta), fit=float(np.ravel(r.fit)[0]), units="m"
    )


@pytest.fixture()
def design_path(tmp_path):
    return design_file.write(tmp_path / "d.json", _contents())


def _rho(design: Design) -> float:
    c = design.trace(np.linspace(0.0, 2.0 * np.pi, 64, endpoint=False))
    return float(np.sqrt(np.mean(np.sum((c - c.mean(0)) ** 2, -1))))


# -- design files ---------------------------------------------------------------------------------------


def test_design_file_round_trip_is_exact(design_path):
    back = design_file.read(design_path)
    want = _contents()
    assert back.design == want.design
    np.testing.assert_array_equal(back.waypoints, want.waypoints)
    np.testing.assert_array_equal(back.theta, want.theta)
    assert back.fit == want.fit
    assert back.task == "path"
    assert back.units == "m"
    doc = json.loads(design_path.read_text())
    assert doc["schema"] == design_file.SCHEMA
    assert doc["version"] == design_file.VERSION
    assert len(doc["design"]["dh"]) == 4


def test_bennett_results_are_designs_in_the_normalized_frame():
    """scale 1 / (a23 c99) puts joint 3 where the dataset's normalized features put it."""
    from ocon_env import scoring

    a12, alpha12, c99 = 0.62, 1.05, 41.0
    d = design_file.bennett_design(a12, alpha12, c99)
    feats = scoring.features(scoring.a12_to_norm(a12, c99), alpha12, c99)  # (3, 7), the paper's angles
    from ocon_env.features import waypoint_angles

    theta = waypoint_angles(3)
    # the same closed form, scaled once: round-off of a few multiplications
    np.testing.assert_allclose(d.trace(theta), feats[:, :3], rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda d: d.update(version=3), "newer ocon"),
        (lambda d: d.update(schema="other"), "not an ocon.design-file"),
        (lambda d: d.pop("design"), "missing field 'design'"),
        (lambda d: d["design"]["shape"].update(a12=0.1, alpha12=1.5), "Gate 1"),
        (lambda d: d["design"]["shape"].update(scale=-1.0), "scale must be > 0"),
        (lambda d: d["design"]["dh"][1].__setitem__(0, 0.5), "disagrees with design.shape"),
        (lambda d: d["design"]["coupler"].update(link=3), "coupler.link must be 2"),
        (lambda d: d.update(mechanism="watt"), "unknown mechanism 'watt'"),
        (lambda d: d.update(waypoints=[[0.0, 1.0]]), r"shape \(N, 3\)"),
        (lambda d: d.update(task="planar"), "task must be one of"),
        (lambda d: d.update(fit="good"), "fit must be a finite number"),
    ],
)
def test_bad_design_files_are_one_line_errors(design_path, capsys, edit, message):
    doc = json.loads(design_path.read_text())
    edit(doc)
    design_path.write_text(json.dumps(doc))
    with pytest.raises(ValueError, match=message):
        design_file.read(design_path)
    assert ocon(["show", str(design_path), "--out", str(design_path.with_suffix(".html"))]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert err.startswith("ocon show: error:")


def test_version_1_files_still_load(tmp_path):
    want = _contents()
    doc = want.to_dict()
    doc.update(version=1, design=want.design.to_dict())  # the version-1 layout: ocon.design v1 under design
    for key in ("mechanism", "joints"):
        doc.pop(key)
    path = tmp_path / "v1.json"
    path.write_text(json.dumps(doc))
    back = design_file.read(path)
    assert back.design == want.design and back.mechanism == "bennett"
    np.testing.assert_array_equal(back.theta, want.theta)


@pytest.mark.parametrize("scale", [1.0, 250.0])
def test_version_2_file_checks_with_a_plain_dh_product(tmp_path, scale):
    """The facts shared/tools/check_design_file.py checks, recomputed here from the JSON alone: the loop
    closes at every waypoint's joints and base @ F_k @ point lands on the waypoint. Bounds: float64
    products of four transforms, relative to the design's size: ~1e-15; 1e-12 fails any wrong angle."""
    path = design_file.write(tmp_path / "v2.json", _contents(scale))
    doc = json.loads(path.read_text())
    assert doc["version"] == 2 and doc["mechanism"] == "bennett"
    rows = np.asarray(doc["design"]["dh"])
    base = np.eye(4)
    base[:3, :3], base[:3, 3] = doc["design"]["base"]["rotation"], doc["design"]["base"]["translation"]
    link, point = doc["design"]["coupler"]["link"], np.r_[doc["design"]["coupler"]["point"], 1.0]
    joints, waypoints = np.asarray(doc["joints"]), np.asarray(doc["waypoints"])
    assert joints.shape == (len(waypoints), 4)
    for q, w in zip(joints, waypoints, strict=True):
        frames = textbook_frames(q, rows, base)
        loop = np.linalg.inv(base) @ frames[-1]
        assert np.abs(loop - np.eye(4)).max() <= 1e-12 * max(1.0, scale)
        assert np.linalg.norm((frames[link] @ point)[:3] - w) <= 1e-12 * scale


def test_not_json_and_missing_file(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ValueError, match="is not JSON"):
        design_file.read(bad)
    with pytest.raises(ValueError, match="no design file"):
        design_file.read(tmp_path / "none.json")


# -- views ------------------------------------------------------------------------------------------------


def test_show_writes_a_self_contained_html_page(design_path):
    pytest.importorskip("plotly")
    assert ocon(["show", str(design_path)]) == 0  # default: the HTML beside the design
    html = design_path.with_suffix(".html").read_text()
    assert "<script src=" not in html  # plotly.js is embedded, not fetched (the browser test checks requests)
    assert 'src="http' not in html
    assert html.count('"name":"71"') == 1  # 72 animation frames, the last named "71"
    assert "theta1 = " in html  # the slider


def test_show_png_and_gif(design_path, tmp_path):
    from PIL import Image

    png, gif = tmp_path / "d.png", tmp_path / "d.gif"
    assert ocon(["show", str(design_path), "--out", str(png)]) == 0
    assert ocon(["show", str(design_path), "--out", str(gif), "--frames", "4"]) == 0
    assert Image.open(png).size[0] > 100
    with Image.open(gif) as im:
        assert im.n_frames == 4


def test_show_rejects_unknown_formats(design_path, capsys):
    assert ocon(["show", str(design_path), "--out", "x.svg"]) == 2
    assert "--out must end in one of" in capsys.readouterr().err


# -- MuJoCo -------------------------------------------------------------------------------------------------


def _loop_residual(mujoco, data) -> float:
    eq = data.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY
    return float(np.abs(data.efc_pos[eq]).max())


@pytest.mark.parametrize("closure", ["connect", "weld"])
@pytest.mark.parametrize("unit_scale", [1.0, 1e-3])
def test_mjcf_puts_the_coupler_site_on_our_fk(tmp_path, closure, unit_scale):
    """With our closed-form joint angles MuJoCo's forward kinematics is ours: site on the curve, loop closed.

    Both are the same D-H product evaluated twice in float64 (MuJoCo's quaternions against our matrices):
    a few ulps of the design's size (scale 120 here), so 1e-12 relative; the issue asks <= 1e-9. With
    unit_scale 1e-3 (a design in millimetres) the model is in metres: every length times 1e-3.
    """
    mujoco = pytest.importorskip("mujoco")
    from ocon_viz.mjcf import write_mjcf

    d = _design(scale=120.0)
    path = write_mjcf(d, tmp_path / "m.xml", closure=closure, unit_scale=unit_scale)
    model = mujoco.MjModel.from_xml_path(str(path))
    data = mujoco.MjData(model)
    site = model.site("coupler").id
    theta = np.linspace(0.0, 2.0 * np.pi, 37)
    q = kinematics.joint_angles(theta, d.a12, d.alpha12)
    for i, t in enumerate(theta):
        data.qpos[:] = q[i, : model.nq]
        mujoco.mj_forward(model, data)
        assert np.abs(data.site_xpos[site] - unit_scale * d.trace(t)).max() <= 1e-12 * d.scale * unit_scale
        assert _loop_residual(mujoco, data) <= 1e-12 * d.scale * unit_scale


def test_driven_simulation_keeps_the_loop_closed(tmp_path):
    """J1 driven through one turn (gravity on): the default closure holds the loop and the site on our curve.

    Bounds from the issue: residual <= 1e-6 rho, site within 1e-3 rho of our curve at the simulated J1
    angle (measured: 4.6e-7 rho and 5.5e-7 rho with the exported solver settings).
    """
    mujoco = pytest.importorskip("mujoco")
    from ocon_viz.mjcf import DEFAULT_CLOSURE, write_mjcf

    d = _design(scale=1.0)
    rho = _rho(d)
    model = mujoco.MjModel.from_xml_path(str(write_mjcf(d, tmp_path / "m.xml")))
    assert model.neq == (2 if DEFAULT_CLOSURE == "connect" else 1)
    data = mujoco.MjData(model)
    site = model.site("coupler").id
    duration = 3.0
    steps = int(duration / model.opt.timestep)
    worst_loop = worst_site = 0.0
    for k in range(steps):
        data.ctrl[0] = 2.0 * np.pi * min(1.0, k / (0.9 * steps))
        before = float(data.qpos[0])
        mujoco.mj_step(model, data)  # positions, sites and constraints of the step are those of `before`
        worst_loop = max(worst_loop, _loop_residual(mujoco, data))
        worst_site = max(worst_site, float(np.linalg.norm(data.site_xpos[site] - d.trace(before))))
    assert data.qpos[0] > 2.0 * np.pi - 0.05  # it did turn once
    assert worst_loop <= 1e-6 * rho
    assert worst_site <= 1e-3 * rho


def test_export_cli(design_path, tmp_path, capsys):
    out = tmp_path / "m.xml"
    assert ocon(["export", str(design_path), "--mjcf", str(out)]) == 0
    assert "mujoco.viewer" in capsys.readouterr().out
    assert '<site name="coupler"' in out.read_text()
    assert ocon(["export", str(design_path), "--mjcf", str(tmp_path / "m.txt")]) == 2


def _base_pos(xml: str) -> np.ndarray:
    import re

    return np.array([float(v) for v in re.search(r'<body name="base" pos="([^"]+)"', xml).group(1).split()])


def test_export_takes_the_unit_from_the_file_or_the_option(tmp_path, capsys):
    """A design in millimetres becomes a model in metres (the issue's 842-metre model): every length times
    1e-3 from the file's unit, or --unit-scale when given; a file without a known unit stays at 1."""
    contents = _contents(scale=250.0)
    want = contents.design.translation
    for units, option, factor in (("mm", [], 1e-3), ("mm", ["--unit-scale", "0.01"], 1e-2), (None, [], 1.0)):
        path = design_file.write(tmp_path / "d.json", dataclasses.replace(contents, units=units))
        out = tmp_path / "m.xml"
        assert ocon(["export", str(path), "--mjcf", str(out), *option]) == 0
        assert f"{factor:g} m per world unit" in capsys.readouterr().out
        np.testing.assert_allclose(_base_pos(out.read_text()), factor * want, rtol=1e-15, atol=0)
    assert ocon(["export", str(path), "--mjcf", str(out), "--unit-scale", "-1"]) == 2


# -- the page in a browser -----------------------------------------------------------------------------------


def test_html_page_draws_in_headless_chromium_offline(design_path, tmp_path):
    """Chromium loads the page from a file with the network off: no console errors, no request beyond the
    file itself, and the WebGL scene is drawn (non-blank pixels in the plot area)."""
    pytest.importorskip("plotly")
    pytest.importorskip("playwright.sync_api", reason="playwright is in the dev extra")
    from PIL import Image

    from ocon_viz import browser

    if browser.chromium() is None:
        pytest.skip("no Chromium on PATH (Debian package 'chromium'; .ci/run installs it where it can)")
    page_file = tmp_path / "d.html"
    assert ocon(["show", str(design_path), "--out", str(page_file)]) == 0
    load = browser.screenshot(page_file, tmp_path / "shot.png")
    assert load.errors == []
    assert load.remote_requests == []
    pixels = np.asarray(Image.open(load.screenshot).convert("L"), dtype=float)
    scene = pixels[200:650, 250:750]  # the 3-D scene's area in the 1000 x 800 page
    # the curve, the links and the axes are drawn dark on plotly's light background; a blank scene has none
    assert np.mean(scene < 100) > 0.002


def test_synthesize_writes_a_bennett_design_file(tmp_path, capsys):
    """`ocon synthesize --out`: the solved linkage, in the waypoints' normalized frame, passes through them."""
    out = tmp_path / "b.json"
    assert ocon(["synthesize", "--method", "analytic", "--a12", "0.7", "--alpha12", "2.0", "--out", str(out)]) == 0
    contents = design_file.read(out)
    assert contents.task == "bennett"
    assert contents.method == "analytic"
    # the analytic inverse is exact to round-off (~1e-16 of the waypoints' size, here ~0.03)
    np.testing.assert_allclose(contents.design.trace(contents.theta), contents.waypoints, rtol=0, atol=1e-14)
    assert contents.design.a12 == pytest.approx(0.7, abs=1e-12)
    capsys.readouterr()
    assert ocon(["synthesize", "--method", "analytic", "--index", "0", "1", "--out", str(out)]) == 2
    assert "one problem" in capsys.readouterr().err


# -- Bricard 6R designs (issue 21 item 7): six links drawn, six bodies exported, MuJoCo agreement ----------------


def _bricard(kind: str = "line", scale: float = 50.0, ground: int | None = None) -> design_file.DesignFile:
    from ocon_env import mechanisms

    shape = mechanisms.get(f"bricard-{kind}").sample(np.random.default_rng(7), 1)[0]  # a crank: turns fully
    return design_file.family_design(
        f"bricard-{kind}", shape, scale=scale, point=[0.1, -0.2, 0.15], rotation=rotation_matrix([0.3, -0.5, 0.9]),
        translation=[0.5 * scale, 0.0, 0.1 * scale], units="mm", ground=ground,
    )  # fmt: skip


@pytest.mark.parametrize("kind", ["line", "plane"])
def test_bricard_show_draws_six_links(tmp_path, kind):
    pytest.importorskip("plotly")
    path = design_file.write(tmp_path / "b.json", _bricard(kind))
    page = tmp_path / "b.html"
    assert ocon(["show", str(path), "--out", str(page)]) == 0
    html = page.read_text()
    for name in ("link 12", "link 23", "link 34", "link 45", "link 56", "link 61", "coupler (link 34)"):
        assert name in html
    assert "link 71" not in html and "link 51" not in html


def test_bricard_page_draws_in_headless_chromium_offline(tmp_path):
    """As Bennett's viewer test: no console errors, no request beyond the file, the WebGL scene drawn."""
    pytest.importorskip("plotly")
    pytest.importorskip("playwright.sync_api", reason="playwright is in the dev extra")
    from PIL import Image

    from ocon_viz import browser

    if browser.chromium() is None:
        pytest.skip("no Chromium on PATH (Debian package 'chromium'; .ci/run installs it where it can)")
    page_file = tmp_path / "b.html"
    assert ocon(["show", str(design_file.write(tmp_path / "b.json", _bricard())), "--out", str(page_file)]) == 0
    load = browser.screenshot(page_file, tmp_path / "shot.png")
    assert load.errors == [] and load.remote_requests == []
    pixels = np.asarray(Image.open(load.screenshot).convert("L"), dtype=float)
    assert np.mean(pixels[200:650, 250:750] < 100) > 0.002  # dark curve, links and axes on a light background


@pytest.mark.parametrize("closure", ["connect", "weld"])
@pytest.mark.parametrize("ground", [None, 2])
def test_bricard_mjcf_closes_under_mj_forward(tmp_path, closure, ground):
    """Six bodies (L1..L5 closed on the J6 axis, or L1..L6 welded); with our continuation's joint angles MuJoCo's
    forward kinematics is ours: the site on our trace, the loop closed. Both are the same six-transform D-H
    product in float64 (our angles close the loop to <= 1e-12 by the family's contract, ~1e-15 measured), so
    1e-11 of the size (scale 50) is round-off plus that contract, far inside the issue's 1e-9; also with link 2
    as the ground (the relabeled table)."""
    mujoco = pytest.importorskip("mujoco")
    from ocon_viz.mjcf import write_mjcf

    p = _bricard(ground=ground).placed
    xml = write_mjcf(p, tmp_path / "m.xml", closure, 1.0)
    model = mujoco.MjModel.from_xml_path(str(xml))
    assert model.nq == (5 if closure == "connect" else 6)
    assert xml.read_text().count('<body name="L') == (5 if closure == "connect" else 6)
    assert model.actuator("drive").trnid[0] == model.joint(f"J{p.input_joint + 1}").id
    data = mujoco.MjData(model)
    site = model.site("coupler").id
    theta = np.linspace(0.0, 2.0 * np.pi, 25)
    q = p.joint_angles(theta)
    for i, t in enumerate(theta):
        data.qpos[:] = q[i, : model.nq]
        mujoco.mj_forward(model, data)
        assert np.abs(data.site_xpos[site] - p.trace(t)).max() <= 1e-11 * p.scale
        assert _loop_residual(mujoco, data) <= 1e-11 * p.scale


def test_bricard_driven_simulation_follows_the_continuation(tmp_path):
    """J1 (the input, a crank) driven through one turn in 6 s (Goldberg's pace), gravity on, the default closure:
    the loop stays closed and the site on our curve at the simulated J1 angle, within Bennett's bounds
    (residual <= 1e-6 rho, site within 1e-3 rho)."""
    mujoco = pytest.importorskip("mujoco")
    from ocon_viz.mjcf import write_mjcf

    p = _bricard(scale=1.0).placed
    c = p.trace(np.linspace(0.0, 2.0 * np.pi, 64, endpoint=False))
    rho = float(np.sqrt(np.mean(np.sum((c - c.mean(0)) ** 2, -1))))
    model = mujoco.MjModel.from_xml_path(str(write_mjcf(p, tmp_path / "m.xml")))
    data = mujoco.MjData(model)
    site, drive = model.site("coupler").id, model.joint("J1").qposadr[0]
    start = float(data.qpos[drive])
    steps = int(6.0 / model.opt.timestep)
    worst_loop = 0.0
    angles, sites = np.empty(steps), np.empty((steps, 3))
    for k in range(steps):
        data.ctrl[0] = start + 2.0 * np.pi * min(1.0, k / (0.9 * steps))
        angles[k] = data.qpos[drive]
        mujoco.mj_step(model, data)  # positions, sites and constraints of the step are those of angles[k]
        worst_loop = max(worst_loop, _loop_residual(mujoco, data))
        sites[k] = data.site_xpos[site]
    worst_site = float(np.linalg.norm(sites - p.trace(angles), axis=-1).max())  # one batched continuation lookup
    assert data.qpos[drive] > start + 2.0 * np.pi - 0.05  # it did turn once
    assert worst_loop <= 1e-6 * rho
    assert worst_site <= 1e-3 * rho
