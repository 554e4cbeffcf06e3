"""The HTML pages in a real browser: report.html (a passing and a failing case), index.html and
sweep.html opened in headless Chromium through playwright, with no console or page errors, every
figure drawn at a non-zero size, every internal link (``#id`` anchors and relative links to files)
resolving, and page 1's verdict visible without scrolling at 1280 x 800.

The pages come from the CLI: ``shakecli run`` on two cut-down paper cases (tests/test_run_cli.py;
one passes, one fails a criterion, so the index lists both verdicts) and ``shakecli sweep`` of two
supply pressures on the small sweep case (tests/test_sweep.py), in about 10 s. The browser is
Debian's ``chromium`` (``apt-get install chromium``; .ci/run installs it), driven through the PyPI
package ``playwright`` (in the ``test`` extra; its own browser download is not used). Without
either the test is skipped with the reason.
"""
from __future__ import annotations

import re
import shutil
from pathlib import Path
from urllib.parse import unquote, urlsplit
from urllib.request import url2pathname

import pytest
from test_run_cli import write_case
from test_sweep import small_case_text as sweep_case_text
from typer.testing import CliRunner

from shakecli.cli import app

sync_api = pytest.importorskip(
    "playwright.sync_api", reason="the browser test needs playwright: pip install '.[test]' (or pip install playwright)")

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
if not Path(CHROMIUM).is_file():
    pytest.skip("the browser test needs Debian's chromium: apt-get install chromium", allow_module_level=True)

#: the machine's network is closed: nothing that would phone home at start
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]
VIEWPORT = {"width": 1280, "height": 800}

#: page id -> path under the pages' folder
PAGES = {
    "report-pass": "run/alpha/report.html",
    "report-fail": "run/beta/report.html",
    "index": "run/index.html",
    "sweep": "sweep/sweep.html",
}

runner = CliRunner()


@pytest.fixture(scope="module")
def pages(tmp_path_factory) -> Path:
    """The four pages, written by ``shakecli run`` (two cases: report.html each and index.html)
    and ``shakecli sweep`` (two points: sweep.html)."""
    root = tmp_path_factory.mktemp("pages")
    alpha = write_case(root, "alpha", name="alpha case")
    beta = write_case(root, "beta", name="beta case", criteria='thd_max = "0.001 %"')
    r = runner.invoke(app, ["run", str(alpha), str(beta), "--out", str(root / "run"), "--format", "html", "--quiet"])
    assert r.exit_code == 1, r.stderr  # beta fails its criterion
    case = root / "small.toml"
    case.write_text(sweep_case_text())
    # 14 MPa would be skipped (the case's load pressure is 14 MPa): two points that both run
    r = runner.invoke(app, ["sweep", str(case), "--vary", "supply=21MPa,28MPa", "--jobs", "1",
                            "--out", str(root / "sweep"), "--quiet"])
    assert r.exit_code == 1, r.stderr  # the small case fails a criterion at these points (the page shows it)
    for rel in PAGES.values():
        assert (root / rel).is_file(), rel
    return root


@pytest.fixture(scope="module")
def browser(pages):
    # the pages first: the sweep's process pool forks, and should not fork the playwright driver's threads
    with sync_api.sync_playwright() as pw:
        # launch() gives the browser a new, empty user-data-dir of its own
        b = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield b
        b.close()


class Opened:
    """A page loaded in a fresh tab, with what it said on the console, the errors it raised and
    the requests it made."""

    def __init__(self, browser, path: Path, name: str = ""):
        self.path, self.name = path, name or path.name
        self.console: list[str] = []
        self.errors: list[str] = []
        self.failed: list[str] = []
        self.remote: list[str] = []
        self.page = browser.new_page(viewport=VIEWPORT)
        self.page.on("console", lambda m: self.console.append(f"{m.type}: {m.text}"))
        self.page.on("pageerror", lambda e: self.errors.append(str(e)))
        self.page.on("requestfailed", lambda q: self.failed.append(f"{q.url[:120]}: {q.failure}"))
        self.page.on("request", lambda q: None if q.url.startswith(("file:", "data:")) else self.remote.append(q.url))
        self.page.goto(path.as_uri(), wait_until="load")
        # every picture decoded (a broken one rejects; the figure check then sees naturalWidth 0)
        self.page.evaluate("() => Promise.all([...document.images].map(i => i.decode().catch(() => null)))")


