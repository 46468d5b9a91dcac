"""Pictures of an active-learning run: the learning curves (``curves.png``) and an offline
Meshcat replay of the episode (``replay.html``).

The replay page animates every body of the workcell through the robot's actions (meshcat's
animation; the bar under the scene plays, pauses and seeks it and marks the iterations and the
flips), draws the cameras' frustums coloured by kind (initial, chosen, chosen after the flip, pose
re-acquisition, set aside: :data:`CAMERA_KINDS`, listed in the page's legend) and the learned
surface (marching cubes of the final model, in its learned colours) at the object's believed pose,
which changes at the end of a flip (section IV). The simulator's object is a see-through ghost (it
would fight the learned surface for the same pixels); the legend's checkboxes show or hide each part.
"""
from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path
from typing import Sequence

import numpy as np


def flip_iterations(records: Sequence[dict]) -> list[int]:
    """Iterations whose flip was executed."""
    return [r["iteration"] for r in records if r.get("flip", {}).get("executed")]


def save_curves(records: Sequence[dict], path: str | Path, title: str = "", budget: float | None = None) -> Path:
    """PSNR (total, exposed, unexposed) of the evaluated iterations and the cumulative cost of
    every iteration; dashed lines mark flips. Returns the path. (A figure of its own, off pyplot,
    so that a run inside a notebook leaves the notebook's plotting alone.)"""
    from matplotlib.figure import Figure

    path = Path(path)
    ev = [r for r in records if "psnr" in r]
    it = [r["iteration"] for r in ev]
    fig = Figure(figsize=(11, 4))
    ax = fig.subplots(1, 2)
    for key, label, style in (("psnr", "total", "-o"), ("psnr_exposed", "exposed (camera above the centre)", "-s"),
                              ("psnr_unexposed", "unexposed (camera below the centre)", "-^")):
        ax[0].plot(it, [r["psnr"][key] for r in ev], style, label=label)
    ax[0].set_xlabel("iteration")
    ax[0].set_ylabel("PSNR of the ensemble mean (dB)")
    ax[0].set_title("model quality on the validation views")
    ax[1].plot([r["iteration"] for r in records], [r.get("cumulative_cost", 0.0) for r in records], "-o", c="C3")
    if budget is not None:
        ax[1].axhline(budget, c="k", ls=":", label=f"budget {budget:g}")
    ax[1].set_xlabel("iteration")
    ax[1].set_ylabel("cumulative cost Γ (eq. 8, α3 per flip)")
    ax[1].set_title("action cost")
    from matplotlib.ticker import MaxNLocator

    for a in ax:
        a.xaxis.set_major_locator(MaxNLocator(integer=True))
        for n, k in enumerate(flip_iterations(records)):
            a.axvline(k, c="grey", ls="--", lw=1, label="flip" if a is ax[0] and n == 0 else None)
        a.grid(alpha=0.3)
    ax[0].legend(fontsize=8)
    if budget is not None:
        ax[1].legend(fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path


#: The kinds of camera the replay draws: (frustum colour, legend label), in the legend's order.
CAMERA_KINDS: dict[str, tuple[str, str]] = {
    "initial": ("#101010", "initial views"),
    "chosen": ("#ffd400", "chosen views (and perturbed twins)"),
    "after_flip": ("#ff2bd6", "chosen views after the flip"),
    "reacquisition": ("#00e5ff", "pose re-acquisition views"),
    "set_aside": ("#ff3b30", "set aside: the robot hid the object"),
}
#: What each kind is, the legend's tooltip.
_KIND_NOTES = {
    "initial": "iteration 0: the views the model starts from",
    "chosen": "the view each iteration chose (eq. 6-8) and its perturbed twins, before any flip",
    "after_flip": "the views chosen at and after the flip's iteration, fused through the re-acquired pose",
    "reacquisition": "captures for the pose re-acquisition (iNeRF): the reference views before the flip "
                     "and the recovery views after it; not trained on",
    "set_aside": "captures kept out of training because the robot hid too much of the object",
}
#: Meshcat node of the learned surface and of the frustums of each camera kind (``cameras/<kind>``).
SURFACE_NODE, CAMERAS_NODE = "learned_surface", "cameras"
#: The replay's initial view: the camera looks at the object's centre, raised by ``_TARGET_RISE``
#: metres towards the arms' working height, from ``_EYE_OFFSET`` (metres, world) away.
_TARGET_RISE = 0.17
_EYE_OFFSET = np.array([0.09, -1.0, 0.28])
#: Opacity of the simulator's object in the replay (a ghost: the learned surface shows through it).
TRUTH_OPACITY = 0.3


def save_replay(wc, frames: list[np.ndarray], folder, path: str | Path, mesh=None, fps: float = 10.0,
                labels: Sequence[str] | None = None, title: str = "") -> Path:
    """Write ``replay.html`` for a run in the workcell ``wc``: its recorded ``frames`` (joint
    positions, one per :data:`actnerf_lite.active.recorder.REPLAY_DT` simulated seconds and at the
    end of every robot action; ``labels`` the recorder's ``"<iteration>:<action>"`` of each) played
    at ``fps``, with the cameras of the run folder ``folder`` (a
    :class:`~actnerf_lite.runfolder.RunFolder`) coloured by kind (:data:`CAMERA_KINDS`) and the
    learned ``mesh`` (object frame; its vertex colours, :func:`learned_surface`) at the believed
    object pose of each moment. The simulator's object is a ghost (:data:`TRUTH_OPACITY`, see
    :meth:`~actnerf_lite.viz.SceneViewer.ghost`), so that it does not fight the learned surface for
    the same pixels; the page's legend (a checkbox per part) and its *Scene* controls hide or show
    each part. A bar under the scene marks the iterations and the flips (:func:`replay_timeline`)
    and follows the animation."""
    import meshcat.animation
    import mujoco
    from matplotlib.colors import to_rgb

    from actnerf_lite.viz import SceneViewer

    data = mujoco.MjData(wc.model)
    data.qpos[:] = frames[0] if len(frames) else wc.data.qpos
    mujoco.mj_kinematics(wc.model, data)
    records = folder.records()
    flips = flip_iterations(records)
    cams = replay_cameras(folder, flips)
    timeline = replay_timeline(labels if labels is not None and len(labels) == len(frames) else [], flips)
    beliefs = _belief_track(cams, timeline, wc.believed_object_pose)
    target = beliefs[0][1][:3, 3] + np.array([0.0, 0.0, _TARGET_RISE])
    truth = wc.object_body
    with contextlib.redirect_stdout(io.StringIO()):  # meshcat announces its (temporary) server's URL
        viewer = SceneViewer(wc.model, data, camera=target + _EYE_OFFSET, target=target)
    with viewer:
        viewer.ghost(truth, TRUTH_OPACITY)
        counts = {}
        for kind, (colour, _) in CAMERA_KINDS.items():
            poses = np.array([c["T_world_cam"] for c in cams if c["kind"] == kind]).reshape(-1, 4, 4)
            counts[kind] = len(poses)
            if len(poses):
                rgb = np.tile(to_rgb(colour), (len(poses), 1))
                viewer.show_frustums(poses, wc.intr, colors=rgb, scale=0.06, name=f"{CAMERAS_NODE}/{kind}")
        surface = mesh is not None and len(getattr(mesh, "faces", [])) > 0
        if surface:
            viewer.show_mesh(mesh, beliefs[-1][1], name=SURFACE_NODE)
        if len(frames) > 1:
            anim = meshcat.animation.Animation(default_framerate=fps)
            for i, q in enumerate(frames):
                data.qpos[:] = q
                mujoco.mj_kinematics(wc.model, data)
                with anim.at_frame(viewer.vis, i) as frame:
                    for body, node in viewer.body_paths():
                        frame[node].set_transform(_body_pose(data, body))
            if surface:  # the surface follows the belief, which changes at the flips' ends
                keys = {}
                for n, (f, T) in enumerate(beliefs):
                    if n > 0 and f > 0:
                        keys[f - 1] = beliefs[n - 1][1]  # the belief before holds until the flip's end
                    keys[f] = T
                keys.setdefault(len(frames) - 1, beliefs[-1][1])
                for f in sorted(keys):
                    with anim.at_frame(viewer.vis, f) as frame:
                        frame[SURFACE_NODE].set_transform(keys[f])
            viewer.vis.set_animation(anim, play=True, repetitions=1)
        overlay = _overlay(title, counts, surface, viewer.body_path(truth), timeline, len(frames), fps)
        return viewer.static_html(path, overlay)


def learned_surface(learner, mesh):
    """A copy of ``mesh`` (object frame, e.g. :func:`actnerf_lite.nerf.metrics.density_mesh`)
    with the learner's colour at each vertex: the members' mean (the colour of the ensemble-mean
    render; the voxel fields' colour does not depend on the view)."""
    import torch
    import trimesh

    field = learner.field
    with torch.no_grad():
        pts = torch.as_tensor(np.asarray(mesh.vertices), dtype=torch.float32, device=field.table.device)
        rgb = field.query(pts)[1].mean(1).clamp(0, 1).cpu().numpy() if len(pts) else np.zeros((0, 3))
    rgba = np.concatenate([np.round(rgb * 255), np.full((len(rgb), 1), 255)], 1).astype(np.uint8)
    return trimesh.Trimesh(np.asarray(mesh.vertices), np.asarray(mesh.faces), vertex_colors=rgba, process=False)


def replay_cameras(folder, flips: Sequence[int] = ()) -> list[dict]:
    """Every camera of a run folder's captures, in order of iteration: ``{"kind", "iteration",
    "T_world_cam", "T_obj_cam"}`` with ``kind`` one of :data:`CAMERA_KINDS` (a training view of an
    iteration at or after an executed flip in ``flips`` is ``"after_flip"``; ``T_obj_cam`` only
    for training views)."""
    from actnerf_lite.runfolder import read_jsonl

    first_flip = min(flips) if len(flips) else None
    out = []
    for name in ("captures.jsonl", "recovery.jsonl", "set_aside.jsonl"):
        for row in read_jsonl(folder.captures_dir / name):
            k = int(row["iteration"])
            if name == "recovery.jsonl":
                kind = "reacquisition"
            elif name == "set_aside.jsonl":
                kind = "set_aside"
            else:
                kind = "initial" if k == 0 else "after_flip" if first_flip is not None and k >= first_flip else "chosen"
            out.append({"kind": kind, "iteration": k, "T_world_cam": np.array(row["T_world_cam"], float),
                        "T_obj_cam": np.array(row["T_obj_cam"], float) if "T_obj_cam" in row else None})
    return sorted(out, key=lambda c: c["iteration"])


def replay_timeline(labels: Sequence[str], flips: Sequence[int]) -> dict[str, list[tuple[int, int, int]]]:
    """Where the iterations and the executed flips (``flips``, :func:`flip_iterations`) fall among
    the replay's frames, from the recorder's frame ``labels`` (``"<iteration>:<action>"``):
    ``{"iterations": [(k, first, last frame)], "flips": [(k, first, last frame)]}``; a flip's frames
    run from the end of its iteration's previous action to its ``"<k>:flip"`` frame (one frame for
    a flip the robot does not perform: ActiveNeRF's external one)."""
    parsed = [(int(a), b) for a, _, b in (str(label).partition(":") for label in labels)]
    iterations: list[tuple[int, int, int]] = []
    for i, (k, _) in enumerate(parsed):
        if iterations and iterations[-1][0] == k:
            iterations[-1] = (k, iterations[-1][1], i)
        else:
            iterations.append((k, i, i))
    out = []
    for k in flips:
        ends = [i for i, (kk, action) in enumerate(parsed) if kk == k and action == "flip"]
        if not ends:
            continue
        end = ends[-1]
        first = next(f for kk, f, _ in iterations if kk == k)
        actions = [i for i in range(first, end) if parsed[i][1]]
        out.append((k, actions[-1] + 1 if actions else first, end))
    return {"iterations": iterations, "flips": out}


def _belief_track(cams: list[dict], timeline: dict, final: np.ndarray) -> list[tuple[int, np.ndarray]]:
    """The believed object pose over the replay: [(first frame, T_world_obj)], changing at the end
    of each flip. Before a flip it is the pose the last training view before it was fused through
    (T_world_cam T_obj_cam^-1); after the last one (or without flips) the run's final belief."""
    flips = timeline["flips"]
    out = []
    for n, start in enumerate([0] + [end for _, _, end in flips]):
        until = flips[n][0] if n < len(flips) else None
        if until is None:
            out.append((start, np.asarray(final, float)))
            continue
        views = [c for c in cams if c["T_obj_cam"] is not None and c["iteration"] < until
                 and (n == 0 or c["iteration"] >= flips[n - 1][0])]
        T = views[-1]["T_world_cam"] @ np.linalg.inv(views[-1]["T_obj_cam"]) if views else np.asarray(final, float)
        out.append((start, T))
    return out


def _overlay(title: str, counts: dict[str, int], surface: bool, truth_node: str, timeline: dict,
             n_frames: int, fps: float) -> str:
    """The replay page's legend (a visibility checkbox per part) and its timeline bar (iterations,
    flips, a playhead that follows meshcat's animation; a click seeks), with their script."""
    import html

    rows = [f'<summary>{html.escape(title) if title else "legend"}</summary>',
            '<div class="h">cameras (the small triangle: the image\'s top)</div>']
    for kind, (colour, label) in CAMERA_KINDS.items():
        if counts.get(kind):
            rows.append(f'<label data-kind="{kind}" title="{html.escape(_KIND_NOTES[kind])}"><input type="checkbox" '
                        f'checked data-node="{CAMERAS_NODE}/{kind}"><span class="sw" style="background:{colour}">'
                        f'</span>{html.escape(label)} ({counts[kind]})</label>')
    rows.append('<div class="h">object</div>')
    if surface:
        rows.append(f'<label data-kind="surface" title="marching cubes of the final model in its learned colours, '
                    f'at the believed object pose"><input type="checkbox" checked data-node="{SURFACE_NODE}">'
                    'learned surface (its colours)</label>')
    rows.append(f'<label data-kind="truth" title="the simulator\'s object, drawn see-through"><input '
                f'type="checkbox" checked data-node="{truth_node}">true object (see-through)</label>')
    bar = ""
    if n_frames > 1:
        span = n_frames - 1
        pct = lambda f: 100.0 * f / span  # noqa: E731
        parts = []
        for n, (k, a, b) in enumerate(timeline["iterations"]):
            right = b + 1 if b < span else span
            parts.append(f'<div class="it{n % 2}" title="iteration {k}" style="left:{pct(a):.3f}%;'
                         f'width:{pct(right) - pct(a):.3f}%">{k}</div>')
        for k, a, b in timeline["flips"]:
            parts.append(f'<div class="flip" data-flip="{k}" data-frame="{b}" title="flip of iteration {k}" '
                         f'style="left:{pct(a):.3f}%;width:max(3px, {pct(b) - pct(a):.3f}%)"></div>'
                         f'<div class="fliplabel" style="left:{pct(b):.3f}%">flip (iteration {k})</div>')
        blocks = "grey blocks: the iterations (numbered); " if timeline["iterations"] else ""
        bar = (f'<div id="actnerf-timeline" data-frames="{n_frames}" data-fps="{fps:g}">'
               '<button id="actnerf-play" type="button">pause</button>'
               f'<div id="actnerf-track">{"".join(parts)}<div id="actnerf-head"></div></div>'
               f'<div id="actnerf-caption">{blocks}<span class="fsw"></span> the flip; red line: now, '
               'click the bar to go there; <span id="actnerf-time"></span></div></div>')
    return _OVERLAY_TEMPLATE.replace("@ROWS@", "".join(rows)).replace("@BAR@", bar)


_OVERLAY_TEMPLATE = """
<style>
  #actnerf-legend { position: fixed; top: 8px; left: 8px; max-width: 300px; z-index: 10; padding: 6px 8px;
    background: rgba(255, 255, 255, 0.88); border-radius: 4px; font: 12px/1.35 sans-serif; color: #111; }
  #actnerf-legend summary { font-weight: bold; cursor: pointer; }
  #actnerf-legend .h { margin-top: 4px; color: #444; font-style: italic; }
  #actnerf-legend label { display: block; cursor: pointer; }
  #actnerf-legend input { margin: 0 4px 0 0; vertical-align: -2px; }
  #actnerf-legend .sw { display: inline-block; width: 16px; height: 4px; margin-right: 5px; vertical-align: 3px; }
  #actnerf-timeline { position: fixed; left: 8px; right: 8px; bottom: 8px; z-index: 10; padding: 4px 8px;
    background: rgba(255, 255, 255, 0.88); border-radius: 4px; font: 12px/1.3 sans-serif; color: #111; }
  #actnerf-play { position: absolute; left: 8px; top: 16px; width: 52px; font-size: 12px; }
  #actnerf-track { position: relative; height: 20px; margin: 14px 0 2px 64px; cursor: pointer; }
  #actnerf-track > div { position: absolute; top: 0; height: 100%; box-sizing: border-box; overflow: hidden;
    font-size: 11px; padding-left: 2px; white-space: nowrap; }
  #actnerf-track .it0 { background: #d9d9d9; } #actnerf-track .it1 { background: #bdbdbd; }
  #actnerf-track .flip { background: #ff7f0e; border-right: 2px solid #b35200; padding: 0; }
  #actnerf-track .fliplabel { top: -14px; height: 14px; overflow: visible; transform: translateX(-50%);
    color: #b35200; font-weight: bold; padding: 0; }
  #actnerf-head { width: 2px; margin-left: -1px; padding: 0; background: #d62728; left: 0; }
  #actnerf-caption { margin-left: 64px; color: #444; }
  #actnerf-caption .fsw { display: inline-block; width: 12px; height: 9px; background: #ff7f0e; }
</style>
<details id="actnerf-legend" open>@ROWS@</details>
@BAR@
<script>
(function () {
  var node = function (path) { return viewer.scene_tree.find(path.split("/").filter(function (s) { return s; })); };
  var boxes = document.querySelectorAll("#actnerf-legend input[data-node]");
  var bar = document.getElementById("actnerf-timeline");
  var track = document.getElementById("actnerf-track"), head = document.getElementById("actnerf-head");
  var play = document.getElementById("actnerf-play"), clock = document.getElementById("actnerf-time");
  var now = function (a) { return a.actions.reduce(function (t, x) { return Math.max(t, x.time); }, 0); };
  var draw = function () {  // the checkboxes follow the scene (its Scene controls too), the bar the animation
    boxes.forEach(function (box) { box.checked = node("meshcat/" + box.dataset.node).object.visible; });
    if (bar) {
      var a = viewer.animator, t = now(a);
      head.style.left = (a.duration > 0 ? 100 * t / a.duration : 0) + "%";
      play.textContent = a.playing ? "pause" : "play";
      clock.textContent = t.toFixed(1) + " s of " + a.duration.toFixed(1) + " s";
    }
  };
  boxes.forEach(function (box) {
    box.addEventListener("change", function () {
      node("meshcat/" + box.dataset.node).set_property("visible", box.checked);
      viewer.set_dirty();
      draw();
    });
  });
  if (bar) {
    track.addEventListener("click", function (e) {
      var a = viewer.animator, r = track.getBoundingClientRect();
      var t = Math.max(0, Math.min(1, (e.clientX - r.left) / r.width)) * a.duration;
      a.seek(t); a.display_progress(t); draw();
    });
    play.addEventListener("click", function () {
      var a = viewer.animator;
      if (a.playing) { a.pause(); } else { a.play(); }
      draw();
    });
  }
  var tick = function () { draw(); window.requestAnimationFrame(tick); };
  window.requestAnimationFrame(tick);
})();
</script>
"""


def _body_pose(data, body: int) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = data.xmat[body].reshape(3, 3)
    T[:3, 3] = data.xpos[body]
    return T


# ---------------------------------------------------------------------------------- notebooks
def load_run(folder: str | Path) -> tuple[dict, list[dict], dict | None]:
    """(config, iteration records, final metrics or None) of a run folder."""
    from actnerf_lite.runfolder import RunFolder

    f = RunFolder(folder)
    metrics = json.loads(f.metrics_path.read_text()) if f.finished else None
    return f.read_config()["loop"], f.records(), metrics


def plot_psnr_runs(runs: dict[str, str | Path], path: str | Path | None = None):
    """Exposed and unexposed PSNR against the iteration for several runs ({label: folder}), one
    panel each, flips marked. Returns the figure (saved to ``path`` when given)."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for n, (label, folder) in enumerate(runs.items()):
        _, records, _ = load_run(folder)
        ev = [r for r in records if "psnr" in r]
        it = [r["iteration"] for r in ev]
        for a, key in zip(ax, ("psnr_exposed", "psnr_unexposed")):
            a.plot(it, [r["psnr"][key] for r in ev], "-o", c=f"C{n}", label=label)
            for k in flip_iterations(records):
                a.axvline(k, c=f"C{n}", ls="--", lw=1)
    ax[0].set_title("exposed views (camera above the object's centre)")
    ax[1].set_title("unexposed views (camera below the centre)")
    for a in ax:
        a.set_xlabel("iteration")
        a.grid(alpha=0.3)
    ax[0].set_ylabel("PSNR of the ensemble mean (dB)")
    ax[0].legend(title="dashed: flip", fontsize=8)
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=110)
    return fig


def plot_pose_error(runs: dict[str, str | Path], path: str | Path | None = None):
    """The believed object pose's error (rotation in degrees, position in mm) against the iteration
    for several runs ({label: folder}), flips marked: after a flip it starts at the re-acquisition's
    error and, with pose refinement, falls as the pose group's correction trains. Returns the figure
    (saved to ``path`` when given)."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(11, 3.8))
    for n, (label, folder) in enumerate(runs.items()):
        _, records, _ = load_run(folder)
        it = [r["iteration"] for r in records if "believed_object_error" in r]
        err = [r["believed_object_error"] for r in records if "believed_object_error" in r]
        ax[0].plot(it, [e["rot_deg"] for e in err], "-o", ms=3, c=f"C{n}", label=label)
        ax[1].plot(it, [1000 * e["pos_m"] for e in err], "-o", ms=3, c=f"C{n}", label=label)
        for k in flip_iterations(records):
            for a in ax:
                a.axvline(k, c=f"C{n}", ls="--", lw=1)
        for r in records:  # the re-acquisition's own error, before the iteration's training
            f = r.get("flip", {})
            if f.get("executed") and "true_rot_err_deg" in f:
                ax[0].plot(r["iteration"], f["true_rot_err_deg"], "x", ms=9, mew=2, c=f"C{n}")
                ax[1].plot(r["iteration"], 1000 * f["true_pos_err_m"], "x", ms=9, mew=2, c=f"C{n}")
    ax[0].set_title("rotation error of the believed object pose")
    ax[1].set_title("position error of the believed object pose")
    ax[0].set_ylabel("error (degrees)")
    ax[1].set_ylabel("error (mm)")
    for a in ax:
        a.set_xlabel("iteration")
        a.set_ylim(bottom=0)
        a.grid(alpha=0.3)
    ax[0].legend(title="dashed: flip; x: re-acquired pose", fontsize=8)
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=110)
    return fig


