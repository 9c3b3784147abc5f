"""What a replay page must do in Chromium: scrubbing moves the views and the plots, Play plays."""

from __future__ import annotations

import hashlib
import io
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

CANVASES = ("rp-first", "rp-top", "rp-plot", "rp-marks")
FRAMES = ("#rp-viser-first", "#rp-viser-top")  # the 3D views: viser's client, framed
#: Each step's wait: a screenshot or a frame of the two software-WebGL views took over 60 s with
#: two suites side by side (load 20). A wait for a condition ends when it holds, so a long one
#: costs a passing run nothing.
STEP_MS = 240_000


def canvas_hashes(page: Any) -> dict[str, str]:
    urls = page.evaluate(f"() => {list(CANVASES)}.map((id) => document.getElementById(id).toDataURL())")
    return {c: hashlib.sha256(u.encode()).hexdigest() for c, u in zip(CANVASES, urls)}


def save_screenshot(page: Any, name: str) -> None:
    """A full-page screenshot into $HAI_SCREENSHOT_DIR, when it is set (docs/images/ comes from there)."""
    if os.environ.get("HAI_SCREENSHOT_DIR"):
        out = Path(os.environ["HAI_SCREENSHOT_DIR"])
        out.mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(out / name), full_page=True)


def check_replay_page(page: Any, screenshot: str | None = None) -> dict[str, Any]:
    page.set_default_timeout(STEP_MS)
    page.wait_for_function("() => window.__replay && window.__replay.ready", timeout=STEP_MS)
    n = page.evaluate("() => Number(document.getElementById('rp-scrub').max) + 1")
    before, x0 = canvas_hashes(page), page.evaluate("() => window.__replay.cursorX")
    assert page.evaluate("() => window.__replay.index") == 0
    # Scrub with the mouse to 60 % of the timeline.
    box = page.locator("#rp-scrub").bounding_box()
    page.mouse.click(box["x"] + 0.6 * box["width"], box["y"] + box["height"] / 2)
    i = page.evaluate("() => window.__replay.index")
    assert abs(i - 0.6 * (n - 1)) <= 0.05 * n, (i, n)
    after = canvas_hashes(page)
    moved = [c for c in CANVASES if before[c] != after[c]]
    assert moved == list(CANVASES), f"only {moved} changed when scrubbing"
    assert page.evaluate("() => window.__replay.cursorX") > x0 + 100
    label = page.inner_text("#rp-time")
    assert "tick " in label and " s" in label
    if screenshot:
        save_screenshot(page, screenshot)
    # Play at x8 from the start: the index keeps the page's clock (160 ticks a second),
    # however seldom the page gets a frame (the 3D views' software WebGL holds its thread
    # for seconds at a time; with two suites side by side it never drew ten frames in a row
    # within 100 ms of each other for 240 s), and the pause takes the clock's index.
    # Paused after a second of the page's own time.
    page.evaluate("() => window.__replay.seek(0)")
    page.select_option("#rp-speed", "8")
    page.click("#rp-play")
    page.wait_for_function("() => performance.now() - window.__replay.playStarted >= 1000 || !window.__replay.playing", timeout=STEP_MS)
    # Pause, unless it reached the end of the trial first (then it stopped by itself).
    page.evaluate("() => { if (window.__replay.playing) document.getElementById('rp-play').click(); }")
    played, elapsed_ms = page.evaluate("() => [window.__replay.index, window.__replay.playStopped - window.__replay.playStarted]")
    expected = min(n - 1, int(elapsed_ms / 1000 * 8 / 0.05))
    assert played >= 40 and abs(played - expected) <= 2, (played, expected, elapsed_ms, n)
    page.wait_for_timeout(300)
    assert page.evaluate("() => window.__replay.index") == played  # paused
    return {"n": n, "played": played}


def pixels(page: Any, selector: str, timeout_ms: float = STEP_MS) -> np.ndarray:
    """The element's pixels, cut from a screenshot of the page: an element screenshot first
    waits for the element to keep its box over two animation frames, which a page drawing a
    frame a second (load 16) did not do within Playwright's 30 s."""
    box = page.locator(selector).bounding_box(timeout=timeout_ms)
    png = page.screenshot(clip=box, timeout=timeout_ms)
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int16)


def settled(page: Any, selector: str, timeout: float = STEP_MS / 1000) -> np.ndarray:
    """The frame's pixels once two screenshots 0.5 s apart agree (software WebGL on a loaded
    machine can take tens of seconds to compile the scene's shaders)."""
    deadline = time.monotonic() + timeout
    last = pixels(page, selector)
    while time.monotonic() < deadline:
        page.wait_for_timeout(500)
        now = pixels(page, selector)
        if np.array_equal(now, last):
            return now
        last = now
    raise AssertionError(f"{selector} still changing after {timeout} s")


def check_3d_views_follow(page: Any) -> dict[str, np.ndarray]:
    """Both viser players render the trial (not blank), and a mouse scrub to 80 % of the
    timeline moves both and puts viser's own time at the page's; returns the views at the start."""
    page.set_default_timeout(STEP_MS)
    page.wait_for_function("() => window.__replay3d && window.__replay3d.views.every((v) => v.shown === 0)", timeout=STEP_MS)
    start = {f: settled(page, f) for f in FRAMES}
    for f, px in start.items():
        # Rendered by WebGL, not blank: many distinct colours, not one fill.
        assert len(np.unique(px.reshape(-1, 3), axis=0)) > 50, f
        assert px.std() > 10, f
    n = page.evaluate("() => Number(document.getElementById('rp-scrub').max) + 1")
    box = page.locator("#rp-scrub").bounding_box()
    page.mouse.click(box["x"] + 0.8 * box["width"], box["y"] + box["height"] / 2)
    i = page.evaluate("() => window.__replay.index")
    assert i > 0.7 * n
    page.wait_for_function(f"() => window.__replay3d.views.every((v) => v.shown === {i})", timeout=STEP_MS)
    for f in FRAMES:
        moved = settled(page, f)
        changed = (np.abs(moved - start[f]).max(axis=2) > 40).mean()
        assert changed > 0.01, f"{f} did not change when scrubbing ({changed:.4f} of its pixels)"
    # viser's time field is at the page's time; its own playback bar is hidden (one timeline).
    t = page.evaluate("() => window.__replay.t - JSON.parse(document.getElementById('hai-replay-data').textContent).t[0]")
    for f in FRAMES:
        value = page.frame_locator(f).locator("input.mantine-NumberInput-input").input_value()
        assert abs(float(value) - t) < 0.06, (value, t)
        assert not page.frame_locator(f).locator(".mantine-Slider-root").is_visible()
    return start
