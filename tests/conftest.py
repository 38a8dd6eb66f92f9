"""Fixtures shared by the test modules."""

from __future__ import annotations

import os

import pytest

from lanegame.evaluation.files import write_policy
from lanegame.grid import expert_policy
from lanegame.scenarios import load_road


@pytest.fixture(scope="session", autouse=True)
def _private_cache(tmp_path_factory):
    """The drive-speed cache (lanegame.pipeline.budget) in a temporary directory, not the
    user's ~/.cache: the tests measure on their own (subprocesses inherit it)."""
    old = os.environ.get("XDG_CACHE_HOME")
    os.environ["XDG_CACHE_HOME"] = str(tmp_path_factory.mktemp("cache"))
    yield
    if old is None:
        os.environ.pop("XDG_CACHE_HOME", None)
    else:
        os.environ["XDG_CACHE_HOME"] = old


@pytest.fixture
def one_line_error():
    """``check(code, err, *needles)``: a refused command exits 2 and writes exactly one stderr
    line ``lanegame: error: ...`` that contains every needle, and no traceback."""

    def check(code: int, err: str, *needles: str) -> None:
        assert code == 2
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("lanegame: error: "), err
        assert "Traceback" not in err
        for needle in needles:
            assert needle in lines[0], lines[0]

    return check


@pytest.fixture(scope="session")
def basis_dir(tmp_path_factory):
    """A stand-in basis: the expert of each basis road R1..R8 as its primitive, saved as
    ``policies/<road>.npz`` the way ``lanegame basis`` writes them."""
    d = tmp_path_factory.mktemp("basis")
    (d / "policies").mkdir()
    for i in range(1, 9):
        write_policy(expert_policy(load_road(f"R{i}").terrain, 5, name=f"R{i}"),
                     d / "policies" / f"R{i}.npz")
    return d


# every table and image of a page as laid out, with every <details> opened (a folded table is
# read when opened): rendered widths in CSS px, against the page's and the container's
_WIDTHS = """
<script>
window.addEventListener("load", function () {
  Array.prototype.forEach.call(document.querySelectorAll("details"),
                               function (d) { d.open = true; });
  var page = document.documentElement.clientWidth;
  function box(el) { return el.getBoundingClientRect(); }
  var out = document.createElement("pre");
  out.id = "widths";
  out.textContent = JSON.stringify({
    page: page,
    images: Array.prototype.map.call(document.images, function (i) {
      return {alt: i.alt, width: box(i).width, natural: i.naturalWidth}; }),
    tables: Array.prototype.map.call(document.querySelectorAll("table"), function (t) {
      var holder = t.parentElement;
      var name = holder.previousElementSibling || holder.parentElement.firstElementChild;
      return {name: name ? name.textContent : "", width: box(t).width, right: box(t).right,
              room: holder.clientWidth, columns: t.querySelectorAll("thead th").length}; })
  });
  document.body.appendChild(out);
});
</script>
"""


@pytest.fixture
def rendered_widths(tmp_path):
    """``widths(page, width=1280) -> dict``: ``page`` (an HTML file) in headless Chromium at
    ``width`` CSS px, every folded table opened; each image's rendered width (``images``:
    alt, width, natural) and each table's (``tables``: name, width, right edge, the room its
    container gives it, columns), and the page's width (``page``)."""
    import html
    import json
    import re
    import shutil
    import subprocess

    def widths(page, width: int = 1280) -> dict:
        chromium = shutil.which("chromium") or shutil.which("chromium-browser")
        if chromium is None:
            pytest.fail("headless Chromium is needed to check the HTML report: install the "
                        "Debian package 'chromium' (scripts/setup-system.sh does)",
                        pytrace=False)
        probe = tmp_path / "widths.html"
        probe.write_text(page.read_text().replace("</body>", _WIDTHS + "</body>"))
        cmd = [chromium, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
               "--disable-background-networking", "--disable-component-update",
               "--disable-sync", "--disable-dev-shm-usage", "--hide-scrollbars",
               f"--window-size={width},2000", f"--user-data-dir={tmp_path / 'chr-widths'}",
               "--virtual-time-budget=10000", "--dump-dom", probe.as_uri()]
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)
        m = re.search(r'<pre id="widths">(.*?)</pre>', r.stdout, re.DOTALL)
        assert m, f"Chromium did not run the check (exit {r.returncode}): {r.stderr[-800:]}"
        return json.loads(html.unescape(m.group(1)))

    return widths
