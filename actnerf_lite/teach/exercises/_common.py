"""What every exercise check shares: the error a wrong answer raises, the exercise record, and
the helpers that call the answer, read its result and compare it with the kit's."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np


class CheckFailed(AssertionError):
    """The answer is wrong; the message says what is wrong and, where it can, what to do."""


# ------------------------------------------------------------------------------------------ helpers
def as_np(x: Any) -> np.ndarray:
    """A float numpy array from a numpy array, a torch tensor or a number."""
    if hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    return np.asarray(x, dtype=float)


def call(answer: Callable, name: str, *args: Any) -> Any:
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


def answer_array(value: Any, name: str, what: str, shape: tuple[int, ...]) -> np.ndarray:
    """The answer as an array of the expected shape (else CheckFailed naming both shapes)."""
    try:
        arr = as_np(value)
    except (TypeError, ValueError) as exc:
        raise CheckFailed(f"{name}: {what} must be an array of shape {shape}, got {type(value).__name__}") from exc
    if arr.shape != shape:
        raise CheckFailed(f"{name}: {what} has shape {arr.shape}, expected {shape}")
    if not np.all(np.isfinite(arr)):
        raise CheckFailed(f"{name}: {what} contains NaN or inf (at {np.argwhere(~np.isfinite(arr))[0].tolist()})")
    return arr


def answer_scalar(value: Any, name: str, what: str) -> float:
    """The answer as one float (else CheckFailed)."""
    try:
        arr = as_np(value)
    except (TypeError, ValueError) as exc:
        raise CheckFailed(f"{name}: {what} must be a number, got {type(value).__name__}") from exc
    if arr.size != 1:
        raise CheckFailed(f"{name}: {what} must be one number, got an array of shape {arr.shape}")
    return float(arr.reshape(()))


def close(a: Any, b: Any, rtol: float = 1e-4, atol: float = 1e-7) -> bool:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return a.shape == b.shape and bool(np.allclose(a, b, rtol=rtol, atol=atol, equal_nan=True))


def mismatch(name: str, what: str, got: np.ndarray, expected: np.ndarray,
             mistakes: list[tuple[Any, str]], rtol: float = 1e-4, atol: float = 1e-7) -> None:
    """Nothing when ``got`` matches ``expected``; else CheckFailed with the message of the first
    known mistake (its output, its message) that ``got`` matches, or with where and by how much it differs."""
    if close(got, expected, rtol, atol):
        return
    for wrong, message in mistakes:
        if close(got, wrong, rtol, atol):
            raise CheckFailed(f"{name}: {message}")
    diff = np.abs(got - expected)
    diff = np.where(np.isnan(diff), np.inf, diff)
    i = np.unravel_index(int(np.argmax(diff)), diff.shape)
    where = f" at index {tuple(int(j) for j in i)}" if got.ndim else ""
    raise CheckFailed(f"{name}: {what} differs from the kit's{where}: expected {float(expected[i]):.6g}, "
                      f"got {float(got[i]):.6g}")


def passed(name: str, detail: str) -> None:
    print(f"\u2713 {name}: correct ({detail})")


def random_pose(rng: np.random.Generator) -> np.ndarray:
    """A seeded random pose: a uniform rotation, a position in the cube [-0.5, 0.5]^3 m."""
    from scipy.spatial.transform import Rotation

    T = np.eye(4)
    T[:3, :3] = Rotation.random(random_state=int(rng.integers(1 << 31))).as_matrix()
    T[:3, 3] = rng.uniform(-0.5, 0.5, 3)
    return T


@dataclass(frozen=True)
class Exercise:
    """One exercise: where it is, what the student stub's hint says, its check and the kit's answer."""

    name: str
    notebook: str  # the notebook's number, e.g. "01"
    title: str
    hint: str
    check: Callable[[Callable], None]
    reference: Callable
