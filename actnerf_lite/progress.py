"""Progress reporting that suits where the output goes.

* a terminal: a tqdm bar;
* a Jupyter kernel: tqdm's notebook widget (``tqdm.auto``; needs ipywidgets);
* anything else (a log file, CI, a pipe): a plain line at every tenth of the work, so that a log
  stays a few lines long instead of hundreds of refreshed bars.

``TQDM_DISABLE=1`` (tqdm's own switch) or ``enabled=False`` silences all three.
"""
from __future__ import annotations

import os
import sys
import time
from typing import Any, Iterable, Iterator


def _env_disabled() -> bool:
    return os.environ.get("TQDM_DISABLE", "").strip().lower() in {"1", "true", "yes", "on"}


def in_notebook() -> bool:
    """Whether the code runs in a Jupyter kernel."""
    if "ipykernel" not in sys.modules:
        return False
    try:
        from IPython import get_ipython
    except ImportError:
        return False
    shell = get_ipython()
    return shell is not None and type(shell).__name__ == "ZMQInteractiveShell"


class LineProgress:
    """A tqdm-like progress report for non-terminals: one line per tenth of ``total`` (and one
    at the end), written to ``stream`` (default stderr)."""

    def __init__(self, total: int | None, desc: str = "", stream=None, every: float = 0.1) -> None:
        self.total, self.desc, self.n = total, desc, 0
        self.stream = stream if stream is not None else sys.stderr
        self.step = max(1, int(round((total or 10) * every)))
        self.t0 = time.perf_counter()
        self.postfix: dict[str, Any] = {}
        self._last_written = 0
        self._closed = False

    def _write(self) -> None:
        total = f"/{self.total}" if self.total else ""
        extra = "".join(f" {k}={v}" for k, v in self.postfix.items())
        self.stream.write(f"{self.desc}: {self.n}{total} ({time.perf_counter() - self.t0:.1f} s){extra}\n")
        self.stream.flush()
        self._last_written = self.n

    def update(self, n: int = 1) -> None:
        self.n += n
        if self.n - self._last_written >= self.step:
            self._write()

    def set_postfix(self, **kwargs: Any) -> None:
        self.postfix = kwargs

    def close(self) -> None:
        if not self._closed and self.n != self._last_written:
            self._write()
        self._closed = True

    def __enter__(self) -> "LineProgress":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class _Silent:
    """The disabled progress report."""

    n = 0

    def update(self, n: int = 1) -> None:
        self.n += n

    def set_postfix(self, **kwargs: Any) -> None:
        pass

    def close(self) -> None:
        pass

    def __enter__(self) -> "_Silent":
        return self

    def __exit__(self, *exc: object) -> None:
        pass


def progress(total: int | None = None, desc: str = "", enabled: bool = True, leave: bool = False):
    """A progress report with ``update(n)``, ``set_postfix(**kw)`` and ``close()`` (module
    docstring: a bar on a terminal, a widget in Jupyter, a line per tenth elsewhere)."""
    if not enabled or _env_disabled():
        return _Silent()
    if in_notebook():
        from tqdm.auto import tqdm

        return tqdm(total=total, desc=desc, leave=leave)
    if sys.stderr.isatty():
        from tqdm import tqdm

        return tqdm(total=total, desc=desc, leave=leave)
    return LineProgress(total, desc)


def track(iterable: Iterable, total: int | None = None, desc: str = "", enabled: bool = True) -> Iterator:
    """Iterate with a :func:`progress` report."""
    if total is None and hasattr(iterable, "__len__"):
        total = len(iterable)  # type: ignore[arg-type]
    bar = progress(total, desc, enabled)
    try:
        for item in iterable:
            yield item
            bar.update(1)
    finally:
        bar.close()
