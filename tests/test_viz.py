"""Meshcat viewer: geoms drawn with their colours (checked in headless Chromium), hidden geoms left
out, overlays, an offline static page, and a server process that really stops."""
from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import mujoco
import numpy as np
import pytest
import trimesh
from PIL import Image

from actnerf_lite import viz
from actnerf_lite.cameras import Intrinsics
from actnerf_lite.geometry import fibonacci_sphere, look_at
from actnerf_lite.robot.workcell import Workcell

#: the Chromium flags known to render WebGL here (``--use-gl=swiftshader`` alone gives a blank page)
CHROMIUM_FLAGS = [
    "--headless", "--no-sandbox", "--use-gl=angle", "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader", "--disable-background-networking", "--disable-component-update",
    "--disable-sync", "--virtual-time-budget=3000", "--window-size=800,600",
]

# red box, green sphere, magenta mesh (a tetrahedron) on separate bodies; a yellow box in group 3
# and a yellow box with alpha 0 must stay hidden
SCENE_XML = """
<mujoco>
  <asset><mesh name="tet" vertex="0 0 0  0.25 0 0  0 0.25 0  0 0 0.25"/></asset>
  <worldbody>
    <body name="arm/box" pos="0 -0.2 0.1"><freejoint/>
      <geom type="box" size=".1 .1 .1" rgba="1 0 0 1"/></body>
    <body name="ball" pos="0.25 0.2 0.1"><geom type="sphere" size=".1" rgba="0 1 0 1"/></body>
    <body name="tet" pos="-0.3 0.1 0"><geom type="mesh" mesh="tet" rgba="1 0 1 1"/></body>
    <geom type="box" size=".4 .4 .4" pos="0 0 .4" group="3" rgba="1 1 0 1"/>
    <geom type="box" size=".4 .4 .4" pos="0 0 .4" rgba="1 1 0 0"/>
  </worldbody>
</mujoco>"""
EYE = np.array([0.9, -1.0, 0.8])


def _chromium() -> str:
    """The Chromium binary; skips when missing, except in CI (``CI=true``), where it fails."""
    path = shutil.which("chromium") or shutil.which("chromium-browser")
    if path is None:
        if os.environ.get("CI", "").lower() in {"1", "true", "yes"}:
            pytest.fail("chromium is required in CI (Debian package 'chromium')")
        pytest.skip("chromium not installed")
    return path


def screenshot(html: Path, tmp_path: Path) -> np.ndarray:
    """Open ``html`` in headless Chromium and return the 800x600 screenshot as (H, W, 3) uint8."""
    png = tmp_path / f"{html.stem}.png"
    profile = tmp_path / f"profile-{html.stem}"
    cmd = [_chromium(), *CHROMIUM_FLAGS, f"--user-data-dir={profile}", f"--screenshot={png}",
           html.resolve().as_uri()]
    subprocess.run(cmd, capture_output=True, timeout=60, check=True)
    return np.asarray(Image.open(png).convert("RGB")).astype(int)


def count(img: np.ndarray, colour: str) -> int:
    """Pixels of a strong colour: ``"red"``, ``"green"``, ``"magenta"``, ``"yellow"``, or
    ``"white"`` (bright and unsaturated: the Pandas' off-white)."""
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    hi, lo = (lambda c: c > 150), (lambda c: c < 70)
    masks = {
        "red": hi(r) & lo(g) & lo(b),
        "green": hi(g) & lo(r) & lo(b),
        "magenta": hi(r) & hi(b) & lo(g),
        "yellow": hi(r) & hi(g) & lo(b),
        "white": (img.min(-1) > 170) & (img.max(-1) - img.min(-1) < 25),
    }
    return int(masks[colour].sum())


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(SCENE_XML)


@pytest.fixture(scope="module")
def empty_page(tmp_path_factory) -> np.ndarray:
    """Screenshot of a page with an empty model: what the colour counts must beat."""
    tmp = tmp_path_factory.mktemp("empty")
    html = viz.static_html(mujoco.MjModel.from_xml_string("<mujoco/>"), tmp / "empty.html", camera=EYE)
    return screenshot(html, tmp)


def test_visibility_rule(model):
    in_world = model.geom_bodyid == 0  # the group-3 box and the transparent box
    visible = np.array([viz.is_visible(model, g) for g in range(model.ngeom)])
    assert visible[~in_world].all() and not visible[in_world].any()


@pytest.mark.browser
def test_static_page_shows_geom_colours_and_follows_update(model, empty_page, tmp_path):
    data = mujoco.MjData(model)
    with viz.SceneViewer(model, data, camera=EYE) as viewer:
        page = screenshot(viewer.static_html(tmp_path / "scene.html"), tmp_path)
        data.qpos[:3] = [0.0, 0.0, -50.0]  # drop the red box far out of view
        mujoco.mj_kinematics(model, data)
        viewer.update(data)
        moved = screenshot(viewer.static_html(tmp_path / "moved.html"), tmp_path)
    for colour in ("red", "green", "magenta"):
        assert count(page, colour) > 500, colour
        assert count(empty_page, colour) < 150, colour
    assert count(page, "yellow") < 150  # the group-3 and the transparent box stay hidden
    assert count(moved, "red") < 150 and count(moved, "green") > 500


