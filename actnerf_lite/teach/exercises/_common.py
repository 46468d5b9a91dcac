"""What every exercise check shares: the error a wrong answer raises, the exercise record, the
helpers that call the answer, read its result and compare it with the kit's, and the diagnosis of
a mistake no check anticipated.

A check first compares the answer with the likely mistakes it knows (each with its own message).
When none matches, :func:`mismatch` (or the check itself) says how the answer relates to the
kit's (:func:`relation`: a flipped sign, a factor of M, degrees for radians, a transpose, an
off-by-one shift, ...) and runs the answer on simpler inputs (:class:`Step`), each of which
isolates one step of the method, to say which step first differs (:func:`first_wrong_step`)."""
from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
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
        hint = (" (the transpose of what is expected: rows and columns swapped)"
                if arr.ndim >= 2 and arr.shape == shape[:-2] + shape[-2:][::-1] else "")
        raise CheckFailed(f"{name}: {what} has shape {arr.shape}, expected {shape}{hint}")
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
             mistakes: list[tuple[Any, str]], rtol: float = 1e-4, atol: float = 1e-7,
             diagnose: Callable[[], str | None] | None = None, factors: dict[str, float] | None = None,
             labels: dict[int, str] | None = None) -> None:
    """Nothing when ``got`` matches ``expected``; else CheckFailed with the message of the first
    known mistake (its output, its message) that ``got`` matches. Otherwise the message says where
    and by how much it differs, how it relates to the kit's (:func:`relation`, with ``factors``),
    on which of the entries ``labels`` names it differs, and what ``diagnose`` finds (typically
    :func:`first_wrong_step` on simpler inputs; called only then)."""
    if close(got, expected, rtol, atol):
        return
    for wrong, message in mistakes:
        if close(got, wrong, rtol, atol):
            raise CheckFailed(f"{name}: {message}")
    diff = np.abs(got - expected)
    diff = np.where(np.isnan(diff), np.inf, diff)
    i = np.unravel_index(int(np.argmax(diff)), diff.shape)
    where = f" at index {tuple(int(j) for j in i)}" if got.ndim else ""
    parts = [f"{name}: {what} differs from the kit's{where}: expected {float(expected[i]):.6g}, "
             f"got {float(got[i]):.6g}"]
    rel = relation(got, expected, factors)
    if rel:
        parts.append(f"; yours is {rel}")
    only = differs_on(got, expected, labels or {}, rtol, atol)
    if only:
        parts.append(f"; {only}")
    cause = diagnose() if diagnose is not None else None
    if cause:
        parts.append(f". {cause}")
    raise CheckFailed("".join(parts))


# ------------------------------------------------------------- diagnosing an unanticipated mistake
def size_factors(**sizes: int) -> dict[str, float]:
    """The factors a size of the inputs explains (for :func:`relation`), e.g. ``size_factors(M=5)``:
    M, 1/M, M/(M - 1), (M - 1)/M and their square roots, each with what it usually means."""
    out: dict[str, float] = {}
    for label, n in sizes.items():
        out[f"a factor of {label} = {n}: a sum where a mean belongs, or a missing 1/{label}"] = n
        out[f"a factor of 1/{label} = 1/{n}: a mean where a sum belongs, or an extra 1/{label}"] = 1 / n
        if n > 1:
            out[f"a factor of {label}/({label} - 1): divided by {label} - 1 where {label} belongs"] = n / (n - 1)
            out[f"a factor of ({label} - 1)/{label}: divided by {label} where {label} - 1 belongs"] = (n - 1) / n
            out[f"a factor of sqrt({label}/({label} - 1)): the square root of a variance divided by {label} - 1 "
                f"where {label} belongs"] = math.sqrt(n / (n - 1))
            out[f"a factor of sqrt(({label} - 1)/{label}): the square root of a variance divided by {label} where "
                f"{label} - 1 belongs"] = math.sqrt((n - 1) / n)
        out[f"a factor of sqrt({label}) = {math.sqrt(n):.4g}"] = math.sqrt(n)
        out[f"a factor of 1/sqrt({label}) = {1 / math.sqrt(n):.4g}"] = 1 / math.sqrt(n)
    return out


