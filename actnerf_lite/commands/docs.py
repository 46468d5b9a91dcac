"""``python -m actnerf_lite docs [--fast] [--out DIR] [--rerun]``: the course site, static HTML.

The site holds the nine notebooks executed (with their figures and notebook 08's Meshcat replay),
the pages of ``docs/``, the results sets' READMEs and an API reference from the docstrings; its
configuration is ``docs/site/conf.py`` (Sphinx, myst-nb and the book theme). Everything it writes
is under ``--out`` (default ``build/site``, ignored by git):

* ``html/``: the site; open ``html/index.html`` (it needs no server and no network: MathJax is local);
* ``source/``: the tree Sphinx reads, links to the repository's files and folders and the API
  pages generated from the docstrings;
* ``jupyter_cache/real`` and ``jupyter_cache/fast``: the executed notebooks, by mode; a rebuild
  executes only the notebooks whose code changed (``--rerun`` executes every one again, e.g. after a
  change to the kit that the notebooks' outputs depend on);
* ``doctrees/`` (Sphinx's own cache) and ``warnings.txt`` (the build's warnings).

The notebooks run in place, in ``notebooks/`` (so their ``runs/`` and ``../results/`` paths hold,
and the run folders they make are reused as they are by Jupyter and nbmake); the executed copies
go to the cache and the site, never back into ``notebooks/``. A notebook that fails fails the build.
"""
from __future__ import annotations

import argparse
import io
import re
import shutil
import sys
import time
from pathlib import Path

HELP = "Build the course site: the notebooks executed, the docs pages and the API reference, as static HTML."
DEFAULT_OUT = "build/site"
#: top-level entries of the repository never linked into OUT/source: build outputs and run folders
NOT_STAGED = ("build", "out", "runs")


def repo_root() -> Path:
    """The repository the package was installed from (an editable install or a clone)."""
    return Path(__file__).resolve().parents[2]


def site_conf() -> Path:
    """The folder of the site's Sphinx configuration (``docs/site``)."""
    return repo_root() / "docs" / "site"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--fast", action="store_true",
                   help="execute the notebooks in the fast mode (ACTNERF_FAST=1): minutes instead of a quarter hour")
    p.add_argument("--out", default=DEFAULT_OUT,
                   help=f"where to build (default {DEFAULT_OUT}, ignored by git); the site is OUT/html/index.html")
    p.add_argument("--rerun", action="store_true",
                   help="execute every notebook again instead of reusing the unchanged ones from OUT/jupyter_cache")
    p.add_argument("--json", action="store_true", help="print the results as one JSON object on the last line")


def stage_sources(out: str | Path, root: str | Path | None = None) -> Path:
    """``OUT/source``: a link to every top-level entry of the repository ``root`` (default: the
    kit's) but the hidden ones, :data:`NOT_STAGED` and the one holding ``out``, so that the pages'
    relative links hold, and the API page ``docs/site/api.md`` as ``api/index.md`` (rewritten only
    when it changed, so that Sphinx reads it again only then). Returns the folder."""
    root = (Path(root) if root is not None else repo_root()).resolve()
    out = Path(out).resolve()
    source = out / "source"
    source.mkdir(parents=True, exist_ok=True)
    staged = [p for p in sorted(root.iterdir()) if not p.name.startswith(".") and p.name not in NOT_STAGED
              and not p.name.endswith(".egg-info") and p != out and p not in out.parents]
    for link in source.iterdir():  # links to entries the repository no longer has
        if link.is_symlink() and link.name not in {p.name for p in staged}:
            link.unlink()
    for target in staged:
        link = source / target.name
        if link.is_symlink() and link.resolve() == target:
            continue
        if link.is_symlink() or link.is_file():
            link.unlink()
        elif link.exists():
            shutil.rmtree(link)
        link.symlink_to(target, target_is_directory=target.is_dir())
    api = source / "api" / "index.md"
    text = (root / "docs" / "site" / "api.md").read_text(encoding="utf-8")
    if not api.exists() or api.read_text(encoding="utf-8") != text:
        api.parent.mkdir(exist_ok=True)
        api.write_text(text, encoding="utf-8")
    return source


