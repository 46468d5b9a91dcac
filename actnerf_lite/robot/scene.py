"""Scene composition of the dual-Franka workcell: the layout, the Panda assets and the MjSpec.

Layout (see :class:`Layout`): a table with its top at z = 0.40 m, two Panda arms standing on it at
x = -0.45 m ("left", yaw 0) and x = +0.45 m ("right", yaw pi), facing each other, and the object
resting on a free joint at the table centre. Each wrist carries a camera and a site with the same
frame (MuJoCo camera convention: looks along -z, +y up) on ``panda0_link7``, beside the hand so
that the fingers stay out of view. The runtime API (Move, Capture, Flip) is
:class:`actnerf_lite.robot.workcell.Workcell`.
"""
from __future__ import annotations

import hashlib
import importlib.util
import json
import os
from dataclasses import asdict, dataclass

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from actnerf_lite import geometry as geo
from actnerf_lite.constants import CAMERA_FOVY_DEG, TABLE_TOP_Z
from actnerf_lite.objects.render import add_render_camera

ARM_NAMES: tuple[str, str] = ("left", "right")
#: Height on link7 of the point between the finger pads (``end_effector`` is at 0.21, the pads span
#: about 0.20-0.25).
GRASP_SITE_Z = 0.226
#: Name of the object's body (and the prefix of its geoms) in the workcell model.
OBJECT_BODY = "object"


@dataclass(frozen=True)
class Layout:
    """Where things stand; the one source of the table height. ``key()`` names the layout in
    cache files (reachability maps)."""

    table_top_z: float = TABLE_TOP_Z
    table_half_size: tuple[float, float] = (0.75, 0.50)
    base_x: float = 0.45
    #: camera on link7: distance beside the hand's axis and along it (metres)
    cam_offset_side: float = 0.12
    cam_offset_along: float = 0.13

    def base_pose(self, arm: str) -> np.ndarray:
        """World pose of an arm's base (link0)."""
        check_arm(arm)
        x, yaw = (-self.base_x, 0.0) if arm == "left" else (self.base_x, np.pi)
        R = Rotation.from_euler("z", yaw).as_matrix()
        return geo.make_pose(R, (x, 0.0, self.table_top_z))

    def above_table(self, p: np.ndarray, margin: float = 0.02) -> np.ndarray:
        """For positions (N, 3): more than ``margin`` above the table top (or the floor beside it)."""
        p = np.atleast_2d(np.asarray(p, float))
        hx, hy = self.table_half_size
        over = (np.abs(p[:, 0]) <= hx + margin) & (np.abs(p[:, 1]) <= hy + margin)
        return np.where(over, p[:, 2] > self.table_top_z + margin, p[:, 2] > margin)

    def key(self) -> str:
        return hashlib.sha1(json.dumps(asdict(self), sort_keys=True).encode()).hexdigest()[:12]


#: The workcell's layout unless told otherwise (a frozen value: safe as a default argument).
DEFAULT_LAYOUT = Layout()


def check_arm(arm: str) -> str:
    """Validate an arm name ('left' or 'right')."""
    if arm not in ARM_NAMES:
        raise ValueError(f"unknown arm {arm!r}: use 'left' (base at -x) or 'right' (base at +x)")
    return arm


def cache_dir() -> str:
    """The kit's cache folder (``$XDG_CACHE_HOME/actnerf_lite``, default ``~/.cache/actnerf_lite``)."""
    root = os.environ.get("XDG_CACHE_HOME", os.path.join(os.path.expanduser("~"), ".cache"))
    return os.path.join(root, "actnerf_lite")


# --------------------------------------------------------------------------- the Panda
def franka_asset_dir() -> str:
    """The Franka Panda MJCF folder shipped by gymnasium-robotics (found without importing it)."""
    spec = importlib.util.find_spec("gymnasium_robotics")
    if spec is None or spec.origin is None:
        raise FileNotFoundError("gymnasium-robotics is not installed: pip install gymnasium-robotics")
    return os.path.join(os.path.dirname(spec.origin), "envs", "assets", "kitchen_franka", "franka_assets")


def arm_spec(layout: Layout = DEFAULT_LAYOUT) -> mujoco.MjSpec:
    """One Panda as an MjSpec, with a wrist camera + site, gravity compensation, and the
    link5-link7 contact excluded (their convex hulls touch in reach-over poses)."""
    d = franka_asset_dir()
    xml = (f'<mujoco><include file="{d}/assets.xml"/><worldbody><include file="{d}/chain.xml"/>'
           f'</worldbody><include file="{d}/actuator.xml"/></mujoco>')
    spec = mujoco.MjSpec.from_string(xml)
    for mesh in spec.meshes:  # the include's meshdir is lost after parsing
        rel = os.path.join(*mesh.file.replace("\\", "/").split("/")[-2:])
        mesh.file = os.path.join(d, "meshes", rel)
    for body in spec.bodies:
        if body.name.startswith("panda0_"):
            body.gravcomp = 1.0
    spec.add_exclude(bodyname1="panda0_link5", bodyname2="panda0_link7")
    link7 = spec.body("panda0_link7")
    pos, quat = wrist_camera_mount(layout)
    link7.add_camera(name="wrist_cam", pos=pos, quat=quat, fovy=CAMERA_FOVY_DEG)
    link7.add_site(name="wrist_cam", pos=pos, quat=quat, size=[0.005, 0.005, 0.005],
                   rgba=[1, 0, 0, 0], group=5)
    # between the finger pads, frame like "end_effector": z = approach, y = closing direction
    link7.add_site(name="grasp", pos=[0.0, 0.0, GRASP_SITE_Z], euler=[0.0, 0.0, -np.pi / 4],
                   size=[0.005, 0.005, 0.005], rgba=[0, 1, 0, 0], group=5)
    # the camera's housing, just behind the lens: visual and collision (keeps lenses out of things)
    link7.add_geom(name="wrist_cam_housing", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.02, 0.012, 0.012],
                   pos=pos - np.array([0.0, 0.0, 0.014]), quat=quat, rgba=[0.15, 0.15, 0.15, 1], mass=0.05)
    return spec


