"""Meshcat views of a MuJoCo scene, camera frustums, candidate views and learned meshes.

``SceneViewer(model, data)`` starts its own meshcat server and draws every *visual* geom of any
MuJoCo model, grouped by body, so that :meth:`SceneViewer.update` only sends one transform per
moving body. It works live in JupyterLab (``viewer.jupyter_cell()``, the last expression of a
cell) and as a standalone page (:meth:`SceneViewer.static_html`) that embeds meshcat's JavaScript
and the whole scene, so it opens offline.

Which geoms are drawn: a geom is *hidden* when its ``group`` is >= 3 (the MuJoCo convention for
collision-only geoms, used by gymnasium-robotics' Panda and the menagerie) or its rgba alpha is 0.
Height fields and SDF geoms are not drawn. A geom's colour is its material's rgba when it has a
material and its own rgba is MuJoCo's default grey, else its own rgba (MuJoCo's precedence); a
mesh whose material has a 2-D RGB texture is drawn textured.

Meshcat and MuJoCo both use z-up world frames, so transforms pass through unchanged. Meshcat
0.3.2's ``Visualizer.close()`` raises; :meth:`SceneViewer.close` terminates the server process
it started (``vis.window.server_proc``) instead.
"""
from __future__ import annotations

import io
import subprocess
from pathlib import Path
from typing import Any

import matplotlib
import meshcat
import meshcat.geometry as mg
import mujoco
import numpy as np
import trimesh
from PIL import Image

from actnerf_lite.cameras import Intrinsics
from actnerf_lite.constants import CAMERA_FOVY_DEG
from actnerf_lite.geometry import make_pose, matrix_from_quat_wxyz

#: geoms in this group or above are collision-only helpers and are not drawn
HIDDEN_GROUP = 3
_DEFAULT_GEOM_RGBA = np.array([0.5, 0.5, 0.5, 1.0], dtype=np.float32)  # MuJoCo's internal default
_PLANE_HALF_SIZE = 5.0  # half-extent drawn for an infinite (size 0) MuJoCo plane
_ROOT = "mujoco"  # meshcat path of the MuJoCo model's bodies
_Z_TO_Y = np.array([[1, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]], dtype=float)  # Rx(+90)


# --------------------------------------------------------------------------------------------
# small helpers
# --------------------------------------------------------------------------------------------
def _hex(rgb: np.ndarray) -> int:
    """0xRRGGBB from RGB floats in [0, 1]."""
    r, g, b = (np.clip(np.asarray(rgb[:3], float), 0.0, 1.0) * 255).round().astype(int)
    return int(r) << 16 | int(g) << 8 | int(b)


def _material(rgba: np.ndarray, texture: mg.Texture | None = None, vertex_colors: bool = False) -> mg.Material:
    """A Lambert material with the rgba's colour and opacity (white under a texture)."""
    alpha = float(rgba[3])
    return mg.MeshLambertMaterial(
        color=0xFFFFFF if texture is not None or vertex_colors else _hex(rgba),
        opacity=alpha, transparent=alpha < 1.0, map=texture, vertexColors=vertex_colors)


def _colors(values: np.ndarray, cmap: str = "viridis") -> np.ndarray:
    """(N, 3) RGB in [0, 1]: ``values`` (N,) mapped through a matplotlib colormap (min..max), or
    ``values`` returned as is when it already is (N, 3) RGB."""
    v = np.asarray(values, float)
    if v.ndim == 2 and v.shape[1] in (3, 4):
        return np.clip(v[:, :3], 0.0, 1.0)
    lo, hi = (float(v.min()), float(v.max())) if v.size else (0.0, 1.0)
    t = (v - lo) / (hi - lo) if hi > lo else np.zeros_like(v)
    return matplotlib.colormaps[cmap](t)[:, :3]


def _safe(name: str, fallback: str) -> str:
    """A meshcat path element: MuJoCo names may contain '/', which meshcat would nest."""
    return name.replace("/", ".") if name else fallback


