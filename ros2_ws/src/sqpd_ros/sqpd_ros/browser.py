"""A headless browser's screenshot of a web page: how the tests and ``sqpd demo --screenshot``
look at live_view's viewer the way a person would.

Debian's ``chromium`` and ``chromium-driver`` (installed by ``make setup`` on Debian) driven by
selenium; the viewer draws with WebGL on chromium's software rasterizer (SwiftShader), so no
GPU or display is needed. Runs as ``python -m sqpd_ros.browser URL PNG [--wait S]``.
"""

from __future__ import annotations

import argparse
import shutil
import time
from pathlib import Path

#: Where Debian installs the browser and its WebDriver.
CHROMIUM = "/usr/bin/chromium"
CHROMEDRIVER = "/usr/bin/chromedriver"
#: Browser window [px]: width, height.
WINDOW = (1280, 800)
#: Chromium flags: headless, no sandbox (runs as root in containers and CI), WebGL on the
#: software rasterizer.
FLAGS = ("--headless=new", "--no-sandbox", "--use-angle=swiftshader",
         "--enable-unsafe-swiftshader", "--disable-dev-shm-usage")


def browser_missing() -> str | None:
    """Why no screenshot can be taken here (what is not installed), or None."""
    for path in (CHROMIUM, CHROMEDRIVER):
        if shutil.which(path) is None:
            return f"{path} is not installed (Debian: apt-get install chromium chromium-driver)"
    try:
        import selenium  # noqa: F401
    except ImportError:
        return "selenium is not installed (pip install -r requirements/python.txt)"
    return None


def screenshot(url: str, path: Path, wait_s: float, window: tuple[int, int] = WINDOW) -> Path:
    """Open ``url`` in headless chromium, wait ``wait_s`` [s] for it to draw, save a PNG.

    Raises:
        RuntimeError: the browser is not installed, or it could not load the page.
    """
    missing = browser_missing()
    if missing:
        raise RuntimeError(missing)
    from selenium import webdriver
    from selenium.common.exceptions import WebDriverException
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    for flag in (*FLAGS, f"--window-size={window[0]},{window[1]}"):
        options.add_argument(flag)
    options.binary_location = CHROMIUM
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        driver = webdriver.Chrome(options=options, service=Service(CHROMEDRIVER))
    except WebDriverException as err:
        raise RuntimeError(f"chromium did not start: {err.msg}") from None
    try:
        driver.get(url)
        time.sleep(wait_s)
        if not driver.save_screenshot(str(path)):
            raise RuntimeError(f"chromium could not write {path}")
    except WebDriverException as err:
        raise RuntimeError(f"chromium could not show {url}: {err.msg}") from None
    finally:
        driver.quit()
    return path


def main() -> None:
    p = argparse.ArgumentParser(prog="python -m sqpd_ros.browser",
                                description="Screenshot of a web page by headless chromium.")
    p.add_argument("url")
    p.add_argument("png", type=Path)
    p.add_argument("--wait", type=float, default=20.0,
                   help="seconds to let the page draw before the shot (default 20)")
    args = p.parse_args()
    try:
        screenshot(args.url, args.png, args.wait)
    except RuntimeError as err:
        raise SystemExit(f"screenshot: {err}") from None
    print(args.png)


if __name__ == "__main__":
    main()
