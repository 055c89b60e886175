"""`gapsim report` in a real browser: headless Chromium (Debian's package) driven by
Playwright. The index loads without console errors, has one row per scenario and sorts by a
clicked column; a scenario's page plays its run (the canvas after 20 frames differs from
the first) with its metric series beneath."""

import shutil
import subprocess
from pathlib import Path

import gapsim
import pytest
from gapsim import distributed
from playwright.sync_api import sync_playwright

TYPES = ("changing_lane", "starting_left_turn", "waiting_for_pedestrian_to_cross")


def chromium() -> str:
    path = shutil.which("chromium") or shutil.which("chromium-browser")
    assert path, "the report test needs Chromium: bash scripts/ensure-chromium.sh (apt-get install chromium)"
    return path


@pytest.fixture(scope="module")
def report(tmp_path_factory) -> Path:
    """A recorded LQR run of three scenarios and its report."""
    tmp = tmp_path_factory.mktemp("report")
    suite = gapsim.generate_suite("synth-train", seed=0, per_type=1)
    picks = [suite.scenario_types.index(t) for t in TYPES]
    suite.subset(picks).save(tmp / "three.bin")
    run = tmp / "run"
    gapsim_bin = distributed.gapsim_binary()
    for argv in (
        [gapsim_bin, "simulate", "--suite", str(tmp / "three.bin"), "--tracker", "lqr"]
        + ["--out", str(run), "--record", str(run / "record")],
        [gapsim_bin, "report", str(run)],
    ):
        done = subprocess.run(argv, capture_output=True, text=True)
        assert done.returncode == 0, done.stderr
    return run / "report"


@pytest.fixture(scope="module")
def browser():
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=chromium(), args=["--no-sandbox"])
        yield b
        b.close()


def open_page(browser, url: str):
    page = browser.new_page(viewport={"width": 1400, "height": 1000})
    errors: list[str] = []
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(url)
    return page, errors


def test_the_index_lists_and_sorts_every_scenario(report, browser):
    page, errors = open_page(browser, (report / "index.html").as_uri())
    rows = page.locator("#scenarios tbody tr")
    assert rows.count() == 3
    assert page.locator("#types tbody tr").count() == 3
    assert page.locator("#scenarios tbody a").count() == 3
    # sort by score, ascending then descending
    header = page.locator("#scenarios th", has_text="score").first
    header.click()
    up = [float(t) for t in page.locator("#scenarios tbody tr td:nth-child(3)").all_text_contents()]
    assert up == sorted(up)
    header.click()
    down = [float(t) for t in page.locator("#scenarios tbody tr td:nth-child(3)").all_text_contents()]
    assert down == sorted(up, reverse=True)
    assert errors == []
    page.close()


def test_a_scenario_page_plays_its_run(report, browser):
    page, errors = open_page(browser, (report / "index.html").as_uri())
    page.locator("#scenarios tbody a", has_text="changing_lane").click()
    page.wait_for_selector("canvas#view")
    assert "changing_lane" in page.title()
    view = page.locator("canvas#view")
    first = view.screenshot()
    assert page.locator("body").get_attribute("data-frame") == "0"
    page.click("#play")
    page.wait_for_function("Number(document.body.dataset.frame) >= 20", timeout=20_000)
    page.click("#play")  # pause
    frame = int(page.locator("body").get_attribute("data-frame"))
    assert frame >= 20
    assert page.locator("#frame").input_value() == str(frame)
    assert view.screenshot() != first
    # the speed, the tracking error and the eight metrics, each a plot
    assert page.locator("#series figure").count() == 10
    assert errors == []
    page.close()
