"""Checks for the notebooks' exercises: a student's function against the kit's own, on seeded inputs.

Every notebook ends with ``## Exercises``. Each exercise asks for one function (a stage's key idea
rebuilt from scratch); its check cell calls ``check_<name>(my_function)``, which

* runs the function on a few seeded inputs and compares it with the kit's implementation;
* prints one line starting with a tick when it agrees;
* raises :class:`CheckFailed` saying *what* is wrong otherwise: a shape, a sign, a missing
  transmittance term, a factor of M, the first pruning rule that should have fired, ...;
* lets ``NotImplementedError`` through unchanged (the student has not written it yet: the
  generated student notebooks' stubs raise it, see :mod:`actnerf_lite.teach`).

Every check runs in well under a second once the kit's modules are imported. :data:`EXERCISES`
lists them all (notebook, title, the hint the student stub shows, the check and the kit's
reference answer, which every check accepts: ``tests/test_exercises.py``).

Importing this module imports only numpy; each check imports the kit module it compares with.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np


class CheckFailed(AssertionError):
    """The answer is wrong; the message says what is wrong and, where it can, what to do."""


# ------------------------------------------------------------------------------------------ helpers
def _np(x: Any) -> np.ndarray:
    """A float numpy array from a numpy array, a torch tensor or a number."""
    if hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    return np.asarray(x, dtype=float)


def _call(answer: Callable, name: str, *args: Any) -> Any:
    """Call the student's function; NotImplementedError passes, other errors become CheckFailed."""
    if not callable(answer):
        raise CheckFailed(f"{name}: pass your function itself (check_{name}(my_function)), "
                          f"not {type(answer).__name__}")
    try:
        return answer(*args)
    except NotImplementedError:
        raise
    except Exception as exc:  # noqa: BLE001 - any error of the student's code is reported, not raised
        raise CheckFailed(f"{name}: your function raised {type(exc).__name__}: {exc}") from exc


def _array(value: Any, name: str, what: str, shape: tuple[int, ...]) -> np.ndarray:
    """The answer as an array of the expected shape (else CheckFailed naming both shapes)."""
    try:
        arr = _np(value)
    except (TypeError, ValueError) as exc:
        raise CheckFailed(f"{name}: {what} must be an array of shape {shape}, got {type(value).__name__}") from exc
    if arr.shape != shape:
        raise CheckFailed(f"{name}: {what} has shape {arr.shape}, expected {shape}")
    if not np.all(np.isfinite(arr)):
        raise CheckFailed(f"{name}: {what} contains NaN or inf (at {np.argwhere(~np.isfinite(arr))[0].tolist()})")
    return arr


def _scalar(value: Any, name: str, what: str) -> float:
    """The answer as one float (else CheckFailed)."""
    try:
        arr = _np(value)
    except (TypeError, ValueError) as exc:
        raise CheckFailed(f"{name}: {what} must be a number, got {type(value).__name__}") from exc
    if arr.size != 1:
        raise CheckFailed(f"{name}: {what} must be one number, got an array of shape {arr.shape}")
    return float(arr.reshape(()))


def _close(a: Any, b: Any, rtol: float = 1e-4, atol: float = 1e-7) -> bool:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return a.shape == b.shape and bool(np.allclose(a, b, rtol=rtol, atol=atol, equal_nan=True))


def _mismatch(name: str, what: str, got: np.ndarray, expected: np.ndarray,
              mistakes: list[tuple[Any, str]], rtol: float = 1e-4, atol: float = 1e-7) -> None:
    """Nothing when ``got`` matches ``expected``; else CheckFailed with the message of the first
    known mistake (its output, its message) that ``got`` matches, or with where and by how much it differs."""
    if _close(got, expected, rtol, atol):
        return
    for wrong, message in mistakes:
        if _close(got, wrong, rtol, atol):
            raise CheckFailed(f"{name}: {message}")
    diff = np.abs(got - expected)
    diff = np.where(np.isnan(diff), np.inf, diff)
    i = np.unravel_index(int(np.argmax(diff)), diff.shape)
    where = f" at index {tuple(int(j) for j in i)}" if got.ndim else ""
    raise CheckFailed(f"{name}: {what} differs from the kit's{where}: expected {float(expected[i]):.6g}, "
                      f"got {float(got[i]):.6g}")


def _passed(name: str, detail: str) -> None:
    print(f"\u2713 {name}: correct ({detail})")


# ---------------------------------------------------------------------- 01: volume rendering
def _ray_inputs(seed: int):
    """Seeded rays (R=6, N=24 samples): jittered positions, one empty ray, one opaque ray."""
    import torch

    from actnerf_lite.nerf.rendering import sample_bins

    g = torch.Generator().manual_seed(seed)
    R, N = 6, 24
    t_near = 0.2 + 0.1 * torch.rand(R, generator=g, dtype=torch.float64)
    t_far = t_near + 0.1 + 0.2 * torch.rand(R, generator=g, dtype=torch.float64)
    t, delta = sample_bins(t_near, t_far, N, jitter=True, generator=g)
    sigma = 80.0 * torch.rand(R, N, generator=g, dtype=torch.float64) ** 3
    sigma[0] = 0.0  # an empty ray
    sigma[1] *= 20.0  # an opaque one
    colour = torch.rand(R, N, 3, generator=g, dtype=torch.float64)
    return sigma, colour, t, delta


def _ref_compositing_weights(sigma, delta):
    """The kit's weights alpha_i of eq. (2) (``rendering.composite``)."""
    import torch

    from actnerf_lite.nerf.rendering import composite

    sigma, delta = torch.as_tensor(sigma), torch.as_tensor(delta)
    colour = torch.zeros(*sigma.shape, 3, dtype=sigma.dtype)
    return composite(sigma[None], colour[None], torch.zeros_like(delta), delta).weights[0]


def check_compositing_weights(answer: Callable) -> None:
    """``answer(sigma (R, N), delta (R, N)) -> weights (R, N)``: the alpha_i of eq. (2)."""
    name = "compositing_weights"
    for seed in (0, 1, 2):
        sigma, _, _, delta = _ray_inputs(seed)
        expected = _np(_ref_compositing_weights(sigma, delta))
        got = _array(_call(answer, name, sigma.clone(), delta.clone()), name, "the weights", tuple(sigma.shape))
        s, d = _np(sigma), _np(delta)
        tau = s * d
        trans = np.exp(-(np.cumsum(tau, -1) - tau))
        _mismatch(name, "a weight", got, expected, [
            (1 - np.exp(-tau), "the transmittance is missing: each weight is "
             "T_i (1 - exp(-sigma_i delta_i)) with T_i = exp(-sum_{j<i} sigma_j delta_j), the light "
             "that survives the samples in front of sample i"),
            (np.exp(-np.cumsum(tau, -1)) * (1 - np.exp(-tau)), "your transmittance includes "
             "sample i itself: T_i sums sigma_j delta_j over j < i only (an exclusive cumulative sum: "
             "cumsum minus the sample's own term), so the first sample has T_1 = 1"),
            (trans * tau, "the opacity of a bin is 1 - exp(-sigma_i delta_i), not "
             "sigma_i delta_i (they agree only for thin, faint bins; yours can exceed 1)"),
            (np.exp(-(np.cumsum(s, -1) - s)) * (1 - np.exp(-s)), "delta is missing: the "
             "optical thickness of a bin is sigma_i * delta_i (density times the bin's length)"),
            (trans, "you returned the transmittance T_i alone: multiply it by the bin's "
             "opacity 1 - exp(-sigma_i delta_i)"),
        ])
        if got.sum(-1).max() > 1 + 1e-6:
            raise CheckFailed(f"{name}: a ray's weights sum to {got.sum(-1).max():.3f} > 1")
    _passed(name, "matches rendering.composite on 3 seeded sets of 6 rays, empty and opaque rays included")


def _ref_composite_ray(sigma, colour, t, delta):
    """The kit's (C, D, O) of eq. (1)-(2) (``rendering.composite``)."""
    import torch

    from actnerf_lite.nerf.rendering import composite

    out = composite(torch.as_tensor(sigma)[None], torch.as_tensor(colour)[None], torch.as_tensor(t),
                    torch.as_tensor(delta))
    return out.rgb[0], out.depth[0], out.opacity[0]