class _UVMeshGeometry(mg.TriangularMeshGeometry):
    """meshcat's triangle mesh plus per-vertex texture coordinates (three.js ``uv``)."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, uv: np.ndarray):
        super().__init__(vertices, faces)
        self.uv = np.asarray(uv, dtype=np.float32)

    def lower(self, object_data: Any) -> dict:
        data = super().lower(object_data)
        data["data"]["attributes"]["uv"] = mg.pack_numpy_array(self.uv.T)
        return data


def _png_texture(image: np.ndarray | Image.Image) -> mg.ImageTexture:
    """A meshcat texture from an (H, W, 3|4) uint8 image (row 0 at the top)."""
    buf = io.BytesIO()
    (image if isinstance(image, Image.Image) else Image.fromarray(np.asarray(image, np.uint8))).save(buf, "PNG")
    return mg.ImageTexture(mg.PngImage(buf.getvalue()))


def mesh_object(mesh: trimesh.Trimesh, color: Any = None) -> mg.Mesh:
    """A meshcat object for a trimesh: uniform ``color`` (RGB/RGBA in [0, 1]) if given, else the
    mesh's own texture or vertex colours, else light grey."""
    if color is not None:
        rgba = np.ones(4)
        rgba[: len(color)] = np.asarray(color, float)[:4]
        return mg.Mesh(mg.TriangularMeshGeometry(mesh.vertices, mesh.faces), _material(rgba))
    visual = mesh.visual
    opaque = np.ones(4)
    image = getattr(getattr(visual, "material", None), "image", None)
    if getattr(visual, "kind", None) == "texture" and getattr(visual, "uv", None) is not None and image is not None:
        geometry = _UVMeshGeometry(mesh.vertices, mesh.faces, visual.uv)
        return mg.Mesh(geometry, _material(opaque, texture=_png_texture(image.convert("RGB"))))
    if getattr(visual, "kind", None) == "vertex":
        rgb = np.asarray(visual.vertex_colors, float)[:, :3] / 255.0
        return mg.Mesh(mg.TriangularMeshGeometry(mesh.vertices, mesh.faces, color=rgb),
                       _material(opaque, vertex_colors=True))
    return mg.Mesh(mg.TriangularMeshGeometry(mesh.vertices, mesh.faces), _material(np.array([0.8, 0.8, 0.8, 1.0])))


# --------------------------------------------------------------------------------------------
# MuJoCo geoms -> meshcat objects
# --------------------------------------------------------------------------------------------
def is_visible(model: mujoco.MjModel, geom: int) -> bool:
    """True for a geom that is drawn: group < :data:`HIDDEN_GROUP` and alpha > 0."""
    return model.geom_group[geom] < HIDDEN_GROUP and _geom_rgba(model, geom)[3] > 0


def _geom_rgba(model: mujoco.MjModel, geom: int) -> np.ndarray:
    rgba = model.geom_rgba[geom]
    mat = model.geom_matid[geom]
    if mat >= 0 and np.allclose(rgba, _DEFAULT_GEOM_RGBA):
        return np.asarray(model.mat_rgba[mat], float)
    return np.asarray(rgba, float)


def _mujoco_texture(model: mujoco.MjModel, geom: int) -> mg.ImageTexture | None:
    """The 2-D RGB texture of a geom's material, if any."""
    mat = model.geom_matid[geom]
    if mat < 0:
        return None
    tex = model.mat_texid[mat][mujoco.mjtTextureRole.mjTEXROLE_RGB]
    if tex < 0 or model.tex_type[tex] != mujoco.mjtTexture.mjTEXTURE_2D:
        return None
    h, w, c = model.tex_height[tex], model.tex_width[tex], model.tex_nchannel[tex]
    adr = model.tex_adr[tex]
    pixels = model.tex_data[adr: adr + h * w * c].reshape(h, w, c)
    return _png_texture(pixels[..., :3] if c >= 3 else np.repeat(pixels[..., :1], 3, axis=2))


