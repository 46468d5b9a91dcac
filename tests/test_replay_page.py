"""The run's replay page (``replay.html``): cameras coloured by kind and a legend that says which
colour is which, the flip marked on the animation's timeline, the learned surface in its learned
colours following the believed pose, the simulator's object a see-through ghost, the initial
camera on the object, offline; and ``embed_page`` showing a page in a notebook without a warning.

The page's scene is read back from its meshcat commands (base64 msgpack in the page); the browser
tests open it in headless Chromium (``tests/test_viz.py``'s flags)."""
from __future__ import annotations

import base64
import html
import json
import re
import subprocess
import warnings

import mujoco
import numpy as np
import pytest
import trimesh
import umsgpack
from test_viz import CHROMIUM_FLAGS, _chromium, count, screenshot  # headless Chromium (tests/ is on the path)

from actnerf_lite import viz
from actnerf_lite.active import replay
from actnerf_lite.geometry import look_at
from actnerf_lite.nerf.ensemble import NerfEnsemble
from actnerf_lite.robot.workcell import Workcell
from actnerf_lite.runfolder import RunFolder, append_jsonl, write_jsonl

FLIP = 2  # the iteration of the fixture run's flip
# the recorder's frame labels of the fixture run: iteration 0, one move, the flip and a move after it
LABELS = ["0:", "0:move", "0:capture", "1:", "1:", "1:move", "1:capture", "2:", "2:move", "2:capture", "2:", "2:",
          "2:", "2:flip", "2:", "2:move", "2:capture", "2:", "2:"]


def _commands(page: str) -> list[dict]:
    """The meshcat commands a static page replays, decoded."""
    blobs = re.findall(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)", page)
    return [umsgpack.unpackb(base64.b64decode(b)) for b in blobs]


def _objects(commands: list[dict], path: str) -> list[dict]:
    return [c["object"] for c in commands if c["type"] == "set_object" and c["path"].startswith(path)]


def _array(packed) -> np.ndarray:
    """A meshcat-packed float32 array (``{"itemSize", "array": Ext}``) as (N, itemSize)."""
    return np.frombuffer(packed["array"].data, np.float32).reshape(-1, packed["itemSize"])


def _hex_rgb(colour: str) -> np.ndarray:
    return np.array([int(colour[i:i + 2], 16) for i in (1, 3, 5)]) / 255.0


