"""Poses, rotations and view sampling.

Conventions used everywhere in the kit:

* A pose is a 4x4 homogeneous matrix ``T_a_b`` (float64 numpy) that maps points in frame ``b`` to
  frame ``a``: ``p_a = T_a_b @ p_b``. Camera poses are camera-to-world (or camera-to-object).
* Cameras follow the MuJoCo / OpenGL convention: +x right, +y up, the camera looks along -z.
* The object frame has its origin at the centre of the object's bounding box, +z up when the
  object rests in its canonical pose.
* Quaternions are MuJoCo's ``(w, x, y, z)``; scipy's ``Rotation`` is used for the maths.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

ArrayLike = np.ndarray


def make_pose(R: ArrayLike, t: ArrayLike) -> np.ndarray:
    """A 4x4 pose from a 3x3 rotation and a translation."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def invert(T: ArrayLike) -> np.ndarray:
    """Inverse of a rigid pose (or a stack of poses, shape (..., 4, 4))."""
    T = np.asarray(T, dtype=float)
    R = T[..., :3, :3]
    t = T[..., :3, 3]
    out = np.zeros_like(T)
    Rt = np.swapaxes(R, -1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -(Rt @ t[..., None])[..., 0]
    out[..., 3, 3] = 1.0
    return out


def check_finite_pose(T: ArrayLike, what: str = "pose") -> np.ndarray:
    """Return ``T`` as a float 4x4 array, raising ``ValueError`` on NaN/inf or a wrong shape."""
    T = np.asarray(T, dtype=float)
    if T.shape[-2:] != (4, 4):
        raise ValueError(f"{what} must be a 4x4 matrix (or a stack of them), got shape {T.shape}")
    if not np.all(np.isfinite(T)):
        raise ValueError(f"{what} contains NaN or inf; pass a finite pose")
    return T


def look_at(eye: ArrayLike, target: ArrayLike = (0.0, 0.0, 0.0), up: ArrayLike = (0.0, 0.0, 1.0)) -> np.ndarray:
    """Camera-to-world pose at ``eye`` looking at ``target`` (camera -z points at the target).

    Works for a single eye (3,) or a stack (N, 3). When the view direction is parallel to ``up``
    (straight down or up), the world +x axis is used as the image's right-hand side.
    """
    eye = np.asarray(eye, dtype=float)
    single = eye.ndim == 1
    eye = np.atleast_2d(eye)
    target = np.broadcast_to(np.asarray(target, dtype=float), eye.shape)
    up = np.broadcast_to(np.asarray(up, dtype=float), eye.shape)
    fwd = target - eye
    norm = np.linalg.norm(fwd, axis=1, keepdims=True)
    if np.any(norm < 1e-9):
        raise ValueError("look_at: eye and target coincide")
    fwd = fwd / norm
    right = np.cross(fwd, up)
    degenerate = np.linalg.norm(right, axis=1) < 1e-6
    right[degenerate] = np.cross(fwd[degenerate], np.array([0.0, 1.0, 0.0]))
    right /= np.linalg.norm(right, axis=1, keepdims=True)
    cam_up = np.cross(right, fwd)
    T = np.tile(np.eye(4), (eye.shape[0], 1, 1))
    T[:, :3, 0] = right
    T[:, :3, 1] = cam_up
    T[:, :3, 2] = -fwd
    T[:, :3, 3] = eye
    return T[0] if single else T


def fibonacci_sphere(n: int, radius: float = 1.0, center: ArrayLike = (0.0, 0.0, 0.0)) -> np.ndarray:
    """``n`` nearly uniform points on a sphere (Fibonacci lattice), shape (n, 3)."""
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    phi = np.pi * (1.0 + 5.0**0.5) * i
    rxy = np.sqrt(np.clip(1.0 - z**2, 0.0, None))
    pts = np.stack([rxy * np.cos(phi), rxy * np.sin(phi), z], axis=1)
    return pts * radius + np.asarray(center, dtype=float)


def uniform_sphere(n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` uniformly random unit vectors, shape (n, 3)."""
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def sample_shell(
    n: int,
    r_min: float,
    r_max: float,
    rng: np.random.Generator,
    min_elev_deg: float = -90.0,
    max_elev_deg: float = 90.0,
    center: ArrayLike = (0.0, 0.0, 0.0),
) -> np.ndarray:
    """``n`` random positions in a spherical shell, uniform in direction (within an elevation band)
    and in volume between ``r_min`` and ``r_max``. Shape (n, 3)."""
    lo, hi = np.sin(np.radians(min_elev_deg)), np.sin(np.radians(max_elev_deg))
    z = rng.uniform(lo, hi, size=n)
    phi = rng.uniform(0.0, 2 * np.pi, size=n)
    rxy = np.sqrt(1.0 - z**2)
    d = np.stack([rxy * np.cos(phi), rxy * np.sin(phi), z], axis=1)
    r = np.cbrt(rng.uniform(r_min**3, r_max**3, size=n))
    return d * r[:, None] + np.asarray(center, dtype=float)


def hemisphere_fibonacci(
    n: int, radius: float, min_elev_deg: float = 10.0, max_elev_deg: float = 80.0
) -> np.ndarray:
    """``n`` Fibonacci-spread positions on the part of a sphere between two elevations, (n, 3)."""
    lo, hi = np.sin(np.radians(min_elev_deg)), np.sin(np.radians(max_elev_deg))
    i = np.arange(n) + 0.5
    z = hi - (hi - lo) * i / n
    phi = np.pi * (1.0 + 5.0**0.5) * i
    rxy = np.sqrt(1.0 - z**2)
    return np.stack([rxy * np.cos(phi), rxy * np.sin(phi), z], axis=1) * radius


def recovery_cameras(center: ArrayLike, radius: float, n: int = 4, elev_deg: float = 35.0,
                     azimuth0_deg: float = 20.0) -> np.ndarray:
    """``n`` cameras evenly around ``center`` at one elevation, looking at it (n, 4, 4): the views
    that re-acquire an object's pose after a flip (paper IV-D)."""
    az = np.radians(azimuth0_deg + 360.0 * np.arange(n) / n)
    e = np.radians(elev_deg)
    eyes = center + radius * np.stack([np.cos(az) * np.cos(e), np.sin(az) * np.cos(e), np.full(n, np.sin(e))], 1)
    return look_at(eyes, center)


def elevation_deg(positions: ArrayLike, center: ArrayLike = (0.0, 0.0, 0.0)) -> np.ndarray:
    """Elevation of each position above the horizontal plane through ``center``, in degrees."""
    d = np.atleast_2d(np.asarray(positions, float)) - np.asarray(center, float)
    return np.degrees(np.arctan2(d[:, 2], np.linalg.norm(d[:, :2], axis=1)))


def angle_between_deg(a: ArrayLike, b: ArrayLike) -> np.ndarray:
    """Angle in degrees between direction vectors ``a`` (..., 3) and ``b`` (..., 3)."""
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    cos = np.sum(a * b, axis=-1) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1) + 1e-12)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def quat_wxyz_from_matrix(R: ArrayLike) -> np.ndarray:
    """MuJoCo-order quaternion (w, x, y, z) of a rotation matrix (or a stack)."""
    return Rotation.from_matrix(np.asarray(R, float)).as_quat(scalar_first=True)


def matrix_from_quat_wxyz(q: ArrayLike) -> np.ndarray:
    """Rotation matrix of a MuJoCo-order quaternion (w, x, y, z)."""
    return Rotation.from_quat(np.asarray(q, float), scalar_first=True).as_matrix()


def quat_distance(q1: ArrayLike, q2: ArrayLike) -> np.ndarray:
    """``1 - <q1, q2>^2``: 0 for the same rotation, 1 for rotations 180 degrees apart.

    This is the ``1 - d(q1, q2)`` term of the move cost, eq. (8), as the authors' code computes it.
    """
    q1 = np.asarray(q1, float)
    q2 = np.asarray(q2, float)
    dot = np.sum(q1 * q2, axis=-1) / (np.linalg.norm(q1, axis=-1) * np.linalg.norm(q2, axis=-1))
    return 1.0 - dot**2


def pose_error(T_est: ArrayLike, T_true: ArrayLike) -> tuple[float, float]:
    """Rotation error (degrees) and translation error (metres) between two poses."""
    T_est = np.asarray(T_est, float)
    T_true = np.asarray(T_true, float)
    dR = T_est[:3, :3].T @ T_true[:3, :3]
    rot = float(np.degrees(np.linalg.norm(Rotation.from_matrix(dR).as_rotvec())))
    trans = float(np.linalg.norm(T_est[:3, 3] - T_true[:3, 3]))
    return rot, trans


def pose_from_vec(v: ArrayLike) -> np.ndarray:
    """Pose from a 6-vector ``(tx, ty, tz, rx, ry, rz)``: translation plus rotation vector (exp map)."""
    v = np.asarray(v, float)
    return make_pose(Rotation.from_rotvec(v[3:6]).as_matrix(), v[:3])


def vec_from_pose(T: ArrayLike) -> np.ndarray:
    """Inverse of :func:`pose_from_vec`."""
    T = np.asarray(T, float)
    return np.concatenate([T[:3, 3], Rotation.from_matrix(T[:3, :3]).as_rotvec()])


def flip_transform(axis: str | ArrayLike = "x", angle_deg: float = 180.0) -> np.ndarray:
    """Rotation about a horizontal axis through the object's centre (the object frame's origin).

    ``flip_transform() @ T_obj_x`` re-expresses a pose after the object is turned over about
    its x axis; used by the planner's flip branch and by the simulator's intended flip.
    """
    if isinstance(axis, str):
        axis = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0)}[axis]
    a = np.asarray(axis, float)
    a = a / np.linalg.norm(a)
    return make_pose(Rotation.from_rotvec(a * np.radians(angle_deg)).as_matrix(), np.zeros(3))


def random_rotation_perturbation(rng: np.random.Generator, sigma_deg: float) -> np.ndarray:
    """A small random rotation matrix: a rotation vector with N(0, sigma) per axis (degrees)."""
    return Rotation.from_rotvec(np.radians(rng.normal(0.0, sigma_deg, size=3))).as_matrix()