@pytest.fixture(params=list(PAGES))
def opened(request, pages, browser):
    o = Opened(browser, pages / PAGES[request.param], request.param)
    yield o
    o.page.close()


# ----------------------------------------------------------------------------------------------
# errors
# ----------------------------------------------------------------------------------------------
def test_no_console_errors_page_errors_or_requests_off_the_page(opened):
    problems = {
        "console errors": [m for m in opened.console if m.startswith("error:")],
        "page errors": opened.errors,
        "failed requests": opened.failed,
        "requests off the page (the pages are self-contained)": opened.remote,
    }
    problems = {k: v for k, v in problems.items() if v}
    assert not problems, f"{opened.name}: {problems}"


# ----------------------------------------------------------------------------------------------
# figures
# ----------------------------------------------------------------------------------------------
GRAPHICS_JS = """() => [...document.querySelectorAll('img, svg, object, embed, canvas, iframe, video')]
  .filter(e => !(e.parentElement && e.parentElement.closest('svg')))
  .map(e => {
    const r = e.getBoundingClientRect();
    const img = e.tagName === 'IMG';
    return {tag: e.tagName.toLowerCase(), where: (e.closest('[id]') || {}).id || '',
            alt: (e.getAttribute('alt') || '').slice(0, 60), width: r.width, height: r.height,
            natural: img ? [e.naturalWidth, e.naturalHeight] : null};
  })"""

FIGURES_JS = """() => [...document.querySelectorAll('figure')].map(f => ({
  id: f.id, graphics: f.querySelectorAll('img, svg, object, embed, canvas, iframe, video').length}))"""


def test_every_figure_is_drawn_at_a_nonzero_size(opened):
    graphics = opened.page.evaluate(GRAPHICS_JS)
    figures = opened.page.evaluate(FIGURES_JS)
    if opened.name.startswith("report"):
        listed = opened.page.locator("#list-of-figures li").count()
        assert listed > 0 and len(figures) == listed, f"{opened.name}: {len(figures)} figures, {listed} listed"
    elif opened.name == "sweep":
        assert figures, "sweep: no figure"
    empty = [f for f in figures if not f["graphics"]]
    assert not empty, f"{opened.name}: figures without a picture: {empty}"
    flat = [g for g in graphics if not (g["width"] > 0 and g["height"] > 0)]
    assert not flat, f"{opened.name}: graphics drawn at zero size: {flat}"
    undecoded = [g for g in graphics if g["natural"] is not None and not (g["natural"][0] > 0 and g["natural"][1] > 0)]
    assert not undecoded, f"{opened.name}: pictures that did not decode: {undecoded}"


# ----------------------------------------------------------------------------------------------
# links
# ----------------------------------------------------------------------------------------------
LINKS_JS = """() => [...document.querySelectorAll('a[href], area[href]')].map(a => ({
  href: a.getAttribute('href'), url: a.href, text: a.innerText.trim().slice(0, 60)}))"""

HAS_ANCHOR_JS = "id => document.getElementById(id) !== null || document.getElementsByName(id).length > 0"


def _file(url: str) -> Path:
    return Path(url2pathname(unquote(urlsplit(url).path)))


