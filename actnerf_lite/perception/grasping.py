"""Grasp for the flip from the partial model (paper section IV-C, eq. 9).

The paper feeds a depth image of the partial NeRF to AnyGrasp (a closed SDK) and prunes and scores
its candidates. This module replaces AnyGrasp by an open generator of the one grasp family the
workcell executes: a lateral, horizontal parallel-jaw grasp
whose hand reaches over and comes in horizontally along the approach axis ``a``, fingers closing
along the horizontal axis ``c`` (``a = z x c``), pads ``depth`` inside the near face (the
workcell's flip planner, :mod:`actnerf_lite.robot.flip`).

Pipeline of :func:`best_grasp`:

Settings: :class:`actnerf_lite.configs.GraspConfig`.

1. **Point cloud**: render mean depth and opacity of the ensemble from ``n_views`` horizontal
   cameras around the object at the reference height; back-project pixels with opacity > 0.5
   (surface at ``D / O``) into the object frame; normals by local PCA (``scipy.spatial.cKDTree``),
   turned towards the camera that saw the point (for display; the grasp uses the patches).
2. **Candidates** (lateral): for each closing direction (``n_angles`` over 180 deg), approach
   side and height, the near face along the approach axis comes from the cloud and the pads sit
   each of ``GraspConfig.pad_depths_m`` inside it: 2.5 cm by default, like the workcell's
   default grasp (``benchmarks/ablations/gsr_pad_depth.py`` measures deeper pads on the grasp success
   rate).
3. **Measures**: per finger, a +-2 cm patch of parallel rays along the closing line is rendered
   by every member: the contacts (mean surface position of each patch, so the jaws are antipodal
   along the line) give the width; ``theta`` = mean angle between the closing line and the normal
   of the plane fitted to each patch's surface (0 for a flat face square to the fingers);
   ``O`` = mean opacity; ``U_d = sqrt(mean member depth variance)`` over both patches.
4. **Pruning** (first failing rule is the reason): height more than 0.1 x object height from the
   reference height, ``O < 0.4``, ``theta > 0.7`` rad, wider than the 8 cm opening minus 5 mm.
5. **Score** ``G_s = (1 - theta) / U_d``; ``flip_possible = best G_s >= threshold``.
6. Optionally (``feasible=workcell_check(wc)``) the best is the highest-scored grasp the flip
   planner can execute at the current placement (pruned otherwise, reason "reach"); its flip plan
   is ``GraspResult.plan``.

Departure: the reference height is mid-height, raised where the hand (pad centre at least 5 cm
above the table, ``flip.MIN_GRASP_HEIGHT_M``) cannot go that low (the short Rubik's cube).

Objects that do not stand upright (``up_obj``, the world's up direction in the object frame at the
object's pose): the whole pipeline runs on the model seen in a gravity-aligned frame
(:class:`GravityFrame`: z along ``up_obj``), so "lateral", "horizontal", the heights and the
pruning rules are relative to gravity; the candidates, the cloud and the cameras are then turned
back into the object frame, and each grasp carries ``up_obj`` (``flip.Grasp.up_obj``).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, Callable

import numpy as np
import torch
from scipy.spatial import cKDTree

from actnerf_lite import geometry as geo
from actnerf_lite.cameras import Intrinsics, rays_from_poses
from actnerf_lite.config import torch_threads
from actnerf_lite.configs import GraspConfig
from actnerf_lite.constants import CAMERA_FOVY_DEG, MAX_OPENING_M, MIN_GRASP_HEIGHT_M, PAD_DEPTH_M
from actnerf_lite.perception.grasps import Grasp

#: Pruning rules of the authors' code.
HEIGHT_TOL_FRAC = 0.1
MAX_THETA_RAD = 0.7
MIN_OPACITY = 0.4
PATCH_HALF_M = 0.02
#: The Panda opens 8 cm (``MAX_OPENING_M``); keep 5 mm of it free.
MAX_WIDTH_M = MAX_OPENING_M - 0.005
MIN_WIDTH_M = 0.01  # narrower contacts mean the patches did not find two faces
#: The Panda hand's palm is this far behind the pad centre (the workcell's grasp site): deeper
#: pads would put it into the near face.
PALM_BEHIND_PADS_M = 0.047
#: The point cloud seen from cameras at z = 0 serves a reference height this close to 0.
SAME_HEIGHT_M = 0.005
_U_D_FLOOR_M = 1e-4  # keeps G_s finite for a perfectly agreeing ensemble


@dataclass
class PointCloud:
    """Object-frame surface points of the model, seen from horizontal cameras."""

    points: np.ndarray  # (N, 3)
    normals: np.ndarray  # (N, 3) unit, outward (towards the seeing camera)
    depth_var: np.ndarray  # (N,) member variance of the rendered depth at the pixel
    opacity: np.ndarray  # (N,) mean opacity at the pixel
    cameras: np.ndarray  # (B, 4, 4) the camera-to-object poses used

    def height_estimate(self) -> tuple[float, float]:
        """(mid-height z, height) from the 1st-99th percentile of the points' z."""
        if len(self.points) == 0:
            raise ValueError("the model's point cloud is empty: is the ensemble fitted?")
        lo, hi = np.percentile(self.points[:, 2], [1.0, 99.0])
        return float(0.5 * (lo + hi)), float(hi - lo)


