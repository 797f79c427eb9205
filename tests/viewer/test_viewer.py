"""The viewer and the API pages in a real Chromium: the example plays with the figure following the audio
clock, nothing is fetched from outside the machine, errors show the problem's detail, keys are asked for,
jobs' results and a live session from the (fake) microphone play, and /docs and /redoc render offline."""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

import httpx
import pytest

from app.settings import DEFAULT_MODEL_STORE
from tests.api.conftest import REPO, Server
from tests.viewer.conftest import make_browser, requested_urls, screenshot

VIEWER = "const v = window.gestureViewer; return v && "


def wait_until(driver: Any, script: str, timeout: float = 30.0) -> Any:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = driver.execute_script(script)
        if value:
            return value
        time.sleep(0.1)
    raise AssertionError(f"not true after {timeout} s: {script}")


def _local_only(urls: set[str], server: Server) -> None:
    outside = [u for u in urls if not (u.startswith(server.url + "/") or u.startswith(("blob:", "data:")))]
    assert not outside, outside


def test_the_example_plays_with_the_figure_on_the_audio_clock(browser: Any, viewer_server: Server,
                                                              tmp_path: Path) -> None:
    from selenium.webdriver.common.by import By

    browser.get(viewer_server.url + "/")
    wait_until(browser, "return document.getElementById('model').options.length > 0")
    browser.find_element(By.ID, "example").click()
    wait_until(browser, VIEWER + "v.playing && v.audioTime > 0.3")
    first = browser.execute_script(VIEWER + "[v.time, v.audioTime, v.bonePosition('RightHand'), v.words]")
    time.sleep(1.5)
    second = browser.execute_script(VIEWER + "[v.time, v.audioTime, v.bonePosition('RightHand')]")
    for animation, audio in (first[:2], second[:2]):
        assert abs(animation - audio) < 0.15  # the figure is where the audio is
    assert second[1] - first[1] > 1.0  # the audio really plays, and the animation with it
    assert max(abs(a - b) for a, b in zip(first[2], second[2])) > 0.05  # the hand moved
    assert first[3][:3] == ["hello", "and", "welcome"]  # the transcript's words under the timeline
    assert browser.find_element(By.ID, "fact-seed").text.isdigit()
    assert "textgrid" in browser.find_element(By.ID, "fact-transcript").text
    assert browser.find_element(By.ID, "download-bvh").get_attribute("href").startswith("blob:")
    screenshot(browser, "viewer.png", tmp_path)
    _local_only(requested_urls(browser), viewer_server)


def test_seeking_moves_the_figure_to_that_moment(browser: Any, viewer_server: Server) -> None:
    from selenium.webdriver.common.by import By

    browser.get(viewer_server.url + "/")
    wait_until(browser, "return document.getElementById('model').options.length > 0")
    browser.find_element(By.ID, "seed").send_keys("7")
    browser.find_element(By.ID, "example").click()
    wait_until(browser, VIEWER + "v.playing && v.audioTime > 0.2")
    browser.find_element(By.ID, "play").click()  # pause
    browser.execute_script("const s = document.getElementById('scrub'); s.value = 5; s.dispatchEvent(new Event('input'))")
    time.sleep(0.5)
    animation, audio = browser.execute_script(VIEWER + "[v.time, v.audioTime]")
    assert abs(audio - 5.0) < 0.05 and abs(animation - 5.0) < 0.1
    assert browser.find_element(By.ID, "fact-seed").text == "7"


def test_errors_show_the_problem_detail(browser: Any, viewer_server: Server, tmp_path: Path) -> None:
    from selenium.webdriver.common.by import By

    junk = tmp_path / "not-audio.wav"
    junk.write_bytes(b"this is not a WAV file at all")
    browser.get(viewer_server.url + "/")
    wait_until(browser, "return document.getElementById('model').options.length > 0")
    browser.find_element(By.ID, "audio").send_keys(str(junk))
    browser.find_element(By.ID, "generate").click()
    message = wait_until(browser, "const e = document.getElementById('error'); return !e.hidden && e.textContent")
    assert "WAV" in message and "could not be used" in message  # the problem's title and detail