def test_static_page_is_offline(model, tmp_path):
    poses = look_at(fibonacci_sphere(6, 0.5), (0.0, 0.0, 0.0))
    html = viz.static_html(model, tmp_path / "scene.html", frustums=poses, candidates=poses,
                           values=np.arange(6), mesh=trimesh.creation.icosphere(1, 0.05)).read_text()
    assert "MeshCat.Viewer" in html and len(html) > 500_000  # meshcat's JS is inline
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", html)
    assert not re.search(r"""fetch\(\s*["'](?!data:)""", html)  # the scene comes from data: URLs
    assert not re.search(r"https?://(?!www\.w3\.org/)", html)


def test_overlays_clear_and_close(model, tmp_path):
    poses = look_at(fibonacci_sphere(8, 0.5), (0.0, 0.0, 0.0))
    box = trimesh.creation.box((0.1, 0.1, 0.1))
    box.visual = trimesh.visual.TextureVisuals(
        uv=np.random.default_rng(0).random((len(box.vertices), 2)),
        image=Image.fromarray(np.full((4, 4, 3), 200, np.uint8)))
    viewer = viz.SceneViewer(model)
    proc = viewer.server_proc
    assert proc is not None and proc.poll() is None
    try:
        viewer.show_frustums(poses, Intrinsics(64, 48, 45.0), scale=0.05)
        viewer.show_frustums(poses, Intrinsics(64, 48, 45.0), colors=np.ones((8, 3)), name="other")
        viewer.show_candidates(poses, np.linspace(0, 1, 8), cmap="magma")
        viewer.show_candidates(poses[:, :3, 3], np.arange(8))
        viewer.show_mesh(box, np.eye(4), name="learned")
        viewer.show_mesh(box, color=(0.2, 0.4, 0.9), name="plain")
        viewer.clear("learned")
        assert viewer.static_html(tmp_path / "overlays.html").stat().st_size > 0
    finally:
        viewer.close()
    assert proc.poll() is not None  # the meshcat server process has exited
    viewer.close()  # closing twice is harmless


def test_frustum_geometry():
    pose = np.eye(4)
    pose[:3, 3] = [1.0, 2.0, 3.0]
    pts = viz.frustum_segments(pose[None], Intrinsics(80, 40, 90.0), scale=0.5)[0]
    assert pts.shape == (22, 3)
    np.testing.assert_allclose(pts[0], [1.0, 2.0, 3.0])  # the apex at the camera centre
    np.testing.assert_allclose(pts[1], [1.0 - 1.0, 2.0 + 0.5, 3.0 - 0.5], atol=1e-12)  # top-left corner, -z ahead


def test_scene_argument_forms(model):
    data = mujoco.MjData(model)

    class HasModel:
        def __init__(self):
            self.model, self.data = model, data

    assert viz._as_model_data(HasModel()) == (model, data)
    assert viz._as_model_data((model, data)) == (model, data)
    assert viz._as_model_data(model) == (model, None)
    with pytest.raises(TypeError):
        viz._as_model_data("not a scene")


@pytest.mark.browser
def test_workcell_robots_show(empty_page, tmp_path):
    page = screenshot(viz.static_html(Workcell(), tmp_path / "workcell.html"), tmp_path)
    assert count(page, "white") > count(empty_page, "white") + 2500  # the off-white Pandas


@pytest.mark.browser
def test_camera_looks_at_its_target_and_a_ghost_shows_what_is_behind_it(tmp_path):
    """``target`` puts a point off the origin at the image's centre; a ghosted body lets a body
    behind it show through (and stays drawn: faintly, over the floor)."""
    target, eye = np.array([0.6, 0.4, 0.3]), np.array([1.1, -0.2, 0.6])
    behind = target + 0.35 * (target - eye) / np.linalg.norm(target - eye)
    model = mujoco.MjModel.from_xml_string(f"""
<mujoco><worldbody>
  <body name="box" pos="{' '.join(map(str, target))}"><geom type="box" size=".1 .1 .1" rgba="1 0 0 1"/></body>
  <body name="ball" pos="{' '.join(map(str, behind))}"><geom type="sphere" size=".07" rgba="0 1 0 1"/></body>
</worldbody></mujoco>""")
    pages = []
    for ghost in (False, True):
        with viz.SceneViewer(model, camera=eye, target=target) as viewer:
            if ghost:
                viewer.ghost(model.body("box").id, 0.3)
            pages.append(screenshot(viewer.static_html(tmp_path / f"ghost{ghost}.html"), tmp_path))
    solid, ghosted = pages
    ys, xs = np.nonzero((solid[..., 0] > 150) & (solid[..., 1] < 70) & (solid[..., 2] < 70))
    h, w = solid.shape[:2]
    assert len(xs) > 2000 and abs(xs.mean() - w / 2) < 0.03 * w and abs(ys.mean() - h / 2) < 0.03 * h
    assert count(solid, "green") < 50  # the ball hides behind the box
    ball = lambda img: int(((img[..., 1] > 80) & (img[..., 2] < 40)).sum())  # noqa: E731 green, maybe red-tinted
    assert ball(ghosted) > 800 > 300 > ball(solid)  # the ball shows through the ghost (the axes' green line: ~100)
    assert count(ghosted, "red") < count(solid, "red") / 4