def wrist_camera_mount(layout: Layout) -> tuple[np.ndarray, np.ndarray]:
    """Camera position and quaternion (wxyz) in the link7 frame.

    The hand's approach axis is link7 +z; the fingers close along (1, 1, 0)/sqrt2. The camera sits
    beside the hand along the closing direction, out past the hand's width, and looks along +z
    (its -z axis), image up pointing away from the hand: the fingers stay out of the field of
    view, and in a horizontal side grasp the camera stays level with the fingers (not below them,
    where it would hit the table).
    """
    side = np.array([1.0, 1.0, 0.0]) / np.sqrt(2.0)
    z_cam = np.array([0.0, 0.0, -1.0])
    R = np.stack([np.cross(side, z_cam), side, z_cam], axis=1)
    pos = side * layout.cam_offset_side + np.array([0.0, 0.0, layout.cam_offset_along])
    return pos, geo.quat_wxyz_from_matrix(R)


# --------------------------------------------------------------------------- the workcell
def _set_physics(spec: mujoco.MjSpec, timestep: float) -> None:
    spec.option.timestep = timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = 10.0
    spec.nuser_actuator = 5
    spec.visual.quality.offsamples = 0
    spec.visual.global_.offwidth = 640
    spec.visual.global_.offheight = 480


def add_table(spec: mujoco.MjSpec, layout: Layout) -> None:
    """A floor and the table (a static body, so that contacts with the arm bases can be excluded)."""
    spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[3, 3, 0.1],
                            rgba=[0.45, 0.45, 0.48, 1])
    hx, hy = layout.table_half_size
    hz = layout.table_top_z / 2
    table = spec.worldbody.add_body(name="table", pos=[0, 0, hz])
    table.add_geom(name="table_top", type=mujoco.mjtGeom.mjGEOM_BOX, size=[hx, hy, hz],
                   rgba=[0.55, 0.42, 0.30, 1], friction=[1.0, 0.005, 0.0001])


def add_arm(spec: mujoco.MjSpec, arm: str, layout: Layout) -> None:
    """Attach one Panda with the prefix ``"<arm>/"`` at its base pose."""
    T = layout.base_pose(arm)
    frame = spec.worldbody.add_frame(pos=T[:3, 3], quat=geo.quat_wxyz_from_matrix(T[:3, :3]))
    child = arm_spec(layout)
    child.option.timestep = spec.option.timestep  # the parent's options win; avoid the warning
    spec.attach(child, prefix=f"{arm}/", frame=frame)
    spec.add_exclude(bodyname1="table", bodyname2=f"{arm}/panda0_link0")


def compose_spec(obj=None, layout: Layout = DEFAULT_LAYOUT, arms: tuple[str, ...] = ARM_NAMES,
                 timestep: float = 0.005) -> mujoco.MjSpec:
    """The workcell as an MjSpec: table, the given arms, and (if given) the object at the table
    centre resting on the table, on a free joint, with flat lighting."""
    spec = mujoco.MjSpec()
    spec.modelname = "actnerf_workcell"
    _set_physics(spec, timestep)
    add_table(spec, layout)
    for arm in arms:
        add_arm(spec, arm, layout)
    if obj is not None:
        from actnerf_lite import objects  # the object library is a separate, heavier module

        objects.add_object_to_spec(spec, obj, name=OBJECT_BODY, pos=object_rest_position(obj, layout),
                                   quat=[1, 0, 0, 0], free_joint=True)
        objects.configure_flat_lighting(spec)
    else:
        spec.worldbody.add_light(pos=[0, 0, 3], dir=[0, 0, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
    add_render_camera(spec)
    return spec


def object_rest_position(obj, layout: Layout = DEFAULT_LAYOUT) -> np.ndarray:
    """Centre of the object's bounding box when it rests upright at the table centre."""
    return np.array([0.0, 0.0, layout.table_top_z + 0.5 * float(obj.height)])


def free_joint_qpos(T: np.ndarray) -> np.ndarray:
    """The 7 qpos values (position, wxyz quaternion) of a free joint at pose ``T``."""
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(T[:3, :3], dtype=float).ravel())
    return np.concatenate([T[:3, 3], quat])


def in_subtree(model: mujoco.MjModel, body: int, root: int) -> bool:
    """Whether ``body`` is ``root`` or one of its descendants."""
    while body > 0:
        if body == root:
            return True
        body = model.body_parentid[body]
    return False