def check_composite_ray(answer: Callable) -> None:
    """``answer(sigma (R, N), colour (R, N, 3), t (R, N), delta (R, N)) -> (C (R, 3), D (R,), O (R,))``."""
    name = "composite_ray"
    for seed in (3, 4):
        sigma, colour, t, delta = _ray_inputs(seed)
        C, D, Op = (_np(x) for x in _ref_composite_ray(sigma, colour, t, delta))
        out = _call(answer, name, sigma.clone(), colour.clone(), t.clone(), delta.clone())
        if not isinstance(out, (tuple, list)) or len(out) != 3:
            raise CheckFailed(f"{name}: return a tuple (colour C, depth D, opacity O), got {type(out).__name__}")
        R = sigma.shape[0]
        if _np(out[0]).shape == (R,) and _np(out[1]).shape == (R, 3):
            raise CheckFailed(f"{name}: return (colour, depth, opacity) in that order: your first item "
                              "has one number per ray and your second three")
        got_C = _array(out[0], name, "the colour C", (R, 3))
        got_O = _array(out[2], name, "the opacity O", (R,))
        try:
            got_D = _np(out[1])
        except (TypeError, ValueError):
            got_D = np.zeros(0)
        if got_D.shape == (R,) and np.isnan(got_D[0]) and np.isfinite(got_D[1:]).all():
            raise CheckFailed(f"{name}: your depth is NaN on the empty ray (ray 0): you divided by the "
                              "opacity. Eq. (1) is D = sum_i alpha_i t_i, which is 0 where nothing is hit")
        got_D = _array(out[1], name, "the depth D", (R,))
        _mismatch(name, "the opacity O", got_O, Op, [
            (1 - got_O, "your O is the transmittance that is left (1 - O): O = sum_i alpha_i"),
        ])
        with np.errstate(divide="ignore", invalid="ignore"):
            _mismatch(name, "the depth D", got_D, D, [
                (np.where(Op > 0, D / Op, 0.0), "your depth is normalised by the opacity (D / O): "
                 "eq. (1) is D = sum_i alpha_i t_i, the kit does not divide (a faint ray has a small D)"),
                (_np(t).mean(-1), "your depth is the mean sample position: weight each t_i by alpha_i"),
            ])
            _mismatch(name, "the colour C", got_C, C, [
                (np.where(Op[:, None] > 0, C / Op[:, None], 0.0), "your colour is normalised by the "
                 "opacity (C / O): the kit adds no background, so C = sum_i alpha_i c_i and a "
                 "half-transparent ray is darker"),
                (_np(colour).mean(1), "your colour is the plain mean of the samples' colours: "
                 "weight each c_i by its alpha_i"),
            ])
    _passed(name, "C, D and O match rendering.composite on 2 seeded sets of 6 rays")


# ----------------------------------------------------------------- 02: ensemble uncertainty
def _member_colours(seed: int):
    import torch

    g = torch.Generator().manual_seed(seed)
    return torch.rand(5, 3, 7, 3, generator=g, dtype=torch.float64)  # (M, B, R, 3)


def _ref_rgb_variance(rgb):
    """The kit's eq. (3) (``EnsembleRender.rgb_variance``)."""
    import torch

    from actnerf_lite.nerf.ensemble import EnsembleRender

    rgb = torch.as_tensor(rgb)
    return EnsembleRender(rgb, rgb[..., 0], rgb[..., 0]).rgb_variance


def check_rgb_variance(answer: Callable) -> None:
    """``answer(rgb (M, ..., 3)) -> variance (...)``: eq. (3) over the leading member axis."""
    name = "rgb_variance"
    for seed in (0, 1):
        rgb = _member_colours(seed)
        expected = _np(_ref_rgb_variance(rgb))
        x = _np(rgb)
        M = x.shape[0]
        out = _call(answer, name, rgb.clone())
        if _np(out).shape == x.shape[1:]:
            raise CheckFailed(f"{name}: your result keeps the colour axis {x.shape[1:]}: sum the squared "
                              "differences over the three channels, one number per ray")
        got = _array(out, name, "the variance", expected.shape)
        sq = ((x - x.mean(0)) ** 2).sum(-1)
        _mismatch(name, "a ray's variance", got, expected, [
            (sq.sum(0), f"your variance is M = {M} times the kit's: eq. (3) averages over the "
             "members (1/M), it does not sum"),
            (sq.sum(0) / (M - 1), "you divided by M - 1 (the unbiased estimate): eq. (3) divides by M"),
            (sq.mean(0) / 3, "you averaged over the colour channels: eq. (3) sums them "
             "(the squared norm ||mu - C_k||^2)"),
            (np.sqrt(sq.mean(0)), "you returned a standard deviation: eq. (3) is the variance, no square root"),
            ((x ** 2).sum(-1).mean(0), "the differences must be taken from the members' mean "
             "colour mu(r), not from zero"),
        ])
    _passed(name, "matches EnsembleRender.rgb_variance on 2 seeded 5-member renders")


def _far_near_inputs(seed: int):
    from actnerf_lite.geometry import fibonacci_sphere, hemisphere_fibonacci, look_at
    from actnerf_lite.nerf.training import nearest_view_angle_deg

    rng = np.random.default_rng(seed)
    val = look_at(fibonacci_sphere(48, 0.4))
    train = look_at(hemisphere_fibonacci(10, 0.4, 35.0, 85.0))
    angle = nearest_view_angle_deg(val, train)
    variance = 1e-4 * (1.0 + angle / 12.0) * rng.lognormal(0.0, 0.3, size=len(val))
    return variance, val, train, angle


def _ref_far_near_ratio(variance, val_poses, train_poses):
    """The ``fit`` command's far / near variance ratio."""
    from actnerf_lite.nerf.training import FAR_DEG, NEAR_DEG, nearest_view_angle_deg

    angle = nearest_view_angle_deg(val_poses, train_poses)
    v = np.asarray(variance, float)
    return float(v[angle >= FAR_DEG].mean() / v[angle <= NEAR_DEG].mean())


def check_far_near_ratio(answer: Callable) -> None:
    """``answer(variance (V,), val_poses (V, 4, 4), train_poses (T, 4, 4)) -> float``."""
    from actnerf_lite.nerf.training import FAR_DEG, NEAR_DEG

    name = "far_near_ratio"
    for seed in (0, 1):
        variance, val, train, angle = _far_near_inputs(seed)
        expected = _ref_far_near_ratio(variance, val, train)
        got = _scalar(_call(answer, name, variance.copy(), val.copy(), train.copy()), name, "the ratio")
        near, far = angle <= NEAR_DEG, angle >= FAR_DEG
        if _close(got, 1.0 / expected):
            raise CheckFailed(f"{name}: you returned near / far: the ratio is far / near (> 1 when the "
                              "model is less sure away from its training views)")
        if not _close(got, expected, rtol=1e-6):
            raise CheckFailed(
                f"{name}: expected {expected:.4f}, got {got:.4f}. On this input {near.sum()} validation views "
                f"are within {NEAR_DEG:.0f} deg of their NEAREST training view and {far.sum()} are at least "
                f"{FAR_DEG:.0f} deg from every one (angles seen from the object's centre, in degrees); the "
                "ratio is the mean variance of the far views over that of the near ones")
    _passed(name, f"matches the fit command's variance_far_over_near (near <= {NEAR_DEG:.0f} deg, "
            f"far >= {FAR_DEG:.0f} deg) on 2 seeded view sets")


# --------------------------------------------------------------------------- 03: segmentation
TABLE_Z = 0.40


