"""The report read as a reader reads it: the web page opened from disk in a real headless Chromium
(no console errors, every image loaded, one claims row per claim, sorting and folding work, every
gait replay loads and its canvas draws the bodies) and the PDF rendered to PNG pages (pdftoppm)
with no text past the page's right margin.

Needs Debian's ``chromium chromium-driver poppler-utils`` (.ci/run installs them), selenium (the dev
extra) and, for the replays, the viewer's JavaScript (``make web-assets``; .ci/run builds it);
without them each test is skipped and says why.
"""
from __future__ import annotations

import io
import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from synthetic import thesis_like_runs, write_runs
from test_replay import blue, red

from bench.analysis import aggregate, claims

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
CHROMEDRIVER = shutil.which("chromedriver")
PDFTOPPM, PDFTOTEXT = shutil.which("pdftoppm"), shutil.which("pdftotext")
APT = "apt-get install -y chromium chromium-driver poppler-utils"
#: millimetres of the PDF's right margin (report.css @page) that text must never enter (1 mm slack)
RIGHT_MARGIN_MM = 13.0


def _need(tool: str | None, what: str) -> None:
    """Skip, saying why, when ``tool`` is missing; in CI (CI set, .ci/run installs it) fail instead."""
    if tool is None:
        msg = f"the report's reader test needs {what}, which is not installed ({APT})"
        if os.environ.get("CI"):
            pytest.fail(msg + "; .ci/run should have installed it")
        pytest.skip("SKIPPED " + msg)


@pytest.fixture(scope="module")
def rendered(tmp_path_factory) -> dict:
    """A small thesis-like report written once for this module: synthetic runs, with real NetworkPolicy
    weights for the double pendulum's EA and the walker's hybrid (and two of its candidates), so those
    replay (or, without the viewer, get a filmstrip)."""
    from algorithms.policies import NetworkPolicy, PolicySpec
    from bench.report import report
    from bench.run import store
    from tasks.registry import get_task

    def weights(task: str, seed: int = 0) -> dict:
        spec = PolicySpec(tuple(get_task(task).layers))
        return NetworkPolicy(spec, spec.xavier(np.random.default_rng(seed))).to_arrays()

    tmp = tmp_path_factory.mktemp("browser")
    runs = thesis_like_runs(seeds=3)
    for r in runs:
        if r.task == "thesis/double_pendulum" and r.method == "ea":
            r.policy = weights(r.task)
        if r.task == "thesis/walker2d" and r.method == "hybrid":
            r.policy = weights(r.task, 1)
    name = "browser-synthetic"  # no other test's experiment file has this name
    t = aggregate.load_tables(write_runs(tmp / "results", runs, name, "smoke"), name, "smoke")
    for d in t.runs[(t.runs.task == "thesis/walker2d") & (t.runs.method == "hybrid")].run_dir:
        for k, niche in ((1, 2), (2, 3)):  # candidates 1 and 2 of thesis_like_runs' walker hybrid
            pol = weights("thesis/walker2d", 10 + k)
            (Path(d) / f"policy-candidate-{k}-niche-{niche}.npz").write_bytes(store.npz_bytes(pol))
    errors: list[str] = []
    pdf = report.write_report(t, tmp / "reports" / f"{name}-smoke.pdf", name, "smoke", reps=50, errors=errors)
    return {"pdf": pdf, "site": tmp / "reports" / f"{name}-smoke", "errors": errors, "tmp": tmp}


@pytest.fixture(scope="module")
def browser(rendered):
    _need(CHROMIUM, "Chromium")
    _need(CHROMEDRIVER, "chromedriver")
    try:
        from selenium import webdriver
    except ImportError:
        _need(None, "selenium (pip install -c constraints.txt -r requirements.lock)")
    from selenium.webdriver.chrome.service import Service

    os.environ.setdefault("SE_OFFLINE", "true")  # never let Selenium Manager look for a driver online
    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for a in ("--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",  # WebGL in software
              "--disable-background-networking",
              "--disable-component-update", "--disable-sync", "--no-first-run", "--window-size=1280,1600",
              f"--user-data-dir={rendered['tmp'] / 'chromium-profile'}"):
        opts.add_argument(a)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=opts)
    try:
        driver.get((rendered["site"] / "index.html").as_uri())
        yield driver
    finally:
        driver.quit()