class _Tee(io.StringIO):
    """A text stream that keeps what is written and passes it on to ``stream`` (if any)."""

    def __init__(self, stream=None) -> None:
        super().__init__()
        self.stream = stream

    def write(self, s: str) -> int:
        if self.stream is not None:
            self.stream.write(s)
        return super().write(s)


def build_site(out: str | Path = DEFAULT_OUT, fast: bool = False, rerun: bool = False, status=None,
               warning=sys.stderr, root: str | Path | None = None) -> dict:
    """Build the site of the repository ``root`` (default: the kit's) into ``out`` (see the module
    docstring); ``status`` and ``warning`` are the streams for Sphinx's progress and warnings
    (None: silent). Raises ``RuntimeError`` naming the notebook when one fails. Returns the site's
    index page, the mode, the pages written, the notebooks read (executed now or taken from the
    cache, with their execution seconds), the number of warnings and the seconds taken."""
    from myst_nb.core.execute.base import ExecutionError
    from myst_nb.sphinx_ import NbMetadataCollector
    from sphinx.application import Sphinx
    from sphinx.errors import SphinxError
    from sphinx.util.console import nocolor

    from actnerf_lite.config import is_fast
    from actnerf_lite.teach.grade import _environment

    if not getattr(status, "isatty", lambda: False)():
        nocolor()
    out = Path(out).resolve()
    t0, started = time.perf_counter(), time.time()
    source = stage_sources(out, root)
    warnings = _Tee(warning)
    with _environment(fast):  # ACTNERF_FAST=1 with --fast, no progress widgets in the kernels
        mode = "fast" if is_fast() else "real"
        cache = out / "jupyter_cache" / mode
        if rerun and cache.exists():
            shutil.rmtree(cache)
        app = Sphinx(str(source), str(site_conf()), str(out / "html"), str(out / "doctrees"), "html",
                     confoverrides={"nb_execution_cache_path": str(cache), "actnerf_fast": mode == "fast"},
                     status=status, warning=warnings)
        read: list[str] = []
        app.connect("source-read", lambda app, docname, src: read.append(docname)
                    if docname.startswith("notebooks/") else None)
        try:
            app.build()
        except ExecutionError as exc:  # raised with the path of the notebook that failed
            notebook = Path(str(exc)).relative_to(source) if str(exc).startswith(str(source)) else str(exc)
            raise RuntimeError(f"{notebook} failed, so the site was not built: {_plain(str(exc.__cause__))}") from exc
        except SphinxError as exc:
            raise RuntimeError(f"the site's build failed: {exc}") from exc
    (out / "warnings.txt").write_text(_plain(warnings.getvalue()), encoding="utf-8")
    notebooks = {}
    for docname in read:  # executed now, or read back from the cache (its record is older than this build)
        data = NbMetadataCollector.get_exec_data(app.env, docname) or {}
        notebooks[Path(docname).name] = {"executed": data.get("mtime", 0.0) >= started,
                                         "seconds": round(data.get("runtime") or 0.0, 1)}
    return {"index": str(out / "html" / "index.html"), "mode": mode,
            "pages": len(list((out / "html").rglob("*.html"))), "notebooks_read": len(notebooks),
            "notebooks_executed": sum(n["executed"] for n in notebooks.values()),
            "notebook_seconds": notebooks, "warnings": app._warncount, "warnings_file": str(out / "warnings.txt"),
            "seconds": round(time.perf_counter() - t0, 1)}


def _plain(text: str) -> str:
    """``text`` without its terminal colour codes."""
    return re.sub(r"\x1b\[[0-9;]*m", "", text)


def run(args: argparse.Namespace) -> dict:
    status = sys.stderr if args.json else sys.stdout
    try:
        return build_site(args.out, fast=args.fast, rerun=args.rerun, status=status)
    except RuntimeError as exc:
        raise ValueError(str(exc)) from exc