def _table_scene(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Points of a tilted table (70 %) and a box standing on it (30 %), world frame; and the true normal."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    tilt = Rotation.from_rotvec(np.radians(3.0 + 2.0 * rng.random()) * np.array([np.cos(seed), np.sin(seed), 0.0]))
    n_table, n_box = 1400, 600
    r = 0.25 * np.sqrt(rng.random(n_table))
    phi = rng.uniform(0, 2 * np.pi, n_table)
    table = np.stack([r * np.cos(phi), r * np.sin(phi), rng.normal(0.0, 0.0015, n_table)], 1)
    # a 6 x 16 x 21 cm box on the table: its top and two sides
    u = rng.random((n_box, 2))
    face = rng.integers(0, 3, n_box)
    box = np.where(face[:, None] == 0, np.stack([-0.03 + 0.06 * u[:, 0], -0.08 + 0.16 * u[:, 1],
                                                 np.full(n_box, 0.21)], 1),
                   np.where(face[:, None] == 1, np.stack([np.full(n_box, 0.03), -0.08 + 0.16 * u[:, 0],
                                                          0.21 * u[:, 1]], 1),
                            np.stack([-0.03 + 0.06 * u[:, 0], np.full(n_box, -0.08), 0.21 * u[:, 1]], 1)))
    pts = tilt.apply(np.vstack([table, box])) + np.array([0.0, 0.0, TABLE_Z])
    return pts[rng.permutation(len(pts))], tilt.apply([0.0, 0.0, 1.0])


def _ref_table_plane(points):
    """The kit's table plane (``segmentation.fit_table_plane``) as (normal, offset)."""
    from actnerf_lite.perception.segmentation import fit_table_plane

    pts = np.asarray(points, float)
    plane = fit_table_plane(pts, np.eye(4), TABLE_Z, np.ones(len(pts), bool))
    return plane.normal, plane.offset


def check_table_plane(answer: Callable) -> None:
    """``answer(points (N, 3)) -> (normal (3,), offset)``: the table plane ``n . p + d = 0``, n up."""
    name = "table_plane"
    centre = np.array([0.0, 0.0, TABLE_Z])
    for seed in (0, 1):
        pts, true_n = _table_scene(seed)
        n_ref, d_ref = _ref_table_plane(pts)
        out = _call(answer, name, pts.copy())
        if not isinstance(out, (tuple, list)) or len(out) != 2:
            raise CheckFailed(f"{name}: return (normal, offset), got {type(out).__name__}")
        n = _array(out[0], name, "the normal", (3,))
        d = _scalar(out[1], name, "the offset")
        if abs(np.linalg.norm(n) - 1.0) > 1e-3:
            raise CheckFailed(f"{name}: the normal has length {np.linalg.norm(n):.4f}: normalise it to 1")
        if n[2] < 0:
            raise CheckFailed(f"{name}: the normal points down (n_z = {n[2]:.3f}): turn it towards +z, the "
                              "table's upper side (and change the sign of the offset with it)")
        angle = float(np.degrees(np.arccos(np.clip(n @ n_ref, -1, 1))))
        lsq_n = np.linalg.svd(pts - pts.mean(0), full_matrices=False)[2][-1]
        lsq_n = lsq_n if lsq_n[2] > 0 else -lsq_n
        if angle > 0.5:
            if np.degrees(np.arccos(np.clip(n @ lsq_n, -1, 1))) < 0.5:
                raise CheckFailed(f"{name}: your plane is tilted {angle:.1f} deg from the kit's: it is a least-squares "
                                  "fit to ALL the points, and the box's points pull it over. Find the table "
                                  "first (RANSAC: the 3-point plane with the most points within the tolerance), "
                                  "then fit only its inliers")
            raise CheckFailed(f"{name}: your normal is {angle:.2f} deg from the kit's (true tilt of the table: "
                              f"{np.degrees(np.arccos(true_n[2])):.1f} deg); most points are on the table")
        h_ref, h = float(n_ref @ centre + d_ref), float(n @ centre + d)
        if abs(h - h_ref) > 0.001:
            if abs(d + d_ref) < 0.001:
                raise CheckFailed(f"{name}: the offset has the wrong sign: the plane is n . p + d = 0, so "
                                  "d = -n . p0 for a point p0 on the table")
            raise CheckFailed(f"{name}: your plane passes {100 * abs(h - h_ref):.1f} cm from the kit's at the "
                              f"table centre (offset {d:.4f}, the kit's {d_ref:.4f})")
        if angle > 0.2:
            raise CheckFailed(f"{name}: your normal is {angle:.2f} deg from the kit's: after RANSAC, refine the "
                              "plane by least squares on its inliers (the 3-point plane carries the noise of "
                              "its 3 points)")
    _passed(name, "the plane matches segmentation.fit_table_plane within 0.2 deg and 1 mm on 2 seeded "
            "tables with a box on them")


def _mask_pairs(seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    from scipy import ndimage

    rng = np.random.default_rng(seed)
    pairs = []
    for _ in range(3):
        a = ndimage.binary_opening(rng.random((24, 32)) < 0.55, iterations=1)
        b = a.copy()
        b[rng.random(b.shape) < 0.12] ^= True
        pairs.append((a, b))
    pairs.append((np.zeros((8, 8), bool), np.zeros((8, 8), bool)))
    pairs.append((np.ones((8, 8), bool), np.zeros((8, 8), bool)))
    return pairs


def _ref_mask_iou(a, b):
    from actnerf_lite.perception.segmentation import mask_iou

    return mask_iou(a, b)


def check_mask_iou(answer: Callable) -> None:
    """``answer(a (H, W) bool, b (H, W) bool) -> float``: intersection over union."""
    name = "mask_iou"
    for seed in (0, 1):
        for a, b in _mask_pairs(seed):
            expected = _ref_mask_iou(a, b)
            got = _scalar(_call(answer, name, a.copy(), b.copy()), name, "the IoU")
            if _close(got, expected, rtol=1e-9):
                continue
            inter, union = np.logical_and(a, b).sum(), np.logical_or(a, b).sum()
            if union == 0:
                raise CheckFailed(f"{name}: two empty masks agree perfectly, so the kit's IoU is 1.0 "
                                  f"(you returned {got}): handle the empty union first")
            for wrong, msg in ((2 * inter / (a.sum() + b.sum()), "that is the Dice coefficient 2|A n B| / "
                                "(|A| + |B|): the IoU divides |A n B| by |A u B|"),
                               (inter / max(a.sum(), 1), "you divided by |A| (that is a precision or recall): "
                                "the IoU divides by the union |A u B|"),
                               (inter / max(b.sum(), 1), "you divided by |B| (that is a precision or recall): "
                                "the IoU divides by the union |A u B|"),
                               (float(np.mean(a == b)), "that is the share of pixels on which the masks agree "
                                "(pixel accuracy): the IoU ignores pixels outside both masks")):
                if _close(got, wrong, rtol=1e-9):
                    raise CheckFailed(f"{name}: {msg}")
            raise CheckFailed(f"{name}: expected {expected:.4f}, got {got:.4f} (|A n B| = {inter}, |A u B| = {union})")
    _passed(name, "matches segmentation.mask_iou on 10 seeded mask pairs, empty ones included")


# ---------------------------------------------------------------------- 04: next-best view
def _random_pose(rng: np.random.Generator) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    T = np.eye(4)
    T[:3, :3] = Rotation.random(random_state=int(rng.integers(1 << 31))).as_matrix()
    T[:3, 3] = rng.uniform(-0.5, 0.5, 3)
    return T


def _ref_move_cost(T_from, T_to):
    from actnerf_lite.active.planning import move_cost

    return move_cost(T_from, T_to)


def check_move_cost(answer: Callable) -> None:
    """``answer(T_from (4, 4), T_to (4, 4)) -> float``: Gamma_move of eq. (8)."""
    from actnerf_lite.active.planning import ALPHA_1, ALPHA_2
    from actnerf_lite.geometry import quat_wxyz_from_matrix

    name = "move_cost"
    rng = np.random.default_rng(0)
    for _ in range(8):
        A, B = _random_pose(rng), _random_pose(rng)
        expected = _ref_move_cost(A, B)
        got = _scalar(_call(answer, name, A.copy(), B.copy()), name, "the cost")
        dot = float(quat_wxyz_from_matrix(A[:3, :3]) @ quat_wxyz_from_matrix(B[:3, :3]))
        dist = float(np.linalg.norm(A[:3, 3] - B[:3, 3]))
        rot = float(np.linalg.norm(np.degrees(np.arccos(np.clip((np.trace(A[:3, :3].T @ B[:3, :3]) - 1) / 2, -1, 1)))))
        _mismatch(name, "the cost", np.float64(got), np.float64(expected), [
            (ALPHA_1 * (1 - abs(dot)) + ALPHA_2 * dist, "the rotation term must be 1 - <q1, q2>^2 "
             "(squared), not 1 - |<q1, q2>|: 0 for the same rotation, 1 for rotations 180 deg apart"),
            (ALPHA_1 * (1 - dot) + ALPHA_2 * dist, "the rotation term must be 1 - <q1, q2>^2: q and -q "
             "are the same rotation, and only the square is blind to the sign"),
            (ALPHA_2 * (1 - dot ** 2) + ALPHA_1 * dist, "alpha_1 and alpha_2 are swapped: alpha_1 = "
             f"{ALPHA_1} weighs the rotation, alpha_2 = {ALPHA_2} the distance (metres)"),
            (ALPHA_1 * (1 - dot ** 2) + ALPHA_2 * dist ** 2, "the translation term is the distance "
             "||r1 - r2||, not its square"),
            (ALPHA_1 * np.radians(rot) + ALPHA_2 * dist, "the rotation term is the quaternion distance "
             "1 - <q1, q2>^2, not the rotation angle"),
            (ALPHA_1 * (1 - dot ** 2), "the translation term alpha_2 ||r1 - r2|| is missing"),
            (ALPHA_2 * dist, "the rotation term alpha_1 (1 - <q1, q2>^2) is missing"),
        ], rtol=1e-6)
    _passed(name, "matches planning.move_cost on 8 seeded pose pairs")


def _diverse_inputs(seed: int):
    from actnerf_lite.geometry import uniform_sphere

    rng = np.random.default_rng(seed)
    d = uniform_sphere(60, rng) * rng.uniform(0.3, 0.5, (60, 1))
    return d, rng.normal(size=60)


def _ref_diverse_top_k(directions, losses, k, min_sep_deg):
    from actnerf_lite.active.planning import diverse_top_k

    return diverse_top_k(np.asarray(directions), np.argsort(losses), k, min_sep_deg)


def check_diverse_top_k(answer: Callable) -> None:
    """``answer(directions (N, 3), losses (N,), k, min_sep_deg) -> indices``, lowest loss first."""
    from actnerf_lite.geometry import angle_between_deg

    name = "diverse_top_k"
    for seed, k, sep in ((0, 5, 40.0), (1, 8, 40.0), (2, 4, 25.0)):
        d, L = _diverse_inputs(seed)
        expected = np.asarray(_ref_diverse_top_k(d, L, k, sep))
        out = _call(answer, name, d.copy(), L.copy(), k, sep)
        got = _np(out).reshape(-1)
        if np.asarray(out).dtype == bool or (len(got) == len(L) and set(np.unique(got)) <= {0.0, 1.0}):
            raise CheckFailed(f"{name}: return the kept candidates' indices (best first), not a mask")
        got = got.astype(int)
        if len(got) > k:
            raise CheckFailed(f"{name}: you kept {len(got)} candidates: stop at k = {k}")
        if _close(np.sort(got), np.sort(expected)) and not _close(got, expected):
            raise CheckFailed(f"{name}: the right candidates in the wrong order: list them best (lowest loss) first")
        if _close(got, expected):
            continue
        if _close(got, np.asarray(_ref_diverse_top_k(d, -L, k, sep))):
            raise CheckFailed(f"{name}: you walked the candidates from the HIGHEST loss: L = lambda Gamma - U "
                              "is minimised, so start from the lowest")
        if _close(got, np.asarray(_ref_diverse_top_k(d, L, k, np.degrees(sep)))) or \
                _close(got, np.asarray(_ref_diverse_top_k(d, L, k, np.radians(sep)))):
            raise CheckFailed(f"{name}: degrees and radians are mixed up: the separation is {sep} degrees")
        ang = angle_between_deg(d[got][:, None], d[got][None])
        np.fill_diagonal(ang, 180.0)
        if len(got) > 1 and ang.min() < sep:
            i, j = np.unravel_index(int(np.argmin(ang)), ang.shape)
            raise CheckFailed(f"{name}: candidates {got[i]} and {got[j]} are only {ang.min():.1f} deg apart "
                              f"(seen from the object): each kept one must be >= {sep} deg from EVERY kept one")
        raise CheckFailed(f"{name}: expected {expected.tolist()}, got {got.tolist()} (k = {k}, {sep} deg): walk "
                          "the candidates by increasing loss and keep one when it is far enough from all kept")
    _passed(name, "matches planning.diverse_top_k on 3 seeded sets of 60 candidates")


def _lambda_inputs(seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    U = rng.uniform(0.5, 3.0, 12)
    G = rng.uniform(0.02, 0.4, 12)
    if seed == 2:  # the most uncertain candidate is also the cheapest: it is never left
        G[np.argmax(U)] = 0.01
    return U, G


def _choice(U: np.ndarray, G: np.ndarray, lam: float) -> int:
    """The planner's choice among candidates: the lowest ``L = lambda Gamma - U``."""
    return int(np.argmin(lam * G - U))


def _ref_switch_lambda(U, Gamma):
    """The smallest lambda at which the choice leaves the most uncertain candidate, found by
    bisection on the planner's rule (inf when it never does)."""
    U, G = np.asarray(U, float), np.asarray(Gamma, float)
    first, hi = _choice(U, G, 0.0), 1.0
    while _choice(U, G, hi) == first:
        hi *= 2.0
        if hi > 1e9:
            return float("inf")
    lo = 0.0
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _choice(U, G, mid) == first else (lo, mid)
    return hi


def check_switch_lambda(answer: Callable) -> None:
    """``answer(U (N,), Gamma (N,)) -> float``: the smallest lambda at which ``argmin lambda Gamma - U``
    is no longer the most uncertain candidate (``inf`` if never)."""
    name = "switch_lambda"
    for seed in (0, 1, 2):
        U, G = _lambda_inputs(seed)
        expected = _ref_switch_lambda(U, G)
        got = _scalar(_call(answer, name, U.copy(), G.copy()), name, "lambda")
        i = int(np.argmax(U))
        if np.isinf(expected):
            if not np.isinf(got):
                raise CheckFailed(f"{name}: here the most uncertain candidate ({i}) is also the cheapest to reach "
                                  f"(Gamma {G[i]:.3f}): no lambda makes another one win, return float('inf')")
            continue
        if _close(got, expected, rtol=1e-6):
            continue
        cheaper = G < G[i]
        ratios = (U[i] - U[cheaper]) / (G[i] - G[cheaper])
        if float(got).is_integer() and 0 <= got < len(U):
            raise CheckFailed(f"{name}: return the value of lambda, not a candidate's index")
        if got < 0:
            raise CheckFailed(f"{name}: lambda cannot be negative: only candidates CHEAPER than the most "
                              "uncertain one can overtake it as lambda grows")
        if _close(got, ratios.max(), rtol=1e-6):
            raise CheckFailed(f"{name}: you took the largest crossing lambda: the choice changes at the FIRST "
                              "(smallest) lambda where a cheaper candidate's L drops below the current one's")
        raise CheckFailed(f"{name}: expected lambda = {expected:.4f}, got {got:.4f}. At lambda = 0 the choice is "
                          f"candidate {i} (U = {U[i]:.2f}, Gamma = {G[i]:.3f}); candidate j overtakes it when "
                          "lambda Gamma_j - U_j < lambda Gamma_i - U_i")
    _passed(name, "matches a bisection on argmin(lambda Gamma - U) on 3 seeded candidate sets")


# ---------------------------------------------------------------------------- 05: grasping
class _PatchModel:
    """A stand-in for an ensemble that 'renders' given member depths and opacities for the two
    finger patches of one grasp (what ``grasping.measure_patches`` reads)."""

    half_size, device = 0.1, "cpu"

    def __init__(self, depth: np.ndarray, opacity: np.ndarray) -> None:
        self.depth, self.opacity = depth, opacity

    def render_rays(self, origins, dirs, with_weights=False):
        import torch

        from actnerf_lite.nerf.rendering import RayOutputs

        M, R = self.depth.shape
        depth = torch.as_tensor(self.depth, dtype=torch.float64)
        opacity = torch.as_tensor(self.opacity, dtype=torch.float64)
        return RayOutputs(rgb=torch.zeros(M, R, 3, dtype=torch.float64), depth=depth, opacity=opacity,
                          weights=opacity[..., None], t=depth.mean(0)[:, None])


def _patch_inputs(seed: int) -> tuple[np.ndarray, np.ndarray, float]:
    rng = np.random.default_rng(seed)
    M, R = 5, 98  # two 7 x 7 finger patches
    depth = 0.2 + rng.normal(0.0, 0.004, (1, R)) + rng.normal(0.0, 0.003, (M, R)) * rng.random((1, R))
    opacity = np.clip(rng.normal(0.8, 0.25, (1, R)) + rng.normal(0.0, 0.1, (M, R)), 0.0, 1.0)
    opacity[:, :10] = rng.uniform(0.0, 0.3, (M, 10))  # rays beside the object
    if seed == 2:
        depth[:] = depth[0]  # every member agrees: U_d is 0 and the floor keeps G_s finite
    if seed == 3:
        opacity[:] = 0.1  # nothing is hit: no evidence of a surface
    return depth, opacity, float(rng.uniform(0.05, 0.5))


def _ref_grasp_quality(depth, opacity, theta):
    """U_d as ``grasping.measure_patches`` measures it, G_s from ``grasping.grasp_score``."""
    from actnerf_lite.perception.grasping import GraspCandidate, grasp_score, measure_patches

    cand = GraspCandidate(np.zeros(3), np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]), float("nan"),
                          np.zeros((2, 3)))
    measure_patches(_PatchModel(np.asarray(depth, float), np.asarray(opacity, float)), [cand])
    return cand.u_d, float(grasp_score(theta, cand.u_d))


def check_grasp_quality(answer: Callable) -> None:
    """``answer(depth (M, R), opacity (M, R), theta) -> (U_d, G_s)`` of eq. (9)."""
    from actnerf_lite.perception.grasping import _U_D_FLOOR_M

    name = "grasp_quality"
    for seed in (0, 1, 2, 3):
        depth, opacity, theta = _patch_inputs(seed)
        u_ref, g_ref = _ref_grasp_quality(depth, opacity, theta)
        out = _call(answer, name, depth.copy(), opacity.copy(), theta)
        if not isinstance(out, (tuple, list)) or len(out) != 2:
            raise CheckFailed(f"{name}: return (U_d, G_s), got {type(out).__name__}")
        u = _scalar(out[0], name, "U_d")
        g = _scalar(out[1], name, "G_s")
        hit = opacity.mean(0) > 0.5
        var = depth.var(0)
        if np.isinf(u_ref):
            if not (np.isinf(u) and g == 0.0):
                raise CheckFailed(f"{name}: no ray of this patch hits the model (mean opacity <= 0.5 everywhere): "
                                  f"there is no evidence of a surface, so U_d = inf and G_s = 0 (got {u}, {g})")
            continue
        if not _close(u, u_ref, rtol=1e-6, atol=1e-12):
            for wrong, msg in (
                    (np.sqrt(var.mean()), "you averaged the depth variance over ALL rays: rays that miss the model "
                     "in every member agree trivially; U_d uses only the rays whose mean opacity is above 0.5"),
                    (np.sqrt(var[(opacity > 0.5).all(0)].mean()), "the hit test uses the members' MEAN opacity "
                     "per ray (> 0.5), not every member's"),
                    (np.sqrt(depth.var(0, ddof=1)[hit].mean()), "you used the unbiased variance (divide by M - 1): "
                     "the kit divides by M"),
                    (np.sqrt(var[hit]).mean(), "U_d is the square root of the mean variance, not the mean of the "
                     "per-ray standard deviations"),
                    (var[hit].mean(), "U_d is a depth spread in metres: take the square root of the mean variance")):
                if _close(u, wrong, rtol=1e-6, atol=1e-12):
                    raise CheckFailed(f"{name}: {msg}")
            raise CheckFailed(f"{name}: expected U_d = {u_ref * 1000:.4f} mm, got {u * 1000:.4f} mm")
        if not _close(g, g_ref, rtol=1e-6):
            if u_ref < _U_D_FLOOR_M:
                raise CheckFailed(f"{name}: here every member agrees (U_d = {u_ref:.2g} m): floor U_d at "
                                  f"{_U_D_FLOOR_M * 1000:.1f} mm in G_s so that the score stays finite")
            if _close(g, u_ref / (1 - theta), rtol=1e-6):
                raise CheckFailed(f"{name}: G_s is upside down: (1 - theta) / U_d")
            if _close(g, (1 - np.radians(theta)) / u_ref, rtol=1e-6) or _close(g, (1 - np.degrees(theta)) / u_ref,
                                                                               rtol=1e-6):
                raise CheckFailed(f"{name}: theta is already in radians")
            raise CheckFailed(f"{name}: expected G_s = (1 - theta) / U_d = {g_ref:.2f}, got {g:.2f}")
    _passed(name, "U_d matches grasping.measure_patches and G_s grasping.grasp_score on 4 seeded patches")


PRUNE_RULES = ("height", "opacity", "angle", "width", "kept")


def _prune_cases(seed: int) -> list[dict[str, float]]:
    rng = np.random.default_rng(seed)
    height = float(rng.uniform(0.06, 0.22))
    cases = []
    for _ in range(60):
        cases.append(dict(height_offset=float(rng.choice([-1, 1]) * rng.choice([0.3, 0.8, 1.3]) * 0.1 * height),
                          opacity=float(rng.choice([0.2, 0.35, 0.45, 0.9])),
                          theta=float(rng.choice([0.1, 0.5, 0.65, 0.75, 1.2])),
                          width=float(rng.choice([0.005, 0.03, 0.06, 0.072, 0.078, 0.09])),
                          height=height))
    return cases


def _ref_prune_reason(theta, opacity, width, height_offset, height):
    """The first pruning rule ``grasping.prune`` applies, or "kept"."""
    from actnerf_lite.perception.grasping import GraspCandidate, prune

    cand = GraspCandidate(np.zeros(3), np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]), width,
                          np.zeros((2, 3)), theta=theta, opacity=opacity, height_offset=height_offset)
    _, pruned = prune([cand], height)
    return pruned[0][1].split(":")[0] if pruned else "kept"


