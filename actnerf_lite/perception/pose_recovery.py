"""Pose re-acquisition after a flip (paper section IV-D, Table III), iNeRF-style.

After the flip the robot captures K images (default 4) from camera poses it knows; the object's
new pose ``T_world_obj`` is the one whose ensemble renders best match the captures. The search is
over a 6-DoF delta on the nominal (intended) pose, a translation plus a rotation vector about the
object's centre, both in world axes::

    T_world_obj(x) = [ exp([r]) R_nom | t_nom + t ],   x = (t / T_SCALE_M, r / R_SCALE_RAD)

(scaled so that one unit is 1 cm or 5 degrees, which keeps the simplex, Powell's line searches and
COBYLA's trust region sensible for both halves).

Losses: ``"ssd"`` (the paper: squared differences, per pixel and channel, over a fixed crop around
the object in each capture) and ``"l1crop"`` (the authors' code: mean absolute difference over the
object's bounding-box crop). Both are per-image means summed over the images used, so the scale
does not depend on the crop size. Background pixels of a capture (outside its mask) are black,
like the model's renders.

Optimisers: Nelder-Mead, COBYLA and Powell from ``scipy.optimize``, each from the nominal pose and
``n_starts`` perturbed starts (sigma_t 3 cm as a norm, sigma_rot 4 degrees per axis), and
``"adam"``, the gradient-based iNeRF baseline (Adam on the same 6 parameters, differentiating
through ``render_rays``, from the nominal pose only, as iNeRF). Every run's final pose is then
scored by one referee loss over a larger pixel subset (``polish_pixels``), and "combined" (the
result) takes the best of them and polishes it with Adam on that referee loss (``polish_steps``,
keeping the best pose seen, its start included): the cheap derivative-free searches find the
basin, the gradient on more pixels finishes it, so combined is at least as good as its best member
by the referee loss. (A 256-pixel subset alone leaves a bias of about 1.5 degrees on a 5.7 cm cube
that 512 pixels halve.) ``multi=False`` is the single-image variant: the first capture only. Settings:
:class:`actnerf_lite.configs.RecoveryConfig` (its :meth:`~actnerf_lite.configs.RecoveryConfig.loop`
preset is the cheaper one of the active-learning loop).

Cost: renders are cheap by construction: captures are block-averaged to at most
``work_image_size`` px (default 64), only a fixed seeded subset of each capture's crop is rendered
(``max_pixels``, default 256, for the searches; ``polish_pixels``, default 512, for the referee and
the polish), with 32 samples per ray, by a one-member mean-field copy of the ensemble
(:meth:`~actnerf_lite.nerf.ensemble.NerfEnsemble.mean_field`).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np
import torch
from scipy import optimize
from scipy.spatial.transform import Rotation
from skimage.measure import block_reduce

from actnerf_lite import geometry as geo
from actnerf_lite.cameras import Intrinsics, rays_from_pose_tensor
from actnerf_lite.config import torch_threads
from actnerf_lite.configs import RecoveryConfig
from actnerf_lite.lie import exp_so3
from actnerf_lite.progress import track

#: One unit of the search vector: 1 cm of translation, 5 degrees of rotation.
T_SCALE_M = 0.01
R_SCALE_RAD = float(np.radians(5.0))
#: Start perturbations (the authors' code): translation norm ~3 cm (per axis 3/sqrt(3) cm), 4 deg per axis.
START_SIGMA_T_M = 0.03
START_SIGMA_ROT_DEG = 4.0
OPTIMISERS: tuple[str, ...] = ("nelder-mead", "cobyla", "powell", "adam")
SCIPY_OPTIMISERS: tuple[str, ...] = ("nelder-mead", "cobyla", "powell")
MODELS: tuple[str, ...] = ("mean-field", "ensemble")
LOSSES: tuple[str, ...] = ("ssd", "l1crop")


# ------------------------------------------------------------------------------------ data types
@dataclass
class RunResult:
    """One optimiser run from one start (start 0 = the nominal pose; the "polish" run starts from
    the best of the others and has that run's start index). ``loss``: the referee loss of its final
    pose (the same for every run, see the module docstring); ``trace``: the loss it optimised."""

    optimiser: str
    start: int
    loss: float
    T_world_obj: np.ndarray
    seconds: float
    n_evals: int
    trace: list[float] = field(default_factory=list)  # loss of every evaluation, in order


@dataclass
class Recovery:
    """Result of :func:`reacquire`: the lowest-loss pose over all runs, the polish included
    ("combined"). ``ok`` when the loss per image is at most ``RecoveryConfig.max_loss`` (else
    ``reason`` says so: the captures match the model at no pose found, so re-capture)."""

    ok: bool
    reason: str
    T_world_obj: np.ndarray
    loss: float
    runs: list[RunResult]
    seconds: float
    multi: bool
    loss_name: str
    n_images: int = 1

    @property
    def best(self) -> RunResult:
        return min(self.runs, key=lambda r: r.loss)

    @property
    def loss_per_image(self) -> float:
        return self.loss / self.n_images

    @property
    def n_evals(self) -> int:
        return sum(r.n_evals for r in self.runs)

    def best_of(self, optimiser: str) -> RunResult:
        """The lowest-loss run of one optimiser over its starts (that optimiser's row of Table III)."""
        runs = [r for r in self.runs if r.optimiser == optimiser]
        if not runs:
            raise ValueError(f"no run of {optimiser!r} in this recovery (ran: "
                             f"{sorted({r.optimiser for r in self.runs})})")
        return min(runs, key=lambda r: r.loss)


@dataclass
class _Image:
    """One capture prepared for the loss: crop pixel indices, target colours, camera pose."""

    T_world_cam: np.ndarray
    pix: torch.Tensor  # (P,) flat indices into the working-resolution image
    target: torch.Tensor  # (P, 3) float32
    crop: tuple[int, int, int, int]  # r0, r1, c0, c1 at working resolution


# ------------------------------------------------------------------------------------ helpers
def pose_from_x(x: np.ndarray, T_nominal: np.ndarray) -> np.ndarray:
    """``T_world_obj`` for a scaled search vector ``x`` (6,) around ``T_nominal``."""
    x = np.asarray(x, float)
    R = Rotation.from_rotvec(x[3:6] * R_SCALE_RAD).as_matrix() @ T_nominal[:3, :3]
    return geo.make_pose(R, T_nominal[:3, 3] + x[:3] * T_SCALE_M)


def x_from_pose(T_world_obj: np.ndarray, T_nominal: np.ndarray) -> np.ndarray:
    """Inverse of :func:`pose_from_x`."""
    r = Rotation.from_matrix(T_world_obj[:3, :3] @ T_nominal[:3, :3].T).as_rotvec()
    return np.concatenate([(T_world_obj[:3, 3] - T_nominal[:3, 3]) / T_SCALE_M, r / R_SCALE_RAD])


def _unpack(capture: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(rgb, mask, T_world_cam) from a tuple or from a workcell ``Capture``."""
    if hasattr(capture, "T_world_cam") and hasattr(capture, "rgb"):
        return capture.rgb, getattr(capture, "object_mask", getattr(capture, "mask", None)), capture.T_world_cam
    if isinstance(capture, (tuple, list)) and len(capture) == 3:
        return capture[0], capture[1], capture[2]
    raise ValueError("each capture must be (rgb (H,W,3), mask (H,W), T_world_cam (4,4)) or a workcell Capture")


def working_intrinsics(intr: Intrinsics, work_image_size: int) -> tuple[Intrinsics, int]:
    """The downsampled camera (same field of view) and the integer block factor."""
    if work_image_size < 1:
        raise ValueError(f"work_image_size must be >= 1, got {work_image_size}")
    f = max(1, int(np.ceil(max(intr.width, intr.height) / work_image_size)))
    while f > 1 and (intr.width % f or intr.height % f):
        f -= 1
    return Intrinsics(intr.width // f, intr.height // f, intr.fovy_deg), f


def prepare_captures(captures: Sequence[Any], intr: Intrinsics, work_image_size: int = RecoveryConfig.work_image_size,
                     margin: float = 0.15, max_pixels: int | None = RecoveryConfig.max_pixels,
                     seed: int = 0) -> tuple[list[_Image], Intrinsics]:
    """Validate, downsample (block means, ``skimage.measure.block_reduce``) and crop the
    captures; keep at most ``max_pixels`` pixels of each crop (a seeded random subset, fixed for
    the whole optimisation; None or 0: all). Raises ``ValueError`` on bad input."""
    rng = np.random.default_rng(seed)
    if captures is None or len(captures) == 0:
        raise ValueError("reacquire needs at least one capture (rgb, mask, T_world_cam); got none")
    wintr, f = working_intrinsics(intr, work_image_size)
    out = []
    for k, cap in enumerate(captures):
        rgb, mask, T = _unpack(cap)
        rgb = np.asarray(rgb)
        rgb = rgb.astype(np.float32) / 255.0 if rgb.dtype == np.uint8 else rgb.astype(np.float32)
        if rgb.shape != (intr.height, intr.width, 3):
            raise ValueError(f"capture {k}: rgb has shape {rgb.shape}, expected "
                             f"({intr.height}, {intr.width}, 3) from the intrinsics")
        mask = np.ones(rgb.shape[:2], bool) if mask is None else np.asarray(mask, bool)
        if mask.shape != rgb.shape[:2]:
            raise ValueError(f"capture {k}: mask has shape {mask.shape}, rgb {rgb.shape[:2]}")
        if not np.all(np.isfinite(rgb)):
            raise ValueError(f"capture {k}: rgb contains NaN or inf")
        T = geo.check_finite_pose(T, f"capture {k} T_world_cam")
        if T.shape != (4, 4):
            raise ValueError(f"capture {k}: T_world_cam must be 4x4, got {T.shape}")
        if not mask.any():
            raise ValueError(f"capture {k}: the object is not visible (empty mask)")
        img = block_reduce(rgb * mask[..., None], (f, f, 1), np.mean)
        m = block_reduce(mask.astype(np.float32), (f, f), np.mean) > 0
        rows, cols = np.nonzero(m)
        pad = int(np.ceil(margin * max(np.ptp(rows) + 1, np.ptp(cols) + 1))) + 1
        r0, r1 = max(rows.min() - pad, 0), min(rows.max() + pad + 1, wintr.height)
        c0, c1 = max(cols.min() - pad, 0), min(cols.max() + pad + 1, wintr.width)
        rr, cc = np.meshgrid(np.arange(r0, r1), np.arange(c0, c1), indexing="ij")
        pix = (rr * wintr.width + cc).ravel()
        if max_pixels and len(pix) > max_pixels:
            pix = np.sort(rng.choice(pix, max_pixels, replace=False))
        pix = torch.as_tensor(pix)
        out.append(_Image(T, pix, torch.as_tensor(img.reshape(-1, 3)[pix.numpy()]), (r0, r1, c0, c1)))
    return out, wintr


class PoseLoss:
    """The image discrepancy of a candidate object pose against prepared captures.

    ``__call__(x)`` (numpy, scaled search vector) is what the scipy optimisers minimise;
    :meth:`torch_loss` is the differentiable version used by Adam.
    """

    def __init__(self, ensemble, images: list[_Image], intr: Intrinsics, T_nominal: np.ndarray,
                 loss: str = RecoveryConfig.loss, n_samples: int = RecoveryConfig.n_samples) -> None:
        if loss not in LOSSES:
            raise ValueError(f"unknown loss {loss!r}: choose one of {', '.join(LOSSES)}")
        self.ensemble, self.images, self.intr, self.loss_name = ensemble, images, intr, loss
        self.T_nominal = np.asarray(T_nominal, float)
        self.n_samples = n_samples
        self.device = ensemble.device
        self.T_wc = torch.as_tensor(np.stack([im.T_world_cam for im in images]), dtype=torch.float32)
        self.target = torch.cat([im.target for im in images]).to(self.device)
        self.sizes = [len(im.pix) for im in images]
        self.n_evals = 0
        self.trace: list[float] = []

    def _rays(self, T_obj_cam: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        o, d = rays_from_pose_tensor(T_obj_cam.to(self.device), self.intr)
        B = o.shape[0]
        o, d = o.reshape(B, -1, 3), d.reshape(B, -1, 3)
        return (torch.cat([o[b, im.pix] for b, im in enumerate(self.images)]),
                torch.cat([d[b, im.pix] for b, im in enumerate(self.images)]))

    def _discrepancy(self, rgb: torch.Tensor) -> torch.Tensor:
        diff = rgb - self.target
        per_px = diff.pow(2).mean(-1) if self.loss_name == "ssd" else diff.abs().mean(-1)
        return sum(p.mean() for p in torch.split(per_px, self.sizes))

    def render(self, T_world_obj: np.ndarray) -> torch.Tensor:
        """Ensemble-mean colours (P, 3) of every crop pixel for an object pose."""
        T_oc = geo.invert(T_world_obj)[None] @ self.T_wc.numpy().astype(float)
        with torch.no_grad():
            o, d = self._rays(torch.as_tensor(T_oc, dtype=torch.float32))
            return self.ensemble.render_rays(o, d, self.n_samples).rgb.mean(0)

    def pose_loss(self, T_world_obj: np.ndarray) -> float:
        """Loss of a pose (not counted as an evaluation)."""
        return float(self._discrepancy(self.render(T_world_obj)))

    def __call__(self, x: np.ndarray) -> float:
        if not np.all(np.isfinite(x)):
            return 1e3
        value = self.pose_loss(pose_from_x(x, self.T_nominal))
        self.n_evals += 1
        self.trace.append(value)
        return value

    def torch_loss(self, x: torch.Tensor) -> torch.Tensor:
        """Differentiable loss of a scaled search vector (torch, requires_grad)."""
        Rn = torch.as_tensor(self.T_nominal[:3, :3], dtype=torch.float32)
        tn = torch.as_tensor(self.T_nominal[:3, 3], dtype=torch.float32)
        R = exp_so3(x[3:] * R_SCALE_RAD) @ Rn
        t = tn + x[:3] * T_SCALE_M
        R_ow, t_ow = R.T, -(R.T @ t)
        T_oc = torch.zeros(len(self.images), 4, 4)
        T_oc[:, :3, :3] = R_ow @ self.T_wc[:, :3, :3]
        T_oc[:, :3, 3] = (self.T_wc[:, :3, 3] @ R_ow.T) + t_ow
        T_oc[:, 3, 3] = 1.0
        o, d = self._rays(T_oc)
        rgb = self.ensemble.render_rays(o, d, self.n_samples).rgb.mean(0)
        return self._discrepancy(rgb)


# ------------------------------------------------------------------------------------ optimisers
def _run_scipy(name: str, f: PoseLoss, x0: np.ndarray, max_evals: int) -> np.ndarray:
    """One scipy run; returns the best x it evaluated."""
    if name == "nelder-mead":
        simplex = np.vstack([x0, x0 + np.eye(6)])
        res = optimize.minimize(f, x0, method="Nelder-Mead", options=dict(
            maxfev=max_evals, initial_simplex=simplex, xatol=0.05, fatol=1e-7))
    elif name == "powell":
        res = optimize.minimize(f, x0, method="Powell", options=dict(maxfev=max_evals, xtol=0.05, ftol=1e-6))
    elif name == "cobyla":
        res = optimize.minimize(f, x0, method="COBYLA", options=dict(maxiter=max_evals, rhobeg=1.0, tol=0.05))
    else:
        raise ValueError(f"unknown optimiser {name!r}: choose from {', '.join(OPTIMISERS)}")
    return np.asarray(res.x, float)


def _run_adam(f: PoseLoss, x0: np.ndarray, steps: int, lr: float) -> np.ndarray:
    """Gradient iNeRF: Adam on the scaled 6-vector through the differentiable renderer; returns
    the best x it evaluated (``x0`` included)."""
    x = torch.tensor(x0, dtype=torch.float32, requires_grad=True)
    opt = torch.optim.Adam([x], lr=lr)
    best, best_x = np.inf, np.asarray(x0, float).copy()
    for _ in range(steps):
        opt.zero_grad()
        loss = f.torch_loss(x)
        loss.backward()
        value = float(loss.detach())
        f.n_evals += 1
        f.trace.append(value)
        if value < best:
            best, best_x = value, x.detach().numpy().astype(float).copy()
        opt.step()
    return best_x


def start_vectors(n_starts: int, rng: np.random.Generator) -> np.ndarray:
    """The nominal start (zeros) and ``n_starts`` perturbed ones, scaled units, (1 + n, 6)."""
    t = rng.normal(0.0, START_SIGMA_T_M / np.sqrt(3.0), size=(n_starts, 3)) / T_SCALE_M
    r = rng.normal(0.0, np.radians(START_SIGMA_ROT_DEG), size=(n_starts, 3)) / R_SCALE_RAD
    return np.vstack([np.zeros(6), np.hstack([t, r])])


def _one_run(f: PoseLoss, referee: PoseLoss, cfg: RecoveryConfig, name: str, x0: np.ndarray, k: int) -> RunResult:
    """Run optimiser ``name`` on the loss ``f`` from ``x0``; its result scored by ``referee``."""
    t0 = time.perf_counter()
    if name in ("adam", "polish"):
        steps, lr = (cfg.adam_steps, cfg.adam_lr) if name == "adam" else (cfg.polish_steps, cfg.polish_lr)
        x = _run_adam(f, x0, steps, lr)
    else:
        x = _run_scipy(name, f, x0, cfg.max_evals)
    T = pose_from_x(x, f.T_nominal)
    return RunResult(name, k, referee.pose_loss(T), T, time.perf_counter() - t0, f.n_evals, f.trace)


def check_config(cfg: RecoveryConfig) -> RecoveryConfig:
    """Validate a :class:`RecoveryConfig` (``ValueError`` naming the bad setting)."""
    if not cfg.optimisers:
        raise ValueError("RecoveryConfig.optimisers is empty: give at least one optimiser")
    for name in cfg.optimisers:
        if name not in OPTIMISERS:
            raise ValueError(f"unknown optimiser {name!r}: choose from {', '.join(OPTIMISERS)}")
    if cfg.loss not in LOSSES:
        raise ValueError(f"unknown loss {cfg.loss!r}: choose one of {', '.join(LOSSES)}")
    if cfg.model not in MODELS:
        raise ValueError(f"RecoveryConfig.model must be one of {', '.join(MODELS)}, got {cfg.model!r}")
    for name in ("n_starts", "polish_steps", "max_pixels", "polish_pixels"):
        if getattr(cfg, name) < 0:
            raise ValueError(f"RecoveryConfig.{name} must be >= 0, got {getattr(cfg, name)}")
    for name in ("max_evals", "adam_steps", "work_image_size", "n_samples"):
        if getattr(cfg, name) < 1:
            raise ValueError(f"RecoveryConfig.{name} must be >= 1, got {getattr(cfg, name)}")
    if not cfg.max_loss > 0:
        raise ValueError(f"RecoveryConfig.max_loss must be positive, got {cfg.max_loss}")
    return cfg


def pose_loss(ensemble, captures: Sequence[Any], intr: Intrinsics, T_world_obj: np.ndarray,
              config: RecoveryConfig | None = None) -> float:
    """The loss per image of one object pose against captures: the referee loss
    :func:`reacquire` ranks its runs by (same pixels, renderer and image loss), e.g. the loss a
    correct recovery can reach, measured on views whose poses are known."""
    cfg = check_config(config if config is not None else RecoveryConfig())
    T = geo.check_finite_pose(T_world_obj, "T_world_obj")
    used = list(captures) if cfg.multi else [captures[0]]
    images, wintr = prepare_captures(used, intr, cfg.work_image_size, max_pixels=cfg.polish_pixels, seed=cfg.seed + 1)
    renderer = ensemble.mean_field() if cfg.model == "mean-field" else ensemble
    with torch_threads(cfg.threads):
        return PoseLoss(renderer, images, wintr, T, cfg.loss, cfg.n_samples).pose_loss(T) / len(images)


def reacquire(ensemble, captures: Sequence[Any], intr: Intrinsics, T_world_obj_nominal: np.ndarray,
              config: RecoveryConfig | None = None, progress: bool = False) -> Recovery:
    """Recover the object pose from captures taken after a flip.

    Args:
        ensemble: the fitted :class:`~actnerf_lite.nerf.ensemble.NerfEnsemble` (object frame).
        captures: list of ``(rgb (H,W,3) float/uint8, mask (H,W), T_world_cam (4,4))`` or workcell
            ``Capture`` objects; all with the intrinsics ``intr``.
        intr: the captures' camera.
        T_world_obj_nominal: the believed/intended pose (start 0 of every optimiser).
        config: optimisers, starts, budgets, sizes (None: :class:`RecoveryConfig`, the full
            Table III protocol; ``RecoveryConfig.loop()`` is the loop's cheaper preset).
        progress: a progress line per optimiser run.
    Returns:
        :class:`Recovery` ("combined": the lowest loss over every run, the Adam polish of the best
        one included); ``runs`` holds every (optimiser, start) run.
    """
    cfg = check_config(config if config is not None else RecoveryConfig())
    T_nom = geo.check_finite_pose(T_world_obj_nominal, "T_world_obj_nominal")
    if T_nom.shape != (4, 4):
        raise ValueError(f"T_world_obj_nominal must be a single 4x4 pose, got {T_nom.shape}")
    if captures is None or len(captures) == 0:
        raise ValueError("reacquire needs at least one capture (rgb, mask, T_world_cam); got none")
    used = list(captures) if cfg.multi else [captures[0]]
    images, wintr = prepare_captures(used, intr, cfg.work_image_size, max_pixels=cfg.max_pixels, seed=cfg.seed)
    ref_images, _ = prepare_captures(used, intr, cfg.work_image_size, max_pixels=cfg.polish_pixels, seed=cfg.seed + 1)
    renderer = ensemble.mean_field() if cfg.model == "mean-field" else ensemble
    starts = start_vectors(cfg.n_starts, np.random.default_rng(cfg.seed))
    t_all = time.perf_counter()
    jobs = [(name, k) for name in cfg.optimisers for k in (range(len(starts)) if name != "adam" else [0])]

    def loss_on(imgs: list[_Image]) -> PoseLoss:
        return PoseLoss(renderer, imgs, wintr, T_nom, cfg.loss, cfg.n_samples)

    with torch_threads(cfg.threads):
        referee = loss_on(ref_images)
        runs = [_one_run(loss_on(images), referee, cfg, name, starts[k], k)
                for name, k in track(jobs, desc="reacquire", enabled=progress)]
        if cfg.polish_steps > 0:
            best = min(runs, key=lambda r: r.loss)
            runs.append(_one_run(loss_on(ref_images), referee, cfg, "polish", x_from_pose(best.T_world_obj, T_nom),
                                 best.start))
    best = min(runs, key=lambda r: r.loss)
    per_image = best.loss / len(images)
    ok = per_image <= cfg.max_loss
    reason = "ok" if ok else (f"the best pose leaves a {cfg.loss} loss of {per_image:.4f} per image (more than "
                              f"max_loss {cfg.max_loss}): the captures match the model at no pose found; "
                              "re-capture, or recover from another nominal pose")
    return Recovery(ok, reason, best.T_world_obj, best.loss, runs, time.perf_counter() - t_all, cfg.multi,
                    cfg.loss, len(images))
