"""The course site (``python -m actnerf_lite docs``): built in the fast mode into a temporary folder,
it holds every notebook executed, every docs page and the API reference, loads nothing from the
network, and in headless Chromium (networking off) a notebook's figures and equations render and
notebook 08's Meshcat replay draws its scene. Deselect with ``-m "not site"`` (about 6 minutes)."""
from __future__ import annotations

import hashlib
import json
import re
import subprocess
import sys
from pathlib import Path

import jupyter_cache
import nbformat
import pytest
from test_viz import CHROMIUM_FLAGS, _chromium, count, screenshot

from actnerf_lite.commands.docs import build_site, repo_root

pytestmark = pytest.mark.site

ROOT = repo_root()
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
#: every request to the network fails (the pages are files; nothing may need more)
OFFLINE = ["--proxy-server=127.0.0.1:9", "--proxy-bypass-list=<-loopback>"]
#: appended to a copy of a page: after load, report its figures, equations and the replay's canvas
#: as JSON in <pre id="probe">; with FULL, the replay's iframe fills the window for a screenshot
PROBE = """<script>
window.addEventListener("load", () => setTimeout(() => {
  const figures = [...document.images].filter(i => i.currentSrc.includes("/_images/"));
  const frame = document.querySelector("iframe[srcdoc]");
  const canvas = frame && frame.contentDocument ? frame.contentDocument.querySelector("canvas") : null;
  const report = {figures: figures.map(i => [i.naturalWidth, i.naturalHeight]),
                  equations: document.querySelectorAll("mjx-container").length,
                  canvas: canvas ? [canvas.width, canvas.height] : null};
  if (FULL && frame) {
    frame.style.cssText = "position: fixed; left: 0; top: 0; width: 100vw; height: 100vh; z-index: 99999";
  }
  const pre = document.createElement("pre");
  pre.id = "probe";
  pre.textContent = JSON.stringify(report);
  document.body.appendChild(pre);
}, 1500));
</script>"""


def _digests() -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in NOTEBOOKS}


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> tuple[Path, dict, dict]:
    """(OUT, the command's JSON result, the notebooks' digests before the build)."""
    out = tmp_path_factory.mktemp("site")
    before = _digests()
    proc = subprocess.run([sys.executable, "-m", "actnerf_lite", "docs", "--fast", "--out", str(out), "--json"],
                          cwd=ROOT, capture_output=True, text=True, timeout=1800)
    assert proc.returncode == 0, proc.stderr[-4000:]
    return out, json.loads(proc.stdout.strip().splitlines()[-1]), before


def _probe(page: Path, tmp_path: Path, full: bool = False) -> tuple[dict, Path]:
    """A copy of ``page`` beside it with :data:`PROBE` appended; returns the probe's report (from
    Chromium's DOM after load) and the copy's path."""
    copy = page.with_name(f"_probe_{page.name}")
    copy.write_text(page.read_text(encoding="utf-8").replace(
        "</body>", PROBE.replace("FULL", "true" if full else "false") + "</body>"), encoding="utf-8")
    cmd = [_chromium(), *CHROMIUM_FLAGS, *OFFLINE, f"--user-data-dir={tmp_path / 'profile'}", "--dump-dom",
           copy.as_uri()]
    dom = subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=True).stdout
    found = re.search(r'<pre id="probe">(.*?)</pre>', dom, re.S)
    assert found, f"the probe did not report on {page.name}"
    return json.loads(found.group(1).replace("&quot;", '"')), copy