def check_prune_reason(answer: Callable) -> None:
    """``answer(theta, opacity, width, height_offset, height) -> str``: "height", "opacity",
    "angle", "width" (the first rule that fails) or "kept"."""
    from actnerf_lite.perception.grasping import HEIGHT_TOL_FRAC, MAX_THETA_RAD, MAX_WIDTH_M, MIN_OPACITY, MIN_WIDTH_M

    name = "prune_reason"
    for seed in (0, 1):
        for c in _prune_cases(seed):
            expected = _ref_prune_reason(c["theta"], c["opacity"], c["width"], c["height_offset"], c["height"])
            got = _call(answer, name, c["theta"], c["opacity"], c["width"], c["height_offset"], c["height"])
            if got == expected:
                continue
            what = (f"theta {c['theta']:.2f} rad, O {c['opacity']:.2f}, width {c['width'] * 100:.1f} cm, "
                    f"{c['height_offset'] * 100:+.1f} cm from the reference height of an object "
                    f"{c['height'] * 100:.1f} cm tall")
            if got not in PRUNE_RULES:
                raise CheckFailed(f"{name}: return one of {PRUNE_RULES}, got {got!r}")
            fails = {"height": abs(c["height_offset"]) > HEIGHT_TOL_FRAC * c["height"],
                     "opacity": c["opacity"] < MIN_OPACITY, "angle": c["theta"] > MAX_THETA_RAD,
                     "width": not MIN_WIDTH_M < c["width"] < MAX_WIDTH_M}
            if got != "kept" and fails.get(got) and expected != "kept":
                raise CheckFailed(f"{name}: for {what} both '{expected}' and '{got}' fail; report the FIRST failing "
                                  "rule in the order height, opacity, angle, width")
            if expected == "width" and c["width"] >= MAX_WIDTH_M:
                raise CheckFailed(f"{name}: for {what}: the jaws open 8 cm, but the flip planner refuses grasps "
                                  f"within 5 mm of that, so the width must be < {MAX_WIDTH_M * 100:.1f} cm")
            if expected == "width":
                raise CheckFailed(f"{name}: for {what}: contacts closer than {MIN_WIDTH_M * 100:.0f} cm mean the "
                                  "two patches did not find two faces (no object between the jaws): prune as 'width'")
            if expected == "height" or got == "height":
                raise CheckFailed(f"{name}: for {what}: expected '{expected}', got '{got}'; the height rule allows "
                                  f"{HEIGHT_TOL_FRAC} x the object's height either side of the reference height")
            raise CheckFailed(f"{name}: for {what}: expected '{expected}', got '{got}' (limits: O >= {MIN_OPACITY}, "
                              f"theta <= {MAX_THETA_RAD} rad)")
    _passed(name, "the same rule as grasping.prune on 120 seeded candidates")