@dataclass(eq=False)  # identity comparison: candidates hold arrays
class GraspCandidate:
    """A lateral grasp in the object frame, with its measures (NaN until measured)."""

    center: np.ndarray  # (3,) between the pads
    closing_axis: np.ndarray  # (3,) horizontal unit
    approach: np.ndarray  # (3,) horizontal unit, the direction the hand moves in
    width: float  # contact distance, m
    contacts: np.ndarray  # (2, 3) finger contacts (-c side, +c side)
    theta: float = float("nan")
    opacity: float = float("nan")
    u_d: float = float("nan")
    score: float = float("nan")
    height_offset: float = float("nan")  # height - reference height along ``up``, m
    up: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))  # the world's up, object frame

    def to_sim_grasp(self):
        """The workcell's :class:`actnerf_lite.robot.flip.Grasp` (score and up direction carried along)."""
        return Grasp(self.center.copy(), self.closing_axis.copy(), float(self.width),
                     float(self.score) if np.isfinite(self.score) else 0.0, up_obj=self.up.copy())

    def rotated(self, R: np.ndarray) -> "GraspCandidate":
        """The same candidate with its vectors turned by ``R`` (3, 3) (into another frame)."""
        return replace(self, center=R @ self.center, closing_axis=R @ self.closing_axis, approach=R @ self.approach,
                       contacts=self.contacts @ R.T, up=R @ self.up)


@dataclass
class GraspResult:
    """Output of :func:`best_grasp`: ``best`` (None when every candidate was pruned) and
    ``flip_possible`` (``best`` scores at least ``threshold``); after a feasibility check
    (:func:`choose_feasible`), ``plan`` is the check's answer for ``best`` (the workcell's
    ``FlipPlan``, whose intended post-flip pose is what the planner's flip branch needs)."""

    best: GraspCandidate | None
    candidates: list[GraspCandidate]  # kept after pruning, best score first
    pruned: list[tuple[GraspCandidate, str]]
    flip_possible: bool
    threshold: float
    cloud: PointCloud | None = None
    z_ref: float = 0.0
    height: float = 0.0
    prune_counts: dict[str, int] = field(default_factory=dict)
    config: GraspConfig = field(default_factory=GraspConfig)
    plan: Any = None


def gravity_rotation(up_obj) -> np.ndarray:
    """``R_obj_g`` (3, 3): a frame g whose z is ``up_obj`` (the world's up in the object frame),
    its x the object axis least aligned with it (made perpendicular). +z gives the identity, -z
    the half turn about x."""
    up = np.asarray(up_obj, float).reshape(3)
    if not (np.all(np.isfinite(up)) and np.linalg.norm(up) > 1e-9):
        raise ValueError(f"up_obj must be a finite, non-zero direction, got {up.tolist()}")
    z = up / np.linalg.norm(up)
    x = np.eye(3)[int(np.argmin(np.abs(z)))] if abs(z[2]) < 1 - 1e-12 else np.array([1.0, 0.0, 0.0])
    x = x - (x @ z) * z
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], axis=1)