#: Factors that mean the same mistake in any exercise.
COMMON_FACTORS: dict[str, float] = {
    "a factor of 180/pi = 57.3: degrees where radians belong": 180 / math.pi,
    "a factor of pi/180 = 1/57.3: radians where degrees belong": math.pi / 180,
    "a factor of 2": 2.0,
    "a factor of 1/2": 0.5,
}


def _near(a: np.ndarray, b: np.ndarray) -> bool:
    return close(a, b, rtol=1e-5, atol=1e-9)


def relation(got: Any, expected: Any, factors: dict[str, float] | None = None) -> str | None:
    """How a wrong ``got`` relates to ``expected``, in words, or None when no simple relation
    fits: minus the kit's, a known factor (``factors``: what each means, and :data:`COMMON_FACTORS`),
    a constant factor or offset, its inverse, square root or square, 1 minus it, its transpose, the
    kit's shifted by one place or reversed along an axis. Arrays only get the relations that a
    single number cannot fit by chance (a constant factor, an offset, a shift)."""
    g, e = np.asarray(got, float), np.asarray(expected, float)
    if g.shape != e.shape or not (np.isfinite(g).all() and np.isfinite(e).all()) or _near(g, e):
        return None
    many = e.size > 1
    if np.abs(g).max() <= 1e-12 < np.abs(e).max():
        return "0 where the kit's is not: something is left out (an empty selection, or a range that stops short)"
    if np.abs(e).max() > 1e-12:
        if _near(g, -e):
            return "minus the kit's: a sign is flipped"
        k = float(g.ravel() @ e.ravel()) / float(e.ravel() @ e.ravel())
        if k != 0 and _near(g, k * e):
            for meaning, value in {**(factors or {}), **COMMON_FACTORS}.items():
                if abs(k - value) <= 1e-4 * abs(value):
                    return f"{k:.4g} times the kit's, {meaning}"
            if many:
                return f"{k:.4g} times the kit's everywhere: a wrong constant or a missing or extra normalisation"
    if not many:
        if e != 0 and _near(g, 1 / e):
            return "1 / the kit's: a ratio upside down"
        if (e > 0).all() and not _near(e, 1) and _near(g, np.sqrt(e)):
            return "the square root of the kit's"
        if not _near(np.abs(e), 1) and _near(g, e ** 2):
            return "the square of the kit's"
        return None
    off = float(np.mean(g - e))
    if _near(g, e + off):
        return f"the kit's {'plus' if off > 0 else 'minus'} {abs(off):.4g} everywhere: an extra or a missing term"
    if (e >= 0).all() and _near(g, np.sqrt(e)):
        return "the square root of the kit's"
    if _near(g, e ** 2):
        return "the square of the kit's"
    if _near(g, 1 - e):
        return "1 minus the kit's: the complement"
    if e.ndim >= 2 and e.shape[-1] == e.shape[-2] and _near(g, np.swapaxes(e, -1, -2)):
        return "the transpose of the kit's: rows and columns swapped"
    for axis in range(e.ndim):
        n = e.shape[axis]
        if n < 3:
            continue
        head, tail = range(n - 1), range(1, n)
        if _near(np.take(g, tail, axis), np.take(e, head, axis)):
            return (f"the kit's shifted one place along axis {axis} (your [i + 1] is the kit's [i]): an off-by-one, "
                    "e.g. an inclusive sum where an exclusive one belongs, or an index that starts one late")
        if _near(np.take(g, head, axis), np.take(e, tail, axis)):
            return (f"the kit's shifted one place along axis {axis} (your [i] is the kit's [i + 1]): an off-by-one, "
                    "e.g. an exclusive sum where an inclusive one belongs, or an index that starts one early")
        if _near(np.flip(g, axis), e):
            return f"the kit's reversed along axis {axis}"
    return None


def differs_on(got: np.ndarray, expected: np.ndarray, labels: dict[int, str], rtol: float = 1e-4,
               atol: float = 1e-7) -> str | None:
    """Which entries of the first axis differ, when only some do and ``labels`` names them
    (e.g. ``{0: "the empty ray"}``); None otherwise."""
    g, e = np.asarray(got, float), np.asarray(expected, float)
    if not labels or g.shape != e.shape or g.ndim == 0 or len(g) < 2:
        return None
    bad = [i for i in range(len(g)) if not close(g[i], e[i], rtol, atol)]
    if not bad or len(bad) == len(g) or not all(i in labels for i in bad):
        return None
    return f"it differs only on {' and '.join(labels[i] for i in bad)}, and agrees on the other {len(g) - len(bad)}"