def mean_curve(folders: list[str | Path], metric: str = "psnr") -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """(iterations, mean, sample sd (ddof 1; 0 for one run), runs) of a PSNR ``metric`` ("psnr", "psnr_exposed" or
    "psnr_unexposed") over the finished runs among ``folders``, at the evaluation iterations they
    share (a run stopped by a budget contributes up to its last one)."""
    from actnerf_lite.runfolder import RunFolder

    curves = []
    for folder in folders:
        if not RunFolder(folder).finished:
            continue
        _, records, _ = load_run(folder)
        curves.append({r["iteration"]: r["psnr"][metric] for r in records if "psnr" in r})
    if not curves:
        return np.zeros(0), np.zeros(0), np.zeros(0), 0
    its = sorted(set().union(*curves))
    vals = [[c[i] for c in curves if i in c] for i in its]
    keep = [n for n, v in enumerate(vals) if len(v) == len(curves)] or list(range(len(its)))
    its = np.array([its[n] for n in keep])
    sd = [np.std(vals[n], ddof=1) if len(vals[n]) > 1 else 0.0 for n in keep]  # the sample sd, as the tables'
    return its, np.array([np.mean(vals[n]) for n in keep]), np.array(sd), len(curves)


def plot_curves(panels: dict[str, dict[str, list[str | Path]]], metric: str = "psnr", title: str = "",
                path: str | Path | None = None):
    """One panel per key of ``panels`` (e.g. an object), one line per label in it: the mean
    ``metric`` PSNR over its runs against the iteration, the band one sd over seeds (the paper's
    Fig. 5 and 6). Returns the figure (saved to ``path`` when given)."""
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    names = {"psnr": "PSNR, all validation views", "psnr_exposed": "PSNR, exposed views (camera above the centre)",
             "psnr_unexposed": "PSNR, unexposed views (camera below the centre)"}
    short = {"psnr": "PSNR, all views (dB)", "psnr_exposed": "PSNR, exposed views (dB)",
             "psnr_unexposed": "PSNR, unexposed views (dB)"}
    n = max(1, len(panels))
    fig, axes = plt.subplots(1, n, figsize=(max(6.5, 3.6 * n + 1.0), 3.8), squeeze=False)
    for a, (panel, lines) in zip(axes[0], panels.items()):
        for k, (label, folders) in enumerate(lines.items()):
            it, mean, sd, runs = mean_curve(folders, metric)
            if runs == 0:
                continue
            a.plot(it, mean, "-o", ms=3, c=f"C{k}", label=f"{label} (n={runs})")
            a.fill_between(it, mean - sd, mean + sd, color=f"C{k}", alpha=0.15, lw=0)
        a.set_title(panel)
        a.set_xlabel("iteration")
        a.xaxis.set_major_locator(MaxNLocator(integer=True))
        a.grid(alpha=0.3)
        if a.lines:
            a.legend(fontsize=7)
        else:
            a.text(0.5, 0.5, "no finished runs yet", ha="center", va="center", transform=a.transAxes)
    axes[0][0].set_ylabel(short.get(metric, f"{metric} (dB)"))
    fig.suptitle(title or names.get(metric, metric))
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=110)
    return fig


