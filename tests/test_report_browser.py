"""The report read as a reader reads it: the web page opened from disk in a real headless Chromium
(no console errors, every image loaded, one claims row per claim, sorting and folding work) and
the PDF rendered to PNG pages (pdftoppm) with no text past the page's right margin.

Needs Debian's ``chromium chromium-driver poppler-utils`` (.ci/run installs them) and selenium
(the dev extra); without them each test is skipped and says why.
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess

import numpy as np
import pytest
from synthetic import thesis_like_runs, write_runs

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
    """A small thesis-like report (synthetic runs, one real filmstrip) written once for this module."""
    from algorithms.policies import NetworkPolicy, PolicySpec
    from bench.report import report

    tmp = tmp_path_factory.mktemp("browser")
    spec = PolicySpec((6, 32, 16, 1))
    pol = NetworkPolicy(spec, spec.xavier(np.random.default_rng(0))).to_arrays()
    runs = thesis_like_runs(seeds=3)
    for r in runs:
        if r.task == "thesis/double_pendulum" and r.method == "ea":
            r.policy = pol
    name = "browser-synthetic"  # no other test's experiment file has this name
    t = aggregate.load_tables(write_runs(tmp / "results", runs, name, "smoke"), name, "smoke")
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
    for a in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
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
    assert len(images) >= 10  # forest plot, curves, thesis figures, niches, aggregates, a filmstrip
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


def test_without_a_browser_the_test_says_it_skipped(monkeypatch):
    monkeypatch.delenv("CI", raising=False)
    with pytest.raises(pytest.skip.Exception, match="SKIPPED the report's reader test needs Chromium, which is "
                                                    "not installed \\(apt-get install -y chromium"):
        _need(None, "Chromium")
    monkeypatch.setenv("CI", "true")
    with pytest.raises(pytest.fail.Exception, match=".ci/run should have installed it"):
        _need(None, "Chromium")