def fmt(x: Any) -> str:
    """A number or a small array (nested lists of 4 significant digits), short; a larger array by its shape."""
    if isinstance(x, str):
        return repr(x)
    a = np.asarray(x, dtype=float)
    if a.size == 1:
        return f"{float(a.reshape(())) + 0.0:.6g}"
    if a.size > 8:
        return f"an array of shape {a.shape}"

    def nested(v: np.ndarray) -> str:
        if v.ndim == 0:
            return f"{float(v) if abs(float(v)) > 1e-12 else 0.0:.4g}"
        return "[" + ", ".join(nested(u) for u in v) + "]"

    return nested(a)


@dataclass
class Step:
    """A simpler input that isolates one step of the method: what it is (``case``), what it
    tests, the arguments, the kit's result there and how to read the answer's (``pick``)."""

    case: str
    tests: str
    args: tuple
    expected: Any
    quantity: str = "your result"
    pick: Callable[[Any], Any] = lambda out: out
    factors: dict[str, float] = field(default_factory=dict)
    rtol: float = 1e-6
    atol: float = 1e-9
    #: ``ok(got, expected)`` replaces the numeric comparison (e.g. a tolerance in degrees).
    ok: Callable[[Any, Any], bool] | None = None
    #: How to write a result in the message (default :func:`fmt`), e.g. a pose as a rotation and a position.
    describe: Callable[[Any], str] | None = None


def wrong_step(answer: Callable, steps: list[Step]) -> tuple[Step, str] | None:
    """The first step on whose input the answer differs from the kit's, with a description (what
    it gives, how that relates to the kit's, what the input tests); None when it agrees on all."""
    for s in steps:
        try:
            raw = answer(*copy.deepcopy(s.args))
        except NotImplementedError:
            raise
        except Exception as exc:  # noqa: BLE001 - the student's code may fail on a simpler input
            return s, (f"On a simpler input ({s.case}) your function raises {type(exc).__name__}: {exc}; that input "
                       f"tests {s.tests}")
        try:
            got = s.pick(raw)
            g = got if isinstance(got, str) else as_np(got)
        except Exception:  # noqa: BLE001 - an output of another kind: report it as it is
            return s, (f"On a simpler input ({s.case}) your function returns a {type(raw).__name__} that is not "
                       f"{s.quantity}; that input tests {s.tests}")
        e = s.expected if isinstance(s.expected, str) else as_np(s.expected)
        if s.ok is not None:
            if s.ok(g, e):
                continue
        elif isinstance(e, str) or isinstance(g, str):
            if g == e:
                continue
        elif g.shape == e.shape and close(g, e, s.rtol, s.atol):
            continue
        if not isinstance(g, str) and not isinstance(e, str) and g.shape != e.shape:
            return s, (f"On a simpler input ({s.case}) {s.quantity} has shape {g.shape}, the kit's {e.shape}; "
                       f"that input tests {s.tests}")
        rel = None if isinstance(g, str) or isinstance(e, str) else relation(g, e, s.factors)
        show = s.describe or fmt
        return s, (f"The first simpler input on which yours differs: {s.case}. There {s.quantity}: {show(g)}, the "
                   f"kit's: {show(e)}" + (f" (yours is {rel})" if rel else "") + f"; that input tests {s.tests}")
    return None


def first_wrong_step(answer: Callable, steps: list[Step]) -> str | None:
    """:func:`wrong_step`'s description alone."""
    found = wrong_step(answer, steps)
    return found[1] if found else None


def check_steps(name: str, answer: Callable, steps: list[Step]) -> int:
    """CheckFailed when the answer, right on the seeded inputs, differs on a simpler one; else
    the number of steps (for the pass message)."""
    cause = first_wrong_step(answer, steps)
    if cause:
        raise CheckFailed(f"{name}: right on the seeded inputs, but not on every simpler one. {cause}")
    return len(steps)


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