# ----------------------------------------------------------------------- 06: pose recovery
def _x_inputs(seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.normal(0.0, 1.5, 6), _random_pose(rng)


def _ref_pose_from_x(x, T_nominal):
    from actnerf_lite.perception.pose_recovery import pose_from_x

    return pose_from_x(x, T_nominal)


def check_pose_from_x(answer: Callable) -> None:
    """``answer(x (6,), T_nominal (4, 4)) -> T_world_obj (4, 4)``: the search parametrisation."""
    from scipy.spatial.transform import Rotation

    from actnerf_lite.perception.pose_recovery import R_SCALE_RAD, T_SCALE_M

    name = "pose_from_x"
    for seed in range(4):
        x, Tn = _x_inputs(seed)
        expected = _ref_pose_from_x(x, Tn)
        got = _array(_call(answer, name, x.copy(), Tn.copy()), name, "the pose", (4, 4))
        if _close(got, expected, rtol=1e-6, atol=1e-9):
            continue
        R = Rotation.from_rotvec(x[3:] * R_SCALE_RAD).as_matrix()
        if not _close(got[3], [0, 0, 0, 1]):
            raise CheckFailed(f"{name}: the last row of a pose is [0, 0, 0, 1], got {got[3].tolist()}")
        if not _close(got[:3, :3], expected[:3, :3], atol=1e-6):
            for wrong, msg in ((Tn[:3, :3] @ R, "you rotated about the object's own axes (R_nom exp(r)): the search "
                                "rotates about WORLD axes through the object's centre, exp(r) R_nom"),
                               (Rotation.from_rotvec(x[3:]).as_matrix() @ Tn[:3, :3], "x[3:] is in units of 5 deg: "
                                f"multiply by R_SCALE_RAD = {R_SCALE_RAD:.4f} rad"),
                               (Rotation.from_rotvec(np.radians(x[3:])).as_matrix() @ Tn[:3, :3],
                                "x[3:] counts units of 5 deg, not degrees"),
                               (Rotation.from_euler("xyz", x[3:] * R_SCALE_RAD).as_matrix() @ Tn[:3, :3],
                                "x[3:] is a rotation VECTOR (axis times angle: from_rotvec), not Euler angles")):
                if _close(got[:3, :3], wrong, atol=1e-6):
                    raise CheckFailed(f"{name}: {msg}")
            err = np.degrees(np.linalg.norm(Rotation.from_matrix(got[:3, :3] @ expected[:3, :3].T).as_rotvec()))
            raise CheckFailed(f"{name}: the rotation is {err:.2f} deg from the kit's")
        t, tn = got[:3, 3], Tn[:3, 3]
        for wrong, msg in ((tn + x[:3], f"x[:3] is in cm: multiply by T_SCALE_M = {T_SCALE_M} m"),
                           (tn + Tn[:3, :3] @ x[:3] * T_SCALE_M, "the translation is along WORLD axes: do not "
                            "rotate it by the nominal rotation"),
                           (tn + R @ x[:3] * T_SCALE_M, "the translation is along world axes: do not rotate it"),
                           (x[:3] * T_SCALE_M, "the translation is added to the nominal position t_nom")):
            if _close(t, wrong, atol=1e-9):
                raise CheckFailed(f"{name}: {msg}")
        raise CheckFailed(f"{name}: the position is {np.linalg.norm(t - expected[:3, 3]) * 1000:.2f} mm from the kit's")
    _passed(name, "matches pose_recovery.pose_from_x on 4 seeded vectors and nominal poses")


def _loss_inputs(seed: int):
    rng = np.random.default_rng(seed)
    sizes = [int(s) for s in rng.integers(30, 200, 4)]
    renders = [rng.random((p, 3)) for p in sizes]
    targets = [np.clip(r + rng.normal(0, 0.1 * (k + 1), r.shape), 0, 1) for k, r in enumerate(renders)]
    return renders, targets


def _ref_multi_image_loss(renders, targets):
    """``pose_recovery.PoseLoss``'s SSD over several images (its per-image means, summed)."""
    import torch

    from actnerf_lite.perception.pose_recovery import PoseLoss, _Image

    class _Model:
        device = "cpu"

    images = [_Image(np.eye(4), torch.arange(len(t)), torch.as_tensor(np.asarray(t), dtype=torch.float64),
                     (0, 0, 0, 0)) for t in targets]
    loss = PoseLoss(_Model(), images, None, np.eye(4), "ssd")
    return float(loss._discrepancy(torch.cat([torch.as_tensor(np.asarray(r), dtype=torch.float64)
                                              for r in renders])))


def check_multi_image_loss(answer: Callable) -> None:
    """``answer(renders, targets) -> float``: lists of K (P_k, 3) colour arrays; the multi-image SSD."""
    name = "multi_image_loss"
    for seed in (0, 1):
        renders, targets = _loss_inputs(seed)
        expected = _ref_multi_image_loss(renders, targets)
        got = _scalar(_call(answer, name, [r.copy() for r in renders], [t.copy() for t in targets]), name, "the loss")
        K = len(renders)
        sq = [((r - t) ** 2) for r, t in zip(renders, targets)]
        _mismatch(name, "the loss", np.float64(got), np.float64(expected), [
            (np.concatenate(sq).mean(), "you took one mean over all pixels of all images: that weighs "
             "each image by its crop size. Take each image's mean, then sum over the images"),
            (expected / K, f"you averaged over the {K} images: the loss SUMS the per-image means"),
            (sum(s.sum() for s in sq), "you summed the squared differences: take each image's MEAN (per "
             "pixel and channel), so that the scale does not depend on the crop size"),
            (sum(s.sum(-1).mean() for s in sq), "you summed over the colour channels: the per-pixel term "
             "is the mean over the three channels"),
            (sum(np.abs(r - t).mean() for r, t in zip(renders, targets)), "that is the L1 loss: the SSD "
             "squares the differences"),
        ], rtol=1e-6)
    _passed(name, "matches pose_recovery.PoseLoss (SSD) on 2 seeded sets of 4 images")


# ------------------------------------------------------------------------------ 07: workcell
def _eyes(seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(6):
        target = rng.uniform(-0.2, 0.2, 3) + np.array([0.0, 0.0, 0.5])
        el, az, r = np.radians(rng.uniform(-70, 70)), rng.uniform(0, 2 * np.pi), rng.uniform(0.2, 0.6)
        out.append((target + r * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)]), target))
    return out


