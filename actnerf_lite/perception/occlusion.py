"""Which captured pixels say nothing about the object: the robot's own bodies in front of it.

A capture of the workcell can show an arm's link, a gripper or the other arm between the camera and
the object. A segmenter calls such a pixel "not object", and space carving would then delete the
part of the object it hides, and the mask loss would train it away. So every pixel is one of three
things (:class:`actnerf_lite.nerf.dataset.View`):

- object: the segmentation mask;
- background: the ray crosses the whole region where the object could be and meets no object;
- unknown: a robot body is the visible surface, nearer than the far side of that region.

The robot knows its own geometry: a pixel shows the robot where the robot's model, rendered at the
measured joint angles, lies at the observed depth. In simulation that test is the renderer's geom
ids (:meth:`actnerf_lite.robot.workcell.Workcell.robot_pixels`). The region where the object could
be is the believed object's modelled cube (the learner's ``[-h, h]^3``), so the labels need the
belief, never the truth.
"""
from __future__ import annotations

import numpy as np
import torch

from actnerf_lite.cameras import Intrinsics, rays_from_poses
from actnerf_lite.nerf.rendering import ray_box_intersect

#: A capture is set aside when more than this share of the object's predicted projection is unknown
#: (hidden behind the robot); the loop then falls back to the next candidate pose.
MAX_HIDDEN_SHARE = 0.15


def unknown_pixels(robot: np.ndarray, depth: np.ndarray, T_obj_cam: np.ndarray, intr: Intrinsics,
                   half_size: float) -> np.ndarray:
    """The unknown pixels of a capture, (H, W) bool.

    Args:
        robot: (H, W) bool, where a robot body is the visible surface.
        depth: (H, W) z-depth of the capture in metres (distance along the camera's -z axis).
        T_obj_cam: the camera in the believed object frame (4, 4).
        intr: the capture's intrinsics.
        half_size: h of the cube ``[-h, h]^3`` that holds the object in its frame (metres).

    A robot pixel is unknown when its ray meets the cube and the robot surface is nearer than the
    ray's exit from the cube: part of the cube behind it was not seen. A robot pixel whose ray has
    crossed the whole cube before meeting the robot is background (the cube was seen to be empty
    along it).
    """
    robot = np.asarray(robot, bool)
    if robot.shape != (intr.height, intr.width) or np.shape(depth) != robot.shape:
        raise ValueError(f"robot mask {robot.shape} and depth {np.shape(depth)} must be the image's "
                         f"{intr.height}x{intr.width}")
    if not robot.any():
        return robot.copy()
    o, d = rays_from_poses(np.asarray(T_obj_cam, float), intr)
    o, d = o.reshape(-1, 3), d.reshape(-1, 3)
    _, t_far, hit = ray_box_intersect(o, d, float(half_size))
    # unit ray directions: the z-depth is t times the cosine between the ray and the optical axis
    axis = -torch.as_tensor(np.asarray(T_obj_cam, float)[:3, 2], dtype=torch.float32)
    t_surface = torch.as_tensor(np.asarray(depth, np.float32)).reshape(-1) / (d @ axis).clamp_min(1e-6)
    hidden = (hit & (t_surface < t_far)).reshape(robot.shape).numpy()
    return robot & hidden


def hidden_share(unknown: np.ndarray, silhouette: np.ndarray) -> float:
    """The share of the object's predicted projection ``silhouette`` (H, W bool) that ``unknown``
    hides; 0 for an empty silhouette."""
    silhouette = np.asarray(silhouette, bool)
    n = int(silhouette.sum())
    return float((np.asarray(unknown, bool) & silhouette).sum() / n) if n else 0.0


def predicted_silhouette(learner, T_obj_cam: np.ndarray, intr: Intrinsics, fallback: np.ndarray) -> np.ndarray:
    """Where the learner expects the object in a view: its mean rendered opacity above 0.5, (H, W)
    bool. ``fallback`` (H, W bool) stands in while the learner has not been trained yet or expects
    nothing in the view."""
    if getattr(learner, "total_steps", 0) <= 0:
        return np.asarray(fallback, bool)
    opacity = learner.render(np.asarray(T_obj_cam, float)[None], intr).opacity.mean(0)[0]
    pred = opacity.detach().cpu().numpy() > 0.5
    return pred if pred.any() else np.asarray(fallback, bool)
