"""A study's report.html (issue 29): one self-contained page that loads in a real headless browser (Debian's
chromium, driven through its chromedriver by selenium) with no console error and every figure present."""

from __future__ import annotations

import shutil

import pytest

from orchestrator.study import write

CHROMIUM, DRIVER = shutil.which("chromium"), shutil.which("chromedriver")


def test_the_report_holds_the_comparison_the_worst_points_and_their_replay_commands(law_study, tmp_path) -> None:
    s, points = law_study(5, (0.0, 2.25), never_at_rest=(4,))
    files = write.write_study(tmp_path, s, points, "nmtf run laws.toml")
    page = (tmp_path / "report.html").read_text()
    assert tmp_path / "report.html" in files
    assert page.count("<img ") == 3 and "src=\"data:image/png;base64," in page and "file:" not in page
    assert "controller.law=nmtf+" in page and "J/J_opt median" in page
    assert "nmtf run laws.toml --point 4" in page  # the point that never came to rest heads NMTF's worst
    assert "Machine and versions" in page and "puma-nmtf" in page


@pytest.mark.skipif(not (CHROMIUM and DRIVER), reason="needs Debian's chromium and chromium-driver (apt-get "
                    "install chromium chromium-driver; .ci/run installs them)")
def test_the_report_loads_in_headless_chromium_with_no_console_error_and_every_image(law_study, tmp_path) -> None:
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    s, points = law_study(5, (0.0, 2.25), never_at_rest=(4,))
    write.write_study(tmp_path, s, points, "nmtf run laws.toml")
    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for flag in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 f"--user-data-dir={tmp_path / 'profile'}"):
        options.add_argument(flag)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=Service(DRIVER), options=options)
    try:
        driver.get((tmp_path / "report.html").as_uri())
        images = driver.execute_script(
            "return Array.from(document.images).map(i => [i.complete, i.naturalWidth, i.alt])")
        errors = [e for e in driver.get_log("browser") if e["level"] == "SEVERE"]
        rows = driver.execute_script("return document.querySelectorAll('table')[0].rows.length")
    finally:
        driver.quit()
    assert errors == []
    assert len(images) == 3 and all(done and width > 100 for done, width, _ in images), images
    assert {alt for *_, alt in images} == {"laws_cdf.png", "laws_scatter.png", "laws_distribution.png"}
    assert rows == 3  # the comparison: a header and one row per law