def _ref_look_at(eye, target):
    from actnerf_lite.geometry import look_at

    return look_at(eye, target)


def check_look_at(answer: Callable) -> None:
    """``answer(eye (3,), target (3,)) -> T_world_cam (4, 4)``: looks along -z, +y up, x horizontal."""
    name = "look_at"
    for seed in (0, 1):
        for eye, target in _eyes(seed):
            expected = _ref_look_at(eye, target)
            got = _array(_call(answer, name, eye.copy(), target.copy()), name, "the pose", (4, 4))
            if _close(got, expected, rtol=1e-6, atol=1e-8):
                continue
            R = got[:3, :3]
            if not _close(got[:3, 3], eye, atol=1e-9):
                raise CheckFailed(f"{name}: the translation column must be the eye position {eye.round(3).tolist()}")
            if not _close(R.T @ R, np.eye(3), atol=1e-6):
                raise CheckFailed(f"{name}: the rotation's columns are not orthonormal: normalise each axis")
            fwd = (target - eye) / np.linalg.norm(target - eye)
            if _close(R[:, 2], fwd, atol=1e-6):
                raise CheckFailed(f"{name}: your camera's +z points at the target: the camera looks along its "
                                  "-z (MuJoCo / OpenGL), so the third column is -forward")
            if not _close(R[:, 2], -fwd, atol=1e-6):
                raise CheckFailed(f"{name}: the camera does not look at the target: the third column must be "
                                  "-(target - eye) / ||target - eye||")
            if np.linalg.det(R) < 0:
                raise CheckFailed(f"{name}: your frame is left-handed (det = -1): x = forward x up, y = x x forward")
            if abs(R[2, 0]) > 1e-6:
                raise CheckFailed(f"{name}: the image is rolled: its x axis (first column) must be horizontal, "
                                  f"x = forward x world-up (yours has x_z = {R[2, 0]:.3f})")
            raise CheckFailed(f"{name}: the image is upside down: +y (second column) must point up (y_z > 0)")
    _passed(name, "matches geometry.look_at on 12 seeded eye/target pairs")


def _ref_min_jerk(q0, q1, s):
    from actnerf_lite.robot.arms import min_jerk

    return min_jerk(q0, q1, s)


def check_min_jerk(answer: Callable) -> None:
    """``answer(q0 (n,), q1 (n,), s (K,)) -> (K, n)``: min-jerk interpolation at phases s (clipped to [0, 1])."""
    name = "min_jerk"
    rng = np.random.default_rng(0)
    q0, q1 = rng.uniform(-2, 2, 7), rng.uniform(-2, 2, 7)
    s = np.concatenate([[-0.2], np.linspace(0.0, 1.0, 21), [1.3]])
    expected = _ref_min_jerk(q0, q1, s)
    out = _call(answer, name, q0.copy(), q1.copy(), s.copy())
    if _np(out).shape == expected.shape[::-1]:
        raise CheckFailed(f"{name}: the result is transposed: one row per phase, shape {expected.shape}")
    got = _array(out, name, "the trajectory", expected.shape)
    inner = slice(1, -1)
    u = np.clip(s, 0, 1)[:, None]
    _mismatch(name, "a configuration", got[inner], expected[inner], [
        ((q0 + (q1 - q0) * (3 * u ** 2 - 2 * u ** 3))[inner], "that is the cubic 3s^2 - 2s^3: its speed "
         "is 0 at both ends but its acceleration jumps there; min-jerk is the quintic 10s^3 - 15s^4 + 6s^5 (zero speed "
         "AND acceleration at both ends)"),
        ((q0 + (q1 - q0) * u)[inner], "that is a straight line in time (constant speed, so a jump in speed "
         "at the start and the end): use the quintic 10s^3 - 15s^4 + 6s^5"),
        ((q1 + (q0 - q1) * (10 * u ** 3 - 15 * u ** 4 + 6 * u ** 5))[inner], "you go from q1 to q0: s = 0 is "
         "the start q0"),
    ], rtol=1e-6, atol=1e-9)
    if not _close(got[[0, -1]], expected[[0, -1]], rtol=1e-6, atol=1e-9):
        raise CheckFailed(f"{name}: phases outside [0, 1] must be clipped: before the start the arm rests at q0, "
                          "after the end at q1")
    _passed(name, "matches sim.arms.min_jerk on a 7-joint move at 23 phases, outside [0, 1] included")


# --------------------------------------------------------------------------- 08: the full loop
#: The view game of :func:`check_choose_view`: seeds, initial views, picks, candidates per pick,
#: and how much (degrees of mean gap) a rule must beat random by.
VIEW_GAME_SEEDS, VIEW_GAME_INITIAL, VIEW_GAME_PICKS, VIEW_GAME_CANDIDATES = 16, 5, 5, 500
VIEW_GAME_MARGIN_DEG = 2.0


def _ref_choose_view(seen_dirs, candidate_dirs, rng):
    """The kit's furthest-view rule (``policies.FurthestPolicy``): the candidate with the largest
    mean angle to the views already seen."""
    from actnerf_lite.active.policies import furthest_order

    return int(furthest_order(candidate_dirs, seen_dirs)[0])


def _random_view(seen_dirs, candidate_dirs, rng) -> int:
    """``policies.RandomPolicy``'s rule: the first of the randomly sampled candidates."""
    return 0


def _view_game(rule: Callable, name: str, seed: int) -> tuple[float, list[tuple[np.ndarray, np.ndarray, int]]]:
    """One seeded game: the loop's initial upper-hemisphere views, then VIEW_GAME_PICKS picks, each
    among fresh shell samples drawn as the baselines draw them (the same for every rule). Returns the
    mean angle (deg) from the directions of a sphere to their nearest seen view, and each pick's
    (seen, candidates, index)."""
    from actnerf_lite.active.loop import initial_poses
    from actnerf_lite.configs import PlannerConfig
    from actnerf_lite.geometry import angle_between_deg, fibonacci_sphere, sample_shell

    def unit(v: np.ndarray) -> np.ndarray:
        return v / np.linalg.norm(v, axis=1, keepdims=True)

    rng, rule_rng = np.random.default_rng(seed), np.random.default_rng(10_000 + seed)
    seen = unit(initial_poses(np.zeros(3), 1.0, VIEW_GAME_INITIAL, rng)[:VIEW_GAME_INITIAL, :3, 3])
    picks = []
    for _ in range(VIEW_GAME_PICKS):
        cand = unit(sample_shell(VIEW_GAME_CANDIDATES, *PlannerConfig.shell, rng))
        out = _call(rule, name, seen.copy(), cand.copy(), rule_rng)
        if isinstance(out, (bool, np.bool_)) or not isinstance(out, (int, np.integer)) and \
                not (isinstance(out, np.ndarray) and out.shape == () and np.issubdtype(out.dtype, np.integer)):
            raise CheckFailed(f"{name}: return the index (an int) of the chosen row of candidate_dirs, "
                              f"got {type(out).__name__} {out!r}"[:300])
        i = int(out)
        if not 0 <= i < len(cand):
            raise CheckFailed(f"{name}: index {i} is outside candidate_dirs (0..{len(cand) - 1})")
        picks.append((seen, cand, i))
        seen = np.vstack([seen, cand[i]])
    val = fibonacci_sphere(400)
    return float(angle_between_deg(val[:, None], seen[None]).min(1).mean()), picks