def test_a_jobs_results_play(browser: Any, viewer_server: Server) -> None:
    from selenium.webdriver.common.by import By

    audio = (REPO / "examples" / "speech.wav").read_bytes()
    job = httpx.post(viewer_server.url + "/v1/jobs", params={"format": "bvh", "seed": 3},
                     files=[("audio", ("take.wav", audio, "audio/wav"))]).json()
    deadline = time.monotonic() + 60
    while httpx.get(f"{viewer_server.url}/v1/jobs/{job['id']}").json()["status"] != "succeeded":
        assert time.monotonic() < deadline
        time.sleep(0.2)
    browser.get(viewer_server.url + "/")
    browser.find_element(By.ID, "job-id").send_keys(job["id"])
    browser.find_element(By.ID, "load-job").click()
    wait_until(browser, "return document.querySelector('#job-items button')").click()
    wait_until(browser, VIEWER + "v.playing && v.time > 0.5")
    assert "take" in browser.find_element(By.ID, "status").text


def test_a_live_session_from_the_microphone_moves_the_figure(browser: Any, viewer_server: Server) -> None:
    """Chromium's fake microphone (a tone) streams to WS /v1/live; frames arrive and move the bones."""
    from selenium.webdriver.common.by import By

    browser.get(viewer_server.url + "/")
    wait_until(browser, "return document.getElementById('model').options.length > 0")
    browser.find_element(By.ID, "live").click()
    wait_until(browser, "return /^[0-9]+ at/.test(document.getElementById('fact-frames').textContent)", 30)
    before = browser.execute_script(VIEWER + "v.bonePosition('LeftHand')")
    wait_until(browser, "return parseInt(document.getElementById('fact-frames').textContent) > 30", 30)
    after = browser.execute_script(VIEWER + "v.bonePosition('LeftHand')")
    assert max(abs(a - b) for a, b in zip(before, after)) > 0.01
    browser.find_element(By.ID, "live").click()  # stop: the session ends cleanly
    wait_until(browser, "return document.getElementById('status').textContent.includes('ended')", 30)
    assert browser.find_element(By.ID, "error").get_attribute("hidden")
    said = [e["message"] for e in browser.get_log("browser") if e["level"] in ("WARNING", "SEVERE")]
    assert said == []  # no deprecated audio API (ScriptProcessorNode) and no errors


@pytest.mark.parametrize("page, operations", [("/docs", ".opblock"), ("/redoc", "[data-section-id^='operation/']")])
def test_the_api_pages_render_with_local_assets_only(browser: Any, viewer_server: Server, tmp_path: Path,
                                                     page: str, operations: str) -> None:
    browser.get(viewer_server.url + page)
    count = wait_until(browser, f"return document.querySelectorAll(\"{operations}\").length >= 15 && "
                                f"document.querySelectorAll(\"{operations}\").length")
    assert count >= 15  # every operation of the API is listed
    if page == "/docs":
        screenshot(browser, "docs.png", tmp_path)
    _local_only(requested_urls(browser), viewer_server)


def test_with_api_keys_the_viewer_asks_for_one(tmp_path: Path) -> None:
    from selenium.webdriver.common.by import By

    srv = Server([sys.executable, "-m", "app", "--port", "{port}", "--model-store", str(DEFAULT_MODEL_STORE)],
                 {"GESTURE_DATA_DIR": str(tmp_path), "GESTURE_API_KEYS": "sesame"}, cwd=REPO)
    driver = make_browser()
    try:
        srv.wait_ready(60)
        driver.get(srv.url + "/")
        wait_until(driver, "return !document.getElementById('key-section').hidden")
        assert driver.find_element(By.ID, "error").text.startswith("This service needs an API key: paste it")
        driver.find_element(By.ID, "api-key").send_keys("wrong")
        driver.find_element(By.ID, "save-key").click()
        wait_until(driver, "return document.getElementById('error').textContent.includes('not valid')")  # the refusal, now
        field = driver.find_element(By.ID, "api-key")
        field.clear()
        field.send_keys("sesame")
        driver.find_element(By.ID, "save-key").click()
        wait_until(driver, "return document.getElementById('model').options.length > 0")
        driver.find_element(By.ID, "example").click()
        wait_until(driver, VIEWER + "v.playing && v.time > 0.3")
    finally:
        driver.quit()
        srv.stop()
