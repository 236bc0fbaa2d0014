"""The page in real headless Chromium (Debian's chromium + chromium-driver, driven by Selenium).

Phone (390x844) and desktop (1280x800) viewports: live values change as a
synthetic recording runs, Start and Stop work, and every field the page
shows is one the published JSON schema has.  Skips with a message where
Chromium, its driver or Selenium is missing (``.ci/run`` installs them).
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import pytest
from serve_fixtures import TOKEN, LiveRecording, get_json, http, schema_has

CHROMIUM = os.environ.get("EDGE_CHROMIUM", "/usr/bin/chromium")
CHROMEDRIVER = os.environ.get("EDGE_CHROMEDRIVER", "/usr/bin/chromedriver")
FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--disable-dev-shm-usage")
VIEWPORTS = {"phone": (390, 844), "desktop": (1280, 800)}
SHOTS = os.environ.get("EDGE_SCREENSHOTS")  # a folder: save each viewport's screenshot there

webdriver = pytest.importorskip("selenium.webdriver", reason="selenium is not installed "
                                "(pip install '.[test]')")
if not (os.access(CHROMIUM, os.X_OK) and os.access(CHROMEDRIVER, os.X_OK)):
    pytest.skip(f"Chromium or its driver is missing ({CHROMIUM}, {CHROMEDRIVER}); install the "
                "Debian packages chromium and chromium-driver", allow_module_level=True)

from selenium.webdriver.common.by import By  # noqa: E402
from selenium.webdriver.support.ui import WebDriverWait  # noqa: E402


@pytest.fixture
def browser_factory():
    drivers, profiles = [], []

    def make(width, height):
        os.environ.setdefault("SE_OFFLINE", "true")   # Selenium Manager downloads nothing
        profile = tempfile.mkdtemp(prefix="edge-chromium-")
        profiles.append(profile)
        options = webdriver.ChromeOptions()
        options.binary_location = CHROMIUM
        for flag in FLAGS:
            options.add_argument(flag)
        options.add_argument(f"--user-data-dir={profile}")
        options.add_argument(f"--window-size={width},{height}")
        driver = webdriver.Chrome(options=options, service=webdriver.ChromeService(CHROMEDRIVER))
        # headless windows are at least 500 px wide: the viewport is emulated, as DevTools does
        driver.execute_cdp_cmd("Emulation.setDeviceMetricsOverride", {
            "width": width, "height": height, "deviceScaleFactor": 2 if width < 600 else 1,
            "mobile": width < 600})
        driver.set_page_load_timeout(20)
        driver.set_script_timeout(20)
        drivers.append(driver)
        return driver

    yield make
    for d in drivers:
        d.quit()
    for p in profiles:
        shutil.rmtree(p, ignore_errors=True)


def text(driver, field):
    return driver.find_element(By.CSS_SELECTOR, f'[data-field="{field}"]').text


@pytest.mark.parametrize("viewport", list(VIEWPORTS))
def test_the_page_follows_a_recording_and_starts_and_stops_it(tmp_path, browser_factory, viewport):
    width, height = VIEWPORTS[viewport]
    with LiveRecording(tmp_path, fps=25.0) as rec:
        driver = browser_factory(width, height)
        wait = WebDriverWait(driver, 20, poll_frequency=0.1)
        driver.get(f"{rec.base}/?token={TOKEN}")
        wait.until(lambda d: d.find_element(By.ID, "link").text == "live")
        assert driver.execute_script("return window.innerWidth") == width
        wait.until(lambda d: text(d, "surveyor.state") == "waiting")
        assert not driver.find_element(By.ID, "wearer").is_displayed()

        driver.find_element(By.ID, "start").click()
        wait.until(lambda d: text(d, "surveyor.state") == "recording")
        frames = [int(wait.until(lambda d: text(d, "surveyor.frames").isdigit() and text(d, "surveyor.frames")))]
        wait.until(lambda d: text(d, "surveyor.frames").isdigit() and int(text(d, "surveyor.frames")) > frames[0] + 10)
        wait.until(lambda d: d.execute_script(
            "const i = document.getElementById('thumb'); return i.complete && i.naturalWidth > 0"))
        assert text(driver, "surveyor.pass_name").startswith("C1_")
        assert text(driver, "surveyor.ntp").startswith("NTP")
        assert text(driver, "surveyor.disk_free_bytes").endswith("GB")
        button = driver.find_element(By.ID, "start")
        assert button.size["width"] >= 80 and button.size["height"] >= 40   # a thumb can hit it
        assert driver.execute_script("return document.documentElement.scrollWidth") <= width

        driver.find_element(By.ID, "mark").click()
        wait.until(lambda d: text(d, "surveyor.marks") == "1")
        if SHOTS:
            Path(SHOTS).mkdir(parents=True, exist_ok=True)
            driver.execute_script("window.scrollTo(0, 0)")
            driver.save_screenshot(str(Path(SHOTS) / f"serve_{viewport}.png"))
        driver.find_element(By.ID, "stop").click()
        wait.until(lambda d: text(d, "surveyor.passes") == "1")
        assert text(driver, "surveyor.state") == "waiting"

        # the page's expectations against the schema the server publishes
        schema = get_json(rec.base + "/api/schema")[1]
        fields = driver.execute_script(
            "return [...document.querySelectorAll('[data-field]')].map(e => e.dataset.field)"
            ".concat(document.body.dataset.uses.split(' '))")
        assert fields and not [f for f in fields if not schema_has(schema, f)]

        # the same page without its token is refused
        assert http("GET", rec.base + "/", token=None)[0] == 401
        driver.get(f"{rec.base}/api/state")
        assert "needs its token" in driver.find_element(By.TAG_NAME, "body").text
    assert rec.error is None and len(rec.passes) == 1


def test_the_helper_sees_the_wearer_move_along_the_strip(browser_factory):
    import threading
    import time

    from edge.localize.pipeline import Estimate
    from edge.serve.panels import WearerPanel
    from edge.serve.server import PanelServer
    from edge.serve.state import LiveState
    from edge.speech.service import Said

    state = LiveState("localize")
    panel = WearerPanel(state, {"C3": "corridor 3"}, {"C3": 40.0})
    stop = threading.Event()

    def walk():
        frame = 0
        while not stop.wait(0.05):
            pos = min(40.0, 0.25 * frame)
            panel.estimate(Estimate(frame, time.monotonic(), "C3", pos, 1.4, True, 0.9, "C3", pos, 1.0, 0.01),
                           faults=["camera_stopped"] if frame > 60 else [])
            if frame % 40 == 0:
                panel.said(Said(time.monotonic(), "position", f"corridor 3, {round(pos)} metres", frame, None, None))
            frame += 1

    asked = []

    def ask(what):
        asked.append(what)
        return {"answer": what, "text": "corridor 3, 12 metres, within 1 metre"}

    with PanelServer(state, "127.0.0.1", 0, TOKEN, ask=ask) as server:
        t = threading.Thread(target=walk, daemon=True)
        t.start()
        try:
            driver = browser_factory(*VIEWPORTS["phone"])
            wait = WebDriverWait(driver, 20, poll_frequency=0.1)
            driver.get(f"http://127.0.0.1:{server.port}/?token={TOKEN}")
            wait.until(lambda d: text(d, "wearer.route_name") == "corridor 3")
            assert not driver.find_element(By.ID, "surveyor").is_displayed()
            left = driver.execute_script("return document.getElementById('marker').style.left")
            wait.until(lambda d: d.execute_script("return document.getElementById('marker').style.left") != left)
            wait.until(lambda d: text(d, "wearer.faults") == "camera stopped")
            assert text(d := driver, "wearer.certainty") == "within 1 metre"
            assert text(d, "wearer.last_spoken.text").startswith("corridor 3, ")
            driver.find_element(By.ID, "ask").click()
            wait.until(lambda d: asked == ["where"])
            if SHOTS:
                driver.save_screenshot(str(Path(SHOTS) / "serve_wearer_phone.png"))
        finally:
            stop.set()
            t.join(timeout=5)