def test_a_failing_notebook_fails_the_build_and_names_itself(tmp_path):
    """A repository of one page and one notebook whose second cell raises: no site, the notebook named."""
    root = tmp_path / "repo"
    for folder in ("docs/site", "notebooks", "results"):
        (root / folder).mkdir(parents=True)
    for name, text in {"README.md": "# Home\n", "docs/index.md": "# Docs\n", "results/README.md": "# Results\n",
                       "docs/site/api.md": "# API\n", "LICENSE": "", "CITATION.cff": ""}.items():
        (root / name).write_text(text)
    nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_markdown_cell("# Broken"),
                                         nbformat.v4.new_code_cell("raise ValueError('broken on purpose')")])
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nbformat.write(nb, root / "notebooks" / "broken.ipynb")
    before = (root / "notebooks" / "broken.ipynb").read_bytes()
    with pytest.raises(RuntimeError, match=r"(?s)notebooks/broken\.ipynb failed.*broken on purpose"):
        build_site(tmp_path / "out", fast=True, root=root, warning=None)
    assert (root / "notebooks" / "broken.ipynb").read_bytes() == before
    assert not (tmp_path / "out" / "html" / "notebooks" / "broken.html").exists()


def test_every_notebook_executed_and_none_written_back(site):
    out, result, before = site
    assert result["mode"] == "fast"
    assert result["notebooks_read"] == len(NOTEBOOKS) == result["notebooks_executed"]
    assert _digests() == before  # the executed copies went to the cache and the site, not into notebooks/
    cache = jupyter_cache.get_cache(out / "jupyter_cache" / "fast")
    for nb in NOTEBOOKS:  # a rebuild reads each unchanged notebook back from the cache instead of running it
        assert cache.match_cache_notebook(nbformat.read(nb, as_version=4)).pk is not None, nb.name
    assert (out / "warnings.txt").read_text().count("WARNING") <= result["warnings"]


def test_the_site_holds_the_notebooks_the_docs_and_the_api(site):
    html = site[0] / "html"
    pages = [f"notebooks/{p.stem}.html" for p in NOTEBOOKS]
    pages += [f"docs/{p.stem}.html" for p in (ROOT / "docs").glob("*.md")]
    pages += ["README.html", "index.html", "api/index.html"]
    pages += [f"api/generated/actnerf_lite.{m}.html" for m in ("objects", "nerf", "perception", "robot", "active",
                                                                "experiments", "teach", "active.replay", "configs")]
    assert not [p for p in pages if not (html / p).exists()]
    replay_page = (html / "api/generated/actnerf_lite.active.replay.html").read_text()
    assert 'id="actnerf_lite.active.replay.embed_page"' in replay_page  # a function, with its docstring
    assert "embed_page" in (html / "notebooks/08_full_loop.html").read_text()  # the cell that shows the replay


def test_the_site_loads_nothing_from_the_network(site):
    html = site[0] / "html"
    assert (html / "_static/mathjax/tex-chtml.js").stat().st_size > 100_000  # MathJax 3, shipped
    remote = re.compile(r"""<(script|link|img|iframe)\b[^>]*\b(src|href)\s*=\s*["']?(https?:)?//""", re.I)
    offenders = [str(p.relative_to(html)) for p in html.rglob("*.html") if remote.search(p.read_text(encoding="utf-8"))]
    assert not offenders
    assert "_static/mathjax/tex-chtml.js" in (html / "notebooks/01_volume_rendering.html").read_text()


@pytest.mark.browser
def test_a_notebook_page_shows_its_figures_and_equations(site, tmp_path):
    report, _ = _probe(site[0] / "html/notebooks/01_volume_rendering.html", tmp_path)
    assert len(report["figures"]) >= 2 and all(w > 100 and h > 100 for w, h in report["figures"]), report
    assert report["equations"] >= 10, report  # MathJax typeset the $...$ of the text


@pytest.mark.browser
def test_the_replay_renders_on_notebook_08s_page(site, tmp_path):
    page = site[0] / "html/notebooks/08_full_loop.html"
    assert re.search(r"<iframe\b[^>]*\bsrcdoc=", page.read_text(encoding="utf-8"))  # the replay itself, inline
    report, copy = _probe(page, tmp_path, full=True)
    assert report["canvas"] and min(report["canvas"]) > 100, report  # meshcat's WebGL canvas, sized
    shot = screenshot(copy, tmp_path)
    assert count(shot, "white") > 2500, count(shot, "white")  # the workcell's off-white Pandas: the scene is drawn