def test_every_internal_link_resolves(opened, browser):
    links = opened.page.evaluate(LINKS_JS)
    if opened.name == "index":
        assert len(links) == 2, links  # one report per case
    elif opened.name.startswith("report"):
        assert links, "no link"
    here = opened.path.resolve()
    broken = []
    for link in links:
        parts = urlsplit(link["url"])
        if parts.scheme != "file":
            continue  # not internal (the pages have none; test_report checks that)
        target, frag = _file(link["url"]).resolve(), unquote(parts.fragment)
        if target == here:
            if frag and not opened.page.evaluate(HAS_ANCHOR_JS, frag):
                broken.append((link["href"], link["text"], f"no element with id {frag!r}"))
            continue
        if not target.is_file():
            broken.append((link["href"], link["text"], f"no file {target}"))
            continue
        if frag:
            other = Opened(browser, target)
            try:
                if not other.page.evaluate(HAS_ANCHOR_JS, frag):
                    broken.append((link["href"], link["text"], f"no element with id {frag!r} in {target.name}"))
            finally:
                other.page.close()
    assert not broken, f"{opened.name}: broken internal links (href, text, why): {broken}"


# ----------------------------------------------------------------------------------------------
# the verdict above the fold
# ----------------------------------------------------------------------------------------------
#: where each page says its verdict: the report's badge (templates/report.html.j2: div#verdict with
#: class pass / fail, the word in .verdict-word), the index's Verdict column, the sweep's summary
#: sentence under its heading and the table of counts with the exit code
VISIBLE_JS = """els => els.map(e => {
  const r = e.getBoundingClientRect(), s = getComputedStyle(e);
  const hit = document.elementFromPoint(r.left + r.width / 2, r.top + r.height / 2);
  return {text: e.innerText.trim().slice(0, 80), cls: e.className, top: r.top, bottom: r.bottom, left: r.left,
          right: r.right, width: r.width, height: r.height, visibility: s.visibility, opacity: Number(s.opacity),
          on_top: hit !== null && (hit === e || e.contains(hit))};
})"""


def _visible(opened, selector: str) -> list[dict]:
    boxes = opened.page.locator(selector).evaluate_all(VISIBLE_JS)
    assert boxes, f"{opened.name}: nothing matches {selector}"
    for b in boxes:
        inside = 0 <= b["top"] and b["bottom"] <= VIEWPORT["height"] and 0 <= b["left"] and b["right"] <= VIEWPORT["width"]
        shown = b["width"] > 0 and b["height"] > 0 and b["visibility"] == "visible" and b["opacity"] > 0 and b["on_top"]
        assert inside and shown, f"{opened.name}: {selector} is not visible without scrolling at 1280x800: {b}"
    return boxes


def test_the_verdict_is_visible_without_scrolling(opened):
    assert opened.page.evaluate("window.scrollY") == 0
    if opened.name.startswith("report"):
        word = "PASS" if opened.name == "report-pass" else "FAIL"
        (badge,) = _visible(opened, "#verdict")
        assert badge["cls"].split() == ["verdict", word.lower()], badge
        (w,) = _visible(opened, "#verdict .verdict-word")
        assert w["text"] == word
        _visible(opened, "#verdict .verdict-text")
    elif opened.name == "index":
        heads = [t.strip() for t in opened.page.locator("#table-cases thead th").all_inner_texts()]
        col = heads.index("Verdict") + 1
        _visible(opened, f"#table-cases thead th:nth-child({col})")
        cells = _visible(opened, f"#table-cases tbody tr td:nth-child({col})")
        names = [t.strip() for t in opened.page.locator("#table-cases tbody tr td:nth-child(1)").all_inner_texts()]
        assert dict(zip(names, [c["text"] for c in cells])) == {"alpha case": "PASS", "beta case": "FAIL"}
    else:
        _visible(opened, "h1")
        (summary,) = _visible(opened, "h1 + p")
        assert summary["text"].startswith("2 points: "), summary
        _visible(opened, "xpath=//table[.//th[normalize-space()='exit code']]")
        (code,) = _visible(opened, "xpath=//table[.//th[normalize-space()='exit code']]//td[last()]")
        assert re.fullmatch(r"[0-4] \(.+\)", code["text"]), code  # "1 (a criterion failed)"