def _mesh_geometry(model: mujoco.MjModel, geom: int, textured: bool) -> mg.Geometry:
    mid = model.geom_dataid[geom]
    va, vn = model.mesh_vertadr[mid], model.mesh_vertnum[mid]
    fa, fn = model.mesh_faceadr[mid], model.mesh_facenum[mid]
    verts, faces = model.mesh_vert[va: va + vn], model.mesh_face[fa: fa + fn]
    ta = model.mesh_texcoordadr[mid]
    if not textured or ta < 0:
        return mg.TriangularMeshGeometry(verts, faces)
    # vertices and texture coordinates are indexed separately: one vertex per face corner
    uv = model.mesh_texcoord[ta + model.mesh_facetexcoord[fa: fa + fn].reshape(-1)]
    uv = np.column_stack([uv[:, 0], 1.0 - uv[:, 1]])  # MuJoCo's v runs down the image, three.js' up
    return _UVMeshGeometry(verts[faces.reshape(-1)], np.arange(3 * fn).reshape(fn, 3), uv)


def geom_object(model: mujoco.MjModel, geom: int) -> tuple[mg.Mesh, np.ndarray] | None:
    """The meshcat object of one geom and its pose in its body's frame, or None if not drawable."""
    gtype, size = model.geom_type[geom], model.geom_size[geom]
    T = make_pose(matrix_from_quat_wxyz(model.geom_quat[geom]), model.geom_pos[geom])
    texture = _mujoco_texture(model, geom) if gtype == mujoco.mjtGeom.mjGEOM_MESH else None
    G = mujoco.mjtGeom
    if gtype == G.mjGEOM_BOX:
        geometry = mg.Box(2 * size)
    elif gtype == G.mjGEOM_SPHERE:
        geometry = mg.Sphere(size[0])
    elif gtype == G.mjGEOM_ELLIPSOID:
        geometry = mg.Ellipsoid(size)
    elif gtype == G.mjGEOM_CYLINDER:  # three.js cylinders run along y, MuJoCo's along z
        geometry, T = mg.Cylinder(2 * size[1], size[0]), T @ _Z_TO_Y
    elif gtype == G.mjGEOM_CAPSULE:
        cap = trimesh.creation.capsule(height=2 * size[1], radius=size[0], count=[16, 16])
        geometry = mg.TriangularMeshGeometry(cap.vertices, cap.faces)
    elif gtype == G.mjGEOM_PLANE:
        sx, sy = (s if s > 0 else _PLANE_HALF_SIZE for s in size[:2])
        geometry = mg.TriangularMeshGeometry([[-sx, -sy, 0], [sx, -sy, 0], [sx, sy, 0], [-sx, sy, 0]],
                                             [[0, 1, 2], [0, 2, 3]])
    elif gtype == G.mjGEOM_MESH:
        geometry = _mesh_geometry(model, geom, textured=texture is not None)
    else:  # height fields, SDFs
        return None
    return mg.Mesh(geometry, _material(_geom_rgba(model, geom), texture)), T


def _as_model_data(scene: Any, data: mujoco.MjData | None = None) -> tuple[mujoco.MjModel, mujoco.MjData | None]:
    """(model, data) from an object with ``.model``/``.data``, a (model, data) pair or a model."""
    if isinstance(scene, (tuple, list)):
        scene, data = scene[0], (scene[1] if len(scene) > 1 and data is None else data)
    if isinstance(scene, mujoco.MjModel):
        return scene, data
    if hasattr(scene, "model"):
        return scene.model, data if data is not None else getattr(scene, "data", None)
    raise TypeError(f"expected a mujoco.MjModel, a (model, data) pair or an object with .model, got {type(scene)}")