class GravityFrame:
    """A model seen in the gravity-aligned frame g of :func:`gravity_rotation` (points
    ``x_obj = R_obj_g @ x_g``): ``render`` and ``render_rays`` take g-frame cameras and rays and
    render the wrapped model (an ensemble or any learner with the same two calls)."""

    def __init__(self, model, R_obj_g: np.ndarray) -> None:
        self.model = model
        self.R = np.asarray(R_obj_g, float)
        self.half_size = model.half_size
        self.device = getattr(model, "device", torch.device("cpu"))
        self._R_t = torch.as_tensor(self.R, dtype=torch.float32, device=self.device)

    def render(self, poses_g: np.ndarray, intr: Intrinsics, n_samples: int | None = None, **kwargs):
        R4 = np.eye(4)
        R4[:3, :3] = self.R
        return self.model.render(R4 @ np.asarray(poses_g, float), intr, n_samples, **kwargs)

    def render_rays(self, origins: torch.Tensor, dirs: torch.Tensor, n_samples: int | None = None, **kwargs):
        return self.model.render_rays(origins @ self._R_t.T, dirs @ self._R_t.T, n_samples, **kwargs)


def grasp_score(theta: np.ndarray | float, u_d: np.ndarray | float) -> np.ndarray:
    """Eq. (9): ``G_s = (1 - theta) / U_d`` (U_d floored at 0.1 mm)."""
    return (1.0 - np.asarray(theta, float)) / np.maximum(np.asarray(u_d, float), _U_D_FLOOR_M)


def horizontal_cameras(ensemble, z: float, n_views: int, fovy_deg: float = CAMERA_FOVY_DEG) -> np.ndarray:
    """``n_views`` level cameras around the object at height ``z``, framing its cube (B, 4, 4)."""
    r = max(1.1 * np.sqrt(2.0) * ensemble.half_size / np.sin(np.radians(fovy_deg / 2)), 0.12)
    phi = np.arange(n_views) * 2 * np.pi / n_views
    eyes = np.stack([r * np.cos(phi), r * np.sin(phi), np.full(n_views, z)], 1)
    return geo.look_at(eyes, np.array([0.0, 0.0, z]))


def model_point_cloud(ensemble, z: float, intr: Intrinsics, n_views: int, min_opacity: float = 0.5,
                      k: int = 12) -> PointCloud:
    """Back-project the ensemble's mean depth from ``n_views`` horizontal views at height ``z``
    into an object-frame cloud (normals by PCA over ``k`` neighbours)."""
    poses = horizontal_cameras(ensemble, z, n_views, intr.fovy_deg)
    out = ensemble.render(poses, intr)
    o, d = rays_from_poses(poses, intr)
    opac = out.opacity.mean(0).numpy()
    D = out.depth.mean(0).numpy()
    keep = opac > min_opacity
    t = D[keep] / opac[keep]
    pts = o.numpy()[keep] + d.numpy()[keep] * t[:, None]
    var = out.depth_variance.numpy()[keep]
    eye = o.numpy()[keep]
    normals = np.zeros_like(pts)
    if len(pts) >= 3:
        _, idx = cKDTree(pts).query(pts, k=min(k, len(pts)))
        nb = pts[idx] - pts[idx].mean(1, keepdims=True)
        _, _, vt = np.linalg.svd(nb, full_matrices=False)
        normals = vt[:, -1]
        flip = np.sum(normals * (eye - pts), 1) < 0
        normals[flip] *= -1
    return PointCloud(pts.astype(float), normals, var, opac[keep], poses)


def check_pad_depths(depths) -> tuple[float, ...]:
    """``depths`` (``GraspConfig.pad_depths_m``) as a tuple of floats; ValueError unless each is in
    (0, ``PALM_BEHIND_PADS_M``] m: deeper pads would put the palm into the near face."""
    out = tuple(float(d) for d in depths)
    if not out or not all(np.isfinite(d) and 0.0 < d <= PALM_BEHIND_PADS_M for d in out):
        raise ValueError(f"GraspConfig.pad_depths_m must be depths in (0, {PALM_BEHIND_PADS_M}] m (the palm is "
                         f"that far behind the pad centre), got {tuple(depths)}")
    return out


