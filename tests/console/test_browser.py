"""The console in a real browser: Debian's chromium, headless, driven by Playwright."""

from __future__ import annotations

import os
from pathlib import Path

import httpx
import pytest

from tests.support import wait_until

pytestmark = pytest.mark.browser

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]
ARTIFACTS = Path(__file__).resolve().parents[2] / "test-artifacts"


@pytest.fixture(scope="module")
def browser():
    if not os.path.exists(CHROMIUM):
        pytest.skip("chromium is not installed (apt-get install chromium)")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        yield b
        b.close()


def open_page(browser, url: str, width: int, height: int):
    page = browser.new_page(viewport={"width": width, "height": height})
    errors: list[str] = []
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(url)
    return page, errors


def api_state(s) -> dict:
    return httpx.get(s.url + "api/state").json()


def test_console_drives_the_robot(serve, browser):
    s = serve()
    page, errors = open_page(browser, s.url, 1440, 900)
    page.wait_for_function("document.getElementById('chip-link').textContent === 'connected'")
    page.keyboard.press("KeyW")  # Forward
    page.wait_for_function("document.getElementById('pref-value').textContent === 'Forward'")
    assert wait_until(lambda: api_state(s)["preference"] == "F")
    assert wait_until(lambda: api_state(s)["chosen"]["v"] > 0)
    # the camera image changes while the robot drives
    cam = page.locator("#camera")
    first = cam.screenshot()
    page.wait_for_timeout(700)
    assert cam.screenshot() != first
    # a button changes the preference shown and the one the controller uses
    page.click("#btn-L")
    page.wait_for_function("document.getElementById('pref-value').textContent === 'Left'")
    assert wait_until(lambda: api_state(s)["preference"] == "L")
    page.keyboard.press("KeyD")
    page.wait_for_function("document.getElementById('pref-value').textContent === 'Right'")
    assert wait_until(lambda: api_state(s)["preference"] == "R")
    page.keyboard.press("KeyW")
    page.wait_for_timeout(3000)  # let the plots and the map fill a little
    ARTIFACTS.mkdir(exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / "console-desktop.png"), full_page=True)
    # Stop halts the rover
    page.click("#btn-S")
    assert wait_until(lambda: api_state(s)["preference"] == "S")
    assert wait_until(lambda: api_state(s)["chosen"] == {"v": 0.0, "omega": 0.0})
    before = api_state(s)
    assert wait_until(lambda: api_state(s)["step"] >= before["step"] + 2)
    after = api_state(s)
    assert after["pose"] == before["next_pose"] == after["next_pose"]  # standing still
    page.screenshot(path=str(ARTIFACTS / "console-stopped.png"), full_page=True)
    assert errors == []
    page.close()


def test_headset_view(serve, browser):
    s = serve()
    page, errors = open_page(browser, s.url + "headset", 1280, 720)
    page.wait_for_function("document.getElementById('link').textContent === 'LIVE'")
    for pref in "LFSR":  # the big buttons are always visible: no hover needed
        assert page.locator(f"#btn-{pref}").is_visible()
    page.click("#btn-F")
    page.wait_for_function("document.getElementById('pref-label').textContent === 'Forward'")
    assert wait_until(lambda: api_state(s)["preference"] == "F")
    size = page.evaluate("getComputedStyle(document.getElementById('pref')).fontSize")
    assert float(size.rstrip("px")) >= 28  # large text
    page.wait_for_timeout(1500)
    ARTIFACTS.mkdir(exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / "console-headset.png"))
    assert errors == []
    page.close()


def test_narrow_viewport_has_no_horizontal_overflow(serve, browser):
    s = serve(control=False)
    page, errors = open_page(browser, s.url, 800, 1000)
    page.wait_for_function("document.getElementById('chip-link').textContent === 'connected'")
    overflow = page.evaluate("document.documentElement.scrollWidth - window.innerWidth")
    assert overflow <= 0
    assert errors == []
    page.close()


def test_console_lists_pooled_operators_and_the_veto(serve, browser):
    """--operators shared: two named link operators and the console session are pooled; the
    console lists each with preference, trust and weight, shows q(u|x), and names a veto."""
    import json

    from tests.support import connect

    s = serve(operators="shared", timeout_s=3.0)
    page, errors = open_page(browser, s.url, 1440, 1000)
    page.wait_for_function("document.getElementById('chip-link').textContent === 'connected'")
    a, b = connect(s.system.link.port), connect(s.system.link.port)
    try:
        def send(sock, pref: str, name: str) -> None:
            sock.sendall((json.dumps({"preference": pref, "operator": name}) + "\n").encode())

        for _ in range(3):
            send(a, "F", "ana")
            send(b, "L", "ben")
            page.wait_for_timeout(300)
        page.keyboard.press("KeyD")  # the console session: a third operator, Right
        page.wait_for_function(
            "document.querySelectorAll('#operators-body tr[data-operator]').length === 3")
        st = api_state(s)
        names = {o["name"] for o in st["operators"]}
        assert {"ana", "ben"} <= names and len(names) == 3
        assert abs(sum(o["weight"] for o in st["operators"]) - 1.0) < 1e-9
        assert len(st["q"]) == len(st["probs"]) > 0 and abs(sum(st["q"]) - 1) < 1e-3
        rows = page.locator("#operators-body tr[data-operator='ben'] td").all_text_contents()
        assert "Left" in rows[1] and rows[4].strip() == "0.33"
        assert page.locator("#q-max").text_content().startswith("max q =")
        ARTIFACTS.mkdir(exist_ok=True)
        page.screenshot(path=str(ARTIFACTS / "console-operators.png"), full_page=True)
        send(b, "S", "ben")  # a veto from anyone
        assert wait_until(lambda: api_state(s)["veto"] == ["ben"])
        assert wait_until(lambda: api_state(s)["chosen"] == {"v": 0.0, "omega": 0.0})
        page.wait_for_function(
            "document.getElementById('chip-driver').textContent.includes('Stop veto by ben')")
        assert page.locator("#operators-body tr.veto").count() == 1
    finally:
        a.close()
        b.close()
    assert errors == []
    page.close()


def test_console_shows_every_robot_and_switches_the_selection(serve, browser):
    s = serve(robots=3)
    page, errors = open_page(browser, s.url, 1440, 1000)
    page.wait_for_function("document.querySelectorAll('#robot-select button').length === 3")
    page.click("#robot-select button[data-robot='1']")
    assert wait_until(lambda: api_state(s)["selected"] == 1)
    page.wait_for_function(
        "document.querySelector('#robot-select button.active').dataset.robot === '1'")
    page.keyboard.press("KeyW")  # drives robot 1 now
    assert wait_until(lambda: s.system.robots[1].inbox.current().value == "F")
    assert s.system.robots[0].inbox.current().value == "S"
    page.wait_for_timeout(1500)
    ARTIFACTS.mkdir(exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / "console-robots.png"), full_page=True)
    assert errors == []
    page.close()