def check_choose_view(answer: Callable) -> None:
    """``answer(seen_dirs (N, 3), candidate_dirs (M, 3), rng) -> int``: a view-selection rule that
    leaves smaller gaps than random in a seeded coverage game (mean angle from the sphere's
    directions to their nearest seen view)."""
    from actnerf_lite.geometry import angle_between_deg

    name = "choose_view"
    yours, picks = zip(*(_view_game(answer, name, s) for s in range(VIEW_GAME_SEEDS)))
    rand = [_view_game(_random_view, name, s)[0] for s in range(VIEW_GAME_SEEDS)]
    kit = [_view_game(_ref_choose_view, name, s)[0] for s in range(VIEW_GAME_SEEDS)]
    gain, kit_gain = float(np.mean(rand) - np.mean(yours)), float(np.mean(rand) - np.mean(kit))
    summary = (f"mean gap over {VIEW_GAME_SEEDS} seeded games: yours {np.mean(yours):.1f} deg, random "
               f"{np.mean(rand):.1f} deg, the kit's furthest rule {np.mean(kit):.1f} deg")
    if gain >= VIEW_GAME_MARGIN_DEG:
        _passed(name, f"beats random by {gain:.1f} deg, the kit's furthest rule by {kit_gain:.1f} deg; {summary}")
        return
    flat = [p for game in picks for p in game]
    for reduce, what in ((np.mean, "smallest mean angle to the seen views"),
                         (np.min, "smallest angle to its nearest seen view")):
        nearest = [int(np.argmin(reduce(angle_between_deg(c[:, None], s[None]), axis=1))) for s, c, _ in flat]
        if np.mean([i == j for (_, _, i), j in zip(flat, nearest)]) >= 0.8:
            raise CheckFailed(f"{name}: you picked the NEAREST view (the {what}): a view next to the ones you "
                              "have teaches little. Pick the candidate FURTHEST from the views already seen "
                              f"({summary})")
    if gain <= 0:
        raise CheckFailed(f"{name}: your rule is no better than random (its gain: {gain:+.1f} deg; {summary}). "
                          "The candidates come in random order, so index 0 or a random index IS the random rule: "
                          "look at the angles between the candidates and the views already seen")
    raise CheckFailed(f"{name}: your rule beats random by only {gain:.1f} deg (it must by {VIEW_GAME_MARGIN_DEG:.0f} "
                      f"deg, a random rule's luck is about 1 deg here; {summary})")


def _ref_steps_within_budget(move_costs, flips, alpha_3, budget):
    """The loop's budget rule (``planning.within_budget``) over a plan of actions."""
    from actnerf_lite.active.planning import within_budget

    spent = 0.0
    for n, (move, flip) in enumerate(zip(move_costs, flips)):
        gamma = float(move) + (float(alpha_3) if flip else 0.0)
        if not within_budget(spent, gamma, budget):
            return n, spent
        spent += gamma
    return len(move_costs), spent


def _budget_variants(move_costs, flips, alpha_3, budget) -> list[tuple[tuple[int, float], str]]:
    """The likely mistakes' results, each with its message."""
    def run(cost, fits, skip=False):
        spent, n = 0.0, 0
        for move, flip in zip(move_costs, flips):
            gamma = cost(float(move), bool(flip))
            if not fits(spent, gamma):
                if skip:
                    continue
                return n, spent
            spent, n = spent + gamma, n + 1
        return n, spent

    kit = lambda m, f: m + (alpha_3 if f else 0.0)  # noqa: E731
    fits = lambda s, g: s + g <= budget + 1e-12  # noqa: E731
    return [
        (run(kit, lambda s, g: s <= budget + 1e-12), "you took the action that crosses the budget: the loop "
         "stops BEFORE the action whose Gamma would take the cumulative cost past the budget (check spent + "
         "planned <= budget first, then act)"),
        (run(lambda m, f: m, fits), "a Flip costs alpha_3 on top of its move: its Gamma is the move's "
         "cost (eq. 8) + alpha_3"),
        (run(lambda m, f: alpha_3 if f else m, fits), "a Flip costs alpha_3 PLUS its move: after the flip "
         "the camera still moves to the chosen view, and the loop pays both"),
        (run(kit, lambda s, g: s + g < budget), "an action that lands exactly on the budget is taken: "
         "spent + planned <= budget (not <)"),
        (run(kit, fits, skip=True), "the loop stops at the first action that does not fit: it does not skip "
         "it and take cheaper later ones"),
    ]


def _budget_cases() -> list[tuple[np.ndarray, np.ndarray, float, float]]:
    """Seeded plans (move costs, flips, alpha_3, budget): the paper's budgets of 3 with a flip and
    2 without, one that ends exactly on the budget, one that skipping would extend, one too small
    for the first action."""
    cases = []
    for seed, budget in ((0, 3.0), (1, 3.0), (2, 2.0)):
        rng = np.random.default_rng(seed)
        moves = rng.uniform(0.05, 0.35, 20)
        flips = np.zeros(20, bool)
        if budget == 3.0:
            flips[rng.integers(2, 8)] = True
        cases.append((moves, flips, 1.0, budget))
    cases.append((np.array([0.25, 0.5, 0.25, 1.0, 0.5]), np.array([False, False, True, False, False]), 1.0, 2.0))
    cases.append((np.array([0.5, 0.5, 0.9, 0.125, 0.125]), np.zeros(5, bool), 1.0, 1.25))
    cases.append((np.array([0.5, 0.1]), np.array([True, False]), 1.0, 1.0))
    return cases


def check_steps_within_budget(answer: Callable) -> None:
    """``answer(move_costs (K,), flips (K,) bool, alpha_3, budget) -> (n_done, cumulative)``: how many
    planned actions a budgeted run takes, and the Gamma it spends (paper V-C, eq. 8)."""
    name = "steps_within_budget"
    for moves, flips, alpha_3, budget in _budget_cases():
        n_ref, spent_ref = _ref_steps_within_budget(moves, flips, alpha_3, budget)
        out = _call(answer, name, moves.copy(), flips.copy(), alpha_3, budget)
        if not isinstance(out, (tuple, list)) or len(out) != 2:
            raise CheckFailed(f"{name}: return (n_done, cumulative), got {type(out).__name__}")
        n, spent = _scalar(out[0], name, "n_done"), _scalar(out[1], name, "the cumulative cost")
        if n != round(n):
            raise CheckFailed(f"{name}: n_done = {n:g} is not a whole number of actions: return (n_done, cumulative) "
                              "in that order")
        if n == n_ref and _close(spent, spent_ref, rtol=1e-9, atol=1e-12):
            continue
        plan = f"{len(moves)} actions, flips at {np.flatnonzero(flips).tolist()}, alpha_3 = {alpha_3}, budget {budget}"
        for (n_w, spent_w), message in _budget_variants(moves, flips, alpha_3, budget):
            if n == n_w and _close(spent, spent_w, rtol=1e-9, atol=1e-12):
                raise CheckFailed(f"{name}: {message} ({plan}: expected {n_ref} actions and {spent_ref:.4f}, "
                                  f"got {n:g} and {spent:.4f})")
        if n == n_ref:
            raise CheckFailed(f"{name}: the right number of actions ({n_ref}) but cumulative {spent:.4f}, expected "
                              f"{spent_ref:.4f}: add the Gamma of each action taken, none of the others ({plan})")
        raise CheckFailed(f"{name}: expected {n_ref} actions and a cumulative Gamma of {spent_ref:.4f}, got {n:g} "
                          f"and {spent:.4f} ({plan})")
    _passed(name, "the loop's budget rule (planning.within_budget) on 6 seeded plans, an exact landing and a "
            "flip included")


# ---------------------------------------------------------------------- 09: the paper's tables
def _ref_seed_total(values, objects):
    from actnerf_lite.experiments.tables import seed_total

    return seed_total(values, objects)


def _total_cases() -> list[tuple[dict[int, dict[str, float]], tuple[str, ...]]]:
    """Seeded per-seed, per-object final PSNRs: full sweeps, one with a seed missing an object, and
    a small one where a seed lacks the mug."""
    objects = ("basket", "cheezit", "mug", "rubiks", "spam")
    base = {"basket": 17.0, "cheezit": 22.0, "mug": 26.0, "rubiks": 30.0, "spam": 25.0}
    cases = []
    for seed in range(3):
        rng = np.random.default_rng(seed)
        values = {s: {o: base[o] + rng.normal(0, 1.0) for o in objects} for s in range(3)}
        if seed == 1:
            del values[2]["mug"]  # an unfinished run
        cases.append((values, objects))
    cases.append(({0: {"cheezit": 21.0, "mug": 27.0}, 1: {"cheezit": 23.0}, 2: {"cheezit": 22.0, "mug": 25.0}},
                  ("cheezit", "mug")))
    return cases


def _total_variants(values, objects) -> list[tuple[tuple[float, float], str]]:
    seeds = list(values)
    full = [s for s in seeds if all(o in values[s] for o in objects)]
    per_seed_all = [np.mean([values[s][o] for o in objects if o in values[s]]) for s in seeds]
    pooled = [values[s][o] for s in full for o in objects]
    pooled_all = [values[s][o] for s in seeds for o in objects if o in values[s]]
    per_seed = [np.mean([values[s][o] for o in objects]) for s in full]
    out = [((float(np.mean(pooled)), float(np.std(pooled))), "the sd is over SEEDS: average each seed's runs over "
            "the objects first, then take mean and sd of those per-seed totals (pooling every run mixes the "
            "objects' differences into the spread)"),
           ((float(np.mean(pooled_all)), float(np.std(pooled_all))), "average each seed over the objects first, "
            "then take mean and sd over seeds; and leave out seeds that miss an object")]
    if len(per_seed) > 1:
        out.append(((float(np.mean(per_seed)), float(np.std(per_seed, ddof=1))), "the kit's tables use the "
                    "population sd (ddof=0, np.std's default), not the sample sd (ddof=1)"))
    if len(full) < len(seeds):
        out.append(((float(np.mean(per_seed_all)), float(np.std(per_seed_all))), "a seed that misses an object's "
                    "run must be left out of the total: its mean is over other objects"))
    return out