def generate_candidates(cloud: PointCloud, z_ref: float, height: float, n_angles: int, n_heights: int,
                        depths: tuple[float, ...] = (PAD_DEPTH_M,), slab_m: float = 0.01) -> list[GraspCandidate]:
    """Lateral candidates: closing directions (``n_angles`` over 180 deg) x approach sides x
    heights x pad depths.

    For each, the near face along the approach axis is the cloud's extreme point in a horizontal
    slab at that height, and the pads sit each of ``depths`` inside it. Heights span +-0.2 x height around
    ``z_ref`` (so that the height rule has something to prune). Contacts, width, theta and the
    patch measures come from :func:`measure_patches`.
    """
    pts = cloud.points
    out: list[GraspCandidate] = []
    for phi in np.arange(n_angles) * np.pi / n_angles:
        c = np.array([np.cos(phi), np.sin(phi), 0.0])
        for side in (1.0, -1.0):
            a_out = side * np.array([-np.sin(phi), np.cos(phi), 0.0])  # from the centre to the hand
            for z in z_ref + np.linspace(-0.2, 0.2, n_heights) * height:
                slab = np.abs(pts[:, 2] - z) < slab_m
                if slab.sum() < 4:
                    continue
                near = float(np.max(pts[slab] @ a_out))
                for depth in depths:
                    base = a_out * (near - depth) + np.array([0.0, 0.0, z])
                    out.append(GraspCandidate(base, c, -a_out, float("nan"), np.stack([base, base]),
                                              height_offset=float(z - z_ref)))
    return out


def surface_distance(weights: torch.Tensor, t: torch.Tensor, level: float = 0.3) -> torch.Tensor:
    """Distance along each ray (R,) where the accumulated opacity first reaches ``level``
    (robust to the soft, half-fitted surfaces of a partial model, unlike D / O; inf where never
    reached)."""
    acc = weights.cumsum(-1)
    idx = (acc < level).sum(-1).clamp_max(t.shape[-1] - 1)
    d = t.gather(-1, idx[:, None])[:, 0]
    return torch.where(acc[:, -1] >= level, d, torch.full_like(d, float("inf")))


def _patch_plane_angle(points: np.ndarray, toward: np.ndarray) -> float:
    """Angle (rad) between a patch's fitted plane normal and ``toward`` (the finger's side)."""
    if len(points) < 6:
        return float(np.pi / 2)
    _, _, vt = np.linalg.svd(points - points.mean(0), full_matrices=False)
    return float(np.arccos(np.clip(abs(vt[-1] @ toward), 0.0, 1.0)))


@torch.no_grad()
def measure_patches(ensemble, candidates: list[GraspCandidate], patch_half: float = PATCH_HALF_M,
                    n_side: int = GraspConfig.patch_rays) -> None:
    """Measure each candidate from the members' renders of its two finger patches.

    A patch is ``n_side x n_side`` parallel rays over +-``patch_half`` (along the approach axis
    and z) shot along the closing line from outside the model's cube towards the grasp centre,
    one patch per finger. Fills ``opacity`` (mean O), ``u_d`` (sqrt of the mean member depth
    variance over the rays that hit), the contacts and ``width`` (mean position along the
    closing line of each patch's surface points, :func:`surface_distance` of the members' mean
    weights), ``center`` (their midpoint), ``theta`` (mean angle between the closing line
    and the normal of the plane fitted to each patch's surface points) and ``score``.
    """
    if not candidates:
        return
    g = np.linspace(-patch_half, patch_half, n_side)
    uu, vv = [a.ravel() for a in np.meshgrid(g, g, indexing="ij")]
    reach = 2.0 * np.sqrt(3.0) * ensemble.half_size  # starts outside the cube
    origins, dirs = [], []
    for cand in candidates:
        c = cand.closing_axis
        offs = uu[:, None] * cand.approach + vv[:, None] * np.array([0.0, 0.0, 1.0])
        for sign in (1.0, -1.0):  # finger on the -c side shoots along +c, and vice versa
            origins.append(cand.center - sign * c * reach + offs)
            dirs.append(np.broadcast_to(sign * c, offs.shape))
    o_np, d_np = np.concatenate(origins), np.concatenate(dirs)
    r = ensemble.render_rays(torch.as_tensor(o_np, dtype=torch.float32, device=ensemble.device),
                             torch.as_tensor(d_np, dtype=torch.float32, device=ensemble.device),
                             with_weights=True)
    n = len(uu)
    shape = (len(candidates), 2, n)
    opac = r.opacity.mean(0).cpu().numpy().reshape(shape)
    V = r.depth.var(0, unbiased=False).cpu().numpy().reshape(shape)
    t_surf = surface_distance(r.weights.mean(0), r.t).cpu().numpy()
    with np.errstate(invalid="ignore"):
        surf = (o_np + d_np * t_surf[:, None]).reshape(*shape, 3)
    for i, cand in enumerate(candidates):
        c = cand.closing_axis
        cand.opacity = float(opac[i].mean())
        hit = opac[i] > 0.5  # rays that miss in every member agree trivially: no evidence of a surface
        cand.u_d = float(np.sqrt(V[i][hit].mean())) if hit.any() else float("inf")
        thetas, contacts = [], []
        for k, sign in enumerate((1.0, -1.0)):
            pts = surf[i, k][np.isfinite(surf[i, k]).all(1)]
            thetas.append(_patch_plane_angle(pts, c))
            along = float(np.mean(pts @ c)) if len(pts) else float(cand.center @ c) - sign * 0.5 * MAX_WIDTH_M
            contacts.append(cand.center + c * (along - cand.center @ c))
        cand.contacts = np.stack(contacts)
        cand.width = float((contacts[1] - contacts[0]) @ c)
        cand.center = 0.5 * (contacts[0] + contacts[1])
        cand.theta = float(np.mean(thetas))
        cand.score = float(grasp_score(cand.theta, cand.u_d))


