"""The viewer end to end in headless chromium: serve (emulated Kinect) → kinectd view → page."""

from __future__ import annotations

import json
import time
import urllib.request

from playwright.sync_api import Page

from .conftest import Stack, wait_for_line


def drawn(page: Page) -> int:
    return page.evaluate("viewerStats.drawn")


def test_frames_render_and_keep_updating_on_depth_and_ir(stack: Stack, page: Page):
    page.goto(stack.url)
    page.wait_for_function("viewerStats.drawn >= 10", timeout=60_000)
    first = page.evaluate("viewerStats.lastMeta")
    assert first["stream"] == "depth" and first["units"] == "disparity" and (first["w"], first["h"]) == (640, 480)
    page.wait_for_function(f"viewerStats.lastMeta.seq > {first['seq'] + 10}", timeout=30_000)
    # the image on the canvas is the colour-mapped depth: not one flat colour
    spread = page.evaluate("""() => {
        const d = document.getElementById('view').getContext('2d').getImageData(0, 0, 640, 480).data;
        let lo = 255, hi = 0; for (let i = 0; i < d.length; i += 4 * 97) { lo = Math.min(lo, d[i]); hi = Math.max(hi, d[i]); }
        return hi - lo; }""")
    assert spread > 100
    page.wait_for_function("document.getElementById('device').textContent.includes('streaming')", timeout=30_000)

    page.select_option("#stream", "ir")
    page.wait_for_function("viewerStats.lastMeta.stream === 'ir'", timeout=30_000)
    ir = page.evaluate("viewerStats.lastMeta")
    assert ir["units"] == "ir10" and ir["h"] in (480, 488)
    page.wait_for_function(f"viewerStats.lastMeta.seq > {ir['seq'] + 5}", timeout=30_000)


def test_a_control_call_with_a_bad_value_shows_the_services_error_and_a_good_one_clears_it(stack: Stack, page: Page):
    page.goto(stack.url)
    page.wait_for_function("viewerStats.drawn >= 1", timeout=60_000)
    page.evaluate("kinectdSend({type: 'control', verb: 'tilt', request: {degrees: 99}})")
    page.wait_for_function("document.getElementById('error').textContent !== ''", timeout=15_000)
    error = page.text_content("#error")
    assert error.startswith("tilt:") and "-27" in error and "99" in error

    page.evaluate("kinectdSend({type: 'control', verb: 'led', request: {color: 'purple'}})")
    page.wait_for_function("document.getElementById('error').textContent.startsWith('led:')", timeout=15_000)
    assert "purple" in page.text_content("#error")

    page.fill("#tilt", "10")  # the slider and its button: a good value
    page.click("#tilt-go")
    page.wait_for_function("document.getElementById('error').textContent === ''", timeout=15_000)
    reply = page.evaluate("viewerStats.replies.filter(r => r.type === 'control_reply').at(-1)")
    assert reply["verb"] == "tilt" and reply["ok"] is True
    page.select_option("#led", "red")
    page.click("#led-go")
    page.wait_for_function("viewerStats.replies.filter(r => r.type === 'control_reply').at(-1).verb === 'led'",
                           timeout=15_000)
    assert page.evaluate("viewerStats.replies.at(-1).ok") is True
    # the service took them: its status shows the motor moving to / at 10°
    page.wait_for_function("document.getElementById('service').textContent.includes('10.0°') || "
                           "document.getElementById('service').textContent.includes('moving')", timeout=30_000)


def test_the_page_keeps_working_after_the_service_restarts(stack: Stack, page: Page):
    page.goto(stack.url)
    # far enough into the old service's numbering that the new one's first seconds are all below it
    page.wait_for_function("viewerStats.drawn >= 5 && viewerStats.lastMeta.seq >= 150", timeout=60_000)
    before = page.evaluate("viewerStats.lastMeta.seq")
    assert stack.serve.interrupt() == 0
    stack.serve = stack.start_serve()
    wait_for_line(stack.serve, r"(streaming)")
    # the new service numbers its frames from 0 again: frames with a small seq mean it is the new one
    page.wait_for_function(f"viewerStats.lastMeta.seq < {before} && viewerStats.drawn > 0", timeout=60_000)
    seq = page.evaluate("viewerStats.lastMeta.seq")
    page.wait_for_function(f"viewerStats.lastMeta.seq > {seq + 5}", timeout=30_000)
    assert page.evaluate("viewerStats.connects") == 1  # the same WebSocket: only the service went away
    page.evaluate("kinectdSend({type: 'control', verb: 'tilt', request: {degrees: 99}})")
    page.wait_for_function("document.getElementById('error').textContent.startsWith('tilt:')", timeout=15_000)


def test_the_state_api_reports_the_service_and_the_browsers(stack: Stack, page: Page):
    page.goto(stack.url)
    page.wait_for_function("viewerStats.drawn >= 3", timeout=60_000)
    deadline = time.monotonic() + 30
    while True:  # the service's status comes once a second, maybe after the first frames
        with urllib.request.urlopen(stack.url + "api/state", timeout=10) as answer:
            state = json.load(answer)
        if state.get("status") is not None or time.monotonic() > deadline:
            break
        time.sleep(0.2)
    assert state["clients"] == 1 and state["sent_frames"] >= 3 and state["serial"]
    assert state["status"]["state"] == "streaming"