def check_seed_total(answer: Callable) -> None:
    """``answer(values {seed: {object: PSNR}}, objects) -> (mean, sd, n_seeds)``: a table's total cell."""
    name = "seed_total"
    for values, objects in _total_cases():
        mean_ref, sd_ref, n_ref = _ref_seed_total(values, objects)
        out = _call(answer, name, {s: dict(v) for s, v in values.items()}, tuple(objects))
        if not isinstance(out, (tuple, list)) or len(out) != 3:
            raise CheckFailed(f"{name}: return (mean, sd, n_seeds), got {type(out).__name__}")
        mean, sd, n = (_scalar(x, name, what) for x, what in zip(out, ("the mean", "the sd", "n_seeds")))
        if _close([mean, sd], [mean_ref, sd_ref], rtol=1e-9, atol=1e-9) and n == n_ref:
            continue
        for (m_w, sd_w), message in _total_variants(values, objects):
            if _close([mean, sd], [m_w, sd_w], rtol=1e-9, atol=1e-9):
                raise CheckFailed(f"{name}: {message}")
        if _close([mean, sd], [mean_ref, sd_ref], rtol=1e-9, atol=1e-9):
            raise CheckFailed(f"{name}: mean and sd are right but n_seeds = {n:g}, expected {n_ref}: count the "
                              "seeds that have every object")
        raise CheckFailed(f"{name}: expected {mean_ref:.4f} ± {sd_ref:.4f} over {n_ref} seeds, got {mean:.4f} ± "
                          f"{sd:.4f} over {n:g}")
    _passed(name, "matches tables.seed_total on 4 seeded sweeps, an unfinished run included")


def _ref_paired_gain(with_flip, without_flip):
    from actnerf_lite.experiments.tables import paired_gain

    return paired_gain(with_flip, without_flip)


def check_paired_gain(answer: Callable) -> None:
    """``answer(with_flip {seed: PSNR}, without_flip {seed: PSNR}) -> (mean, sd, n_pairs)``: the flip's
    gain paired by seed."""
    name = "paired_gain"
    rng = np.random.default_rng(9)
    cases = []
    for k in range(3):
        start = rng.normal(20.0, 1.5, 4)  # the seed's start decides much of its final PSNR
        without = {s: float(start[s] + rng.normal(0, 0.2)) for s in range(4)}
        with_flip = {s: float(start[s] + 3.0 + rng.normal(0, 0.3)) for s in range(4)}
        if k == 1:
            del without[3]  # a run that has not finished
        if k == 2:
            with_flip[7] = 30.0  # a seed only one side has
        cases.append((with_flip, without))
    for with_flip, without in cases:
        m_ref, sd_ref, n_ref = _ref_paired_gain(with_flip, without)
        out = _call(answer, name, dict(with_flip), dict(without))
        if not isinstance(out, (tuple, list)) or len(out) != 3:
            raise CheckFailed(f"{name}: return (mean, sd, n_pairs), got {type(out).__name__}")
        m, sd, n = (_scalar(x, name, what) for x, what in zip(out, ("the mean", "the sd", "n_pairs")))
        if _close([m, sd, n], [m_ref, sd_ref, n_ref], rtol=1e-9, atol=1e-9):
            continue
        a, b = list(with_flip.values()), list(without.values())
        if _close(m, -m_ref, rtol=1e-9, atol=1e-9):
            raise CheckFailed(f"{name}: the gain is with_flip - without_flip (positive when the flip helps)")
        if _close(m, np.mean(a) - np.mean(b), rtol=1e-9, atol=1e-9) and not _close(m, m_ref, rtol=1e-9, atol=1e-9):
            raise CheckFailed(f"{name}: pair the runs by seed: take the differences of the seeds BOTH have, not "
                              "the difference of the two means over whatever runs each side has")
        if _close(m, m_ref, rtol=1e-9, atol=1e-9) and not _close(sd, sd_ref, rtol=1e-9, atol=1e-9):
            raise CheckFailed(f"{name}: the sd is that of the per-seed DIFFERENCES (np.std, ddof 0: the seeds' "
                              "shared start cancels in them), not the two sides' spreads combined")
        raise CheckFailed(f"{name}: expected {m_ref:+.4f} ± {sd_ref:.4f} over {n_ref} pairs, got {m:+.4f} ± "
                          f"{sd:.4f} over {n:g}")
    _passed(name, "matches tables.paired_gain on 3 seeded sweeps, unmatched seeds included")


# ------------------------------------------------------------------------------------ registry
@dataclass(frozen=True)
class Exercise:
    """One exercise: where it is, what the student stub's hint says, its check and the kit's answer."""

    name: str
    notebook: str  # the notebook's number, e.g. "01"
    title: str
    hint: str
    check: Callable[[Callable], None]
    reference: Callable


EXERCISES: dict[str, Exercise] = {e.name: e for e in (
    Exercise("compositing_weights", "01", "the compositing weights of eq. (2)",
             "T_i = exp(-sum_{j<i} sigma_j delta_j) (an exclusive cumsum), alpha_i = T_i (1 - exp(-sigma_i delta_i))",
             check_compositing_weights, _ref_compositing_weights),
    Exercise("composite_ray", "01", "colour, depth and opacity of a ray (eq. 1)",
             "C = sum_i alpha_i c_i, D = sum_i alpha_i t_i, O = sum_i alpha_i (nothing divided by O)",
             check_composite_ray, _ref_composite_ray),
    Exercise("rgb_variance", "02", "the per-ray RGB variance of eq. (3)",
             "mean over members (axis 0) of the squared distance to the members' mean, summed over RGB",
             check_rgb_variance, _ref_rgb_variance),
    Exercise("far_near_ratio", "02", "the far / near variance ratio",
             "angle from each validation view to its nearest training view; near <= 15 deg, far >= 40 deg",
             check_far_near_ratio, _ref_far_near_ratio),
    Exercise("table_plane", "03", "a RANSAC table plane",
             "RANSAC: 3 random points -> plane, count points within tol; refit the best plane's inliers by SVD",
             check_table_plane, _ref_table_plane),
    Exercise("mask_iou", "03", "mask IoU",
             "|A and B| / |A or B|, and 1.0 when both masks are empty",
             check_mask_iou, _ref_mask_iou),
    Exercise("move_cost", "04", "the move cost of eq. (8)",
             "alpha_1 (1 - <q1, q2>^2) + alpha_2 ||r1 - r2||, quaternions from the rotation matrices",
             check_move_cost, _ref_move_cost),
    Exercise("diverse_top_k", "04", "the diverse top-k",
             "walk np.argsort(losses); keep a candidate if it is >= min_sep_deg from every kept one; stop at k",
             check_diverse_top_k, _ref_diverse_top_k),
    Exercise("switch_lambda", "04", "the lambda at which the choice changes",
             "a cheaper j (Gamma_j < Gamma_i) overtakes the most uncertain i at (U_i - U_j) / (Gamma_i - Gamma_j)",
             check_switch_lambda, _ref_switch_lambda),
    Exercise("grasp_quality", "05", "U_d and G_s of eq. (9)",
             "hit rays: mean opacity over members > 0.5; U_d = sqrt(mean of the members' depth variance there)",
             check_grasp_quality, _ref_grasp_quality),
    Exercise("prune_reason", "05", "the pruning rules",
             "test height, opacity, angle, width in that order; return the first that fails, else 'kept'",
             check_prune_reason, _ref_prune_reason),
    Exercise("pose_from_x", "06", "the pose parametrisation",
             "R = Rotation.from_rotvec(x[3:] * R_SCALE_RAD).as_matrix() @ R_nom, t = t_nom + x[:3] * T_SCALE_M",
             check_pose_from_x, _ref_pose_from_x),
    Exercise("multi_image_loss", "06", "the multi-image SSD loss",
             "per image: mean over pixels and channels of the squared difference; then sum over images",
             check_multi_image_loss, _ref_multi_image_loss),
    Exercise("look_at", "07", "look-at with a fixed roll",
             "f = (target - eye) / norm; x = f x (0, 0, 1) normalised; y = x x f; columns x, y, -f and the eye",
             check_look_at, _ref_look_at),
    Exercise("min_jerk", "07", "a min-jerk profile",
             "clip s to [0, 1]; q0 + (q1 - q0) (10 s^3 - 15 s^4 + 6 s^5), one row per phase",
             check_min_jerk, _ref_min_jerk),
    Exercise("choose_view", "08", "a view-selection rule that beats random",
             "angles between each candidate and the seen views (np.arccos of dot products); return the index "
             "of the candidate furthest from them (e.g. the largest mean angle)",
             check_choose_view, _ref_choose_view),
    Exercise("steps_within_budget", "08", "the cost budget (eq. 8, paper V-C)",
             "for each action: gamma = its move, plus alpha_3 for a flip; stop BEFORE it when spent + gamma > budget; "
             "return (actions taken, spent)",
             check_steps_within_budget, _ref_steps_within_budget),
    Exercise("seed_total", "09", "a table's total cell over seeds",
             "per seed (only seeds with every object): mean over the objects; then np.mean and np.std (ddof 0) "
             "over those seeds, and their number",
             check_seed_total, _ref_seed_total),
    Exercise("paired_gain", "09", "the flip's gain paired by seed",
             "seeds both dicts have; d = [with_flip[s] - without_flip[s]]; return np.mean(d), np.std(d), len(d)",
             check_paired_gain, _ref_paired_gain),
)}