def frustum_segments(poses: np.ndarray, intr: Intrinsics, scale: float) -> np.ndarray:
    """End points of the line segments that draw camera frustums, (N, 22, 3): 11 pairs each.

    Each frustum: 4 edges from the centre to the image corners at depth ``scale`` (the camera
    looks along -z, +y up), the 4 image-rectangle edges, and a small triangle above the image's
    top edge that shows which way is up.
    """
    poses = np.asarray(poses, float).reshape(-1, 4, 4)
    hy = scale * np.tan(np.radians(intr.fovy_deg) / 2)
    hx = hy * intr.width / intr.height
    c = np.array([[-hx, hy, -scale], [hx, hy, -scale], [hx, -hy, -scale], [-hx, -hy, -scale]])
    tip = np.array([0.0, 1.6 * hy, -scale])
    top_l, top_r = np.array([-0.5 * hx, hy, -scale]), np.array([0.5 * hx, hy, -scale])
    o = np.zeros(3)
    local = np.array([o, c[0], o, c[1], o, c[2], o, c[3],
                      c[0], c[1], c[1], c[2], c[2], c[3], c[3], c[0],
                      top_l, tip, tip, top_r, top_r, top_l])  # (22, 3)
    return np.einsum("nij,kj->nki", poses[:, :3, :3], local) + poses[:, None, :3, 3]


