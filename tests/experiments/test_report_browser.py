"""The report in a real browser: headless Chromium (Debian's ``chromium`` and
``chromium-driver``, driven by selenium) opens ``index.html`` from the file system, as a
user would, and every table, image and link must work with nothing logged as an error.

The browser is part of the test environment (``scripts/setup.sh --dev`` installs it): when
it is missing the test fails and says so, unless MOGHS_SKIP_BROWSER=1 asks to skip. Set
MOGHS_SCREENSHOT_DIR to keep a screenshot of the page (report-screenshot.png).

The checker is one function, also run on a deliberately broken copy of the report, so that
what it reports for a missing image, a dead link and a console error is itself tested.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from urllib.parse import unquote, urlsplit
from urllib.request import url2pathname

import numpy as np
import pytest
from PIL import Image

from report_fixtures import many_objective_report, tiny_real_report

CHROMIUM = Path("/usr/bin/chromium")
CHROMEDRIVER = Path("/usr/bin/chromedriver")
SETUP_HINT = "run `scripts/setup.sh --dev` (it installs chromium and chromium-driver)"
WINDOW = (1280, 2000)


def browser_paths_or_fail() -> None:
    if os.environ.get("MOGHS_SKIP_BROWSER") == "1":
        pytest.skip("MOGHS_SKIP_BROWSER=1: browser test skipped")
    missing = [str(p) for p in (CHROMIUM, CHROMEDRIVER) if not (p.is_file() and os.access(p, os.X_OK))]
    if missing:
        pytest.fail(f"the report's browser test needs {' and '.join(missing)}; {SETUP_HINT} "
                    "(or set MOGHS_SKIP_BROWSER=1 to skip it)", pytrace=False)
    try:
        import selenium  # noqa: F401
    except ImportError:
        pytest.fail(f"the report's browser test needs selenium in the venv; {SETUP_HINT}",
                    pytrace=False)


@pytest.fixture(scope="module")
def driver(tmp_path_factory):
    browser_paths_or_fail()
    from selenium import webdriver
    from selenium.common.exceptions import WebDriverException
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = str(CHROMIUM)
    profile = tmp_path_factory.mktemp("chromium-profile")
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                "--disable-background-networking", "--disable-component-update", "--disable-sync",
                "--disable-dev-shm-usage", f"--user-data-dir={profile}",
                f"--window-size={WINDOW[0]},{WINDOW[1]}"):
        options.add_argument(arg)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    try:
        drv = webdriver.Chrome(service=Service(str(CHROMEDRIVER)), options=options)
    except WebDriverException as exc:
        pytest.fail(f"could not start headless chromium ({exc.msg or exc}); {SETUP_HINT}",
                    pytrace=False)
    drv.set_page_load_timeout(60)
    yield drv
    drv.quit()


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    return tiny_real_report(tmp_path_factory)


def _local_path(url: str) -> Path | None:
    parts = urlsplit(url)
    if parts.scheme != "file":
        return None
    return Path(url2pathname(unquote(parts.path)))


def check_page(driver, index: Path, extra_plots: tuple[str, ...] = ()) -> tuple[list[str], dict]:
    """Open ``index`` from the file system; return (problems, facts about the page).

    ``extra_plots``: selectors of further figures the page must show loaded."""
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    driver.get_log("browser")  # drop whatever an earlier page left
    driver.get(index.resolve().as_uri())
    WebDriverWait(driver, 30).until(lambda d: d.execute_script(
        "return document.readyState === 'complete' && "
        "Array.from(document.images).every(i => i.complete)"))
    problems: list[str] = []
    facts: dict = {}

    rows = driver.find_elements(By.CSS_SELECTOR, "#metrics tr")
    data_rows = [r for r in rows if r.find_elements(By.TAG_NAME, "td")]
    facts["metrics_rows"] = len(data_rows)
    if not data_rows:
        problems.append("#metrics: no table rows with data")

    for sel in ("#front-plot", "#hv-plot", *extra_plots):
        width = driver.execute_script(
            "const i = document.querySelector(arguments[0]); return i ? i.naturalWidth : -1", sel)
        facts[sel] = width
        if width == -1:
            problems.append(f"{sel}: no such image on the page")
        elif not width:
            problems.append(f"{sel}: image did not load")

    facts["cards"] = driver.execute_script("return document.querySelectorAll('.card').length")
    if not facts["cards"]:
        problems.append("no .card on the page")
    card_images = driver.execute_script(
        "return Array.from(document.querySelectorAll('.card img'))"
        ".map(i => [i.getAttribute('src'), i.naturalWidth])")
    facts["card_images"] = len(card_images)
    for src, width in card_images:
        if not width:
            problems.append(f".card img {src!r}: image did not load")
    for src, width in driver.execute_script(
            "return Array.from(document.images).map(i => [i.getAttribute('src'), i.naturalWidth])"):
        if not width:
            problems.append(f"img {src!r}: image did not load")

    links = driver.execute_script(
        "return Array.from(document.querySelectorAll('a[href]'))"
        ".map(a => [a.getAttribute('href'), a.href])")
    facts["links"] = len(links)
    for raw, resolved in links:
        if raw.startswith("#"):
            continue
        path = _local_path(resolved)
        if path is None:
            problems.append(f"a href {raw!r}: not a local file ({resolved})")
        elif not path.is_file():
            problems.append(f"a href {raw!r}: {path} does not exist")

    log = driver.get_log("browser")
    facts["log"] = log
    for entry in log:
        if entry.get("level") == "SEVERE" or "Failed to load resource" in entry.get("message", ""):
            problems.append(f"browser log {entry.get('level')}: {entry.get('message')}")
    return problems, facts


def test_report_in_headless_chromium(driver, report, tmp_path):
    problems, facts = check_page(driver, report / "index.html")
    assert problems == [], "\n".join(problems)
    assert facts["metrics_rows"] >= 1 and facts["cards"] >= 1
    assert facts["#front-plot"] > 0 and facts["#hv-plot"] > 0
    assert facts["card_images"] == facts["cards"]  # one render per card
    assert driver.title.startswith("moghs report")

    shot = tmp_path / "report-screenshot.png"
    assert driver.save_screenshot(str(shot))
    with Image.open(shot) as img:
        assert img.size[0] >= WINDOW[0] // 2
        assert np.asarray(img.convert("L"), dtype=float).var() > 100.0, "blank screenshot"
    keep = os.environ.get("MOGHS_SCREENSHOT_DIR")
    if keep:
        Path(keep).mkdir(parents=True, exist_ok=True)
        shutil.copyfile(shot, Path(keep) / "report-screenshot.png")


@pytest.mark.parametrize("m", [4, 6])
def test_many_objective_report_in_headless_chromium(driver, tmp_path_factory, m):
    """A 4- and a 6-objective mock experiment: scatter matrix, parallel coordinates and HV
    plots all load, and every objective has its column and card row."""
    from selenium.webdriver.common.by import By
    out = many_objective_report(tmp_path_factory, m)
    problems, facts = check_page(driver, out / "index.html", extra_plots=("#parallel-plot",))
    assert problems == [], "\n".join(problems)
    assert facts["#front-plot"] > 0 and facts["#parallel-plot"] > 0 and facts["#hv-plot"] > 0
    assert facts["metrics_rows"] == 2 and facts["cards"] >= 1
    assert facts["card_images"] == facts["cards"]
    heads = [th.text for th in driver.find_elements(By.CSS_SELECTOR, "#objectives th")]
    assert heads == ["front", "designs", *[f"best obj{i + 1}" for i in range(m)]]
    rows = driver.find_elements(By.CSS_SELECTOR, ".card.pareto table")[0].find_elements(
        By.TAG_NAME, "tr")
    assert [r.find_elements(By.TAG_NAME, "td")[0].text for r in rows] == [
        f"obj{i + 1}" for i in range(m)]
    # the figures are shown at a readable size, not collapsed
    for sel in ("#front-plot", "#parallel-plot"):
        width = driver.execute_script(
            "return document.querySelector(arguments[0]).getBoundingClientRect().width", sel)
        assert width > 300, (sel, width)


def test_checker_reports_a_broken_report(driver, report, tmp_path):
    broken = tmp_path / "broken"
    shutil.copytree(report, broken)
    page = (broken / "index.html").read_text()
    assert "</body>" in page
    page = page.replace("</body>", '<img src="missing.png" alt="gone"><a href="designs/none.xml">x</a>'
                                   '<script>console.error("deliberate console error")</script></body>')
    (broken / "index.html").write_text(page)
    # a card whose render was lost
    still = next((broken / "designs").glob("*/design.png"))
    still.unlink()

    problems, facts = check_page(driver, broken / "index.html")
    text = "\n".join(problems)
    assert "img 'missing.png': image did not load" in text, text
    assert f"'designs/{still.parent.name}/design.png': image did not load" in text, text
    assert "a href 'designs/none.xml'" in text and "does not exist" in text, text
    assert "Failed to load resource" in text, text  # the failed loads are in the browser log
    assert "deliberate console error" in text, text  # and so are console errors
    # the intact parts are still found intact
    assert facts["#front-plot"] > 0 and facts["metrics_rows"] >= 1

    # no metrics table, no plots, no cards: each is reported
    (broken / "index.html").write_text("<!DOCTYPE html><html><head><link rel='icon' href='data:,'>"
                                       "</head><body><p>empty</p></body></html>")
    problems, _ = check_page(driver, broken / "index.html")
    assert problems == ["#metrics: no table rows with data", "#front-plot: no such image on the page",
                        "#hv-plot: no such image on the page", "no .card on the page"], problems


def test_missing_browser_fails_with_the_setup_hint(monkeypatch, tmp_path):
    names = browser_paths_or_fail.__globals__
    monkeypatch.delenv("MOGHS_SKIP_BROWSER", raising=False)
    monkeypatch.setitem(names, "CHROMIUM", tmp_path / "chromium")
    with pytest.raises(pytest.fail.Exception, match=r"chromium.*scripts/setup\.sh --dev"):
        browser_paths_or_fail()
    monkeypatch.setitem(names, "CHROMIUM", CHROMIUM)
    monkeypatch.setitem(names, "CHROMEDRIVER", tmp_path / "chromedriver")
    with pytest.raises(pytest.fail.Exception, match=r"chromedriver.*scripts/setup\.sh --dev"):
        browser_paths_or_fail()
    monkeypatch.setenv("MOGHS_SKIP_BROWSER", "1")
    with pytest.raises(pytest.skip.Exception, match="MOGHS_SKIP_BROWSER=1"):
        browser_paths_or_fail()