def embed_page(path: str | Path, height: int = 520):
    """An HTML page (e.g. replay.html) embedded in a notebook cell: an :class:`IPython.display.IFrame`
    that carries the page itself (``<iframe srcdoc=...>``), so the saved notebook, and a static site
    made from it, still shows it without a server."""
    import html

    from IPython.display import IFrame

    class PageFrame(IFrame):
        iframe = '<iframe srcdoc="{src}" width="{width}" height="{height}" {extras}></iframe>'

    page = Path(path).read_text(encoding="utf-8")
    return PageFrame(html.escape(page, quote=True), "100%", height,
                     extras=['style="border: none"', f'title="{html.escape(Path(path).name)}"'])


def load_model(path: str | Path):
    """A learner saved in a run folder (``model.pt``, ``before_flip.pt``), of the kind its state
    names (:func:`actnerf_lite.active.learners.load_learner`)."""
    from actnerf_lite.active.learners import load_learner

    return load_learner(path)


def lowest_views(folder: str | Path, n: int = 4):
    """The run's ``n`` lowest validation cameras (the most steeply below the object) and their
    ground truth: ``(poses (n, 4, 4), truth GroundTruthViews, intrinsics)``, the views of
    :func:`below_views`."""
    from actnerf_lite.cameras import Intrinsics
    from actnerf_lite.configs import CandidateConfig, LoopConfig
    from actnerf_lite.constants import CAMERA_FOVY_DEG
    from actnerf_lite.objects import load_object
    from actnerf_lite.objects.views import exposed_mask, initial_shell_radius, loop_validation, shell_validation_poses

    cfg, _, _ = load_run(folder)
    obj = load_object(cfg["object"], cfg.get("object_size"), cfg.get("up_axis", "z"))
    intr = Intrinsics(cfg["image_size"], cfg["image_size"], CAMERA_FOVY_DEG)
    min_r = cfg.get("min_shell_radius", LoopConfig.min_shell_radius)
    shell = tuple(cfg.get("planner", {}).get("shell", CandidateConfig.shell))
    poses = shell_validation_poses(cfg["n_validation"], initial_shell_radius(obj, min_r), shell)
    below = poses[~exposed_mask(poses)]
    below = below[np.argsort(below[:, 2, 3] / np.linalg.norm(below[:, :3, 3], axis=1))[:n]]
    return below, loop_validation(obj, intr, n, min_r, shell, poses=below), intr


