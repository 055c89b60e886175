"""Screenshots of a `gapsim report` folder for docs/viewer.md, in headless Chromium.

    python scripts/report_screenshots.py REPORT_DIR SCENARIO_NAME FRAME OUT_PREFIX

writes OUT_PREFIX-index.png (the index page) and OUT_PREFIX-player.png (SCENARIO_NAME's
page played to FRAME).
"""

import shutil
import sys
from pathlib import Path

from playwright.sync_api import sync_playwright


def main() -> None:
    report, scenario, frame, prefix = Path(sys.argv[1]), sys.argv[2], int(sys.argv[3]), sys.argv[4]
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=shutil.which("chromium"), args=["--no-sandbox"])
        page = browser.new_page(viewport={"width": 1400, "height": 900})
        page.goto((report / "index.html").as_uri())
        page.screenshot(path=f"{prefix}-index.png")
        page.goto((report / "scenarios" / f"{scenario}.html").as_uri())
        page.locator("#frame").fill(str(frame))
        page.locator("#frame").dispatch_event("input")
        page.screenshot(path=f"{prefix}-player.png", full_page=True)
        browser.close()


if __name__ == "__main__":
    main()
