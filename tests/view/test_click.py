"""Click to follow, end to end: serve (emulated person walking) → clusters worker → tracker → kinectd
view → chromium. The click must reach the tracker and come back on ``kinect/<dev>/target``."""

from __future__ import annotations

import time
from collections.abc import Iterator

import pytest
from playwright.sync_api import Page

from tests.service.procs import Collector, client, processes, wait_for_service

from .conftest import Stack

# a track is the walking person when its box is person-shaped and person-sized at 3 m
PERSON = "t => (t.bbox[3] - t.bbox[1]) > 200 && (t.bbox[3] - t.bbox[1]) > 2.5 * (t.bbox[2] - t.bbox[0])"
# ... and well inside the view
PERSON_INSIDE = f"t => ({PERSON})(t) && t.bbox[0] > 120 && t.bbox[2] < 520"

# every text the target line shows from now on (it is redrawn four times a second)
RECORD_TARGET_JS = """() => {
    window.targetTexts = [];
    const line = document.getElementById('target');
    new MutationObserver(() => targetTexts.push(line.textContent))
        .observe(line, {childList: true, characterData: true, subtree: true});
}"""


@pytest.fixture
def tracked() -> Iterator[Stack]:
    with processes() as started:
        stack = Stack(started, "walk")
        stack.start("worker", "clusters", "--id", "w0")
        tracker = stack.start("tracker")
        yield stack
        print("--- view:", stack.view.output, "--- tracker:", tracker.output, sep="\n")  # shown when a test fails


CLICK_JS = """([where, pick]) => {
    // in one task, so the frame on screen cannot change between choosing the pixel and clicking it
    const canvas = document.getElementById('view');
    const meta = viewerStats.lastMeta;
    // the person: on its mask, near its chest (its cluster's centroid column at 30 % of its height);
    // the overlay's tracks and clusters are of the same frame
    const [u, v] = where === 'person' ? (() => { const b = meta.tracks.find(eval(pick)).bbox;
        const c = meta.clusters.find(c => c.bbox.every((x, i) => x === b[i]));
        // the centre of the set mask32 cell nearest to the chest (the cell the server will test)
        const bits = Array.from(atob(c.mask32), (ch) => ch.charCodeAt(0));
        const cw = (b[2] - b[0]) / 32, ch = (b[3] - b[1]) / 32;
        const [cu, cv] = [c.centroid_px[0], b[1] + 0.3 * (b[3] - b[1])];
        let best = null, bestD = Infinity;
        for (let r = 0; r < 32; r++) for (let q = 0; q < 32; q++) {
          if (!((bits[(r * 32 + q) >> 3] >> (7 - ((r * 32 + q) & 7))) & 1)) continue;
          const u = b[0] + (q + 0.5) * cw, v = b[1] + (r + 0.5) * ch, d = Math.hypot(u - cu, v - cv);
          if (d < bestD) { best = [u, v]; bestD = d; }
        }
        return best; })() : where;
    const r = canvas.getBoundingClientRect();
    canvas.dispatchEvent(new MouseEvent('click', {bubbles: true, clientX: r.left + (u + 0.5) * r.width / canvas.width,
                                                  clientY: r.top + (v + 0.5) * r.height / canvas.height}));
    return {seq: meta.seq, pixel: [u, v], track: where === 'person' ? meta.tracks.find(eval(pick)) : null};
}"""


def click(page: Page, where):
    """Click the person (its chest) or image pixel ``where`` on the frame on screen."""
    return page.evaluate(CLICK_JS, [where, PERSON])


def wait_for(condition, timeout: float, what: str):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(0.1)
    raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")


def test_clicking_a_person_makes_its_track_the_target_and_clicking_background_clears_it(tracked: Stack, page: Page):
    session = client(tracked.endpoint)
    try:
        keys = wait_for_service(session)
        targets = Collector(session, keys.target)
        page.goto(tracked.url)
        # a person well inside the view, so that it is still in sight when the selection comes back
        page.wait_for_function(f"viewerStats.lastMeta && viewerStats.lastMeta.tracks.some({PERSON_INSIDE})",
                               timeout=120_000)
        page.evaluate(RECORD_TARGET_JS)

        # click the person on the frame on screen (the person keeps walking)
        before = len(page.evaluate("viewerStats.replies"))
        clicked_at = time.monotonic()
        clicked = click(page, "person")
        person = clicked["track"]
        page.wait_for_function(f"viewerStats.replies.length > {before} && viewerStats.selected !== null", timeout=30_000)
        selected = page.evaluate("viewerStats.selected")
        assert selected["ok"] is True, selected
        assert selected["seq"] == clicked["seq"]  # resolved against the frame the click was made on
        assert selected["request"] == {"track": person["id"]}, (selected, clicked)
        assert selected["reply"]["track"] == person["id"]
        # on Zenoh: kinect/<dev>/target names that track first, with a 3-D position about 3 m away (the
        # walker's line); later targets may be the track it continues as (a fragment's whole, a re-found id)
        named = wait_for(lambda: [t for t in targets.values(clicked_at) if t.get("track") is not None], 30,
                         "the target on Zenoh")
        assert named[0]["track"] == person["id"], named[:5]
        placed = wait_for(lambda: [t for t in targets.values(clicked_at) if t.get("track") is not None
                                   and t.get("position_m")], 30, "the target's position on Zenoh")
        assert 2.0 < placed[0]["position_m"][2] < 4.5, placed[0]
        # on the page: the target described as one of the tracks the tracker named
        shown = page.wait_for_function("targetTexts.find((t) => /^#\\d+ at /.test(t))", timeout=30_000).json_value()
        named = {t["track"] for t in targets.values(clicked_at) if t.get("track") is not None}
        assert int(shown.split()[0][1:]) in named, (shown, named)

        # background: a pixel on no cluster but the wall's (or on none at all) clears the target
        meta = page.evaluate("viewerStats.lastMeta")
        small = [c["bbox"] for c in meta["clusters"] if (c["bbox"][2] - c["bbox"][0]) * (c["bbox"][3] - c["bbox"][1])
                 <= 0.4 * 640 * 480]
        spot = next((u, v) for v in range(10, 470, 20) for u in range(10, 630, 20)
                    if not any(b[0] - 30 <= u < b[2] + 30 and b[1] - 30 <= v < b[3] + 30 for b in small))
        before = len(page.evaluate("viewerStats.replies"))
        click(page, list(spot))
        page.wait_for_function(f"viewerStats.replies.length > {before}", timeout=30_000)
        selected = page.evaluate("viewerStats.selected")
        assert selected["request"] == {"none": True} and selected["ok"] is True, selected
        page.wait_for_function("document.getElementById('target').textContent === 'none'", timeout=30_000)
        since = time.monotonic()
        wait_for(lambda: [t for t in targets.values(since) if t.get("track") is None], 30, "the cleared target on Zenoh")
        targets.close()
    finally:
        session.close()