def test_the_web_page_loads_every_image_with_no_console_error(rendered, browser):
    assert rendered["errors"] == []
    state = browser.execute_script("return document.readyState")
    assert state == "complete"
    images = browser.execute_script(
        "return Array.from(document.images).map(i => [i.getAttribute('src'), i.complete, i.naturalWidth]);")
    assert len(images) >= 9  # forest plot, curves, thesis figures, niches, aggregates
    if _viewer(rendered):  # the replays are canvases; their stills are the PDF's
        assert not any(src.startswith("replays/") for src, _, _ in images)
    else:  # the filmstrips instead
        assert any(src.startswith("replays/") for src, _, _ in images)
    assert [i for i in images if not (i[1] and i[2] > 0)] == []
    objects = browser.execute_script("return document.querySelectorAll('object').length")
    assert objects == 0
    errors = [e for e in browser.get_log("browser") if e["level"] == "SEVERE"]
    assert errors == []


def test_the_claims_table_has_one_row_per_claim(browser):
    rows = browser.execute_script("return document.querySelectorAll('table.claims tbody tr').length")
    assert rows == len(claims.CLAIMS)
    badges = browser.execute_script(
        "return Array.from(document.querySelectorAll('table.claims tbody tr .badge')).map(b => b.textContent)")
    assert set(badges) <= set(claims.VERDICTS) and len(badges) == len(claims.CLAIMS)


def test_tables_sort_and_the_evidence_folds(browser):
    from selenium.webdriver.common.by import By

    table = browser.find_elements(By.CSS_SELECTOR, "#leaderboard table.sortable")[0]
    heads = table.find_elements(By.CSS_SELECTOR, "thead th")
    col = [h.text for h in heads].index("label")

    def labels() -> list[str]:
        return [r.find_elements(By.TAG_NAME, "td")[col].text for r in table.find_elements(By.CSS_SELECTOR, "tbody tr")]

    browser.execute_script("arguments[0].click()", heads[col])
    assert labels() == sorted(labels()) and heads[col].get_attribute("aria-sort") == "ascending"
    browser.execute_script("arguments[0].click()", heads[col])
    assert labels() == sorted(labels(), reverse=True)
    opened = "return Array.from(document.querySelectorAll('details.claim-evidence')).filter(d => d.open).length"
    assert browser.execute_script(opened) == 0
    browser.execute_script("document.querySelector('button.fold[data-open=true]').click()")
    assert browser.execute_script(opened) == len(claims.CLAIMS)


def _viewer(rendered) -> bool:
    return (rendered["site"] / "assets" / "replay.js").is_file()


#: the viewer's sky (replay.js BACKGROUND)
SKY = np.array([0xdd, 0xe6, 0xee])


def _canvas_pixels(fig) -> np.ndarray:
    from PIL import Image
    from selenium.webdriver.common.by import By

    png = fig.find_element(By.CSS_SELECTOR, "canvas.replay-canvas").screenshot_as_png
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)


def test_every_gait_replay_loads_and_draws_in_the_browser(rendered, browser):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    if not _viewer(rendered):
        from bench.report import replay

        _need(None, f"the replay viewer's JavaScript ({replay.MAKE_HINT})")
    figs = browser.find_elements(By.CSS_SELECTOR, "#replays figure.replay[data-src]")
    names = [f.get_attribute("data-name") for f in figs]
    dp, walker = "thesis_double_pendulum-ea", "thesis_walker2d-hybrid"
    assert names == [dp, walker, f"{walker}-niche-2-candidate-1", f"{walker}-niche-3-candidate-2"]
    assert [f.get_attribute("data-niche") for f in figs] == [None, None, "2", "3"]
    headings = browser.execute_script(
        "return Array.from(document.querySelectorAll('#replays .replay-group h4')).map(h => h.textContent)")
    assert headings == ["hybrid candidates from niche 2", "hybrid candidates from niche 3"]
    captions = [f.find_element(By.TAG_NAME, "figcaption").text for f in figs]
    assert all(re.search(r"return -?[\d,]+\.\d over \d+ steps", c) for c in captions), captions
    missing = browser.find_elements(By.CSS_SELECTOR, "#replays figure.replay-missing")
    assert missing  # the runs whose policy.npz holds no network say why, in place of a viewer
    for f in figs:  # each loads when it comes into view
        browser.execute_script("arguments[0].scrollIntoView({block: 'center'})", f)
        WebDriverWait(browser, 60).until(lambda _, f=f: f.get_attribute("data-state") not in ("idle", "loading"))
        assert f.get_attribute("data-state") == "ready", f.get_attribute("data-name")
        assert int(f.get_attribute("data-frames")) >= 2
    fig = figs[0]
    browser.execute_script("arguments[0].scrollIntoView({block: 'center'})", fig)
    first = _canvas_pixels(fig)
    drawn = np.abs(first - SKY).sum(axis=2) > 30
    assert drawn.mean() > 0.2, drawn.mean()  # the floor and the bodies, not only the sky

    assert red(first).sum() > 100 and blue(first).sum() > 100  # the double pendulum's poles (red, blue)
    browser.execute_script("const s = arguments[0].querySelector('.replay-scrub'); s.value = s.max;"
                           "s.dispatchEvent(new Event('input'))", fig)
    last = _canvas_pixels(fig)
    assert np.abs(last - first).sum(axis=2).astype(bool).mean() > 0.01  # scrubbing moves the bodies
    walker_px = _canvas_pixels(figs[1])
    assert (np.abs(walker_px - SKY).sum(axis=2) > 30).mean() > 0.2
    log = browser.get_log("browser")
    assert [e for e in log if e["level"] == "SEVERE" or "locobench replay" in e["message"]] == []