# --------------------------------------------------------------------------------------------
# the viewer
# --------------------------------------------------------------------------------------------
class SceneViewer:
    """A meshcat view of a MuJoCo model; see the module docstring for what is drawn.

    Args:
        model: any MuJoCo model.
        data: its state (kinematics are computed if ``data`` has never been through them);
            default: the model's initial state.
        zmq_url: connect to a running meshcat server instead of starting one (``close`` then
            leaves that server alone).
        camera: eye position of the browser's camera; default: picked from the model's extent.
        target: the point the camera looks at and orbits (world); default: the origin.
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData | None = None,
                 zmq_url: str | None = None, camera: np.ndarray | None = None,
                 target: np.ndarray | None = None):
        self.model = model
        self.vis = meshcat.Visualizer(zmq_url=zmq_url)
        self._bodies: list[tuple[int, str]] = []  # (body id, meshcat path) of drawn moving bodies
        self._draw_model()
        if data is None:
            data = mujoco.MjData(model)
        self.update(data)
        self.set_camera(camera if camera is not None else self._default_eye(data), target)

    # ---- the MuJoCo model ---------------------------------------------------------------
    def body_path(self, body: int) -> str:
        """The meshcat path of a MuJoCo body (its geoms are drawn under it)."""
        return f"{_ROOT}/{_safe(self.model.body(body).name, f'body{body}')}"

    def _draw_model(self) -> None:
        m = self.model
        drawn: set[int] = set()
        for g in range(m.ngeom):
            if not is_visible(m, g):
                continue
            made = geom_object(m, g)
            if made is None:
                continue
            obj, T_body_geom = made
            body = int(m.geom_bodyid[g])
            node = self.vis[self.body_path(body)][_safe(m.geom(g).name, f"geom{g}")]
            node.set_object(obj)
            node.set_transform(T_body_geom)
            drawn.add(body)
        self._bodies = [(b, self.body_path(b)) for b in sorted(drawn) if b != 0]

    def ghost(self, body: int, opacity: float = 0.3) -> None:
        """Redraw a body's geoms see-through (``opacity`` times their own) and without writing depth,
        so that a surface drawn where they are (e.g. a learned model of them) shows through them
        instead of fighting them for the same pixels."""
        m = self.model
        for g in range(m.ngeom):
            made = geom_object(m, g) if m.geom_bodyid[g] == body and is_visible(m, g) else None
            if made is None:
                continue
            obj, _ = made
            obj.material.opacity = float(obj.material.opacity) * opacity
            obj.material.transparent = True
            obj.material.properties["depthWrite"] = False
            self.vis[self.body_path(body)][_safe(m.geom(g).name, f"geom{g}")].set_object(obj)

    def body_paths(self) -> list[tuple[int, str]]:
        """(body id, meshcat path) of every drawn moving body (what an animation moves)."""
        return list(self._bodies)

    def _default_eye(self, data: mujoco.MjData) -> np.ndarray:
        """An eye that sees every drawn geom but planes (floors) from the front right, above."""
        m = self.model
        drawn = [g for g in range(m.ngeom) if is_visible(m, g) and m.geom_type[g] != mujoco.mjtGeom.mjGEOM_PLANE]
        reach = max([np.linalg.norm(data.geom_xpos[g]) + m.geom_rbound[g] for g in drawn], default=1.0)
        return np.array([1.0, -1.1, 0.8]) / np.linalg.norm([1.0, -1.1, 0.8]) * 2.2 * max(reach, 0.2)

    def update(self, data: mujoco.MjData) -> None:
        """Move the drawn bodies to ``data``'s poses (one transform per moving body)."""
        if not np.any(data.xmat[0]):  # a fresh MjData: positions not computed yet
            mujoco.mj_kinematics(self.model, data)
        for body, path in self._bodies:
            self.vis[path].set_transform(make_pose(data.xmat[body].reshape(3, 3), data.xpos[body]))

    # ---- overlays ------------------------------------------------------------------------
    def show_frustums(self, poses: np.ndarray, intr: Intrinsics, colors: np.ndarray | None = None,
                      scale: float = 0.05, cmap: str = "viridis", name: str = "frustums") -> None:
        """Camera frustums (camera-to-world ``poses``, (N, 4, 4)) as lines, ``scale`` metres deep.

        ``colors``: (N,) values such as iteration indices, mapped through ``cmap`` (default: the
        index of each pose, so early views are dark and late ones yellow), or (N, 3) RGB.
        """
        poses = np.asarray(poses, float).reshape(-1, 4, 4)
        rgb = _colors(np.arange(len(poses)) if colors is None else colors, cmap)
        points = frustum_segments(poses, intr, scale)  # (N, 22, 3)
        point_rgb = np.repeat(rgb[:, None, :], points.shape[1], axis=1)
        geometry = mg.PointsGeometry(points.reshape(-1, 3).T.astype(np.float32),
                                     color=point_rgb.reshape(-1, 3).T.astype(np.float32))
        self.vis[name].set_object(mg.LineSegments(geometry, mg.LineBasicMaterial(vertexColors=True)))

    def show_candidates(self, poses_or_positions: np.ndarray, values: np.ndarray | None = None,
                        cmap: str = "viridis", size: float = 0.025, name: str = "candidates") -> None:
        """Candidate views as points coloured by ``values`` (N,) through ``cmap``.

        Accepts positions (N, 3) or camera-to-world poses (N, 4, 4); for poses a short line
        from each point shows the viewing direction (-z).
        """
        a = np.asarray(poses_or_positions, float)
        positions = a[:, :3, 3] if a.ndim == 3 else a.reshape(-1, 3)
        rgb = _colors(np.zeros(len(positions)) if values is None else values, cmap).astype(np.float32)
        self.vis[name]["points"].set_object(
            mg.PointCloud(positions.T.astype(np.float32), rgb.T, size=size))
        if a.ndim == 3:
            tips = positions - 3 * size * a[:, :3, 2]
            segs = np.stack([positions, tips], axis=1).reshape(-1, 3).T.astype(np.float32)
            geometry = mg.PointsGeometry(segs, color=np.repeat(rgb, 2, axis=0).T)
            self.vis[name]["directions"].set_object(
                mg.LineSegments(geometry, mg.LineBasicMaterial(vertexColors=True)))

    def show_mesh(self, mesh: trimesh.Trimesh, T_world_obj: np.ndarray | None = None,
                  name: str = "mesh", color: Any = None) -> None:
        """A mesh (e.g. the learned model) at ``T_world_obj``; see :func:`mesh_object` for colour."""
        self.vis[name].set_object(mesh_object(mesh, color))
        self.vis[name].set_transform(np.eye(4) if T_world_obj is None else np.asarray(T_world_obj, float))

    def clear(self, name: str) -> None:
        """Remove what was drawn under ``name`` (e.g. ``"frustums"``, ``"mesh"``, ``"mujoco"``)."""
        self.vis[name].delete()

    def set_camera(self, eye: np.ndarray, target: np.ndarray | None = None) -> None:
        """Put the browser's camera at ``eye`` looking at ``target`` (world, z up; default: the
        origin), the point its mouse controls orbit."""
        target = np.zeros(3) if target is None else np.asarray(target, float)
        # meshcat 0.3.2's orbit controls look at three.js' origin (it has no command for their
        # target): the drawn scene and the floor grid are moved by -target, so the origin is the target
        shift = make_pose(np.eye(3), -target)
        for root in (self.vis, self.vis["/Grid"], self.vis["/Axes"]):
            root.set_transform(shift)
        x, y, z = np.asarray(eye, float) - target
        # the default camera hangs under a node that turns three.js' y-up into meshcat's z-up
        self.vis["/Cameras/default/rotated/<object>"].set_property("position", [x, z, -y])

    # ---- output and lifetime -------------------------------------------------------------
    def jupyter_cell(self, height: int = 500):
        """The live viewer as an IPython HTML iframe (make it the last expression of a cell)."""
        return self.vis.jupyter_cell(height=height)

    def render_static(self, height: int = 500):
        """A snapshot of the scene as an IPython HTML iframe that needs no server (remote kernels)."""
        return self.vis.render_static(height=height)

    def static_html(self, path: str | Path, overlay: str = "") -> Path:
        """Write the scene as a standalone HTML page (meshcat's JS inline; opens offline);
        ``overlay``: HTML (e.g. a legend and its script) added at the end of the page's body,
        where a script finds the meshcat viewer as ``viewer``."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        page = self.vis.static_html()
        if overlay:
            end = page.rindex("</body>")
            page = page[:end] + overlay + page[end:]
        path.write_text(page, encoding="utf-8")
        return path

    @property
    def server_proc(self) -> subprocess.Popen | None:
        """The meshcat server process this viewer started (None when it connected to one)."""
        return getattr(self.vis.window, "server_proc", None)

    def close(self) -> None:
        """Stop the meshcat server this viewer started (meshcat 0.3.2's ``close()`` raises)."""
        window = self.vis.window
        window.zmq_socket.close(linger=0)
        proc = self.server_proc
        if proc is not None and proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        if proc is not None:
            for pipe in (proc.stdout, proc.stderr):
                if pipe is not None:
                    pipe.close()

    def __enter__(self) -> "SceneViewer":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def static_html(scene: Any, path: str | Path, data: mujoco.MjData | None = None,
                frustums: np.ndarray | None = None, intr: Intrinsics | None = None,
                frustum_colors: np.ndarray | None = None,
                candidates: np.ndarray | None = None, values: np.ndarray | None = None,
                mesh: trimesh.Trimesh | None = None, T_world_mesh: np.ndarray | None = None,
                camera: np.ndarray | None = None, target: np.ndarray | None = None) -> Path:
    """Write a standalone Meshcat page of a scene and return its path.

    ``scene``: anything with ``.model`` (and ``.data``) such as the workcell, a ``(model, data)``
    pair, or a ``mujoco.MjModel``. Optional overlays: camera ``frustums`` (N, 4, 4) with ``intr``
    (default 64x64, 45 deg) coloured by ``frustum_colors`` (default: index), ``candidates`` coloured
    by ``values``, and a ``mesh`` at ``T_world_mesh``; the browser's camera at ``camera`` looking at
    ``target`` (:class:`SceneViewer`). The meshcat server is stopped afterwards.
    """
    model, data = _as_model_data(scene, data)
    with SceneViewer(model, data, camera=camera, target=target) as viewer:
        if frustums is not None:
            viewer.show_frustums(frustums, intr or Intrinsics(64, 64, CAMERA_FOVY_DEG), frustum_colors)
        if candidates is not None:
            viewer.show_candidates(candidates, values)
        if mesh is not None:
            viewer.show_mesh(mesh, T_world_mesh)
        return viewer.static_html(path)