def below_views(folder: str | Path, n: int = 4, path: str | Path | None = None):
    """Ground truth and the model's renders from below the object (the lowest validation views,
    :func:`lowest_views`), before the flip (``before_flip.pt``) and at the end (``model.pt``).
    Returns the figure."""
    import matplotlib.pyplot as plt

    folder = Path(folder)
    below, views, intr = lowest_views(folder, n)
    truth = views.rgb
    obj_name = load_run(folder)[0]["object"]
    rows = [("ground truth", truth)]
    for name, label in (("before_flip.pt", "model before the flip"), ("model.pt", "model at the end")):
        if (folder / name).exists():
            rows.append((label, load_model(folder / name).render(below, intr).mean_rgb.clamp(0, 1).cpu().numpy()))
    fig, ax = plt.subplots(len(rows), n, figsize=(2.3 * n, 2.4 * len(rows)), squeeze=False)
    for i, (label, images) in enumerate(rows):
        for j in range(n):
            ax[i, j].imshow(images[j])
            ax[i, j].set_xticks([])
            ax[i, j].set_yticks([])
            elev = np.degrees(np.arcsin(below[j, 2, 3] / np.linalg.norm(below[j, :3, 3])))
            ax[i, j].set_title(f"{label}\nelevation {elev:.0f}°" if j == 0 else f"elevation {elev:.0f}°", fontsize=8)
    fig.suptitle(f"{obj_name} seen from below")
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=110)
    return fig