def test_the_page_needs_no_network(rendered):
    html = (rendered["site"] / "index.html").read_text()
    assert not re.search(r"""(src|href)=["'](https?:)?//""", html)
    for ref in re.findall(r"""(?:src|href)=["']([^"'#]+)["']""", html):
        assert (rendered["site"] / ref).is_file(), ref


def test_no_pdf_text_runs_past_the_page_edge(rendered, tmp_path):
    _need(PDFTOPPM, "pdftoppm (poppler-utils)")
    _need(PDFTOTEXT, "pdftotext (poppler-utils)")
    pdf = rendered["pdf"]
    # every word's box inside the page less its right margin
    subprocess.run([PDFTOTEXT, "-bbox", str(pdf), str(tmp_path / "bbox.html")], check=True)
    bbox = (tmp_path / "bbox.html").read_text()
    pages = re.findall(r'<page width="([\d.]+)" height="([\d.]+)">(.*?)</page>', bbox, flags=re.DOTALL)
    assert len(pages) >= 10
    over = []
    for k, (w, _h, body) in enumerate(pages, start=1):
        limit = float(w) - RIGHT_MARGIN_MM / 25.4 * 72
        for x_max, word in re.findall(r'xMax="([\d.]+)"[^>]*>([^<]*)<', body):
            if float(x_max) > limit:
                over.append((k, word, float(x_max), limit))
    assert over == []
    # and nothing drawn in the right margin of any rendered page
    subprocess.run([PDFTOPPM, "-r", "40", "-png", str(pdf), str(tmp_path / "page")], check=True)
    from PIL import Image

    pngs = sorted(tmp_path.glob("page-*.png"))
    assert len(pngs) == len(pages)
    for png in pngs:
        a = np.asarray(Image.open(png).convert("L"))
        mm = a.shape[1] / (210.0 if a.shape[0] > a.shape[1] else 297.0)  # pixels per mm, portrait or landscape
        margin = a[:, a.shape[1] - int(RIGHT_MARGIN_MM * mm):]
        assert (margin < 235).sum() == 0, f"{png.name}: ink in the right margin"
    text = subprocess.run([PDFTOTEXT, str(pdf), "-"], check=True, capture_output=True, text=True).stdout
    assert "Evidence per claim" in text and "Thesis claims" in text and "Gait replays" in text
    if _viewer(rendered):  # a row of still frames per replay, with its title
        assert "thesis/walker2d - hybrid (seed" in text and "candidate 1, niche 2 - return" in text


def test_without_a_browser_the_test_says_it_skipped(monkeypatch):
    monkeypatch.delenv("CI", raising=False)
    with pytest.raises(pytest.skip.Exception, match="SKIPPED the report's reader test needs Chromium, which is "
                                                    "not installed \\(apt-get install -y chromium"):
        _need(None, "Chromium")
    monkeypatch.setenv("CI", "true")
    with pytest.raises(pytest.fail.Exception, match=".ci/run should have installed it"):
        _need(None, "Chromium")