def _pose(rot_x_deg: float, pos) -> np.ndarray:
    a = np.radians(rot_x_deg)
    T = np.eye(4)
    T[1:3, 1:3] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
    T[:3, 3] = pos
    return T


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A replay page of a made-up run: 2 initial views, a chosen view at iteration 1, the flip at
    iteration 2 (the object turned over: a new believed pose), a recovery capture and a chosen view
    after it; the learned surface a sphere, red on one side and green on the other."""
    tmp = tmp_path_factory.mktemp("replay")
    wc = Workcell("cheezit", image_size=32)
    folder = RunFolder(tmp / "run")
    folder.create({"loop": {"object": "cheezit"}})
    before, after = wc.believed_object_pose.copy(), _pose(180.0, wc.believed_object_pose[:3, 3] + [0.02, 0, 0])
    centre = before[:3, 3]
    cams = look_at(centre + np.array([[0.3, 0, 0.1], [-0.3, 0, 0.1], [0, 0.3, 0.2], [0, -0.3, 0.2],
                                      [0.2, 0.2, 0.05]]), centre)
    for k, tag, T, belief in ((0, "initial", cams[0], before), (0, "initial", cams[1], before),
                              (1, "chosen", cams[2], before), (FLIP, "chosen", cams[3], after)):
        append_jsonl(folder.captures_dir / "captures.jsonl",
                     {"iteration": k, "tag": tag, "T_world_cam": T, "T_obj_cam": np.linalg.inv(belief) @ T})
    append_jsonl(folder.captures_dir / "recovery.jsonl",
                 {"iteration": FLIP, "tag": "recovery1", "T_world_cam": cams[4]})
    write_jsonl(folder.iterations_path, [{"iteration": 0, "kind": "start"}, {"iteration": 1, "kind": "move"},
                                        {"iteration": 2, "kind": "flip", "flip": {"executed": True}}])
    frames = [wc.data.qpos.copy() for _ in LABELS]
    qadr = wc.model.jnt_qposadr[wc.model.body_jntadr[wc.object_body]]
    for q in frames[LABELS.index(f"{FLIP}:flip"):]:  # the simulator's object turned over by the flip
        q[qadr + 3: qadr + 7] = [0.0, 1.0, 0.0, 0.0]
    wc.set_believed_object_pose(after)
    sphere = trimesh.creation.icosphere(2, 0.12)
    rgb = np.where(sphere.vertices[:, :1] < 0, [[255, 0, 0, 255]], [[0, 255, 0, 255]]).astype(np.uint8)
    mesh = trimesh.Trimesh(sphere.vertices, sphere.faces, vertex_colors=rgb, process=False)
    path = replay.save_replay(wc, frames, folder, tmp / "replay.html", mesh, labels=LABELS, title="a test run")
    page = path.read_text(encoding="utf-8")
    return {"path": path, "page": page, "commands": _commands(page), "wc": wc, "mesh": mesh,
            "before": before, "after": after, "tmp": tmp}


def test_timeline_places_iterations_and_executed_flips():
    tl = replay.replay_timeline(LABELS, [FLIP])
    assert tl["iterations"] == [(0, 0, 2), (1, 3, 6), (2, 7, 18)]
    assert tl["flips"] == [(FLIP, 10, 13)]  # from the end of the iteration's last action to its "flip" frame
    assert replay.replay_timeline(LABELS, [])["flips"] == []  # a flip not executed is not marked
    assert replay.replay_timeline(["3:flip"], [3])["flips"] == [(3, 0, 0)]  # ActiveNeRF's: no robot motion


def test_learned_surface_takes_the_members_mean_colour_at_each_vertex():
    ens = NerfEnsemble(0.1, members=2, resolution=8, seed=0, device="cpu")
    grid = ens.field.grid().detach()
    high, low = 4.6, -4.6  # logits of 0.99 and 0.01
    grid[..., 2:] = low  # the table's [z, y, x] grid: densities (2 members), then 3 colour logits per member
    grid[:, :, :4, 2] = high  # member 0: red where x < 0
    grid[:, :, :4, 7] = high  # member 1: blue where x < 0
    grid[:, :, 4:, 3] = high  # member 0: green where x > 0
    grid[:, :, 4:, 6] = high  # member 1: green where x > 0
    sphere = trimesh.creation.icosphere(2, 0.06)
    coloured = replay.learned_surface(ens, sphere)
    rgb = np.asarray(coloured.visual.vertex_colors)[:, :3].astype(float)
    left, right = sphere.vertices[:, 0] < -0.04, sphere.vertices[:, 0] > 0.04  # a voxel (25 mm) off x = 0
    assert coloured.visual.kind == "vertex" and len(rgb) == len(sphere.vertices)
    np.testing.assert_allclose(rgb[left].mean(0), [127.5, 2.5, 127.5], atol=8)  # the mean of red and blue
    np.testing.assert_allclose(rgb[right].mean(0), [2.5, 252.5, 2.5], atol=8)
    np.testing.assert_array_equal(coloured.faces, sphere.faces)


def test_cameras_are_coloured_by_kind_as_the_legend_says(run):
    page, commands = run["page"], run["commands"]
    legend = page[page.index('id="actnerf-legend"'):page.index("</details>")]
    expect = {"initial": 2, "chosen": 1, "after_flip": 1, "reacquisition": 1}
    for kind, (colour, label) in replay.CAMERA_KINDS.items():
        drawn = _objects(commands, f"/meshcat/{replay.CAMERAS_NODE}/{kind}")
        if kind not in expect:
            assert not drawn and f'data-kind="{kind}"' not in legend
            continue
        row = re.search(rf'data-kind="{kind}".*?background:(#[0-9a-f]{{6}}).*?</label>', legend).group(0)
        assert f"background:{colour}" in row and html.escape(label) in row and f"({expect[kind]})" in row
        rgb = _array(drawn[0]["geometries"][0]["data"]["attributes"]["color"])
        assert len(rgb) == 22 * expect[kind]  # 11 segments per frustum
        np.testing.assert_allclose(rgb, np.tile(_hex_rgb(colour), (len(rgb), 1)), atol=1e-6)
    assert len({c for c, _ in replay.CAMERA_KINDS.values()}) == len(replay.CAMERA_KINDS)


def test_the_flip_is_marked_on_the_timeline(run):
    page = run["page"]
    marker = re.search(r'<div class="flip" data-flip="(\d+)" data-frame="(\d+)"[^>]*style="left:([\d.]+)%', page)
    assert marker is not None and int(marker.group(1)) == FLIP
    assert int(marker.group(2)) == LABELS.index(f"{FLIP}:flip")
    assert float(marker.group(3)) == pytest.approx(100 * 10 / (len(LABELS) - 1), abs=1e-3)
    assert f"flip (iteration {FLIP})" in page
    blocks = re.findall(r'<div class="it\d" title="iteration (\d+)"', page)
    assert blocks == ["0", "1", "2"]


def test_the_true_object_is_a_ghost_and_the_rest_is_opaque(run):
    commands, wc = run["commands"], run["wc"]
    truth = f"mujoco/{wc.model.body(wc.object_body).name}"
    ghost = [o["materials"][0] for o in _objects(commands, f"/meshcat/{truth}/")]
    assert ghost and all(m["transparent"] and m["opacity"] <= replay.TRUTH_OPACITY + 1e-9 and m["depthWrite"] is False
                         for m in ghost)
    arms = [o["materials"][0] for o in _objects(commands, "/meshcat/mujoco/left")]
    assert arms and all(m["opacity"] == 1.0 and "depthWrite" not in m for m in arms)
    page = run["page"]
    assert re.search(rf'data-kind="truth".*?data-node="{re.escape(truth)}"', page)  # its toggle in the legend


def test_the_learned_surface_carries_its_vertex_colours_and_follows_the_belief(run):
    commands, mesh = run["commands"], run["mesh"]
    (surface,) = _objects(commands, f"/meshcat/{replay.SURFACE_NODE}")
    attrs = surface["geometries"][0]["data"]["attributes"]
    assert surface["materials"][0]["vertexColors"] == 2
    np.testing.assert_allclose(_array(attrs["color"]), np.asarray(mesh.visual.vertex_colors)[:, :3] / 255, atol=1e-6)
    (anim,) = [c for c in commands if c["type"] == "set_animation"]
    clip = next(a["clip"] for a in anim["animations"] if a["path"].endswith(replay.SURFACE_NODE))
    track = next(t for t in clip["tracks"] if t["name"] == ".position")
    keys = {k["time"]: np.array(k["value"]) for k in track["keys"]}
    flip = LABELS.index(f"{FLIP}:flip")
    np.testing.assert_allclose(keys[0], run["before"][:3, 3], atol=1e-5)  # where it was believed before the flip
    np.testing.assert_allclose(keys[flip - 1], run["before"][:3, 3], atol=1e-5)
    np.testing.assert_allclose(keys[flip], run["after"][:3, 3], atol=1e-5)
    np.testing.assert_allclose(keys[len(LABELS) - 1], run["after"][:3, 3], atol=1e-5)


def test_the_initial_camera_looks_at_the_object(run):
    commands = run["commands"]
    shift = next(c for c in commands if c["type"] == "set_transform" and c["path"] == "/meshcat")
    T = np.array(shift["matrix"]).reshape(4, 4).T  # column-major
    target = -T[:3, 3]
    centre = run["before"][:3, 3]
    assert np.linalg.norm(target[:2] - centre[:2]) < 1e-6 and 0.0 < target[2] - centre[2] < 0.3
    eye = next(c for c in commands if c["type"] == "set_property" and c["path"].startswith("/Cameras/default"))
    distance = np.linalg.norm(eye["value"])
    assert 0.8 < distance < 1.5  # near enough for the object to be the subject, far enough for the arms


def test_replay_page_is_offline(run):
    page = run["page"]
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", page)
    assert not re.search(r"https?://(?!www\.w3\.org/)", page)


def test_embed_page_shows_the_page_without_a_warning(run):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        shown = replay.embed_page(run["path"], height=400)
        markup = shown._repr_html_()
    srcdoc = re.search(r'srcdoc="([^"]*)"', markup).group(1)
    assert html.unescape(srcdoc) == run["page"]  # the page itself, for a saved notebook without a server
    assert 'height="400"' in markup and markup.startswith("<iframe srcdoc=")


@pytest.mark.browser
def test_replay_page_renders_with_its_legend_and_timeline(run, tmp_path):
    img = screenshot(run["path"], tmp_path)
    assert count(img, "white") > 3000  # the off-white Pandas (and the legend's box)
    orange = (np.abs(img - [255, 127, 14]).max(-1) < 20).sum()  # the flip on the timeline bar
    assert orange > 50
    h, w = img.shape[:2]
    centre = img[h // 2 - 40: h // 2 + 160, w // 2 - 120: w // 2 + 120]  # the object: a little under the target
    red, green = count(centre, "red"), count(centre, "green")
    assert red > 20 and green > 20  # the learned surface, at the image's centre, in its two colours


@pytest.mark.browser
def test_embedded_page_renders_in_a_saved_notebook(tmp_path):
    """``embed_page``'s HTML in an otherwise empty page, as an HTML export of the executed notebook
    holds it, shows the scene (the srcdoc iframe needs no server)."""
    model = mujoco.MjModel.from_xml_string(
        '<mujoco><worldbody><geom type="box" size=".15 .15 .15" rgba="1 0 0 1"/></worldbody></mujoco>')
    inner = viz.static_html(model, tmp_path / "inner.html", camera=np.array([0.9, -1.0, 0.8]))
    outer = tmp_path / "notebook.html"
    outer.write_text(f"<!DOCTYPE html><html><body style='margin:0'><div>out[1]:</div>"
                     f"{replay.embed_page(inner, height=560)._repr_html_()}</body></html>", encoding="utf-8")
    assert count(screenshot(outer, tmp_path), "red") > 500


_PROBE = """<script>
setTimeout(function () {  // toggle the animation (to paused), untick the learned surface, click the bar's middle
  var button = document.getElementById("actnerf-play"), before = viewer.animator.playing;
  button.click();
  var toggled = viewer.animator.playing !== before;
  if (viewer.animator.playing) { button.click(); }
  document.querySelector('#actnerf-legend input[data-node="learned_surface"]').click();
  var track = document.getElementById("actnerf-track"), r = track.getBoundingClientRect();
  track.dispatchEvent(new MouseEvent("click", {clientX: r.left + 0.5 * r.width, clientY: r.top + 2, bubbles: true}));
  setTimeout(function () {
    var out = document.createElement("pre");
    out.id = "probe";
    out.textContent = JSON.stringify({
      surface: viewer.scene_tree.find(["meshcat", "learned_surface"]).object.visible,
      box: document.querySelector('#actnerf-legend input[data-node="learned_surface"]').checked,
      time: viewer.animator.actions.reduce(function (t, a) { return Math.max(t, a.time); }, 0),
      toggled: toggled, playing: viewer.animator.playing,
      button: document.getElementById("actnerf-play").textContent,
      head: document.getElementById("actnerf-head").style.left,
      errors: window.probeErrors});
    document.body.appendChild(out);
  }, 300);
}, 2500);
</script>"""


@pytest.mark.browser
def test_legend_toggles_and_timeline_seeks(run, tmp_path):
    """The page's script works: the button pauses the animation, a legend checkbox hides its part,
    a click on the bar seeks the animation and the playhead follows, and nothing raises."""
    page = run["page"].replace("<head>", '<head><script>window.probeErrors = []; window.addEventListener("error", '
                               'function (e) { window.probeErrors.push(String(e.message)); });</script>', 1)
    probe = tmp_path / "probe.html"
    probe.write_text(page.replace("</body>", _PROBE + "</body>", 1), encoding="utf-8")
    flags = [f for f in CHROMIUM_FLAGS if not f.startswith("--virtual-time-budget")]
    out = subprocess.run([_chromium(), *flags, "--virtual-time-budget=4000", f"--user-data-dir={tmp_path / 'p'}",
                          "--dump-dom", probe.resolve().as_uri()], capture_output=True, text=True, timeout=90)
    found = re.search(r'<pre id="probe">(.*?)</pre>', out.stdout)
    assert found is not None, out.stderr[-2000:]
    got = json.loads(html.unescape(found.group(1)))
    duration = (len(LABELS) - 1) / 10.0
    assert got["errors"] == [] and got["surface"] is False and got["box"] is False
    assert got["toggled"] and not got["playing"] and got["button"] == "play"  # the button plays and pauses
    assert got["time"] == pytest.approx(duration / 2, abs=0.05)
    assert float(got["head"].rstrip("%")) == pytest.approx(50.0, abs=3.0)
