"""Sphinx configuration of the course site (``python -m actnerf_lite docs``; see docs/commands.md).

The command stages the source tree in ``OUT/source`` (links to the repository's README.md, docs/,
notebooks/ and results/, and the API page of this folder) and builds it with this configuration:
the README is the home page, the nine notebooks are executed by myst-nb (jupyter-cache, "cache"
mode: a rebuild reuses every notebook whose code did not change), the API reference is generated
from the docstrings (autosummary and autodoc) and the maths is set by a local copy of MathJax 3
(``sphinx-mathjax-offline``), so that the site opens with no network.
"""
from __future__ import annotations

import re
from pathlib import Path

project = "actnerf_lite"
author = "the actnerf_lite authors"
copyright = "the actnerf_lite authors, MIT licence"

extensions = [
    "myst_nb",  # Markdown (MyST) pages and executed notebooks
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.napoleon",  # the "Args:" / "Returns:" sections of some docstrings
    "sphinx-mathjax-offline",  # MathJax 3 copied into _static (the module's name has hyphens)
]

root_doc = "README"  # the ten-minute tour is the home page; index.html sends the reader there
include_patterns = ["README.md", "docs/*.md", "notebooks/*.ipynb", "results/README.md", "results/**/README.md",
                    "benchmarks/README.md", "benchmarks/**/README.md", "api/**"]
# folders never walked (a link to a file in them still resolves): run folders and notebook outputs hold
# thousands of files and no page, the code none either
exclude_patterns = ["**/runs", "**/results_fast", "notebooks/figures", "docs/site", "**/.ipynb_checkpoints",
                    "actnerf_lite", "tests", "data_gen"]

# ------------------------------------------------------------------------------------------ MyST
myst_enable_extensions = ["dollarmath", "amsmath"]  # the notebooks' $...$ and $$...$$
myst_heading_anchors = 3  # [text](page.md#a-heading) links, as GitHub makes them

# ---------------------------------------------------------------------------- notebook execution
nb_execution_mode = "cache"
nb_execution_cache_path = "jupyter_cache"  # the command points it at OUT/jupyter_cache/<mode>
nb_execution_in_temp = False  # in notebooks/: their relative paths (runs/, ../results/) hold
nb_execution_timeout = 3 * 3600  # seconds one cell may run (the real mode's full loop takes minutes)
nb_execution_raise_on_error = True  # a notebook that fails fails the build
nb_execution_show_tb = True
nb_merge_streams = True
nb_ipywidgets_js: dict = {}  # no widget JavaScript from a CDN (progress bars are off while building)

# ------------------------------------------------------------------------------------------- API
autosummary_generate = True
autodoc_default_options = {"members": True, "show-inheritance": True,
                           "ignore-module-all": True}  # each name on the page of the module defining it
autodoc_member_order = "bysource"
autodoc_typehints = "description"
napoleon_numpy_docstring = False

# ------------------------------------------------------------------------------------------ HTML
html_theme = "sphinx_book_theme"
html_title = "actnerf_lite: the course"
html_theme_options = {
    "home_page_in_toc": True,
    "show_toc_level": 2,
    "use_download_button": True,
}
mathjax_path = "mathjax/tex-chtml.js"  # under _static, copied there by sphinx-mathjax-offline
templates_path = ["_templates"]
html_static_path = ["_static"]
html_css_files = ["site.css"]
html_additional_pages = {"index": "redirect.html"}  # OUT/html/index.html opens the home page
html_last_updated_fmt = ""
html_copy_source = False

# the tables of contents: the notebooks in their order, the docs in docs/index.md's order, the
# results sets and the API; added to the home page's source when Sphinx reads it (README.md on
# disk stays a plain GitHub page)
_INDEX_LINK = re.compile(r"\]\(([\w-]+)\.md\)")


def _toctree(caption: str, entries: list[str]) -> str:
    if not entries:
        return ""
    return "\n```{toctree}\n:hidden:\n:caption: " + caption + "\n\n" + "\n".join(entries) + "\n```\n"


def _tables_of_contents(srcdir: Path) -> str:
    notebooks = sorted(p.stem for p in (srcdir / "notebooks").glob("*.ipynb"))
    order = _INDEX_LINK.findall((srcdir / "docs" / "index.md").read_text(encoding="utf-8"))
    pages = ["index", *dict.fromkeys(order)]
    pages += sorted(p.stem for p in (srcdir / "docs").glob("*.md") if p.stem not in pages)
    return (_toctree("Notebooks", [f"notebooks/{n}" for n in notebooks])
            + _toctree("Documentation", [f"docs/{p}" for p in pages])
            + _toctree("Results", _readmes(srcdir, "results", newest_first=True))
            + _toctree("Benchmarks", _readmes(srcdir, "benchmarks"))
            + _toctree("Reference", ["api/index"]))


def _readmes(srcdir: Path, folder: str, newest_first: bool = False) -> list[str]:
    """The README pages under ``folder``: its own first, then the others (dated sets: newest first)."""
    found = [p.parent for p in (srcdir / folder).rglob("README.md") if "runs" not in p.parts]
    own = [srcdir / folder] if srcdir / folder in found else []
    others = sorted((p for p in found if p != srcdir / folder), key=lambda p: p.name, reverse=newest_first)
    return [f"{p.relative_to(srcdir)}/README" for p in own + others]


def _add_tables_of_contents(app, docname: str, source: list[str]) -> None:
    if docname == app.config.root_doc:
        source[0] += "\n" + _tables_of_contents(Path(app.srcdir))


def setup(app) -> None:
    app.add_config_value("actnerf_fast", False, "env")  # the mode the notebooks ran in: a switch re-reads them
    app.connect("source-read", _add_tables_of_contents)