def _height_ok(cand: GraspCandidate, height: float) -> bool:
    """The height rule: within 0.1 x the object's height of the reference height."""
    return abs(cand.height_offset) <= HEIGHT_TOL_FRAC * height + 1e-9


def prune(candidates: list[GraspCandidate],
          height: float) -> tuple[list[GraspCandidate], list[tuple[GraspCandidate, str]]]:
    """Split candidates into kept and pruned-with-reason (first failing rule; only the candidates
    that pass the height rule need to be measured)."""
    kept, pruned = [], []
    for cand in candidates:
        if not _height_ok(cand, height):
            reason = (f"height: {cand.height_offset * 100:+.1f} cm from the reference height "
                      f"(limit {HEIGHT_TOL_FRAC * height * 100:.1f} cm)")
        elif not cand.opacity >= MIN_OPACITY:
            reason = f"opacity: mean O {cand.opacity:.2f} < {MIN_OPACITY} over the patch"
        elif not cand.theta <= MAX_THETA_RAD:
            reason = f"angle: theta {cand.theta:.2f} rad > {MAX_THETA_RAD}"
        elif not cand.width < MAX_WIDTH_M:
            reason = f"width: {cand.width * 100:.1f} cm does not fit the 8 cm opening"
        elif not cand.width > MIN_WIDTH_M:
            reason = f"width: {cand.width * 100:.1f} cm, no object between the jaws"
        else:
            kept.append(cand)
            continue
        pruned.append((cand, reason))
    kept.sort(key=lambda g: -g.score)
    return kept, pruned


def reference_height(mid: float, height: float) -> float:
    """Mid-height, raised so that the pad centre is at least 5 cm above the table (object upright)."""
    return max(mid, mid - height / 2 + MIN_GRASP_HEIGHT_M)


def choose_feasible(result: GraspResult, feasible: Callable[[Any], Any], max_checks: int | None = None) -> GraspResult:
    """Re-pick ``result.best`` as the highest-scored candidate that ``feasible`` accepts (it gets
    the workcell ``Grasp`` and answers with ``ok`` / ``reason``, e.g. a ``FlipPlan``). Rejected
    candidates move to ``pruned`` with the reason ``"reach: ..."``; at most ``max_checks`` (default
    ``result.config.max_checks``) are tried. Returns a new :class:`GraspResult` whose ``plan`` is
    the accepted answer (None when none was accepted)."""
    max_checks = result.config.max_checks if max_checks is None else max_checks
    kept, pruned = list(result.candidates), list(result.pruned)
    best, plan = None, None
    for cand in list(kept[:max_checks]):
        answer = feasible(cand.to_sim_grasp())
        if answer.ok:
            best, plan = cand, answer
            break
        kept.remove(cand)
        pruned.append((cand, f"reach: {answer.reason}"))
    counts = dict(result.prune_counts)
    counts["reach"] = len(pruned) - len(result.pruned)
    return replace(result, best=best, candidates=kept, pruned=pruned, prune_counts=counts, plan=plan,
                   flip_possible=bool(best is not None and best.score >= result.threshold))


def best_grasp(ensemble, config: GraspConfig | None = None, obj_height: float | None = None,
               feasible: Callable[[Any], Any] | None = None, up_obj=None) -> GraspResult:
    """Generate, measure, prune and score lateral grasps on a (partial) ensemble.

    Args:
        ensemble: a :class:`~actnerf_lite.nerf.ensemble.NerfEnsemble` (object frame).
        config: sizes, threshold and threads (None: :class:`GraspConfig` defaults).
        obj_height: the object's height (along ``up_obj``) if known (mid-height is then the bbox
            centre); None estimates mid-height and height from the model's point cloud.
        feasible: optional executability test (e.g. :func:`workcell_check`), see
            :func:`choose_feasible`: the best grasp is then the best one the robot can execute.
        up_obj: the world's up direction in the object frame at the object's pose (e.g.
            ``T_world_obj[2, :3]``); None: +z, the object upright. Candidates close
            perpendicular to it, and heights and pruning are measured along it (module
            docstring); ``z_ref`` and ``height`` of the result are along it too.
    """
    if up_obj is not None:
        R = gravity_rotation(up_obj)
        if not np.allclose(R, np.eye(3)):
            res = best_grasp(GravityFrame(ensemble, R), config, obj_height, None)
            return _rotated_result(res, R, feasible)
    cfg = config if config is not None else GraspConfig()
    if obj_height is not None and not (np.isfinite(obj_height) and obj_height > 0):
        raise ValueError(f"obj_height must be a positive number of metres or None, got {obj_height}")
    if not np.isfinite(cfg.threshold):
        raise ValueError(f"GraspConfig.threshold must be finite, got {cfg.threshold}")
    for name in ("image_size", "n_views", "n_angles", "n_heights", "patch_rays"):
        if getattr(cfg, name) < 1:
            raise ValueError(f"GraspConfig.{name} must be >= 1, got {getattr(cfg, name)}")
    depths = check_pad_depths(cfg.pad_depths_m)
    intr = Intrinsics(cfg.image_size, cfg.image_size, CAMERA_FOVY_DEG)
    with torch_threads(cfg.threads):
        cloud = None
        if obj_height is None:
            cloud = model_point_cloud(ensemble, 0.0, intr, cfg.n_views)
            mid, height = cloud.height_estimate()
        else:
            mid, height = 0.0, float(obj_height)
        z_ref = reference_height(mid, height)
        if cloud is None or abs(z_ref) > SAME_HEIGHT_M:  # cameras at mid-height see the sides best
            cloud = model_point_cloud(ensemble, z_ref, intr, cfg.n_views)
        cands = generate_candidates(cloud, z_ref, height, cfg.n_angles, cfg.n_heights, depths)
        # the height rule needs no render: measure only the candidates it keeps
        measure_patches(ensemble, [c for c in cands if _height_ok(c, height)], n_side=cfg.patch_rays)
    kept, pruned = prune(cands, height)
    counts: dict[str, int] = {}
    for _, why in pruned:
        key = why.split(":")[0].split(" ")[0]
        counts[key] = counts.get(key, 0) + 1
    best = kept[0] if kept else None
    result = GraspResult(best, kept, pruned, bool(best is not None and best.score >= cfg.threshold),
                         cfg.threshold, cloud, z_ref, height, counts, cfg)
    return choose_feasible(result, feasible) if feasible is not None else result


def _rotated_result(res: GraspResult, R: np.ndarray, feasible: Callable[[Any], Any] | None) -> GraspResult:
    """A gravity-frame :class:`GraspResult` turned into the object frame (``R`` = ``R_obj_g``),
    then checked for feasibility."""
    turn = {id(c): c.rotated(R) for c in res.candidates + [c for c, _ in res.pruned]}
    cloud = res.cloud
    if cloud is not None:
        R4 = np.eye(4)
        R4[:3, :3] = R
        cloud = replace(cloud, points=cloud.points @ R.T, normals=cloud.normals @ R.T, cameras=R4 @ cloud.cameras)
    out = replace(res, best=turn[id(res.best)] if res.best is not None else None,
                  candidates=[turn[id(c)] for c in res.candidates],
                  pruned=[(turn[id(c)], why) for c, why in res.pruned], cloud=cloud)
    return choose_feasible(out, feasible) if feasible is not None else out
